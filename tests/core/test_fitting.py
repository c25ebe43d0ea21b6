"""core.fitting on synthetic scenes with known cameras (tests/core/synthetic.py).

The tiny scenes need no data; the ICT scenes use ../shared/data/ict_facekit.
"""
import numpy as np
import pytest

from core.camera import Camera, look_at, rodrigues, rotation_angle_deg
from core.errors import Cancelled, InputError
from core.fitting import _Observations, _from_rtf, fit, fit_and_deform, five_step, unposable_photos
from core.formats import parse_points

from synthetic import default_head_scene, errors_against_truth, ict_scene, tiny_scene


def _fit(scene, **options):
    return fit(scene.points_file(), scene.generic, **options)


# --------------------------------------------------------------------------- the five steps

def _truth_state(scene, names):
    R = np.array([c.R for c in scene.cameras])
    t = np.array([c.t for c in scene.cameras])
    f = np.array([c.focal_px for c in scene.cameras])
    index = {n: i for i, n in enumerate(names)}
    cam, pt, xy = [], [], []
    for k, o in enumerate(scene.observations):
        for n, uv in o.items():
            cam.append(k)
            pt.append(index[n])
            xy.append(uv - scene.cameras[k].principal_point)
    obs = _Observations(np.array(cam), np.array(pt), np.array(xy))
    multi = np.bincount(obs.pt, minlength=len(names))[obs.pt] >= 2
    P = np.array([scene.points3d[n] for n in names])
    return _from_rtf(R, t, f), P, obs.subset(multi)


def test_the_truth_is_a_fixed_point_of_the_five_steps():
    # Noise-free clicks: every weighted linear step must return the true unknowns exactly.
    scene = tiny_scene(3, noise_px=0.0)
    names = sorted(scene.points3d)
    state, P, obs = _truth_state(scene, names)
    (R, tx, ty, eta, s, P2), info = five_step(*state, P, obs, max_passes=5)
    assert info["rms_px"][-1] < 1e-8
    np.testing.assert_allclose(P2, P, atol=1e-9)
    np.testing.assert_allclose(1.0 / eta, [c.t[2] for c in scene.cameras], rtol=1e-9)
    np.testing.assert_allclose(s / eta, [c.focal_px for c in scene.cameras], rtol=1e-9)


def test_the_alternation_lowers_the_reprojection_error():
    scene = tiny_scene(4, noise_px=0.5)
    names = sorted(scene.points3d)
    state, _, obs = _truth_state(scene, names)
    P0 = np.array([scene.generic[n] for n in names])
    _, info = five_step(*state, P0, obs, max_passes=40)
    history = info["rms_px"]
    assert history[-1] < 0.5 * history[0]
    assert history[-1] <= min(history[:5])


def test_known_focal_is_held_fixed_by_the_alternation():
    scene = tiny_scene(5, noise_px=0.5, known_focal=True)
    names = sorted(scene.points3d)
    state, _, obs = _truth_state(scene, names)
    known = np.array([c.focal_px for c in scene.cameras])
    P0 = np.array([scene.generic[n] for n in names])
    (R, tx, ty, eta, s, P), _ = five_step(*state, P0, obs, known_focal=known, max_passes=20)
    np.testing.assert_allclose(s / eta, known, rtol=1e-12)


# --------------------------------------------------------------------------- the whole fit

@pytest.mark.parametrize("seed", [0, 1, 2])
def test_noise_free_clicks_give_exact_recovery(seed):
    scene = tiny_scene(seed, noise_px=0.0)
    result = _fit(scene)
    assert result.converged
    rot, foc, err3d, _ = errors_against_truth(scene, result.cameras, result.points3d)
    assert rot.max() < 1e-3
    assert foc.max() < 1e-6
    assert err3d.max() < 1e-6
    assert result.report["stages"][-1]["rms_px"] < 1e-6


def test_two_photos_are_enough():
    # The fewest photos the issue allows, with known focal lengths (two views of unknown focal
    # length are a weak geometry: see the report of issue 3's review).
    scene = tiny_scene(1, n_photos=2, known_focal=True, noise_px=0.0)
    result = _fit(scene)
    assert result.converged and len(result.cameras) == 2
    rot, foc, err3d, _ = errors_against_truth(scene, result.cameras, result.points3d)
    assert rot.max() < 1e-3 and err3d.max() < 1e-6
    noisy = tiny_scene(1, n_photos=2, known_focal=True, noise_px=0.5)
    result = _fit(noisy)
    rot, foc, err3d, _ = errors_against_truth(noisy, result.cameras, result.points3d)
    # measured: worst camera 0.583 degrees off with 0.5 px noise on two photos; 1.5x that
    assert result.converged and rot.max() < 0.875


def test_gauge_keeps_the_initial_features_on_the_generic():
    scene = tiny_scene(1, noise_px=0.5)
    result = _fit(scene)
    init = [n for n in scene.initial if n in result.points3d]
    fitted = np.array([result.points3d[n] for n in init])
    generic = np.array([scene.generic[n] for n in init])
    # no rigid motion or scale left: the centroids agree and the best similarity is the identity
    from core.similarity import umeyama

    c, Q, d = umeyama(fitted, generic)
    assert abs(c - 1.0) < 1e-6 and rotation_angle_deg(Q, np.eye(3)) < 1e-4
    np.testing.assert_allclose(fitted.mean(axis=0), generic.mean(axis=0), atol=1e-6)


def test_photo_order_does_not_matter():
    scene = tiny_scene(2, noise_px=1.0, n_photos=5)
    order = [3, 0, 4, 1, 2]
    a = _fit(scene)
    b = fit(scene.points_file(order), scene.generic)
    for j, k in enumerate(order):
        assert rotation_angle_deg(a.cameras[k].R, b.cameras[j].R) < 1e-5
        assert b.cameras[j].focal_px == pytest.approx(a.cameras[k].focal_px, rel=1e-6)
    for n in a.points3d:
        np.testing.assert_allclose(a.points3d[n], b.points3d[n], atol=1e-5)
    # nor do the photos' names: the same photos under other names give the same fit
    data = scene.points_json()
    for k, photo in enumerate(data["photos"]):
        photo["image"] = f"z_{len(data['photos']) - k}_{photo['image']}"
    c = fit(parse_points(data), scene.generic)
    for k in range(len(scene.cameras)):
        assert rotation_angle_deg(a.cameras[k].R, c.cameras[k].R) < 1e-9
        assert c.cameras[k].focal_px == pytest.approx(a.cameras[k].focal_px, rel=1e-9)


def test_profile_views_with_roll_and_elevation():
    scene = tiny_scene(6, noise_px=0.0, n_photos=3, max_yaw=90.0, roll_deg=30.0, elevation_deg=15.0)
    result = _fit(scene)
    rot, foc, err3d, _ = errors_against_truth(scene, result.cameras, result.points3d)
    assert rot.max() < 1e-3 and err3d.max() < 1e-6


def test_photos_of_different_sizes_orientations_and_principal_points():
    sizes = [(1500, 2000), (2000, 1500), (1024, 1024), (3000, 4000)]
    scene = tiny_scene(3, noise_px=0.0, sizes=sizes)
    data = scene.points_json()
    assert [(p["width"], p["height"]) for p in data["photos"]] == sizes
    result = _fit(scene)
    rot, foc, err3d, _ = errors_against_truth(scene, result.cameras, result.points3d)
    assert rot.max() < 1e-3 and foc.max() < 1e-6
    for cam, true in zip(result.cameras, scene.cameras):
        assert (cam.width, cam.height) == (true.width, true.height)
        np.testing.assert_allclose(cam.principal_point, true.principal_point)


@pytest.mark.parametrize("seed", [20, 21])
def test_views_from_well_above_or_below_with_roll(seed):
    scene = tiny_scene(seed, noise_px=0.0, elevation_deg=50.0, roll_deg=30.0)
    result = _fit(scene)
    rot, foc, err3d, _ = errors_against_truth(scene, result.cameras, result.points3d)
    assert rot.max() < 1e-3 and err3d.max() < 1e-6


def test_a_photo_short_of_initial_features_borrows_shared_ones():
    scene = tiny_scene(4, noise_px=0.0)
    data = scene.points_json()
    # the busiest photo keeps only 3 of the initial features (plus all the others)
    k = int(np.argmax([len(o) for o in scene.observations]))
    drop = [n for n in scene.initial if n in data["photos"][k]["points"]][3:]
    for n in drop:
        del data["photos"][k]["points"][n]
    result = fit(parse_points(data), scene.generic)
    added = result.report["stages"][0]["added_features"]
    assert len(added) >= 3 and not set(added) & set(scene.initial)
    assert result.converged and result.report["stages"][-1]["rms_px"] < 1e-6


def test_a_mesh_origin_far_from_the_head_changes_nothing():
    # The same photos of a mesh moved by D: points move by D, rotations and focals stay.
    scene = tiny_scene(2, noise_px=0.5)
    D = np.array([40.0, -300.0, 250.0])
    a = _fit(scene)
    b = fit(scene.points_file(), {n: p + D for n, p in scene.generic.items()})
    for ca, cb in zip(a.cameras, b.cameras):
        assert rotation_angle_deg(ca.R, cb.R) < 1e-5
        assert cb.focal_px == pytest.approx(ca.focal_px, rel=1e-6)
    for n in a.points3d:
        np.testing.assert_allclose(b.points3d[n], a.points3d[n] + D, atol=1e-4)


def test_known_focal_is_kept_by_the_whole_fit():
    scene = tiny_scene(7, noise_px=1.0, known_focal=True)
    result = _fit(scene)
    for cam, true in zip(result.cameras, scene.cameras):
        assert cam.focal_px == pytest.approx(true.focal_px, rel=1e-12)


def test_single_view_feature_is_on_its_ray_at_the_mesh_depth():
    scene = tiny_scene(0, noise_px=0.0)
    data = scene.points_json()
    # a feature only the second photo shows, at the true projection of a mesh vertex
    vertex = int(np.argmin(scene.generic_vertices[:, 1]))  # front-most vertex of the generic
    cam = scene.cameras[1]
    true_point = scene.true_vertices[vertex]
    data["photos"][1]["points"]["lonely"] = cam.project(true_point[None])[0].tolist()
    generic = dict(scene.generic, lonely=scene.generic_vertices[vertex])
    result = fit(parse_points(data), generic, mesh_vertices=scene.generic_vertices,
                 mesh_triangles=scene.triangles)
    assert "lonely" in result.single_view
    assert result.single_view == {n for n in result.points3d if sum(n in o for o in scene.observations) <= 1}
    assert result.report["features"]["lonely"]["single_view"] is True
    assert result.report["features"]["lonely"]["photos"] == 1
    p = result.points3d["lonely"]
    fitted = result.cameras[1]
    np.testing.assert_allclose(fitted.project(p[None])[0], data["photos"][1]["points"]["lonely"], atol=1e-6)
    # on the deformed mesh: close to where the true vertex is (after aligning to the truth)
    _, _, _, (c, Q, d) = errors_against_truth(scene, result.cameras, result.points3d)
    assert np.linalg.norm(c * Q @ p + d - true_point) < 0.5


def test_missing_features_and_report_layout():
    scene = tiny_scene(2, noise_px=1.0)
    result = _fit(scene)
    report = result.report
    assert set(report) >= {"converged", "iterations", "seconds", "stages", "photos", "features"}
    assert [s["name"] for s in report["stages"]] == ["initial", "all", "refine"]
    assert len(report["photos"]) == len(scene.cameras)
    for entry, obs in zip(report["photos"], scene.observations):
        assert entry["worst"][0] in obs and entry["worst"][1] >= entry["rms_px"] > 0
    for name, entry in report["features"].items():
        assert entry["photos"] == sum(name in o for o in scene.observations)
    # every photo misses some feature, and every seen feature is fitted
    assert all(len(o) < len(scene.points3d) for o in scene.observations)
    seen = set().union(*scene.observations)
    assert set(result.points3d) == seen
    for cam, obs in zip(result.cameras, scene.observations):  # every point in front of its cameras
        assert np.all(cam.to_camera(np.array([result.points3d[n] for n in obs]))[:, 2] > 0)


def test_progress_is_reported_and_can_cancel():
    scene = tiny_scene(1)
    seen = []
    _fit(scene, progress=lambda f, text: seen.append(f))
    assert seen[0] == 0.0 and seen[-1] == 1.0 and all(b >= a for a, b in zip(seen, seen[1:]))
    calls = []

    def stop(fraction, text):
        calls.append(fraction)
        return len(calls) < 5

    with pytest.raises(Cancelled):
        _fit(scene, progress=stop)
    assert len(calls) == 5


def test_default_head_without_initial_uses_the_default_sets_initial_features():
    from core.generic_head import default_features

    scene = default_head_scene(1)
    assert "initial" not in scene.points_json()
    result = _fit(scene)
    expected = {f["name"] for f in default_features() if f["initial"]}
    assert result.report["stages"][0]["features"] == len(expected)
    rot, foc, err3d, _ = errors_against_truth(scene, result.cameras, result.points3d)
    assert result.converged and rot.max() < 1e-3 and err3d.max() < 1e-6


# --------------------------------------------------------------------------- bad input

def test_fewer_than_two_photos_is_an_input_error():
    scene = tiny_scene(0)
    data = scene.points_json()
    data["photos"] = data["photos"][:1]
    data["initial"] = None
    with pytest.raises(InputError, match="at least 2 photos, got 1"):
        fit(parse_points(data), scene.generic)


def test_too_few_shared_features_says_needed_and_found():
    scene = tiny_scene(0)
    data = scene.points_json()
    keep = set(scene.initial[:4])
    data["photos"][1]["points"] = {n: v for n, v in data["photos"][1]["points"].items() if n in keep}
    for photo in data["photos"][2:]:
        photo["points"] = {}
    data["initial"] = sorted(keep)
    with pytest.raises(InputError, match=r"needs at least 6 .* found [0-4]"):
        fit(parse_points(data), scene.generic)


def test_coplanar_generic_is_degenerate():
    scene = tiny_scene(0)
    flat = {n: np.array([p[0], 0.0, p[2]]) for n, p in scene.generic.items()}
    with pytest.raises(InputError, match="coplanar"):
        fit(scene.points_file(), flat)


def test_collinear_clicks_are_degenerate():
    scene = tiny_scene(0)
    data = scene.points_json()
    for name, (x, y) in data["photos"][0]["points"].items():
        data["photos"][0]["points"][name] = [x, 1000.0]
    with pytest.raises(InputError, match="collinear"):
        fit(parse_points(data), scene.generic)


@pytest.mark.parametrize("turn_deg", [0.0, 20.0])
def test_photos_from_one_viewpoint_are_degenerate(turn_deg):
    # Two photos from one camera centre (the same photo again with some features left out, or
    # the camera turned about its centre): no parallax, so no depth was measured; the fit must
    # say so rather than return a guess.
    scene = tiny_scene(0)
    cam = scene.cameras[0]
    turn = rodrigues(np.radians([0.0, 0.1 * turn_deg, turn_deg]))  # mostly a roll: the head stays in view
    other = Camera(turn @ cam.R, turn @ cam.t, cam.focal_px, cam.principal_point, cam.width, cam.height)
    data = scene.points_json()
    first = data["photos"][0]
    names = sorted(first["points"])
    keep = names[::2] + names[1:6:2]
    second = dict(first, image="again.png", points={n: other.project(scene.points3d[n][None])[0].tolist()
                                                    for n in keep})
    data["photos"] = [first, second]
    data["initial"] = None
    with pytest.raises(InputError, match="same viewpoint"):
        fit(parse_points(data), scene.generic)
    # the same photo with a real second view passes the check
    data["photos"] = [first, scene.points_json()["photos"][1]]
    assert len(fit(parse_points(data), scene.generic).cameras) == 2


def test_coplanar_features_seen_from_two_places_are_not_one_viewpoint():
    # Coplanar points seen from two places are related by a (plane) homography too, but not by
    # a turn of the camera: the parallax check must let them through to the coplanarity check.
    rng = np.random.default_rng(3)
    plane = {f"p{i}": np.array([x, y, 0.0]) for i, (x, y) in enumerate(rng.uniform(-5, 5, size=(20, 2)))}
    photos = []
    for k, centre in enumerate(([-15.0, -30.0, 8.0], [18.0, -28.0, 4.0])):
        R, t = look_at(centre, [0.0, 0.0, 0.0])
        cam = Camera(R, t, 2500.0, [750.0, 1000.0], 1500, 2000)
        photos.append({"image": f"p{k}.png", "width": 1500, "height": 2000,
                       "points": {n: cam.project(p[None])[0].tolist() for n, p in plane.items()}})
    with pytest.raises(InputError) as error:
        fit(parse_points({"photos": photos}), plane)
    assert "coplanar" in str(error.value) and "same viewpoint" not in str(error.value)


def test_features_without_a_mesh_position_are_ignored_and_listed():
    scene = tiny_scene(0)
    generic = dict(scene.generic)
    dropped = sorted(generic)[-1]
    del generic[dropped]
    with pytest.warns(UserWarning, match=dropped):
        result = fit(scene.points_file(), generic)
    assert result.report.get("ignored_features") == [dropped]
    assert dropped not in result.points3d


# --------------------------------------------------------------------------- a real head

def test_ict_head_noise_free_is_recovered_exactly(shared_data):
    shared_data("ict_facekit")
    scene = ict_scene(11, noise_px=0.0, n_photos=4)
    result = _fit(scene)
    rot, foc, err3d, _ = errors_against_truth(scene, result.cameras, result.points3d)
    assert result.converged
    assert rot.max() < 1e-3 and foc.max() < 1e-6 and err3d.max() < 1e-5


def test_ict_head_with_noise_profile_and_roll(shared_data):
    shared_data("ict_facekit")
    scene = ict_scene(12, noise_px=1.0, n_photos=5, roll_deg=30.0)
    result = _fit(scene)
    rot, foc, err3d, _ = errors_against_truth(scene, result.cameras, result.points3d)
    assert result.converged
    # measured: median rotation error 0.154 degrees, median 3D error 0.214 mm; 1.5x each
    assert np.median(rot) < 0.23
    assert np.median(err3d) < 0.032      # cm


def test_ict_deformed_mesh_is_closer_to_the_subject(shared_data):
    shared_data("ict_facekit")
    scene = ict_scene(13, noise_px=1.0, n_photos=5)
    mesh = (scene.generic_vertices, scene.triangles)
    result, deformed = fit_and_deform(scene.points_file(), mesh, scene.landmarks)
    assert deformed.shape == scene.generic_vertices.shape
    _, _, _, (c, Q, d) = errors_against_truth(scene, result.cameras, result.points3d)
    aligned = c * deformed[:9409] @ Q.T + d
    after = np.median(np.linalg.norm(aligned - scene.true_vertices[:9409], axis=1))
    before = np.median(np.linalg.norm(c * scene.generic_vertices[:9409] @ Q.T + d - scene.true_vertices[:9409],
                                      axis=1))
    assert after < 0.5 * before


def _check_photo_3_unposable(scene, points, initial):
    """Photo 3 keeps 8 points: 3 of the ``initial`` features and 5 others that no other photo
    shows (removed from photos 0-2). The fit itself is the truth: it refuses the four photos
    naming photo 3, and runs on the other three, for which unposable_photos finds nothing."""
    last = points.photos[3]
    own_initial = [n for n in last.points if n in initial][:3]
    extra = [n for n in last.points if n not in initial][:5]
    assert len(own_initial) == 3 and len(extra) == 5
    last.points = {n: last.points[n] for n in own_initial + extra}
    for photo in points.photos[:3]:
        for name in extra:
            photo.points.pop(name, None)
    assert unposable_photos(points, scene.generic) == [(3, 3)]
    with pytest.raises(InputError, match=r"too few shared features: photos\[3\]"):
        fit(points, scene.generic)
    points.photos = points.photos[:3]
    assert unposable_photos(points, scene.generic) == []
    assert fit(points, scene.generic).report["stages"][-1]["rms_px"] < 1e-6


def test_unposable_photos_names_the_photos_the_fit_refuses_and_only_those():
    # points.json with its own initial subset
    scene = tiny_scene(6, n_photos=4)
    points = scene.points_file()
    _check_photo_3_unposable(scene, points, set(points.initial))


def test_unposable_photos_without_an_initial_subset_uses_the_default_sets():
    # points.json without "initial" (as detect and the add-on write it) on the default head's
    # feature names: the fit poses from the default feature set's initial subset, found by name.
    from core.generic_head import default_features

    scene = default_head_scene(3, n_photos=4)
    points = scene.points_file()
    assert points.initial is None
    _check_photo_3_unposable(scene, points, {f["name"] for f in default_features() if f.get("initial")})
