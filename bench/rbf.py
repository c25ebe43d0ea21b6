"""The RBF deformation step (issue 3) beside ``scipy.interpolate.RBFInterpolator``.

Speed and agreement: 99 centres on the ICT Face Model's neutral head (its 68 landmark
vertices plus 31 more face-area vertices chosen by farthest-point sampling from them), and
100,000 evaluation points (the vertices of the neutral, jawOpen, mouthSmile_L and eyeBlink_L
meshes, the first 100k of them). Displacements at the centres: three seeded random smooth
fields (a random affine part plus a few random low-frequency sinusoids, about 1 cm) and the
ICT identity mode 0 (times 3). Each system fits and evaluates the same problem; ``ours`` is
``core.rbf.RBFWarp`` with the ``thin_plate`` kernel, the baseline
``RBFInterpolator(kernel="thin_plate_spline", degree=1)``; the time is the best of 5 runs of
fit + evaluate, the two run alternately. Agreement is max |difference| / max |displacement|.
Targets: agreement <= 1e-9, ours at least as fast.

Accuracy (why the default scale): the neutral head deformed by those 99 features toward three
real ICT shapes (neutral + 3 x identity mode 0, jawOpen, mouthSmile_L), scored by the median
and 95th-percentile distance to the true shape over the face area (vertices 0-9408), for every
kernel and several exponential scales (as fractions of the features' bounding-box diagonal).
"""
import json
import os
import pathlib
import time

import numpy as np

NAME = "rbf"
TITLE = "RBF deformation: speed and agreement with scipy's RBFInterpolator, accuracy by kernel (issue 3)"

REPO = pathlib.Path(__file__).resolve().parents[1]
SHARED = pathlib.Path(os.environ.get("FACESYNTH_SHARED_DATA", REPO.parent / "shared" / "data"))
FACE = slice(0, 9409)


def _ict():
    from core.obj import read_obj

    root = SHARED / "ict_facekit"
    if not root.is_dir():
        raise SystemExit(f"{root} is absent: the benchmark needs the ICT Face Model meshes")
    meshes = {name: read_obj(root / f"{name}.obj").vertices
              for name in ("generic_neutral_mesh", "identity000", "jawOpen", "mouthSmile_L", "eyeBlink_L")}
    landmarks = json.loads((root / "vertex_indices.json").read_text())["idx_to_landmark_verts"]
    return meshes, [int(i) for i in landmarks]


def feature_vertices(neutral, landmarks, extra=31):
    """The 68 landmarks plus ``extra`` face-area vertices, each the farthest from those chosen."""
    face = neutral[FACE]
    chosen = list(landmarks)
    d = np.min(np.linalg.norm(face[:, None, :] - neutral[chosen][None, :, :], axis=2), axis=1)
    for _ in range(extra):
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.minimum(d, np.linalg.norm(face - face[i], axis=1))
    return chosen


def smooth_field(points, centre, size, seed):
    """A random smooth displacement field (N, 3), about 1 unit (cm) in size."""
    rng = np.random.default_rng(seed)
    p = (points - centre) / size
    out = p @ (rng.normal(size=(3, 3)) * 0.3).T + rng.normal(size=3) * 0.2
    for _ in range(4):
        k = rng.normal(size=3) * 2.5
        out += np.outer(np.sin(p @ k + rng.uniform(0, 2 * np.pi)), rng.normal(size=3) * 0.4)
    return out


def _best(function, repeats):
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        best = min(best, time.perf_counter() - start)
    return best


#: BLAS threads on both sides of the speed comparison (threadpoolctl).
BLAS_THREADS = 1


def run(quick=False):
    from scipy.interpolate import RBFInterpolator
    from threadpoolctl import threadpool_limits

    from core.rbf import KERNELS, RBFWarp, default_scale

    meshes, landmarks = _ict()
    neutral = meshes["generic_neutral_mesh"]
    chosen = feature_vertices(neutral, landmarks)
    centres = neutral[chosen]
    n_points = 20_000 if quick else 100_000
    points = np.vstack([neutral, meshes["jawOpen"], meshes["mouthSmile_L"], meshes["eyeBlink_L"]])[:n_points]
    repeats = 2 if quick else 5
    size = float(np.linalg.norm(centres.max(axis=0) - centres.min(axis=0)))
    centre = centres.mean(axis=0)

    fields = [(f"smooth random field, seed {s}", smooth_field(centres, centre, size, s)) for s in (1, 2, 3)]
    fields.append(("ICT identity mode 0 x 3", 3.0 * (meshes["identity000"] - neutral)[chosen]))

    lines = [f"{len(centres)} centres ({len(landmarks)} ICT landmarks + {len(centres) - len(landmarks)} "
             f"farthest-point face vertices), {len(points):,} evaluation points, best of {repeats} "
             "(fit + evaluate, the two alternating, so that both see the same load on this shared "
             f"machine; single-run times vary by 2x here), BLAS pinned to {BLAS_THREADS} thread(s) on both sides "
             "(threadpoolctl); the last column adds FaceSynth's own evaluation threads (`workers`), each on "
             "that one BLAS thread.", "",
             "| displacements | ours thin_plate (s) | RBFInterpolator thin_plate_spline (s) | speed-up | "
             f"max abs diff / max abs displacement | ours exponential, default scale (s) | "
             f"ours thin_plate, {os.cpu_count()} threads (s) |",
             "|---|---|---|---|---|---|---|"]
    worst_agreement, worst_ratio = 0.0, np.inf
    limits = threadpool_limits(limits=BLAS_THREADS, user_api="blas")
    for label, u in fields:
        ours_time = base_time = np.inf
        for _ in range(repeats):
            ours_time = min(ours_time, _best(lambda: RBFWarp().fit(centres, u, kernel="thin_plate")
                                              .displacement(points), 1))
            base_time = min(base_time, _best(lambda: RBFInterpolator(centres, u, kernel="thin_plate_spline",
                                                                      degree=1)(points), 1))
        ours = RBFWarp().fit(centres, u, kernel="thin_plate").displacement(points)
        base = RBFInterpolator(centres, u, kernel="thin_plate_spline", degree=1)(points)
        agreement = float(np.abs(ours - base).max() / np.abs(base).max())
        exp_time = _best(lambda: RBFWarp().fit(centres, u).displacement(points), repeats)
        threaded = _best(lambda: RBFWarp().fit(centres, u, kernel="thin_plate").displacement(
            points, workers=os.cpu_count()), repeats)
        worst_agreement = max(worst_agreement, agreement)
        worst_ratio = min(worst_ratio, base_time / ours_time)
        lines.append(f"| {label} | {ours_time:.3f} | {base_time:.3f} | {base_time / ours_time:.2f}x | "
                     f"{agreement:.1e} | {exp_time:.3f} | {threaded:.3f} |")
    limits.restore_original_limits()
    lines += ["", f"Targets: agreement <= 1e-9: **{'met' if worst_agreement <= 1e-9 else 'MISSED'}** "
              f"(worst {worst_agreement:.1e}); ours at least as fast: "
              f"**{'met' if worst_ratio >= 1.0 else 'MISSED'}** (smallest speed-up {worst_ratio:.2f}x).", ""]

    # Accuracy by kernel: predict real shapes from their 99 feature displacements.
    subjects = {"neutral + 3 x identity 0": neutral + 3.0 * (meshes["identity000"] - neutral),
                "jawOpen": meshes["jawOpen"], "mouthSmile_L": meshes["mouthSmile_L"]}
    configs = [("undeformed generic", None, None)]
    configs += [(f"exponential, s = {f:g} x diagonal{' (default)' if f == 0.5 else ''}", "exponential", f * size)
                for f in (0.05, 0.1, 0.25, 0.5, 1.0, 2.0)]
    configs += [(f"{k} (scale-free)", k, None) for k in ("linear", "thin_plate", "cubic")]
    configs += [(f"{k}, default s = {default_scale(centres, k):.2f}", k, None)
                for k in ("gaussian", "multiquadric", "inverse_multiquadric")]
    configs.append(("RBFInterpolator thin_plate_spline (baseline)", "scipy", None))
    assert set(k for _, k, _ in configs if k not in (None, "scipy")) == set(KERNELS)
    lines += [f"Accuracy over the face area (vertices 0-9408, ICT units = cm; the features' bounding-box "
              f"diagonal is {size:.1f} cm, so the default exponential scale is {default_scale(centres):.1f} cm): "
              "median / 95th percentile distance to the true shape, in mm.", "",
              "| kernel | " + " | ".join(subjects) + " |", "|---|" + "---|" * len(subjects)]
    for label, kernel, scale in configs:
        cells = []
        for subject in subjects.values():
            u = subject[chosen] - centres
            if kernel is None:
                out = neutral[FACE]
            elif kernel == "scipy":
                out = neutral[FACE] + RBFInterpolator(centres, u, kernel="thin_plate_spline", degree=1)(neutral[FACE])
            else:
                out = RBFWarp().fit(centres, u, kernel=kernel, scale=scale)(neutral[FACE])
            e = 10.0 * np.linalg.norm(out - subject[FACE], axis=1)
            cells.append(f"{np.median(e):.2f} / {np.percentile(e, 95):.2f}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", "The exponential kernel's accuracy saturates from about half the diagonal on (its wide "
              "limit is the biharmonic `linear` spline), and narrow scales leave bumps around each feature: "
              "hence the default s = 0.5 x the features' bounding-box diagonal. Gaussians and multiquadrics "
              "become ill-conditioned when wide, so their defaults are narrower (`core.rbf.SCALE_FACTORS`)."]
    return "\n".join(lines)
