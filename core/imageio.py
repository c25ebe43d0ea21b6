"""Photos in, texture images out, through Pillow (command-line edge only; import lazily).

``read_photo`` returns what ``core.texture`` wants: an (H, W, 3) float32 array in LINEAR light,
oriented as displayed (EXIF orientation applied, FORMATS.md "Image coordinates"). 8-bit images
are taken as sRGB-encoded; 16-bit greyscale PNG/TIFF (Pillow modes I;16*, I) likewise, at full
precision, scaled by 65535; 32-bit float TIFFs (mode F) are taken as linear already. 16-bit
RGB files are read, but Pillow (11.x) hands them over reduced to 8 bits per channel: their
extra precision is lost (a limitation of the reader, not of the texture code). ``write_png`` writes 8-bit sRGB
from linear values (``srgb=True``) or a [0, 1] map as is (coverage, weights), 16-bit on request.
"""
import numpy as np

from .colour import linear_to_srgb, srgb8_to_linear, srgb_to_linear
from .errors import InputError


def _pillow():
    try:
        from PIL import Image, ImageOps
    except ImportError as error:  # pragma: no cover - Pillow is a core command-line dependency
        raise InputError("reading and writing images needs Pillow (pip install Pillow)") from error
    return Image, ImageOps


def read_photo(path):
    """A photo file -> (H, W, 3) float32 linear-light array, as displayed.

    Raises InputError naming the file if it is missing or not an image.
    """
    Image, ImageOps = _pillow()
    try:
        with Image.open(path) as img:
            img.load()
            img = ImageOps.exif_transpose(img)
            mode = img.mode
            if mode in ("I;16", "I;16B", "I;16L", "I"):
                a = np.asarray(img, dtype=np.float64)
                scale = 65535.0 if mode.startswith("I;16") or a.max() > 255 else 255.0
                grey = srgb_to_linear(a / scale).astype(np.float32)
                return np.repeat(grey[..., None], 3, axis=2)
            if mode == "F":
                grey = np.asarray(img, dtype=np.float32)
                return np.repeat(grey[..., None], 3, axis=2)
            if mode in ("RGB;16", "RGBA;16") or getattr(img, "bits", 8) == 16:  # pragma: no cover
                a = np.asarray(img, dtype=np.float64)[..., :3]
                return srgb_to_linear(a / 65535.0).astype(np.float32)
            rgb = np.asarray(img.convert("RGB"), dtype=np.uint8)
            return srgb8_to_linear(rgb)
    except FileNotFoundError:
        raise InputError("photo file not found", source=str(path)) from None
    except OSError as error:
        raise InputError(f"cannot read the image ({error})", source=str(path)) from None


def photo_size(path):
    """(width, height) of an image file as displayed (EXIF orientation applied), cheaply."""
    Image, ImageOps = _pillow()
    try:
        with Image.open(path) as img:
            w, h = img.size
            orientation = img.getexif().get(0x0112, 1)
    except FileNotFoundError:
        raise InputError("photo file not found", source=str(path)) from None
    except OSError as error:
        raise InputError(f"cannot read the image ({error})", source=str(path)) from None
    return (h, w) if orientation in (5, 6, 7, 8) else (w, h)


def encode_png(values, srgb=True, bits=8):
    """PNG bytes of an (H, W, 3) or (H, W) float array in [0, 1] (row 0 at the top).

    ``srgb``: values are linear light and are encoded with the sRGB curve; otherwise written
    as they are (masks, weight maps). ``bits``: 8 or 16 (16 for grey maps only).
    """
    import io

    Image, _ = _pillow()
    a = np.asarray(values, dtype=np.float32)
    a = linear_to_srgb(a) if srgb else np.clip(a, 0.0, 1.0)
    if bits == 16 and a.ndim == 2:
        img = Image.fromarray((a * 65535.0 + 0.5).astype(np.uint16))
    else:
        img = Image.fromarray((a * 255.0 + 0.5).astype(np.uint8))
    buffer = io.BytesIO()
    img.save(buffer, format="PNG")
    return buffer.getvalue()


def write_png(path, values, srgb=True, bits=8):
    """Write ``encode_png(values, srgb, bits)`` to ``path``."""
    with open(path, "wb") as handle:
        handle.write(encode_png(values, srgb, bits))
