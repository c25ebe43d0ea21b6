"""view_weights: the seed's V^k(d) = d . d^k - d^l . d^(l+1) over bracketing photos."""
import numpy as np
import pytest

from core.view_dependent import view_weights


def ring(n, elevation=0.0, start=-90.0, stop=90.0):
    az = np.radians(np.linspace(start, stop, n))
    el = np.radians(elevation)
    return np.column_stack([np.sin(az) * np.cos(el), -np.cos(az) * np.cos(el), np.full(n, np.sin(el))])


@pytest.mark.parametrize("dirs", [ring(5), ring(8, start=0, stop=315), np.vstack([ring(4), [[0, -0.5, 0.87]]])])
def test_weights_are_a_partition_and_photos_alone_at_their_own_direction(dirs):
    rng = np.random.default_rng(0)
    for d in rng.normal(size=(200, 3)):
        w = view_weights(d, dirs)
        assert w.shape == (len(dirs),)
        assert np.all(w >= 0) and abs(w.sum() - 1) < 1e-12
    for k, d in enumerate(dirs):
        w = view_weights(d, dirs)
        assert w[k] == 1.0 and np.count_nonzero(w) == 1


def test_only_the_bracketing_pair_counts_and_blend_is_continuous():
    dirs = ring(5)  # azimuths -90, -45, 0, 45, 90
    az = np.radians(np.linspace(-44, -1, 50))
    ws = np.array([view_weights([np.sin(a), -np.cos(a), 0.0], dirs) for a in az])
    assert np.all(ws[:, [0, 3, 4]] == 0)
    assert np.all(np.diff(ws[:, 2]) > 0)  # moving toward photo 2, its weight grows
    assert np.abs(np.diff(ws, axis=0)).max() < 0.1
    mid = view_weights([np.sin(np.radians(-22.5)), -np.cos(np.radians(-22.5)), 0.0], dirs)
    assert np.allclose(mid[[1, 2]], 0.5)


def test_views_from_above_use_the_spherical_triangle():
    dirs = np.vstack([ring(3, start=-60, stop=60), [[0.0, -0.3, 0.95]]])
    d = np.array([0.1, -0.6, 0.6])  # between the frontal photos and the one from above
    w = view_weights(d, dirs)
    assert w[3] > 0
    assert np.count_nonzero(w) <= 3


@pytest.mark.parametrize("dirs", [ring(5), ring(8, start=0, stop=315), np.vstack([ring(4), [[0, -0.5, 0.87]]]),
                                  np.vstack([ring(5, elevation=3.0), ring(3, elevation=-20.0, start=-60, stop=60),
                                             [[0.1, -0.4, 0.9]]])])
def test_the_loop_free_cells_give_the_same_weights(dirs):
    """view_cells + cell_weights (what the Blender node tree evaluates) against view_weights,
    at random directions and at directions near the photos."""
    from core.view_dependent import cell_weights, view_cells

    cells = view_cells(dirs)
    rng = np.random.default_rng(1)
    probes = np.vstack([rng.normal(size=(2000, 3)), dirs[rng.integers(0, len(dirs), 500)] +
                        0.05 * rng.normal(size=(500, 3))])
    worst = max(np.abs(cell_weights(d, cells) - view_weights(d, dirs)).max() for d in probes)
    assert worst < 1e-9, worst


@pytest.mark.parametrize("dirs", [ring(5), ring(8, start=0, stop=315), np.vstack([ring(4), [[0, -0.5, 0.87]]]),
                                  np.vstack([ring(5, elevation=3.0), ring(3, elevation=-20.0, start=-60, stop=60),
                                             [[0.1, -0.4, 0.9]]])])
def test_the_cells_at_many_directions_at_once_give_the_seeds_weights(dirs):
    """cell_weights_many (the renderer's batch of shading points) against view_weights (the
    seed's rule, direction by direction) and cell_weights (the node tree's, one at a time)."""
    from core.view_dependent import cell_weights, cell_weights_many, view_cells

    cells = view_cells(dirs)
    rng = np.random.default_rng(2)
    probes = np.vstack([rng.normal(size=(1500, 3)), dirs[rng.integers(0, len(dirs), 500)] +
                        0.05 * rng.normal(size=(500, 3))])
    many = cell_weights_many(probes, cells)
    assert many.shape == (len(probes), len(dirs))
    assert np.abs(many - np.array([cell_weights(d, cells) for d in probes])).max() < 1e-12
    assert np.abs(many - np.array([view_weights(d, dirs) for d in probes])).max() < 1e-9


def test_the_view_blend_is_the_papers_weighted_mean_fading_into_the_blended_texture():
    """view_blend against the material's formula written out point by point with view_weights:
    C = (sum_k m^k V^k C^k + max(0, m0 - W) B) / max(W, m0), W = sum_k m^k V^k."""
    from core.view_dependent import view_blend, view_cells

    dirs = ring(5, elevation=4.0, start=-60, stop=60)
    rng = np.random.default_rng(3)
    n = 400
    d = rng.normal(size=(n, 3)) * 0.3 + [0.0, -1.0, 0.0]
    C = rng.uniform(size=(len(dirs), n, 3))
    m = rng.uniform(size=(len(dirs), n)) * (rng.uniform(size=(len(dirs), n)) > 0.3)  # zeros: unseen
    m[:, :40] *= 0.05                                                                  # faint: fades into B
    B = rng.uniform(size=(n, 3))
    out = view_blend(d, C, m, B, view_cells(dirs), soft_weight=0.1)
    expected = np.empty((n, 3))
    for i in range(n):
        V = view_weights(d[i], dirs)
        W = float((m[:, i] * V).sum())
        expected[i] = ((m[:, i] * V) @ C[:, i] + max(0.0, 0.1 - W) * B[i]) / max(W, 0.1)
    assert np.abs(out - expected).max() < 1e-9
    # Where the photos' colours are 0 the colour is all B's share, (m0 - W) / m0 B where W < m0.
    dark = view_blend(d, np.zeros_like(C), m, B, view_cells(dirs), soft_weight=0.1)
    W = np.array([(m[:, i] * view_weights(d[i], dirs)).sum() for i in range(n)])
    faint = W < 0.1
    assert faint.sum() > 10
    assert np.abs(dark[faint] - ((0.1 - W[faint]) / 0.1)[:, None] * B[faint]).max() < 1e-9
    assert np.abs(dark[~faint]).max() == 0.0


def _direction(az_deg, el_deg):
    a, e = np.radians(az_deg), np.radians(el_deg)
    return np.array([np.sin(a) * np.cos(e), -np.cos(a) * np.cos(e), np.sin(e)])


def test_a_ring_of_photos_at_slightly_different_heights_is_blended_by_the_bracketing_pair():
    """Photos taken around the head at heights several degrees apart (within RING_BAND_DEG) are
    one ring: a view between two neighbours takes those two, never a thin triangle that reaches
    a photo far to the side."""
    from core.view_dependent import cell_weights_many, rings, view_cells

    az = np.linspace(-60.0, 60.0, 8)
    el = [-5.3, 6.5, -6.4, 5.8, -7.0, 5.5, -6.9, 5.7]
    dirs = np.array([_direction(a, e) for a, e in zip(az, el)])
    assert rings(dirs).tolist() == [0] * 8
    cells = view_cells(dirs)
    assert cells["triangles"] == []
    for i in range(7):
        for t in (0.25, 0.5, 0.75):
            d = _direction((1 - t) * az[i] + t * az[i + 1], (1 - t) * el[i] + t * el[i + 1])
            w = view_weights(d, dirs)
            assert set(np.flatnonzero(w)) <= {i, i + 1}, (i, t, w.round(2))
            assert np.abs(cell_weights_many(d[None], cells)[0] - w).max() < 1e-12


@pytest.mark.parametrize("height", [20.0, 30.0, 45.0, 60.0])
def test_a_photo_above_the_ring_makes_triangles_with_its_neighbours_on_the_ring(height):
    """A ring of 8 (heights -7..+7 degrees) and one photo above it at azimuth 0: views on the
    ring take the photos near them, most the nearest, never one 30 degrees away nor the photo
    above; views between the ring and the photo above take the triangle of that photo and the
    two ring photos below it (the seed's V^k gives the far corner weight only past the
    corners' own closeness, so high up)."""
    from core.view_dependent import cell_weights_many, rings, view_cells

    az = np.linspace(-60.0, 60.0, 8)   # ring photos 3 and 4 at -8.6 and +8.6 degrees
    el = [-5.3, 6.5, -6.4, 5.8, -7.0, 5.5, -6.9, 5.7]
    dirs = np.array([_direction(a, e) for a, e in zip(az, el)] + [_direction(0.0, height)])
    assert rings(dirs).tolist() == [0] * 8 + [-1]
    cells = view_cells(dirs)
    assert cells["triangles"]
    for a in (-7.0, -4.0, 0.0, 4.0, 7.0):  # on the ring, near photos 3 and 4
        d = _direction(a, 0.0)
        w = view_weights(d, dirs)
        angles = np.degrees(np.arccos(np.clip(dirs @ d, -1, 1)))
        assert np.argmax(w) == np.argmin(angles), (a, w.round(2))   # the nearest photo counts most
        assert w[angles > 30.0].sum() == 0 and w[8] < 0.05, (a, w.round(3))
    for a, e in ((0.0, 0.8 * height), (-3.0, 0.75 * height), (3.0, 0.85 * height)):
        d = _direction(a, e)
        w = view_weights(d, dirs)
        assert w[8] > 0 and set(np.flatnonzero(w)) <= {3, 4, 8}, (a, e, w.round(2))
        assert np.abs(cell_weights_many(d[None], cells)[0] - w).max() < 1e-9


def test_two_rows_of_photos_keep_their_triangles_across_the_rows():
    """Rows at 0 and 25 degrees, 15 degrees apart in azimuth: each row a ring; a view just above
    the lower row between two of its photos takes those two."""
    from core.view_dependent import rings

    dirs = np.array([_direction(a, e) for e in (0.0, 25.0) for a in range(-45, 46, 15)])
    assert rings(dirs).tolist() == [0] * 7 + [1] * 7
    w = view_weights(_direction(7.5, 3.0), dirs)
    assert set(np.flatnonzero(w)) == {3, 4}, w.round(2)
    assert np.allclose(w[[3, 4]], 0.5)