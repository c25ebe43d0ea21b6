"""Reprojection error and its joint minimisation (Levenberg-Marquardt bundle adjustment) in numpy.

The optional last stage of the fit (issue 3: "then optionally all unknowns are refined together,
for example Gauss-Newton on the reprojection error"), and the pose refinement of the
initialisation (points held fixed).

Observation j of feature i in photo k is an image point (x_j, y_j) relative to the principal
point (pixels, y down). With camera coordinates X = R^k p_i + t^k the residual is

    e_j = f^k (X_x / X_z, X_y / X_z) - (x_j, y_j).

Rotations are updated by a left increment R <- Rodrigues(omega) R, so dX/d omega = -[R p]_x
(the cross-product matrix of R p, ``core.camera.skew``); dX/dt = I, dX/dp = R and
d e / d f = (X_x / X_z, X_y / X_z).
"""
import numpy as np

from .camera import rodrigues, skew  # noqa: F401  (skew documents the derivative)


def camera_points(R, t, P, cam, pt):
    """Camera coordinates (n, 3) of each observation's point."""
    return np.einsum("nij,nj->ni", R[cam], P[pt]) + t[cam]


def residuals(R, t, f, P, cam, pt, xy):
    """Reprojection residuals (n, 2) in pixels, and the camera depths (n,)."""
    X = camera_points(R, t, P, cam, pt)
    z = X[:, 2]
    safe = np.where(np.abs(z) > 1e-12, z, 1e-12)
    return f[cam, None] * X[:, :2] / safe[:, None] - xy, z


def rms(res):
    """Root mean square of the reprojection error over all observations (pixels)."""
    return float(np.sqrt(np.mean(np.sum(np.asarray(res) ** 2, axis=-1)))) if len(res) else 0.0


def _jacobian(R, t, f, P, cam, pt, cam_col, focal_col, pt_col, n_par):
    n = len(cam)
    X = camera_points(R, t, P, cam, pt)
    x, y, z = X[:, 0], X[:, 1], X[:, 2]
    fz = f[cam] / z
    # d(u, v) / dX : (n, 2, 3)
    dX = np.zeros((n, 2, 3))
    dX[:, 0, 0] = fz
    dX[:, 0, 2] = -fz * x / z
    dX[:, 1, 1] = fz
    dX[:, 1, 2] = -fz * y / z
    J = np.zeros((2 * n, n_par))
    rows = np.arange(2 * n).reshape(n, 2)
    has_cam = cam_col[cam] >= 0
    if has_cam.any():
        sel = np.nonzero(has_cam)[0]
        q = X[sel] - t[cam[sel]]  # R p
        Sq = np.zeros((len(sel), 3, 3))
        Sq[:, 0, 1], Sq[:, 0, 2] = -q[:, 2], q[:, 1]
        Sq[:, 1, 0], Sq[:, 1, 2] = q[:, 2], -q[:, 0]
        Sq[:, 2, 0], Sq[:, 2, 1] = -q[:, 1], q[:, 0]
        d_omega = -np.einsum("nij,njk->nik", dX[sel], Sq)
        c0 = cam_col[cam[sel]]
        cols = c0[:, None] + np.arange(6)[None, :]
        block = np.concatenate([d_omega, dX[sel]], axis=2)  # (m, 2, 6)
        J[rows[sel][:, :, None], cols[:, None, :]] = block
        fsel = sel[focal_col[cam[sel]] >= 0]
        if len(fsel):
            fc = focal_col[cam[fsel]]
            J[rows[fsel, 0], fc] = x[fsel] / z[fsel]
            J[rows[fsel, 1], fc] = y[fsel] / z[fsel]
    has_pt = pt_col[pt] >= 0
    if has_pt.any():
        sel = np.nonzero(has_pt)[0]
        block = np.einsum("nij,njk->nik", dX[sel], R[cam[sel]])
        cols = pt_col[pt[sel]][:, None] + np.arange(3)[None, :]
        J[rows[sel][:, :, None], cols[:, None, :]] = block
    return J


def adjust(R, t, f, P, cam, pt, xy, *, cam_free=None, focal_free=None, point_free=None,
           max_iterations=100, ftol=1e-10, progress_step=None, weights=None, focal_bounds=None):
    """Levenberg-Marquardt on the reprojection error over the free unknowns.

    Minimises 1/2 sum_j c_j |e_j|^2 (``weights`` c_j, default 1: each observation's squared
    error counted c_j times, the weighted least squares of points of unequal reliability) with steps (J^T J + lambda diag(J^T J)) delta = -J^T e
    (Marquardt's scaling, so pixels, radians and centimetres need no hand-made scales). A step
    is accepted only if it lowers the error and keeps every observed point in front of its
    camera (X_z > 0); lambda follows Nielsen's rule (on success times max(1/3, 1 - (2 rho - 1)^3)
    with rho the actual over the predicted decrease; on failure times 2, 4, 8, ...). Stops
    when an accepted step lowers the error by less than ``ftol`` relatively, or when lambda
    exceeds 1e16 (no descent direction left: a minimum).

    Parameters
    ----------
    R : (K, 3, 3), t : (K, 3), f : (K,), P : (N, 3)
        Cameras and points (copied, not modified).
    cam, pt : (n,) int
        Camera and point index of each observation.
    xy : (n, 2)
        Observed image points relative to each photo's principal point.
    cam_free, focal_free : (K,) bool
        Which cameras' pose, and which focal lengths, are unknowns (default all poses, no focal).
    point_free : (N,) bool
        Which points are unknowns (default all).
    weights : (n,) float > 0, optional
        Each observation's weight c_j; residuals and Jacobian rows are scaled by sqrt(c_j).
    focal_bounds : (K, 2) float, optional
        Lowest and highest focal length of each camera: a free focal is projected into its
        range after each step (projected Levenberg-Marquardt). A near-orthographic view does not
        measure its focal length (f and the distance trade off at a flat cost), and unbounded
        it creeps out for hundreds of steps; held at its bound, the rest converges. A held
        focal lets go when its gradient points back into the range (``_released``), so an early
        step that overshot to a bound does not pin it.

    Returns
    -------
    R, t, f, P : refined copies
    info : dict with ``iterations``, ``converged`` (a stopping rule met before
        ``max_iterations``), ``rms_px`` before and after (unweighted), ``focal_at_bound`` (K,)
        bool: which free focal lengths ended on a bound.

    The gauge (7 degrees of freedom) is left free; Marquardt's damping keeps the steps
    bounded along it and the caller fixes it afterwards (``core.similarity``).
    """
    R, t, f, P = (np.array(a, dtype=np.float64) for a in (R, t, f, P))
    K, N = len(R), len(P)
    cam_free = np.ones(K, bool) if cam_free is None else np.asarray(cam_free, bool)
    focal_free = np.zeros(K, bool) if focal_free is None else np.asarray(focal_free, bool) & cam_free
    point_free = np.ones(N, bool) if point_free is None else np.asarray(point_free, bool)
    cam_col = np.full(K, -1)
    focal_col = np.full(K, -1)
    col = 0
    for k in range(K):
        if cam_free[k]:
            cam_col[k] = col
            col += 6
            if focal_free[k]:
                focal_col[k] = col
                col += 1
    pt_col = np.full(N, -1)
    for i in range(N):
        if point_free[i]:
            pt_col[i] = col
            col += 3
    n_par = col
    sw = _root_weights(weights, len(cam))
    res, z = residuals(R, t, f, P, cam, pt, xy)
    start_rms = rms(res)
    res = res * sw
    cost = 0.5 * float(np.sum(res ** 2))
    info = {"iterations": 0, "converged": n_par == 0, "rms_px_start": start_rms, "rms_px": start_rms}
    if n_par == 0 or len(cam) == 0:
        info["converged"] = True
        return R, t, f, P, info
    lo, hi = _focal_limits(focal_bounds, K)
    held = np.zeros(K, bool)  # free focal lengths on a bound (released when the gradient points inward)
    info["focal_at_bound"] = held.tolist()
    lam, nu = 1e-3, 2.0
    for iteration in range(1, max_iterations + 1):
        info["iterations"] = iteration
        J = _jacobian(R, t, f, P, cam, pt, cam_col, focal_col, pt_col, n_par)
        if weights is not None:
            J *= np.repeat(sw[:, 0], 2)[:, None]
        if held.any():
            k_held = np.nonzero(held)[0]
            columns = J[:, focal_col[k_held]]
            let_go = _released(columns.T @ res.reshape(-1), (columns ** 2).sum(axis=0), f[k_held], lo[k_held], cost)
            held[k_held[let_go]] = False
            J[:, focal_col[held]] = 0.0
        g = J.T @ res.reshape(-1)
        H = J.T @ J
        diag = np.diag(H).copy()
        diag = np.where(diag > 0, diag, 1.0) + 1e-12 * max(1.0, float(diag.max()))

        def trial(lam):
            delta = -np.linalg.solve(H + lam * np.diag(diag), g)
            R2, t2, f2, P2 = _apply(R, t, f, P, delta, cam_col, focal_col, pt_col)
            hit = focal_free & ((f2 < lo) | (f2 > hi))
            f2 = np.where(focal_free, np.clip(f2, lo, hi), f2)
            res2, z2 = residuals(R2, t2, f2, P2, cam, pt, xy)
            res2 = res2 * sw
            predicted = -float(g @ delta + 0.5 * delta @ (H @ delta))
            return (R2, t2, f2, P2, res2, hit), 0.5 * float(np.sum(res2 ** 2)), predicted, z2, f2

        step = _damped_step(trial, cost, lam, nu)
        if step is None:
            info["converged"] = True
            break
        (R, t, f, P, res, hit), cost2, predicted, lam = step
        decrease, cost = cost - cost2, cost2
        held |= hit
        info["focal_at_bound"] = held.tolist()
        lam, nu = _nielsen_damping(lam, decrease, predicted), 2.0
        if progress_step is not None:
            progress_step(iteration)
        if decrease <= ftol * max(cost, 1e-300):
            info["converged"] = True
            break
    info["rms_px"] = rms(res / sw)
    return R, t, f, P, info


def _damped_step(trial, cost, lam, nu):
    """Marquardt's inner loop, shared by ``adjust`` and ``adjust_schur``: raise the damping
    (lambda *= nu, nu *= 2) until a step does not raise the cost and keeps every point in
    front of its camera and every focal length positive.

    ``trial(lam)`` solves the damped system and returns (state, cost, predicted decrease, the
    points' depths, the focal lengths), the last two for the acceptance test only; a
    ``LinAlgError`` in it (a singular system) counts as a rejected step. Returns (state, cost,
    predicted decrease, lambda), or None when lambda reaches 1e16 without a step (converged:
    no step lowers the cost)."""
    while lam < 1e16:
        try:
            state, cost2, predicted, z2, f2 = trial(lam)
        except np.linalg.LinAlgError:
            state = None
        if state is not None and np.all(z2 > 0) and np.isfinite(cost2) and cost2 <= cost and np.all(f2 > 0):
            return state, cost2, predicted, lam
        lam *= nu
        nu *= 2.0
    return None


def _nielsen_damping(lam, decrease, predicted):
    """Nielsen's damping update after an accepted step: lambda shrinks by up to 3 when the
    model predicted the decrease well (rho = decrease / predicted near 1), and grows when not
    (Madsen, Nielsen and Tingleff, "Methods for Non-Linear Least Squares Problems", 2004, 3.2)."""
    rho = decrease / predicted if predicted > 0 else 0.0
    return max(lam * max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3), 1e-15)


def _root_weights(weights, n):
    """(n, 1) square roots of the observations' weights (ones when None)."""
    if weights is None:
        return np.ones((n, 1))
    w = np.asarray(weights, dtype=np.float64).reshape(n)
    if not np.all(np.isfinite(w) & (w > 0)):
        raise ValueError("observation weights must be finite and positive")
    return np.sqrt(w)[:, None]


def _released(gradient, curvature, focal, lower, cost, worth=1e-6):
    """Which held focal lengths leave their bound.

    The active-set rule of projected gradient methods (Nocedal and Wright, "Numerical
    Optimization", 2006, section 16.7): a bound lets go when the cost's gradient g = dE/df points
    into the range (negative at the lower bound, positive at the upper). An early step that
    overshot to a bound is so undone. A focal the photos do not measure has a gradient near
    zero at its bound, of whichever sign the noise gives it; so a bound lets go only when moving
    that focal alone would lower the cost by more than ``worth`` of it: the Gauss-Newton step
    on f alone lowers E by g^2 / (2 h), h = sum (d r / d f)^2 its curvature. The flag
    ``focal_at_bound`` then does not come and go with the noise.

    gradient, curvature : (k,) g and h of the held focal lengths; focal, lower : (k,) f and the
    lower bounds (a focal not on its lower bound is on its upper); cost : E = sum r^2 / 2.
    """
    inward = np.where(focal <= lower, gradient < 0.0, gradient > 0.0)
    return inward & (gradient ** 2 > 2.0 * worth * max(cost, 1e-300) * np.maximum(curvature, 1e-300))


def _focal_limits(focal_bounds, K):
    """(lo, hi) arrays of ``focal_bounds`` (K, 2), or (0, inf) without bounds."""
    if focal_bounds is None:
        return np.zeros(K), np.full(K, np.inf)
    b = np.asarray(focal_bounds, dtype=np.float64).reshape(K, 2)
    return b[:, 0], b[:, 1]


def _apply(R, t, f, P, delta, cam_col, focal_col, pt_col):
    R2, t2, f2, P2 = R.copy(), t.copy(), f.copy(), P.copy()
    for k in np.nonzero(cam_col >= 0)[0]:
        c = cam_col[k]
        R2[k] = rodrigues(delta[c:c + 3]) @ R[k]
        t2[k] = t[k] + delta[c + 3:c + 6]
        if focal_col[k] >= 0:
            f2[k] = f[k] + delta[focal_col[k]]
    sel = np.nonzero(pt_col >= 0)[0]
    if len(sel):
        P2[sel] = P[sel] + delta[pt_col[sel][:, None] + np.arange(3)]
    return R2, t2, f2, P2


def _rodrigues_rows(m):
    """Rodrigues rotations (K, 3, 3) of rotation vectors m (K, 3), as ``core.camera.rodrigues``."""
    theta = np.linalg.norm(m, axis=1)
    small = theta < 1e-12
    n = m / np.where(small, 1.0, theta)[:, None]
    X = np.zeros((len(m), 3, 3))
    X[:, 0, 1], X[:, 0, 2] = -n[:, 2], n[:, 1]
    X[:, 1, 0], X[:, 1, 2] = n[:, 2], -n[:, 0]
    X[:, 2, 0], X[:, 2, 1] = -n[:, 1], n[:, 0]
    sin, cos = np.sin(theta)[:, None, None], np.cos(theta)[:, None, None]
    out = np.eye(3) + sin * X + (1.0 - cos) * (X @ X)
    if small.any():  # first order, as rodrigues() does below 1e-12
        S = np.zeros((int(small.sum()), 3, 3))
        q = m[small]
        S[:, 0, 1], S[:, 0, 2] = -q[:, 2], q[:, 1]
        S[:, 1, 0], S[:, 1, 2] = q[:, 2], -q[:, 0]
        S[:, 2, 0], S[:, 2, 1] = -q[:, 1], q[:, 0]
        out[small] = np.eye(3) + S
    return out


def adjust_schur(R, t, f, P, cam, pt, xy, *, focal_free=None, point_free=None, max_iterations=100,
                 ftol=1e-10, initial_damping=1e-3, weights=None, focal_bounds=None):
    """``adjust`` with every camera free, solved through the reduced camera system.

    The same Levenberg-Marquardt iteration as ``adjust`` (Marquardt's scaling, Nielsen's damping
    rule, the same acceptance and stopping rules), but the normal equations are never formed
    densely: with the unknowns split into cameras c (7 per photo: rotation increment,
    translation, focal length) and points p (3 each), H = J^T J is

        [ H_cc    H_cp ]                      H_pp block diagonal (3 x 3 per point),
        [ H_cp^T  H_pp ],

    so the damped step follows from the Schur complement (Triggs et al., "Bundle Adjustment: a
    Modern Synthesis", 2000, section 6.1)

        (H_cc' - H_cp H_pp'^-1 H_cp^T) d_c = -g_c + H_cp H_pp'^-1 g_p,
        d_p = H_pp'^-1 (-g_p - H_cp^T d_c),

    where ' marks the damping lambda diag(H) added. For 5 photos and 100 points that is a 35 x 35
    solve instead of a 332 x 332 one, about a fifth of the time per iteration; the minimum found is
    the same. A fixed focal length (or point) has a zero Jacobian column, so its step is 0.

    Parameters and returns as ``adjust`` (all cameras' poses are unknowns; ``weights`` likewise), and
    ``initial_damping``, the first lambda (``adjust``'s 1e-3): started next to the minimum (a warm
    start) a small one takes Gauss-Newton steps at once (3 iterations instead of 8 there).
    """
    R, t, f, P = (np.array(a, dtype=np.float64) for a in (R, t, f, P))
    K, N = len(R), len(P)
    focal_free = np.zeros(K, bool) if focal_free is None else np.asarray(focal_free, bool)
    point_free = np.ones(N, bool) if point_free is None else np.asarray(point_free, bool)
    n = len(cam)
    sw = _root_weights(weights, n)
    res, z = _residuals_fast(R, t, f, P, cam, pt, xy)
    start_rms = rms(res)
    res = res * sw
    cost = 0.5 * float(np.sum(res ** 2))
    info = {"iterations": 0, "converged": True, "rms_px_start": start_rms, "rms_px": start_rms}
    if n == 0 or K == 0:
        return R, t, f, P, info
    info["converged"] = False
    by_cam = np.zeros((K, n))
    by_cam[cam, np.arange(n)] = 1.0
    by_pt = np.zeros((N, n))
    by_pt[pt, np.arange(n)] = 1.0
    pair = cam * N + pt
    pmask = point_free[pt].astype(np.float64)
    lo, hi = _focal_limits(focal_bounds, K)
    held = np.zeros(K, bool)  # as in ``adjust``
    info["focal_at_bound"] = held.tolist()
    lam, nu = float(initial_damping), 2.0
    for iteration in range(1, max_iterations + 1):
        info["iterations"] = iteration
        X = (R[cam] @ P[pt][:, :, None])[:, :, 0] + t[cam]
        x, y, zz = X[:, 0], X[:, 1], X[:, 2]
        if held.any():  # as in ``adjust``: d(cost)/df of each camera, from d(u, v)/df = (x, y) / z
            g_f = by_cam @ ((x * res[:, 0] + y * res[:, 1]) / zz * sw[:, 0])
            h_f = by_cam @ ((x ** 2 + y ** 2) / zz ** 2 * sw[:, 0] ** 2)
            k_held = np.nonzero(held)[0]
            held[k_held[_released(g_f[k_held], h_f[k_held], f[k_held], lo[k_held], cost)]] = False
        moving = focal_free & ~held
        fmask = moving[cam].astype(np.float64)
        fz = f[cam] / zz
        dX = np.zeros((n, 2, 3))
        dX[:, 0, 0] = fz
        dX[:, 0, 2] = -fz * x / zz
        dX[:, 1, 1] = fz
        dX[:, 1, 2] = -fz * y / zz
        q = X - t[cam]
        Sq = np.zeros((n, 3, 3))
        Sq[:, 0, 1], Sq[:, 0, 2] = -q[:, 2], q[:, 1]
        Sq[:, 1, 0], Sq[:, 1, 2] = q[:, 2], -q[:, 0]
        Sq[:, 2, 0], Sq[:, 2, 1] = -q[:, 1], q[:, 0]
        Jc = np.empty((n, 2, 7))
        Jc[:, :, :3] = -(dX @ Sq)
        Jc[:, :, 3:6] = dX
        Jc[:, 0, 6] = fmask * x / zz
        Jc[:, 1, 6] = fmask * y / zz
        Jp = (dX @ R[cam]) * pmask[:, None, None]
        if weights is not None:
            Jc *= sw[:, :, None]
            Jp *= sw[:, :, None]
        e = res
        Hcc = (by_cam @ (Jc.transpose(0, 2, 1) @ Jc).reshape(n, 49)).reshape(K, 7, 7)
        Hpp = (by_pt @ (Jp.transpose(0, 2, 1) @ Jp).reshape(n, 9)).reshape(N, 3, 3)
        Hcp = np.zeros((K * N, 7, 3))
        np.add.at(Hcp, pair, Jc.transpose(0, 2, 1) @ Jp)
        Hcp = Hcp.reshape(K, N, 7, 3).transpose(0, 2, 1, 3).reshape(7 * K, 3 * N)
        gc = (by_cam @ (Jc * e[:, :, None]).sum(axis=1)).reshape(7 * K)
        gp = (by_pt @ (Jp * e[:, :, None]).sum(axis=1)).reshape(3 * N)
        dc = np.diagonal(Hcc, axis1=1, axis2=2).reshape(-1)
        dp = np.diagonal(Hpp, axis1=1, axis2=2).reshape(-1)
        big = max(1.0, float(max(dc.max(), dp.max() if N else 0.0)))
        dc = np.where(dc > 0, dc, 1.0) + 1e-12 * big
        dp = np.where(dp > 0, dp, 1.0) + 1e-12 * big
        Hcc_full = np.zeros((7 * K, 7 * K))
        for k in range(K):
            Hcc_full[7 * k:7 * k + 7, 7 * k:7 * k + 7] = Hcc[k]

        def trial(lam):
            Hpp_d = Hpp + lam * dp.reshape(N, 3)[:, :, None] * np.eye(3)
            inv = np.linalg.inv(Hpp_d)
            Y = (Hcp.reshape(7 * K, N, 3).transpose(1, 0, 2) @ inv).transpose(1, 0, 2).reshape(7 * K, 3 * N)
            S = Hcc_full + np.diag(lam * dc) - Y @ Hcp.T
            delta_c = np.linalg.solve(S, -gc + Y @ gp)
            rhs_p = (-gp - Hcp.T @ delta_c).reshape(N, 3)
            delta_p = (inv @ rhs_p[:, :, None]).reshape(-1)
            dcam = delta_c.reshape(K, 7)
            R2 = _rodrigues_rows(dcam[:, :3]) @ R
            t2 = t + dcam[:, 3:6]
            f2 = f + np.where(moving, dcam[:, 6], 0.0)
            hit = moving & ((f2 < lo) | (f2 > hi))
            f2 = np.where(moving, np.clip(f2, lo, hi), f2)
            P2 = P + np.where(point_free[:, None], delta_p.reshape(N, 3), 0.0)
            res2, z2 = _residuals_fast(R2, t2, f2, P2, cam, pt, xy)
            res2 = res2 * sw
            Hd_c = Hcc_full @ delta_c + Hcp @ delta_p
            Hd_p = Hcp.T @ delta_c + (Hpp @ delta_p.reshape(N, 3, 1)).reshape(-1)
            predicted = -float(gc @ delta_c + gp @ delta_p + 0.5 * (delta_c @ Hd_c + delta_p @ Hd_p))
            return (R2, t2, f2, P2, res2, hit), 0.5 * float(np.sum(res2 ** 2)), predicted, z2, f2

        step = _damped_step(trial, cost, lam, nu)
        if step is None:
            info["converged"] = True
            break
        (R, t, f, P, res, hit), cost2, predicted, lam = step
        decrease, cost = cost - cost2, cost2
        held |= hit
        info["focal_at_bound"] = held.tolist()
        lam, nu = _nielsen_damping(lam, decrease, predicted), 2.0
        if decrease <= ftol * max(cost, 1e-300):
            info["converged"] = True
            break
    info["rms_px"] = rms(res / sw)
    return R, t, f, P, info


def _residuals_fast(R, t, f, P, cam, pt, xy):
    """``residuals`` with a batched matrix product in place of einsum (faster for few points)."""
    X = (R[cam] @ P[pt][:, :, None])[:, :, 0] + t[cam]
    z = X[:, 2]
    safe = np.where(np.abs(z) > 1e-12, z, 1e-12)
    return f[cam, None] * X[:, :2] / safe[:, None] - xy, z
