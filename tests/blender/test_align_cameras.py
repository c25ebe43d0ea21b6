"""Align Cameras to Photos in real headless bpy (issue 15): the photographed person of
``workflow_scene`` with a detailed skin (``detailed_project``) fitted, one photo's camera then
misplaced along an orbit about the head (as a fit from detected points misplaces it) and
facesynth.align_cameras brings it back to the camera that rendered the photo, measured in
pixels over the face against that true camera; a known lens is kept, an unknown one aligned;
undo, save and reload; a missing photo is an error that changes nothing."""
import numpy as np
import pytest

import bpy

from workflow_scene import (FACE, blender_camera_pose, fitted_frame_to_truth, fitted_then_photo_missing, key_vertices,
                            run_fit, start)


def _orbit(photo, centre, degrees_y, degrees_x, focal_scale=1.0):
    """Move the photo's fitted camera about ``centre`` (head-local) by turns about the head's Y
    and X axes, and scale its focal length: the camera a fit from poor points would give."""
    from scipy.spatial.transform import Rotation

    Q = Rotation.from_euler("yx", [degrees_y, degrees_x], degrees=True).as_matrix()
    R = np.array(photo.fit_R).reshape(3, 3)
    C = -R.T @ np.array(photo.fit_t)
    R2 = R @ Q.T
    C2 = centre + Q @ (C - centre)
    photo.fit_R = tuple(R2.reshape(-1))
    photo.fit_t = tuple(-R2 @ C2)
    photo.fit_focal_px = photo.fit_focal_px * focal_scale


def _head_centre(head):
    """The middle of the fitted head's bounding box (head-local): a fit misplaces a camera along
    an orbit about the head, where the photos tell it least."""
    V = key_vertices(head)
    return 0.5 * (V.min(axis=0) + V.max(axis=0))


def face_pixel_errors(scene, head, project, gauge, stored=False):
    """Per photo: the median distance (px) over the face between where its Blender camera (the
    object's pose and lens, as a render uses it; ``stored``: the photo's fitted camera as the
    add-on keeps it) and the camera that rendered the photo put the fitted face's points (taken
    to the person's frame by ``gauge``)."""
    s, Q, d = gauge
    V = key_vertices(head)[FACE]
    out = {}
    for photo in scene.facesynth.photos:
        if stored:
            R = np.array(photo.fit_R).reshape(3, 3)
            C, focal = -R.T @ np.array(photo.fit_t), photo.fit_focal_px
        else:
            R, C, lens_per_sensor = blender_camera_pose(photo.camera, head)
            focal = lens_per_sensor * photo.width
        x = (V - C) @ R.T
        here = focal * x[:, :2] / x[:, 2:3] + np.array(photo.fit_principal_point)
        there = project["truth"][photo.name].project(V @ (s * Q).T + d)
        out[photo.name] = float(np.median(np.linalg.norm(here - there, axis=1)))
    return out


def test_align_brings_a_misplaced_camera_back_and_keeps_a_known_lens(detailed_project):
    project = detailed_project
    scene, head = run_fit(project)
    gauge = fitted_frame_to_truth(scene, project)
    photos = scene.facesynth.photos
    front = photos["front.png"]
    fitted = face_pixel_errors(scene, head, project, gauge, stored=True)
    _orbit(front, _head_centre(head), 3.0, 1.5)
    misplaced = face_pixel_errors(scene, head, project, gauge, stored=True)
    assert bpy.ops.facesynth.align_cameras(rounds=3, refine_rounds=0, size=512) == {"FINISHED"}
    aligned = face_pixel_errors(scene, head, project, gauge)
    stored = face_pixel_errors(scene, head, project, gauge, stored=True)
    # Measured (median px over the face against the true cameras): the fit from 0.3 px clicks
    # 0.15-0.19; front orbited 3 degrees about the head 3.88, after 3 rounds 1.91; the other two
    # 2.31 and 1.59: damped rounds share one camera's error with the others (the set's common
    # turn about the head, which only the head's shape pins; core.camera_align), and the texture
    # they align against is the fitted shape's, 0.09 cm (about 0.9 px here) from the person's.
    assert misplaced["front.png"] > 3.0, misplaced
    assert aligned["front.png"] < misplaced["front.png"] / 1.6, (misplaced, aligned)
    for name in ("left.png", "right.png"):
        assert aligned[name] < 2.8, (fitted, aligned)
    # the Blender camera objects are the aligned cameras the add-on keeps
    for name in aligned:
        assert abs(aligned[name] - stored[name]) < 0.01, (aligned, stored)
    # the photos' lens is known (points.json gives focal_px): kept exactly
    assert [p.fit_focal_px for p in photos] == [720.0] * 3
    # the features' reprojection errors are now the aligned cameras'
    assert 0.0 <= front.rms_px < 3.0, front.rms_px


def test_an_unknown_lens_is_aligned_and_the_known_ones_kept(detailed_project, capfd):
    project = detailed_project
    scene, head = run_fit(project)
    gauge = fitted_frame_to_truth(scene, project)
    photos = scene.facesynth.photos
    front = photos["front.png"]
    front.focal_px = 0.0  # as if its lens were not known
    _orbit(front, _head_centre(head), -2.0, 1.0, focal_scale=1.05)
    capfd.readouterr()
    assert bpy.ops.facesynth.align_cameras(rounds=3, refine_rounds=0, size=512) == {"FINISHED"}
    # the report names the photo whose focal length moved (the known lenses are not listed)
    assert ", focal lengths front.png " in capfd.readouterr().out
    aligned = face_pixel_errors(scene, head, project, gauge)
    # Measured: 4.47 px off with a focal length of 756 px, after 3 rounds 2.05 px and 700.3 px
    # (the true 720); the known lenses are kept
    assert aligned["front.png"] < 2.6, aligned
    assert abs(front.fit_focal_px / 720.0 - 1.0) < 0.04, front.fit_focal_px
    assert photos["left.png"].fit_focal_px == photos["right.png"].fit_focal_px == 720.0


def test_align_is_undoable_and_survives_save_and_reload(detailed_project, tmp_path):
    project = detailed_project
    scene, head = run_fit(project)
    left = scene.facesynth.photos["left.png"]
    _orbit(left, _head_centre(head), 3.0, 0.0)
    misplaced = tuple(left.fit_R), tuple(left.fit_t)
    bpy.ops.ed.undo_push(message="misplaced")
    # "EXEC_DEFAULT", True: pushes its own undo step, as the artist's click does
    assert bpy.ops.facesynth.align_cameras("EXEC_DEFAULT", True, rounds=1, refine_rounds=0, size=256) == {"FINISHED"}
    left = bpy.context.scene.facesynth.photos["left.png"]
    aligned = tuple(left.fit_R), tuple(left.fit_t)
    assert not np.allclose(aligned[1], misplaced[1], atol=1e-3)
    camera_matrix = np.array(left.camera.matrix_world)
    bpy.ops.ed.undo()
    left = bpy.context.scene.facesynth.photos["left.png"]
    np.testing.assert_allclose(left.fit_t, misplaced[1])
    bpy.ops.ed.redo()
    blend = tmp_path / "aligned.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    left = bpy.context.scene.facesynth.photos["left.png"]
    np.testing.assert_allclose(left.fit_R, aligned[0])
    np.testing.assert_allclose(left.fit_t, aligned[1])
    np.testing.assert_allclose(np.array(left.camera.matrix_world), camera_matrix, atol=1e-6)


def test_a_missing_photo_is_an_error_that_changes_nothing(project, tmp_path):
    fitted_then_photo_missing(project, tmp_path)
    before = [tuple(p.fit_t) for p in bpy.context.scene.facesynth.photos]
    with pytest.raises(RuntimeError, match="left.png: its image is missing"):
        bpy.ops.facesynth.align_cameras(rounds=1, refine_rounds=0, size=64)
    assert [tuple(p.fit_t) for p in bpy.context.scene.facesynth.photos] == before


def test_align_needs_a_fit(project):
    start(project)
    assert not bpy.ops.facesynth.align_cameras.poll()


def test_the_operators_defaults_are_the_cores(installed):
    """Blender reads an operator's defaults when the add-on registers, before the core is imported:
    the two are written twice, and must agree (core.camera_align.ROUNDS, REFINE_ROUNDS)."""
    from workflow_scene import addon

    core = addon("core.camera_align")
    properties = bpy.ops.facesynth.align_cameras.get_rna_type().properties
    assert (properties["rounds"].default, properties["refine_rounds"].default) == (core.ROUNDS, core.REFINE_ROUNDS)
