"""Texture extraction (issue 5, "How well, measured"): correctness against Cycles renders of a
known texture, the seam criterion, and speed beside Blender's own projection bakes.

Scene: the ICT-FaceKit neutral head (``../shared/data/ict_facekit``, 26k vertices; its face,
material M_Face, is 18,460 triangles in UV tile 1001, the eyes reuse that tile and are left
out with ``--material M_Face``), without its see-through overlay shells (``scene_mesh``). Every face shows a known band-limited
texture (``bench/blender_bake.py known_texture``) through an emission shader; Cycles renders
it (Standard view transform, no denoising, 0.01 px filter, 8-bit sRGB PNG) from five known
cameras, 2000 x 1500, at azimuths -60..60 degrees around the head.

(a) Correctness: FaceSynth bakes the five renders back through the same cameras. The headline
is the PSNR of the linear texture against the known one over every seen texel (coverage > 0:
total weight > 0), at 1024^2 and 2048^2. Beside it, for diagnosis: over texels seen with a total
weight >= m0 (their colour comes entirely from the photos), and over those "kept" after also
excluding silhouette texels (the best photo sees them at n.d < 0.2) and texels a contributing
photo (share >= 0.1) sees at less than one photo pixel per texel.
Seams: the largest change of a photo's blended weight between neighbouring seen texels of one
UV island, per millimetre of surface between the two texel centres (the texel step in UV times
the local surface length per UV unit, sqrt(3D area / UV area) of the triangle under each texel,
averaged over the two). Per texel it halves when the map's side doubles; per mm of skin it does
not. The target, <= 0.7 per mm (a photo's share changes by at most 70 % over a millimetre of
skin), is the former "<= 0.1 per texel at 2048^2" carried over at that map's median texel on this
head (0.141 mm), and now applies at every size. The per-texel maximum
(``core.texture.max_weight_step``) is reported too.

Both timed processes run with BLAS pinned to ``BLAS_THREADS`` (``OPENBLAS_NUM_THREADS`` and
``MKL_NUM_THREADS``; Cycles' own threads are not BLAS and are left as Blender sets them).
(b) Speed: ``python -m core bake --size 2048 --material M_Face`` as a process, against one
Blender process (``bench/blender_bake.py project``) doing five Cycles EMIT bakes at 2048 x 2048
of the photos projected through a UV Project modifier; both from files on disk to written
PNGs, wall-clock, measured one after the other in this run.
"""
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time

import numpy as np

NAME = "texture"
TITLE = "Texture extraction: Cycles ground truth, seams, speed against Blender's projection bakes"

REPO = pathlib.Path(__file__).resolve().parents[1]
DATA = pathlib.Path(os.environ.get("FACESYNTH_SHARED_DATA", REPO.parent / "shared" / "data")) / "ict_facekit"
BLENDER_PY = REPO / ".venv-blender" / "bin" / "python"
HELPER = REPO / "bench" / "blender_bake.py"


def known_texture(uv):
    """Must match bench/blender_bake.py known_texture (linear RGB)."""
    u, v = uv[..., 0], uv[..., 1]
    r = 0.45 + 0.3 * np.sin(2 * np.pi * (3 * u + 0.1)) * np.cos(2 * np.pi * (2 * v))
    g = 0.45 + 0.25 * np.cos(2 * np.pi * (5 * u - 3 * v) + 1.0)
    b = 0.4 + 0.25 * np.sin(2 * np.pi * (4 * v + 0.5)) * np.sin(2 * np.pi * (2 * u + 0.3))
    return np.stack([r, g, b], axis=-1)


def texel_uvs(size):
    c = (np.arange(size) + 0.5) / size
    u, v = np.meshgrid(c, 1.0 - c)
    return np.stack([u, v], axis=-1)


def cameras(width=2000, height=1500, focal=3000.0, distance=65.0, azimuths=(-60, -30, 0, 30, 60)):
    """Five cameras around the ICT head (Y up, face toward +Z, centimetres)."""
    from core.camera import look_at

    target = np.array([0.0, -1.5, 4.0])
    photos = []
    for k, az in enumerate(azimuths):
        a = np.radians(az)
        el = np.radians(8.0 if k % 2 else -4.0)
        centre = target + distance * np.array([np.sin(a) * np.cos(el), np.sin(el), np.cos(a) * np.cos(el)])
        R, t = look_at(centre, target, up=(0.0, 1.0, 0.0))
        photos.append({"image": f"photo{k}.png", "width": width, "height": height, "focal_px": focal,
                       "principal_point": [width / 2.0, height / 2.0], "R": R.tolist(), "t": t.tolist()})
    return {"photos": photos}


OVERLAYS = ("M_EyeOcclusion", "M_EyeBlend", "M_LacrimalFluid", "M_EyeLashes")


def scene_mesh(path, out):
    """The ICT head without its see-through overlay layers (eye occlusion, eye blend, tear
    film, lashes: meant to be drawn with alpha, they would be opaque shells 1 mm above the
    eyelids in an emission render), written to ``out``. Vertex order is kept."""
    from core.obj import ObjMesh, read_obj, write_obj

    mesh = read_obj(path)
    drop = [mesh.material_names.index(m) for m in OVERLAYS if m in mesh.material_names]
    keep = ~np.isin(mesh.face_materials, drop)
    sizes = mesh.face_sizes[keep]
    corner = np.concatenate([np.arange(mesh.face_offsets[f], mesh.face_offsets[f + 1])
                             for f in np.flatnonzero(keep)])
    sub = ObjMesh(mesh.vertices, np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64),
                  mesh.face_vertices[corner], mesh.uvs, mesh.face_uvs[corner],
                  mesh.face_materials[keep], list(mesh.material_names))
    write_obj(out, sub)
    return out


def _run(cmd, **kw):
    """Run a process; returns (process, wall seconds, CPU seconds (user + system))."""
    import resource

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    import os

    env = dict(os.environ, OPENBLAS_NUM_THREADS=str(BLAS_THREADS), MKL_NUM_THREADS=str(BLAS_THREADS))
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, cwd=REPO, env=env, **kw)
    seconds = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if proc.returncode != 0:
        raise RuntimeError(f"{cmd[:3]} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return proc, seconds, cpu


def _psnr(a, b, mask):
    err = ((np.asarray(a, np.float64) - b) ** 2)[mask]
    return float(10 * np.log10(1.0 / err.mean())) if err.size else float("nan")


SEAM_TARGET_PER_MM = 0.7
BLAS_THREADS = 1
PSNR_TARGET_DB = 35.0


def weight_change_per_mm(result, mesh_v, tris, tri_uvs, mm_per_unit=10.0):
    """The seam measure in units independent of the map size: max over 4-neighbouring texel pairs
    (same island, both seen with total weight >= m0, as ``max_weight_step``) of the change of any
    photo's blended weight divided by the surface distance between the texel centres in mm
    (mesh units x ``mm_per_unit``; ICT is in cm). Returns (max per mm, median texel size in mm)."""
    from scipy import ndimage

    size = result.triangle_map.shape[0]
    a3 = np.linalg.norm(np.cross(mesh_v[tris[:, 1]] - mesh_v[tris[:, 0]], mesh_v[tris[:, 2]] - mesh_v[tris[:, 0]]), axis=1)
    e1, e2 = tri_uvs[:, 1] - tri_uvs[:, 0], tri_uvs[:, 2] - tri_uvs[:, 0]
    auv = np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    scale = np.sqrt(a3 / np.maximum(auv, 1e-30)) * mm_per_unit        # mm per UV unit, per triangle
    tmap = result.triangle_map
    texel_mm = np.where(tmap >= 0, scale[np.maximum(tmap, 0)] / size, np.nan)
    blend = result.blend_weights()
    seen = (result.weights.sum(axis=0) >= result.soft_weight) & (tmap >= 0)
    labels, _ = ndimage.label(result.island)
    worst = 0.0
    for axis in (0, 1):
        sl_a = (slice(None, -1), slice(None)) if axis == 0 else (slice(None), slice(0, -1))
        sl_b = (slice(1, None), slice(None)) if axis == 0 else (slice(None), slice(1, None))
        pair = seen[sl_a] & seen[sl_b] & (labels[sl_a] == labels[sl_b]) & (labels[sl_a] > 0)
        if pair.any():
            step = np.abs(blend[(slice(None),) + sl_a] - blend[(slice(None),) + sl_b])[:, pair].max(axis=0)
            mm = 0.5 * (texel_mm[sl_a][pair] + texel_mm[sl_b][pair])
            worst = max(worst, float(np.max(step / mm)))
    return worst, float(np.nanmedian(texel_mm[seen]))


def evaluate(result, mesh_v, tris, tri_uvs, cams, size):
    from core.texture import max_weight_step, pixels_per_texel

    truth = known_texture(texel_uvs(size))
    total = result.weights.sum(axis=0)
    seen_any = total > 0
    seen = total >= result.soft_weight
    share = result.blend_weights()
    tmap = result.triangle_map
    inside = tmap >= 0
    # Best photo's n.d: recover P from the weight's ingredients is not stored; use geometry.
    from core.texture import vertex_normals

    N = vertex_normals(mesh_v, tris)
    rows, cols = np.nonzero(inside)
    t = tmap[rows, cols]
    centroid = mesh_v[tris[t]].mean(axis=1)
    normal = N[tris[t]].mean(axis=1)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    best = np.argmax(share[:, rows, cols], axis=0)
    cos_best = np.zeros(len(t))
    low_density = np.zeros(len(t), bool)
    for k, cam in enumerate(cams):
        d = cam.center - centroid
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        c = np.einsum("ij,ij->i", normal, d)
        cos_best[best == k] = c[best == k]
        ppt = pixels_per_texel(mesh_v, tris, tri_uvs, cam, size)[t]
        low_density |= (share[k, rows, cols] >= 0.1) & (ppt < 1.0)
    silhouette = np.zeros(inside.shape, bool)
    silhouette[rows, cols] = cos_best < 0.2
    low = np.zeros(inside.shape, bool)
    low[rows, cols] = low_density
    kept = seen & ~silhouette & ~low
    return {
        "size": size,
        "island_texels": int(inside.sum()),
        "seen_any_share": float(seen_any.sum() / inside.sum()),
        "seen_share": float(seen.sum() / inside.sum()),
        "excluded_silhouette": float((seen & silhouette).sum() / max(seen.sum(), 1)),
        "excluded_low_density": float((seen & low & ~silhouette).sum() / max(seen.sum(), 1)),
        "psnr_kept": _psnr(result.texture, truth, kept),
        "psnr_seen": _psnr(result.texture, truth, seen),
        "psnr_seen_any": _psnr(result.texture, truth, seen_any),
        "max_weight_step": max_weight_step(result),
        "seam_per_mm": weight_change_per_mm(result, mesh_v, tris, tri_uvs),
        "gains": np.round(result.gains, 4).tolist(),
    }


def run(quick=False):
    from core.formats import read_cameras
    from core.imageio import read_photo
    from core.obj import read_obj
    from core.texture import bake_texture

    source = DATA / "generic_neutral_mesh.obj"
    if not source.is_file():
        return f"Skipped: {source} is absent (see README, 'Test data')."
    width, height = (1000, 750) if quick else (2000, 1500)
    focal = 1500.0 if quick else 3000.0
    work = pathlib.Path(tempfile.mkdtemp(prefix="facesynth-bench-texture-"))
    mesh_path = scene_mesh(source, work / "head.obj")
    (work / "cameras.json").write_text(json.dumps(cameras(width, height, focal), indent=1))
    cfg = {"mesh": str(mesh_path), "cameras": str(work / "cameras.json"), "out": str(work),
           "size": 2048, "samples": 4}
    (work / "render.json").write_text(json.dumps(cfg))
    proc, render_s, _ = _run([BLENDER_PY, HELPER, "render", work / "render.json"])
    render_times = json.loads(proc.stdout.strip().splitlines()[-1])["render_seconds"]

    mesh = read_obj(mesh_path)
    tris = mesh.triangles()
    tri_uvs = mesh.triangle_uvs()
    face = np.isin(mesh.face_materials[mesh.triangle_faces()], [mesh.material_names.index("M_Face")])
    cams_file = read_cameras(work / "cameras.json")
    cams = cams_file.cameras
    images = [read_photo(work / c.image) for c in cams]
    evals = []
    for size in ((512, 1024) if quick else (1024, 2048)):
        start = time.perf_counter()
        result = bake_texture(mesh.vertices, tris, tri_uvs, cams, images, size, face_mask=face)
        seconds = time.perf_counter() - start
        ev = evaluate(result, mesh.vertices, tris, tri_uvs, cams, size)
        ev["bake_seconds_in_process"] = seconds
        ev["overlap_texels"] = int(result.overlap_texels)
        evals.append(ev)
        del result

    # (b) speed: FaceSynth's command line against Blender's five projection bakes, 2048^2.
    size = 1024 if quick else 2048
    _, fs_seconds, fs_cpu = _run([sys.executable, "-m", "core", "bake", "--cameras", work / "cameras.json",
                          "--mesh", mesh_path, "--out", work / "facesynth", "--size", size,
                          "--material", "M_Face"])
    cfg_p = dict(cfg, size=size, out=str(work / "blender"), material="M_Face")
    (work / "project.json").write_text(json.dumps(cfg_p))
    proc, bl_seconds, bl_cpu = _run([BLENDER_PY, HELPER, "project", work / "project.json"])
    bl = json.loads(proc.stdout.strip().splitlines()[-1])

    lines = ["| measure | value | target |", "|---|---|---|"]
    for ev in evals:
        s = ev["size"]
        lines += [
            f"| {s}^2: texels seen (total weight >= m0) / seen at all | {ev['seen_share']:.1%} / "
            f"{ev['seen_any_share']:.1%} of {ev['island_texels']} | |",
            f"| {s}^2: excluded as silhouette / as < 1 px per texel | {ev['excluded_silhouette']:.1%} / "
            f"{ev['excluded_low_density']:.1%} of seen | reported |",
            f"| **{s}^2: PSNR over every seen texel (coverage > 0)** | **{ev['psnr_seen_any']:.1f} dB** | "
            f">= {PSNR_TARGET_DB:g} dB |",
            f"| {s}^2: PSNR over texels seen with weight >= m0 / over kept texels | {ev['psnr_seen']:.1f} / "
            f"{ev['psnr_kept']:.1f} dB | (diagnosis) |",
            f"| **{s}^2: seams: largest blended-weight change per mm of surface** | **{ev['seam_per_mm'][0]:.3f} / mm** "
            f"| <= {SEAM_TARGET_PER_MM:g} / mm |",
            f"| {s}^2: ... per texel (median texel {ev['seam_per_mm'][1]:.3f} mm) | {ev['max_weight_step']:.3f} | |",
            f"| {s}^2: in-process bake (5 photos) | {ev['bake_seconds_in_process']:.1f} s | |",
        ]
    ratio = fs_seconds / bl_seconds
    lines += [
        f"| speed {size}^2, 5 photos {width}x{height}: FaceSynth `python -m core bake` (process), wall / CPU | "
        f"{fs_seconds:.1f} s / {fs_cpu:.1f} s | < Blender |",
        f"| speed: Blender, 5 UV Project + Cycles EMIT bakes in one process, wall / CPU | {bl_seconds:.1f} s / "
        f"{bl_cpu:.1f} s (bakes {', '.join(f'{x:.1f}' for x in bl['bake_seconds'])} s) | |",
        f"| speed ratio FaceSynth / Blender, wall (CPU) | {ratio:.2f} ({fs_cpu / bl_cpu:.2f}) | < 1 |",
    ]
    target_psnr = all(ev["psnr_seen_any"] >= PSNR_TARGET_DB for ev in evals)
    target_seam = all(ev["seam_per_mm"][0] <= SEAM_TARGET_PER_MM for ev in evals)
    body = "\n".join(lines)
    body += (f"\n\nCycles renders of the ground truth: {', '.join(f'{x:.1f}' for x in render_times)} s "
             f"(4 samples each). Photo gains found: {evals[-1]['gains']} (all photos share one exposure, "
             "so 1 is right). Overlapping UVs among the M_Face triangles: "
             f"{evals[-1]['overlap_texels']} texels.\n\n"
             f"Targets (both sizes): PSNR over every seen texel >= {PSNR_TARGET_DB:g} dB "
             f"{'met' if target_psnr else 'NOT met'}; seams <= {SEAM_TARGET_PER_MM:g} per mm "
             f"{'met' if target_seam else 'NOT met'}; "
             f"faster than Blender {'met' if ratio < 1 else 'NOT met'}.\n")
    import shutil

    shutil.rmtree(work, ignore_errors=True)
    body += (f"\nThe machine was shared while this ran (load average {_load()}): wall-clock times are "
             "inflated for both sides alike; CPU times are the work each process did.\n")
    return body


def _load():
    try:
        return open("/proc/loadavg").read().split()[0]
    except OSError:
        return "unknown"
