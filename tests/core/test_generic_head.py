"""The default generic head (core/generic_head.py, core/data/generic_head.obj): a whole human
head with the topology, UV map and shape issue 4 asks for, checked on the mesh itself."""
import json
import re

import numpy as np
import pytest

from core import generic_head
from core.generic_head import FARKAS_CM, build_generic_head, load_generic_head, load_ibug68
from core.obj import ObjMesh, ict_to_blender, obj_text, parse_obj, read_obj
from core.outputs import atomic_write_json, json_text

from head_checks import (boundary_loops, concentric_quad_rings, faces_of, polygon_areas_2d,
                         similarity, submesh, surface_distance, uv_overlap_pixels, vertex_components)


@pytest.fixture(scope="module")
def head():
    return build_generic_head()


@pytest.fixture(scope="module")
def whole():
    """The stored head as it is: the skin, then the eyeballs and the mouth's backing (issue 15)."""
    return load_generic_head()


@pytest.fixture(scope="module")
def stored(whole):
    """The stored head's skin: the connected component of its landmarks (the separate parts,
    eyeballs and mouth backing, are checked in test_head_parts.py)."""
    mesh, lm = whole
    labels = vertex_components(mesh)
    skin = labels == labels[lm["nose_tip"]]
    assert all(skin[v] for v in lm.values())
    return submesh(mesh, skin), lm


@pytest.fixture(scope="module")
def faces(stored):
    return faces_of(stored[0])


@pytest.fixture(scope="module")
def openings(stored, faces):
    """The boundary loops by where they are: eyes, mouth, neck (found from the mesh)."""
    mesh, lm = stored
    v = mesh.vertices
    loops = boundary_loops(faces)
    named = {}
    for loop in loops:
        c = v[loop].mean(0)
        if c[2] < -15:
            key = "neck"
        elif abs(c[0]) < 1.0:
            key = "mouth"
        else:
            key = "eye_l" if c[0] > 0 else "eye_r"
        assert key not in named, f"two boundary loops look like the {key}"
        named[key] = loop
    return named


def test_stored_files_are_what_the_generator_makes(head):
    # numerically, not byte for byte: another processor may round a coordinate the other way
    # in its last printed digit (issue 10); generic_head.stale_files says what it accepts
    stale = generic_head.stale_files(generic_head.generated_files(head))
    assert not stale, f"stale, run scripts/build_generic_head.py: {stale}"


def _stored_obj_with(tmp_path, head, vertices=None, uvs=None, face_vertices=None):
    """core/data's files in tmp_path, the mesh written with some of its arrays replaced."""
    files = generic_head.generated_files(head)
    m = head.mesh
    changed = ObjMesh(m.vertices, m.face_offsets, m.face_vertices if face_vertices is None else face_vertices,
                      m.uvs if uvs is None else uvs, m.face_uvs, m.face_materials, m.material_names, m.mtllib)
    header = "\n".join(line[2:] for line in files["generic_head.obj"].splitlines() if line.startswith("# "))
    for name, text in files.items():
        (tmp_path / name).write_text(text, encoding="utf-8")
    (tmp_path / "generic_head.obj").write_text(obj_text(changed, vertices, header=header), encoding="utf-8")
    return generic_head.stale_files(files, tmp_path)


def test_the_stored_versus_generated_comparison_accepts_the_last_digit_and_rejects_1e_3(tmp_path, head):
    # Issue 10's "done when": one unit in the last printed digit (positions are printed to 5
    # decimals of a cm, UVs to 7) is what another machine may print; 1e-3 is a real change.
    files = generic_head.generated_files(head)
    assert generic_head.stale_files(files, tmp_path) == {name: "missing" for name in files}
    v, uv = head.mesh.vertices, head.mesh.uvs
    assert _stored_obj_with(tmp_path, head) == {}
    # the same files with every zero written as -0.0, as the machine did: still current
    text = files["generic_head.obj"]
    negative = re.sub(r" 0\.0(?=[ \n])", " -0.0", text)
    (tmp_path / "generic_head.obj").write_text(negative, encoding="utf-8")
    assert negative.count(" -0.0") > 20 and generic_head.stale_files(files, tmp_path) == {}
    rng = np.random.default_rng(10)
    some = rng.choice(len(v), 500, replace=False)
    one_unit = v.copy()
    one_unit[some, rng.integers(0, 3, 500)] += rng.choice([-1e-5, 1e-5], 500)
    assert not np.array_equal(np.round(one_unit, 5), v)
    assert _stored_obj_with(tmp_path, head, vertices=np.round(one_unit, 5)) == {}
    uv_unit = uv.copy()
    uv_unit[rng.choice(len(uv), 200, replace=False), 1] += 1e-7
    assert _stored_obj_with(tmp_path, head, uvs=np.round(uv_unit, 7)) == {}
    offset = v.copy()
    offset[1234, 2] += 1e-3
    assert "vertex 1235" in _stored_obj_with(tmp_path, head, vertices=offset)["generic_head.obj"]
    uv_offset = uv.copy()
    uv_offset[77, 0] += 1e-3
    assert "UV differs by 0.001" in _stored_obj_with(tmp_path, head, uvs=uv_offset)["generic_head.obj"]
    swapped = head.mesh.face_vertices.copy()
    swapped[[0, 1]] = swapped[[1, 0]]
    assert "face 1" in _stored_obj_with(tmp_path, head, face_vertices=swapped)["generic_head.obj"]
    # the JSON files: a binding moved to another vertex is stale, however small the number
    landmarks = json.loads(files["generic_head_landmarks.json"])
    landmarks["nose_tip"] += 1
    (tmp_path / "generic_head_landmarks.json").write_text(json.dumps(landmarks, indent=1), encoding="utf-8")
    assert "nose_tip" in generic_head.stale_files(files, tmp_path)["generic_head_landmarks.json"]


def test_no_negative_zero_in_written_text(tmp_path):
    # A zero's sign differs between machines for the same computation: writers print 0.0.
    mesh = ObjMesh(np.array([[-0.0, 0.0, -1e-300 * 1e-300], [1.0, -0.0, 2.0], [0.0, 1.0, -0.0]]),
                   np.array([0, 3]), np.array([0, 1, 2]), np.array([[-0.0, 0.5]]), np.array([0, 0, 0]))
    text = obj_text(mesh)
    assert "-0" not in text and text.count("0.0") >= 6
    assert np.array_equal(parse_obj(text).vertices, mesh.vertices)       # -0.0 == 0.0
    atomic_write_json(tmp_path / "a.json", {"x": -0.0, "y": [-0.0, {"z": (-0.0, -1.5)}], "n": 0})
    written = (tmp_path / "a.json").read_text()
    assert "-0.0" not in written and json.loads(written) == {"x": 0.0, "y": [0.0, {"z": [0.0, -1.5]}], "n": 0}
    assert json_text({"a": -0.0}, indent=None) == '{"a": 0.0}'


def test_size_and_quads(stored):
    mesh, _ = stored
    assert 5000 <= mesh.n_vertices <= 20000
    sizes = mesh.face_sizes
    assert set(np.unique(sizes)) <= {3, 4}
    assert np.mean(sizes == 4) > 0.98, "quad-dominant"


def test_closed_manifold_apart_from_eyes_mouth_and_neck(stored, faces, openings):
    mesh, _ = stored
    # every directed edge once (consistent winding, no edge shared by three faces) and every
    # boundary vertex on exactly one boundary loop: checked while finding the loops
    assert sorted(openings) == ["eye_l", "eye_r", "mouth", "neck"]
    n_edges = len({tuple(sorted(e)) for f in faces for e in zip(f, f[1:] + f[:1])})
    euler = mesh.n_vertices - n_edges + mesh.n_faces
    assert euler == 2 - len(openings), "a sphere with four holes (genus 0)"
    used = np.zeros(mesh.n_vertices, dtype=bool)
    used[mesh.face_vertices] = True
    assert used.all(), "no loose vertices"


def test_outward_normals(stored):
    mesh, lm = stored
    v, tri = mesh.vertices, mesh.triangles()
    a, b, c = v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]]
    volume = np.sum(np.einsum("ij,ij->i", a, np.cross(b, c))) / 6
    assert volume > 1000, "the faces wind counter-clockwise seen from outside (cm^3)"
    n = generic_head.vertex_normals(v, tri)
    assert n[lm["nose_tip"], 1] < -0.8, "the nose looks toward -Y"
    assert n[lm["head_top"], 2] > 0.8


@pytest.mark.parametrize("opening", ["eye_l", "eye_r", "mouth"])
def test_concentric_quad_loops_around_eyes_and_mouth(faces, openings, opening):
    assert concentric_quad_rings(faces, openings[opening]) >= 3


def test_mouth_can_open(stored, openings):
    """The lips' inner edges are separate vertices: the mouth opening has an upper and a
    lower side all the way between the corners."""
    mesh, lm = stored
    v = mesh.vertices[openings["mouth"]]
    width = np.ptp(v[:, 0])
    assert width > 0.6 * FARKAS_CM["ch_ch"]
    middle = np.abs(v[:, 0]) < width / 4
    assert np.sum(v[middle, 2] > np.median(v[:, 2])) >= 2 and np.sum(v[middle, 2] < np.median(v[:, 2])) >= 2


def test_nostrils_are_blind_cavities_under_the_nose(head):
    """Each nostril: rings on the nose's underside, on its own side, between the subnasale and
    the tip, narrowing as they go up into the nose (the last ring is closed by a fan: the skin
    stays closed there, see the manifold test)."""
    v, lm = head.mesh.vertices, head.landmarks
    nostrils = {k: loops for k, loops in head.nostrils.items() if k.startswith("nostril")}  # ears too
    assert sorted(nostrils) == ["nostril_l", "nostril_r"]
    tip, sn = v[lm["nose_tip"]], v[lm["subnasale"]]
    for name, loops in nostrils.items():
        assert len(loops) >= 2
        rings = [v[loop] for loop in loops]
        first = rings[0].mean(0)
        assert np.sign(first[0]) == (1 if name.endswith("_l") else -1), "the person's left is +X"
        assert tip[1] < first[1] < sn[1] + 0.3 and first[2] < tip[2]
        widths = [np.ptp(r[:, 1]) for r in rings]
        assert 0.4 < widths[0] < 1.5, "about a centimetre long (cm)"
        assert all(b < a for a, b in zip(widths, widths[1:])), "the rings narrow"
        assert rings[-1].mean(0)[2] > first[2] + 0.1, "and go up into the nose"


def test_uv_map_clean_and_face_gets_most_of_it(whole, stored, faces, openings):
    # the whole map, parts included: clean and without overlaps
    full = whole[0]
    assert full.has_full_uvs and full.uvs.min() >= 0 and full.uvs.max() <= 1
    assert uv_overlap_pixels(full.triangle_uvs(), 1024) == 0, "overlapping UV faces"
    mesh, lm = stored
    assert mesh.has_full_uvs
    assert mesh.uvs.min() >= 0 and mesh.uvs.max() <= 1
    o = mesh.face_offsets
    uv_faces = [mesh.face_uvs[o[f]:o[f + 1]].tolist() for f in range(mesh.n_faces)]
    areas = polygon_areas_2d(mesh.uvs, uv_faces)
    assert np.all(areas > 0), f"{np.sum(areas <= 0)} UV faces flipped or degenerate"
    tri_uv = mesh.triangle_uvs()
    assert uv_overlap_pixels(tri_uv, 1024) == 0, "overlapping UV faces"
    assert uv_overlap_pixels(np.concatenate([tri_uv, tri_uv[:20] + 0.002]), 1024) > 0, "the check sees overlaps"
    # The face's island: UV faces connected (through shared UV corners) to the eyes' faces.
    corner_to_faces = {}
    for f, uvf in enumerate(uv_faces):
        for t in uvf:
            corner_to_faces.setdefault(t, []).append(f)
    eye_vertex = openings["eye_l"][0]
    start = next(f for f, poly in enumerate(faces) if eye_vertex in poly)
    island, todo = {start}, [start]
    while todo:
        f = todo.pop()
        for t in uv_faces[f]:
            for g in corner_to_faces[t]:
                if g not in island:
                    island.add(g)
                    todo.append(g)
    island_faces = [faces[f] for f in island]
    for name in ("nose_tip", "chin", "mouth_corner_l", "eye_outer_r", "forehead_centre"):
        assert any(lm[name] in poly for poly in island_faces), f"{name} is not on the face's island"
    face_area = areas[list(island)].sum()
    assert face_area >= 0.5, f"the face has {face_area:.2f} of the UV square"
    assert face_area >= 0.5 * areas.sum()


def test_proportions_follow_farkas(stored):
    mesh, lm = stored
    v = mesh.vertices
    d = lambda a, b: float(np.linalg.norm(v[lm[a]] - v[lm[b]]))
    assert d("eye_outer_l", "eye_outer_r") == pytest.approx(FARKAS_CM["ex_ex"], abs=0.4)
    assert d("eye_inner_l", "eye_inner_r") == pytest.approx(FARKAS_CM["en_en"], abs=0.4)
    assert d("mouth_corner_l", "mouth_corner_r") == pytest.approx(FARKAS_CM["ch_ch"], abs=0.4)
    assert d("nasion", "subnasale") == pytest.approx(FARKAS_CM["n_sn"], abs=0.5)
    assert np.ptp(v[:, 2][v[:, 2] > v[lm["menton"], 2]]) == pytest.approx(FARKAS_CM["v_gn"], abs=0.8)
    # Left is the person's left, +X; the nose is the most forward point of the face.
    assert v[lm["eye_outer_l"], 0] > 0 > v[lm["eye_outer_r"], 0]
    assert v[lm["nose_tip"], 1] == pytest.approx(v[:, 1].min(), abs=0.05)
    # Ears stand out from the side of the head.
    for side in (1, -1):
        ear = v[lm[f"ear_back_{'l' if side > 0 else 'r'}"]]
        head_side = v[(np.abs(v[:, 2] - ear[2]) < 0.3) & (np.abs(v[:, 1] - ear[1] - 3) < 0.5)]
        assert abs(ear[0]) > np.abs(head_side[:, 0]).max() + 0.8


def test_ibug68_binding_is_complete(stored):
    mesh, _ = stored
    ibug = load_ibug68()
    assert sorted(ibug) == [f"ibug_{k:02d}" for k in range(1, 69)]
    assert len(set(ibug.values())) == 68
    v = mesh.vertices
    assert v[ibug["ibug_01"], 0] < 0 < v[ibug["ibug_17"], 0], "300-W point 1 on the person's right"


def _read_ict(folder):
    mesh = read_obj(folder / "generic_neutral_mesh.obj")
    vertices = ict_to_blender(mesh.vertices)
    tri = mesh.triangles()
    face_tri = tri[np.all(tri <= 9408, axis=1)]          # the face area, vertices 0-9408 (SOURCE.md)
    landmarks = json.loads((folder / "vertex_indices.json").read_text())["idx_to_landmark_verts"]
    return vertices, face_tri, np.asarray(landmarks)


def test_plausible_human_head_against_ict(stored, shared_data):
    """Deformed by the project's RBF onto the ICT head's 68 landmarks (after a similarity
    alignment), the head's face lies within 3 mm (median) of the ICT face surface."""
    from core.rbf import deform

    mesh, lm = stored
    ict_v, ict_tri, ict_lm = _read_ict(shared_data("ict_facekit"))
    ibug = load_ibug68()
    src = mesh.vertices[[ibug[f"ibug_{k:02d}"] for k in range(1, 69)]]
    dst = ict_v[ict_lm]
    s, R, t = similarity(src, dst)
    aligned = mesh.vertices @ (s * R).T + t
    centres = src @ (s * R).T + t
    warped = deform(aligned, centres, dst)
    assert np.allclose(warped[[ibug[f"ibug_{k:02d}"] for k in range(1, 69)]], dst, atol=1e-3)
    face = np.zeros(mesh.n_vertices, dtype=bool)
    o, fv = mesh.face_offsets, mesh.face_vertices
    region = generic_head.face_region_faces(mesh)
    for f in np.nonzero(region)[0]:
        face[fv[o[f]:o[f + 1]]] = True
    assert face.sum() > 0.25 * mesh.n_vertices
    dist = surface_distance(warped[face], ict_v, ict_tri)
    # measured (cm): median 0.0914 after the RBF, 90th percentile 0.249, aligned only 0.1445;
    # the medians at 1.5x that, the 90th percentile at issue 4's 3 mm (tighter than 1.5x)
    assert np.median(dist) <= 0.137, f"median {np.median(dist) * 10:.2f} mm"
    # The median alone does not rule out a bumpy ellipsoid: 68 landmarks and the RBF
    # bring one to about 1.1 mm median (``python -m bench generic_head``). What does: most
    # of the face within 3 mm after the RBF (the ellipsoid: 78 %, 90th percentile 4.2 mm),
    # and the head close to a real face before any warp, aligned only (the ellipsoid: 5.7 mm).
    assert np.percentile(dist, 90) <= 0.3, f"90th percentile {np.percentile(dist, 90) * 10:.2f} mm"
    rigid = surface_distance(aligned[face], ict_v, ict_tri)
    assert np.median(rigid) <= 0.217, f"aligned only: median {np.median(rigid) * 10:.2f} mm"
    assert np.median(rigid) > np.median(dist), "the RBF brings it closer"
