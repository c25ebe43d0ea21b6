"""View similarity V^k for view-dependent texture mapping (Pighin et al. 1998, section 4.1;
seed slide "Texture Extraction": m^k = F^k P^k V^k, V^k(d) = d . d^k - d^l . d^(l+1)).

For a new viewing direction d, only the photos whose directions d^k "bracket" d count:

1. Above or below the ring of photos, d may lie inside a spherical triangle of three photo
   directions (d = a d^i + b d^j + c d^m with a, b, c >= 0; the three not on one great
   circle). Photos whose heights about ``up`` span at most ``RING_BAND_DEG`` are one ring
   (``rings``): three of one ring never make a triangle, and two of one ring only with a
   photo off it and only when they are neighbours in azimuth, so that photos taken around
   the head at slightly different heights are blended by the pair that brackets d and a
   thin triangle never pulls in a photo far to the side.
   The smallest such triangle is used, with V^k = d . d^k - s for its three corners, s the
   largest dot product between two of them (the triangle's analogue of d^l . d^(l+1)).
2. Otherwise the photos are ordered by azimuth around the ``up`` axis and d's azimuth falls
   between two neighbours l and l+1 (across the largest gap only when that gap is under 180
   degrees, i.e. the photos go all the way round); V^l = d . d^l - d^l . d^(l+1) and
   V^(l+1) = d . d^(l+1) - d^l . d^(l+1): at d = d^l, V^l = 1 - d^l . d^(l+1) > 0 and V^(l+1) = 0.
3. V is clamped at 0 and is 0 for every other photo; the weights are normalised to sum 1.
   Where nothing is left (d outside the photos' range, or far above the bracketing arc) the
   photo nearest to d counts alone. When d coincides with a photo's direction that photo counts
   alone.

Examples
--------
>>> dirs = np.array([[1.0, 0, 0], [0, 1.0, 0], [-1.0, 0, 0], [0, -1.0, 0]])
>>> view_weights(dirs[1], dirs).round(3).tolist()
[0.0, 1.0, 0.0, 0.0]
>>> view_weights(np.array([1.0, 1.0, 0.0]), dirs).round(3).tolist()
[0.5, 0.5, 0.0, 0.0]
"""
import itertools

import numpy as np

#: Photos whose heights (elevations about ``up``) span at most this many degrees are one ring
#: (rule 1, ``rings``): a hand-held ring of photos varies in height by several degrees; a
#: photo meant to be above or below it is 20 degrees or more off its middle.
RING_BAND_DEG = 20.0


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def rings(photo_directions, up=(0.0, 0.0, 1.0)):
    """(K,) int: the ring each photo belongs to (-1: none), the lowest first.

    The photos are taken in order of elevation (their angle above the plane normal to ``up``)
    and grouped while a group's heights span at most ``RING_BAND_DEG``; a group of three or
    more is a ring, at any height. Three photos of one ring never make a triangle of rule 1:
    views between them take the pair that brackets them in azimuth.

    Examples
    --------
    >>> az = np.radians([-60.0, -30.0, 0.0, 30.0, 60.0])
    >>> ring = np.column_stack([np.sin(az), -np.cos(az), [0.05, -0.08, 0.1, -0.06, 0.02]])
    >>> rings(np.vstack([ring, [[0.0, -0.7, 0.7]]])).tolist()
    [0, 0, 0, 0, 0, -1]
    """
    D = _unit(np.asarray(photo_directions, dtype=np.float64).reshape(-1, 3))
    elevation = np.degrees(np.arcsin(np.clip(D @ _unit(up), -1.0, 1.0)))
    labels = np.full(len(D), -1)
    ring, group = 0, []
    for k in list(np.argsort(elevation, kind="stable")) + [None]:
        if k is not None and (not group or elevation[k] - elevation[group[0]] <= RING_BAND_DEG):
            group.append(k)
            continue
        if len(group) >= 3:
            labels[group] = ring
            ring += 1
        group = [k]
    return labels


def _ring_neighbours(D, up, ring_of):
    """The pairs of photos next to each other in azimuth within one ring (frozensets)."""
    e1, e2 = _frame(up)
    az = np.arctan2(D @ e2, D @ e1)
    pairs = set()
    for ring in set(ring_of[ring_of >= 0].tolist()):
        members = np.flatnonzero(ring_of == ring)
        order = members[np.argsort(az[members], kind="stable")]
        gaps = np.diff(np.concatenate([az[order], az[order[:1]] + 2 * np.pi]))
        widest = int(np.argmax(gaps))
        for i in range(len(order)):
            if gaps[i] >= np.pi and i == widest:   # the ring does not go round: not across its gap
                continue
            pairs.add(frozenset((int(order[i]), int(order[(i + 1) % len(order)]))))
    return pairs


def _is_triangle(M, corners, ring_of, neighbours):
    """True when the columns of M (the photo directions ``corners``) make a triangle of rule 1:
    not on one great circle, not all three of one ring (``rings``), and two of one ring only
    when they are neighbours in azimuth (a triangle over a ring photo would take views on the
    ring between its neighbours)."""
    if abs(np.linalg.det(M)) < 1e-3:
        return False
    r = ring_of[list(corners)]
    for a, b in ((0, 1), (0, 2), (1, 2)):
        if r[a] >= 0 and r[a] == r[b]:
            c = 3 - a - b
            if r[c] == r[a] or frozenset((corners[a], corners[b])) not in neighbours:
                return False
    return True


def _triangle_weights(d, D, up):
    best, best_size = None, np.inf
    K = len(D)
    ring_of = rings(D, up)
    neighbours = _ring_neighbours(D, up, ring_of)
    for i, j, m in itertools.combinations(range(K), 3):
        M = np.column_stack([D[i], D[j], D[m]])
        if not _is_triangle(M, (i, j, m), ring_of, neighbours):
            continue
        coef = np.linalg.solve(M, d)
        if coef.min() < -1e-12:
            continue
        dots = [D[i] @ D[j], D[i] @ D[m], D[j] @ D[m]]
        size = -min(dots)  # smaller triangles have larger dot products
        if size < best_size:
            best, best_size = ((i, j, m), max(dots), coef), size
    if best is None:
        return None
    (i, j, m), s, coef = best
    w = np.zeros(K)
    for k in (i, j, m):
        w[k] = max(0.0, d @ D[k] - s)
    if w.sum() <= 0:  # obtuse triangles: fall back to the spherical barycentric coordinates
        w[[i, j, m]] = np.maximum(coef, 0.0)
    return w


def view_weights(direction, photo_directions, up=(0.0, 0.0, 1.0)):
    """Blend weights (K,) over the photos for viewing direction ``direction``.

    Parameters
    ----------
    direction : (3,) the new view's direction of projection (from the surface toward the eye;
        any length)
    photo_directions : (K, 3) the photos' directions d^k, the same way round
    up : (3,) the axis azimuths are measured around (world up; (0, 1, 0) for Y-up meshes)

    Returns
    -------
    (K,) float64, >= 0, summing to 1 (construction in the module docstring).
    """
    d = _unit(direction)
    D = _unit(np.asarray(photo_directions, dtype=np.float64).reshape(-1, 3))
    K = len(D)
    if K == 1:
        return np.ones(1)
    dots = D @ d
    nearest = int(np.argmax(dots))
    w = np.zeros(K)
    if dots[nearest] >= 1.0 - 1e-12:
        w[nearest] = 1.0
        return w
    tri = _triangle_weights(d, D, up) if K >= 3 else None
    if tri is not None and tri.sum() > 0:
        return tri / tri.sum()
    e1, e2 = _frame(up)
    az = np.arctan2(D @ e2, D @ e1)
    az_d = np.arctan2(d @ e2, d @ e1)
    order = np.argsort(az)
    sorted_az = az[order]
    gaps = np.diff(np.concatenate([sorted_az, sorted_az[:1] + 2 * np.pi]))
    # Position of d among the sorted azimuths: the pair (order[i], order[i + 1]) brackets it.
    i = int(np.searchsorted(sorted_az, az_d, side="right")) - 1
    i %= K
    gap = gaps[i]
    if gap < np.pi or i != int(np.argmax(gaps)):
        a, b = order[i], order[(i + 1) % K]
        c = D[a] @ D[b]
        w[a] = max(0.0, dots[a] - c)
        w[b] = max(0.0, dots[b] - c)
    if w.sum() <= 0:
        w[:] = 0.0
        w[nearest] = 1.0
    return w / w.sum()


def photo_directions(vertices, cameras):
    """(K, 3) unit directions d^k from the head's centre (the mean of ``vertices``) toward each
    camera's centre: the photo directions of the view-dependent material, in the frame of
    ``vertices`` (the head's object space, where the fitted cameras live)."""
    centre = np.asarray(vertices, dtype=np.float64).reshape(-1, 3).mean(axis=0)
    D = np.array([np.asarray(camera.center, dtype=np.float64) - centre for camera in cameras])
    return D / np.linalg.norm(D, axis=1, keepdims=True)


# --- The same rule as a fixed list of cells, for renderers without loops (Blender's nodes) ---


def _triangle_candidates(D, up):
    """(corners, inverse, s, size) of every photo triple that makes a triangle of rule 1
    (``_is_triangle``), smallest first, in the order ``_triangle_weights`` would prefer them
    (stable on its combination order)."""
    out = []
    ring_of = rings(D, up)
    neighbours = _ring_neighbours(D, up, ring_of)
    for i, j, m in itertools.combinations(range(len(D)), 3):
        M = np.column_stack([D[i], D[j], D[m]])
        if not _is_triangle(M, (i, j, m), ring_of, neighbours):
            continue
        dots = [D[i] @ D[j], D[i] @ D[m], D[j] @ D[m]]
        out.append(((i, j, m), np.linalg.inv(M), float(max(dots)), float(-min(dots))))
    out.sort(key=lambda c: c[3])
    return out


def _reachable(candidates, samples=40000, subdivisions=12):
    """The triangles that are the smallest containing one for some direction, found by
    sampling: ``samples`` directions spread evenly over the sphere (a Fibonacci lattice) and a
    barycentric grid inside each triangle (``subdivisions`` steps a side). A triangle chosen
    only in a region smaller than both would be dropped (the cells then pick the next rule
    there); ``cell_weights`` against ``view_weights`` measures that."""
    if not candidates:
        return []
    n = subdivisions
    grid = np.array([(a, b, n - a - b) for a in range(1, n) for b in range(1, n - a)], dtype=np.float64) / n
    i = np.arange(samples) + 0.5
    z = 1.0 - 2.0 * i / samples
    phi = np.pi * (1.0 + 5.0 ** 0.5) * i
    r = np.sqrt(1.0 - z * z)
    points = [np.column_stack([r * np.cos(phi), r * np.sin(phi), z])]
    points += [grid @ np.linalg.inv(inverse).T for _, inverse, _, _ in candidates]
    points = np.vstack(points)
    inverses = np.stack([c[1] for c in candidates])               # (T, 3, 3)
    coef = (points @ inverses.reshape(-1, 3).T).reshape(len(points), len(candidates), 3)
    inside = coef.min(axis=2) >= -1e-12
    first = np.argmax(inside, axis=1)[inside.any(axis=1)]        # smallest containing triangle
    kept = np.unique(first)
    return [candidates[k] for k in kept]


def _frame(up):
    up = _unit(up)
    e1 = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(up, e1)


def view_cells(photo_directions, up=(0.0, 0.0, 1.0)):
    """``view_weights`` as a list of cells that a loop-free evaluator (a shader node tree) can
    follow: the first cell containing the view direction d gives the weights.

    Returns
    -------
    dict with
    ``directions`` (K, 3) the unit photo directions; ``frame`` (e1, e2) the azimuth axes
    (azimuth = atan2(d . e2, d . e1)); ``triangles``: list of dicts, smallest first, with
    ``corners`` (i, j, m), ``inverse`` (3, 3) (rows r: coefficients r . d, all >= 0 inside) and
    ``s`` (V^k = max(0, d . d^k - s), or the coefficients where all three are 0); ``pairs``:
    list of dicts with ``corners`` (a, b), azimuth bounds ``low`` <= az < ``high`` (``wraps``:
    az >= low or az < high) and ``c`` = d^a . d^b (V = max(0, d . d^k - c)). Where no cell
    gives a positive weight the nearest photo counts alone. ``cell_weights`` evaluates it;
    it equals ``view_weights`` except in a triangle's region too small for ``_reachable``'s
    sampling and exactly at a photo's own direction (the core's "that photo alone", a single
    point, continuous with the cells' weights around it wherever a cell has it as a corner).
    """
    D = _unit(np.asarray(photo_directions, dtype=np.float64).reshape(-1, 3))
    K = len(D)
    e1, e2 = _frame(up)
    cells = {"directions": D, "frame": (e1, e2), "triangles": [], "pairs": []}
    if K < 2:
        return cells
    if K >= 3:
        cells["triangles"] = [{"corners": c, "inverse": inv, "s": s}
                              for c, inv, s, _ in _reachable(_triangle_candidates(D, up))]
    az = np.arctan2(D @ e2, D @ e1)
    order = np.argsort(az)
    sorted_az = az[order]
    gaps = np.diff(np.concatenate([sorted_az, sorted_az[:1] + 2 * np.pi]))
    widest = int(np.argmax(gaps))
    for i in range(K):
        if gaps[i] >= np.pi and i == widest:   # the photos do not go round: no pair across it
            continue
        a, b = int(order[i]), int(order[(i + 1) % K])
        cells["pairs"].append({"corners": (a, b), "low": float(sorted_az[i]),
                               "high": float(sorted_az[(i + 1) % K]), "wraps": i == K - 1,
                               "c": float(D[a] @ D[b])})
    return cells


def cell_weights(direction, cells):
    """Blend weights (K,) from ``view_cells``, evaluated the way the node tree does (numpy
    reference of ``facesynth_addon.services.materials.view_blend_group``)."""
    D = cells["directions"]
    K = len(D)
    d = _unit(direction)
    if K == 1:
        return np.ones(1)
    dots = D @ d
    w = np.zeros(K)
    for tri in cells["triangles"]:
        coef = tri["inverse"] @ d
        if coef.min() < -1e-12:
            continue
        idx = list(tri["corners"])
        w[idx] = np.maximum(0.0, dots[idx] - tri["s"])
        if w.sum() <= 0:
            w[idx] = np.maximum(coef, 0.0)
        break
    else:
        e1, e2 = cells["frame"]
        az = np.arctan2(d @ e2, d @ e1)
        for pair in cells["pairs"]:
            inside = (az >= pair["low"] or az < pair["high"]) if pair["wraps"] else pair["low"] <= az < pair["high"]
            if inside:
                idx = list(pair["corners"])
                w[idx] = np.maximum(0.0, dots[idx] - pair["c"])
                break
    if w.sum() <= 0:
        w[:] = 0.0
        w[int(np.argmax(dots))] = 1.0
    return w / w.sum()


def cell_weights_many(directions, cells):
    """``cell_weights`` at many directions at once: (N, 3) -> (N, K), each row summing to 1.

    The same rule, cell by cell in the list's order (the first cell containing d gives the
    weights, else the nearest photo), evaluated for all the directions together, as the node
    tree does at every shading point. Used to render the view-dependent material's colours
    outside Blender (``view_blend``).

    Examples
    --------
    >>> dirs = np.array([[1.0, 0, 0], [0, 1.0, 0], [-1.0, 0, 0], [0, -1.0, 0]])
    >>> cell_weights_many(np.array([[1.0, 1.0, 0.0], [0.0, 1.0, 0.0]]), view_cells(dirs)).round(3).tolist()
    [[0.5, 0.5, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]]
    """
    D = cells["directions"]
    K = len(D)
    d = _unit(np.asarray(directions, dtype=np.float64).reshape(-1, 3))
    N = len(d)
    if K == 1:
        return np.ones((N, 1))
    dots = d @ D.T                                   # (N, K)
    w = np.zeros((N, K))
    open_ = np.ones(N, bool)                         # not yet claimed by a cell
    for tri in cells["triangles"]:
        if not open_.any():
            break
        coef = d[open_] @ tri["inverse"].T           # rows of the inverse: coefficients r . d
        inside = coef.min(axis=1) >= -1e-12
        if not inside.any():
            continue
        rows = np.flatnonzero(open_)[inside]
        idx = list(tri["corners"])
        corner = np.maximum(0.0, dots[np.ix_(rows, idx)] - tri["s"])
        obtuse = corner.sum(axis=1) <= 0             # all three at or under s: the coefficients
        corner[obtuse] = np.maximum(coef[inside][obtuse], 0.0)
        w[np.ix_(rows, idx)] = corner
        open_[rows] = False
    if cells["pairs"] and open_.any():
        e1, e2 = cells["frame"]
        az = np.arctan2(d @ e2, d @ e1)
        for pair in cells["pairs"]:
            if pair["wraps"]:
                inside = open_ & ((az >= pair["low"]) | (az < pair["high"]))
            else:
                inside = open_ & (az >= pair["low"]) & (az < pair["high"])
            rows = np.flatnonzero(inside)
            if len(rows) == 0:
                continue
            idx = list(pair["corners"])
            w[np.ix_(rows, idx)] = np.maximum(0.0, dots[np.ix_(rows, idx)] - pair["c"])
            open_[rows] = False
    empty = w.sum(axis=1) <= 0
    if empty.any():
        w[empty] = 0.0
        w[np.flatnonzero(empty), np.argmax(dots[empty], axis=1)] = 1.0
    return w / w.sum(axis=1, keepdims=True)


def view_blend(directions, colours, weights, blended, cells, soft_weight=0.1):
    """The view-dependent material's colour at shading points (Pighin et al. 1998, section 4.2;
    numpy reference of ``facesynth_addon.services.materials.view_blend_group``).

    .. math::

        W = \\sum_k m^k V^k(d), \\qquad
        C = \\frac{\\sum_k m^k V^k(d) C^k + \\max(0, m_0 - W) B}{\\max(W, m_0)}

    with V^k normalised to sum 1 (``cell_weights_many``): where the photos bracketing d saw
    the point well the colour is theirs, blended by view similarity; where their weights are
    faint it fades into the view-independent texture B.

    Parameters
    ----------
    directions : (N, 3) from each shading point toward the eye, in the frame of ``cells``
    colours : (K, N, 3) photo k's own texture C^k at the points (``bake_texture(per_view=True)``)
    weights : (K, N) m^k, the bake's weight maps at the points (``BakeResult.weights``)
    blended : (N, 3) the view-independent texture B at the points
    cells : ``view_cells`` of the K photo directions
    soft_weight : m0 (``bake_texture``'s ``soft_weight``, the material's ``SOFT_WEIGHT``)

    Returns
    -------
    (N, 3) float64

    Examples
    --------
    >>> dirs = np.array([[1.0, 0, 0], [0, 1.0, 0], [-1.0, 0, 0], [0, -1.0, 0]])
    >>> red, green = np.eye(3)[0], np.eye(3)[1]
    >>> C = np.array([[red], [green], [red], [red]])
    >>> view_blend([[1.0, 1.0, 0.0]], C, np.ones((4, 1)), [np.zeros(3)], view_cells(dirs)).round(2).tolist()
    [[0.5, 0.5, 0.0]]
    """
    V = cell_weights_many(directions, cells)                       # (N, K)
    m = np.asarray(weights, dtype=np.float64).T * V                 # (N, K)
    C = np.asarray(colours, dtype=np.float64)
    W = m.sum(axis=1)
    colour = np.einsum("nk,knc->nc", m, C) + np.maximum(0.0, soft_weight - W)[:, None] * np.asarray(blended, np.float64)
    return colour / np.maximum(W, soft_weight)[:, None]
