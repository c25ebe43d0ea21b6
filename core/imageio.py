"""Photos in, texture images out, through Pillow (command-line edge only; import lazily).

``read_photo`` returns what ``core.texture`` wants: an (H, W, 3) float32 array in LINEAR light,
oriented as displayed (EXIF orientation applied, FORMATS.md "Image coordinates"), or with
``keep_8bit`` an 8-bit RGB photo as its (H, W, 3) uint8 sRGB values, which the bake linearises
only where it samples (``core.raster.sample_bilinear``). 8-bit images are taken as
sRGB-encoded; 16-bit greyscale PNG/TIFF (Pillow modes I;16*, I) likewise, at full precision,
scaled by 65535; 32-bit float TIFFs (mode F) are taken as linear already. 16-bit
colour PNG/TIFF files are sRGB-encoded too and read at full precision through OpenCV, because
Pillow hands them over reduced to 8 bits per channel. ``write_png`` writes 8-bit sRGB
from linear values (``srgb=True``) or a [0, 1] map as is (coverage, weights), 16-bit on request.
"""
import zlib

import numpy as np

from .colour import linear_to_srgb, linear_to_srgb8, srgb8_to_linear, srgb_to_linear
from .errors import InputError


def _pillow():
    try:
        from PIL import Image, ImageOps
    except ImportError as error:  # pragma: no cover - Pillow is a core command-line dependency
        raise InputError("reading and writing images needs Pillow (pip install Pillow)") from error
    return Image, ImageOps


def read_photo(path, keep_8bit=False):
    """A photo file -> (H, W, 3) float32 linear-light array (or uint8 sRGB), as displayed.

    ``keep_8bit``: an 8-bit RGB (or RGBA, palette, greyscale) photo is returned as (H, W, 3)
    uint8 sRGB-encoded values instead, unconverted: ``core.texture.bake_texture`` takes those
    and linearises only the pixels it samples (a 2000 x 1500 photo is 9 MB so, not 36 MB of
    float32, and 3 million table lookups fewer). 16-bit and float images are float32 linear
    either way.

    Raises InputError naming the file if it is missing or not an image.
    """
    rgb = _plain_png_rgb8(path)
    if rgb is not None:
        return rgb if keep_8bit else srgb8_to_linear(rgb)
    Image, ImageOps = _pillow()
    try:
        with Image.open(path) as img:
            img.load()
            if _is_16_bit_colour(img, path):  # before exif_transpose, whose copy forgets the format
                a = _read_16_bit_colour(path, img.getexif().get(0x0112, 1))
                return srgb_to_linear(a / 65535.0).astype(np.float32)
            # In place: without an orientation to apply, exif_transpose would copy the image.
            ImageOps.exif_transpose(img, in_place=True)
            mode = img.mode
            if mode in ("I;16", "I;16B", "I;16L", "I"):
                a = np.asarray(img, dtype=np.float64)
                scale = 65535.0 if mode.startswith("I;16") or a.max() > 255 else 255.0
                grey = srgb_to_linear(a / scale).astype(np.float32)
                return np.repeat(grey[..., None], 3, axis=2)
            if mode == "F":
                grey = np.asarray(img, dtype=np.float32)
                return np.repeat(grey[..., None], 3, axis=2)
            # (An RGB image as it is: convert("RGB") would copy its 9 MB first.)
            rgb = np.asarray(img if mode == "RGB" else img.convert("RGB"), dtype=np.uint8)
            return rgb if keep_8bit else srgb8_to_linear(rgb)
    except FileNotFoundError:
        raise InputError("image file not found", source=str(path)) from None
    except (OSError, ValueError) as error:  # (Pillow: ValueError for a text chunk beyond its limit)
        raise InputError(f"cannot read the image ({error})", source=str(path)) from None


def _plain_png_rgb8(path):
    """The (H, W, 3) uint8 pixels of a plain 8-bit RGB PNG through libspng (``pyspng``, when
    installed: for every file both read, the same pixels as Pillow's decoder, in about two
    thirds of its time and without its RGBX copy), or None for anything else, which
    ``read_photo`` reads with Pillow (and whose errors it words): another colour type or depth,
    interlaced, an animation (APNG), an orientation Pillow would apply (an eXIf chunk, or the
    text chunks "Raw profile type exif" and "XML:com.adobe.xmp" it also reads one from), more
    pixels than Pillow's decompression-bomb limit, a chunk whose CRC does not match (libspng
    decodes a damaged image stream without complaint), no pyspng.

    More lenient than Pillow in two ways, both with the pixels right: text or ICC chunks beyond
    Pillow's size limit for them, and a zlib checksum that does not match data whose chunk
    CRCs do (only a writer's fault makes one). A 2000 x 1500 photo: 91 -> 58 ms here
    (``docs/benchmarks.md``, "Bake speed").
    """
    try:
        import pyspng
    except ImportError:
        return None
    try:
        with open(path, "rb") as f:
            # The signature and IHDR first: a JPEG or another kind of PNG is not read twice.
            head = f.read(33)
            if len(head) < 33 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
                return None
            width, height = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
            depth, colour, interlace = head[24], head[25], head[28]
            if depth != 8 or colour != 2 or interlace != 0:
                return None
            Image, _ = _pillow()
            if Image.MAX_IMAGE_PIXELS is not None and width * height > Image.MAX_IMAGE_PIXELS:
                return None
            data = head + f.read()
    except OSError:
        return None
    # The chunks (length, type, data, CRC): an orientation sends the photo to Pillow, and so does
    # a CRC that does not match (libspng decodes a damaged image stream without complaint).
    view, at = memoryview(data), 8
    while True:
        if at + 12 > len(data):
            return None  # (truncated)
        length, kind = int.from_bytes(data[at:at + 4], "big"), data[at + 4:at + 8]
        end = at + 8 + length
        if end + 4 > len(data) or zlib.crc32(view[at + 4:end]) != int.from_bytes(data[end:end + 4], "big"):
            return None
        if kind in (b"eXIf", b"acTL", b"fcTL", b"fdAT"):  # an orientation; an animation
            return None
        if kind in (b"tEXt", b"zTXt", b"iTXt") and data[at + 8:end].split(b"\0", 1)[0] in _ORIENTATION_TEXT:
            return None
        if kind == b"IEND":
            break
        at = end + 4
    try:
        rgb = pyspng.load(data, format="RGB")
    except Exception:  # (damaged: Pillow's decoder says what is wrong)
        return None
    if rgb.shape != (height, width, 3) or rgb.dtype != np.uint8:
        return None
    return rgb


# Text chunks Pillow reads an EXIF orientation from (``Image.getexif``: ImageMagick's raw
# profile, and the tiff:Orientation of XMP).
_ORIENTATION_TEXT = (b"Raw profile type exif", b"XML:com.adobe.xmp")


def _is_16_bit_colour(img, path):
    """Whether a colour image has 16 bits per channel (Pillow shows it as 8-bit "RGB")."""
    if img.mode not in ("RGB", "RGBA"):
        return False
    if img.format == "PNG":
        with open(path, "rb") as handle:
            header = handle.read(26)
        return len(header) == 26 and header[24] == 16  # IHDR bit depth
    if img.format == "TIFF":
        bits = img.tag_v2.get(258, (8,))
        return max(bits if isinstance(bits, tuple) else (bits,)) == 16
    return False


def _read_16_bit_colour(path, orientation=1):
    """(H, W, 3) float64 values 0..65535 of a 16-bit colour PNG/TIFF, as displayed."""
    try:
        import cv2
    except ImportError:  # pragma: no cover - a core command-line dependency
        raise InputError("16-bit colour photos need OpenCV (pip install opencv-python-headless)",
                         source=str(path)) from None
    data = np.fromfile(str(path), dtype=np.uint8)
    a = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    if a is None or a.ndim != 3 or a.dtype != np.uint16:
        raise InputError("cannot read the 16-bit colour image", source=str(path))
    rgb = a[..., 2::-1] if a.shape[2] >= 3 else np.repeat(a[..., :1], 3, axis=2)
    from .gallery import apply_orientation

    return apply_orientation(rgb, orientation).astype(np.float64)


def photo_size(path):
    """(width, height) of an image file as displayed (EXIF orientation applied), cheaply."""
    Image, ImageOps = _pillow()
    try:
        with Image.open(path) as img:
            w, h = img.size
            if img.format == "PNG" and "exif" not in img.info:
                # Pillow's PNG getexif() decodes every pixel to look for an eXIf chunk after
                # the image data; walking the chunk headers finds it without decoding.
                orientation = _png_orientation(path)
                if orientation is None:  # in a text chunk: as Pillow reads it (decoding, rarely)
                    orientation = img.getexif().get(0x0112, 1)
            else:
                orientation = img.getexif().get(0x0112, 1)
    except FileNotFoundError:
        raise InputError("image file not found", source=str(path)) from None
    except OSError as error:
        raise InputError(f"cannot read the image ({error})", source=str(path)) from None
    return (h, w) if orientation in (5, 6, 7, 8) else (w, h)


def _png_orientation(path):
    """The EXIF orientation (tag 0x0112) of a PNG's eXIf chunk, 1 without one, None when a
    text chunk Pillow also reads one from is there (``_ORIENTATION_TEXT``: for Pillow to
    read); reads chunk headers only (PNG: 8-byte signature, then chunks of length, type, data,
    CRC), and the keywords of text chunks."""
    import struct

    Image, _ = _pillow()
    with open(path, "rb") as f:
        f.seek(8)
        while True:
            head = f.read(8)
            if len(head) < 8:
                return 1
            length, kind = struct.unpack(">I4s", head)
            if kind == b"eXIf":
                exif = Image.Exif()
                exif.load(f.read(length))
                return exif.get(0x0112, 1)
            if kind == b"IEND":
                return 1
            if kind in (b"tEXt", b"zTXt", b"iTXt"):
                keyword = f.read(min(length, 80))  # (a keyword is 1-79 bytes and a NUL)
                if keyword.split(b"\0", 1)[0] in _ORIENTATION_TEXT:
                    return None
                f.seek(length - len(keyword) + 4, 1)
                continue
            f.seek(length + 4, 1)


def encode_png(values, srgb=True, bits=8):
    """PNG bytes of an (H, W, 3) or (H, W) float array in [0, 1] (row 0 at the top).

    ``srgb``: values are linear light and are encoded with the sRGB curve; otherwise written
    as they are (masks, weight maps). ``bits``: 8 or 16 (16 for grey maps only). zlib level 1
    (``_PNG_LEVEL``), as Blender's default PNG compression (15 %): half the time of Pillow's
    default 6 for files about 15 % larger; the pixels are the same. With zlib's run-length
    strategy (``Z_RLE``, "designed to be almost as fast as Z_HUFFMAN_ONLY, but give better
    compression for PNG image data", zlib's manual): after the PNG filters a baked texture is
    small residuals, which string matching hardly shortens. A 1024^2 bake's texture.png: 117 ->
    77 ms and 2.19 -> 2.02 MB; its coverage.png 158 -> 124 kB (not for palette images, which
    this does not write: there it is larger).
    """
    import io

    Image, _ = _pillow()
    a = np.asarray(values, dtype=np.float32)
    if srgb and bits == 8:
        # The same codes as the float path below, by table (core.colour.linear_to_srgb8).
        img = Image.fromarray(linear_to_srgb8(a))
        buffer = io.BytesIO()
        img.save(buffer, format="PNG", compress_level=_PNG_LEVEL, compress_type=_PNG_STRATEGY)
        return buffer.getvalue()
    a = linear_to_srgb(a) if srgb else np.clip(a, 0.0, 1.0)
    if bits == 16 and a.ndim == 2:
        img = Image.fromarray((a * 65535.0 + 0.5).astype(np.uint16))
    else:
        img = Image.fromarray((a * 255.0 + 0.5).astype(np.uint8))
    buffer = io.BytesIO()
    img.save(buffer, format="PNG", compress_level=_PNG_LEVEL, compress_type=_PNG_STRATEGY)
    return buffer.getvalue()


_PNG_LEVEL = 1
# Pillow's ``compress_type`` (not among its documented PNG options, but read by PngImagePlugin
# and passed by its ZIP encoder to zlib's deflateInit2 as the strategy; Pillow's own default
# for PNG is Z_FILTERED).
_PNG_STRATEGY = zlib.Z_RLE


def write_png(path, values, srgb=True, bits=8):
    """Write ``encode_png(values, srgb, bits)`` to ``path``."""
    with open(path, "wb") as handle:
        handle.write(encode_png(values, srgb, bits))
