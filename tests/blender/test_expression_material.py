"""The texture blend in the material, driven by the shape keys (``services.expression_material``):
a Cycles frame at a 50/50 blend shows the mean of the two colours (in linear light) where the
expression's bake saw the face and the neutral's colour where it did not; the drivers need no
Python (type SUM), so they still work in the file reopened with Auto Run off.

(The ``bpy`` module evaluates even a Python driver after ``open_mainfile(use_scripts=False)`` with
Auto Run off in the preferences, so the test cannot see Auto Run block one: it checks that the
drivers are of a type that needs no Python, and that they drive the render after reopening.)"""
import bpy
import numpy as np
import pytest

from expression_heads import SIZE, flat_image, linear, plane_head, render, srgb

# sRGB-encoded colours of the flat textures, in 8-bit steps (what a byte image stores)
NEUTRAL = tuple(c / 255 for c in (204, 140, 102))
SMILE = tuple(c / 255 for c in (51, 178, 77))
JAW = tuple(c / 255 for c in (26, 26, 230))
# The issue asks for 2/255; measured: within 0.5/255 (the 8-bit rounding of the render).
TOLERANCE = 1 / 255


@pytest.fixture(scope="module")
def blended(installed, tmp_path_factory):
    """The scene: plane, orthographic camera from above, the driven material; saved to a file."""
    from bl_ext.user_default.facesynth.facesynth_addon.services import expression_material, materials

    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    obj = plane_head()
    mat = expression_material.expression_material(
        obj, flat_image("neutral", NEUTRAL),
        {"smile": (flat_image("smile", SMILE), flat_image("smile coverage", (0, 0, 0), coverage_left_only=True)),
         "jaw": (flat_image("jaw", JAW), None)},
        shader="EMISSION")
    materials.assign_material(obj, mat)
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(camera)
    camera.data.type = "ORTHO"
    camera.data.ortho_scale = 2.0
    camera.location = (0.0, 0.0, 5.0)
    scene.camera = camera
    folder = tmp_path_factory.mktemp("expression_material")
    obj.data.shape_keys.key_blocks["smile"].value = 0.5
    picture = render(scene, folder / "half_smile.png")
    path = folder / "blend.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return {"picture": picture, "blend": path, "folder": folder}


@pytest.mark.cycles
def test_a_50_50_blend_renders_the_mean_colour_and_the_neutral_where_unseen(blended):
    picture = blended["picture"]
    mean = srgb((linear(NEUTRAL) + linear(SMILE)) / 2)
    left, right = picture[SIZE // 2, SIZE // 4], picture[SIZE // 2, 3 * SIZE // 4]
    print("errors (1/255):", np.abs(left - mean).max() * 255, np.abs(right - np.array(NEUTRAL)).max() * 255)
    assert np.abs(left - mean).max() <= TOLERANCE          # the expression's half: the mean in linear light
    assert np.abs(right - np.array(NEUTRAL)).max() <= TOLERANCE   # its bake did not see this half: the neutral


@pytest.mark.cycles
def test_drivers_work_after_reopening_with_auto_run_off(blended):
    preferences = bpy.context.preferences.filepaths
    auto_run = preferences.use_scripts_auto_execute
    preferences.use_scripts_auto_execute = False
    try:
        bpy.ops.wm.open_mainfile(filepath=str(blended["blend"]), use_scripts=False)
        obj = bpy.data.objects["Plane Head"]
        mat = obj.material_slots[0].material
        curves = mat.node_tree.animation_data.drivers
        assert len(curves) == 2 and {c.driver.type for c in curves} == {"SUM"}
        assert all(not c.driver.use_self and c.driver.is_valid for c in curves)
        blocks = obj.data.shape_keys.key_blocks
        blocks["smile"].value, blocks["jaw"].value = 0.0, 1.0
        picture = render(bpy.context.scene, blended["folder"] / "jaw.png")
    finally:
        preferences.use_scripts_auto_execute = auto_run
    # jaw at 1, no coverage map: the jaw's colour everywhere
    assert np.abs(picture[SIZE // 2, SIZE // 4] - np.array(JAW)).max() <= TOLERANCE
    assert np.abs(picture[SIZE // 2, 3 * SIZE // 4] - np.array(JAW)).max() <= TOLERANCE


def test_one_node_group_per_head(installed):
    from bl_ext.user_default.facesynth.facesynth_addon.services import expression_material

    bpy.ops.wm.read_homefile(use_empty=True)
    first, second = plane_head(), plane_head()
    image = flat_image("n", NEUTRAL)
    a = expression_material.expression_material(first, image, {"smile": (image, None)})
    b = expression_material.expression_material(second, image, {"jaw": (image, None)})
    groups = {n.node_tree.name for m in (a, b) for n in m.node_tree.nodes if n.type == "GROUP"}
    assert len(groups) == 2 and a != b
    with pytest.raises(ValueError, match="no expression key 'grin'"):
        expression_material.expression_material(first, image, {"grin": (image, None)})


def test_an_expression_without_a_texture_falls_back_to_the_neutrals_with_a_warning(installed, capfd):
    """Through the operator, as the panel runs it: "smile" has a texture, "jaw" none."""
    bpy.ops.wm.read_homefile(use_empty=True)
    obj = plane_head()
    neutral = flat_image("neutral", NEUTRAL)
    from bl_ext.user_default.facesynth.facesynth_addon.services import materials

    materials.assign_material(obj, materials.textured_material("Neutral", neutral))
    obj["facesynth_expression_textures"] = {"smile": flat_image("smile", SMILE).name}
    capfd.readouterr()
    assert bpy.ops.facesynth.expression_material() == {"FINISHED"}
    out = capfd.readouterr()
    assert "No texture for jaw: the neutral's (neutral) is used" in out.out + out.err
    mat = obj.material_slots[0].material
    group = next(n for n in mat.node_tree.nodes if n.type == "GROUP")
    image_of = {link.to_socket.name: link.from_node.image.name for link in mat.node_tree.links
                if link.to_node == group and link.from_node.type == "TEX_IMAGE"}
    assert image_of == {"Neutral": "neutral", "smile": "smile", "jaw": "neutral"}
    del obj["facesynth_expression_textures"]        # none at all: refused, the material kept
    with pytest.raises(RuntimeError, match="has no expression textures"):
        bpy.ops.facesynth.expression_material()
    assert obj.material_slots[0].material == mat


UNDO_SCRIPT = r'''
import sys
import bpy
sys.path.insert(0, sys.argv[-2])
bpy.ops.preferences.addon_enable(module="bl_ext.user_default.facesynth")
from expression_heads import flat_image, plane_head
from bl_ext.user_default.facesynth.facesynth_addon.services import materials
bpy.ops.wm.read_homefile(use_empty=True)
obj = plane_head()
materials.assign_material(obj, materials.textured_material("Neutral", flat_image("neutral", (0.8, 0.5, 0.4))))
obj["facesynth_expression_textures"] = {"smile": flat_image("smile", (0.2, 0.7, 0.3)).name}
bpy.context.view_layer.objects.active = obj
assert bpy.ops.facesynth.expression_material("EXEC_DEFAULT", True) == {"FINISHED"}
name = obj.name
bpy.ops.wm.save_as_mainfile(filepath=sys.argv[-1])
bpy.ops.wm.open_mainfile(filepath=sys.argv[-1])
bpy.context.view_layer.objects.active = bpy.data.objects[name]
bpy.ops.ed.undo_push(message="start")
bpy.ops.object.shape_key_add("EXEC_DEFAULT", True, from_mix=False)
assert bpy.ops.facesynth.expression_material() == {"FINISHED"}   # a script's plain call: no undo step
bpy.ops.ed.undo()
print("undone", len(bpy.data.node_groups))
'''


def test_undo_after_a_scripted_expression_material_does_not_crash(installed, tmp_path):
    # A new node group in a material from the file, made by a call that pushed no undo step, then
    # undo: Blender 5.0 crashed (exit 139). The blend's group is now rebuilt in place.
    import os
    import pathlib
    import subprocess
    import sys

    script = tmp_path / "undo.py"
    script.write_text(UNDO_SCRIPT)
    here = pathlib.Path(__file__).resolve().parent
    run = subprocess.run([sys.executable, str(script), str(here), str(tmp_path / "scene.blend")],
                         capture_output=True, text=True, timeout=300, env=dict(os.environ))
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert "undone" in run.stdout
