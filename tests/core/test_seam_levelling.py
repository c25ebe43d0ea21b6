"""Local colour levelling (issue 15, "Colour that matches the photos"; core.seam_levelling):
a smooth exposure / white-balance FIELD applied to a rendered photo, which one gain per channel
cannot remove, is removed by ``levelling="local"`` where the photo overlaps the reference.

Scene: the band-limited sphere of texture_scenes.py seen by a frontal camera (the reference,
unchanged) and two cameras 50 degrees to either side; each side photo is multiplied by a known
gain field varying smoothly across the image (a ramp of +-25 % along x, other per channel) and
a constant exposure. Truth: the texture itself (band_texture), independent of the bake."""
import numpy as np
import pytest

from core.errors import InputError
from core.seam_levelling import gain_fields
from core.texture import bake_texture

from texture_scenes import band_texture, psnr, render, ring_cameras, sphere_band, texel_uvs

SIZE = 128


def exposure_field(width, height, slopes, base):
    """(H, W, 3): base_c * (1 + slope_c * (x / W - 1/2)), smooth across the photo."""
    x = (np.arange(width) + 0.5) / width - 0.5
    field = np.asarray(base)[None, None, :] * (1.0 + np.asarray(slopes)[None, None, :] * x[None, :, None])
    return np.broadcast_to(field, (height, width, 3))


@pytest.fixture(scope="module")
def scene():
    V, T, UV = sphere_band(16, 32)
    cams = ring_cameras(3, start=-50, stop=50, size=(128, 128), focal=210.0)
    photos = [render(V, T, UV, c)[0] for c in cams]
    photos[0] = photos[0] * exposure_field(128, 128, (0.5, -0.4, 0.3), (0.7, 0.8, 1.1))
    photos[2] = photos[2] * exposure_field(128, 128, (-0.5, 0.3, 0.5), (1.2, 1.0, 0.9))
    return V, T, UV[T], cams, [p.astype(np.float32) for p in photos]


def _overlap(result, reference=1, level=0.3):
    """Texels a side photo and the reference both see with weight > level."""
    w = result.weights
    side = np.delete(np.arange(len(w)), reference)
    return (w[reference] > level) & (w[side] > level).any(axis=0)


def test_a_smooth_exposure_field_is_removed_where_photos_overlap(scene):
    V, T, tri_uvs, cams, photos = scene
    truth = band_texture(texel_uvs(SIZE))
    levelled = bake_texture(V, T, tri_uvs, cams, photos, SIZE, per_view=True, levelling="local", levelling_sigma=8)
    plain = bake_texture(V, T, tri_uvs, cams, photos, SIZE, per_view=True, levelling="global")
    assert levelled.reference == 1
    for side in (0, 2):
        # Each side photo's own contribution (its texture, gains and field applied) against the
        # truth, where it and the reference both see the surface.
        where = (levelled.weights[1] > 0.3) & (levelled.weights[side] > 0.3)
        assert where.sum() > 800
        local_db = psnr(levelled.per_view_textures[side], truth, where)
        global_db = psnr(plain.per_view_textures[side], truth, where)
        # Measured: 38.3 / 35.4 dB with the fields (photos 0 / 2), 35.7 / 32.9 dB with one
        # gain per channel (the ramp's mean is all a global gain can take out).
        assert local_db > {0: 36.5, 2: 33.6}[side]
        assert local_db > global_db + 1.7
    # The reference's own colours are kept: its field is 0.
    assert np.allclose(levelled.per_view_textures[1][levelled.weights[1] > 0],
                       plain.per_view_textures[1][levelled.weights[1] > 0])


def test_the_field_is_the_inverse_of_the_applied_one():
    # gain_fields alone, on a flat map: photo 1 = photo 0 times a known smooth field; the field
    # found for photo 1 is minus its log (up to the low-pass) where both see, 0 for the reference.
    size = 64
    index = np.arange(size * size)
    rows, cols = np.divmod(index, size)
    rng = np.random.default_rng(1)
    albedo = 0.2 + 0.6 * rng.random((size * size, 3))
    log_field = np.column_stack([0.3 * np.sin(cols / size * np.pi), -0.2 * (rows / size), np.full(size * size, 0.1)])
    colours = [albedo, albedo * np.exp(log_field)]
    weights = np.ones((2, size * size))
    fields, block = gain_fields(size, index, weights, colours, reference=0, sigma=3.0, fade=1e-6)
    assert np.all(fields[0] == 0)
    inner = (slice(8, -8), slice(8, -8))
    # Measured: largest error 0.004 (the low-pass of a smooth field), the field itself up to 0.3.
    assert np.abs(fields[1][inner] + log_field.reshape(size, size, 3)[inner]).max() < 0.01


def test_levelling_is_checked(scene):
    V, T, tri_uvs, cams, photos = scene
    with pytest.raises(InputError, match="levelling"):
        bake_texture(V, T, tri_uvs, cams, photos, 32, levelling="poisson")
