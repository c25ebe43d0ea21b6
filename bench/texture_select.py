"""Texture without ghosts (issue 15): the photo-selecting bake against today's bake and the
weighted mean, on the Cycles ground truth of ``bench/texture.py``, exact and misregistered; and
its speed beside Blender's projection bakes at 1024^2 and 2048^2.

Scene (as ``bench/texture.py``): the ICT-FaceKit head without its overlay shells showing a
known band-limited texture, rendered by Cycles from five known cameras (2000 x 1500, azimuths
-60..60 degrees). Every bake reads the same renders in this run.

(a) Exact cameras: PSNR of the linear texture against the known one over every seen texel,
over texels seen with total weight >= m0, and over the kept texels of ``bench/texture.py`` (no
silhouettes, >= 1 photo pixel per texel). Three bakes: today's (``TODAY``: the weighted mean
with the feather from every unseen texel, the bake when issue 15 was filed, kept as
``feather_against="island"``), the weighted mean and the selecting bake (default), both with
the default feather. "Every seen texel" is every texel any of the three sees (total weight
> 0), the same texels for all three: the default feather gives weight to texels next to those
the face hides from every photo, which today's bake leaves to the fill, so each bake's own
seen texels are not the same set (its own set's PSNR is printed beside it; the columns ">= m0"
and "kept" are each bake's own texels too). Issue 15's target: the default bake within 1 dB of
today's over every seen texel.
(b) Misregistered cameras: every camera turned by 3 pixels' worth (atan(3 / focal_px)) about an
axis in its image plane, a different direction per photo (so photos disagree by up to 6 px),
then baked: PSNR against the known texture as in (a). The photos are exact; the cameras stand
for a fit a few pixels off.
(c) Speed: ``python -m core bake --material M_Face`` (default: selecting blend) and, for
reference, ``--blend mean``, as processes, against one Blender process
(``bench/blender_bake.py project``: five UV Project + Cycles EMIT bakes), at 1024^2 and
2048^2, wall-clock and CPU, alternating, the smallest of ``ROUNDS`` runs each. Issue 15's
target: FaceSynth at most half of Blender's wall-clock time at both sizes.
"""
import json
import os
import pathlib
import shutil
import sys
import tempfile
import time

import numpy as np

NAME = "texture_select"
TITLE = "Texture without ghosts (issue 15): photo selection vs today's bake and the weighted mean, exact and misregistered; speed vs Blender"

REPO = pathlib.Path(__file__).resolve().parents[1]
SHARED = pathlib.Path(os.environ.get("FACESYNTH_SHARED_DATA", REPO.parent / "shared" / "data"))
MISREGISTRATION_PX = 3.0
# Today's bake, when issue 15 was filed: the weighted mean, feathered from every unseen texel.
TODAY = {"blend": "mean", "feather_against": "island"}
ROUNDS = 3
BAKES = (("today", TODAY), ("mean", {"blend": "mean"}), ("select", {"blend": "select"}))


def perturbed(cams, pixels=MISREGISTRATION_PX):
    """Copies of the cameras turned by ``pixels`` worth about an in-image-plane axis, photo k's
    axis at angle 2 pi k / K + 0.3 (deterministic)."""
    from core.camera import Camera

    out = []
    for k, cam in enumerate(cams):
        phi = 2 * np.pi * k / len(cams) + 0.3
        axis = np.array([np.cos(phi), np.sin(phi), 0.0])
        angle = np.arctan(pixels / cam.focal_px)
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        dR = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
        # Turn about the camera centre: R' = dR R, t' = -R' C.
        C = cam.center
        R = dR @ cam.R
        out.append(Camera(R, -R @ C, cam.focal_px, cam.principal_point, cam.width, cam.height, image=cam.image))
    return out


def run(quick=False):
    from bench import texture as tb
    from core.formats import read_cameras
    from core.imageio import read_photo
    from core.obj import read_obj
    from core.texture import bake_texture
    from threadpoolctl import threadpool_limits

    source = SHARED / "ict_facekit" / "generic_neutral_mesh.obj"
    if not source.is_file():
        return f"Skipped: {source} is absent (see README, 'Test data')."
    width, height = (1000, 750) if quick else (2000, 1500)
    focal = 1500.0 if quick else 3000.0
    work = pathlib.Path(tempfile.mkdtemp(prefix="facesynth-bench-select-"))
    mesh_path = tb.scene_mesh(source, work / "head.obj")
    (work / "cameras.json").write_text(json.dumps(tb.cameras(width, height, focal), indent=1))
    cfg = {"mesh": str(mesh_path), "cameras": str(work / "cameras.json"), "out": str(work),
           "size": 2048, "samples": 4}
    (work / "render.json").write_text(json.dumps(cfg))
    tb._run([tb.BLENDER_PY, tb.HELPER, "render", work / "render.json"])

    mesh = read_obj(mesh_path)
    tris = mesh.triangles()
    tri_uvs = mesh.triangle_uvs()
    face = np.isin(mesh.face_materials[mesh.triangle_faces()], [mesh.material_names.index("M_Face")])
    cams = read_cameras(work / "cameras.json").cameras
    images = [read_photo(work / c.image) for c in cams]
    sizes = (512, 1024) if quick else (1024, 2048)
    rows = []
    with threadpool_limits(limits=2):
        for size in sizes:
            truth = tb.known_texture(tb.texel_uvs(size))
            for label, bake_cams in (("exact", cams), (f"misregistered {MISREGISTRATION_PX:.0f} px", perturbed(cams))):
                done = []
                for blend, options in BAKES:
                    start = time.perf_counter()
                    result = bake_texture(mesh.vertices, tris, tri_uvs, bake_cams, images, size,
                                          face_mask=face, **options)
                    seconds = time.perf_counter() - start
                    ev = tb.evaluate(result, mesh.vertices, tris, tri_uvs, cams, size)
                    done.append((blend, ev, seconds, result.texture, result.weights.sum(axis=0) > 0))
                    del result
                union = np.logical_or.reduce([d[4] for d in done])
                for blend, ev, seconds, texture, _ in done:
                    ev["psnr_union"] = tb._psnr(texture, truth, union)
                    rows.append((size, label, blend, ev, seconds))
                del done, union

    # (c) speed: whole processes, FaceSynth (select and mean) against Blender.
    # Each side's smallest wall-clock and CPU time over ROUNDS rounds, the three processes
    # alternating (one run each is at the mercy of whatever else the machine does then).
    from bench.bake_speed import THREADS  # Cycles pinned to FaceSynth's threads

    speed = []
    for size in sizes:
        times = {}
        cfg_p = dict(cfg, size=size, out=str(work / "blender"), material="M_Face", threads=THREADS)
        (work / "project.json").write_text(json.dumps(cfg_p))
        for _ in range(1 if quick else ROUNDS):
            runs = {blend: [sys.executable, "-m", "core", "bake", "--cameras", work / "cameras.json",
                            "--mesh", mesh_path, "--out", work / f"fs_{blend}", "--size", size,
                            "--material", "M_Face", "--blend", blend] for blend in ("select", "mean")}
            runs["blender"] = [tb.BLENDER_PY, tb.HELPER, "project", work / "project.json"]
            for side, cmd in runs.items():
                _, wall, cpu = tb._run(cmd)
                best = times.get(side, (np.inf, np.inf))
                times[side] = (min(best[0], wall), min(best[1], cpu))
        speed.append((size, times))
    shutil.rmtree(work, ignore_errors=True)

    names = {"today": "today's (mean, feather from every unseen texel)", "mean": "mean", "select": "select (default)"}
    lines = ["| size | cameras | bake | PSNR every seen texel | PSNR its own seen texels | PSNR seen >= m0 | PSNR kept | in-process bake |",
             "|---|---|---|---|---|---|---|---|"]
    for size, label, blend, ev, seconds in rows:
        lines.append(f"| {size}^2 | {label} | {names[blend]} | {ev['psnr_union']:.2f} dB | {ev['psnr_seen_any']:.2f} dB | "
                     f"{ev['psnr_seen']:.2f} dB | {ev['psnr_kept']:.2f} dB | {seconds:.1f} s |")
    verdicts = []
    for size in sizes:
        by = {(l, b): ev for s, l, b, ev, _ in rows if s == size}
        d = by[("exact", "select")]["psnr_union"] - by[("exact", "today")]["psnr_union"]
        d_mean = by[("exact", "select")]["psnr_union"] - by[("exact", "mean")]["psnr_union"]
        verdicts.append(f"{size}^2: select - today's over every seen texel {d:+.2f} dB "
                        f"({'within 1 dB: met' if d >= -1.0 else 'NOT within 1 dB'}; select - mean {d_mean:+.2f} dB)")
    lines += ["", "| size | FaceSynth select, wall / CPU | FaceSynth mean, wall / CPU | Blender 5 projection bakes, wall / CPU | select / Blender (wall) | target |",
              "|---|---|---|---|---|---|"]
    for size, t in speed:
        ratio = t["select"][0] / t["blender"][0]
        lines.append(f"| {size}^2 | {t['select'][0]:.1f} s / {t['select'][1]:.1f} s | {t['mean'][0]:.1f} s / "
                     f"{t['mean'][1]:.1f} s | {t['blender'][0]:.1f} s / {t['blender'][1]:.1f} s | {ratio:.2f} | "
                     f"<= 0.5 {'met' if ratio <= 0.5 else 'NOT met'} |")
    body = "\n".join(lines)
    body += "\n\n" + "; ".join(verdicts) + ".\n"
    timing = "one run each" if quick else f"the smallest of {ROUNDS} runs each, alternating"
    body += (f"\nSpeed: {timing}. The machine was shared "
             f"while this ran (load average {tb._load()}): wall-clock times are inflated for both sides alike; "
             "CPU times are the work each process did.\n")
    return body
