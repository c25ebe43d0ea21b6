"""A left-out REAL photo predicted from the others (issue 15, "Measured"): the default head fitted
to detected points on ``../shared/data/multiview_dev`` (3 photos, 224 x 224, front / left /
right), and for each photo k in turn: bake the texture from the others, render the head with
it through photo k's fitted camera, PSNR over the face against photo k.

Any folder of N >= 3 photos of one person can be scored the same way (the maintainers' held-back
photos): ``python -m bench leave_one_out_real --photos DIR [--points points.json] [--picture
P.png]``; without ``--points`` the points are detected (``.venv-detect``, or the Python named by
``FACESYNTH_DETECT_PYTHON``). The points file's ``image`` entries are matched by file name to
the photos of DIR. Such runs are printed, not recorded in docs/benchmarks.md.

Pipeline, as an artist runs it: ``python -m core detect`` (MediaPipe, in ``.venv-detect``) on
the folder, ``python -m core fit --points points.json`` (the default head, all the photos:
the cameras, photo k's included, come from the fit; the issue's protocol "fit on all, bake from
the rest"), then ``python -m core align`` (``core.camera_align``: each camera moved until the
head, textured from the other photos, agrees with its photo; every photo takes part, as in the fit,
so photo k's colours move the cameras, never the texture of its own prediction; ``--no-align``
skips it). Then, in process, for each left-out photo k:

- before: ``core.texture.bake_texture(..., blend="mean")`` from the other photos (the
  weighted mean of Pighin et al. 1998, the bake before issue 15);
- after: the same with ``blend="select"`` (the default of ``python -m core bake``: one photo per
  region, blended only at the seams, colour levelled to the most frontal photo by one gain per
  channel);
- after, local levelling: the same with ``levelling="local"`` (``core.seam_levelling``: a
  smooth gain field per photo against the reference as well);
- after + refine: ``core.refine.refine_surface`` with the other photos only (the features'
  vertices fixed, as ``python -m core refine --landmarks``), its smoothness chosen from those
  photos (``core.refine_smoothness.choose_smoothness``, as ``refine --smoothness auto``: the
  value under which each of them is best predicted from the rest; with fewer than three, 0.5),
  then the select bake on the refined head, rendered as the refined head;
- view-dependent: what the add-on's view-dependent material shows from photo k's camera
  (``bake`` with "View-dependent" on; Pighin et al. 1998, section 4.2): the after bake's
  per-photo textures and weight maps (``per_view=True``), blended per pixel by the view
  similarity V^k of the direction toward camera k (``core.view_dependent.view_blend``, the
  material's numpy reference; ``bench.leave_one_out.render_view_dependent``), fading into the
  after texture where the bracketing photos' weights are faint. Not a static texture: the
  paper's way to show a new view;
- view-dependent + refine: the same on the refined head's bake.

Texture 512^2 (the photos are 224 px: a face is ~150 px wide, so 512^2 is finer than the photos;
all triangles baked, as ``bake`` does without ``--material``). Prediction: the head rendered
through photo k's camera by ``bench/leave_one_out.py``'s z-buffer rasteriser (nearest triangle
per pixel, perspective-correct UVs, bilinear texture).

Face region: pixels the rendered fitted head covers that are also inside the convex hull of the
points detected (or clicked) on photo k, eroded by 1 px (so the silhouette and the hair are
out; the same pixels for every variant of one view, and the same pixels of the prediction and
of the photo). PSNR in sRGB in [0, 1].

Where the dB go (the breakdown table; oracles use photo k and are not predictions):

- share of the squared error in regions of the face region: a 5 px band along its boundary
  (silhouette and hull), discs of 6 px around the points of the eyes, brows, mouth and nose
  (by feature name), the rest (skin);
- share of the squared error left after a Gaussian low-pass (sigma 2 px) of the error image
  (normalised over the region): how much is broad (shading, colour) and not edges;
- oracle choice / blend: per pixel, the other photo whose own colours (reprojected through the
  fitted head, global gains applied) are closest to photo k, or the best convex combination of
  the two closest: the ceiling of ANY labelling or blend of these photos with this geometry
  and these gains (no texture made by choosing or mixing the other photos' pixels does better);
- oracle global gain: the prediction times the per-channel least-squares gain to photo k
  (linear light): exposure and white balance;
- oracle gain field: the prediction times a smooth gain field G_8 * photo / G_8 * prediction
  (normalised Gaussians of sigma 8 px over the region, per channel, linear light): any
  low-frequency colour or shading correction;
- oracle shift: per pixel the least error over integer shifts of the prediction of up to 2 px,
  in 9 x 9 blocks: how much a perfect local re-registration could give;
- co-located light (not an oracle: uses only the other photos and photo k's camera): the
  photos de-shaded by max(cos, 0.15)^gamma (cos between the fitted surface's normal and the
  direction to the photo's camera), the texture baked from those and re-shaded for photo k's
  camera at render time; gamma fitted from the other photos' overlaps (log luminance ratio
  against log cos ratio over face texels). A static texture cannot do this; it measures how
  much of the error is shading that moves with the camera (a light at the camera, or a head
  turning under a fixed light);
- photo k in the bake (the selection from all photos); all photos, plain mean
  (``blend="mean", strictness=0, equalise=False``: every photo seeing a texel weighted alike,
  about the least-squares static texture for all the photos at once, photo k included); photo
  k alone baked and re-rendered (the resampling floor).

The pixel distances above are for a face the size of multiview_dev's (about 15,000 face pixels);
on larger photos they, and the texture's side (512 here; powers of two up to 2048), scale by
sqrt(face pixels / 15,000). So that photos of many megapixels are scored in minutes rather than
hours, the oracle shift then tries only shifts that are multiples of round(scale / 2) px (every
shift below a scale of 3, about 9 x 9 of them above) and Gaussians wider than 24 px are taken on
block averages (``smooth``). On 12-megapixel photos (a scale of 10.2) one view's oracle shift
would take about 32 minutes with every shift (1,681 of them, 1.15 s each), 17 s with the bounded
grid. So that they fit in memory, a photo larger than 1024 px a side is compared on the face's
box only (``working_box``: the same figures), the oracle choice on the face's pixels only, and
the picture's tiles are averaged down to 1024 px a side and kept only when a picture is written.

Picture ``docs/leave_one_out_real.png``: per left-out view, photo | before | after | ... | the
error of after over the face region.
"""
import json
import os
import pathlib
import shutil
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
PICTURE = REPO / "docs" / "leave_one_out_real.png"
BREAKDOWN_PICTURE = REPO / "docs" / "leave_one_out_real_breakdown.png"
SIZE = 512
#: Face pixels of a reference face (multiview_dev's, about 15,000 at 224 px): on larger photos the
#: breakdown's pixel distances and the texture size scale by sqrt(face pixels / this).
REFERENCE_FACE_PIXELS = 15000.0
TARGET_MEDIAN_DB, TARGET_MIN_DB = 25.0, 20.0
#: Up in the fit's frame (the default head's, Z up: FORMATS.md), for the view-dependent cells.
FIT_UP = (0.0, 0.0, 1.0)
#: Feature-name prefixes of the breakdown's regions (core/data/features.json's names).
REGIONS = (("eyes", ("eye_",)), ("brows", ("brow_",)),
           ("mouth", ("mouth_", "upper_lip", "lower_lip", "inner_")),
           ("nose", ("nose_", "alar", "subnasale", "columella")))


def detect_python():
    """The Python of the detector's environment: FACESYNTH_DETECT_PYTHON, else .venv-detect's."""
    named = os.environ.get("FACESYNTH_DETECT_PYTHON")
    return pathlib.Path(named) if named else REPO / ".venv-detect" / "bin" / "python"


def _core(python, *args, cwd):
    proc = subprocess.run([str(python), "-m", "core", *map(str, args)], cwd=cwd, capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=str(REPO)))
    if proc.returncode == 2 and proc.stderr.strip():  # the command's own one-line message about the input
        from core.errors import InputError

        raise InputError(proc.stderr.strip().splitlines()[-1])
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


#: Gaussians wider than this (pixels) are taken on block averages (``smooth``).
WIDE_SIGMA = 24.0


def smooth(image, sigma):
    """A Gaussian of ``sigma`` pixels over the first two axes of ``image`` (ndimage's, its
    edges reflected).

    Up to ``WIDE_SIGMA`` directly; wider, on block averages of b = floor(sigma / 8) pixels (a
    box of variance (b^2 - 1) / 12) with the Gaussian that makes up the rest,
    sqrt(sigma^2 - (b^2 - 1) / 12) / b blocks, interpolated back bilinearly at the pixel
    centres (which widens it by about b^2 / 6 more, 0.1 % of sigma). The image is first
    mirrored by more than the Gaussian's reach on every side, as ndimage's ``reflect`` does,
    so the blocks' own edges are out of reach. A sigma of 86 pixels on a 12-megapixel photo
    (the breakdown's 8 px at about 10 times multiview_dev's face) took 32 s a call directly;
    what it keeps varies over dozens of pixels."""
    from scipy import ndimage

    image = np.asarray(image, np.float64)
    rest = (0,) * (image.ndim - 2)
    if sigma <= WIDE_SIGMA:
        return ndimage.gaussian_filter(image, (sigma, sigma) + rest)
    b = int(sigma // 8)
    H, W = image.shape[:2]
    pad = b * (int(np.ceil(4.0 * sigma / b)) + 2)  # beyond the Gaussian's reach (4 sigma)
    Hb, Wb = -(-(H + 2 * pad) // b), -(-(W + 2 * pad) // b)
    padded = np.pad(image, ((pad, Hb * b - H - pad), (pad, Wb * b - W - pad)) + ((0, 0),) * len(rest),
                    mode="symmetric")
    blocks = padded.reshape((Hb, b, Wb, b) + image.shape[2:]).mean(axis=(1, 3))
    s = float(np.sqrt(sigma ** 2 - (b ** 2 - 1) / 12.0)) / b
    blurred = ndimage.gaussian_filter(blocks, (s, s) + rest)
    # Pixel (y, x)'s centre in block coordinates (block i's centre is at (i + 0.5) b - 0.5).
    ys = (np.arange(H) + pad + 0.5) / b - 0.5
    xs = (np.arange(W) + pad + 0.5) / b - 0.5
    y0, x0 = np.floor(ys).astype(int), np.floor(xs).astype(int)
    fy = (ys - y0).reshape((H, 1) + (1,) * len(rest))
    fx = (xs - x0).reshape((1, W) + (1,) * len(rest))
    top = blurred[y0][:, x0] * (1 - fx) + blurred[y0][:, x0 + 1] * fx
    bottom = blurred[y0 + 1][:, x0] * (1 - fx) + blurred[y0 + 1][:, x0 + 1] * fx
    return top * (1 - fy) + bottom * fy


def masked_lowpass(image, mask, sigma):
    """G_sigma * (image mask) / G_sigma * mask, per channel (the region's own low-pass)."""
    w = smooth(mask.astype(np.float64), sigma)
    blurred = smooth(np.asarray(image, np.float64) * mask[..., None], sigma)
    return blurred / np.maximum(w, 1e-9)[..., None]


def oracle_shift_psnr(pred_s, photo_s, mask, radius=2, block=9, step=1):
    """PSNR when each pixel takes the integer shift (|dx|, |dy| <= radius, multiples of
    ``step``) of the prediction with the least mean squared error over the ``block`` x
    ``block`` window around it.

    Worked on the mask's bounding box and the windows around it, the shifted prediction read
    from the whole photo (wrapping round its edges, as ``np.roll`` did): the same numbers as
    on the whole photo. ``step`` > 1 bounds the shifts tried on large faces (the breakdown
    gives ``round(scale / 2)``: about 9 x 9)."""
    from scipy import ndimage

    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if not len(rows):
        return float("nan")
    margin = block // 2  # the windows round the mask's pixels (shifts read the whole photo)
    y0, y1 = max(rows[0] - margin, 0), min(rows[-1] + 1 + margin, mask.shape[0])
    x0, x1 = max(cols[0] - margin, 0), min(cols[-1] + 1 + margin, mask.shape[1])
    crop = (slice(y0, y1), slice(x0, x1))
    photo = np.asarray(photo_s[crop], np.float64)
    best = np.full(photo.shape[:2], np.inf)
    shifts = range(-(radius // step) * step, radius + 1, step)
    for dy in shifts:
        for dx in shifts:
            # The prediction shifted by (dy, dx) on the crop: np.roll of the whole photo's rows
            # and columns, as before, taken from the photo-sized array.
            ys = (np.arange(y0, y1) - dy) % mask.shape[0]
            xs = (np.arange(x0, x1) - dx) % mask.shape[1]
            shifted = np.asarray(pred_s[ys][:, xs], np.float64)
            err = ndimage.uniform_filter(((shifted - photo) ** 2).mean(axis=2), block)
            best = np.minimum(best, err)
    return float(10 * np.log10(1.0 / best[mask[crop]].mean()))


def oracle_selection_psnr(per_view, valid, fallback_s, photo_s, mask):
    """(choice, blend) PSNR of the best texture any selection or blend of the other photos'
    own colours could give at each pixel, photo k as the oracle: per pixel the other photo
    (its colours reprojected through the fitted head, gains applied) closest to photo k
    (choice), or the best convex combination of the two closest (blend); where no other photo
    sees the pixel, the prediction ``fallback_s``. Images (..., 3) with ``mask`` of their first
    axes: whole (H, W, 3) images, or the (N, 3) pixels of a region with an (N,) mask."""
    err = np.stack([np.where(v, ((c - photo_s) ** 2).mean(axis=-1), np.inf) for c, v in zip(per_view, valid)])
    fallback = ((fallback_s - photo_s) ** 2).mean(axis=-1)
    order = np.argsort(err, axis=0)
    best = np.take_along_axis(err, order[:1], axis=0)[0]
    choice = np.where(np.isfinite(best), best, fallback)
    blend = choice.copy()
    if len(per_view) >= 2:
        stack = np.stack(per_view)
        a = np.take_along_axis(stack, order[0][None, ..., None], axis=0)[0]
        b = np.take_along_axis(stack, order[1][None, ..., None], axis=0)[0]
        second = np.take_along_axis(err, order[1:2], axis=0)[0]
        d = b - a
        t = np.clip(((photo_s - a) * d).sum(axis=-1) / np.maximum((d * d).sum(axis=-1), 1e-12), 0.0, 1.0)
        mixed = ((a + t[..., None] * d - photo_s) ** 2).mean(axis=-1)
        blend = np.where(np.isfinite(second), mixed, choice)
    to_db = lambda e: float(10 * np.log10(1.0 / e[mask].mean()))
    return to_db(choice), to_db(blend)


#: Photos up to this many pixels on their longer side are compared whole (multiview_dev's 224,
#: the dry runs' 800: every figure recorded); larger ones on the face's box (``working_box``).
WHOLE_PHOTO_PX = 1024
#: The pictures' tiles are averaged down to at most this many pixels a side (``_tile``).
TILE_PX = 1024


def working_box(face, scale):
    """(rows, columns) slices of the photo the breakdown compares: the whole photo up to
    WHOLE_PHOTO_PX a side; larger, the face region's bounding box grown by m = 24 ``scale`` + 4
    pixels (clipped to the photo).

    The figures are then the whole photo's. Every filter over the region is normalised by the
    region's own (``masked_lowpass``): outside it both are zero, in the box or beyond it, and the
    box's mirrored edge puts the region's reflection 2 m away, beyond the widest Gaussian's reach
    (8 ``scale``, 4 sigma: 32 ``scale``; its blocks 2 ``scale`` more). The oracle shift reads the
    prediction 6 ``scale`` beyond the region. The box's corner sits on the wide Gaussians' block
    grid (multiples of their blocks, as on the whole photo). What differs: where the box meets
    the photo's edge, a shift wraps round the box rather than round the photo. On a 12-megapixel
    photo the box is about a third of the photo, and so is each of the dozens of full-size images
    of one left-out view (the per-photo renders, the oracles, the de-shaded photos), which took
    the process to 19.4 GB (8.4 GB with the box and the other changes of docs/benchmarks.md,
    "12-megapixel photos")."""
    H, W = face.shape
    if max(H, W) <= WHOLE_PHOTO_PX:
        return slice(0, H), slice(0, W)
    rows, cols = np.flatnonzero(face.any(axis=1)), np.flatnonzero(face.any(axis=0))
    if not len(rows):
        return slice(0, H), slice(0, W)
    m = int(np.ceil(24 * scale)) + 4
    # The corner on the block grid of both wide Gaussians (``smooth``'s b for 2 and 8 ``scale``).
    blocks = [max(1, int(sigma // 8)) if sigma > WIDE_SIGMA else 1 for sigma in (2.0 * scale, 8.0 * scale)]
    grid = int(np.lcm.reduce(blocks))
    start = lambda first: max(first - m, 0) // grid * grid
    return (slice(start(rows[0]), min(rows[-1] + 1 + m, H)), slice(start(cols[0]), min(cols[-1] + 1 + m, W)))


def points_in_box(named_points, box):
    """Feature name -> (x, y) in pixels of the box (``working_box``'s slices) rather than the photo."""
    return {name: (x - box[1].start, y - box[0].start) for name, (x, y) in named_points.items()}


def breakdown(V, T, tri_uvs, cameras, images, hulls, cosines, k, box, face, named_k, after, size, scale,
              keep_tiles=True):
    """The breakdown's entries of left-out view k (regions' shares, the oracles, the co-located
    light, the bakes with photo k) and its picture tiles (photo | after | relit | field | their
    errors; empty without ``keep_tiles``). ``box``: the part of photo k compared (``working_box``);
    ``face``, ``named_k`` (the points of photo k, in the box's pixels) and ``after`` (the
    prediction, linear) are cut to it. Its own function so that its images go when it returns."""
    from bench.leave_one_out import render_texture_map
    from core.colour import linear_to_srgb
    from core.texture import bake_texture

    cam, photo = cameras[k], images[k][box]
    photo_s = linear_to_srgb(photo).astype(np.float64)
    others = [j for j in range(len(cameras)) if j != k]
    ocams, oimgs = [cameras[j] for j in others], [images[j] for j in others]
    render = lambda *args: render_texture_map(*args)[0][box].copy()
    after = after.astype(np.float64)
    after_s = linear_to_srgb(after)
    row = {}
    err = ((after_s - photo_s) ** 2).mean(axis=2)
    total = err[face].sum()
    height, width = face.shape
    row["shares"] = {r: (float(m.sum() / face.sum()), float(err[m].sum() / total))
                     for r, m in region_masks(face, named_k, width, height, scale).items()}
    low = masked_lowpass(after_s - photo_s, face, 2.0 * scale)
    row["broad share"] = float(((low ** 2).mean(axis=2))[face].sum() / total)
    del err, low
    gain = channel_gain(after, photo, face)
    row["oracle gain"] = psnr(linear_to_srgb(np.clip(after * gain, 0, 1)), photo_s, face)
    field = (masked_lowpass(photo, face, 8.0 * scale)
             / np.maximum(masked_lowpass(after, face, 8.0 * scale), 1e-4))
    row["oracle field"] = psnr(linear_to_srgb(np.clip(after * field, 0, 1)), photo_s, face)
    field_s = linear_to_srgb(np.clip(after * field, 0, 1)) * face[..., None]
    del field
    row["oracle shift"] = oracle_shift_psnr(after_s, photo_s, face, radius=max(1, int(round(2 * scale))),
                                            block=2 * int(round(4 * scale)) + 1, step=max(1, int(round(scale / 2))))
    gamma = shading_exponent(V, T, tri_uvs, ocams, oimgs, [hulls[j] for j in others])
    shade = lambda j: np.maximum(cosines[j].astype(np.float64), 0.15)[..., None] ** gamma
    delit = bake_texture(V, T, tri_uvs, ocams, [(images[j] / shade(j)).astype(np.float32) for j in others],
                         size, **variants()["after"])
    relit = render(V, T, tri_uvs, cam, delit.texture) * shade(k)[box]
    del delit
    row["gamma"] = gamma
    row["co-located light"] = psnr(linear_to_srgb(np.clip(relit, 0, 1)), photo_s, face)
    relit_s = linear_to_srgb(np.clip(relit, 0, 1))
    row["co-located light, oracle gain"] = psnr(linear_to_srgb(np.clip(
        relit * channel_gain(relit, photo, face), 0, 1)), photo_s, face)
    del relit
    # The oracle choice per pixel of the face region only ((N, 3) pixels, not images).
    own = bake_texture(V, T, tri_uvs, ocams, oimgs, size, per_view=True, **variants()["after"])
    per_view = [linear_to_srgb(render(V, T, tri_uvs, cam, t)[face]).astype(np.float64)
                for t in own.per_view_textures]
    valid = [render(V, T, tri_uvs, cam, np.repeat(w[..., None], 3, axis=2))[face][:, 0] > 0.01 for w in own.weights]
    del own
    row["oracle choice"], row["oracle blend"] = oracle_selection_psnr(
        per_view, valid, after_s[face], photo_s[face], np.ones(int(face.sum()), bool))
    del per_view, valid
    row["k in the bake"] = psnr(linear_to_srgb(render(V, T, tri_uvs, cam, bake_texture(
        V, T, tri_uvs, cameras, images, size, **variants()["after"]).texture)), photo_s, face)
    row["all, mean"] = psnr(linear_to_srgb(render(V, T, tri_uvs, cam, bake_texture(
        V, T, tri_uvs, cameras, images, size, blend="mean", strictness=0.0, equalise=False).texture)),
        photo_s, face)
    row["k alone"] = psnr(linear_to_srgb(render(V, T, tri_uvs, cam, bake_texture(
        V, T, tri_uvs, [cam], [images[k]], size, **variants()["after"]).texture)), photo_s, face)
    tiles = []
    if keep_tiles:
        # photo | after | after re-shaded for a light at the camera | after times the oracle
        # field (what is left when the colour is right) | their errors
        err_of = lambda image: np.repeat(np.clip(3.0 * np.sqrt(((image - photo_s) ** 2).sum(axis=2)) * face,
                                                 0, 1)[..., None], 3, axis=2)
        tiles = [_tile(t) for t in (photo_s, after_s, relit_s, field_s,
                                    err_of(after_s), err_of(relit_s), err_of(field_s))]
    return row, tiles


def region_masks(face, named_points, width, height, scale=1.0):
    """The breakdown's regions (name -> (H, W) bool, disjoint, covering ``face``)."""
    from scipy import ndimage

    inner = ndimage.binary_erosion(face, iterations=max(1, int(round(5 * scale))))
    ys, xs = np.mgrid[0:height, 0:width]
    out = {"boundary band (5 px)": face & ~inner}
    used = ~inner
    for name, prefixes in REGIONS:
        m = np.zeros_like(face)
        for feature, (x, y) in named_points.items():
            if feature.startswith(prefixes):
                m |= (xs + 0.5 - x) ** 2 + (ys + 0.5 - y) ** 2 < (6.0 * scale) ** 2
        out[name] = m & face & ~used
        used = used | m
    out["rest (skin)"] = face & ~used
    return out


def cos_map(V, T, N, cam):
    """(H, W) cos between the interpolated normal and the direction to the camera (1 off the head)."""
    from bench.leave_one_out import rasterise

    tid, bary = rasterise(V, T, cam, 1)
    hit = tid >= 0
    P = np.einsum("nk,nkc->nc", bary[hit], V[T[tid[hit]]])
    n = np.einsum("nk,nkc->nc", bary[hit], N[T[tid[hit]]])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
    d = cam.center - P
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-30)
    out = np.ones(tid.shape, np.float32)  # (float32: one per photo is kept, 48 MB each at 12 MP)
    out[hit] = (n * d).sum(axis=1)
    return out


def shading_exponent(V, T, tri_uvs, cameras, images, hulls, size=256):
    """gamma of I_k ~ g_k A cos_k^gamma (a light at the camera), by least squares of
    log(L_a / L_b) = gamma log(cos_a / cos_b) + c_ab over texels that two photos see with
    weight > 0.3 inside both photos' face hulls (L luminance, linear)."""
    from core.raster import rasterise_uv
    from core.texture import bake_texture, select_faces, vertex_normals

    result = bake_texture(V, T, tri_uvs, cameras, images, size, blend="mean", per_view=True, equalise=False)
    selected, uv = select_faces(tri_uvs)
    geo = rasterise_uv(uv, size)
    tri = selected[geo.triangle]
    N = vertex_normals(V, T)
    P = np.einsum("nk,nkc->nc", geo.bary, V[T[tri]])
    n = np.einsum("nk,nkc->nc", geo.bary, N[T[tri]])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
    K = len(cameras)
    cos, lum, inside = [], [], []
    for k, cam in enumerate(cameras):
        d = cam.center - P
        cos.append((n * d).sum(axis=1) / np.linalg.norm(d, axis=1))
        lum.append(result.per_view_textures[k].reshape(-1, 3)[geo.index] @ np.array([0.2126, 0.7152, 0.0722]))
        px = cam.project(P)
        xi = np.clip(px[:, 0].astype(int), 0, cam.width - 1)
        yi = np.clip(px[:, 1].astype(int), 0, cam.height - 1)
        inside.append(hulls[k][yi, xi])
    weights = result.weights.reshape(K, -1)[:, geo.index]
    xs, ys, pair_ids = [], [], []
    for a in range(K):
        for b in range(a + 1, K):
            ok = ((weights[a] > 0.3) & (weights[b] > 0.3) & (lum[a] > 1e-3) & (lum[b] > 1e-3)
                  & inside[a] & inside[b] & (cos[a] > 0.05) & (cos[b] > 0.05))
            if ok.sum() < 100:
                continue
            xs.append(np.log(cos[a][ok] / cos[b][ok]))
            ys.append(np.log(lum[a][ok] / lum[b][ok]))
            pair_ids.append(np.full(ok.sum(), len(pair_ids)))
    if not xs:
        return 0.0
    x, y, pid = np.concatenate(xs), np.concatenate(ys), np.concatenate(pair_ids)
    A = np.column_stack([x, np.eye(len(xs))[pid]])  # one slope, an offset per pair (exposure)
    return float(np.linalg.lstsq(A, y, rcond=None)[0][0])


def prepare(work, photos_dir, points_file=None, align=True):
    """points.json (the given one, its images pointed at ``photos_dir``, or detected), the fit and
    (``align``) the photometric alignment of its cameras in ``work``; returns (points path, cameras
    path, notes)."""
    notes = {}
    points_path = work / "points.json"
    t0 = time.perf_counter()
    if points_file is not None:
        points = json.loads(pathlib.Path(points_file).read_text())
        for photo in points["photos"]:
            photo["image"] = str((pathlib.Path(photos_dir) / pathlib.Path(photo["image"]).name).resolve())
        points_path.write_text(json.dumps(points))
        n = sum(len(p["points"]) for p in points["photos"])
        notes["detect"] = f"points given: {pathlib.Path(points_file).name}, {len(points['photos'])} photos, {n} points"
    else:
        python = detect_python()
        if not python.exists():
            raise FileNotFoundError(f"the detector's environment is absent ({python}; make .venv-detect)")
        notes["detect"] = _core(python, "detect", "--photos", photos_dir, "--out", points_path, cwd=REPO)
    notes["fit"] = _core(sys.executable, "fit", "--points", points_path, "--out", work / "fit", cwd=REPO)
    cameras_path = work / "fit" / "cameras.json"
    if align:
        # A lens the points file gives (the fit held it) stays; an unknown one is aligned too.
        from core.formats import read_points

        given = all(photo.focal_px is not None for photo in read_points(points_path).photos)
        notes["align"] = _core(sys.executable, "align", "--cameras", cameras_path, "--mesh", work / "fit" / "fitted.obj",
                               "--out", work / "aligned", *(["--keep-focal"] if given else []), cwd=REPO)
        cameras_path = work / "aligned" / "cameras.json"
    notes["pipeline_s"] = time.perf_counter() - t0
    return points_path, cameras_path, notes


def variants():
    """The predictions measured: label -> bake_texture keyword arguments (refine: also refined)."""
    return {"before": dict(blend="mean"), "after": dict(blend="select"),
            "after, local levelling": dict(blend="select", levelling="local")}


def measure(work, photos_dir=PHOTOS, points_file=None, size=SIZE, refine=True, diagnostics=True, align=True,
            smoothness="auto", keep_pictures=True):
    """Run the pipeline in ``work``; returns (rows, pictures, notes). ``size`` is for a face of
    REFERENCE_FACE_PIXELS; larger faces get a larger texture (powers of two, at most 2048).
    ``smoothness``: the "+ refine" columns' (``core.refine.refine_surface``), or "auto": chosen per
    left-out view from the other photos (``core.refine_smoothness.choose_smoothness``).
    ``keep_pictures``: keep the pictures' tiles (``pictures`` and ``notes["breakdown"]``, 8-bit, at
    most TILE_PX a side); without, ``pictures`` is empty and ``notes`` has no "breakdown"."""
    from scipy import ndimage
    from threadpoolctl import threadpool_limits

    from bench.leave_one_out import render_texture_map, render_view_dependent
    from core.colour import linear_to_srgb
    from core.formats import read_cameras, read_landmarks
    from core.imageio import read_photo
    from core.obj import read_obj
    from core.head_parts import parts_if_default_head
    from core.commands.refine import prediction_uvs
    from core.refine import refine_surface
    from core.refine_smoothness import choose_smoothness
    from core.texture import bake_texture, vertex_normals
    from core.view_dependent import photo_directions, view_cells

    points_path, cameras_path, notes = prepare(work, photos_dir, points_file, align=align)
    notes["smoothness_auto"] = smoothness == "auto"
    points = json.loads(points_path.read_text())
    cams_file = read_cameras(cameras_path)
    cameras = cams_file.cameras
    names = [pathlib.Path(c.image).name for c in cameras]
    images = [read_photo(cams_file.base_dir / c.image) for c in cameras]
    named = {pathlib.Path(p["image"]).name: p["points"] for p in points["photos"]}
    mesh = read_obj(work / "fit" / "fitted.obj")
    V = mesh.vertices
    T = mesh.triangles()
    tri_uvs = mesh.triangle_uvs()
    predicted = prediction_uvs(mesh, T)[1]  # what refine --smoothness auto's bakes bake
    N = vertex_normals(V, T)
    landmarks = read_landmarks(REPO / "core" / "data" / "generic_head_landmarks.json", n_vertices=mesh.n_vertices)
    fixed = sorted(landmarks.values())
    parts = parts_if_default_head(V)
    scored = [k for k, n in enumerate(names) if len(named.get(n, {})) >= 3]
    notes["unscored"] = [n for k, n in enumerate(names) if k not in scored]  # too few points for a face region
    hulls = [hull_mask(list(named[n].values()), c.width, c.height) if k in scored else np.zeros((c.height, c.width), bool)
             for k, (n, c) in enumerate(zip(names, cameras))]
    cosines = [cos_map(V, T, N, c) for c in cameras]
    face_pixels = np.median([(h & (render_texture_map(V, T, tri_uvs, c, np.zeros((4, 4, 3), np.float32))[1] >= 0)).sum()
                             for h, c in zip(hulls, cameras)])
    scale = max(1.0, float(np.sqrt(face_pixels / REFERENCE_FACE_PIXELS)))
    size = int(min(2048, size * 2 ** max(0, int(np.ceil(np.log2(scale) - 1e-9)))))
    notes["scale"], notes["size"] = scale, size
    rows, pictures = [], {}
    with threadpool_limits(limits=2):
        for k, cam in enumerate(cameras):
            if k not in scored:
                continue
            others = [j for j in range(len(cameras)) if j != k]
            ocams, oimgs = [cameras[j] for j in others], [images[j] for j in others]
            _, tid = render_texture_map(V, T, tri_uvs, cam, np.zeros((4, 4, 3), np.float32))
            face = ndimage.binary_erosion((tid >= 0) & hulls[k], iterations=1)
            # Everything compared with photo k from here on is cut to ``box`` (the whole photo
            # up to WHOLE_PHOTO_PX).
            box = working_box(face, scale)
            face, photo = face[box], images[k][box]
            photo_s = linear_to_srgb(photo).astype(np.float64)
            render = lambda *args: render_texture_map(*args)[0][box].copy()
            row = {"photo": names[k], "pixels": int(face.sum())}
            predictions = {}
            for label, kwargs in variants().items():
                result = bake_texture(V, T, tri_uvs, ocams, oimgs, size, per_view=label == "after", **kwargs)
                predictions[label] = render(V, T, tri_uvs, cam, result.texture)
                if label == "after":
                    row["reference"] = names[others[result.reference]]
                    # The add-on's view-dependent material on the same bake, seen from camera k.
                    predictions["view-dependent"] = render_view_dependent(
                        V, T, tri_uvs, cam, result, view_cells(photo_directions(V, ocams), up=FIT_UP))[0][box].copy()
            del result
            if refine:
                t1 = time.perf_counter()
                chosen = smoothness
                if smoothness == "auto":
                    chosen, _ = choose_smoothness(V, T, tri_uvs, ocams, oimgs, face_mask=predicted, fixed=fixed,
                                                  parts=parts)
                notes.setdefault("smoothness", []).append(chosen)
                refined = refine_surface(V, T, ocams, oimgs, fixed=fixed, parts=parts, smoothness=chosen).vertices
                notes.setdefault("refine_s", []).append(time.perf_counter() - t1)
                result = bake_texture(refined, T, tri_uvs, ocams, oimgs, size, per_view=True, **variants()["after"])
                # Pixels the refined head leaves uncovered count as black (a hole is an error).
                predictions["after + refine"] = render(refined, T, tri_uvs, cam, result.texture)
                cells = view_cells(photo_directions(refined, ocams), up=FIT_UP)
                predictions["view-dependent + refine"] = render_view_dependent(
                    refined, T, tri_uvs, cam, result, cells)[0][box].copy()
                del result
            # The view-dependent renders after the static textures, in the tables too.
            predictions = {label: predictions[label]
                           for label in sorted(predictions, key=lambda label: label.startswith("view-dependent"))}
            for label, pred in predictions.items():
                row[label] = psnr(linear_to_srgb(pred), photo_s, face)
            after_s = linear_to_srgb(predictions["after"].astype(np.float64))
            if diagnostics:
                entries, tiles = breakdown(V, T, tri_uvs, cameras, images, hulls, cosines, k, box, face,
                                           points_in_box(named[names[k]], box),
                                           predictions["after"], size, scale, keep_tiles=keep_pictures)
                row.update(entries)
                if keep_pictures:
                    notes.setdefault("breakdown", {})[names[k]] = tiles
            rows.append(row)
            if keep_pictures:
                error = np.sqrt(((after_s - photo_s) ** 2).sum(axis=2)) * face
                tiles = ([photo_s] + [linear_to_srgb(p) for p in predictions.values()]
                         + [np.repeat(np.clip(3.0 * error, 0, 1)[..., None], 3, axis=2)])
                pictures[names[k]] = [_tile(t) for t in tiles]
    notes["labels"] = list(predictions)
    return rows, pictures, notes


def _check_inputs(photos_dir, points, picture):
    """Refuse a scoring run on the user's photos before the long work starts, naming the file and
    the problem (``InputError``): too few photos, a points file that does not read, no detector
    to find the points, a picture that cannot be written."""
    from core.detect import list_photos
    from core.errors import InputError
    from core.formats import read_points

    found = list_photos(photos_dir)  # InputError naming the folder when missing or empty
    if len(found) < 3:
        raise InputError(f"{len(found)} photo(s); leaving one out needs at least 3 of one person",
                         source=str(photos_dir))
    if points is not None:
        read_points(points)  # InputError naming the file: missing, not JSON, not a points file
    elif not detect_python().exists():
        raise InputError(f"no --points and no detector to find them ({detect_python()} is absent): "
                         "run make .venv-detect, or give --points", source=str(photos_dir))
    if picture is not None and not pathlib.Path(picture).resolve().parent.is_dir():
        raise InputError("cannot write the picture: its folder does not exist", source=str(picture))


def run(quick=False, photos=None, points=None, picture=None, no_align=False):
    photos_dir = pathlib.Path(photos) if photos else PHOTOS
    if photos is None and not photos_dir.is_dir():
        return f"Skipped: {photos_dir} is absent (see README, 'Test data')."
    if photos is not None:
        _check_inputs(photos_dir, points, picture)
    elif points is None and not detect_python().exists():
        return "Skipped: the detector's environment is absent (make .venv-detect, or give --points)."
    work = pathlib.Path(tempfile.mkdtemp(prefix="facesynth-bench-loo-real-"))
    size = 256 if quick else SIZE
    recorded = photos is None and not no_align  # the recorded run writes its pictures to docs/
    try:
        rows, pictures, notes = measure(work, photos_dir, points, size=size, align=not no_align,
                                        keep_pictures=recorded or bool(picture))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    if recorded:
        _picture(pictures, PICTURE)
        if notes.get("breakdown"):
            _picture(notes.pop("breakdown"), BREAKDOWN_PICTURE)
    elif picture:
        _picture(pictures, pathlib.Path(picture), crop=None)
    return report(rows, notes, photos_dir, notes.get("size", size), picture_written=recorded or bool(picture))


def report(rows, notes, photos_dir, size, picture_written=True):
    labels = notes["labels"]
    med = lambda key: float(np.median([r[key] for r in rows]))
    lines = ["| left out | face pixels | colour reference | " + " | ".join(labels) + " |",
             "|---|---|---|" + "---|" * len(labels)]
    for r in rows:
        lines.append(f"| {r['photo']} | {r['pixels']} | {r['reference']} | "
                     + " | ".join(f"{r[lab]:.2f} dB" for lab in labels) + " |")
    lines.append("| **median** | | | " + " | ".join(f"**{med(lab):.2f} dB**" for lab in labels) + " |")
    verdicts = []
    for lab in labels:
        values = [r[lab] for r in rows]
        ok = np.median(values) >= TARGET_MEDIAN_DB and min(values) >= TARGET_MIN_DB
        verdicts.append(f"{lab}: median {np.median(values):.2f} dB, lowest {min(values):.2f} dB -> "
                        f"{'MET' if ok else 'NOT met'}")
    body = "\n".join(lines)
    body += (f"\n\nTarget (issue 15: median over left-out views >= {TARGET_MEDIAN_DB:.0f} dB, none below "
             f"{TARGET_MIN_DB:.0f} dB): " + "; ".join(verdicts) + ".\n\n"
             f"Photos: `{photos_dir.name}`, {len(rows)} views. Detection and fit: `{notes['detect']}`; `{notes['fit']}`"
             + (f"; `{notes['align']}`" if notes.get("align") else "; the fit's cameras (`--no-align`)") + " "
             f"({notes['pipeline_s']:.1f} s as processes). Texture {size}^2 from the other photos."
             + (f" Faces larger than multiview_dev's: the breakdown's pixel distances scaled by {notes['scale']:.2f}."
                if notes.get("scale", 1.0) > 1.0 else "")
             + (f" Not scored (fewer than 3 points, no face region): {', '.join(notes['unscored'])}."
                if notes.get("unscored") else "")
             + (f" Refinement {np.mean(notes['refine_s']):.1f} s per view"
                + (f", choosing its smoothness from the other photos included (chosen: "
                   f"{', '.join(f'{c:g}' for c in notes['smoothness'])})." if notes.get("smoothness_auto", True)
                   else f", smoothness {notes['smoothness'][0]:g}.")
                if notes.get("refine_s") else "")
             + "\n")
    if "shares" in rows[0]:
        regions = list(rows[0]["shares"])
        body += ("\n**Where the dB go** (after; share of the face region's pixels / of its squared error; the "
                 "oracles use the left-out photo itself and are ceilings, not predictions):\n\n"
                 "| left out | " + " | ".join(regions) + " | broad (error low-passed, sigma 2 px) |\n"
                 "|---|" + "---|" * (len(regions) + 1) + "\n")
        for r in rows:
            body += (f"| {r['photo']} | " + " | ".join(f"{100 * r['shares'][g][0]:.0f} % / {100 * r['shares'][g][1]:.0f} %"
                                                      for g in regions)
                     + f" | {100 * r['broad share']:.0f} % |\n")
        keys = [("after", "after (prediction)"), ("oracle choice", "oracle choice of photo per pixel"),
                ("oracle blend", "oracle blend per pixel"), ("oracle gain", "oracle global gain"),
                ("oracle field", "oracle gain field (sigma 8 px)"), ("oracle shift", "oracle shift (<= 2 px)"),
                ("co-located light", "co-located light (re-shaded at render)"),
                ("co-located light, oracle gain", "co-located light + oracle gain"),
                ("k in the bake", "photo k in the bake"),
                ("all, mean", "all photos, plain mean (the static texture nearest to all)"),
                ("k alone", "photo k alone (floor)")]
        body += ("\n| left out | " + " | ".join(title for _, title in keys) + " | gamma |\n|---|"
                 + "---|" * (len(keys) + 1) + "\n")
        for r in rows:
            body += f"| {r['photo']} | " + " | ".join(f"{r[key]:.2f} dB" for key, _ in keys) + f" | {r['gamma']:.2f} |\n"
        body += "| **median** | " + " | ".join(f"{med(key):.2f} dB" for key, _ in keys) + f" | {med('gamma'):.2f} |\n"
        body += "\n" + reading(rows, labels) + "\n"
        if picture_written and photos_dir == PHOTOS:
            body += ("\nPicture `docs/leave_one_out_real_breakdown.png`: per left-out view, the photo, after, after "
                     "re-shaded for a light at the left-out camera, after times the oracle gain field (the colour "
                     "made right: what is left is geometry and detail), and the errors of the last three (x 3).\n")
    if picture_written:
        body += ("\nPicture" + (" `docs/leave_one_out_real.png`" if photos_dir == PHOTOS else "") + ": per left-out view, the photo, then the predictions (" + ", ".join(labels)
                 + "), and the error of after over the face region (sRGB distance x 3, white = 0.33 or more).\n")
    return body


def reading(rows, labels):
    """What the breakdown says, from its own figures (medians over the left-out views)."""
    med = lambda key: float(np.median([r[key] for r in rows]))
    share = lambda region: float(np.median([r["shares"][region][1] / max(r["shares"][region][0], 1e-9) for r in rows]))
    best_choice = max(r["oracle blend"] for r in rows)
    worst = max(rows[0]["shares"], key=share)
    text = (
        f"What the numbers say. The error is broad, not edges: {100 * med('broad share'):.0f} % of the squared error "
        f"(median) survives a low-pass of sigma 2 px; the worst region ({worst}) carries {share(worst):.1f}x "
        f"its share of the pixels (median). No choice or mix of the other photos' own pixels can reach the target here: "
        f"choosing per pixel, with the left-out photo itself as the oracle, gives {med('oracle choice'):.2f} dB "
        f"(median; blending the two best {med('oracle blend'):.2f} dB, {best_choice:.2f} dB on the best view), "
        f"against {med('after'):.2f} dB for the labelling. What separates a left-out view from the others is "
        f"colour that depends on the view: one gain per channel to the left-out photo adds "
        f"{med('oracle gain') - med('after'):.1f} dB, a smooth gain field (sigma 8 px) "
        f"{med('oracle field') - med('after'):.1f} dB. Much of it is shading that moves with the camera: "
        f"the photos' brightness ratios follow (cos a / cos b)^gamma with gamma {med('gamma'):.2f} (median fit), "
        f"as a light at the camera (or a head turning under a fixed light) gives; re-shading for the left-out "
        f"camera at render time, which a static texture cannot do, gives {med('co-located light'):.2f} dB, and "
        f"{med('co-located light, oracle gain'):.2f} dB with the left-out photo's own exposure (which no other "
        f"photo tells). A perfect local re-registration (shifts up to 2 px) would add "
        f"{med('oracle shift') - med('after'):.1f} dB. Even photo k itself in the bake gives only "
        f"{med('k in the bake'):.2f} dB through its own camera, and the plain mean of all the photos (no gains, "
        f"every seeing photo weighted alike: about the static texture nearest to all of them at once) "
        f"{med('all, mean'):.2f} dB (lowest view {min(r['all, mean'] for r in rows):.2f} dB), against "
        f"{med('k alone'):.2f} dB for photo k alone (texture resolution and resampling cost little): one "
        f"static texture does not agree with all {len(rows)} photos to the target's 25 dB even when it is "
        f"made from the photo it is scored on; a texture made without that photo has less to go on, and only "
        f"luck would let it match that photo better.")
    if "after, local levelling" in labels:
        diff = [r["after, local levelling"] - r["after"] for r in rows]
        text += (f" Local levelling (``levelling=\"local\"``: every photo levelled to the reference's light by a "
                 f"smooth field) moves the median by {med('after, local levelling') - med('after'):+.2f} dB and the "
                 f"lowest view by {min(r['after, local levelling'] for r in rows) - min(r['after'] for r in rows):+.2f} dB, "
                 f"but changes the views by {', '.join(f'{d:+.2f}' for d in diff)} dB (mean {np.mean(diff):+.2f}): "
                 f"the texture takes the reference's light everywhere, which helps a left-out view whose light "
                 f"is closer to the reference's than to that of the photos the labels chose, and hurts the "
                 f"others; so it is an option, not the default.")
    if "view-dependent" in labels:
        diff = [r["view-dependent"] - r["after"] for r in rows]
        text += (f" The view-dependent material (what Blender shows with \"View-dependent\" on: per pixel the "
                 f"photos that bracket the view, blended by view similarity; where no two bracket it, the nearest "
                 f"photo alone, faded into the texture where its weight is faint) gives "
                 f"{med('view-dependent'):.2f} dB (lowest view {min(r['view-dependent'] for r in rows):.2f} dB), the "
                 f"views changing by {', '.join(f'{d:+.2f}' for d in diff)} dB against after, from {len(rows) - 1} "
                 f"other photos each.")
    return text


def _tile(image):
    """An sRGB picture tile kept as 8 bits, averaged down by b x b blocks to at most TILE_PX a
    side: up to 15 of them per left-out view (7 with the diagnostics); as float64 at the photo's
    size about 12 GB for the 8 photos of 1800 x 2400 of docs/benchmarks.md (the process peaked
    at 14.7 GB), and at 8 bits still 4.3 GB for 8 of 12 megapixels."""
    from core.working_resolution import block_mean

    b = -(-max(image.shape[:2]) // TILE_PX)
    return np.round(np.clip(block_mean(np.asarray(image), b), 0, 1) * 255).astype(np.uint8)


def _picture(pictures, path, crop=((28, 204), (40, 184)), colours=112):
    """A row per left-out view: photo | predictions ... | error (8-bit sRGB tiles), each tile cropped
    (multiview_dev: rows 28-204, columns 40-184 of 224) and stored with an adaptive palette of
    ``colours`` (to stay small in the repository)."""
    import io

    from PIL import Image

    rows = []
    for tiles in pictures.values():
        if crop is not None:
            (y0, y1), (x0, x1) = crop
            tiles = [t[y0:y1, x0:x1] for t in tiles]
        rows.append(np.concatenate([np.pad(t, ((2, 2), (2, 2), (0, 0)), constant_values=255) for t in tiles], axis=1))
    width = max(r.shape[1] for r in rows)
    rows = [np.pad(r, ((0, 0), (0, width - r.shape[1]), (0, 0)), constant_values=255) for r in rows]
    picture = np.concatenate(rows, axis=0)  # 8-bit sRGB tiles (``_tile``)
    buffer = io.BytesIO()
    Image.fromarray(picture).quantize(colours, method=Image.Quantize.MEDIANCUT).save(buffer, "PNG", optimize=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(buffer.getvalue())
