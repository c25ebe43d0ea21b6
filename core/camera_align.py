"""Photometric camera alignment: each camera moved until the head, textured from the OTHER photos,
agrees with its own photo (issue 15: cameras fitted to detected points are several degrees off,
2.8-18.4 on the dry run of docs/benchmarks.md, and the texture and the refinement inherit it).

Direct image alignment, the photometric term of Zhou and Koltun 2014 ("Color Map Optimization
for 3D Reconstruction") with the geometry and the texture held fixed, solved as Lucas-Kanade
(Baker and Matthews 2004, "Lucas-Kanade 20 Years On") with Levenberg-Marquardt steps. For camera
k and a texture A baked from the other photos through their cameras:

.. math::

    \\min_p \\sum_i \\rho\\left(D_k(\\pi(X_i; p)) - a\\, c_i\\right)

- X_i: the head's surface point seen at pixel i through camera k (``core.raster.rasterise_view``),
  c_i: the signal of A there; D_k: the signal of photo k; a: one contrast ratio per rendering
  (the ratio of their median absolute deviations: the photos' exposures differ); rho: Huber,
  delta = 1.345 sigma (sigma from the median absolute deviation);
- p: the increment x_c' = exp([w]_x) x_c + v of the camera's pose (and f' = f e^df, the focal
  length, with ``focal=True``), composed on the left of the current pose;
- the signal: g = sqrt of the linear luminance, high-passed by a masked Gaussian
  (g - G_s * (g m) / G_s * m, sigma 3 pixels of the level, m the head's region): the low
  frequencies carry the light, which differs between photos and which no pose explains;
- pixels used: the head's region eroded by 2, surface facing the camera (cos > 0.25), texels some
  other photo saw; coarse to fine over block averages of 8, 4, 2 and 1 pixels, the rendering redone
  3 times a level;
- the pyramid's levels count pixels of the working resolution (``core.working_resolution``: the
  head 400-800 pixels across), so a photo of a few megapixels costs little more than one of
  600 x 800 (one camera at 1800 x 2400: 6.9 s against 4.5 s; 43 s at full resolution);
- each step moves the used points by at most ``MAX_STEP_PX`` pixels of the level (rms), and a
  weak prior (one pixel's worth) on the move from the start holds what no pixel measures.

``align_cameras`` runs damped Jacobi rounds: in a round every camera is aligned against the
texture the other photos give through their cameras as they were at the round's start, and each
then moves ``DAMPING`` (half) of the way there. Every photo's colours thus move the other cameras
(as every photo's points move all of them in the fit), never its own texture, and the result does
not depend on the photos' order. Undamped, the rounds oscillate: one camera's error moves the
others, whose errors move it back (3 cameras, one orbited 5 degrees: 5.57 / 0.01 / 5.54, then
0.02 / 5.04 / 0.04 degrees). Gauss-Seidel rounds (each camera against the others as already
moved in the round) came back from 5 degrees but ran away from 3 and 4 (17-40 degrees after 3
rounds): the camera aligned first follows a misplaced neighbour, whose photo gave most of its
texture. Damped, the set comes back from 3, 4 and 5 degrees (``tests/core/test_camera_align.py``).
The set as a whole can turn about the head a little, and trade its focal lengths against its
distances (the texture follows the cameras; only the head's shape pins the set): the tests
measure the cameras against each other, as a bake needs them.

``refine_rounds`` then alternate the head and the cameras: the head refined to the photos
(``core.refine``), one more round against it. The cameras stay those of the head given.

Measured (docs/benchmarks.md, "Photometric camera alignment in the product"): 8 rendered photos
with detected points, the held-back check's left-out prediction (view-dependent, median) 20.9 dB
with the fit's cameras, 24.6 after 3 Gauss-Seidel rounds, 25.0 after 6 damped rounds and 4
refinement rounds; a camera orbited 2-8 degrees about a synthetic head, the others exact, comes
back to 0.003 degrees.

Examples
--------
>>> grey(np.ones((2, 2, 3))).tolist()
[[1.0, 1.0], [1.0, 1.0]]
"""
import copy
from dataclasses import dataclass, field

import numpy as np

from .camera import rodrigues, rotation_vector
from .working_resolution import block_mean, scaled, working_block

LUMA = np.array([0.2126, 0.7152, 0.0722])
LEVELS = (8, 4, 2, 1)
#: The largest rms motion of the used points in one step, in pixels of the level: a coarse
#: level's nearly flat directions (the focal length against the distance, a turn against a shift)
#: cannot jump to another minimum of a textured surface in one step.
MAX_STEP_PX = 1.0
#: A weak Gaussian prior on the move from the start camera (the fit's), standard deviations:
#: degrees of turn, shift as a fraction of the head's distance, log focal length. Weighted as one
#: pixel's residual, it only holds the directions no pixel measures (a rank-deficient step).
PRIOR_TURN_DEG, PRIOR_SHIFT, PRIOR_LOG_FOCAL = 5.0, 0.05, 0.2
#: Texels compared: those the other photos' bake saw with at least this coverage (0: filled only).
SEEN_MIN = 0.05
#: The other photos' bake feathers from every texel they do not see, those no photo sees too
#: (``bake_texture(feather_against="island")``, the texture bake's rule until 2026-12-24): the
#: compared texels keep away from the fill of the unseen ones, which the coarse levels' block
#: averages mix in. Against the texture bake's default (seams and outlines) the test scene's
#: orbited camera came back 0.017 px rms from the truth instead of 0.010, its focal length 0.10 %
#: long (0.028 px and 0.18 % with seams only).
ALIGN_FEATHER = "island"
#: ``align_cameras`` moves each camera this share of the way to where it aligned in the round
#: (damped Jacobi, module docstring).
DAMPING = 0.5
#: ``align_cameras``' defaults (and the command's, and Blender's): on the dry run of the held-back
#: check (8 renders, detected points), 6 damped rounds and 4 refinement rounds predict a left-out
#: photo at 25.0 dB (view-dependent, median) against 24.8 without the refinement rounds, in 10
#: minutes for 8 photos of 600 x 800 (docs/benchmarks.md).
ROUNDS, REFINE_ROUNDS = 6, 4


def grey(image):
    """sqrt of the linear luminance of an (H, W, 3) linear image (roughly perceptual)."""
    return np.sqrt(np.maximum(np.asarray(image, np.float64) @ LUMA, 0.0))


def masked_highpass(g, mask, sigma):
    """g - G_sigma * (g m) / G_sigma * m; 0 where the mask's low-pass is under 0.05."""
    from scipy import ndimage

    w = ndimage.gaussian_filter(mask.astype(np.float64), sigma)
    low = ndimage.gaussian_filter(g * mask, sigma) / np.maximum(w, 1e-9)
    return np.where(w > 0.05, g - low, 0.0)


def _mad(x):
    """The median absolute deviation (robust to the few strong edges of a misaligned view)."""
    return float(np.median(np.abs(x - np.median(x))))


def moved(cam, p):
    """The camera after the increment p = (w, v[, df]): x_c' = exp([w]_x) x_c + v, f' = f e^df."""
    out = copy.deepcopy(cam)
    dR = rodrigues(p[:3])
    out.R = dR @ cam.R
    out.t = dR @ cam.t + p[3:6]
    if len(p) > 6:
        out.focal_px = cam.focal_px * float(np.exp(p[6]))
    return out


def _increment_between(base, target, focal):
    """p with moved(base, p) == target."""
    dR = target.R @ base.R.T
    p = np.r_[rotation_vector(dR), target.t - dR @ base.t]
    return np.r_[p, np.log(target.focal_px / base.focal_px)] if focal else p


def _model_view(V, T, tri_uvs, N, cam, texture, seen_map, s, base=1):
    """Per level-s pixel: the surface point, the rendering's signal, the head's region, the cosine
    to the camera and the share of it some photo saw. The texture is rendered at the working
    resolution (block ``base``, which divides s) and averaged down to the level."""
    from .raster import rasterise_view, sample_bilinear

    tid_full, bary_full = rasterise_view(V, T, scaled(cam, base), 1)
    hit_full = tid_full >= 0
    uv = np.einsum("nk,nkc->nc", bary_full[hit_full], tri_uvs[tid_full[hit_full]])
    S = texture.shape[0]
    x, y = uv[:, 0] * S, (1.0 - uv[:, 1]) * S
    rgb = np.zeros(tid_full.shape + (3,))
    rgb[hit_full] = sample_bilinear(texture, x, y)
    seen = np.zeros(tid_full.shape)
    seen[hit_full] = sample_bilinear(np.asarray(seen_map, np.float32), x, y)
    cover = block_mean(hit_full.astype(np.float64), s // base)
    g = block_mean(grey(rgb), s // base)
    seen_s = block_mean(seen, s // base)
    # At the finest level (s == base) the level's rasterisation is the one above: not done twice.
    tid, bary = (tid_full, bary_full) if s == base else rasterise_view(V, T, scaled(cam, s), 1)
    tid, bary = tid[: g.shape[0], : g.shape[1]], bary[: g.shape[0], : g.shape[1]]
    hit = tid >= 0
    X = np.zeros(tid.shape + (3,))
    X[hit] = np.einsum("nk,nkc->nc", bary[hit], V[T[tid[hit]]])
    n = np.zeros(tid.shape + (3,))
    n[hit] = np.einsum("nk,nkc->nc", bary[hit], N[T[tid[hit]]])
    d = cam.center - X
    cos = (n * d).sum(axis=2) / np.maximum(np.linalg.norm(n, axis=2) * np.linalg.norm(d, axis=2), 1e-12)
    return X, g, hit & (cover > 0.999), cos, seen_s


def align_camera(vertices, triangles, tri_uvs, cam, texture, seen_map, photo, *, focal=True, levels=LEVELS,
                 renders=3, steps=4, sigma=3.0, normals=None, mask=None, focal_bounds=None):
    """``cam`` moved so that the head textured with ``texture`` agrees with ``photo`` (module
    docstring for the cost and its solution).

    Parameters
    ----------
    vertices, triangles, tri_uvs : the head (world coordinates, those of ``cam``), its UVs
    cam : ``core.camera.Camera``, the start
    texture : (S, S, 3) linear texture baked from other photos (``BakeResult.texture``)
    seen_map : (S, S) in [0, 1], where those photos saw the texel (``BakeResult.coverage > 0.05``)
    photo : (H, W, 3) linear, the camera's photo
    focal : also align the focal length
    levels, renders, steps : pyramid levels (block sizes of the working resolution,
        ``working_block``), renderings a level, LM steps a rendering
    sigma : the high-pass's Gaussian, in pixels of the level
    normals : (N, 3) vertex normals (default: area-weighted)
    mask : (H, W) bool, the photo's pixels that may be compared (False: hair, a hand), or None
    focal_bounds : (low, high) focal length in pixels it is held within, or None

    Returns
    -------
    ``AlignedCamera``: the camera, and per rendering (level as a block size of the photo: the
    working block times the level, pixels used, rotation in degrees); no rendering with 50
    pixels to compare leaves the camera as it was (``AlignedCamera.moved`` False).
    """
    from scipy import ndimage

    from .raster import sample_bilinear
    from .texture import vertex_normals

    V = np.asarray(vertices, np.float64)
    T = np.asarray(triangles, np.int64)
    N = vertex_normals(V, T) if normals is None else np.asarray(normals, np.float64)
    photo_g = grey(photo)
    npar = 7 if focal else 6
    log = []
    start = copy.deepcopy(cam)
    depth = float(np.median(cam.to_camera(V)[:, 2]))
    prior_sd = np.r_[[np.radians(PRIOR_TURN_DEG)] * 3, [PRIOR_SHIFT * depth] * 3, [PRIOR_LOG_FOCAL] * (npar - 6)]
    base = working_block(V, cam)
    for s in (level * base for level in levels):
        P = block_mean(photo_g, s)
        # every pixel of the block usable (a mean of ones is exactly 1; "> 0.999" let one masked
        # pixel through in blocks of 32 x 32 and more, which a working block of 4 reaches)
        usable = None if mask is None else block_mean(np.asarray(mask, np.float64), s) >= 1.0
        for _ in range(renders):
            X, g, region, cos, seen_s = _model_view(V, T, tri_uvs, N, cam, texture, seen_map, s, base)
            c_img = masked_highpass(g, region, sigma)
            D = masked_highpass(P, region, sigma)
            use = ndimage.binary_erosion(region, iterations=2) & (cos > 0.25) & (seen_s > 0.5)
            if usable is not None:
                use &= usable[: use.shape[0], : use.shape[1]]
            if use.sum() < 50:
                break
            Dy, Dx = np.gradient(D)
            Xi, ci = X[use], c_img[use]
            a = _mad(D[use]) / max(_mad(ci), 1e-9)  # one contrast ratio: the photos' exposures differ
            cs = scaled(cam, s)
            grad = np.dstack([Dx, Dy]).astype(np.float32)
            Df = D.astype(np.float32)

            def evaluate(p):
                c2 = moved(cs, p)
                xc = c2.to_camera(Xi)
                px = c2.focal_px * xc[:, :2] / xc[:, 2:3] + c2.principal_point
                return sample_bilinear(Df, px[:, 0], px[:, 1]).astype(np.float64) - a * ci, xc, px

            before = _increment_between(start, cam, focal)  # the move so far, for the prior

            def cost_of(r, p):
                ar = np.abs(r)
                data = np.where(ar <= delta, 0.5 * r * r, delta * (ar - 0.5 * delta)).sum()
                return data + 0.5 * prior_w * float(np.sum(((before + p) / prior_sd) ** 2))

            p = np.zeros(npar)
            r, xc, px = evaluate(p)
            delta = 1.345 * 1.4826 * np.median(np.abs(r - np.median(r))) + 1e-9  # Huber at 1.345 sigma (MAD)
            prior_w = (delta / 1.345) ** 2
            cost = cost_of(r, p)
            lam = 1e-3
            for _ in range(steps):
                gxy = sample_bilinear(grad, px[:, 0], px[:, 1]).astype(np.float64)
                f = cs.focal_px * np.exp(p[6]) if focal else cs.focal_px
                z = xc[:, 2]
                # d pi / d x_c = f / z [[1, 0, -x / z], [0, 1, -y / z]], then d r / d x_c
                gx = np.column_stack([gxy[:, 0] * f / z, gxy[:, 1] * f / z,
                                      -(gxy[:, 0] * xc[:, 0] + gxy[:, 1] * xc[:, 1]) * f / z ** 2])
                J = np.zeros((len(z), npar))
                J[:, 0:3] = np.cross(xc, gx)  # d x_c = -[x_c]_x dw + dv: gx . (-[x_c]_x dw) = (x_c x gx) . dw
                J[:, 3:6] = gx
                if focal:
                    J[:, 6] = (gxy * (f * xc[:, :2] / z[:, None])).sum(axis=1)
                w = np.where(np.abs(r) <= delta, 1.0, delta / np.maximum(np.abs(r), 1e-12))  # IRLS weights
                A = J.T @ (J * w[:, None]) + prior_w * np.diag(1.0 / prior_sd ** 2)
                b = J.T @ (w * r) + prior_w * (before + p) / prior_sd ** 2
                improved = False
                for _ in range(6):
                    step = -np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), b)
                    q = _increment_between(cs, moved(moved(cs, p), step), focal)
                    r2, xc2, px2 = evaluate(q)
                    shift = float(np.sqrt(np.mean(np.sum((px2 - px) ** 2, axis=1))))
                    if shift > MAX_STEP_PX:
                        step = step * (MAX_STEP_PX / shift)
                        q = _increment_between(cs, moved(moved(cs, p), step), focal)
                        r2, xc2, px2 = evaluate(q)
                    cost2 = cost_of(r2, q)
                    if cost2 < cost:
                        p, r, xc, px, cost = q, r2, xc2, px2, cost2
                        lam = max(lam / 3, 1e-6)
                        improved = True
                        break
                    lam *= 4
                if not improved:
                    break
            # the level's increment applies to the full-resolution camera unchanged (rotation,
            # translation and the focal length's ratio)
            cam = moved(cam, p)
            if focal_bounds is not None:
                # The fit's range (``core.fitting.refine_focal_bounds``): a nearly orthographic view
                # trades the focal length against the distance at almost no cost.
                cam.focal_px = float(np.clip(cam.focal_px, *focal_bounds))
            log.append((s, int(use.sum()), float(np.degrees(np.linalg.norm(p[:3])))))
    return AlignedCamera(cam, log)


@dataclass
class AlignedCamera:
    """What ``align_camera`` returns: ``camera`` and ``log``, per rendering (level, pixels used,
    rotation of its increment in degrees)."""

    camera: object
    log: list = field(default_factory=list)

    @property
    def moved(self):
        """Whether any rendering had pixels to compare (else the camera is the start's)."""
        return bool(self.log)


def align_cameras(vertices, triangles, tri_uvs, cameras, images, *, rounds=ROUNDS, focal=True, size=1024,
                  masks=None, progress=None, refine_rounds=REFINE_ROUNDS, fixed=None, parts=None):
    """Damped Jacobi rounds of ``align_camera`` over every camera (module docstring); then,
    ``refine_rounds`` times, the head refined to all the photos through the cameras so far
    (``core.refine.refine_surface``) and one more round against that head.

    The refined heads only move the cameras: the cameras returned are for the head given, as
    the texture of their other photos moves them. A head closer to the photos (where the
    features a detector gave hold it wrong) leaves the cameras less to make up for.

    Parameters
    ----------
    vertices, triangles, tri_uvs : the fitted head and its UVs
    cameras : list of K >= 2 ``Camera`` (the fit's)
    images : list of K (H, W, 3) linear photos (or uint8 sRGB, as ``bake_texture`` takes)
    rounds : passes over all the cameras
    focal : also align the focal lengths: one bool for all, or one per camera (False where the
        lens is known: a photo whose focal length was given keeps it)
    size : the side of the textures aligned against
    masks : per-photo masks as ``bake_texture``'s (regions of a photo not to bake from, nor to
        compare with when its own camera is aligned)
    progress : ``progress(fraction, text)``; returning False cancels (``core.errors.Cancelled``)
    refine_rounds : rounds of (refine the head to the photos, one pass over the cameras on it)
        after ``rounds``
    fixed, parts : the refinement's (``refine_surface``): the features' vertices, which keep
        their fitted position, and the head's rigid parts (the default head's eyeballs)

    Returns
    -------
    list of K ``AlignedCamera`` of the last round (``.camera``: copies, the inputs are not changed;
    ``.moved`` False for a camera that had nothing to compare in that round)
    """
    from .colour import srgb8_to_linear
    from .errors import InputError, report_progress
    from .fitting import refine_focal_bounds
    from .texture import bake_texture, vertex_normals

    K = len(cameras)
    if K < 2:
        raise InputError(f"aligning a camera needs at least 2 photos (a texture from the others), got {K}")
    V = np.asarray(vertices, np.float64)
    T = np.asarray(triangles, np.int64)
    linear = [srgb8_to_linear(im) if np.asarray(im).dtype == np.uint8 else np.asarray(im, np.float32) for im in images]
    current = [copy.deepcopy(c) for c in cameras]
    focal = [bool(focal)] * K if np.ndim(focal) == 0 else [bool(f) for f in focal]
    if len(focal) != K:
        raise InputError(f"focal: one flag per camera ({K}), got {len(focal)}")
    bounds = refine_focal_bounds(cameras)
    results = [AlignedCamera(c) for c in current]
    total = (rounds + 2 * refine_rounds) * K  # a refinement costs about K alignments

    def one_round(head, done, label):
        # Every camera against the others as they were at the start of the round, then each moved
        # DAMPING of the way (module docstring: undamped, the round oscillates; Gauss-Seidel can
        # run away and depends on the photos' order).
        N = vertex_normals(head, T)
        aligned = []
        for k in range(K):
            report_progress(progress, (done + k) / total, f"{label}: camera {k + 1} of {K}")
            others = [j for j in range(K) if j != k]
            baked = bake_texture(head, T, tri_uvs, [current[j] for j in others], [images[j] for j in others], size,
                                 masks=None if masks is None else [masks[j] for j in others], fill=True,
                                 feather_against=ALIGN_FEATHER)
            seen = (baked.coverage > SEEN_MIN).astype(np.float32)  # seen, not only filled
            aligned.append(align_camera(head, T, tri_uvs, current[k], baked.texture, seen, linear[k],
                                        focal=focal[k], normals=N, mask=None if masks is None else masks[k],
                                        focal_bounds=bounds[k]))
        for k, result in enumerate(aligned):
            step = _increment_between(current[k], result.camera, focal[k])
            result.camera = moved(current[k], DAMPING * step)
            results[k] = result
        current[:] = [r.camera for r in results]

    for r in range(rounds):
        one_round(V, r * K, f"round {r + 1}")
    for g in range(refine_rounds):
        from .refine import refine_surface

        done = (rounds + 2 * g) * K
        report_progress(progress, done / total, f"refinement {g + 1}: the head to the photos")
        refined = refine_surface(V, T, current, linear, fixed=fixed, parts=parts, usable=masks).vertices
        one_round(refined, done + K, f"refinement {g + 1}")
    return results
