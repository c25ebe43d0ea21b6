"""A left-out photo predicted from the others (issue 15, "Measured"): bake from all photos but
one, render the head with that texture through the left-out photo's camera, PSNR over the face;
the photo-selecting bake (``blend="select"``, the default) against the weighted mean
(``blend="mean"``, the bake before issue 15), with exact and with misregistered geometry.

Scene: the ICT-FaceKit neutral head without its overlay shells (``bench/texture.py
scene_mesh``), centimetres, with a known texture with sharp detail: the band-limited texture
of ``bench/texture.py`` plus dark sharp-edged spots (radius 0.0035 in UV, about 3 photo pixels,
on a jittered 1/40 lattice) and thin dark lines (u = const every 1/24), so that double copies
show. Five photos 1000 x 750 (focal 1500 px) at azimuths -60..60 degrees, rendered here by a
vectorised z-buffer rasteriser (nearest triangle per pixel, perspective-correct UVs, the
texture evaluated analytically at each of 2 x 2 subpixels and averaged in linear light),
stored as 8-bit sRGB.

"Fitted" geometry: exact, or misregistered: every vertex moved by a smooth displacement field
(three sinusoids of 6-12 cm wavelength per axis) of 3 pixels' worth (0.13 cm rms at 65 cm and
1500 px focal), standing for a fit a few pixels off. The bake and the prediction both use the
fitted mesh and the true cameras; the left-out photo is the exact render.

Prediction: the fitted mesh rendered through the left-out camera with the baked 1024^2 texture
(bilinear). PSNR (sRGB, [0, 1]) over the face: pixels where both the photo and the prediction
show the M_Face material, 2 px away from its boundary. Left out in turn: the photos at -30, 0
and +30 degrees (the outer ones would be extrapolations). Pictures: ``docs/leave_one_out.png``.
"""
import os
import pathlib
import tempfile
import time

import numpy as np

NAME = "leave_one_out"
TITLE = "Left-out photo predicted from the others (issue 15): selection vs weighted mean, exact and misregistered"

REPO = pathlib.Path(__file__).resolve().parents[1]
SHARED = pathlib.Path(os.environ.get("FACESYNTH_SHARED_DATA", REPO.parent / "shared" / "data"))
PICTURE = REPO / "docs" / "leave_one_out.png"
MISREGISTRATION_PX = 3.0


def detailed_texture(uv):
    """Linear RGB: bench/texture.py's known texture with sharp dark spots and lines."""
    from bench.texture import known_texture

    base = known_texture(uv)
    u, v = uv[..., 0], uv[..., 1]
    pitch = 1.0 / 40.0
    iu, iv = np.floor(u / pitch), np.floor(v / pitch)
    # Jittered spot centres from a hash of the lattice cell (deterministic).
    h = np.sin(iu * 12.9898 + iv * 78.233) * 43758.5453
    jitter_u = (h - np.floor(h)) - 0.5
    h2 = np.sin(iu * 39.3468 + iv * 11.135) * 24634.6345
    jitter_v = (h2 - np.floor(h2)) - 0.5
    cu = (iu + 0.5 + 0.5 * jitter_u) * pitch
    cv = (iv + 0.5 + 0.5 * jitter_v) * pitch
    spot = (u - cu) ** 2 + (v - cv) ** 2 < 0.0035 ** 2
    line = np.abs(((u * 24.0) % 1.0) - 0.5) > 0.5 - 0.04
    dark = spot | line
    return np.where(dark[..., None], base * 0.25, base)


#: The last few rasterisations (``rasterise``): the held-back check renders the fitted and the
#: refined head through the left-out photo's camera about 25 times, 4.8 s each on a
#: 12-megapixel photo (0.4 GB kept each there).
_RASTERS = {}
_RASTERS_KEPT = 3


def rasterise(V, T, cam, supersample=1):
    """``core.raster.rasterise_view`` (kept under this name for the benchmarks), remembered for
    the same mesh, camera and supersampling (read-only arrays: callers must not write them)."""
    import hashlib

    from core.raster import rasterise_view

    V, T = np.ascontiguousarray(V), np.ascontiguousarray(T)
    digest = hashlib.sha1()
    for part in (V, T, cam.R, cam.t, cam.principal_point, cam.focal_px, cam.width, cam.height, supersample):
        array = np.ascontiguousarray(np.asarray(part))
        digest.update(str((array.dtype, array.shape)).encode())
        digest.update(array.tobytes())
    key = digest.hexdigest()
    raster = _RASTERS.pop(key, None)  # (put back last: the least recently used goes first)
    if raster is None:
        raster = rasterise_view(V, T, cam, supersample)
        for array in raster:
            array.setflags(write=False)
        while len(_RASTERS) >= _RASTERS_KEPT:
            _RASTERS.pop(next(iter(_RASTERS)))
    _RASTERS[key] = raster
    return raster


def render_texture_fn(V, T, tri_uvs, cam, texture, supersample=2):
    """Photo (H, W, 3) linear of the mesh with an analytic texture, 2 x 2 supersampled; and the
    (H, W) triangle id of the central sample."""
    tid, bary = rasterise(V, T, cam, supersample)
    hit = tid >= 0
    uv = np.einsum("nk,nkc->nc", bary[hit], tri_uvs[tid[hit]])
    img = np.zeros(tid.shape + (3,))
    img[hit] = texture(uv)
    s = supersample
    H, W = cam.height, cam.width
    img = img.reshape(H, s, W, s, 3).mean(axis=(1, 3))
    return img, tid[s // 2::s, s // 2::s]


def render_texture_map(V, T, tri_uvs, cam, texture_map):
    """The mesh with a baked texture map (bilinear) through ``cam``: (H, W, 3) linear, tri ids."""
    from core.raster import sample_bilinear

    tid, bary = rasterise(V, T, cam, 1)
    hit = tid >= 0
    uv = np.einsum("nk,nkc->nc", bary[hit], tri_uvs[tid[hit]])
    S = texture_map.shape[0]
    img = np.zeros(tid.shape + (3,), dtype=np.float32)
    img[hit] = sample_bilinear(texture_map, uv[:, 0] * S, (1.0 - uv[:, 1]) * S)
    return img, tid


def render_view_dependent(V, T, tri_uvs, cam, result, cells):
    """The mesh with the view-dependent material through ``cam``: (H, W, 3) linear, tri ids.

    What the add-on's material shows (``core.view_dependent.view_blend``, its numpy reference):
    per pixel the direction d from the surface point toward ``cam``'s centre, each photo's own
    texture C^k and weight m^k of ``result`` (``bake_texture(per_view=True)``), sampled
    bilinearly at the pixel's UV as an Image Texture node does, blended by the view
    similarity V^k(d) of ``cells`` (``view_cells`` of the photos the bake used), faint weights
    fading into ``result.texture``."""
    from core.raster import sample_bilinear
    from core.view_dependent import view_blend

    tid, bary = rasterise(V, T, cam, 1)
    hit = tid >= 0
    uv = np.einsum("nk,nkc->nc", bary[hit], tri_uvs[tid[hit]])
    P = np.einsum("nk,nkc->nc", bary[hit], V[T[tid[hit]]])
    S = result.texture.shape[0]
    x, y = uv[:, 0] * S, (1.0 - uv[:, 1]) * S
    colours = np.stack([sample_bilinear(t, x, y) for t in result.per_view_textures])
    weights = np.stack([sample_bilinear(np.asarray(w, np.float32), x, y) for w in result.weights])
    img = np.zeros(tid.shape + (3,), dtype=np.float32)
    img[hit] = view_blend(cam.center - P, colours, weights, sample_bilinear(result.texture, x, y), cells,
                          soft_weight=result.soft_weight)
    return img, tid


def displaced(V, pixels=MISREGISTRATION_PX, distance=65.0, focal=1500.0, seed=3):
    """V moved by a smooth displacement field of ``pixels`` worth (rms), deterministic."""
    rng = np.random.default_rng(seed)
    d = np.zeros_like(V)
    for axis in range(3):
        for _ in range(3):
            direction = rng.normal(size=3)
            direction /= np.linalg.norm(direction)
            wavelength = rng.uniform(6.0, 12.0)
            d[:, axis] += np.sin(2 * np.pi * V @ direction / wavelength + rng.uniform(0, 2 * np.pi))
    d *= pixels * distance / focal / np.sqrt(np.mean(np.sum(d * d, axis=1)))
    return V + d


def _psnr(a, b, mask):
    err = ((np.asarray(a, np.float64) - np.asarray(b, np.float64)) ** 2)[mask]
    return float(10 * np.log10(1.0 / err.mean()))


def run(quick=False):
    from scipy import ndimage
    from threadpoolctl import threadpool_limits

    from bench import texture as tb
    from core.colour import linear_to_srgb, srgb8_to_linear
    from core.formats import parse_cameras
    from core.obj import read_obj
    from core.texture import bake_texture

    source = SHARED / "ict_facekit" / "generic_neutral_mesh.obj"
    if not source.is_file():
        return f"Skipped: {source} is absent (see README, 'Test data')."
    work = pathlib.Path(tempfile.mkdtemp(prefix="facesynth-bench-loo-"))
    mesh = read_obj(tb.scene_mesh(source, work / "head.obj"))
    V = mesh.vertices
    T = mesh.triangles()
    tri_uvs = mesh.triangle_uvs()
    face_mat = mesh.material_names.index("M_Face")
    face = mesh.face_materials[mesh.triangle_faces()] == face_mat
    cams = parse_cameras(tb.cameras(1000, 750, 1500.0)).cameras
    start = time.perf_counter()
    photos, photo_tid = [], []
    for cam in cams:
        img, tid = render_texture_fn(V, T, tri_uvs, cam, detailed_texture)
        # 8-bit sRGB, as photos are stored.
        photos.append(srgb8_to_linear(np.round(linear_to_srgb(img) * 255).astype(np.uint8)))
        photo_tid.append(tid)
    render_seconds = time.perf_counter() - start
    size = 512 if quick else 1024
    left_out = (1, 2, 3)
    geometries = {"exact": V, f"misregistered {MISREGISTRATION_PX:.0f} px": displaced(V)}
    rows, crops = [], {}
    with threadpool_limits(limits=2):
        for gname, Vfit in geometries.items():
            for j in left_out:
                others = [k for k in range(len(cams)) if k != j]
                for blend in ("mean", "select"):
                    t0 = time.perf_counter()
                    result = bake_texture(Vfit, T, tri_uvs, [cams[k] for k in others],
                                          [photos[k] for k in others], size, face_mask=face, blend=blend)
                    bake_s = time.perf_counter() - t0
                    pred, tid = render_texture_map(Vfit, T, tri_uvs, cams[j], result.texture)
                    on_face = face[np.maximum(tid, 0)] & (tid >= 0) & face[np.maximum(photo_tid[j], 0)] & (photo_tid[j] >= 0)
                    on_face = ndimage.binary_erosion(on_face, iterations=2)
                    value = _psnr(linear_to_srgb(pred), linear_to_srgb(photos[j]), on_face)
                    rows.append((gname, j, blend, value, bake_s))
                    if j == 2:
                        crops[(gname, blend)] = linear_to_srgb(pred)
                    del result
    _picture(crops, linear_to_srgb(photos[2]), cams[2])
    import shutil

    shutil.rmtree(work, ignore_errors=True)
    lines = ["| geometry | left out (azimuth) | PSNR over the face, weighted mean | PSNR, selection (default) | difference |",
             "|---|---|---|---|---|"]
    azimuths = (-60, -30, 0, 30, 60)
    summary = []
    for gname in geometries:
        diffs = []
        for j in left_out:
            m = next(r for r in rows if r[0] == gname and r[1] == j and r[2] == "mean")[3]
            s = next(r for r in rows if r[0] == gname and r[1] == j and r[2] == "select")[3]
            diffs.append(s - m)
            lines.append(f"| {gname} | photo {j} ({azimuths[j]:+d} deg) | {m:.2f} dB | {s:.2f} dB | {s - m:+.2f} dB |")
        summary.append(f"{gname}: median difference {np.median(diffs):+.2f} dB")
    body = "\n".join(lines)
    body += (f"\n\n{'; '.join(summary)}. Photos rendered in {render_seconds:.1f} s; bakes at {size}^2 from four "
             f"photos. Picture (`docs/leave_one_out.png`, the frontal photo left out): the photo, then the "
             f"prediction from the weighted mean and from the selection, exact geometry (top) and "
             f"misregistered (bottom).\n")
    return body


def _picture(crops, photo, cam, width=220, height=150):
    """docs/leave_one_out.png: rows exact / misregistered, columns photo / mean / select, a
    crop around the eyes of the frontal view (8-bit sRGB)."""
    from core.imageio import encode_png

    cx, cy = int(cam.width * 0.5), int(cam.height * 0.42)
    x0, y0 = cx - width // 2, cy - height // 2
    tiles = []
    for gname in sorted({g for g, _ in crops}, key=lambda g: g != "exact"):
        row = [photo[y0:y0 + height, x0:x0 + width]]
        row += [crops[(gname, b)][y0:y0 + height, x0:x0 + width] for b in ("mean", "select")]
        tiles.append(np.concatenate([np.pad(r, ((2, 2), (2, 2), (0, 0)), constant_values=1.0) for r in row], axis=1))
    picture = np.concatenate(tiles, axis=0)
    PICTURE.parent.mkdir(exist_ok=True)
    PICTURE.write_bytes(encode_png(picture, srgb=False))  # already sRGB-encoded
