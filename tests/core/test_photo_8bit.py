"""8-bit photos kept as they are read (issue 15, "Faster bake"): ``sample_bilinear`` on uint8
sRGB codes linearises the four neighbours of each sample by table, instead of the bake
converting whole photos to float first. Checked against an independent truth: the IEC 61966-2-1
curve in float64 over the whole image and a bilinear interpolation written out here."""
import numpy as np
from PIL import Image

from core.imageio import read_photo
from core.raster import sample_bilinear
from core.texture import bake_texture

from texture_scenes import render, ring_cameras, sphere_band


def _srgb_curve(codes):
    c = codes.astype(np.float64) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _bilinear(image, x, y):
    """Pixel centres at i + 0.5, positions clamped half a pixel inside the border (FORMATS.md)."""
    h, w = image.shape[:2]
    fx = np.clip(x - 0.5, 0.0, w - 1.0)
    fy = np.clip(y - 0.5, 0.0, h - 1.0)
    x0 = np.minimum(np.floor(fx).astype(int), w - 2)
    y0 = np.minimum(np.floor(fy).astype(int), h - 2)
    ax, ay = (fx - x0)[:, None], (fy - y0)[:, None]
    top = image[y0, x0] * (1 - ax) + image[y0, x0 + 1] * ax
    bottom = image[y0 + 1, x0] * (1 - ax) + image[y0 + 1, x0 + 1] * ax
    return top * (1 - ay) + bottom * ay


def test_8bit_samples_are_the_linearised_photo_sampled():
    rng = np.random.default_rng(5)
    codes = rng.integers(0, 256, size=(37, 53, 3), dtype=np.uint8)
    codes[0, 0] = 0
    codes[1, 1] = 255
    # Inside, on pixel centres, and beyond the border (clamped); more than one sampling block.
    x = np.concatenate([rng.uniform(-2.0, 55.0, 70_000), [0.5, 1.5, 52.5, 60.0]])
    y = np.concatenate([rng.uniform(-2.0, 39.0, 70_000), [0.5, 1.5, 36.5, -3.0]])
    got = sample_bilinear(codes, x, y)
    truth = _bilinear(_srgb_curve(codes), x, y)
    assert got.dtype == np.float32 and got.shape == (len(x), 3)
    # float32 positions, table and interpolation against float64 throughout: measured 2.6e-6
    # (a float32 position near x = 50 is off by up to 2e-6 pixels, times a step of up to 1).
    assert np.abs(got - truth).max() < 4e-6
    assert got.min() >= 0.0 and got.max() <= 1.0


def test_read_photo_keeps_8bit_codes(tmp_path):
    rng = np.random.default_rng(6)
    codes = rng.integers(0, 256, size=(20, 30, 3), dtype=np.uint8)
    Image.fromarray(codes).save(tmp_path / "p.png")
    kept = read_photo(tmp_path / "p.png", keep_8bit=True)
    assert kept.dtype == np.uint8
    np.testing.assert_array_equal(kept, codes)
    linear = read_photo(tmp_path / "p.png")
    assert np.abs(linear - _srgb_curve(codes)).max() < 1e-7


def test_bake_from_8bit_photos_equals_the_bake_from_linear_ones():
    V, T, UV = sphere_band(12, 24)
    cams = ring_cameras(3, start=-60, stop=60, size=(96, 96), focal=160.0)
    srgb = [np.clip(render(V, T, UV, c)[0], 0, 1) ** (1 / 2.2) for c in cams]
    codes = [np.rint(s * 255).astype(np.uint8) for s in srgb]
    linear = [_srgb_curve(c).astype(np.float32) for c in codes]
    a = bake_texture(V, T, UV[T], cams, codes, size=64)
    b = bake_texture(V, T, UV[T], cams, linear, size=64)
    assert (a.labels >= 0).mean() > 0.3
    np.testing.assert_array_equal(a.labels, b.labels)
    # The same colours: the table holds the float32 values of the curve the float photos were
    # converted with (measured difference 0; float32 rounding allows ~1e-7).
    assert np.abs(a.texture - b.texture).max() < 1e-6
    np.testing.assert_allclose(a.gains, b.gains, atol=1e-6)


def test_linear_to_srgb8_gives_the_codes_of_the_float_path():
    # Every 97th float32 of [0, 1], the values around each of the 255 code steps, and outliers;
    # against the float path it replaces in encode_png, and the IEC curve in float64.
    from core.colour import _srgb8_steps, linear_to_srgb, linear_to_srgb8

    one = int(np.float32(1.0).view(np.uint32))
    grid = np.arange(0, one + 1, 97, dtype=np.int64).astype(np.uint32).view(np.float32)
    steps = _srgb8_steps()[1]
    steps = steps[np.isfinite(steps)]
    around = np.concatenate([steps, np.nextafter(steps, np.float32(0)), np.nextafter(steps, np.float32(2))])
    x = np.concatenate([grid, around, np.array([-1.0, -0.0, 1.0, 3.0], np.float32)])
    got = linear_to_srgb8(x)
    assert got.dtype == np.uint8
    float_path = (linear_to_srgb(x) * np.float32(255.0) + np.float32(0.5)).astype(np.uint8)
    np.testing.assert_array_equal(got, float_path)
    c = np.clip(x.astype(np.float64), 0.0, 1.0)
    iec = np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)
    exact = np.floor(iec * 255.0 + 0.5)
    assert np.abs(got - exact).max() <= 1
    assert (got == exact).mean() > 0.9999


def test_encoded_pngs_are_lossless_and_smaller_than_with_the_default_strategy():
    # encode_png deflates with zlib's run-length strategy (Z_RLE), for speed: the pixels must
    # come back as written, and a texture-like image (smooth colour, fine noise) and a coverage
    # mask must come out smaller than with Pillow's default (Z_FILTERED) at the same level.
    import io

    from PIL import Image

    from core.colour import linear_to_srgb8
    from core.imageio import encode_png

    rng = np.random.default_rng(7)
    y, x = np.mgrid[0:256, 0:256] / 256.0
    texture = np.stack([0.2 + 0.5 * x, 0.3 + 0.2 * np.sin(6 * y), 0.25 + 0.1 * x * y], axis=-1)
    texture = np.clip(texture + rng.normal(0, 0.01, texture.shape), 0, 1).astype(np.float32)
    mask = ((x - 0.5) ** 2 + (y - 0.5) ** 2 < 0.16).astype(np.float32)
    for values, srgb, expected in ((texture, True, linear_to_srgb8(texture)),
                                   (mask, False, (mask * 255 + 0.5).astype(np.uint8))):
        data = encode_png(values, srgb=srgb)
        decoded = np.asarray(Image.open(io.BytesIO(data)))
        np.testing.assert_array_equal(decoded, expected)
        default = io.BytesIO()
        Image.fromarray(expected).save(default, format="PNG", compress_level=1)
        assert len(data) < 0.97 * len(default.getvalue()), (len(data), len(default.getvalue()))
