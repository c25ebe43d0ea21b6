"""The focal length from a JPEG's EXIF block, without Pillow (Blender does not ship it).

Reads FocalLength (tag 0x920A, mm) and FocalLengthIn35mmFilm (0xA405). The sensor width
along the image's x axis follows from the 35 mm equivalent: a 36 x 24 mm frame has the same
diagonal, so the sensor's long side is 36 * f / f35 mm and its x extent is the long side for a
landscape photo and the short side (2/3 of it, for a 3:2 frame) for a portrait one. Without
the 35 mm value the focal length in pixels is unknown and the fit estimates it.
"""
import struct


def _exif_block(data):
    if data[:2] != b"\xff\xd8":
        return None
    i = 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        length = struct.unpack(">H", data[i + 2:i + 4])[0]
        if marker == 0xE1 and data[i + 4:i + 10] == b"Exif\x00\x00":
            return data[i + 10:i + 2 + length]
        if marker in (0xDA, 0xD9):
            return None
        i += 2 + length
    return None


def read_focal(data):
    """(focal_mm or None, focal_35mm or None) from JPEG bytes."""
    tiff = _exif_block(data)
    if not tiff or len(tiff) < 8:
        return None, None
    endian = "<" if tiff[:2] == b"II" else ">"
    found = {}

    def ifd(offset, depth=0):
        if depth > 3 or offset + 2 > len(tiff):
            return
        count = struct.unpack(endian + "H", tiff[offset:offset + 2])[0]
        for k in range(count):
            entry = offset + 2 + 12 * k
            if entry + 12 > len(tiff):
                return
            tag, kind, n = struct.unpack(endian + "HHI", tiff[entry:entry + 8])
            value = tiff[entry + 8:entry + 12]
            if tag == 0x8769:  # Exif sub-IFD
                ifd(struct.unpack(endian + "I", value)[0], depth + 1)
            elif tag == 0x920A and kind == 5:
                at = struct.unpack(endian + "I", value)[0]
                if at + 8 <= len(tiff):
                    num, den = struct.unpack(endian + "II", tiff[at:at + 8])
                    if den:
                        found["mm"] = num / den
            elif tag == 0xA405 and kind == 3:
                found["35"] = struct.unpack(endian + "H", value[:2])[0]

    ifd(struct.unpack(endian + "I", tiff[4:8])[0])
    mm = found.get("mm") or None
    f35 = found.get("35") or None
    return mm, f35


def focal_from_file(path, width, height):
    """(focal_mm, sensor_width_mm) of a photo, or None when its EXIF does not say."""
    try:
        with open(path, "rb") as handle:
            data = handle.read(256 * 1024)
        mm, f35 = read_focal(data)
    except (OSError, struct.error):
        return None
    if not mm:
        return None
    if f35:
        long_side = 36.0 * mm / f35
        sensor_x = long_side if width >= height else long_side * 2.0 / 3.0
        return mm, sensor_x
    return None  # a focal length without the sensor's size says nothing in pixels
