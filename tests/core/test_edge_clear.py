"""``core.texture._edge_clear`` (a dilation by a disk) against the straightforward reference it
replaces in the bake, the Euclidean distance transform: ``_edge_distance(z, tol) > margin``."""
import numpy as np
import pytest

from core.texture import _clear_depths, _edge_clear, _edge_distance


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


@pytest.mark.parametrize("where", ["inside", "at the border", "empty"])
def test_clear_depths_over_the_mesh_box_equal_those_over_the_whole_buffer(where):
    # The bake's lookup table (edge maps over the mesh's bounding box only) against the edge
    # maps of the whole buffer: the same depths, -inf near edges, +inf where clear and empty.
    z = np.full((90, 120), np.inf)
    rng = np.random.default_rng(7)
    if where == "inside":
        z[20:70, 30:100] = _zbuffer(rng, 50, 70)
    elif where == "at the border":
        z[:50, 40:] = _zbuffer(rng, 50, 80)
    for margin in (1.0, 1.77, 2.5):
        whole = np.where(_edge_clear(z, 0.5, margin), z, -np.inf).astype(np.float32).reshape(-1)
        box = _clear_depths(z, 0.5, margin)
        np.testing.assert_array_equal(box, whole)
        assert where == "empty" or (0.1 < np.isfinite(box).mean() < 0.8 and np.isneginf(box).mean() > 0.02)
