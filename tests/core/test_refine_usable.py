"""``refine_surface(usable=...)``: the bake's per-photo masks in the refinement (issue 15). A
"hand" in front of the face in one photo (there, the photo's own pattern shifted 8 px: structure
that matches the other photos at the wrong depth) pulls the surface under it off the truth;
masked out, that photo no longer counts there and the others refine it as if the hand were not
there. The scene is test_refine's (the truth is the unit sphere: error = | |x| - 1 |)."""
import numpy as np

from core.refine import refine_surface, vertex_normals

from test_refine import AMPLITUDE, _front_triangles, _radial_error, structured_texture
from texture_scenes import render, ring_cameras, sphere_band


def test_a_masked_hand_does_not_pull_the_surface_and_masking_all_but_one_photo_leaves_no_data():
    V, T, UV = sphere_band(24, 48, lat_max=75.0)
    cams = ring_cameras(4, size=(256, 256), focal=420.0, start=-80, stop=80)
    clean = [render(V, _front_triangles(V, T, c), UV, c, texture=structured_texture)[0] for c in cams]
    N = vertex_normals(V, T)
    lat, lon = np.arcsin(np.clip(V[:, 2], -1, 1)), np.arctan2(V[:, 0], V[:, 1])
    start = V + AMPLITUDE * (np.cos(2 * lon + 0.3) * np.cos(1.5 * lat) + 0.5 * np.sin(2 * lat))[:, None] * N
    hand = np.zeros((256, 256), bool)
    hand[90:170, 100:170] = True
    images = [img.copy() for img in clean]
    images[1][hand] = np.roll(images[1], 8, axis=1)[hand]
    p = cams[1].project(start)
    under = hand[np.clip(p[:, 1].astype(int), 0, 255), np.clip(p[:, 0].astype(int), 0, 255)] \
        & (np.einsum("ij,ij->i", N, cams[1].center - V) > 0)
    assert under.sum() >= 15  # 20
    plain = refine_surface(start, T, cams, images)
    masked = refine_surface(start, T, cams, images, usable=[None, ~hand, None, None])
    # Median error under the hand, measured: 0.0102 at the start, 0.0075 with the hand baked in,
    # 0.0017 with it masked out (0.0018 from photos without a hand).
    assert np.median(_radial_error(plain.vertices)[under]) > 0.005
    assert np.median(_radial_error(masked.vertices)[under]) < 1.5 * 0.0017
    # Every photo but one masked out entirely: no vertex is seen by two photos, nothing moves.
    alone = refine_surface(start, T, cams, clean, usable=[None] + [np.zeros((256, 256), bool)] * 3, levels=1)
    assert alone.confidence.max() == 0.0 and np.abs(alone.offsets).max() == 0.0
