"""core.labelling: the photo labelling's optimiser against brute force, and its parts."""
import itertools

import numpy as np
import pytest

from core.labelling import (_expand, band_weights, label_triangles, labelling_energy, seam_triangles,
                            triangle_adjacency)


def _strip(n):
    """Triangles of a 1 x n strip of quads (2n triangles), vertices (0..n) x (0, 1)."""
    tris = []
    for i in range(n):
        a, b, c, d = i, i + 1, n + 2 + i, n + 1 + i
        tris += [[a, b, c], [a, c, d]]
    return np.array(tris)


@pytest.mark.parametrize("seed", range(6))
def test_two_photo_labelling_is_the_global_minimum(seed):
    # With two photos the seam term is submodular, so one expansion is an exact minimum cut:
    # compare with every one of the 2^12 labellings.
    rng = np.random.default_rng(seed)
    T = _strip(6)
    pairs = triangle_adjacency(T)
    M = len(T)
    cost = rng.uniform(0, 1, (M, 2))
    cost[rng.random((M, 2)) < 0.1] = np.inf
    cost[np.isinf(cost).all(axis=1), 0] = 0.5
    dis = rng.uniform(0, 1, (M, 2, 2))
    dis = (dis + dis.transpose(0, 2, 1)) / 2
    dis[:, [0, 1], [0, 1]] = 0.0
    labels = label_triangles(cost, pairs, dis, smoothness=0.4, contrast=2.0)
    best = min(labelling_energy(np.array(l), cost, pairs, dis, 0.4, 2.0)
               for l in itertools.product((0, 1), repeat=M)
               if np.isfinite(cost[np.arange(M), list(l)]).all())
    assert labelling_energy(labels, cost, pairs, dis, 0.4, 2.0) == pytest.approx(best, abs=1e-2)


def test_seam_avoids_where_the_photos_disagree():
    # Photo 0 is better on the left, photo 1 on the right, about equally good in the middle;
    # the photos disagree (a misregistered eye) over the middle four triangles.
    T = _strip(10)
    pairs = triangle_adjacency(T)
    x = np.repeat(np.arange(10), 2)
    cost = np.column_stack([np.clip((x - 4.5) * 0.05, 0, None), np.clip((4.5 - x) * 0.05, 0, None)])
    dis = np.zeros((20, 2, 2))
    middle = (x >= 4) & (x <= 5)
    dis[middle, 0, 1] = dis[middle, 1, 0] = 0.5
    plain = label_triangles(cost, pairs, None, smoothness=0.3)
    aware = label_triangles(cost, pairs, dis, smoothness=0.3, contrast=10.0)
    seam = lambda l: {int(x[t]) for t, u in pairs if l[t] != l[u]} | {int(x[u]) for t, u in pairs if l[t] != l[u]}
    assert seam(plain) & {4, 5}  # without the contrast term the seam runs through the middle
    assert not seam(aware) & {4, 5}
    assert len({(t, u) for t, u in pairs if aware[t] != aware[u]}) == 1  # one seam edge, no speckle


def test_triangles_no_photo_may_take_stay_unlabelled():
    cost = np.array([[0.0, np.inf], [np.inf, np.inf], [np.inf, 0.0]])
    labels = label_triangles(cost, np.array([[0, 1], [1, 2]]))
    assert labels.tolist() == [0, -1, 1]


def test_seam_band_is_a_narrow_ramp():
    size = 32
    index = np.arange(size * size)
    cols = index % size
    label = (cols >= 16).astype(np.int64)
    h = band_weights(size, index, label, 2, band=1.0)
    row = h[1].reshape(size, size)[10]
    assert np.allclose(h.sum(axis=0), 1.0, atol=1e-5)
    assert row[:13].max() == 0 and row[19:].min() == 1  # only within 2 texels of the seam
    assert 0.2 < row[15] < 0.5 and 0.5 < row[16] < 0.8


def test_seam_triangles_share_a_vertex_with_another_label():
    T = _strip(4)
    labels = np.array([0, 0, 0, 0, 1, 1, 1, 1])
    near = seam_triangles(T, labels)
    assert near.tolist() == [False, False, True, True, True, True, False, False]


@pytest.mark.parametrize("seed", range(8))
def test_an_expansion_move_is_the_best_of_all_moves_to_its_label(seed):
    # Three photos, Potts seams (a metric: every expansion move is an exact minimum cut). The
    # move to alpha, against every one of the moves that give some of the triangles that may
    # take alpha the label alpha: the same energy. Triangles without a label and triangles
    # alpha may not label stay as they are.
    rng = np.random.default_rng(100 + seed)
    T = _strip(6)
    pairs = triangle_adjacency(T)
    M, K = len(T), 3
    cost = rng.uniform(0, 1, (M, K))
    cost[rng.random((M, K)) < 0.2] = np.inf
    cost[0] = np.inf  # no photo may label triangle 0
    valid = np.isfinite(cost)
    labels = np.array([rng.choice(np.flatnonzero(v)) if v.any() else -1 for v in valid])
    for alpha in range(K):
        moved = _expand(labels, alpha, cost, pairs, None, 0.4, 0.0)
        assert np.all((moved == labels) | (moved == alpha))
        assert np.all(moved[~valid[:, alpha]] == labels[~valid[:, alpha]])
        free = np.flatnonzero(valid[:, alpha] & (labels >= 0) & (labels != alpha))
        best = np.inf
        for take in itertools.product((False, True), repeat=len(free)):
            trial = labels.copy()
            trial[free[list(take)]] = alpha
            best = min(best, labelling_energy(trial, cost, pairs, None, 0.4, 0.0))
        # Measured: equal (the capacities, integers at 1/1000 of the energy's unit, could in
        # principle pick a move a few thousandths worse; none here does).
        assert labelling_energy(moved, cost, pairs, None, 0.4, 0.0) == pytest.approx(best, abs=1e-6)


def test_triangle_statistics_against_their_definitions():
    # Two triangles, two photos, six subsample texels with known colours (photo 1 does not see
    # texel 5): the colour spread std(lum) / (mean(lum) + 0.02) per triangle and photo, and the
    # disagreement sum |c_a - c_b| / (sum (c_a + c_b) / 2 + 0.06 n) over the texels both see,
    # written out here from triangle_statistics' docstring; the same from float64 colours, from
    # float32 ones and from colour_rows' form of them.
    from core.labelling import colour_rows, triangle_statistics

    texel_triangle = np.array([0, 0, 0, 1, 1, 1])
    weights = np.ones((2, 6))
    sub = np.arange(6)
    a = np.array([[0.2, 0.3, 0.4], [0.5, 0.5, 0.5], [0.1, 0.2, 0.9], [0.6, 0.1, 0.2], [0.3, 0.3, 0.3], [0.8, 0.7, 0.6]])
    b = a * [[1.1], [0.9], [1.0], [1.2], [0.7], [1.0]]
    b[5] = np.nan
    colours = np.stack([a, b])
    expected_spread = np.zeros((2, 2))
    expected_disagreement = np.zeros(2)
    for t, texels in enumerate(([0, 1, 2], [3, 4, 5])):
        for k in range(2):
            seen = [i for i in texels if not np.isnan(colours[k, i, 0])]
            lum = colours[k, seen].mean(axis=1)
            expected_spread[t, k] = lum.std() / (lum.mean() + 0.02)
        both = [i for i in texels if not np.isnan(b[i, 0])]
        expected_disagreement[t] = min(1.0, np.abs(a[both] - b[both]).sum()
                                       / ((a[both] + b[both]).sum() / 2 + 0.06 * len(both)))
    for given, tolerance in ((colours, 1e-12), (colours.astype(np.float32), 1e-6),
                             (colour_rows(colours.astype(np.float32)), 1e-6)):
        _, _, spread, disagreement = triangle_statistics(texel_triangle, 2, weights, sub, given)
        assert np.allclose(spread, expected_spread, rtol=0, atol=tolerance)
        assert np.allclose(disagreement[:, 0, 1], expected_disagreement, rtol=0, atol=tolerance)
        assert np.allclose(disagreement[:, 1, 0], disagreement[:, 0, 1]) and (disagreement[:, [0, 1], [0, 1]] == 0).all()
