"""The fit's warm start (issue 14): a refit after one point is dragged, beside the cold fit.

While the artist drags a point, the cameras, the 3D features and the head's shape follow at
interactive rate: ``core.fitting.fit_and_deform(points, mesh, landmarks, start=previous)``.
On FaceSynth's default generic head (``core/data/generic_head.obj``, 14,352 vertices, 101
features), photographed as a slightly different person (``tests/core/synthetic.py``,
``default_head_scene``: 5 photos of 1500 x 2000 pixels, yaw up to 75 degrees, 35-100 mm, focal
lengths unknown to the fit, 1 px noise), each scene is fitted cold once, then one point at a time
(a random photo's random point) is moved by 2-10 px in a random direction, ``MOVES`` times in a
row. After each move, on the same points:

- ``warm``: ``fit_and_deform(..., start=)`` the previous warm result (the first move starts from
  the cold fit, so its time includes building the kept RBF systems);
- ``cold``: ``fit_and_deform`` without a start (pose search, five-step stages, refinement): the
  baseline, and the truth the warm result must land on.

Agreement: the largest distance between the two results' 3D features and between their deformed
vertices (as a fraction of the head's size), and the difference of their reprojection rms over
every click (computed from the returned cameras with ``core.camera``). BLAS runs on one thread
(threadpoolctl) for both, in this process: what the add-on's modal operator would do.
"""
import copy
import os
import pathlib
import sys
import time

import numpy as np

NAME = "warm_refit"
TITLE = "Warm refit after a dragged point (issue 14): fit_and_deform(start=) vs a cold fit"

N_SCENES = 20
QUICK_SCENES = 3
MOVES = 5
QUICK_MOVES = 2
PHOTOS = 5
TARGET_MS = 50.0
TARGET_RATIO = 0.2
TARGET_AGREE = 1e-4
TARGET_RMS_PX = 1e-3


def _synthetic():
    tests = pathlib.Path(__file__).resolve().parents[1] / "tests" / "core"
    if str(tests) not in sys.path:
        sys.path.insert(0, str(tests))
    import synthetic

    return synthetic


def _rms(result, points):
    err = [cam.project(np.array([result.points3d[n]]))[0] - np.asarray(uv)
           for cam, photo in zip(result.cameras, points.photos) for n, uv in photo.points.items()]
    return float(np.sqrt(np.mean(np.sum(np.square(err), axis=1))))


def _move(pj, rng):
    pj = copy.deepcopy(pj)
    photo = pj["photos"][int(rng.integers(len(pj["photos"])))]
    name = sorted(photo["points"])[int(rng.integers(len(photo["points"])))]
    pixels = rng.uniform(2.0, 10.0)
    angle = rng.uniform(0.0, 2.0 * np.pi)
    u, v = photo["points"][name]
    photo["points"][name] = [u + pixels * np.cos(angle), v + pixels * np.sin(angle)]
    return pj


def run(quick=False):
    from threadpoolctl import threadpool_limits

    from core.errors import InputError
    from core.fitting import fit_and_deform
    from core.formats import parse_points

    synthetic = _synthetic()
    load_before = os.getloadavg()[0]
    n_scenes = QUICK_SCENES if quick else N_SCENES
    moves = QUICK_MOVES if quick else MOVES
    warm_ms, cold_ms, first_ms, ratio = [], [], [], []
    agree_pts, agree_verts, agree_rms = [], [], []
    fallbacks, refused, features, single, vertices = 0, 0, [], [], 0
    with threadpool_limits(limits=1):
        for i in range(n_scenes):
            seed = 2000 + i
            scene = synthetic.default_head_scene(seed=seed, n_photos=PHOTOS, noise_px=1.0)
            mesh = (scene.generic_vertices, scene.triangles)
            vertices = len(scene.generic_vertices)
            size = float(np.ptp(scene.generic_vertices, axis=0).max())
            pj = scene.points_json()
            try:
                previous, _ = fit_and_deform(parse_points(pj), mesh, scene.landmarks)
            except InputError:
                refused += 1
                continue
            features.append(len(previous.points3d))
            single.append(len(previous.single_view))
            rng = np.random.default_rng(seed)
            for move in range(moves):
                pj = _move(pj, rng)
                points = parse_points(pj)
                started = time.perf_counter()
                warm, warm_v = fit_and_deform(points, mesh, scene.landmarks, start=previous)
                tw = time.perf_counter() - started
                started = time.perf_counter()
                cold, cold_v = fit_and_deform(points, mesh, scene.landmarks)
                tc = time.perf_counter() - started
                (first_ms if move == 0 else warm_ms).append(1e3 * tw)
                cold_ms.append(1e3 * tc)
                ratio.append(tw / tc)
                fallbacks += int(not warm.report["warm_start"]["used"])
                agree_pts.append(max(np.linalg.norm(warm.points3d[n] - cold.points3d[n]) for n in cold.points3d) / size)
                agree_verts.append(float(np.linalg.norm(warm_v - cold_v, axis=1).max()) / size)
                agree_rms.append(abs(_rms(warm, points) - _rms(cold, points)))
                previous = warm
            print(f"[bench warm_refit] scene {i + 1}/{n_scenes}", file=sys.stderr)
    every_warm = np.array(first_ms + warm_ms)
    cold = np.array(cold_ms)

    def pct(values, q):
        return float(np.percentile(values, q)) if len(values) else float("nan")

    rows = [
        f"| warm (`start=` previous), later moves | {pct(warm_ms, 50):.1f} | {pct(warm_ms, 95):.1f} | {len(warm_ms)} |",
        f"| warm, first move after a cold fit (builds the kept RBF rows) | {pct(first_ms, 50):.1f} | "
        f"{pct(first_ms, 95):.1f} | {len(first_ms)} |",
        f"| warm, every move | {pct(every_warm, 50):.1f} | {pct(every_warm, 95):.1f} | {len(every_warm)} |",
        f"| cold `fit_and_deform` (baseline) | {pct(cold, 50):.1f} | {pct(cold, 95):.1f} | {len(cold)} |",
    ]
    worst_pts, worst_verts, worst_rms = max(agree_pts), max(agree_verts), max(agree_rms)
    targets = [
        (f"warm median at most {TARGET_MS:.0f} ms", pct(every_warm, 50) <= TARGET_MS,
         f"{pct(every_warm, 50):.1f} ms"),
        (f"warm at most {TARGET_RATIO:g} of the cold fit's time (median of per-move ratios)",
         pct(ratio, 50) <= TARGET_RATIO, f"{pct(ratio, 50):.3f} (95th percentile {pct(ratio, 95):.3f})"),
        (f"3D features within {TARGET_AGREE:g} of the head's size of the cold fit's (worst move)",
         worst_pts <= TARGET_AGREE, f"{worst_pts:.1e}"),
        (f"deformed vertices within {TARGET_AGREE:g} of the head's size (worst move)", worst_verts <= TARGET_AGREE,
         f"{worst_verts:.1e}"),
        (f"reprojection rms within {TARGET_RMS_PX:g} px (worst move)", worst_rms <= TARGET_RMS_PX,
         f"{worst_rms:.1e} px"),
        ("no fallback to a cold fit", fallbacks == 0, f"{fallbacks} of {len(ratio)}"),
    ]
    lines = [
        f"{n_scenes - refused} scenes of the default head ({vertices} vertices; seeds 2000-{1999 + n_scenes}"
        + (f", {refused} refused by the cold fit" if refused else "") + f"), {PHOTOS} photos each, "
        f"{min(features)}-{max(features)} fitted features ({min(single)}-{max(single)} seen in one photo only), "
        f"{moves} moves of 2-10 px per scene, each refit warm from the previous one and cold on the same points; "
        "one BLAS thread; times in ms per refit (`fit_and_deform`: cameras, features and the deformed mesh). "
        f"The machine is shared: load average {load_before:.1f} before the run, {os.getloadavg()[0]:.1f} after "
        f"(on {os.cpu_count()} cores); both columns ran under the same load, interleaved.",
        "",
        "| refit | median (ms) | 95th percentile (ms) | refits |",
        "|---|---|---|---|",
        *rows,
        "",
        "| target (issue 14) | met | measured |",
        "|---|---|---|",
        *[f"| {name} | {'yes' if ok else '**no**'} | {value} |" for name, ok, value in targets],
    ]
    return "\n".join(lines) + "\n"
