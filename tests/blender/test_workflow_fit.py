"""The workflow's fit and deform steps in real headless bpy (issue 6): the session's photographed
person (``workflow_scene``: Cycles photos of a head that is not the generic one, from known
cameras, noisy projected clicks) fitted with the *generic* head through facesynth.fit, checked
against the person's true surface and the cameras that took the photos."""
import json
import re

import numpy as np
import pytest

import bpy

from workflow_scene import (FIT_KEY, FOCAL_PX, H, W, addon, blender_pixels, camera_errors, cycles_settings,
                            fitted_frame_to_truth, import_head, key_vertices, local_vertices, render, run_fit, run_inputs,
                            scene_state as _state, surface_error_cm)

# What the fit achieves on this fixture (measured once: 24 features, 0.3 px noise, known focal
# lengths, the person generic + 3 x (identity000 - generic)), each tolerance at most 1.5x it:
# - the shape key's median distance to the person over the face area (vertices 0-9408), after the
#   fit-to-truth similarity: 0.093 cm (the Basis, i.e. no deformation at all: 0.185 cm);
SURFACE_CM = 0.135
# - each camera's rotation against the true one, after the same similarity: front 0.332, left
#   0.053, right 0.161 degrees (cameras left at their initial pose from the generic mesh: 0.53,
#   1.04, 1.04); its centre: 0.371, 0.078, 0.264 cm (initial pose: 0.57, 1.21, 1.12);
ROTATION_DEG = {"front.png": 0.49, "left.png": 0.078, "right.png": 0.24}
CENTRE_CM = {"front.png": 0.55, "left.png": 0.11, "right.png": 0.39}
# - the focal length is given (points.json): the camera's lens must say it, to float32 rounding.
FOCAL_REL = 1e-5
# - with left.png left out (front and right only), the largest coordinate difference between a
#   fitted feature's projection and its click on those two photos: 0.43 (front), 0.45 (right) px.
TWO_VIEW_PX = 0.67


def check_surface(scene, head, project):
    """The fitted shape key is the person's surface (within SURFACE_CM)."""
    error = surface_error_cm(head, project, fitted_frame_to_truth(scene, project))
    assert error < SURFACE_CM, f"median {error:.4f} cm from the person's surface"
    return error


def check_cameras(scene, head, project):
    """Each Blender camera is the camera that took its photo (ROTATION_DEG, CENTRE_CM, FOCAL_REL)."""
    errors = camera_errors(scene, head, project, fitted_frame_to_truth(scene, project))
    assert sorted(errors) == project["names"]
    for name, (angle, centre, focal) in errors.items():
        assert angle < ROTATION_DEG[name], f"{name}: camera rotation off by {angle:.3f} degrees"
        assert centre < CENTRE_CM[name], f"{name}: camera centre off by {centre:.3f} cm"
        assert focal < FOCAL_REL, f"{name}: focal length off by {focal:.2e}"
    return errors


def initial_pose_cameras(scene, head, project):
    """Sabotage: put every Blender camera back at the fit's starting pose, the pose that the
    generic mesh's own features give for the clicks (``core.pose_init``, as the fit begins)."""
    pose_init, camera = addon("core.pose_init"), addon("core.camera")
    cams = addon("facesynth_addon.services.cameras")
    V = local_vertices(head)
    for photo in scene.facesynth.photos:
        X = V[[project["landmark_map"][p.name] for p in photo.points]]
        origin = X.mean(axis=0)  # the fit works about the features' centroid too
        pp = np.array(photo.principal_point[:]) if photo.use_principal_point else np.array([W / 2, H / 2])
        xy = np.array([p.co[:] for p in photo.points]) - pp
        R, t, f, _ = pose_init.initial_pose(X - origin, xy, photo.width, photo.height, focal_px=FOCAL_PX)
        cams.make_or_update_camera(scene, photo.name, camera.Camera(R, t - R @ origin, f, pp, W, H), head,
                                   existing=photo.camera)


# -- fit and deform --------------------------------------------------------------------------

WINDOW = 9  # half side, in pixels, of the window around each marker (its radius is ~4 px)


def test_fitted_shape_key_is_the_persons_surface(project):
    scene, head = run_fit(project)
    assert [k.name for k in head.data.shape_keys.key_blocks] == ["Basis", FIT_KEY]
    check_surface(scene, head, project)


def test_fitted_cameras_are_the_cameras_that_took_the_photos(project):
    scene, head = run_fit(project)
    check_cameras(scene, head, project)


def test_the_surface_check_rejects_a_fit_that_deforms_nothing(project):
    """Sabotage from the test side: the shape key set equal to the Basis (the generic head)."""
    scene, head = run_fit(project)
    keys = head.data.shape_keys.key_blocks
    basis = np.empty(len(keys["Basis"].data) * 3, dtype=np.float32)
    keys["Basis"].data.foreach_get("co", basis)
    keys[FIT_KEY].data.foreach_set("co", basis)
    head.data.update()
    with pytest.raises(AssertionError, match="from the person's surface"):
        check_surface(scene, head, project)
    check_cameras(scene, head, project)  # the cameras are still right: only the shape is wrong


def test_the_camera_check_rejects_cameras_left_at_their_initial_pose(project):
    scene, head = run_fit(project)
    initial_pose_cameras(scene, head, project)
    bpy.context.view_layer.update()
    with pytest.raises(AssertionError, match="camera rotation off"):
        check_cameras(scene, head, project)
    check_surface(scene, head, project)  # the shape is still right: only the cameras are wrong


def test_fit_cameras_project_like_the_core_and_land_features_on_the_clicks(project):
    scene, head = run_fit(project)
    settings = scene.facesynth
    assert settings.fitted and settings.fit_rms_px >= 0
    fit_module = addon("facesynth_addon.operators.fit")
    for photo in settings.photos:
        camera = fit_module.core_camera(photo)
        names = [p.name for p in photo.points]
        local = np.array([settings.features[n].empty.location[:] for n in names])
        world = np.array([settings.features[n].empty.matrix_world.translation[:] for n in names])
        blender = blender_pixels(scene, photo.camera, world, photo.width, photo.height)
        np.testing.assert_allclose(blender, camera.project(local), atol=0.01)
        clicks = np.array([p.co[:] for p in photo.points])
        # Measured: at most 0.61 px off the clicks along x or y (0.3 px click noise), rms
        # 0.26-0.28 px per photo.
        assert np.abs(blender - clicks).max() < 0.91, photo.name
        assert photo.camera.data.background_images[0].image == photo.image
        assert 0 <= photo.rms_px < 0.42


def test_fit_shape_key_equals_the_cores_output(project):
    """A consistency check only (the same code path): the operator passes the scene's inputs to
    ``fit_and_deform`` unchanged. The accuracy checks are the ones against the person above."""
    scene, head = run_fit(project)
    keys = head.data.shape_keys.key_blocks
    assert [k.name for k in keys] == ["Basis", "FaceSynth Fit"]
    bridge = addon("facesynth_addon.bridge")
    original = local_vertices(head)
    np.testing.assert_array_equal(bridge.shape_key_coordinates(keys["Basis"]), original)
    # The core, called directly on the same inputs.
    formats, fitting = addon("core.formats"), addon("core.fitting")
    head_service = addon("facesynth_addon.services.head")
    points = formats.read_points(project["points"])
    tris, _ = head_service.triangles(head.data)
    _, deformed = fitting.fit_and_deform(points, (original, tris), project["landmark_map"])
    got = bridge.shape_key_coordinates(keys["FaceSynth Fit"])
    np.testing.assert_allclose(got, deformed, atol=1e-4 * np.ptp(original))


def test_fit_into_a_new_object_leaves_the_head_alone(project):
    scene, head = run_fit(project, deform_target="NEW_OBJECT")
    settings = scene.facesynth
    assert head.data.shape_keys is None
    new = settings.fitted_object
    assert new is not None and new != head and len(new.data.vertices) == len(head.data.vertices)
    error = surface_error_cm(head, project, fitted_frame_to_truth(scene, project), local_vertices(new))
    assert error < SURFACE_CM, error  # the same fitted shape as the shape key's


def test_a_new_object_fit_after_a_shape_key_fit_leaves_the_head_and_reuses_its_own_copy(project):
    """Shape Key, New Object, Shape Key, New Object: the head keeps its mesh and its "FaceSynth
    Fit" key throughout, the first New Object fit makes one new object with the fitted shape and
    the second rewrites that same object (no second copy, never the head); undo removes it."""
    scene, head = run_fit(project)                                # Shape Key (the default)
    mesh_name = head.data.name
    keys = [k.name for k in head.data.shape_keys.key_blocks]
    fit_key = key_vertices(head)
    objects = {o.name for o in bpy.data.objects}

    def head_is_untouched():
        head = bpy.data.objects["Head"]
        assert head.data.name == mesh_name and head.data.shape_keys is not None
        assert [k.name for k in head.data.shape_keys.key_blocks] == keys
        np.testing.assert_allclose(key_vertices(head), fit_key, atol=1e-6)  # the same fit, rerun
        return head

    bpy.ops.ed.undo_push(message="shape key fit")
    assert bpy.ops.facesynth.fit("EXEC_DEFAULT", True, deform_target="NEW_OBJECT") == {"FINISHED"}
    head = head_is_untouched()
    copy = bpy.context.scene.facesynth.fitted_object
    assert copy is not None and copy != head and copy.data.shape_keys is None
    assert {o.name for o in bpy.data.objects} == objects | {copy.name}
    scene = bpy.context.scene
    error = surface_error_cm(head, project, fitted_frame_to_truth(scene, project), local_vertices(copy))
    assert error < SURFACE_CM, error
    copy_name = copy.name

    bpy.ops.ed.undo()                                             # the copy goes, the head stays
    head = head_is_untouched()
    assert {o.name for o in bpy.data.objects} == objects
    assert bpy.context.scene.facesynth.fitted_object == head
    bpy.ops.ed.redo()
    assert bpy.context.scene.facesynth.fitted_object.name == copy_name

    assert bpy.ops.facesynth.fit(deform_target="SHAPE_KEY") == {"FINISHED"}
    assert bpy.context.scene.facesynth.fitted_object == head_is_untouched()
    bpy.data.objects[copy_name].data.vertices[0].co.x += 5.0      # so that a rewrite shows
    assert bpy.ops.facesynth.fit(deform_target="NEW_OBJECT") == {"FINISHED"}
    head = head_is_untouched()
    copy = bpy.context.scene.facesynth.fitted_object
    assert copy.name == copy_name and {o.name for o in bpy.data.objects} == objects | {copy_name}
    np.testing.assert_allclose(local_vertices(copy), fit_key, atol=1e-4)  # rewritten with the fit
    assert len(bpy.data.meshes) == len({o.data.name for o in bpy.data.objects if o.type == "MESH"})


def test_fit_polls_the_head_it_fits_and_names_it(project, capfd):
    """Two heads, the Head field on a new one without photos: with that one active the poll
    names it; with the photographed head active (the artist clicks it) Fit is not greyed out for
    the other head, fits the active one, says which, and the Head field follows it."""
    scene, head = run_inputs(project)
    ben = import_head(project["mesh"], name="Ben")
    scene.facesynth.head = ben                                    # the panel's Head field
    bpy.context.view_layer.objects.active = ben
    assert not bpy.ops.facesynth.fit.poll()
    with pytest.raises(RuntimeError, match="Ben: import photos first"):
        bpy.ops.facesynth.fit()
    bpy.context.view_layer.objects.active = head
    assert bpy.ops.facesynth.fit.poll()
    capfd.readouterr()
    assert bpy.ops.facesynth.fit() == {"FINISHED"}
    assert "FaceSynth Fit" in head.data.shape_keys.key_blocks and ben.data.shape_keys is None
    assert scene.facesynth.head == head and not len(ben.facesynth.photo_sets)
    out, err = capfd.readouterr()
    assert "Fitted Head: 3 cameras" in out + err


def keep_first_points(photo, n):
    """Remove all but the first ``n`` points of a photo (an artist midway through clicking it)."""
    names = [p.name for p in photo.points]
    for name in names[n:]:
        photo.points.remove(photo.points.find(name))
    return names[:n], names[n:]


@pytest.mark.parametrize("placed", [2, 5])
def test_a_photo_with_too_few_points_is_left_out_with_a_warning(project, capfd, placed):
    """2 or 5 of 24 points on left.png (the core's first stage needs 6 on each photo): the fit
    runs on front and right, the warning names left.png and how many points it has and needs,
    and left.png gets no camera."""
    scene, head = run_inputs(project)
    settings = scene.facesynth
    keep_first_points(settings.photos["left.png"], placed)
    capfd.readouterr()
    assert bpy.ops.facesynth.fit() == {"FINISHED"}
    out, err = capfd.readouterr()
    warning = [line for line in (out + err).splitlines() if "left.png" in line]
    assert len(warning) == 1 and "left out of the fit" in warning[0] and "at least 6" in warning[0] \
        and f"left.png has {placed}" in warning[0], out + err
    assert "Fitted Head: 2 cameras" in out + err
    assert not settings.photos["left.png"].fitted and settings.photos["left.png"].camera is None
    fit_module = addon("facesynth_addon.operators.fit")
    for name in ("front.png", "right.png"):  # the two it ran on land their own clicks
        photo = settings.photos[name]
        assert photo.fitted and photo.camera is not None
        local = np.array([settings.features[p.name].empty.location[:] for p in photo.points])
        clicks = np.array([p.co[:] for p in photo.points])
        assert np.abs(fit_module.core_camera(photo).project(local) - clicks).max() < TWO_VIEW_PX
    assert "FaceSynth Fit" in head.data.shape_keys.key_blocks


def test_a_photo_the_fit_cannot_pose_is_left_out_with_a_warning(project, capfd):
    """left.png keeps 8 points: 3 initial features and 5 others that no other photo shows (removed
    from front and right). The core's first stage poses a photo from its initial features and
    those it shares, at least 6, and would refuse the whole fit ("too few shared features"); the
    add-on leaves left.png out with the warning, as a photo with too few points, and fits the
    other two."""
    scene, head = run_inputs(project)
    settings = scene.facesynth
    left = settings.photos["left.png"]
    names = [p.name for p in left.points]
    assert not any(f.initial for f in settings.features)  # (then all are: the core's default)
    for name in names[:8]:  # the first stage's features: on every photo
        settings.features[name].initial = True
    keep = names[:3] + names[8:13]
    for name in names:
        if name not in keep:
            left.points.remove(left.points.find(name))
    for photo in (settings.photos["front.png"], settings.photos["right.png"]):
        for name in keep[3:]:
            if photo.points.find(name) >= 0:
                photo.points.remove(photo.points.find(name))
    capfd.readouterr()
    assert bpy.ops.facesynth.fit() == {"FINISHED"}
    out, err = capfd.readouterr()
    warning = [line for line in (out + err).splitlines() if "left.png" in line]
    assert len(warning) == 1 and "Cannot be posed yet, left out of the fit" in warning[0] \
        and "left.png has 3" in warning[0], out + err
    assert "Fitted Head: 2 cameras" in out + err
    assert not left.fitted and left.camera is None
    assert settings.photos["front.png"].fitted and settings.photos["right.png"].fitted


def test_a_fit_error_from_the_core_names_the_photo_set_not_a_file(project):
    """The points of front.png all on one line: the core refuses the degenerate pose. In Blender
    there is no points.json: the message names the photo set and the head, and the photo."""
    scene, head = run_inputs(project)
    photo = scene.facesynth.photos["front.png"]
    for i, point in enumerate(photo.points):
        point.co = (100.0 + 10.0 * i, 200.0)
    with pytest.raises(RuntimeError, match=r"\(points of Head\).*front.png.*collinear") as error:
        bpy.ops.facesynth.fit()
    assert "points.json" not in str(error.value)
    assert not scene.facesynth.fitted


def test_fit_with_too_few_points_names_the_missing_ones(project, tmp_path):
    """Leaving the sparse photos out would leave one photo: the fit needs two, so it is an error
    naming the first sparse photo and the features missing there, and nothing is made."""
    scene, head = run_inputs(project)
    photo = scene.facesynth.photos["left.png"]
    keep, removed = keep_first_points(photo, 2)
    keep_first_points(scene.facesynth.photos["right.png"], 3)
    objects = sorted(o.name for o in bpy.data.objects)
    with pytest.raises(RuntimeError, match=r"left.png: only 2 .* missing there: .*Studio.Point-") as error:
        bpy.ops.facesynth.fit()
    named = set(re.findall(r"Studio\.Point-\d\d", str(error.value).split("missing there:")[1]))
    assert named and named <= set(removed)  # the missing ones, not the two still placed
    assert sorted(o.name for o in bpy.data.objects) == objects  # nothing half-made
    assert not scene.facesynth.fitted and head.data.shape_keys is None
    assert [p.name for p in photo.points] == keep


def test_fit_reports_modifiers_and_uses_the_mesh_without_them(project, capfd):
    scene, head = run_inputs(project)
    head.modifiers.new("Smooth it", "SUBSURF")
    assert bpy.ops.facesynth.fit() == {"FINISHED"}
    out, err = capfd.readouterr()
    assert "Smooth it" in out + err and "without them" in out + err
    assert len(head.data.shape_keys.key_blocks["FaceSynth Fit"].data) == len(head.data.vertices)


# -- nothing lost ----------------------------------------------------------------------------------

def test_save_and_reload_keeps_cameras_results_and_the_shape_key(project, tmp_path):
    scene, head = run_fit(project)
    settings = scene.facesynth
    cameras = {p.name: (np.array(p.camera.matrix_world), p.camera.data.lens, p.camera.data.shift_x, p.rms_px)
               for p in settings.photos}
    features = {f.name: (tuple(f.empty.location), f.rms_px) for f in settings.features if f.empty}
    key = np.array([v.co[:] for v in list(head.data.shape_keys.key_blocks["FaceSynth Fit"].data)[::500]])
    report = json.loads(settings.fit_report)
    blend = tmp_path / "fitted.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    settings = bpy.context.scene.facesynth
    assert settings.fitted and json.loads(settings.fit_report) == report
    for p in settings.photos:
        M, lens, shift, rms = cameras[p.name]
        np.testing.assert_allclose(np.array(p.camera.matrix_world), M, atol=1e-6)
        assert (p.camera.data.lens, p.camera.data.shift_x, p.rms_px) == (lens, shift, rms)
    assert {f.name: (tuple(f.empty.location), f.rms_px) for f in settings.features if f.empty} == features
    head = settings.head
    again = np.array([v.co[:] for v in list(head.data.shape_keys.key_blocks["FaceSynth Fit"].data)[::500]])
    np.testing.assert_array_equal(again, key)
    # The workflow continues: a refit after reopening runs.
    assert bpy.ops.facesynth.fit() == {"FINISHED"}


def test_undo_restores_the_scene_before_the_fit(project):
    scene, head = run_inputs(project)
    bpy.ops.ed.undo_push(message="inputs")
    before = _state(bpy.context.scene) + (bpy.context.scene.facesynth.fitted,)
    assert bpy.ops.facesynth.fit("EXEC_DEFAULT", True) == {"FINISHED"}
    assert bpy.data.objects["Head"].data.shape_keys is not None
    bpy.ops.ed.undo()
    assert _state(bpy.context.scene) + (bpy.context.scene.facesynth.fitted,) == before
    assert bpy.data.objects["Head"].data.shape_keys is None
    assert not [o for o in bpy.data.objects if o.name.startswith("FaceSynth Camera")]
    bpy.ops.ed.redo()
    assert bpy.context.scene.facesynth.fitted


def test_cycles_render_from_a_fitted_camera_puts_markers_where_the_core_projects(project, tmp_path):
    """Small emission spheres at the feature empties, rendered through the fitted front camera:
    each blob's centre lands within 1 px of the core's projection of the fitted point."""
    scene, head = run_fit(project)
    settings = scene.facesynth
    photo = settings.photos["front.png"]
    camera = addon("facesynth_addon.operators.fit").core_camera(photo)
    names = [f.name for f in settings.features if f.empty is not None]
    local = np.array([settings.features[n].empty.location[:] for n in names])
    expected = camera.project(local)
    chosen = []  # well separated markers only, so each window holds one blob
    for i in np.argsort(expected[:, 1]):
        if all(np.linalg.norm(expected[i] - expected[j]) > 2 * WINDOW + 2 for j in chosen) and \
                WINDOW < expected[i, 0] < W - WINDOW and WINDOW < expected[i, 1] < H - WINDOW:
            chosen.append(i)
    assert len(chosen) >= 6
    mat = bpy.data.materials.new("Marker")
    if mat.node_tree is None:  # Blender 5.0 makes it already; 4.x on use_nodes
        mat.use_nodes = True
    nodes = mat.node_tree.nodes
    nodes.clear()
    emission = nodes.new("ShaderNodeEmission")
    emission.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    out = nodes.new("ShaderNodeOutputMaterial")
    mat.node_tree.links.new(emission.outputs[0], out.inputs["Surface"])
    for obj in scene.objects:
        obj.hide_render = True
    radius = 0.4 * float(np.linalg.norm(head.matrix_world.to_scale())) / np.sqrt(3.0)  # 0.4 cm: ~4 px
    for i in chosen:
        bpy.ops.mesh.primitive_uv_sphere_add(radius=radius, segments=16, ring_count=8,
                                             location=settings.features[names[i]].empty.matrix_world.translation)
        bpy.context.active_object.data.materials.append(mat)
    cycles_settings(scene, samples=16)
    assert bpy.ops.facesynth.view_photo(index=list(settings.photos).index(photo)) == {"FINISHED"}
    assert (scene.render.resolution_x, scene.render.resolution_y) == (W, H)
    render(scene, photo.camera, tmp_path / "markers.png", W, H)
    image = bpy.data.images.load(str(tmp_path / "markers.png"))
    pix = np.empty(W * H * image.channels, dtype=np.float32)
    image.pixels.foreach_get(pix)
    grey = pix.reshape(H, W, image.channels)[::-1, :, 0]  # top row first
    for i in chosen:
        x0, y0 = np.floor(expected[i]).astype(int)
        ys, xs = np.mgrid[y0 - WINDOW:y0 + WINDOW + 1, x0 - WINDOW:x0 + WINDOW + 1]
        w = grey[ys, xs]
        assert w.sum() > 1.0, names[i]
        centre = np.array([(w * (xs + 0.5)).sum(), (w * (ys + 0.5)).sum()]) / w.sum()
        assert np.linalg.norm(centre - expected[i]) < 1.0, (names[i], centre, expected[i])


def test_fit_without_deform_makes_cameras_but_leaves_the_mesh(project):
    scene, head = run_inputs(project)
    before = local_vertices(head)
    assert bpy.ops.facesynth.fit(deform=False) == {"FINISHED"}
    assert head.data.shape_keys is None and scene.facesynth.fitted
    assert np.array_equal(local_vertices(head), before)  # not one vertex written
    check_cameras(scene, head, project)                  # the cameras are fitted all the same


def test_fit_refuses_a_non_uniform_scale_before_any_work(project, capfd):
    scene, head = run_inputs(project)
    head.scale = (1.0, 1.0, 2.0)
    with pytest.raises(RuntimeError, match="non-uniform scale"):
        bpy.ops.facesynth.fit()
    assert not scene.facesynth.fitted


def test_points_not_bound_to_the_head_are_left_out_with_a_warning(project, capfd):
    scene, head = run_inputs(project)
    scene.facesynth.photos[0].points.add().name = "only_in_this_studio"
    capfd.readouterr()
    assert bpy.ops.facesynth.fit() == {"FINISHED"}
    out, err = capfd.readouterr()
    assert "only_in_this_studio" in out + err and "not bound" in out + err
    assert "only_in_this_studio" not in json.loads(scene.facesynth.fit_report).get("features", {})


def test_render_resolution_follows_the_photo_until_the_artist_sets_their_own(project):
    scene, head = run_fit(project)
    photo = scene.facesynth.photos["left.png"]
    assert scene.facesynth_follow_resolution
    assert (scene.render.resolution_x, scene.render.resolution_y) == (photo.width, photo.height)
    # the artist's own size: kept when another photo's camera becomes active, and the option goes off
    scene.render.resolution_x, scene.render.resolution_y = 1920, 1080
    scene.camera = photo.camera  # not through the panel: as Ctrl+Numpad 0 would
    bpy.context.view_layer.update()
    assert (scene.render.resolution_x, scene.render.resolution_y) == (1920, 1080)
    assert not scene.facesynth_follow_resolution
    assert bpy.ops.facesynth.view_photo(index=0) == {"FINISHED"}
    assert (scene.render.resolution_x, scene.render.resolution_y) == (1920, 1080)
    # turned back on, the photo camera's size takes over again (whichever way it was made active)
    scene.facesynth_follow_resolution = True
    bpy.context.view_layer.update()
    assert (scene.render.resolution_x, scene.render.resolution_y) == (photo.width, photo.height)
    assert scene.facesynth_follow_resolution


def test_a_bad_click_shows_as_the_worst_point_and_a_refit_after_fixing_it_recovers(project):
    scene, head = run_inputs(project)
    settings = scene.facesynth
    photo = settings.photos["front.png"]
    point = photo.points["Studio.Point-31"]
    good = tuple(point.co)
    point.co = (good[0] + 25.0, good[1] - 20.0)  # a slip of the mouse
    assert bpy.ops.facesynth.fit() == {"FINISHED"}
    assert photo.worst_feature == "Studio.Point-31" and photo.worst_px > 5.0
    assert max(settings.features, key=lambda f: f.rms_px).name == "Studio.Point-31"
    point.co = good
    assert bpy.ops.facesynth.fit() == {"FINISHED"}
    assert photo.worst_px < 0.94 and settings.fit_rms_px < 0.40  # as without the slip: 0.627 px, 0.270 px


def test_a_refit_without_a_features_clicks_drops_its_empty(project):
    scene, head = run_fit(project)
    settings = scene.facesynth
    name = "Studio.Point-31"
    assert settings.features[name].empty is not None
    n_objects = len(bpy.data.objects)
    for photo in settings.photos:
        photo.points.remove(photo.points.find(name))
    assert bpy.ops.facesynth.fit() == {"FINISHED"}
    assert settings.features[name].empty is None and settings.features[name].rms_px < 0
    assert f"FaceSynth Feature {name}" not in bpy.data.objects and len(bpy.data.objects) == n_objects - 1
    assert all(f.empty is not None for f in settings.features if f.name != name and f.rms_px >= 0)


def test_a_photo_without_points_yet_is_left_out_with_a_warning(project, tmp_path, capfd):
    import shutil

    scene, head = run_inputs(project)
    shutil.copy(project["photos"] / "front.png", tmp_path / "unclicked.png")
    assert bpy.ops.facesynth.import_photos(directory=str(tmp_path), files=[{"name": "unclicked.png"}]) == {"FINISHED"}
    bpy.context.view_layer.objects.active = head
    capfd.readouterr()
    assert bpy.ops.facesynth.fit() == {"FINISHED"}
    out, err = capfd.readouterr()
    assert "unclicked.png" in out + err
    settings = scene.facesynth
    assert not settings.photos["unclicked.png"].fitted and settings.photos["unclicked.png"].camera is None
    assert all(settings.photos[n].fitted and settings.photos[n].camera for n in project["names"])
    # The cameras went to the right photos: each still lands its own photo's clicks.
    fit_module = addon("facesynth_addon.operators.fit")
    for name in project["names"]:
        photo = settings.photos[name]
        local = np.array([settings.features[p.name].empty.location[:] for p in photo.points])
        clicks = np.array([p.co[:] for p in photo.points])
        assert np.abs(fit_module.core_camera(photo).project(local) - clicks).max() < 0.91  # 0.61 measured


def test_fit_bake_and_cylindrical_uvs_wait_for_object_mode(project):
    """In Edit Mode the mesh's data lag behind the edit (its UVs read as empty) and a shape key
    or UVs written then are overwritten on leaving it: the operators say so instead."""
    scene, head = run_fit(project)
    bpy.context.view_layer.objects.active = head
    assert bpy.ops.object.mode_set(mode="EDIT") == {"FINISHED"}
    for op in (bpy.ops.facesynth.fit, bpy.ops.facesynth.bake_texture, bpy.ops.facesynth.cylindrical_uvs):
        assert not op.poll()
        with pytest.raises(RuntimeError, match="Leave Edit Mode"):
            op()
    assert bpy.ops.object.mode_set(mode="OBJECT") == {"FINISHED"}
    assert [k.name for k in head.data.shape_keys.key_blocks] == ["Basis", "FaceSynth Fit"]
    assert bpy.ops.facesynth.fit.poll() and bpy.ops.facesynth.bake_texture.poll()


def test_bindings_of_another_mesh_are_one_short_line(project):
    """Landmarks of the ICT head with a cube's mesh in the head: refused, naming a few of the
    features and how many in all, not every one (a status-bar line)."""
    scene, head = run_inputs(project)
    bpy.ops.mesh.primitive_cube_add()
    head.data = bpy.context.active_object.data  # the head's bindings, another mesh's vertices
    bpy.context.view_layer.objects.active = head
    outside = sum(v >= 8 for v in project["landmark_map"].values())
    assert outside > 12
    with pytest.raises(RuntimeError, match=rf"outside Head's 8 vertices .*Studio\.Point-.* \.\.\. \({outside} in all\)") as error:
        bpy.ops.facesynth.fit()
    assert str(error.value).count("Studio.Point-") == 12 and len(str(error.value)) < 400
    assert not scene.facesynth.fitted


def test_a_head_deleted_from_the_scene_is_refused_by_name_not_worked_on(project):
    # X > Delete leaves the object alive in the Head field, in no scene: fitting, baking, aligning
    # or refining it would change something nobody sees.
    scene, head = run_fit(project)
    name = head.name
    for obj in scene.objects:
        obj.select_set(obj == head)
    bpy.context.view_layer.objects.active = head
    assert bpy.ops.object.delete() == {"FINISHED"}
    assert scene.facesynth.head is not None and not scene.facesynth.head.users_scene
    for operator in (bpy.ops.facesynth.fit, bpy.ops.facesynth.bake_texture, bpy.ops.facesynth.align_cameras,
                     bpy.ops.facesynth.refine_to_photos):
        try:
            result = operator()
        except RuntimeError as error:
            assert f"{name} is in no scene" in str(error), (operator, error)
        else:
            raise AssertionError(f"{operator} ran on the deleted head: {result}")
