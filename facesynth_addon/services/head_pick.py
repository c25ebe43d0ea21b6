"""Ray picking on the head for the Bind tool (issue 14), with the head's BVH tree kept between
clicks.

Building a ``mathutils.bvhtree.BVHTree`` of a 12k-face head takes about 50 ms, which every click
of the Bind tool paid. The tree is now kept per head and reused while the surface it was built
from is unchanged. "Unchanged" is decided by comparing what the tree is built from, not by
guessing what could change it: the local vertex coordinates and the polygons' vertex indices are
read with ``foreach_get`` on each click (well under a millisecond for such a head) and compared
exactly with the kept ones; any difference (a shape key value, an edited shape, a deform
modifier, another mesh assigned) rebuilds the tree. No depsgraph handler is needed and a stale
tree cannot survive an edit that the handler would not have reported.

Which surface: the head as the artist sees it (the evaluated mesh: the fitted shape key, other
keys, deform modifiers) when it still has the mesh's own polygons, so that a click on the face
shown binds the vertex shown there; when modifiers change the topology (a Subdivision Surface
renumbers the faces) the evaluated faces are not the mesh's, and the mesh's generic shape is used
instead (``services.head.base_vertices``), as before.
"""
from typing import NamedTuple

import bpy
import numpy as np

from .. import bridge
from . import head as head_service

#: head session uid -> the Surface its last click used (at most ``KEPT_HEADS``, oldest dropped).
_SURFACES = {}
KEPT_HEADS = 4


class Surface(NamedTuple):
    """What a BVH tree was built from, and the tree: (N, 3) local vertices, the polygons as
    ``bridge.mesh_faces`` gives them, and the ``BVHTree`` whose face indices are the polygons'."""

    vertices: np.ndarray
    starts: np.ndarray
    totals: np.ndarray
    loops: np.ndarray
    tree: object


def shown_geometry(head, depsgraph):
    """(vertices, (starts, totals, loops), shown) of the head in its local space: as it is shown
    (``shown`` True) when the evaluated mesh has the mesh's own polygons, else the mesh's generic
    shape with its polygons."""
    own = bridge.mesh_faces(head.data)
    evaluated = head.evaluated_get(depsgraph).data
    if len(evaluated.vertices) == len(head.data.vertices) and len(evaluated.polygons) == len(head.data.polygons):
        faces = bridge.mesh_faces(evaluated)
        if all(np.array_equal(a, b) for a, b in zip(faces, own)):
            return bridge.mesh_vertices(evaluated), faces, True
    return head_service.base_vertices(head), own, False


def _build(head, depsgraph, vertices, starts, totals, loops, shown):
    """The BVH tree, its face indices the mesh's polygons. The head as shown: Blender's own
    ``FromObject`` on the evaluated mesh (same polygons, checked; about 3x faster than handing it
    Python lists); the generic shape: ``FromPolygons`` of the arrays."""
    from mathutils.bvhtree import BVHTree

    if shown:
        return BVHTree.FromObject(head, depsgraph)
    if len(totals) and np.all(totals == totals[0]):  # all triangles or all quads: one reshape
        polygons = loops.reshape(-1, int(totals[0])).tolist()
    else:
        polygons = [p.tolist() for p in np.split(loops, starts[1:])] if len(starts) else []
    return BVHTree.FromPolygons(vertices.tolist(), polygons)


def surface(head, depsgraph=None):
    """The head's pickable surface with its BVH tree: the kept one while the geometry it was
    built from is exactly the same, else built anew (and kept)."""
    if depsgraph is None:
        depsgraph = bpy.context.evaluated_depsgraph_get()
    vertices, (starts, totals, loops), shown = shown_geometry(head, depsgraph)
    key = int(head.session_uid)
    kept = _SURFACES.get(key)
    if kept is not None and all(np.array_equal(a, b) for a, b in
                                zip((kept.vertices, kept.starts, kept.totals, kept.loops),
                                    (vertices, starts, totals, loops))):
        return kept
    if key not in _SURFACES and len(_SURFACES) >= KEPT_HEADS:  # heads of files closed since: their uids never come back
        _SURFACES.pop(next(iter(_SURFACES)))
    tree = _build(head, depsgraph, vertices, starts, totals, loops, shown)
    _SURFACES[key] = Surface(vertices, starts, totals, loops, tree)
    return _SURFACES[key]


def forget():
    """Drop the kept trees (a file loaded, the add-on disabled)."""
    _SURFACES.clear()


def ray_hit(head, origin, direction, depsgraph=None):
    """Where a world-space ray first hits the head's surface (``surface``): (world distance,
    polygon index of the mesh, local hit point, the surface) or None."""
    from mathutils import Vector

    picked = surface(head, depsgraph)
    M = np.array(head.matrix_world)
    inv = np.linalg.inv(M)
    o = inv[:3, :3] @ np.asarray(origin, dtype=np.float64) + inv[:3, 3]
    d = inv[:3, :3] @ np.asarray(direction, dtype=np.float64)
    location, _normal, face, _ = picked.tree.ray_cast(Vector(tuple(o)), Vector(tuple(d / np.linalg.norm(d))))
    if location is None or face is None:
        return None
    world = M[:3, :3] @ np.array(location) + M[:3, 3]
    return float(np.linalg.norm(world - np.asarray(origin, dtype=np.float64))), int(face), np.array(location), picked
