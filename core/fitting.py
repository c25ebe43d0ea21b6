"""Recover a camera per photo and a 3D position per feature, then deform the generic mesh.

Pighin, Hecker, Lischinski, Szeliski, Salesin, "Synthesizing Realistic Facial Expressions from
Photographs", SIGGRAPH 1998, section 3; the equations are the seed's slides "Model Fitting" to
"Rotation Around an Arbitrary Axis" (``../shared/seed``), with the corrections of issue 3.

Camera model
------------
Photo k has a rotation R^k (rows r_x, r_y, r_z), a translation (t_x, t_y, t_z) and a focal length
f^k. Image coordinates are taken relative to the principal point, x = u - c_x, y = v - c_y
(pixels, y down, FORMATS.md). With eta^k = 1 / t_z^k and s^k = f^k eta^k,

    x = s (r_x . p + t_x) / (1 + eta r_z . p),   y = s (r_y . p + t_y) / (1 + eta r_z . p),

which is u = f X_c / Z_c + c_x of ``core.camera.Camera`` rewritten. Multiplying out with the weight
w = 1 / (1 + eta r_z . p) taken from the previous pass gives equations linear in each unknown
on its own (seed, "Model Fitting"):

    w (x + x eta (r_z . p) - s (r_x . p + t_x)) = 0,   w (y + y eta (r_z . p) - s (r_y . p + t_y)) = 0.

The five-step alternation (``five_step``)
----------------------------------------
One pass solves, in turn, each unknown by weighted linear least squares with the others held
fixed (sum_j a_j a_j^T x = sum_j b_j a_j):

1. s^k (unknown focal only): a = w (r_x . p + t_x), b = w (x + x eta r_z . p) (and y).
2. p_i: a = w (x eta r_z - s r_x), b = w (s t_x - x) (and y): a 3 x 3 system per feature.
3. R^k: R <- R~(m) R with q = R p and R~ ~ I + X(m) (the seed's r~ rows; m = theta n):
   the linearised residual w (x + x eta (q_z + (m x q)_z) - s (q_x + (m x q)_x + t_x)) is
   solved for m (3 x 3 per photo), and R is updated by the exact Rodrigues rotation of m,
   damped to at most ``MAX_ROTATION_STEP`` radians while far from convergence.
4. t_x^k, t_y^k: a = w s, b = w (x + x eta r_z . p - s r_x . p) (and y).
5. eta^k: a = w x (r_z . p), b = w (s (r_x . p + t_x) - x) (and y). With a known focal length
   s = f eta ties steps 1 and 5 into one: a = w (x r_z . p - f (r_x . p + t_x)), b = -w x.

Guards: every point must stay in front of every camera that sees it (1 + eta r_z . p > 0, i.e.
Z_c > 0, and eta > 0): a point step that would break this is not taken, an eta step is
shortened, and the weight is clamped. eta changes by at most a factor ``MAX_ETA_FACTOR`` per
pass (a near-orthographic view determines it weakly), and an unknown focal length is kept
within the range the initialisation searches (15-250 mm equivalent), which the joint
refinement then no longer imposes. Gauge: after each pass the similarity (Umeyama) that maps the fitted initial features
onto the generic mesh's positions of them is applied to all points and, inversely, to the
cameras (``core.similarity``), so the points stay in the mesh's coordinates and scale.

Before any of this, photos that all show the head from one viewpoint (the same photo twice,
or the camera only turned: every pair's clicks related by a rotation about the camera centre) are refused as bad
input (``_check_parallax``): they measure no depth, and the alternation would return a guess.

Stopping rule: the pass's reprojection rms (pixels) is recorded; the alternation stops when
it changed by less than ``tolerance`` (relative) over the last ``PATIENCE`` passes and the
largest rotation increment is below ``tolerance`` radians, or after ``max_passes`` (then it did
not converge).

Stages (paper section 3.1)
--------------------------
1. "initial": the initial features (about 13) estimate the cameras and their 3D positions,
   starting from the generic mesh's positions and, per photo, a pose found from the generic
   mesh alone (``core.pose_init``). Only features seen in two or more photos take part. A photo
   that shows fewer than ``MIN_FEATURES_PER_PHOTO`` of them lends the stage its own features
   seen in the most photos (then by name; reported as ``added_features``). The work is done
   with the world origin moved to the initial features' centroid (t_z > 0 for every camera
   then, as the s / eta form needs), and moved back at the end.
2. "all": every feature seen in two or more photos is placed with the cameras fixed (steps 2
   only, reweighted until it settles).
3. "refine" (optional, default on): all cameras (and unknown focal lengths) and points
   together by Levenberg-Marquardt on the reprojection error (``core.bundle``), then the gauge
   is fixed again. Each point's squared error is weighted by its ``confidence`` (FORMATS.md;
   a clicked point, which has none, by 1; ``core.detect.point_confidence`` makes a detected
   point's the face's score over its feature's learned variance), so the minimum is the
   weighted least-squares one; stages 1 and 2 only bring the unknowns into its basin and are
   unweighted. The reported rms values are unweighted.
A feature seen in one photo only is placed on its ray at the depth where the ray first meets
the generic mesh deformed (``core.rbf``) onto the multi-view features, and flagged single_view.

Warm start (issue 14)
---------------------
``fit(..., start=previous)`` (and ``fit_and_deform``) refits after a small change of the points,
such as one point dragged by a few pixels, at interactive rate: stages 1 and 2 only bring the
unknowns into the basin of the minimum that stage 3 finds, and the previous result already
lies in it. So the warm path (``_warm_fit``) starts stage 3 from the previous cameras and points
(what the start lacks initialised as in a cold fit), solves it through the reduced camera
system (``core.bundle.adjust_schur``: the same minimum, a 7K x 7K solve per step instead of a
dense one over every unknown), fixes the same gauge, and reuses the factorised RBF systems of
the single-view placement and of the deformation (``core.rbf.FixedCentresWarp``, kept in
``FitResult.cache``). The result equals a cold fit's up to the refinement's stopping rule
(``tests/core/test_fitting_warm.py``, ``bench/warm_refit.py``). It falls back to a cold fit
when the start cannot serve (none of its photos, a point behind a camera, no convergence;
``report["warm_start"]`` says which), and the parallax check is left out only when the start
has every photo (it passed it, and a drag of a few pixels cannot take a set's parallax away).
"""
from dataclasses import dataclass, field
import functools
import time
import warnings

import numpy as np

from .bundle import adjust, adjust_schur
from .camera import Camera
from .errors import InputError, report_progress
from .pose_init import FULL_FRAME_DIAGONAL_MM, focal_guesses, initial_pose
from .similarity import apply_similarity, transform_camera, umeyama

#: Fewest features a photo needs in the first stage (a pose with an unknown focal length has
#: 7 unknowns; 6 points give 12 equations and a margin against a near-degenerate set).
MIN_FEATURES_PER_PHOTO = 6
#: Fewest initial features that must each be seen in two or more photos.
MIN_SHARED_FEATURES = 6
#: Largest rotation increment of one pass (radians): the damping of step 3.
MAX_ROTATION_STEP = 0.1
#: Largest change of eta (= 1 / t_z) in one pass, as a factor: eta is weakly determined in
#: near-orthographic views and would otherwise run off to 0 (a camera at infinity).
MAX_ETA_FACTOR = 1.5
#: Most Levenberg-Marquardt iterations of the joint refinement.
MAX_REFINE_ITERATIONS = 500
#: Range of an unknown focal length in the joint refinement (35 mm-equivalent millimetres, on the
#: photo's diagonal). A near-orthographic view does not measure its focal length: f and the
#: camera's distance trade off at a flat cost and, unbounded, the focal crept out for hundreds of
#: steps (to 8e5 px for a 224 px photo with detected points) without converging. Beyond 1000 mm a
#: face photo is orthographic to well under a pixel; a focal held at a bound is reported
#: (report.json, ``photos[].focal_at_bound``): give such a photo's lens (points.json ``focal_px``,
#: or ``focal_mm`` with ``sensor_width_mm``; ``detect --focal-mm F --sensor-width-mm W``).
REFINE_FOCAL_RANGE_MM = (8.0, 1000.0)
#: First Levenberg-Marquardt damping of a warm start: the start is next to the minimum, so
#: (nearly) Gauss-Newton steps from the first one (3 iterations where 1e-3 takes 8).
WARM_DAMPING = 1e-7
#: Passes over which the rms must have settled for the alternation to stop.
PATIENCE = 3
#: Smallest allowed 1 + eta r_z . p (= Z_c / t_z): a point must stay in front of the camera.
MIN_DEPTH_RATIO = 0.05
#: Pairs of photos sharing at least this many features are checked for parallax ...
PARALLAX_MIN_SHARED = 8
#: ... and count as seen from one viewpoint when a turn of the camera (``_rotation_rms``) maps the clicks of one onto the
#: other's to within this fraction of the photo's diagonal (rms; 2.5 px for 1500 x 2000).
PARALLAX_FRACTION = 1e-3
#: Relative size of the smallest singular value of a point set below which it counts as
#: coplanar (3D) or collinear (image points).
DEGENERACY = 1e-3


@dataclass
class FitResult:
    """What ``fit`` recovered.

    Attributes
    ----------
    cameras : list of Camera
        One per photo, in the input's order.
    points3d : dict
        Feature name -> (3,) fitted position (mesh coordinates), every feature in some photo.
    converged : bool
    iterations : int
        Passes of the alternation plus refinement iterations.
    report : dict
        The report.json content (FORMATS.md).
    single_view : set of str
        Features seen in one photo only (placed on the ray at the deformed mesh's depth).
    """

    cameras: list
    points3d: dict
    converged: bool
    iterations: int
    report: dict
    single_view: set = field(default_factory=set)
    #: What a warm start (``fit(..., start=this)``) reuses: the RBF systems of the single-view
    #: placement and of ``fit_and_deform``'s deformation, factorised for their centres.
    cache: dict = field(default_factory=dict, repr=False, compare=False)


# --------------------------------------------------------------------------- the alternation

@dataclass
class _Observations:
    cam: np.ndarray   # (n,) photo index
    pt: np.ndarray    # (n,) feature index
    xy: np.ndarray    # (n, 2) relative to the principal point
    weight: np.ndarray = None   # (n,) the refinement's weights (the points' confidence); None: all 1

    def subset(self, mask):
        return _Observations(self.cam[mask], self.pt[mask], self.xy[mask],
                             None if self.weight is None else self.weight[mask])


#: Smallest weight a point's ``confidence`` gives it in the refinement (a confidence of 0 would
#: take the point out of the sum, which leaving it out of points.json says more plainly).
MIN_CONFIDENCE_WEIGHT = 0.01


def _confidence_weight(photo, name):
    """The refinement's weight of one point: for a detected point (FORMATS.md ``sources``) its
    ``confidence`` (a detector's score, ``core.detect.point_confidence``: an inverse variance
    relative to the best-placed points) where it has one; else 1. A clicked point (the default
    source) weighs 1 whatever confidence it carries: an artist's click, or a detection the
    artist moved or accepted, is not the detector's guess any more."""
    if (photo.sources or {}).get(name, "clicked") != "detected":
        return 1.0
    c = photo.confidence.get(name) if photo.confidence else None
    return 1.0 if c is None else max(float(c), MIN_CONFIDENCE_WEIGHT)


def _rodrigues_batch(m):
    """Rodrigues rotations (K, 3, 3) of rotation vectors m (K, 3) (seed, "Rodriguez's Formula")."""
    theta = np.linalg.norm(m, axis=1)
    n = m / np.where(theta > 1e-300, theta, 1.0)[:, None]
    X = np.zeros((len(m), 3, 3))
    X[:, 0, 1], X[:, 0, 2] = -n[:, 2], n[:, 1]
    X[:, 1, 0], X[:, 1, 2] = n[:, 2], -n[:, 0]
    X[:, 2, 0], X[:, 2, 1] = -n[:, 1], n[:, 0]
    sin, cos = np.sin(theta)[:, None, None], np.cos(theta)[:, None, None]
    return np.eye(3) + sin * X + (1.0 - cos) * (X @ X)


def five_step(R, tx, ty, eta, s, P, obs, *, known_focal=None, focal_range=None, update_points=None,
              update_cameras=True, gauge=None, max_passes=100, tolerance=1e-6, progress=None,
              progress_range=(0.0, 1.0)):
    """Pighin et al.'s five-step weighted linear least-squares alternation (module docstring).

    Parameters
    ----------
    R : (K, 3, 3); tx, ty, eta, s : (K,); P : (N, 3)
        Starting cameras in the s/eta form and points (copied).
    obs : _Observations
        Image points relative to the principal point.
    known_focal : (K,) float array, NaN where unknown
    focal_range : (K, 2) float array or None
        Bounds on an unknown focal length f = s / eta (the eta step is clipped to them).
    update_points : (N,) bool, which points are unknowns (default: those seen twice or more)
    update_cameras : bool, False holds the cameras fixed (the "all" stage)
    gauge : (indices (G,), targets (G, 3)) or None
        After each pass, map P[indices] onto targets by a similarity (applied to all points and
        inversely to the cameras).
    max_passes, tolerance :
        The stopping rule (module docstring).

    Returns
    -------
    (R, tx, ty, eta, s, P), info dict with ``passes``, ``converged``, ``rms_px`` (per pass list).
    """
    R, tx, ty, eta, s, P = (np.array(a, dtype=np.float64) for a in (R, tx, ty, eta, s, P))
    K, N = len(R), len(P)
    cam, pt = obs.cam, obs.pt
    n_obs = len(cam)
    x, y = obs.xy[:, 0], obs.xy[:, 1]
    known = np.full(K, np.nan) if known_focal is None else np.asarray(known_focal, dtype=np.float64)
    is_known = np.isfinite(known)
    known0 = np.where(is_known, known, 0.0)
    n_seen = np.bincount(pt, minlength=N)
    if update_points is None:
        update_points = n_seen >= 2
    update_points = np.asarray(update_points, bool) & (n_seen >= 2)
    sel_pts = np.nonzero(update_points)[0]
    # one-hot matrices: sums over a photo's / a feature's observations as one product
    by_cam = np.zeros((K, n_obs))
    by_cam[cam, np.arange(n_obs)] = 1.0
    by_pt = np.zeros((len(sel_pts), n_obs))
    pos = np.full(N, -1)
    pos[sel_pts] = np.arange(len(sel_pts))
    mine = pos[pt] >= 0
    by_pt[pos[pt[mine]], np.nonzero(mine)[0]] = 1.0
    history = []
    converged = False
    settled = 0
    lo, hi = progress_range
    passes = 0

    def rotate():
        return np.einsum("nij,nj->ni", R[cam], P[pt])

    q = rotate()
    for passes in range(1, max_passes + 1):
        den = 1.0 + eta[cam] * q[:, 2]
        w = 1.0 / np.maximum(den, MIN_DEPTH_RATIO)    # weights from the previous pass
        ec, sc, txc, tyc = eta[cam], s[cam], tx[cam], ty[cam]
        if update_cameras:
            # 1. s^k (unknown focal; a known one is tied to eta in step 5)
            ax, ay = w * (q[:, 0] + txc), w * (q[:, 1] + tyc)
            bx, by = w * x * (1.0 + ec * q[:, 2]), w * y * (1.0 + ec * q[:, 2])
            num = by_cam @ (ax * bx + ay * by)
            dnm = by_cam @ (ax * ax + ay * ay)
            s_new = np.where(dnm > 0, num / np.where(dnm > 0, dnm, 1.0), s)
            s = np.where(is_known, known0 * eta, np.where(s_new > 0, s_new, s))
            sc = s[cam]
        # 2. p_i
        if len(sel_pts):
            Rc = R[cam]
            Ax = w[:, None] * ((x * ec)[:, None] * Rc[:, 2] - sc[:, None] * Rc[:, 0])
            Ay = w[:, None] * ((y * ec)[:, None] * Rc[:, 2] - sc[:, None] * Rc[:, 1])
            bx = w * (sc * txc - x)
            by = w * (sc * tyc - y)
            outer = (Ax[:, :, None] * Ax[:, None, :] + Ay[:, :, None] * Ay[:, None, :]).reshape(n_obs, 9)
            Nm = (by_pt @ outer).reshape(-1, 3, 3)
            g = by_pt @ (Ax * bx[:, None] + Ay * by[:, None])
            ok = np.abs(np.linalg.det(Nm)) > 1e-300
            P_new = P.copy()
            if ok.any():
                P_new[sel_pts[ok]] = np.linalg.solve(Nm[ok], g[ok][..., None])[..., 0]
            # guard: a point may not move behind a camera that sees it
            qz_new = np.einsum("nj,nj->n", R[cam, 2], P_new[pt])
            bad = 1.0 + ec * qz_new < MIN_DEPTH_RATIO
            if bad.any():
                back = np.unique(pt[bad])
                P_new[back] = P[back]
            P = P_new
            q = rotate()
        max_m = 0.0
        if update_cameras:
            # 3. R^k <- Rodrigues(m) R^k, from the linearised (I + X(m)) q
            qx, qy, qz = q[:, 0], q[:, 1], q[:, 2]
            zero = np.zeros_like(qx)
            cx = np.column_stack([zero, qz, -qy])    # (m x q)_x = cx . m
            cy = np.column_stack([-qz, zero, qx])    # (m x q)_y = cy . m
            cz = np.column_stack([qy, -qx, zero])    # (m x q)_z = cz . m
            Ax = w[:, None] * ((x * ec)[:, None] * cz - sc[:, None] * cx)
            Ay = w[:, None] * ((y * ec)[:, None] * cz - sc[:, None] * cy)
            ex = w * (x + x * ec * qz - sc * (qx + txc))
            ey = w * (y + y * ec * qz - sc * (qy + tyc))
            outer = (Ax[:, :, None] * Ax[:, None, :] + Ay[:, :, None] * Ay[:, None, :]).reshape(n_obs, 9)
            Nm = (by_cam @ outer).reshape(K, 3, 3)
            g = -(by_cam @ (Ax * ex[:, None] + Ay * ey[:, None]))
            Nm = Nm + 1e-12 * np.trace(Nm, axis1=1, axis2=2)[:, None, None] * np.eye(3)
            m = np.linalg.solve(Nm, g[..., None])[..., 0]
            norm = np.linalg.norm(m, axis=1)
            max_m = float(norm.max()) if K else 0.0
            damp = np.where(norm > MAX_ROTATION_STEP, MAX_ROTATION_STEP / np.maximum(norm, 1e-300), 1.0)
            R = _rodrigues_batch(m * damp[:, None]) @ R
            q = rotate()
            # 4. t_x, t_y
            a = w * sc
            aa = by_cam @ (a * a)
            good = aa > 0
            tx_num = by_cam @ (a * w * (x * (1.0 + ec * q[:, 2]) - sc * q[:, 0]))
            ty_num = by_cam @ (a * w * (y * (1.0 + ec * q[:, 2]) - sc * q[:, 1]))
            tx = np.where(good, tx_num / np.where(good, aa, 1.0), tx)
            ty = np.where(good, ty_num / np.where(good, aa, 1.0), ty)
            txc, tyc = tx[cam], ty[cam]
            # 5. eta (and s = f eta for a known focal)
            qx, qy, qz = q[:, 0], q[:, 1], q[:, 2]
            fk = known0[cam]
            unknown_c = ~is_known[cam]
            ax = np.where(unknown_c, w * x * qz, w * (x * qz - fk * (qx + txc)))
            ay = np.where(unknown_c, w * y * qz, w * (y * qz - fk * (qy + tyc)))
            bx = np.where(unknown_c, w * (sc * (qx + txc) - x), -w * x)
            by = np.where(unknown_c, w * (sc * (qy + tyc) - y), -w * y)
            num = by_cam @ (ax * bx + ay * by)
            dnm = by_cam @ (ax * ax + ay * ay)
            eta_new = np.where(dnm > 1e-300, num / np.where(dnm > 1e-300, dnm, 1.0), eta)
            if focal_range is not None:  # f = s / eta within its plausible range
                lo_f, hi_f = focal_range[:, 0], focal_range[:, 1]
                eta_new = np.where(is_known, eta_new, np.clip(eta_new, s / hi_f, s / lo_f))
            eta = _guard_eta(eta, eta_new, cam, qz, K)
            s = np.where(is_known, known0 * eta, s)
            if gauge is not None:
                idx, targets = gauge
                c, Q, d = umeyama(P[idx], targets)
                P = apply_similarity(P, c, Q, d)
                f_k = s / eta
                t = np.column_stack([tx, ty, 1.0 / eta])
                R = R @ Q.T
                t = c * t - np.einsum("kij,j->ki", R, d)
                tx, ty, eta = t[:, 0], t[:, 1], 1.0 / t[:, 2]
                s = f_k * eta
            q = rotate()
        err = _rms_q(q, tx, ty, eta, s, obs)
        history.append(err)
        if len(history) > 1 and abs(history[-2] - err) <= tolerance * max(history[-2], 1e-12):
            settled += 1
        else:
            settled = 0
        report_progress(progress, lo + (hi - lo) * passes / max_passes, f"fit: pass {passes}, {err:.3f} px")
        if settled >= PATIENCE and max_m <= tolerance:
            converged = True
            break
    return (R, tx, ty, eta, s, P), {"passes": passes, "converged": converged, "rms_px": history}


def _rms_q(q, tx, ty, eta, s, obs):
    """Reprojection rms (pixels) from rotated points q = R p."""
    cam = obs.cam
    den = 1.0 + eta[cam] * q[:, 2]
    den = np.where(np.abs(den) > 1e-300, den, 1e-300)
    u = s[cam] * (q[:, 0] + tx[cam]) / den - obs.xy[:, 0]
    v = s[cam] * (q[:, 1] + ty[cam]) / den - obs.xy[:, 1]
    return float(np.sqrt(np.mean(u * u + v * v))) if len(u) else 0.0


def _guard_eta(eta, eta_new, cam, qz, K):
    """Limit eta steps so that eta > 0 and 1 + eta r_z . p >= MIN_DEPTH_RATIO for every point."""
    with np.errstate(divide="ignore"):
        limit = np.where(qz < 0, (1.0 - MIN_DEPTH_RATIO) / np.where(qz < 0, -qz, 1.0), np.inf)
    eta_max = np.full(K, np.inf)
    np.minimum.at(eta_max, cam, limit)
    # damped like the rotation: at most a factor MAX_ETA_FACTOR per pass
    out = np.clip(eta_new, eta / MAX_ETA_FACTOR, eta * MAX_ETA_FACTOR)
    return np.minimum(out, np.maximum(eta_max, eta * 0.5))


def _to_rtf(R, tx, ty, eta, s):
    t = np.column_stack([tx, ty, 1.0 / eta])
    return R, t, s / eta


def _from_rtf(R, t, f):
    eta = 1.0 / t[:, 2]
    return R, t[:, 0].copy(), t[:, 1].copy(), eta, f * eta


def _residuals(R, t, f, P, obs):
    X = np.einsum("nij,nj->ni", R[obs.cam], P[obs.pt]) + t[obs.cam]
    return f[obs.cam, None] * X[:, :2] / X[:, 2:3] - obs.xy


# --------------------------------------------------------------------------- the fit

@functools.lru_cache(maxsize=1)
def _default_initial_names():
    """The default feature set's initial features (read once: a warm refit runs many times a second)."""
    try:
        from .generic_head import default_features
        return tuple(f["name"] for f in default_features() if f.get("initial"))
    except Exception:  # the default feature set is optional for the fit
        return ()


def _default_initial(names):
    """The default feature set's initial subset, where its names match (FORMATS.md)."""
    present = set(names)
    chosen = [name for name in _default_initial_names() if name in present]
    return chosen if len(chosen) >= MIN_SHARED_FEATURES else list(names)


def unposable_photos(points, generic_names, min_features=MIN_FEATURES_PER_PHOTO):
    """The photos ``fit`` would refuse in its first stage, to leave out before fitting.

    ``fit`` poses each photo first from its initial features and those it shares with another
    photo (``points.initial``, else the default feature set's initial subset, else all
    features; shared: placed on two photos or more): with fewer than ``min_features`` of them
    on a photo it refuses the whole fit ("too few shared features: photos[k] ..."). Leaving a
    photo out can lower the others' counts, so this repeats until every remaining photo has
    enough.

    Parameters
    ----------
    points : ``core.formats.PointsFile``
    generic_names : the features with a position on the mesh (others are ignored by the fit)
    min_features : the first stage's minimum per photo (``MIN_FEATURES_PER_PHOTO``)

    Returns
    -------
    list of (index, count) of the photos to leave out, in the order found

    Examples
    --------
    Without an initial subset (none of the default set's names here) every feature is initial,
    and the third photo has nine; with a..g initial, it has four of those and one (h) it
    shares with the second photo: five.

    >>> from core.formats import PhotoPoints, PointsFile
    >>> def photo(names): return PhotoPoints("p.png", 10, 10, None, None, {n: (1.0, 1.0) for n in names})
    >>> photos = [photo("abcdefg"), photo("abcdefgh"), photo("defghijkl")]
    >>> unposable_photos(PointsFile(photos), "abcdefghijkl")
    []
    >>> unposable_photos(PointsFile(photos, initial=list("abcdefg")), "abcdefghijkl")
    [(2, 5)]
    """
    generic_names = set(generic_names)
    photos = list(points.photos)
    keep = list(range(len(photos)))
    out = []
    while len(keep) >= 2:
        seen = {}
        for k in keep:
            for name in photos[k].points:
                if name in generic_names:
                    seen[name] = seen.get(name, 0) + 1
        names = sorted(seen)
        initial = points.initial if points.initial is not None else _default_initial(names)
        usable = set(initial) & set(names) | {n for n in names if seen[n] >= 2}
        count = {k: sum(name in usable for name in photos[k].points) for k in keep}
        bad = [k for k in keep if count[k] < min_features]
        if not bad:
            break
        out += [(k, count[k]) for k in bad]
        keep = [k for k in keep if count[k] >= min_features]
    return out


def _check_spread(points, what, dims, source):
    centred = points - points.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    if len(points) < dims + 1 or sv[0] <= 0 or sv[dims - 1] <= DEGENERACY * sv[0]:
        shape = "coplanar" if dims == 3 else "collinear"
        raise InputError(f"{what} are {shape} or coincident: degenerate geometry, cannot fit", source=source)


def fit(points, generic, *, mesh_vertices=None, mesh_triangles=None, initial=None, refine=True,
        progress=None, max_passes=100, tolerance=1e-6, source="points.json", start=None):
    """Cameras and 3D feature positions from features clicked on two or more photos.

    Parameters
    ----------
    points : core.formats.PointsFile
        The photos (sizes, optional known focal length and principal point) and their points.
    generic : dict
        Feature name -> (3,) position on the generic mesh: the starting shape and the gauge.
        Features in the photos but not here are ignored (with a warning, listed in the report).
    mesh_vertices, mesh_triangles : (V, 3), (M, 3), optional
        The generic mesh, for the depth of features seen in one photo only (ray / deformed-mesh
        intersection); without it they are put at the ray's closest point to the deformed
        generic position.
    initial : list of str, optional
        The first stage's features; default ``points.initial``, else the default feature set's
        initial subset where its names match, else all features.
    refine : bool
        Run the joint Levenberg-Marquardt refinement after the two stages.
    progress : callable(fraction, text) -> bool or None, optional
        Returning False cancels (``core.errors.Cancelled``).
    start : FitResult, optional
        A previous fit of (nearly) the same points, to start from (a warm start, for a point
        being dragged): see ``_warm_fit``. Needs ``refine`` (the refinement's minimum is what a
        cold fit lands on; without it the start is ignored). Photos are matched by image name
        (by position when names repeat) and size, features by name.

    Returns
    -------
    FitResult

    Raises
    ------
    InputError
        Fewer than 2 photos, too few shared features, degenerate geometry.
    """
    started = time.perf_counter()
    photos = list(points.photos)
    K = len(photos)
    if K < 2:
        raise InputError(f"a fit needs at least 2 photos, got {K}", source=source)
    generic = {name: np.asarray(p, dtype=np.float64).reshape(3) for name, p in generic.items()}
    clicked = sorted({name for photo in photos for name in photo.points})
    ignored = [name for name in clicked if name not in generic]
    if ignored:
        warnings.warn(f"{source}: features without a position on the mesh are ignored: {', '.join(ignored)}",
                      stacklevel=2)
    names = [name for name in clicked if name in generic]
    index = {name: i for i, name in enumerate(names)}
    N = len(names)
    cam_l, pt_l, xy_l, w_l = [], [], [], []
    for k, photo in enumerate(photos):
        pp = np.asarray(photo.principal_point, dtype=np.float64)
        for name, uv in photo.points.items():
            if name in index:
                cam_l.append(k)
                pt_l.append(index[name])
                xy_l.append(np.asarray(uv, dtype=np.float64) - pp)
                w_l.append(_confidence_weight(photo, name))
    weight = np.array(w_l, dtype=np.float64)
    obs = _Observations(np.array(cam_l, dtype=np.int64), np.array(pt_l, dtype=np.int64),
                        np.array(xy_l, dtype=np.float64).reshape(-1, 2),
                        None if np.all(weight == 1.0) else weight)
    if not np.all(np.isfinite(obs.xy)):
        raise InputError("a feature point is NaN or infinite", source=source)
    G = np.array([generic[n] for n in names]).reshape(-1, 3)
    if not np.all(np.isfinite(G)):
        raise InputError("a generic feature position is NaN or infinite", source=source)
    n_seen = np.bincount(obs.pt, minlength=N)
    match, warm_reason = _match_photos(start, photos) if start is not None and refine else (None, None)
    if start is not None and not refine:
        warm_reason = "refine is off: a warm start lands where a cold fit does only with the refinement"
    # a start that has every photo passed this check (a drag of a few pixels cannot remove the
    # parallax of a whole set of photos); with a new photo it is checked again
    parallax_checked = match is None or any(j is None for j in match)
    if parallax_checked:
        _check_parallax(photos, obs, N, source)

    # --- the initial features
    if initial is None:
        initial = points.initial
    if initial is None:
        initial = _default_initial(names)
    init_names = sorted(n for n in set(initial) if n in index)
    unknown = sorted(n for n in set(initial) if n not in index)  # not placed, or not on the mesh
    init_idx = np.array([index[n] for n in init_names], dtype=np.int64)
    shared = [n for n in init_names if n_seen[index[n]] >= 2]
    if len(shared) < MIN_SHARED_FEATURES:
        missing = f"; the initial features without a point or a position on the mesh: {', '.join(unknown)}" \
            if unknown else ""
        raise InputError(f"too few shared features: the first stage needs at least {MIN_SHARED_FEATURES} "
                         f"initial features each seen in 2 or more photos, found {len(shared)}"
                         f" ({', '.join(shared) or 'none'}){missing}", source=source)
    in_init = np.zeros(N, bool)
    in_init[init_idx] = True
    shared_idx = np.array([index[n] for n in shared], dtype=np.int64)
    _check_spread(G[shared_idx], "the generic mesh's positions of the shared initial features", 3, source)
    known_focal = np.array([p.focal_px if p.focal_px else np.nan for p in photos], dtype=np.float64)
    # a photo that shows too few initial features adds its own best-shared ones (seen in the
    # most photos, then by name: never by photo order)
    added = []
    for k, photo in enumerate(photos):
        mine = obs.cam == k
        candidates = sorted((int(-n_seen[i]), names[i]) for i in obs.pt[mine] if n_seen[i] >= 2)
        have = int((mine & in_init[obs.pt]).sum())
        for _, name in candidates:
            if have >= MIN_FEATURES_PER_PHOTO:
                break
            if not in_init[index[name]]:
                in_init[index[name]] = True
                added.append(name)
                have += 1
        if have < MIN_FEATURES_PER_PHOTO:
            raise InputError(f"too few shared features: photos[{k}] ({photo.image}) shows {have} features that "
                             f"another photo also shows; at least {MIN_FEATURES_PER_PHOTO} are needed", source=source)
    if added:
        init_names = sorted(init_names + added)
        init_idx = np.array([index[n] for n in init_names], dtype=np.int64)
        shared_idx = np.array([index[n] for n in init_names if n_seen[index[n]] >= 2], dtype=np.int64)
    for k, photo in enumerate(photos):
        own = (obs.cam == k) & in_init[obs.pt]
        _check_spread(obs.xy[own], f"photos[{k}] ({photo.image}): the initial feature points", 2, source)
    # Work with the world origin at the initial features' centroid: the s / eta form needs
    # t_z > 0 (the origin in front of every camera), which a mesh's own origin (at the feet,
    # say) need not give. A change of coordinates only: undone after the refinement.
    origin = G[shared_idx].mean(axis=0)
    G_world, G = G, G - origin
    multi = n_seen >= 2
    warm = None
    if match is not None:
        warm, warm_reason = _warm_fit(start, match, photos, G, origin, names, obs, multi, in_init, shared_idx,
                                      known_focal, max_passes, tolerance)
    if warm is not None:
        Rr, t, f, P, stages, converged, iterations = warm
    else:
        if not parallax_checked:  # the start did not serve after all: a cold fit checks everything
            _check_parallax(photos, obs, N, source)
        Rr, t, f, P, stages, converged, iterations = _cold_stages(
            photos, G, obs, n_seen, in_init, shared_idx, known_focal, added, init_names, refine, progress,
            max_passes, tolerance, source)

    report_progress(progress, 0.95, "fit: single-view features")
    # back to the mesh's own coordinates: p = p' + origin, x_c = R p' + t' = R p + (t' - R origin)
    P = P + origin
    t = t - np.einsum("kij,j->ki", Rr, origin)
    G = G_world
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(t)) and np.all(np.isfinite(f)) and np.all(f > 0)):
        raise InputError("the fit diverged (a camera or point went to infinity): the points do not fit the "
                         "generic mesh; check them", source=source)

    # --- features seen in one photo only
    single = [names[i] for i in np.nonzero(n_seen == 1)[0]]
    cache = getattr(start, "cache", None) if warm is not None else None
    cache = cache if isinstance(cache, dict) else {}
    if single:
        if warm is not None:
            P = _place_single_view_warm(P, Rr, t, f, obs, n_seen, G, mesh_vertices, mesh_triangles, cache)
        else:
            P = _place_single_view(P, Rr, t, f, obs, n_seen, G, names, mesh_vertices, mesh_triangles, generic)

    cameras = []
    for k, photo in enumerate(photos):
        cameras.append(Camera(Rr[k], t[k], f[k], photo.principal_point, photo.width, photo.height,
                              image=photo.image))
    points3d = {names[i]: P[i].copy() for i in range(N) if n_seen[i] >= 1}
    report = build_report(photos, cameras, points3d, names, obs, set(single), stages, converged, iterations,
                          time.perf_counter() - started)
    if ignored:
        report["ignored_features"] = ignored
    if start is not None:
        report["warm_start"] = {"used": warm is not None, **({"reason": warm_reason} if warm is None else {})}
    report_progress(progress, 1.0, "fit: done")
    return FitResult(cameras, points3d, bool(converged), int(iterations), report, set(single), cache)


def _cold_stages(photos, G, obs, n_seen, in_init, shared_idx, known_focal, added, init_names, refine, progress,
                 max_passes, tolerance, source):
    """The cold fit's stages (module docstring), in the coordinates centred on the initial features.

    Returns (R, t, f, P, stages, converged, iterations).
    """
    K = len(photos)
    report_progress(progress, 0.0, "fit: initial poses")
    # --- per-photo initial poses from the generic mesh alone
    R0 = np.zeros((K, 3, 3))
    t0 = np.zeros((K, 3))
    f0 = np.zeros(K)
    for k, photo in enumerate(photos):
        own = (obs.cam == k) & in_init[obs.pt]
        R0[k], t0[k], f0[k], err = initial_pose(G[obs.pt[own]], obs.xy[own], photo.width, photo.height,
                                                focal_px=photo.focal_px or None)
        if not (np.isfinite(err) and t0[k, 2] > 0):
            raise InputError(f"photos[{k}] ({photo.image}): no camera puts the generic mesh's features in "
                             f"front of it where they were clicked: check the points", source=source)
        report_progress(progress, 0.1 * (k + 1) / K, "fit: initial poses")

    # --- stage 1: initial features, cameras and points
    obs1 = obs.subset(in_init[obs.pt] & (n_seen[obs.pt] >= 2))  # a feature seen once cannot move
    state = _from_rtf(R0, t0, f0)
    upd1 = in_init & (n_seen >= 2)
    focal_range = np.array([focal_guesses(p.width, p.height)[[0, -1]] for p in photos])
    (R, tx, ty, eta, s, P), info1 = five_step(
        *state, G.copy(), obs1, known_focal=known_focal, focal_range=focal_range, update_points=upd1,
        update_cameras=True,
        gauge=(shared_idx, G[shared_idx]), max_passes=max_passes, tolerance=tolerance, progress=progress,
        progress_range=(0.1, 0.6))
    stages = [{"name": "initial", "features": len(init_names), "rms_px": info1["rms_px"][-1],
               "iterations": info1["passes"], "converged": info1["converged"]}]
    if added:
        stages[0]["added_features"] = added

    # --- stage 2: all features with the cameras fixed
    multi = n_seen >= 2
    (R, tx, ty, eta, s, P), info2 = five_step(
        R, tx, ty, eta, s, P, obs, known_focal=known_focal, update_points=multi & ~in_init,
        update_cameras=False, max_passes=max_passes, tolerance=tolerance, progress=progress,
        progress_range=(0.6, 0.7))
    Rr, t, f = _to_rtf(R, tx, ty, eta, s)
    obs_multi = obs.subset(multi[obs.pt])
    stages.append({"name": "all", "features": int(multi.sum()), "rms_px": _rms_of(Rr, t, f, P, obs_multi),
                   "iterations": info2["passes"], "converged": info2["converged"]})
    converged = info1["converged"] and info2["converged"]
    iterations = info1["passes"] + info2["passes"]

    # --- stage 3: joint refinement
    if refine:
        def refine_step(iteration):
            report_progress(progress, 0.7 + 0.25 * min(iteration / 50.0, 1.0), f"fit: refining, step {iteration}")

        Rr, t, f, P, info3 = adjust(Rr, t, f, P, obs_multi.cam, obs_multi.pt, obs_multi.xy,
                                    focal_free=~np.isfinite(known_focal), point_free=multi,
                                    max_iterations=MAX_REFINE_ITERATIONS, progress_step=refine_step,
                                    weights=obs_multi.weight, focal_bounds=refine_focal_bounds(photos))
        c, Q, d = umeyama(P[shared_idx], G[shared_idx])
        P = apply_similarity(P, c, Q, d)
        for k in range(K):
            Rr[k], t[k] = transform_camera(Rr[k], t[k], c, Q, d)
        stages.append({"name": "refine", "features": int(multi.sum()), "rms_px": _rms_of(Rr, t, f, P, obs_multi),
                       "iterations": info3["iterations"], "converged": info3["converged"],
                       "focal_at_bound": _at_bound(photos, info3)})
        converged = info3["converged"] and np.isfinite(info3["rms_px"])
        iterations += info3["iterations"]
    return Rr, t, f, P, stages, converged, iterations


def _match_photos(start, photos):
    """Index of each photo's camera in ``start`` (None for a photo it does not have), and why not.

    Photos are matched by image name when the names are unique on both sides, else by position;
    a camera of another image size is no match (the photo was replaced).
    """
    cameras = list(getattr(start, "cameras", None) or [])
    if not cameras or not isinstance(getattr(start, "points3d", None), dict):
        return None, "the start has no cameras or points"
    images = [getattr(c, "image", None) for c in cameras]
    mine = [p.image for p in photos]
    by_name = all(images) and len(set(images)) == len(images) and all(mine) and len(set(mine)) == len(mine)
    lookup = {image: j for j, image in enumerate(images)} if by_name else {}
    match = []
    for k, photo in enumerate(photos):
        j = lookup.get(photo.image) if by_name else (k if k < len(cameras) else None)
        if j is not None and (int(cameras[j].width) != int(photo.width) or int(cameras[j].height) != int(photo.height)):
            j = None
        match.append(j)
    if all(j is None for j in match):
        return None, "the start has none of these photos"
    return match, None


def _warm_fit(start, match, photos, G, origin, names, obs, multi, in_init, shared_idx, known_focal, max_passes,
              tolerance):
    """The fit started from a previous result: the joint refinement alone, from the start's state.

    A cold fit's stages (initial poses, the five-step alternation) only bring the unknowns into
    the basin of the reprojection error's minimum that the refinement then finds. After a small
    change of the points (one dragged by a few pixels) the previous result is already in that
    basin, so the refinement alone (``core.bundle.adjust_schur``: the same minimisation as the
    cold fit's ``adjust``) lands on the same minimum, and the same gauge (the similarity onto
    the generic's initial features) makes the results equal up to the refinement's tolerance.

    What the start lacks is initialised as in a cold fit: a new photo's camera by
    ``core.pose_init.initial_pose`` from the generic mesh's positions of its initial features
    (then its pose refined against the start's points, held), a new feature seen twice or more
    from its generic position by the five-step point step with the cameras held (the cold fit's
    stage "all").

    Returns ((R, t, f, P, stages, converged, iterations) or None, reason): None (with the
    reason) falls back to a cold fit: a start point behind a camera that sees it, or a
    refinement that does not converge.
    """
    K, N = len(photos), len(names)
    index = {n: i for i, n in enumerate(names)}
    R = np.zeros((K, 3, 3))
    t = np.zeros((K, 3))
    f = np.zeros(K)
    have_cam = np.array([j is not None for j in match])
    for k, j in enumerate(match):
        if j is not None:
            c = start.cameras[j]
            R[k] = np.asarray(c.R, dtype=np.float64)
            t[k] = np.asarray(c.t, dtype=np.float64) + R[k] @ origin
            f[k] = known_focal[k] if np.isfinite(known_focal[k]) else float(c.focal_px)
    P = G.copy()
    have_pt = np.zeros(N, bool)
    for name, p in start.points3d.items():
        i = index.get(name)
        if i is not None:
            P[i] = np.asarray(p, dtype=np.float64).reshape(3) - origin
            have_pt[i] = True
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t)) and np.all(np.isfinite(P))):
        return None, "the start is not finite"
    for k in np.nonzero(~have_cam)[0]:
        photo = photos[k]
        own = (obs.cam == k) & in_init[obs.pt]
        R0, t0, f0, err = initial_pose(G[obs.pt[own]], obs.xy[own], photo.width, photo.height,
                                       focal_px=photo.focal_px or None)
        if not (np.isfinite(err) and t0[2] > 0):
            return None, f"no initial pose for the new photo {photo.image}"
        R[k], t[k], f[k] = R0, t0, f0
        held = (obs.cam == k) & have_pt[obs.pt] & multi[obs.pt]
        if held.sum() >= MIN_FEATURES_PER_PHOTO:
            R1, t1, _, _, _ = adjust(R[k][None], t[k][None], f[k:k + 1], P, np.zeros(int(held.sum()), np.int64),
                                     obs.pt[held], obs.xy[held], focal_free=[False],
                                     point_free=np.zeros(N, bool), max_iterations=40, ftol=1e-8)
            R[k], t[k] = R1[0], t1[0]
    new_points = multi & ~have_pt
    if new_points.any():
        (R5, tx, ty, eta, s5, P), _ = five_step(*_from_rtf(R, t, f), P, obs, known_focal=known_focal,
                                                update_points=new_points, update_cameras=False,
                                                max_passes=max_passes, tolerance=tolerance)
        R, t, f = _to_rtf(R5, tx, ty, eta, s5)
    obs_multi = obs.subset(multi[obs.pt])
    X = np.einsum("nij,nj->ni", R[obs_multi.cam], P[obs_multi.pt]) + t[obs_multi.cam]
    if not np.all(X[:, 2] > 0):
        return None, "a start point is behind a camera that sees it"
    before = _rms_of(R, t, f, P, obs_multi)
    R, t, f, P, info = adjust_schur(R, t, f, P, obs_multi.cam, obs_multi.pt, obs_multi.xy,
                                    focal_free=~np.isfinite(known_focal), point_free=multi,
                                    max_iterations=MAX_REFINE_ITERATIONS, initial_damping=WARM_DAMPING,
                                    weights=obs_multi.weight, focal_bounds=refine_focal_bounds(photos))
    if not (info["converged"] and np.isfinite(info["rms_px"])):
        return None, "the refinement from the start did not converge"
    c, Q, d = umeyama(P[shared_idx], G[shared_idx])
    P = apply_similarity(P, c, Q, d)
    for k in range(K):
        R[k], t[k] = transform_camera(R[k], t[k], c, Q, d)
    stages = [{"name": "warm", "features": int(multi.sum()), "rms_px": before, "iterations": 0, "converged": True,
               "new_photos": int((~have_cam).sum()), "new_features": int(new_points.sum())},
              {"name": "refine", "features": int(multi.sum()), "rms_px": _rms_of(R, t, f, P, obs_multi),
               "iterations": info["iterations"], "converged": info["converged"],
               "focal_at_bound": _at_bound(photos, info)}]
    return (R, t, f, P, stages, True, info["iterations"]), None


def refine_focal_bounds(photos):
    """(K, 2) focal range in pixels of each photo for the refinement (``REFINE_FOCAL_RANGE_MM``)."""
    lo, hi = REFINE_FOCAL_RANGE_MM
    diag = np.array([np.hypot(p.width, p.height) for p in photos], dtype=np.float64)
    return np.stack([lo * diag, hi * diag], axis=1) / FULL_FRAME_DIAGONAL_MM


def _at_bound(photos, info):
    """Images whose unknown focal length the refinement held at a bound."""
    return [p.image for p, held in zip(photos, info.get("focal_at_bound", ())) if held]


def _rotation_rms(a, b, fa, fb):
    """rms distance (pixels) from b to a seen by a camera only turned (and zoomed) about its centre.

    Photo a's rays [x / fa, y / fa, 1] are turned by the best rotation (Kabsch) onto photo b's
    rays and projected with focal fb: b ~ K_b R K_a^-1 a, the infinite homography.
    """
    A = np.column_stack([a / fa, np.ones(len(a))])
    B = np.column_stack([b / fb, np.ones(len(b))])
    A /= np.linalg.norm(A, axis=1, keepdims=True)
    B /= np.linalg.norm(B, axis=1, keepdims=True)
    U, _, Vt = np.linalg.svd(B.T @ A)
    R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    q = A @ R.T
    if not np.all(q[:, 2] > 1e-9):
        return np.inf
    err = fb * q[:, :2] / q[:, 2:3] - b
    return float(np.sqrt(np.mean(np.sum(err ** 2, axis=1))))


def _one_viewpoint_rms(a, b, photo_a, photo_b, known_a, known_b):
    """Smallest ``_rotation_rms`` over the focal lengths (known ones held), in pixels."""
    from scipy.optimize import minimize

    grid_a = [known_a] if known_a else list(focal_guesses(photo_a.width, photo_a.height))
    grid_b = [known_b] if known_b else list(focal_guesses(photo_b.width, photo_b.height))
    best = min((_rotation_rms(a, b, fa, fb), fa, fb) for fa in grid_a for fb in grid_b)
    if not np.isfinite(best[0]):
        return np.inf
    free = [not known_a, not known_b]
    if not any(free):
        return best[0]
    start = np.log([best[1], best[2]])

    def cost(z):
        full = start.copy()
        full[np.array(free)] = z
        return _rotation_rms(a, b, *np.exp(full))

    found = minimize(cost, start[np.array(free)], method="Nelder-Mead",
                     options={"xatol": 1e-4, "fatol": 1e-3, "maxiter": 300})
    return float(min(best[0], found.fun))


def _check_parallax(photos, obs, N, source):
    """Refuse photos that all show the head from one viewpoint (no parallax, so no depth).

    When two photos are taken from the same camera centre (the same photo twice, or the camera
    only turned or zoomed), the clicks of one are the other's under the infinite homography
    K_b R K_a^-1 (a rotation between focal lengths; not a general homography, which coplanar
    features seen from two places also give). If every pair of photos that shares
    ``PARALLAX_MIN_SHARED`` or more features fits that model to within ``PARALLAX_FRACTION`` of
    the photo's diagonal (and no pair shares fewer, which could not be judged), nothing measures
    the features' depths and the fit would return a guess.
    """
    K = len(photos)
    table = np.full((K, N, 2), np.nan)
    table[obs.cam, obs.pt] = obs.xy
    judged = False
    for i in range(K):
        for j in range(i + 1, K):
            both = np.all(np.isfinite(table[i]), axis=1) & np.all(np.isfinite(table[j]), axis=1)
            n = int(both.sum())
            if n < MIN_FEATURES_PER_PHOTO:
                continue
            if n < PARALLAX_MIN_SHARED:
                return
            limit = PARALLAX_FRACTION * np.hypot(photos[j].width, photos[j].height)
            rms = _one_viewpoint_rms(table[i][both], table[j][both], photos[i], photos[j],
                                     photos[i].focal_px or None, photos[j].focal_px or None)
            if not rms < limit:
                return
            judged = True
    if judged:
        raise InputError("the photos all show the head from the same viewpoint (the points of each pair of photos "
                         "differ only by a turn of the camera: no parallax, so no depth); use photos from different angles",
                         source=source)


def _rms_of(R, t, f, P, obs):
    res = _residuals(R, t, f, P, obs)
    return float(np.sqrt(np.mean(np.sum(res ** 2, axis=1)))) if len(res) else 0.0


def _deformed(vertices, centres, targets):
    from .rbf import deform

    return deform(vertices, centres, targets)  # core.rbf's default kernel and scale


def _place_single_view(P, R, t, f, obs, n_seen, G, names, mesh_vertices, mesh_triangles, generic):
    """Put each feature seen once on its ray at the deformed generic mesh's depth."""
    from .raycast import first_hits

    P = P.copy()
    multi = np.nonzero(n_seen >= 2)[0]
    single = np.nonzero(n_seen == 1)[0]
    predicted = G[single].copy()
    deformed_mesh = None
    try:
        predicted = _deformed(G[single], G[multi], P[multi])
        if mesh_vertices is not None:
            deformed_mesh = _deformed(np.asarray(mesh_vertices, dtype=np.float64), G[multi], P[multi])
    except ImportError:  # core.rbf not available: a similarity-free generic guess
        pass
    except InputError:
        pass
    return _place_on_rays(P, R, t, f, obs, single, predicted, deformed_mesh, mesh_triangles, first_hits)


def _place_on_rays(P, R, t, f, obs, single, predicted, deformed_mesh, mesh_triangles, hits):
    """Each single-view feature ``single`` on its photo's ray: at the ray's first hit on
    ``deformed_mesh`` (``hits``: ``core.raycast.first_hits`` or its culled form), unless that is far
    from the ``predicted`` position, else at the predicted depth. Writes into and returns ``P``."""
    for i in single:
        j = int(np.nonzero(obs.pt == i)[0][0])
        k = int(obs.cam[j])
        centre = -R[k].T @ t[k]
        d = np.array([obs.xy[j, 0] / f[k], obs.xy[j, 1] / f[k], 1.0]) @ R[k]
        d /= np.linalg.norm(d)
        guess = predicted[np.searchsorted(single, i)]
        depth = float(np.dot(guess - centre, d))
        if deformed_mesh is not None and mesh_triangles is not None:
            hit = hits(centre[None], d[None], deformed_mesh, mesh_triangles)[0]
            # accept the first surface hit unless it is far from the predicted feature
            if np.isfinite(hit) and abs(hit - depth) < 0.25 * max(depth, 1e-12):
                depth = float(hit)
        P[i] = centre + max(depth, 1e-9) * d
    return P


def _place_single_view_warm(P, R, t, f, obs, n_seen, G, mesh_vertices, mesh_triangles, cache):
    """``_place_single_view`` with the deformation's system kept in ``cache`` and the rays culled.

    The same placement: the RBF field taking the multi-view features' generic positions onto
    their fitted ones (``core.rbf.FixedCentresWarp``: factorised once per set of those features,
    its rows at the mesh's vertices kept), and each ray's first hit on the deformed mesh among
    the triangles whose bounding sphere the ray's line meets (``core.raycast.first_hits_culled``).
    """
    from .raycast import first_hits_culled
    from .rbf import DEFAULT_KERNEL, FixedCentresWarp

    P = P.copy()
    multi = np.nonzero(n_seen >= 2)[0]
    single = np.nonzero(n_seen == 1)[0]
    predicted = G[single].copy()
    deformed_mesh = None
    warp = cache.get("single_view_warp")
    try:
        if warp is None or not warp.matches(G[multi], DEFAULT_KERNEL, None):
            warp = cache["single_view_warp"] = FixedCentresWarp(G[multi], DEFAULT_KERNEL, None)
        U = P[multi] - G[multi]
        predicted = G[single] + warp.displacement(G[single], U)
        if mesh_vertices is not None:
            V = np.asarray(mesh_vertices, dtype=np.float64)
            kept = cache.get("single_view_mesh")
            if kept is None or kept.shape != V.shape or not np.array_equal(kept, V):
                cache["single_view_mesh"] = V.copy()
                warp._rows.pop("mesh", None)
            deformed_mesh = V + warp.displacement(V, U, key="mesh")
    except ImportError:
        pass
    except InputError:
        cache.pop("single_view_warp", None)
    return _place_on_rays(P, R, t, f, obs, single, predicted, deformed_mesh, mesh_triangles, first_hits_culled)


def build_report(photos, cameras, points3d, names, obs, single, stages, converged, iterations, seconds):
    """report.json content (FORMATS.md) for a finished fit."""
    index = {n: i for i, n in enumerate(names)}
    bounded = {image for st in stages for image in st.get("focal_at_bound", ())}
    P = np.array([points3d.get(n, np.zeros(3)) for n in names]).reshape(-1, 3)
    R = np.array([c.R for c in cameras])
    t = np.array([c.t for c in cameras])
    f = np.array([c.focal_px for c in cameras])
    err = np.linalg.norm(_residuals(R, t, f, P, obs), axis=1)
    photo_entries = []
    for k, photo in enumerate(photos):
        mine = np.nonzero(obs.cam == k)[0]
        entry = {"image": photo.image, "rms_px": _r(np.sqrt(np.mean(err[mine] ** 2))) if len(mine) else None,
                 "worst": None, "focal_px": _r(cameras[k].focal_px), "features": int(len(mine)),
                 "focal_at_bound": photo.image in bounded}
        if len(mine):
            j = mine[int(np.argmax(err[mine]))]
            entry["worst"] = [names[obs.pt[j]], _r(err[j])]
        photo_entries.append(entry)
    features = {}
    for n in names:
        mine = obs.pt == index[n]
        if mine.any():
            features[n] = {"photos": int(mine.sum()), "rms_px": _r(np.sqrt(np.mean(err[mine] ** 2))),
                           "single_view": n in single}
    return {
        "converged": bool(converged), "iterations": int(iterations), "seconds": _r(seconds),
        "stages": [{k: (_r(v) if isinstance(v, float) else v) for k, v in st.items()} for st in stages],
        "photos": photo_entries, "features": features,
    }


def _r(value, digits=4):
    value = float(value)
    return round(value, digits) if np.isfinite(value) else None


def fit_and_deform(points, mesh, landmarks, *, kernel=None, scale=None, landmarks_source=None, start=None,
                   rigid_parts=None,
                   **options):
    """``fit`` with the generic taken from a mesh and its landmarks, then the whole mesh deformed.

    Parameters
    ----------
    points : core.formats.PointsFile
    mesh : core.obj.ObjMesh, or a tuple (vertices (V, 3), triangles (M, 3))
    landmarks : dict
        Feature name -> vertex index (landmarks.json).
    kernel, scale :
        Passed to ``core.rbf.deform_landmarks`` (defaults: its own).
    landmarks_source : str, optional
        The landmarks file's name, for error messages about the landmarks.
    start : FitResult, optional
        A previous result of ``fit_and_deform`` (a warm start, ``fit``'s ``start``): its cached
        RBF system is reused while the features with a landmark stay the same, so only the
        right-hand side is solved and the kept kernel rows multiplied (``core.rbf.FixedCentresWarp``).
    rigid_parts : dict, optional
        The mesh's parts (``core.head_parts``: ``generic_head_parts.json`` for the default head,
        ``core.head_parts.parts_if_default_head`` recognises it): each rigid part (an eyeball)
        is then moved by the similarity taking its features from the generic to the fitted
        positions instead of by the RBF (``core.head_parts.place_rigid_parts``).
    **options :
        Passed to ``fit``.

    Returns
    -------
    (FitResult, deformed vertices (V, 3)): the RBF deformation (seed, "Interpolation") takes
    the landmark vertex of every fitted feature onto its fitted position; vertex order kept;
    rigid parts moved rigidly (with a uniform scale).

    Examples
    --------
    >>> result, vertices = fit_and_deform(points, mesh, landmarks)        # doctest: +SKIP
    """
    from .rbf import DEFAULT_KERNEL, deform_landmarks

    if isinstance(mesh, tuple):
        vertices, triangles = mesh
    else:
        vertices, triangles = mesh.vertices, mesh.triangles()
    vertices = np.asarray(vertices, dtype=np.float64)
    n = len(vertices)
    for name, i in landmarks.items():
        if not 0 <= int(i) < n:
            raise InputError(f"landmark {name!r}: vertex index {i} outside 0..{n - 1}", source=landmarks_source)
    # two features on vertices at one position: the deformation could not move them apart (say so
    # before the fit, not after it)
    seen = {}
    for name, i in landmarks.items():
        key = tuple(vertices[int(i)])
        if key in seen:
            raise InputError(f"{name}: vertex {int(i)} is at the same position as vertex {landmarks[seen[key]]} "
                             f"(feature {seen[key]!r}): each feature needs its own point", source=landmarks_source)
        seen[key] = name
    generic = {name: vertices[int(i)] for name, i in landmarks.items()}
    result = fit(points, generic, mesh_vertices=vertices, mesh_triangles=triangles, start=start, **options)
    used = [name for name in landmarks if name in result.points3d]
    if start is None or len(used) < 4:
        deformed, _ = deform_landmarks(vertices, landmarks, result.points3d, kernel or DEFAULT_KERNEL, scale,
                                       source=landmarks_source)
        return result, _place_rigid(vertices, deformed, rigid_parts, landmarks, result)
    # warm: the same deformation (deform_landmarks) with its system kept for the next refit
    from .rbf import FixedCentresWarp

    index = np.array([int(landmarks[name]) for name in used], dtype=np.int64)
    centres = vertices[index]
    goal = np.array([result.points3d[name] for name in used])
    cache = result.cache
    warp = cache.get("mesh_warp")
    kept = cache.get("mesh_vertices")
    if (warp is None or not warp.matches(centres, kernel or DEFAULT_KERNEL, scale) or kept is None
            or kept.shape != vertices.shape or not np.array_equal(kept, vertices)):
        warp = cache["mesh_warp"] = FixedCentresWarp(centres, kernel or DEFAULT_KERNEL, scale, names=used,
                                                     source=landmarks_source)
        cache["mesh_vertices"] = vertices.copy()
    deformed = vertices + warp.displacement(vertices, goal - centres, key="mesh")
    deformed[index] = goal
    return result, _place_rigid(vertices, deformed, rigid_parts, landmarks, result)


def _place_rigid(vertices, deformed, rigid_parts, landmarks, result):
    """The rigid parts (``core.head_parts``: the default head's eyeballs) moved by their features'
    similarity instead of the RBF; ``deformed`` as it is without parts."""
    if not rigid_parts:
        return deformed
    from .head_parts import place_rigid_parts

    placed, _ = place_rigid_parts(vertices, deformed, rigid_parts, landmarks, result.points3d)
    return placed
