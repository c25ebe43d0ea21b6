"""The default feature set (core/data/features.json) and its bindings on the generic head."""
import json
import subprocess
import sys

import numpy as np
import pytest

from core import generic_head
from core.formats import parse_features, read_landmarks
from core.generic_head import default_features, load_generic_head, load_ibug68

from head_checks import similarity


@pytest.fixture(scope="module")
def features():
    return default_features()


@pytest.fixture(scope="module")
def head():
    return load_generic_head()


def test_file_is_valid_features_json(features, repo_root):
    raw = json.loads((repo_root / "core" / "data" / "features.json").read_text(encoding="utf-8"))
    assert set(raw) == {"features"}
    for entry in raw["features"]:
        assert set(entry) <= {"name", "description", "side", "initial", "ibug68", "mediapipe468", "curve",
                              "curve_order"}
    assert parse_features(raw) == features
    assert 90 <= len(features) <= 110
    assert all(f["description"] and len(f["description"]) > 15 for f in features)
    assert {f["side"] for f in features} == {"left", "right", "centre"}


def test_left_and_right_are_the_persons_own(features, head):
    mesh, lm = head
    x = mesh.vertices[:, 0]
    for f in features:
        if f["side"] == "left":
            assert x[lm[f["name"]]] > 0.2, f["name"]
            assert "person's left" in f["description"]
        elif f["side"] == "right":
            assert x[lm[f["name"]]] < -0.2, f["name"]
        else:
            assert abs(x[lm[f["name"]]]) < 0.3, f["name"]


def test_every_feature_is_bound(features, head):
    mesh, lm = head
    assert list(lm) == [f["name"] for f in features]
    assert len(set(lm.values())) == len(lm), "two features on one vertex"
    assert read_landmarks(generic_head.GENERIC_HEAD_LANDMARKS, n_vertices=mesh.n_vertices) == lm


def _unoccluded(mesh, points, view):
    """For a camera far away in direction ``view``: True where the ray from the camera to the
    point meets no triangle before it (Moller-Trumbore against every triangle)."""
    tri = mesh.vertices[mesh.triangles()]
    a, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    d = -np.asarray(view, dtype=float)                   # from the camera toward the head
    out = []
    for p in points:
        origin = p - d * 100.0
        h = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, h)
        ok = np.abs(det) > 1e-12
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        s = origin - a
        u = inv * np.einsum("ij,ij->i", s, h)
        q = np.cross(s, e1)
        v = inv * (q @ d)
        t = inv * np.einsum("ij,ij->i", e2, q)
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0) & (t < 100.0 - 0.05)
        out.append(not hit.any())
    return np.array(out)


def test_initial_subset_can_place_a_profile_camera(features, head):
    """At least 6 initial features, not all in one plane, are visible in each full profile."""
    mesh, lm = head
    initial = [f["name"] for f in features if f["initial"]]
    assert 10 <= len(initial) <= 16
    normals = generic_head.vertex_normals(mesh.vertices, mesh.triangles())
    for side in (1.0, -1.0):                  # a camera far away on the left, then the right
        view = np.array([side, 0.0, 0.0])
        p = mesh.vertices[[lm[n] for n in initial]]
        visible = _unoccluded(mesh, p, view) & (normals[[lm[n] for n in initial]] @ view > -0.3)
        seen = [n for n, ok in zip(initial, visible) if ok]
        assert len(seen) >= 6, (side, seen)
        assert not any(n.endswith("_r" if side > 0 else "_l") for n in seen), "the far side is hidden"
        q = p[visible]
        spread = np.linalg.svd(q - q.mean(0), compute_uv=False)
        assert spread[2] > 1.0, "not all in one plane (cm)"


def test_ibug68_equivalents(features, head):
    mesh, lm = head
    ibug = load_ibug68()
    used = [f["ibug68"] for f in features if f["ibug68"] is not None]
    assert len(used) == len(set(used)) == 51
    assert min(used) == 18 and max(used) == 68, "the jaw line 1-17 slides with the view: no equivalent"
    for f in features:
        if f["ibug68"] is not None:
            d = np.linalg.norm(mesh.vertices[lm[f["name"]]] - mesh.vertices[ibug[f"ibug_{f['ibug68']:02d}"]])
            assert d < 0.35, (f["name"], d)


def test_curves_run_along_the_outlines(features, head):
    mesh, lm = head
    curves = {}
    for f in features:
        if f["curve"]:
            curves.setdefault(f["curve"], []).append((f["curve_order"], f["name"]))
    assert {"eye_l_upper_lid", "eye_r_lower_lid", "brow_l", "lip_upper_outer", "lip_lower_inner"} <= set(curves)
    for name, points in curves.items():
        order = [n for _, n in sorted(points)]
        p = mesh.vertices[[lm[n] for n in order]]
        step = np.linalg.norm(np.diff(p, axis=0), axis=1)
        jump = np.linalg.norm(p[-1] - p[0])
        assert step.max() < 2.5, (name, order)
        assert jump > step.max(), f"{name} is ordered along the outline"


def test_mediapipe_map_matches_the_canonical_face(features, head, shared_data):
    """Aligned by a similarity to the mapped vertices of MediaPipe's canonical face, the
    head's features sit within 5 % of the face's width of them (median)."""
    from core.obj import read_obj

    canon = read_obj(shared_data("mediapipe_face_model") / "canonical_face_model.obj")
    assert canon.n_vertices == 468
    v = canon.vertices
    mp_xyz = np.column_stack([v[:, 0], -v[:, 2], v[:, 1]])         # Y up, +Z front -> Blender
    mesh, lm = head
    mapped = [f for f in features if f["mediapipe468"] is not None]
    assert len(mapped) >= 60
    src = mesh.vertices[[lm[f["name"]] for f in mapped]]
    dst = mp_xyz[[f["mediapipe468"] for f in mapped]]
    s, R, t = similarity(src, dst)
    err = np.linalg.norm(src @ (s * R).T + t - dst, axis=1)
    width = np.ptp(mp_xyz[:, 0])
    # measured 2.81 % of the face width (issue 4's target was 5 %); 1.5x that
    assert np.median(err) <= 0.042 * width, f"median {np.median(err) / width:.3f} of the face width"
    # Sides agree too: the person's left is +x in the canonical face.
    for f in mapped:
        if f["side"] != "centre":
            assert np.sign(mp_xyz[f["mediapipe468"], 0]) == (1 if f["side"] == "left" else -1), f["name"]
    # Left and right equivalents are mirror images on the canonical face (x -> -x).
    by_name = {f["name"]: f["mediapipe468"] for f in mapped}
    pairs = [(n, n[:-2] + "_l") for n in by_name if n.endswith("_r") and n[:-2] + "_l" in by_name]
    assert len(pairs) >= 30
    for right, left in pairs:
        mirrored = mp_xyz[by_name[right]] * np.array([-1.0, 1.0, 1.0])
        assert np.linalg.norm(mirrored - mp_xyz[by_name[left]]) < 1e-3, (right, left)
    # And a wrong map would fail: shuffling the indices pushes the median well past 5 %.
    rng = np.random.default_rng(0)
    shuffled = dst[rng.permutation(len(dst))]
    s, R, t = similarity(src, shuffled)
    assert np.median(np.linalg.norm(src @ (s * R).T + t - shuffled, axis=1)) > 0.05 * width


def test_command_prints_the_default_set(repo_root, features):
    out = subprocess.run([sys.executable, "-m", "core", "features"], cwd=repo_root, capture_output=True,
                         text=True, check=True)
    assert parse_features(json.loads(out.stdout)) == features
    names = subprocess.run([sys.executable, "-m", "core", "features", "--names"], cwd=repo_root,
                           capture_output=True, text=True, check=True).stdout.split()
    assert names == [f["name"] for f in features]


def test_initial_features_alone_place_profile_cameras(features, head):
    """The fit's first stage works from the initial subset only: with clicks (the visible
    initial features' projections plus 0.5 px noise) on a front, two three-quarter and two full
    profile photos, every camera is found within 1 degree of the truth."""
    from core.camera import Camera, look_at, rotation_angle_deg
    from core.fitting import fit
    from core.formats import parse_points

    mesh, lm = head
    initial = [f["name"] for f in features if f["initial"]]
    p = mesh.vertices[[lm[n] for n in initial]]
    normals = generic_head.vertex_normals(mesh.vertices, mesh.triangles())[[lm[n] for n in initial]]
    rng = np.random.default_rng(7)
    photos, truth = [], []
    for k, azimuth in enumerate([0.0, 40.0, -40.0, 90.0, -90.0]):
        a = np.radians(azimuth)
        centre = np.array([70 * np.sin(a), -70 * np.cos(a), 0.0])
        R, t = look_at(centre, np.array([0.0, 0.0, -2.0]))
        camera = Camera(R, t, 3000.0, np.array([600.0, 800.0]), 1200, 1600)
        view = centre / np.linalg.norm(centre)
        seen = _unoccluded(mesh, p, view) & (normals @ view > -0.3)
        uv = camera.project(p) + rng.normal(0, 0.5, p.shape[:1] + (2,))
        photos.append({"image": f"photo{k}.png", "width": 1200, "height": 1600, "focal_px": 3000.0,
                       "points": {n: [float(x), float(y)] for n, (x, y), ok in zip(initial, uv, seen) if ok}})
        truth.append(R)
    points = parse_points({"photos": photos, "initial": initial})
    generic = {n: mesh.vertices[lm[n]] for n in initial}
    result = fit(points, generic)
    found = [c.R for c in result.cameras]
    for k in range(1, len(truth)):
        error = rotation_angle_deg(found[k] @ found[0].T, truth[k] @ truth[0].T)
        # measured: 0.134, 0.176, 0.135, 0.191 degrees (0.5 px noise); 1.5x the worst
        assert error < 0.29, (photos[k]["image"], error)
