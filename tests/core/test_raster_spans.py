"""The scanline enumeration of ``core.raster`` (``_row_spans``, ``_spans``) against the
straightforward one (every pixel of each triangle's bounding box): the rasterisers must give the
same texels, triangles, barycentric coordinates, overlaps and depths with either."""
import numpy as np
import pytest

from core import raster


def _random_triangles(rng, n, scale):
    centres = rng.uniform(-0.1, 1.1, size=(n, 1, 2))
    tris = centres + rng.normal(scale=scale, size=(n, 3, 2))
    # A few slivers, degenerate and axis-aligned triangles (zero slopes in x).
    tris[0] = [[0.2, 0.2], [0.6, 0.2], [0.2, 0.7]]
    tris[1] = [[0.3, 0.3], [0.3, 0.3], [0.5, 0.6]]
    tris[2] = [[0.1, 0.5], [0.9, 0.5001], [0.5, 0.5]]
    tris[3] = [[0.25, 0.25], [0.25, 0.75], [0.75, 0.75]]
    return tris


def _box_rows(x0, x1, y0, y1, k, margin=None):
    """Every row of every triangle's box, whole: the spans without the culling."""
    w, h = np.maximum(x1 - x0, 0), np.maximum(y1 - y0, 0)
    tris = np.flatnonzero((w > 0) & (h > 0))
    hn = h[tris]
    row_tri = np.repeat(tris, hn)
    row_y = np.arange(int(hn.sum())) - np.repeat(np.cumsum(hn) - hn, hn) + y0[row_tri]
    return row_tri, row_y, x0[row_tri], w[row_tri]


def _by_boxes(monkeypatch):
    monkeypatch.setattr(raster, "_row_spans", _box_rows)


@pytest.mark.parametrize("seed", [0, 1])
def test_uv_rasterisation_equals_the_bounding_box_reference(seed, monkeypatch):
    rng = np.random.default_rng(seed)
    uv = _random_triangles(rng, 400, 0.03)  # overlapping, partly outside the tile
    fast = raster.rasterise_uv(uv, 97)
    _by_boxes(monkeypatch)
    ref = raster.rasterise_uv(uv, 97)
    assert len(ref.index) > 3000 and ref.overlap_texels > 100
    np.testing.assert_array_equal(fast.index, ref.index)
    np.testing.assert_array_equal(fast.triangle, ref.triangle)
    np.testing.assert_array_equal(fast.bary, ref.bary)
    assert fast.overlap_texels == ref.overlap_texels
    np.testing.assert_array_equal(fast.overlap_triangles, ref.overlap_triangles)


def test_depth_buffer_equals_the_bounding_box_reference(monkeypatch):
    rng = np.random.default_rng(2)
    tris = _random_triangles(rng, 300, 0.05).reshape(-1, 2) * [120, 80]
    depth = rng.uniform(1.0, 5.0, size=len(tris))
    faces = np.arange(len(tris)).reshape(-1, 3)
    fast = raster.depth_buffer(tris, depth, faces, 120, 80)
    _by_boxes(monkeypatch)
    ref = raster.depth_buffer(tris, depth, faces, 120, 80)
    assert np.isfinite(ref).sum() > 2000
    np.testing.assert_array_equal(fast, ref)


def _depth_per_pixel(pixels, depth, faces, width, height):
    """The z-buffer by the definition: every pixel of every triangle's box tested on its own
    (``_barycentric``, the rasterisers' per-pixel arithmetic, tolerance -1e-6), 1 / z affine."""
    corners = pixels[faces]
    inv = 1.0 / depth[faces]
    k = raster._affine_barycentric(corners)
    zbuf = np.full(width * height, np.inf)
    x0, x1, y0, y1 = raster._boxes(corners, width, height)
    for t, x, y in raster._chunks(x0, x1, y0, y1):
        b0, b1, b2 = raster._barycentric(k, t, x + 0.5, y + 0.5)
        inside = (b0 >= -1e-6) & (b1 >= -1e-6) & (b2 >= -1e-6)
        d1, d2 = inv[t, 1] - inv[t, 0], inv[t, 2] - inv[t, 0]
        q0 = d1 * k[t, 0] + d2 * k[t, 3]
        q1 = d1 * k[t, 1] + d2 * k[t, 4]
        q2 = d1 * k[t, 2] + d2 * k[t, 5] + inv[t, 0]
        inv_z = q0 * (x + 0.5) + q1 * (y + 0.5) + q2
        np.minimum.at(zbuf, (y * width + x)[inside], 1.0 / inv_z[inside])
    return zbuf.reshape(height, width)


@pytest.mark.parametrize("seed", [4, 5])
def test_depth_buffer_keeps_the_pixels_a_test_per_pixel_keeps(seed):
    # Its spans are trimmed by testing their ends only (``_inside_spans``): the pixels and depths
    # must be those of a test of every pixel, slivers and triangles wider than the image included.
    rng = np.random.default_rng(seed)
    tris = _random_triangles(rng, 300, 0.05).reshape(-1, 2) * [120, 80]
    tris[-6:] = rng.uniform(-400, 500, size=(6, 2))  # two triangles far larger than the image
    depth = rng.uniform(1.0, 5.0, size=len(tris))
    faces = np.arange(len(tris)).reshape(-1, 3)
    fast = raster.depth_buffer(tris, depth, faces, 120, 80)
    ref = _depth_per_pixel(tris, depth, faces, 120, 80)
    assert 2000 < np.isfinite(ref).sum() < ref.size
    np.testing.assert_array_equal(fast, ref)


def test_depth_buffer_tolerance_at_the_pixel_centres():
    # Two triangles whose diagonal edge passes just right of the centres (t + 0.5, t + 0.5): at
    # those centres the barycentric coordinate of the corner (40, 0) is -5e-7 (inside, for the
    # tolerance of -1e-6) and -2e-6 (outside). A near-horizontal edge (1e-7 px over 50 px), and
    # a triangle far larger than the image, whose span ends lie far beyond the pixels inside.
    eps_in, eps_out = 5e-7 * 40, 2e-6 * 40
    corners = np.array([[eps_in, 0.0], [40.0 + eps_in, 40.0], [40.0, 0.0],
                        [60.0 + eps_out, 0.0], [100.0 + eps_out, 40.0], [100.0, 0.0],
                        [60.0, 50.5 - 1e-7], [110.0, 50.5], [85.0, 45.0],
                        [-3e4, 75.2], [3e4, 75.2], [0.0, 3e4]])
    depth = np.linspace(1.0, 2.0, len(corners))
    faces = np.arange(len(corners)).reshape(-1, 3)
    fast = raster.depth_buffer(corners, depth, faces, 120, 80)
    ref = _depth_per_pixel(corners, depth, faces, 120, 80)
    t = np.arange(1, 39)
    assert np.isfinite(ref[t, t]).all() and np.isinf(ref[t, 60 + t]).all()
    assert np.isfinite(ref[79]).all() and np.isinf(ref[74]).all()
    np.testing.assert_array_equal(fast, ref)


def test_depth_buffer_of_a_sliver_whose_rounding_flickers():
    # A near-collinear sliver straddling the centres of row 3884 (a reviewer's case): its
    # barycentric coordinates round in steps of about 1e-3, so the per-pixel test keeps x 6231
    # and 6233-6828 but not 6232, a gap that testing a span's ends would fill. Slivers like it
    # (``_ill_conditioned``) are tested pixel by pixel.
    corners = np.array([[2216.367107762299, 3884.500000009695], [3312.9957272088805, 3884.5000000009913],
                        [6943.3658904614285, 3884.49999999976]])
    zbuf = raster.depth_buffer(corners, np.array([2.26, 4.07, 1.69]), [[0, 1, 2]], 6944, 3885)
    x = np.arange(2216, 6944)
    k = raster._affine_barycentric(corners[None])
    b0, b1, b2 = raster._barycentric(k, np.zeros(len(x), np.int64), x + 0.5, np.full(len(x), 3884.5))
    inside = (b0 >= -1e-6) & (b1 >= -1e-6) & (b2 >= -1e-6)
    assert inside[6231 - 2216] and not inside[6232 - 2216] and inside.sum() == 597
    np.testing.assert_array_equal(np.isfinite(zbuf[3884, 2216:]), inside)
    assert np.isfinite(zbuf).sum() == 597


def test_spans_cover_every_pixel_near_a_triangle():
    rng = np.random.default_rng(3)
    corners = _random_triangles(rng, 200, 0.04) * 64
    x0, x1, y0, y1 = raster._boxes(corners, 64, 64)
    k = raster._affine_barycentric(corners)
    near = set()
    for t, x, y in raster._chunks(x0, x1, y0, y1):
        b = raster._barycentric(k, t, x + 0.5, y + 0.5)
        keep = np.minimum(np.minimum(b[0], b[1]), b[2]) >= -1e-6
        near.update(zip(t[keep].tolist(), x[keep].tolist(), y[keep].tolist()))
    spans = set()
    for t, x, y in raster._spans(x0, x1, y0, y1, k):
        spans.update(zip(t.tolist(), x.tolist(), y.tolist()))
    assert len(near) > 1000
    assert near <= spans
