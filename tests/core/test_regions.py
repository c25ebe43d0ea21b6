"""core.regions: the midline plane of left/right feature pairs and the L/R split weights."""
import numpy as np
import pytest

from core import regions


def test_mirrored_names_pair_left_with_right():
    assert regions.mirror_name("eye_outer_l") == "eye_outer_r"
    assert regions.mirror_name("brow_right") == "brow_left"
    assert regions.mirror_name("left_ear") == "right_ear"
    assert regions.mirror_name("nose_tip") is None
    sides = {"eye_outer_l": "left", "eye_outer_r": "right", "mouth_l": "left", "nose_tip": "centre",
             "cheek_l": "left", "cheek_r": "centre"}
    assert regions.feature_pairs(sides) == [("eye_outer_l", "eye_outer_r")]


def test_the_midline_bisects_mirrored_pairs_of_a_turned_moved_face():
    rng = np.random.default_rng(4)
    left = rng.normal(size=(9, 3)) + np.array([3.0, 0.0, 0.0])
    left[:, 0] = np.abs(left[:, 0]) + 0.5
    right = left * np.array([-1.0, 1.0, 1.0])  # mirrored in x = 0
    a = np.radians(25.0)
    R = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    t = np.array([1.0, -2.0, 0.5])
    point, normal = regions.midline_plane(left @ R.T + t, right @ R.T + t)
    np.testing.assert_allclose(normal, R[:, 0], atol=1e-12)  # the mirror plane's normal, toward the left
    assert abs((point - t) @ normal) < 1e-12
    with pytest.raises(ValueError):
        regions.midline_plane(left[:2], right[:3])


def test_split_weights_are_a_smoothstep_across_the_plane_and_sum_to_one_with_the_other_side():
    x = np.linspace(-2.0, 2.0, 401)
    vertices = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
    w = regions.split_weights(vertices, np.zeros(3), np.array([2.0, 0.0, 0.0]), width=1.0)
    assert np.all(w[x <= -0.5] == 0.0) and np.all(w[x >= 0.5] == 1.0)
    assert w[200] == pytest.approx(0.5) and np.all(np.diff(w) >= 0)
    t = np.clip(0.5 + x, 0, 1)
    np.testing.assert_allclose(w, 3 * t ** 2 - 2 * t ** 3, atol=1e-15)  # independent: the smoothstep
    D = np.random.default_rng(1).normal(size=(401, 3))
    np.testing.assert_allclose(w[:, None] * D + (1 - w)[:, None] * D, D, atol=1e-15)
    with pytest.raises(ValueError, match="positive"):
        regions.split_weights(vertices, np.zeros(3), np.array([1.0, 0.0, 0.0]), width=0.0)
