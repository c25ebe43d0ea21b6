"""The focal length from a JPEG's EXIF block, without Pillow (Blender does not ship it).

Reads FocalLength (tag 0x920A, mm) and FocalLengthIn35mmFilm (0xA405). The 35 mm equivalent
is defined on the diagonal (CIPA DC-008, Exif 2.3: the focal length a 36 x 24 mm frame, of
diagonal 43.27 mm, would need for the same angle of view across the diagonal), whatever the
photo's aspect ratio, so its focal length in pixels is

    f_px = f35 * (image diagonal in px) / 43.27,

and the sensor width along the image's x axis that gives it (Blender: lens / sensor_width =
f_px / width) is sensor_x = f * width * 43.27 / (f35 * diagonal px). (Taking the long side as
36 mm is right only for 3:2 photos: 4-8 % off for 4:3 phone photos.) Without the 35 mm value
the focal length in pixels is unknown and the fit estimates it.
"""
import math
import struct

#: Diagonal of the 36 x 24 mm frame the 35 mm equivalent refers to (43.27 mm).
FULL_FRAME_DIAGONAL_MM = math.hypot(36.0, 24.0)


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
    if f35 and width > 0 and height > 0:
        sensor_x = mm * width * FULL_FRAME_DIAGONAL_MM / (f35 * math.hypot(width, height))
        return mm, sensor_x
    return None  # a focal length without the sensor's size says nothing in pixels
