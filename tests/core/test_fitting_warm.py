"""The warm start of core.fitting (issue 14): a refit from the previous result after a small
change of the points lands where a cold fit of the same points lands.

The independent truth is the cold fit itself (``fit_and_deform`` without ``start``: pose search,
five-step stages, dense Levenberg-Marquardt), run on the same points; the warm path shares none
of its initialisation and solves the refinement by another linear algebra (the reduced camera
system). Scenes: the default generic head (14,352 vertices, 101 features) photographed as a
slightly different person (tests/core/synthetic.py), 1 px noise; no shared data needed.
"""
import copy

import numpy as np
import pytest

from core.bundle import adjust, adjust_schur
from core.camera import Camera
from core.fitting import fit, fit_and_deform
from core.formats import parse_points
from core.raycast import first_hits, first_hits_culled
from core.rbf import FixedCentresWarp, deform

from synthetic import default_head_scene

#: Largest warm-vs-cold difference of any 3D feature or vertex, as a fraction of the head's size
#: (measured: at most 1.3e-9 over the cases below, numpy 1.26 and 2; the refinement's own
#: stopping rule sets it). Issue 14 asks for 1e-4.
AGREE = 2e-9
#: ... of a camera's centre (fraction of its distance to the head) and focal length (fraction;
#: measured at most 3.8e-8).
AGREE_CAMERA = 6e-8
#: Largest warm-vs-cold difference of the reprojection rms (pixels; measured 2e-14, rounding;
#: issue 14 asks for 1e-3).
AGREE_RMS_PX = 1e-12


@pytest.fixture(scope="module")
def scenes():
    """(scene, its points.json, mesh, head size, cold fit_and_deform result) for a 5-photo scene
    (every feature seen twice or more) and a 3-photo one (5 features seen once only)."""
    out = {}
    for key, seed, n in (("five", 1, 5), ("three", 3, 3)):
        scene = default_head_scene(seed=seed, n_photos=n, noise_px=1.0)
        pj = scene.points_json()
        mesh = (scene.generic_vertices, scene.triangles)
        size = float(np.ptp(scene.generic_vertices, axis=0).max())
        out[key] = (scene, pj, mesh, size, fit_and_deform(parse_points(pj), mesh, scene.landmarks))
    return out


def _moved(pj, rng, pixels):
    """points.json with one random point of one random photo moved by ``pixels``."""
    pj = copy.deepcopy(pj)
    photo = pj["photos"][int(rng.integers(len(pj["photos"])))]
    name = sorted(photo["points"])[int(rng.integers(len(photo["points"])))]
    angle = rng.uniform(0.0, 2.0 * np.pi)
    u, v = photo["points"][name]
    photo["points"][name] = [u + pixels * np.cos(angle), v + pixels * np.sin(angle)]
    return pj


def _rms(result, points):
    """Reprojection rms (pixels) of a result over every click, from its cameras (core.camera)."""
    err = [cam.project(np.array([result.points3d[n]]))[0] - np.asarray(uv)
           for cam, photo in zip(result.cameras, points.photos) for n, uv in photo.points.items()]
    return float(np.sqrt(np.mean(np.sum(np.square(err), axis=1))))


def _assert_agree(cold, warm, size, points):
    (rc, vc), (rw, vw) = cold, warm
    assert set(rc.points3d) == set(rw.points3d)
    worst = max(np.linalg.norm(rc.points3d[n] - rw.points3d[n]) for n in rc.points3d)
    assert worst <= AGREE * size
    assert np.linalg.norm(vc - vw, axis=1).max() <= AGREE * size
    for cc, cw in zip(rc.cameras, rw.cameras):
        # a camera's distance and focal length are the least determined unknowns (they trade
        # against each other), so the refinement's stopping rule leaves them the loosest
        distance = np.linalg.norm(cc.center - np.mean(list(rc.points3d.values()), axis=0))
        assert np.linalg.norm(cc.center - cw.center) <= AGREE_CAMERA * distance
        assert abs(cc.focal_px - cw.focal_px) <= AGREE_CAMERA * cc.focal_px
    assert abs(_rms(rc, points) - _rms(rw, points)) <= AGREE_RMS_PX
    assert rc.single_view == rw.single_view


@pytest.mark.parametrize("key", ["five", "three"])
def test_a_dragged_point_lands_where_a_cold_fit_lands(scenes, key):
    scene, pj, mesh, size, start = scenes[key]
    rng = np.random.default_rng(7)
    result = start[0]
    for pixels in (2.0, 6.0, 10.0):   # a drag: each refit starts from the one before
        pj = _moved(pj, rng, pixels)
        points = parse_points(pj)
        cold = fit_and_deform(points, mesh, scene.landmarks)
        warm = fit_and_deform(points, mesh, scene.landmarks, start=result)
        assert warm[0].report["warm_start"] == {"used": True}
        assert [s["name"] for s in warm[0].report["stages"]] == ["warm", "refine"]
        _assert_agree(cold, warm, size, points)
        result = warm[0]
    if key == "three":
        assert len(result.single_view) == 5


def test_fit_alone_warm_starts_too(scenes):
    scene, pj, mesh, size, start = scenes["five"]
    points = parse_points(_moved(pj, np.random.default_rng(3), 5.0))
    cold = fit(points, scene.generic)
    warm = fit(points, scene.generic, start=start[0])
    assert warm.report["warm_start"]["used"]
    worst = max(np.linalg.norm(cold.points3d[n] - warm.points3d[n]) for n in cold.points3d)
    assert worst <= AGREE * size


def test_a_photo_the_start_lacks_is_posed_as_in_a_cold_fit(scenes):
    scene, pj, mesh, size, _ = scenes["five"]
    fewer = copy.deepcopy(pj)
    del fewer["photos"][2]
    start, _ = fit_and_deform(parse_points(fewer), mesh, scene.landmarks)
    points = parse_points(pj)
    warm = fit_and_deform(points, mesh, scene.landmarks, start=start)
    assert warm[0].report["stages"][0]["new_photos"] == 1
    _assert_agree(fit_and_deform(points, mesh, scene.landmarks), warm, size, points)


def test_a_feature_the_start_lacks_is_placed_as_in_a_cold_fit(scenes):
    scene, pj, mesh, size, _ = scenes["five"]
    fewer = copy.deepcopy(pj)
    for name in ("mouth_corner_l", "brow_inner_r"):
        assert sum(name in p["points"] for p in fewer["photos"]) >= 2
        for photo in fewer["photos"]:
            photo["points"].pop(name, None)
    start, _ = fit_and_deform(parse_points(fewer), mesh, scene.landmarks)
    assert "mouth_corner_l" not in start.points3d
    points = parse_points(pj)
    warm = fit_and_deform(points, mesh, scene.landmarks, start=start)
    assert warm[0].report["stages"][0]["new_features"] == 2
    _assert_agree(fit_and_deform(points, mesh, scene.landmarks), warm, size, points)


def test_without_the_refinement_the_start_is_ignored(scenes):
    scene, pj, mesh, size, start = scenes["five"]
    points = parse_points(_moved(pj, np.random.default_rng(5), 4.0))
    cold = fit(points, scene.generic, refine=False)
    warm = fit(points, scene.generic, refine=False, start=start[0])
    assert not warm.report["warm_start"]["used"]
    assert "refine" in warm.report["warm_start"]["reason"]
    assert [s["name"] for s in warm.report["stages"]] == ["initial", "all"]
    for n in cold.points3d:
        np.testing.assert_allclose(warm.points3d[n], cold.points3d[n], rtol=0, atol=1e-12 * size)


def test_an_unusable_start_falls_back_to_a_cold_fit(scenes):
    scene, pj, mesh, size, start = scenes["five"]
    points = parse_points(pj)
    cold = start
    # every photo replaced by another of a different size: nothing to start from
    other = copy.copy(start[0])
    other.cameras = [Camera(c.R, c.t, c.focal_px, c.principal_point, c.width + 1, c.height, image=c.image)
                     for c in start[0].cameras]
    warm = fit_and_deform(points, mesh, scene.landmarks, start=other)
    assert warm[0].report["warm_start"] == {"used": False, "reason": "the start has none of these photos"}
    _assert_agree(cold, warm, size, points)
    # a start whose points sit behind the cameras (a mirrored head)
    flipped = copy.copy(start[0])
    centre = np.mean([c.center for c in start[0].cameras], axis=0)
    flipped.points3d = {n: 2.0 * centre - p for n, p in start[0].points3d.items()}
    warm = fit_and_deform(points, mesh, scene.landmarks, start=flipped)
    assert not warm[0].report["warm_start"]["used"]
    _assert_agree(cold, warm, size, points)


def test_the_reduced_camera_system_finds_the_dense_solvers_minimum(scenes):
    scene, pj, mesh, size, (result, _) = scenes["five"]
    names = sorted(result.points3d)
    index = {n: i for i, n in enumerate(names)}
    cam, pt, xy = [], [], []
    for k, photo in enumerate(parse_points(pj).photos):
        for n, uv in photo.points.items():
            cam.append(k)
            pt.append(index[n])
            xy.append(np.asarray(uv) - photo.principal_point)
    cam, pt, xy = np.array(cam), np.array(pt), np.array(xy)
    xy[0] += [4.0, -3.0]
    R = np.array([c.R for c in result.cameras])
    t = np.array([c.t for c in result.cameras])
    f = np.array([c.focal_px for c in result.cameras])
    P = np.array([result.points3d[n] for n in names])
    free = np.ones(len(f), bool)
    dense = adjust(R, t, f, P, cam, pt, xy, focal_free=free, max_iterations=200)
    schur = adjust_schur(R, t, f, P, cam, pt, xy, focal_free=free, max_iterations=200)
    assert schur[4]["converged"] and schur[4]["rms_px"] < schur[4]["rms_px_start"]
    assert abs(dense[4]["rms_px"] - schur[4]["rms_px"]) < 1e-9
    # the gauge is free in both: compare what it does not move, the reprojections
    for a, b in ((dense[1], schur[1]), (dense[2], schur[2])):
        assert np.abs(a - b).max() < 1e-6 * max(1.0, np.abs(a).max())


def test_fixed_centres_warp_is_the_plain_deformation():
    rng = np.random.default_rng(2)
    centres = rng.normal(size=(40, 3))
    points = np.vstack([rng.normal(size=(5000, 3)), centres + 1e-7])
    warp = FixedCentresWarp(centres)
    for _ in range(2):                           # the second time from the kept rows
        targets = centres + 0.1 * rng.normal(size=centres.shape)
        np.testing.assert_allclose(points + warp.displacement(points, targets - centres, key="p"),
                                   deform(points, centres, targets), rtol=0, atol=1e-12)
    assert warp.matches(centres.copy(), "exponential", None)
    assert not warp.matches(centres + 1e-9, "exponential", None)


def test_culled_ray_casting_finds_the_same_hits(scenes):
    scene, *_ = scenes["five"]
    V, T = scene.generic_vertices, scene.triangles
    rng = np.random.default_rng(4)
    centre = V.mean(axis=0)
    size = float(np.ptp(V, axis=0).max())
    origins = centre + 2.0 * size * rng.normal(size=(30, 3))
    aims = V[rng.integers(len(V), size=30)] + 0.02 * size * rng.normal(size=(30, 3))
    directions = aims - origins
    directions[:5] = rng.normal(size=(5, 3))     # some miss
    expected = first_hits(origins, directions, V, T)
    assert np.isfinite(expected).sum() >= 20 and np.isinf(expected).any()
    np.testing.assert_array_equal(first_hits_culled(origins, directions, V, T), expected)



def test_photos_from_one_viewpoint_are_refused_even_with_a_start():
    # The start passed the parallax check once; when it cannot serve (here: its points behind
    # the cameras), the cold fit that takes over checks again and refuses the one-viewpoint pair.
    from core.camera import rodrigues
    from core.errors import InputError

    from synthetic import tiny_scene

    scene = tiny_scene(0)
    cam = scene.cameras[0]
    turn = rodrigues(np.radians([0.0, 2.0, 20.0]))
    other = Camera(turn @ cam.R, turn @ cam.t, cam.focal_px, cam.principal_point, cam.width, cam.height)
    data = scene.points_json()
    first = data["photos"][0]
    names = sorted(first["points"])
    keep = names[::2] + names[1:6:2]
    data["photos"] = [first, dict(first, image="again.png",
                                  points={n: other.project(scene.points3d[n][None])[0].tolist() for n in keep})]
    data["initial"] = None
    good = copy.deepcopy(data)
    good["photos"][1] = dict(scene.points_json()["photos"][1], image="again.png")
    start = fit(parse_points(good), scene.generic)
    centre = np.mean([c.center for c in start.cameras], axis=0)
    start.points3d = {n: 2.0 * centre - p for n, p in start.points3d.items()}
    with pytest.raises(InputError, match="same viewpoint"):
        fit(parse_points(data), scene.generic, start=start)
