"""Choose the refinement's smoothness from the photos: the value that best predicts a photo left out.

``core.refine.refine_surface`` balances photo-consistency against a membrane of weight lambda
(``smoothness``). Which lambda is right depends on how far the cameras are from the truth: with
exact cameras (a careful artist's clicks) the photos agree where the surface is right and a light
membrane lets the surface follow them; with cameras a few pixels off (detected points) the photos
also agree on a surface bent to absorb the cameras' error (on the frontal photos' narrow
baselines, as depth: the nose and lips in profile), which a heavier membrane refuses. Nothing in
the refinement's own energy tells the two apart: a surface refined to some photos scores well on
those photos.

A photo that took no part does (cross-validation; Stone 1974, "Cross-validatory choice and
assessment of statistical predictions", JRSS B 36(2)). For each candidate lambda and each photo h
held out in turn, the head is refined to the other photos, the others are baked onto it, and the
result rendered through h's camera predicts photo h (``prediction_error``):

    E_h(lambda) = mean over the pixels R_h of |srgb(g * render_h(lambda)) - srgb(photo_h)|^2,

with g one least-squares gain per channel (exposure is not scored) and R_h the pixels where the
fitted head, baked from the others, is seen (the same for every lambda; a pixel the refined head
leaves uncovered counts as black). The chosen lambda maximises the mean over h of
PSNR_h = -10 log10 E_h. Where a photo is masked (``usable``: hair, a hand), the bakes do not take
colour from it there, and a held-out photo is not scored there. This is the leave-one-out prediction that ``python -m bench
leave_one_out_real`` scores, done inside the photos given, so a photo the caller leaves out stays
out of it.

A patch score instead of the prediction (the mean ZNCC of photo h against the others' most
frontal view, the refinement's own photo-consistency) was tried first: on the dry run of the
held-back check it preferred the lightest membrane for every held-out photo, while the check's
prediction preferred a heavier one, by 1 dB on the profile views (the +60 degree view: 93 % of
the difference between 0.5 and 2 lay within 5 px of the face region's outline, which patches
seen at cos theta >= 0.25 never reach).

Cost: ``len(choices) x len(held_out)`` refinements, each on one photo fewer, as many bakes, and
one more bake per held-out photo (its region R_h); at most ``MAX_HELD_OUT`` photos are held out.
A held-out photo is rendered and scored at its working resolution (``core.working_resolution``:
the head at most 800 pixels across).
"""
import numpy as np

from .errors import report_progress
from .raster import sample_bilinear
from .refine import refine_surface

#: The smoothness values tried (``core.refine.refine_surface``'s default, 0.5, first: ties keep it).
CHOICES = (0.5, 1.0, 2.0, 4.0)
#: Photos held out in turn, at most (spread evenly around the head): each costs ``len(CHOICES)``
#: refinements and bakes.
MAX_HELD_OUT = 8
#: The bake's texture size for the predictions.
PREDICTION_SIZE = 512


def held_out_photos(vertices, cameras, count=MAX_HELD_OUT):
    """The photos to hold out in turn.

    Parameters
    ----------
    vertices : (N, 3) the surface (its centroid is the head's centre)
    cameras : the photos' cameras
    count : the most photos to hold out

    Returns
    -------
    list of int: all the photos when there are at most ``count``, else ``count`` of them spread
    evenly by their angle around the head's vertical axis (the cameras' mean up); none when fewer
    than three photos are given (one photo left to refine to compares nothing)
    """
    K = len(cameras)
    if K < 3:
        return []
    if K <= count:
        return list(range(K))
    centre = np.asarray(vertices, dtype=np.float64).mean(axis=0)
    dirs = np.array([c.center - centre for c in cameras])
    up = -np.mean([c.R[1] for c in cameras], axis=0)  # image y points down
    up /= np.linalg.norm(up) or 1.0
    flat = dirs - np.outer(dirs @ up, up)
    mean = flat.mean(axis=0)
    ref = mean / (np.linalg.norm(mean) or 1.0)
    angle = np.arctan2(flat @ np.cross(up, ref), flat @ ref)
    order = [int(k) for k in np.argsort(angle, kind="stable")]
    pick = np.round(np.linspace(0, K - 1, count)).astype(int)
    return sorted(order[i] for i in pick)


def seen_region(vertices, triangles, tri_uvs, cameras, images, held, *, size=PREDICTION_SIZE, face_mask=None,
                usable=None):
    """R_h: the pixels of photo ``held`` where the surface is seen by another photo.

    Parameters
    ----------
    vertices, triangles, tri_uvs, cameras, images, held, size, face_mask : as ``prediction_error``
    usable : list of (H, W) bool or None per photo (``core.refine.refine_surface``'s): where the
        photos may be used; the others' are the bake's masks, the held-out one's limits R_h

    Returns
    -------
    (H, W) bool: the pixels whose texel coverage is at least 0.5, one pixel in from the outline
    """
    from scipy import ndimage

    _, seen = _predict(vertices, triangles, tri_uvs, cameras, images, held, size, face_mask, usable)
    region = ndimage.binary_erosion(seen >= 0.5, iterations=1)
    if usable is not None and usable[held] is not None:
        region &= np.asarray(usable[held], bool)
    return region


def _predict(vertices, triangles, tri_uvs, cameras, images, held, size, face_mask, usable=None):
    """Photo ``held`` rendered from the others' bake (their ``usable`` masks as its masks):
    (H, W, 3) linear RGB (0 where nothing was seen) and the texels' coverage at each pixel (0 off
    the surface, and on triangles outside the bake: other materials, other UDIM tiles)."""
    from .raster import rasterise_view
    from .texture import bake_texture, udim_tile

    keep = [k for k in range(len(cameras)) if k != held]
    masks = None if usable is None else [usable[k] for k in keep]
    tri_uvs = np.asarray(tri_uvs, np.float64)
    result = bake_texture(vertices, triangles, tri_uvs, [cameras[k] for k in keep], [images[k] for k in keep],
                          size, blend="select", face_mask=face_mask, masks=masks)
    tid, bary = rasterise_view(np.asarray(vertices, np.float64), np.asarray(triangles, np.int64), cameras[held], 1)
    # A triangle the bake leaves out in front (another material, another UDIM tile): not seen.
    baked = udim_tile(tri_uvs) == 1001
    if face_mask is not None:
        baked &= np.asarray(face_mask, bool)
    hit = tid >= 0
    hit[hit] = baked[tid[hit]]
    uv = np.einsum("nk,nkc->nc", bary[hit], tri_uvs[tid[hit]])
    S = result.texture.shape[0]
    x, y = uv[:, 0] * S, (1.0 - uv[:, 1]) * S
    pred = np.zeros(tid.shape + (3,))
    pred[hit] = sample_bilinear(result.texture, x, y)
    seen = np.zeros(tid.shape)
    seen[hit] = sample_bilinear(result.coverage, x, y)
    pred[seen <= 0] = 0.0
    return pred, seen


def prediction_error(vertices, triangles, tri_uvs, cameras, images, held, *, region, size=PREDICTION_SIZE,
                     face_mask=None, usable=None):
    """E_h: the mean squared sRGB error of photo ``held`` predicted from the others through a surface.

    The others are baked onto the surface (``core.texture.bake_texture``, the select bake,
    ``size``^2), the surface rendered with that texture through photo ``held``'s camera, levelled
    to it by one least-squares gain per channel, and compared over ``region``; a region pixel
    the surface does not cover, or covers where no other photo saw, counts as black.

    Parameters
    ----------
    vertices, triangles, tri_uvs : the surface and its per-triangle UVs ((M, 3, 2))
    cameras, images : every photo, ``held`` among them (linear light)
    held : the photo predicted
    region : (H, W) bool, the pixels of photo ``held`` scored (``seen_region``)
    size, face_mask : the bake's texture size and triangle selection (``bake_texture``)
    usable : list of (H, W) bool or None per photo: the others' are the bake's masks

    Returns
    -------
    float, the error (sRGB in [0, 1], squared, the mean of the channels); nan for an empty region

    Examples
    --------
    A photo predicted from itself and an identical twin has no error:

    >>> from core.camera import Camera
    >>> V = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float)
    >>> T = [[0, 1, 2], [0, 2, 3]]
    >>> uv = np.array([[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]], float)
    >>> cam = Camera(np.diag([1.0, -1.0, -1.0]), [0, 0, 5], 100, [32, 32], 64, 64)
    >>> photo = np.full((64, 64, 3), 0.3, np.float32)
    >>> region = seen_region(V, T, uv, [cam, cam], [photo, photo], 0, size=64)
    >>> float(prediction_error(V, T, uv, [cam, cam], [photo, photo], 0, region=region, size=64)) < 1e-8
    True
    """
    from .colour import linear_to_srgb

    if not np.any(region):
        return float("nan")
    pred, seen = _predict(vertices, triangles, tri_uvs, cameras, images, held, size, face_mask, usable)
    photo = np.asarray(images[held], np.float64)
    photo = np.repeat(photo[..., None], 3, axis=2) if photo.ndim == 2 else photo[..., :3]
    m = region & (seen > 0)
    if m.any():
        pred = pred * ((pred[m] * photo[m]).sum(axis=0) / np.maximum((pred[m] ** 2).sum(axis=0), 1e-12))
    diff = linear_to_srgb(np.clip(pred, 0, 1)) - linear_to_srgb(np.clip(photo, 0, 1))
    return float((diff[region] ** 2).mean())


def _held_at_working_resolution(vertices, cameras, images, usable, h):
    """The photos with photo h (and its usable mask) at its working resolution
    (``core.working_resolution``): it is only rendered and scored, and a rendering of a few
    megapixels per smoothness and held-out photo would cost more than the refinements."""
    from .working_resolution import working_mask, working_photo

    cam, image, b = working_photo(vertices, cameras[h], images[h])
    cameras, images = list(cameras), list(images)
    cameras[h], images[h] = cam, image
    if usable is not None:
        usable = list(usable)
        usable[h] = working_mask(usable[h], b, 1.0)
    return cameras, images, usable


def choose_smoothness(vertices, triangles, tri_uvs, cameras, images, *, choices=CHOICES, held_out=None,
                      size=PREDICTION_SIZE, face_mask=None, progress=None, **refine_options):
    """The smoothness among ``choices`` under which the refinement best predicts a photo held out.

    Parameters
    ----------
    vertices, triangles, cameras, images : as ``core.refine.refine_surface``
    tri_uvs : (M, 3, 2) per-triangle UVs, for the bakes that predict the held-out photos
    choices : the smoothness values tried
    held_out : the photos held out in turn (default ``held_out_photos``)
    size, face_mask : the bakes' texture size and triangle selection
    progress : ``progress(fraction, text)``; returning False cancels (``core.errors.Cancelled``)
    **refine_options : passed to every ``refine_surface`` (``fixed``, ``parts``, ...); per-photo
        lists (``masks``, ``usable``) are of all the photos and lose the held-out one's entry;
        ``usable`` also masks the bakes and the scored pixels (``seen_region``)

    Returns
    -------
    (float, dict) the chosen smoothness (the first of ``choices`` when nothing can be held out or
    scored) and {smoothness: mean PSNR_h in dB over the held-out photos}
    """
    choices = [float(c) for c in choices]
    held_out = held_out_photos(vertices, cameras) if held_out is None else list(held_out)
    if not held_out:
        return choices[0], {}
    psnr = {c: [] for c in choices}
    steps = len(choices) * len(held_out)
    for j, h in enumerate(held_out):
        keep = [k for k in range(len(cameras)) if k != h]
        options = dict(refine_options)
        for key in ("masks", "usable"):
            if options.get(key) is not None:
                options[key] = [options[key][k] for k in keep]
        scored_cameras, scored_images, usable = _held_at_working_resolution(vertices, cameras, images,
                                                                            refine_options.get("usable"), h)
        region = seen_region(vertices, triangles, tri_uvs, scored_cameras, scored_images, h, size=size,
                             face_mask=face_mask, usable=usable)
        for i, c in enumerate(choices):
            report_progress(progress, (j * len(choices) + i) / steps, f"smoothness {c:g}, photo {h + 1} held out")
            refined = refine_surface(vertices, triangles, [cameras[k] for k in keep], [images[k] for k in keep],
                                     smoothness=c, **options).vertices
            error = prediction_error(refined, triangles, tri_uvs, scored_cameras, scored_images, h, region=region,
                                     size=size, face_mask=face_mask, usable=usable)
            psnr[c].append(-10.0 * np.log10(max(error, 1e-12)) if np.isfinite(error) else np.nan)
    report_progress(progress, 1.0, "smoothness chosen")
    scores = {c: float(np.nanmean(v)) if np.isfinite(v).any() else float("nan") for c, v in psnr.items()}
    finite = [c for c in choices if np.isfinite(scores[c])]
    if not finite:
        return choices[0], scores
    return max(finite, key=lambda c: (scores[c], -choices.index(c))), scores
