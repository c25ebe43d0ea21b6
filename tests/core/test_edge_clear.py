"""``core.texture._edge_clear`` (a dilation by a disk) against the straightforward reference it
replaces in the bake, the Euclidean distance transform: ``_edge_distance(z, tol) > margin``."""
import numpy as np
import pytest

from core.texture import _edge_clear, _edge_distance


def _zbuffer(rng, h=60, w=80):
    """Two overlapping depth ramps with holes: silhouettes, depth jumps and border pixels."""
    y, x = np.mgrid[0:h, 0:w]
    z = 10.0 + 0.01 * x + 0.02 * y
    near = (x - 30) ** 2 + (y - 25) ** 2 < 15 ** 2
    z[near] = 5.0 + 0.01 * y[near]
    z[rng.random((h, w)) < 0.01] = np.inf
    z[:, 70:] = np.inf
    return z


@pytest.mark.parametrize("margin", [0.5, 1.0, 1.4142135, 1.75, 2.0, 2.5, 3.2])
def test_edge_clear_equals_the_distance_transform(margin):
    z = _zbuffer(np.random.default_rng(4))
    ref = _edge_distance(z, 0.5) > margin
    fast = _edge_clear(z, 0.5, margin)
    assert 0.2 < ref.mean() < 0.9  # both sides of the margin occur
    np.testing.assert_array_equal(fast, ref)


def test_no_edges_is_clear_everywhere():
    z = np.full((5, 6), np.inf)
    assert _edge_clear(z, 0.5, 1.7).all() and (_edge_distance(z, 0.5) > 1.7).all()
