"""Helper for bench/refine.py, run with the Blender Python (``.venv-blender/bin/python``):

    python bench/blender_refine.py CONFIG.json

``bench/blender_bake.py render`` (Cycles, emission shader, Standard view transform, 8-bit sRGB
PNGs; CONFIG as there) with a texture that has detail at skin scale: the benchmark's known
band-limited texture plus band-pass noise (a fixed seed; features of ~4 to ~16 texels at
2048^2, +-0.08 linear), because photo-consistency needs structure a smooth texture lacks.
"""
import json
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import blender_bake  # noqa: E402

import numpy as np  # noqa: E402

_smooth = blender_bake.known_texture


def band_pass_noise(shape, seed=0):
    """Gaussian noise, band-pass filtered in the frequency domain to 4-16 texel features at
    2048^2 (scaled with the map's side), unit standard deviation."""
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal(shape)
    fy = np.fft.fftfreq(shape[0])[:, None]
    fx = np.fft.rfftfreq(shape[1])[None, :]
    f = np.sqrt(fx * fx + fy * fy) * (2048.0 / shape[0])
    band = np.exp(-0.5 * (f / 0.12) ** 2) - np.exp(-0.5 * (f / 0.03) ** 2)
    out = np.fft.irfft2(np.fft.rfft2(noise) * band, s=shape)
    return out / out.std()


def detailed_texture(uv):
    base = _smooth(uv)
    detail = 0.08 * band_pass_noise(uv.shape[:2])
    return np.clip(base + detail[..., None] * np.array([1.0, 0.85, 0.7]), 0.02, 0.98)


if __name__ == "__main__":
    blender_bake.known_texture = detailed_texture
    blender_bake.render(json.loads(pathlib.Path(sys.argv[1]).read_text()))
