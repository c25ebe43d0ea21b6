"""An experiment, not part of the product: does warping each photo's texture onto the others by
optical flow in texture space ("Floating Textures", Eisemann et al. 2008, done once at bake time)
make a left-out photo's prediction better? (issue 15, docs/benchmarks.md, "Warping each photo's
texture onto the others").

    .venv-core/bin/python scripts/texture_flow.py CAMERAS POINTS FITTED_OBJ [--size 1024]

``CAMERAS`` the aligned cameras of ``python -m core align`` (all the photos), ``POINTS`` the
points they were fitted from (only for the scored face region, the points' hull, as the held-back
check scores), ``FITTED_OBJ`` the fitted head. For every left-out photo k the other photos are
baked (``bake_texture(per_view=True)``) and the head is rendered through camera k with the
view-dependent material (``bench.leave_one_out.render_view_dependent``) from

- *as baked*: each photo's own texture C^j and weight m^j;
- *warped onto photo k*: each C^j (and m^j) warped by its flow onto photo k's own texture, baked
  from photo k alone: an oracle, since the prediction has no photo k; it bounds what any warp
  of the other photos' textures could gain;
- *warped onto the others*: each C^j warped by its flow onto the weighted mean of the other
  photos' textures (j left out), weights m^j: what a bake could do without photo k.

The flow is pyramidal Lucas-Kanade (4 levels, 4 warps each, Gaussian window sigma 4 texels,
smoothed by normalised convolution, clamped at 10 texels) on the high-passed square root of the
luminance (a normalised Gaussian of sigma 6 texels removed), over the texels both textures see.
Printed: PSNR over the face per left-out photo and the median (lowest) over them.
"""
import argparse
import json
import pathlib
import sys
import types

import numpy as np
from scipy import ndimage

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from bench.leave_one_out import render_texture_map, render_view_dependent  # noqa: E402
from bench.leave_one_out_real import FIT_UP, hull_mask, psnr  # noqa: E402
from core.colour import linear_to_srgb  # noqa: E402
from core.formats import read_cameras  # noqa: E402
from core.imageio import read_photo  # noqa: E402
from core.obj import read_obj  # noqa: E402
from core.texture import bake_texture  # noqa: E402
from core.view_dependent import photo_directions, view_cells  # noqa: E402

SEEN = 1e-3  # a weight above this: the texel is the photo's


def _structure(colour, mask, sigma=6.0):
    """High-passed sqrt-luminance over ``mask`` (what the flow matches; the light's broad
    differences between photos removed)."""
    lum = np.sqrt(np.maximum(colour @ np.array([0.2126, 0.7152, 0.0722], np.float32), 0.0))
    low = ndimage.gaussian_filter(lum * mask, sigma) / np.maximum(ndimage.gaussian_filter(mask, sigma), 1e-6)
    return (lum - low) * mask


def _smooth(x, trust, sigma):
    return ndimage.gaussian_filter(x * trust, sigma) / np.maximum(ndimage.gaussian_filter(trust, sigma), 1e-6)


def warp(image, u, v):
    """``image`` sampled at (x + u, y + v), bilinearly."""
    H, W = image.shape[:2]
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    coords = [yy + v, xx + u]
    if image.ndim == 2:
        return ndimage.map_coordinates(image, coords, order=1, mode="nearest")
    return np.stack([ndimage.map_coordinates(image[..., c], coords, order=1, mode="nearest")
                     for c in range(image.shape[2])], axis=-1)


def flow(source, source_mask, target, target_mask, levels=4, warps=4, window=4.0, smooth=2.0, clamp=10.0):
    """(u, v) with ``source``(x + u, y + v) ~ ``target``(x, y) where both are seen."""
    s_full, t_full = _structure(source, source_mask), _structure(target, target_mask)
    H, W = s_full.shape
    u = np.zeros((H, W), np.float32)
    v = np.zeros((H, W), np.float32)
    for level in range(levels - 1, -1, -1):
        f = 2 ** level

        def down(x):
            return ndimage.zoom(ndimage.gaussian_filter(x, 0.5 * f) if f > 1 else x, 1.0 / f, order=1)

        S, T, Ms, Mt = down(s_full), down(t_full), down(source_mask), down(target_mask)
        h, w = T.shape
        uu = ndimage.zoom(u, (h / H, w / W), order=1) / f
        vv = ndimage.zoom(v, (h / H, w / W), order=1) / f
        for _ in range(warps):
            Sw = warp(S, uu, vv)
            both = ((warp(Ms, uu, vv) > 0.5) & (Mt > 0.5)).astype(np.float32)
            gy, gx = np.gradient(0.5 * (Sw + T))
            diff = Sw - T
            a = ndimage.gaussian_filter(both * gx * gx, window) + 1e-4
            b = ndimage.gaussian_filter(both * gx * gy, window)
            c = ndimage.gaussian_filter(both * gy * gy, window) + 1e-4
            p = ndimage.gaussian_filter(both * gx * diff, window)
            q = ndimage.gaussian_filter(both * gy * diff, window)
            det = a * c - b * b
            trust = (ndimage.gaussian_filter(both, window) > 0.3).astype(np.float32)
            uu = np.clip(_smooth(uu - trust * (c * p - b * q) / det, trust + 1e-3, smooth), -clamp / f, clamp / f)
            vv = np.clip(_smooth(vv - trust * (a * q - b * p) / det, trust + 1e-3, smooth), -clamp / f, clamp / f)
        u = (ndimage.zoom(uu, (H / h, W / w), order=1) * f)[:H, :W]
        v = (ndimage.zoom(vv, (H / h, W / w), order=1) * f)[:H, :W]
    return u, v


def warped(textures, weights, targets, target_masks):
    out_t, out_w = [], []
    for C, m, target, target_mask in zip(textures, weights, targets, target_masks):
        u, v = flow(C, (m > SEEN).astype(np.float32), target, target_mask)
        out_t.append(warp(C, u, v).astype(np.float32))
        out_w.append(warp(m, u, v).astype(np.float32))
    return out_t, out_w


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("cameras")
    parser.add_argument("points")
    parser.add_argument("fitted")
    parser.add_argument("--size", type=int, default=1024)
    args = parser.parse_args()
    cf = read_cameras(pathlib.Path(args.cameras))
    named = {pathlib.Path(p["image"]).name: p["points"]
             for p in json.loads(pathlib.Path(args.points).read_text())["photos"]}
    mesh = read_obj(pathlib.Path(args.fitted))
    V, T, tuv = mesh.vertices, mesh.triangles(), mesh.triangle_uvs()
    images = [read_photo(cf.base_dir / c.image) for c in cf.cameras]
    variants = ("as baked", "warped onto photo k", "warped onto the others")
    scores = {name: [] for name in variants}
    for k, cam in enumerate(cf.cameras):
        name = pathlib.Path(cam.image).name
        photo = linear_to_srgb(images[k]).astype(np.float64)
        _, tid = render_texture_map(V, T, tuv, cam, np.zeros((4, 4, 3), np.float32))
        face = ndimage.binary_erosion((tid >= 0) & hull_mask(list(named[name].values()), cam.width, cam.height))
        others = [j for j in range(len(images)) if j != k]
        cams = [cf.cameras[j] for j in others]
        cells = view_cells(photo_directions(V, cams), up=FIT_UP)
        r = bake_texture(V, T, tuv, cams, [images[j] for j in others], args.size, per_view=True)
        C = [np.asarray(t, np.float32) for t in r.per_view_textures]
        m = [np.asarray(w, np.float32) for w in r.weights]

        def score(textures, weights):
            result = types.SimpleNamespace(texture=r.texture, per_view_textures=textures, weights=weights,
                                           soft_weight=r.soft_weight)
            return psnr(linear_to_srgb(render_view_dependent(V, T, tuv, cam, result, cells)[0]), photo, face)

        own = bake_texture(V, T, tuv, [cam], [images[k]], args.size, per_view=True)
        own_mask = (np.asarray(own.weights[0]) > SEEN).astype(np.float32)
        W, Cs = np.stack(m), np.stack(C)
        total, summed = W.sum(axis=0), np.einsum("kij,kijc->ijc", W, Cs)
        rest = [(summed - m[j][..., None] * C[j]) / np.maximum(total - m[j], 1e-6)[..., None] for j in range(len(C))]
        rest_masks = [(total - m[j] > 0.05).astype(np.float32) for j in range(len(C))]
        row = {"as baked": score(C, m),
               "warped onto photo k": score(*warped(C, m, [np.asarray(own.per_view_textures[0], np.float32)] * len(C),
                                                    [own_mask] * len(C))),
               "warped onto the others": score(*warped(C, m, rest, rest_masks))}
        for key, value in row.items():
            scores[key].append(value)
        print(name, "  ".join(f"{key} {value:.2f}" for key, value in row.items()), flush=True)
    for key in variants:
        a = np.array(scores[key])
        print(f"{key}: median {np.median(a):.2f} dB (lowest {a.min():.2f})")


if __name__ == "__main__":
    main()
