"""sRGB <-> linear light (IEC 61966-2-1).

Photos are stored sRGB-encoded; blending photos is only physically meaningful in linear light,
so the texture code converts photos with ``srgb_to_linear`` on the way in and the command line
writes the result with ``linear_to_srgb`` (issue 5: "blending is done in linear light and
written back as sRGB").

    linear = c / 12.92                      if c <= 0.04045
           = ((c + 0.055) / 1.055) ** 2.4   otherwise

Examples
--------
>>> float(srgb_to_linear(0.5))
0.21404114048223255
>>> float(linear_to_srgb(srgb_to_linear(0.5)))
0.5
"""
import numpy as np


def srgb_to_linear(c):
    """sRGB-encoded values in [0, 1] -> linear light (same shape, float32 for float32 input)."""
    c = np.asarray(c)
    dtype = c.dtype if np.issubdtype(c.dtype, np.floating) else np.float64
    c = np.clip(c.astype(dtype, copy=False), 0.0, 1.0)
    out = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return out.astype(dtype, copy=False)


def linear_to_srgb(x):
    """Linear light in [0, 1] (clipped) -> sRGB-encoded values in [0, 1]."""
    x = np.asarray(x)
    dtype = x.dtype if np.issubdtype(x.dtype, np.floating) else np.float64
    x = np.clip(x.astype(dtype, copy=False), 0.0, 1.0)
    out = np.where(x <= 0.0031308, x * 12.92, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)
    return out.astype(dtype, copy=False)


def srgb8_to_linear(values):
    """uint8 sRGB -> float32 linear through a 256-entry table (fast for whole photos)."""
    return srgb8_table().take(np.asarray(values, dtype=np.uint8))


def srgb8_table():
    """(256,) float32: the linear value of each 8-bit sRGB code, ``srgb_to_linear(i / 255)``
    (made once; a copy, so the caller may keep it)."""
    global _SRGB8_TABLE
    if _SRGB8_TABLE is None:
        _SRGB8_TABLE = srgb_to_linear(np.arange(256, dtype=np.float64) / 255.0).astype(np.float32)
    return _SRGB8_TABLE.copy()


_SRGB8_TABLE = None
