"""The learned placement of the default features on MediaPipe's face mesh (issue 13), without the
detector: its landmarks on rendered photos of a subject it was NOT learned on are stored in
``tests/core/data/mediapipe_renders.json`` (tests/core/data/README.md says how they were made).

Independent truth: the renderer's own cameras and feature positions (scripts/detect_renders.py).
The code under test: ``core.detect.detected_points`` / ``point_confidence`` with
``core/data/mediapipe_mapping.json``, and the fit (``core.fitting.fit``, weighted by the points'
confidence) of the default head. Tolerances are ~1.5x what was measured, stated at each.
"""
import json
import pathlib

import numpy as np
import pytest

from core import detect
from core.camera import rotation_angle_deg
from core.formats import parse_points
from core.generic_head import default_features, load_generic_head
from core.similarity import apply_similarity, umeyama

FIXTURE = pathlib.Path(__file__).resolve().parent / "data" / "mediapipe_renders.json"


@pytest.fixture(scope="module")
def renders():
    return json.loads(FIXTURE.read_text())


@pytest.fixture(scope="module")
def features():
    return default_features()


def _face(view):
    xyz = np.array(view["landmarks"], dtype=np.float64)
    return detect.DetectedFace(xyz[:, :2].copy(), xyz, view["score"], (0.0, 0.0, 1.0, 1.0))


def _true_px(view, points3d, names):
    X = np.array([points3d[n] for n in names])
    Xc = X @ np.array(view["R"]).T + np.array(view["t"])
    return view["focal_px"] * Xc[:, :2] / Xc[:, 2:3] + np.array(view["principal_point"])


def _errors(renders, features, mapping, only=None):
    """Per view: the detected points' errors against the true projections (of the features in
    ``only``, default all), over the outer eye corners' true distance."""
    triangles = np.array(renders["triangles"])
    out = []
    for view in renders["views"]:
        points, _ = detect.detected_points(_face(view), features, triangles=triangles, mapping=mapping)
        names = [n for n in points if n in renders["points3d"] and (only is None or n in only)]
        true = _true_px(view, renders["points3d"], names)
        eye = np.linalg.norm(np.subtract(*_true_px(view, renders["points3d"], ["eye_outer_r", "eye_outer_l"])))
        out.append(np.linalg.norm(np.array([points[n] for n in names]) - true, axis=1) / eye)
    return out


def test_the_mapping_file_keeps_the_feature_sets_equivalents(features):
    """Every learned entry refines the feature's own ``mediapipe468`` landmark, with weights
    summing to 1 (an affine combination: a fixed point of the face mesh in every view)."""
    mapping = detect.load_mapping()
    by_name = {f["name"]: f for f in features}
    assert len(mapping) >= 60
    for name, entry in mapping.items():
        assert by_name[name]["mediapipe468"] == entry["mediapipe468"], name
        assert len(entry["landmarks"]) == len(entry["weights"]) and all(0 <= k < 468 for k in entry["landmarks"])
        assert abs(sum(entry["weights"]) - 1.0) < 1e-3, name


def _learned(mapping):
    return {n for n, m in mapping.items() if not m.get("kept") and not m.get("omit")}


def test_the_mapping_lands_nearer_the_true_projections(renders, features):
    """On a subject the mapping was not learned on (the demo's own, seed 1998; learned on seed
    7), the features placed by a learned combination (those without an iBUG-68 equivalent:
    forehead, hairline, cheeks, jaw, alae ...) against their single ``mediapipe468``
    landmark, over the outer eye corners' distance (the ten it omits, forehead, temples,
    hairline and jaw, are not counted). Measured: single landmark median 0.071, 90th percentile
    0.267; learned 0.041, 0.069."""
    mapping = detect.load_mapping()
    names = _learned(mapping)
    assert len(names) >= 25
    single = np.concatenate(_errors(renders, features, {}, names))
    learned = np.concatenate(_errors(renders, features, mapping, names))
    assert np.median(learned) < 1.5 * 0.041 and np.percentile(learned, 90) < 1.5 * 0.069
    assert np.median(learned) < 0.8 * np.median(single)          # measured 0.58
    assert np.percentile(learned, 90) < 0.5 * np.percentile(single, 90)   # measured 0.26


def test_features_with_an_ibug68_equivalent_keep_their_landmark(renders, features):
    """Where MediaPipe's landmark agrees with human annotators (the annotation benchmark), the
    point is that landmark's pixel, exactly as without the mapping."""
    mapping = detect.load_mapping()
    triangles = np.array(renders["triangles"])
    ibug = {f["name"] for f in features if f.get("ibug68") is not None and f.get("mediapipe468") is not None}
    for view in renders["views"]:
        face = _face(view)
        plain, _ = detect.detected_points(face, features, triangles=triangles, mapping={})
        mapped, _ = detect.detected_points(face, features, triangles=triangles, mapping=mapping)
        kept = ibug & set(plain)
        assert len(kept) >= 30 and kept <= set(mapped)
        for name in kept:
            assert np.allclose(mapped[name], plain[name], atol=1e-9), name


def _fit(renders, features, mapping, known_focal):
    from core.fitting import fit

    triangles = np.array(renders["triangles"])
    photos = []
    for view in renders["views"]:
        face = _face(view)
        points, _ = detect.detected_points(face, features, triangles=triangles, mapping=mapping)
        entry = {"image": view["image"], "width": view["width"], "height": view["height"], "points": points,
                 "sources": {n: "detected" for n in points},
                 "confidence": detect.point_confidence(points, face.score, features, mapping=mapping)}
        if known_focal:
            entry["focal_px"] = view["focal_px"]
        photos.append(entry)
    mesh, landmarks = load_generic_head()
    generic = {n: mesh.vertices[i] for n, i in landmarks.items()}
    result = fit(parse_points({"photos": photos}), generic, mesh_vertices=mesh.vertices,
                 mesh_triangles=mesh.triangles())
    names = sorted(set(result.points3d) & set(renders["points3d"]))
    fitted = np.array([result.points3d[n] for n in names])
    true = np.array([renders["points3d"][n] for n in names])
    c, Q, d = umeyama(fitted, true)
    err3d = np.linalg.norm(apply_similarity(fitted, c, Q, d) - true, axis=1)
    rotations = [rotation_angle_deg(cam.R @ Q.T, np.array(view["R"])) for cam, view in zip(result.cameras,
                                                                                             renders["views"])]
    return np.array(rotations), float(np.median(err3d))


def test_fit_from_detected_points_recovers_the_cameras(renders, features):
    """The default head fitted to the detected points alone (three views: front and both
    three-quarters), the lens known: camera rotations against the renderer's, after the
    similarity that best maps the fitted features onto the true ones. Measured: 4.4, 1.6 and
    6.8 degrees, median feature error 4.0 mm (the truth's metres; 4.8 mm with the single
    landmarks). MediaPipe's landmarks fit a rigid shape seen from slightly wrong viewpoints
    (1.7 px rms there, 3.6 px at the true cameras): the rotations stay a few degrees off."""
    rotations, err3d = _fit(renders, features, detect.load_mapping(), known_focal=True)
    assert rotations.max() < 1.5 * 6.8, rotations
    assert err3d * 1000.0 < 1.5 * 4.0


def test_the_fit_weighs_points_by_their_confidence():
    """A synthetic scene (the default head as another person, four photos, 0.5 px noise) where a
    third of each photo's non-initial points are moved by 15 px (sd) and given confidence 0.01:
    the weighted refinement keeps the cameras; counted fully (no confidence) they pull them
    off. Measured: 0.48 degrees at worst weighted, 2.58 unweighted."""
    from synthetic import default_head_scene, errors_against_truth

    from core.fitting import _default_initial_names, fit

    scene = default_head_scene(5, n_photos=4, noise_px=0.5)
    data = scene.points_json()
    rng = np.random.default_rng(5)
    initial = set(_default_initial_names())
    for photo in data["photos"]:
        names = [n for n in photo["points"] if n not in initial]
        bad = sorted(rng.choice(names, size=len(names) // 3, replace=False))
        for n in bad:
            photo["points"][n] = (np.array(photo["points"][n]) + rng.normal(0, 15, 2)).tolist()
        photo["confidence"] = {n: (0.01 if n in bad else 1.0) for n in photo["points"]}
        photo["sources"] = {n: "detected" for n in photo["points"]}
    options = {"mesh_vertices": scene.generic_vertices, "mesh_triangles": scene.triangles}
    weighted = fit(parse_points(data), scene.generic, **options)
    # the same confidences on points marked clicked (the default source: an artist's click, or
    # a detection moved or accepted) weigh nothing: as if there were none
    for photo in data["photos"]:
        del photo["sources"]
    clicked = fit(parse_points(data), scene.generic, **options)
    for photo in data["photos"]:
        del photo["confidence"]
    unweighted = fit(parse_points(data), scene.generic, **options)
    rot_w = errors_against_truth(scene, weighted.cameras, weighted.points3d)[0]
    rot_u = errors_against_truth(scene, unweighted.cameras, unweighted.points3d)[0]
    assert rot_w.max() < 1.5 * 0.48, rot_w
    assert rot_u.max() > 3.0 * rot_w.max(), (rot_u, rot_w)          # measured 5.3 times
    assert clicked.report["stages"][-1]["rms_px"] == pytest.approx(unweighted.report["stages"][-1]["rms_px"],
                                                                    rel=1e-9)
