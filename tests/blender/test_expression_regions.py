"""Local blending: an expression confined to a vertex group, in geometry (the shape key's vertex
group) and in texture (the material reads the same group), repainting the group changing both."""
import bpy
import numpy as np
import pytest

from expression_heads import SIZE, add_head, displacements, evaluated_world_vertices, flat_image, linear, plane_head, \
    render, srgb

NEUTRAL = tuple(c / 255 for c in (204, 140, 102))     # sRGB colours of the flat textures, in 8-bit steps
JAW = tuple(c / 255 for c in (26, 26, 230))


# Measured: 1.12/255 at worst along the gradient (64 samples' noise), 1/255 where the region is 1
# (the vertex group reaches the shader as 0.999); the bound for the blend is 2/255.
TOLERANCE = 1.5 / 255


def _camera_above(scene):
    """An orthographic camera looking down on the 2 x 2 plane head, framing it exactly."""
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(camera)
    camera.data.type, camera.data.ortho_scale, camera.location = "ORTHO", 2.0, (0.0, 0.0, 5.0)
    scene.camera = camera


def _modules():
    from bl_ext.user_default.facesynth.core import morph
    from bl_ext.user_default.facesynth.facesynth_addon.services import (expression_material, expression_regions,
                                                                        materials)
    return morph, expression_material, expression_regions, materials


def test_a_lower_face_region_confines_the_shape(empty_scene):
    morph, _, regions, _ = _modules()
    head = add_head()
    co = evaluated_world_vertices(head, {})
    lower = 1.0 - morph.soft_region(co[:, 2], edge=-9.0, width=4.0)   # soft edge from z = -11 to -7 cm
    regions.confine(head, "jaw_drop", "lower face", lower)
    assert head.data.shape_keys.key_blocks["jaw_drop"].vertex_group == "lower face"
    got = evaluated_world_vertices(head, {"jaw_drop": 0.8})
    want = co + 0.8 * lower[:, None] * displacements(co)["jaw_drop"]   # N + w r (E - N), per vertex
    assert np.abs(got - want).max() < 1e-5                             # cm, float32 positions and weights
    partly = (lower > 0.05) & (lower < 0.95) & (np.linalg.norm(displacements(co)["jaw_drop"], axis=1) > 0.1)
    assert partly.sum() > 50                  # the falloff is really there, on moving vertices
    regions.confine(head, "jaw_drop", "")     # freed again
    free = evaluated_world_vertices(head, {"jaw_drop": 0.8})
    assert np.abs(free - (co + 0.8 * displacements(co)["jaw_drop"])).max() < 1e-5


@pytest.mark.cycles
def test_the_texture_follows_the_region_and_its_repainting(installed, tmp_path):
    morph, expression_material, regions, materials = _modules()
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    obj = plane_head()
    mat = expression_material.expression_material(
        obj, flat_image("neutral", NEUTRAL), {"jaw": (flat_image("jaw", JAW), None)}, shader="EMISSION")
    materials.assign_material(obj, mat)
    _camera_above(scene)
    co = evaluated_world_vertices(obj, {})
    weights = (co[:, 0] < 0).astype(float)         # the left edge 1, the right edge 0: linear between
    regions.confine(obj, "jaw", "left", weights)
    obj.data.shape_keys.key_blocks["jaw"].value = 1.0
    # The colour varies across each pixel: average it (box filter, many samples) = its centre's.
    picture = render(scene, tmp_path / "left.png", samples=64, filter_width=1.0)
    worst = max(np.abs(picture[SIZE // 2, c] - srgb(linear(NEUTRAL) + (1.0 - (c + 0.5) / SIZE)
                                                    * (linear(JAW) - linear(NEUTRAL)))).max() for c in range(SIZE))
    print("worst error (1/255):", worst * 255)
    assert worst <= TOLERANCE
    # Repaint the group (weight paint would): the material follows without being rebuilt.
    regions.set_vertex_group(obj, "left", np.ones(len(co)))
    picture = render(scene, tmp_path / "all.png")
    assert np.abs(picture[SIZE // 2, 13] - np.array(JAW)).max() <= TOLERANCE


def test_confine_operator_lower_face_preset_and_undo(empty_scene):
    head = add_head()
    co = evaluated_world_vertices(head, {})
    bpy.ops.ed.undo_push(message="before")
    assert bpy.ops.facesynth.confine_expression("EXEC_DEFAULT", True, expression="jaw_drop", preset="LOWER",
                                                edge=0.3, width=0.1) == {"FINISHED"}
    head = bpy.data.objects["Head"]
    assert head.data.shape_keys.key_blocks["jaw_drop"].vertex_group == "jaw_drop lower face"
    # Smoothstep across [edge - width/2, edge + width/2] of the head's height, written out here.
    low, height = co[:, 2].min(), np.ptp(co[:, 2])
    t = np.clip((co[:, 2] - (low + 0.3 * height)) / (0.1 * height) + 0.5, 0, 1)
    lower = 1 - t * t * (3 - 2 * t)
    got = evaluated_world_vertices(head, {"jaw_drop": 1.0})
    assert np.abs(got - (co + lower[:, None] * displacements(co)["jaw_drop"])).max() < 1e-5
    bpy.ops.ed.undo()
    head = bpy.data.objects["Head"]
    assert head.data.shape_keys.key_blocks["jaw_drop"].vertex_group == ""
    assert "jaw_drop lower face" not in head.vertex_groups


def test_expression_material_operator(installed):
    bpy.ops.wm.read_homefile(use_empty=True)
    obj = plane_head()
    jaw = flat_image("jaw", JAW)
    obj["facesynth_expression_textures"] = {"jaw": jaw.name}
    with pytest.raises(RuntimeError, match="has no texture in its material"):
        bpy.ops.facesynth.expression_material()
    neutral = flat_image("neutral", NEUTRAL)
    assert bpy.ops.facesynth.expression_material(neutral_image=neutral.name) == {"FINISHED"}
    mat = obj.material_slots[0].material
    # "smile" has no texture: it blends the neutral's (a warning says so), still driven
    assert [d.driver.variables[0].targets[0].data_path for d in mat.node_tree.animation_data.drivers] == \
        ['key_blocks["smile"].value', 'key_blocks["jaw"].value']
    # Again, now finding the neutral in the material itself: the same material rebuilt.
    assert bpy.ops.facesynth.expression_material() == {"FINISHED"}
    assert obj.material_slots[0].material == mat and len(mat.node_tree.animation_data.drivers) == 2


@pytest.mark.cycles
def test_a_split_key_shows_its_parents_colour_on_its_own_side(installed, tmp_path):
    # jaw_L / jaw_R have no photos: through the operator, each takes the jaw's texture, on its
    # share of the face (the split's weights), so jaw_L at 1 colours one side only.
    _, _, regions, materials = _modules()
    from bl_ext.user_default.facesynth.facesynth_addon.services import expressions

    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    obj = plane_head()
    neutral = flat_image("neutral", NEUTRAL)
    materials.assign_material(obj, materials.textured_material("Neutral", neutral))
    obj["facesynth_expression_textures"] = {"jaw": flat_image("jaw", JAW).name}
    co = evaluated_world_vertices(obj, {})
    left = (co[:, 0] < 0).astype(float)            # the plane's left edge 1, the right edge 0
    made = expressions.split_key(obj, "jaw", left)
    regions.record_split(obj, "jaw", {made[0].name: left, made[1].name: 1.0 - left})
    assert bpy.ops.facesynth.expression_material(shader="EMISSION") == {"FINISHED"}
    _camera_above(scene)
    for key, share in (("jaw_L", lambda c: 1.0 - (c + 0.5) / SIZE), ("jaw_R", lambda c: (c + 0.5) / SIZE)):
        for block in obj.data.shape_keys.key_blocks:
            block.value = 1.0 if block.name == key else 0.0
        picture = render(scene, tmp_path / f"{key}.png", samples=64, filter_width=1.0)
        worst = max(np.abs(picture[SIZE // 2, c] - srgb(linear(NEUTRAL) + share(c) * (linear(JAW) - linear(NEUTRAL))))
                    .max() for c in range(SIZE))
        print(key, "worst error (1/255):", worst * 255)
        assert worst <= TOLERANCE, (key, worst * 255)
