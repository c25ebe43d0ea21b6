"""Pose and shape fitting against the statistical limit and against a user's usual pipeline.

Issue 3, "How well, measured". Seeded synthetic scenes of a real head (``tests/core/synthetic.py``:
the ICT Face Model, subject = neutral + 3 x identity000, generic = neutral, 99 features, 3-7
photos of 1500 x 2000 pixels from full profile to full profile, 15 degrees below to 15 above,
35-100 mm equivalent focal lengths, all unknown to the fit, hidden features left out, 1 px
Gaussian noise on every click). On the same scenes:

- ``five-step``: ``core.fitting.fit(refine=False)``, the paper's two stages alone;
- ``five-step + LM``: ``core.fitting.fit`` as shipped (the joint refinement on);
- ``truth-started BA``: ``scipy.optimize.least_squares`` over every camera (rotation vector, t,
  focal) and every feature seen twice or more, MINPACK LM with the analytic Jacobian, tolerances
  1e-12, started from the truth: the statistical limit (an accuracy reference, not timed
  against anything);
- ``baseline``: what a user would otherwise run: a per-photo DLT pose from the generic's feature
  positions (normalised DLT, RQ decomposition), the generic positions as starting points, then
  a bundle adjustment as scipy's own bundle-adjustment example runs it:
  ``least_squares(method="trf", jac_sparsity=..., x_scale="jac")`` (finite differences over
  the sparsity pattern, the LSMR trust-region solver), stopped by the rule FaceSynth's
  refinement stops by (``core.bundle.adjust``: a relative cost decrease below its ``ftol``,
  1e-10; scipy's ``ftol`` is the same test, ``xtol`` and ``gtol`` off), without an evaluation cap
  (scipy's default, 100 x the unknowns, is never reached here; the table says so).

Both FaceSynth and the baseline minimise the same reprojection error over the same unknowns, so
they must end at the same rms: the table gives the largest difference per scene (issue 10 asks
for 1e-4 px). Times: in-process (the fit call / DLT + BA, data in memory) and whole process
(``python -m core fit`` on the scene's points.json, generic OBJ and landmarks.json, against
``python -m bench.fit_baseline`` on the same files, each a fresh interpreter, imports and file
reading included; FaceSynth's process also deforms and writes the mesh, the baseline's does not).
BLAS runs on one thread on both sides (``threadpoolctl`` in-process, ``OPENBLAS_NUM_THREADS``
and friends for the processes).

Every estimate is compared with the truth after the 7-DoF similarity that best maps its
multi-view feature points onto the true ones. Rotation errors are per camera, focal errors
relative, 3D errors per multi-view feature (mm), reprojection rms per scene over the
multi-view features' clicks; medians over all scenes. A scene is lost when a camera's rotation
is off by more than 10 degrees or the median 3D error exceeds 1 cm (diverged or flipped).
The deformed mesh (``fit_and_deform``) is compared per vertex with the true head over the ICT
face area (vertices 0-9408), after the same alignment, beside the undeformed generic.
"""
import pathlib
import sys
import time

import numpy as np

NAME = "fit"
TITLE = "Pose and shape fitting (issue 3): five-step alternation vs truth-started BA vs DLT + BA"

N_SCENES = 20
QUICK_SCENES = 3
FACE = 9409
LOST_ROTATION_DEG = 10.0
LOST_3D_CM = 1.0
#: Function evaluations allowed to the truth-started reference (it needs a few tens).
MAX_NFEV = 400
#: BLAS threads on both sides of every timing.
BLAS_THREADS = 1
RMS_AGREEMENT_PX = 1e-4


def facesynth_ftol():
    """The relative cost decrease below which FaceSynth's refinement stops (``core.bundle.adjust``)."""
    import inspect

    from core.bundle import adjust

    return inspect.signature(adjust).parameters["ftol"].default


def blas_environment():
    """The environment of a timed subprocess: BLAS pinned to ``BLAS_THREADS`` threads."""
    import os

    env = dict(os.environ)
    for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env[name] = str(BLAS_THREADS)
    return env


def _synthetic():
    tests = pathlib.Path(__file__).resolve().parents[1] / "tests" / "core"
    if str(tests) not in sys.path:
        sys.path.insert(0, str(tests))
    import synthetic

    return synthetic


# --------------------------------------------------------------------------- bundle adjustment (scipy)

def _rotate(points, rvecs):
    theta = np.linalg.norm(rvecs, axis=1)[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(theta > 1e-12, rvecs / theta, 0.0)
    cos, sin = np.cos(theta), np.sin(theta)
    dot = np.sum(points * k, axis=1)[:, None]
    return cos * points + sin * np.cross(k, points) + dot * (1.0 - cos) * k


def _observations(scene, names):
    index = {n: i for i, n in enumerate(names)}
    cam, pt, xy = [], [], []
    for k, obs in enumerate(scene.observations):
        for n, uv in obs.items():
            if n in index:
                cam.append(k)
                pt.append(index[n])
                xy.append(uv - scene.cameras[k].principal_point)
    return np.array(cam), np.array(pt), np.array(xy)


def _skew_rows(q):
    S = np.zeros(q.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -q[..., 2], q[..., 1]
    S[..., 1, 0], S[..., 1, 2] = q[..., 2], -q[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -q[..., 1], q[..., 0]
    return S


def _left_jacobian(rvecs):
    """SO(3) left Jacobians J_l(v) = I + (1 - cos t)/t^2 [v]x + (t - sin t)/t^3 [v]x^2, so that
    d(R(v) p)/dv = -[R(v) p]x J_l(v)."""
    theta = np.linalg.norm(rvecs, axis=1)
    small = theta < 1e-8
    th = np.where(small, 1.0, theta)
    a = np.where(small, 0.5, (1.0 - np.cos(th)) / th ** 2)
    b = np.where(small, 1.0 / 6.0, (th - np.sin(th)) / th ** 3)
    S = _skew_rows(rvecs)
    return np.eye(3) + a[:, None, None] * S + b[:, None, None] * (S @ S)


def bundle_adjust(R, t, f, P, cam, pt, xy, tol=1e-12):
    """scipy least_squares over (rotation vector, t, f) per camera and every point.

    MINPACK's Levenberg-Marquardt (``method="lm"``) with the analytic Jacobian and
    ``x_scale="jac"``, tolerances 1e-12, at most ``MAX_NFEV`` evaluations: for a few hundred
    unknowns far faster than the sparse trust-region solver at these tolerances (minutes per
    scene here) or finite differences."""
    from scipy.optimize import least_squares

    from core.camera import rodrigues, rotation_vector

    K, N = len(R), len(P)
    n = len(cam)
    x0 = np.concatenate([np.concatenate([rotation_vector(R[k]), t[k], [f[k]]]) for k in range(K)] + [P.reshape(-1)])

    def unpack(x):
        c = x[:7 * K].reshape(K, 7)
        return c, x[7 * K:].reshape(N, 3)

    def fun(x):
        c, pts = unpack(x)
        X = _rotate(pts[pt], c[cam, :3]) + c[cam, 3:6]
        return (c[cam, 6:7] * X[:, :2] / X[:, 2:3] - xy).reshape(-1)

    rows = np.arange(2 * n).reshape(n, 2)

    def jac(x):
        c, pts = unpack(x)
        Rk = np.array([rodrigues(c[k, :3]) for k in range(K)])
        q = np.einsum("nij,nj->ni", Rk[cam], pts[pt])
        X = q + c[cam, 3:6]
        z = X[:, 2]
        fz = c[cam, 6] / z
        dX = np.zeros((n, 2, 3))
        dX[:, 0, 0], dX[:, 0, 2] = fz, -fz * X[:, 0] / z
        dX[:, 1, 1], dX[:, 1, 2] = fz, -fz * X[:, 1] / z
        J = np.zeros((2 * n, len(x)))
        d_rot = -np.einsum("nij,njk,nkl->nil", dX, _skew_rows(q), _left_jacobian(c[:, :3])[cam])
        block = np.concatenate([d_rot, dX, (X[:, :2] / z[:, None])[:, :, None]], axis=2)  # (n, 2, 7)
        J[rows[:, :, None], (7 * cam)[:, None, None] + np.arange(7)[None, None, :]] = block
        J[rows[:, :, None], (7 * K + 3 * pt)[:, None, None] + np.arange(3)[None, None, :]] = \
            np.einsum("nij,njk->nik", dX, Rk[cam])
        return J

    sol = least_squares(fun, x0, jac=jac, x_scale="jac", method="lm", ftol=tol, xtol=tol, gtol=tol,
                        max_nfev=MAX_NFEV)
    c, pts = unpack(sol.x)
    R2 = np.array([rodrigues(c[k, :3]) for k in range(K)])
    return R2, c[:, 3:6].copy(), c[:, 6].copy(), pts, sol


def baseline_bundle_adjust(R, t, f, P, cam, pt, xy, ftol=None):
    """The bundle adjustment a user would write with scipy (its "Large-scale bundle adjustment"
    example): ``least_squares(method="trf", jac_sparsity=A, x_scale="jac")``, finite differences
    over the sparsity pattern A (each residual pair depends on its camera's 7 and its point's 3
    unknowns), stopped when the cost decreases by less than ``ftol`` relatively (default:
    FaceSynth's refinement's ``ftol``), no other stopping test, scipy's default evaluation limit."""
    from scipy.optimize import least_squares
    from scipy.sparse import coo_matrix

    from core.camera import rodrigues, rotation_vector

    ftol = facesynth_ftol() if ftol is None else ftol
    K, N = len(R), len(P)
    n = len(cam)
    x0 = np.concatenate([np.concatenate([rotation_vector(R[k]), t[k], [f[k]]]) for k in range(K)] + [P.reshape(-1)])

    def fun(x):
        c, pts = x[:7 * K].reshape(K, 7), x[7 * K:].reshape(N, 3)
        X = _rotate(pts[pt], c[cam, :3]) + c[cam, 3:6]
        return (c[cam, 6:7] * X[:, :2] / X[:, 2:3] - xy).reshape(-1)

    rows = np.repeat(np.arange(2 * n), 10)
    cols = np.concatenate([(7 * cam)[:, None] + np.arange(7), (7 * K + 3 * pt)[:, None] + np.arange(3)], axis=1)
    cols = np.repeat(cols, 2, axis=0).reshape(-1)
    sparsity = coo_matrix((np.ones(rows.size, dtype=np.int8), (rows, cols)), shape=(2 * n, len(x0))).tocsr()
    sol = least_squares(fun, x0, jac_sparsity=sparsity, x_scale="jac", method="trf", ftol=ftol, xtol=None,
                        gtol=None)
    c, pts = sol.x[:7 * K].reshape(K, 7), sol.x[7 * K:].reshape(N, 3)
    R2 = np.array([rodrigues(c[k, :3]) for k in range(K)])
    return R2, c[:, 3:6].copy(), c[:, 6].copy(), pts, sol


def dlt_pose(X, xy):
    """Normalised DLT: P (3 x 4) from 3D X and image xy (relative to the principal point),
    decomposed into (R, t, f) with f the mean of K's diagonal focal entries."""
    from scipy.linalg import rq

    def normaliser(points):
        mean = points.mean(axis=0)
        scale = np.sqrt(points.shape[1]) / np.mean(np.linalg.norm(points - mean, axis=1))
        T = np.eye(points.shape[1] + 1)
        T[:-1, :-1] *= scale
        T[:-1, -1] = -scale * mean
        return T

    T2, T3 = normaliser(xy), normaliser(X)
    xh = (T2 @ np.column_stack([xy, np.ones(len(xy))]).T).T
    Xh = (T3 @ np.column_stack([X, np.ones(len(X))]).T).T
    rows = []
    for (u, v, w), Xi in zip(xh, Xh):
        rows.append(np.concatenate([np.zeros(4), -w * Xi, v * Xi]))
        rows.append(np.concatenate([w * Xi, np.zeros(4), -u * Xi]))
    _, _, Vt = np.linalg.svd(np.array(rows))
    P = np.linalg.inv(T2) @ Vt[-1].reshape(3, 4) @ T3
    depth = (np.column_stack([X, np.ones(len(X))]) @ P[2])
    if np.median(depth) < 0:
        P = -P
    if np.linalg.det(P[:, :3]) < 0:   # a reflection cannot be a camera: flip the sign of the depth row
        P = -P
    Km, Rm = rq(P[:, :3])
    D = np.diag(np.sign(np.diag(Km)))
    Km, Rm = Km @ D, D @ Rm
    if np.linalg.det(Rm) < 0:
        Rm = -Rm
        Km = -Km
    t = np.linalg.solve(Km, P[:, 3])
    scale = Km[2, 2]
    Km = Km / scale
    if t[2] * np.sign(scale) < 0:
        t = -t
    f = 0.5 * (abs(Km[0, 0]) + abs(Km[1, 1]))
    t = t * np.sign(scale)
    U, _, Vt2 = np.linalg.svd(Rm)
    return U @ Vt2, t, f


def baseline_from_observations(cam, pt, xy, G):
    """DLT per photo from the generic positions G, then ``baseline_bundle_adjust``."""
    K = int(cam.max()) + 1
    R, t, f = np.zeros((K, 3, 3)), np.zeros((K, 3)), np.zeros(K)
    for k in range(K):
        mine = cam == k
        R[k], t[k], f[k] = dlt_pose(G[pt[mine]], xy[mine])
    return baseline_bundle_adjust(R, t, f, G, cam, pt, xy)


def baseline_fit(scene, names):
    start = time.perf_counter()
    cam, pt, xy = _observations(scene, names)
    G = np.array([scene.generic[n] for n in names])
    R, t, f, P, sol = baseline_from_observations(cam, pt, xy, G)
    return R, t, f, P, time.perf_counter() - start, sol


def truth_ba(scene, names):
    cam, pt, xy = _observations(scene, names)
    R = np.array([c.R for c in scene.cameras])
    t = np.array([c.t for c in scene.cameras])
    f = np.array([c.focal_px for c in scene.cameras])
    P = np.array([scene.points3d[n] for n in names])
    start = time.perf_counter()
    R, t, f, P, sol = bundle_adjust(R, t, f, P, cam, pt, xy)
    return R, t, f, P, time.perf_counter() - start, sol.status == 0


# --------------------------------------------------------------------------- scoring

def score(scene, names, R, t, f, P):
    from core.camera import Camera

    synthetic = _synthetic()
    cams = [Camera(R[k], t[k], f[k], c.principal_point, c.width, c.height) for k, c in enumerate(scene.cameras)]
    points = {n: P[i] for i, n in enumerate(names)}
    rot, foc, err3d, align = synthetic.errors_against_truth(scene, cams, points, names)
    cam, pt, xy = _observations(scene, names)
    X = np.einsum("nij,nj->ni", R[cam], P[pt]) + t[cam]
    res = f[cam, None] * X[:, :2] / X[:, 2:3] - xy
    rms = float(np.sqrt(np.mean(np.sum(res ** 2, axis=1))))
    lost = bool(rot.max() > LOST_ROTATION_DEG or np.median(err3d) > LOST_3D_CM or not np.all(X[:, 2] > 0))
    return {"rot": rot, "foc": foc, "err3d": err3d, "rms": rms, "lost": lost, "align": align}


def _process_seconds(command, cwd):
    import subprocess

    start = time.perf_counter()
    done = subprocess.run(command, cwd=cwd, env=blas_environment(), capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if done.returncode not in (0, 3):
        raise RuntimeError(f"{' '.join(map(str, command))} failed ({done.returncode}): {done.stderr[-400:]}")
    return seconds


def run(quick=False):
    import json
    import tempfile

    from threadpoolctl import threadpool_limits

    from core.fitting import fit, fit_and_deform
    from core.similarity import apply_similarity

    synthetic = _synthetic()
    repo = pathlib.Path(__file__).resolve().parents[1]
    n_scenes = QUICK_SCENES if quick else N_SCENES
    methods = ["five-step", "five-step + LM", "truth-started BA", "baseline DLT + BA"]
    results = {m: [] for m in methods}
    times = {m: [] for m in methods}
    process = {"ours": [], "baseline": []}
    mesh_after, mesh_before = [], []
    sizes = []
    extra = {"truth_capped": 0, "baseline_status": [], "baseline_nfev": [], "rms_gap": [], "max_nfev": []}
    work = pathlib.Path(tempfile.mkdtemp(prefix="facesynth-bench-fit-"))
    for seed in range(n_scenes):
        scene = synthetic.ict_scene(1000 + seed)
        names = sorted(n for n in scene.points3d if sum(n in o for o in scene.observations) >= 2)
        sizes.append((len(scene.cameras), sum(len(o) for o in scene.observations)))
        points = scene.points_file()
        with threadpool_limits(limits=BLAS_THREADS, user_api="blas"):
            for method, refine in (("five-step", False), ("five-step + LM", True)):
                start = time.perf_counter()
                out = fit(points, scene.generic, refine=refine)
                times[method].append(time.perf_counter() - start)
                R = np.array([c.R for c in out.cameras])
                t = np.array([c.t for c in out.cameras])
                f = np.array([c.focal_px for c in out.cameras])
                P = np.array([out.points3d[n] for n in names])
                results[method].append(score(scene, names, R, t, f, P))
            R, t, f, P, dt, capped = truth_ba(scene, names)
            times["truth-started BA"].append(dt)
            results["truth-started BA"].append(score(scene, names, R, t, f, P))
            extra["truth_capped"] += int(capped)
            try:
                R, t, f, P, dt, sol = baseline_fit(scene, names)
                times["baseline DLT + BA"].append(dt)
                results["baseline DLT + BA"].append(score(scene, names, R, t, f, P))
                extra["baseline_status"].append(int(sol.status))
                extra["baseline_nfev"].append(int(sol.nfev))
                extra["max_nfev"].append(100 * sol.x.size)
                extra["rms_gap"].append(abs(results["baseline DLT + BA"][-1]["rms"] - results["five-step + LM"][-1]["rms"]))
            except (np.linalg.LinAlgError, ValueError):
                times["baseline DLT + BA"].append(np.nan)
                results["baseline DLT + BA"].append({"lost": True})
            # the deformed mesh against the true head
            result, deformed = fit_and_deform(points, (scene.generic_vertices, scene.triangles), scene.landmarks)
        c, Q, d = synthetic.align_to_truth(result.points3d, scene.points3d, names)
        truth = scene.true_vertices[:FACE]
        mesh_after.append(np.median(np.linalg.norm(apply_similarity(deformed[:FACE], c, Q, d) - truth, axis=1)))
        mesh_before.append(np.median(np.linalg.norm(apply_similarity(scene.generic_vertices[:FACE], c, Q, d) - truth,
                                                    axis=1)))
        # whole processes on the same files
        paths = scene.write(work / f"scene_{seed}")
        inputs = ["--points", paths["points"], "--mesh", paths["mesh"], "--landmarks", paths["landmarks"]]
        process["ours"].append(_process_seconds(
            [sys.executable, "-m", "core", "fit", *inputs, "--out", work / f"ours_{seed}"], repo))
        process["baseline"].append(_process_seconds(
            [sys.executable, "-m", "bench.fit_baseline", *inputs, "--out", work / f"baseline_{seed}.json"], repo))
        json.loads((work / f"baseline_{seed}.json").read_text())      # it wrote its cameras
        print(f"[bench fit] scene {seed + 1}/{n_scenes}: {len(scene.cameras)} photos; fit {times['five-step + LM'][-1]:.2f} s, "
              f"baseline {times['baseline DLT + BA'][-1]:.2f} s; processes {process['ours'][-1]:.2f} / "
              f"{process['baseline'][-1]:.2f} s", file=sys.stderr)
    return _table(results, times, mesh_after, mesh_before, sizes, n_scenes, extra, process)


def _median_of(results, key):
    values = [np.atleast_1d(r[key]) for r in results if "rot" in r and not r["lost"]]
    return float(np.median(np.concatenate(values))) if values else float("nan")


def _table(results, times, mesh_after, mesh_before, sizes, n_scenes, extra, process):
    rows = []
    summary = {}
    for method, res in results.items():
        rot = _median_of(res, "rot")
        foc = _median_of(res, "foc")
        e3 = _median_of(res, "err3d") * 10.0
        rms = float(np.median([r["rms"] for r in res if "rms" in r and not r["lost"]] or [np.nan]))
        lost = sum(bool(r["lost"]) for r in res)
        tm = np.array(times[method], dtype=float)
        summary[method] = dict(rot=rot, foc=foc, e3=e3, rms=rms, lost=lost, time=float(np.nanmedian(tm)),
                               lost_list=[bool(r["lost"]) for r in res])
        rows.append(f"| {method} | {rot:.4f} | {foc:.4f} | {e3:.3f} | {rms:.4f} | {lost}/{n_scenes} | "
                    f"{np.nanmedian(tm):.2f} | {np.nansum(tm):.1f} |")
    ours, limit, base = summary["five-step + LM"], summary["truth-started BA"], summary["baseline DLT + BA"]
    alone = summary["five-step"]
    after_mm = 10.0 * float(np.median(mesh_after))
    before_mm = 10.0 * float(np.median(mesh_before))

    def within(a, b, frac):
        return a <= b * (1.0 + frac)

    lost_ours = [i for i, (a, b) in enumerate(zip(ours["lost_list"], base["lost_list"])) if a and not b]
    targets = [
        ("median rotation error within 10 % of the truth-started BA's", within(ours["rot"], limit["rot"], 0.10),
         f"{ours['rot']:.4f} vs {limit['rot']:.4f} deg"),
        ("median relative focal error within 10 %", within(ours["foc"], limit["foc"], 0.10),
         f"{ours['foc']:.4f} vs {limit['foc']:.4f}"),
        ("median 3D feature error within 10 %", within(ours["e3"], limit["e3"], 0.10),
         f"{ours['e3']:.3f} vs {limit['e3']:.3f} mm"),
        ("reprojection rms within 5 %", within(ours["rms"], limit["rms"], 0.05),
         f"{ours['rms']:.4f} vs {limit['rms']:.4f} px"),
        ("deformed mesh median distance < 1 mm", after_mm < 1.0, f"{after_mm:.3f} mm"),
        ("... and < half the undeformed generic's", after_mm < 0.5 * before_mm,
         f"{after_mm:.3f} vs {before_mm:.3f} mm"),
        ("no scene lost that the baseline solves", not lost_ours,
         f"ours lost {ours['lost']}, baseline lost {base['lost']}" + (f"; ours only: {lost_ours}" if lost_ours else "")),
        ("same final reprojection rms as the baseline, every scene (within 1e-4 px)",
         bool(extra["rms_gap"]) and max(extra["rms_gap"]) <= RMS_AGREEMENT_PX,
         f"largest difference {max(extra['rms_gap'] or [np.nan]):.1e} px over {len(extra['rms_gap'])} scenes"),
        ("fitting time at most the baseline's (median per scene, in process)", ours["time"] <= base["time"],
         f"{ours['time']:.2f} s vs {base['time']:.2f} s"),
        ("... and as whole processes (median per scene)", np.median(process["ours"]) <= np.median(process["baseline"]),
         f"{np.median(process['ours']):.2f} s vs {np.median(process['baseline']):.2f} s"),
    ]
    five_alone = [
        ("five-step alone: rotation within 10 % of the limit", within(alone["rot"], limit["rot"], 0.10),
         f"{alone['rot']:.4f} vs {limit['rot']:.4f} deg"),
        ("five-step alone: reprojection rms within 5 %", within(alone["rms"], limit["rms"], 0.05),
         f"{alone['rms']:.4f} vs {limit['rms']:.4f} px"),
    ]
    photos = [s[0] for s in sizes]
    lines = [
        f"{n_scenes} seeded ICT scenes (seeds 1000-{999 + n_scenes}), {min(photos)}-{max(photos)} photos each "
        f"({sum(photos)} in all), {sum(s[1] for s in sizes)} clicks, 1 px noise, every focal length unknown. "
        "Errors after a 7-DoF alignment to the truth; medians over scenes not lost. "
        f"BLAS on {BLAS_THREADS} thread(s) on both sides. The baseline's trust-region BA (`method=\"trf\"`, "
        f"sparse finite-difference Jacobian, `ftol` = {facesynth_ftol():g} as FaceSynth's refinement) took "
        f"{min(extra['baseline_nfev'] or [0])}-{max(extra['baseline_nfev'] or [0])} evaluations "
        f"(median {int(np.median(extra['baseline_nfev'] or [0]))}; scipy's limit, 100 x the unknowns, is "
        f"{min(extra['max_nfev'] or [0])} or more) and stopped by its `ftol` test in "
        f"{sum(s_ == 2 for s_ in extra['baseline_status'])} of {len(extra['baseline_status'])} scenes; "
        f"the truth-started reference (MINPACK LM, 1e-12) hit its {MAX_NFEV}-evaluation cap in "
        f"{extra['truth_capped']} scene(s).",
        "",
        "| method | rotation error (deg) | relative focal error | 3D feature error (mm) | reprojection rms (px) "
        "| scenes lost | median time in process (s) | total time in process (s) |",
        "|---|---|---|---|---|---|---|---|",
        *rows,
        "",
        "Whole processes on the same files (points.json, the generic OBJ: the ICT neutral head, landmarks.json), "
        "a fresh interpreter each, per scene:",
        "",
        "| process | median (s) | total (s) |",
        "|---|---|---|",
        f"| `python -m core fit` (fit + deform + write cameras.json, fitted.obj, report.json) | "
        f"{np.median(process['ours']):.2f} | {np.sum(process['ours']):.1f} |",
        f"| `python -m bench.fit_baseline` (DLT + trf BA, write the cameras) | {np.median(process['baseline']):.2f} | "
        f"{np.sum(process['baseline']):.1f} |",
        "",
        f"Deformed mesh (`fit_and_deform`, default RBF) vs the true head over the face area, per vertex, median: "
        f"**{after_mm:.3f} mm**; the undeformed generic after the same alignment: {before_mm:.3f} mm.",
        "",
        "| target (default configuration: five-step + LM) | met | measured |",
        "|---|---|---|",
        *[f"| {name} | {'yes' if ok else '**no**'} | {value} |" for name, ok, value in targets],
        "",
        "For reference, the paper's two stages without the joint refinement:",
        "",
        "| five-step alone | met | measured |",
        "|---|---|---|",
        *[f"| {name} | {'yes' if ok else '**no**'} | {value} |" for name, ok, value in five_alone],
    ]
    return "\n".join(lines) + "\n"
