"""Refine to Photos in real headless bpy (issue 15): the photographed person of
``workflow_scene`` fitted, then facesynth.refine_to_photos: its own shape key on top of the fit,
the features kept, the fit untouched, a refit still showing, undo, save and reload."""
import numpy as np

import bpy

from workflow_scene import addon, fitted_frame_to_truth, run_fit, surface_error_cm


def _key(head, name):
    block = head.data.shape_keys.key_blocks[name]
    co = np.empty(len(block.data) * 3, dtype=np.float32)
    block.data.foreach_get("co", co)
    return co.reshape(-1, 3).astype(np.float64)


def _evaluated(head):
    mesh = head.evaluated_get(bpy.context.evaluated_depsgraph_get()).to_mesh()
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    head.evaluated_get(bpy.context.evaluated_depsgraph_get()).to_mesh_clear()
    return co.reshape(-1, 3).astype(np.float64)


def test_refine_writes_its_own_key_on_top_of_the_fit_and_keeps_the_features(project):
    scene, head = run_fit(project)
    fit = _key(head, "FaceSynth Fit")
    assert bpy.ops.facesynth.refine_to_photos.poll()
    assert bpy.ops.facesynth.refine_to_photos() == {"FINISHED"}
    keys = head.data.shape_keys.key_blocks
    refined = keys["FaceSynth Refined"]
    assert refined.relative_key == keys["Basis"] and refined.value == 1.0
    np.testing.assert_array_equal(_key(head, "FaceSynth Fit"), fit)  # the fit itself is not changed
    displacement = _key(head, "FaceSynth Refined") - _key(head, "Basis")
    moved = np.linalg.norm(displacement, axis=1)
    assert np.percentile(moved, 90) > 0.01  # cm: the photos moved the surface somewhere ...
    assert moved.max() < 1.5  # ... by at most the search range of ~1 cm (1.5 % of the diagonal) x 1.75
    bound = [b.vertex for b in scene.facesynth.bindings]
    assert moved[bound].max() < 1e-5  # the features stay where the fit put them
    np.testing.assert_allclose(_evaluated(head), fit + displacement, atol=1e-4)
    # The bake reads the refined shape (what the head shows), not the fit under it.
    bake = addon("facesynth_addon.services.refine")
    np.testing.assert_allclose(bake.refined_vertices(head), fit + displacement, atol=1e-5)
    assert bpy.ops.facesynth.bake_texture(resolution=64) == {"FINISHED"}


def test_refining_a_good_fit_stays_close_to_the_photographed_person(project):
    """The fit is already close to the person (``workflow_scene``: 0.093 cm median over the face);
    on these small photos of a coarse checker the refinement must not take it away."""
    scene, head = run_fit(project)
    gauge = fitted_frame_to_truth(scene, project)
    fit = _key(head, "FaceSynth Fit")
    before = surface_error_cm(head, project, gauge, fit)
    assert bpy.ops.facesynth.refine_to_photos() == {"FINISHED"}
    refined = fit + _key(head, "FaceSynth Refined") - _key(head, "Basis")
    after = surface_error_cm(head, project, gauge, refined)
    # Measured (cm, median over the face area, after the fit-to-truth similarity): the fit 0.0928,
    # refined 0.0817: the photos bring it closer to the person, never farther.
    assert after < before, (before, after)
    assert after < 1.5 * 0.0817, after


def test_a_refit_keeps_showing_under_the_refinement(project):
    scene, head = run_fit(project)
    assert bpy.ops.facesynth.refine_to_photos(levels=1) == {"FINISHED"}
    displacement = _key(head, "FaceSynth Refined") - _key(head, "Basis")
    fit_before = _key(head, "FaceSynth Fit")
    point = scene.facesynth.photos[0].points[0]
    point.co = (point.co[0] + 6.0, point.co[1] - 4.0)
    assert bpy.ops.facesynth.fit() == {"FINISHED"}
    fit_after = _key(head, "FaceSynth Fit")
    assert np.abs(fit_after - fit_before).max() > 0.05  # the refit changed the fit
    np.testing.assert_allclose(_evaluated(head), fit_after + displacement, atol=1e-4)


def test_refine_is_undoable_and_survives_save_and_reload(project, tmp_path):
    scene, head = run_fit(project)
    name = head.name
    bpy.ops.ed.undo_push(message="fitted")
    # "EXEC_DEFAULT", True: pushes its own undo step, as the artist's click does
    assert bpy.ops.facesynth.refine_to_photos("EXEC_DEFAULT", True, levels=1) == {"FINISHED"}
    assert "FaceSynth Refined" in bpy.data.objects[name].data.shape_keys.key_blocks
    bpy.ops.ed.undo()
    assert "FaceSynth Refined" not in bpy.data.objects[name].data.shape_keys.key_blocks
    bpy.ops.ed.redo()
    head = bpy.data.objects[name]
    saved = _key(head, "FaceSynth Refined")
    blend = tmp_path / "refined.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    head = bpy.data.objects[name]
    np.testing.assert_array_equal(_key(head, "FaceSynth Refined"), saved)
    assert head.data.shape_keys.key_blocks["FaceSynth Refined"].relative_key.name == "Basis"


def test_choose_smoothness_reports_its_choice_and_refines_with_it(project, capfd):
    """Choose Smoothness (``core.refine_smoothness``, its truth tests in tests/core) on the three
    photos: the report names the chosen value and every value's score, and the shape key is the
    refinement at that value (a second run with it given), not at the Smoothness field's (3, which
    the choice replaces); the result is no farther from the person than the fit."""
    scene, head = run_fit(project)
    gauge = fitted_frame_to_truth(scene, project)
    fit = _key(head, "FaceSynth Fit")
    capfd.readouterr()
    assert bpy.ops.facesynth.refine_to_photos(choose_smoothness=True, smoothness=3.0, levels=1) == {"FINISHED"}
    out = capfd.readouterr()
    report = next(line for line in (out.out + out.err).splitlines() if "chosen (each photo" in line)
    chosen = float(report.split("Smoothness ")[1].split(" chosen")[0])
    # Measured: 0.5 chosen (21.35, 20.97, 20.48, 20.05 dB): these clicks' cameras are near exact.
    assert chosen in (0.5, 1.0, 2.0) and all(f"{c}: " in report for c in ("0.5", "1", "2", "4")), report
    auto = _key(head, "FaceSynth Refined") - _key(head, "Basis")
    assert bpy.ops.facesynth.refine_to_photos(choose_smoothness=False, smoothness=chosen, levels=1) == {"FINISHED"}
    np.testing.assert_allclose(_key(head, "FaceSynth Refined") - _key(head, "Basis"), auto, atol=1e-5)
    assert surface_error_cm(head, project, gauge, fit + auto) < surface_error_cm(head, project, gauge, fit)


def test_choose_smoothness_on_a_head_without_uvs_is_an_error_that_changes_nothing(project):
    import pytest

    scene, head = run_fit(project)
    while head.data.uv_layers:
        head.data.uv_layers.remove(head.data.uv_layers[0])
    with pytest.raises(RuntimeError, match="has no UV map"):
        bpy.ops.facesynth.refine_to_photos(choose_smoothness=True, levels=1)
    keys = head.data.shape_keys.key_blocks
    assert "FaceSynth Refined" not in keys


def test_bake_takes_the_refinement_as_shown_muted_or_at_a_value(project):
    # Muting "FaceSynth Refined" shows the fit alone; the bake took the refined shape all the same.
    scene, head = run_fit(project)
    fit = _key(head, "FaceSynth Fit")
    assert bpy.ops.facesynth.refine_to_photos() == {"FINISHED"}
    displacement = _key(head, "FaceSynth Refined") - _key(head, "Basis")
    refined = head.data.shape_keys.key_blocks["FaceSynth Refined"]
    shown = addon("facesynth_addon.services.refine").refined_vertices
    refined.mute = True
    np.testing.assert_allclose(shown(head), fit, atol=1e-6)
    np.testing.assert_allclose(_evaluated(head), fit, atol=1e-4)          # what the viewport shows
    refined.mute, refined.value = False, 0.5
    np.testing.assert_allclose(shown(head), fit + 0.5 * displacement, atol=1e-5)
    np.testing.assert_allclose(_evaluated(head), fit + 0.5 * displacement, atol=1e-4)
