"""Issue 15, "Colour that matches the photos": photos with different exposure and white balance
are levelled to one reference photo (the most frontal by default), per channel; per-photo
masks leave regions of a photo (a hand, hair) out of the bake.

Scene: the band-limited sphere of texture_scenes.py seen by a frontal camera and two cameras
50 degrees to either side; the side photos are rendered with other per-channel exposures."""
import numpy as np
import pytest

from core.errors import InputError
from core.texture import bake_texture

from texture_scenes import band_texture, psnr, render, ring_cameras, sphere_band, texel_uvs

SIZE = 128
SIDE_GAINS = (np.array([0.6, 0.75, 1.2]), np.array([1.3, 1.1, 0.8]))


@pytest.fixture(scope="module")
def scene():
    return make_scene()


def make_scene():
    V, T, UV = sphere_band(16, 32)
    cams = ring_cameras(3, start=-50, stop=50, size=(128, 128), focal=210.0)
    photos = [render(V, T, UV, c)[0] for c in cams]
    truth_photos = [p.copy() for p in photos]
    photos[0] = photos[0] * SIDE_GAINS[0]
    photos[2] = photos[2] * SIDE_GAINS[1]
    return V, T, UV[T], cams, [p.astype(np.float32) for p in photos], truth_photos


def _seen(result):
    return result.coverage > 0.5


def test_the_frontal_photo_is_the_reference_and_keeps_its_colour(scene):
    V, T, tri_uvs, cams, photos, _ = scene
    result = bake_texture(V, T, tri_uvs, cams, photos, SIZE)
    assert result.reference == 1
    assert np.allclose(result.gains[1], 1.0)
    # The side photos are brought back to the reference: gain = 1 / their exposure.
    assert np.allclose(result.gains[0], 1 / SIDE_GAINS[0], rtol=0.03)
    assert np.allclose(result.gains[2], 1 / SIDE_GAINS[1], rtol=0.03)
    truth = band_texture(texel_uvs(SIZE))
    # Measured 75.5 dB (the renders are exact); without levelling 19.0 dB.
    assert psnr(result.texture, truth, _seen(result)) > 60.0
    unlevelled = bake_texture(V, T, tri_uvs, cams, photos, SIZE, equalise=False)
    assert psnr(unlevelled.texture, truth, _seen(result)) < 25.0


def test_another_reference_photo_sets_the_colour(scene):
    V, T, tri_uvs, cams, photos, _ = scene
    result = bake_texture(V, T, tri_uvs, cams, photos, SIZE, reference=0)
    assert result.reference == 0 and np.allclose(result.gains[0], 1.0)
    truth = band_texture(texel_uvs(SIZE)) * SIDE_GAINS[0]
    # Measured 75.4 dB.
    assert psnr(result.texture, truth, _seen(result)) > 60.0
    with pytest.raises(InputError):
        bake_texture(V, T, tri_uvs, cams, photos, SIZE, reference=3)


def test_a_mask_leaves_a_region_of_a_photo_out(scene):
    V, T, tri_uvs, cams, photos, truth_photos = scene
    photos = list(truth_photos)
    # A "hand" over the middle of the frontal photo: a flat wrong colour.
    hand = np.zeros((128, 128), bool)
    hand[50:80, 45:85] = True
    covered = photos[1].copy()
    covered[hand] = [0.9, 0.6, 0.5]
    photos[1] = covered
    masks = [None, ~hand, None]
    plain = bake_texture(V, T, tri_uvs, cams, photos, SIZE, equalise=False)
    masked = bake_texture(V, T, tri_uvs, cams, photos, SIZE, equalise=False, masks=masks)
    truth = band_texture(texel_uvs(SIZE))
    # The texels the hand covered: seen by a side photo, and in the masked bake only by it.
    frontal_was = plain.weights[1] > 0
    frontal_now = masked.weights[1] > 0
    lost = frontal_was & ~frontal_now & (masked.coverage > 0.5)
    assert lost.sum() > 200  # measured 267
    # Measured: 13.1 dB with the hand baked in, 80.0 dB with it masked out.
    assert psnr(plain.texture, truth, lost) < 20.0
    assert psnr(masked.texture, truth, lost) > 60.0
    with pytest.raises(InputError):
        bake_texture(V, T, tri_uvs, cams, photos, SIZE, masks=[None, hand[:10], None])


def test_of_two_photos_of_a_whole_head_the_frontal_one_is_the_reference():
    """Two cameras (a left-out view leaves two of a three-photo set): their mean direction is
    their bisector, equally far from both, so it cannot say which one is frontal. The default
    head (a whole head: no distinct mean normal) seen from the front (azimuth 0) and from 30 to
    50 degrees to either side, in either order: the frontal photo is the reference (before: a
    tie broken by rounding, the side photo for some of these); two side photos (the frontal one
    left out): the one nearer the face's front (the texture-weighted normal; before: rounding)."""
    import pathlib

    from core.camera import Camera, look_at
    from core.obj import read_obj

    head = read_obj(pathlib.Path(__file__).resolve().parents[2] / "core" / "data" / "generic_head.obj")
    T = head.triangles()

    def camera(azimuth):
        az = np.radians(azimuth)
        R, t = look_at(70.0 * np.array([np.sin(az), -np.cos(az), 0.0]), [0.0, 0.0, -4.0])
        return Camera(R, t, 300.0, [48.0, 48.0], 96, 96)

    grey = np.full((96, 96, 3), 0.2, np.float32)
    chosen = []
    for side in (-50.0, -40.0, -30.0, 30.0, 35.0, 40.0, 45.0, 50.0):
        for cams, front in (([camera(0.0), camera(side)], 0), ([camera(side), camera(0.0)], 1)):
            result = bake_texture(head.vertices, T, head.triangle_uvs(), cams, [grey, grey], 32, blend="mean")
            chosen.append((side, front, result.reference))
    # Both to the side (the frontal photo left out): the one nearer the face's front.
    for near, far in ((-25.0, 35.0), (25.0, -35.0), (30.0, 50.0)):
        for cams, front in (([camera(near), camera(far)], 0), ([camera(far), camera(near)], 1)):
            result = bake_texture(head.vertices, T, head.triangle_uvs(), cams, [grey, grey], 32, blend="mean")
            chosen.append((near, front, result.reference))
    assert all(reference == front for _, front, reference in chosen), chosen
