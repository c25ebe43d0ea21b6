"""Texture extraction (issue 5) on synthetic scenes: a mesh with a known analytic texture,
rendered into known cameras by the independent renderer in texture_scenes.py, baked back."""
import numpy as np
import pytest

from core.camera import Camera, look_at
from core.errors import InputError
from core.raster import depth_buffer, rasterise_uv, sample_bilinear
from core.texture import (bake_texture, cylindrical_tri_uvs, cylindrical_uvs, estimate_gains,
                          max_weight_step, pad_islands, push_pull, select_faces, udim_tiles)

from texture_scenes import band_texture, psnr, render, ring_cameras, sphere_band, texel_uvs


@pytest.fixture(scope="module")
def sphere_scene():
    V, T, UV = sphere_band(16, 32)
    cams = ring_cameras(5, start=-144, stop=144, size=(128, 128), focal=210.0)
    images = [render(V, T, UV, c)[0] for c in cams]
    return V, T, UV, cams, images


def _plane(x0, x1, z0, z1, y, n=4):
    """A grid in the plane Y = y facing -Y, UVs spanning [0, 1]."""
    xs, zs = np.linspace(x0, x1, n + 1), np.linspace(z0, z1, n + 1)
    X, Z = np.meshgrid(xs, zs)
    V = np.column_stack([X.ravel(), np.full(X.size, y), Z.ravel()])
    UV = np.column_stack([(X.ravel() - x0) / (x1 - x0), (Z.ravel() - z0) / (z1 - z0)])
    idx = np.arange(V.shape[0]).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    T = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])  # normal -Y
    return V, T, UV


def test_rasterise_uv_covers_the_triangles_area_once():
    uv = np.array([[[0.1, 0.1], [0.9, 0.2], [0.3, 0.8]]])
    g = rasterise_uv(uv, 200)
    area = 0.5 * abs((0.9 - 0.1) * (0.8 - 0.1) - (0.3 - 0.1) * (0.2 - 0.1))
    assert abs(len(g.index) - area * 200 ** 2) < 0.02 * area * 200 ** 2
    assert g.overlap_texels == 0
    # A square of two triangles: every texel exactly once, no overlap reported along the diagonal.
    sq = np.array([[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]], float)
    g = rasterise_uv(sq, 64)
    assert len(g.index) == 64 * 64 and g.overlap_texels == 0
    assert np.allclose(g.bary.sum(axis=1), 1.0)


def test_overlapping_uvs_are_reported():
    tri = np.array([[[0.1, 0.1], [0.9, 0.1], [0.1, 0.9]]])
    g = rasterise_uv(np.concatenate([tri, tri + [0.2, 0.0]]), 64)
    assert g.overlap_texels > 100
    assert set(g.overlap_triangles.tolist()) <= {0, 1} and len(g.overlap_triangles) >= 1


def test_texel_positions_follow_blender_uv_convention():
    # A small triangle near UV (0, 0) lands in the bottom-left corner (last rows, first columns).
    g = rasterise_uv(np.array([[[0.0, 0.0], [0.1, 0.0], [0.0, 0.1]]]), 100)
    rows, cols = np.divmod(g.index, 100)
    assert rows.min() >= 89 and cols.max() <= 10


def test_depth_buffer_of_a_plane_is_its_distance():
    V, T, _ = _plane(-1, 1, -1, 1, 0.0)
    R, t = look_at([0, -5, 0], [0, 0, 0])
    cam = Camera(R, t, 100.0, [32, 32], 64, 64)
    z = depth_buffer(cam.project(V), cam.to_camera(V)[:, 2], T, 64, 64)
    inside = np.isfinite(z)
    assert 0.3 < inside.mean() < 0.9
    assert np.allclose(z[inside], 5.0)


def test_bilinear_sampling_is_exact_on_a_linear_ramp():
    img = np.add.outer(np.arange(10.0), 2 * np.arange(12.0))[..., None].repeat(3, axis=2)  # value = y + 2x (indices)
    x, y = np.array([3.5, 4.25, 7.9]), np.array([2.5, 5.75, 6.1])
    s = sample_bilinear(img.astype(np.float32), x, y)
    assert np.allclose(s[:, 0], (y - 0.5) + 2 * (x - 0.5), atol=1e-4)


def test_bake_reproduces_a_known_texture(sphere_scene):
    V, T, UV, cams, images = sphere_scene
    size = 128
    r = bake_texture(V, T, UV[T], cams, images, size=size)
    truth = band_texture(texel_uvs(size))
    well_seen = r.weights.sum(axis=0) >= r.soft_weight
    assert well_seen.mean() > 0.5
    assert psnr(r.texture, truth, well_seen) > 40.0
    assert r.texture.dtype == np.float32 and r.texture.shape == (size, size, 3)
    assert r.coverage.min() >= 0 and r.coverage.max() <= 1
    assert np.all(r.coverage[~(r.weights.sum(axis=0) > 0)] == 0)
    # Unseen texels (poles of the band) are filled, not left black.
    assert r.texture[r.island].min() > 0.05
    assert np.allclose(r.gains, 1.0, atol=0.01)


def test_view_dependent_per_photo_textures(sphere_scene):
    V, T, UV, cams, images = sphere_scene
    r = bake_texture(V, T, UV[T], cams, images, size=64, per_view=True)
    truth = band_texture(texel_uvs(64))
    assert len(r.per_view_textures) == len(cams)
    for k, tex in enumerate(r.per_view_textures):
        mine = r.weights[k] > 0.1
        assert mine.mean() > 0.1
        assert psnr(tex, truth, mine) > 35.0
    # Each photo sees the side of the sphere facing it: its weight peaks near its azimuth.
    cols = np.argmax(r.weights.sum(axis=1), axis=1)
    assert np.all(np.diff(cols) > 0)


def test_occluded_texels_get_no_weight():
    # A large back plane at Y = 0 and a small occluder in front of its centre, both facing -Y.
    Vb, Tb, UVb = _plane(-1, 1, -1, 1, 0.0, n=8)
    Vf, Tf, UVf = _plane(-0.3, 0.3, -0.3, 0.3, -1.0, n=2)
    V = np.concatenate([Vb, Vf])
    T = np.concatenate([Tb, Tf + len(Vb)])
    tri_uvs = np.concatenate([UVb[Tb], UVf[Tf] * 0.0 + 2.0])  # the occluder's UVs in another tile
    R, t = look_at([0, -6, 0], [0, 0, 0])
    cam = Camera(R, t, 200.0, [64, 64], 128, 128)
    img = np.full((128, 128, 3), 0.5, np.float32)
    r = bake_texture(V, T, tri_uvs, [cam], [img], size=64, feather=0.01)
    w = r.weights[0]
    # Back-plane texels straight behind the occluder (seen from the camera) are hidden ...
    c = texel_uvs(64)
    X, Z = c[..., 0] * 2 - 1, c[..., 1] * 2 - 1
    behind = (np.abs(X) < 0.3 * 6 / 7 - 0.05) & (np.abs(Z) < 0.3 * 6 / 7 - 0.05)
    assert behind.sum() > 20
    assert np.all(w[behind] == 0)
    # ... while texels clear of it are seen.
    clear = (np.abs(X) > 0.5) & (np.abs(X) < 0.8) & (np.abs(Z) < 0.8)
    assert np.all(w[clear] > 0.5)


def test_back_facing_texels_get_no_weight(sphere_scene):
    V, T, UV, cams, images = sphere_scene
    r = bake_texture(V, T, UV[T], cams[2:3], images[2:3], size=64)  # the front camera only
    w = r.weights[0]
    u = texel_uvs(64)[..., 0]
    front = np.abs(u - 0.5) < 0.1  # around -Y, facing the camera
    back = np.abs(u - 0.5) > 0.3    # facing away
    assert np.all(w[back] == 0)
    assert w[front & (np.abs(texel_uvs(64)[..., 1] - 0.5) < 0.2)].min() > 0.3


def test_seams_blended_weights_change_little_between_neighbours():
    V, T, UV = sphere_band(24, 48)
    cams = ring_cameras(6, start=-150, stop=150, size=(256, 256), focal=420.0)
    images = [render(V, T, UV, c)[0] for c in cams]
    # The feather ramp is a fraction of the map's side: 0.16 x 256 = 41 texels, as the
    # default 0.04 x 2048 = 82 texels gives more than at the 2048 x 2048.
    r = bake_texture(V, T, UV[T], cams, images, size=256, feather=0.16)
    assert (r.weights > 0.1).sum(axis=0).max() >= 2  # photos do take over from each other
    assert max_weight_step(r) <= 0.1
    narrow = bake_texture(V, T, UV[T], cams, images, size=256, feather=0.02)
    assert max_weight_step(narrow) > max_weight_step(r)


def _checker_texture(uv):
    """A texture whose colour changes every few texels, so that a fill from the neighbours
    (what a faded photo gives way to) is far from it."""
    s = np.sin(2 * np.pi * 6 * uv[..., 0]) * np.sin(2 * np.pi * 6 * uv[..., 1])
    return np.stack([0.5 + 0.35 * s, 0.5 - 0.3 * s, 0.4 + 0.2 * s], axis=-1)


def test_photos_keep_their_weight_up_to_texels_hidden_from_all_and_feather_at_seams_and_outlines():
    # Issue 15: the feather faded every photo into the fill next to texels that no photo sees
    # because the surface hides them (under the eyelids, along the lips), which is no seam. A
    # textured back plane with an occluder in front; photo A from the front, photo B from the
    # side. The ramp is 82 texels wide (0.16 x 512), as the default's at 2048^2.
    from scipy import ndimage

    Vb, Tb, UVb = _plane(-1, 1, -1, 1, 0.0, n=16)
    Vf, Tf, UVf = _plane(-0.3, 0.3, -0.3, 0.3, -1.0, n=2)
    V, T = np.concatenate([Vb, Vf]), np.concatenate([Tb, Tf + len(Vb)])
    UV = np.concatenate([UVb, UVf * 0.0 + 2.0])  # the occluder's UVs in another tile
    cams = [Camera(*look_at([x, -6, 0], [0, 0, 0]), 600.0, [256, 256], 512, 512) for x in (0.0, 1.2)]
    images = [render(V, T, UV, c, texture=_checker_texture)[0] for c in cams]
    truth = _checker_texture(texel_uvs(512))
    for photos in ([0], [0, 1]):
        r = bake_texture(V, T, UV[T], [cams[i] for i in photos], [images[i] for i in photos], size=512,
                         feather=0.16)
        # Texels 4 to 16 from those no photo sees (the fade reached about 16): measured 0.0031 and
        # 0.0033 at most from the truth, against 0.0098 and 0.026 under the old rule; 0.0009 far
        # from them.
        # (Behind the occluder: the plane's outline is the photos' silhouette, below.)
        hidden = (r.weights.sum(axis=0) == 0) & (np.abs(texel_uvs(512) - 0.5) < 0.3).all(axis=2)
        distance = ndimage.distance_transform_edt(~hidden)
        ring = (distance >= 4) & (distance <= 16)
        assert ring.sum() > 5000
        assert np.abs(r.texture - truth).max(axis=2)[ring].max() < 0.006, photos
        if photos == [0]:
            assert r.weights[0][ring].min() > 0.95  # the ramp does not start there (0.007 before)
            # Next to the plane's outline nothing faces on beyond the silhouette: the ramp starts
            # there, so that a fit a pixel off does not bake the background into the texture.
            inside = ndimage.distance_transform_edt(r.weights[0] > 0)
            outer = (np.abs(texel_uvs(512) - 0.5) > 0.4).any(axis=2)
            assert r.weights[0][(inside >= 1) & (inside <= 8) & outer].max() < 0.05  # measured 0.026
    # Where B sees on past A's boundary there is a seam, and A's weight still ramps to 0 there.
    a_only_behind = (r.weights[0] == 0) & (r.weights[1] > 0)
    distance = ndimage.distance_transform_edt(~a_only_behind)
    near = (distance >= 1) & (distance <= 3) & (r.weights[0] > 0)
    assert near.sum() > 1000
    assert r.weights[0][near].max() < 0.02  # measured 0.0039


def test_gain_equalisation_recovers_a_known_gain(sphere_scene):
    V, T, UV, cams, images = sphere_scene
    gains = np.array([[1.0, 1.0, 1.0], [1.3, 1.1, 0.9], [1.0, 1.0, 1.0], [0.8, 0.9, 1.2], [1.1, 1.0, 1.0]])
    dimmed = [img / g.astype(np.float32) for img, g in zip(images, gains)]
    r = bake_texture(V, T, UV[T], cams, dimmed, size=128)
    # Gains are relative (one photo keeps 1): r.gains / gains is one constant per channel.
    scale = r.gains / gains
    assert np.allclose(scale, scale[0], rtol=0.02)
    assert np.isclose(r.gains, 1.0).all(axis=1).any()
    off = bake_texture(V, T, UV[T], cams, dimmed, size=128, equalise=False)
    truth = band_texture(texel_uvs(128)) * scale[0]
    seen = r.weights.sum(axis=0) >= r.soft_weight
    assert psnr(r.texture, truth, seen) > psnr(off.texture, truth, seen) + 5


def test_gains_from_the_labellings_subsample_of_a_large_texture(sphere_scene, monkeypatch):
    # At 1024^2 the band covers the whole tile (1 048 576 texels), so the labelling samples the
    # photos at every 13th texel (core.texture._statistics_texels) and the gains come from those
    # samples: they must recover the known gains as closely as the small bake above, which
    # samples every texel (measured at both sizes: 9e-5 relative).
    import core.texture

    strides = []
    statistics_texels = core.texture._statistics_texels

    def recorded(n):  # the bake's own subsample, its stride recorded on the way
        sub = statistics_texels(n)
        strides.append(int(sub[1] - sub[0]))
        return sub

    V, T, UV, cams, images = sphere_scene
    gains = np.array([[1.0, 1.0, 1.0], [1.3, 1.1, 0.9], [1.0, 1.0, 1.0], [0.8, 0.9, 1.2], [1.1, 1.0, 1.0]])
    dimmed = [img / g.astype(np.float32) for img, g in zip(images, gains)]
    monkeypatch.setattr(core.texture, "_statistics_texels", recorded)
    r = bake_texture(V, T, UV[T], cams, dimmed, size=1024)
    assert strides == [13]  # the subsample is in play: every 13th of 1 048 576 texels
    scale = r.gains / gains
    assert np.abs(scale / scale[0] - 1.0).max() < 5e-4


def test_estimate_gains_from_samples():
    rng = np.random.default_rng(1)
    base = rng.uniform(0.2, 0.8, size=(500, 3))
    samples = [base, base / 2.0, base * 1.5]
    g = estimate_gains(samples, np.ones((3, 500)), reference=0)
    assert np.allclose(g, [[1, 1, 1], [2, 2, 2], [1 / 1.5] * 3])


def test_strictness_trades_coverage(sphere_scene):
    V, T, UV, cams, images = sphere_scene
    loose = bake_texture(V, T, UV[T], cams, images, size=64)
    strict = bake_texture(V, T, UV[T], cams, images, size=64, strictness=4.0, min_certainty=0.5)
    assert (strict.weights > 0).sum() < (loose.weights > 0).sum()


def test_push_pull_fills_smoothly_and_keeps_known_values():
    size = 64
    uv = texel_uvs(size)
    truth = np.stack([0.2 + 0.5 * uv[..., 0], 0.7 - 0.4 * uv[..., 1], np.full((size, size), 0.5)], -1)
    truth = truth.astype(np.float32)
    known = np.ones((size, size), bool)
    known[20:40, 10:30] = False
    filled = push_pull(np.where(known[..., None], truth, 0), known)
    assert np.array_equal(filled[known], truth[known])
    assert np.abs(filled[~known] - truth[~known]).max() < 0.08
    hole = filled[18:42, 8:32]
    assert np.abs(np.diff(hole, axis=0)).max() < 0.05 and np.abs(np.diff(hole, axis=1)).max() < 0.05


def test_large_maps_fill_from_a_coarse_pyramid():
    from core.texture import _fill

    size = 1024  # above 512: the pyramid starts from 2 x 2 block averages
    uv = texel_uvs(size)
    truth = np.stack([0.2 + 0.5 * uv[..., 0], 0.7 - 0.4 * uv[..., 1], np.full((size, size), 0.5)], -1)
    truth = truth.astype(np.float32)
    known = np.ones((size, size), np.float32)
    known[300:500, 100:400] = 0.0
    known[600:700, 600:700] = 0.5  # partly seen: half photo colour, half fill
    region = np.ones((size, size), bool)
    filled = _fill(np.where(known[..., None] > 0, truth, 0), known, region)
    assert np.array_equal(filled[known == 1], truth[known == 1])
    assert np.abs(filled[known < 1] - truth[known < 1]).max() < 0.08


def test_padding_copies_the_island_border_outward():
    island = np.zeros((32, 32), bool)
    island[8:24, 8:24] = True
    img = np.where(island[..., None], 0.7, 0.0).astype(np.float32).repeat(3, axis=2)
    out = pad_islands(img, island, 3)
    assert np.allclose(out[5:27, 8:24], 0.7) and np.allclose(out[8:24, 5:27], 0.7)
    assert out[0, 0, 0] == 0.0 and out[4, 16, 0] == 0.0 and out[16, 28, 0] == 0.0


def test_cylindrical_uvs_for_a_mesh_without_uvs():
    V, T, _ = sphere_band(12, 24)
    uv = cylindrical_uvs(V, "z")
    assert uv.min() >= 0 and uv.max() <= 1
    front = np.argmin(V[:, 1])  # -Y, the face's front in Blender's convention
    assert abs(uv[front, 0] - 0.5) < 0.05
    # The same head with Y up and the face toward +Z gives the same map.
    Vy = np.column_stack([V[:, 0], V[:, 2], -V[:, 1]])
    assert np.allclose(cylindrical_uvs(Vy, "y"), uv)
    tri_uvs = cylindrical_tri_uvs(V, T, "z")
    spread = tri_uvs[..., 0].max(axis=1) - tri_uvs[..., 0].min(axis=1)
    assert spread.max() < 0.2  # no triangle spans the whole map at the seam
    cams = ring_cameras(4, start=-135, stop=135, size=(96, 96), focal=160.0)
    imgs = [np.full((96, 96, 3), 0.4, np.float32) for _ in cams]
    r = bake_texture(V, T, tri_uvs, cams, imgs, size=64, tile=None)
    assert r.island.mean() > 0.95  # the wrapped triangles close the seam
    assert np.allclose(r.texture[r.island], 0.4, atol=1e-3)


def test_udim_tiles_and_face_selection():
    sq = np.array([[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]], float)
    tri_uvs = np.concatenate([sq * 0.5, sq * 0.5 + [1.0, 0.0], sq * 0.5 + [0.0, 1.0]])
    assert udim_tiles(tri_uvs) == [1001, 1002, 1011]
    idx, uv = select_faces(tri_uvs, tile=1002)
    assert idx.tolist() == [2, 3] and uv.max() <= 0.5 + 1e-12 and uv.min() >= 0
    idx, _ = select_faces(tri_uvs, tile=1001, face_mask=np.array([1, 0, 1, 1, 1, 1], bool))
    assert idx.tolist() == [0]


def test_main_material_picks_the_face_over_parts_reusing_its_tile():
    from core.texture import main_material

    sq = np.array([[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]], float) * 0.9 + 0.05
    tri_uvs = np.concatenate([sq] * 5 + [sq + [1.0, 0.0]] * 9)
    mats = np.array([0] * 6 + [3] * 4 + [2] * 18)  # 2 has most faces, but in tile 1002
    assert main_material(mats, tri_uvs, 1001) == 0
    assert main_material(mats, tri_uvs, 1002) == 2 and main_material(mats, tri_uvs, None) == 2
    assert main_material(mats, tri_uvs, 1011) is None


def test_bad_input_raises_input_error(sphere_scene):
    V, T, UV, cams, images = sphere_scene
    with pytest.raises(InputError, match="no faces"):
        bake_texture(V, np.zeros((0, 3), int), np.zeros((0, 3, 2)), cams, images, size=32)
    with pytest.raises(InputError, match="no faces in UV tile 1002"):
        bake_texture(V, T, UV[T], cams, images, size=32, tile=1002)
    with pytest.raises(InputError, match="128 x 128 pixels, but its camera says 100 x 128"):
        bad = Camera(cams[0].R, cams[0].t, 200.0, [50, 64], 100, 128)
        bake_texture(V, T, UV[T], [bad], images[:1], size=32)


def test_progress_can_cancel(sphere_scene):
    from core.errors import Cancelled

    V, T, UV, cams, images = sphere_scene
    seen = []

    def progress(fraction, text):
        seen.append(fraction)
        return len(seen) < 3

    with pytest.raises(Cancelled):
        bake_texture(V, T, UV[T], cams, images, size=32, progress=progress)
    assert seen == sorted(seen)


def test_texels_outside_the_islands_and_their_padding_stay_empty():
    # A plane whose UVs fill only the square [0.25, 0.75]^2 of the tile, seen head-on.
    V, T, UV = _plane(-1, 1, -1, 1, 0.0, n=4)
    R, t = look_at([0, -6, 0], [0, 0, 0])
    cam = Camera(R, t, 200.0, [64, 64], 128, 128)
    img = np.full((128, 128, 3), 0.5, np.float32)
    size, padding = 64, 3
    r = bake_texture(V, T, 0.25 + 0.5 * UV[T], [cam], [img], size=size, padding=padding)
    c = texel_uvs(size)
    inside = np.all((c > 0.25) & (c < 0.75), axis=-1)
    margin = (padding + 1.5) / size
    far = np.any((c < 0.25 - margin) | (c > 0.75 + margin), axis=-1)
    assert r.island[inside].all() and not r.island[far].any()
    assert np.all(r.texture[far] == 0) and np.all(r.coverage[far] == 0)
    # the island itself is the photo's colour, and so is its padding ring (no dark seam)
    np.testing.assert_allclose(r.texture[inside], 0.5, atol=1e-3)
    ring = ~inside & ~far & np.all((c > 0.25 - 1.0 / size) & (c < 0.75 + 1.0 / size), axis=-1)
    assert ring.any()
    np.testing.assert_allclose(r.texture[ring], 0.5, atol=1e-3)
