"""Plain 8-bit RGB PNG photos through libspng (``core.imageio._plain_png_rgb8``, issue 15
"Faster bake"): the same pixels as Pillow, the independent decoder ``read_photo`` uses for every
other photo, and every PNG it cannot read the same way (an orientation, other colour types,
damage) left to Pillow."""
import os
import zlib

import numpy as np
import pytest
from PIL import Image, PngImagePlugin

from core import imageio
from core.errors import InputError
from core.imageio import read_photo

try:
    import pyspng
except ImportError:  # a user's machine without the optional decoder: Pillow reads every photo
    pyspng = None
    if os.environ.get("CI"):
        raise  # requirements/core.txt installs it: its absence in CI is a broken environment


def _pillow_pixels(path):
    """What the photo shows, by Pillow alone: decoded, EXIF orientation applied, as RGB."""
    from PIL import ImageOps

    with Image.open(path) as img:
        return np.asarray(ImageOps.exif_transpose(img).convert("RGB"))


def _noise(h=61, w=83, seed=0, smooth=False):
    rng = np.random.default_rng(seed)
    a = rng.integers(0, 256, size=(h, w, 3)).astype(np.uint8)
    if smooth:  # long runs: the encoder picks other row filters than for noise
        a = np.repeat(np.repeat(a[::8, ::8], 8, axis=0), 8, axis=1)[:h, :w]
    return np.ascontiguousarray(a)


@pytest.fixture
def decoded(monkeypatch):
    """The calls that went to libspng."""
    calls = []
    if pyspng is not None:
        load = pyspng.load

        def counting(data, format=None):
            calls.append(format)
            return load(data, format=format)

        monkeypatch.setattr(pyspng, "load", counting)
    return calls


def _save(path, array, **options):
    Image.fromarray(array).save(path, format="PNG", **options)
    return path


@pytest.mark.parametrize("kind", ["noise", "smooth", "level 9", "level 0", "text chunk", "transparent colour"])
def test_plain_rgb_pngs_read_through_libspng_as_pillow_reads_them(tmp_path, decoded, kind):
    if pyspng is None:
        pytest.skip("pyspng is not installed (optional): Pillow reads every photo")
    a = _noise(smooth=kind == "smooth")
    options = {"level 9": {"compress_level": 9}, "level 0": {"compress_level": 0},
               "transparent colour": {"transparency": (1, 2, 3)}}.get(kind, {})
    if kind == "text chunk":
        info = PngImagePlugin.PngInfo()
        info.add_text("Software", "a renderer")
        options = {"pnginfo": info}
    path = _save(tmp_path / "photo.png", a, **options)
    got = read_photo(path, keep_8bit=True)
    np.testing.assert_array_equal(got, _pillow_pixels(path))
    np.testing.assert_array_equal(got, a)
    assert decoded == ["RGB"]
    # and linearised as the Pillow path linearises
    np.testing.assert_array_equal(read_photo(path), imageio.srgb8_to_linear(a))


def test_a_photo_of_the_bake_benchmarks_size_reads_the_same(tmp_path, decoded):
    if pyspng is None:
        pytest.skip("pyspng is not installed (optional): Pillow reads every photo")
    path = _save(tmp_path / "photo.png", _noise(1500, 2000, seed=3))
    np.testing.assert_array_equal(read_photo(path, keep_8bit=True), _pillow_pixels(path))
    assert decoded == ["RGB"]


def _exif(orientation):
    exif = Image.Exif()
    exif[0x0112] = orientation
    return exif


_XMP = ('<x:xmpmeta xmlns:x="adobe:ns:meta/"><rdf:RDF xmlns:rdf="http://www.w3.org/1999/02/22-rdf-syntax-ns#">'
        '<rdf:Description xmlns:tiff="http://ns.adobe.com/tiff/1.0/" tiff:Orientation="6"/></rdf:RDF></x:xmpmeta>')


@pytest.mark.parametrize("kind", ["eXIf", "raw profile", "XMP", "animated", "RGBA", "grey", "palette", "16-bit grey"])
def test_pngs_libspng_would_read_differently_go_to_pillow(tmp_path, decoded, kind):
    a = _noise()
    path = tmp_path / "photo.png"
    if kind == "eXIf":
        _save(path, a, exif=_exif(6))
    elif kind == "raw profile":
        # ImageMagick's way of storing EXIF in a PNG, which Pillow reads an orientation from too
        raw = _exif(8).tobytes()
        info = PngImagePlugin.PngInfo()
        info.add_text("Raw profile type exif", f"\nexif\n{len(raw):8d}\n" + raw.hex())
        _save(path, a, pnginfo=info)
    elif kind == "XMP":
        info = PngImagePlugin.PngInfo()
        info.add_itxt("XML:com.adobe.xmp", _XMP)
        _save(path, a, pnginfo=info)
    elif kind == "animated":
        frames = [Image.fromarray(a), Image.fromarray(255 - a), Image.fromarray(a[::-1].copy())]
        frames[0].save(path, format="PNG", save_all=True, append_images=frames[1:])
    elif kind == "RGBA":
        _save(path, np.dstack([a, a[..., :1]]))
    elif kind == "grey":
        _save(path, a[..., 0])
    elif kind == "palette":
        Image.fromarray(a).convert("P").save(path)
    else:
        Image.fromarray((a[..., 0].astype(np.uint16) * 257)).save(path)
    got = read_photo(path, keep_8bit=True)
    assert decoded == []
    assert imageio.photo_size(path) == got.shape[1::-1]  # (width, height) as read
    if kind in ("eXIf", "raw profile", "XMP"):
        assert got.shape == (a.shape[1], a.shape[0], 3)  # turned as displayed
        np.testing.assert_array_equal(got, _pillow_pixels(path))
    elif kind != "16-bit grey":
        np.testing.assert_array_equal(got, _pillow_pixels(path))


def _chunks(data):
    at, out = 8, []
    while at < len(data):
        length = int.from_bytes(data[at:at + 4], "big")
        out.append((at, length, data[at + 4:at + 8]))
        at += 12 + length
    return out


def test_a_text_chunk_beyond_pillows_limit_is_read_or_refused_by_name(tmp_path):
    # Pillow refuses a PNG whose text chunk decompresses beyond its limit (a ValueError, worded
    # here); libspng reads a plain RGB one, pixels right.
    info = PngImagePlugin.PngInfo()
    info.add_text("Comment", "x" * (PngImagePlugin.MAX_TEXT_CHUNK + 10), zip=True)
    a = _noise(seed=4)
    rgba = _save(tmp_path / "rgba.png", np.dstack([a, a[..., :1]]), pnginfo=info)
    with pytest.raises(InputError) as error:
        read_photo(rgba, keep_8bit=True)
    assert "rgba.png" in str(error.value)
    rgb = _save(tmp_path / "rgb.png", a, pnginfo=info)
    if pyspng is not None:
        np.testing.assert_array_equal(read_photo(rgb, keep_8bit=True), a)


@pytest.mark.parametrize("damage", ["truncated", "bad CRC", "not a PNG"])
def test_damaged_pngs_are_refused_by_name(tmp_path, damage):
    path = _save(tmp_path / "photo.png", _noise(seed=9))
    data = bytearray(path.read_bytes())
    if damage == "truncated":
        data = data[: len(data) // 2]
    elif damage == "bad CRC":
        at, length, _ = next(c for c in _chunks(bytes(data)) if c[2] == b"IDAT")
        data[at + 8 + length // 2] ^= 0xFF
        assert zlib.crc32(bytes(data[at + 4:at + 8 + length])) != int.from_bytes(data[at + 8 + length:at + 12 + length], "big")
    else:
        data[1:4] = b"JPG"
    path.write_bytes(bytes(data))
    with pytest.raises(InputError) as error:
        read_photo(path, keep_8bit=True)
    assert "photo.png" in str(error.value)
