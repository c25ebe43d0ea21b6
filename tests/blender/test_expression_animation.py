"""Keying expressions and the head's pose (``facesynth.key_*``), and one action on two heads, in
real headless Blender with the installed extension."""
import math

import bpy
import pytest

from expression_heads import add_head


def _curve(obj, name):
    from bpy_extras import anim_utils

    anim = obj.data.shape_keys.animation_data
    bag = anim_utils.action_get_channelbag_for_slot(anim.action, anim.action_slot)
    return bag.fcurves.find(f'key_blocks["{name}"].value')


def _value_at(obj, name, frame):
    bpy.context.scene.frame_set(int(frame), subframe=frame - int(frame))
    return obj.data.shape_keys.key_blocks[name].value


@pytest.fixture
def head(empty_scene):
    return add_head()


def test_key_one_expression_with_easing_and_undo(head):
    bpy.ops.ed.undo_push(message="before")
    result = bpy.ops.facesynth.key_expression("EXEC_DEFAULT", True, expression="smile_L", frame_start=1,
                                              frame_end=25, interpolation="SINE", easing="EASE_IN_OUT")
    assert result == {"FINISHED"}
    curve = _curve(head, "smile_L")
    assert [tuple(p.co) for p in curve.keyframe_points] == [(1.0, 0.0), (13.0, 1.0), (25.0, 0.0)]
    assert {p.interpolation for p in curve.keyframe_points} == {"SINE"}
    assert {p.easing for p in curve.keyframe_points} == {"EASE_IN_OUT"}
    # Sine ease-in-out from 0 to 1 over frames 1..13: (1 - cos(pi t)) / 2, t the fraction of the way.
    for frame in (4.0, 7.0, 10.0, 16.0, 22.0):
        t = (frame - 1) / 12 if frame <= 13 else (25 - frame) / 12
        assert _value_at(head, "smile_L", frame) == pytest.approx((1 - math.cos(math.pi * t)) / 2, abs=1e-5)
    assert _value_at(head, "jaw_drop", 7) == 0.0      # the other expression is untouched
    bpy.ops.ed.undo()
    head = bpy.data.objects["Head"]
    anim = head.data.shape_keys.animation_data
    assert anim is None or anim.action is None


def test_key_expression_refuses_unknown_names_and_bad_frames(head):
    with pytest.raises(RuntimeError, match="no expression key 'grin'"):
        bpy.ops.facesynth.key_expression(expression="grin")
    with pytest.raises(RuntimeError, match="frames must increase"):
        bpy.ops.facesynth.key_expression(expression="smile_L", frame_start=20, frame_end=10)
    anim = head.data.shape_keys.animation_data
    assert anim is None or anim.action is None      # nothing keyed


def test_a_pulse_keyed_over_an_earlier_one_replaces_the_keys_inside_its_range(head):
    # Keys inside the new range used to stay: 1-25 then 10-40 gave a plateau at 1 from 13 to 25.
    assert bpy.ops.facesynth.key_expression(expression="smile_L", frame_start=1, frame_end=25,
                                            interpolation="LINEAR") == {"FINISHED"}
    assert bpy.ops.facesynth.key_expression(expression="smile_L", frame_start=10, frame_end=40,
                                            interpolation="LINEAR") == {"FINISHED"}
    assert [tuple(p.co) for p in _curve(head, "smile_L").keyframe_points] == [(1.0, 0.0), (10.0, 0.0), (25.0, 1.0),
                                                                            (40.0, 0.0)]
    for frame, want in ((5, 0.0), (13, 0.2), (25, 1.0), (31, 0.6)):   # 0 -> 1 -> 0 over 10-40, straight lines
        assert _value_at(head, "smile_L", frame) == pytest.approx(want, abs=1e-6)
    # A transition over that range replaces what was keyed inside it too.
    assert bpy.ops.facesynth.key_transition(expression_from="jaw_drop", expression_to="smile_L", frame_start=20,
                                            frame_end=30, interpolation="LINEAR") == {"FINISHED"}
    assert [p.co[0] for p in _curve(head, "smile_L").keyframe_points] == [1.0, 10.0, 20.0, 30.0, 40.0]


def test_facesynths_own_keys_are_no_expressions_to_key_or_confine(head):
    head.shape_key_add(name="FaceSynth Generic", from_mix=False)
    with pytest.raises(RuntimeError, match="no expression key 'FaceSynth Generic'.*smile_L, jaw_drop"):
        bpy.ops.facesynth.key_expression(expression="FaceSynth Generic")
    with pytest.raises(RuntimeError, match="no expression key 'FaceSynth Generic'"):
        bpy.ops.facesynth.confine_expression(expression="FaceSynth Generic", preset="LOWER")
    anim = head.data.shape_keys.animation_data
    assert anim is None or anim.action is None
    assert not [g.name for g in head.vertex_groups if g.name.startswith("FaceSynth Generic")]


def test_key_head_pose_keys_a_head_not_the_active_camera(head):
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    bpy.context.scene.collection.objects.link(camera)
    bpy.context.view_layer.objects.active = camera
    assert not bpy.ops.facesynth.key_pose.poll()
    with pytest.raises(RuntimeError, match="not a mesh"):
        bpy.ops.facesynth.key_pose()
    assert camera.animation_data is None


def test_transition_from_one_expression_to_another(head):
    assert bpy.ops.facesynth.key_transition(expression_from="smile_L", expression_to="jaw_drop", frame_start=10,
                                            frame_end=30, interpolation="LINEAR") == {"FINISHED"}
    for frame, want in ((10, 0.0), (15, 0.25), (20, 0.5), (30, 1.0)):
        assert _value_at(head, "jaw_drop", frame) == pytest.approx(want, abs=1e-6)
        assert _value_at(head, "smile_L", frame) == pytest.approx(1 - want, abs=1e-6)


def test_key_the_current_mix_and_the_pose(head):
    scene = bpy.context.scene
    scene.frame_set(40)
    blocks = head.data.shape_keys.key_blocks
    blocks["smile_L"].value, blocks["jaw_drop"].value = 0.3, 1.4
    head.location = (1.0, 2.0, 3.0)
    head.rotation_euler = (0.1, 0.2, 0.3)
    assert bpy.ops.facesynth.key_mix(interpolation="CONSTANT") == {"FINISHED"}
    assert bpy.ops.facesynth.key_pose() == {"FINISHED"}
    blocks["smile_L"].value, blocks["jaw_drop"].value = 0.0, 0.0
    head.location = (0.0, 0.0, 0.0)
    head.rotation_euler = (0.0, 0.0, 0.0)
    scene.frame_set(41)
    assert blocks["smile_L"].value == pytest.approx(0.3) and blocks["jaw_drop"].value == pytest.approx(1.4)
    assert tuple(head.location) == pytest.approx((1.0, 2.0, 3.0))
    assert tuple(head.rotation_euler) == pytest.approx((0.1, 0.2, 0.3))
    assert _curve(head, "jaw_drop").keyframe_points[0].interpolation == "CONSTANT"


def test_one_action_plays_on_two_heads_and_survives_reload(empty_scene, tmp_path):
    """Two people's heads whose expression keys have the same names (in another order, one with
    a key more): the same action drives both, matched by name, after a save and reload too."""
    first = add_head("Alice")
    second = add_head("Bob", key_order=("jaw_drop", "smile_L"), extra_keys=("blink_R",))
    bpy.context.view_layer.objects.active = first
    assert bpy.ops.facesynth.key_transition(expression_from="smile_L", expression_to="jaw_drop", frame_start=1,
                                            frame_end=49, interpolation="LINEAR") == {"FINISHED"}
    for obj in bpy.context.view_layer.objects:
        obj.select_set(obj in (first, second))
    assert bpy.ops.facesynth.share_expression_action() == {"FINISHED"}
    assert second.data.shape_keys.animation_data.action == first.data.shape_keys.animation_data.action

    def check():
        first, second = bpy.data.objects["Alice"], bpy.data.objects["Bob"]
        for frame, jaw in ((1, 0.0), (13, 0.25), (37, 0.75)):
            bpy.context.scene.frame_set(frame)
            for obj in (first, second):
                blocks = obj.data.shape_keys.key_blocks
                assert blocks["jaw_drop"].value == pytest.approx(jaw, abs=1e-6), (obj.name, frame)
                assert blocks["smile_L"].value == pytest.approx(1 - jaw, abs=1e-6), (obj.name, frame)
            assert second.data.shape_keys.key_blocks["blink_R"].value == 0.0

    check()
    path = tmp_path / "two_heads.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    check()


def test_sharing_reports_keys_the_other_head_lacks(empty_scene):
    first = add_head("Alice")
    second = add_head("Bob", key_order=("smile_L",))
    bpy.context.view_layer.objects.active = first
    bpy.ops.facesynth.key_expression(expression="jaw_drop")
    bpy.ops.facesynth.key_expression(expression="smile_L")
    from bl_ext.user_default.facesynth.facesynth_addon.services import animation

    assert animation.share_action(first, [second]) == {"Bob": ["jaw_drop"]}
    bpy.context.scene.frame_set(13)
    assert second.data.shape_keys.key_blocks["smile_L"].value == pytest.approx(1.0)


def test_palette_rows(head):
    from bl_ext.user_default.facesynth.facesynth_addon.services import palette

    image = bpy.data.images.new("smile texture", 4, 4)
    head["facesynth_expression_textures"] = {"smile_L": image.name}
    bpy.ops.facesynth.key_expression(expression="jaw_drop")
    rows = palette.palette_rows(head)
    assert [r.name for r in rows] == ["smile_L", "jaw_drop"]
    assert rows[0].image == image and rows[1].image is None
    assert [r.animated for r in rows] == [False, True]
    assert (rows[0].slider_min, rows[0].slider_max) == (-1.0, 2.0)
    key = head.data.shape_keys
    key.key_blocks["smile_L"].value = 0.25
    assert key.path_resolve(rows[0].data_path) == pytest.approx(0.25)     # the slider is the key's value
    for idname, arguments in rows[0].buttons:
        group, op = idname.split(".")
        assert getattr(getattr(bpy.ops, group), op)(**arguments) == {"FINISHED"}
    assert palette.palette_rows(None) == []
