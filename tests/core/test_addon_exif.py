"""The add-on's EXIF focal length (facesynth_addon/services/exif.py, pure Python, no bpy) on
real JPEGs that Pillow writes with an Exif block, as a phone does (issue 14).

Truth: the 35 mm-equivalent focal length refers to the 36 x 24 mm frame's diagonal
(sqrt(36^2 + 24^2) = 43.27 mm; CIPA DC-008), so f_px = f35 * diagonal_px / 43.27 for any aspect
ratio. The module is loaded from its file (the add-on package needs bpy; this one does not).
"""
import importlib.util
import pathlib

import numpy as np
import pytest
from PIL import Image
from PIL.TiffImagePlugin import IFDRational

EXIF_PY = pathlib.Path(__file__).resolve().parents[2] / "facesynth_addon" / "services" / "exif.py"


@pytest.fixture(scope="module")
def exif():
    spec = importlib.util.spec_from_file_location("facesynth_exif", EXIF_PY)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _phone_jpeg(path, width, height, focal_mm, focal_35):
    image = Image.new("RGB", (width, height), (120, 90, 60))
    tags = Image.Exif()
    exif_ifd = tags.get_ifd(0x8769)
    exif_ifd[0x920A] = IFDRational(round(focal_mm * 100), 100)   # FocalLength, a RATIONAL as cameras write it
    exif_ifd[0xA405] = focal_35          # FocalLengthIn35mmFilm (short)
    image.save(path, "JPEG", exif=tags, quality=80)


@pytest.mark.parametrize("width, height", [(400, 300), (300, 400), (600, 400)])
def test_35mm_equivalent_is_on_the_diagonal(exif, tmp_path, width, height):
    path = tmp_path / "phone.jpg"
    _phone_jpeg(path, width, height, 4.25, 26)
    with Image.open(path) as check:           # Pillow reads back what a phone would write
        assert check.getexif().get_ifd(0x8769)[0xA405] == 26
    mm, sensor_x = exif.focal_from_file(str(path), width, height)
    assert mm == pytest.approx(4.25, rel=1e-9)
    focal_px = mm / sensor_x * width          # how the add-on turns it into pixels (lens / sensor)
    assert focal_px == pytest.approx(26 * np.hypot(width, height) / np.hypot(36.0, 24.0), rel=1e-9)


def test_4_by_3_is_no_longer_taken_as_3_by_2(exif, tmp_path):
    # the old reading (long side = 36 mm) was 26 * 400 / 36 = 288.9 px for a 400 x 300 photo;
    # the diagonal gives 26 * 500 / 43.27 = 300.5 px: 4 % apart
    path = tmp_path / "phone.jpg"
    _phone_jpeg(path, 400, 300, 4.25, 26)
    mm, sensor_x = exif.focal_from_file(str(path), 400, 300)
    assert mm / sensor_x * 400 == pytest.approx(300.46, abs=0.01)


def test_without_the_35mm_value_nothing_is_known(exif, tmp_path):
    path = tmp_path / "plain.jpg"
    image = Image.new("RGB", (40, 30))
    tags = Image.Exif()
    tags.get_ifd(0x8769)[0x920A] = IFDRational(425, 100)
    image.save(path, "JPEG", exif=tags)
    assert exif.focal_from_file(str(path), 40, 30) is None
    Image.new("RGB", (40, 30)).save(tmp_path / "none.jpg", "JPEG")
    assert exif.focal_from_file(str(tmp_path / "none.jpg"), 40, 30) is None
