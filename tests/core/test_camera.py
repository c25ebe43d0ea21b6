import numpy as np
import pytest

from core.camera import Camera, look_at, rodrigues, rotation_angle_deg, rotation_vector, skew


def test_skew_is_the_cross_product():
    v, w = np.array([1.0, -2.0, 0.5]), np.array([0.3, 0.7, -1.1])
    np.testing.assert_allclose(skew(v) @ w, np.cross(v, w))


@pytest.mark.parametrize("m", [[0.1, -0.2, 0.3], [0.0, 0.0, 1e-14], [0.0, 3.1, 0.0], [2.0, 1.0, -0.5]])
def test_rodrigues_is_a_rotation_and_inverts(m):
    R = rodrigues(m)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(rodrigues(rotation_vector(R)), R, atol=1e-9)


def test_projection_follows_formats_md():
    R, t = look_at([0.0, -10.0, 0.0], [0.0, 0.0, 0.0])
    cam = Camera(R, t, 1000.0, [50.0, 40.0], 100, 80)
    # A point above the target (world +z) appears above the centre: smaller v.
    u, v = cam.project(np.array([[0.0, 0.0, 1.0]]))[0]
    assert u == pytest.approx(50.0) and v == pytest.approx(40.0 - 100.0)
    # A point to the world's +x is to the image's right for a camera looking along +y.
    assert cam.project(np.array([[1.0, 0.0, 0.0]]))[0, 0] == pytest.approx(150.0)
    np.testing.assert_allclose(cam.center, [0.0, -10.0, 0.0], atol=1e-12)
    assert rotation_angle_deg(R, R) == pytest.approx(0.0, abs=1e-12)


def _quaternion_rotation(axis, degrees):
    """The rotation by ``degrees`` about ``axis`` from the unit quaternion (cos h, sin h n),
    h = angle / 2 (Shoemake 1985): a construction independent of core.camera's Rodrigues."""
    n = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    h = np.radians(degrees) / 2.0
    w, (x, y, z) = np.cos(h), np.sin(h) * n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


@pytest.mark.parametrize("degrees", [1e-9, 1e-6, 1e-4, 0.01, 0.1, 1.0, 30.0, 90.0, 150.0, 179.0, 179.99,
                                     179.9999, 180.0])
def test_rotation_angle_of_known_rotations(degrees):
    # Every accuracy test and benchmark measures camera errors with this angle, down to 0.01
    # degrees and less. Relative rotations of known angle about random axes, composed with a
    # random rotation: measured worst error 7.1e-14 degrees over 1000 draws per angle (a few ulp
    # of 90 or 180); the arccos of the trace alone was 2.7e-6 degrees off at 1e-9 degrees and
    # 2.1e-6 at 180, and fails here. The bound sits between the two (1e-10), not at 1.5x the
    # rounding, which differs between processors in the last bits.
    rng = np.random.default_rng(int(degrees * 1e4) % 2**32)
    for _ in range(200):
        R_b = _quaternion_rotation(rng.normal(size=3), rng.uniform(0.0, 360.0))
        R_a = _quaternion_rotation(rng.normal(size=3), degrees) @ R_b
        assert abs(rotation_angle_deg(R_a, R_b) - degrees) <= 1e-10
        assert abs(rotation_angle_deg(R_b, R_a) - degrees) <= 1e-10      # the inverse: same angle


def test_rays_pass_through_projected_points():
    R, t = look_at([3.0, -8.0, 2.0], [0.0, 0.0, 0.0])
    cam = Camera(R, t, 800.0, [320.0, 240.0], 640, 480)
    X = np.array([[0.5, 0.2, -0.3], [-1.0, 1.0, 0.4]])
    d = cam.ray_directions(cam.project(X))
    expected = (X - cam.center) / np.linalg.norm(X - cam.center, axis=1, keepdims=True)
    np.testing.assert_allclose(d, expected, atol=1e-12)


def test_any_in_view_counts_a_large_triangle_whose_corners_are_all_outside_the_photo():
    # A 10 x 10 quad 5 in front of a 100 px camera of focal 100 fills the photo and more: its
    # corners project to (-50, -50) .. (150, 150), all outside, its inside covers the photo.
    from core.camera import any_in_view

    cam = Camera(np.eye(3), [0, 0, 0], 100.0, [50, 50], 100, 100)
    quad = np.array([[-5, -5, 5], [5, -5, 5], [5, 5, 5], [-5, 5, 5]], float)
    faces = [[0, 1, 2], [0, 2, 3]]
    assert not any_in_view(quad, [cam])  # by its vertices alone
    assert any_in_view(quad, [cam], faces)
    assert not any_in_view(quad + [0, 0, -10], [cam], faces)  # behind the camera
    assert not any_in_view(quad + [100, 0, 0], [cam], faces)  # beside the photo
    assert any_in_view(np.array([[0.0, 0.0, 5.0]]), [cam])  # one vertex on the axis
