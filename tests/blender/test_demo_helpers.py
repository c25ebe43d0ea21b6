"""The demo's own helpers (scripts/demo_*.py): the subject's variation, the camera rig and its
Blender cameras, the error measures and the drawing. The full demo is not run here (``make demo``)."""
import pathlib
import sys

import numpy as np
import pytest

from blender_session import REPO

sys.path.insert(0, str(REPO / "scripts"))

import demo_draw  # noqa: E402
import demo_geometry as geo  # noqa: E402


def _random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    return q if np.linalg.det(q) > 0 else -q


def _ellipsoid_head(n=4000, seed=0):
    """A head-sized ellipsoid in metres (Blender axes), with made-up face anchors."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    vertices = d * np.array([0.075, 0.1, 0.12])
    anchors = {"eye_r": np.array([-0.032, -0.085, 0.03]), "eye_l": np.array([0.032, -0.085, 0.03]),
               "mouth": np.array([0.0, -0.09, -0.04]), "nose_tip": np.array([0.0, -0.105, -0.005])}
    return vertices, anchors


def test_similarity_transform_recovers_a_known_similarity():
    rng = np.random.default_rng(1)
    src = rng.normal(size=(30, 3))
    R = _random_rotation(rng)
    dst = 1.7 * src @ R.T + np.array([0.3, -2.0, 5.0])
    s, Q, t = geo.similarity_transform(src, dst)
    assert s == pytest.approx(1.7)
    assert np.allclose(Q, R) and np.linalg.det(Q) == pytest.approx(1.0)
    assert np.allclose(s * src @ Q.T + t, dst)


def test_camera_error_is_zero_for_the_same_camera_seen_through_a_similarity():
    rng = np.random.default_rng(2)
    truth = geo.orbit_camera([0, 0, 0], 0.6, 30.0, 5.0, 1000.0, 400, 500)
    Q = _random_rotation(rng)
    s, u = 2.0, np.array([1.0, 2.0, 3.0])
    # The same camera expressed in a world X_fit with X_true = s Q X_fit + u.
    R_fit = truth["R"] @ Q
    C_true = -truth["R"].T @ truth["t"]
    C_fit = Q.T @ (C_true - u) / s
    fitted = {"R": R_fit, "t": -R_fit @ C_fit, "focal_px": 1000.0}
    errors = geo.camera_errors(fitted, truth, (s, Q, u))
    assert errors["rotation_deg"] < 1e-6 and errors["centre_error"] < 1e-9
    assert geo.camera_errors(fitted, truth)["rotation_deg"] > 1.0   # without the alignment it is off


def test_orbit_cameras_look_at_the_target_and_see_the_persons_left_on_the_right():
    target = np.array([0.0, 0.05, 0.1])
    for name, azimuth, elevation in geo.VIEWS:
        cam = geo.orbit_camera(target, 0.5, azimuth, elevation, 900.0, 300, 400)
        assert np.allclose(cam["R"] @ cam["R"].T, np.eye(3)) and np.linalg.det(cam["R"]) == pytest.approx(1.0)
        uv, depth = geo.project(cam, target[None])
        assert np.allclose(uv[0], [150.0, 200.0]) and depth[0] == pytest.approx(0.5)
    front = geo.orbit_camera(target, 0.5, 0.0, 0.0, 900.0, 300, 400)
    left, right = geo.project(front, np.array([[0.05, 0.05, 0.1], [-0.05, 0.05, 0.1]]))[0]
    assert left[0] > 150.0 > right[0]       # the person's left (+X) is on the image's right
    up = geo.project(front, np.array([[0.0, 0.05, 0.2]]))[0][0]
    assert up[1] < 200.0                    # up is up in the image (y down)
    profile = geo.orbit_camera(target, 0.5, 90.0, 0.0, 900.0, 300, 400)
    centre = -profile["R"].T @ profile["t"]
    assert centre[0] > 0.49                 # the left profile is taken from the person's left


def test_vary_head_is_a_smooth_nonrigid_change_of_at_least_3_mm_within_the_ranges():
    vertices, anchors = _ellipsoid_head()
    new, info = geo.vary_head(vertices, anchors, 1000.0, np.random.default_rng(3))
    residual = (geo.remove_similarity(vertices, new) - vertices) * 1000.0
    rms = np.sqrt(np.mean(np.sum(residual ** 2, axis=1)))
    assert rms >= 3.0 and info["nonrigid_rms_mm"] == pytest.approx(rms, abs=1e-3)
    assert all(abs(v) <= 1.5 + 1e-9 for v in info["changes_sd"].values())
    # Smooth: the change differs little between near points (no noise, no spikes).
    d = np.linalg.norm(vertices[:, None] - vertices[None, :200], axis=2)
    i, j = np.nonzero((d > 0) & (d < 0.004))
    change = new - vertices
    jump = np.linalg.norm(change[i] - change[j], axis=1) * 1000.0
    assert jump.max() < 1.5                  # under 1.5 mm across 4 mm
    # Another seed gives another subject.
    other, _ = geo.vary_head(vertices, anchors, 1000.0, np.random.default_rng(4))
    assert np.sqrt(np.mean(np.sum((other - new) ** 2, axis=1))) * 1000.0 > 1.0


def test_vary_head_scales_with_the_heads_units():
    vertices, anchors = _ellipsoid_head()
    in_m, _ = geo.vary_head(vertices, anchors, 1000.0, np.random.default_rng(5))
    in_cm, _ = geo.vary_head(vertices * 100.0, {k: v * 100.0 for k, v in anchors.items()}, 10.0,
                             np.random.default_rng(5))
    assert np.allclose(in_cm, in_m * 100.0)


def test_noisy_clicks_have_the_requested_spread():
    rng = np.random.default_rng(6)
    pixels = np.zeros((20000, 2))
    noisy = geo.noisy_clicks(pixels, 1.0, rng)
    assert np.std(noisy, axis=0) == pytest.approx([1.0, 1.0], rel=0.05)


def test_front_facing_edges_of_a_cube_are_those_of_the_faces_toward_the_camera():
    v = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
    # Outward-oriented quads (counter-clockwise seen from outside).
    faces = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    offsets = np.arange(0, 25, 4)
    corners = np.concatenate(faces)
    normals = geo.polygon_normals(v, offsets, corners)
    assert np.allclose(normals[0], [-1, 0, 0]) and np.allclose(normals[1], [1, 0, 0])
    edges = geo.front_facing_edges(v, offsets, corners, camera_center=[5.0, 0.5, 0.5])
    assert len(edges) == 4 and set(edges.ravel()) == {4, 5, 6, 7}   # only the x = 1 face
    corner_view = geo.front_facing_edges(v, offsets, corners, camera_center=[5.0, 5.0, 5.0])
    assert len(corner_view) == 9                                      # three faces share 3 edges


def test_draw_segments_colours_the_pixels_on_the_line_only():
    image = np.zeros((20, 30, 3), dtype=np.float32)
    n = demo_draw.draw_segments(image, [[2.5, 5.5]], [[20.5, 5.5]], (1.0, 0.0, 0.0))
    assert n > 0
    assert np.all(image[5, 2:21, 0] == 1.0)
    assert image[:, :, 0].sum() == 19 and image[:, :, 1:].sum() == 0
    # Segments that leave the image are clipped, not wrapped around.
    demo_draw.draw_segments(image, [[25.5, -10.0]], [[25.5, 100.0]], (0.0, 1.0, 0.0), alpha=0.5)
    assert np.all(image[:, 25, 1] == 0.5) and image[:, :, 1].sum() == 10.0
    both = demo_draw.side_by_side([image, image[:10]], gap=4)
    assert both.shape == (20, 64, 3) and np.all(both[:, 30:34] == 1.0)


def test_blender_camera_matches_the_formats_camera(empty_scene):
    import bpy
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    import demo_render

    cam = geo.orbit_camera([0.0, 0.0, 0.0], 0.6, 40.0, 10.0, 1100.0, 320, 480)
    cam["principal_point"] = np.array([170.0, 230.0])
    obj = demo_render.blender_camera("test camera", cam)
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = 320, 480
    scene.render.resolution_percentage = 100
    points = np.random.default_rng(7).uniform(-0.08, 0.08, (10, 3))
    expected, _ = geo.project(cam, points)
    for p, (u, v) in zip(points, expected):
        ndc = world_to_camera_view(scene, obj, Vector(p))
        assert ndc.x * 320 == pytest.approx(u, abs=1e-3)
        assert (1.0 - ndc.y) * 480 == pytest.approx(v, abs=1e-3)


def test_png_round_trip_keeps_rows_top_down(empty_scene, tmp_path):
    import demo_render

    image = np.zeros((6, 9, 3), dtype=np.float32)
    image[0, 0] = (1.0, 0.0, 0.0)          # top-left red
    image[5, 8] = (0.0, 0.0, 1.0)          # bottom-right blue
    path = demo_render.write_png(tmp_path / "x.png", image)
    back = demo_render.read_image(path)
    assert back.shape == (6, 9, 3)
    assert np.allclose(back, image, atol=1 / 255)


def test_surface_visibility_and_distance(empty_scene):
    import demo_render

    verts, offsets, corners = demo_render.uv_sphere((0.0, 0.0, 0.0), 1.0, segments=32, rings=24)
    surface = demo_render.Surface(verts, offsets, corners)
    front, back = np.array([[0.0, -1.0, 0.0]]), np.array([[0.0, 1.0, 0.0]])
    eye = np.array([0.0, -5.0, 0.0])
    assert surface.visible(eye, np.vstack([front, back]), 1e-3).tolist() == [True, False]
    d = surface.distances(np.array([[0.0, 0.0, 3.0], [0.0, 0.0, 0.0]]))
    assert d[0] == pytest.approx(2.0, abs=0.01) and d[1] == pytest.approx(1.0, abs=0.01)


def test_framing_keeps_the_whole_head_in_every_view():
    import demo

    vertices, anchors = _ellipsoid_head()
    anchors = dict(anchors)
    target, distance = demo._framing(vertices, anchors, 1400.0, 600, 800, geo.VIEWS)
    eyes = (anchors["eye_r"] + anchors["eye_l"]) / 2
    chin = anchors["mouth"][2] - 0.75 * (eyes[2] - anchors["mouth"][2])
    head = vertices[vertices[:, 2] >= chin]
    spans = []
    for _, azimuth, elevation in geo.VIEWS:
        cam = geo.orbit_camera(target, distance, azimuth, elevation, 1400.0, 600, 800)
        uv, depth = geo.project(cam, head)
        assert np.all(depth > 0)
        assert np.all(uv >= 0) and np.all(uv[:, 0] <= 600) and np.all(uv[:, 1] <= 800)
        spans.append(max(np.ptp(uv[:, 0]) / 600, np.ptp(uv[:, 1]) / 800))
    assert max(spans) > 0.8                 # and it fills the frame, not a speck in the middle


def _fake_demo(tmp_path):
    import argparse

    import demo

    args = argparse.Namespace(out=str(tmp_path), photos=None, seed=0)
    return demo, demo.Demo(args)


def test_stage_runner_reports_unavailable_failed_and_failed_checks(tmp_path):
    demo, state = _fake_demo(tmp_path)

    def ok(d):
        d.check("error", 0.5, 1.0, "deg")
        return {"figure": 1}

    def missing(d):
        raise demo.Unavailable("part X has not landed")

    def broken(d):
        raise ValueError("boom")

    ran = []
    stages = [demo.Stage("a", ok), demo.Stage("b", missing), demo.Stage("c", broken),
              demo.Stage("d", lambda d: ran.append("d") or {})]
    report = demo.run(state, stages)
    status = {s["name"]: s["status"] for s in report["stages"]}
    assert status == {"a": "ok", "b": "unavailable", "c": "failed", "d": "ok"}
    assert ran == ["d"]                        # an optional failure does not stop the others
    assert report["stages"][0]["figure"] == 1 and "boom" in report["stages"][2]["error"]
    assert report["complete"] is False and report["passed"] is False


def test_stage_runner_stops_after_a_required_failure_and_fails_on_a_poor_result(tmp_path):
    demo, state = _fake_demo(tmp_path)
    stages = [demo.Stage("a", lambda d: 1 / 0, required=True), demo.Stage("b", lambda d: {}),
              demo.Stage("save", lambda d: {})]
    report = demo.run(state, stages)
    assert [s["status"] for s in report["stages"]] == ["failed", "skipped", "ok"]
    demo, state = _fake_demo(tmp_path)
    report = demo.run(state, [demo.Stage("a", lambda d: d.check("surface", 2.5, 2.0, "mm") and {})])
    assert report["complete"] is True and report["passed"] is False
    assert state.checks[0]["passed"] is False


def test_bad_input_is_one_line_without_a_traceback(tmp_path, capfd, installed):
    from blender_session import EXTENSION_MODULE
    import importlib

    errors = importlib.import_module(f"{EXTENSION_MODULE}.core.errors")
    demo, state = _fake_demo(tmp_path)

    def bad_points(d):
        raise errors.InputError("photos[0].width: missing", source="points.json")

    report = demo.run(state, [demo.Stage("import", bad_points, required=True), demo.Stage("b", lambda d: 1 / 0)])
    err = capfd.readouterr()
    assert [s["status"] for s in report["stages"]] == ["failed", "skipped"]
    assert "photos[0].width: missing" in err.err and "Traceback" not in err.out + err.err
    report = demo.run(state, [demo.Stage("a", lambda d: 1 / 0)])
    assert "Traceback" in capfd.readouterr().err   # a bug still shows where it is


def test_image_difference_measures_colour_and_silhouette_agreement():
    a = np.full((10, 10, 3), 0.5)
    a[2:8, 2:8] = (0.8, 0.6, 0.5)
    same = geo.image_difference(a, a)
    assert same["mean_abs_srgb_8bit"] == 0.0 and same["silhouette_iou"] == 1.0
    b = a.copy()
    b[2:8, 2:8] += 0.1
    b[2:8, 7] = 0.5                       # one column of the head missing
    diff = geo.image_difference(a, b)
    assert diff["mean_abs_srgb_8bit"] == pytest.approx(25.5)
    assert diff["silhouette_iou"] == pytest.approx(30 / 36, abs=1e-4)


@pytest.fixture(scope="module")
def default_head_fields(installed):
    """The demo subject's expression fields on the default head (centimetres), as the demo
    places them: from its features' iBUG-68 equivalents (demo._anchors)."""
    import importlib

    import demo
    from blender_session import EXTENSION_MODULE

    generic_head = importlib.import_module(f"{EXTENSION_MODULE}.core.generic_head")
    mesh, landmarks = generic_head.load_generic_head()
    by_ibug = {f["ibug68"]: f["name"] for f in generic_head.default_features()
               if f.get("ibug68") and f["name"] in landmarks}
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    head = {"by_ibug": by_ibug, "landmarks": landmarks}
    anchors = demo._anchors(head, vertices)
    triangles = np.asarray(mesh.triangles())
    edges = np.unique(np.sort(np.vstack([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]),
                              axis=1), axis=0)
    ibug = {n: landmarks[name] for n, name in by_ibug.items()}
    return vertices, anchors, geo.expression_fields(vertices, anchors, 10.0), edges, ibug


def test_expression_fields_are_smooth_local_and_anatomically_placed(default_head_fields):
    vertices, anchors, fields, edges, ibug = default_head_fields
    assert set(fields) == set(geo.EXPRESSIONS) == {"smile", "jaw_open", "brow_raise"}
    mm = {n: np.linalg.norm(d, axis=1) * 10.0 for n, d in fields.items()}
    # Smooth: the displacement changes along every mesh edge by at most a fraction of the edge's
    # length (measured max 0.27 smile, 0.21 brow, 1.71 jaw: its lip line, an 8 mm smooth step).
    slope = {n: (np.linalg.norm(d[edges[:, 0]] - d[edges[:, 1]], axis=1)
                 / np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)).max()
             for n, d in fields.items()}
    assert slope["smile"] < 0.4 and slope["brow_raise"] < 0.3 and slope["jaw_open"] < 2.5, slope
    # Local: zero (below 0.1 mm) far from their region.
    corner = np.minimum(*(np.linalg.norm(vertices - anchors[k], axis=1) * 10 for k in ("mouth_corner_r",
                                                                                          "mouth_corner_l")))
    assert mm["smile"][corner > 80].max() < 0.1
    eyes_z = (anchors["eye_r"][2] + anchors["eye_l"][2]) / 2
    assert mm["jaw_open"][vertices[:, 2] > eyes_z].max() == 0.0          # the upper face stays
    assert mm["brow_raise"][vertices[:, 2] < anchors["mouth"][2]].max() < 0.1
    # Placed: the mouth corners go up (z) and out (|x|) by about 4 and 3 mm; the lower lip down,
    # the upper lip not; the brows up; magnitudes of everyday expressions (a few mm to ~1 cm).
    smile_corners = fields["smile"][[ibug[49], ibug[55]]] * 10
    assert np.all(smile_corners[:, 2] > 3.0) and smile_corners[0, 0] < -2.0 < 2.0 < smile_corners[1, 0]
    assert fields["jaw_open"][ibug[58], 2] * 10 < -8.0 and mm["jaw_open"][ibug[52]] < 0.1
    assert np.all(fields["brow_raise"][[ibug[20], ibug[25]], 2] * 10 > 4.0)
    assert 4.0 < mm["smile"].max() < 8.0 and 8.0 < mm["jaw_open"].max() < 15.0 and 4.0 < mm["brow_raise"].max() < 7.0


def test_jaw_drop_is_a_rotation_about_the_hinge_where_its_weight_is_one(default_head_fields):
    vertices, anchors, fields, _, ibug = default_head_fields
    origin, axes, _ = geo.face_frame(anchors["eye_r"], anchors["eye_l"], anchors["mouth"])
    p = geo.EXPRESSION_PARAMETERS["jaw_open"]
    hinge = origin + np.array([0.0, p["hinge_back_mm"], -p["hinge_below_eyes_mm"]]) / 10.0 @ axes
    lip = vertices[ibug[58]]                                 # the lower lip, in the full-weight region
    moved = lip + fields["jaw_open"][ibug[58]]
    # distance to the hinge kept, turned by the angle about the face's left-right axis
    assert np.linalg.norm(moved - hinge) == pytest.approx(np.linalg.norm(lip - hinge), rel=1e-9)
    a, b = (lip - hinge) @ axes.T, (moved - hinge) @ axes.T
    assert a[0] == pytest.approx(b[0], abs=1e-12)
    angle = np.degrees(np.arctan2(b[2], b[1]) - np.arctan2(a[2], a[1]))
    assert angle == pytest.approx(p["angle_deg"], abs=1e-6)


def test_head_motion_between_sessions_is_in_the_asked_ranges():
    rng = np.random.default_rng(3)
    centre = np.array([0.0, -0.02, 0.05])
    for _ in range(20):
        R, t, angle, shift = geo.head_motion(rng, centre, 1000.0)
        assert 4.0 <= angle <= 8.0 and 10.0 <= shift <= 20.0
        assert geo.rotation_error_deg(R, np.eye(3)) == pytest.approx(angle)
        assert np.linalg.norm(R @ centre + t - centre) * 1000.0 == pytest.approx(shift)


def test_each_demo_run_starts_from_an_empty_out_and_keeps_the_last_good_run_until_one_passes(tmp_path):
    import json

    import demo

    out = tmp_path / "out"
    assert demo.fresh_out(out) is None and [p.name for p in out.iterdir()] == [demo.OUT_MARKER]
    # A run that passed, with a file another mode wrote: both move aside, none stays in out/.
    (out / "report.json").write_text(json.dumps({"passed": True}))
    (out / "demo.blend").write_bytes(b"good")
    (out / "demo.glb").write_bytes(b"synthetic mode only")
    previous = demo.fresh_out(out)
    assert previous == tmp_path / "out.previous" and (previous / "demo.blend").read_bytes() == b"good"
    assert sorted(p.name for p in out.iterdir()) == [demo.OUT_MARKER]
    # A run that failed is emptied, and the good one stays where it was.
    (out / "report.json").write_text(json.dumps({"passed": False}))
    (out / "demo.blend").write_bytes(b"nearly empty")
    assert demo.fresh_out(out) == previous and (previous / "demo.blend").read_bytes() == b"good"
    assert sorted(p.name for p in out.iterdir()) == [demo.OUT_MARKER]
    demo.finish_out(previous, passed=False)
    assert (previous / "demo.blend").read_bytes() == b"good"
    demo.finish_out(previous, passed=True)
    assert not previous.exists()
    # A folder no demo wrote is not emptied.
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.txt").write_text("keep me")
    with pytest.raises(ValueError, match="not empty and no demo wrote it"):
        demo.fresh_out(mine)
    assert (mine / "thesis.txt").read_text() == "keep me"
