"""What the Blender tests read pixels with: the sRGB curve written out here (IEC 61966-2-1), not
taken from the core it checks, and a Blender image's pixels as an array (``foreach_get``)."""
import numpy as np


def srgb(linear):
    """The sRGB encoding of linear values (clipped to [0, 1] first)."""
    c = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1.0 / 2.4) - 0.055)


def linear(encoded):
    """The sRGB decoding: encoded values in [0, 1] to linear light."""
    c = np.asarray(encoded, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def image_rgba(image):
    """(height, width, 4) float64 pixels of a Blender image, bottom row first (Blender's order)."""
    pixels = np.empty(image.size[0] * image.size[1] * 4, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    return pixels.reshape(image.size[1], image.size[0], 4).astype(np.float64)
