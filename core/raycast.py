"""Ray / triangle-mesh intersection, vectorised over triangles.

Used to place a feature seen in one photo only on its ray at the depth the (deformed) generic
mesh predicts (issue 3), and by the synthetic test scenes to decide which features a camera sees.
"""
import numpy as np


def first_hits(origins, directions, vertices, triangles, *, chunk=65536, eps=1e-12):
    """Distance along each ray to its first intersection with a triangle mesh.

    Moeller-Trumbore: for a triangle (v0, v1, v2) with edges e1 = v1 - v0, e2 = v2 - v0 and a ray
    o + s d, solve o + s d = v0 + a e1 + b e2; a hit has a >= 0, b >= 0, a + b <= 1 and s > 0.

    Parameters
    ----------
    origins : (R, 3) or (3,) array_like
        Ray origins (one shared origin may be given as a single point).
    directions : (R, 3) array_like
        Ray directions (need not be unit length; distances are in units of |d|).
    vertices : (N, 3) array_like
    triangles : (M, 3) int array_like

    Returns
    -------
    (R,) ndarray
        The smallest s > 0 of each ray's hits, ``inf`` where a ray hits nothing.

    Examples
    --------
    >>> v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> first_hits([[0.2, 0.2, 1.0]], [[0.0, 0.0, -1.0]], v, [[0, 1, 2]])
    array([1.])
    """
    directions = np.atleast_2d(np.asarray(directions, dtype=np.float64))
    origins = np.broadcast_to(np.asarray(origins, dtype=np.float64), directions.shape)
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    v0 = vertices[triangles[:, 0]]
    e1 = vertices[triangles[:, 1]] - v0
    e2 = vertices[triangles[:, 2]] - v0
    best = np.full(len(directions), np.inf)
    rays_per_chunk = max(1, chunk // max(1, len(triangles)))
    for start in range(0, len(directions), rays_per_chunk):
        d = directions[start:start + rays_per_chunk, None, :]
        o = origins[start:start + rays_per_chunk, None, :]
        p = np.cross(d, e2[None])
        det = np.einsum("rmk,mk->rm", p, e1)
        ok = np.abs(det) > eps
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        tvec = o - v0[None]
        a = np.einsum("rmk,rmk->rm", tvec, p) * inv
        q = np.cross(tvec, e1[None])
        b = np.einsum("rmk,rk->rm", q, d[:, 0, :]) * inv
        s = np.einsum("rmk,mk->rm", q, e2) * inv
        hit = ok & (a >= 0.0) & (b >= 0.0) & (a + b <= 1.0) & (s > eps)
        s = np.where(hit, s, np.inf)
        best[start:start + rays_per_chunk] = s.min(axis=1)
    return best


def first_hits_culled(origins, directions, vertices, triangles):
    """``first_hits``, each ray tested only against the triangles it can meet.

    A triangle's points v0 + a e1 + b e2 (a, b >= 0, a + b <= 1) lie within r = max(|e1|, |e2|)
    of its corner v0, so a ray whose line passes farther than r from v0 cannot hit it. The
    distances of every vertex to each ray's line are one cross product over the vertices; the
    few triangles left go through Moeller-Trumbore as in ``first_hits``: the same distances, at
    a fraction of the cost on a 30k-triangle head.

    Parameters and returns as ``first_hits``.
    """
    directions = np.atleast_2d(np.asarray(directions, dtype=np.float64))
    origins = np.broadcast_to(np.asarray(origins, dtype=np.float64), directions.shape)
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    v0 = vertices[triangles[:, 0]]
    e1 = vertices[triangles[:, 1]] - v0
    e2 = vertices[triangles[:, 2]] - v0
    reach2 = np.maximum(np.einsum("ij,ij->i", e1, e1), np.einsum("ij,ij->i", e2, e2)) * (1.0 + 1e-9) + 1e-18
    best = np.full(len(directions), np.inf)
    for r, (o, d) in enumerate(zip(origins, directions)):
        w = np.cross(vertices - o, d)
        line2 = np.einsum("ij,ij->i", w, w) / float(d @ d)
        near = line2[triangles[:, 0]] <= reach2
        if near.any():
            best[r] = first_hits(o[None], d[None], vertices, triangles[near])[0]
    return best
