"""Capture one expression of a person whose neutral head is fitted: the head's motion factored out.

Pighin et al. 1998, section 5 (the seed's "Create new expressions using morphing"): each expression
is photographed and fitted like the neutral, starting from the person's fitted neutral head, so
that it keeps the neutral's topology and texture layout and can become a shape key of it. Between
the sessions the head moved and turned a little, and the cameras are usually new; only the
features that do not move with the expression tell where the head went.

The capture, step by step
-------------------------
1. The session's cameras and 3D features.
   - New cameras (default): ``core.fitting.fit`` on the session's points with the neutral's
     fitted 3D features as its generic shape (the features the neutral did not see at the
     neutral mesh's landmark vertices) and the neutral mesh for single-view depths. The photos
     fix the result up to a similarity only, so the session's frame S is the fit's own gauge.
   - ``same_cameras`` (a fixed rig): the neutral's cameras are kept and the session's features
     are triangulated through them (linear DLT per feature, then Levenberg-Marquardt on the
     reprojection error with the cameras fixed, ``core.bundle.adjust``). The frame S is then the
     rig's, in which the head moved rigidly (no scale: the cameras fix it).
2. The stable features and the head's motion. The features seen twice or more in the session
   and fitted in the neutral are aligned, session onto neutral, by a similarity (new cameras) or
   a rigid motion (same cameras), robustly (``stable_alignment``):
   a least-trimmed-squares start (Rousseeuw's FAST-LTS: random 4-point starts, each improved by
   C-steps, keeping the alignment whose best-fitting half of the features has the smallest sum of
   squared residuals), then a re-weighting to a fixed point: sigma = median residual of the
   current inliers / 1.5382 (the median of |e| for e ~ N(0, sigma^2 I_3), Maxwell), inliers the
   features within ``INLIER_SIGMAS`` sigma, the alignment refitted on them. The threshold is the
   data's own spread, so it needs no units. A brow raise moves the brows, a smile the mouth
   corners and cheeks: whatever moves beyond the noise leaves the set, whichever it is; the user
   may give the set instead (``rigid_features``). Single-view features (their depth is guessed
   from the neutral mesh) never count as evidence of stability.
3. Everything of the session is mapped into the neutral's frame by that alignment (points
   p' = c Q p + d, cameras by ``core.similarity.transform_camera``, which keeps every projection),
   so that ``python -m core bake`` on the cameras and the expression mesh samples the photos at
   the right places. The head's motion, neutral session -> this session in the neutral frame, is
   the inverse: X_session = Q^T (X_neutral - d) / c, reported as R = Q^T, t = -Q^T d / c (and
   the scale 1 / c). With a fixed rig it is the head's real motion in the rig; with new cameras
   the session's frame is only the one its own fit chose (its initial features fitted onto the
   neutral's), so it is the motion relative to that choice. A feature seen in one photo only is
   then put on its ray where it passes nearest to the neutral deformed onto the session's other
   features (its depth is not measured; the undeformed neutral would be a worse guess).
4. The expression mesh: the neutral mesh deformed by ``core.rbf`` (the fit's default kernel and
   scale) from the neutral's feature positions (its landmark vertices) to the session's aligned
   features, every feature of the session taking part. Vertex count, order, faces and UVs are the
   neutral's. The features are on the face; alone, the RBF's affine part and its wide kernel
   carry a jaw's drop to the back of the head and the neck (6 mm median, 12 mm at most, on an
   ICT head that the true jawOpen leaves still there). So the vertices farther than
   ``ANCHOR_DISTANCE`` times the features' extent from every feature are static anchors
   (``static_anchors``): centres of the same RBF with zero displacement, one vertex per cube of
   half that distance. The kernel's scale stays the one of the features alone. Rigid parts
   (eyeballs) keep the neutral's vertices.
"""
from dataclasses import dataclass
import time

import numpy as np

from .bundle import adjust
from .camera import Camera, rotation_angle_deg
from .errors import InputError, report_progress
from .similarity import apply_similarity, transform_camera, umeyama

#: Fewest stable features the alignment of a session onto the neutral needs (a similarity has 7
#: unknowns; 6 points give 18 equations and a margin against a bad one among them).
MIN_STABLE_FEATURES = 6
#: Fraction of the shared features the least-trimmed-squares start fits (the breakdown point:
#: up to half of the features may move with the expression).
LTS_FRACTION = 0.5
#: Random 4-feature starts of the least-trimmed-squares search.
LTS_STARTS = 200
#: A feature is stable while its alignment residual is within this many sigma (3.5 sigma keeps
#: 99.7 % of the truly static features under Gaussian noise, Maxwell distribution).
INLIER_SIGMAS = 3.5
#: Median of |e| for e ~ N(0, sigma^2 I_3), in units of sigma.
MAXWELL_MEDIAN = 1.5382
#: Vertices farther than this fraction of the features' extent (their bounding box's diagonal)
#: from every feature do not move with an expression (step 4 of the module docstring): on a
#: face of 68 features, about 6 cm, beyond the chin by more than a dropped jaw moves it.
ANCHOR_DISTANCE = 0.25
#: Largest gap, as a fraction of the features' extent, between a neutral feature's fitted position
#: (cameras.json) and its landmark vertex on the given mesh before the mesh counts as another one.
MESH_MISMATCH_FRACTION = 0.01


@dataclass
class ExpressionResult:
    """What ``capture_expression`` recovered.

    Attributes
    ----------
    name : str
    vertices : (V, 3) ndarray
        The expression's mesh: the neutral's vertex order, in the neutral's frame.
    cameras : list of core.camera.Camera
        One per photo of this session, in the neutral's frame.
    points3d : dict
        Feature -> (3,) position in the neutral's frame.
    rigid_features : list of str
        The features taken as not moving with this expression (chosen or given).
    head_motion : dict
        ``{"R": 3x3 list, "t": [3], "angle_deg": float, "scale": float}``: neutral session -> this
        session, in the neutral's frame (module docstring, step 3).
    converged : bool
    report : dict
        report.json content (FORMATS.md: the fit report's keys, ``rigid_features``, ``head_motion``,
        ``name``, and ``alignment``, ``same_cameras``).
    """

    name: str
    vertices: np.ndarray
    cameras: list
    points3d: dict
    rigid_features: list
    head_motion: dict
    converged: bool
    report: dict


# --------------------------------------------------------------------------- robust alignment

def _residuals(A, B, c, Q, d):
    return np.linalg.norm(apply_similarity(A, c, Q, d) - B, axis=1)


def stable_alignment(source, target, *, with_scale=True, seed=0):
    """Robust similarity (or rigid motion) of ``source`` onto ``target`` and its inliers.

    Parameters
    ----------
    source, target : (N, 3) array_like
        Corresponding points, N >= ``MIN_STABLE_FEATURES``.
    with_scale : bool
        False: a rigid motion (scale 1).
    seed : int
        Seed of the random least-trimmed-squares starts (the result is deterministic).

    Returns
    -------
    (c, Q, d) : the alignment p -> c Q p + d, refitted on the inliers
    inliers : (N,) bool
    info : dict with ``sigma`` (the inliers' noise, target units), ``threshold`` and
        ``residuals`` (N,) under the final alignment.

    Notes
    -----
    Least trimmed squares (Rousseeuw and Van Driessen, "Computing LTS regression for large data
    sets", 2006): from random 4-point starts, C-steps (fit on the h best-fitting points, take the h
    best-fitting under the new fit) until the set repeats; the start whose h best-fitting points
    have the smallest sum of squared residuals wins (h = ``LTS_FRACTION`` N). Then inliers are
    re-selected at ``INLIER_SIGMAS`` sigma, sigma from their own median residual (module
    docstring), until the set repeats.
    """
    A = np.asarray(source, dtype=np.float64).reshape(-1, 3)
    B = np.asarray(target, dtype=np.float64).reshape(-1, 3)
    n = len(A)
    h = min(n, max(MIN_STABLE_FEATURES, int(np.ceil(LTS_FRACTION * n))))
    rng = np.random.default_rng(seed)
    starts = [np.arange(n)] + [rng.choice(n, size=min(4, n), replace=False) for _ in range(LTS_STARTS)]
    best = (np.inf, None)
    for subset in starts:
        chosen = np.sort(subset)
        for _ in range(30):
            r = _residuals(A, B, *umeyama(A[chosen], B[chosen], with_scale=with_scale))
            new = np.sort(np.argsort(r, kind="stable")[:h])
            if len(new) == len(chosen) and np.array_equal(new, chosen):
                break
            chosen = new
        cost = float(np.sum(np.sort(r)[:h] ** 2))
        if cost < best[0]:
            best = (cost, chosen)
    inliers = np.zeros(n, bool)
    inliers[best[1]] = True
    extent = float(np.linalg.norm(B.max(axis=0) - B.min(axis=0))) if n else 0.0
    floor = 1e-9 * max(extent, 1e-300)   # exact data: residuals at rounding level
    for _ in range(50):
        alignment = umeyama(A[inliers], B[inliers], with_scale=with_scale)
        r = _residuals(A, B, *alignment)
        sigma = float(np.median(r[inliers])) / MAXWELL_MEDIAN
        threshold = max(INLIER_SIGMAS * sigma, floor)
        new = r <= threshold
        if np.array_equal(new, inliers) or new.sum() < 3:
            break
        inliers = new
    alignment = umeyama(A[inliers], B[inliers], with_scale=with_scale)
    r = _residuals(A, B, *alignment)
    return alignment, inliers, {"sigma": sigma, "threshold": threshold, "residuals": r}


# --------------------------------------------------------------------------- a fixed rig

def _observations(cameras, points, names):
    """(photo index, feature index into ``names``, pixel relative to the principal point) of every
    click of a feature in ``names``."""
    cam_l, pt_l, xy_l = [], [], []
    index = {n: i for i, n in enumerate(names)}
    for k, photo in enumerate(points.photos):
        for name, uv in photo.points.items():
            if name in index:
                cam_l.append(k)
                pt_l.append(index[name])
                xy_l.append(np.asarray(uv, dtype=np.float64) - cameras[k].principal_point)
    return (np.array(cam_l, dtype=np.int64), np.array(pt_l, dtype=np.int64),
            np.array(xy_l, dtype=np.float64).reshape(-1, 2))


def _triangulate(cameras, points, names):
    """Features through fixed cameras: DLT per feature seen twice or more, then LM on all of them.

    Returns (points (N, 3) in ``names`` order, observations (cam, pt, xy) relative to the principal
    points, how many photos see each feature (N,), info of the adjustment), or None when the
    features do not triangulate in front of the cameras.
    """
    cam, pt, xy = _observations(cameras, points, names)
    N = len(names)
    n_seen = np.bincount(pt, minlength=N)
    P = np.zeros((N, 3))
    for i in np.nonzero(n_seen >= 2)[0]:
        rows = []
        for j in np.nonzero(pt == i)[0]:
            c = cameras[cam[j]]
            M = np.column_stack([c.focal_px * c.R[:2], c.focal_px * c.t[:2]])   # 2 x 4
            Pz = np.append(c.R[2], c.t[2])
            rows.append(M[0] - xy[j, 0] * Pz)
            rows.append(M[1] - xy[j, 1] * Pz)
        _, _, Vt = np.linalg.svd(np.array(rows))
        X = Vt[-1]
        P[i] = X[:3] / X[3] if abs(X[3]) > 1e-300 else np.nan
    R = np.array([c.R for c in cameras])
    t = np.array([c.t for c in cameras])
    f = np.array([c.focal_px for c in cameras])
    multi = n_seen >= 2
    if not np.all(np.isfinite(P[multi])):
        return None
    front = np.einsum("nij,nj->ni", R[cam], P[pt])[:, 2] + t[cam, 2]
    if not np.all(front[multi[pt]] > 0):
        return None
    sel = multi[pt]
    R, t, f, P, info = adjust(R, t, f, P, cam[sel], pt[sel], xy[sel], cam_free=np.zeros(len(R), bool),
                              point_free=multi, max_iterations=200)
    return P, (cam, pt, xy), n_seen, info


# --------------------------------------------------------------------------- the capture

def _fail(message, source):
    raise InputError(message, source=source)


def _check_neutral(neutral_vertices, triangles, landmarks, neutral_points3d, mesh_source, landmarks_source,
                   neutral_source):
    V = np.asarray(neutral_vertices, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != 3 or not len(V):
        _fail(f"expected the neutral's vertices as (V, 3), got shape {V.shape}", mesh_source)
    if not np.all(np.isfinite(V)):
        _fail("a vertex is NaN or infinite", mesh_source)
    for name, i in landmarks.items():
        if not 0 <= int(i) < len(V):
            _fail(f"landmark {name!r}: vertex index {i} outside 0..{len(V) - 1} (the mesh has {len(V)} vertices)",
                  landmarks_source)
    tris = np.asarray(triangles, dtype=np.int64)
    if tris.size and (tris.min() < 0 or tris.max() >= len(V)):
        _fail(f"a face uses a vertex outside 0..{len(V) - 1}", mesh_source)
    shared = [n for n in neutral_points3d if n in landmarks]
    if len(shared) < MIN_STABLE_FEATURES:
        _fail(f"only {len(shared)} of the neutral fit's features have a landmark among those given "
              f"({', '.join(shared) or 'none'}; {landmarks_source}); at least {MIN_STABLE_FEATURES} are needed",
              neutral_source)
    fitted = np.array([neutral_points3d[n] for n in shared], dtype=np.float64)
    on_mesh = V[[int(landmarks[n]) for n in shared]]
    gap = np.linalg.norm(fitted - on_mesh, axis=1)
    extent = float(np.linalg.norm(fitted.max(axis=0) - fitted.min(axis=0)))
    worst = int(np.argmax(gap))
    if not gap[worst] <= MESH_MISMATCH_FRACTION * extent:
        _fail(f"this is not the neutral fit's mesh: its landmark vertex of {shared[worst]!r} is {gap[worst]:.3g} "
              f"from where {neutral_source} puts the feature (the fit's fitted.obj has them on the features)",
              mesh_source)
    return V


def capture_expression(points, neutral_cameras, neutral_points3d, neutral_vertices, triangles, landmarks, *,
                       name="expression", same_cameras=False, rigid_features=None, kernel=None, scale=None,
                       progress=None, source="points.json", mesh_source="fitted.obj",
                       neutral_source="cameras.json", landmarks_source="landmarks.json", neutral_single_view=(),
                       rigid_parts=None, **fit_options):
    """Fit one expression session against the person's fitted neutral (module docstring).

    Parameters
    ----------
    points : core.formats.PointsFile
        The expression session's photos and clicked points.
    neutral_cameras : list of core.camera.Camera
        The neutral fit's cameras (``core.formats.read_cameras(...).cameras``).
    neutral_points3d : dict
        The neutral fit's 3D features (``read_cameras(...).points3d``).
    neutral_vertices : (V, 3) array
        The person's fitted neutral mesh (the neutral fit's fitted.obj).
    triangles : (M, 3) int array
        Its triangles (single-view depths).
    landmarks : dict
        Feature name -> vertex index.
    name : str
        The expression's name (reported).
    same_cameras : bool
        A fixed rig: keep the neutral's cameras (photos matched by order, same sizes) and estimate
        only the head's rigid motion, then the features.
    rigid_features : list of str, optional
        The features that do not move with this expression (default: chosen from the data).
    kernel, scale :
        ``core.rbf`` kernel and scale of the deformation (default: its defaults, as the fit's).
    rigid_parts : dict, optional
        The mesh's parts (``core.head_parts``; ``parts_if_default_head`` recognises the default
        head's): the rigid ones (eyeballs) keep the neutral's vertices, since the expression is
        expressed in the neutral's frame (the head's motion is taken out) and an eyeball moves
        with the skull, not with the lids (a blink must not squash it as the RBF would).
    progress : callable(fraction, text) -> bool or None
    source, mesh_source, neutral_source, landmarks_source : str
        File names for error messages: the session's points, the neutral mesh, the neutral's
        cameras.json, the landmarks.
    neutral_single_view : iterable of str
        Features the neutral fit saw in one photo only (its report.json's ``single_view``): their
        depth was guessed, so they are no evidence of where the head went.
    **fit_options :
        Passed to ``core.fitting.fit`` (new cameras only), e.g. ``max_passes``.

    Returns
    -------
    ExpressionResult

    Raises
    ------
    InputError
        A mesh that is not the neutral fit's (vertex count, landmark vertices away from the fitted
        features), a session sharing fewer than ``MIN_STABLE_FEATURES`` stable features with the
        neutral (the message lists them), ``same_cameras`` with other photos than the neutral's,
        and whatever the fit refuses.
    """
    from .fitting import _Observations, build_report, fit
    from .rbf import DEFAULT_KERNEL, deform_landmarks

    started = time.perf_counter()
    V = _check_neutral(neutral_vertices, triangles, landmarks, neutral_points3d, mesh_source, landmarks_source,
                       neutral_source)
    neutral = {n: np.asarray(p, dtype=np.float64).reshape(3) for n, p in neutral_points3d.items()}
    # the starting shape: the neutral's fitted features, and the neutral mesh where it saw none
    generic = {n: V[int(i)].copy() for n, i in landmarks.items()}
    generic.update({n: p for n, p in neutral.items() if n in landmarks})
    photos = list(points.photos)
    named = sorted({n for photo in photos for n in photo.points})
    with_landmark = [n for n in named if n in landmarks]
    others = [n for n in named if n not in landmarks]
    if len(with_landmark) < MIN_STABLE_FEATURES and others:   # the fit's message would not say why
        _fail(f"only {len(with_landmark)} of the session's {len(named)} features have a landmark on the neutral "
              f"mesh ({landmarks_source}); at least {MIN_STABLE_FEATURES} are needed; not in it: "
              f"{', '.join(others[:8])}{', ...' if len(others) > 8 else ''} (are these another mesh's points?)",
              source)
    if rigid_features is not None:   # names the neutral never fitted: say so before the session's fit
        unknown = [n for n in dict.fromkeys(rigid_features) if n not in neutral]
        if unknown:
            _fail(f"rigid feature(s) {', '.join(map(repr, unknown))} not among the neutral fit's features "
                  f"({neutral_source})", source)
    report_progress(progress, 0.0, f"{name}: fitting the session")

    if not same_cameras:
        def fit_progress(fraction, text):
            return True if progress is None else progress(0.85 * fraction, text)

        result = fit(points, generic, mesh_vertices=V, mesh_triangles=triangles, progress=fit_progress,
                     source=source, **fit_options)
        raw_points, raw_cameras = result.points3d, result.cameras
        multi = {n for n, entry in result.report["features"].items() if not entry["single_view"]}
        single = set(result.single_view)
        stages, iterations = result.report["stages"], result.iterations
        extra = {k: result.report[k] for k in ("ignored_features",) if k in result.report}
        converged = result.converged
    else:
        if len(photos) != len(neutral_cameras):
            _fail(f"--same-cameras: the session has {len(photos)} photos, the neutral fit {len(neutral_cameras)} "
                  f"({neutral_source}); a fixed rig gives the same photos in the same order", source)
        for k, (photo, cam) in enumerate(zip(photos, neutral_cameras)):
            if (photo.width, photo.height) != (cam.width, cam.height):
                _fail(f"photos[{k}] ({photo.image}): {photo.width} x {photo.height} pixels, but the neutral's photo "
                      f"{k} ({cam.image}) is {cam.width} x {cam.height}: --same-cameras needs the same rig",
                      source)
        names = sorted({n for photo in photos for n in photo.points if n in generic})
        if len(names) < MIN_STABLE_FEATURES:
            _fail(f"the session shares {len(names)} features with the neutral fit ({', '.join(names) or 'none'}); "
                  f"at least {MIN_STABLE_FEATURES} are needed to find the head's motion", source)
        rig = [Camera(c.R, c.t, c.focal_px, c.principal_point, c.width, c.height, image=p.image)
               for c, p in zip(neutral_cameras, photos)]
        tri = _triangulate(rig, points, names)
        if tri is None:
            _fail("the points do not triangulate in front of the neutral's cameras: is this the same rig, the "
                  "photos in the same order?", source)
        P, _, n_seen, rig_info = tri
        raw_points = {names[i]: P[i] for i in range(len(names)) if n_seen[i] >= 2}
        raw_cameras = rig
        multi = set(raw_points)
        single = {names[i] for i in range(len(names)) if n_seen[i] == 1}
        converged = bool(rig_info["converged"])
        stages = [{"name": "triangulate", "features": len(multi), "rms_px": _r(rig_info["rms_px"]),
                   "iterations": int(rig_info["iterations"]), "converged": converged}]
        iterations, extra = int(rig_info["iterations"]), {}
    report_progress(progress, 0.87, f"{name}: stable features")

    # --- the stable features and the alignment onto the neutral
    guessed = set(neutral_single_view)
    shared = sorted(n for n in multi if n in neutral and n not in guessed)
    if rigid_features is not None:
        rigid_features = list(dict.fromkeys(rigid_features))
        unknown = [n for n in rigid_features if n not in shared]
        if unknown:
            _fail(f"rigid feature(s) {', '.join(map(repr, unknown))} not among the {len(shared)} features this "
                  f"session and the neutral fit both saw in 2 or more photos", source)
        if len(rigid_features) < MIN_STABLE_FEATURES:
            _fail(f"{len(rigid_features)} rigid features given ({', '.join(rigid_features)}); at least "
                  f"{MIN_STABLE_FEATURES} are needed", source)
    if len(shared) < MIN_STABLE_FEATURES:
        _fail(f"the session shares {len(shared)} features seen in 2 or more photos with the neutral fit "
              f"({', '.join(shared) or 'none'}); at least {MIN_STABLE_FEATURES} are needed to find the head's "
              "motion", source)
    A = np.array([raw_points[n] for n in shared])
    B = np.array([neutral[n] for n in shared])
    if rigid_features is None:
        (c, Q, d), inliers, info = stable_alignment(A, B, with_scale=not same_cameras)
        rigid = [n for n, keep in zip(shared, inliers) if keep]
        if len(rigid) < MIN_STABLE_FEATURES:
            _fail(f"only {len(rigid)} of the {len(shared)} features the session shares with the neutral fit move "
                  f"with the head ({', '.join(rigid) or 'none'}); at least {MIN_STABLE_FEATURES} stable ones are "
                  "needed: give the rigid features (--rigid)", source)
        chosen_by = "data"
    else:
        rigid = sorted(rigid_features)
        mask = np.isin(shared, rigid)
        c, Q, d = umeyama(A[mask], B[mask], with_scale=not same_cameras)
        r = _residuals(A, B, c, Q, d)
        sigma = float(np.median(r[mask])) / MAXWELL_MEDIAN
        info = {"sigma": sigma, "threshold": None, "residuals": r}
        chosen_by = "user"
    spread = np.linalg.svd(B[np.isin(shared, rigid)] - B[np.isin(shared, rigid)].mean(axis=0), compute_uv=False)
    if not spread[1] > 1e-6 * spread[0]:
        _fail(f"the stable features ({', '.join(rigid)}) lie on a line: they cannot fix the head's turn", source)

    # --- everything of the session into the neutral's frame
    points3d = {n: apply_similarity(np.asarray(p)[None], c, Q, d)[0] for n, p in raw_points.items()}
    cameras = []
    for cam_raw, photo in zip(raw_cameras, photos):
        R2, t2 = transform_camera(cam_raw.R, cam_raw.t, c, Q, d)
        cameras.append(Camera(R2, t2, cam_raw.focal_px, cam_raw.principal_point, cam_raw.width, cam_raw.height,
                              image=photo.image))
    # a feature seen once: on its ray, where the neutral deformed onto the others predicts it
    # (a better depth than the fit's guess from the undeformed neutral, and the same for a rig)
    for n in single:
        points3d.pop(n, None)
    if single:
        points3d.update(_place_on_rays(single, cameras, points, V, landmarks, points3d, kernel, scale))
    report_progress(progress, 0.92, f"{name}: deforming the neutral")
    vertices, used = deform_landmarks(V, landmarks, points3d, kernel or DEFAULT_KERNEL, scale, source=source,
                                      anchors=static_anchors)
    for part in (rigid_parts or {}).get("parts", []):
        if part.get("rigid"):
            first, count = int(part["first"]), int(part["count"])
            vertices[first:first + count] = V[first:first + count]

    R_head = Q.T
    t_head = -(Q.T @ d) / c
    head_motion = {"R": R_head.tolist(), "t": [float(v) for v in t_head],
                   "angle_deg": round(rotation_angle_deg(R_head, np.eye(3)), 6), "scale": float(1.0 / c)}
    # the fit report's keys (FORMATS.md), on the final cameras and features
    order = sorted(points3d)
    cam, pt, xy = _observations(cameras, points, order)
    report = build_report(photos, cameras, points3d, order, _Observations(cam, pt, xy), single, stages, converged,
                          iterations, time.perf_counter() - started)
    report.update(extra)
    residuals = info["residuals"]
    report.update({
        "name": name,
        "rigid_features": rigid,
        "head_motion": head_motion,
        "same_cameras": bool(same_cameras),
        "alignment": {
            "chosen_by": chosen_by,
            "features": len(shared),
            "sigma": _r(info["sigma"]),
            "threshold": _r(info["threshold"]) if info["threshold"] is not None else None,
            "rigid_rms": _r(np.sqrt(np.mean(residuals[np.isin(shared, rigid)] ** 2))),
            "moved": {n: _r(v) for n, v, keep in zip(shared, residuals, np.isin(shared, rigid)) if not keep},
        },
        "deformation": {"features": len(used), "kernel": kernel or DEFAULT_KERNEL},
    })
    report_progress(progress, 1.0, f"{name}: done")
    return ExpressionResult(name, vertices, cameras, points3d, rigid, head_motion, bool(converged), report)


def static_anchors(vertices, centres, distance=ANCHOR_DISTANCE):
    """Indices of the vertices an expression leaves where they are (module docstring, step 4).

    The vertices farther than ``distance`` times the diagonal of the ``centres``' bounding box
    from every centre, thinned to the one nearest the middle of each occupied cube of half that
    distance (the RBF's system grows with its centres; closer anchors say nothing more).

    Examples
    --------
    >>> face = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> far = np.array([[0.2, 0.2, 0.2], [5.0, 5.0, 5.0], [5.05, 5.0, 5.0]])
    >>> static_anchors(far, face).tolist()   # not the first (near the face); one of the others
    [2]
    """
    from scipy.spatial import cKDTree

    V = np.asarray(vertices, dtype=np.float64)
    C = np.asarray(centres, dtype=np.float64)
    reach = distance * float(np.linalg.norm(C.max(axis=0) - C.min(axis=0)))
    if not reach > 0:
        return np.zeros(0, dtype=np.int64)
    far = np.flatnonzero(cKDTree(C).query(V, distance_upper_bound=reach)[0] > reach)
    if len(far) == 0:
        return far
    cell = 0.5 * reach
    cube = np.floor(V[far] / cell)
    off = np.linalg.norm(V[far] / cell - (cube + 0.5), axis=1)
    _, inverse = np.unique(cube, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    order = np.lexsort((off, inverse))          # by cube, nearest its middle first
    first = order[np.r_[True, inverse[order][1:] != inverse[order][:-1]]]
    return np.sort(far[first])


def _place_on_rays(single, cameras, points, V, landmarks, points3d, kernel, scale):
    """Single-view features of a fixed-rig session: the point of their ray nearest to where the
    neutral deformed onto the session's multi-view features puts them."""
    from .rbf import DEFAULT_KERNEL, deform

    known = [n for n in points3d if n in landmarks]
    centres = V[[int(landmarks[n]) for n in known]]
    targets = np.array([points3d[n] for n in known])
    todo = sorted(n for n in single if n in landmarks)
    guess = deform(V[[int(landmarks[n]) for n in todo]], centres, targets, kernel or DEFAULT_KERNEL, scale)
    out = {}
    for n, g in zip(todo, guess):
        k = next(k for k, photo in enumerate(points.photos) if n in photo.points)
        cam = cameras[k]
        dvec = cam.ray_directions(np.asarray(points.photos[k].points[n], dtype=np.float64)[None])[0]
        C = cam.center
        out[n] = C + max(float(np.dot(g - C, dvec)), 1e-9) * dvec
    return out


def _r(value, digits=6):
    value = float(value)
    return round(value, digits) if np.isfinite(value) else None
