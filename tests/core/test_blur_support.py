"""``core.labelling._blur_support`` (the wide band's Gaussian over the box of a label's region
only) against the straightforward reference it replaces in the bake: scipy's Gaussian of the
whole map. The same floats, inside the box, at its edges and outside it (exact zeros)."""
import numpy as np
import pytest
from scipy import ndimage

from core.labelling import _blur_support


@pytest.mark.parametrize("sigma", [0.3, 1.0, 2.5, 4.0, 7.7])
def test_blur_over_the_support_equals_the_whole_maps(sigma):
    rng = np.random.default_rng(int(sigma * 10))
    for trial in range(40):
        h, w = (int(v) for v in rng.integers(1, 200, 2))
        image = np.zeros((h, w), np.int64)
        for _ in range(int(rng.integers(0, 4))):  # blocks of counts, some at the map's border
            r0, c0 = int(rng.integers(-10, h)), int(rng.integers(-10, w))
            image[max(r0, 0):r0 + int(rng.integers(1, 50)), max(c0, 0):c0 + int(rng.integers(1, 50))] = rng.integers(1, 5)
        ref = ndimage.gaussian_filter(image.astype(np.float32), sigma, mode="constant", truncate=3.0)
        np.testing.assert_array_equal(_blur_support(image, sigma, 3.0), ref)


def test_a_single_count_spreads_as_far_as_the_kernel():
    image = np.zeros((101, 101), np.int64)
    image[50, 50] = 4
    out = _blur_support(image, 4.0, 3.0)
    np.testing.assert_array_equal(out, ndimage.gaussian_filter(image.astype(np.float32), 4.0, mode="constant", truncate=3.0))
    assert out[50, 50 + 12] > 0 and out[50, 50 + 13] == 0  # scipy's radius: int(3 x 4 + 0.5) = 12
