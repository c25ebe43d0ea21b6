"""Synthetic scenes for the texture tests: meshes with a known analytic texture, rendered into
known cameras by a small independent numpy renderer (per-triangle loop, perspective-correct
UV interpolation, nearest depth wins). Not a test module: imported by test_texture*.py."""
import numpy as np

from core.camera import Camera, look_at


def band_texture(uv):
    """A smooth, band-limited RGB texture in linear light, values in [0.1, 0.9]."""
    u, v = uv[..., 0], uv[..., 1]
    r = 0.5 + 0.3 * np.sin(2 * np.pi * 2 * u) * np.cos(2 * np.pi * 1.5 * v)
    g = 0.5 + 0.3 * np.cos(2 * np.pi * 3 * u + 1.0)
    b = 0.5 + 0.3 * np.sin(2 * np.pi * 2 * v + 0.5)
    return np.stack([r, g, b], axis=-1)


def sphere_band(n_lat=24, n_lon=48, radius=1.0, lat_max=70.0):
    """An open sphere band (latitudes +-lat_max, Z up), seam column duplicated so the lat-long
    UVs are per vertex: u = longitude / 360 (front = -Y at u = 0.5), v = latitude mapped to [0, 1]."""
    lat = np.radians(np.linspace(-lat_max, lat_max, n_lat + 1))
    lon = np.linspace(0.0, 2 * np.pi, n_lon + 1)
    LA, LO = np.meshgrid(lat, lon, indexing="ij")
    # longitude 0 at the back (+Y), pi at the front (-Y): u = 0.5 faces -Y
    x = radius * np.cos(LA) * -np.sin(LO)
    y = radius * np.cos(LA) * np.cos(LO)
    z = radius * np.sin(LA)
    V = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    UV = np.column_stack([(LO / (2 * np.pi)).ravel(), ((LA - lat[0]) / (lat[-1] - lat[0])).ravel()])
    idx = np.arange(V.shape[0]).reshape(n_lat + 1, n_lon + 1)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    # Counter-clockwise seen from outside: normals point outward.
    T = np.concatenate([np.stack([a, d, c], 1), np.stack([a, c, b], 1)])
    fn = np.cross(V[T[:, 1]] - V[T[:, 0]], V[T[:, 2]] - V[T[:, 0]])
    centre = V[T].mean(axis=1)
    flip = np.einsum("ij,ij->i", fn, centre) < 0
    T[flip] = T[flip][:, [0, 2, 1]]
    return V, T, UV


def ring_cameras(n=4, distance=4.0, size=(160, 160), focal=260.0, elevation=0.0, start=-90.0, stop=90.0):
    """n cameras looking at the origin from azimuths start..stop degrees around Z (0 = -Y, front)."""
    cams = []
    w, h = size
    for az in np.radians(np.linspace(start, stop, n)):
        el = np.radians(elevation)
        centre = distance * np.array([np.sin(az) * np.cos(el), -np.cos(az) * np.cos(el), np.sin(el)])
        R, t = look_at(centre, [0.0, 0.0, 0.0])
        cams.append(Camera(R, t, focal, [w / 2.0, h / 2.0], w, h))
    return cams


def render(vertices, triangles, vertex_uvs, camera, texture=band_texture, background=0.0):
    """Render the textured mesh into ``camera``: (H, W, 3) float32 linear and the hit mask.

    Each pixel centre gets the texture at the perspective-correct UV of the nearest triangle.
    """
    W, H = camera.width, camera.height
    xc = camera.to_camera(vertices)
    z = xc[:, 2]
    p = camera.focal_px * xc[:, :2] / z[:, None] + camera.principal_point
    depth = np.full((H, W), np.inf)
    uv_img = np.zeros((H, W, 2))
    for tri in triangles:
        if (z[tri] <= 0).any():
            continue
        q = p[tri]
        x0, y0 = np.floor(q.min(axis=0)).astype(int)
        x1, y1 = np.ceil(q.max(axis=0)).astype(int)
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, W), min(y1, H)
        if x1 <= x0 or y1 <= y0:
            continue
        X, Y = np.meshgrid(np.arange(x0, x1) + 0.5, np.arange(y0, y1) + 0.5)
        M = np.array([[q[1, 0] - q[0, 0], q[2, 0] - q[0, 0]], [q[1, 1] - q[0, 1], q[2, 1] - q[0, 1]]])
        if abs(np.linalg.det(M)) < 1e-12:
            continue
        Minv = np.linalg.inv(M)
        rel = np.stack([X - q[0, 0], Y - q[0, 1]], axis=-1)
        l12 = rel @ Minv.T
        l = np.concatenate([1 - l12.sum(-1, keepdims=True), l12], axis=-1)
        inside = (l >= -1e-9).all(-1)
        if not inside.any():
            continue
        w = l / z[tri]  # perspective-correct: interpolate attributes / z, then divide by 1 / z
        inv_z = w.sum(-1)
        zz = 1.0 / inv_z
        uv = (w @ vertex_uvs[tri]) / inv_z[..., None]
        sub = depth[y0:y1, x0:x1]
        better = inside & (zz < sub)
        sub[better] = zz[better]
        uv_img[y0:y1, x0:x1][better] = uv[better]
    hit = np.isfinite(depth)
    img = np.full((H, W, 3), background, dtype=np.float64)
    img[hit] = texture(uv_img[hit])
    return img.astype(np.float32), hit


def psnr(a, b, mask=None):
    err = (np.asarray(a, np.float64) - np.asarray(b, np.float64)) ** 2
    if mask is not None:
        err = err[mask]
    return float(10 * np.log10(1.0 / max(err.mean(), 1e-20)))


def texel_uvs(size):
    """(S, S, 2) UV of every texel centre (row 0 = v near 1)."""
    c = (np.arange(size) + 0.5) / size
    u, v = np.meshgrid(c, 1.0 - c)
    return np.stack([u, v], axis=-1)
