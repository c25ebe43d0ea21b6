"""Pure numpy drawing for the demo's pictures: lines and markers into (H, W, 3) float images
(rows top-down, pixel coordinates as in FORMATS.md: the centre of the top-left pixel is
(0.5, 0.5)), and pictures side by side. No ``bpy`` here.
"""
import numpy as np


def draw_segments(image, p0, p1, colour, alpha=1.0, step=0.5):
    """Draw the segments p0[i]-p1[i] ((E, 2) pixel coordinates) into ``image`` in place.

    Each segment is sampled every ``step`` pixels and each sample colours the pixel it falls in,
    blended with ``alpha``. Samples outside the image are dropped. Returns the number of pixels
    drawn (with repeats).
    """
    p0 = np.asarray(p0, dtype=np.float64).reshape(-1, 2)
    p1 = np.asarray(p1, dtype=np.float64).reshape(-1, 2)
    finite = np.all(np.isfinite(p0), axis=1) & np.all(np.isfinite(p1), axis=1)
    p0, p1 = p0[finite], p1[finite]
    if len(p0) == 0:
        return 0
    height, width = image.shape[:2]
    length = np.linalg.norm(p1 - p0, axis=1)
    # Segments far larger than the image are outside it or degenerate: clip the sample count.
    counts = np.minimum(np.ceil(length / step).astype(np.int64) + 1, 4 * (width + height))
    seg = np.repeat(np.arange(len(p0)), counts)
    starts = np.cumsum(counts) - counts
    frac = (np.arange(counts.sum()) - np.repeat(starts, counts)) / np.maximum(np.repeat(counts, counts) - 1, 1)
    points = p0[seg] + (p1[seg] - p0[seg]) * frac[:, None]
    cols = np.floor(points[:, 0]).astype(np.int64)
    rows = np.floor(points[:, 1]).astype(np.int64)
    inside = (cols >= 0) & (cols < width) & (rows >= 0) & (rows < height)
    rows, cols = rows[inside], cols[inside]
    colour = np.asarray(colour, dtype=image.dtype)
    image[rows, cols] = (1.0 - alpha) * image[rows, cols] + alpha * colour
    return int(len(rows))


def draw_crosses(image, points, colour, size=3.0):
    """A small + at each point (N, 2)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    dx = np.array([size, 0.0])
    dy = np.array([0.0, size])
    draw_segments(image, points - dx, points + dx, colour)
    draw_segments(image, points - dy, points + dy, colour)


def side_by_side(images, gap=8, background=1.0):
    """Images (H_i, W_i, 3) next to each other, top-aligned, ``gap`` pixels apart."""
    height = max(im.shape[0] for im in images)
    width = sum(im.shape[1] for im in images) + gap * (len(images) - 1)
    out = np.full((height, width, 3), background, dtype=np.float32)
    x = 0
    for im in images:
        out[:im.shape[0], x:x + im.shape[1]] = im[..., :3]
        x += im.shape[1] + gap
    return out
