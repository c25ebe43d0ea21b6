"""Blend captured expressions into new ones, in geometry and texture with the same weights.

Pighin et al. 1998, section 6 ("Creating new expressions"): a new expression is a convex (or,
for exaggeration, non-convex) combination of the captured ones, applied to the geometry and to
the texture alike. Written relative to the neutral N, with E_i the captured expressions,

    M = N + sum_i w_i r_i (E_i - N)

per vertex for positions and per texel for colours, where ``w_i`` is the expression's global
weight and ``r_i`` in [0, 1] an optional region weight (the paper's *local blending*: an
expression confined to part of the face with a soft falloff; 1 everywhere when not given).
Weights outside [0, 1], or summing above 1, extrapolate; they are allowed and reported
(``extrapolation``).

Textures are blended in linear light (``core.colour``), texel by texel. Where an expression's
bake did not see a texel (its coverage, FORMATS.md "Bake outputs", is 0) its colour there is a
fill, not a measurement, so the neutral's colour is used instead. The coverage is soft (1 near
the middle of a photo's view, falling to 0 at its edges), and is used as a blend factor:

    E_i' = N + c_i (E_i - N),        c_i in [0, 1] the expression's coverage at the texel,

so an expression fades out towards where its photos did not reach, without a visible edge.
A texture without a coverage map counts as seen everywhere (c_i = 1).

Region weights are given per vertex; the texture's region weights come from the same numbers,
interpolated over each triangle of the UV map (``core.raster.rasterise_uv``) and carried to the
texels outside the UV islands from the nearest texel inside, so that filtering near island
edges sees no step.

Examples
--------
>>> N = np.zeros((2, 3)); E = np.ones((2, 3))
>>> blend_vertices(N, [E], [0.5]).tolist()
[[0.5, 0.5, 0.5], [0.5, 0.5, 0.5]]
>>> blend_vertices(N, [E], [1.0], regions=[np.array([1.0, 0.0])]).tolist()
[[1.0, 1.0, 1.0], [0.0, 0.0, 0.0]]
"""
import numpy as np

from .errors import InputError

__all__ = ["OTHER_HEAD_MEDIAN", "check_same_head", "blend_vertices", "blend_texture",
           "texel_region_weights", "soft_region", "extrapolation"]

# A captured expression moves part of the face and leaves most of the head (skull, neck, ears)
# where it was: on the ICT FaceKit's expression shapes the median vertex moves at most 0.03 % of
# the head's size (jawOpen), while another person's neutral head (ICT identity000) differs by a
# median of 0.64 %. An "expression" whose median vertex moves more than this fraction of the
# head's size is taken for another head.
OTHER_HEAD_MEDIAN = 0.004


def head_size(vertices):
    """The diagonal of the vertices' bounding box (the scale the tolerances are relative to)."""
    vertices = np.asarray(vertices, dtype=np.float64)
    return float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))


def check_same_head(neutral, expression, source, any_head=False, override=""):
    """Refuse an expression that is not a shape of the neutral's own head.

    Parameters
    ----------
    neutral, expression : core.obj.ObjMesh
    source : str
        The expression's file name, for the message.
    any_head : bool
        Skip the "another person's head" test (the topology and UV tests still apply).
    override : str
        Appended to the message of a head too far from the neutral: how the caller lets it
        through (the command line's ``--any-head``).

    Raises
    ------
    InputError
        Naming ``source``: another vertex count, other faces, another UV layout, or (unless
        ``any_head``) a median vertex displacement above ``OTHER_HEAD_MEDIAN`` of the head's size.
    """
    if expression.n_vertices != neutral.n_vertices:
        raise InputError(f"another head: {expression.n_vertices} vertices, the neutral has {neutral.n_vertices}",
                         source)
    if (not np.array_equal(expression.face_offsets, neutral.face_offsets)
            or not np.array_equal(expression.face_vertices, neutral.face_vertices)):
        raise InputError("another head: its faces differ from the neutral's (same vertex count, other topology)",
                         source)
    if (neutral.face_uvs is None) != (expression.face_uvs is None):
        raise InputError("another UV layout: " + ("it has no UVs, the neutral has" if expression.face_uvs is None
                                                  else "it has UVs, the neutral has none"), source)
    if neutral.face_uvs is not None:
        same = (np.array_equal(expression.face_uvs, neutral.face_uvs)
                and expression.uvs.shape == neutral.uvs.shape
                and np.allclose(expression.uvs, neutral.uvs, rtol=0.0, atol=1e-6))
        if not same:
            raise InputError("another UV layout than the neutral's (its texture would not line up)", source)
    if not any_head:
        size = head_size(neutral.vertices)
        median = float(np.median(np.linalg.norm(expression.vertices - neutral.vertices, axis=1)))
        if size > 0 and median > OTHER_HEAD_MEDIAN * size:
            raise InputError(f"another head: its median vertex is {100 * median / size:.2f} % of the head's size "
                             f"away from the neutral's (an expression moves most of the head less than "
                             f"{100 * OTHER_HEAD_MEDIAN:.1f} %){override}", source)


def _weights(weights, n):
    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    if len(w) != n:
        raise ValueError(f"expected {n} weights, got {len(w)}")
    if not np.all(np.isfinite(w)):
        raise ValueError("weights must be finite")
    return w


def blend_vertices(neutral, expressions, weights, regions=None):
    """M = N + sum_i w_i r_i (E_i - N) per vertex (Pighin et al. 1998, section 6).

    Parameters
    ----------
    neutral : (V, 3) array
    expressions : sequence of (V, 3) arrays
    weights : (K,) global weights, any finite values
    regions : sequence of (V,) arrays or None, optional
        Per-vertex region weights of each expression (None: the whole face).

    Returns
    -------
    (V, 3) float64
    """
    neutral = np.asarray(neutral, dtype=np.float64)
    w = _weights(weights, len(expressions))
    out = neutral.copy()
    for i, expression in enumerate(expressions):
        delta = np.asarray(expression, dtype=np.float64) - neutral
        r = None if regions is None else regions[i]
        if r is None:
            out += w[i] * delta
        else:
            out += (w[i] * np.asarray(r, dtype=np.float64))[:, None] * delta
    return out


def blend_texture(neutral, expressions, weights, coverages=None, regions=None):
    """The texture blend with the geometry's weights, in linear light, with coverage fallback.

        T = N + sum_i w_i r_i c_i (E_i - N)

    Parameters
    ----------
    neutral : (H, W, 3) linear-light array
    expressions : sequence of (H, W, 3) linear-light arrays (the same size)
    weights : (K,) global weights
    coverages : sequence of (H, W) arrays in [0, 1] or None, optional
        Each expression's bake coverage (None: seen everywhere).
    regions : sequence of (H, W) arrays or None, optional
        Texel region weights of each expression (``texel_region_weights``; None: everywhere).

    Returns
    -------
    (H, W, 3) float32, linear light, not clipped (extrapolation can leave [0, 1]).
    """
    neutral = np.asarray(neutral, dtype=np.float32)
    w = _weights(weights, len(expressions))
    out = neutral.copy()
    for i, expression in enumerate(expressions):
        share = np.full(neutral.shape[:2], w[i], dtype=np.float32)
        if coverages is not None and coverages[i] is not None:
            share *= np.clip(np.asarray(coverages[i], dtype=np.float32), 0.0, 1.0)
        if regions is not None and regions[i] is not None:
            share *= np.asarray(regions[i], dtype=np.float32)
        out += share[..., None] * (np.asarray(expression, dtype=np.float32) - neutral)
    return out


def texel_region_weights(mesh, vertex_weights, height, width=None):
    """Per-vertex region weights -> an (H, W) map in the mesh's UV layout.

    Inside the UV islands each texel gets the barycentric interpolation of its triangle's
    vertex weights (the same linear interpolation a renderer applies to a colour attribute);
    texels outside the islands take the value of the nearest texel inside.

    Parameters
    ----------
    mesh : core.obj.ObjMesh with full UVs
    vertex_weights : (V,) array
    height, width : int
        The texture's size (square maps are rasterised directly; others are rasterised at the
        larger side and resampled to nearest texel).
    """
    corners = mesh.triangle_corners()
    return region_map(mesh.face_vertices[corners], mesh.uvs[mesh.face_uvs[corners]], vertex_weights, height, width)


def region_map(tri_vertices, tri_uvs, vertex_weights, height, width=None):
    """Per-vertex weights -> an (H, W) float32 map in a UV layout (``texel_region_weights``).

    Parameters
    ----------
    tri_vertices : (M, 3) int, each triangle's vertex indices
    tri_uvs : (M, 3, 2) the triangles' corner UVs (a corner's UV may differ across a seam)
    vertex_weights : (V,) array
    height, width : int
    """
    from .raster import rasterise_uv

    width = height if width is None else width
    weights = np.asarray(vertex_weights, dtype=np.float64)
    tri_vertices = np.asarray(tri_vertices, dtype=np.int64)
    side = int(max(height, width))
    geometry = rasterise_uv(np.asarray(tri_uvs, dtype=np.float64), side)
    values = np.einsum("nk,nk->n", geometry.bary, weights[tri_vertices[geometry.triangle]])
    flat = np.zeros(side * side, dtype=np.float64)
    flat[geometry.index] = values
    inside = np.zeros(side * side, dtype=bool)
    inside[geometry.index] = True
    grid, inside = flat.reshape(side, side), inside.reshape(side, side)
    if inside.any() and not inside.all():
        from scipy.ndimage import distance_transform_edt

        _, (rows, cols) = distance_transform_edt(~inside, return_indices=True)
        grid = grid[rows, cols]
    if (height, width) != (side, side):
        r = np.minimum(((np.arange(height) + 0.5) * side / height).astype(np.int64), side - 1)
        c = np.minimum(((np.arange(width) + 0.5) * side / width).astype(np.int64), side - 1)
        grid = grid[r[:, None], c[None, :]]
    return grid.astype(np.float32)


def soft_region(heights, edge, width):
    """Region weights with a soft falloff across a boundary: 0 below it, 1 above it.

        r = s((h - edge) / width + 1/2),    s(t) = 3t^2 - 2t^3 on [0, 1] (smoothstep), clipped

    so the weight rises from 0 at ``edge - width/2`` to 1 at ``edge + width/2`` with zero slope
    at both ends (no crease in the blended face). The paper's regions are painted; this gives
    the usual presets: the upper face (``heights`` the vertical coordinate, ``edge`` about the
    nose) and the lower face (``1 - soft_region(...)``).

    >>> soft_region(np.array([-1.0, 0.0, 1.0]), 0.0, 1.0).tolist()
    [0.0, 0.5, 1.0]
    """
    if not width > 0:
        raise ValueError(f"the falloff width must be positive, got {width}")
    t = np.clip((np.asarray(heights, dtype=np.float64) - edge) / width + 0.5, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def extrapolation(weights, names, regions=None):
    """What of a blend extrapolates, for the report.

    Returns a dict: ``sum`` of the weights, ``outside_0_1`` (names whose weight is below 0 or
    above 1), ``sum_above_1`` and ``extrapolates`` (either). Region weights outside [0, 1]
    (a region file may hold any numbers) are listed under ``regions_outside_0_1``.
    """
    w = np.asarray(weights, dtype=np.float64)
    outside = [name for name, x in zip(names, w.tolist()) if x < 0.0 or x > 1.0]
    total = float(w.sum())
    result = {"sum": total, "outside_0_1": outside, "sum_above_1": bool(total > 1.0 + 1e-12)}
    if regions is not None:
        result["regions_outside_0_1"] = [name for name, r in zip(names, regions)
                                         if r is not None and (float(np.min(r)) < 0.0 or float(np.max(r)) > 1.0)]
    result["extrapolates"] = bool(outside or result["sum_above_1"] or result.get("regions_outside_0_1"))
    return result
