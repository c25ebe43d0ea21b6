"""Issue 15, "exposure and white balance differ per photo (and per expression session)": a bake
levelled to a reference *texture* (another session's bake of the same UV space) instead of one
of its own photos (``bake_texture(reference_texture=...)``), so that an expression session's
texture has the neutral session's colour.

Scene: texture_scenes' band-limited sphere seen from three cameras, every photo with its own
per-channel exposure; the reference texture is the true texture times another session's gains
(what the neutral session's bake would hold), the truth here is independent of the bake."""
import numpy as np
import pytest

from core.errors import InputError
from core.texture import bake_texture

from texture_scenes import band_texture, psnr, render, ring_cameras, sphere_band, texel_uvs

SIZE = 128
PHOTO_GAINS = (np.array([0.6, 0.75, 1.2]), np.array([1.25, 1.0, 0.85]), np.array([1.3, 1.1, 0.8]))
SESSION_GAINS = np.array([0.9, 1.05, 1.1])  # the neutral session's colour, as its texture holds it


@pytest.fixture(scope="module")
def scene():
    V, T, UV = sphere_band(16, 32)
    cams = ring_cameras(3, start=-50, stop=50, size=(128, 128), focal=210.0)
    photos = [(render(V, T, UV, c)[0] * g).astype(np.float32) for c, g in zip(cams, PHOTO_GAINS)]
    return V, T, UV[T], cams, photos


def test_the_photos_are_levelled_to_the_reference_texture(scene):
    V, T, tri_uvs, cams, photos = scene
    truth = band_texture(texel_uvs(SIZE))
    reference = (truth * SESSION_GAINS).astype(np.float32)
    result = bake_texture(V, T, tri_uvs, cams, photos, SIZE, reference_texture=reference)
    seen = result.coverage > 0.5
    assert result.reference is None
    # Each photo's gain takes it to the session's colour: SESSION_GAINS / its exposure.
    # Measured: within 0.005 % (the renders are exact).
    for k, g in enumerate(PHOTO_GAINS):
        assert np.allclose(result.gains[k], SESSION_GAINS / g, rtol=1e-3), (k, result.gains[k])
    # Measured 75.1 dB; levelled to its own frontal photo instead (that photo's exposure) 17.7 dB.
    assert psnr(result.texture, reference, seen) > 55.0
    own = bake_texture(V, T, tri_uvs, cams, photos, SIZE)
    assert psnr(own.texture, reference, seen) < 25.0


def test_one_photo_a_smaller_reference_and_its_weights(scene):
    """One photo alone is levelled too (no pair of photos needed); a reference texture of
    another size is sampled at this map's texels; where its weight is 0 (its bake saw nothing)
    its colour does not count, however wrong."""
    V, T, tri_uvs, cams, photos = scene
    side = 64
    reference = (band_texture(texel_uvs(side)) * SESSION_GAINS).astype(np.float32)
    weight = np.ones((side, side), np.float32)
    weight[:, side // 2:] = 0.0
    reference[:, side // 2:] = [0.9, 0.1, 0.1]  # filled with nonsense where unseen
    result = bake_texture(V, T, tri_uvs, cams[1:2], photos[1:2], SIZE, reference_texture=reference,
                          reference_weight=weight)
    # Measured: within 0.66 % of SESSION_GAINS / PHOTO_GAINS[1] (the coarser map sampled
    # bilinearly); counting the nonsense half too: 26 to 43 % off.
    assert np.allclose(result.gains[0], SESSION_GAINS / PHOTO_GAINS[1], rtol=0.01), result.gains
    unweighted = bake_texture(V, T, tri_uvs, cams[1:2], photos[1:2], SIZE, reference_texture=reference)
    assert not np.allclose(unweighted.gains[0], SESSION_GAINS / PHOTO_GAINS[1], rtol=0.1)
    with pytest.raises(InputError, match="square"):
        bake_texture(V, T, tri_uvs, cams, photos, SIZE, reference_texture=reference[:10])
    with pytest.raises(InputError, match="weights"):
        bake_texture(V, T, tri_uvs, cams, photos, SIZE, reference_texture=reference, reference_weight=weight[:5])
