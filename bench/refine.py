"""Geometry refinement to the photos (issue 15, "Closer geometry"): surface error and a left-out
photo's PSNR, before and after ``python -m core refine``.

Scene: the texture benchmark's (``bench/texture.py``): the ICT-FaceKit neutral head without its
see-through overlays, five known cameras at azimuths -60..60 degrees, rendered by Cycles
(``bench/blender_refine.py``: emission shader, 4 samples, 8-bit sRGB) with the known texture
plus skin-scale band-pass noise (photo-consistency needs structure).

Misregistration: the fitted geometry is the true head moved along its normals by a smooth
displacement (wavelengths 18-25 cm, up to 3 mm, rms ~1.5 mm: several photo pixels), standing
for a fit whose features are right but whose surface between them is not.

(a) Surface error (and, started from the true head, the noise floor): for every face vertex (material M_Face) that two photos see frontally
(cos > 0.25 on the true head), its distance to the true surface (the point-to-plane distance
to the nearest true vertex's tangent plane; exact to ~0.01 mm at these curvatures), median and
90th percentile, before and after ``python -m core refine`` with all five photos, as a process.
(b) A left-out photo: refine with four photos (cameras.json without photo 1, the -30 degree
view from above), bake the texture (``core.texture.bake_texture``, M_Face, 2048^2; 1024^2 with
--quick) from the same four onto the perturbed, the refined and the true head, render each
through the left-out camera (a z-buffered rasteriser: per pixel the nearest triangle, perspective-correct UVs,
bilinear texture) and compare with its Cycles render: PSNR in sRGB over the pixels of the true
face (eroded by 3 pixels, away from silhouettes) where the texture was seen.
"""
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time

import numpy as np

NAME = "refine"
TITLE = "Geometry refinement to the photos: surface error and a left-out photo (issue 15)"

REPO = pathlib.Path(__file__).resolve().parents[1]
DATA = pathlib.Path(os.environ.get("FACESYNTH_SHARED_DATA", REPO.parent / "shared" / "data")) / "ict_facekit"
BLENDER_PY = REPO / ".venv-blender" / "bin" / "python"
HELPER = REPO / "bench" / "blender_refine.py"
LEFT_OUT = 1


def misregistration(vertices, normals, amplitude=0.3):
    """A smooth normal displacement of the ICT head (cm; Y up, face toward +Z)."""
    x, y, z = vertices.T
    bump = (np.sin(0.35 * x + 0.5) * np.cos(0.3 * (y + 1.5)) + 0.5 * np.sin(0.25 * z + 0.2 * y + 0.7)) / 1.5
    return vertices + amplitude * bump[:, None] * normals


def surface_distance(points, true_vertices, true_normals):
    """Distance of ``points`` to the true surface: |(x - v_j) . n_j|, j the nearest true vertex."""
    from scipy.spatial import cKDTree

    _, j = cKDTree(true_vertices).query(points)
    return np.abs(np.einsum("ij,ij->i", points - true_vertices[j], true_normals[j]))


def render_uv(vertices, triangles, tri_uvs, camera):
    """Per pixel of ``camera`` the nearest triangle (-1: none) and its perspective-correct UV."""
    from core.raster import _affine_barycentric, _barycentric, _boxes, _chunks

    W, H = camera.width, camera.height
    xc = camera.to_camera(vertices)
    ok = (xc[triangles, 2] > 1e-9).all(axis=1)
    tris = np.flatnonzero(ok)
    pix = camera.focal_px * xc[:, :2] / xc[:, 2:3] + camera.principal_point
    corners = pix[triangles[tris]]
    inv_z = 1.0 / xc[triangles[tris], 2]
    x0, x1, y0, y1 = _boxes(corners, W, H)
    k = _affine_barycentric(corners)
    best = np.full(W * H, np.inf)
    owner = np.full(W * H, -1, dtype=np.int64)
    uv = np.zeros((W * H, 2))
    for t, x, y in _chunks(x0, x1, y0, y1):
        b = np.column_stack(_barycentric(k, t, x + 0.5, y + 0.5))
        inside = (b >= -1e-7).all(axis=1)
        t, x, y, b = t[inside], x[inside], y[inside], b[inside]
        w = b * inv_z[t]
        s = w.sum(axis=1)
        z = 1.0 / s
        p = y * W + x
        # Nearest first within the chunk, then against what earlier chunks found.
        order = np.lexsort((z, p))
        p, t, z, w, s = p[order], t[order], z[order], w[order], s[order]
        first = np.ones(len(p), bool)
        first[1:] = p[1:] != p[:-1]
        p, t, z, w, s = p[first], t[first], z[first], w[first], s[first]
        nearer = z < best[p]
        p, t, z, w, s = p[nearer], t[nearer], z[nearer], w[nearer], s[nearer]
        best[p] = z
        owner[p] = tris[t]
        uv[p] = np.einsum("ij,ijk->ik", w / s[:, None], tri_uvs[tris[t]])
    return owner.reshape(H, W), uv.reshape(H, W, 2)


def predict(vertices, tris, tri_uvs, face, cams, images, camera, size=1024):
    """Bake from ``cams``/``images`` onto ``vertices`` and render it through ``camera``:
    (H, W, 3) linear prediction, (H, W) bool where it shows the face with a seen texel."""
    from core.raster import sample_bilinear
    from core.texture import bake_texture

    result = bake_texture(vertices, tris, tri_uvs, cams, images, size, face_mask=face)
    owner, uv = render_uv(vertices, tris, tri_uvs, camera)
    hit = owner >= 0
    shows = np.zeros(hit.shape, bool)
    shows[hit] = face[owner[hit]]
    img = np.zeros(hit.shape + (3,), np.float32)
    u, v = uv[shows, 0] * size, (1.0 - uv[shows, 1]) * size
    img[shows] = sample_bilinear(result.texture, u, v)
    seen = np.zeros(hit.shape, bool)
    seen[shows] = sample_bilinear(result.coverage, u, v) > 0.05
    return img, seen


def psnr_srgb(a, b, mask):
    from core.colour import linear_to_srgb

    err = (linear_to_srgb(a).astype(np.float64) - linear_to_srgb(b)) ** 2
    return float(10 * np.log10(1.0 / err[mask].mean()))


def _run(cmd):
    start = time.perf_counter()
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, cwd=REPO, env=env)
    if proc.returncode != 0:
        raise RuntimeError(f"{cmd[:3]} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return proc, time.perf_counter() - start


def run(quick=False):
    from scipy import ndimage
    from threadpoolctl import threadpool_limits

    from bench.texture import cameras as bench_cameras
    from bench.texture import scene_mesh
    from core.formats import read_cameras
    from core.imageio import read_photo
    from core.obj import read_obj, write_obj
    from core.refine import vertex_normals

    source = DATA / "generic_neutral_mesh.obj"
    if not source.is_file():
        return f"Skipped: {source} is absent (see README, 'Test data')."
    width, height, focal = (1000, 750, 1500.0) if quick else (2000, 1500, 3000.0)
    work = pathlib.Path(tempfile.mkdtemp(prefix="facesynth-bench-refine-"))
    mesh_path = scene_mesh(source, work / "head.obj")
    cams_json = bench_cameras(width, height, focal)
    (work / "cameras.json").write_text(json.dumps(cams_json, indent=1))
    four = dict(cams_json, photos=[p for k, p in enumerate(cams_json["photos"]) if k != LEFT_OUT])
    (work / "cameras_4.json").write_text(json.dumps(four, indent=1))
    (work / "render.json").write_text(json.dumps({"mesh": str(mesh_path), "cameras": str(work / "cameras.json"),
                                                  "out": str(work), "size": 2048, "samples": 4}))
    _, render_s = _run([BLENDER_PY, HELPER, work / "render.json"])

    mesh = read_obj(mesh_path)
    tris = mesh.triangles()
    tri_uvs = mesh.triangle_uvs()
    face = np.isin(mesh.face_materials[mesh.triangle_faces()], [mesh.material_names.index("M_Face")])
    truth = mesh.vertices
    N = vertex_normals(truth, tris)
    fitted = misregistration(truth, N)
    write_obj(work / "fitted.obj", mesh, fitted)
    cams = read_cameras(work / "cameras.json").cameras
    face_vertices = np.unique(tris[face])
    facing = np.stack([np.einsum("ij,ij->i", N, (c.center - truth) / np.linalg.norm(c.center - truth, axis=1)[:, None])
                       for c in cams])
    evaluated = face_vertices[(facing[:, face_vertices] > 0.25).sum(axis=0) >= 2]

    rows = []
    # (a) all five photos, the command line as a process
    _, refine_s = _run([sys.executable, "-m", "core", "refine", "--cameras", work / "cameras.json",
                        "--mesh", work / "fitted.obj", "--out", work / "all5"])
    refined5 = read_obj(work / "all5" / "refined.obj").vertices
    before = surface_distance(fitted[evaluated], truth, N) * 10  # mm
    after = surface_distance(refined5[evaluated], truth, N) * 10
    rows.append(("5 photos: distance to the true surface, median / 90th percentile",
                 f"{np.median(before):.2f} / {np.percentile(before, 90):.2f} mm",
                 f"{np.median(after):.2f} / {np.percentile(after, 90):.2f} mm",
                 f"{np.median(before) / np.median(after):.1f}x closer"))
    # The noise floor: starting from the true head, how far does the refinement move it?
    write_obj(work / "true.obj", mesh, truth)
    _run([sys.executable, "-m", "core", "refine", "--cameras", work / "cameras.json", "--mesh", work / "true.obj",
          "--out", work / "from_truth"])
    drift = surface_distance(read_obj(work / "from_truth" / "refined.obj").vertices[evaluated], truth, N) * 10
    rows.append(("5 photos, starting from the true head: distance, median / 90th percentile", "0 / 0 mm",
                 f"{np.median(drift):.2f} / {np.percentile(drift, 90):.2f} mm", "noise floor"))
    # (b) photo 1 left out
    _, refine4_s = _run([sys.executable, "-m", "core", "refine", "--cameras", work / "cameras_4.json",
                         "--mesh", work / "fitted.obj", "--out", work / "all4"])
    refined4 = read_obj(work / "all4" / "refined.obj").vertices
    b4 = surface_distance(fitted[evaluated], truth, N) * 10
    a4 = surface_distance(refined4[evaluated], truth, N) * 10
    rows.append(("4 photos (photo 1 left out): distance, median / 90th percentile",
                 f"{np.median(b4):.2f} / {np.percentile(b4, 90):.2f} mm",
                 f"{np.median(a4):.2f} / {np.percentile(a4, 90):.2f} mm",
                 f"{np.median(b4) / np.median(a4):.1f}x closer"))
    photos = [read_photo(work / c.image) for c in cams]
    others = [k for k in range(len(cams)) if k != LEFT_OUT]
    held = cams[LEFT_OUT]
    with threadpool_limits(1):
        owner, _ = render_uv(truth, tris, tri_uvs, held)
        true_face = np.zeros(owner.shape, bool)
        true_face[owner >= 0] = face[owner[owner >= 0]]
        true_face = ndimage.binary_erosion(true_face, iterations=3)
        preds = {}
        for name, V in (("perturbed", fitted), ("refined", refined4), ("true", truth)):
            preds[name] = predict(V, tris, tri_uvs, face, [cams[k] for k in others], [photos[k] for k in others],
                                  held, size=1024 if quick else 2048)
    mask = true_face & preds["perturbed"][1] & preds["refined"][1] & preds["true"][1]
    p = {name: psnr_srgb(img, photos[LEFT_OUT], mask) for name, (img, _) in preds.items()}
    rows.append((f"left-out photo 1: PSNR over {int(mask.sum())} face pixels (sRGB)",
                 f"{p['perturbed']:.1f} dB", f"{p['refined']:.1f} dB",
                 f"{p['refined'] - p['perturbed']:+.1f} dB (true geometry: {p['true']:.1f} dB)"))
    _save_picture(work, preds, photos[LEFT_OUT], mask, quick)

    lines = ["| measure | before (perturbed fit) | after `python -m core refine` | change |", "|---|---|---|---|"]
    lines += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows]
    body = "\n".join(lines)
    body += (f"\n\n{len(evaluated)} face vertices evaluated; photos {width} x {height}; misregistration up to "
             f"{10 * np.abs(np.linalg.norm(fitted - truth, axis=1)).max():.1f} mm. `python -m core refine` "
             f"(default settings, as a process, BLAS threads pinned to 1): {refine_s:.1f} s with five "
             f"photos, {refine4_s:.1f} s with four; Cycles renders {render_s:.1f} s in all.\n"
             f"Picture: `docs/refine_left_out.png`, full-resolution crops of the cheek and eye (left to right: the "
             f"left-out photo, predicted on the perturbed fit, on the refined head, on the true head; below, "
             f"each prediction's absolute error x4).\n")
    body += f"\nLoad average while this ran: {_load()} (2 cores shared).\n"
    import shutil

    shutil.rmtree(work, ignore_errors=True)
    return body


def _save_picture(work, preds, photo, mask, quick):
    """Full-resolution crops of the face's centre: top, the left-out photo and the three
    predictions (perturbed fit, refined, true geometry); bottom, each prediction's absolute
    error against the photo, x4."""
    if quick:
        return
    from core.colour import linear_to_srgb
    from core.imageio import encode_png

    rows, cols = np.nonzero(mask)
    r, c = int(np.median(rows)), int(np.median(cols))
    h, w = 240, 320
    r0, c0 = max(r - h // 2, 0), max(c - w // 2, 0)
    window = (slice(r0, r0 + h), slice(c0, c0 + w))
    shown = mask[window][..., None]
    target = linear_to_srgb(photo[window])
    top = [target] + [np.where(shown, linear_to_srgb(preds[n][0][window]), 0) for n in ("perturbed", "refined", "true")]
    bottom = [np.zeros_like(target)] + [np.where(shown, np.clip(4 * np.abs(t - target), 0, 1), 0) for t in top[1:]]
    picture = np.concatenate([np.concatenate(top, axis=1), np.concatenate(bottom, axis=1)], axis=0)
    # encode_png(srgb=False) writes the values as they are: they are sRGB already.
    (REPO / "docs" / "refine_left_out.png").write_bytes(encode_png(picture.astype(np.float32), srgb=False))


def _load():
    try:
        return open("/proc/loadavg").read().split()[0]
    except OSError:
        return "unknown"
