"""``core.raster.sample_at_texels``: a photo's colours at a list of texels, NaN where the photo
does not see them; its two ways of finding the texels among the seen ones (a table over the
texel numbers, binary search when the numbers are sparse) against a dictionary."""
import numpy as np
import pytest

from core.raster import sample_at_texels, sample_bilinear


@pytest.mark.parametrize("spacing", [1, 1000])  # dense numbers (the table), sparse (searchsorted)
def test_colours_at_texels_are_those_of_the_seen_texels(spacing):
    rng = np.random.default_rng(spacing)
    image = rng.uniform(0, 1, (40, 50, 3)).astype(np.float32)
    numbers = np.arange(0, 5000 * spacing, spacing)
    idx = np.sort(rng.choice(numbers, 1500, replace=False))
    px = rng.uniform(0, 50, (len(idx), 2)).astype(np.float32)
    texels = np.sort(rng.choice(numbers, 2000, replace=False))
    gain = np.array([1.5, 0.5, 2.0], np.float32)
    got = sample_at_texels((idx, px), image, texels, gain)
    at = {int(t): i for i, t in enumerate(idx)}
    seen = np.array([int(t) in at for t in texels])
    assert 200 < seen.sum() < 1000
    assert np.isnan(got[~seen]).all()
    rows = [at[int(t)] for t in texels[seen]]
    truth = sample_bilinear(image, px[rows, 0], px[rows, 1]) * gain
    np.testing.assert_allclose(got[seen], truth, rtol=1e-6)
