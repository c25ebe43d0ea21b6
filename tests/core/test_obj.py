"""core.obj: the OBJ reader and writer (FORMATS.md, "OBJ meshes")."""
import numpy as np
import pytest

from core.errors import InputError
from core.obj import ObjMesh, blender_to_ict, ict_to_blender, obj_text, parse_obj, read_obj, write_obj

SQUARE_AND_TRIANGLE = """# a comment
mtllib looks.mtl
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0\r
v 2 0 0 1.0
vt 0 0
vt 1 0
vt 1 1
vt 0 1
vn 0 0 1

usemtl skin
f 1/1/1 2/2/1 3/3/1 4/4/1
usemtl eye
f -4//1 5//1 -3//1
"""


def test_reads_polygons_uvs_materials_and_every_corner_form():
    mesh = parse_obj(SQUARE_AND_TRIANGLE, "two.obj")
    assert mesh.n_vertices == 5 and mesh.n_faces == 2
    assert mesh.face_offsets.tolist() == [0, 4, 7]
    # -4 and -3 count back from the 5 vertices read so far: vertices 2 and 3 (1-based).
    assert mesh.face_vertices.tolist() == [0, 1, 2, 3, 1, 4, 2]
    assert mesh.face_uvs.tolist() == [0, 1, 2, 3, -1, -1, -1]
    assert not mesh.has_full_uvs
    assert mesh.material_names == ["skin", "eye"] and mesh.face_materials.tolist() == [0, 1]
    assert mesh.mtllib == ["looks.mtl"]
    np.testing.assert_array_equal(mesh.uvs[2], [1.0, 1.0])
    assert mesh.vertices.dtype == np.float64 and mesh.face_vertices.dtype == np.int64


def test_fan_triangulation_covers_each_polygon():
    mesh = parse_obj("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv -1 .5 0\nf 1 2 3 4 5\nf 1 2 3\n")
    assert mesh.triangles().tolist() == [[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 1, 2]]
    assert mesh.triangle_faces().tolist() == [0, 0, 0, 1]
    # The corner indices point at the same vertices through face_vertices.
    np.testing.assert_array_equal(mesh.face_vertices[mesh.triangle_corners()], mesh.triangles())


def test_continuation_lines_and_crlf():
    mesh = parse_obj(b"v 0 0 0\r\nv 1 0 \\\r\n 0\r\nv 0 1 0\r\nf 1 2 \\\n 3\r\n")
    assert mesh.n_vertices == 3 and mesh.face_vertices.tolist() == [0, 1, 2]
    np.testing.assert_array_equal(mesh.vertices[1], [1.0, 0.0, 0.0])


@pytest.mark.parametrize("text, message", [
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4000\n", "bad.obj: line 4: face index 4000 outside 1..3"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 0\n", "line 4: face index 0 outside 1..3"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -4\n", "line 4: face index -4 outside"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n", "line 4: face: expected at least 3 corners"),
    ("v 0 0 0\nv 1 nan 0\n", "line 2: vertex: expected finite numbers"),
    ("v 0 0 0\nv 1 0\n", "line 2: vertex: expected 'v x y z'"),
    ("v 0 0 0\nv 1 zero 0\n", "line 2: vertex: expected a number, got 'zero'"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3.5\n", "line 4: face index: expected an integer, got '3.5'"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/1 2/1 3/1\n", "line 4: face refers to a texture coordinate"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/2 3/1\n", "line 5: texture index 2 outside 1..1"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999999999999\n", "line 4: face index 99999999999999999999999 outside"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/1/1/1 2 3\n", "line 4: face corner: expected v, v/vt"),
    ("# nothing\n", "bad.obj: no vertices"),
    ("v 0 0 0\nvt inf 0\n", "line 2: texture coordinate: expected finite numbers"),
])
def test_bad_input_names_file_and_line(text, message):
    with pytest.raises(InputError) as caught:
        parse_obj(text, "bad.obj")
    assert message in str(caught.value)
    assert str(caught.value).startswith("bad.obj: ")


def test_missing_file_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="missing.obj"):
        read_obj(tmp_path / "missing.obj")


def test_writer_round_trips_exactly_and_accepts_other_positions(tmp_path):
    mesh = parse_obj(SQUARE_AND_TRIANGLE, "two.obj")
    again = parse_obj(obj_text(mesh))
    for name in ("vertices", "face_offsets", "face_vertices", "uvs", "face_uvs", "face_materials"):
        np.testing.assert_array_equal(getattr(again, name), getattr(mesh, name))
    assert again.material_names == mesh.material_names and again.mtllib == mesh.mtllib
    moved = mesh.vertices + np.random.default_rng(1).normal(size=mesh.vertices.shape) / 3.0
    write_obj(tmp_path / "moved.obj", mesh, moved)
    back = read_obj(tmp_path / "moved.obj")
    np.testing.assert_array_equal(back.vertices, moved)   # shortest round-trip text: exact
    np.testing.assert_array_equal(back.face_vertices, mesh.face_vertices)
    with pytest.raises(ValueError):
        obj_text(mesh, moved[:-1])


def test_ict_axis_conversion_is_a_rotation_and_inverts():
    p = np.random.default_rng(0).normal(size=(7, 3))
    q = ict_to_blender(p)
    np.testing.assert_array_equal(q[:, 0], p[:, 0])
    np.testing.assert_array_equal(q[:, 2], p[:, 1])          # ICT's up (Y) becomes Blender's Z
    np.testing.assert_array_equal(blender_to_ict(q), p)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), np.linalg.norm(p, axis=1))


@pytest.mark.shared_data
def test_reads_and_rewrites_the_ict_head(shared_data, tmp_path):
    path = shared_data("ict_facekit") / "generic_neutral_mesh.obj"
    mesh = read_obj(path)
    # Counts from the data's SOURCE.md: 26,719 v, 28,911 vt, 26,384 faces (25,836 quads + 548 tris).
    assert (mesh.n_vertices, len(mesh.uvs), mesh.n_faces) == (26719, 28911, 26384)
    sizes = mesh.face_sizes
    assert int((sizes == 4).sum()) == 25836 and int((sizes == 3).sum()) == 548
    assert mesh.has_full_uvs and len(mesh.triangles()) == 2 * 25836 + 548
    assert mesh.face_vertices.max() < mesh.n_vertices
    write_obj(tmp_path / "copy.obj", mesh)
    copy = read_obj(tmp_path / "copy.obj")
    np.testing.assert_array_equal(copy.vertices, mesh.vertices)
    np.testing.assert_array_equal(copy.face_uvs, mesh.face_uvs)
    np.testing.assert_array_equal(copy.face_materials, mesh.face_materials)


def test_with_vertices_shares_topology():
    mesh = parse_obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    other = mesh.with_vertices(mesh.vertices * 2)
    assert isinstance(other, ObjMesh)
    np.testing.assert_array_equal(other.vertices[1], [2.0, 0.0, 0.0])
    np.testing.assert_array_equal(mesh.vertices[1], [1.0, 0.0, 0.0])


PLAIN = """# exported  with two spaces in a comment
mtllib m.mtl
v 0 0 0
v 1 0 0
v 1 1 0
vt 0 0
vt 1 0
vt 1 1
usemtl skin
f 1/1 2/2 3/3
v 0 1 0
vt 0 1
f 1/1 -2/-2 -1/-1 2/2
usemtl eye
f -1/1 -2/2 -3/3
"""


def test_plain_files_are_read_in_bulk_with_the_same_result():
    from core.obj import _parse_lines, _parse_plain

    bulk = _parse_plain(PLAIN, "plain.obj")
    assert bulk is not None  # a plain file takes the bulk path
    # Values by hand: negative indices count back from the elements read before the face.
    assert bulk.face_vertices.tolist() == [0, 1, 2, 0, 2, 3, 1, 3, 2, 1]
    assert bulk.face_uvs.tolist() == [0, 1, 2, 0, 2, 3, 1, 0, 1, 2]
    assert bulk.face_materials.tolist() == [0, 0, 1] and bulk.material_names == ["skin", "eye"]
    assert bulk.mtllib == ["m.mtl"] and bulk.uvs.shape == (4, 2)
    np.testing.assert_array_equal(bulk.vertices[3], [0.0, 1.0, 0.0])
    # Not plain (two spaces in a v line, a tab, 4 numbers on a v line, a "v//vn" corner):
    # left to the line-by-line reader, which reads them or names the line.
    for text in (PLAIN.replace("v 1 1 0", "v 1  1 0"), PLAIN.replace("v 1 1 0", "v\t1 1 0"),
                 PLAIN.replace("v 1 1 0", "v 1 1 0 1"), PLAIN.replace("f -1/1", "f -1//1")):
        assert _parse_plain(text, "x.obj") is None
    assert parse_obj(PLAIN.replace("v 1 1 0", "v 1  1 0")).vertices.tolist() == bulk.vertices.tolist()
    with pytest.raises(InputError, match="line 3: vertex: expected a number"):
        parse_obj(PLAIN.replace("v 0 0 0", "v 0 0 x"), "plain.obj")
    with pytest.raises(InputError, match="line 13: face index -5 outside"):
        parse_obj(PLAIN.replace("f 1/1 -2/-2", "f 1/1 -5/-2"), "plain.obj")


@pytest.mark.shared_data
def test_bulk_and_line_by_line_readers_agree_on_the_ict_head(shared_data):
    from core.obj import _parse_lines, _parse_plain

    text = (shared_data("ict_facekit") / "generic_neutral_mesh.obj").read_text(encoding="utf-8")
    bulk, lines = _parse_plain(text, "ict.obj"), _parse_lines(text, "ict.obj")
    assert bulk is not None
    for name in ("vertices", "face_offsets", "face_vertices", "uvs", "face_uvs", "face_materials"):
        np.testing.assert_array_equal(getattr(bulk, name), getattr(lines, name), err_msg=name)
    assert bulk.material_names == lines.material_names
