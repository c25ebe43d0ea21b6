"""One photo per region of the texture, blended only near the seams (issue 15, "No ghosting").

Why not the weighted mean. With real clicks or detections the fitted geometry is a few pixels
off, so the photos' copies of an eye, a lip line or a brow land a few texels apart in texture
space; the weighted mean of ``core.texture`` (Pighin et al. 1998) then shows both copies at
half strength (a double edge) and smears the skin. Two known cures:

(a) choose one photo per region ("Let There Be Color!", Waechter, Moehrle and Goesele,
    ECCV 2014) and hide the seams between the regions by levelling the colours and blending
    over a narrow band (multi-band blending, Burt and Adelson 1983);
(b) warp every photo's contribution onto a reference by optical flow in texture space before
    blending ("Floating Textures", Eisemann et al. 2008).

We use (a). Its failure is bounded: a seam shows at worst one photo's edge next to another's,
never two copies of one edge on top of each other, and a label choice by graph cuts is
repeatable and, for a Potts seam cost, within a factor of two of the least energy (below).
Flow (b) needs a dense, reliable flow
between photos that differ in exposure, shading and sampling density, is only as good as its
regularisation on smooth skin (where there is nothing to match), costs several dense flow
solves per photo pair per bake, and fails silently (a wrong flow is a new distortion, not a
seam). The ghosting test (``tests/core/test_texture_ghosting.py``) and the benchmarks
(``bench/texture_select.py``, ``bench/leave_one_out.py``; docs/benchmarks.md) measure the
choice. Measured: two photos 3 px apart give one edge 0.9 texel wide (10-90 %) where the
weighted mean gives two steps 4.3 texels wide; on the Cycles ground truth the selection is
within 0.5-0.7 dB of the weighted mean over every seen texel; predicting a left-out photo it
is 0.5-0.8 dB better with exact geometry (the sharpest photo, not a mean of resampled ones)
and 0.5-0.7 dB worse with geometry 3 px off. The last is the price of one sharp copy: for a
view between two photos, the mean of their two misplaced copies lies, blurred, between them,
where the left-out photo has it, and PSNR prefers that blur to one sharp copy 1.5-3 px off.
Flow warping (b) would move the copies to the middle and win there; it is the next step if
the left-out figures on real photos ask for it. A low band taken from the mean of all photos
instead of the labels was tried: +0.1-0.2 dB there, at the cost of a halo around every
misregistered edge, so not kept.

The labelling (per triangle t of the baked faces, label l_t = the photo it takes its detail
from) minimises, as in Waechter et al.,

    E(l) = sum_t D_t(l_t) + lambda sum_{(t, u) adjacent, l_t != l_u} (1 + beta c_tu(l_t, l_u))

- data term D_t(k) = 1 - q_t(k) / max_j q_t(j), with the quality

      q_t(k) = mean_{p in t} m^k(p) * min(r_t^k, 2) * (1/2 + s_t^k / 2),

  m^k the texture weight of ``core.texture`` (visibility x positional certainty n.d x feather:
  frontal, unoccluded views away from the photo's boundaries), r_t^k photo pixels per texel
  (close views; beyond two pixels per texel more resolution does not help) and s_t^k the
  photo's colour standard deviation over t relative to the largest over the photos (sharp
  views: a defocused or moving photo has less contrast over the same surface; Waechter et al.
  use the gradient magnitude integral for the same reason). A photo seeing less than
  ``min_visible`` of t's texels cannot be t's label (D = inf).
- seam term: a Potts penalty lambda per edge between triangles of different labels, raised
  by beta times the photos' disagreement c_tu(a, b) = (d_t(a, b) + d_u(a, b)) / 2 with
  d_t(a, b) the mean absolute difference of photos a and b over t's texels relative to their
  mean brightness: a seam through an eye (where misregistered photos disagree) costs more than
  one through plain skin (Lempitsky and Ivanov 2007 use the same colour-difference seam cost).

E is minimised by alpha expansion (Boykov, Veksler and Zabih, "Fast Approximate Energy
Minimization via Graph Cuts", PAMI 2001), as Waechter et al. do: from the per-triangle best
photo, for each photo alpha in turn one s-t minimum cut (``scipy.sparse.csgraph.maximum_flow``)
decides which triangles switch to alpha, lowering E over all triangles at once; a pass over the
photos is repeated while it lowers E by more than 0.1 % (``label_triangles``, ``cycles``). The bake
makes one pass (``core.texture``): on the ``bake_speed`` scene a second lowers E by 1.2 % more and
gives 105 of 18,460 triangles another photo, and the known-texture bake's PSNR over every seen
texel moves by less than 0.02 dB (docs/benchmarks.md), for half of the max-flows. Where
the colour-dependent seam costs break the triangle inequality a move's pairwise terms are made
submodular by truncation (Rother et al., "Digital Tapestry", CVPR 2005). It is what removes the
speckle of single triangles whose best photo differs from their neighbours'. Cost: about 0.15-0.2 s
of CPU for the 18,460 triangles of the ICT head's face in one pass (five moves;
docs/benchmarks.md, ``bake_speed``'s stages), most of it in ``maximum_flow`` on the triangles free
to move.

The blend (``select_blend``), a two-band Burt-Adelson blend in texture space:

    T = S + G_sigma * (B - S),

S the selected composite (each texel the colour of its label's photo; within ``band``
texels of a label boundary a Gaussian-weighted mix of the labels around, so a seam is a
narrow ramp and not a step), B the weighted mean of all photos (``core.texture``'s blend) and
G_sigma * a normalised Gaussian low-pass of width ``low_sigma`` texels over the seen texels. S
gives the high frequencies (one photo's: no double edges), B the low ones (all photos, blended
widely by the feathered weights: the photos' remaining differences in exposure and shading
fade over the low-pass width instead of stepping at the seams; Waechter et al.'s local
colour adjustment does the same with a Poisson solve). A misregistration of s texels leaves
at most a smooth halo of relative height about s / (2.5 sigma) from the low band, spread over
sigma, never a second edge.
"""
from typing import NamedTuple

import numpy as np

from .raster import sample_bilinear


def triangle_adjacency(triangles):
    """Pairs (E, 2) of triangle indices sharing an edge (both orders not repeated).

    >>> triangle_adjacency(np.array([[0, 1, 2], [2, 1, 3], [4, 5, 6]])).tolist()
    [[0, 1]]
    """
    t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if len(t) == 0:
        return np.zeros((0, 2), np.int64)
    edges = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    edges.sort(axis=1)
    owner = np.tile(np.arange(len(t), dtype=np.int64), 3)
    key = edges[:, 0] * (int(t.max()) + 1) + edges[:, 1]
    order = np.argsort(key, kind="stable")
    key, owner = key[order], owner[order]
    same = np.flatnonzero(key[1:] == key[:-1])
    # A non-manifold edge (3+ triangles) links consecutive owners only: enough for a seam cost.
    pairs = np.sort(np.column_stack([owner[same], owner[same + 1]]), axis=1)
    return pairs[pairs[:, 0] != pairs[:, 1]]


def _seam_costs(pairs, labels_a, labels_b, disagreement, smoothness, contrast):
    """V(a, b) = lambda (1 + beta (d_t(a, b) + d_u(a, b)) / 2) for a != b, 0 for a = b, per pair."""
    t, u = pairs[:, 0], pairs[:, 1]
    if disagreement is None:
        c = np.zeros(len(pairs))
    else:
        c = 0.5 * (disagreement[t, labels_a, labels_b] + disagreement[u, labels_a, labels_b])
    return np.where(labels_a == labels_b, 0.0, smoothness * (1.0 + contrast * c))


def labelling_energy(labels, cost, pairs, disagreement=None, smoothness=0.3, contrast=10.0):
    """E(l) of the module docstring (labels -1 count as no seam and no data)."""
    ok = labels >= 0
    data = float(cost[np.flatnonzero(ok), labels[ok]].sum())
    both = ok[pairs[:, 0]] & ok[pairs[:, 1]]
    p = pairs[both]
    return data + float(_seam_costs(p, labels[p[:, 0]], labels[p[:, 1]], disagreement, smoothness, contrast).sum())


def _expand(labels, alpha, cost, pairs, disagreement, smoothness, contrast, scale=1000.0):
    """One alpha-expansion move (Boykov, Veksler and Zabih 2001) by an s-t minimum cut:
    every triangle keeps its label or takes ``alpha``, whichever lowers E the most overall.
    Pairwise terms are made submodular by truncation (Rother et al. 2005) where the seam
    costs break the triangle inequality.

    Only the triangles free to move are nodes of the graph: those already labelled ``alpha``
    and those ``alpha`` may not label (D = inf, or no label at all) keep their label, so their
    seam terms with a free neighbour are that neighbour's unary terms (exactly: the pair's
    energy with one side fixed is linear in the other, no truncation needed). The minimum cut
    over the free triangles is the full graph's (where the fixed ones were tied to their side
    by infinite capacities); the graph is a third to a half of the full one on a face."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import breadth_first_order, maximum_flow

    M = len(labels)
    labelled = labels >= 0
    free = np.isfinite(cost[:, alpha]) & labelled & (labels != alpha)
    nodes = np.flatnonzero(free)
    if len(nodes) == 0:
        return labels
    node_of = np.full(M, -1, dtype=np.int64)
    node_of[nodes] = np.arange(len(nodes))
    # Unary terms of the free triangles: e0 keeping its label, e1 taking alpha.
    e0 = cost[nodes, labels[nodes]]
    e1 = cost[nodes, alpha].copy()
    e0 = e0.copy()
    t, u = pairs[:, 0], pairs[:, 1]
    ft, fu = free[t], free[u]
    both = ft & fu
    # One side free, the other fixed at label f (its own, or alpha): the free side's seam term
    # is V(l, f) keeping its label l, V(alpha, f) taking alpha.
    for side, fixed, is_free, is_fixed in ((t, u, ft, fu), (u, t, fu, ft)):
        one = np.flatnonzero(is_free & ~is_fixed & labelled[fixed])
        if len(one):
            p = np.column_stack([side[one], fixed[one]])
            lf = labels[fixed[one]]
            keep_cost = _seam_costs(p, labels[side[one]], lf, disagreement, smoothness, contrast)
            alpha_cost = _seam_costs(p, np.full(len(one), alpha), lf, disagreement, smoothness, contrast)
            at = node_of[side[one]]
            e0 += np.bincount(at, weights=keep_cost, minlength=len(nodes))
            e1 += np.bincount(at, weights=alpha_cost, minlength=len(nodes))
    # Both free: E = A + (C - A) x_t + (D - C) x_u + (B + C - A - D) (1 - x_t) x_u (x = 1: alpha).
    pb = pairs[both]
    nt, nu = node_of[pb[:, 0]], node_of[pb[:, 1]]
    lt, lu = labels[pb[:, 0]], labels[pb[:, 1]]
    al = np.full(len(pb), alpha)
    A = _seam_costs(pb, lt, lu, disagreement, smoothness, contrast)   # keep, keep
    B = _seam_costs(pb, lt, al, disagreement, smoothness, contrast)   # keep, alpha
    C = _seam_costs(pb, al, lu, disagreement, smoothness, contrast)   # alpha, keep
    D = np.zeros(len(pb))                                              # alpha, alpha
    w = np.maximum(B + C - A - D, 0.0)
    for node, coef in ((nt, C - A), (nu, D - C)):
        e1 += np.bincount(node, weights=np.maximum(coef, 0.0), minlength=len(nodes))
        e0 += np.bincount(node, weights=np.maximum(-coef, 0.0), minlength=len(nodes))
    shift = np.minimum(e0, e1)
    e0, e1 = e0 - shift, e1 - shift
    F = len(nodes)
    src, snk = F, F + 1
    rows = np.concatenate([np.full(F, src), np.arange(F), nt])
    cols = np.concatenate([np.arange(F), np.full(F, snk), nu])
    caps = np.concatenate([e1, e0, w]) * scale
    caps = np.minimum(np.rint(caps), 2**30).astype(np.int32)
    good = (caps > 0) & (rows != cols)
    graph = csr_matrix((caps[good], (rows[good], cols[good])), shape=(F + 2, F + 2))
    graph.sum_duplicates()
    flow = maximum_flow(graph, src, snk, method="dinic").flow
    residual = (graph - flow).tocsr()
    residual.data = np.where(residual.data > 0, residual.data, 0)
    residual.eliminate_zeros()
    reached = breadth_first_order(residual, src, directed=True, return_predecessors=False)
    source_side = np.zeros(F + 2, bool)
    source_side[reached] = True
    new = labels.copy()
    new[nodes[~source_side[:F]]] = alpha
    return new


def label_triangles(cost, pairs, disagreement=None, smoothness=0.3, contrast=10.0, cycles=2):
    """Photo labels per triangle minimising E (module docstring) by alpha expansion.

    Parameters
    ----------
    cost : (M, K) data term D_t(k), ``np.inf`` where photo k may not be triangle t's label
    pairs : (E, 2) adjacent triangles (``triangle_adjacency``)
    disagreement : (M, K, K) d_t(a, b) or None (plain Potts)
    smoothness : lambda, contrast : beta
    cycles : passes over all labels (stops early when a pass lowers E by less than 0.1 %)

    Returns
    -------
    (M,) int64 labels, -1 where no photo may be the label
    """
    cost = np.asarray(cost, dtype=np.float64)
    M, K = cost.shape
    valid = np.isfinite(cost)
    labels = np.where(valid.any(axis=1), np.argmin(np.where(valid, cost, np.inf), axis=1), -1)
    if K < 2 or len(pairs) == 0 or smoothness <= 0:
        return labels.astype(np.int64)
    pairs = np.asarray(pairs, dtype=np.int64)
    energy = labelling_energy(labels, cost, pairs, disagreement, smoothness, contrast)
    for _ in range(int(cycles)):
        before = energy
        for alpha in range(K):
            trial = _expand(labels, alpha, cost, pairs, disagreement, smoothness, contrast)
            e = labelling_energy(trial, cost, pairs, disagreement, smoothness, contrast)
            if e < energy:
                labels, energy = trial, e
        if before - energy <= 1e-3 * abs(before):
            break
    return labels.astype(np.int64)


def triangle_statistics(texel_triangle, n_triangles, weights, sub, sub_colours, seen_texels=None):
    """Per triangle and photo: mean weight, visible share, colour std and pairwise disagreement.

    texel_triangle : (n,) triangle of each covered texel (0 .. n_triangles - 1)
    weights : (K, n) the texture weights m^k
    sub : (s,) indices into the n texels of a subsample (for the colour statistics)
    sub_colours : (K, s, 3) linear colours of the photos at ``sub`` (NaN where unseen), or
        ``colour_rows(...)`` of them (a ``ColourRows``: the same figures, not converted here)
    seen_texels : optional list of K index arrays, the texels where m^k > 0, those and no other
        (every one counts as visible; the sums then run over those only: the same figures, the
        other texels add nothing)

    Returns mean_weight (M, K), visible (M, K), spread (M, K), disagreement (M, K, K).
    """
    K = weights.shape[0]
    M = int(n_triangles)
    count = np.maximum(np.bincount(texel_triangle, minlength=M), 1).astype(np.float64)
    mean_w = np.empty((M, K))
    visible = np.empty((M, K))
    for k in range(K):
        if seen_texels is not None:
            at = seen_texels[k]
            tri_k = texel_triangle.take(at)
            mean_w[:, k] = np.bincount(tri_k, weights=weights[k].take(at), minlength=M) / count
            # (m^k > 0 at every one of these texels: the counts are the visible ones)
            visible[:, k] = np.bincount(tri_k, minlength=M) / count
            continue
        mean_w[:, k] = np.bincount(texel_triangle, weights=weights[k], minlength=M) / count
        visible[:, k] = np.bincount(texel_triangle, weights=(weights[k] > 0).astype(np.float64),
                                    minlength=M) / count
    tri_s = texel_triangle[sub]
    colours, seen = sub_colours if isinstance(sub_colours, ColourRows) else colour_rows(sub_colours)
    # lum = the channels' mean, as ``mean(axis=2)`` sums and divides.
    lum = colours[:, 0] + colours[:, 1]
    lum += colours[:, 2]
    lum /= 3
    spread = np.zeros((M, K))
    for k in range(K):
        n_k = np.bincount(tri_s, weights=seen[k], minlength=M)
        s1 = np.bincount(tri_s, weights=lum[k], minlength=M)
        s2 = np.bincount(tri_s, weights=lum[k] ** 2, minlength=M)
        mean = np.divide(s1, n_k, out=np.zeros(M), where=n_k > 0)
        var = np.divide(s2, n_k, out=np.zeros(M), where=n_k > 0) - mean ** 2
        spread[:, k] = np.sqrt(np.maximum(var, 0.0)) / (mean + 0.02)
    disagreement = np.ones((M, K, K))
    disagreement[:, np.arange(K), np.arange(K)] = 0.0
    for a in range(K):
        for b in range(a + 1, K):
            both = seen[a] & seen[b]
            n_ab = np.bincount(tri_s, weights=both, minlength=M)
            ca, cb = colours[a], colours[b]
            diff = np.abs(ca[0] - cb[0])
            diff += np.abs(ca[1] - cb[1])
            diff += np.abs(ca[2] - cb[2])
            diff *= both
            level = ca[0] + cb[0]
            level += ca[1] + cb[1]
            level += ca[2] + cb[2]
            level = level / 2.0 * both
            d = np.bincount(tri_s, weights=diff, minlength=M)
            m = np.bincount(tri_s, weights=level, minlength=M)
            rel = np.divide(d, m + 0.06 * n_ab, out=np.ones(M), where=n_ab > 0)
            disagreement[:, a, b] = disagreement[:, b, a] = np.minimum(rel, 1.0)
    return mean_w, visible, spread, disagreement


class ColourRows(NamedTuple):
    """Photos' colours at a subsample of texels as ``triangle_statistics`` sums them."""

    rows: np.ndarray  # (K, 3, s): each channel contiguous, 0 where unseen
    seen: np.ndarray  # (K, s) bool


def colour_rows(sub_colours, gains=None):
    """``ColourRows`` of photos' colours (K, s, 3) (NaN where unseen; or a list of K (s, 3)
    arrays): each channel a contiguous row, times ``gains`` (K, 3) if given (as float32, as
    ``core.raster.sample_at_texels`` applies a gain), 0 where unseen. ``triangle_statistics``
    sums over the three channels as 1-D additions (a sum over an axis of length 3 loops
    slowly); this is its input in that form. The rows keep the colours' float type (float32
    times float32 gains).
    """
    K = len(sub_colours)
    s = len(sub_colours[0]) if K else 0
    dtype = np.float32
    if gains is None and K:
        dtype = np.result_type(np.float32, *[np.asarray(c).dtype for c in sub_colours])
    rows = np.empty((K, 3, s), dtype=dtype)
    for k in range(K):
        for c in range(3):
            if gains is None:
                rows[k, c] = sub_colours[k][:, c]
            else:
                np.multiply(sub_colours[k][:, c], np.float32(gains[k][c]), out=rows[k, c])
    seen = ~np.isnan(rows[:, 0])
    np.copyto(rows, 0.0, where=np.isnan(rows))
    return ColourRows(rows, seen)


def photo_sharpness(spread):
    """s^k (K,): the median over triangles seen by two or more photos of photo k's colour
    spread relative to the largest photo's there. One figure per photo: a defocused or moving
    photo is blurred all over, while per triangle the spreads compare where each photo's copy
    of an edge falls (a misregistration), not how sharp it is."""
    top = spread.max(axis=1)
    several = ((spread > 0).sum(axis=1) >= 2) & (top > 0)
    if not several.any():
        return np.ones(spread.shape[1])
    rel = spread[several] / top[several, None]
    out = np.ones(spread.shape[1])
    for k in range(spread.shape[1]):
        seen = spread[several, k] > 0
        if seen.any():
            out[k] = float(np.median(rel[seen, k]))
    return out / out.max()


def label_cost(mean_weight, visible, pixels_per_texel, spread, min_visible=0.75, max_density=2.0):
    """The data term D_t(k) = 1 - q_t(k) / max_j q_t(j) (module docstring), inf where invalid."""
    q = mean_weight * np.minimum(pixels_per_texel, max_density) * (0.5 + 0.5 * photo_sharpness(spread))
    q = np.where(visible >= min_visible, q, 0.0)
    top = q.max(axis=1, keepdims=True)
    cost = np.where(q > 0, 1.0 - np.divide(q, top, out=np.zeros_like(q), where=top > 0), np.inf)
    return cost


def seam_triangles(tri_vertices, labels):
    """(M,) bool: triangles with a vertex that a triangle of another label shares (the only
    ones with texels near a seam, for bands narrower than a triangle)."""
    tv = np.asarray(tri_vertices, dtype=np.int64)
    n_v = int(tv.max()) + 1 if tv.size else 0
    lab = np.repeat(np.asarray(labels, dtype=np.int64), 3)
    lo = np.full(n_v, np.iinfo(np.int64).max)
    hi = np.full(n_v, np.iinfo(np.int64).min)
    np.minimum.at(lo, tv.ravel(), lab)
    np.maximum.at(hi, tv.ravel(), lab)
    return (lo[tv] != hi[tv]).any(axis=1)


def band_weights(size, index, texel_label, K, band=1.0, candidates=None):
    """(K, n) narrow-band weights h^k of the covered texels ``index`` (flat, S x S map).

    h^k(p) = sum_q g(p - q) [l(q) = k] / sum_q g(p - q) [l(q) >= 0], g a Gaussian of standard
    deviation ``band`` texels truncated at 2 ``band``: 1 for the label's photo inside a region,
    a ramp about 2.5 ``band`` texels wide across a seam. Evaluated at the texels
    ``candidates`` ((n,) bool, e.g. those of ``seam_triangles``; default: all) that see
    another label; the rest keep the indicator of their own label.
    """
    n = len(index)
    h = np.empty((K, n), dtype=np.float32)
    for k in range(K):  # the indicators, one comparison per label (not a 2-D scatter)
        np.equal(texel_label, k, out=h[k], casting="unsafe")
    if band <= 0:
        return h
    from scipy import ndimage

    near = np.arange(n) if candidates is None else np.flatnonzero(candidates)
    if len(near) == 0:
        return h
    at = index[near]
    acc = np.zeros((K, len(near)), dtype=np.float32)
    # One label map; each label's indicator by one comparison into a reused buffer, filtered
    # into another (no per-label scatter, no fresh full-size arrays).
    label_map = np.full(size * size, -1, dtype=np.int16 if K < 2**15 else np.int64)
    label_map[index] = texel_label
    present = np.bincount(texel_label[texel_label >= 0], minlength=K)
    onehot = np.empty((size, size), dtype=np.float32)
    across = np.empty((size, size), dtype=np.float32)
    # scipy.ndimage.gaussian_filter's kernel (truncated at 2 band, zero outside the map),
    # applied along the rows to the whole map (fast: contiguous), then down the columns at the
    # candidates only (a few gathers; ndimage's pass along axis 0 is strided and slow).
    radius = int(2.0 * band + 0.5)
    taps = np.exp(-0.5 * (np.arange(-radius, radius + 1) / band) ** 2)
    taps /= taps.sum()
    row_of = at // size
    shifted = [(taps[radius + d], np.clip(at + d * size, 0, size * size - 1),
                (row_of + d >= 0) & (row_of + d < size)) for d in range(-radius, radius + 1)]
    for k in range(K):
        if present[k] == 0:
            continue
        np.equal(label_map.reshape(size, size), k, out=onehot, casting="unsafe")
        ndimage.correlate1d(onehot, taps, axis=1, output=across, mode="constant")
        flat = across.reshape(-1)
        total_k = np.zeros(len(at), dtype=np.float32)
        for tap, where, inside in shifted:
            total_k += np.float32(tap) * np.where(inside, flat.take(where), np.float32(0.0))
        acc[k] = total_k
    total = acc.sum(axis=0)
    mixed = np.flatnonzero((acc.max(axis=0) < total * (1 - 1e-6)) & (total > 0))
    h[:, near[mixed]] = acc[:, mixed] / total[mixed]
    return h


def _grid(size, index, max_side):
    """Block size, coarse side, and per covered texel its row, column and coarse cell."""
    block = max(1, size // max_side)
    if size % block:
        block = 1
    s = size // block
    rows, cols = texel_rows_cols(size, index)
    coarse = np.arange(size, dtype=np.int32) // block  # a small table instead of two divisions per texel
    cell = coarse.take(rows) * np.int32(s) + coarse.take(cols)
    return block, s, rows, cols, cell


def texel_rows_cols(size, index):
    """(rows, cols) int32 of the ascending flat texel indices ``index`` of an S x S map:
    ``np.divmod(index, size)`` without a division per texel (the rows from where each row's
    texels start, by one binary search per row)."""
    starts = np.searchsorted(index, np.arange(size + 1, dtype=np.int64) * size)
    rows = np.repeat(np.arange(size, dtype=np.int32), np.diff(starts))
    cols = (index - rows.astype(np.int64) * size).astype(np.int32)
    return rows, cols


def _blur_support(image, sigma, truncate):
    """``ndimage.gaussian_filter(image.astype(np.float32), sigma, mode="constant", truncate=...)``,
    the same floats, computed over the box of the nonzero pixels widened by the kernel's radius
    only: the blur is exactly 0 beyond it (every product is), and inside it each output sums the
    same inputs with the same taps in the same order (the zeros the box's edge pads with are
    the map's own). A label's region is a fraction of the map."""
    from scipy import ndimage

    out = np.zeros(image.shape, dtype=np.float32)
    rows = np.flatnonzero(image.any(axis=1))
    if len(rows) == 0:
        return out
    cols = np.flatnonzero(image[rows[0]:rows[-1] + 1].any(axis=0))
    radius = int(truncate * float(sigma) + 0.5) + 1  # (scipy's kernel radius, and one more)
    r0, r1 = max(rows[0] - radius, 0), min(rows[-1] + 1 + radius, image.shape[0])
    c0, c1 = max(cols[0] - radius, 0), min(cols[-1] + 1 + radius, image.shape[1])
    out[r0:r1, c0:c1] = ndimage.gaussian_filter(image[r0:r1, c0:c1].astype(np.float32), sigma,
                                                mode="constant", truncate=truncate)
    return out


def wide_weights(size, index, texel_label, K, sigma, max_side=512, grid=None):
    """(K, n) the low band's weights: the labels' indicators blurred by a Gaussian of ``sigma``
    texels (normalised over labelled texels), at most at ``max_side`` squared, interpolated.
    1 for the label's photo farther than about 2 sigma from a seam, a wide ramp across it.
    ``grid``: ``_grid(size, index, max_side)`` if already made (it is shared with ``low_pass_rows``)."""
    from scipy import ndimage

    block, s, rows, cols, cell = _grid(size, index, max_side) if grid is None else grid
    n = len(index)
    # The indicators, one contiguous row per label.
    w = np.empty((K, n), dtype=np.float32)
    for k in range(K):
        np.equal(texel_label, k, out=w[k], casting="unsafe")
    own = texel_label >= 0
    sig = max(sigma / block, 0.3)
    counts = np.bincount(cell[own].astype(np.int64) * K + texel_label[own], minlength=s * s * K).reshape(s * s, K)
    # The K blurred maps and their sum, as the channels of one image (one interpolation below).
    blurred = np.empty((s, s, K + 1), dtype=np.float32)
    for k in range(K):
        blurred[..., k] = _blur_support(counts[:, k].reshape(s, s), sig, 3.0)
    # The sum and the largest over the labels one map at a time (reductions over a short last
    # axis loop slowly). The sum adds in sum(axis=2)'s order for fewer than 8 photos, so to the
    # bit; from 8 on numpy sums in 8 partial sums, and the two differ by rounding (3e-7).
    total, top = blurred[..., 0].copy(), blurred[..., 0].copy()
    for k in range(1, K):
        total += blurred[..., k]
        np.maximum(top, blurred[..., k], out=top)
    blurred[..., K] = total
    # Texels whose coarse cell is all one label (most) keep the indicator; the rest interpolate.
    mixed = top < total * (1 - 1e-4)
    mixed = ndimage.binary_dilation(mixed, iterations=1)
    near = np.flatnonzero(mixed.reshape(-1).take(cell))
    if len(near) == 0:
        return w
    x, y = (cols[near] + np.float32(0.5)) / np.float32(block), (rows[near] + np.float32(0.5)) / np.float32(block)
    sampled = sample_bilinear(blurred, x, y)
    den = sampled[:, K]
    good = np.flatnonzero(den > 1e-6)
    at, inv_den = near[good], 1.0 / den[good]
    for k in range(K):
        row = w[k]
        row[at] = sampled[good, k] * inv_den
    return w


def low_pass_rows(grid, values, known, sigma, known_only=False):
    """Normalised Gaussian low-pass of per-texel ``values`` (C, n) float32 rows over the texels
    ``known`` (n,) bool of an S x S map: G * (values known) / G * known, computed on ``_grid``'s
    ``grid`` (block sums, at most ``max_side`` squared) and interpolated bilinearly back at the
    texels, returning (C, n); 0 (not computed) where the low-passed values all vanish (``values``
    is mostly 0 here: the two bands differ only near the seams). ``known_only``: evaluated at
    the ``known`` texels only (0 elsewhere)."""
    from scipy import ndimage

    C = values.shape[0]
    block, s, rows, cols, cell = grid
    sig = max(sigma / block, 0.3)
    ws = np.bincount(cell[known], minlength=s * s).astype(np.float32).reshape(s, s)
    ws = ndimage.gaussian_filter(ws, sig, mode="constant", truncate=3.0)
    nonzero_any = values[0] != 0
    for c in range(1, C):
        nonzero_any |= values[c] != 0
    nonzero = np.flatnonzero(known & nonzero_any)
    out = np.zeros((C, values.shape[1]), dtype=np.float32)
    if len(nonzero) == 0:
        return out
    # Numerator channels and the denominator, as one image (one interpolation below).
    vs = np.empty((s, s, C + 1), dtype=np.float32)
    nz_cell = cell[nonzero]
    for c in range(C):
        vs[..., c] = ndimage.gaussian_filter(
            np.bincount(nz_cell, weights=values[c, nonzero], minlength=s * s).reshape(s, s).astype(np.float32),
            sig, mode="constant", truncate=3.0)
    vs[..., C] = ws
    magnitude = np.abs(vs[..., 0])
    for c in range(1, C):  # (not max(axis=2): a reduction over a short last axis loops slowly)
        np.maximum(magnitude, np.abs(vs[..., c]), out=magnitude)
    active = ndimage.binary_dilation(magnitude > 1e-7 * max(1.0, float(magnitude.max())), iterations=1)
    at = active.reshape(-1).take(cell)
    if known_only:
        at &= known
    near = np.flatnonzero(at)
    # Interpolate numerator and denominator apart: near the islands' borders a cell's mean
    # must not be pulled toward the zeros outside.
    x, y = (cols[near] + 0.5) / block, (rows[near] + 0.5) / block
    sampled = sample_bilinear(vs, x, y)
    den = sampled[:, C]
    good = np.flatnonzero(den > 1e-6)
    texels, den = near[good], den[good]
    for c in range(C):  # one channel row at a time (not a transposed (m, C) scatter)
        out[c, texels] = sampled[:, c].take(good) / den
    return out
