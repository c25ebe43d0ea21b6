"""``core.imageio.photo_size`` reads a PNG's EXIF orientation from its chunk headers, without
decoding the pixels (the bake checks every photo's size before reading any): the answer must be
the one Pillow's full decode gives, wherever the eXIf chunk lies."""
import struct

import numpy as np
from PIL import Image

from core.imageio import photo_size, read_photo


def _png_with_orientation(path, orientation, exif_after_data=False):
    exif = Image.Exif()
    exif[0x0112] = orientation
    Image.fromarray(np.zeros((10, 20, 3), np.uint8)).save(path, exif=exif.tobytes())
    if exif_after_data:
        data = path.read_bytes()
        chunks, i = [], 8
        while i < len(data):
            (length,) = struct.unpack(">I", data[i:i + 4])
            chunks.append(data[i:i + 12 + length])
            i += 12 + length
        ex = [c for c in chunks if c[4:8] == b"eXIf"]
        rest = [c for c in chunks if c[4:8] != b"eXIf"]
        path.write_bytes(data[:8] + b"".join(rest[:-1] + ex + rest[-1:]))


def test_png_orientation_before_and_after_the_image_data(tmp_path):
    for after in (False, True):
        for orientation, expected in ((1, (20, 10)), (6, (10, 20)), (3, (20, 10)), (8, (10, 20))):
            path = tmp_path / f"o{orientation}_{after}.png"
            _png_with_orientation(path, orientation, after)
            with Image.open(path) as img:
                assert img.getexif().get(0x0112, 1) == orientation  # the file is as meant
            assert photo_size(path) == expected
            h, w = read_photo(path).shape[:2]
            assert (w, h) == expected


def test_png_without_exif(tmp_path):
    path = tmp_path / "plain.png"
    Image.fromarray(np.zeros((7, 9), np.uint8)).save(path)
    assert photo_size(path) == (9, 7)
