"""``core.refine_smoothness``: the smoothness chosen by predicting held-out photos must be the
one whose refinement is nearest the true surface, on test_refine's sphere (radius 1: a vertex's
distance to the truth is | |x| - 1 |, independent of the code under test) in the two cases that
pull apart: exact cameras and a misregistered start (the light membrane follows the photos back
to the sphere), and a start already on the sphere seen through cameras half a degree off (every
move bends the surface to absorb the cameras' error: the heavy membrane moves least)."""
import numpy as np
import pytest

import core.refine_smoothness as refine_smoothness
from core.camera_align import moved
from core.refine import refine_surface, vertex_normals
from core.refine_smoothness import CHOICES, choose_smoothness

from test_refine import AMPLITUDE, _front_triangles, _radial_error, structured_texture
from texture_scenes import render, ring_cameras, sphere_band


@pytest.fixture(scope="module")
def sphere():
    V, T, UV = sphere_band(24, 48, lat_max=75.0)
    cams = ring_cameras(4, size=(256, 256), focal=420.0, start=-80, stop=80)
    images = [render(V, _front_triangles(V, T, c), UV, c, texture=structured_texture)[0] for c in cams]
    N = vertex_normals(V, T)
    lat = np.arcsin(np.clip(V[:, 2], -1, 1))
    lon = np.arctan2(V[:, 0], V[:, 1])
    bump = np.cos(2 * lon + 0.3) * np.cos(1.5 * lat) + 0.5 * np.sin(2 * lat)
    facing = np.stack([np.einsum("ij,ij->i", N, (c.center - V) / np.linalg.norm(c.center - V, axis=1)[:, None])
                       for c in cams])
    return {"V": V, "T": T, "UV": UV, "tri_uvs": UV[T], "cams": cams, "images": images,
            "start": V + AMPLITUDE * bump[:, None] * N, "seen": (facing > 0.25).sum(axis=0) >= 2}


def _truth(sphere, start, cams):
    """Per smoothness, the refined surface's median distance to the sphere where two photos see it."""
    return {c: float(np.median(_radial_error(refine_surface(start, sphere["T"], cams, sphere["images"],
                                                             smoothness=c).vertices)[sphere["seen"]]))
            for c in CHOICES}


def _off(cams, degrees, seed):
    """Each camera turned about its centre by ``degrees`` about a random axis (3 px at 420 px)."""
    rng = np.random.default_rng(seed)
    out = []
    for cam in cams:
        axis = rng.normal(size=3)
        out.append(moved(cam, np.concatenate([np.radians(degrees) * axis / np.linalg.norm(axis), np.zeros(4)])))
    return out


def test_exact_cameras_choose_the_light_membrane_nearest_the_truth(sphere):
    chosen, scores = choose_smoothness(sphere["start"], sphere["T"], sphere["tri_uvs"], sphere["cams"],
                                       sphere["images"])
    truth = _truth(sphere, sphere["start"], sphere["cams"])
    # Measured: 0.5 chosen (23.6, 22.6, 21.8, 20.6 dB); the truth 0.0027, 0.0040, 0.0060, 0.0092.
    assert chosen == min(truth, key=truth.get) == 0.5, (scores, truth)
    assert scores[0.5] > scores[4.0] + 1.0, scores


def test_large_photos_are_scored_at_their_working_resolution_and_choose_as_at_their_own_size(sphere, monkeypatch):
    """The cameras magnified 4 x each way (1024 x 1024 photos rendered anew): the held-out photo is
    rendered and scored at blocks of 2 (``core.working_resolution``), and the choice is still the
    truth's. Measured: 0.5 chosen (23.45, 22.61, 21.65, 20.46 dB); the truth 0.0029, 0.0044,
    0.0066, 0.0095 (at their own size: 0.0027, 0.0040, 0.0060, 0.0092)."""
    cams = ring_cameras(4, size=(1024, 1024), focal=4 * 420.0, start=-80, stop=80)
    V, T, UV = sphere["V"], sphere["T"], sphere["UV"]
    images = [render(V, _front_triangles(V, T, c), UV, c, texture=structured_texture)[0] for c in cams]
    scored = []
    original = refine_smoothness.prediction_error

    def recorded(vertices, triangles, tri_uvs, cameras, images, held, **options):
        scored.append((cameras[held].width, images[held].shape[:2]))
        return original(vertices, triangles, tri_uvs, cameras, images, held, **options)

    monkeypatch.setattr(refine_smoothness, "prediction_error", recorded)
    chosen, scores = choose_smoothness(sphere["start"], T, sphere["tri_uvs"], cams, images)
    assert scored and set(scored) == {(512, (512, 512))}
    truth = {c: float(np.median(_radial_error(refine_surface(sphere["start"], T, cams, images,
                                                             smoothness=c).vertices)[sphere["seen"]]))
             for c in CHOICES}
    assert chosen == min(truth, key=truth.get) == 0.5, (scores, truth)
    assert scores[0.5] > scores[4.0] + 1.0, scores  # scored, not the fallback to the first choice


@pytest.mark.parametrize("seed", [1, 3])
def test_cameras_off_choose_the_heavy_membrane_nearest_the_truth(sphere, seed):
    cams = _off(sphere["cams"], 0.5, seed)
    chosen, scores = choose_smoothness(sphere["V"], sphere["T"], sphere["tri_uvs"], cams, sphere["images"])
    truth = _truth(sphere, sphere["V"], cams)
    # Measured (seed 1 / 3): 4 chosen (18.87 / 19.14 dB, against 17.47 / 18.75 at 0.5); the truth
    # 0.0133 / 0.0185 at 0.5, 0.0021 / 0.0051 at 4.
    assert chosen == min(truth, key=truth.get) == 4.0, (scores, truth)


def test_the_held_out_photo_is_never_refined_to(sphere, monkeypatch):
    """Each refinement gets every photo but the one it is scored on (a prediction from photos that
    include the predicted one favours a lighter membrane: measured, 2 instead of 4 with the cameras
    off)."""
    calls = []

    def recorded(vertices, triangles, cameras, images, **options):
        calls.append([next(k for k, c in enumerate(sphere["cams"]) if c is cam) for cam in cameras])
        return refine_surface(vertices, triangles, cameras, images, **options)

    monkeypatch.setattr(refine_smoothness, "refine_surface", recorded)
    choose_smoothness(sphere["start"], sphere["T"], sphere["tri_uvs"], sphere["cams"], sphere["images"],
                      held_out=[1, 2], choices=(0.5, 2.0))
    assert calls == [[0, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 3]]


def test_per_photo_options_lose_the_held_out_photos_entry(sphere, monkeypatch):
    seen = []

    def recorded(vertices, triangles, cameras, images, usable=None, **options):
        seen.append(usable)
        return refine_surface(vertices, triangles, cameras, images, usable=usable, **options)

    monkeypatch.setattr(refine_smoothness, "refine_surface", recorded)
    usable = [np.ones((256, 256), bool) for _ in range(4)]
    choose_smoothness(sphere["start"], sphere["T"], sphere["tri_uvs"], sphere["cams"], sphere["images"],
                      held_out=[3], choices=(0.5,), usable=usable)
    assert len(seen) == 1 and [u is usable[k] for u, k in zip(seen[0], (0, 1, 2))] == [True] * 3


def test_a_masked_region_is_neither_baked_nor_scored(sphere):
    """Photo 0 is noise in its middle, which its mask paints out: the choice and the scores are
    those of the clean photos, and without the mask the noise lowers every score."""
    noisy = [img.copy() for img in sphere["images"]]
    noisy[0][64:192, 64:192] = np.random.default_rng(5).random((128, 128, 3)).astype(np.float32)
    usable = [None] * 4
    usable[0] = np.ones((256, 256), bool)
    usable[0][64:192, 64:192] = False
    args = (sphere["start"], sphere["T"], sphere["tri_uvs"], sphere["cams"])
    options = dict(held_out=[0, 1], choices=(0.5, 4.0))
    clean = choose_smoothness(*args, sphere["images"], usable=usable, **options)[1]
    masked = choose_smoothness(*args, noisy, usable=usable, **options)[1]
    unmasked = choose_smoothness(*args, noisy, **options)[1]
    # Measured: masked, the scores are the clean ones (24.51, 19.62 dB); unmasked 18.76, 17.53.
    for c in (0.5, 4.0):
        assert abs(masked[c] - clean[c]) < 0.2, (masked, clean)
        assert unmasked[c] < clean[c] - 1.0, (unmasked, clean)


def test_fewer_than_three_photos_keep_the_first_choice(sphere):
    assert choose_smoothness(sphere["start"], sphere["T"], sphere["tri_uvs"], sphere["cams"][:2],
                             sphere["images"][:2]) == (0.5, {})


def test_more_photos_than_the_cap_are_held_out_spread_around_the_head(sphere):
    """12 photos around the sphere (-80..80 degrees): the 8 held out take both ends and never skip
    two neighbours in a row, whatever order the photos come in (their angle orders them)."""
    cams = ring_cameras(12, size=(64, 64), focal=100.0, start=-80, stop=80)
    held = refine_smoothness.held_out_photos(sphere["V"], cams)
    assert len(held) == refine_smoothness.MAX_HELD_OUT == 8
    assert held[0] == 0 and held[-1] == 11 and np.diff(held).max() <= 2, held
    order = np.random.default_rng(2).permutation(12)
    shuffled = refine_smoothness.held_out_photos(sphere["V"], [cams[k] for k in order])
    assert sorted(int(order[k]) for k in shuffled) == held
