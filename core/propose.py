"""Proposed feature points: the fit's 3D features projected into photos that lack them.

Where a detector fails (full profiles) the artist clicks a few features by hand; once the fit
has placed a camera for that photo (``python -m core fit``: a handful of points suffice for its
pose), every fitted 3D feature the photo lacks is projected through that camera and proposed,
FORMATS.md ``sources`` "projected": the artist moves or accepts them (they then become
"clicked"); the fit leaves proposals out until then (``core.formats.fit_points``).

A projection is proposed only where the feature is visible in that photo: inside the image, in
front of the camera, on the side of the fitted mesh facing the camera (the normal at its
vertex, ``cos >= FACING_MIN``), and not hidden: the ray from the camera centre to the vertex
meets the fitted mesh no earlier than ``OCCLUSION_TOLERANCE`` (a fraction of the distance)
before it (``core.raycast.first_hits``). Proposals never replace clicked or detected points
(``core.merge``).
"""
import numpy as np

from .merge import merge_entry

__all__ = ["FACING_MIN", "OCCLUSION_TOLERANCE", "mesh_vertex_normals", "visible_from", "project_proposals",
           "propose_into"]

#: The surface at a proposed feature must face the camera at least this much (cosine).
FACING_MIN = 0.1
#: A hit this much nearer than the vertex (a fraction of the camera distance) hides it.
OCCLUSION_TOLERANCE = 0.01


def mesh_vertex_normals(vertices, triangles):
    """(N, 3) area-weighted unit vertex normals of a consistently wound triangle mesh (the
    default head's winding points them outward)."""
    V = np.asarray(vertices, dtype=np.float64)
    T = np.asarray(triangles, dtype=np.int64)
    n = np.cross(V[T[:, 1]] - V[T[:, 0]], V[T[:, 2]] - V[T[:, 0]])
    out = np.zeros_like(V)
    for k in range(3):
        np.add.at(out, T[:, k], n)
    length = np.linalg.norm(out, axis=1, keepdims=True)
    return np.divide(out, length, out=np.zeros_like(out), where=length > 0)


def visible_from(camera, positions, normals, vertices, triangles, facing_min=FACING_MIN,
                 tolerance=OCCLUSION_TOLERANCE):
    """(n,) bool: which surface points (with their normals) ``camera`` sees."""
    from .raycast import first_hits

    P = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    centre = -camera.R.T @ camera.t
    to_camera = centre - P
    distance = np.linalg.norm(to_camera, axis=1)
    facing = np.einsum("ij,ij->i", np.asarray(normals).reshape(-1, 3), to_camera) / np.maximum(distance, 1e-12)
    xc = P @ camera.R.T + camera.t
    uv = camera.project(P)
    inside = (xc[:, 2] > 0) & (uv[:, 0] >= 0) & (uv[:, 1] >= 0) & (uv[:, 0] < camera.width) & \
        (uv[:, 1] < camera.height)
    keep = inside & (facing >= facing_min)
    if np.any(keep):
        hits = first_hits(centre, P[keep] - centre, vertices, triangles)   # in units of the full distance
        keep[np.nonzero(keep)[0]] = ~(hits < 1.0 - tolerance)
    return keep


def project_proposals(camera, points3d, present, landmarks, vertices, triangles, normals=None):
    """{name: [x, y]}: the fitted features not in ``present`` that ``camera`` sees, projected.

    ``points3d``: the fit's feature positions (cameras.json); ``landmarks``: name -> vertex of
    the fitted mesh (``vertices``, ``triangles``), used for the facing and occlusion tests. A
    feature without a vertex is not proposed.
    """
    names = [n for n in points3d if n not in present and n in landmarks]
    if not names:
        return {}
    normals = mesh_vertex_normals(vertices, triangles) if normals is None else normals
    index = np.array([landmarks[n] for n in names])
    seen = visible_from(camera, np.asarray(vertices)[index], normals[index], vertices, triangles)
    P = np.array([points3d[n] for n in names])
    uv = camera.project(P)
    return {n: [float(x), float(y)] for n, (x, y), s in zip(names, uv, seen) if s}


def propose_into(data, base_dir, cameras_file, landmarks, vertices, triangles):
    """Add "projected" proposals to the points.json content ``data`` (updated in place).

    Photos are matched with ``cameras_file``'s by their resolved paths; a photo without a
    fitted camera gets none. Returns {image: number proposed}.
    """
    import os
    import pathlib

    normals = mesh_vertex_normals(vertices, triangles)
    by_path = {os.path.normpath(os.path.abspath(pathlib.Path(cameras_file.base_dir) / cam.image)): cam
               for cam in cameras_file.cameras}
    counts = {}
    for entry in data["photos"]:
        camera = by_path.get(os.path.normpath(os.path.abspath(pathlib.Path(base_dir) / entry["image"])))
        if camera is None:
            continue
        proposals = project_proposals(camera, cameras_file.points3d, entry.get("points", {}), landmarks,
                                      vertices, triangles, normals)
        merged = merge_entry(entry, proposals, "projected")
        counts[entry["image"]] = len(merged["added"]) + len(merged["replaced"])
    return counts
