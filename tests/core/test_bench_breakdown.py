"""The held-back check's breakdown stays the same when it is made cheap for large photos
(``bench.leave_one_out_real``: the oracle shift on the face's box, wide Gaussians on blocks, a
large photo compared on the face's box only, the oracle choice on the face's pixels only)."""
import numpy as np
from scipy import ndimage

from bench.leave_one_out_real import (WHOLE_PHOTO_PX, WIDE_SIGMA, masked_lowpass, oracle_selection_psnr,
                                      oracle_shift_psnr, points_in_box, region_masks, working_box)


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


def test_a_large_photo_compared_on_the_face_box_gives_the_whole_photos_figures():
    rng = np.random.default_rng(11)
    H, W = WHOLE_PHOTO_PX + 181, WHOLE_PHOTO_PX - 107
    yy, xx = np.mgrid[0:H, 0:W]
    photo = ndimage.gaussian_filter(rng.random((H, W, 3)), (3, 3, 0)) + (yy / H)[..., None]
    pred = np.roll(photo, 2, 1) + 0.03 * rng.random((H, W, 3))
    face = ((yy - 600) / 250.0) ** 2 + ((xx - 450) / 200.0) ** 2 < 1
    touching = ((yy - 900) / 400.0) ** 2 + ((xx - 700) / 300.0) ** 2 < 1  # the bottom and right edges
    for scale in (1.0, 2.0, 3.0):  # Gaussians of up to 24 px: ndimage's own, exact
        box = working_box(face, scale)
        assert box[0].stop - box[0].start < H and box[1].stop - box[1].start < W  # a crop, not the photo
        # the region's own low-passes (the broad share, the oracle gain field): the widest, 8 scale
        for mask in (face, touching):
            box = working_box(mask, scale)
            for sigma in (2.0 * scale, 8.0 * scale):
                whole = masked_lowpass(photo, mask, sigma)[mask]
                assert np.abs(masked_lowpass(photo[box], mask[box], sigma)[mask[box]] - whole).max() < 1e-9
        # the oracle shift (its windows 4 scale, its shifts 2 scale) away from the photo's edges
        box = working_box(face, scale)
        r, block, step = max(1, int(round(2 * scale))), 2 * int(round(4 * scale)) + 1, max(1, int(round(scale / 2)))
        assert abs(oracle_shift_psnr(pred[box], photo[box], face[box], r, block, step)
                   - _brute_force_shift(pred, photo, face, r, block, step)) < 1e-9
    # wider Gaussians (on blocks, scale 4 and 5: blocks of 4 and 5 px) give the same floats too:
    # the box's corner is on their block grid
    for scale in (4.0, 5.0):
        box = working_box(face, scale)
        assert box[0].start % int(scale) == 0 and box[1].start % int(scale) == 0 and box[0].start > 0
        whole = masked_lowpass(photo, face, 8.0 * scale)[face]
        assert np.abs(masked_lowpass(photo[box], face[box], 8.0 * scale)[face[box]] - whole).max() < 1e-9
        off_grid = (slice(box[0].start + 1, box[0].stop), box[1])
        assert np.abs(masked_lowpass(photo[off_grid], face[off_grid], 8.0 * scale)[face[off_grid]] - whole).max() > 1e-6
    # the breakdown's regions (discs round the named points) in the box are the photo's, cut
    named = {"eye_left_outer": (380.5, 540.0), "eye_right_outer": (530.0, 545.5), "brow_left_outer": (370.0, 480.0),
             "mouth_left": (410.0, 720.0), "nose_tip": (452.0, 640.0)}
    box = working_box(face, 2.0)
    whole = region_masks(face, named, W, H, scale=2.0)
    cut = region_masks(face[box], points_in_box(named, box), box[1].stop - box[1].start, box[0].stop - box[0].start,
                       scale=2.0)
    assert all(np.array_equal(cut[name], whole[name][box]) for name in whole) and whole["eyes"].sum() > 100
    # a photo up to WHOLE_PHOTO_PX a side is compared whole
    small = face[:WHOLE_PHOTO_PX, :WHOLE_PHOTO_PX]
    assert working_box(small, 3.0) == (slice(0, small.shape[0]), slice(0, small.shape[1]))
    # too tight a box changes the figures: the widest low-pass reaches 4 sigma round the region
    rows, cols = np.flatnonzero(face.any(axis=1)), np.flatnonzero(face.any(axis=0))
    tight = (slice(rows[0] - 8, rows[-1] + 9), slice(cols[0] - 8, cols[-1] + 9))
    whole = masked_lowpass(photo, face, 24.0)[face]
    assert np.abs(masked_lowpass(photo[tight], face[tight], 24.0)[face[tight]] - whole).max() > 1e-4


def _brute_force_selection(per_view, valid, fallback, photo, mask):
    # Pixel by pixel: the closest seeing photo (choice); the best point on the segment between
    # the two closest (blend, by a fine search of the segment); the fallback where none sees it.
    choice, blend = [], []
    for y, x in zip(*np.nonzero(mask)):
        seen = [(((c[y, x] - photo[y, x]) ** 2).mean(), c[y, x]) for c, v in zip(per_view, valid) if v[y, x]]
        if not seen:
            e = ((fallback[y, x] - photo[y, x]) ** 2).mean()
            choice.append(e), blend.append(e)
            continue
        seen.sort(key=lambda item: item[0])
        choice.append(seen[0][0])
        if len(seen) < 2:
            blend.append(seen[0][0])
            continue
        a, b = seen[0][1], seen[1][1]
        t = np.linspace(0.0, 1.0, 20001)[:, None]
        blend.append((((a + t * (b - a)) - photo[y, x]) ** 2).mean(axis=1).min())
    to_db = lambda e: 10 * np.log10(1.0 / np.mean(e))
    return to_db(choice), to_db(blend)


def test_the_oracle_choice_on_the_face_pixels_is_the_per_pixel_definition():
    rng = np.random.default_rng(5)
    H, W, K = 24, 19, 4
    photo = rng.random((H, W, 3))
    per_view = [photo + 0.2 * rng.normal(size=(H, W, 3)) for _ in range(K)]
    valid = [rng.random((H, W)) > 0.4 for _ in range(K)]
    fallback = photo + 0.3 * rng.normal(size=(H, W, 3))
    mask = rng.random((H, W)) > 0.3
    truth = _brute_force_selection(per_view, valid, fallback, photo, mask)
    on_images = oracle_selection_psnr(per_view, valid, fallback, photo, mask)
    on_pixels = oracle_selection_psnr([c[mask] for c in per_view], [v[mask] for v in valid], fallback[mask],
                                      photo[mask], np.ones(int(mask.sum()), bool))
    for got in (on_images, on_pixels):
        assert abs(got[0] - truth[0]) < 1e-9 and abs(got[1] - truth[1]) < 1e-6, (got, truth)
    assert truth[1] > truth[0] + 0.1  # blending two photos is scored, not the choice twice
