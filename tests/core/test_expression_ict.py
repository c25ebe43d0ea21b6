"""Expression capture on the real ICT head (issue 11): a usually static feature moves (the FaceKit
brow raise ``browInnerUp_L``), and the rigid set chosen from the data leaves the brow out."""
import numpy as np
import pytest

from core.expression import capture_expression
from core.fitting import fit_and_deform
from core.obj import ict_to_blender, read_obj

import expression_scenes as es
import synthetic

pytestmark = pytest.mark.shared_data


def _captured(shared_data, shape, gain, name):
    """ICT scene 3100 fitted, then FaceKit's ``shape`` (times ``gain``) photographed in a session of
    its own (head turned 6 degrees, moved 1.5 cm, 1 px noise) and captured."""
    folder = shared_data("ict_facekit")
    scene = synthetic.ict_scene(3100, n_photos=5)
    fit, fitted = fit_and_deform(scene.points_file(), (scene.generic_vertices, scene.triangles), scene.landmarks)
    neutral = synthetic.load_ict()[0]
    # FaceKit: a shape is the generic neutral plus its delta; identity and expression deltas add
    delta = ict_to_blender(read_obj(folder / f"{shape}.obj").vertices) - neutral
    head = scene.triangles[np.all(scene.triangles < 11248, axis=1)]
    sess = es.session(scene, scene.true_vertices + gain * delta, seed=3101, angle_deg=6.0, shift=1.5, n_photos=5,
                      noise_px=1.0, size_cm=30.0, max_yaw=90.0, head_triangles=head)
    out = capture_expression(sess.points_file(), fit.cameras, fit.points3d, fitted, scene.triangles,
                             scene.landmarks, name=name, neutral_single_view=fit.single_view)
    return scene, fit, fitted, sess, out


@pytest.fixture(scope="module")
def brow_raise(shared_data):
    return _captured(shared_data, "browInnerUp_L", 2.0, "brow_raise")


def test_the_raised_brow_leaves_the_rigid_set(brow_raise):
    scene, fit, fitted, sess, out = brow_raise
    candidates = set(out.rigid_features) | set(out.report["alignment"]["moved"])
    moving = sess.moving & candidates
    brows = {f"ibug_{i}" for i in range(18, 28)}     # 300-W 18-27: the eyebrows
    assert len(moving & brows) >= 4                  # the inner left brow rises (up to 1.2 cm) ...
    assert "ibug_28" in moving                       # ... and pulls the top of the nose bridge, an initial feature
    assert not moving & set(out.rigid_features)
    static = candidates - sess.moving
    assert len(static & set(out.rigid_features)) >= 0.8 * len(static)


def test_the_captured_brow_raise_matches_the_truth_without_head_motion(brow_raise):
    scene, fit, fitted, sess, out = brow_raise
    c, Q, d = es.to_truth(fit.points3d, scene)
    face = slice(0, synthetic.FACE_VERTICES)
    captured = (c * (out.vertices - fitted) @ Q.T)[face]
    truth = sess.true_displacement()[face]
    moving = np.linalg.norm(truth, axis=1) > 0.1
    err = np.linalg.norm(captured - truth, axis=1)
    # a 6 degree turn left in would move the face by ~1-2 cm
    assert np.median(err[moving]) < 0.1 and np.median(err[~moving]) < 0.033


@pytest.fixture(scope="module")
def jaw_drop(shared_data):
    return _captured(shared_data, "jawOpen", 1.0, "jaw_open")

def test_a_dropped_jaw_leaves_the_back_of_the_head_and_the_neck_where_they_were(jaw_drop):
    # The features are all on the face; the RBF alone carried the jaw's drop to the skull and the
    # neck: 6.3 mm median (11.7 at most) on the skin beyond the face that FaceKit's jawOpen leaves still.
    scene, fit, fitted, sess, out = jaw_drop
    c, Q, d = es.to_truth(fit.points3d, scene)
    captured = c * (out.vertices - fitted) @ Q.T
    truth = sess.true_displacement()
    err = np.linalg.norm(captured - truth, axis=1)
    index = np.arange(len(err))
    still_beyond_face = (np.linalg.norm(truth, axis=1) < 1e-4) & (index >= synthetic.FACE_VERTICES) & (index < 11248)
    assert still_beyond_face.sum() > 1000
    assert np.median(err[still_beyond_face]) < 0.05 and np.percentile(err[still_beyond_face], 90) < 0.25
    face = index < synthetic.FACE_VERTICES
    moving = np.linalg.norm(truth, axis=1) > 0.1
    assert np.median(err[face & moving]) < 0.16 and np.median(err[face & ~moving]) < 0.04
