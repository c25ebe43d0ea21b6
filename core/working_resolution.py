"""The working resolution of the steps that compare the head with a photo pixel by pixel.

A photo of a few megapixels holds the face in more pixels than the steps that measure it need:
the camera alignment (``core.camera_align``), the refinement's patches (``core.refine``) and the
smoothness choice's predictions (``core.refine_smoothness``) were designed and measured on photos
where the head is a few hundred pixels across (docs/benchmarks.md: the dry run's 600 x 800 renders
show it 695 pixels tall), and their cost grows with the pixels (one camera aligned at 1800 x 2400:
43 s at full resolution, 6.9 s at the working one). Each works on the photo averaged over b x b
blocks, b the smallest integer at which the head's footprint is at most ``WORKING_FOOTPRINT_PX``
across (so 400-800 pixels: a head of 801 pixels is worked at 401), through the camera scaled to
match. The bake itself samples the photos at full resolution.
Working coarser costs detail: at half that (block 2 on the 600 x 800 renders) the refinement
predicted a left-out photo 0.16-0.25 dB worse (docs/benchmarks.md, "Photos of a few megapixels").

Block averages and the scaled camera agree exactly: block i averages the full-resolution pixels
b i ... b i + b - 1, whose centres (pixel j's at j + 0.5) average to b (i + 0.5); dividing the
focal length and the principal point by b maps that point to the block's own centre, i + 0.5.

Examples
--------
>>> block_mean(np.arange(16.0).reshape(4, 4), 2).tolist()
[[2.5, 4.5], [10.5, 12.5]]
"""
import copy

import numpy as np

#: The head's footprint (its projected bounding box's longer side) at the working resolution, at
#: most, in pixels: the dry run's renders (the head 695 pixels tall) stay at full resolution.
WORKING_FOOTPRINT_PX = 800


def block_mean(image, s):
    """Block average by s x s (the ragged edge cropped): level-s pixel centres sit at the
    full-resolution coordinate s (i + 0.5), so the camera scaled by 1/s maps onto them exactly."""
    if s == 1:
        return image
    h, w = image.shape[0] // s, image.shape[1] // s
    return image[: h * s, : w * s].reshape(h, s, w, s, *image.shape[2:]).mean(axis=(1, 3))


def scaled(cam, s):
    """The camera of pyramid level s (focal length and principal point divided by s)."""
    out = copy.deepcopy(cam)
    out.focal_px = cam.focal_px / s
    out.principal_point = cam.principal_point / s
    out.width, out.height = cam.width // s, cam.height // s
    return out


def working_block(vertices, cam, footprint_px=WORKING_FOOTPRINT_PX):
    """The block size of the working resolution: the smallest integer b at which the head's
    footprint in ``cam`` (the bounding box of its vertices in front of the camera, clipped to the
    photo) is at most ``footprint_px`` pixels across.

    >>> from core.camera import Camera
    >>> cam = Camera(np.eye(3), [0.0, 0.0, 10.0], 1000.0, [1000.0, 1000.0], 2000, 2000)
    >>> working_block(np.array([[-1.0, -1, 0], [1, 1, 0]]), cam)  # 200 pixels across
    1
    >>> working_block(np.array([[-10.0, -10, 0], [10, 10, 0]]), cam)  # the whole photo: 2000
    3
    """
    xc = cam.to_camera(vertices)
    front = xc[:, 2] > 0
    if not front.any():
        return 1
    px = cam.focal_px * xc[front, :2] / xc[front, 2:3] + cam.principal_point
    low = np.clip(px.min(axis=0), 0, [cam.width, cam.height])
    high = np.clip(px.max(axis=0), 0, [cam.width, cam.height])
    return max(1, int(np.ceil(float((high - low).max()) / footprint_px)))


def working_photo(vertices, cam, image):
    """``(camera, image, b)`` at the working resolution: b from ``working_block``, the camera scaled,
    the image block-averaged (at b = 1 the inputs themselves)."""
    b = working_block(vertices, cam)
    if b == 1:
        return cam, image, 1
    return scaled(cam, b), block_mean(np.asarray(image), b), b


def working_mask(mask, b, at_least):
    """A bool mask at block b: True where at least ``at_least`` of its block was (None stays None):
    1.0 for where a photo may be used (a block touching a hand is left out), 0.5 for a
    foreground's outline (it stays where it was, to half a block)."""
    if mask is None or b == 1:
        return mask
    return block_mean(np.asarray(mask, np.float64), b) >= at_least
