"""Property-based fuzzing of the readers (issue 3): thousands of structural mutations of valid
points.json, landmarks.json, cameras.json and OBJ files (dropped, retyped, duplicated and renamed
keys, NaN, infinities, negative or huge sizes, bad indices, truncated lines, random bytes). Each
must end in a clean ``InputError`` or a valid result; never another exception, never a hang.

Deterministic (``derandomize=True``) so that CI sees the same cases every run; 4,200
examples in all (800 points + 500 landmarks + 800 cameras + 300 targets + 300 features JSON,
1,200 OBJ, 300 random byte strings), about 20 s of CPU.
"""
import copy
import json
import math
import pathlib
import random
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core.errors import InputError
from core.formats import loads_json, parse_cameras, parse_features, parse_landmarks, parse_points, parse_targets
from core.obj import parse_obj

REPO = pathlib.Path(__file__).resolve().parents[2]
# Unknown keys warn by design; thousands of them would only flood the summary.
pytestmark = pytest.mark.filterwarnings("ignore::core.formats.FormatWarning")

# derandomised, no example database: the profile tests/core/conftest.py loads
FUZZ = settings(max_examples=800, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

POINTS = {
    "photos": [
        {"image": "front.jpg", "width": 1500, "height": 2000, "focal_mm": 50.0, "sensor_width_mm": 36.0,
         "points": {"nose_tip": [751.2, 1012.5], "mouth_corner_l": [880.0, 1302.0], "chin": [750.0, 1700.0]}},
        {"image": "left.jpg", "width": 2000, "height": 1500, "focal_px": 2600.0, "principal_point": [1000, 750],
         "points": {"nose_tip": [400.0, 700.0], "chin": [420.0, 1200.0]}},
    ],
    "initial": ["nose_tip", "chin"],
}
LANDMARKS = {"nose_tip": 4, "mouth_corner_l": 1, "chin": 7, "eye_outer_l": 2, "eye_outer_r": 0}
CAMERAS = {
    "photos": [{"image": "front.jpg", "width": 1500, "height": 2000, "focal_px": 2400.0,
                "principal_point": [750.0, 1000.0], "R": [[1, 0, 0], [0, 0.6, -0.8], [0, 0.8, 0.6]],
                "t": [0.0, 0.0, 50.0], "rms_px": 0.84},
               {"image": "side.jpg", "width": 1000, "height": 1000, "focal_px": 1200.0,
                "R": [[0, 0, 1], [0, 1, 0], [-1, 0, 0]], "t": [0.5, 0.0, 40.0], "rms_px": None}],
    "points3d": {"nose_tip": [0.1, -9.6, 1.2], "chin": [0.0, -8.0, -7.5]},
}
OBJ = """# a small textured mesh
mtllib m.mtl
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
v 0.5 0.5 1
vt 0 0
vt 1 0
vt 1 1
vt 0 1
vn 0 0 1
usemtl skin
f 1/1/1 2/2/1 3/3/1 4/4/1
f 1/1 2/2 5/3
f -4//1 -3//1 -1//1
g back
f 3 4 5
"""

# Values that often break readers: wrong types, bools, NaN/inf, negative, zero, huge, nested.
NASTY = st.one_of(
    st.none(), st.booleans(),
    st.integers(min_value=-10**30, max_value=10**30),
    st.sampled_from([0, -1, 1, 2**31, 2**63, 10**400, -0.0, 1e308, 1e-320]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4),
    st.lists(st.integers(min_value=-5, max_value=10**6), max_size=4),
    st.dictionaries(st.text(max_size=5), st.integers(), max_size=3),
    st.just([[1, 0, 0], [0, 1, 0]]), st.just([[[]]]),
)


def paths(node, prefix=()):
    """Every path into a JSON tree (the root included)."""
    yield prefix
    if isinstance(node, dict):
        for key, value in node.items():
            yield from paths(value, prefix + (key,))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield from paths(value, prefix + (i,))


def get(node, path):
    for key in path:
        node = node[key]
    return node


@st.composite
def mutated_json(draw, valid):
    """A valid document after 1-4 structural mutations, as JSON text (NaN allowed), sometimes
    then damaged as text (truncated, a byte flipped, a key duplicated)."""
    doc = copy.deepcopy(valid)
    for _ in range(draw(st.integers(1, 4))):
        all_paths = list(paths(doc))
        path = draw(st.sampled_from(all_paths))
        op = draw(st.sampled_from(["replace", "delete", "rename", "wrap", "duplicate", "empty"]))
        if not path:
            if op == "replace":
                doc = copy.deepcopy(draw(NASTY))
            elif op == "wrap":
                doc = [doc]
            continue
        parent, key = get(doc, path[:-1]), path[-1]
        if op == "replace":
            parent[key] = copy.deepcopy(draw(NASTY))
        elif op == "delete":
            del parent[key]
        elif op == "rename" and isinstance(parent, dict):
            parent[draw(st.text(max_size=6))] = parent.pop(key)
        elif op == "wrap":
            parent[key] = [parent[key]]
        elif op == "duplicate" and isinstance(parent, list):
            parent.append(copy.deepcopy(parent[key]))
        elif op == "duplicate" and isinstance(parent, dict):
            parent[f"{key}_copy"] = copy.deepcopy(parent[key])
        elif op == "empty":
            parent[key] = type(parent[key])() if isinstance(parent[key], (list, dict, str)) else None
    text = json.dumps(doc, allow_nan=True)
    damage = draw(st.sampled_from(["none", "none", "truncate", "byte", "dupkey"]))
    if damage == "truncate" and text:
        text = text[: draw(st.integers(0, len(text) - 1))]
    elif damage == "byte" and text:
        i = draw(st.integers(0, len(text) - 1))
        text = text[:i] + draw(st.sampled_from(["\x00", "{", "]", ",", '"', "\\", "\udcff", "é"])) + text[i + 1:]
    elif damage == "dupkey" and text.startswith("{") and len(text) > 2:
        first = text[1:].split(",")[0].strip("}")
        text = "{" + first + ", " + text[1:]
    return text.encode("utf-8", errors="surrogateescape")


def parses_cleanly(function, data, *args):
    """Run the reader; InputError is fine, anything else fails the test. Returns the result or None."""
    try:
        value = loads_json(data, "fuzz.json")
        return function(value, "fuzz.json", *args)
    except InputError as error:
        message = str(error)
        assert message.startswith("fuzz.json: ") and len(message.splitlines()) == 1
        return None


def finite(array):
    return bool(np.all(np.isfinite(np.asarray(array, dtype=np.float64))))


@FUZZ
@given(mutated_json(POINTS))
def test_points_reader(data):
    result = parses_cleanly(parse_points, data)
    if result is not None:
        assert result.photos
        for photo in result.photos:
            assert isinstance(photo.width, int) and photo.width >= 1 and isinstance(photo.height, int)
            assert photo.focal_px is None or (math.isfinite(photo.focal_px) and photo.focal_px > 0)
            assert finite(photo.principal_point) and photo.principal_point.shape == (2,)
            assert all(finite(xy) and xy.shape == (2,) for xy in photo.points.values())
        assert result.initial is None or (len(set(result.initial)) == len(result.initial)
                                          and all(isinstance(n, str) and n.strip() for n in result.initial))


@settings(FUZZ, max_examples=500)
@given(mutated_json(LANDMARKS), st.sampled_from([None, 5, 8, 100]))
def test_landmarks_reader(data, n_vertices):
    result = parses_cleanly(parse_landmarks, data, n_vertices)
    if result is not None:
        assert result and all(type(i) is int and i >= 0 for i in result.values())
        assert len(set(result.values())) == len(result)
        assert n_vertices is None or max(result.values()) < n_vertices


@FUZZ
@given(mutated_json(CAMERAS))
def test_cameras_reader(data):
    result = parses_cleanly(parse_cameras, data)
    if result is not None:
        assert len(result.cameras) == len(result.rms_px) >= 1
        for cam in result.cameras:
            np.testing.assert_allclose(cam.R @ cam.R.T, np.eye(3), atol=1e-9)
            assert np.linalg.det(cam.R) > 0 and finite(cam.t) and cam.focal_px > 0
        assert all(finite(p) and p.shape == (3,) for p in result.points3d.values())


@settings(FUZZ, max_examples=300)
@given(mutated_json(CAMERAS["points3d"]))
def test_targets_reader(data):
    result = parses_cleanly(parse_targets, data)
    if result is not None:
        assert result and all(finite(p) and p.shape == (3,) for p in result.values())


FEATURES = {"features": [
    {"name": "eye_outer_l", "description": "outer corner of the left eye", "side": "left", "initial": True,
     "ibug68": 46, "mediapipe468": 263, "curve": "eye_l_upper_lid", "curve_order": 0},
    {"name": "nose_tip", "side": "centre", "initial": True, "ibug68": 31, "mediapipe468": 1},
    {"name": "lid_l_1", "side": "left", "curve": "eye_l_upper_lid", "curve_order": 1},
]}


@settings(FUZZ, max_examples=300)
@given(mutated_json(FEATURES))
def test_features_reader(data):
    result = parses_cleanly(parse_features, data)
    if result is not None:
        names = [f["name"] for f in result]
        assert result and len(set(names)) == len(names)
        for f in result:
            assert f["side"] in (None, "left", "right", "centre") and isinstance(f["initial"], bool)
            assert f["ibug68"] is None or 1 <= f["ibug68"] <= 68
        slots = [(f["curve"], f["curve_order"]) for f in result if f["curve"] is not None]
        assert len(set(slots)) == len(slots)


TOKENS = ["0", "-1", "-99", "4000", "99999999999999999999999", "nan", "inf", "-inf", "1e999", "x", "",
          "1/", "/1", "1//", "1/2/3/4", "//", "1.5", "+2", "\x00", "\\", "#", "v", "f", "vt", "٣"]


@st.composite
def mutated_obj(draw):
    lines = OBJ.split("\n")
    for _ in range(draw(st.integers(1, 5))):
        i = draw(st.integers(0, len(lines) - 1))
        op = draw(st.sampled_from(["token", "delete", "duplicate", "truncate", "keyword", "insert", "bytes"]))
        if op == "token":
            parts = lines[i].split(" ")
            parts[draw(st.integers(0, len(parts) - 1))] = draw(st.sampled_from(TOKENS) | st.text(max_size=4))
            lines[i] = " ".join(parts)
        elif op == "delete":
            del lines[i]
            if not lines:
                lines = [""]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "truncate":
            lines[i] = lines[i][: draw(st.integers(0, max(0, len(lines[i]) - 1)))]
        elif op == "keyword":
            rest = lines[i].split(" ", 1)[1:] or [""]
            lines[i] = draw(st.sampled_from(["v", "vt", "f", "usemtl", "vn", "l", "mtllib", "#"])) + " " + rest[0]
        elif op == "insert":
            lines.insert(i, draw(st.sampled_from(["f 1 2", "f 1 2 3 4 5 6", "v 1 2", "vt", "f", "v 1 2 3 4 5 6 7",
                                                  "usemtl", "f 1/1 2/2 3", "\\", "f -1 -2 -3"])))
        elif op == "bytes":
            lines[i] = lines[i] + draw(st.binary(max_size=6)).decode("latin-1")
    text = "\n".join(lines)
    ending = draw(st.sampled_from(["\n", "\r\n", "\r"]))
    return text.replace("\n", ending).encode("utf-8", errors="surrogateescape")


@settings(FUZZ, max_examples=1200)
@given(mutated_obj())
def test_obj_reader(data):
    try:
        mesh = parse_obj(data, "fuzz.obj")
    except InputError as error:
        assert str(error).startswith("fuzz.obj: ") and len(str(error).splitlines()) == 1
        return
    n = mesh.n_vertices
    assert n >= 1 and mesh.vertices.shape == (n, 3) and finite(mesh.vertices)
    assert mesh.face_offsets[0] == 0 and np.all(np.diff(mesh.face_offsets) >= 3)
    assert len(mesh.face_vertices) == mesh.face_offsets[-1]
    assert mesh.face_vertices.size == 0 or (mesh.face_vertices.min() >= 0 and mesh.face_vertices.max() < n)
    if mesh.face_uvs is not None:
        assert mesh.face_uvs.max() < len(mesh.uvs) and mesh.face_uvs.min() >= -1
    tris = mesh.triangles()
    assert tris.size == 0 or tris.max() < n


@settings(max_examples=300)
@given(st.binary(max_size=200))
def test_random_bytes(data):
    for function in (parse_points, parse_landmarks, parse_cameras, parse_targets, parse_features):
        parses_cleanly(function, data)
    try:
        parse_obj(data, "fuzz.obj")
    except InputError:
        pass


def test_a_few_mutations_through_the_real_command_line(tmp_path):
    """Mutated inputs through ``python -m core deform``: exit 0 or exit 2 with one stderr line."""
    rng = random.Random(20261213)
    mesh = "".join(f"v {x} {y} {z}\n" for x, y, z in [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 1),
                                                      (0.5, 0.2, 0.1), (0.3, 0.9, 0.4), (0.8, 0.1, 0.7)])
    mesh += "f 1 2 3\nf 1 2 4\nf 5 6 7 8\n"
    landmarks = {"a": 0, "b": 1, "c": 2, "d": 3, "e": 4}
    targets = {"a": [0, 0, 0.1], "b": [1.1, 0, 0], "c": [0, 1, 0], "d": [0, 0.1, 1], "e": [1, 1, 1.2]}
    outcomes = []
    for k in range(6):
        files = {"M.obj": mesh, "L.json": json.dumps(landmarks), "T.json": json.dumps(targets)}
        name = rng.choice(sorted(files))
        text = files[name]
        i = rng.randrange(len(text))
        files[name] = text[:i] + rng.choice(["", "9", "-", "x", "]", "NaN", "\n", "1e999"]) + text[i + 1:]
        folder = tmp_path / str(k)
        folder.mkdir()
        for fname, content in files.items():
            (folder / fname).write_text(content)
        result = subprocess.run([sys.executable, "-m", "core", "deform", "--mesh", folder / "M.obj",
                                 "--landmarks", folder / "L.json", "--targets", folder / "T.json",
                                 "--out", folder / "D.obj"], cwd=REPO, capture_output=True, text=True, timeout=60)
        assert "Traceback" not in result.stderr, result.stderr
        assert result.returncode in (0, 2), result.stderr
        if result.returncode == 2:
            assert len(result.stderr.strip().splitlines()) == 1, result.stderr
            assert not (folder / "D.obj").exists()
        outcomes.append(result.returncode)
    assert 2 in outcomes   # the mutations do reach the readers' checks
