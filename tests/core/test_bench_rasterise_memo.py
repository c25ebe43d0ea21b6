"""The benchmarks' ``rasterise`` remembers a mesh's rasterisation through a camera, and only
for that same mesh and camera."""
import numpy as np
import pytest

from bench.leave_one_out import rasterise
from core.camera import Camera
from core.raster import rasterise_view


def _scene():
    # A 6 x 6 vertex sheet 10 units in front of a 64 x 48 camera.
    g = np.linspace(-1.0, 1.0, 6)
    V = np.array([(x, y, 0.0) for y in g for x in g])
    T = np.array([(r * 6 + c, r * 6 + c + 1, r * 6 + c + 7) for r in range(5) for c in range(5)]
                 + [(r * 6 + c, r * 6 + c + 7, r * 6 + c + 6) for r in range(5) for c in range(5)])
    cam = Camera(np.eye(3), np.array([0.0, 0.0, 10.0]), 200.0, np.array([32.0, 24.0]), 64, 48)
    return V, T, cam


def test_the_same_mesh_and_camera_give_the_remembered_rasterisation():
    V, T, cam = _scene()
    first = rasterise(V, T, cam)
    again = rasterise(V.copy(), T.copy(), Camera(cam.R, cam.t, cam.focal_px, cam.principal_point, 64, 48))
    assert again[0] is first[0] and again[1] is first[1]
    direct = rasterise_view(V, T, cam, 1)
    assert np.array_equal(first[0], direct[0]) and np.array_equal(first[1], direct[1])
    with pytest.raises(ValueError):  # read-only: a caller cannot spoil the next one's
        first[0][0, 0] = 5


@pytest.mark.parametrize("change", ["vertex", "focal", "translation", "supersample"])
def test_another_mesh_or_camera_is_rasterised_anew(change):
    V, T, cam = _scene()
    before = rasterise(V, T, cam)
    supersample = 1
    if change == "vertex":
        V = V.copy()
        V[7, 0] += 0.3
    elif change == "focal":
        cam = Camera(cam.R, cam.t, 150.0, cam.principal_point, 64, 48)
    elif change == "translation":
        cam = Camera(cam.R, cam.t + [0.2, 0.0, 0.0], cam.focal_px, cam.principal_point, 64, 48)
    else:
        supersample = 2
    after = rasterise(V, T, cam, supersample)
    direct = rasterise_view(V, T, cam, supersample)
    assert np.array_equal(after[0], direct[0]) and np.array_equal(after[1], direct[1])
    assert after[0].shape != before[0].shape or not np.array_equal(after[1], before[1])
