"""Refine to Photos in real headless bpy (issue 15): the photographed ICT head of
``test_workflow`` fitted, then facesynth.refine_to_photos: its own shape key on top of the fit,
the features kept, the fit untouched, a refit still showing, undo, save and reload."""
import numpy as np

import bpy

from test_workflow import _state, addon, project, run_inputs, start  # noqa: F401
from test_workflow_fit import run_fit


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


def test_a_fit_that_is_already_right_stays_close_to_the_photographed_head(project):
    """The photos show the generic head itself (its Basis), so the fit is already within
    ~0.1 mm; the refinement, on these small photos of a coarse checker, must stay close."""
    from scipy.spatial import cKDTree

    scene, head = run_fit(project)
    truth = _key(head, "Basis")
    fit = _key(head, "FaceSynth Fit")
    assert bpy.ops.facesynth.refine_to_photos() == {"FINISHED"}
    refined = fit + _key(head, "FaceSynth Refined") - truth
    triangles, _ = addon("facesynth_addon.services.head").triangles(head.data)
    normals = addon("core.texture").vertex_normals(truth, triangles)

    def distance(points):  # to the true surface: the nearest true vertex's tangent plane
        _, j = cKDTree(truth).query(points)
        return np.abs(np.einsum("ij,ij->i", points - truth[j], normals[j]))

    # Measured (cm): the fit 0.0074 median / 0.023 90th percentile; refined 0.0123 / 0.045.
    assert np.median(distance(refined)) < 1.5 * 0.0123
    assert np.percentile(distance(refined), 90) < 1.5 * 0.045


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
