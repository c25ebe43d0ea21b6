"""Issue 15, "No ghosting": two photos of a known texture misregistered by 3 px must not give a
double edge in the bake.

Scene: a plane (2 x 2 units, facing -Y) showing a sharp vertical step edge at u = 0.5, rendered
by the independent renderer of texture_scenes.py into two cameras 5 units away at azimuths
-10 and +20 degrees (about 0.95 photo pixels per texel). The second photo is then shifted by
3 pixels to the right (np.roll), standing for a misregistered photo, and both are baked
through the true cameras. The truth for where each photo puts the edge in texture space comes
from projecting the plane's points through the cameras here (not through the bake).

Criterion, on every texel row of the middle half of the map: the 10-90 % width of the baked
edge at most 2 texels, and its 50 % point within 1.5 texels of one photo's edge. The
criterion is checked to reject both the weighted mean (two half-height steps 3 px apart) and
a blurred single edge.
"""
import numpy as np
import pytest
from scipy import ndimage

from core.texture import bake_texture

from texture_scenes import ring_cameras, render

SIZE = 128
SHIFT = 3
LOW, HIGH = 0.2, 0.8


def step_texture(uv):
    value = np.where(uv[..., 0] > 0.5, HIGH, LOW)
    return np.repeat(value[..., None], 3, axis=-1)


def plane(n=8):
    xs = np.linspace(-1.0, 1.0, n + 1)
    X, Z = np.meshgrid(xs, xs)
    V = np.column_stack([X.ravel(), np.zeros(X.size), Z.ravel()])
    UV = np.column_stack([(X.ravel() + 1) / 2, (Z.ravel() + 1) / 2])
    idx = np.arange(V.shape[0]).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    T = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])  # normal -Y
    return V, T, UV


@pytest.fixture(scope="module")
def scene():
    return make_scene()


def make_scene():
    V, T, UV = plane()
    cams = [ring_cameras(1, distance=5.0, size=(160, 160), focal=300.0, start=az, stop=az)[0]
            for az in (-10.0, 20.0)]
    photos = [render(V, T, UV, c, texture=step_texture)[0] for c in cams]
    shifted = np.roll(photos[1], SHIFT, axis=1)
    shifted[:, :SHIFT] = 0.0
    photos[1] = shifted
    # Where each photo's edge lands in texture space (columns, per texel row): the u whose
    # projection is the photo's edge pixel (the true edge's, plus the shift for photo 1).
    rows = np.arange(SIZE // 4, 3 * SIZE // 4)
    edges = []
    u = np.linspace(0.3, 0.7, 4001)
    for k, cam in enumerate(cams):
        cols = []
        for r in rows:
            z = 2.0 * (1.0 - (r + 0.5) / SIZE) - 1.0
            x_edge = cam.project(np.array([[0.0, 0.0, z]]))[0, 0] + (SHIFT if k == 1 else 0)
            xs = cam.project(np.column_stack([2 * u - 1, np.zeros_like(u), np.full_like(u, z)]))[:, 0]
            cols.append(np.interp(x_edge, xs, u) * SIZE)  # a column position (texel centres at c + 0.5)
        edges.append(np.array(cols))
    return V, T, UV[T], cams, photos, rows, edges


def edge_profile(texture, rows):
    """Per row: the 10-90 % width and the 50 % position (in column units, centres at c + 0.5)
    of the step between the plateaus LOW and HIGH, found by linear interpolation from the left
    (the first crossing of 10 %, the last crossing of 90 %)."""
    widths, centres = [], []
    lum = np.asarray(texture, np.float64).mean(axis=2)
    x = np.arange(SIZE) + 0.5
    for r in rows:
        p = (lum[r, SIZE // 4: 3 * SIZE // 4] - LOW) / (HIGH - LOW)
        xs = x[SIZE // 4: 3 * SIZE // 4]

        def first_above(level):
            i = int(np.argmax(p > level))
            return xs[i - 1] + (level - p[i - 1]) / (p[i] - p[i - 1]) * (xs[i] - xs[i - 1])

        def last_below(level):
            i = len(p) - 1 - int(np.argmax(p[::-1] < level))
            return xs[i] + (level - p[i]) / (p[i + 1] - p[i]) * (xs[i + 1] - xs[i])

        widths.append(last_below(0.9) - first_above(0.1))
        centres.append(0.5 * (first_above(0.5) + last_below(0.5)))
    return np.array(widths), np.array(centres)


def no_double_edge(texture, rows, edges, max_width=2.0, max_offset=1.5):
    widths, centres = edge_profile(texture, rows)
    offset = np.min([np.abs(centres - e) for e in edges], axis=0)
    return bool((widths <= max_width).all() and (offset <= max_offset).all()), widths, offset


def test_photos_put_the_edge_three_texels_apart(scene):
    *_, rows, edges = scene
    gap = np.abs(edges[1] - edges[0])
    assert 2.5 < gap.min() and gap.max() < 4.0


def test_bake_shows_one_edge_not_two(scene):
    V, T, tri_uvs, cams, photos, rows, edges = scene
    result = bake_texture(V, T, tri_uvs, cams, photos, SIZE)
    ok, widths, offset = no_double_edge(result.texture, rows, edges)
    # Measured: widths 0.87 texel, offsets 0.01 texel (the weighted mean: widths 4.3).
    assert ok, (widths.max(), offset.max())


def test_weighted_mean_shows_a_double_edge(scene):
    # The bake before issue 15 averages the two copies: the criterion must see that.
    V, T, tri_uvs, cams, photos, rows, edges = scene
    result = bake_texture(V, T, tri_uvs, cams, photos, SIZE, blend="mean")
    ok, widths, _ = no_double_edge(result.texture, rows, edges)
    assert not ok and np.median(widths) > 2.5


def test_a_blurred_edge_does_not_pass(scene):
    V, T, tri_uvs, cams, photos, rows, edges = scene
    result = bake_texture(V, T, tri_uvs, cams, photos, SIZE)
    blurred = ndimage.gaussian_filter(result.texture, (1.0, 1.0, 0))
    ok, widths, _ = no_double_edge(blurred, rows, edges)
    assert not ok and widths.min() > 2.0
