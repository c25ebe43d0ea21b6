"""A left-out REAL photo predicted from the others (issue 15, "Measured"): the default head fitted
to detected points on ``../shared/data/multiview_dev`` (3 photos, 224 x 224, front / left /
right), and for each photo k in turn: bake the texture from the other two, render the head with
it through photo k's fitted camera, PSNR over the face against photo k.

Pipeline, as an artist runs it: ``python -m core detect`` (MediaPipe, in ``.venv-detect``) on
the folder, ``python -m core fit --points points.json`` (the default head, all three photos:
the cameras, photo k's included, come from the fit; the issue's protocol "fit on all, bake from
the rest"). Then, in process, for each left-out photo k:

- before: ``core.texture.bake_texture(..., blend="mean")`` from the other two photos (the
  weighted mean of Pighin et al. 1998, the bake before issue 15);
- after: the same with ``blend="select"`` (the default of ``python -m core bake``: one photo per
  region, blended only at the seams, colour levelled to the most frontal photo);
- after + refine: ``core.refine.refine_surface`` with the other two photos only (the features'
  vertices fixed, as ``python -m core refine --landmarks``), then the select bake on the refined
  head, rendered as the refined head.

Texture 512^2 (the photos are 224 px: a face is ~150 px wide, so 512^2 is finer than the photos;
all triangles baked, as ``bake`` does without ``--material``). Prediction: the head rendered
through photo k's camera by ``bench/leave_one_out.py``'s z-buffer rasteriser (nearest triangle
per pixel, perspective-correct UVs, bilinear texture).

Face region: pixels the rendered fitted head covers that are also inside the convex hull of the
points ``detect`` found on photo k, eroded by 1 px (so the silhouette and the hair are out; the
same pixels for every variant of one view). PSNR in sRGB in [0, 1]. "With gain": the prediction
multiplied per channel (in linear light) by the least-squares gain to photo k over the face
region, which shows how much of the error is colour (exposure / white balance) and not
geometry or texture. Diagnostics beside the table: the other photo as the colour reference;
prediction and photo both blurred (sigma 2 px: what is left is broad, not edges); all three
photos in the bake, photo k included; photo k alone baked and re-rendered (the resampling
floor). Picture ``docs/leave_one_out_real.png``: per left-out view, photo |
before | after | after + refine | the error of after over the face region.
"""
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time

import numpy as np

NAME = "leave_one_out_real"
TITLE = "Left-out real photo predicted from the others (issue 15): multiview_dev, default head, detected points"

REPO = pathlib.Path(__file__).resolve().parents[1]
SHARED = pathlib.Path(os.environ.get("FACESYNTH_SHARED_DATA", REPO.parent / "shared" / "data"))
PHOTOS = SHARED / "multiview_dev"
DETECT_PY = REPO / ".venv-detect" / "bin" / "python"
PICTURE = REPO / "docs" / "leave_one_out_real.png"
SIZE = 512
TARGET_MEDIAN_DB, TARGET_MIN_DB = 25.0, 20.0


def _core(python, *args, cwd):
    proc = subprocess.run([str(python), "-m", "core", *map(str, args)], cwd=cwd, capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=str(REPO)))
    if proc.returncode not in (0, 3):
        raise RuntimeError(f"python -m core {' '.join(map(str, args))}: {proc.stderr}")
    last = proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else ""
    return last.split(" -> ")[0]  # without the temporary folder


def hull_mask(points_xy, width, height):
    """(H, W) bool: pixel centres inside the convex hull of ``points_xy`` (pixel coordinates)."""
    from scipy.spatial import Delaunay

    tri = Delaunay(np.asarray(points_xy, dtype=np.float64))
    ys, xs = np.mgrid[0:height, 0:width]
    centres = np.column_stack([xs.ravel() + 0.5, ys.ravel() + 0.5])
    return (tri.find_simplex(centres) >= 0).reshape(height, width)


def psnr(a, b, mask):
    err = ((np.asarray(a, np.float64) - np.asarray(b, np.float64)) ** 2)[mask]
    return float(10 * np.log10(1.0 / err.mean()))


def channel_gain(pred, photo, mask):
    """Per-channel least-squares gain g_c = sum(p o) / sum(p p) over ``mask`` (linear light)."""
    p = pred[mask].astype(np.float64)
    o = photo[mask].astype(np.float64)
    return (p * o).sum(axis=0) / np.maximum((p * p).sum(axis=0), 1e-12)


def measure(work, size=SIZE, refine=True):
    """Run the pipeline in ``work``; returns (rows, pictures, notes)."""
    from threadpoolctl import threadpool_limits

    from bench.leave_one_out import render_texture_map
    from core.colour import linear_to_srgb
    from core.formats import read_cameras, read_landmarks
    from core.imageio import read_photo
    from core.obj import read_obj
    from core.refine import refine_surface
    from core.texture import bake_texture

    from scipy import ndimage

    notes = {}
    t0 = time.perf_counter()
    notes["detect"] = _core(DETECT_PY, "detect", "--photos", PHOTOS, "--out", work / "points.json", cwd=REPO)
    notes["fit"] = _core(sys.executable, "fit", "--points", work / "points.json", "--out", work / "fit", cwd=REPO)
    notes["pipeline_s"] = time.perf_counter() - t0
    points = json.loads((work / "points.json").read_text())
    cams_file = read_cameras(work / "fit" / "cameras.json")
    cameras = cams_file.cameras
    names = [pathlib.Path(c.image).name for c in cameras]
    images = [read_photo(cams_file.base_dir / c.image) for c in cameras]
    detected = {pathlib.Path(p["image"]).name: list(p["points"].values()) for p in points["photos"]}
    mesh = read_obj(work / "fit" / "fitted.obj")
    V = mesh.vertices
    T = mesh.triangles()
    tri_uvs = mesh.triangle_uvs()
    landmarks = read_landmarks(REPO / "core" / "data" / "generic_head_landmarks.json", n_vertices=mesh.n_vertices)
    fixed = sorted(landmarks.values())
    rows, pictures = [], {}
    with threadpool_limits(limits=2):
        for k, cam in enumerate(cameras):
            others = [j for j in range(len(cameras)) if j != k]
            ocams, oimgs = [cameras[j] for j in others], [images[j] for j in others]
            photo = images[k]
            _, tid = render_texture_map(V, T, tri_uvs, cam, np.zeros((4, 4, 3), np.float32))
            face = ndimage.binary_erosion((tid >= 0) & hull_mask(detected[names[k]], cam.width, cam.height),
                                          iterations=1)
            variants = {}
            for label, blend in (("before", "mean"), ("after", "select")):
                result = bake_texture(V, T, tri_uvs, ocams, oimgs, size, blend=blend)
                variants[label] = (render_texture_map(V, T, tri_uvs, cam, result.texture)[0], result.gains)
                reference, ref_index = names[others[result.reference]], result.reference
            if refine:
                t1 = time.perf_counter()
                refined = refine_surface(V, T, ocams, oimgs, fixed=fixed).vertices
                notes.setdefault("refine_s", []).append(time.perf_counter() - t1)
                result = bake_texture(refined, T, tri_uvs, ocams, oimgs, size, blend="select")
                pred, rtid = render_texture_map(refined, T, tri_uvs, cam, result.texture)
                # Pixels the refined head leaves uncovered count as black (a hole is an error).
                variants["after + refine"] = (pred, result.gains)
            alternative = bake_texture(V, T, tri_uvs, ocams, oimgs, size, blend="select",
                                       reference=1 - ref_index)
            diagnostics = {
                "other reference": render_texture_map(V, T, tri_uvs, cam, alternative.texture)[0],
                "k in the bake": render_texture_map(V, T, tri_uvs, cam, bake_texture(
                    V, T, tri_uvs, cameras, images, size, blend="select").texture)[0],
                "k alone": render_texture_map(V, T, tri_uvs, cam, bake_texture(
                    V, T, tri_uvs, [cam], [photo], size, blend="select").texture)[0]}
            row = {"photo": names[k], "pixels": int(face.sum()), "reference": reference}
            photo_s = linear_to_srgb(photo)
            for label, (pred, _) in variants.items():
                gain = channel_gain(pred, photo, face)
                row[label] = psnr(linear_to_srgb(pred), photo_s, face)
                row[label + " gain"] = psnr(linear_to_srgb(np.clip(pred * gain.astype(np.float32), 0, 1)), photo_s, face)
                row[label + " gains"] = gain.tolist()
            for label, pred in diagnostics.items():
                row[label] = psnr(linear_to_srgb(pred), photo_s, face)
            # Both blurred (Gaussian, sigma 2 px): what is left is broad (shading, colour), not
            # edges a few pixels apart.
            blur = lambda image: ndimage.gaussian_filter(image, (2, 2, 0))
            row["after blurred"] = psnr(blur(linear_to_srgb(variants["after"][0])), blur(photo_s), face)
            row["other reference name"] = names[others[1 - ref_index]]
            rows.append(row)
            error = np.sqrt(((linear_to_srgb(variants["after"][0]) - photo_s) ** 2).sum(axis=2)) * face
            pictures[names[k]] = ([photo_s] + [linear_to_srgb(variants[label][0]) for label in variants]
                                  + [np.repeat(np.clip(3.0 * error, 0, 1)[..., None], 3, axis=2)])
    return rows, pictures, notes


def run(quick=False):
    import shutil

    if not PHOTOS.is_dir():
        return f"Skipped: {PHOTOS} is absent (see README, 'Test data')."
    if not DETECT_PY.exists():
        return "Skipped: the detector's environment is absent (make .venv-detect)."
    work = pathlib.Path(tempfile.mkdtemp(prefix="facesynth-bench-loo-real-"))
    try:
        rows, pictures, notes = measure(work, size=256 if quick else SIZE)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    _picture(pictures)
    labels = [label for label in ("before", "after", "after + refine") if label in rows[0]]
    lines = ["| left out | face pixels | colour reference | " + " | ".join(f"{lab}" for lab in labels) + " | "
             + " | ".join(f"{lab}, with gain" for lab in labels) + " |",
             "|---|---|---|" + "---|" * (2 * len(labels))]
    for r in rows:
        lines.append(f"| {r['photo']} | {r['pixels']} | {r['reference']} | " + " | ".join(f"{r[lab]:.2f} dB" for lab in labels) + " | "
                     + " | ".join(f"{r[lab + ' gain']:.2f} dB" for lab in labels) + " |")
    lines.append("| **median** | | | " + " | ".join(f"**{np.median([r[lab] for r in rows]):.2f} dB**" for lab in labels)
                 + " | " + " | ".join(f"{np.median([r[lab + ' gain'] for r in rows]):.2f} dB" for lab in labels) + " |")
    lines += ["", "Diagnostics (not predictions of the target; after = selection):", "",
              "| left out | after, the other photo as colour reference | after, prediction and photo both blurred "
              "(sigma 2 px) | after, all three photos in the bake (photo k included) | photo k alone baked and "
              "re-rendered (the floor) |",
              "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['photo']} | {r['other reference']:.2f} dB ({r['other reference name']}) | "
                     f"{r['after blurred']:.2f} dB | {r['k in the bake']:.2f} dB | {r['k alone']:.2f} dB |")
    verdicts = []
    for lab in labels:
        values = [r[lab] for r in rows]
        ok = np.median(values) >= TARGET_MEDIAN_DB and min(values) >= TARGET_MIN_DB
        verdicts.append(f"{lab}: median {np.median(values):.2f} dB, lowest {min(values):.2f} dB -> "
                        f"{'MET' if ok else 'NOT met'}")
    med = lambda key: float(np.median([r[key] for r in rows]))
    reading = (
        f"What the numbers say: a global per-channel gain adds {med('after gain') - med('after'):.1f} dB (median) "
        f"and blurring both images {med('after blurred') - med('after'):.1f} dB: in this run most of the error is "
        f"neither one exposure nor edges a few pixels apart, but broad differences between the views (presumably "
        f"the shading of a directional light on the cheeks and forehead, which changes as the head turns; the "
        f"error map in the picture shows it spread over the skin); even with photo k itself in the bake "
        f"the selection reaches only {med('k in the bake'):.1f} dB (median), while photo k alone re-rendered "
        f"gives {med('k alone'):.1f} dB (the resampling floor). Choosing the colour reference matters: the other "
        f"photo as reference costs {med('after') - med('other reference'):.1f} dB (median).")
    gains = "; ".join(f"{r['photo']} " + ", ".join(f"{g:.2f}" for g in r["after gains"]) for r in rows)
    body = "\n".join(lines)
    body += (f"\n\nTarget (issue 15: median over left-out views >= {TARGET_MEDIAN_DB:.0f} dB, none below "
             f"{TARGET_MIN_DB:.0f} dB): " + "; ".join(verdicts) + ".\n\n"
             f"Face region: the pixels the rendered fitted head covers inside the convex hull of the points "
             f"detected on the left-out photo, eroded by 1 px (the same pixels for every column of a row). "
             f"PSNR in sRGB [0, 1]; \"with gain\": the prediction times the per-channel least-squares gain to "
             f"the photo over that region (linear light). "
             f"Detection and fit: `{notes['detect']}`; `{notes['fit']}` ({notes['pipeline_s']:.1f} s as processes). "
             f"Texture {256 if quick else SIZE}^2 from the two other photos. Gains fitted to the photo "
             f"(after, per channel R, G, B, linear): {gains}."
             + (f" Refinement {np.mean(notes['refine_s']):.1f} s per view." if notes.get("refine_s") else "")
             + "\n\n" + reading
             + "\n\nPicture (`docs/leave_one_out_real.png`): per left-out view (rows front, left, right), the photo, "
               "then the prediction before (weighted mean), after (selection) and after + refine, and the error "
               "of after over the face region (sRGB distance x 3, white = 0.33 or more).\n")
    return body


def _picture(pictures, crop=((28, 204), (40, 184)), colours=112):
    """docs/leave_one_out_real.png: a row per left-out view: photo | before | after | ... (sRGB),
    each tile cropped to the face (rows 28-204, columns 40-184 of 224) and the whole stored
    with an adaptive palette of ``colours`` (to stay small in the repository)."""
    import io

    from PIL import Image

    (y0, y1), (x0, x1) = crop
    rows = []
    for tiles in pictures.values():
        rows.append(np.concatenate([np.pad(t[y0:y1, x0:x1], ((2, 2), (2, 2), (0, 0)), constant_values=1.0)
                                    for t in tiles], axis=1))
    picture = np.round(np.clip(np.concatenate(rows, axis=0), 0, 1) * 255).astype(np.uint8)  # already sRGB
    buffer = io.BytesIO()
    Image.fromarray(picture).quantize(colours, method=Image.Quantize.MEDIANCUT).save(buffer, "PNG", optimize=True)
    PICTURE.parent.mkdir(exist_ok=True)
    PICTURE.write_bytes(buffer.getvalue())
