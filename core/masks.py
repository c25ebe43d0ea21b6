"""Per-photo masks: which pixels of a photo may give colour to the texture (issue 15).

One rule for every source of a mask (a PNG beside the photos for ``python -m core bake --masks``,
an image painted in Blender): a grey value (colour is taken as grey, ITU-R 601 luma as Pillow's
``convert("L")``) or, where the image has an alpha channel that is not opaque throughout, the
alpha; values of at least 128 of 255 (0.5 and up on a [0, 1] scale) mark where the photo may
be used, darker ones the regions it must not give colour to (hair, glasses, a hand). An alpha
that is 1 everywhere is what a paint program gives by default and says nothing.

    usable = a >= 127.5 / 255   if alpha a is present and min(a) < 1
             y >= 127.5 / 255   otherwise, y = 0.299 R + 0.587 G + 0.114 B

(on 8-bit values: >= 128; the comparison is on the stored, sRGB-encoded values).

Examples
--------
>>> import numpy as np
>>> usable_from_pixels(np.array([[[1.0, 1.0, 1.0], [0.0, 0.0, 0.0]]])).tolist()
[[True, False]]
>>> usable_from_pixels(np.ones((1, 2, 3)), alpha=np.array([[1.0, 0.2]])).tolist()
[[True, False]]
"""
import numpy as np

#: The threshold on [0, 1] values: 8-bit 128 and up.
THRESHOLD = 127.5 / 255.0


def usable_from_pixels(values, alpha=None):
    """(H, W) bool: where a photo may be used, from a mask's values in [0, 1].

    ``values``: (H, W) grey or (H, W, 3+) colour (the first three channels); ``alpha``: (H, W)
    or None. The module docstring gives the rule."""
    values = np.asarray(values, dtype=np.float64)
    if alpha is not None:
        alpha = np.asarray(alpha, dtype=np.float64)
        if alpha.size and alpha.min() < 1.0 - 0.5 / 255.0:
            return alpha >= THRESHOLD
    if values.ndim == 3:
        values = values[..., :3] @ np.array([0.299, 0.587, 0.114])
    return values >= THRESHOLD
