"""The held-back check's breakdown stays the same when it is made cheap for large photos
(``bench.leave_one_out_real``: the oracle shift on the face's box, wide Gaussians on blocks)."""
import numpy as np
from scipy import ndimage

from bench.leave_one_out_real import WIDE_SIGMA, masked_lowpass, oracle_shift_psnr


def _brute_force_shift(pred, photo, mask, radius, block, step):
    # The definition on the whole photo: every shift of the grid, np.roll, no crop.
    best = np.full(mask.shape, np.inf)
    shifts = [s for s in range(-radius, radius + 1) if s % step == 0]
    for dy in shifts:
        for dx in shifts:
            shifted = np.roll(np.roll(pred, dy, 0), dx, 1)
            best = np.minimum(best, ndimage.uniform_filter(((shifted - photo) ** 2).mean(axis=2), block))
    return 10 * np.log10(1.0 / best[mask].mean())


def _scene(H=180, W=150, seed=4):
    rng = np.random.default_rng(seed)
    photo = ndimage.gaussian_filter(rng.random((H, W, 3)), (2, 2, 0))
    # The prediction: the photo 3 px to the right, 2 px down, with noise.
    pred = np.roll(np.roll(photo, 3, 1), 2, 0) + 0.03 * rng.random((H, W, 3))
    yy, xx = np.mgrid[0:H, 0:W]
    inner = ((yy - 90) / 50.0) ** 2 + ((xx - 75) / 40.0) ** 2 < 1
    touching = ((yy - 100) / 85.0) ** 2 + ((xx - 70) / 75.0) ** 2 < 1  # reaches the photo's edges
    return pred, photo, inner, touching


def test_oracle_shift_on_the_face_box_is_the_whole_photos_figure():
    pred, photo, inner, touching = _scene()
    for mask in (inner, touching):
        for radius, block, step in ((2, 9, 1), (4, 17, 1), (6, 13, 3), (5, 11, 2)):
            assert abs(oracle_shift_psnr(pred, photo, mask, radius, block, step)
                       - _brute_force_shift(pred, photo, mask, radius, block, step)) < 1e-9
    # and the shift it is scored on matters: the true shift on the grid or not
    assert oracle_shift_psnr(pred, photo, inner, 3, 9, 1) > oracle_shift_psnr(pred, photo, inner, 3, 9, 2) + 1.0


def test_wide_masked_lowpass_on_blocks_is_the_direct_gaussian():
    rng = np.random.default_rng(7)
    H, W = 703, 517  # not multiples of the blocks
    yy, xx = np.mgrid[0:H, 0:W]
    # fine detail and a ramp down the photo, whose reflection at the edges the blocks must keep
    image = ndimage.gaussian_filter(rng.random((H, W, 3)), (4, 4, 0)) + (yy / H)[..., None]
    inner = ((yy - 330) / 260.0) ** 2 + ((xx - 260) / 200.0) ** 2 < 1
    touching = ((yy - 450) / 300.0) ** 2 + ((xx - 300) / 260.0) ** 2 < 1  # the bottom and right edges
    for mask, sigma in [(m, s) for m in (inner, touching) for s in (WIDE_SIGMA + 1.0, 40.0, 70.0)]:
        weight = ndimage.gaussian_filter(mask.astype(np.float64), sigma)
        direct = ndimage.gaussian_filter(image * mask[..., None], (sigma, sigma, 0)) / np.maximum(weight, 1e-9)[..., None]
        spread = np.abs(direct[mask] - direct[mask].mean(axis=0)).max()
        error = np.abs(masked_lowpass(image, mask, sigma) - direct)[mask].max()
        assert error < 0.002 * spread, (sigma, error, spread)
