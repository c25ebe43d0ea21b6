"""``facesynth.export_gltf`` / ``facesynth.export_fbx``: the head's expressions as morph targets,
checked by re-importing the file with Blender's own importers (real headless Blender)."""
import json

import bpy
import numpy as np
import pytest
from mathutils import kdtree

from expression_heads import add_head, evaluated_world_vertices

KEYS = ("smile_L", "jaw_drop")
# Of the head's size (the diagonal of its bounding box). The issue asks for 1e-5; measured on
# this head: glTF 0 (float32 positions and exact axis swaps), FBX 1.9e-7 (its unit scaling).
TOLERANCE = {"GLTF": 1e-7, "FBX": 3e-7}


def _tree(points):
    tree = kdtree.KDTree(len(points))
    for i, p in enumerate(points.tolist()):
        tree.insert(p, i)
    tree.balance()
    return tree


def _farthest(points, tree):
    """The largest distance from one of ``points`` to its nearest point in ``tree``."""
    return max(tree.find(p)[2] for p in points.tolist())


def _images():
    """Two flat-coloured expression textures, as the bake would give (byte images, sRGB)."""
    images = {}
    for name, rgba in (("smile_L", (0.8, 0.2, 0.1, 1.0)), ("jaw_drop", (0.1, 0.3, 0.9, 1.0))):
        image = bpy.data.images.new(f"{name} texture", 8, 8)
        image.pixels.foreach_set(np.tile(rgba, 64).astype(np.float32))
        images[name] = image
    return images


def _imported_mesh(before):
    new = [o for o in bpy.data.objects if o.name not in before and o.type == "MESH"]
    assert len(new) == 1, [o.name for o in new]
    return new[0]


def _check_round_trip(head, imported, names, fmt, base=None):
    """Same morph targets; at weight 1 every vertex within TOLERANCE (the issue's 1e-5 at most) of a
    re-imported vertex and back (exporters split vertices at UV seams and convert axes, so match by nearest point).
    ``base``: the head's other key values the export carries in its neutral (key name -> value)."""
    base = base or {}
    key = imported.data.shape_keys
    assert key is not None
    assert sorted(b.name for b in key.key_blocks if b != key.reference_key) == sorted(names.values())
    size = float(np.linalg.norm(np.ptp(evaluated_world_vertices(head, {}), axis=0)))
    worst = {}
    for original, exported in [(None, None)] + list(names.items()):
        ours = evaluated_world_vertices(head, {**base, original: 1.0} if original else base)
        theirs = evaluated_world_vertices(imported, {exported: 1.0} if exported else {})
        assert len(theirs) >= len(ours)
        there, back = _farthest(ours, _tree(theirs)), _farthest(theirs, _tree(ours))
        worst[original or "Basis"] = max(there, back) / size
    print("worst relative distance", worst)
    assert max(worst.values()) <= TOLERANCE[fmt], worst
    # and the expression really moved (so that a lost morph target could not pass)
    for original in names:
        moved = evaluated_world_vertices(head, {original: 1.0}) - evaluated_world_vertices(head, {})
        assert np.linalg.norm(moved, axis=1).max() / size > 1e-3


@pytest.fixture
def head(empty_scene):
    return add_head()


def test_gltf_round_trip_with_expression_textures(head, tmp_path):
    images = _images()
    from bl_ext.user_default.facesynth.facesynth_addon.services import export

    result = export.export_head(bpy.context, head, tmp_path / "head.glb", "GLTF", textures=images)
    assert (tmp_path / "head.glb").is_file()
    assert result["targets"] == {"smile_L": "smile_L", "jaw_drop": "jaw_drop"}
    # The expressions' textures beside the file, listed with the blend rule.
    manifest = json.loads((tmp_path / "head.glb.expressions.json").read_text())
    assert manifest["expressions"]["smile_L"] == {"shape_key": "smile_L", "texture": "head_smile_L.png", "region": None}
    written = bpy.data.images.load(str(tmp_path / "head_jaw_drop.png"))
    pixels = np.empty(8 * 8 * 4, dtype=np.float32)
    written.pixels.foreach_get(pixels)
    assert np.abs(pixels.reshape(-1, 4)[:, :3] - (0.1, 0.3, 0.9)).max() < 1 / 255
    assert images["smile_L"].filepath == ""            # saved as a copy: the image itself unchanged
    assert result["missing"] == []
    assert head.data.shape_keys.key_blocks[1].name == "smile_L"

    before = {o.name for o in bpy.data.objects}
    assert bpy.ops.import_scene.gltf(filepath=str(tmp_path / "head.glb")) == {"FINISHED"}
    _check_round_trip(head, _imported_mesh(before), result["targets"], "GLTF")


def test_an_expression_without_a_texture_is_named_and_the_neutral_stands_for_it(head, tmp_path):
    """Only jaw_drop has a texture: the export names smile_L as missing (the operator warns with
    it) and the manifest lists it without a texture; the file still carries the neutral's."""
    from bl_ext.user_default.facesynth.facesynth_addon.services import export

    images = {"jaw_drop": _images()["jaw_drop"]}
    result = export.export_head(bpy.context, head, tmp_path / "head.glb", "GLTF", textures=images)
    assert result["missing"] == ["smile_L"] and set(result["textures"]) == {"jaw_drop"}
    manifest = json.loads((tmp_path / "head.glb.expressions.json").read_text())
    assert manifest["expressions"]["smile_L"]["texture"] is None


def test_fbx_round_trip(head, tmp_path):
    bpy.context.view_layer.objects.active = head
    assert bpy.ops.facesynth.export_fbx(filepath=str(tmp_path / "head.fbx")) == {"FINISHED"}
    before = {o.name for o in bpy.data.objects}
    assert bpy.ops.import_scene.fbx(filepath=str(tmp_path / "head.fbx")) == {"FINISHED"}
    _check_round_trip(head, _imported_mesh(before), {k: k for k in KEYS}, "FBX")


@pytest.mark.parametrize("style, smile", [("camel", "mouthSmileLeft"), ("suffix", "mouthSmile_L")])
def test_arkit_names_on_export_leave_the_scene_as_it_was(head, tmp_path, style, smile):
    from bl_ext.user_default.facesynth.facesynth_addon.services import materials

    neutral = bpy.data.images.new("neutral texture", 8, 8)
    neutral.pixels.foreach_set(np.tile((0.5, 0.4, 0.3, 1.0), 64).astype(np.float32))
    materials.assign_material(head, materials.textured_material("Head material", neutral))
    head["facesynth_expression_textures"] = {"jaw_drop": _images()["jaw_drop"].name}
    bpy.context.view_layer.objects.active = head
    assert bpy.ops.facesynth.export_gltf(filepath=str(tmp_path / "head.gltf"), arkit=style) == {"FINISHED"}
    assert [b.name for b in head.data.shape_keys.key_blocks] == ["Basis", *KEYS]
    gltf = json.loads((tmp_path / "head.gltf").read_text())
    names = gltf["meshes"][0]["extras"]["targetNames"]
    assert names == [smile, "jawOpen"]
    # The file carries the neutral's texture (the material's); the expression's lies beside it,
    # named by its exported (ARKit) name, found through the object's property.
    assert [image["name"] for image in gltf["images"]] == ["neutral texture"]
    assert (tmp_path / "head_jawOpen.png").is_file()
    manifest = json.loads((tmp_path / "head.gltf.expressions.json").read_text())
    assert manifest["expressions"]["jawOpen"] == {"shape_key": "jaw_drop", "texture": "head_jawOpen.png", "region": None}
    assert manifest["expressions"][smile] == {"shape_key": "smile_L", "texture": None, "region": None}


def test_refused_exports(head, tmp_path):
    bpy.context.view_layer.objects.active = head
    head.data.shape_keys.key_blocks["jaw_drop"].name = "mouthSmileLeft"
    with pytest.raises(RuntimeError, match="'mouthSmileLeft' of shape key 'smile_L' is already another key's"):
        bpy.ops.facesynth.export_gltf(filepath=str(tmp_path / "head.glb"), arkit="camel")
    assert not (tmp_path / "head.glb").exists()
    head.data.shape_keys.key_blocks["mouthSmileLeft"].name = "jaw_drop"
    (tmp_path / "afile").write_text("a file where the folder would be")
    with pytest.raises(RuntimeError, match=r"afile: cannot make the folder") as caught:
        bpy.ops.facesynth.export_gltf(filepath=str(tmp_path / "afile" / "head.glb"))
    assert "Traceback" not in str(caught.value)
    bpy.ops.mesh.primitive_cube_add()
    with pytest.raises(RuntimeError):                  # no shape keys: the operator does not run
        bpy.ops.facesynth.export_gltf(filepath=str(tmp_path / "cube.glb"))


#: FaceSynth's own keys and the values FaceSynth leaves them at: the generic head at 0 (capture),
#: the fit at 1 (a fit before any capture; here beside expressions, made by hand).
OWN_VALUES = {"FaceSynth Generic": 0.0, "FaceSynth Fit": 1.0}


def _with_facesynth_keys(head):
    """FaceSynth's own keys beside the expressions, each a shape of its own (it would export)."""
    co = np.empty(len(head.data.vertices) * 3, dtype=np.float32)
    head.data.vertices.foreach_get("co", co)
    for name, value in OWN_VALUES.items():
        block = head.shape_key_add(name=name, from_mix=False)
        block.data.foreach_set("co", co + 0.5)
        block.value = value
    return [b.name for b in head.data.shape_keys.key_blocks]


@pytest.mark.parametrize("fmt", ["GLTF", "FBX"])
def test_facesynth_own_keys_are_not_exported_and_the_head_is_left_as_it_was(head, tmp_path, fmt):
    from bl_ext.user_default.facesynth.facesynth_addon.services import export

    keys = _with_facesynth_keys(head)
    objects, meshes = {o.name for o in bpy.data.objects}, {m.name for m in bpy.data.meshes}
    path = tmp_path / ("head.glb" if fmt == "GLTF" else "head.fbx")
    result = export.export_head(bpy.context, head, path, fmt, textures={})
    assert result["targets"] == {k: k for k in KEYS}
    assert [b.name for b in head.data.shape_keys.key_blocks] == keys and head.name == "Head"
    assert {o.name for o in bpy.data.objects} == objects and {m.name for m in bpy.data.meshes} == meshes
    before = {o.name for o in bpy.data.objects}
    importer = bpy.ops.import_scene.gltf if fmt == "GLTF" else bpy.ops.import_scene.fbx
    assert importer(filepath=str(path)) == {"FINISHED"}
    imported = _imported_mesh(before)
    assert imported.name.startswith("Head")             # exported under the head's own name
    # no morph targets of their own, their shape at its value in the exported neutral
    _check_round_trip(head, imported, result["targets"], fmt, base=OWN_VALUES)


def test_expression_textures_come_from_the_heads_photo_sets(head, tmp_path):
    from bl_ext.user_default.facesynth.facesynth_addon.services import export, state

    images = _images()
    photo_set = state.add_set(head.facesynth, "jaw_drop", "EXPRESSION")
    photo_set.texture = images["jaw_drop"]
    head["facesynth_expression_textures"] = {"smile_L": images["smile_L"].name, "jaw_drop": "no such image"}
    assert export.expression_textures(head) == {"jaw_drop": images["jaw_drop"], "smile_L": images["smile_L"]}
    bpy.context.view_layer.objects.active = head
    assert bpy.ops.facesynth.export_gltf(filepath=str(tmp_path / "head.glb")) == {"FINISHED"}
    manifest = json.loads((tmp_path / "head.glb.expressions.json").read_text())
    assert manifest["expressions"]["jaw_drop"]["texture"] == "head_jaw_drop.png"
    assert manifest["expressions"]["smile_L"]["texture"] == "head_smile_L.png"


def test_the_refined_key_is_facesynths_own_and_stays_in_the_exported_neutral(head, tmp_path):
    """"FaceSynth Refined" (services.refine's displacement on the Basis, at 1) beside two
    expressions is no expression: no palette row, not keyed by Key Mix, no morph target, not in
    the manifest; the exported neutral is the refined shape (Basis + the displacement)."""
    from bl_ext.user_default.facesynth.facesynth_addon.services import animation, export, palette

    basis = head.data.shape_keys.reference_key
    co = np.empty(len(basis.data) * 3, dtype=np.float32)
    basis.data.foreach_get("co", co)
    co = co.reshape(-1, 3)
    refined = head.shape_key_add(name="FaceSynth Refined", from_mix=False)
    lift = np.zeros_like(co)
    lift[:, 1] = 0.3 * np.sin(co[:, 2] / 3.0)          # up to 3 mm along Y, varying down the face
    refined.data.foreach_set("co", (co + lift).ravel())
    refined.value = 1.0
    assert animation.expression_names(head) == list(KEYS)
    assert [r.name for r in palette.palette_rows(head, textures={})] == list(KEYS)
    bpy.context.view_layer.objects.active = head
    assert bpy.ops.facesynth.key_mix() == {"FINISHED"}
    action = head.data.shape_keys.animation_data.action
    keyed = {fc.data_path for layer in action.layers for strip in layer.strips
             for bag in strip.channelbags for fc in bag.fcurves}
    assert keyed == {f'key_blocks["{k}"].value' for k in KEYS}

    result = export.export_head(bpy.context, head, tmp_path / "head.glb", "GLTF", textures=_images())
    assert result["targets"] == {k: k for k in KEYS} and result["missing"] == []
    assert set(json.loads((tmp_path / "head.glb.expressions.json").read_text())["expressions"]) == set(KEYS)
    assert [b.name for b in head.data.shape_keys.key_blocks][-1] == "FaceSynth Refined" and refined.value == 1.0
    before = {o.name for o in bpy.data.objects}
    assert bpy.ops.import_scene.gltf(filepath=str(tmp_path / "head.glb")) == {"FINISHED"}
    imported = _imported_mesh(before)
    _check_round_trip(head, imported, result["targets"], "GLTF", base={"FaceSynth Refined": 1.0})
    # the check can fail: the Basis alone is up to 3 mm from the exported neutral
    size = float(np.linalg.norm(np.ptp(evaluated_world_vertices(head, {}), axis=0)))
    off = _farthest(evaluated_world_vertices(head, {}), _tree(evaluated_world_vertices(imported, {})))
    assert off / size > 100 * TOLERANCE["GLTF"], off


def test_a_confined_and_a_split_expression_export_their_shape_and_their_region(head, tmp_path):
    """glTF has no per-target vertex group: the exported jaw used to move the whole face (4.45
    against 2.48 in Blender). A split key (no photos of its own) takes its parent's texture and
    its side as region; the manifest names the region files and the exported files' names."""
    from bl_ext.user_default.facesynth.facesynth_addon.services import export, expression_regions

    bpy.context.view_layer.objects.active = head
    assert bpy.ops.facesynth.confine_expression(expression="jaw_drop", preset="LOWER") == {"FINISHED"}
    group = head.data.shape_keys.key_blocks["jaw_drop"].vertex_group
    # smile_L as the left share of an expression 'smile' (what Split Expression L/R records)
    smile = head.shape_key_add(name="smile", from_mix=False)
    co = np.empty(len(smile.data) * 3, dtype=np.float32)
    head.data.shape_keys.key_blocks["smile_L"].data.foreach_get("co", co)
    smile.data.foreach_set("co", co)
    smile.value = 0.0
    x = np.array([v.co.x for v in head.data.vertices])
    left = np.clip(0.5 + x / (np.ptp(x) / 4), 0.0, 1.0)
    expression_regions.record_split(head, "smile", {"smile_L": left})
    texture = bpy.data.images.new("smile texture", 256, 256)
    jaw = bpy.data.images.new("jaw texture", 64, 64)
    head["facesynth_expression_textures"] = {"smile": texture.name, "jaw_drop": jaw.name}
    shapes_before = {b.name: np.array([d.co[:] for d in b.data]) for b in head.data.shape_keys.key_blocks}
    keys_before = len(bpy.data.shape_keys)

    result = export.export_head(bpy.context, head, tmp_path / "noext", "GLTF")
    assert result["file"] == str(tmp_path / "noext.glb") and (tmp_path / "noext.glb").is_file()
    manifest = json.loads((tmp_path / "noext.glb.expressions.json").read_text())
    assert manifest["file"] == "noext.glb"
    assert manifest["expressions"]["smile_L"] == {"shape_key": "smile_L", "texture": "noext_smile_L.png",
                                                  "region": "noext_smile_L_region.png"}
    assert manifest["expressions"]["jaw_drop"]["region"] == "noext_jaw_drop_region.png"
    assert manifest["expressions"]["smile"]["region"] is None
    # The region maps against the groups' weights read vertex by vertex (the test's own loop), at
    # each vertex's UV: the texel there holds the interpolated weight, within a texel's gradient
    # (at 64 px, 2 of 300 such texels lay across an island's edge, in the next island).
    uv = head.data.uv_layers.active.data
    corner = {loop.vertex_index: tuple(uv[loop.index].uv) for loop in head.data.loops}
    index = head.vertex_groups[group].index
    for region_file, truth in (("noext_jaw_drop_region.png",
                                {v.index: next((g.weight for g in v.groups if g.group == index), 0.0)
                                 for v in head.data.vertices}),
                               ("noext_smile_L_region.png", dict(enumerate(left)))):
        image = bpy.data.images.load(str(tmp_path / region_file))
        side = image.size[0]
        assert image.size[:] == ((256, 256) if "smile" in region_file else (64, 64))
        pixels = np.empty(side * side * 4, dtype=np.float32)
        image.pixels.foreach_get(pixels)
        grid = pixels.reshape(side, side, 4)[::-1, :, 0]
        rng = np.random.default_rng(0)
        errors = []
        for vertex in rng.choice(len(head.data.vertices), 300, replace=False):
            u, v = corner[int(vertex)]
            row, col = min(int((1 - v) * side), side - 1), min(int(u * side), side - 1)
            errors.append(abs(grid[row, col] - truth[int(vertex)]))
        assert np.median(errors) < 0.02 and np.max(errors) < 0.3, (region_file, np.median(errors), np.max(errors))
    # The exported jaw moves as Blender shows it confined; the head is as it was.
    before = {o.name for o in bpy.data.objects}
    assert bpy.ops.import_scene.gltf(filepath=str(tmp_path / "noext.glb")) == {"FINISHED"}
    _check_round_trip(head, _imported_mesh(before), result["targets"], "GLTF")
    assert head.data.shape_keys.key_blocks["jaw_drop"].vertex_group == group
    for block in head.data.shape_keys.key_blocks:
        np.testing.assert_array_equal(np.array([d.co[:] for d in block.data]), shapes_before[block.name])
    assert len(bpy.data.shape_keys) == keys_before + 1      # the imported head's, no scratch key left


def test_a_glb_and_an_fbx_of_one_name_keep_their_own_manifests(head, tmp_path):
    head["facesynth_expression_textures"] = {"jaw_drop": _images()["jaw_drop"].name}
    bpy.context.view_layer.objects.active = head
    assert bpy.ops.facesynth.export_gltf(filepath=str(tmp_path / "head.glb"), arkit="camel") == {"FINISHED"}
    assert bpy.ops.facesynth.export_fbx(filepath=str(tmp_path / "head.fbx")) == {"FINISHED"}
    glb = json.loads((tmp_path / "head.glb.expressions.json").read_text())
    fbx = json.loads((tmp_path / "head.fbx.expressions.json").read_text())
    assert glb["file"] == "head.glb" and "jawOpen" in glb["expressions"]
    assert fbx["file"] == "head.fbx" and "jaw_drop" in fbx["expressions"]


def test_arkit_export_names_the_keys_that_keep_their_own_names(head, tmp_path):
    from bl_ext.user_default.facesynth.facesynth_addon.services import export

    head.shape_key_add(name="grin", from_mix=False)
    result = export.export_head(bpy.context, head, tmp_path / "head.glb", "GLTF", arkit_style="camel")
    assert result["kept_names"] == ["grin"]
    assert result["targets"]["grin"] == "grin" and result["targets"]["jaw_drop"] == "jawOpen"
