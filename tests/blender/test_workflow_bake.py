"""The workflow's bake step in real headless bpy (issue 6): the session's photographed person
(``workflow_scene``) fitted with the generic head, then facesynth.bake_texture: the image, its size, where it is stored,
the material, the view-dependent node group, and bad input (no UVs, a missing photo)."""
import numpy as np
import pytest

import bpy

from pixel_values import image_rgba, srgb
from workflow_scene import (CHECKER, H, W, cycles_settings, fitted_then_photo_missing, key_vertices, render, run_fit,
                            to_world)


#: The photos' two checker colours as stored in an 8-bit (sRGB) image.
CHECKER_SRGB = srgb(np.array(CHECKER))


def near_checker(rgb, tolerance=0.08):
    """(n, 2) booleans: which texels are within ``tolerance`` of each checker colour."""
    return np.linalg.norm(np.asarray(rgb).reshape(-1, 1, 3) - CHECKER_SRGB[None], axis=2) < tolerance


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
    # Measured: 80.3 % of all 128^2 texels (41.0 % the one, 39.3 % the other); the 19.7 % that
    # are neither (edges of squares, the unseen margin) may grow to 1.5x that.
    near = near_checker(rgb)
    assert 1.0 - near.any(axis=1).mean() < 0.295, near.any(axis=1).mean()
    assert near[:, 0].mean() > 0.3 and near[:, 1].mean() > 0.3, near.mean(axis=0)  # both colours


def test_bake_view_dependent_builds_the_node_group_and_packs_when_unsaved(project):
    scene, head = run_fit(project)
    assert bpy.ops.facesynth.bake_texture(resolution=64, view_dependent="ON") == {"FINISHED"}
    group = scene.facesynth.photo_set.view_group
    assert group.name == "FaceSynth Head neutral View Blend"
    assert {s.name for s in group.interface.items_tree if s.in_out == "INPUT"} >= {"Blended", "Photo 0", "Weight 2"}
    images = [bpy.data.images.get(f"FaceSynth Head neutral Texture {n}") for n in project["names"]]
    assert all(i is not None and i.packed_file for i in images)
    assert scene.facesynth.texture.packed_file is not None
    weights = [bpy.data.images.get(f"FaceSynth Head neutral Weight {n}") for n in project["names"]]
    assert all(i is not None and i.packed_file and i.is_float for i in weights)
    assert all(i.colorspace_settings.name == "Non-Color" for i in weights)
    # Each photo's own texture: what that photo saw (its weight m^k > 0), in the photos' colours.
    # Measured: 52-55 % of the 64^2 texels seen by each photo, 89.2 / 90.5 / 89.5 % of those
    # within 0.08 of a checker colour (the rest at the squares' edges: at most 1.5x 10.8 %).
    seen = {}
    for name, image, weight in zip(project["names"], images, weights):
        rgba = image_rgba(image)
        seen[name] = image_rgba(weight)[..., 0] > 0
        assert 0.4 < seen[name].mean() < 0.7, (name, seen[name].mean())
        assert 1.0 - near_checker(rgba[..., :3][seen[name]]).any(axis=1).mean() < 0.16, name
    # ... and what each saw differs: the left and right photos share 17 % of the texels and
    # each saw about 34 % that the other did not (the two sides of the face).
    left, right = seen["left.png"], seen["right.png"]
    assert (left & right).mean() < 0.26 and (left & ~right).mean() > 0.23 and (right & ~left).mean() > 0.23


def test_bake_needs_uvs_and_offers_the_cylindrical_map(project):
    scene, head = run_fit(project)
    while head.data.uv_layers:
        head.data.uv_layers.remove(head.data.uv_layers[0])
    with pytest.raises(RuntimeError, match="no UV map.*cylindrical_uvs"):
        bpy.ops.facesynth.bake_texture(resolution=32)
    assert bpy.ops.facesynth.cylindrical_uvs(up_axis="y") == {"FINISHED"}
    assert head.data.uv_layers.active.name == "FaceSynth Cylindrical"


def test_a_missing_photo_after_reopening_is_an_error_not_a_crash(project, tmp_path):
    fitted_then_photo_missing(project, tmp_path)
    with pytest.raises(RuntimeError, match="left.png: its image is missing.*Find Missing Files"):
        bpy.ops.facesynth.bake_texture(resolution=32)
    assert bpy.context.scene.facesynth.texture is None


def test_a_bake_too_large_for_the_free_memory_is_reported_before_it_starts(project, monkeypatch):
    # 16384^2 needs tens of GB: the artist is told which size fits, instead of Blender being
    # killed for memory with the work unsaved. The free memory is set here, not the machine's.
    import importlib

    from blender_session import EXTENSION_MODULE

    texture = importlib.import_module(f"{EXTENSION_MODULE}.core.texture")
    run_fit(project)
    monkeypatch.setattr(texture, "available_memory", lambda: 2 * 2**30)
    with pytest.raises(RuntimeError, match=r"16384 x 16384 bake needs about .* GB of memory and 2.0 GB is free: "
                                           r"bake at (1024|2048) x \1 or less"):
        bpy.ops.facesynth.bake_texture(resolution=16384)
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


def _pixels(image):
    out = np.empty(image.size[0] * image.size[1] * 4, dtype=np.float32)
    image.pixels.foreach_get(out)
    return out


@pytest.mark.parametrize("pack", ["SAVE", "PACK"])
def test_undo_of_a_re_bake_gives_back_the_earlier_texture_and_its_file(project, tmp_path, pack):
    # A trial bake at a low resolution must not cost the good one: not its pixels, not its file.
    scene, head = run_fit(project)
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "head.blend"))
    assert bpy.ops.facesynth.bake_texture(resolution=128, pack=pack) == {"FINISHED"}
    good = bpy.context.scene.facesynth.texture
    good_name, good_pixels = good.name, _pixels(good)
    files = {p.name: p.read_bytes() for p in tmp_path.glob("*.png")}
    assert (pack == "SAVE") == bool(files)
    bpy.ops.ed.undo_push(message="baked at 128")
    assert bpy.ops.facesynth.bake_texture("EXEC_DEFAULT", True, resolution=64, pack=pack) == {"FINISHED"}
    trial = bpy.context.scene.facesynth.texture
    assert trial.size[:] == (64, 64) and trial.name == good_name           # the name, not ".001"
    for name, data in files.items():                                          # no file written over
        assert (tmp_path / name).read_bytes() == data, name
    bpy.ops.ed.undo()
    texture = bpy.context.scene.facesynth.texture
    assert texture.name == good_name and texture.size[:] == (128, 128)
    np.testing.assert_array_equal(_pixels(texture), good_pixels)
    head = bpy.data.objects["Head"]
    assert any(n.type == "TEX_IMAGE" and n.image == texture for n in head.active_material.node_tree.nodes)
    bpy.ops.wm.save_mainfile()
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "head.blend"))
    texture = bpy.context.scene.facesynth.texture
    assert texture.size[:] == (128, 128)
    np.testing.assert_array_equal(_pixels(texture), good_pixels)


def test_a_bake_whose_file_cannot_be_written_says_which_and_changes_nothing(project, tmp_path):
    scene, head = run_fit(project)
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "head.blend"))
    assert bpy.ops.facesynth.bake_texture(resolution=64, view_dependent="ON") == {"FINISHED"}
    settings = bpy.context.scene.facesynth
    before = {"texture": settings.texture.name, "images": sorted(i.name for i in bpy.data.images),
              "nodes": len(settings.photo_set.material.node_tree.nodes),
              "files": {p.name: p.read_bytes() for p in tmp_path.glob("*.png")}}
    pixels = _pixels(settings.texture)
    # A folder where the coverage would go (as a read-only folder or a full disk would refuse it).
    (tmp_path / "facesynth_Head_neutral_texture_coverage_2.png").mkdir()
    with pytest.raises(RuntimeError, match=r"_coverage_2\.png: cannot write the bake here .*nothing was changed"):
        bpy.ops.facesynth.bake_texture(resolution=32, view_dependent="OFF")
    settings = bpy.context.scene.facesynth
    assert settings.texture.name == before["texture"] and settings.texture.size[:] == (64, 64)
    np.testing.assert_array_equal(_pixels(settings.texture), pixels)
    assert sorted(i.name for i in bpy.data.images) == before["images"]
    assert len(settings.photo_set.material.node_tree.nodes) == before["nodes"]   # still view-dependent
    assert {p.name: p.read_bytes() for p in tmp_path.glob("*.png") if p.is_file()} == before["files"]


def test_the_texture_material_goes_on_the_faces_of_the_baked_uv_tile_only(project):
    """Face by face: the faces of the ICT face material (UV tile [0, 1]) get the baked material,
    every other face keeps its own, including the eyeballs that reuse the same tile."""
    scene, head = run_fit(project)
    mesh = head.data

    def face_materials():
        index = np.empty(len(mesh.polygons), dtype=np.int32)
        mesh.polygons.foreach_get("material_index", index)
        return np.array([head.material_slots[i].material.name for i in index])

    starts = np.empty(len(mesh.polygons), dtype=np.int32)
    mesh.polygons.foreach_get("loop_start", starts)
    uv = np.empty(len(mesh.loops) * 2, dtype=np.float32)
    mesh.uv_layers.active.data.foreach_get("uv", uv)
    first_u = uv.reshape(-1, 2)[starts, 0]
    before = face_materials()
    assert "M_BackHead" in set(before)  # the ICT head's back of head lies in UV tile [1, 2]
    assert bpy.ops.facesynth.bake_texture(resolution=32) == {"FINISHED"}
    after = face_materials()
    baked = after == "FaceSynth Head neutral"
    assert np.array_equal(baked, before == "M_Face"), (baked.sum(), (before == "M_Face").sum())
    assert np.all((first_u[baked] >= 0.0) & (first_u[baked] <= 1.0))
    assert np.array_equal(after[~baked], before[~baked])
    assert {"M_ScleraLeft", "M_IrisLeft"} <= set(after)  # in tile [0, 1] too, and kept


def test_view_dependent_blend_favours_the_photo_taken_from_where_the_render_looks(project):
    """The node group's blend, rendered with Cycles: each photo's texture replaced by one flat
    colour (front red, left green, right blue), the material shown unlit. Through each photo's
    fitted camera the face is mostly that photo's colour."""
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


def test_view_dependent_weights_at_a_known_view_are_the_seeds_view_similarity(project, tmp_path):
    """The node group's weights, rendered with Cycles (linear EXR) from a view halfway between
    the front and left cameras, each photo's texture one flat colour and its weight image 1:
    every pixel's colour is the seed's V^k (``core.view_dependent.view_weights``: the bracketing
    photos only) at d_view, toward the camera through that pixel, with the photo directions d_k
    toward each camera from the head's centre, all in the head's object space, computed here
    from the Blender cameras."""
    import mathutils

    from workflow_scene import addon

    scene, head = run_fit(project)
    assert bpy.ops.facesynth.bake_texture(resolution=32, view_dependent="ON") == {"FINISHED"}
    names = project["names"]           # front, left, right: red, green, blue
    for k, name in enumerate(names):
        colour = np.zeros(4, dtype=np.float32)
        colour[[k, 3]] = 1.0
        bpy.data.images[f"FaceSynth Head neutral Texture {name}"].pixels.foreach_set(np.tile(colour, 32 * 32))
        weight = bpy.data.images[f"FaceSynth Head neutral Weight {name}"]
        weight.pixels.foreach_set(np.ones(4 * 32 * 32, dtype=np.float32))
    mat = scene.facesynth.photo_set.material
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    emission = nodes.new("ShaderNodeEmission")
    links.new(next(n for n in nodes if n.type == "GROUP").outputs["Color"], emission.inputs["Color"])
    links.new(emission.outputs["Emission"], next(n for n in nodes if n.type == "OUTPUT_MATERIAL").inputs["Surface"])
    # The photos' directions in the head's object space, from the Blender cameras and the fitted
    # head's centre; world up there (the azimuths' axis).
    to_local = np.linalg.inv(np.array(head.matrix_world))
    centre = key_vertices(head).mean(axis=0)
    D = np.array([to_local[:3, :3] @ np.array(scene.facesynth.photos[n].camera.matrix_world.translation) +
                  to_local[:3, 3] - centre for n in names])
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    up = to_local[:3, :3] @ np.array([0.0, 0.0, 1.0])
    group = scene.facesynth.photo_set.view_group
    stored = np.array(group["facesynth_directions"]).reshape(-1, 3)
    np.testing.assert_allclose(stored, D, atol=1e-5)  # in photo order
    # A camera 70 cm from the head's centre, halfway between the front and left directions.
    M = np.array(head.matrix_world)
    view = M[:3, :3] @ (D[0] + D[1])
    view /= np.linalg.norm(view)
    camera = bpy.data.objects.new("Probe", bpy.data.cameras.new("Probe"))
    scene.collection.objects.link(camera)
    camera.location = tuple(M[:3, :3] @ centre + M[:3, 3] + 70.0 * view)
    camera.rotation_euler = mathutils.Vector(tuple(-view)).to_track_quat("-Z", "Z").to_euler()
    camera.data.sensor_fit, camera.data.lens = "HORIZONTAL", 50.0
    bpy.context.view_layer.update()
    cycles_settings(scene, samples=4)
    w, h = W // 4, H // 4
    scene.render.image_settings.file_format = "OPEN_EXR"  # linear: the colour is the weights
    scene.camera = camera
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = w, h, 100
    scene.render.filepath = str(tmp_path / "probe.exr")
    bpy.ops.render.render(write_still=True)
    rgb = image_rgba(bpy.data.images.load(str(tmp_path / "probe.exr")))[::-1, :, :3]  # top row first
    # Each pixel's viewing direction (toward the camera), from the camera's own data.
    f = camera.data.lens / camera.data.sensor_width * w
    ys, xs = np.mgrid[0:h, 0:w] + 0.5
    rays = np.stack([(xs - w / 2) / f, -(ys - h / 2) / f, -np.ones_like(xs)], axis=-1) @ \
        np.array(camera.matrix_world)[:3, :3].T
    toward = -rays @ to_local[:3, :3].T
    view_weights = addon("core.view_dependent").view_weights
    face = rgb.sum(axis=-1) > 0.5     # the baked material (others render black, unlit)
    assert face.sum() > 800, face.sum()
    expected = np.array([view_weights(d, D, up=up) for d in toward[face]])
    error = np.abs(rgb[face] - expected).max(axis=-1)
    # Measured: median 0.00050, 90th percentile 0.00115 (four samples a pixel: the silhouette's
    # mixed pixels are more); the cosine-power blend this replaced is off by 0.048 on average.
    cosine = np.maximum(toward[face] / np.linalg.norm(toward[face], axis=-1, keepdims=True) @ D.T, 0.0) ** 12
    cosine /= cosine.sum(axis=-1, keepdims=True)
    assert np.abs(cosine - expected).max(axis=-1).mean() > 0.03   # the two rules differ here
    assert np.median(error) < 0.00075 and np.percentile(error, 90) < 0.0017, \
        (np.median(error), np.percentile(error, 90))
    assert np.all(expected[:, 2] == 0) and np.median(rgb[face][:, 2]) < 1e-4  # the right photo is out


def test_a_neutral_rebake_keeps_the_expression_blend_and_gives_it_the_new_neutral(project, tmp_path):
    """After Expression Material the head wears the driven blend; re-baking the neutral photo set
    (here at another size, as after painting a mask) keeps that material on the head, blending
    from the new neutral texture, and the blend is still there after save and reopen (the README:
    the head keeps the neutral's material until expressions are blended)."""
    scene, head = run_fit(project)
    assert bpy.ops.facesynth.bake_texture(resolution=64) == {"FINISHED"}
    neutral_material = scene.facesynth.photo_set.material
    slots_before = [s.material for s in head.material_slots]
    assert slots_before.count(neutral_material) == 1 and len(slots_before) > 1   # the ICT head's parts
    smile = head.shape_key_add(name="smile", from_mix=False)    # an expression with a texture
    smile.value = 0.0
    head["facesynth_expression_textures"] = {"smile": bpy.data.images.new("smile texture", 8, 8).name}
    bpy.context.view_layer.objects.active = head
    assert bpy.ops.facesynth.expression_material() == {"FINISHED"}
    blend = head.active_material
    assert blend.name == "FaceSynth Expressions Head" and blend != neutral_material
    # on the slot the bake textured, not on the parts that reuse the face's UV tile (eyeballs)
    assert [s.material for s in head.material_slots] == [blend if m == neutral_material else m for m in slots_before]

    def blended_neutral(mat):
        group = next(n for n in mat.node_tree.nodes if n.type == "GROUP")
        return next(link.from_node.image for link in mat.node_tree.links
                    if link.to_node == group and link.to_socket.name == "Neutral")

    assert blended_neutral(blend) == scene.facesynth.texture and blended_neutral(blend).size[:] == (64, 64)
    assert bpy.ops.facesynth.bake_texture(resolution=128) == {"FINISHED"}
    slots = [s.material for s in head.material_slots]
    assert blend in slots and neutral_material not in slots
    assert blended_neutral(blend) == scene.facesynth.texture and blended_neutral(blend).size[:] == (128, 128)
    # a blend made from another image (Neutral Image): the re-bake's neutral replaces it
    stand_in = bpy.data.images.new("stand-in neutral", 8, 8)
    assert bpy.ops.facesynth.expression_material(neutral_image=stand_in.name) == {"FINISHED"}
    assert blended_neutral(blend) == stand_in
    assert bpy.ops.facesynth.bake_texture(resolution=128) == {"FINISHED"}
    assert blended_neutral(blend) == scene.facesynth.texture
    assert [s.material for s in head.material_slots] == [blend if m == neutral_material else m for m in slots_before]
    path = tmp_path / "blended.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    head = bpy.data.objects["Head"]
    assert "FaceSynth Expressions Head" in [s.material.name for s in head.material_slots if s.material]


def test_running_out_of_memory_is_said_as_such_not_as_a_bug_to_report(installed):
    # Beyond what the core's own check foresees (another program taking the memory meanwhile).
    import importlib

    from blender_session import EXTENSION_MODULE

    jobs = importlib.import_module(f"{EXTENSION_MODULE}.facesynth_addon.services.jobs")
    strings = importlib.import_module(f"{EXTENSION_MODULE}.facesynth_addon.strings")
    message = jobs.user_message(MemoryError())
    assert message == strings.JOB_OUT_OF_MEMORY and "report" not in message
