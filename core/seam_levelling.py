"""Local colour levelling: a smooth gain field per photo against the reference (issue 15,
"Colour that matches the photos").

``core.texture.estimate_gains`` gives every photo one gain per channel. Real photos differ by
more than that: the light is not the same on the face from one photo to the next (a lamp near
the camera, a head turning under a fixed light, auto-exposure on a different background), so
after the global gains a photo can still be brighter than the reference on one cheek and darker
on the other; a seam between the labels of two photos (``core.labelling``) then shows as a step,
and a photo's region carries a shading the reference does not have. Waechter, Moehrle and
Goesele ("Let There Be Color!", ECCV 2014) add to their global adjustment a local one that
smooths the colour differences away from the seams (a Poisson solve along the seam edges). We
use the same idea in the form of a low-frequency gain field per photo, estimated over the whole
region the photo shares with the photos already levelled, as in the exposure/vignetting fields
of panorama stitching (Goldman 2010, "Vignette and exposure calibration and compensation",
IEEE PAMI 32(12)), with a normalised Gaussian instead of a parametric model.

The maths. Photos are levelled one after another, starting from the reference r (the set L =
{r}); the next is the photo with the largest overlap weight with L. For photo k, over the
texels p that k and L both see (weight m^k > ``min_weight`` and M_L = sum_{l in L} m^l >
``min_weight``), with C_L(p) = sum_l m^l g^l I^l(p) / M_L(p) the colour of the photos already
levelled (their fields applied) and the overlap weight w(p) = min(m^k(p), M_L(p)),

    r_k(p) = clip(log C_L(p) - log g^k I^k(p), -1, 1)            (per channel, linear light)

    F_k = G_sigma * (w r_k) / (G_sigma * w + epsilon),            epsilon = ``fade`` max(G_sigma * w)

and photo k's colours are multiplied by exp(F_k). G_sigma is a Gaussian of ``sigma`` texels over
the texture map (a low-pass: the field follows shading and exposure, not edges, so a
misregistered eye is not "levelled" into its neighbour's copy). Where photo k shares little or
nothing with L, G_sigma * w is small against epsilon and F_k fades to 0: photo k keeps its global
gain there, so a photo is never levelled by an extrapolation far from any evidence. The
logarithm makes the field a gain (exposure and white balance multiply light), the clip keeps
a few outliers (specular highlights, a photo's copy of an edge landing elsewhere) from pulling
the field. The reference keeps F_r = 0: the texture has its colours.

The fields are computed on a grid of at most ``max_side`` squared cells (block sums of the
texels) and interpolated bilinearly, like the texture's other low-pass maps: they are smooth.
``reference=None`` ("consensus" in ``core.texture.bake_texture``) levels every photo, the
reference too, to the weighted mean of all the photos instead.

Why it is not the default (measured, docs/benchmarks.md): the texture then carries the
reference's light everywhere. A left-out real photo (``bench/leave_one_out_real.py``,
multiview_dev) is predicted 0.3-0.8 dB better when its light is closer to the reference's than
to the labelled photos', and 1.8 dB worse when the reference is a side photo (median over the
views +0.8 dB, mean -0.25 dB); on 8 rendered views with a light at the camera
(``bench/leave_one_out_views.py``) the median is 0.2 dB lower and the lowest view 1.5 dB lower.
The consensus field was no better (-0.55, +0.53, -0.56 dB on the three real views). It is the
tool for a texture that must show one lighting without steps at the seams (an artist's
relightable map), not for predicting a photo whose light is unknown.
"""
import numpy as np

from .raster import sample_at_texels, sample_bilinear


def _cells(size, index, max_side):
    """Block side, grid side and the (x, y) grid coordinates and flat cell of texels ``index``."""
    block = max(1, -(-size // max_side))
    side = -(-size // block)
    rows, cols = np.divmod(np.asarray(index, dtype=np.int64), size)
    cell = (rows // block) * side + cols // block
    return block, side, (cols + 0.5) / block, (rows + 0.5) / block, cell


def _lowpass(cell, side, values, sigma_cells):
    """G * (sum of ``values`` per cell) on a side x side grid, per column of ``values``."""
    from scipy import ndimage

    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 1:
        values = values[:, None]
    out = np.empty((side, side, values.shape[1]))
    for c in range(values.shape[1]):
        grid = np.bincount(cell, weights=values[:, c], minlength=side * side).reshape(side, side)
        out[..., c] = ndimage.gaussian_filter(grid, sigma_cells, mode="constant", truncate=3.0)
    return out


def gain_fields(size, index, weights, colours, reference, sigma, *, min_weight=0.05, fade=0.05, max_side=256):
    """Log-gain fields F_k per photo (module docstring), as coarse grids.

    Parameters
    ----------
    size : S, the texture map's side
    index : (n,) flat indices of the covered texels in the S x S map
    weights : (K, n) the texture weights m^k
    colours : list of K (n, 3) linear colours of the photos at the texels, their global gains
        applied (NaN or any value where m^k = 0: not used there)
    reference : the photo the others are levelled to (its field is 0)
    sigma : the Gaussian's standard deviation in texels
    min_weight : the weight below which a photo does not count as seeing a texel here
    fade : epsilon as a fraction of the largest G * w: where the overlap's low-passed weight is
        below about this, the field fades to 0
    max_side : the fields' grid side at most (block sums of the texels)

    Returns
    -------
    list of K (side, side, 3) float32 log gains (zeros for the reference and photos with no
    overlap), and the block side (texels per grid cell)
    """
    weights = np.asarray(weights, dtype=np.float64)
    K, n = weights.shape
    block, side, _, _, cell = _cells(size, index, max_side)
    sigma_cells = max(float(sigma) / block, 0.5)
    fields = [np.zeros((side, side, 3), dtype=np.float32) for _ in range(K)]
    if K < 2:
        return fields, block
    seen = weights > min_weight
    if reference is None:
        return _consensus_fields(weights, colours, seen, cell, side, sigma_cells, fade, min_weight), block
    levelled = [int(reference)]
    acc = np.where(seen[reference, :, None], weights[reference, :, None] * np.nan_to_num(colours[reference]), 0.0)
    acc_w = np.where(seen[reference], weights[reference], 0.0)
    remaining = [k for k in range(K) if k != reference]
    while remaining:
        overlap = [float(np.minimum(weights[k], acc_w)[seen[k] & (acc_w > min_weight)].sum()) for k in remaining]
        k = remaining.pop(int(np.argmax(overlap)))
        colour_k = np.nan_to_num(np.asarray(colours[k], dtype=np.float64))
        both = seen[k] & (acc_w > min_weight) & np.all(colour_k > 1e-4, axis=1)
        if both.sum() >= 10:
            common = acc[both] / acc_w[both, None]
            ratio = np.log(np.maximum(common, 1e-4)) - np.log(colour_k[both])
            ratio = np.clip(ratio, -1.0, 1.0)
            w = np.minimum(weights[k, both], acc_w[both])
            num = _lowpass(cell[both], side, w[:, None] * ratio, sigma_cells)
            den = _lowpass(cell[both], side, w, sigma_cells)[..., 0]
            eps = fade * float(den.max()) if den.max() > 0 else 1.0
            fields[k] = (num / (den + eps)[..., None]).astype(np.float32)
        # Photo k joins the levelled set with its field applied.
        x, y = _texel_xy(size, index[seen[k]], block)
        levelled_k = colour_k[seen[k]] * np.exp(sample_bilinear(fields[k], x, y))
        acc[seen[k]] += weights[k, seen[k], None] * levelled_k
        acc_w[seen[k]] += weights[k, seen[k]]
        levelled.append(k)
    return fields, block


def _consensus_fields(weights, colours, seen, cell, side, sigma_cells, fade, min_weight):
    """Every photo levelled to the weighted mean of all: r_k = log C - log g^k I^k with
    C = sum_l m^l g^l I^l / sum_l m^l over the texels photo k and another photo see."""
    K = len(colours)
    col = [np.nan_to_num(np.asarray(c, dtype=np.float64)) for c in colours]
    w_seen = np.where(seen, weights, 0.0)
    total = w_seen.sum(axis=0)
    mean = sum(w_seen[k, :, None] * col[k] for k in range(K)) / np.maximum(total, 1e-12)[:, None]
    fields = []
    for k in range(K):
        both = seen[k] & ((seen.sum(axis=0) >= 2)) & np.all(col[k] > 1e-4, axis=1)
        if both.sum() < 10:
            fields.append(np.zeros((side, side, 3), dtype=np.float32))
            continue
        ratio = np.clip(np.log(np.maximum(mean[both], 1e-4)) - np.log(col[k][both]), -1.0, 1.0)
        w = np.minimum(weights[k, both], total[both] - weights[k, both])
        num = _lowpass(cell[both], side, w[:, None] * ratio, sigma_cells)
        den = _lowpass(cell[both], side, w, sigma_cells)[..., 0]
        eps = fade * float(den.max()) if den.max() > 0 else 1.0
        fields.append((num / (den + eps)[..., None]).astype(np.float32))
    return fields


def _texel_xy(size, texel_index, block):
    rows, cols = np.divmod(np.asarray(texel_index, dtype=np.int64), size)
    return (cols + 0.5) / block, (rows + 0.5) / block


def field_gains(field, size, texel_index, block):
    """(m, 3) float32 multipliers exp(F) of one photo's field at the texels ``texel_index``."""
    x, y = _texel_xy(size, texel_index, block)
    return np.exp(sample_bilinear(field, x, y)).astype(np.float32)


def photo_fields(size, index, weights, where_px, images, gains, reference, sigma, max_texels=300_000, **options):
    """``gain_fields`` from the bake's own data: each photo's visible texels and their pixel
    positions ``where_px`` (list of K (idx, px)), the photos (float32 linear, or uint8 sRGB as
    ``core.raster.sample_bilinear`` takes them) and their global ``gains``,
    on a regular subsample of at most ``max_texels`` of the n covered texels (the fields are
    smooth: a subsample gives the same low-pass)."""
    K, n = np.asarray(weights).shape
    sub = np.arange(0, n, max(1, n // max_texels))
    colours = [sample_at_texels(where_px[k], images[k], sub, gains[k]) for k in range(K)]
    return gain_fields(size, np.asarray(index)[sub], np.asarray(weights)[:, sub], colours, reference, sigma, **options)
