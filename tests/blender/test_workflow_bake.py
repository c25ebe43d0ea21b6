"""The workflow's bake step in real headless bpy (issue 6): the photographed ICT head of
``test_workflow`` fitted, then facesynth.bake_texture: the image, its size, where it is stored,
the material, the view-dependent node group, and bad input (no UVs, a missing photo)."""
import numpy as np
import pytest

import bpy

from test_workflow import _state, addon, project, run_inputs, start  # noqa: F401
from test_workflow_fit import run_fit


def test_bake_makes_an_image_of_the_right_size_and_a_material_using_it(project, tmp_path):
    scene, head = run_fit(project)
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "head.blend"))
    assert bpy.ops.facesynth.bake_texture(resolution=128) == {"FINISHED"}
    settings = bpy.context.scene.facesynth
    image = settings.texture
    assert image is not None and image.size[:] == (128, 128)
    png = tmp_path / "facesynth_Head_neutral_texture.png"  # named after the head and its photo set
    assert png.is_file() and image.filepath == "//facesynth_Head_neutral_texture.png"
    assert image.name == "FaceSynth Head neutral Texture" and head.active_material == settings.photo_set.material
    tex_nodes = [n for n in head.active_material.node_tree.nodes if n.type == "TEX_IMAGE"]
    assert any(n.image == image for n in tex_nodes)
    pixels = np.empty(128 * 128 * 4, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    rgb = pixels.reshape(128, 128, 4)[..., :3]
    assert rgb.std() > 0.02  # the photos' pattern came through, not a flat colour
    # The photos show a checker of two colours: most texels must be one of them (a texture
    # sampled wrongly, or mostly filled in from its neighbours, is blends of the two instead).
    srgb = addon("core.colour").linear_to_srgb
    checker = np.array([srgb(np.array(c)) for c in ((0.8, 0.5, 0.3), (0.2, 0.4, 0.7))])
    d = np.linalg.norm(rgb.reshape(-1, 1, 3) - checker[None], axis=2).min(axis=1)
    assert np.mean(d < 0.08) > 0.4, np.mean(d < 0.08)


def test_bake_reproduces_both_checker_colours_of_the_photos(project):
    scene, head = run_fit(project)
    assert bpy.ops.facesynth.bake_texture(resolution=128) == {"FINISHED"}
    image = bpy.context.scene.facesynth.texture
    pixels = np.empty(128 * 128 * 4, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    rgb = pixels.reshape(-1, 4)[:, :3]
    srgb = addon("core.colour").linear_to_srgb
    checker = np.array([srgb(np.array(c)) for c in ((0.8, 0.5, 0.3), (0.2, 0.4, 0.7))])
    near = np.linalg.norm(rgb[:, None] - checker[None], axis=2) < 0.08
    assert near[:, 0].mean() > 0.2 and near[:, 1].mean() > 0.2, near.mean(axis=0)


def test_bake_view_dependent_builds_the_node_group_and_packs_when_unsaved(project):
    scene, head = run_fit(project)
    assert bpy.ops.facesynth.bake_texture(resolution=64, view_dependent="ON") == {"FINISHED"}
    group = scene.facesynth.photo_set.view_group
    assert group.name == "FaceSynth Head neutral View Blend"
    assert {s.name for s in group.interface.items_tree if s.in_out == "INPUT"} >= {"Blended", "Photo 0", "Alpha 2"}
    images = [bpy.data.images.get(f"FaceSynth Head neutral Texture {n}") for n in project["names"]]
    assert all(i is not None and i.packed_file for i in images)
    assert scene.facesynth.texture.packed_file is not None


def test_bake_needs_uvs_and_offers_the_cylindrical_map(project):
    scene, head = run_fit(project)
    while head.data.uv_layers:
        head.data.uv_layers.remove(head.data.uv_layers[0])
    with pytest.raises(RuntimeError, match="no UV map.*cylindrical_uvs"):
        bpy.ops.facesynth.bake_texture(resolution=32)
    assert bpy.ops.facesynth.cylindrical_uvs(up_axis="y") == {"FINISHED"}
    assert head.data.uv_layers.active.name == "FaceSynth Cylindrical"


def test_a_missing_photo_after_reopening_is_an_error_not_a_crash(project, tmp_path):
    import shutil

    photos = tmp_path / "photos"
    shutil.copytree(project["photos"], photos)
    scene, head = start(project)
    bpy.ops.facesynth.import_photos(directory=str(photos), files=[{"name": n} for n in project["names"]])
    bpy.context.view_layer.objects.active = head
    bpy.ops.facesynth.import_landmarks(filepath=str(project["landmarks"]))
    bpy.ops.facesynth.import_points(filepath=str(project["points"]))
    bpy.ops.facesynth.fit()
    blend = tmp_path / "moved.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    (photos / "left.png").unlink()
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    with pytest.raises(RuntimeError, match="left.png: its image is missing.*Find Missing Files"):
        bpy.ops.facesynth.bake_texture(resolution=32)
    assert bpy.context.scene.facesynth.texture is None


def test_undo_restores_the_scene_before_the_bake(project):
    scene, head = run_fit(project)
    bpy.ops.ed.undo_push(message="fitted")
    images = {i.name for i in bpy.data.images}
    materials = [s.material.name if s.material else None for s in head.material_slots]
    assert bpy.ops.facesynth.bake_texture("EXEC_DEFAULT", True, resolution=32) == {"FINISHED"}
    assert "FaceSynth Head neutral Texture" in {i.name for i in bpy.data.images}
    bpy.ops.ed.undo()
    assert {i.name for i in bpy.data.images} == images
    assert bpy.context.scene.facesynth.texture is None
    head = bpy.data.objects["Head"]
    assert [s.material.name if s.material else None for s in head.material_slots] == materials


def test_the_texture_material_goes_on_the_faces_of_the_baked_uv_tile_only(project):
    scene, head = run_fit(project)
    before = {s.material.name for s in head.material_slots}
    assert "M_BackHead" in before  # the ICT head's back of head lies in UV tile [1, 2]
    assert bpy.ops.facesynth.bake_texture(resolution=32) == {"FINISHED"}
    after = [s.material.name for s in head.material_slots]
    assert "FaceSynth Head neutral" in after and "M_BackHead" in after


def test_view_dependent_blend_favours_the_photo_taken_from_where_the_render_looks(project):
    """The node group's blend, rendered with Cycles: each photo's texture replaced by one flat
    colour (front red, left green, right blue), the material shown unlit. Through each photo's
    fitted camera the face is mostly that photo's colour."""
    from test_workflow import H, W, cycles_settings, render

    scene, head = run_fit(project)
    assert bpy.ops.facesynth.bake_texture(resolution=32, view_dependent="ON") == {"FINISHED"}
    colours = {"front.png": (1.0, 0.0, 0.0), "left.png": (0.0, 1.0, 0.0), "right.png": (0.0, 0.0, 1.0)}
    for name, colour in colours.items():
        image = bpy.data.images[f"FaceSynth Head neutral Texture {name}"]
        image.pixels.foreach_set(np.tile(np.array([*colour, 1.0], dtype=np.float32), 32 * 32))
    mat = scene.facesynth.photo_set.material
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    group = next(n for n in nodes if n.type == "GROUP")
    emission = nodes.new("ShaderNodeEmission")
    links.new(group.outputs["Color"], emission.inputs["Color"])
    links.new(emission.outputs["Emission"], next(n for n in nodes if n.type == "OUTPUT_MATERIAL").inputs["Surface"])
    cycles_settings(scene, samples=2)
    settings = scene.facesynth
    for index, photo in enumerate(settings.photos):
        bpy.ops.facesynth.view_photo(index=index)
        path = project["folder"] / f"view_dependent_{photo.name}"
        render(scene, photo.camera, path, W // 4, H // 4)
        image = bpy.data.images.load(str(path))
        data = np.empty(image.size[0] * image.size[1] * image.channels, dtype=np.float32)
        image.pixels.foreach_get(data)
        rgb = data.reshape(-1, image.channels)[:, :3]
        lit = rgb[rgb.sum(axis=1) > 0.3]
        assert len(lit) > 50
        own = int(np.argmax(colours[photo.name]))
        share = lit[:, own] / lit.sum(axis=1)
        assert np.median(share) > 0.5, (photo.name, np.median(share))  # a clear majority of 3
