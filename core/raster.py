"""Vectorised triangle rasterisation: in UV space (texels) and in a photo (a depth buffer).

Both rasterisers work the same way: every triangle's rows of pixels near it are found as spans
(``_row_spans``: the barycentric coordinates are affine along a row, so each row's span follows
from three half-lines), all triangles at once (``np.repeat``, no Python loop over triangles).
In UV space the barycentric coordinates of each pixel centre in a span are computed from terms
made once per row, and the pixels inside are kept. The depth buffer needs no coordinates, only
1 / z: it trims each span to the pixels inside by testing its two ends (``_inside_spans``) and
tests pixel by pixel only the slivers and the rows that trimming does not settle.

Texel convention (the one Blender and OBJ use): UV (0, 0) is the bottom-left corner of the
image, and row 0 of the image array is its top row, so texel (row r, column c) of an S x S map
has its centre at

    u = (c + 0.5) / S,    v = 1 - (r + 0.5) / S.

Photo convention: FORMATS.md's, pixel centres at (x + 0.5, y + 0.5), y down.
"""
from dataclasses import dataclass, field

import numpy as np

_BUDGET = 1 << 21  # candidate pixels per chunk (memory ~ 100 bytes each)
_INSIDE_EPS = -1e-7  # barycentric tolerance for "inside": no cracks along shared edges
_STRICT_EPS = 1e-4  # "strictly inside", for the overlap report
_SAMPLE_BLOCK = 1 << 15  # samples per block of sample_bilinear (its temporaries stay in cache)
_ROW_BLOCK = 1 << 16  # pixels per block of the rasterisers' per-pixel arithmetic (likewise)
_DEPTH_EPS = -1e-6  # barycentric tolerance for "inside" in the depth buffer
_TRIM_PASSES = 4  # end tests per span end before a row is left to the per-pixel test


def _chunks(x0, x1, y0, y1):
    """Yield (triangle ids, x, y) of every pixel in each triangle's box [x0, x1) x [y0, y1)."""
    w = np.maximum(x1 - x0, 0)
    h = np.maximum(y1 - y0, 0)
    counts = (w * h).astype(np.int64)
    ids = np.flatnonzero(counts)
    if len(ids) == 0:
        return
    cum = np.cumsum(counts[ids])
    start = 0
    while start < len(ids):
        base = cum[start - 1] if start else 0
        stop = int(np.searchsorted(cum, base + _BUDGET, side="right"))
        stop = max(stop, start + 1)
        tri = ids[start:stop]
        n = counts[tri]
        rep = np.repeat(np.arange(len(tri)), n)
        offsets = np.cumsum(n) - n
        local = np.arange(int(n.sum()), dtype=np.int64) - offsets[rep]
        tw = w[tri][rep]
        yield tri[rep], x0[tri][rep] + local % tw, y0[tri][rep] + local // tw
        start = stop


def _spans(x0, x1, y0, y1, k, margin=None):
    """Yield (triangle ids, x, y) of the pixels of ``_row_spans``, in chunks of about
    ``_BUDGET`` pixels (triangle by triangle, row by row, left to right)."""
    row_tri, row_y, xs, n = _row_spans(x0, x1, y0, y1, k, margin)
    for rows, local in _row_chunks(n, _BUDGET):
        yield row_tri[rows], xs[rows] + local, row_y[rows]


def _row_chunks(n, budget):
    """Split rows of ``n`` pixels each into chunks of about ``budget`` pixels: yields (row of each
    pixel (p,) int64, its position in the row (p,) int64), the rows in order."""
    for start, stop, local in _row_ranges(n, budget):
        yield np.repeat(np.arange(start, stop), n[start:stop]), local


def _row_ranges(n, budget):
    """``_row_chunks`` as (first row, end row, position of each pixel in its row (p,) int64), for
    the callers that repeat per-row values themselves (no array of row numbers)."""
    cum = np.cumsum(n)
    start = 0
    while start < len(n):
        base = cum[start - 1] if start else 0
        stop = max(int(np.searchsorted(cum, base + budget, side="right")), start + 1)
        m = n[start:stop]
        local = np.arange(int(m.sum()), dtype=np.int64)
        local -= np.repeat(np.cumsum(m) - m, m)
        yield start, stop, local
        start = stop


def _ill_conditioned(k, x1, y1):
    """(M,) bool per triangle: slivers whose barycentric coefficients ``k`` exceed 1e10 / the
    raster's size (its largest box end), where the rounding of b = a x + c(y) can reach the
    rasterisers' tolerances (NaN rows: False)."""
    size = float(max(np.max(x1, initial=0), np.max(y1, initial=0), 1))
    largest = np.abs(k[:, 0])  # (column by column: a reduction over the short axis is slow)
    for j in range(1, k.shape[1]):
        np.maximum(largest, np.abs(k[:, j]), out=largest)
    with np.errstate(invalid="ignore"):
        return largest * size > 1e10


def _row_spans(x0, x1, y0, y1, k, margin=None):
    """The pixels near each triangle as row spans (triangle (r,), row y (r,), first x (r,),
    pixel count (r,), all int64, triangle by triangle, top to bottom, empty rows left out): a
    superset of the pixels of the boxes [x0, x1) x [y0, y1) whose barycentric coordinates
    (``k``) are all >= -1e-3.

    For a pixel row with centres at height y, each barycentric coordinate b = a x + c(y) is
    linear in x, so b >= -1e-3 holds on a half-line whose end is affine in y; the three
    half-lines give the triangle's span on that row, clipped to the box. A few more pixels than
    are inside (the rasterisers' tests use tolerances of 1e-4 or less: a pixel they keep lies
    (1e-3 - 1e-4) / |a| pixels inside the span, far beyond the rounding of its ends), not the
    boxes of ``_chunks``, and no integer division. ``margin`` pixels more on both sides of
    every span; by default 0, and 1 for an ill-conditioned triangle (a sliver with barycentric
    coefficients beyond 1e10 / the raster's size, where the rounding of c(y) could reach the
    tolerance). Degenerate triangles (k NaN) have no rows.
    """
    h = np.maximum(y1 - y0, 0)
    w = np.maximum(x1 - x0, 0)
    tris = np.flatnonzero((h > 0) & (w > 0) & np.isfinite(k).all(axis=1))
    none = np.zeros(0, dtype=np.int64)
    if len(tris) == 0:
        return none, none, none, none
    tol = 1e-3
    # Per triangle: b_j = a_j x + d_j y + e_j (b1 = k0 x + k1 y + k2, b2 = k3 x + k4 y + k5,
    # b0 = 1 - b1 - b2), so b_j >= -tol is x >= (or <=) P_j + Q_j y, P_j = (-tol - e_j) / a_j,
    # Q_j = -d_j / a_j, as a_j > 0 (< 0). A zero slope: the row is inside or not as a whole.
    kt = np.ascontiguousarray(k[tris].T)
    a = np.stack([-(kt[0] + kt[3]), kt[0], kt[3]])
    d = np.stack([-(kt[1] + kt[4]), kt[1], kt[4]])
    e = np.stack([1.0 - kt[2] - kt[5], kt[2], kt[5]])
    with np.errstate(divide="ignore", invalid="ignore"):
        P = np.where(a != 0, (-tol - e) / a, 0.0)
        Q = np.where(a != 0, -d / a, 0.0)
    # Per triangle and side, the bound's terms where it bounds that side (else none: +-1e18).
    lo_P, lo_Q = np.where(a > 0, P, -1e18), np.where(a > 0, Q, 0.0)
    hi_P, hi_Q = np.where(a < 0, P, 1e18), np.where(a < 0, Q, 0.0)
    if margin is None:
        margin_t = _ill_conditioned(k, x1, y1).take(tris).astype(np.int64)
    else:
        margin_t = np.full(len(tris), int(margin), dtype=np.int64)
    # One entry per (triangle, row): r, the triangle's place in ``tris``.
    hn = h[tris]
    r = np.repeat(np.arange(len(tris)), hn)
    row_y = np.arange(len(r), dtype=np.int64)
    row_y += np.repeat(y0[tris] - (np.cumsum(hn) - hn), hn)
    yc = row_y + 0.5
    lo = lo_Q[0].take(r) * yc
    lo += lo_P[0].take(r)
    hi = hi_Q[0].take(r) * yc
    hi += hi_P[0].take(r)
    for j in (1, 2):
        bound = lo_Q[j].take(r) * yc
        bound += lo_P[j].take(r)
        np.maximum(lo, bound, out=lo)
        bound = hi_Q[j].take(r) * yc
        bound += hi_P[j].take(r)
        np.minimum(hi, bound, out=hi)
    # Pixel centres x + 0.5 in [lo, hi], widened by the margin, within the box.
    np.maximum(lo, -1e18, out=lo)
    np.minimum(hi, 1e18, out=hi)
    lo -= 0.5
    hi -= 0.5
    xs = np.floor(lo, out=lo).astype(np.int64)
    xe = np.floor(hi, out=hi).astype(np.int64)
    xs += 1
    xe += 1
    if margin is not None or margin_t.any():
        row_margin = np.repeat(margin_t, hn)
        xs -= row_margin
        xe += row_margin
    np.maximum(xs, np.repeat(x0[tris], hn), out=xs)
    np.minimum(xe, np.repeat(x1[tris], hn), out=xe)
    n = xe
    n -= xs
    flat = (a == 0).any(axis=0)
    if flat.any():
        rows_flat = np.flatnonzero(np.repeat(flat, hn))
        rf, ycf = r[rows_flat], yc[rows_flat]
        for j in range(3):
            c = d[j].take(rf) * ycf + e[j].take(rf)
            n[rows_flat[(a[j].take(rf) == 0) & (c < -tol)]] = 0
    keep = np.flatnonzero(n > 0)
    return tris.take(r.take(keep)), row_y.take(keep), xs.take(keep), n.take(keep)


def _affine_barycentric(corners):
    """Per triangle the affine maps (x, y) -> b1, b2 (barycentric coordinates of corners 1, 2).

    Returns (M, 6): b1 = k0 x + k1 y + k2, b2 = k3 x + k4 y + k5; NaN for degenerate triangles.
    """
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    v0x, v0y = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    v1x, v1y = c[:, 0] - a[:, 0], c[:, 1] - a[:, 1]
    den = v0x * v1y - v1x * v0y
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.column_stack([v1y, -v1x, -a[:, 0] * v1y + v1x * a[:, 1],
                             -v0y, v0x, a[:, 0] * v0y - v0x * a[:, 1]]) / den[:, None]
    k[~np.isfinite(k).all(axis=1) | (np.abs(den) < 1e-12)] = np.nan
    return k


def _barycentric(k, tri, px, py):
    """(b0, b1, b2) of points (px, py) in triangles ``tri`` from ``_affine_barycentric``'s k."""
    # Gather each coefficient from a contiguous column (the same arithmetic as k[tri][:, j],
    # without the strided (n, 6) temporary).
    kc = np.ascontiguousarray(k.T)
    b1 = np.take(kc[0], tri) * px
    b1 += np.take(kc[1], tri) * py
    b1 += np.take(kc[2], tri)
    b2 = np.take(kc[3], tri) * px
    b2 += np.take(kc[4], tri) * py
    b2 += np.take(kc[5], tri)
    b0 = 1.0 - b1
    b0 -= b2
    return b0, b1, b2


def _boxes(corners, width, height):
    """Per triangle the pixel box [x0, x1) x [y0, y1) of the centres within its corners' extent,
    clipped to the image (np.minimum / np.maximum of the three corners, not reductions over
    the short axis, nor np.clip: both slow on numpy 1.x)."""
    c0, c1, c2 = corners[:, 0], corners[:, 1], corners[:, 2]
    lo = np.minimum(np.minimum(c0, c1), c2)
    hi = np.maximum(np.maximum(c0, c1), c2)
    lo -= 0.5
    hi -= 0.5
    lo = np.floor(lo, out=lo).astype(np.int64)  # first centre >= min
    hi = np.floor(hi, out=hi).astype(np.int64)  # one past last centre <= max
    lo += 1
    hi += 1
    np.maximum(lo, 0, out=lo)
    np.maximum(hi, 0, out=hi)
    x0, y0 = np.minimum(lo[:, 0], width), np.minimum(lo[:, 1], height)
    x1, y1 = np.minimum(hi[:, 0], width), np.minimum(hi[:, 1], height)
    return x0, x1, y0, y1


@dataclass
class TexelGeometry:
    """The texels an S x S map covers with the selected triangles.

    Attributes
    ----------
    size : int
    index : (n,) int64, flat texel index r * S + c of each covered texel (ascending)
    triangle : (n,) int64, the triangle each covered texel lies in
    bary : (n, 3) float64, its barycentric coordinates in that triangle
    overlap_texels : int, texels strictly inside two or more triangles (overlapping UVs)
    overlap_triangles : (m,) int64, the triangles involved in those overlaps
    """

    size: int
    index: np.ndarray
    triangle: np.ndarray
    bary: np.ndarray
    overlap_texels: int = 0
    overlap_triangles: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    def mask(self):
        """(S, S) bool: texels inside a UV island."""
        m = np.zeros(self.size * self.size, dtype=bool)
        m[self.index] = True
        return m.reshape(self.size, self.size)

    def triangle_map(self):
        """(S, S) int64: the triangle of each texel, -1 outside the islands."""
        m = np.full(self.size * self.size, -1, dtype=np.int64)
        m[self.index] = self.triangle
        return m.reshape(self.size, self.size)


def _row_barycentrics(rep, xs, m, local):
    """Pixel centres' x and the barycentrics (b0, b1, b2) of a block of row spans.

    ``rep``: the per-row terms of ``_affine_barycentric``'s k repeated over each row's pixels,
    ``[k0, k1 y, k2, k3, k4 y, k5]`` (y the row's centre); ``xs``: each row's first pixel, ``m``
    its pixel count, ``local``: each pixel's offset in its row (``_row_chunks``). b1 = (k0 x +
    k1 y) + k2 and b2 likewise, b0 = 1 - b1 - b2: the same sums, in the same order, as
    ``_barycentric`` per pixel, so the rasterisers give its values to the bit.
    """
    px = np.repeat(xs, m)
    px += local
    px = px + 0.5
    b1 = rep[0] * px
    b1 += rep[1]
    b1 += rep[2]
    b2 = rep[3] * px
    b2 += rep[4]
    b2 += rep[5]
    b0 = 1.0 - b1
    b0 -= b2
    return px, b0, b1, b2


def _inside_spans(k, row_tri, yc, xs, n, tol, skip):
    """Row spans (first pixel ``xs``, count ``n``, of triangle ``row_tri`` at height ``yc``)
    trimmed at both ends to the pixels whose barycentrics (b0, b1, b2) are all >= ``tol``,
    evaluated as ``_row_barycentrics`` does per pixel. Returns (first pixel, count, settled):
    the rows ``skip`` marks, and those not settled within ``_TRIM_PASSES`` tests per end, keep
    their span and are False in ``settled``, for the caller to test pixel by pixel.

    Only the ends are tested. Along a row the pixel centres x + 0.5 are exact and b1 = (k0 x +
    k1 y) + k2 is monotone in x (every rounding step is), b2 likewise, so each of their tests
    holds on a run of pixels. b0 = (1 - b1) - b2 is monotone too unless b1 and b2 run opposite
    ways; then its rounding error (about |k| times the coordinates times 2^-52) can make it fail
    between two pixels that pass only where, between them, it stays within that error of
    ``tol``. On the slivers ``_ill_conditioned`` marks, which the callers ``skip``, the error
    reaches 1e-3 and does that (a test has one); elsewhere it is below about 2e-6, and b0 would
    have to be flat along the row to within it, at the tolerance: barring such a row, the
    trimmed spans are the pixels a test per pixel keeps. ``_row_spans`` (tolerance 1e-3)
    leaves (1e-3 - 1e-6) / |a| pixels beyond an end, a pixel or less unless an edge is nearly
    parallel to the rows or the triangle far larger than the image: rows still unsettled after
    ``_TRIM_PASSES`` tests per end are left to the test per pixel, which bounds the work.
    """
    xs0, n0 = xs, n
    xs, n = xs.copy(), n.copy()
    settled = ~np.asarray(skip, dtype=bool)
    k1y, k4y = k[:, 1].take(row_tri) * yc, k[:, 4].take(row_tri) * yc
    for last in (False, True):
        todo = np.flatnonzero(settled & (n > 0))
        for _ in range(_TRIM_PASSES):
            if len(todo) == 0:
                break
            # The end pixel of each row as a one-pixel span, through the per-pixel arithmetic.
            t = row_tri.take(todo)
            end = xs.take(todo) + (n.take(todo) - 1 if last else 0)
            rep = [k[:, 0].take(t), k1y.take(todo), k[:, 2].take(t),
                   k[:, 3].take(t), k4y.take(todo), k[:, 5].take(t)]
            _, b0, b1, b2 = _row_barycentrics(rep, end, 1, np.zeros(len(todo), np.int64))
            out = todo[~((b0 >= tol) & (b1 >= tol) & (b2 >= tol))]  # (NaN fails, as per pixel)
            if not last:
                xs[out] += 1
            n[out] -= 1
            todo = out[n.take(out) > 0]
        settled[todo] = False
    xs[~settled], n[~settled] = xs0[~settled], n0[~settled]
    return xs, n, settled


def rasterise_uv(tri_uvs, size):
    """Rasterise triangles given by their corner UVs into an S x S texel grid.

    Parameters
    ----------
    tri_uvs : (M, 3, 2) array
        UVs of each triangle's corners, in the [0, 1] tile (parts outside are clipped).
    size : int
        S, the map's side in texels.

    Returns
    -------
    TexelGeometry
        Each texel whose centre lies in a triangle, with that triangle and the barycentric
        coordinates. Where triangles overlap, the texel goes to the triangle it is deepest
        inside; texels strictly inside two or more triangles are counted as overlaps.

    Examples
    --------
    >>> g = rasterise_uv(np.array([[[0, 0], [1, 0], [0, 1]]], float), 4)
    >>> int(len(g.index)), g.overlap_texels
    (10, 0)
    """
    size = int(size)
    uv = np.asarray(tri_uvs, dtype=np.float64).reshape(-1, 3, 2)
    corners = np.empty_like(uv)
    corners[..., 0] = uv[..., 0] * size
    corners[..., 1] = (1.0 - uv[..., 1]) * size
    x0, x1, y0, y1 = _boxes(corners, size, size)
    owner = np.full(size * size, -1, dtype=np.int64)
    b1_map = np.zeros(size * size, dtype=np.float32)
    b2_map = np.zeros(size * size, dtype=np.float32)
    overlaps = []
    edge = []
    k = _affine_barycentric(corners)
    # Row by row: b1 = (k0 x + k1 y) + k2 and the like, the terms
    # constant along a row made once per row (the sums and their order are _barycentric's).
    row_tri, row_y, xs, n = _row_spans(x0, x1, y0, y1, k)
    yc = row_y + 0.5
    per_row = [k[:, 0].take(row_tri), k[:, 1].take(row_tri) * yc, k[:, 2].take(row_tri),
               k[:, 3].take(row_tri), k[:, 4].take(row_tri) * yc, k[:, 5].take(row_tri)]
    first_pixel = row_y * size + xs
    for lo, hi, local in _row_ranges(n, _ROW_BLOCK):
        m = n[lo:hi]
        rep = [np.repeat(v[lo:hi], m) for v in per_row]
        px, b0, b1, b2 = _row_barycentrics(rep, xs[lo:hi], m, local)
        bmin = np.minimum(np.minimum(b0, b1), b2)
        tri = np.repeat(row_tri[lo:hi], m)
        pix = np.repeat(first_pixel[lo:hi], m)
        pix += local
        # Strictly inside: a texel can be strictly inside two triangles only where UVs overlap.
        strict = bmin > _STRICT_EPS
        sp, st = pix[strict], tri[strict]
        taken = owner[sp] >= 0
        if taken.any():
            overlaps.append(sp[taken])
        owner[sp] = st
        b1_map[sp] = b1[strict]
        b2_map[sp] = b2[strict]
        clash = owner[sp] != st
        if clash.any():
            overlaps.append(sp[clash])
        near = (bmin >= _INSIDE_EPS) & ~strict
        edge.append((pix[near], tri[near], np.column_stack([b1[near], b2[near]]), bmin[near]))
    # Texels on (or within 1e-4 of) an edge: the candidate deepest inside, if still free.
    if edge:
        pix = np.concatenate([e[0] for e in edge])
        tri = np.concatenate([e[1] for e in edge])
        b = np.concatenate([e[2] for e in edge])
        bmin = np.concatenate([e[3] for e in edge])
        free = owner[pix] < 0
        pix, tri, b, bmin = pix[free], tri[free], b[free], bmin[free]
        order = np.lexsort((-bmin, pix))
        pix, tri, b = pix[order], tri[order], b[order]
        first = np.ones(len(pix), dtype=bool)
        first[1:] = pix[1:] != pix[:-1]
        pix, tri, b = pix[first], tri[first], b[first]
        owner[pix] = tri
        b1_map[pix] = b[:, 0]
        b2_map[pix] = b[:, 1]
    index = np.flatnonzero(owner >= 0)
    triangle = owner[index]
    bary = np.empty((len(index), 3), dtype=np.float64)
    b1, b2 = bary[:, 1], bary[:, 2]
    b1[:] = b1_map.take(index)
    b2[:] = b2_map.take(index)
    np.subtract(1.0, b1, out=bary[:, 0])
    bary[:, 0] -= b2
    # Clipped to [0, 1] (np.minimum / np.maximum in place: np.clip is slower on numpy 1.x).
    np.maximum(bary, 0.0, out=bary)
    np.minimum(bary, 1.0, out=bary)
    n_overlap, overlap_tris = 0, np.zeros(0, np.int64)
    if overlaps:
        texels = np.unique(np.concatenate(overlaps))
        n_overlap = int(len(texels))
        overlap_tris = np.unique(owner[texels])
    return TexelGeometry(size, index, triangle, bary, n_overlap, overlap_tris)


def depth_buffer(pixels, depth, triangles, width, height, near=1e-9):
    """Z-buffer of a triangle mesh seen in an image: per pixel the nearest depth, inf where empty.

    Parameters
    ----------
    pixels : (N, 2) vertex positions in the image, in pixels (FORMATS.md convention)
    depth : (N,) camera-space depth z_c of each vertex
    triangles : (M, 3) vertex indices
    width, height : int, the buffer's size in pixels

    Depth is interpolated perspective-correctly (1 / z is linear in the image). Triangles with a
    corner at z_c <= ``near`` (behind or at the camera) are left out.
    """
    tri = np.asarray(triangles, dtype=np.int64)
    depth = np.asarray(depth, dtype=np.float64)
    ok = (depth[tri] > near).all(axis=1)
    tri = tri[ok]
    corners = np.asarray(pixels, dtype=np.float64)[tri]
    inv = 1.0 / depth[tri]
    zbuf = np.full(int(width) * int(height), np.inf)
    x0, x1, y0, y1 = _boxes(corners, int(width), int(height))
    k = _affine_barycentric(corners)
    # 1 / z = b0 / z0 + b1 / z1 + b2 / z2 is affine in the pixel too: per triangle
    # 1 / z = q0 x + q1 y + q2 with q = (1/z1 - 1/z0) k[0:3] + (1/z2 - 1/z0) k[3:6] + (0, 0, 1/z0).
    d1, d2 = (inv[:, 1] - inv[:, 0])[:, None], (inv[:, 2] - inv[:, 0])[:, None]
    q = d1 * k[:, 0:3] + d2 * k[:, 3:6]
    q[:, 2] += inv[:, 0]
    # Row by row: the spans trimmed to the pixels inside by testing their ends
    # (``_inside_spans``), then 1 / z alone per pixel; slivers and the rows the end tests do not
    # settle are tested pixel by pixel, as ``rasterise_uv`` does. Both from terms made once per
    # row and repeated over its pixels (the same sums, in the same order, as per pixel).
    row_tri, row_y, xs, n = _row_spans(x0, x1, y0, y1, k)
    yc = row_y + 0.5
    slivers = _ill_conditioned(k, x1, y1).take(row_tri)
    xs, n, settled = _inside_spans(k, row_tri, yc, xs, n, _DEPTH_EPS, skip=slivers)
    trimmed, tested = np.flatnonzero(settled & (n > 0)), np.flatnonzero(~settled & (n > 0))
    for rows, per_pixel_k in ((trimmed, None), (tested, k)):
        _scatter_depths(zbuf, int(width), per_pixel_k, q, row_tri[rows], row_y[rows], yc[rows],
                        xs[rows], n[rows])
    return zbuf.reshape(int(height), int(width))


def _scatter_depths(zbuf, width, k, q, row_tri, row_y, yc, xs, n):
    """Into the flat ``zbuf``, the depths 1 / (q0 x + q1 y + q2) of the row spans' pixels: all of
    them (``k`` None), or those whose barycentrics (``k``, ``_row_barycentrics``) are all >=
    ``_DEPTH_EPS``."""
    per_row = [q[:, 0].take(row_tri), q[:, 1].take(row_tri) * yc, q[:, 2].take(row_tri)]
    if k is not None:
        per_row += [k[:, 0].take(row_tri), k[:, 1].take(row_tri) * yc, k[:, 2].take(row_tri),
                    k[:, 3].take(row_tri), k[:, 4].take(row_tri) * yc, k[:, 5].take(row_tri)]
    first_pixel = row_y * width + xs
    for lo, hi, local in _row_ranges(n, _ROW_BLOCK):
        m = n[lo:hi]
        at = np.repeat(first_pixel[lo:hi], m)
        at += local
        if k is None:
            px = np.repeat(xs[lo:hi], m)
            px += local
            px = px + 0.5
        else:
            rep = [np.repeat(v[lo:hi], m) for v in per_row[3:]]
            px, b0, b1, b2 = _row_barycentrics(rep, xs[lo:hi], m, local)
        inv_z = np.repeat(per_row[0][lo:hi], m)
        inv_z *= px
        inv_z += np.repeat(per_row[1][lo:hi], m)
        inv_z += np.repeat(per_row[2][lo:hi], m)
        if k is not None:
            inside = (b0 >= _DEPTH_EPS) & (b1 >= _DEPTH_EPS) & (b2 >= _DEPTH_EPS)
            at, inv_z = at[inside], inv_z[inside]
        np.minimum.at(zbuf, at, 1.0 / inv_z)


def sample_at_texels(seen, image, texels, gain=None, dtype=np.float64):
    """(m, 3) colours of one photo at ``texels`` (sorted texel indices), NaN where the photo
    does not see them: ``seen`` is the photo's (idx, px) from the bake (its seen texels,
    sorted, and their pixel positions), sampled by ``sample_bilinear``, times ``gain`` (3,)
    (float32, as the bake applies it) when given. ``dtype``: of the result (float64 by
    default; the samples are float32, so float32 holds them exactly)."""
    idx, px = seen
    texels = np.asarray(texels)
    out = np.full((len(texels), 3), np.nan, dtype=dtype)
    if len(idx) and len(texels):
        end = int(max(idx[-1], texels[-1])) + 1
        if end <= 16 * (len(idx) + len(texels)):
            # Where each texel is among the seen ones, by a table over the texel numbers (a
            # scatter and a gather: a third of the binary searches' time on a bake's lists).
            where = np.full(end, -1, dtype=np.int32 if len(idx) < 2**31 else np.int64)
            where[idx] = np.arange(len(idx), dtype=where.dtype)
            pos = where.take(texels)
            hit = pos >= 0
        else:
            pos = np.minimum(np.searchsorted(idx, texels), len(idx) - 1)
            hit = idx[pos] == texels
        at = pos[hit]
        values = sample_bilinear(image, px[at, 0], px[at, 1])
        out[hit] = values if gain is None else values * np.asarray(gain, np.float32)
    return out


def sample_bilinear(image, x, y):
    """Bilinear samples of ``image`` (H, W) or (H, W, C) at continuous pixel positions.

    Pixel centres are at (i + 0.5, j + 0.5) (FORMATS.md); positions are clamped half a pixel
    inside the border. Returns (n,) or (n, C) float32.

    A uint8 ``image`` is always taken as sRGB-encoded values (an 8-bit photo as read,
    ``core.imageio.read_photo(keep_8bit=True)``; pass a uint8 mask or map as float): its four
    neighbours are linearised by the 256-entry table (``core.colour.srgb8_table``) before the
    interpolation, so the samples are those of
    ``sample_bilinear(srgb8_to_linear(image), x, y)``, bit for bit, without converting the
    whole photo.
    """
    image = np.asarray(image)
    h, w = image.shape[:2]
    flat = image.reshape(h * w, -1)
    table = None
    if flat.dtype == np.uint8:
        from .colour import srgb8_table

        table = srgb8_table()
    x = np.asarray(x)
    y = np.asarray(y)
    if x.size > _SAMPLE_BLOCK and x.ndim == 1 and x.shape == y.shape:
        # In blocks: the same arithmetic on cache-sized temporaries.
        out = np.empty((x.size, flat.shape[1]), dtype=np.float32)
        for begin in range(0, x.size, _SAMPLE_BLOCK):
            part = slice(begin, begin + _SAMPLE_BLOCK)
            out[part] = _sample_bilinear(flat, h, w, x[part], y[part], table)
    else:
        out = _sample_bilinear(flat, h, w, x, y, table)
    return out[:, 0] if image.ndim == 2 else out


def _sample_bilinear(flat, h, w, x, y, table=None):
    # (np.minimum / np.maximum with float32 bounds: np.clip with Python floats is 3x slower.)
    fx = np.asarray(x, dtype=np.float32) - np.float32(0.5)
    np.maximum(fx, np.float32(0.0), out=fx)
    np.minimum(fx, np.float32(w - 1.0), out=fx)
    fy = np.asarray(y, dtype=np.float32) - np.float32(0.5)
    np.maximum(fy, np.float32(0.0), out=fy)
    np.minimum(fy, np.float32(h - 1.0), out=fy)
    ix = fx.astype(np.int32)
    iy = fy.astype(np.int32)
    if w > 1:
        np.minimum(ix, w - 2, out=ix)
    if h > 1:
        np.minimum(iy, h - 2, out=iy)
    fx -= ix
    fy -= iy
    i00 = iy.astype(np.intp)
    i00 *= w
    i00 += ix
    dx = 1 if w > 1 else 0
    dy = w if h > 1 else 0
    # The four neighbours' rows, then the interpolation channel by channel: 1-D arithmetic on
    # strided columns (an (n, C) array times an (n, 1) one loops over C innermost, slowly).
    C = flat.shape[1]
    t00 = np.take(flat, i00, axis=0)
    i00 += dx
    t01 = np.take(flat, i00, axis=0)
    i00 += dy
    t11 = np.take(flat, i00, axis=0)
    i00 -= dx
    t10 = np.take(flat, i00, axis=0)
    if table is not None:  # sRGB codes -> linear light, only at the pixels sampled
        t00, t01, t11, t10 = table.take(t00), table.take(t01), table.take(t11), table.take(t10)
    out = np.empty((len(fx), C), dtype=np.float32)
    for c in range(C):
        a = t00[:, c]
        top = t01[:, c] - a
        top *= fx
        top += a
        b = t10[:, c]
        bottom = t11[:, c] - b
        bottom *= fx
        bottom += b
        bottom -= top
        bottom *= fy
        bottom += top
        out[:, c] = bottom
    return out


def rasterise_view(V, T, cam, supersample=1):
    """Per pixel of ``cam``'s image (times ``supersample`` a side) the nearest triangle of
    (V, T) and its perspective-correct barycentric coordinates: a z-buffer at the pixel centres.

    Returns
    -------
    tid : (H s, W s) int64, the triangle's index (-1: no triangle)
    bary : (H s, W s, 3) float64, barycentric coordinates of the surface point (sum 1)

    Triangles with a corner behind the camera are skipped. The benchmarks' renderer and
    ``core.camera_align``'s view of the head.
    """

    W, H = cam.width * supersample, cam.height * supersample
    xc = cam.to_camera(V)
    z = xc[:, 2]
    ok = (z[T] > 1e-6).all(axis=1)
    tri = np.flatnonzero(ok)
    p = (cam.focal_px * xc[:, :2] / np.where(z > 1e-6, z, 1.0)[:, None] + cam.principal_point) * supersample
    corners = p[T[tri]]
    inv = 1.0 / z[T[tri]]
    x0, x1, y0, y1 = _boxes(corners, W, H)
    k = _affine_barycentric(corners)
    best_z = np.full(W * H, np.inf)
    best_t = np.full(W * H, -1, dtype=np.int64)
    best_b = np.zeros((W * H, 3))
    for t, x, y in _chunks(x0, x1, y0, y1):
        b0, b1, b2 = _barycentric(k, t, x + 0.5, y + 0.5)
        inside = (b0 >= -1e-6) & (b1 >= -1e-6) & (b2 >= -1e-6)
        t, x, y = t[inside], x[inside], y[inside]
        b = np.column_stack([b0[inside], b1[inside], b2[inside]]) * inv[t]
        iz = b.sum(axis=1)
        zz = 1.0 / iz
        pix = y * W + x
        order = np.lexsort((zz, pix))
        pix, zz, t, b, iz = pix[order], zz[order], t[order], b[order], iz[order]
        first = np.ones(len(pix), bool)
        first[1:] = pix[1:] != pix[:-1]
        pix, zz, t, b, iz = pix[first], zz[first], t[first], b[first], iz[first]
        better = zz < best_z[pix]
        pix = pix[better]
        best_z[pix] = zz[better]
        best_t[pix] = tri[t[better]]
        best_b[pix] = b[better] / iz[better, None]
    return best_t.reshape(H, W), best_b.reshape(H, W, 3)
