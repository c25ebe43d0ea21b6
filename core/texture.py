"""Texture extraction from photographs (Pighin et al. 1998, section 4; seed slides "Texture
Extraction" and "Weights").

For every texel p of the UV map the colour is the weighted mean of the photos,

    T(p) = sum_k m^k(p) g^k I^k(x^k, y^k) / sum_k m^k(p),     m^k(p) = F^k(p) P^k(p) S^k(p),

with (x^k, y^k) the projection of p's 3D point into photo k (``core.camera``), g^k photo k's
colour gain (below), and

- F^k, visibility: 1 if p is front-facing in photo k (n . d^k > 0), inside the photo and not
  hidden by another part of the mesh. Hidden is decided by a depth test against the whole mesh
  rendered from camera k into a z-buffer (``core.raster.depth_buffer``, at most
  ``zbuffer_size`` pixels on the longer side), with a tolerance ``depth_tolerance`` times the
  mesh's bounding-box diagonal plus a slope-scaled bias (1.5 buffer pixels times the tangent
  of the viewing angle, clamped at 10), so oblique surfaces do not shadow themselves.
- P^k, positional certainty: max(0, n . d^k), n the interpolated vertex normal, d^k the unit
  direction from p to camera k's centre. ``strictness`` is an exponent on it and
  ``min_certainty`` a threshold below which a photo does not count (remapped so the weight stays
  continuous): P' = max(0, (P - t) / (1 - t)) ** strictness. Higher values trade coverage for
  sharpness (oblique, blurred views count less).
  Texels closer than ``edge_margin`` photo pixels to a silhouette, a depth discontinuity of
  the z-buffer or the photo's border count as not visible too: there bilinear samples and the
  photo's own anti-aliasing mix in what lies behind.
- S^k, smoothness ("the weight map should vary smoothly"): a feather in texture space that
  ramps from 0 at the boundary of photo k's visible texels to 1 at ``feather`` times the map's
  side, a smoothstep of the Euclidean distance transform (scipy.ndimage; computed at most at
  512 x 512 and interpolated) to the nearest texel that photo k does not see and that another
  photo sees (a seam) or that no photo faces clear of its silhouettes (an outline: the top of
  the head, under the chin, where a fit a pixel off samples the background). Feathering in
  texture space, where the seams would show, keeps the blend smooth even where a grazing view
  compresses many texels into a few photo pixels. Where the face itself hides the surface from
  every photo (under the eyelids, inside the nostrils, between the lips) there is no seam to
  hide: the photos keep their weight up to the fill, which continues their colours.
  (Feathering towards those texels too faded every photo there into the fill, 82 texels wide at
  2048^2, wider than an eye: a photo baked alone and seen again through its own camera came
  back at 25.8-29.9 dB over the face, 29.7-34.4 dB without it; docs/benchmarks.md.)

Colours are sampled bilinearly in LINEAR light: from float arrays the caller converted with
``core.colour.srgb_to_linear``, or from 8-bit sRGB photos as read, whose sampled pixels are
linearised by table (the command line's way: a photo is not converted whole, where the bake
samples a fraction of it); the texture is written back with ``linear_to_srgb`` (blending is in
linear light, files are sRGB). Before blending, a
per-photo, per-channel gain is estimated from texels several photos see (median log ratios,
least squares over photo pairs, the reference photo keeping gain 1) and applied
(``equalise``; the reference is below).

Texels of a UV island no photo sees are filled by push-pull (Gortler et al. 1996) from their
neighbours; texels seen only faintly (total weight W = sum_k m^k below m0 = ``soft_weight``)
get (sum_k m^k I^k + (m0 - W) fill) / m0, so the photos fade into the fill instead of
switching abruptly. The same fill continues the colours ``padding`` texels beyond the islands
so bilinear filtering and mipmaps show no seams (without ``fill``: nearest island texel).
``coverage`` = 1 - prod_k (1 - m^k), 0 for unseen texels.

Photo selection (issue 15, the default ``blend="select"``): with real clicks or detections the
photos' copies of an eye or a lip line land a few texels apart, and the weighted mean above
shows them twice. So the weights m^k are not blended directly: they are the input of a
labelling that gives every triangle one photo (frontal, sharp, close, few seams and none where
the photos disagree; ``core.labelling``, after Waechter, Moehrle and Goesele 2014), and the
texture takes its detail from that photo, blended with its neighbours' photos only within a
narrow band (``band`` texels) at the seams, and its low frequencies from the same labels blurred
widely (a two-band Burt-Adelson blend, ``low_sigma``). ``blend="mean"`` is the weighted mean.

Colour levelling: the gains level every photo to one reference photo, per channel, the most
frontal by default (``frontal_photo``; ``reference`` to choose another), so the texture has
that photo's exposure and white balance. Or to a reference texture of the same UV space
(``reference_texture``: another session's bake, so that expression textures share the neutral
session's colour). Masks (``masks``, one per photo) leave regions of a
photo out (hair, glasses, a hand): there the photo counts as not seeing the surface.

View-dependent texturing (the seed's m^k = F^k P^k V^k): ``per_view=True`` also returns each
photo's own texture (its colours wherever m^k > 0, push-pull filled elsewhere) beside its
weight map m^k; a renderer blends them with ``core.view_dependent.view_weights``.
"""
from dataclasses import dataclass, field

import numpy as np

from .errors import InputError, report_progress
from .labelling import (_grid, texel_rows_cols, band_weights, colour_rows, label_cost, label_triangles, low_pass_rows,
                        triangle_adjacency, triangle_statistics, seam_triangles, wide_weights)
from .raster import depth_buffer, rasterise_uv, sample_at_texels, sample_bilinear
from .view_dependent import view_weights  # noqa: F401  (re-exported: the contract's name)
from .colour import linear_to_srgb, srgb_to_linear  # noqa: F401  (re-exported)
from .seam_levelling import field_gains, photo_fields


_TEXEL_BLOCK = 1 << 18  # texels per block of the per-photo visibility arithmetic


@dataclass
class BakeResult:
    """What ``bake_texture`` returns (all maps S x S, row 0 = the top of the image, v = 1).

    Attributes
    ----------
    texture : (S, S, 3) float32, linear light, filled and padded
    coverage : (S, S) float32 in [0, 1]: 1 - prod_k (1 - m^k); 0 where no photo sees the texel
    weights : (K, S, S) float32, each photo's weight m^k = F^k P^k S^k (not normalised)
    per_view_textures : list of K (S, S, 3) float32 or None
    gains : (K, 3) float64, the colour gains applied to each photo (all 1 without ``equalise``)
    island : (S, S) bool, texels inside a selected UV island
    triangle_map : (S, S) int64, triangle of each texel (index into the input triangles), -1 outside
    overlap_texels : int, texels covered by two or more selected triangles (overlapping UVs)
    overlap_triangles : (m,) int64, triangles involved in overlaps
    tile : int or None, the UDIM tile baked
    soft_weight : float, m0 of ``blend_weights``
    labels : (S, S) int64 or None, the photo each seen texel takes its detail from
        (``blend="select"``), -1 elsewhere
    reference : int or None, the photo the colour gains level the others to
    blend : "select" or "mean"
    texels : the covered texels' rows ``weights``, ``triangle_map`` and ``labels`` are made
        from, when first read (then kept)
    """

    texture: np.ndarray
    coverage: np.ndarray
    per_view_textures: list = None
    gains: np.ndarray = None
    island: np.ndarray = None
    overlap_texels: int = 0
    overlap_triangles: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    tile: int = None
    soft_weight: float = 0.0
    reference: int = None
    blend: str = "mean"
    # ``weights``, ``triangle_map`` and ``labels`` are made from the covered texels' rows when
    # first read: ``python -m core bake`` writes none of them (weights only with --per-view),
    # and 36 MB of maps at 1024^2 are not filled for nothing.
    texels: "_TexelRows" = field(default=None, repr=False, compare=False)

    @property
    def weights(self):
        return None if self.texels is None else self.texels.map("weights")

    @property
    def triangle_map(self):
        return None if self.texels is None else self.texels.map("triangle_map")

    @property
    def labels(self):
        return None if self.texels is None else self.texels.map("labels")

    def blend_weights(self):
        """(K, S, S): each photo's normalised weight m^k / sum_l m^l (0 where no photo sees).

        The texture's colour is sum_k m^k I^k / max(sum_k m^k, m0) plus, where the total
        weight is under m0 (``soft_weight``), (1 - sum_k m^k / m0) times the push-pull fill
        of the neighbours: texels seen only faintly fade into the fill instead of switching.
        """
        total = self.weights.sum(axis=0)
        return (self.weights / np.where(total > 0, total, 1.0)).astype(np.float32)


@dataclass
class _TexelRows:
    """Per covered texel (flat indices ``index`` into the S x S map): each photo's weight
    (K, n), the source triangle (n,) and the label (n,) or None; their S x S maps on demand."""

    size: int
    index: np.ndarray
    weights: np.ndarray
    triangle: np.ndarray
    label: np.ndarray = None
    made: dict = field(default_factory=dict)

    def map(self, name):
        if name not in ("weights", "triangle_map", "labels"):
            raise ValueError(f"no texel map {name!r}")
        if name not in self.made:
            S2 = self.size * self.size
            if name == "weights":
                out = np.zeros((len(self.weights), S2), dtype=np.float32)
                for k in range(len(self.weights)):
                    out[k][self.index] = self.weights[k]
                out = out.reshape(len(self.weights), self.size, self.size)
            elif self.label is None and name == "labels":
                out = None
            else:
                out = np.full(S2, -1, dtype=np.int64)
                out[self.index] = self.triangle if name == "triangle_map" else self.label
                out = out.reshape(self.size, self.size)
            self.made[name] = out
        return self.made[name]


# --------------------------------------------------------------------------------------------
# Geometry helpers


def vertex_normals(vertices, triangles):
    """Area-weighted unit vertex normals (N, 3) (zero for unused vertices)."""
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    fn = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])  # length = 2 * area
    n = np.zeros_like(v)
    for j in range(3):
        for c in range(3):
            n[:, c] += np.bincount(t[:, j], weights=fn[:, c], minlength=len(v))
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)


def udim_tile(tri_uvs):
    """UDIM tile number (1001 + u_tile + 10 v_tile) of each triangle, by its UV centroid."""
    c = np.asarray(tri_uvs, dtype=np.float64).mean(axis=1)
    return (1001 + np.floor(c[:, 0]) + 10 * np.floor(c[:, 1])).astype(np.int64)


def udim_tiles(tri_uvs):
    """The sorted UDIM tiles the triangles use (1001 is the [0, 1] tile)."""
    return sorted(int(t) for t in np.unique(udim_tile(tri_uvs)))


def cylindrical_uvs(vertices, up_axis="z"):
    """Per-vertex UVs (N, 2) of a cylindrical map around the mesh's vertical axis (as the paper).

    The axis is vertical (``up_axis`` "z": Blender's Z up, face toward -Y; "y": Y up, face
    toward +Z, as OBJ files from other tools) through the bounding box's centre. u is the
    azimuth, u = 0.5 + atan2(lateral, forward) / (2 pi), so the face's front is the middle of the
    map and the seam at the back of the head; v is the height, from 0 (lowest vertex) to 1.

    Examples
    --------
    >>> cylindrical_uvs(np.array([[0.0, -1, 0], [0.0, 1, 1], [1.0, 0, 0.5], [-1.0, 0, 0.5]]))
    array([[0.5 , 0.  ],
           [1.  , 1.  ],
           [0.75, 0.5 ],
           [0.25, 0.5 ]])
    """
    v = np.asarray(vertices, dtype=np.float64)
    if up_axis not in ("z", "y"):
        raise InputError(f"up axis must be 'z' or 'y', got {up_axis!r}")
    centre = (v.min(axis=0) + v.max(axis=0)) / 2.0
    d = v - centre
    if up_axis == "z":
        height, lateral, forward = v[:, 2], d[:, 0], -d[:, 1]
    else:
        height, lateral, forward = v[:, 1], d[:, 0], d[:, 2]
    u = 0.5 + np.arctan2(lateral, forward) / (2.0 * np.pi)
    span = height.max() - height.min()
    vv = (height - height.min()) / (span if span > 0 else 1.0)
    return np.column_stack([u, vv])


def cylindrical_tri_uvs(vertices, triangles, up_axis="z"):
    """Corner UVs (M, 3, 2) of the cylindrical map, with triangles across the seam unwrapped.

    A triangle whose corners straddle the seam (u spread > 0.5) gets 1 added to its corners'
    small u, so it is contiguous (u up to 1.5; ``bake_texture(tile=None)`` wraps it around).
    """
    uv = cylindrical_uvs(vertices, up_axis)[np.asarray(triangles, dtype=np.int64)]
    u = uv[..., 0]
    wrap = (u.max(axis=1) - u.min(axis=1)) > 0.5
    u[wrap] = np.where(u[wrap] < 0.5, u[wrap] + 1.0, u[wrap])
    return uv


def pixels_per_texel(vertices, triangles, tri_uvs, camera, size):
    """Per triangle, photo pixels per texel along a side: sqrt(projected area / UV area in texels).

    Where the mesh is seen at less than one pixel per texel the texture is blurrier than its
    resolution (the benchmark excludes such texels). Triangles behind the camera give 0.
    """
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    p = camera.project(v)[t]
    z = camera.to_camera(v)[:, 2][t]
    uv = np.asarray(tri_uvs, dtype=np.float64) * size

    def area(c):
        return 0.5 * np.abs((c[:, 1, 0] - c[:, 0, 0]) * (c[:, 2, 1] - c[:, 0, 1])
                            - (c[:, 2, 0] - c[:, 0, 0]) * (c[:, 1, 1] - c[:, 0, 1]))

    a_uv = area(uv)
    ratio = np.sqrt(np.divide(area(p), a_uv, out=np.zeros(len(t)), where=a_uv > 0))
    ratio[(z <= 0).any(axis=1)] = 0.0
    return ratio


# --------------------------------------------------------------------------------------------
# Image-space helpers


def _smoothstep(x):
    x = np.minimum(np.maximum(x, 0.0), 1.0)  # (as np.clip, which is slower on numpy 1.x)
    return x * x * (3.0 - 2.0 * x)


def _distance_f32(mask):
    """``scipy.ndimage.distance_transform_edt(mask).astype(np.float32)``, the same floats, from
    its feature transform: the squared distances are integers, exact in float32 below 2^24,
    and a float32 square root of an exact value is the float64 one rounded to float32 (double
    rounding is innocuous for the square root, 53 >= 2 x 24 + 2 bits), so only the float64
    temporaries go (a third of the time at 512^2). ``mask`` needs a False somewhere."""
    from scipy import ndimage

    if 2 * max(mask.shape) ** 2 >= 2**24:  # (larger than any grid here)
        return ndimage.distance_transform_edt(mask).astype(np.float32)
    rows, cols = ndimage.distance_transform_edt(mask, return_distances=False, return_indices=True)
    rows -= np.arange(mask.shape[0], dtype=rows.dtype)[:, None]
    cols -= np.arange(mask.shape[1], dtype=cols.dtype)
    rows *= rows
    cols *= cols
    rows += cols
    return np.sqrt(rows.astype(np.float32))


def _edge_distance(zbuf, tolerance):
    """Distance in buffer pixels to the nearest edge pixel (``_edges``) of the mesh's image
    (Euclidean distance transform); inf if there is none."""
    from scipy import ndimage

    edge = _edges(zbuf, tolerance)
    if not edge.any():
        return np.full(zbuf.shape, np.inf, dtype=np.float32)
    return ndimage.distance_transform_edt(~edge).astype(np.float32)


def _edge_clear(zbuf, tolerance, margin, depth_jumps=True):
    """(H, W) bool: pixels farther than ``margin`` buffer pixels from every edge pixel, i.e.
    ``_edge_distance(zbuf, tolerance) > margin`` (float32, as there), without the distance
    transform: the edges dilated by the disk of integer offsets whose float32 length is at
    most ``margin`` (a few pixels), inverted."""
    from scipy import ndimage

    edge = _edges(zbuf, tolerance, depth_jumps)
    if not edge.any():
        return np.ones(zbuf.shape, dtype=bool)
    r = max(0, int(np.ceil(margin)))
    dy, dx = np.mgrid[-r:r + 1, -r:r + 1]
    disk = ~(np.sqrt(dy * dy + dx * dx).astype(np.float32) > np.float32(margin))
    if not disk.any():
        return np.ones(zbuf.shape, dtype=bool)
    return ~_dilate_by_rows(edge, disk)


def _clear_depths(zbuf, tolerance, margin, depth_jumps=True):
    """(H * W,) float32: the z-buffer where its pixel is clear of edges (``_edge_clear``), -inf
    (nothing passes the depth test) where it is not, +inf where it is clear and empty.

    Edges lie on the mesh's pixels, so everything farther than the disk's radius from their
    bounding box is clear and empty (+inf): the edge maps are made over that box, a ring of
    the radius plus one pixel around it, only (the head fills about half of a photo's frame).
    """
    h, w = zbuf.shape
    out = np.full(h * w, np.inf, dtype=np.float32)
    rows = np.flatnonzero(np.isfinite(zbuf).any(axis=1))
    if len(rows) == 0:
        return out
    cols = np.flatnonzero(np.isfinite(zbuf[rows[0]:rows[-1] + 1]).any(axis=0))
    ring = max(0, int(np.ceil(margin))) + 1
    r0, r1 = max(0, rows[0] - ring), min(h, rows[-1] + 1 + ring)
    c0, c1 = max(0, cols[0] - ring), min(w, cols[-1] + 1 + ring)
    box = zbuf[r0:r1, c0:c1]
    # The box's own border is the photo's only where the box reaches it; elsewhere it is empty
    # ring, where ``_edges`` marks nothing.
    clear = np.where(_edge_clear(box, tolerance, margin, depth_jumps), box, -np.inf).astype(np.float32)
    out.reshape(h, w)[r0:r1, c0:c1] = clear
    return out


def _dilate_by_rows(mask, disk):
    """``scipy.ndimage.binary_dilation(mask, structure=disk)`` for a disk (each row of it one
    centred run of offsets): the union over the disk's rows dy of ``mask`` dilated
    horizontally by that row's half-width (ORs of shifted slices) and shifted by dy; a few
    passes over the mask instead of one per offset of the structure."""
    h, w = mask.shape
    r = disk.shape[0] // 2
    out = np.zeros_like(mask)
    widened = {0: mask}
    for half in sorted({int(row.sum()) // 2 for row in disk if row.any()}):
        if half in widened:
            continue
        prev = max(k for k in widened if k < half)
        grown = widened[prev].copy()
        for step in range(prev + 1, half + 1):  # grow one column at a time on both sides
            grown[:, step:] |= mask[:, :w - step] if step < w else False
            grown[:, :w - step] |= mask[:, step:] if step < w else False
        widened[half] = grown
    for dy in range(-r, r + 1):
        row = disk[dy + r]
        if not row.any():
            continue
        src = widened[int(row.sum()) // 2]
        if dy >= 0:
            out[dy:] |= src[:h - dy] if dy < h else False
        else:
            out[:h + dy] |= src[-dy:]
    return out


def _edges(zbuf, tolerance, depth_jumps=True):
    """(H, W) bool: silhouette, depth discontinuity (unless not ``depth_jumps``) and border
    pixels of the mesh's image.

    A depth discontinuity is a step between neighbouring pixels larger than ``tolerance`` and
    more than three times the smaller of the steps on either side of it: an oblique but smooth
    surface has large, similar steps and no edge, an occluding contour one isolated jump.
    """

    finite = np.isfinite(zbuf)
    edge = np.zeros_like(finite)
    # Silhouettes: surface pixels next to empty ones.
    for axis in (0, 1):
        fa = finite[:-1] if axis == 0 else finite[:, :-1]  # (views, not copies)
        fb = finite[1:] if axis == 0 else finite[:, 1:]
        sil = fa != fb
        if axis == 0:
            edge[:-1] |= sil & fa
            edge[1:] |= sil & fb
        else:
            edge[:, :-1] |= sil & fa
            edge[:, 1:] |= sil & fb
    # Depth discontinuities between surface pixels.
    z = np.where(finite, zbuf, np.nan)
    for axis in ((0, 1) if depth_jumps else ()):
        step = np.abs(np.diff(z, axis=axis))
        n = step.shape[axis]
        if n < 1:
            continue
        # The steps with a NaN before the first and after the last (np.pad's, without its overhead).
        shape = list(step.shape)
        shape[axis] += 2
        padded = np.empty(shape, dtype=step.dtype)
        if axis == 0:
            padded[0], padded[-1], padded[1:-1] = np.nan, np.nan, step
        else:
            padded[:, 0], padded[:, -1], padded[:, 1:-1] = np.nan, np.nan, step
        before = padded[0:n] if axis == 0 else padded[:, 0:n]
        after = padded[2:n + 2] if axis == 0 else padded[:, 2:n + 2]
        with np.errstate(invalid="ignore"):
            # Neighbouring steps: nan (at the border or next to empty pixels) counts as no info.
            smaller = np.fmin(before, after)
            jump = (step > tolerance) & ~(step <= 3.0 * smaller)
        if axis == 0:
            edge[:-1] |= jump
            edge[1:] |= jump
        else:
            edge[:, :-1] |= jump
            edge[:, 1:] |= jump
    # The photo's border is a visibility boundary too.
    edge[0, :] |= finite[0, :]
    edge[-1, :] |= finite[-1, :]
    edge[:, 0] |= finite[:, 0]
    edge[:, -1] |= finite[:, -1]
    return edge


def _texture_feather(size, island, visible_index, width_texels, max_side=512):
    """S^k at the visible texels: smoothstep(distance to the nearest island texel not visible /
    width), the distance transform taken at most at ``max_side`` squared and interpolated."""
    from scipy import ndimage

    invisible = island.copy().reshape(-1)
    invisible[visible_index] = False
    if not invisible.any():
        return np.ones(len(visible_index), dtype=np.float32)
    block = max(1, size // max_side)
    inv = invisible.reshape(size, size)
    if block > 1:
        s = size // block
        inv = inv[: s * block, : s * block].reshape(s, block, s, block).any(axis=(1, 3))
    dist = ndimage.distance_transform_edt(~inv).astype(np.float32) * block
    out = np.ones(len(visible_index), dtype=np.float32)
    # Most texels lie far from any boundary (weight 1): interpolate only near ones, those whose
    # coarse cell dist[min(r // block, s - 1), min(c // block, s - 1)] is within reach; the test
    # is made per cell and spread to the full map once, one flat gather per texel.
    s = dist.shape[0]
    cell = np.minimum(np.arange(size) // block, s - 1)
    near_cell = dist < width_texels + 2.0 * block
    near = np.flatnonzero(np.take(near_cell[cell][:, cell].reshape(-1), visible_index))
    rows, cols = np.divmod(visible_index[near], size)
    d = sample_bilinear(dist, (cols + 0.5) / block, (rows + 0.5) / block)
    # Within a block of an invisible texel the coarse distance says 0: subtract the block's
    # half-diagonal so the ramp starts at the boundary, not one block inside.
    d = np.maximum(d - 0.5 * block, 0.0) if block > 1 else d
    out[near] = _smoothstep(d / max(width_texels, 1e-9))
    return out


def push_pull(values, known, levels=None):
    """Fill unknown texels smoothly from known ones (push-pull, Gortler et al. 1996).

    values : (S, S, C) float, known : (S, S) bool or weights in [0, 1]. Push: average the known
    values down a pyramid of 2 x 2 blocks; pull: fill each level's gaps from the next coarser
    level, upsampled and smoothed. Known texels keep their values.
    """
    from scipy import ndimage

    values = np.asarray(values, dtype=np.float32)
    w = np.clip(np.asarray(known, dtype=np.float32), 0.0, 1.0)
    if w.max() <= 0:
        return values.copy()
    pyramid = []
    v = values * w[..., None]
    while True:
        pyramid.append((v, w))
        h, wd = w.shape
        if max(h, wd) <= 1 or (levels is not None and len(pyramid) > levels):
            break
        ph, pw = h % 2, wd % 2
        if ph or pw:
            v = np.pad(v, ((0, ph), (0, pw), (0, 0)))
            w = np.pad(w, ((0, ph), (0, pw)))
        # The 2 x 2 block sums, as strided slices added in the order of numpy's
        # reshape(...).sum(axis=(1, 3)) (the same floats; the reduction over the two short axes
        # is several times slower).
        ws = (w[0::2, 0::2] + w[0::2, 1::2]) + (w[1::2, 0::2] + w[1::2, 1::2])
        vs = ((v[0::2, 0::2] + v[0::2, 1::2]) + v[1::2, 0::2]) + v[1::2, 1::2]
        # Normalised colour times min(1, weight): partially known blocks stay partially known.
        colour = np.divide(vs, ws[..., None], out=np.zeros_like(vs), where=ws[..., None] > 0)
        w = np.minimum(ws, 1.0)
        v = colour * w[..., None]
    # Pull: from coarse to fine.
    v, w = pyramid[-1]
    colour = np.divide(v, w[..., None], out=np.zeros_like(v), where=w[..., None] > 0)
    for v_f, w_f in reversed(pyramid[:-1]):
        h, wd = w_f.shape
        up = np.repeat(np.repeat(colour, 2, axis=0), 2, axis=1)[:h, :wd]
        up = ndimage.uniform_filter(up, size=(3, 3, 1), mode="nearest")
        known_colour = np.divide(v_f, w_f[..., None], out=np.zeros_like(v_f), where=w_f[..., None] > 0)
        colour = known_colour * w_f[..., None] + up * (1.0 - w_f[..., None])
    out = colour.astype(np.float32)
    exact = np.asarray(known) >= 1 if np.asarray(known).dtype != bool else np.asarray(known)
    # (Not out[exact] = values[exact]: that boolean-mask assignment takes 22 ms, not 4, at 1024^2.)
    np.copyto(out, values, where=exact[..., None])
    return out


def _fill(image, known, region, max_side=512):
    """Push-pull fill of ``image`` where ``known`` < 1 inside ``region``; for maps larger than
    ``max_side`` the pyramid starts from block averages at that size and its result is
    interpolated bilinearly (the fill is smooth, so nothing is lost)."""
    size = image.shape[0]
    block = size // max_side if size % max_side == 0 and image.shape[0] == image.shape[1] else 1
    if block <= 1:
        return push_pull(image, known)
    w = np.asarray(known, dtype=np.float32)
    s = size // block
    ws = w.reshape(s, block, s, block).sum(axis=(1, 3))
    vs = (image * w[..., None]).reshape(s, block, s, block, 3).sum(axis=(1, 3))
    colour = np.divide(vs, ws[..., None], out=np.zeros_like(vs), where=ws[..., None] > 0)
    coarse = push_pull(colour, np.minimum(ws / (block * block) * 4.0, 1.0))
    need = np.flatnonzero((region & (w < 1)).reshape(-1))
    rows, cols = np.divmod(need, size)
    filled = sample_bilinear(coarse, (cols + 0.5) / block, (rows + 0.5) / block)
    out = image.reshape(-1, 3).copy()
    wn = w.reshape(-1)[need][:, None]
    out[need] = out[need] * wn + filled * (1.0 - wn)
    return out.reshape(image.shape)


def _filled_texels(size, index, rows, known, region, grid):
    """``_fill`` of the map holding ``rows`` (3, n) at the texels ``index`` with confidence
    ``known`` (n,), for a coarse grid ``grid`` (``core.labelling._grid``) whose block is
    ``_fill``'s: the block sums come from the texel lists (one bincount per channel) instead of
    the full maps, and the map is made once. (S, S, 3) float32, 0 outside ``region``."""
    block, s, cell = grid[0], grid[1], grid[4]
    S2 = size * size
    out = np.zeros((S2, 3), dtype=np.float32)
    for c in range(3):
        out[index, c] = rows[c]
    known = np.asarray(known, dtype=np.float32)
    ws = np.bincount(cell, weights=known, minlength=s * s).astype(np.float32).reshape(s, s)
    vs = np.empty((s, s, 3), dtype=np.float32)
    for c in range(3):
        vs[..., c] = np.bincount(cell, weights=rows[c] * known, minlength=s * s).reshape(s, s)
    colour = np.divide(vs, ws[..., None], out=np.zeros_like(vs), where=ws[..., None] > 0)
    coarse = push_pull(colour, np.minimum(ws / (block * block) * 4.0, 1.0))
    kmap = np.zeros(S2, dtype=np.float32)
    kmap[index] = known
    need = np.flatnonzero(region.reshape(-1) & (kmap < 1))
    r, c = np.divmod(need, size)
    filled = sample_bilinear(coarse, (c + 0.5) / block, (r + 0.5) / block)
    wn = kmap[need][:, None]
    out[need] = out[need] * wn + filled * (1.0 - wn)
    return out.reshape(size, size, 3)


def pad_islands(image, island, padding):
    """Copy each island's border texels outward by ``padding`` texels (nearest island texel)."""
    from scipy import ndimage

    if padding <= 0 or island.all() or not island.any():
        return image
    dist, (iy, ix) = ndimage.distance_transform_edt(~island, return_indices=True)
    ring = (dist > 0) & (dist <= padding)
    out = image.copy()
    out[ring] = image[iy[ring], ix[ring]]
    return out


def estimate_gains(samples, weights, reference=None, min_common=50):
    """Per-photo colour gains g^k (K, 3) that make the photos agree where they overlap.

    samples : list of K (n, 3) linear colours of the same n texels (NaN where unseen),
    weights : (K, n) the photos' weights there. For every pair of photos seeing at least
    ``min_common`` common texels (weight > 0, colour > 1e-3), r_kl = median(log I^k - log I^l);
    then log g^k - log g^l = -r_kl is solved by weighted least squares, with
    log g^ref = 0 for the reference photo (default: the largest total weight). Photos with no
    overlap path to the reference keep gain 1.
    """
    K = len(samples)
    gains = np.ones((K, 3))
    if K < 2:
        return gains
    weights = np.asarray(weights)
    if reference is None:
        reference = int(np.argmax(weights.sum(axis=1)))
    # Log colours as channel rows (K of (3, n)): the medians below partition contiguous rows.
    # Only the usable texels' logs are computed (the medians below read no others); the test is
    # on each texel's darkest channel (two minimums: min(axis=1) over 3 columns is slow), in
    # float64 as the logs are.
    logs, usable = [], []
    for k in range(K):
        s = np.asarray(samples[k]).reshape(-1, 3)
        darkest = np.minimum(np.minimum(s[:, 0], s[:, 1]), s[:, 2]).astype(np.float64)
        ok = (weights[k] > 0) & (darkest > 1e-3)
        at = np.flatnonzero(ok)
        log_k = np.zeros((3, len(s)))
        for c in range(3):
            log_k[c, at] = np.log(s[:, c].take(at).astype(np.float64))
        logs.append(log_k)
        usable.append(ok)
    rows, rhs, wts = [], [], []
    for k in range(K):
        for l in range(k + 1, K):
            both = np.flatnonzero(usable[k] & usable[l])
            n = len(both)
            if n < min_common:
                continue
            r = np.median(logs[k][:, both] - logs[l][:, both], axis=1, overwrite_input=True)
            row = np.zeros(K)
            row[k], row[l] = 1.0, -1.0
            rows.append(row)
            rhs.append(-r)
            wts.append(np.sqrt(n))
    if not rows:
        return gains
    A = np.array(rows) * np.array(wts)[:, None]
    b = np.array(rhs) * np.array(wts)[:, None]
    # Connected component of the reference in the overlap graph.
    adjacency = np.abs(np.array(rows)).T @ np.abs(np.array(rows)) > 0
    reach = np.zeros(K, bool)
    reach[reference] = True
    for _ in range(K):
        reach = reach | (adjacency[reach].any(axis=0))
    anchor = np.zeros((1, K))
    anchor[0, reference] = 1e3 * max(1.0, float(np.max(wts)))
    for k in np.flatnonzero(~reach):
        extra = np.zeros((1, K))
        extra[0, k] = 1e3 * max(1.0, float(np.max(wts)))
        anchor = np.vstack([anchor, extra])
    A = np.vstack([A, anchor])
    b = np.vstack([b, np.zeros((len(anchor), 3))])
    log_g = np.linalg.lstsq(A, b, rcond=None)[0]
    return np.exp(log_g)


# --------------------------------------------------------------------------------------------
# Per-texel geometry and per-photo visibility (the bake's inner loops)

_VIS_BLOCK = 1 << 16  # texels per block of the visibility arithmetic (temporaries stay in cache)


@dataclass
class _TexelPoints:
    """The covered texels' surface points, as rows of contiguous float32 (structure of arrays).

    p1 : (4, n) the 3D point p and a row of ones: one matrix product (R | t) p1 gives the
        camera coordinates of every texel at once
    normal : (3, n) the unit interpolated normal n
    n_dot_p : (n,) n . p (so n . (C - p) = C . n - n . p is a matrix product too)
    """

    p1: np.ndarray
    normal: np.ndarray
    n_dot_p: np.ndarray


def _texel_points(V, N, tris, texel_triangle, bary):
    """``_TexelPoints`` of texels with barycentric coordinates ``bary`` (n, 3) in the triangles
    ``texel_triangle`` (n,): p = sum_j b_j V_j, n = normalised sum_j b_j N_j (float32)."""
    n = len(texel_triangle)
    Vt = np.ascontiguousarray(V.T, dtype=np.float32)
    Nt = np.ascontiguousarray(N.T, dtype=np.float32)
    corners_t = np.ascontiguousarray(np.asarray(tris).T)
    p1 = np.empty((4, n), dtype=np.float32)
    p1[3] = 1.0
    normal = np.empty((3, n), dtype=np.float32)
    n_dot_p = np.empty(n, dtype=np.float32)
    for begin in range(0, n, _TEXEL_BLOCK):  # in cache-sized blocks
        part = slice(begin, begin + _TEXEL_BLOCK)
        tri = texel_triangle[part]
        corner = [corners_t[j].take(tri) for j in range(3)]
        b = [bary[part, j].astype(np.float32) for j in range(3)]
        for rows, out in ((Vt, p1), (Nt, normal)):
            for c in range(3):
                acc = rows[c].take(corner[0])
                acc *= b[0]
                for j in (1, 2):
                    acc += rows[c].take(corner[j]) * b[j]
                out[c, part] = acc
        nm = normal[:, part]
        length = np.sqrt(nm[0] * nm[0] + nm[1] * nm[1] + nm[2] * nm[2])
        nm /= np.where(length > 0, length, 1.0)
        pt = p1[:3, part]
        n_dot_p[part] = nm[0] * pt[0] + nm[1] * pt[1] + nm[2] * pt[2]
    return _TexelPoints(p1, normal, n_dot_p)


def _visible_texels(points, texel_ok, cam, zclear, bw, bh, scale, tolerance, allowed=None, faced=None,
                    faced_clear=None):
    """The texels photo ``cam`` sees: (indices (m,) int64, photo pixels (m, 2) float32,
    positional certainty n . d (m,) float32), in ascending order.

    A texel is seen when its triangle may face the camera (``texel_ok``), it lies in front of
    the camera and inside the photo, faces the camera (n . d > 0, d the unit direction to the
    camera's centre C), passes the depth test against ``zclear`` (the z-buffer, flat, bw x bh
    pixels at ``scale`` of the photo's; -inf where the pixel is too close to an edge) with the
    slope-scaled bias of ``bake_texture``'s docstring, and ``allowed`` (the mask's clearance,
    or None) is True at its pixel. Camera coordinates x_c = R p + t come from one matrix
    product per block of texels; n . d = (C . n - n . p) / |x_c| (|C - p| = |x_c|).
    ``faced``: an (n,) bool array, set True at the texels that face the camera inside the photo
    clear of its silhouettes (``faced_clear``: ``_clear_depths`` of the silhouettes only), before
    the depth test: those the photo would see but for an occluder or a depth jump's margin.
    """
    n = points.p1.shape[1]
    Rt = np.hstack([cam.R, cam.t[:, None]]).astype(np.float32)  # (3, 4): x_c = Rt p1
    centre = cam.center.astype(np.float32)
    f = np.float32(cam.focal_px)
    cx, cy = (np.float32(c) for c in cam.principal_point)
    width, height = np.float32(cam.width), np.float32(cam.height)
    sx, sy = np.float32(bw / cam.width), np.float32(bh / cam.height)
    pixel_scale = np.float32(1.0 / (cam.focal_px * scale))
    parts = []
    for begin in np.flatnonzero(np.add.reduceat(texel_ok, np.arange(0, n, _VIS_BLOCK))) * _VIS_BLOCK:
        part = slice(begin, begin + _VIS_BLOCK)
        xc = Rt @ points.p1[:, part]
        facing = centre @ points.normal[:, part]
        facing -= points.n_dot_p[part]
        ok = np.flatnonzero(texel_ok[part] & (xc[2] > 0) & (facing > 0))
        if len(ok) == 0:
            continue
        x, y, z = xc[0].take(ok), xc[1].take(ok), xc[2].take(ok)
        inv_z = f / z
        u = x * inv_z
        u += cx
        v = y * inv_z
        v += cy
        inside = np.flatnonzero((u >= 0) & (u <= width) & (v >= 0) & (v <= height))
        if len(inside) < len(ok):  # (most blocks lie wholly inside the photo: no copies then)
            ok, u, v, z = ok[inside], u[inside], v[inside], z[inside]
            x, y = x[inside], y[inside]
        cos = facing.take(ok) / np.sqrt(x * x + y * y + z * z)
        bx = np.minimum((u * sx).astype(np.int32), bw - 1)
        by = np.minimum((v * sy).astype(np.int32), bh - 1)
        # Slope-scaled depth bias (as in shadow mapping): the z-buffer pixel a texel falls in
        # samples the surface up to 1.5 buffer pixels away, whose depth differs by up to
        # 1.5 * pixel size * tan(angle between the view ray and the normal).
        c = np.clip(cos, np.float32(0.1), np.float32(1.0))
        bias = np.sqrt(np.float32(1.0) - c * c)
        bias /= c
        bias *= z
        bias *= np.float32(1.5) * pixel_scale
        bias += np.float32(tolerance)
        at = by * np.int32(bw) + bx
        if faced is not None:
            faced[ok[faced_clear.take(at) != -np.inf] + begin] = True
        bias += zclear.take(at)
        # Not too close to a silhouette, depth jump or the photo's border (zclear -inf there).
        keep = np.flatnonzero(z <= bias)
        if len(keep) < len(ok):
            ok, u, v, cos = ok[keep], u[keep], v[keep], cos[keep]
        if allowed is not None:
            # Nor to a region the photo's mask excludes (hair, glasses, a hand).
            mx = np.minimum(u.astype(np.int64), cam.width - 1)
            my = np.minimum(v.astype(np.int64), cam.height - 1)
            keep = allowed[my, mx]
            ok, u, v, cos = ok[keep], u[keep], v[keep], cos[keep]
        parts.append((ok + begin, u, v, cos))
    if not parts:
        return np.zeros(0, np.int64), np.zeros((0, 2), np.float32), np.zeros(0, np.float32)
    idx = np.concatenate([q[0] for q in parts]).astype(np.int64, copy=False)
    px = np.empty((len(idx), 2), dtype=np.float32)
    px[:, 0] = np.concatenate([q[1] for q in parts])
    px[:, 1] = np.concatenate([q[2] for q in parts])
    return idx, px, np.concatenate([q[3] for q in parts])


class _FeatherCells:
    """S^k of ``bake_texture`` for any photo's visible texels, from per-texel tables made once:
    the distance transform runs on a coarse grid (at most ``max_side`` squared), a coarse cell
    being invisible when it holds a texel that can be a boundary (an island texel, or one that
    ``count_boundary`` counts) and that the photo does not see (counted with ``np.bincount``,
    instead of marking a full S x S map per photo)."""

    def __init__(self, size, index, max_side=512, grid=None):
        self.size, self.index = size, index
        self.block = block = max(1, size // max_side)
        self.side = s = size // block
        if grid is not None and grid[0] == block:
            # ``core.labelling._grid``'s cells are these when the block divides the size.
            rows, cols, self.cell = grid[2], grid[3], grid[4]
            self.crop_cell = self.cell
        else:
            coarse = np.arange(size) // block
            rows, cols = texel_rows_cols(size, index)
            r, c = coarse[rows], coarse[cols]
            # Cells of the cropped s*block square (texels beyond it, when block does not divide
            # the size, go to a spare bin s*s and count for nothing), and the clamped cell.
            self.crop_cell = np.where((r < s) & (c < s), r * s + c, s * s).astype(np.int32)
            self.cell = (np.minimum(r, s - 1) * s + np.minimum(c, s - 1)).astype(np.int32)
        self.rows, self.cols = rows, cols
        self.boundary_count = np.bincount(self.crop_cell, minlength=s * s + 1)

    def count_boundary(self, counted):
        """Only the texels ``counted`` ((n,) bool) can be a photo's boundary from now on (the
        island's texels are, until this is called)."""
        self.boundary_count = np.bincount(self.crop_cell[counted], minlength=self.side * self.side + 1)

    def feather(self, visible, width_texels):
        """(m,) float32 weights of the visible texels (indices into ``index``): the smoothstep
        of their distance to the nearest texel not visible, over ``width_texels``: of the
        islands, or of the texels ``count_boundary`` was given."""
        out = np.ones(len(visible), dtype=np.float32)
        if len(visible) == len(self.index) or len(visible) == 0:  # every island texel is visible, or none
            return out
        s, block = self.side, self.block
        seen = np.bincount(self.crop_cell.take(visible), minlength=s * s + 1)
        # Cells holding a texel that counts and that this photo does not see.
        inv = (self.boundary_count > seen)[: s * s].reshape(s, s)
        # The distances matter below ``reach`` texels only, and only at the cells of visible texels
        # and the cells next to them (their bilinear samples, up to 1.5 cells farther): the
        # distance transform runs on the box of those cells widened by ``reach`` plus three cells,
        # which holds every invisible cell that near, so its distances there are the whole map's
        # (and so the weights, bit for bit). Elsewhere: inf, never sampled. A side photo's box is
        # a half to two thirds of the map.
        reach = width_texels + 2.0 * block
        if seen[s * s] > 0:
            # Visible texels beyond the cropped square (the block does not divide the size) sample
            # the clamped cells of its last rows and columns: the whole map, as before.
            r0, r1, c0, c1 = 0, s, 0, s
        else:
            has_seen = (seen[: s * s] > 0).reshape(s, s)
            r_any, c_any = np.flatnonzero(has_seen.any(axis=1)), np.flatnonzero(has_seen.any(axis=0))
            margin = int(np.ceil(reach / block)) + 3
            r0, r1 = max(r_any[0] - margin, 0), min(r_any[-1] + 1 + margin, s)
            c0, c1 = max(c_any[0] - margin, 0), min(c_any[-1] + 1 + margin, s)
        dist = np.full((s, s), np.inf, dtype=np.float32)
        box = inv[r0:r1, c0:c1]
        # Without an invisible cell in the box none is that near: every weight stays 1. (On a map
        # with none at all, scipy's transform measures from beyond its corner, which the
        # whole-map transform used here before gave the bake.)
        if box.any():
            dist[r0:r1, c0:c1] = _distance_f32(~box) * np.float32(block)
        near_cell = (dist < reach).reshape(-1)
        near = np.flatnonzero(near_cell.take(self.cell.take(visible)))
        at = visible[near]
        d = sample_bilinear(dist, (self.cols.take(at) + np.float32(0.5)) / np.float32(block),
                            (self.rows.take(at) + np.float32(0.5)) / np.float32(block))
        # Within a block of an invisible texel the coarse distance says 0: subtract the block's
        # half-diagonal so the ramp starts at the boundary, not one block inside.
        d = np.maximum(d - 0.5 * block, 0.0) if block > 1 else d
        out[near] = _smoothstep(d / max(width_texels, 1e-9))
        return out


# --------------------------------------------------------------------------------------------
# The bake


def _parallel(function, items, progress, start, stop, text):
    """``function`` over ``items`` on up to os.cpu_count() threads (numpy releases the GIL in
    the heavy parts), yielding the results in order; progress is reported from this thread."""
    import concurrent.futures
    import os

    items = list(items)
    workers = max(1, min(len(items), os.cpu_count() or 1, 4))
    if workers == 1:
        for i, item in enumerate(items):
            report_progress(progress, start + (stop - start) * i / len(items), f"{text} {i + 1} of {len(items)}")
            yield function(item)
        return
    with concurrent.futures.ThreadPoolExecutor(workers) as pool:
        futures = [pool.submit(function, item) for item in items]
        try:
            for i in range(len(futures)):
                report_progress(progress, start + (stop - start) * i / len(items), f"{text} {i + 1} of {len(items)}")
                result = futures[i].result()
                futures[i] = None  # (the caller holds the result; the futures would keep every one)
                yield result
                del result
        finally:
            for future in futures:
                if future is not None:
                    future.cancel()


def select_faces(tri_uvs, tile=1001, face_mask=None):
    """Which triangles to bake and their UVs moved into [0, 1].

    ``tile``: a UDIM number (1001 = the [0, 1] tile): triangles whose UV centroid lies in that
    tile. None: every triangle, wrapped into [0, 1] (for maps like the cylindrical one).
    ``face_mask``: (M,) bool, further restricts the choice (e.g. one material's faces).
    Returns (indices of the selected triangles, their (m, 3, 2) UVs in the tile).
    """
    uv = np.asarray(tri_uvs, dtype=np.float64)
    keep = np.ones(len(uv), dtype=bool)
    if face_mask is not None:
        face_mask = np.asarray(face_mask, dtype=bool)
        if face_mask.shape != (len(uv),):
            raise InputError(f"face mask has shape {face_mask.shape}, expected ({len(uv)},)")
        keep &= face_mask
    if tile is not None:
        tile = int(tile)
        keep &= udim_tile(uv) == tile
        idx = np.flatnonzero(keep)
        offset = np.array([(tile - 1001) % 10, (tile - 1001) // 10], dtype=np.float64)
        return idx, uv[idx] - offset
    idx = np.flatnonzero(keep)
    sel = uv[idx].copy()
    sel[..., 0] -= np.floor(sel[..., 0].min(axis=1))[:, None]
    sel[..., 1] -= np.floor(sel[..., 1].min(axis=1))[:, None]
    # Triangles reaching beyond u = 1 (or v = 1) get a copy one tile to the left (below).
    for axis in (0, 1):
        over = sel[..., axis].max(axis=1) > 1.0
        if over.any():
            copy = sel[over].copy()
            copy[..., axis] -= 1.0
            sel = np.concatenate([sel, copy])
            idx = np.concatenate([idx, idx[over]])
    return idx, sel


def main_material(tri_materials, tri_uvs, tile=1001):
    """The material with the most triangles in UV ``tile`` (None: all), or None without any.

    Where other parts reuse the face's UV tile (the ICT head's eyes), baking only this
    material's faces avoids the overlap: ``face_mask = tri_materials == main_material(...)``.

    >>> main_material(np.array([0, 0, 1]), np.zeros((3, 3, 2)) + 0.5)
    0
    """
    mats = np.asarray(tri_materials, dtype=np.int64)
    keep = mats >= 0
    if tile is not None:
        keep &= udim_tile(tri_uvs) == int(tile)
    if not keep.any():
        return None
    return int(np.argmax(np.bincount(mats[keep])))


#: A bake's peak memory per texel of the map, in bytes: a fixed part, a part per photo, and with
#: ``per_view`` each photo's own texture and weight (float32 RGB + weight). Measured as the growth of
#: the peak resident memory of ``python -m core bake`` from 1024² to 2048² (and 4096²), a fitted
#: default head, photos of 600 x 800 (2026-12-25): 156, 197 and 268 bytes a texel from 2, 4 and 8
#: photos (266 from 2048² to 4096²), 390 with --per-view from 8.
BAKE_BYTES_PER_TEXEL = 115
BAKE_BYTES_PER_TEXEL_PER_PHOTO = 20
PER_VIEW_BYTES_PER_TEXEL_PER_PHOTO = 16


def available_memory():
    """Bytes of memory free for a new computation, or None when the system does not say: Linux's
    ``MemAvailable`` (elsewhere the machine's physical memory), and no more than the process's
    own address-space limit leaves (``ulimit -v``, ``RLIMIT_AS``: what a batch queue may set)."""
    free = None
    try:
        with open("/proc/meminfo") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    free = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if free is None:
        try:
            import os

            free = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (AttributeError, ValueError, OSError):
            pass
    under_limit = _free_under_address_space_limit()
    if under_limit is not None:
        free = under_limit if free is None else min(free, under_limit)
    return free


def _free_under_address_space_limit():
    """The address space the process may still take under ``RLIMIT_AS``, or None (no limit, or
    not known: the process's own size is read from Linux's ``/proc/self/status``)."""
    try:
        import resource
    except ImportError:  # Windows
        return None
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft == resource.RLIM_INFINITY:
        return None
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmSize:"):
                    return max(0, soft - int(line.split()[1]) * 1024)
    except (OSError, ValueError, IndexError):
        pass
    return None


def bake_memory(size, n_photos, photo_pixels=0, per_view=False):
    """Estimated peak bytes of ``bake_texture`` at ``size`` x ``size`` from ``n_photos`` photos of
    ``photo_pixels`` pixels in all (8-bit RGB, linearised where sampled: 4 bytes a pixel)."""
    per_photo = BAKE_BYTES_PER_TEXEL_PER_PHOTO + (PER_VIEW_BYTES_PER_TEXEL_PER_PHOTO if per_view else 0)
    per_texel = BAKE_BYTES_PER_TEXEL + per_photo * int(n_photos)
    return int(size) ** 2 * per_texel + 4 * int(photo_pixels)


def check_bake_memory(size, n_photos, photo_pixels=0, per_view=False, available=None):
    """Refuse (``InputError``) a bake that cannot fit in the memory there is, before it starts: a
    16384² map from five photos needs about 54 GB, and a process the system kills for memory loses
    the artist's unsaved work. ``available`` defaults to ``available_memory()``; unknown, nothing
    is refused. (GB here are 2^30 bytes.)

    Examples
    --------
    >>> check_bake_memory(2048, 5, available=2 * 2**30)
    >>> check_bake_memory(8192, 5, available=2 * 2**30)
    Traceback (most recent call last):
    ...
    core.errors.InputError: a 8192 x 8192 bake needs about 13.4 GB of memory and 2.0 GB is free: bake at 2048 x 2048 or less
    """
    available = available_memory() if available is None else available
    need = bake_memory(size, n_photos, photo_pixels, per_view)
    if available is None or need <= available:
        return
    fits = 16
    while fits * 2 <= size and bake_memory(fits * 2, n_photos, photo_pixels, per_view) <= available:
        fits *= 2
    raise InputError(f"a {size} x {size} bake needs about {need / 2**30:.1f} GB of memory and "
                     f"{available / 2**30:.1f} GB is free: bake at {fits} x {fits} or less")


def _check_images(cameras, images):
    if len(cameras) != len(images):
        raise InputError(f"{len(cameras)} cameras but {len(images)} images")
    out = []
    for k, (cam, img) in enumerate(zip(cameras, images)):
        img = np.asarray(img)
        if img.ndim == 2:
            img = np.repeat(img[..., None], 3, axis=2)
        if img.ndim != 3 or img.shape[2] < 3:
            raise InputError(f"photo {k} ({cam.image}): expected an (H, W, 3) array, got shape {img.shape}")
        if img.shape[0] != cam.height or img.shape[1] != cam.width:
            raise InputError(f"photo {k} ({cam.image}) is {img.shape[1]} x {img.shape[0]} pixels, "
                             f"but its camera says {cam.width} x {cam.height}")
        img = img[..., :3]
        if img.dtype != np.float32 and img.dtype != np.uint8:
            img = img.astype(np.float32)
        out.append(img)
    return out


def frontal_photo(vertices, triangles, cameras, facing=None, tri_uvs=None):
    """The most frontal photo: the one whose camera lies most squarely in front of the baked
    surface. The front is, in this order, the first that is distinct (length > 0.3):

    1. the area-weighted mean normal of the triangles (a face, not a whole head);
    2. with ``tri_uvs``, the mean unit normal weighted by each triangle's area in texture
       space, sum_t a_uv(t) n_t / sum_t a_uv(t): where the texture is densest (a whole head's
       face, which has most of the texture space; the default head: 0.55 toward its face);
    3. with three or more cameras, the mean direction of the cameras from the surface's centre
       (a rig around the front: its middle camera; two cameras' mean direction is their
       bisector, which favours neither);

    else the photo with the largest ``facing`` (sum of n.d over the texels it sees)."""
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    fn = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    area = np.linalg.norm(fn, axis=1).sum()
    centre = v[np.unique(t)].mean(axis=0)
    directions = np.array([c.center - centre for c in cameras])
    directions /= np.maximum(np.linalg.norm(directions, axis=1, keepdims=True), 1e-30)
    front = fn.sum(axis=0) / max(area, 1e-30)
    if np.linalg.norm(front) <= 0.3 and tri_uvs is not None:
        uv = np.asarray(tri_uvs, dtype=np.float64)
        e1, e2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
        uv_area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
        unit = fn / np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-30)
        front = (uv_area[:, None] * unit).sum(axis=0) / max(uv_area.sum(), 1e-30)
    if np.linalg.norm(front) <= 0.3:
        front = directions.mean(axis=0)
        if (np.linalg.norm(front) <= 0.3 or len(cameras) < 3) and facing is not None:
            return int(np.argmax(facing))
    return int(np.argmax(directions @ front))


def _check_masks(cameras, masks):
    if masks is None:
        return [None] * len(cameras)
    if len(masks) != len(cameras):
        raise InputError(f"{len(cameras)} cameras but {len(masks)} masks")
    out = []
    for k, (cam, m) in enumerate(zip(cameras, masks)):
        if m is None:
            out.append(None)
            continue
        m = np.asarray(m)
        if m.shape != (cam.height, cam.width):
            raise InputError(f"mask of photo {k} ({cam.image}) is {m.shape[1] if m.ndim > 1 else '?'} x "
                             f"{m.shape[0]} pixels, but the photo is {cam.width} x {cam.height}")
        out.append(m.astype(bool))
    return out


def _check_reference_texture(texture, weight):
    texture = np.asarray(texture, dtype=np.float32)
    if texture.ndim != 3 or texture.shape[2] < 3 or texture.shape[0] != texture.shape[1]:
        raise InputError(f"the reference texture must be a square (S, S, 3) array, got shape {texture.shape}")
    texture = texture[..., :3]
    if weight is None:
        weight = np.ones(texture.shape[:2], dtype=np.float32)
    weight = np.asarray(weight, dtype=np.float32)
    if weight.shape != texture.shape[:2]:
        raise InputError(f"the reference texture's weights are {weight.shape}, the texture {texture.shape[:2]}")
    return texture, weight


def _gains_to_texture(texture, weight, size, texel_index, images, weights, where_px, max_texels=200_000):
    """Gains (K, 3) levelling each photo to ``texture``: ``estimate_gains`` over the texels a
    photo sees (weight > 0.05), the texture as photo K and the reference (gain 1)."""
    K = len(images)
    seen = np.flatnonzero((weights > 0.05).any(axis=0))
    if len(seen) > max_texels:
        seen = seen[:: len(seen) // max_texels + 1]
    rows, cols = np.divmod(texel_index[seen], size)
    side = texture.shape[0]
    # Texel centres of this map in the reference's pixels (the same UV square).
    x, y = (cols + 0.5) * side / size, (rows + 0.5) * side / size
    ref_colour = sample_bilinear(texture, x, y).astype(np.float64)
    ref_w = sample_bilinear(weight[..., None], x, y).reshape(-1)
    samples = [sample_at_texels(where_px[k], images[k], seen) for k in range(K)]
    samples.append(np.where((ref_w > 0.05)[:, None], ref_colour, np.nan))
    sub_w = np.vstack([weights[:, seen] * (weights[:, seen] > 0.05), (ref_w * (ref_w > 0.05))[None]])
    return estimate_gains(samples, sub_w, reference=K)[:K]


def _mask_clearance(mask, margin):
    """True where the photo may be used and more than ``margin`` pixels from where it may not."""
    from scipy import ndimage

    if mask.all():
        return mask
    return ndimage.distance_transform_edt(mask) > margin


def _statistics_texels(n):
    """The subsample of the n covered texels the labelling's colour statistics (and the colour
    gains, when a labelling follows) are taken over: every k-th, k = n // 75 000 (75 000 to
    150 000 texels; all of them below 150 000). About 4 per triangle of the ICT face at 1024^2;
    twice as many moved the PSNRs by 0.07 dB at most on ``texture_select``'s scene, 0.02 dB on
    the real photos of ``leave_one_out_real`` and 0.10 dB on its 8-render dry run with detected
    points, and cost 0.14 s more of a 1024^2 bake's 1.7 s in one process (docs/benchmarks.md,
    "Bake speed")."""
    return np.arange(0, n, max(1, n // 75_000))


def _choose_photos(V, tris, selected, uv, geo, cameras, gains, weights, where_px, size, smoothness,
                   contrast, sub, sub_samples):
    """Labels (m,) of the selected triangles: the photo each takes its detail from
    (``core.labelling``, Waechter et al. 2014), from the texture weights, the photos' pixels per
    texel and colour statistics over the subsample ``sub`` of the texels (``_statistics_texels``),
    where ``sub_samples`` are the photos' colours without their gains (``sample_at_texels``)."""
    K, n = weights.shape
    m = len(selected)
    # as sample_at_texels(..., gains[k]) applies the gain: float32 samples times float32 gains
    rows = colour_rows(sub_samples, gains.astype(np.float32))
    mean_w, visible, spread, disagreement = triangle_statistics(geo.triangle, m, weights, sub, rows,
                                                                [q[0] for q in where_px])
    density = np.column_stack([pixels_per_texel(V, tris[selected], uv, cam, size) for cam in cameras])
    cost = label_cost(mean_w, visible, density, spread)
    pairs = triangle_adjacency(tris[selected])
    # One pass of alpha expansion (core.labelling: the second changes 0.6 % of the triangles and
    # the PSNRs measured by less than 0.02 dB, for half of the time).
    return label_triangles(cost, pairs, disagreement, smoothness=smoothness, contrast=contrast, cycles=1)


def bake_texture(vertices, triangles, tri_uvs, cameras, images, size=2048, *, per_view=False,
                 equalise=True, strictness=1.0, min_certainty=0.0, feather=0.04,
                 depth_tolerance=0.005, zbuffer_size=1024, edge_margin=1.5, soft_weight=0.1,
                 padding=4, fill=True, tile=1001,
                 face_mask=None, normals=None, progress=None, blend="select", reference="frontal",
                 masks=None, smoothness=0.3, seam_contrast=10.0, band=1.0, low_sigma=None,
                 reference_texture=None, reference_weight=None, levelling="global", levelling_sigma=None,
                 feather_against="seen"):
    """Bake one texture map from photos through their cameras (module docstring for the maths).

    Parameters
    ----------
    vertices : (N, 3) the mesh in world coordinates (those of ``cameras``)
    triangles : (M, 3) vertex indices; all of them occlude, the selected ones are baked
    tri_uvs : (M, 3, 2) UVs of the triangles' corners
    cameras : list of K ``core.camera.Camera``
    images : list of K (H, W, 3) arrays, H x W = the camera's size: float32 in LINEAR light, or
        uint8 sRGB-encoded values (an 8-bit photo as read, ``core.imageio.read_photo(path,
        keep_8bit=True)``), linearised where sampled (``core.raster.sample_bilinear``: the same
        colours as converting the photo first)
    size : int, S, the map's side (1024 to 4096 are typical)
    per_view : also return each photo's own texture (view-dependent texturing)
    equalise : estimate and apply per-photo colour gains first (default on)
    strictness, min_certainty : P' = max(0, (P - t) / (1 - t)) ** strictness, t = min_certainty
    feather : width of the smoothness ramp, a fraction of the map's side
    feather_against : "seen" (default): the ramp runs from the texels photo k does not see and
        another photo does (the seams between photos) or no photo faces clear of its
        silhouettes (outlines); "island": from every island texel photo k does not see, those
        the face hides from every photo too (the rule until 2026-12-24, which faded every photo
        into the fill under the eyelids, around the nostrils and along the lips; the camera
        alignment keeps it, ``core.camera_align.ALIGN_FEATHER``)
    edge_margin : photo pixels next to silhouettes and depth jumps that get no weight at all
    soft_weight : m0: where the total weight sum_k m^k is below m0 the texel's colour is
        (sum_k m^k I^k + (m0 - sum_k m^k) fill) / m0, the fill being the push-pull colour of the
        neighbours, so the blend fades smoothly into the filled regions (0: hard switch)
    depth_tolerance : the visibility depth test's tolerance, a fraction of the mesh's diagonal
    zbuffer_size : the z-buffers' longer side in pixels (at most the photo's)
    padding : texels of padding around the UV islands
    fill : fill texels no photo sees by push-pull (else they stay 0)
    tile : UDIM tile to bake (1001 = UVs in [0, 1]); None = all triangles, UVs wrapped
    face_mask : (M,) bool, only these triangles (e.g. by material)
    normals : (N, 3) vertex normals (default: area-weighted from the triangles)
    progress : ``progress(fraction, text)``, may return False to cancel
    blend : "select" (default): one photo per triangle, chosen by ``core.labelling`` (no double
        edges where the photos disagree by a few pixels), blended over a narrow band at the
        seams, and over a wide one in the low frequencies; "mean": the weighted mean of all
        photos (Pighin et al. 1998, the bake before issue 15)
    reference : the photo whose colour the others are levelled to (``equalise``): an index,
        or "frontal" (default, ``frontal_photo``: the camera most squarely in front of the
        baked surface), or "weightiest" (the largest total weight where photos overlap: the
        choice before issue 15)
    masks : list of K (H, W) bool arrays or None (True: the photo may be used there; hair,
        glasses or a hand painted False are not baked from that photo); None entries: whole
        photo. Texels within ``edge_margin`` photo pixels of a masked-out region count as
        not visible (like a silhouette)
    smoothness, seam_contrast : lambda and beta of the labelling's seam term (``core.labelling``)
    band : the seam's blending band, a Gaussian's standard deviation in texels
    low_sigma : the low band's Gaussian width in texels (default: S / 256, at least 4); its
        blending weights are the labels blurred over twice that
    reference_texture : (S', S', 3) linear texture of the same UV tile (row 0 the top), or None.
        Given, the colour gains level every photo to it instead of to a reference photo
        (``reference`` is then ignored and ``BakeResult.reference`` is None): an expression
        session's photos are levelled to the neutral session's texture, which was levelled to
        the neutral's reference photo, so every session has that photo's exposure and white
        balance. It takes part in ``estimate_gains`` as one more "photo" (index K, the anchor
        with gain 1) that sees every texel where ``reference_weight`` > 0.05; the median of the
        log ratios tolerates the parts that differ (an open mouth). Sampled at the texel
        centres (bilinear) when S' differs from S.
    reference_weight : (S', S') weights of ``reference_texture`` in [0, 1] (its bake's coverage:
        0 where that bake saw nothing and only filled), default 1 everywhere
    levelling : with ``equalise``, "global" (default): one gain per photo and channel; "local": after the global gains, a smooth gain
        field per photo against the reference (``core.seam_levelling``: the colour differences
        left between photos, e.g. a light that changes with the view, levelled where they
        overlap, fading to the global gain away from the overlap); "consensus": the same field
        against the weighted mean of all photos instead of the reference
    levelling_sigma : the local fields' Gaussian width in texels (default S / 32)

    Returns
    -------
    BakeResult

    Raises
    ------
    InputError
        No faces, no faces in the chosen tile, image sizes not matching the cameras.

    Examples
    --------
    >>> from core.camera import Camera, look_at
    >>> V = np.array([[-1, 0, -1], [1, 0, -1], [1, 0, 1], [-1, 0, 1]], float)
    >>> T = np.array([[0, 1, 2], [0, 2, 3]])
    >>> UV = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)[T]
    >>> R, t = look_at([0, -5, 0], [0, 0, 0])
    >>> cam = Camera(R, t, 100.0, [50, 50], 100, 100)
    >>> r = bake_texture(V, T, UV, [cam], [np.full((100, 100, 3), 0.5, np.float32)], size=32)
    >>> round(float(r.texture[16, 16, 0]), 3)
    0.5
    """
    V = np.asarray(vertices, dtype=np.float64)
    tris = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if len(tris) == 0:
        raise InputError("the mesh has no faces")
    size = int(size)
    images = _check_images(cameras, images)
    K = len(cameras)
    check_bake_memory(size, K, sum(int(np.prod(im.shape[:2])) for im in images), per_view=per_view)
    if blend not in ("select", "mean"):
        raise InputError(f"blend must be 'select' or 'mean', got {blend!r}")
    if levelling not in ("local", "consensus", "global"):
        raise InputError(f"levelling must be 'global', 'local' or 'consensus', got {levelling!r}")
    if feather_against not in ("seen", "island"):
        raise InputError(f"feather_against must be 'seen' or 'island', got {feather_against!r}")
    if levelling != "global" and reference_texture is not None:
        # the local fields level photos against one of them; against a texture they are not defined
        raise InputError(f"levelling {levelling!r} levels to a photo: use 'global' with a reference texture")
    masks = _check_masks(cameras, masks)
    if reference_texture is not None:
        reference_texture, reference_weight = _check_reference_texture(reference_texture, reference_weight)
    report_progress(progress, 0.0, "rasterising UVs")
    selected, uv = select_faces(tri_uvs, tile=tile, face_mask=face_mask)
    if len(selected) == 0:
        where = f"UV tile {tile}" if tile is not None else "the selection"
        raise InputError(f"no faces in {where}")
    geo = rasterise_uv(uv, size)
    if len(geo.index) == 0:
        where = f"of UV tile {tile} " if tile is not None else ""
        raise InputError(f"the faces {where}cover no texel at {size} x {size}")
    src_tri = selected[geo.triangle]  # triangle in the input mesh
    N = vertex_normals(V, tris) if normals is None else np.asarray(normals, dtype=np.float64)
    # Per texel, structure of arrays (one contiguous float32 row per coordinate): the 3D point
    # p with a fourth row of ones (so one matrix product per photo gives every affine function
    # of p at once), the unit normal n, and n . p and |p|^2 (the per-photo n . (C - p) and
    # |C - p|^2 are then affine in p too).
    n = len(src_tri)
    points = _texel_points(V, N, tris, src_tri, geo.bary)
    diagonal = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0))) or 1.0
    tolerance = depth_tolerance * diagonal
    weights = np.zeros((K, n), dtype=np.float32)
    island = geo.mask()
    grid = _grid(size, geo.index, 512)  # texel rows, columns and coarse cells, made once
    feather_cells = _FeatherCells(size, geo.index, grid=grid)
    # Front faces only occlude: a back face can only be in front of a front-facing texel
    # seen through an opening of the mesh, where the depth jump keeps weights low anyway.
    face_normal = np.cross(V[tris[:, 1]] - V[tris[:, 0]], V[tris[:, 2]] - V[tris[:, 0]])
    tris_t = np.ascontiguousarray(tris.T)  # the corners' vertex indices, one row per corner
    face_centre = V[tris].mean(axis=1)

    def visibility(k):
        cam = cameras[k]
        scale = min(1.0, zbuffer_size / max(cam.width, cam.height))
        bw, bh = max(1, int(round(cam.width * scale))), max(1, int(round(cam.height * scale)))
        sx, sy = bw / cam.width, bh / cam.height
        xc_v = cam.to_camera(V)
        with np.errstate(divide="ignore", invalid="ignore"):
            pix_v = cam.focal_px * xc_v[:, :2] / xc_v[:, 2:3] + cam.principal_point
        pix_v = pix_v * [sx, sy]
        front = np.einsum("ij,ij->i", face_normal, cam.center - face_centre) >= 0
        zbuf = depth_buffer(np.nan_to_num(pix_v), xc_v[:, 2], tris[front], bw, bh)
        # Margin: ``edge_margin`` photo pixels plus one z-buffer pixel (its quantisation).
        margin = edge_margin * scale + 1.0
        # One lookup per texel for both tests: the depth where the pixel is clear of edges,
        # -inf (nothing passes the depth test) where it is not.
        zclear = _clear_depths(zbuf, tolerance, margin)
        # Cull by triangle first: a texel can only be seen if its triangle has a corner in
        # front of the camera facing it (generous: cos > -0.05), so most work is on a subset.
        to_cam_v = cam.center - V
        cos_v = np.einsum("ij,ij->i", N, to_cam_v) / np.maximum(np.linalg.norm(to_cam_v, axis=1), 1e-30)
        ahead, facing_v = xc_v[:, 2] > 0, cos_v > -0.05  # per vertex, then per corner
        tri_ok = ((ahead.take(tris_t[0]) & ahead.take(tris_t[1]) & ahead.take(tris_t[2]))
                  & (facing_v.take(tris_t[0]) | facing_v.take(tris_t[1]) | facing_v.take(tris_t[2])))
        texel_ok = tri_ok[src_tri]
        allowed = _mask_clearance(masks[k], edge_margin) if masks[k] is not None else None
        faced = faced_clear = None
        if feather_against == "seen":
            faced = np.zeros(n, dtype=bool)
            faced_clear = _clear_depths(zbuf, tolerance, margin, depth_jumps=False)
        idx, px, certainty = _visible_texels(points, texel_ok, cam, zclear, bw, bh, scale, tolerance, allowed,
                                             faced, faced_clear)
        facing = float(certainty.sum(dtype=np.float64))
        if min_certainty > 0:
            certainty = np.maximum(0.0, (certainty - min_certainty) / (1.0 - min_certainty))
        if strictness != 1.0:
            certainty = certainty ** strictness
        return idx, px, certainty, facing, faced

    where_px = []
    facing = np.zeros(K)
    certainties = []
    faced_by_any = np.zeros(n, dtype=bool) if feather_against == "seen" else None
    for k, (idx, px, c, f, faced) in enumerate(_parallel(visibility, range(K), progress, 0.05, 0.45,
                                                         "visibility of photo")):
        where_px.append((idx, px))
        certainties.append(c)
        facing[k] = f
        if faced is not None:
            faced_by_any |= faced
    if feather_against == "seen":
        # Photo k's boundary is a seam where another photo sees on, and an outline where no
        # photo faces the surface beyond clear of its silhouette (the top of the head, under
        # the chin: there a photo's last texels lie next to its silhouette, and a fit a pixel
        # off samples the background). The texels that some photo faces and none sees, hidden
        # by the face itself (under the eyelids, inside the nostrils, between the lips), are no
        # boundary: feathering towards them only faded every photo there into the fill.
        counted = ~faced_by_any
        for idx, _ in where_px:
            counted[idx] = True
        feather_cells.count_boundary(counted)
        del counted, faced_by_any

    def feathered(k):
        idx, px = where_px[k]
        weight = feather_cells.feather(idx, feather * size)
        weight *= certainties[k]
        certainties[k] = None
        keep = np.flatnonzero(weight > 0)  # (the feather and the threshold give zeros)
        if len(keep) == len(idx):
            return idx, px, weight
        return idx[keep], px[keep], weight[keep]

    for k, (idx, px, w) in enumerate(_parallel(feathered, range(K), progress, 0.45, 0.55, "weights of photo")):
        weights[k][idx] = w
        where_px[k] = (idx, px)
    del certainties
    # The per-texel geometry is not needed any more: free it now, so that the arrays to come
    # reuse its memory instead of faulting in fresh pages.
    del points
    geo.bary = None
    if reference_texture is not None:
        ref = None  # the texture is the reference (below)
    elif isinstance(reference, str):
        if reference not in ("frontal", "weightiest"):
            raise InputError(f"reference must be a photo index, 'frontal' or 'weightiest', got {reference!r}")
        ref = frontal_photo(V, tris[selected], cameras, facing, uv) if reference == "frontal" else None
    else:
        ref = int(reference)
        if not 0 <= ref < K:
            raise InputError(f"reference photo {ref} out of range (there are {K} photos)")
    # Colours, gains, blending.
    sub = sub_samples = None
    if blend == "select" and K > 1:
        # The photos' colours over the labelling's subsample of the texels, without the gains
        # (the gains are estimated from them too, below).
        sub = _statistics_texels(n)
        sub_samples = [sample_at_texels(where_px[k], images[k], sub, dtype=np.float32) for k in range(K)]
    gains = np.ones((K, 3))
    if reference_texture is not None and equalise:
        report_progress(progress, 0.6, "levelling photo colours to the reference texture")
        gains = _gains_to_texture(reference_texture, reference_weight, size, geo.index, images, weights,
                                  where_px)
    elif equalise and K > 1:
        report_progress(progress, 0.6, "equalising photo colours")
        count = np.zeros(n, dtype=np.uint8)  # photos with weight > 0.05, one row at a time
        for k in range(K):
            count += weights[k] > 0.05
        if sub_samples is not None:
            # The labelling's own samples, where two photos or more see the texel (every k-th
            # such texel, 1/k of them): one sampling of the photos for both.
            at = np.flatnonzero(count.take(sub) >= 2)
            multi = sub[at]
            samples = [sub_samples[k][at] for k in range(K)]
        else:
            multi = np.flatnonzero(count >= 2)
            if len(multi) > 200_000:
                multi = multi[:: len(multi) // 200_000 + 1]
            samples = [sample_at_texels(where_px[k], images[k], multi) for k in range(K)]
        sub_w = weights[:, multi] * (weights[:, multi] > 0.05)
        gains = estimate_gains(samples, sub_w, reference=ref)
    fields = None
    if equalise and K > 1 and levelling in ("local", "consensus"):
        # Beyond one gain per photo: a smooth gain field against the reference (core.seam_levelling).
        report_progress(progress, 0.61, "levelling photo colours locally")
        level_ref = None if levelling == "consensus" else ref if ref is not None else int(np.argmax(weights.sum(axis=1)))
        sigma_field = size / 32.0 if levelling_sigma is None else float(levelling_sigma)
        fields, field_block = photo_fields(size, geo.index, weights, where_px, images, gains, level_ref, sigma_field)
    labels = None
    total = weights.sum(axis=0)
    if blend == "select" and K > 1:
        report_progress(progress, 0.62, "choosing a photo per triangle")
        labels = _choose_photos(V, tris, selected, uv, geo, cameras, gains, weights, where_px, size,
                                smoothness, seam_contrast, sub, sub_samples)
        del sub_samples
        texel_label = labels[geo.triangle]
        sigma = max(4.0, size / 256.0) if low_sigma is None else float(low_sigma)
        near_seam = seam_triangles(tris[selected], labels)[geo.triangle]
        select_w = band_weights(size, geo.index, texel_label, K, band, candidates=near_seam)
        low_w = wide_weights(size, geo.index, texel_label, K, 2.0 * sigma, grid=grid)
        # Only where the photo sees the texel; the weighted mean where no label's photo does.
        visible = weights > 0
        select_w *= visible
        low_w *= visible
        del visible
        select_sum, low_sum = select_w.sum(axis=0), low_w.sum(axis=0)
        fallback = np.flatnonzero((total > 0) & ((select_sum <= 0) | (low_sum <= 0)))
        select_w[:, fallback] = weights[:, fallback]
        low_w[:, fallback] = weights[:, fallback]
        select_sum[fallback] = total[fallback]
        low_sum[fallback] = total[fallback]
    # Accumulated colours as rows (3, n): the per-channel scatter-adds are 1-D.
    acc = np.zeros((3, n), dtype=np.float32)
    acc_low = np.zeros((3, n), dtype=np.float32) if labels is not None else None
    per_view_colours = []

    def colours(k):
        # The photo's colours without its gain (applied per channel below, in 1-D arithmetic).
        idx, pk = where_px[k]
        if labels is None:
            return idx, sample_bilinear(images[k], pk[:, 0], pk[:, 1]), weights[k].take(idx), None
        w_select, w_low = select_w[k].take(idx), low_w[k].take(idx)
        if not per_view:
            # Only the texels this photo contributes to (most texels take one photo).
            use = np.flatnonzero((w_select > 0) | (w_low > 0))
            idx, pk, w_select, w_low = idx[use], pk[use], w_select[use], w_low[use]
        return idx, sample_bilinear(images[k], pk[:, 0], pk[:, 1]), w_select, w_low

    for k, (idx, colour, w_a, w_b) in enumerate(_parallel(colours, range(K), progress, 0.65, 0.9, "sampling photo")):
        where_px[k] = None  # (not needed after: its memory goes to the arrays to come)
        gain = gains[k].astype(np.float32)
        field = None if fields is None else field_gains(fields[k], size, geo.index[idx], field_block)
        for c in range(3):
            channel = colour[:, c]
            channel *= gain[c]
            if field is not None:
                channel *= field[:, c]
            row = acc[c]
            row[idx] += w_a * channel
            if w_b is not None:
                row = acc_low[c]
                row[idx] += w_b * channel
        if per_view:
            per_view_colours.append((idx, colour))
    seen = total > 0
    if labels is None:
        acc *= 1.0 / np.where(seen, total, 1.0)
    else:
        # Two bands: the detail from the narrow-band blend of the chosen photos, the low
        # frequencies from their wide-band blend. (Unseen texels have no contributions.)
        acc *= 1.0 / np.where(select_sum > 0, select_sum, 1.0)
        acc_low *= 1.0 / np.where(low_sum > 0, low_sum, 1.0)
        acc_low -= acc
        acc += low_pass_rows(grid, acc_low, seen, sigma, known_only=True)
        del select_w, low_w, acc_low
    acc = acc.T
    # 1 - prod_k (1 - clip(m^k, 0, 1)), one photo at a time (no (K, n) temporaries).
    unseen = np.ones(n, dtype=np.float32)
    for k in range(K):
        unseen *= 1.0 - np.minimum(np.maximum(weights[k], 0.0), 1.0)
    coverage_t = 1.0 - unseen
    report_progress(progress, 0.9, "filling and padding")
    S2 = size * size

    padded = island
    if padding > 0:
        from scipy import ndimage

        padded = ndimage.binary_dilation(island, iterations=int(padding))

    def to_map(index, values, known):
        img = np.zeros((S2, 3), dtype=np.float32)
        img[index] = values
        img = img.reshape(size, size, 3)
        kmap = np.zeros(S2, dtype=np.float32 if known.dtype != bool else bool)
        kmap[index] = known
        kmap = kmap.reshape(size, size)
        if fill and kmap.any():
            # Push-pull fills the islands' unseen texels and continues the colours smoothly
            # outward, which gives the padding ring too.
            img = _fill(img, kmap, padded)
            img[~padded] = 0.0
            return img
        return pad_islands(img, island, padding)

    if soft_weight > 0:
        confidence = total / np.float32(soft_weight)
        np.minimum(np.maximum(confidence, 0.0, out=confidence), 1.0, out=confidence)
    else:
        confidence = seen
    fill_block = size // 512 if size % 512 == 0 else 1  # ``_fill``'s coarse grid
    if fill and fill_block > 1 and fill_block == grid[0] and confidence.any():
        # The same fill from the texel lists (the block sums by bincount over the coarse cells).
        texture = _filled_texels(size, geo.index, acc.T, confidence, padded, grid)
    else:
        texture = to_map(geo.index, acc, confidence)
    coverage = np.zeros(S2, dtype=np.float32)
    coverage[geo.index] = coverage_t
    per_view_textures = None
    if per_view:
        per_view_textures = [to_map(geo.index[idx], colour, np.ones(len(idx), bool))
                             for idx, colour in per_view_colours]
    texel_labels = None if labels is None else np.where(seen, texel_label, -1)
    report_progress(progress, 1.0, "done")
    return BakeResult(
        texture=texture, coverage=coverage.reshape(size, size), per_view_textures=per_view_textures,
        gains=gains, island=island, overlap_texels=geo.overlap_texels,
        overlap_triangles=np.unique(selected[geo.overlap_triangles]), tile=tile, soft_weight=float(soft_weight),
        reference=ref, blend=blend, texels=_TexelRows(size, geo.index, weights, src_tri, texel_labels))


def max_weight_step(result, min_total=None):
    """The seam criterion: the largest change of any photo's blended weight m^k / sum m between
    4-neighbouring texels of the same UV island (connected texels) that are both seen with a
    total weight sum m >= ``min_total`` (default m0, ``result.soft_weight``: fainter texels
    take part of their colour from the smooth push-pull fill instead of the photos, and fade
    into it, so a switch between faint photos does not show as a seam there).
    """
    if min_total is None:
        min_total = result.soft_weight
    from scipy import ndimage

    blend = result.blend_weights()
    seen = result.weights.sum(axis=0) >= min_total
    labels, _ = ndimage.label(result.island)
    worst = 0.0
    for axis in (0, 1):
        sl_a = (slice(None, -1), slice(None)) if axis == 0 else (slice(None), slice(0, -1))
        sl_b = (slice(1, None), slice(None)) if axis == 0 else (slice(None), slice(1, None))
        pair = seen[sl_a] & seen[sl_b] & (labels[sl_a] == labels[sl_b]) & (labels[sl_a] > 0)
        if pair.any():
            step = np.abs(blend[(slice(None),) + sl_a] - blend[(slice(None),) + sl_b])
            worst = max(worst, float(step[:, pair].max()))
    return worst
