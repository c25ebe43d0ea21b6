"""Mesh checks shared by the generic-head tests: topology, UV islands, surface distance.

Everything here works from the mesh's arrays alone (faces, UVs), never from what the
generator says about its own parts, so that the tests check the mesh itself.
"""
import numpy as np
from scipy.spatial import cKDTree


def faces_of(mesh):
    o, fv = mesh.face_offsets, mesh.face_vertices
    return [fv[o[f]:o[f + 1]].tolist() for f in range(mesh.n_faces)]


def directed_edges(faces):
    """{(a, b): face} for every directed polygon edge; raises on a repeated directed edge
    (two faces wound the same way across an edge, or a face using an edge twice)."""
    out = {}
    for f, poly in enumerate(faces):
        for a, b in zip(poly, poly[1:] + poly[:1]):
            assert (a, b) not in out, f"directed edge {(a, b)} used twice (faces {out[(a, b)]}, {f})"
            out[(a, b)] = f
    return out


def boundary_loops(faces):
    """Closed loops of boundary edges (edges with one face), each as an ordered vertex list."""
    edges = directed_edges(faces)
    nxt = {}
    for (a, b) in edges:
        if (b, a) not in edges:
            assert a not in nxt, f"vertex {a} starts two boundary edges: not manifold"
            nxt[a] = b
    loops, seen = [], set()
    for start in nxt:
        if start in seen:
            continue
        loop, v = [], start
        while v not in seen:
            seen.add(v)
            loop.append(v)
            v = nxt[v]
        assert v == start, "open boundary chain"
        loops.append(loop)
    return loops


def concentric_quad_rings(faces, loop, max_rings=20):
    """How many concentric rings of quads surround the boundary ``loop``.

    Ring k is the set of faces across the edges of loop k; it counts when every one of them
    is a quad, consecutive quads share their radial edge, and their far edges form a new
    closed loop of the same length with vertices not met before (a true ring, not a patch)."""
    edges = directed_edges(faces)
    seen = set(loop)
    used = set()
    rings, current = 0, list(loop)
    for _ in range(max_rings):
        n = len(current)
        outer, ring_faces = [], set()
        for i in range(n):
            a, b = current[i], current[(i + 1) % n]
            # the face across this edge that is not in an inner ring already
            options = [f for f in (edges.get((a, b)), edges.get((b, a))) if f is not None and f not in used]
            if len(options) != 1 or len(faces[options[0]]) != 4:
                return rings
            f = options[0]
            ring_faces.add(f)
            poly = faces[f]
            k = poly.index(a)
            # in a quad (a, b, c, d) or (b, a, d, c) the far edge is the one not touching a, b
            quad = poly[k:] + poly[:k]
            if quad[1] == b:
                c, d = quad[2], quad[3]
            elif quad[3] == b:
                c, d = quad[2], quad[1]
            else:
                return rings
            outer.append((d, c))           # (next to a, next to b)
        for i in range(n):
            if outer[i][1] != outer[(i + 1) % n][0]:
                return rings
        new = [o[0] for o in outer]
        if len(set(new)) != n or seen.intersection(new) or len(ring_faces) != n:
            return rings
        seen.update(new)
        used.update(ring_faces)
        current = new
        rings += 1
    return rings


def polygon_areas_2d(points, faces):
    """Signed areas (shoelace) of polygons given as index lists into ``points`` (M, 2)."""
    out = np.empty(len(faces))
    for i, f in enumerate(faces):
        p = points[f]
        out[i] = 0.5 * np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])
    return out


def uv_overlap_pixels(tri_uv, size=1024, chunk=4096):
    """Number of pixel centres of a size x size grid strictly inside two or more UV triangles
    (each triangle tested on a window of pixels around its bounding box, vectorised)."""
    count = np.zeros(size * size, dtype=np.int32)
    tri = np.asarray(tri_uv, dtype=np.float64) * size - 0.5      # pixel-centre coordinates
    lo = np.clip(np.floor(tri.min(1)).astype(int), 0, size - 1)
    hi = np.clip(np.ceil(tri.max(1)).astype(int), 0, size - 1)
    w = int((hi - lo).max()) + 1
    off = np.arange(w)
    for s0 in range(0, len(tri), chunk):
        t, l = tri[s0:s0 + chunk], lo[s0:s0 + chunk]
        X = (l[:, 0, None, None] + off[None, None, :]).astype(float)    # (T, 1, w)
        Y = (l[:, 1, None, None] + off[None, :, None]).astype(float)    # (T, w, 1)
        a, b, c = (t[:, k, :] for k in range(3))
        den = (b[:, 1] - c[:, 1]) * (a[:, 0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (a[:, 1] - c[:, 1])
        den = np.where(den == 0, np.inf, den)[:, None, None]
        l1 = ((b[:, 1] - c[:, 1])[:, None, None] * (X - c[:, 0, None, None])
              + (c[:, 0] - b[:, 0])[:, None, None] * (Y - c[:, 1, None, None])) / den
        l2 = ((c[:, 1] - a[:, 1])[:, None, None] * (X - c[:, 0, None, None])
              + (a[:, 0] - c[:, 0])[:, None, None] * (Y - c[:, 1, None, None])) / den
        inside = (l1 > 1e-9) & (l2 > 1e-9) & (1 - l1 - l2 > 1e-9) & (X < size) & (Y < size)
        idx = (np.broadcast_to(Y, inside.shape) * size + np.broadcast_to(X, inside.shape))[inside]
        np.add.at(count, idx.astype(np.int64), 1)
    return int(np.sum(count > 1))


def similarity(source, target):
    """Least-squares similarity (Umeyama 1991): s, R, t with target ~ s R source + t."""
    ms, mt = source.mean(0), target.mean(0)
    A, B = source - ms, target - mt
    U, S, Vt = np.linalg.svd(B.T @ A / len(A))
    D = np.eye(3)
    if np.linalg.det(U @ Vt) < 0:
        D[2, 2] = -1
    R = U @ D @ Vt
    s = np.trace(np.diag(S) @ D) / (np.sum(A ** 2) / len(A))
    return s, R, mt - s * R @ ms


def point_triangle_distance(P, A, B, C):
    """Distance from each point P[i] to the triangle (A[i], B[i], C[i]) (Ericson, Real-Time
    Collision Detection, 5.1.5: the closest point by Voronoi regions)."""
    ab, ac, ap = B - A, C - A, P - A
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp = P - B
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    cp = P - C
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        den = va + vb + vc
        v, w = vb / den, vc / den
        closest = A + ab * v[:, None] + ac * w[:, None]
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    cases = [
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), A + ab * t_ab[:, None]),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), A + ac * t_ac[:, None]),
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), B + (C - B) * t_bc[:, None]),
        ((d1 <= 0) & (d2 <= 0), A),
        ((d3 >= 0) & (d4 <= d3), B),
        ((d6 >= 0) & (d5 <= d6), C),
    ]
    for mask, value in cases:
        closest = np.where(mask[:, None], value, closest)
    return np.linalg.norm(P - closest, axis=1)


def surface_distance(points, vertices, triangles, k=16):
    """Distance of each point to the triangle surface, over the k triangles whose centroids
    are nearest (cKDTree), which contain the closest one for meshes as fine as these."""
    A, B, C = (vertices[triangles[:, i]] for i in range(3))
    _, cand = cKDTree((A + B + C) / 3).query(points, k=k)
    best = np.full(len(points), np.inf)
    for j in range(k):
        c = cand[:, j]
        best = np.minimum(best, point_triangle_distance(points, A[c], B[c], C[c]))
    return best


def vertex_components(mesh):
    """(V,) label of each vertex's connected component (through the faces' edges), labels
    numbered by first vertex: the component of vertex 0 is 0."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    o, fv = mesh.face_offsets, mesh.face_vertices
    nxt = fv.copy()
    starts, ends = o[:-1], o[1:]
    nxt[:-1] = fv[1:]
    nxt[ends - 1] = fv[starts]                      # each polygon's last corner joins its first
    n = mesh.n_vertices
    graph = coo_matrix((np.ones(len(fv)), (fv, nxt)), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    _, first = np.unique(labels, return_index=True)
    order = np.argsort(np.argsort(first))
    return order[labels]


def submesh(mesh, keep):
    """The faces of ``mesh`` whose vertices are all in ``keep`` ((V,) bool, a prefix of the
    vertices: vertex ids are kept), with the UVs they use (UV ids kept too)."""
    from core.obj import ObjMesh

    keep = np.asarray(keep, dtype=bool)
    n = int(keep.sum())
    assert keep[:n].all(), "the kept vertices must be a prefix"
    o, fv = mesh.face_offsets, mesh.face_vertices
    face_ok = np.logical_and.reduceat(keep[fv], o[:-1])
    sizes = np.diff(o)[face_ok]
    corner_ok = np.repeat(face_ok, np.diff(o))
    uvs = mesh.uvs[:mesh.face_uvs[corner_ok].max() + 1]
    return ObjMesh(mesh.vertices[:n], np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64), fv[corner_ok],
                   uvs, mesh.face_uvs[corner_ok])
