"""Expressions in real headless bpy (issue 11): photo sets per head, capture into shape keys with
the fitted neutral as Basis, the L/R split, save / reload / switch / refit, undo, bad input.

The person and their sessions are ``expression_scene``'s (ICT identity000 with FaceKit shapes,
rendered with Cycles, the head moved between sessions). The captured keys are checked against the
core run on the same files by the test itself, and against the person's true expressions.
"""
import json

import numpy as np
import pytest

import bpy

import expression_scene as es
from expression_scene import addon, evaluated_vertices

pytestmark = pytest.mark.shared_data

#: Median error (cm) of the captured displacement over the vertices the expression moves by more
#: than 1 mm: measured 0.214 (smile, median motion 0.295) and 0.508 (jaw, motion 1.975) with 68
#: iBUG features, 3 photos a session, 0.5 px; held at about 1.4x. Sparse features see the mouth
#: corners of a smile but little of the cheeks (issue 11's benchmark has the full comparison).
ERROR_CM = {"smile": 0.30, "jaw": 0.75}
#: ... and over the vertices that do not move (within 1 mm): measured 0.249 (smile), 0.157 (jaw),
#: 0.261 (the smile through the fixed rig): feature noise (0.5 px is about 0.6 mm at 70 cm, more
#: in depth with three views) spread by the deformation. Held at about 1.5x.
STATIC_CM = {"smile": 0.37, "jaw": 0.24, "rig": 0.39}
#: ... the smile captured with one of its three photos left out (3 points on it), over the moving
#: vertices: measured 0.212 cm (0.214 from all three); held at about 1.5x.
AGAIN_CM = 0.32


@pytest.fixture(scope="session")
def core_results(expression_project):
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.wm.obj_import(filepath=str(expression_project["mesh"]))
    head = bpy.context.view_layer.objects.active
    return es.core_capture(expression_project, head)


@pytest.fixture(scope="session")
def captured_blend(expression_project, tmp_path_factory):
    """The person fitted and both expressions captured, saved once."""
    scene, head = es.fitted_person(expression_project)
    path = tmp_path_factory.mktemp("captured") / "person.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return path


def open_captured(captured_blend):
    bpy.ops.wm.open_mainfile(filepath=str(captured_blend))
    return bpy.context.scene, bpy.data.objects["Head"]


def key_values(head, **values):
    for key in head.data.shape_keys.key_blocks[1:]:
        key.value = values.get(key.name, 0.0)


def captured_and_true(head, expression_project, key, expression):
    """(the displacement shape key ``key`` at 1 gives the head, in the truth's frame through the
    neutral fit's similarity only (no alignment of the expression itself), the true displacement
    of ``expression``), both (V, 3), cm; the keys are left at 0."""
    neutral_set = head.facesynth.photo_sets["neutral"]
    points3d = {n: np.array(x) for n, x in json.loads(neutral_set.fit_points3d).items()}
    c, Q, _ = es.to_truth_frame(expression_project, points3d)
    key_values(head)
    fitted = evaluated_vertices(head)
    key_values(head, **{key: 1.0})
    captured = c * (evaluated_vertices(head) - fitted) @ Q.T
    key_values(head)
    truth = expression_project["truth"]
    return captured, truth[expression] - truth["neutral"]


def test_each_expression_at_value_1_is_the_core_capture_and_the_basis_the_fitted_neutral(
        captured_blend, core_results, expression_project):
    scene, head = open_captured(captured_blend)
    keys = head.data.shape_keys.key_blocks
    assert [k.name for k in keys] == ["Basis", "FaceSynth Generic", "smile", "jaw"]
    size = float(np.ptp(core_results["neutral"], axis=0).max())
    key_values(head)
    np.testing.assert_allclose(evaluated_vertices(head), core_results["neutral"], atol=1e-5 * size)
    for name in ("smile", "jaw"):
        assert (keys[name].slider_min, keys[name].slider_max) == (-1.0, 2.0)
        assert keys[name].relative_key == keys["Basis"]
        key_values(head, **{name: 1.0})
        # the core on the same files; the add-on's cameras pass through float32 properties
        np.testing.assert_allclose(evaluated_vertices(head), core_results[name].vertices, atol=2e-4 * size)
    key_values(head, **{"FaceSynth Generic": 1.0})  # the generic head is kept
    np.testing.assert_allclose(evaluated_vertices(head), es.obj_vertices(expression_project["mesh"]), atol=1e-4)
    key_values(head)
    smile = head.facesynth.photo_sets["smile"]
    assert smile.captured and smile.kind == "EXPRESSION" and smile.rigid_features
    # with new cameras the head's turn is the cameras' as well: only the cameras carry it
    assert all(p.fitted and p.camera.name in smile.collection.objects for p in smile.photos)
    assert smile.photos[0].camera.name == "FaceSynth Head smile Camera front.png"
    assert scene.facesynth.head == head


def test_captured_expressions_resemble_the_true_ones(captured_blend, expression_project):
    """(captured - fitted neutral) against (true expression - true neutral), in the truth's frame
    through the neutral fit's similarity only (no alignment of the expression itself)."""
    scene, head = open_captured(captured_blend)
    errors = {}
    for name in ("smile", "jaw"):
        captured, true = captured_and_true(head, expression_project, name, name)
        moving = np.linalg.norm(true, axis=1) > 0.1
        error = np.median(np.linalg.norm(captured - true, axis=1)[moving])
        motion = np.median(np.linalg.norm(true, axis=1)[moving])
        static = np.median(np.linalg.norm(captured - true, axis=1)[~moving])
        print(f"{name}: median error {error:.3f} cm over {moving.sum()} moving vertices (motion {motion:.3f} cm), "
              f"{static:.3f} cm over the {(~moving).sum()} static ones")
        errors[name] = (error, motion, static)
    assert all(e < ERROR_CM[n] and s < STATIC_CM[n] for n, (e, m, s) in errors.items()), errors
    assert all(e < 0.8 * m for n, (e, m, s) in errors.items()), errors  # far better than no expression


def test_save_reload_switch_sets_hides_the_others_and_refit_keeps_the_expressions(captured_blend):
    scene, head = open_captured(captured_blend)
    head_state = head.facesynth
    assert [s.name for s in head_state.photo_sets] == ["neutral", "smile", "jaw"]
    assert head_state.photo_sets["jaw"].collection.hide_viewport is False  # the last captured is active
    assert bpy.ops.facesynth.set_active_photo_set(name="neutral") == {"FINISHED"}
    shown = {s.name: not s.collection.hide_viewport for s in head_state.photo_sets}
    assert shown == {"neutral": True, "smile": False, "jaw": False}
    assert scene.camera in {p.camera for p in head_state.photo_sets["neutral"].photos}
    assert all(p.plane.name in head_state.photo_sets["neutral"].collection.objects
               for p in head_state.photo_sets["neutral"].photos)
    keys = head.data.shape_keys.key_blocks
    bridge = addon("facesynth_addon.bridge")
    offsets = {n: bridge.shape_key_coordinates(keys[n]) - bridge.shape_key_coordinates(keys["Basis"])
               for n in ("smile", "jaw")}
    generic = bridge.shape_key_coordinates(keys["FaceSynth Generic"])
    photo = head_state.photo_sets["neutral"].photos[0]
    photo.points[0].co = (photo.points[0].co[0] + 2.0, photo.points[0].co[1])  # refit with one click moved
    before = bridge.shape_key_coordinates(keys["Basis"])
    assert bpy.ops.facesynth.fit() == {"FINISHED"}
    after = bridge.shape_key_coordinates(keys["Basis"])
    assert np.abs(after - before).max() > 1e-4  # the neutral did change
    assert [k.name for k in keys] == ["Basis", "FaceSynth Generic", "smile", "jaw"]
    for name, offset in offsets.items():  # each expression keeps its offsets from the Basis
        np.testing.assert_allclose(bridge.shape_key_coordinates(keys[name]) - after, offset, atol=1e-4)
    np.testing.assert_allclose(bridge.shape_key_coordinates(keys["FaceSynth Generic"]), generic, atol=1e-6)
    # the refit started from the generic head, not from the earlier fit
    assert bpy.ops.facesynth.set_active_photo_set(name="smile") == {"FINISHED"}
    assert head_state.photo_sets["smile"].collection.hide_viewport is False
    assert scene.facesynth.photo_set == head_state.photo_sets["smile"]
    assert bpy.ops.facesynth.capture_expression() == {"FINISHED"}  # recapture on the new neutral
    assert [k.name for k in keys] == ["Basis", "FaceSynth Generic", "smile", "jaw"]


def test_split_sums_to_the_expression_and_falls_off_across_the_midline(captured_blend):
    scene, head = open_captured(captured_blend)
    scene.facesynth.split_falloff = 0.2
    assert bpy.ops.facesynth.split_expression(name="smile") == {"FINISHED"}
    keys = head.data.shape_keys.key_blocks
    bridge = addon("facesynth_addon.bridge")
    basis = bridge.shape_key_coordinates(keys["Basis"])
    full, left, right = (bridge.shape_key_coordinates(keys[n]) - basis for n in ("smile", "smile_L", "smile_R"))
    np.testing.assert_allclose(left + right, full, atol=1e-5)
    assert (keys["smile_L"].slider_min, keys["smile_L"].slider_max) == (-1.0, 2.0)
    # No left/right pairs among the iBUG names: the midline is the head's local x = 0 and the
    # person's left is +x (the ICT head looks along +z, y up); the falloff is 0.2 of its width.
    width = 0.2 * np.ptp(basis[:, 0])
    x = basis[:, 0]
    moving = np.linalg.norm(full, axis=1) > 1e-3
    far_left, far_right = moving & (x > width / 2), moving & (x < -width / 2)
    assert far_left.sum() > 100 and far_right.sum() > 100
    np.testing.assert_allclose(left[far_left], full[far_left], atol=1e-5)
    np.testing.assert_allclose(left[far_right], 0.0, atol=1e-5)
    np.testing.assert_allclose(right[far_left], 0.0, atol=1e-5)
    middle = moving & (np.abs(x) < width / 2)
    share = np.linalg.norm(left[middle], axis=1) / np.linalg.norm(full[middle], axis=1)
    order = np.argsort(x[middle])
    assert np.all(np.diff(share[order]) > -1e-3)  # rises across the midline, left of the person
    assert share[order][0] < 0.2 and share[order][-1] > 0.8
    assert abs(np.interp(0.0, x[middle][order], share[order]) - 0.5) < 0.1
    # Each split key's share as a vertex group, for its colour (the texture blend's region there).
    assert head["facesynth_split_of"].to_dict() == {"smile_L": ["smile", "FaceSynth Split smile_L"],
                                                    "smile_R": ["smile", "FaceSynth Split smile_R"]}
    group_l, group_r = (head.vertex_groups[f"FaceSynth Split smile_{s}"] for s in "LR")
    for i in np.flatnonzero(middle)[::max(1, middle.sum() // 20)]:
        w = share[np.searchsorted(np.flatnonzero(middle), i)]
        try:
            got = group_l.weight(int(i))
        except RuntimeError:  # not in the group: weight 0
            got = 0.0
        assert abs(got - w) < 0.02, (i, got, w)
    assert abs(group_r.weight(int(np.flatnonzero(far_right)[0])) - 1.0) < 1e-6


def test_two_heads_in_one_blend_share_no_generated_data(expression_project, tmp_path):
    scene, first = es.fitted_person(expression_project, expressions=("smile",), head_name="Ann")
    assert bpy.ops.facesynth.bake_texture(resolution=32) == {"FINISHED"}  # the smile's texture
    assert first.active_material.name != "FaceSynth Ann smile"  # waits for the blend (issue 12)
    textures, coverages = first["facesynth_expression_textures"], first["facesynth_expression_coverages"]
    assert textures["smile"] == "FaceSynth Ann smile Texture"  # what facesynth.expression_material reads
    assert bpy.data.images[coverages["smile"]].colorspace_settings.name == "Non-Color"
    assert bpy.ops.facesynth.set_active_photo_set(name="neutral") == {"FINISHED"}
    assert bpy.ops.facesynth.bake_texture(resolution=32, view_dependent="ON") == {"FINISHED"}
    bpy.ops.wm.obj_import(filepath=str(expression_project["mesh"]))
    second = bpy.context.view_layer.objects.active
    second.name = "Bob"
    scene.facesynth.head = second  # the artist picks the head to work on (the panel's Head field)
    es.add_session(expression_project, "neutral", second)  # the same file names (front.png, ...)
    assert bpy.ops.facesynth.import_landmarks(filepath=str(expression_project["landmarks_path"]),
                                              object="Bob") == {"FINISHED"}
    assert len(second.facesynth.photo_sets[0].photos) == 3 and len(first.facesynth.photo_sets) == 2
    assert bpy.ops.facesynth.fit() == {"FINISHED"}
    assert bpy.ops.facesynth.bake_texture(resolution=32, view_dependent="ON") == {"FINISHED"}
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "two.blend"))
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "two.blend"))
    ann, bob = bpy.data.objects["Ann"].facesynth, bpy.data.objects["Bob"].facesynth

    def generated(head_state):
        out = {"objects": set(), "materials": set(), "images": set(), "groups": set(), "collections": set()}
        for photo_set in head_state.photo_sets:
            out["collections"].add(photo_set.collection.name)
            for photo in photo_set.photos:
                out["objects"] |= {o.name for o in (photo.plane, photo.camera) if o is not None}
                out["materials"] |= {m.name for m in photo.plane.data.materials}
                out["images"].add(photo.image.name)
            if photo_set.material is not None:
                out["materials"].add(photo_set.material.name)
                out["images"] |= {n.image.name for n in photo_set.material.node_tree.nodes
                                  if getattr(n, "image", None) is not None}
            if photo_set.view_group is not None:
                out["groups"].add(photo_set.view_group.name)
        out["objects"] |= {f.empty.name for f in head_state.features if f.empty is not None}
        return out

    a, b = generated(ann), generated(bob)
    for kind in a:
        assert a[kind] and b[kind], kind
        assert not a[kind] & b[kind], (kind, a[kind] & b[kind])
    assert len(a["objects"]) == 2 * 6 + 68 and len(b["objects"]) == 6 + 68
    assert bpy.data.objects["Ann"].data.shape_keys.key_blocks.get("smile") is not None
    assert bpy.data.objects["Bob"].data.shape_keys.key_blocks.get("smile") is None
    assert bpy.data.materials["FaceSynth Ann neutral"] != bpy.data.materials["FaceSynth Bob neutral"]
    # each head's neutral photos are its own, though read from the same files
    assert {p.image for p in ann.photo_sets["neutral"].photos}.isdisjoint({p.image for p in bob.photo_sets[0].photos})


def _undo_check(operator, state_of, **kwargs):
    bpy.ops.ed.undo_push(message="before")
    before = state_of()
    assert operator("EXEC_DEFAULT", True, **kwargs) == {"FINISHED"}
    assert state_of() != before
    bpy.ops.ed.undo()
    assert state_of() == before


def test_undo_of_each_new_operator(captured_blend):
    scene, head = open_captured(captured_blend)

    def sets():
        head_state = bpy.data.objects["Head"].facesynth
        return ([(s.name, len(s.photos), s.collection.hide_viewport if s.collection else None)
                 for s in head_state.photo_sets], head_state.active_set)

    def keys():
        obj = bpy.data.objects["Head"]
        bridge = addon("facesynth_addon.bridge")
        return {k.name: round(float(np.abs(bridge.shape_key_coordinates(k)).sum()), 3)
                for k in obj.data.shape_keys.key_blocks}

    _undo_check(bpy.ops.facesynth.add_photo_set, sets, name="surprise")
    _undo_check(bpy.ops.facesynth.remove_photo_set, sets, index=1)
    _undo_check(bpy.ops.facesynth.set_active_photo_set, sets, name="neutral")
    _undo_check(bpy.ops.facesynth.split_expression, keys, name="jaw")
    photo = bpy.data.objects["Head"].facesynth.photo_sets["jaw"].photos[0]
    photo.points[3].co = (photo.points[3].co[0] + 3.0, photo.points[3].co[1])
    _undo_check(bpy.ops.facesynth.capture_expression, keys)


def test_capture_without_a_neutral_fit_is_refused(expression_project):
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.wm.obj_import(filepath=str(expression_project["mesh"]))
    head = bpy.context.view_layer.objects.active
    assert bpy.ops.facesynth.import_landmarks(filepath=str(expression_project["landmarks_path"])) == {"FINISHED"}
    assert bpy.ops.facesynth.add_photo_set(name="smile") == {"FINISHED"}
    es.add_session(expression_project, "smile", head)
    with pytest.raises(RuntimeError, match="has no fitted neutral: fit its neutral photo set before capturing 'smile'"):
        bpy.ops.facesynth.capture_expression()
    assert head.data.shape_keys is None


def test_another_meshs_points_and_too_few_stable_features_are_refused(captured_blend, expression_project, tmp_path,
                                                                     capfd):
    scene, head = open_captured(captured_blend)
    before = [k.name for k in head.data.shape_keys.key_blocks]
    assert bpy.ops.facesynth.add_photo_set(name="other") == {"FINISHED"}
    data = json.loads((expression_project["folder"] / "smile" / "points.json").read_text())
    for entry in data["photos"]:  # points named for another mesh's feature list
        entry["points"] = {f"Other.{n}": xy for n, xy in entry["points"].items()}
    other = tmp_path / "points.json"
    other.write_text(json.dumps(data))
    directory, files, _ = es.photos_of(expression_project, "smile")
    assert bpy.ops.facesynth.import_photos(directory=directory, files=files) == {"FINISHED"}
    assert bpy.ops.facesynth.import_points(filepath=str(other)) == {"FINISHED"}
    capfd.readouterr()
    with pytest.raises(RuntimeError, match="no photo of 'other' has points on features bound to Head"):
        bpy.ops.facesynth.capture_expression()
    # (the warning before it said "No points on these photos yet", with 68 on each)
    out = capfd.readouterr().out
    assert "No points on these photos yet" not in out
    assert "The points on these photos are on no feature bound to the head" in out and "Other.ibug_" in out
    # the smile's own points, with the artist's rigid set too small
    assert bpy.ops.facesynth.import_points(filepath=str(expression_project["folder"] / "smile" / "points.json")) \
        == {"FINISHED"}
    head.facesynth.photo_sets["other"].rigid_override = "ibug_37, ibug_46"
    with pytest.raises(RuntimeError, match="(?i)stable|rigid"):
        bpy.ops.facesynth.capture_expression()
    assert [k.name for k in head.data.shape_keys.key_blocks] == before
    with pytest.raises(RuntimeError, match="reserved"):
        bpy.ops.facesynth.add_photo_set(name="Basis")
    with pytest.raises(RuntimeError, match="already has a photo set 'smile'"):
        bpy.ops.facesynth.add_photo_set(name="smile")


def test_the_panels_offer_the_sets_capture_split_and_a_palette_of_the_expressions(captured_blend):
    scene, head = open_captured(captured_blend)
    c = addon("facesynth_addon.panels.content")
    sets = c.photo_sets_panel(scene)
    buttons = c.buttons(sets)
    assert [p["name"] for i, p, _ in buttons if i == "facesynth.set_active_photo_set"] == ["neutral", "smile", "jaw"]
    assert ("facesynth.split_expression", {"name": "jaw"}, True) in buttons
    assert any(i == "facesynth.capture_expression" for i, _, _ in buttons)
    jaw = head.facesynth.photo_sets["jaw"]
    shown = {(i.data, i.name) for i, _ in c.walk(sets) if isinstance(i, c.Prop)}
    assert (jaw, "rigid_override") in shown and (jaw, "same_cameras") in shown
    palette = [i for i, _ in c.walk(c.expressions_panel(scene)) if isinstance(i, c.Prop)]
    assert [p.text for p in palette] == ["smile", "jaw"]  # not the generic head's key
    assert all(p.name == "value" and p.data.id_data == head.data.shape_keys for p in palette)


def test_a_fixed_camera_rig_recovers_the_heads_turn_and_factors_it_out(captured_blend, expression_project):
    """The smile again through the neutral's own cameras (``same_cameras``), the head turned 7
    degrees: the capture reports that turn, and the key holds the smile without it."""
    scene, head = open_captured(captured_blend)
    assert bpy.ops.facesynth.add_photo_set(name="rig", same_cameras=True) == {"FINISHED"}
    es.add_session(expression_project, "rig", head)
    assert bpy.ops.facesynth.capture_expression() == {"FINISHED"}
    rig = head.facesynth.photo_sets["rig"]
    print(f"rig: head turned {rig.head_motion_deg:.2f} deg (true 7)")
    assert abs(rig.head_motion_deg - 7.0) < 0.3, rig.head_motion_deg  # measured 7.17
    captured, true = captured_and_true(head, expression_project, "rig", "smile")
    moving = np.linalg.norm(true, axis=1) > 0.1
    error = np.median(np.linalg.norm(captured - true, axis=1)[moving])
    static = np.median(np.linalg.norm(captured - true, axis=1)[~moving])
    print(f"rig: median error {error:.3f} cm moving, {static:.3f} cm static")
    # measured 0.185 moving, 0.261 static: a 7 degree turn left in the key would be ~1.2 cm
    assert error < ERROR_CM["smile"] and static < STATIC_CM["rig"], (error, static)


def test_a_photo_with_too_few_points_is_left_out_of_the_capture_with_a_warning(captured_blend, expression_project,
                                                                             capfd):
    """The smile's points again as a set "again", one photo holding only 3 of them (an artist
    midway through clicking it): the capture runs on the other photos, names the photo it left out,
    and gives about the smile captured from all photos."""
    scene, head = open_captured(captured_blend)
    assert bpy.ops.facesynth.add_photo_set(name="again") == {"FINISHED"}
    directory, files, _ = es.photos_of(expression_project, "smile")
    assert bpy.ops.facesynth.import_photos(directory=directory, files=files) == {"FINISHED"}
    assert bpy.ops.facesynth.import_points(filepath=str(expression_project["folder"] / "smile" / "points.json")) \
        == {"FINISHED"}
    photo_set = head.facesynth.photo_sets["again"]
    sparse = photo_set.photos[0]
    for name in [p.name for p in sparse.points][3:]:
        sparse.points.remove(sparse.points.find(name))
    capfd.readouterr()
    assert bpy.ops.facesynth.capture_expression() == {"FINISHED"}
    out, err = capfd.readouterr()
    assert f"{sparse.name} has 3" in out + err and "left out" in out + err
    assert not sparse.fitted and all(p.fitted for p in photo_set.photos if p != sparse)
    # against the true smile, as test_captured_expressions_resemble_the_true_ones measures it
    captured, true = captured_and_true(head, expression_project, "again", "smile")
    moving = np.linalg.norm(true, axis=1) > 0.1
    error = np.median(np.linalg.norm(captured - true, axis=1)[moving])
    assert error < AGAIN_CM


def test_a_recapture_splits_again_and_a_rebake_reaches_the_expression_blend(captured_blend):
    scene, head = open_captured(captured_blend)
    bridge = addon("facesynth_addon.bridge")
    assert bpy.ops.facesynth.set_active_photo_set(name="smile") == {"FINISHED"}
    assert bpy.ops.facesynth.split_expression(name="smile") == {"FINISHED"}
    keys = head.data.shape_keys.key_blocks
    before = bridge.shape_key_coordinates(keys["smile"])
    # Captured again from moved points: the left and right keys used to keep the old smile's shares.
    photo = head.facesynth.photo_sets["smile"].photos[0]
    for point in list(photo.points)[:6]:
        point.co = (point.co[0] + 4.0, point.co[1])
    assert bpy.ops.facesynth.capture_expression() == {"FINISHED"}
    basis = bridge.shape_key_coordinates(keys["Basis"])
    full = bridge.shape_key_coordinates(keys["smile"]) - basis
    assert np.abs(full - (before - basis)).max() > 0.01
    left, right = (bridge.shape_key_coordinates(keys[n]) - basis for n in ("smile_L", "smile_R"))
    np.testing.assert_allclose(left + right, full, atol=1e-5)
    # A re-bake after the expression blend was made: the blend shows the new bake, not the replaced one.
    assert bpy.ops.facesynth.set_active_photo_set(name="neutral") == {"FINISHED"}
    assert bpy.ops.facesynth.bake_texture(resolution=32, view_dependent="OFF") == {"FINISHED"}
    assert bpy.ops.facesynth.set_active_photo_set(name="smile") == {"FINISHED"}
    assert bpy.ops.facesynth.bake_texture(resolution=32, view_dependent="OFF") == {"FINISHED"}
    assert bpy.ops.facesynth.expression_material() == {"FINISHED"}
    assert bpy.ops.facesynth.bake_texture(resolution=48, view_dependent="OFF") == {"FINISHED"}
    texture = head.facesynth.photo_sets["smile"].texture
    blend = head.material_slots[0].material
    trees = [blend.node_tree] + [n.node_tree for n in blend.node_tree.nodes if n.type == "GROUP" and n.node_tree]
    shown = {n.image for tree in trees for n in tree.nodes if n.type == "TEX_IMAGE" and n.image is not None}
    assert texture in shown and tuple(texture.size) == (48, 48)
    assert not [image.name for image in shown if "(replaced)" in image.name]


def test_refine_to_photos_in_an_expression_set_is_refused(captured_blend):
    # It refined the neutral's key toward the smile's photos and cameras, and said nothing of it.
    scene, head = open_captured(captured_blend)
    assert bpy.ops.facesynth.set_active_photo_set(name="smile") == {"FINISHED"}
    keys_before = [k.name for k in head.data.shape_keys.key_blocks]
    with pytest.raises(RuntimeError, match="refines the neutral head: the active photo set 'smile' is an expression's"):
        bpy.ops.facesynth.refine_to_photos()
    assert [k.name for k in head.data.shape_keys.key_blocks] == keys_before
