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


def linear_to_srgb8(x):
    """Linear light -> 8-bit sRGB codes (uint8), the codes of
    ``(linear_to_srgb(float32 x) * 255 + 0.5).astype(uint8)`` exactly, by table.

    That function of x is a non-decreasing step function, so it is fixed by the 255 float32
    values where it steps up (found once, by bisection over the float32 bit patterns of
    [0, 1], calling the function itself). A value's code is then read from a table over the
    top 17 bits of its float32 pattern (sign, exponent, 8 mantissa bits): where a table cell
    holds a step, one comparison with it decides. Values are clipped to [0, 1] first (as
    ``linear_to_srgb`` does; NaN: code 0). Two thirds of the time of the power function and
    the rounding on a 2048^2 texture.
    """
    x = np.asarray(x, dtype=np.float32)
    table, step_at = _srgb8_steps()
    c = np.fmin(np.fmax(x, np.float32(0.0)), np.float32(1.0))  # (fmax: NaN -> 0)
    np.abs(c, out=c)  # -0.0 -> 0.0 (its bit pattern is the sign bit)
    cell = c.view(np.uint32) >> np.uint32(_CELL_SHIFT)
    codes = table.take(cell)
    codes += c >= step_at.take(cell)  # 0 where the cell holds no step (step_at = +inf)
    return codes


_CELL_SHIFT = 15
_SRGB8_STEPS = None


def _srgb8_steps():
    """(cell -> code of the cell's first value (uint8), cell -> the value where the code steps
    up within the cell, +inf where it does not (float32)), for ``linear_to_srgb8``."""
    global _SRGB8_STEPS
    if _SRGB8_STEPS is not None:
        return _SRGB8_STEPS

    def code(bits):
        v = np.asarray(bits, dtype=np.int64).astype(np.uint32).view(np.float32)
        return (linear_to_srgb(v) * np.float32(255.0) + np.float32(0.5)).astype(np.uint8).astype(np.int64)

    one = int(np.float32(1.0).view(np.uint32))
    # The smallest bit pattern with code >= c, for c = 1 .. 255 (bisection; codes rise with x).
    target = np.arange(1, 256)
    lo, hi = np.zeros(255, np.int64), np.full(255, one, np.int64)
    while (lo < hi).any():
        mid = (lo + hi) // 2
        up = code(mid) >= target
        hi, lo = np.where(up, mid, hi), np.where(up, lo, mid + 1)
    steps = hi
    cells = one >> _CELL_SHIFT
    first = np.arange(cells + 1, dtype=np.int64) << _CELL_SHIFT
    table = code(np.minimum(first, one)).astype(np.uint8)
    step_at = np.full(cells + 1, np.inf, dtype=np.float32)
    owner = steps >> _CELL_SHIFT
    inner = steps > (owner << _CELL_SHIFT)  # a step at a cell's first value is in the table
    if np.any(np.bincount(owner[inner], minlength=cells + 1) > 1):  # pragma: no cover - 8 mantissa bits suffice
        raise AssertionError("two sRGB steps in one table cell")
    step_at[owner[inner]] = steps[inner].astype(np.uint32).view(np.float32)
    _SRGB8_STEPS = (table, step_at)
    return _SRGB8_STEPS
