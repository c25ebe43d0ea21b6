"""The refinement's focal bounds (core.bundle ``focal_bounds``): a near-orthographic view does not
measure its focal length; unbounded, the focal and the distance creep out together at a flat
cost; bounded, the focal is held at the range's end, the rest converges, and the bound is
reported. A focal inside its range is untouched by the bounds."""
import numpy as np
import pytest

from core.bundle import adjust, adjust_schur, residuals
from core.camera import look_at


def _scene(distances, focals, seed=0, noise_px=0.3):
    """Points in a head-sized blob (cm) seen by cameras around it at ``distances`` (cm) with
    ``focals`` (px); returns R, t, f, P, cam, pt, xy (noisy observations)."""
    rng = np.random.default_rng(seed)
    P = rng.normal(size=(60, 3)) * [7.0, 8.0, 9.0]
    R, t = [], []
    for k, d in enumerate(distances):
        a = np.radians(-35.0 + 35.0 * k)
        center = d * np.array([np.sin(a), -np.cos(a), 0.1])
        Rk, tk = look_at(center, (0.0, 0.0, 0.0))
        R.append(Rk)
        t.append(tk)
    R, t, f = np.array(R), np.array(t), np.array(focals, dtype=np.float64)
    cam = np.repeat(np.arange(len(R)), len(P))
    pt = np.tile(np.arange(len(P)), len(R))
    xy = residuals(R, t, f, P, cam, pt, np.zeros((len(cam), 2)))[0] + rng.normal(scale=noise_px, size=(len(cam), 2))
    return R, t, f, P, cam, pt, xy


def _perturbed(R, t, f, P, seed=1):
    rng = np.random.default_rng(seed)
    return R, t * (1.0 + 0.02 * rng.normal(size=t.shape)), f * 1.1, P + rng.normal(scale=0.3, size=P.shape)


@pytest.mark.parametrize("solver", [adjust, adjust_schur])
def test_a_far_telephoto_view_holds_its_focal_at_the_bound_and_converges(solver):
    # the third camera: 120 m away with a 3e5 px lens (a 224 px photo's 1000 mm-equivalent end
    # is 7322 px): its perspective is far below the 0.3 px noise, so nothing measures its focal
    R, t, f, P, cam, pt, xy = _scene([60.0, 60.0, 12000.0], [700.0, 700.0, 3.0e5])
    R0, t0, f0, P0 = _perturbed(R, t, f, P)
    f0[2] = 5000.0
    bounds = np.array([[50.0, 7322.0]] * 3)
    free = np.array([False, False, True])
    _, _, fb, _, info = solver(R0, t0, f0, P0, cam, pt, xy, focal_free=free, max_iterations=300,
                               focal_bounds=bounds)
    assert info["converged"]
    assert info["focal_at_bound"] == [False, False, True]
    assert fb[2] == pytest.approx(7322.0, rel=1e-12)  # held exactly at the range's end
    assert fb[0] == f0[0] and fb[1] == f0[1]  # known focal lengths untouched
    # the rest lands where a fit with that focal given lands
    f_given = f0.copy()
    f_given[2] = 7322.0
    _, _, _, _, given = solver(R0, t0, f_given, P0, cam, pt, xy, focal_free=[False] * 3, max_iterations=300)
    assert given["converged"]
    assert info["rms_px"] == pytest.approx(given["rms_px"], rel=1e-6)


@pytest.mark.parametrize("solver", [adjust, adjust_schur])
def test_a_focal_inside_its_range_is_untouched_by_the_bounds(solver):
    R, t, f, P, cam, pt, xy = _scene([60.0, 55.0, 65.0], [700.0, 800.0, 650.0], seed=3)
    R0, t0, f0, P0 = _perturbed(R, t, f, P, seed=4)
    free = np.array([True, True, True])
    args = (R0, t0, f0, P0, cam, pt, xy)
    _, _, fa, _, a = solver(*args, focal_free=free, max_iterations=300)
    _, _, fb, _, b = solver(*args, focal_free=free, max_iterations=300,
                            focal_bounds=np.array([[50.0, 7322.0]] * 3))
    assert a["converged"] and b["converged"] and b["focal_at_bound"] == [False] * 3
    np.testing.assert_allclose(fb, fa, rtol=1e-9)
    # and the focal lengths are measured: within 3 % of the truth (0.3 px noise)
    np.testing.assert_allclose(fb / f, 1.0, atol=0.03)


@pytest.mark.parametrize("solver", [adjust, adjust_schur])
def test_a_focal_that_overshoots_to_a_bound_comes_back_inside(solver):
    # camera 1 starts at 3x the range's end (22,000 px against an 800 px truth): the first step
    # pushes all three focal lengths onto the upper bound. The photos do measure them, so their
    # gradients point back in and the bounds let go; held for good (before), all three ended
    # at 7322 px with 6.3 px rms.
    R, t, f, P, cam, pt, xy = _scene([60.0, 55.0, 65.0], [700.0, 800.0, 650.0], seed=3)
    R0, t0, f0, P0 = _perturbed(R, t, f, P, seed=4)
    f0[1] = 3 * 7322.0
    free = np.array([True, True, True])
    _, _, fb, _, info = solver(R0, t0, f0, P0, cam, pt, xy, focal_free=free, max_iterations=300,
                               focal_bounds=np.array([[50.0, 7322.0]] * 3))
    assert info["converged"] and info["focal_at_bound"] == [False] * 3
    np.testing.assert_allclose(fb / f, 1.0, atol=0.03)  # as measured without the overshoot
    assert info["rms_px"] < 0.4  # 0.26 px: the 0.3 px noise less what the fit absorbs


def test_a_bound_lets_go_only_for_a_gradient_worth_following():
    # _released(g, h, f, lower, E): inward and g^2 / (2 h) > 1e-6 E. At the upper bound (f above
    # the lower one) a positive gradient points in; at the lower bound a negative one.
    from core.bundle import _released

    f, lower, h, cost = np.array([7322.0, 50.0]), np.array([50.0, 50.0]), np.array([4.0, 4.0]), 100.0
    # g^2 / (2 h) = 2e-4 = 2e-6 E: worth it, inward at both ends
    assert _released(np.array([0.04, -0.04]), h, f, lower, cost).tolist() == [True, True]
    # outward at both ends: held
    assert _released(np.array([-0.04, 0.04]), h, f, lower, cost).tolist() == [False, False]
    # inward but noise-sized (g^2 / (2 h) = 5e-9 E): held, so focal_at_bound does not flicker
    assert _released(np.array([1e-3, -1e-3]), h, f, lower, cost).tolist() == [False, False]
