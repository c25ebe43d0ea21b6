"""Expression capture (issue 11, "Measured"): the head's motion factored out, beside the paper's
method given the best data.

Scenes: the ICT Face Model person of ``bench/fit.py`` (``tests/core/synthetic.py``: subject =
neutral + 3 x identity000, generic = the ICT neutral, its 99 features, 3-7 photos of 1500 x 2000
from profile to profile, every focal length unknown, 1 px click noise). The person is fitted
(``core.fitting.fit_and_deform``, as shipped), then photographed again with an expression: the
subject plus the FaceKit deltas of two or three of the shipped shapes (FaceKit: a target is the
generic neutral plus its delta at weight 1; identity and expression deltas add), the whole head
turned 4-8 degrees about a random axis through its centre and moved 1-2 cm, by new cameras drawn as
the neutral's (3-7 photos, profile to profile, 35-100 mm), 1 px noise
(``tests/core/expression_scenes.py``).

Score: (captured expression - fitted neutral), mapped to the truth's frame by the similarity of the
neutral fit alone (its multi-view features onto the true ones; nothing of the expression is
aligned, so head motion left in the capture counts as error), against (true expression - true
neutral), per vertex of the ICT face area (vertices 0-9408), median over the vertices that move more
than 1 mm and over those that do not (pooled over the scenes).

- ``FaceSynth``: ``core.expression.capture_expression`` as shipped (the session fitted from the
  fitted neutral, stable features chosen from the data, default RBF kernel).
- ``reference``: the paper's method given the best data: each session's cameras and multi-view
  features by bundle adjustment started from the truth (``bench.fit.bundle_adjust``), the session
  aligned onto the neutral (7-DoF similarity) on the truly static features (true displacement below
  0.1 mm), the neutral mesh the generic deformed onto the neutral's features, the expression that
  mesh plus a thin-plate RBF of the feature displacements.
- ``oracle``: how much of the motion sparse features can carry at all: the same two RBFs from the
  TRUE feature displacements (every feature, no noise) on the true neutral.
"""
import pathlib
import sys
import time

import numpy as np

NAME = "expression"
TITLE = "Expression capture (issue 11): head motion factored out, beside the paper's method given the best data"

#: Expressions: name -> FaceKit shapes combined (weight 1 each).
EXPRESSIONS = {
    "smile": ("mouthSmile_L", "mouthSmile_R"),
    "blink": ("eyeBlink_L", "eyeBlink_R"),
    "surprise": ("jawOpen", "browInnerUp_L"),
    "laugh": ("jawOpen", "mouthSmile_L", "mouthSmile_R"),
    "kiss_wink": ("mouthPucker", "eyeBlink_L"),
    "smirk_brow": ("mouthSmile_L", "browInnerUp_L", "eyeBlink_R"),
}
N_NEUTRAL = 3
QUICK_NEUTRAL = 1
FACE = 9409
MOVING_CM = 0.1          # 1 mm
STATIC_FEATURE_CM = 0.01  # the reference's "truly static" features: below 0.1 mm
TARGET_MOVING, TARGET_STATIC = 0.15, 0.25


def _tests():
    tests = pathlib.Path(__file__).resolve().parents[1] / "tests" / "core"
    if str(tests) not in sys.path:
        sys.path.insert(0, str(tests))
    import expression_scenes
    import synthetic

    return synthetic, expression_scenes


_SHAPES = {}


def shape_delta(name):
    """FaceKit expression delta (V, 3), Blender axes: shape - generic neutral."""
    if name not in _SHAPES:
        from core.obj import ict_to_blender, read_obj

        synthetic, _ = _tests()
        neutral = synthetic.load_ict()[0]
        _SHAPES[name] = ict_to_blender(read_obj(synthetic.ICT / f"{name}.obj").vertices) - neutral
    return _SHAPES[name]


# --------------------------------------------------------------------------- the reference

def _ba_from_truth(cameras, observations, truth, names):
    """bench.fit.bundle_adjust from the true cameras and points of the multi-view features."""
    from bench.fit import bundle_adjust

    index = {n: i for i, n in enumerate(names)}
    cam, pt, xy = [], [], []
    for k, obs in enumerate(observations):
        for n, uv in obs.items():
            if n in index:
                cam.append(k)
                pt.append(index[n])
                xy.append(uv - cameras[k].principal_point)
    R = np.array([c.R for c in cameras])
    t = np.array([c.t for c in cameras])
    f = np.array([c.focal_px for c in cameras])
    P = np.array([truth[n] for n in names])
    R, t, f, P, _ = bundle_adjust(R, t, f, P, np.array(cam), np.array(pt), np.array(xy))
    return {n: P[i] for i, n in enumerate(names)}


def _multi(observations):
    counts = {}
    for obs in observations:
        for n in obs:
            counts[n] = counts.get(n, 0) + 1
    return sorted(n for n, c in counts.items() if c >= 2)


def reference(scene, sess, generic_vertices, landmarks, kernels=("thin_plate", "exponential")):
    """The paper's method given the best data -> {kernel: (neutral mesh, expression mesh)}, the
    neutral's similarity onto the truth and the number of static features aligned on."""
    from core.rbf import deform
    from core.similarity import umeyama

    synthetic, _ = _tests()
    neutral_names = _multi(scene.observations)
    neutral = _ba_from_truth(scene.cameras, scene.observations, scene.points3d, neutral_names)
    posed = sess.true_expression @ sess.head_R.T + sess.head_t
    expr_truth = {n: posed[v] for n, v in landmarks.items()}
    expr_names = _multi(sess.observations)
    expr = _ba_from_truth(sess.cameras, sess.observations, expr_truth, expr_names)
    moved = np.linalg.norm(sess.true_displacement(), axis=1)
    shared = [n for n in expr_names if n in neutral]
    static = [n for n in shared if moved[landmarks[n]] < STATIC_FEATURE_CM]
    if len(static) < 6:
        static = [n for n in shared if moved[landmarks[n]] < MOVING_CM]
    c, Q, d = umeyama(np.array([expr[n] for n in static]), np.array([neutral[n] for n in static]))
    aligned = {n: c * Q @ expr[n] + d for n in shared}
    centres = np.array([neutral[n] for n in shared])
    gen = np.array([generic_vertices[landmarks[n]] for n in neutral_names])
    meshes = {}
    for kernel in kernels:
        neutral_mesh = deform(generic_vertices[:FACE], gen, np.array([neutral[n] for n in neutral_names]), kernel)
        # the displacement field of the features, evaluated on the neutral mesh
        expression_mesh = deform(neutral_mesh, centres, np.array([aligned[n] for n in shared]), kernel)
        meshes[kernel] = (neutral_mesh, expression_mesh)
    to_truth = synthetic.align_to_truth(neutral, scene.points3d, neutral_names)
    return meshes, to_truth, len(static)


def oracle(scene, sess, landmarks, kernel):
    """The RBF of the true feature displacements (every feature) on the true neutral."""
    from core.rbf import deform

    names = sorted(landmarks)
    idx = np.array([landmarks[n] for n in names])
    true_neutral = scene.true_vertices
    moved = deform(true_neutral[:FACE], true_neutral[idx], sess.true_expression[idx], kernel)
    return moved - true_neutral[:FACE]


# --------------------------------------------------------------------------- the run

def _errors(displacement, to_truth, truth):
    c, Q, _ = to_truth
    return np.linalg.norm(c * displacement @ Q.T - truth, axis=1)


def run(quick=False):
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        return _run(quick)


def _run(quick):
    from core.errors import InputError
    from core.expression import capture_expression
    from core.fitting import fit_and_deform

    synthetic, es = _tests()
    n_neutral = QUICK_NEUTRAL if quick else N_NEUTRAL
    expressions = list(EXPRESSIONS)[:3] if quick else list(EXPRESSIONS)
    neutral_v, _, triangles, _ = synthetic.load_ict()
    head = triangles[np.all(triangles < 11248, axis=1)]
    rows = {e: {"ours": [], "ref": [], "ref_exp": [], "oracle_exp": [], "oracle_tps": [], "moving": [], "motion": []}
            for e in expressions}
    rigid_stats, lost, seconds, ref_seconds, angles = [], [], [], [], []
    for i in range(n_neutral):
        scene = synthetic.ict_scene(3000 + i)
        landmarks = scene.landmarks
        fit, fitted = fit_and_deform(scene.points_file(), (scene.generic_vertices, scene.triangles), landmarks)
        names = _multi(scene.observations)
        to_truth = synthetic.align_to_truth(fit.points3d, scene.points3d, names)
        for j, expression in enumerate(expressions):
            seed = 4000 + 100 * i + j
            rng = np.random.default_rng(seed)
            true_expr = scene.true_vertices + sum(shape_delta(s) for s in EXPRESSIONS[expression])
            sess = es.session(scene, true_expr, seed=seed, angle_deg=rng.uniform(4.0, 8.0),
                              shift=rng.uniform(1.0, 2.0), n_photos=int(rng.integers(3, 8)), noise_px=1.0,
                              size_cm=30.0, max_yaw=90.0, head_triangles=head)
            angles.append(float(np.degrees(np.arccos(np.clip((np.trace(sess.head_R) - 1) / 2, -1, 1)))))
            truth = sess.true_displacement()[:FACE]
            moving = np.linalg.norm(truth, axis=1) > MOVING_CM
            started = time.perf_counter()
            try:
                out = capture_expression(sess.points_file(), fit.cameras, fit.points3d, fitted, triangles, landmarks,
                                         name=expression, neutral_single_view=fit.single_view)
            except InputError as error:
                lost.append(f"{expression} (neutral {i}): {error}")
                continue
            seconds.append(time.perf_counter() - started)
            ours = _errors((out.vertices - fitted)[:FACE], to_truth, truth)
            started = time.perf_counter()
            meshes, ref_to_truth, _ = reference(scene, sess, scene.generic_vertices, landmarks)
            ref_seconds.append(time.perf_counter() - started)
            ref = _errors(meshes["thin_plate"][1] - meshes["thin_plate"][0], ref_to_truth, truth)
            row = rows[expression]
            row["ours"].append(ours)
            row["ref"].append(ref)
            row["ref_exp"].append(_errors(meshes["exponential"][1] - meshes["exponential"][0], ref_to_truth, truth))
            row["oracle_exp"].append(np.linalg.norm(oracle(scene, sess, landmarks, "exponential") - truth, axis=1))
            row["oracle_tps"].append(np.linalg.norm(oracle(scene, sess, landmarks, "thin_plate") - truth, axis=1))
            row["moving"].append(moving)
            row["motion"].append(np.linalg.norm(truth, axis=1))
            seen = set(out.report["alignment"]["moved"]) | set(out.rigid_features)
            moved_features = {n for n in seen if np.linalg.norm(sess.true_displacement()[landmarks[n]]) > MOVING_CM}
            rigid = set(out.rigid_features)
            rigid_stats.append((len(rigid), len(rigid & moved_features), len(seen - rigid - moved_features),
                                len(seen - moved_features)))
            print(f"[bench expression] neutral {i + 1}/{n_neutral}, {expression}: {len(sess.cameras)} photos, "
                  f"{len(rigid)} rigid, moving {np.median(ours[moving]) * 10:.3f} mm vs reference "
                  f"{np.median(ref[moving]) * 10:.3f} mm", file=sys.stderr)
    return _table(rows, rigid_stats, lost, seconds, ref_seconds, angles, n_neutral, expressions)


def _pooled(row, key, moving):
    values = [e[m if moving else ~m] for e, m in zip(row[key], row["moving"])]
    values = [v for v in values if len(v)]
    return 10.0 * float(np.median(np.concatenate(values))) if values else float("nan")


def _table(rows, rigid_stats, lost, seconds, ref_seconds, angles, n_neutral, expressions):
    lines_rows = []
    total = {k: [] for k in ("ours", "ref", "ref_exp", "oracle_exp", "oracle_tps", "moving", "motion")}
    for expression in expressions:
        row = rows[expression]
        if not row["ours"]:
            continue
        for k in total:
            total[k].extend(row[k])
        n_moving = int(np.median([m.sum() for m in row["moving"]]))
        motion = 10.0 * float(np.median(np.concatenate([mo[m] for mo, m in zip(row["motion"], row["moving"])])))
        lines_rows.append(
            f"| {expression} ({' + '.join(EXPRESSIONS[expression])}) | {n_moving} | {motion:.2f} | "
            f"{_pooled(row, 'ours', True):.3f} | {_pooled(row, 'ref', True):.3f} | "
            f"{_pooled(row, 'ours', False):.3f} | {_pooled(row, 'ref', False):.3f} | "
            f"{_pooled(row, 'ref_exp', True):.3f} / {_pooled(row, 'ref_exp', False):.3f} | "
            f"{_pooled(row, 'oracle_exp', True):.3f} | {_pooled(row, 'oracle_tps', True):.3f} |")
    ours_m, ref_m = _pooled(total, "ours", True), _pooled(total, "ref", True)
    ours_s, ref_s = _pooled(total, "ours", False), _pooled(total, "ref", False)
    ref_exp_m, ref_exp_s = _pooled(total, "ref_exp", True), _pooled(total, "ref_exp", False)
    motion_all = 10.0 * float(np.median(np.concatenate([mo[m] for mo, m in zip(total["motion"], total["moving"])])))
    oracle_exp, oracle_tps = _pooled(total, "oracle_exp", True), _pooled(total, "oracle_tps", True)
    n_rigid = np.array(rigid_stats) if rigid_stats else np.zeros((1, 4))
    met_m = ours_m <= (1.0 + TARGET_MOVING) * ref_m
    met_s = ours_s <= (1.0 + TARGET_STATIC) * ref_s
    captures = len(seconds)
    lines = [
        f"{n_neutral} neutral ICT scenes (seeds 3000-{2999 + n_neutral}) x {len(expressions)} expressions: "
        f"{captures} captures ({len(lost)} refused), head turned {min(angles):.1f}-{max(angles):.1f} degrees and "
        "moved 1-2 cm between the sessions, new cameras (3-7 photos), 1 px noise, every focal length unknown. "
        "Errors in mm over the ICT face area, pooled over the scenes; \"moving\": the vertices the expression "
        "moves more than 1 mm.",
        "",
        "| expression (FaceKit shapes) | moving vertices | their median motion (mm) | FaceSynth, moving | "
        "reference, moving | FaceSynth, static | reference, static | reference with FaceSynth's exponential RBF, "
        "moving / static | oracle RBF (exponential), moving | oracle RBF (thin plate), moving |",
        "|---|---|---|---|---|---|---|---|---|---|",
        *lines_rows,
        f"| **all** | | {motion_all:.2f} | **{ours_m:.3f}** | **{ref_m:.3f}** | **{ours_s:.3f}** | **{ref_s:.3f}** | "
        f"{ref_exp_m:.3f} / {ref_exp_s:.3f} | {oracle_exp:.3f} | {oracle_tps:.3f} |",
        "",
        "The oracle columns are what 99 sparse features can carry at all: the RBF of the true feature "
        f"displacements, noise-free, leaves a median {oracle_exp:.3f} mm (exponential) / {oracle_tps:.3f} mm (thin "
        f"plate) of a {motion_all:.2f} mm median motion on the moving vertices: that part of the motion lies between "
        "the features, and no capture from them recovers it.",
        "",
        f"Rigid set chosen from the data: median {np.median(n_rigid[:, 0]):.0f} features; moving features (> 1 mm) "
        f"taken as rigid: {int(n_rigid[:, 1].sum())} in all {captures} captures; static features left out: "
        f"median {np.median(n_rigid[:, 2]):.0f} of {np.median(n_rigid[:, 3]):.0f}. "
        f"Time per capture: median {np.median(seconds):.2f} s (FaceSynth, the session's whole fit included) vs "
        f"{np.median(ref_seconds):.2f} s (reference: scipy BA of both sessions from the truth), BLAS on 1 thread.",
        "",
        "| target | met | measured |",
        "|---|---|---|",
        f"| moving vertices: within 15 % of the reference | {'yes' if met_m else '**no**'} | "
        f"{ours_m:.3f} vs {ref_m:.3f} mm ({100.0 * (ours_m / ref_m - 1.0):+.1f} %) |",
        f"| static vertices: within 25 % of the reference | {'yes' if met_s else '**no**'} | "
        f"{ours_s:.3f} vs {ref_s:.3f} mm ({100.0 * (ours_s / ref_s - 1.0):+.1f} %) |",
        "",
        "The reference with FaceSynth's own (exponential) RBF instead of the thin plate, to separate the kernel "
        f"from the rest: moving {ours_m:.3f} vs {ref_exp_m:.3f} mm ({100.0 * (ours_m / ref_exp_m - 1.0):+.1f} %), "
        f"static {ours_s:.3f} vs {ref_exp_s:.3f} mm ({100.0 * (ours_s / ref_exp_s - 1.0):+.1f} %): the rest is the "
        "price of unknown cameras and a rigid set chosen from the data instead of the truth.",
    ]
    if lost:
        lines += ["", "Refused: " + "; ".join(lost)]
    return "\n".join(lines) + "\n"
