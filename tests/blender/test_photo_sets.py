"""Photo sets and the per-head state without renders (issue 11): the pending state photos wait in
until a head is bound, adding / switching / removing sets, each set's own images and planes, and
the points' ``source`` through points.json."""
import importlib
import json

import bpy
import pytest


def write_photos(folder, names, size=(40, 30)):
    folder.mkdir(parents=True, exist_ok=True)
    for name in names:
        image = bpy.data.images.new(name, *size)
        image.filepath_raw = str(folder / name)
        image.file_format = "PNG"
        image.save()
        bpy.data.images.remove(image)
    return str(folder)


def test_photos_before_the_head_wait_and_are_adopted_by_the_head_bound_next(empty_scene, tmp_path):
    settings = empty_scene.facesynth
    directory = write_photos(tmp_path / "neutral", ["a.png", "b.png"])
    assert bpy.ops.facesynth.import_photos(directory=directory) == {"FINISHED"}
    assert settings.head is None and [p.name for p in settings.pending.photo_sets[0].photos] == ["a.png", "b.png"]
    assert [p.name for p in settings.photos] == ["a.png", "b.png"]  # the scene's view shows them
    plane = settings.photos[0].plane
    assert plane.name == "FaceSynth neutral Photo a.png"
    assert bpy.ops.facesynth.add_generic_head() == {"FINISHED"}
    head = settings.head
    head_state = head.facesynth
    assert [p.name for p in head_state.photo_sets[0].photos] == ["a.png", "b.png"] and not settings.pending.photo_sets
    assert head_state.photo_sets[0].photos[0].plane == plane
    # named after the head, the added default head "Head": FaceSynth once in the name
    assert head.name == "Head" and plane.name == "FaceSynth Head neutral Photo a.png"
    assert plane.name in head_state.photo_sets[0].collection.objects
    assert head_state.photo_sets[0].collection.name in head_state.collection.children
    assert len(head_state.features) > 60 and len(head_state.bindings) > 60


def test_sets_switch_hide_and_remove_with_their_own_images(empty_scene, tmp_path):
    settings = empty_scene.facesynth
    assert bpy.ops.facesynth.add_generic_head() == {"FINISHED"}
    head = settings.head
    neutral_dir = write_photos(tmp_path / "neutral", ["front.png", "side.png"])
    smile_dir = write_photos(tmp_path / "smile", ["front.png"])
    assert bpy.ops.facesynth.import_photos(directory=neutral_dir) == {"FINISHED"}
    assert bpy.ops.facesynth.add_photo_set(name="smile") == {"FINISHED"}
    assert bpy.ops.facesynth.import_photos(directory=smile_dir) == {"FINISHED"}
    sets = head.facesynth.photo_sets
    assert [(s.name, s.kind, len(s.photos)) for s in sets] == [("neutral", "NEUTRAL", 2), ("smile", "EXPRESSION", 1)]
    assert sets["neutral"].collection.hide_viewport and not sets["smile"].collection.hide_viewport
    front = sets["neutral"].photos["front.png"], sets["smile"].photos["front.png"]
    assert front[0].image != front[1].image and front[0].plane != front[1].plane
    assert front[1].plane.name == f"FaceSynth {head.name} smile Photo front.png"
    assert bpy.ops.facesynth.set_active_photo_set(name="neutral") == {"FINISHED"}
    assert not sets["neutral"].collection.hide_viewport and sets["smile"].collection.hide_viewport
    assert [p.name for p in settings.photos] == ["front.png", "side.png"]
    head.facesynth.active_set = 1  # the index property does the same
    assert sets["neutral"].collection.hide_viewport and not sets["smile"].collection.hide_viewport
    with pytest.raises(RuntimeError, match="no photo set nope"):
        bpy.ops.facesynth.set_active_photo_set(name="nope")
    plane = front[1].plane.name
    assert bpy.ops.facesynth.remove_photo_set(index=1) == {"FINISHED"}
    assert [s.name for s in sets] == ["neutral"] and plane not in bpy.data.objects
    assert not sets["neutral"].collection.hide_viewport
    with pytest.raises(RuntimeError, match="already has a neutral photo set"):
        bpy.ops.facesynth.add_photo_set(name="other", kind="NEUTRAL")


def test_point_sources_survive_import_and_export_of_points_json(empty_scene, tmp_path):
    directory = write_photos(tmp_path, ["a.png"])
    points = {"photos": [{"image": "a.png", "width": 40, "height": 30,
                          "points": {"nose_tip": [10.0, 12.0], "chin": [20.0, 25.0], "eye_outer_l": [5.0, 5.0]},
                          "sources": {"chin": "detected", "eye_outer_l": "mirrored"}}]}
    path = tmp_path / "points.json"
    path.write_text(json.dumps(points))
    assert bpy.ops.facesynth.import_photos(directory=directory) == {"FINISHED"}
    assert bpy.ops.facesynth.import_points(filepath=str(path)) == {"FINISHED"}
    photo = empty_scene.facesynth.photos[0]
    assert {p.name: p.source for p in photo.points} == {"nose_tip": "clicked", "chin": "detected",
                                                         "eye_outer_l": "mirrored"}
    out = tmp_path / "out.json"
    assert bpy.ops.facesynth.export_points(filepath=str(out)) == {"FINISHED"}
    data = json.loads(out.read_text())
    assert data["photos"][0]["sources"] == {"chin": "detected", "eye_outer_l": "mirrored"}
    services = importlib.import_module("bl_ext.user_default.facesynth.facesynth_addon.services.points")
    assert set(services.fit_points(photo)) == {"nose_tip", "chin"}  # a mirrored proposal is not fitted


def test_picking_a_head_in_the_panel_adopts_the_waiting_photos(empty_scene, tmp_path):
    settings = empty_scene.facesynth
    assert bpy.ops.facesynth.import_photos(directory=write_photos(tmp_path, ["a.png"])) == {"FINISHED"}
    bpy.ops.mesh.primitive_cube_add()
    cube = bpy.context.active_object
    settings.head = cube  # the Head field: its update adopts
    assert [p.name for p in cube.facesynth.photo_sets[0].photos] == ["a.png"] and not settings.pending.photo_sets
    assert cube.facesynth.photo_sets[0].photos[0].plane.name == "FaceSynth Cube neutral Photo a.png"


def test_importing_a_photo_whose_plane_was_deleted_gives_it_a_plane_again(empty_scene, tmp_path):
    # The artist deleted a photo's image plane by hand: importing the photo again restores its
    # plane (in its set's collection, its points kept) instead of refusing it as already imported;
    # a photo that still has its plane is refused as before; undo takes the new plane away.
    settings = empty_scene.facesynth
    assert bpy.ops.facesynth.add_generic_head() == {"FINISHED"}
    head = settings.head
    directory = write_photos(tmp_path / "neutral", ["front.png", "side.png"])
    assert bpy.ops.facesynth.import_photos(directory=directory) == {"FINISHED"}
    photo_set = head.facesynth.photo_sets[0]
    front = photo_set.photos["front.png"]
    for name, co in (("nose_tip", (20.0, 15.0)), ("chin", (20.0, 25.0))):
        point = front.points.add()
        point.name, point.co = name, co
    old_name = front.plane.name
    bpy.data.objects.remove(front.plane)
    assert front.plane is None
    bpy.ops.ed.undo_push(message="plane deleted")
    assert bpy.ops.facesynth.import_photos("EXEC_DEFAULT", True, directory=directory,
                                           files=[{"name": "front.png"}]) == {"FINISHED"}
    front = head.facesynth.photo_sets[0].photos["front.png"]
    assert front.plane is not None and front.plane.name == old_name
    assert front.plane.name in head.facesynth.photo_sets[0].collection.objects
    assert [(p.name, tuple(p.co)) for p in front.points] == [("nose_tip", (20.0, 15.0)), ("chin", (20.0, 25.0))]
    assert len(head.facesynth.photo_sets[0].photos) == 2
    # still there: refused, nothing added
    with pytest.raises(RuntimeError, match="already imported"):
        bpy.ops.facesynth.import_photos(directory=directory, files=[{"name": "side.png"}])
    assert len(head.facesynth.photo_sets[0].photos) == 2
    bpy.ops.ed.undo()
    head = bpy.context.scene.facesynth.head  # (undo reloads the scene's data)
    assert head.facesynth.photo_sets[0].photos["front.png"].plane is None
