"""The default generic head (issue 4) beside a bumpy ellipsoid: how human is it?

Both heads go through the plausibility check of ``tests/core/test_generic_head.py``: a
similarity alignment of their 300-W 68 points onto the ICT Face Model's 68 landmark vertices,
the project's RBF (``core.rbf.deform``, default kernel) onto those landmarks, then the distance
of every face vertex to the ICT face surface (vertices 0-9408). The baseline is an ellipsoid
as big as the generic head (its half-width, depth and height above the chin), with as many
vertices, whose 68 points and face vertices are the ellipsoid points straight out (from the
head's centre) from the generic head's: what landmarks plus RBF alone make of a bumpy sphere.
Also: the MediaPipe map (median error of the features mapped to MediaPipe's canonical face,
after a similarity, in % of that face's width), against the same map with the indices shuffled;
the build time (best of 3) and the mesh's size.

Targets: the issue's median <= 3 mm after the RBF, and, since 68 landmarks and the RBF bring
even the ellipsoid close in the median, the two figures the test also holds the head to: the
90th percentile after the RBF <= 3 mm, and the median aligned only (no warp) <= 3 mm;
MediaPipe median <= 5 %.
"""
import os
import pathlib
import sys
import time

import numpy as np

NAME = "generic_head"
TITLE = "Default generic head: distance to a real face after the landmark RBF, against a bumpy ellipsoid (issue 4)"

REPO = pathlib.Path(__file__).resolve().parents[1]
SHARED = pathlib.Path(os.environ.get("FACESYNTH_SHARED_DATA", REPO.parent / "shared" / "data"))
sys.path.insert(0, str(REPO / "tests" / "core"))


def _ict():
    import json

    from core.obj import ict_to_blender, read_obj

    root = SHARED / "ict_facekit"
    if not root.is_dir():
        raise SystemExit(f"{root} is absent: the benchmark needs the ICT Face Model")
    mesh = read_obj(root / "generic_neutral_mesh.obj")
    tri = mesh.triangles()
    landmarks = json.loads((root / "vertex_indices.json").read_text())["idx_to_landmark_verts"]
    return ict_to_blender(mesh.vertices), tri[np.all(tri <= 9408, axis=1)], np.asarray(landmarks)


def _score(vertices, src, face_ids, ict):
    """Distances (mm) of the face vertices to the ICT face: aligned only, and after the RBF
    that takes the 68 points ``src`` onto ICT's landmarks."""
    from core.rbf import deform
    from head_checks import similarity, surface_distance

    ict_v, ict_tri, ict_lm = ict
    dst = ict_v[ict_lm]
    s, R, t = similarity(src, dst)
    aligned = vertices @ (s * R).T + t
    warped = deform(aligned, src @ (s * R).T + t, dst)
    before = surface_distance(aligned[face_ids], ict_v, ict_tri) * 10
    after = surface_distance(warped[face_ids], ict_v, ict_tri) * 10
    return before, after


def _ellipsoid(head_vertices, n_vertices, chin_z):
    """A UV-sphere ellipsoid about as big as the head above the chin, ~n_vertices vertices."""
    above = head_vertices[head_vertices[:, 2] > chin_z]
    core_part = above[np.abs(above[:, 0]) < np.percentile(np.abs(above[:, 0]), 97)]   # no ears
    lo, hi = core_part.min(0), core_part.max(0)
    centre, axes = (lo + hi) / 2, (hi - lo) / 2
    rings = int(np.sqrt(n_vertices / 2))
    theta = np.linspace(0, np.pi, rings + 2)[1:-1]
    phi = np.linspace(0, 2 * np.pi, 2 * rings, endpoint=False)
    T, P = np.meshgrid(theta, phi, indexing="ij")
    unit = np.column_stack([(np.sin(T) * np.cos(P)).ravel(), (np.sin(T) * np.sin(P)).ravel(),
                            np.cos(T).ravel()])
    return centre, axes, centre + unit * axes


def _radial(points, centre, axes):
    """The points of the ellipsoid straight out from ``centre`` through ``points``."""
    d = (points - centre) / axes
    return centre + d / np.linalg.norm(d, axis=1, keepdims=True) * axes


def run(quick=False):
    from core import generic_head
    from head_checks import similarity

    repeats = 1 if quick else 3
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        generic_head.build_generic_head()
        best = min(best, time.perf_counter() - start)
    mesh, landmarks = generic_head.load_generic_head()
    ibug = generic_head.load_ibug68()
    lm68 = np.array([ibug[f"ibug_{k:02d}"] for k in range(1, 69)])
    region = generic_head.face_region_faces(mesh)
    face = np.unique(np.concatenate([mesh.face_vertices[mesh.face_offsets[f]:mesh.face_offsets[f + 1]]
                                     for f in np.nonzero(region)[0]]))
    ict = _ict()
    ours_before, ours = _score(mesh.vertices, mesh.vertices[lm68], face, ict)
    centre, axes, ell = _ellipsoid(mesh.vertices, mesh.n_vertices, mesh.vertices[landmarks["menton"], 2])
    from scipy.spatial import cKDTree

    ell_face = np.unique(cKDTree(ell).query(_radial(mesh.vertices[face], centre, axes))[1])
    ell_before, ell_after = _score(ell, _radial(mesh.vertices[lm68], centre, axes), ell_face, ict)

    # The MediaPipe map, and the same map shuffled.
    from core.obj import read_obj

    canon = read_obj(SHARED / "mediapipe_face_model" / "canonical_face_model.obj").vertices
    mp = np.column_stack([canon[:, 0], -canon[:, 2], canon[:, 1]])
    feats = [f for f in generic_head.default_features() if f["mediapipe468"] is not None]
    src = mesh.vertices[[landmarks[f["name"]] for f in feats]]
    dst = mp[[f["mediapipe468"] for f in feats]]
    width = np.ptp(mp[:, 0])

    def mp_error(target):
        s, R, t = similarity(src, target)
        return np.median(np.linalg.norm(src @ (s * R).T + t - target, axis=1)) / width * 100

    shuffled = np.median([mp_error(dst[np.random.default_rng(k).permutation(len(dst))]) for k in range(5)])
    ours_mp = mp_error(dst)

    def row(name, before, after):
        return (f"| {name} | {len(after)} | {np.median(before):.2f} | {np.median(after):.2f} | "
                f"{np.percentile(after, 90):.2f} | {np.mean(after <= 3.0) * 100:.0f} % |")

    quads = np.mean(mesh.face_sizes == 4) * 100
    lines = [
        "| head | face vertices | median mm, similarity only | median mm, after RBF | 90th pct mm | within 3 mm |",
        "|---|---|---|---|---|---|",
        row("generic head (ours)", ours_before, ours),
        row("bumpy ellipsoid (baseline)", ell_before, ell_after),
        "",
        "| MediaPipe map | median error, % of face width |",
        "|---|---|",
        f"| default features ({len(feats)} mapped) | {ours_mp:.2f} |",
        f"| same indices shuffled (median of 5) | {shuffled:.2f} |",
        "",
        f"Mesh: {mesh.n_vertices} vertices, {mesh.n_faces} faces ({quads:.1f} % quads), "
        f"{len(landmarks)} features bound; build {best:.2f} s (best of {repeats}).",
        "",
        "What it shows: the issue's median alone would let a bumpy ellipsoid pass (68 landmarks and "
        "the RBF pull it close in the median); the 90th percentile and the distance before any warp "
        "tell a head from it.",
        "",
        "Targets (generic head): " + "; ".join(
            f"{label} <= {limit:g}{unit}: {'met' if value <= limit else 'MISSED'} ({value:.2f}{unit})"
            for label, value, limit, unit in [
                ("median after RBF", np.median(ours), 3.0, " mm"),
                ("90th percentile after RBF", np.percentile(ours, 90), 3.0, " mm"),
                ("median aligned only", np.median(ours_before), 3.0, " mm"),
                ("MediaPipe median", ours_mp, 5.0, " %")]) + ".",
    ]
    return "\n".join(lines)
