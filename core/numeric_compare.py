"""Compare files of computed numbers as numbers, never as bytes.

The same computation gives results that differ in the last bits on another processor (numpy's
SIMD paths, BLAS, libm: ``../shared/NOTES.md``, "Determinism across machines"), so a rounded
coordinate can print one unit higher or lower in its last digit, and a zero can come out with
either sign. A stored file is "what the generator makes" when everything structural (faces,
indices, names, strings, integers) is identical and every computed number is within a
tolerance of the generated one (issue 10).

>>> obj_difference("v 0.0 1.00001 2\\nf 1 1 1\\n", "v -0.0 1.00002 2\\nf 1 1 1\\n", 1.5e-5, 0)
>>> obj_difference("v 0.0 1.001 2\\nf 1 1 1\\n", "v 0.0 1.0 2\\nf 1 1 1\\n", 1.5e-5, 0)
'vertex 1: coordinate differs by 0.001 (tolerance 1.5e-05)'
"""
import json
import math

import numpy as np

from .obj import parse_obj

__all__ = ["obj_difference", "json_difference"]


def obj_difference(stored, generated, vertex_tolerance, uv_tolerance):
    """None if two OBJ texts hold the same mesh, else one line saying the first difference found.

    Parameters
    ----------
    stored, generated : str
        OBJ texts.
    vertex_tolerance, uv_tolerance : float
        Largest accepted absolute difference of a position coordinate / of a texture
        coordinate (set them just above one unit of the last digit the generator rounds to).

    Identical: vertex and face counts, every face's vertex indices, which corners have texture
    coordinates, material names, ``mtllib`` lines and the ``#`` header. Within tolerance: each
    position and, corner by corner, each texture coordinate. (UVs are compared per corner, not
    by index, because two corners sharing one rounded UV on one machine may round to two on
    another, which renumbers the UV list without changing the map.)
    """
    a, b = parse_obj(stored, "stored"), parse_obj(generated, "generated")
    header = lambda text: [line for line in text.splitlines() if line.startswith("#")]
    if header(stored) != header(generated):
        return "the header comment differs"
    if a.mtllib != b.mtllib or a.material_names != b.material_names:
        return "the materials differ"
    if a.n_vertices != b.n_vertices or a.n_faces != b.n_faces:
        return (f"{a.n_vertices} vertices, {a.n_faces} faces stored; "
                f"{b.n_vertices}, {b.n_faces} generated")
    if not (np.array_equal(a.face_offsets, b.face_offsets) and np.array_equal(a.face_vertices, b.face_vertices)):
        face = int(np.searchsorted(a.face_offsets, _first_difference(a.face_vertices, b.face_vertices), "right"))
        return f"face {face}: different vertices"
    if not _same_optional(a.face_materials, b.face_materials):
        return "the faces' materials differ"
    message = _within(a.vertices, b.vertices, vertex_tolerance, "vertex", "coordinate")
    if message:
        return message
    if (a.face_uvs is None) != (b.face_uvs is None):
        return "one has texture coordinates, the other not"
    if a.face_uvs is not None:
        if not np.array_equal(a.face_uvs < 0, b.face_uvs < 0):
            return "different corners have texture coordinates"
        has = a.face_uvs >= 0
        return _within(a.uvs[a.face_uvs[has]], b.uvs[b.face_uvs[has]], uv_tolerance, "textured corner", "UV")
    return None


def json_difference(stored, generated, tolerance):
    """None if two JSON texts hold the same values, else one line naming the first difference.

    Keys, their order, strings, booleans, nulls and integers must be identical; floats must be
    within ``tolerance`` (absolute) of each other. (An integer in one and a float in the other
    is a difference: the type is part of the format.)
    """
    return _json_values(json.loads(stored), json.loads(generated), tolerance, "")


def _json_values(a, b, tolerance, path):
    where = path or "the top level"
    if isinstance(a, float) and isinstance(b, float):
        if not abs(a - b) <= tolerance:
            return f"{where}: {a!r} stored, {b!r} generated (tolerance {tolerance:g})"
        return None
    if type(a) is not type(b):
        return f"{where}: a {type(a).__name__} stored, a {type(b).__name__} generated"
    if isinstance(a, dict):
        if list(a) != list(b):
            return f"{where}: keys {list(a)[:5]}... stored, {list(b)[:5]}... generated"
        for key in a:
            message = _json_values(a[key], b[key], tolerance, f"{path}.{key}" if path else str(key))
            if message:
                return message
        return None
    if isinstance(a, list):
        if len(a) != len(b):
            return f"{where}: {len(a)} items stored, {len(b)} generated"
        for i, (x, y) in enumerate(zip(a, b)):
            message = _json_values(x, y, tolerance, f"{path}[{i}]")
            if message:
                return message
        return None
    return None if a == b else f"{where}: {a!r} stored, {b!r} generated"


def _first_difference(a, b):
    n = min(len(a), len(b))
    unequal = np.flatnonzero(a[:n] != b[:n])
    return int(unequal[0]) if unequal.size else n


def _same_optional(a, b):
    return (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b))


def _within(a, b, tolerance, element, what):
    error = np.abs(a - b).max(axis=1)
    worst = int(np.argmax(error))
    if not error[worst] <= tolerance or not math.isfinite(error[worst]):
        return f"{element} {worst + 1}: {what} differs by {error[worst]:.3g} (tolerance {tolerance:g})"
    return None
