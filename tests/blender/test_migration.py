"""Old .blend files (one head per scene, everything in ``scene.facesynth``) open migrated to the
per-head layout (issue 11).

The old file is written as the old add-on stored it: the values of the old RNA properties as raw
ID properties of ``scene.facesynth`` (Blender 5 keeps those apart from custom properties:
``bl_system_properties_get``), with the datablocks the old add-on made under their old global
names. Saved, then opened with this add-on: its ``load_post`` handler migrates.
"""
import bpy
import pytest


def old_layout_file(path, with_head=True):
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    head = None
    if with_head:
        bpy.ops.mesh.primitive_cube_add()
        head = bpy.context.active_object
        head.name = "Cube"
    collections = {}
    for name in ("FaceSynth Photos", "FaceSynth Cameras", "FaceSynth Features"):
        collections[name] = bpy.data.collections.new(name)
        scene.collection.children.link(collections[name])
    image = bpy.data.images.new("front.png", 8, 6)
    plane = bpy.data.objects.new("FaceSynth Photo front.png", bpy.data.meshes.new("FaceSynth Plane front.png"))
    collections["FaceSynth Photos"].objects.link(plane)
    camera = bpy.data.objects.new("FaceSynth Camera front.png", bpy.data.cameras.new("FaceSynth Camera front.png"))
    collections["FaceSynth Cameras"].objects.link(camera)
    empty = bpy.data.objects.new("FaceSynth Feature nose", None)
    empty.location = (0.1, 0.2, 0.3)
    collections["FaceSynth Features"].objects.link(empty)
    texture = bpy.data.images.new("FaceSynth Texture", 4, 4)
    material = bpy.data.materials.new("FaceSynth Head")
    material.node_tree.nodes.new("ShaderNodeTexImage").image = texture
    if head is not None:
        head.data.materials.append(material)  # the old bake put it on the head
    old = {
        "photos": [{"name": "front.png", "image": image, "width": 8, "height": 6, "focal_px": 9.5,
                    "plane": plane, "camera": camera, "fitted": True,
                    "fit_R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], "fit_t": [0.0, 0.0, 5.0],
                    "fit_focal_px": 9.0, "rms_px": 0.7,
                    "points": [{"name": "nose", "co": [1.5, 2.5], "error_px": 0.25},
                               {"name": "chin", "co": [3.0, 4.0]}]}],
        "active_photo": 0,
        "features": [{"name": "nose", "description": "the tip of the nose", "side": "centre", "empty": empty,
                      "rms_px": 0.4, "initial": True}, {"name": "chin"}],
        "active_feature": 1,
        "bindings": [{"name": "nose", "vertex": 3}, {"name": "chin", "vertex": 5}],
        "fitted": True, "fit_converged": True, "fit_iterations": 7, "fit_rms_px": 0.61,
        "fit_report": '{"converged": true}', "texture": texture,
        "plane_height": 0.5, "deform_target": 1, "bake_resolution": 256,
    }
    if head is not None:
        old["head"] = head
        old["fitted_object"] = head
    system = scene.bl_system_properties_get(do_create=True)
    if "facesynth" in system:
        del system["facesynth"]
    system["facesynth"] = old
    assert scene.facesynth.get("photos") is not None and scene.facesynth.layout_version == 0
    bpy.ops.wm.save_as_mainfile(filepath=str(path))


def test_an_old_file_opens_migrated_to_the_head_and_keeps_its_old_values(installed, tmp_path):
    path = tmp_path / "old.blend"
    old_layout_file(path)
    bpy.ops.wm.open_mainfile(filepath=str(path))
    scene = bpy.context.scene
    settings = scene.facesynth
    head = bpy.data.objects["Cube"]
    assert settings.head == head and settings.layout_version == 2
    head_state = head.facesynth
    assert [(s.name, s.kind) for s in head_state.photo_sets] == [("neutral", "NEUTRAL")]
    neutral = head_state.photo_sets[0]
    photo = neutral.photos["front.png"]
    assert photo.image == bpy.data.images["front.png"] and (photo.width, photo.height) == (8, 6)
    assert photo.focal_px == pytest.approx(9.5) and photo.fitted and photo.rms_px == pytest.approx(0.7)
    assert tuple(photo.fit_t) == pytest.approx((0.0, 0.0, 5.0)) and photo.fit_focal_px == pytest.approx(9.0)
    assert {p.name: (tuple(p.co), p.source) for p in photo.points} == {
        "nose": ((1.5, 2.5), "clicked"), "chin": ((3.0, 4.0), "clicked")}
    assert photo.points["nose"].error_px == pytest.approx(0.25) and photo.points["chin"].error_px == -1.0
    assert neutral.fitted and neutral.fit_converged and neutral.fit_iterations == 7
    assert neutral.fit_report == '{"converged": true}'
    assert neutral.texture.name == "FaceSynth Cube neutral Texture"
    assert neutral.material.name == "FaceSynth Cube neutral"
    assert [(f.name, f.description, f.side, f.initial) for f in head_state.features] == [
        ("nose", "the tip of the nose", "centre", True), ("chin", "", "", False)]
    assert head_state.active_feature == 1 and head_state.fitted_object == head
    assert {b.name: b.vertex for b in head_state.bindings} == {"nose": 3, "chin": 5}
    # the datablocks moved into the head's collections and took per-head names
    assert photo.plane.name == "FaceSynth Cube neutral Photo front.png"
    assert photo.camera.name == "FaceSynth Cube neutral Camera front.png"
    assert neutral.collection.name == "FaceSynth Cube neutral"
    assert photo.plane.name in neutral.collection.objects and photo.camera.name in neutral.collection.objects
    assert head_state.collection.name == "FaceSynth Cube" and neutral.collection.name in head_state.collection.children
    empty = head_state.features["nose"].empty
    assert empty.name == "FaceSynth Cube Feature nose" and empty.name in head_state.features_collection.objects
    assert not {"FaceSynth Photos", "FaceSynth Cameras", "FaceSynth Features"} & set(bpy.data.collections.keys())
    # scene-wide settings stayed; the compatibility views read the head's neutral set
    assert settings.plane_height == pytest.approx(0.5) and settings.deform_target == "NEW_OBJECT"
    assert settings.bake_resolution == 256
    assert settings.fitted and settings.fit_converged and settings.fit_rms_px == pytest.approx(0.61)
    assert settings.fit_iterations == 7 and settings.texture == neutral.texture
    assert [p.name for p in settings.photos] == ["front.png"] and len(settings.bindings) == 2
    # the old values remain readable as raw ID properties (the RNA no longer defines them)
    assert "photos" not in settings.bl_rna.properties and "fit_rms_px" not in settings.bl_rna.properties
    assert settings.get("fit_rms_px") == pytest.approx(0.61)
    assert settings.get("photos")[0]["points"][0]["name"] == "nose"
    # saved and opened again: migrated once, not twice
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "again.blend"))
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "again.blend"))
    head_state = bpy.data.objects["Cube"].facesynth
    assert len(head_state.photo_sets) == 1 and len(head_state.photo_sets[0].photos) == 1
    assert len(head_state.features) == 2


def test_an_old_file_without_a_head_migrates_to_the_pending_state_the_next_head_adopts(installed, tmp_path):
    path = tmp_path / "old_no_head.blend"
    old_layout_file(path, with_head=False)
    bpy.ops.wm.open_mainfile(filepath=str(path))
    settings = bpy.context.scene.facesynth
    assert settings.head is None
    pending = settings.pending
    assert [p.name for p in pending.photo_sets[0].photos] == ["front.png"]
    assert pending.photo_sets[0].photos[0].plane.name == "FaceSynth neutral Photo front.png"
    assert bpy.ops.facesynth.add_generic_head(replace_features=False) == {"FINISHED"}
    head = settings.head
    assert [p.name for p in head.facesynth.photo_sets[0].photos] == ["front.png"]
    assert not len(pending.photo_sets) and not len(pending.features)
    assert head.facesynth.photo_sets[0].photos[0].plane.name == f"FaceSynth {head.name} neutral Photo front.png"
    assert "nose" in head.facesynth.features and head.facesynth.features["nose"].description == "the tip of the nose"
