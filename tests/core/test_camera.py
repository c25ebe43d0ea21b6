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
    assert rotation_angle_deg(R, R) == pytest.approx(0.0, abs=1e-6)


def test_rays_pass_through_projected_points():
    R, t = look_at([3.0, -8.0, 2.0], [0.0, 0.0, 0.0])
    cam = Camera(R, t, 800.0, [320.0, 240.0], 640, 480)
    X = np.array([[0.5, 0.2, -0.3], [-1.0, 1.0, 0.4]])
    d = cam.ray_directions(cam.project(X))
    expected = (X - cam.center) / np.linalg.norm(X - cam.center, axis=1, keepdims=True)
    np.testing.assert_allclose(d, expected, atol=1e-12)
