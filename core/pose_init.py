"""A camera's first pose from the generic mesh alone (issue 3, "Initialisation").

Nothing about the photo is assumed beyond its clicked features and the generic mesh's 3D
positions of them: not its name, not its place in the list, not which way is up in the mesh.
Any view, frontal to full profile, from above or below, rolled, is found by a coarse search
over all orientations followed by Levenberg-Marquardt on the reprojection error:

1. candidate rotations: viewing directions spread evenly over the sphere (a Fibonacci
   lattice) times rolls about the viewing axis every 30 degrees;
2. candidate focal lengths: the known one, or a geometric series covering 15-250 mm
   (35 mm-equivalent, on the image diagonal);
3. for each rotation R and focal f the translation follows by linear least squares from
   x (r_z . p + t_z) = f (r_x . p + t_x), y (r_z . p + t_z) = f (r_y . p + t_y);
4. candidates with every point in front of the camera are ranked by reprojection rms and the
   best few distinct ones refined (``core.bundle.adjust``, points fixed, focal fixed at its
   guess: with the generic's shape, not the person's, a free focal length tends to run off
   towards an orthographic camera); the lowest reprojection error wins.
"""
import numpy as np

from .bundle import adjust, residuals, rms

#: 35 mm-equivalent focal lengths tried when a photo's focal length is unknown (mm, diagonal).
FOCAL_GUESSES_MM = (15.0, 24.0, 35.0, 50.0, 75.0, 110.0, 160.0, 250.0)
FULL_FRAME_DIAGONAL_MM = float(np.hypot(36.0, 24.0))


def sphere_directions(n):
    """n unit vectors spread evenly over the sphere (Fibonacci lattice)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (1.0 + 5.0 ** 0.5) * i
    r = np.sqrt(1.0 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def candidate_rotations(n_directions=120, n_rolls=12):
    """World-to-camera rotations whose optical axes (third rows) cover the sphere, each at
    ``n_rolls`` rolls: (n_directions * n_rolls, 3, 3)."""
    d = sphere_directions(n_directions)
    helper = np.where((np.abs(d[:, 0]) < 0.9)[:, None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    x0 = np.cross(helper, d)
    x0 /= np.linalg.norm(x0, axis=1, keepdims=True)
    y0 = np.cross(d, x0)
    a = np.arange(n_rolls) * 2.0 * np.pi / n_rolls
    x = np.cos(a)[None, :, None] * x0[:, None, :] + np.sin(a)[None, :, None] * y0[:, None, :]
    z = np.broadcast_to(d[:, None, :], x.shape)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=2).reshape(-1, 3, 3)


_ROTATIONS = None


def _rotations():
    global _ROTATIONS
    if _ROTATIONS is None:
        _ROTATIONS = candidate_rotations()
    return _ROTATIONS


def translations_for(q, f, xy):
    """Least-squares translations (C, F, 3) for rotated points q = R p (C, n, 3) at focals f (F,).

    Rows per point: f t_x - x t_z = x (r_z . p) - f (r_x . p), f t_y - y t_z = y (r_z . p) - f (r_y . p);
    the normal matrix depends on f only.
    """
    x, y = xy[:, 0], xy[:, 1]
    n = len(x)
    out = np.empty((q.shape[0], len(f), 3))
    sx = (x[None] * q[..., 2]).sum(1), q[..., 0].sum(1)          # sum x q_z, sum q_x
    sy = (y[None] * q[..., 2]).sum(1), q[..., 1].sum(1)
    sz = ((x * x)[None] * q[..., 2] + (y * y)[None] * q[..., 2]).sum(1), (x[None] * q[..., 0] + y[None] * q[..., 1]).sum(1)
    for j, fj in enumerate(f):
        A = np.array([[fj * fj * n, 0.0, -fj * x.sum()], [0.0, fj * fj * n, -fj * y.sum()],
                      [-fj * x.sum(), -fj * y.sum(), float((x * x + y * y).sum())]])
        b = np.column_stack([fj * (sx[0] - fj * sx[1]), fj * (sy[0] - fj * sy[1]), -(sz[0] - fj * sz[1])])
        out[:, j] = np.linalg.solve(A, b.T).T
    return out


def focal_guesses(width, height):
    """Focal lengths in pixels for ``FOCAL_GUESSES_MM`` on a width x height photo."""
    diag = float(np.hypot(width, height))
    return np.array(FOCAL_GUESSES_MM) / FULL_FRAME_DIAGONAL_MM * diag


def initial_pose(X, xy, width, height, focal_px=None, n_refine=6):
    """A camera (R, t, f) that projects the 3D points X onto the image points xy.

    Parameters
    ----------
    X : (n, 3) array_like
        3D positions (the generic mesh's), n >= 4.
    xy : (n, 2) array_like
        Image points relative to the principal point (pixels, y down).
    width, height : int
        The photo's size (sets the focal lengths tried).
    focal_px : float or None
        A known focal length, held fixed.
    n_refine : int
        How many distinct coarse candidates are refined.

    Returns
    -------
    R : (3, 3), t : (3,), f : float, rms_px : float

    Examples
    --------
    >>> from core.camera import look_at
    >>> X = np.random.default_rng(0).normal(size=(10, 3))
    >>> R0, t0 = look_at([8.0, -20.0, 5.0], [0.0, 0.0, 0.0])
    >>> Xc = X @ R0.T + t0
    >>> xy = 2000.0 * Xc[:, :2] / Xc[:, 2:]
    >>> R, t, f, err = initial_pose(X, xy, 1500, 2000, focal_px=2000.0)
    >>> bool(err < 1e-6 and np.allclose(R, R0) and np.allclose(t, t0))
    True
    """
    X = np.asarray(X, dtype=np.float64)
    xy = np.asarray(xy, dtype=np.float64)
    Rs = _rotations()
    focals = np.array([float(focal_px)]) if focal_px else focal_guesses(width, height)
    nR, nF = len(Rs), len(focals)
    q = np.matmul(X[None], Rs.transpose(0, 2, 1))            # (C, n, 3)
    T = translations_for(q, focals, xy)                        # (C, F, 3)
    Xc = q[:, None, :, :] + T[:, :, None, :]                   # (C, F, n, 3)
    z = Xc[..., 2]
    front = np.all(z > 0, axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        proj = focals[None, :, None, None] * Xc[..., :2] / z[..., None]
        score = np.sqrt(np.mean(np.sum((proj - xy) ** 2, axis=3), axis=2))
    score = np.where(front & np.isfinite(score), score, np.inf).reshape(-1)
    R_all = np.repeat(Rs, nF, axis=0)
    f_all = np.tile(focals, nR)
    T = T.reshape(-1, 3)
    order = np.argsort(score, kind="stable")
    chosen = []
    for c in order:
        if not np.isfinite(score[c]) or len(chosen) >= n_refine:
            break
        if all(_angle(R_all[c], R_all[o]) > 25.0 or f_all[c] != f_all[o] for o in chosen):
            chosen.append(c)
    if not chosen:  # nothing in front: fall back to the plain best score
        chosen = [int(order[0])]
    cam = np.zeros(len(X), dtype=np.int64)
    pt = np.arange(len(X))
    best = None
    for c in chosen:
        R, t, f, _, info = adjust(R_all[c][None], T[c][None], np.array([f_all[c]]), X, cam, pt, xy,
                                  cam_free=[True], focal_free=[False],
                                  point_free=np.zeros(len(X), bool), max_iterations=40, ftol=1e-8)
        res, zz = residuals(R, t, f, X, cam, pt, xy)
        err = rms(res) if np.all(zz > 0) else np.inf
        if best is None or err < best[3]:
            best = (R[0], t[0], float(f[0]), err)
    return best


def _angle(Ra, Rb):
    c = (np.trace(Ra @ Rb.T) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))
