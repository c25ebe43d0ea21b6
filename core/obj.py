"""Wavefront OBJ meshes: read polygons, texture coordinates and materials; write them back.

The mesh is kept as flat arrays (a CSR-style polygon list), so that a 26k-vertex ICT head reads
in a fraction of a second and a fitted or deformed copy can be written with exactly the input's
vertex count, vertex order, faces and UVs (``../shared/FORMATS.md``, "OBJ meshes"), which is
what lets it become a shape key of the input.

Read: ``v x y z [w | r g b]`` (the first three numbers are the position), ``vt u [v [w]]``,
``f`` with corners ``v``, ``v/vt``, ``v//vn`` or ``v/vt/vn`` (1-based; negative indices count
back from the latest element, as the OBJ specification says), ``usemtl``, ``mtllib``,
comments, blank lines, ``\\r\\n`` or ``\\r`` line ends and ``\\`` line continuations. Normals,
groups, smoothing groups, lines, points and free-form geometry are skipped. Coordinates are
taken as they are (units are the mesh's own).

Examples
--------
>>> mesh = parse_obj("v 0 0 0\\nv 1 0 0\\nv 1 1 0\\nv 0 1 0\\nf 1 2 3 4\\n", "square.obj")
>>> mesh.n_faces, mesh.triangles().tolist()
(1, [[0, 1, 2], [0, 2, 3]])
>>> print(obj_text(mesh).splitlines()[-1])
f 1 2 3 4
"""
from dataclasses import dataclass, field
import itertools
import pathlib
import re
import warnings

import numpy as np

from .errors import InputError

__all__ = ["ObjMesh", "read_obj", "parse_obj", "obj_text", "write_obj", "ict_to_blender",
           "blender_to_ict"]


@dataclass
class ObjMesh:
    """A polygon mesh as flat arrays.

    Attributes
    ----------
    vertices : (N, 3) float64
        Positions, in ``v`` order.
    face_offsets : (F + 1,) int64
        Polygon f uses corners ``face_offsets[f]:face_offsets[f + 1]``.
    face_vertices : (C,) int64
        0-based vertex index of each corner.
    uvs : (T, 2) float64 or None
        The ``vt`` list (u, v); None when the file has none.
    face_uvs : (C,) int64 or None
        Per-corner index into ``uvs``; None when no face refers to a ``vt``. In a file where
        only some corners have one, the others are -1 (``has_full_uvs`` is then False).
    face_materials : (F,) int64 or None
        Per-face index into ``material_names`` (from ``usemtl``); -1 before the first
        ``usemtl``. None when the file has no ``usemtl``.
    material_names : list of str
        Material names in order of first use.
    mtllib : list of str
        The ``mtllib`` file names, written back unchanged.
    """

    vertices: np.ndarray
    face_offsets: np.ndarray
    face_vertices: np.ndarray
    uvs: np.ndarray = None
    face_uvs: np.ndarray = None
    face_materials: np.ndarray = None
    material_names: list = field(default_factory=list)
    mtllib: list = field(default_factory=list)

    @property
    def n_vertices(self):
        return int(len(self.vertices))

    @property
    def n_faces(self):
        return int(len(self.face_offsets) - 1)

    @property
    def face_sizes(self):
        """(F,) number of corners of each polygon."""
        return np.diff(self.face_offsets)

    @property
    def has_full_uvs(self):
        """True when every corner has a texture coordinate."""
        return self.face_uvs is not None and bool(np.all(self.face_uvs >= 0))

    def triangle_corners(self):
        """(M, 3) corner indices of the fan triangulation (f0, fj, fj+1) of every polygon.

        Triangles appear in face order; ``triangle_faces()`` gives the face of each.
        """
        sizes = self.face_sizes
        n_tri = np.maximum(sizes - 2, 0)
        total = int(n_tri.sum())
        first = np.repeat(self.face_offsets[:-1], n_tri)
        start = np.repeat(np.cumsum(n_tri) - n_tri, n_tri)
        j = np.arange(total, dtype=np.int64) - start + 1
        return np.column_stack([first, first + j, first + j + 1]).astype(np.int64)

    def triangles(self):
        """(M, 3) vertex indices of the fan triangulation."""
        return self.face_vertices[self.triangle_corners()]

    def triangle_faces(self):
        """(M,) the polygon each triangle of ``triangles()`` comes from."""
        n_tri = np.maximum(self.face_sizes - 2, 0)
        return np.repeat(np.arange(self.n_faces, dtype=np.int64), n_tri)

    def triangle_uvs(self):
        """(M, 3, 2) texture coordinates of each triangle's corners (requires full UVs)."""
        if not self.has_full_uvs:
            raise ValueError("the mesh has no texture coordinate at every corner")
        return self.uvs[self.face_uvs[self.triangle_corners()]]

    def with_vertices(self, vertices):
        """A copy sharing faces, UVs and materials, with other vertex positions (N, 3)."""
        vertices = np.asarray(vertices, dtype=np.float64)
        if vertices.shape != self.vertices.shape:
            raise ValueError(f"expected vertices of shape {self.vertices.shape}, got {vertices.shape}")
        return ObjMesh(vertices.copy(), self.face_offsets, self.face_vertices, self.uvs, self.face_uvs,
                       self.face_materials, list(self.material_names), list(self.mtllib))


def read_obj(path):
    """Read an OBJ file into an ``ObjMesh``.

    Raises
    ------
    InputError
        Naming the file and line, e.g. ``generic.obj: line 12: face index 4000 outside 1..3528``.
    """
    path = pathlib.Path(path)
    try:
        data = path.read_bytes()
    except OSError as error:
        raise InputError(f"cannot read the OBJ file ({error.strerror or error})", source=str(path)) from None
    return parse_obj(data, source=str(path))


def _lines(text):
    """(line number, text) of every logical line, joining ``\\`` continuations."""
    text = text.replace("\r\n", "\n").replace("\r", "\n")
    pending, pending_no = None, 0
    for number, line in enumerate(text.split("\n"), 1):
        if pending is not None:
            line = pending + " " + line
            number = pending_no
            pending = None
        if line.endswith("\\"):
            pending, pending_no = line[:-1], number
            continue
        yield number, line
    if pending is not None:
        yield pending_no, pending


def _numbers(tokens, source, number, what):
    try:
        values = [float(t) for t in tokens]
    except ValueError:
        bad = next(t for t in tokens if not _is_float(t))
        raise InputError(f"line {number}: {what}: expected a number, got {bad[:40]!r}", source) from None
    if not all(np.isfinite(values)):
        raise InputError(f"line {number}: {what}: expected finite numbers, got {' '.join(tokens)[:60]}", source)
    return values


def _is_float(token):
    try:
        float(token)
    except ValueError:
        return False
    return True


def parse_obj(data, source="mesh.obj"):
    """Parse OBJ text (``str`` or ``bytes``) into an ``ObjMesh``; ``source`` names it in errors.

    Bytes are decoded as UTF-8 (invalid bytes, which can only matter in comments or names, are
    replaced). A file must have at least one vertex; faces need at least 3 corners whose
    indices refer to existing vertices and texture coordinates. Positive indices may refer
    forward (many exporters rely on it); negative ones count back from the elements read so far.
    """
    if isinstance(data, (bytes, bytearray, memoryview)):
        text = bytes(data).decode("utf-8", errors="replace")
    else:
        text = str(data)
    if text.startswith("\ufeff"):
        text = text[1:]
    mesh = _parse_plain(text, source)
    return mesh if mesh is not None else _parse_lines(text, source)


def _parse_plain(text, source):
    """``parse_obj`` of a plainly written file in bulk (numpy over the bytes to sort the lines by
    kind, one ``split`` and one float conversion for all ``v`` lines, one for all ``f``: 0.22 ->
    0.07 s for the 26k-vertex ICT head instead of a Python loop over 80 000 lines); None when
    the file is not plain, and then ``_parse_lines`` reads it (and words any error).

    Plain: ASCII, no ``\\`` continuations or tabs, tokens separated by single spaces with none
    at a line's start or end, ``v`` lines of exactly three numbers, ``vt`` of two, ``f`` of at
    least three corners, every other line's first token none of v, vt, f. Then a line's token
    count is its space count plus one, the tokens of all ``v`` lines can be converted together,
    and the counts of elements before each face (negative indices) and its ``usemtl`` follow
    from the line numbers by a binary search: the same ``ObjMesh`` as ``_parse_lines``'s.
    """
    if not text.isascii():
        return None
    text = text.replace("\r\n", "\n").replace("\r", "\n")
    if "\\" in text or any(c in text for c in "\t\v\f\x1c\x1d\x1e\x1f"):
        return None  # (whitespace str.split() splits at besides " " and the line ends)
    raw = np.frombuffer(text.encode("ascii"), dtype=np.uint8)
    newline = np.flatnonzero(raw == 10)
    starts = np.concatenate([[0], newline + 1])
    ends = np.concatenate([newline, [len(raw)]])
    padded = np.concatenate([raw, np.zeros(3, np.uint8)])
    c0, c1, c2 = padded[starts], padded[starts + 1], padded[starts + 2]
    space = 32
    is_v = (c0 == ord("v")) & (c1 == space)
    is_t = (c0 == ord("v")) & (c1 == ord("t")) & (c2 == space)
    is_f = (c0 == ord("f")) & (c1 == space)
    if not is_v.any():
        return None
    other = np.flatnonzero(~(is_v | is_t | is_f | (starts == ends) | (c0 == ord("#"))))
    # Per line counts of a byte by binary search in its positions (cumsums over every byte
    # would cost more than the whole parse).
    def per_line(byte):
        at = np.flatnonzero(raw == byte)
        return np.searchsorted(at, ends) - np.searchsorted(at, starts)

    spaces = per_line(space)
    kinds = is_v | is_t | is_f
    at = np.flatnonzero(raw == space)
    doubled = at[1:][np.diff(at) == 1]  # the second space of each pair
    if kinds[np.searchsorted(starts, doubled, side="right") - 1].any() or (raw[ends[kinds] - 1] == space).any():
        return None  # two spaces or one at the end in a v, vt or f line (comments may have them)
    face_sizes = spaces[is_f]
    if (spaces[is_v] != 3).any() or (spaces[is_t] != 2).any() or (face_sizes < 3).any():
        return None
    line_bytes = ends - starts + 1  # with its newline (the last line's is the end of the text)
    # The lines' heads ("v", "vt", "f") and the corners' slashes as spaces: then each kind of
    # line is one run of numbers for np.fromstring (C's parser, the same float64 as float()).
    blanked = raw.copy()
    for of_kind, width in ((is_v, 1), (is_t, 2), (is_f, 1)):
        for offset in range(width):
            blanked[starts[of_kind] + offset] = space

    def numbers(of_kind, dtype, count):
        chunk = blanked[np.repeat(of_kind, line_bytes)[:len(raw)]].tobytes()
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # numpy 1.x warns where 2.x raises on a token it cannot read
            try:
                values = np.fromstring(chunk, dtype=dtype, sep=" ")
            except (ValueError, DeprecationWarning):
                return None
        return values if values.size == count else None

    materials, material_index, mtllib = [], {}, []
    use_at, use_material = [], []
    for i in other.tolist():
        line = text[starts[i]:ends[i]]
        key = line.split(None, 1)[0] if line.strip() else ""
        if key in ("v", "vt", "f"):
            return None  # "v" alone, "vt" without numbers, ...: _parse_lines words the error
        if key == "usemtl":
            name = line.strip()[len("usemtl"):].strip()
            if name not in material_index:
                material_index[name] = len(materials)
                materials.append(name)
            use_at.append(i)
            use_material.append(material_index[name])
        elif key == "mtllib":
            mtllib.append(line.strip()[len("mtllib"):].strip())
    vertices = numbers(is_v, np.float64, 3 * int(is_v.sum()))
    uvs = numbers(is_t, np.float64, 2 * int(is_t.sum())) if is_t.any() else None
    if vertices is None or (is_t.any() and uvs is None):
        return None
    vertices = vertices.reshape(-1, 3)
    uvs = None if uvs is None else uvs.reshape(-1, 2)
    if not np.isfinite(vertices).all() or (uvs is not None and not np.isfinite(uvs).all()):
        return None
    # Corners: all "v" or all "v/vt" (one slash per corner, no "//"); other forms line by line.
    n_corners = int(face_sizes.sum())
    slashes = per_line(ord("/"))[is_f]
    if not (slashes == 0).all() and not ((slashes == face_sizes).all() and b"//" not in raw.tobytes()):
        return None
    per = 1 if (slashes == 0).all() else 2
    blanked[raw == ord("/")] = space
    corners = numbers(is_f, np.int64, per * n_corners) if n_corners else np.zeros(0, np.int64)
    if corners is None:
        return None
    corners = corners.reshape(-1, per)
    v_at, t_at, f_at = np.flatnonzero(is_v), np.flatnonzero(is_t), np.flatnonzero(is_f)
    face_vcount = np.searchsorted(v_at, f_at)
    face_tcount = np.searchsorted(t_at, f_at)
    face_materials = None
    if use_at:
        last_use = np.searchsorted(np.array(use_at, dtype=np.int64), f_at) - 1
        face_materials = np.where(last_use >= 0, np.array(use_material, dtype=np.int64)[np.maximum(last_use, 0)], -1)
    try:
        return _assemble(vertices, uvs, None, face_sizes.tolist(), (f_at + 1).tolist(), face_vcount,
                         face_tcount, face_materials, materials, mtllib, source,
                         corner_indices=(corners[:, 0], corners[:, 1] if per == 2 else None))
    except InputError:
        return None  # _parse_lines names the error the same way


def _parse_lines(text, source):
    """``parse_obj`` line by line: any OBJ text, with the errors' line numbers."""
    vert_rows, vert_lines = [], []
    uv_rows, uv_lines = [], []
    corner_tokens = []        # flat list of corner strings
    face_sizes, face_lines = [], []
    face_vcount, face_tcount = [], []   # elements read before each face (for negative indices)
    face_mat = []
    materials, material_index = [], {}
    current_material = -1
    any_material = False
    mtllib = []

    if "\\" in text:
        lines = _lines(text)
    else:
        lines = enumerate(text.replace("\r\n", "\n").replace("\r", "\n").split("\n"), 1)
    for number, line in lines:
        parts = line.split()
        if not parts:
            continue
        key = parts[0]
        if key == "v":
            n = len(parts)
            if n == 4:
                vert_rows.append(parts[1:])
            elif n < 4:
                raise InputError(f"line {number}: vertex: expected 'v x y z', got {line.strip()[:60]!r}", source)
            else:
                _numbers(parts[4:], source, number, "vertex")
                vert_rows.append(parts[1:4])
            vert_lines.append(number)
        elif key == "f":
            n = len(parts) - 1
            if n < 3:
                raise InputError(f"line {number}: face: expected at least 3 corners, got {n}", source)
            corner_tokens += parts[1:]
            face_sizes.append(n)
            face_lines.append(number)
            face_vcount.append(len(vert_rows))
            face_tcount.append(len(uv_rows))
            face_mat.append(current_material)
        elif key == "vt":
            n = len(parts)
            if n == 3:
                uv_rows.append(parts[1:])
            elif n == 2:
                uv_rows.append([parts[1], "0"])
            elif n < 2:
                raise InputError(f"line {number}: texture coordinate: expected 'vt u [v]', got "
                                 f"{line.strip()[:60]!r}", source)
            else:
                _numbers(parts[3:], source, number, "texture coordinate")
                uv_rows.append(parts[1:3])
            uv_lines.append(number)
        elif key[0] == "#":
            continue
        elif key == "usemtl":
            name = line.strip()[len("usemtl"):].strip()
            any_material = True
            if name not in material_index:
                material_index[name] = len(materials)
                materials.append(name)
            current_material = material_index[name]
        elif key == "mtllib":
            mtllib.append(line.strip()[len("mtllib"):].strip())
        # vn, vp, g, o, s, l, p, curves ...: not needed, skipped.

    if not vert_rows:
        raise InputError("no vertices ('v x y z' lines) in the file", source)
    vertices = _float_rows(vert_rows, vert_lines, source, "vertex")
    uvs = _float_rows(uv_rows, uv_lines, source, "texture coordinate") if uv_rows else None
    face_materials = np.array(face_mat, dtype=np.int64) if any_material else None
    return _assemble(vertices, uvs, corner_tokens, face_sizes, face_lines, face_vcount, face_tcount,
                     face_materials, materials, mtllib, source)


def _assemble(vertices, uvs, corner_tokens, face_sizes, face_lines, face_vcount, face_tcount, face_materials,
              materials, mtllib, source, corner_indices=None):
    """The ``ObjMesh`` from the parsed elements: corner tokens split into vertex and texture
    indices (or ``corner_indices``, (vertex, texture or None) raw OBJ indices as int64), validated
    (``face_lines``: each face's line number, for the errors)."""
    n_vertices = len(vertices)
    n_uvs = 0 if uvs is None else len(uvs)

    sizes = np.array(face_sizes, dtype=np.int64)
    offsets = np.zeros(len(sizes) + 1, dtype=np.int64)
    np.cumsum(sizes, out=offsets[1:])
    n_corners = int(offsets[-1])
    face_of_corner = np.repeat(np.arange(len(sizes)), sizes)

    # Corner forms: v | v/vt | v//vn | v/vt/vn. A file using one form throughout is split in bulk.
    if corner_indices is not None:
        v_tokens, t_tokens = corner_indices
    else:
        v_tokens, t_tokens = _split_corners(corner_tokens)
    if v_tokens is None:
        v_tokens, t_tokens = [], []
        for token in corner_tokens:
            pieces = token.split("/")
            v_tokens.append(pieces[0])
            t_tokens.append(pieces[1] if len(pieces) > 1 else "")
            if len(pieces) > 3:
                face = int(np.searchsorted(offsets, len(v_tokens) - 1, side="right") - 1)
                raise InputError(f"line {face_lines[face]}: face corner: expected v, v/vt, v//vn or v/vt/vn, "
                                 f"got {token[:40]!r}", source)

    vcount = np.array(face_vcount, dtype=np.int64)[face_of_corner] if n_corners else np.zeros(0, np.int64)
    face_vertices = _indices(v_tokens, vcount, n_vertices, "face index", source, face_lines, face_of_corner)

    face_uvs, has = None, None
    if isinstance(t_tokens, np.ndarray):  # every corner has one
        has = np.ones(len(t_tokens), dtype=bool)
    elif t_tokens is not None and any(t_tokens):
        has = np.array([bool(t) for t in t_tokens])
    if has is not None:
        tcount = np.array(face_tcount, dtype=np.int64)[face_of_corner]
        face_uvs = np.full(n_corners, -1, dtype=np.int64)
        if n_uvs == 0:
            first = int(np.flatnonzero(has)[0])
            raise InputError(f"line {face_lines[face_of_corner[first]]}: face refers to a texture coordinate "
                             "but the file has no 'vt' lines", source)
        where = np.flatnonzero(has)
        chosen = t_tokens if isinstance(t_tokens, np.ndarray) else [t_tokens[i] for i in where]
        face_uvs[where] = _indices(chosen, tcount[where], n_uvs, "texture index",
                                   source, face_lines, face_of_corner[where])

    return ObjMesh(vertices, offsets, face_vertices, uvs, face_uvs, face_materials, materials, mtllib)


_ONE_FORM = {
    # form: (pattern of all corners joined by spaces, pieces per corner, index of vt or None)
    "v/vt": (re.compile(r"[^\s/]+/[^\s/]+(?: [^\s/]+/[^\s/]+)*"), "/", 2, 1),
    "v/vt/vn": (re.compile(r"[^\s/]+/[^\s/]+/[^\s/]+(?: [^\s/]+/[^\s/]+/[^\s/]+)*"), "/", 3, 1),
    "v//vn": (re.compile(r"[^\s/]+//[^\s/]+(?: [^\s/]+//[^\s/]+)*"), "//", 2, None),
}


def _split_corners(tokens):
    """(vertex tokens, texture tokens or None) when every corner has the same form, else (None, None)."""
    joined = " ".join(tokens)
    if "/" not in joined:
        return tokens, None
    for pattern, separator, per, t in _ONE_FORM.values():
        if pattern.fullmatch(joined):
            pieces = joined.replace(separator, " ").split(" ")
            return pieces[0::per], (pieces[t::per] if t is not None else None)
    return None, None


def _float_rows(rows, lines, source, what):
    """(R, 2 or 3) float64 from rows of number strings, in one conversion; errors name the line."""
    width = len(rows[0])
    try:
        # float() on the flat token list is several times faster than numpy's string parsing.
        array = np.array(list(map(float, itertools.chain.from_iterable(rows))), dtype=np.float64)
        array = array.reshape(len(rows), width)
    except ValueError:
        array = np.array([_numbers(row, source, number, what) for row, number in zip(rows, lines)],
                         dtype=np.float64)
    finite = np.isfinite(array).all(axis=1)
    if not finite.all():
        bad = int(np.flatnonzero(~finite)[0])
        raise InputError(f"line {lines[bad]}: {what}: expected finite numbers, got {' '.join(rows[bad])[:60]}",
                         source)
    return array


def _indices(tokens, count_before, n_total, what, source, face_lines, face_of_token):
    """1-based / negative OBJ indices (strings, or int64 already) -> 0-based int64, validated."""
    if len(tokens) == 0:
        return np.zeros(0, dtype=np.int64)
    if isinstance(tokens, np.ndarray):
        raw = tokens
    else:
        try:
            raw = np.array(list(map(int, tokens)), dtype=np.int64)
        except (ValueError, OverflowError, TypeError):
            raw = None
    if raw is None:
        values = []
        for i, token in enumerate(tokens):
            try:
                value = int(token)
            except ValueError:
                raise InputError(f"line {face_lines[face_of_token[i]]}: {what}: expected an integer, "
                                 f"got {token[:40]!r}", source) from None
            if abs(value) > 2**62:
                raise InputError(f"line {face_lines[face_of_token[i]]}: {what} {token[:40]} outside 1..{n_total}",
                                 source)
            values.append(value)
        raw = np.array(values, dtype=np.int64)
    index = np.where(raw > 0, raw - 1, count_before + raw)
    bad = (raw == 0) | (index < 0) | (index >= n_total)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"line {face_lines[face_of_token[i]]}: {what} {int(raw[i])} outside 1..{n_total}"
                         + (f" (or -1..-{int(count_before[i])} counting back)" if raw[i] < 0 else ""), source)
    return index.astype(np.int64)


def _fmt(values):
    # repr of Python floats: the shortest text that reads back to the same float64; + 0.0 turns
    # -0.0 into 0.0, whose sign differs between processors for the same computation (issue 10).
    return [repr(x + 0.0) for x in values]


def obj_text(mesh, vertices=None, header=None):
    """OBJ text of ``mesh``: same faces, UVs, materials and order; optionally other positions.

    Parameters
    ----------
    mesh : ObjMesh
    vertices : (N, 3) array, optional
        Positions to write instead of ``mesh.vertices`` (e.g. a deformed copy); N must match.
    header : str, optional
        A comment written at the top (each line prefixed with ``#``).

    Positions and UVs are written with the shortest text that reads back to the same float64,
    so ``parse_obj(obj_text(m))`` reproduces ``m`` exactly (except that ``-0.0`` is written
    ``0``-signed, as ``0.0``: no negative zero in any output text, issue 10).
    """
    verts = mesh.vertices if vertices is None else np.asarray(vertices, dtype=np.float64)
    if verts.shape != (mesh.n_vertices, 3):
        raise ValueError(f"expected vertices of shape ({mesh.n_vertices}, 3), got {verts.shape}")
    if not np.all(np.isfinite(verts)):
        raise ValueError("vertex positions must be finite")
    out = []
    if header:
        out.extend("# " + line for line in header.splitlines())
    out.extend(f"mtllib {name}" for name in mesh.mtllib)
    out.extend("v " + " ".join(_fmt(row)) for row in verts.tolist())
    if mesh.uvs is not None:
        out.extend("vt " + " ".join(_fmt(row)) for row in mesh.uvs.tolist())
    fv = (mesh.face_vertices + 1).tolist()
    if mesh.face_uvs is not None:
        ft = (mesh.face_uvs + 1).tolist()          # 0 where a corner has no texture coordinate
        corners = [f"{a}/{b}" if b else str(a) for a, b in zip(fv, ft)]
    else:
        corners = list(map(str, fv))
    offsets = mesh.face_offsets.tolist()
    materials = mesh.face_materials.tolist() if mesh.face_materials is not None else None
    current = -1
    for f in range(mesh.n_faces):
        if materials is not None and materials[f] != current and materials[f] >= 0:
            current = materials[f]
            out.append(f"usemtl {mesh.material_names[current]}")
        out.append("f " + " ".join(corners[offsets[f]:offsets[f + 1]]))
    return "\n".join(out) + "\n"


def write_obj(path, mesh, vertices=None, header=None):
    """Write ``obj_text(mesh, vertices)`` to ``path`` atomically (temporary name, then rename)."""
    from .outputs import atomic_write_text

    atomic_write_text(path, obj_text(mesh, vertices, header))


def ict_to_blender(points):
    """ICT Face Model axes (Y up, face toward +Z) to Blender's (Z up, face toward -Y):
    (x, y, z) -> (x, -z, y) (``../shared/NOTES.md``)."""
    p = np.asarray(points, dtype=np.float64)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def blender_to_ict(points):
    """Inverse of ``ict_to_blender``: (x, y, z) -> (x, z, -y)."""
    p = np.asarray(points, dtype=np.float64)
    return np.stack([p[..., 0], p[..., 2], -p[..., 1]], axis=-1)
