"""core.rbf: the seed's "Interpolation" (Pighin et al. 1998, section 3.2)."""
import numpy as np
import pytest

from core.errors import Cancelled, InputError
from core.rbf import KERNELS, SCALED_KERNELS, RBFWarp, default_scale, deform, deform_landmarks


@pytest.fixture
def scene():
    rng = np.random.default_rng(7)
    centres = rng.normal(size=(30, 3)) * [8.0, 10.0, 6.0] + [1.0, -50.0, 3.0]
    displacements = rng.normal(size=(30, 3)) * 0.5
    points = rng.normal(size=(5000, 3)) * [8.0, 10.0, 6.0] + [1.0, -50.0, 3.0]
    return centres, displacements, points


@pytest.mark.parametrize("kernel", sorted(KERNELS))
def test_exact_at_the_centres_and_side_conditions_hold(scene, kernel):
    centres, u, _ = scene
    warp = RBFWarp().fit(centres, u, kernel=kernel)
    np.testing.assert_allclose(warp.displacement(centres), u, atol=1e-9 * np.abs(u).max())
    # sum c_i = 0 and sum c_i p_i^T = 0 (12 conditions), relative to the coefficients' size.
    c = warp.coefficients
    tol = 1e-9 * np.abs(c).max() * np.abs(centres).max()
    np.testing.assert_allclose(c.sum(axis=0), 0.0, atol=tol)
    np.testing.assert_allclose(centres.T @ c, 0.0, atol=tol)
    np.testing.assert_allclose(warp(centres), centres + u, atol=1e-9 * np.abs(u).max())


@pytest.mark.parametrize("kernel", sorted(KERNELS))
def test_affine_fields_are_reproduced_everywhere(scene, kernel):
    centres, _, points = scene
    rng = np.random.default_rng(3)
    M, t = rng.normal(size=(3, 3)) * 0.1, rng.normal(size=3)
    warp = RBFWarp().fit(centres, centres @ M.T + t, kernel=kernel)
    np.testing.assert_allclose(warp.displacement(points), points @ M.T + t, atol=1e-8)
    np.testing.assert_allclose(warp.M, M, atol=1e-9)
    np.testing.assert_allclose(warp.t, t, atol=1e-8)
    np.testing.assert_allclose(warp.coefficients, 0.0, atol=1e-8)


@pytest.mark.parametrize("kernel, scipy_name", [("thin_plate", "thin_plate_spline"), ("linear", "linear"),
                                                ("cubic", "cubic")])
def test_agrees_with_scipy_rbf_interpolator(scene, kernel, scipy_name):
    from scipy.interpolate import RBFInterpolator

    centres, u, points = scene
    ours = RBFWarp().fit(centres, u, kernel=kernel).displacement(points)
    ref = RBFInterpolator(centres, u, kernel=scipy_name, degree=1)(points)
    assert np.abs(ours - ref).max() <= 1e-9 * np.abs(ref).max()


def test_exponential_matches_a_direct_evaluation(scene):
    """The expanded, chunked evaluation equals the textbook sum, kernel exp(-r/s)."""
    centres, u, points = scene
    s = 7.5
    warp = RBFWarp().fit(centres, u, kernel="exponential", scale=s)
    r = np.linalg.norm(points[:, None, :] - centres[None, :, :], axis=2)
    direct = np.exp(-r / s) @ warp.coefficients + points @ warp.M.T + warp.t
    np.testing.assert_allclose(warp.displacement(points), direct, atol=1e-10 * np.abs(direct).max())
    # Points a hair away from a centre: no sqrt-of-rounding error (entries recomputed exactly).
    near = centres + 1e-7
    np.testing.assert_allclose(warp.displacement(near), u, atol=1e-6 * np.abs(u).max())


def test_chunked_evaluation_is_independent_of_chunking(scene, monkeypatch):
    import core.rbf as rbf

    centres, u, points = scene
    warp = RBFWarp().fit(centres, u)
    whole = warp.displacement(points)
    monkeypatch.setattr(rbf, "_CHUNK", 333)
    np.testing.assert_array_almost_equal(warp.displacement(points), whole, decimal=12)


def test_threaded_evaluation_equals_the_serial_one(scene, monkeypatch):
    import threading

    import core.rbf as rbf

    centres, u, points = scene
    monkeypatch.setattr(rbf, "_CHUNK", 500)
    warp = RBFWarp().fit(centres, u, kernel="thin_plate")
    callers = set()
    threaded = warp.displacement(points, workers=3,
                                 progress=lambda f, m: callers.add(threading.get_ident()))
    serial = warp.displacement(points)
    # equal up to rounding, not bit for bit: each thread's work buffers sit at other addresses,
    # and numpy's SIMD loops may take a scalar path for unaligned heads (issue 10)
    np.testing.assert_allclose(threaded, serial, rtol=0, atol=1e-12 * np.abs(serial).max())
    assert callers == {threading.get_ident()}
    with pytest.raises(Cancelled):
        warp.displacement(points, workers=2, progress=lambda f, m: False)


def test_default_scale_is_relative_to_the_extent(scene):
    centres, u, points = scene
    assert default_scale(centres * 10.0) == pytest.approx(10.0 * default_scale(centres))
    # Scaling the whole problem scales the result: units do not matter with the default.
    a = deform(points, centres, centres + u)
    b = deform(points * 10.0, centres * 10.0, (centres + u) * 10.0)
    np.testing.assert_allclose(b, a * 10.0, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("kernel", KERNELS)
def test_what_the_scale_means_for_each_kernel(scene, kernel):
    # A scaled kernel's shape depends on s: 1.5 s moves the deformed points by 6.9 % (exponential,
    # the least) to 50 % (gaussian) of the largest displacement. A scale-free kernel ignores s.
    # Either way s is a length: scaling points, features and s by 10 scales the result by 10
    # (measured within 2.7e-14 of the largest coordinate on an Intel Xeon and 8.2e-14 on an AMD
    # EPYC, cubic the worst: the solve's rounding differs between processors, so the bound is
    # kept well above it; a length that is not scaled with the points shows at 1e-3 or more).
    centres, u, points = scene
    s = default_scale(centres, kernel)
    a = deform(points, centres, centres + u, kernel, scale=s)
    wider = deform(points, centres, centres + u, kernel, scale=1.5 * s)
    moved = np.abs(wider - a).max() / np.abs(u).max()
    if kernel in SCALED_KERNELS:
        assert moved > 0.04, f"{kernel}: the scale changed the result by only {moved:.2g}"
    else:
        assert moved <= 1e-12, f"{kernel} is scale-free but the scale changed the result by {moved:.2g}"
    ten = deform(points * 10.0, centres * 10.0, (centres + u) * 10.0, kernel, scale=10.0 * s)
    assert np.abs(ten - 10.0 * a).max() <= 1e-11 * np.abs(10.0 * a).max()


def test_progress_and_cancel(scene):
    centres, u, points = scene
    seen = []
    RBFWarp().fit(centres, u).displacement(points, progress=lambda f, m: seen.append(f))
    assert seen and seen[-1] == pytest.approx(1.0) and seen == sorted(seen)
    with pytest.raises(Cancelled):
        RBFWarp().fit(centres, u).displacement(points, progress=lambda f, m: False)


def test_degenerate_centres_are_clear_errors(scene):
    centres, u, _ = scene
    with pytest.raises(InputError, match="at least 4 non-coplanar feature points, got 3"):
        RBFWarp().fit(centres[:3], u[:3])
    flat = centres.copy()
    flat[:, 2] = 1.0
    with pytest.raises(InputError, match="coplanar"):
        RBFWarp().fit(flat, u)
    line = np.outer(np.arange(6.0), [1.0, 2.0, 3.0])
    with pytest.raises(InputError, match="collinear"):
        RBFWarp().fit(line, np.zeros((6, 3)))
    twin = centres.copy()
    twin[5] = twin[2]
    names = [f"f{i}" for i in range(len(centres))]
    with pytest.raises(InputError, match="features 'f2' and 'f5' sit at the same position"):
        RBFWarp().fit(twin, u, names=names)
    bad = u.copy()
    bad[4, 1] = np.nan
    with pytest.raises(InputError, match="feature 'f4': displacement is not finite"):
        RBFWarp().fit(centres, bad, names=names)
    with pytest.raises(InputError, match="unknown RBF kernel"):
        RBFWarp().fit(centres, u, kernel="sinc")
    with pytest.raises(InputError, match="scale must be a positive"):
        RBFWarp().fit(centres, u, kernel="exponential", scale=-1.0)
    with pytest.raises(InputError, match="ill-conditioned"):
        RBFWarp().fit(centres, u, kernel="gaussian", scale=1e4)


def test_deform_landmarks_moves_features_onto_targets(scene):
    centres, u, points = scene
    vertices = np.vstack([centres, points])
    landmarks = {f"f{i}": i for i in range(len(centres))}
    targets = {f"f{i}": centres[i] + u[i] for i in range(len(centres))}
    targets["not_on_mesh"] = np.zeros(3)
    out, used = deform_landmarks(vertices, landmarks, targets, kernel="thin_plate")
    assert used == list(landmarks)
    np.testing.assert_array_equal(out[: len(centres)], centres + u)
    assert out.shape == vertices.shape
    with pytest.raises(InputError, match="at least 4 features with both a landmark and a target, found 2"):
        deform_landmarks(vertices, landmarks, {"f0": centres[0], "f1": centres[1]})


@pytest.mark.shared_data
def test_deforming_the_ict_head_toward_an_identity_predicts_the_other_vertices(shared_data):
    """The ICT neutral head warped by its 68 landmarks toward neutral + 3 x identity mode 0:
    the face area must come much closer to the true head than the undeformed neutral."""
    import json

    from core.obj import read_obj

    folder = shared_data("ict_facekit")
    neutral = read_obj(folder / "generic_neutral_mesh.obj").vertices
    subject = neutral + 3.0 * (read_obj(folder / "identity000.obj").vertices - neutral)
    landmarks = json.loads((folder / "vertex_indices.json").read_text())["idx_to_landmark_verts"]
    face = slice(0, 9409)
    before = np.median(np.linalg.norm(subject[face] - neutral[face], axis=1))
    out = deform(neutral[face], neutral[landmarks], subject[landmarks])
    after = np.median(np.linalg.norm(subject[face] - out, axis=1))
    assert after < 0.25 * before
