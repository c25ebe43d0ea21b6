"""The bake's feather (``core.texture._FeatherCells``: the distance transform on the box of the
visible cells only, from the feature transform in float32) against the straightforward
reference it replaces: scipy's distance transform of the whole coarse map, in float64, rounded
to float32. The same weights to the bit."""
import numpy as np
import pytest
from scipy import ndimage

from core.raster import sample_bilinear
from core.texture import _distance_f32, _FeatherCells, _smoothstep


def _reference_feather(cells, visible, width_texels):
    """The feather as the bake computed it before: the whole map's distance transform."""
    s, block = cells.side, cells.block
    out = np.ones(len(visible), dtype=np.float32)
    if len(visible) == len(cells.index) or len(visible) == 0:
        return out
    seen = np.bincount(cells.crop_cell.take(visible), minlength=s * s + 1)
    inv = (cells.boundary_count > seen)[: s * s].reshape(s, s)
    if not inv.any():  # no invisible cell: no ramp (scipy would measure from beyond a corner)
        return out
    dist = ndimage.distance_transform_edt(~inv).astype(np.float32) * block
    near_cell = (dist < width_texels + 2.0 * block).reshape(-1)
    near = np.flatnonzero(near_cell.take(cells.cell.take(visible)))
    at = visible[near]
    d = sample_bilinear(dist, (cells.cols.take(at) + np.float32(0.5)) / np.float32(block),
                        (cells.rows.take(at) + np.float32(0.5)) / np.float32(block))
    d = np.maximum(d - 0.5 * block, 0.0) if block > 1 else d
    out[near] = _smoothstep(d / max(width_texels, 1e-9))
    return out


@pytest.mark.parametrize("shape", [(512, 512), (37, 300), (1, 9), (300, 2)])
def test_distance_f32_is_scipys_distance_transform_in_float32(shape):
    rng = np.random.default_rng(shape[0] * 1000 + shape[1])
    for density in (0.5, 0.02, 0.0005):
        mask = rng.random(shape) > density
        mask.flat[rng.integers(mask.size)] = False  # at least one feature
        ref = ndimage.distance_transform_edt(mask).astype(np.float32)
        np.testing.assert_array_equal(_distance_f32(mask), ref)


def _island(size, rng):
    """Flat texel indices of a few discs and a band: islands with gaps and borders."""
    y, x = np.divmod(np.arange(size * size), size)
    inside = np.zeros(size * size, bool)
    for _ in range(4):
        cy, cx, r = rng.uniform(0, size, 2).tolist() + [rng.uniform(0.1, 0.35) * size]
        inside |= (y - cy) ** 2 + (x - cx) ** 2 < r * r
    inside |= np.abs(y - 0.8 * size) < 0.03 * size
    return np.flatnonzero(inside)


@pytest.mark.parametrize("size", [256, 1024, 1537])  # block 1, 2 (divides), 3 (does not: a spare strip)
def test_feather_equals_the_whole_map_distance_transform(size):
    # Visible sets like a photo's (a half-plane, one with holes, a disc, a corner, one texel,
    # all but one): the weights of the cropped transform equal the whole map's at every one.
    rng = np.random.default_rng(size)
    index = _island(size, rng)
    cells = _FeatherCells(size, index)
    rows, cols = np.divmod(index, size)
    n = len(index)
    cases = []
    for trial in range(12 if size <= 256 else 3):
        angle, offset = rng.uniform(0, 2 * np.pi), rng.uniform(-0.6, 0.6) * size
        half = np.cos(angle) * (cols - size / 2) + np.sin(angle) * (rows - size / 2) < offset
        cases.append(half)
        cases.append(half & (rng.random(n) > 0.01))
        cy, cx, r = rng.uniform(0, size), rng.uniform(0, size), rng.uniform(0.05, 0.5) * size
        cases.append((rows - cy) ** 2 + (cols - cx) ** 2 < r * r)
    cases.append((rows < 0.1 * size) & (cols < 0.1 * size))
    cases.append(np.arange(n) == n // 2)
    cases.append(np.arange(n) != n // 3)
    checked = 0
    for visible_mask in cases:
        visible = np.flatnonzero(visible_mask)
        for width in (0.04 * size, 0.005 * size, 0.3 * size):
            got = cells.feather(visible, width)
            np.testing.assert_array_equal(got, _reference_feather(cells, visible, width))
            checked += int(((got > 0) & (got < 1)).sum())
    assert checked > 1000  # the ramps were exercised, not only the all-ones interiors


@pytest.mark.parametrize("size", [512, 1024])
def test_feather_sees_an_invisible_island_across_empty_texels(size):
    # Two square islands a gap apart, the left one seen whole: its texels facing the right one
    # ramp by their distance across the gap (empty texels are no boundary). Gaps on both sides
    # of the ramp's reach, width + 2 blocks: the box must hold the other island up to there.
    width = 0.04 * size
    block = max(1, size // 512)
    reach = width + 2 * block
    side = size // 4
    ramped = 0
    for gap in np.unique(np.round(np.linspace(reach - 8 * block, reach + 4 * block, 13)).astype(int)):
        y, x = np.divmod(np.arange(size * size), size)
        left = (y >= side) & (y < 2 * side) & (x >= side) & (x < 2 * side)
        right = (y >= side) & (y < 2 * side) & (x >= 2 * side + gap) & (x < 3 * side + gap)
        index = np.flatnonzero(left | right)
        cells = _FeatherCells(size, index)
        visible = np.flatnonzero(left[index])
        got = cells.feather(visible, width)
        np.testing.assert_array_equal(got, _reference_feather(cells, visible, width))
        ramped += int((got < 1).sum())
    assert ramped > 0


@pytest.mark.parametrize("size", [1025, 2049])
def test_feather_of_texels_beyond_the_cropped_square(size):
    # When the block does not divide the size, the last texel rows and columns lie beyond the
    # coarse square and sample its last cells: visible alone, with a corner, or all but them.
    index = np.arange(size * size)
    cells = _FeatherCells(size, index)
    rows, cols = np.divmod(index, size)
    s, block = cells.side, cells.block
    beyond = (rows >= s * block) | (cols >= s * block)
    assert beyond.any()
    for visible_mask in (beyond, beyond | ((rows < 40) & (cols < 40)), ~beyond,
                         beyond | ((rows > size - 60) & (cols > size - 200))):
        visible = np.flatnonzero(visible_mask)
        for width in (0.04 * size, 0.2 * size):
            np.testing.assert_array_equal(cells.feather(visible, width), _reference_feather(cells, visible, width))
