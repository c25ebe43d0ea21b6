"""core.expression.capture_expression on synthetic sessions with known truth (issue 11).

The neutral session is fitted as a user would; the expression session photographs the same tiny
head with a known displacement (a brow raise, a smile), turned 6 degrees and moved 1.5 cm, by new
cameras or the neutral's own. The captured mesh minus the fitted neutral is compared, in the truth's
frame (the neutral fit's similarity only: nothing of the expression is aligned), with the true
displacement.
"""
import numpy as np
import pytest

from core.camera import rotation_angle_deg
from core.errors import InputError
from core.expression import capture_expression, stable_alignment
from core.similarity import apply_similarity

import expression_scenes as es

ANGLE_DEG, SHIFT_CM = 6.0, 1.5


@pytest.fixture(scope="module")
def neutral():
    return es.tiny_neutral()


def _capture(neutral, sess, **kw):
    scene, fit, fitted = neutral
    return capture_expression(sess.points_file(), fit.cameras, fit.points3d, fitted, scene.triangles,
                              scene.landmarks, neutral_single_view=fit.single_view, **kw)


def _session(neutral, kind="brow", same_cameras=False, seed=11, **kw):
    scene = neutral[0]
    expr = es.brow_raise(scene.true_vertices) if kind == "brow" else es.smile(scene.true_vertices)
    return es.session(scene, expr, seed=seed, angle_deg=ANGLE_DEG, shift=SHIFT_CM, same_cameras=same_cameras,
                      noise_px=0.5, n_photos=7, max_yaw=75.0, **kw)


def _errors(neutral, sess, out):
    """Per-vertex error (cm) of the captured displacement, and the moving-vertex mask (> 1 mm)."""
    scene, fit, fitted = neutral
    c, Q, d = es.to_truth(fit.points3d, scene)
    captured = c * (out.vertices - fitted) @ Q.T
    truth = sess.true_displacement()
    return np.linalg.norm(captured - truth, axis=1), np.linalg.norm(truth, axis=1) > 0.1


@pytest.mark.parametrize("kind", ["brow", "smile"])
def test_same_cameras_recovers_the_head_motion_and_factors_it_out(neutral, kind):
    scene, fit, fitted = neutral
    sess = _session(neutral, kind, same_cameras=True)
    out = _capture(neutral, sess, same_cameras=True, name=kind)
    # the true motion, written in the neutral fit's frame: p' = Q^T R_h Q p + Q^T (R_h d + t_h - d) / c
    c, Q, d = es.to_truth(fit.points3d, scene)
    R_true = Q.T @ sess.head_R @ Q
    t_true = Q.T @ (sess.head_R @ d + sess.head_t - d) / c
    R = np.array(out.head_motion["R"])
    assert rotation_angle_deg(R, R_true) < 0.07                      # of a 6 degree turn
    assert out.head_motion["angle_deg"] == pytest.approx(ANGLE_DEG, abs=0.04)
    assert np.linalg.norm(np.array(out.head_motion["t"]) - t_true) < 0.0065  # cm, of a 1.5 cm shift and the turn
    assert out.head_motion["scale"] == 1.0
    err, moving = _errors(neutral, sess, out)
    # factored out: what is left is the expression (a head motion left in would be ~1-2 cm everywhere)
    assert np.median(err[moving]) < 0.047 and np.median(err[~moving]) < 0.08
    assert out.converged and out.report["same_cameras"] is True and out.report["name"] == kind
    assert out.vertices.shape == fitted.shape


@pytest.mark.parametrize("kind", ["brow", "smile"])
def test_new_cameras_factor_the_head_motion_out(neutral, kind):
    sess = _session(neutral, kind)
    out = _capture(neutral, sess, name=kind)
    err, moving = _errors(neutral, sess, out)
    assert np.median(err[moving]) < 0.048 and np.median(err[~moving]) < 0.08
    # the session's cameras are written in the neutral's frame: they see the expression's features
    # where they were clicked
    for cam, obs in zip(out.cameras, sess.observations):
        names = sorted(n for n in obs if n in out.points3d)
        uv = cam.project(np.array([out.points3d[n] for n in names]))
        assert np.sqrt(np.mean(np.sum((uv - np.array([obs[n] for n in names])) ** 2, axis=1))) < 1.0
    assert {"rigid_features", "head_motion", "name", "stages", "photos", "features"} <= set(out.report)


def test_the_rigid_set_leaves_out_the_features_a_brow_raise_moves(neutral):
    sess = _session(neutral, "brow")
    out = _capture(neutral, sess)
    # the candidates: seen twice or more in both sessions
    seen = {n for n in out.report["features"] if not out.report["features"][n]["single_view"]}
    seen = seen & set(neutral[1].points3d) - neutral[1].single_view
    moving, static = sess.moving & seen, seen - sess.moving
    assert len(moving) >= 8                     # the raise moves a good part of the features ...
    assert not set(out.rigid_features) & moving  # ... none of them is taken as rigid
    assert len(set(out.rigid_features) & static) >= 0.75 * len(static)
    assert set(out.report["alignment"]["moved"]) >= moving
    # a smile moves other features: the set adapts to the expression
    smile_session = _session(neutral, "smile")
    smile = _capture(neutral, smile_session)
    assert set(smile.rigid_features) != set(out.rigid_features)
    assert not set(smile.rigid_features) & smile_session.moving


def test_the_user_can_give_the_rigid_features(neutral):
    sess = _session(neutral, "brow")
    seen = {n for o in sess.observations for n in o if sum(n in p for p in sess.observations) >= 2}
    static = sorted((seen - sess.moving) & set(neutral[1].points3d) - neutral[1].single_view)
    out = _capture(neutral, sess, rigid_features=static)
    assert out.rigid_features == static and out.report["alignment"]["chosen_by"] == "user"
    err, moving = _errors(neutral, sess, out)
    assert np.median(err[~moving]) < 0.08
    # a wrong set (the moving brow features in it) is used as given: the result shows it
    wrong = static[:4] + sorted(sess.moving & seen - neutral[1].single_view)
    bad = _capture(neutral, sess, rigid_features=wrong)
    assert bad.rigid_features == sorted(wrong)
    assert np.median(_errors(neutral, sess, bad)[0][~moving]) > 2.0 * np.median(err[~moving])


def test_stable_alignment_finds_the_static_half_and_the_similarity():
    rng = np.random.default_rng(5)
    A = rng.normal(size=(40, 3)) * 5.0
    Q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    Q *= np.sign(np.linalg.det(Q))
    B = 1.3 * A @ Q.T + [1.0, 2.0, 3.0] + rng.normal(scale=0.01, size=A.shape)
    moved = np.arange(40) < 18                # 45 % move, coherently (a rigid shift of their own)
    B[moved] += [0.0, 0.0, 0.8]
    (c, Q2, d), inliers, info = stable_alignment(A, B)
    assert np.array_equal(inliers[moved], np.zeros(18, bool))
    assert inliers[~moved].mean() > 0.9
    assert c == pytest.approx(1.3, rel=1e-3) and rotation_angle_deg(Q2, Q) < 0.05
    assert info["sigma"] == pytest.approx(0.01, rel=0.4)


def test_too_few_stable_features_says_which_and_how_many(neutral):
    scene, fit, fitted = neutral
    sess = _session(neutral, "brow")
    keep = sorted(fit.points3d)[:5]
    data = sess.points_json()
    for photo in data["photos"]:
        photo["points"] = {n: v for n, v in photo["points"].items() if n in keep or n not in fit.points3d}
    from core.formats import parse_points

    with pytest.raises(InputError) as caught:
        capture_expression(parse_points(data), fit.cameras, fit.points3d, fitted, scene.triangles, scene.landmarks,
                           source="smile.json")
    message = str(caught.value)
    assert message.startswith("smile.json: ") and "at least 6" in message


def test_another_mesh_than_the_neutral_fit_is_refused_naming_it(neutral):
    scene, fit, fitted = neutral
    sess = _session(neutral, "brow")
    with pytest.raises(InputError, match=r"^generic\.obj: this is not the neutral fit's mesh"):
        capture_expression(sess.points_file(), fit.cameras, fit.points3d, scene.generic_vertices, scene.triangles,
                           scene.landmarks, mesh_source="generic.obj")
    with pytest.raises(InputError, match=r"^landmarks\.json: landmark .* outside 0\.\.99"):
        capture_expression(sess.points_file(), fit.cameras, fit.points3d, fitted[:100], scene.triangles[:0],
                           scene.landmarks, landmarks_source="landmarks.json")


def test_same_cameras_with_another_rig_is_refused(neutral):
    scene, fit, fitted = neutral
    sess = _session(neutral, "brow")     # 7 new photos, the neutral had 5
    with pytest.raises(InputError, match=r"^smile\.json: --same-cameras: the session has 7 photos, the neutral fit 5"):
        _capture(neutral, sess, same_cameras=True, source="smile.json")


def test_rigid_features_not_in_the_session_are_refused(neutral):
    sess = _session(neutral, "brow")
    with pytest.raises(InputError, match=r"'nose_tip' not among the neutral fit's features"):
        _capture(neutral, sess, rigid_features=["nose_tip", "f50", "f51"])
    # a feature of the neutral that this session saw in one photo only
    from core.formats import parse_points

    scene, fit, fitted = neutral
    data = sess.points_json()
    once = [photo for photo in data["photos"] if "f55" in photo["points"]]
    for photo in once[1:]:
        del photo["points"]["f55"]
    with pytest.raises(InputError, match=r"'f55' not among the \d+ features this session and the neutral"):
        capture_expression(parse_points(data), fit.cameras, fit.points3d, fitted, scene.triangles, scene.landmarks,
                           rigid_features=["f55", "f50", "f51"])


def test_rigid_parts_keep_the_neutrals_vertices_in_an_expression(neutral):
    """Issue 15: an eyeball moves with the skull, not with the lids: a rigid part of the mesh keeps
    the neutral fit's vertices in the expression (which is written in the neutral's frame), while
    the RBF moves the same vertices when they are not marked rigid."""
    scene, fit, fitted = neutral
    sess = _session(neutral, "smile")
    # the vertices the smile moves most, marked as one rigid part (any range works)
    plain = _capture(neutral, sess, name="smile")
    moved = np.linalg.norm(plain.vertices - fitted, axis=1)
    first = int(np.argmax(moved)) // 10 * 10
    parts = {"parts": [{"name": "p", "rigid": True, "first": first, "count": 10, "features": ["a", "b", "c"]}]}
    out = _capture(neutral, sess, name="smile", rigid_parts=parts)
    np.testing.assert_array_equal(out.vertices[first:first + 10], fitted[first:first + 10])
    assert moved[first:first + 10].max() > 0.05
    others = np.ones(len(fitted), bool)
    others[first:first + 10] = False
    np.testing.assert_allclose(out.vertices[others], plain.vertices[others], atol=1e-9)
