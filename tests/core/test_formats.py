"""core.formats: the JSON files of FORMATS.md, read, validated and written."""
import copy
import json
import warnings

import numpy as np
import pytest

from core.camera import Camera, look_at
from core.errors import InputError
from core.formats import (CamerasFile, FormatWarning, cameras_to_json, load_json, parse_cameras,
                          parse_features, parse_landmarks, parse_points, parse_targets, points_to_json,
                          proper_rotation, read_cameras, read_features, read_landmarks, read_points,
                          read_targets)

POINTS = {
    "photos": [
        {"image": "front.jpg", "width": 1500, "height": 2000, "focal_mm": 50.0, "sensor_width_mm": 36.0,
         "points": {"nose_tip": [751.2, 1012.5], "mouth_corner_l": [880.0, 1302.0]}},
        {"image": "side.jpg", "width": 2000, "height": 1500, "focal_px": 3000.0,
         "principal_point": [990.0, 760.0], "points": {"nose_tip": [400.0, 700.0]}},
    ],
    "initial": ["nose_tip", "mouth_corner_l"],
}

CAMERAS = {
    "photos": [{"image": "front.jpg", "width": 1500, "height": 2000, "focal_px": 2400.0,
                "principal_point": [750.0, 1000.0], "R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
                "t": [0.0, 0.0, 50.0], "rms_px": 0.84}],
    "points3d": {"nose_tip": [0.1, -9.6, 1.2]},
}


def error_of(function, data, *args):
    with pytest.raises(InputError) as caught:
        function(data, *args)
    return str(caught.value)


def test_points_example_from_formats_md(tmp_path):
    path = tmp_path / "points.json"
    path.write_text(json.dumps(POINTS))
    points = read_points(path)
    front, side = points.photos
    assert front.focal_px == pytest.approx(50.0 / 36.0 * 1500)      # focal_mm over the sensor's x extent
    np.testing.assert_array_equal(front.principal_point, [750.0, 1000.0])   # default: image centre
    assert side.focal_px == 3000.0 and side.principal_point.tolist() == [990.0, 760.0]
    assert points.initial == ["nose_tip", "mouth_corner_l"]
    assert points.base_dir == tmp_path and points.image_path(front) == tmp_path / "front.jpg"
    assert points.feature_names() == ["nose_tip", "mouth_corner_l"]
    again = parse_points(points_to_json(points))
    for a, b in zip(again.photos, points.photos):
        assert (a.image, a.width, a.height, a.focal_px) == (b.image, b.width, b.height, b.focal_px)
        np.testing.assert_array_equal(a.principal_point, b.principal_point)
        assert {k: v.tolist() for k, v in a.points.items()} == {k: v.tolist() for k, v in b.points.items()}
    assert again.initial == points.initial


def mutate(data, path, value=None, delete=False):
    data = copy.deepcopy(data)
    node = data
    for key in path[:-1]:
        node = node[key]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return data


@pytest.mark.parametrize("path, value, delete, message", [
    (["photos", 1, "points", "nose_tip"], [12.0], False,
     "points.json: photos[1].points.nose_tip: expected [x, y] of two finite numbers, got [12.0]"),
    (["photos", 0, "points", "nose_tip"], [1.0, float("nan")], False,
     "photos[0].points.nose_tip: expected [x, y] of two finite numbers, got [1.0, NaN]"),
    (["photos", 0, "width"], True, False, "photos[0].width: expected a whole number of pixels"),
    (["photos", 0, "width"], -5, False, "photos[0].width: expected a whole number of pixels"),
    (["photos", 0, "height"], 10**12, False, "photos[0].height: expected a whole number of pixels"),
    (["photos", 0, "height"], 12.5, False, "photos[0].height: expected a whole number of pixels"),
    (["photos", 0, "width"], None, True, "photos[0].width: missing: expected the photo's width in pixels"),
    (["photos", 0, "image"], 3, False, "photos[0].image: expected the image's path"),
    (["photos", 1, "focal_px"], 0, False, "photos[1].focal_px: expected a positive focal length"),
    (["photos", 0, "sensor_width_mm"], None, True, "photos[0].sensor_width_mm: missing: focal_mm needs"),
    (["photos", 1, "principal_point"], [1, 2, 3], False, "photos[1].principal_point: expected [cx, cy]"),
    (["photos", 0, "points"], [], False, "photos[0].points: expected an object"),
    (["photos"], [], False, "photos: expected a non-empty list"),
    (["photos"], None, True, "photos: missing"),
    (["initial"], "nose_tip", False, "initial: expected a list"),
])
def test_points_rejections_name_file_path_and_expectation(path, value, delete, message):
    assert message in error_of(parse_points, mutate(POINTS, path, value, delete), "points.json")


@pytest.mark.parametrize("second", ["front.jpg", "./front.jpg", "sub/../front.jpg"])
def test_one_image_under_two_photos_is_refused(second):
    # A copy-paste slip that would fit the second camera to the first photo's pixels.
    message = error_of(parse_points, mutate(POINTS, ["photos", 1, "image"], second), "points.json")
    assert message.startswith("points.json: photos[1].image: ") and "photos[0]'s image too" in message
    assert parse_points(mutate(POINTS, ["photos", 1, "image"], "other/front.jpg"), "points.json")


def test_initial_features_not_placed_yet_only_warn():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        points = parse_points(mutate(POINTS, ["initial"], ["nose_tip", "chin", "nose_tip"]), "points.json")
    assert points.initial == ["nose_tip", "chin"]
    assert [str(w.message) for w in caught] == ['points.json: initial[1]: "chin" is in no photo\'s points',
                                                'points.json: initial[2]: "nose_tip" is listed twice']


def test_unknown_keys_warn_and_are_kept_out():
    data = mutate(POINTS, ["photos", 0, "exif"], {"Make": "x"})
    data["version"] = 2
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        points = parse_points(data, "points.json")
    texts = sorted(str(w.message) for w in caught if issubclass(w.category, FormatWarning))
    assert texts == ["points.json: photos[0].exif: unknown key ignored", "points.json: version: unknown key ignored"]
    assert sorted(points.warnings) == texts


def test_messages_stay_on_one_line_whatever_the_names():
    for name in ("a\nb", "a\u2028b", "x\x85", "tab\there"):
        message = error_of(parse_landmarks, {name: "x"}, "landmarks.json")
        assert len(message.splitlines()) == 1 and message.startswith("landmarks.json: ")


def test_strict_json_decoding(tmp_path):
    cases = {
        "dup.json": ('{"photos": [], "photos": []}', 'dup.json: the key "photos" appears twice'),
        "dup2.json": ('{"photos": [{"points": {"a": [1, 2], "b": [3, 4], "a": [5, 6]}}]}',
                      'dup2.json: photos[0].points: the key "a" appears twice'),
        "nan.json": ('{"a": [NaN, 1]}', "NaN is not a number JSON allows"),
        "syntax.json": ('{"a": [1, 2}', "not valid JSON"),
        "bytes.json": (b"\xff\xfe\x00{", "not UTF-8"),
    }
    for name, (content, message) in cases.items():
        path = tmp_path / name
        path.write_bytes(content if isinstance(content, bytes) else content.encode())
        with pytest.raises(InputError) as caught:
            load_json(path)
        assert str(caught.value).startswith(str(path)) and message in str(caught.value)
    path = tmp_path / "bom.json"
    path.write_bytes(b"\xef\xbb\xbf" + b'{"a": 1}')
    assert load_json(path) == {"a": 1}


def test_landmarks(tmp_path):
    path = tmp_path / "landmarks.json"
    path.write_text('{"nose_tip": 4512, "mouth_corner_l": 1290}')
    assert read_landmarks(path, n_vertices=5000) == {"nose_tip": 4512, "mouth_corner_l": 1290}
    message = error_of(parse_landmarks, {"nose_tip": 4512}, "landmarks.json", 4000)
    assert message == "landmarks.json: nose_tip: vertex index 4512 outside 0..3999 (the mesh has 4000 vertices)"
    assert "each feature needs its own vertex" in error_of(parse_landmarks, {"a": 1, "b": 1}, "l.json")
    for bad in (-1, 1.0, True, "3", None, [1]):
        assert "expected a 0-based vertex index" in error_of(parse_landmarks, {"a": bad}, "l.json")
    assert "at least one feature" in error_of(parse_landmarks, {}, "l.json")
    assert "at the top level" in error_of(parse_landmarks, [1, 2], "l.json")


def test_cameras_read_and_write(tmp_path):
    path = tmp_path / "cameras.json"
    path.write_text(json.dumps(CAMERAS))
    cams = read_cameras(path)
    cam = cams.cameras[0]
    assert isinstance(cam, Camera) and cam.image == "front.jpg" and cam.focal_px == 2400.0
    assert cams.rms_px == [0.84] and cams.points3d["nose_tip"].tolist() == [0.1, -9.6, 1.2]
    R, t = look_at([3.0, -40.0, 5.0], [0.0, 0.0, 0.0])
    out = CamerasFile([Camera(R, t, 2000.0, [700.0, 1010.0], 1400, 2000, image="a.jpg"), cam],
                      [None, 0.5], {"chin": np.array([0.0, -1.0, -8.0])})
    text = json.dumps(cameras_to_json(out), allow_nan=False)
    back = parse_cameras(json.loads(text))
    np.testing.assert_allclose(back.cameras[0].R, R, atol=1e-12)
    np.testing.assert_allclose(back.cameras[0].t, t)
    assert back.rms_px == [None, 0.5] and back.points3d["chin"].tolist() == [0.0, -1.0, -8.0]
    # cameras.json names each camera's photo (texturing needs it): the writer insists.
    out.cameras[0].image = None
    with pytest.raises(ValueError, match="image path"):
        cameras_to_json(out)
    assert np.linalg.det(back.cameras[0].R) == pytest.approx(1.0)


def test_cameras_rejections():
    reflected = mutate(CAMERAS, ["photos", 0, "R"], [[1, 0, 0], [0, 1, 0], [0, 0, -1]])
    assert "photos[0].R: expected a proper rotation" in error_of(parse_cameras, reflected, "cameras.json")
    sheared = mutate(CAMERAS, ["photos", 0, "R"], [[1, 0.1, 0], [0, 1, 0], [0, 0, 1]])
    assert "photos[0].R: expected a proper rotation" in error_of(parse_cameras, sheared, "cameras.json")
    short_row = mutate(CAMERAS, ["photos", 0, "R", 2], [0, 1])
    assert "photos[0].R[2]: expected a row of three" in error_of(parse_cameras, short_row, "cameras.json")
    assert "photos[0].t: expected [tx, ty, tz]" in error_of(
        parse_cameras, mutate(CAMERAS, ["photos", 0, "t"], [0, 0, float("inf")]), "cameras.json")
    assert "photos[0].rms_px: expected a non-negative" in error_of(
        parse_cameras, mutate(CAMERAS, ["photos", 0, "rms_px"], -1), "cameras.json")
    assert "photos[0].focal_px: missing" in error_of(
        parse_cameras, mutate(CAMERAS, ["photos", 0, "focal_px"], None, True), "cameras.json")
    assert "points3d.nose_tip: expected [x, y, z]" in error_of(
        parse_cameras, mutate(CAMERAS, ["points3d", "nose_tip"], [1, 2]), "cameras.json")


def test_hand_written_rotation_is_snapped_to_the_nearest_rotation():
    c, s = 0.7071, 0.7071            # 4 decimals, as people type them
    data = mutate(CAMERAS, ["photos", 0, "R"], [[c, 0, s], [0, 1, 0], [-s, 0, c]])
    R = parse_cameras(data).cameras[0].R
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert proper_rotation(np.diag([1.0, 1.0, -1.0])) is None


def test_writer_refuses_what_the_format_forbids():
    bad = CamerasFile([Camera(np.diag([1.0, 1.0, -1.0]), [0, 0, 5], 100.0, [5, 5], 10, 10, image="x")], [None], {})
    with pytest.raises(ValueError, match="proper rotation"):
        cameras_to_json(bad)
    nan = CamerasFile([Camera(np.eye(3), [0, 0, np.nan], 100.0, [5, 5], 10, 10, image="x")], [None], {})
    with pytest.raises(ValueError, match="finite"):
        cameras_to_json(nan)


def test_targets_plain_or_cameras(tmp_path):
    plain = tmp_path / "T.json"
    plain.write_text('{"nose_tip": [1, 2, 3], "chin": [0, -1, -8]}')
    assert {k: v.tolist() for k, v in read_targets(plain).items()} == {"nose_tip": [1, 2, 3], "chin": [0, -1, -8]}
    cams = tmp_path / "cameras.json"
    cams.write_text(json.dumps(CAMERAS))
    assert read_targets(cams)["nose_tip"].tolist() == [0.1, -9.6, 1.2]
    assert "T.json: chin: expected [x, y, z]" in error_of(parse_targets, {"chin": [0, 1]}, "T.json")
    assert "at least one feature" in error_of(parse_targets, {}, "T.json")
    assert "T.json: points3d: expected at least one" in error_of(parse_targets, {"points3d": {}}, "T.json")


FEATURES = {"features": [
    {"name": "eye_outer_l", "description": "outer corner of the left eye, where the lids meet",
     "side": "left", "initial": True, "ibug68": 46, "mediapipe468": 263,
     "curve": "eye_l_upper_lid", "curve_order": 0},
    {"name": "nose_tip", "side": "centre", "ibug68": 31},
]}


def test_features(tmp_path):
    path = tmp_path / "features.json"
    path.write_text(json.dumps(FEATURES))
    features = read_features(path)
    assert features[0] == FEATURES["features"][0]
    assert features[1]["initial"] is False and features[1]["mediapipe468"] is None and features[1]["curve"] is None
    cases = [
        (["features", 1, "name"], "eye_outer_l", 'features[1].name: "eye_outer_l" is already features[0]'),
        (["features", 1, "name"], "Nose Tip", "features[1].name: expected a name of lower-case"),
        (["features", 1, "side"], "middle", 'features[1].side: expected "left", "right" or "centre"'),
        (["features", 1, "initial"], 1, "features[1].initial: expected true or false"),
        (["features", 1, "ibug68"], 46, "features[1].ibug68: 46 is already features[0]'s"),
        (["features", 1, "ibug68"], 0, "features[1].ibug68: expected an integer 1..68 or null"),
        (["features", 1, "mediapipe468"], 468, "features[1].mediapipe468: expected an integer 0..467"),
        (["features", 1, "curve_order"], 2, "features[1].curve: missing: curve_order needs a curve"),
        (["features", 0, "curve_order"], None, "features[0].curve_order: expected the place along the curve"),
    ]
    for path_, value, message in cases:
        assert message in error_of(parse_features, mutate(FEATURES, path_, value), "features.json")
