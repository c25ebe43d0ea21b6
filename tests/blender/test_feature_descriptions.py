"""The feature list with each feature's description and side (issue 4: "shown in the placement
tool as the list the artist steps through, with the description"), in real headless Blender.

Tested: the default head's features carry the default set's descriptions and sides; the
placement tool's header text (``scene_status_text`` / ``status_text``, the functions its modal
``_status`` shows) names the active feature with its description and how many and which features
are not placed yet on the current photo; the descriptions survive save and reload;
``facesynth.load_features`` fills the list for any mesh from the default set or a studio's
features.json and reports a bad one without changing anything. The modal tool's header itself
needs a window (see test_placement.py); what it shows is what these functions return.
"""
import importlib
import json

import bpy
import pytest

from blender_session import EXTENSION_MODULE, REPO

SIDES = {"left", "right", "centre"}


def placement():
    return importlib.import_module(f"{EXTENSION_MODULE}.facesynth_addon.operators.placement")


def point_service():
    return importlib.import_module(f"{EXTENSION_MODULE}.facesynth_addon.services.points")


def default_set():
    return json.loads((REPO / "core" / "data" / "features.json").read_text(encoding="utf-8"))["features"]


def features_of(settings):
    return [(f.name, f.description, f.side, f.curve, f.curve_order, f.initial) for f in settings.features]


def add_photo(tmp_path, name="front.png", size=(120, 160)):
    image = bpy.data.images.new(name, *size)
    image.filepath_raw = str(tmp_path / name)
    image.file_format = "PNG"
    image.save()
    bpy.data.images.remove(image)
    assert bpy.ops.facesynth.import_photos(directory=str(tmp_path), files=[{"name": name}]) == {"FINISHED"}


def test_default_head_features_have_the_sets_descriptions_and_sides(empty_scene):
    assert bpy.ops.facesynth.add_generic_head() == {"FINISHED"}
    settings = empty_scene.facesynth
    expected = default_set()
    assert [f.name for f in settings.features] == [f["name"] for f in expected]
    for feature, entry in zip(settings.features, expected):
        assert feature.description.strip(), feature.name
        assert feature.side in SIDES, (feature.name, feature.side)
        assert (feature.description, feature.side) == (entry["description"], entry["side"])
        assert feature.initial == entry.get("initial", False)


def test_status_text_names_the_active_feature_its_description_and_the_unplaced(empty_scene, tmp_path):
    p, svc = placement(), point_service()
    assert bpy.ops.facesynth.add_generic_head() == {"FINISHED"}
    add_photo(tmp_path)
    settings = empty_scene.facesynth
    photo = settings.photos[0]
    names = [f.name for f in settings.features]
    for name in names[:3] + names[5:7]:
        svc.set_point(photo, name, (10.0, 20.0))
    settings.active_feature = 4
    active = settings.features[4]
    text = p.scene_status_text(settings, 0)
    unplaced = len(names) - 5
    assert active.name in text and active.description in text
    assert f"{unplaced} of {len(names)} not placed" in text and photo.name in text
    # Which ones: the first unplaced in list order are named, the placed ones are not.
    listed = p.scene_status_lines(settings, 0)[1].partition("not placed yet: ")[2].partition(", ... (+")[0]
    assert listed.split(", ") == [n for n in names if n not in names[:3] + names[5:7]][:p.UNPLACED_SHOWN]
    assert f"+{unplaced - p.UNPLACED_SHOWN} more" in text
    # Moving on: the header follows the active feature.
    settings.active_feature = 5
    assert settings.features[5].description in p.scene_status_text(settings, 0)
    # No current photo: not placed on any photo (the same five are placed on the only photo).
    assert f"{unplaced} of {len(names)} not placed on any photo" in p.scene_status_text(settings, None)
    # All placed on the photo.
    for name in names:
        svc.set_point(photo, name, (1.0, 1.0))
    assert "not placed" not in p.scene_status_text(settings, 0)
    assert f"all {len(names)} placed" in p.scene_status_text(settings, 0)


def test_status_text_leaves_out_what_a_free_feature_set_does_not_give(installed):
    p = placement()
    plain = p.status_text("chin_dot", "", "", ["chin_dot", "scar"], count=2, index=0, photo="a.jpg")
    assert plain.startswith("Feature 1/2: chin_dot")
    assert "()" not in plain and " - " not in plain.split(p.strings.PLACE_SEPARATOR)[0]
    assert "a.jpg: 2 of 2 not placed yet: chin_dot, scar" in plain and "more" not in plain
    described = p.status_lines("scar", "left end of the scar", "left", [], count=2, index=1)
    assert described == ["Feature 2/2: scar (left) - left end of the scar", "All 2 placed on some photo"]
    # No feature list at all: not "all 0 placed", which reads as done.
    empty = p.status_lines("", "", "", [], count=0, index=0, photo="a.jpg")
    assert not any("all 0 placed" in line.lower() for line in empty)
    assert empty == [p.strings.PLACE_NO_FEATURE, p.strings.PLACE_NO_FEATURE_LIST]


def test_descriptions_survive_save_and_reload(empty_scene, tmp_path):
    assert bpy.ops.facesynth.add_generic_head() == {"FINISHED"}
    before = features_of(empty_scene.facesynth)
    assert all(d for _, d, *_ in before)
    blend = tmp_path / "features.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    bpy.ops.wm.read_homefile(use_empty=True)
    assert len(bpy.context.scene.facesynth.features) == 0
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    assert features_of(bpy.context.scene.facesynth) == before


def test_load_default_features_for_an_own_mesh_keeps_free_names(empty_scene):
    bpy.ops.mesh.primitive_uv_sphere_add()
    settings = empty_scene.facesynth
    settings.head = bpy.context.active_object
    point_service().bind(settings, "studio_mole", 3)  # a name outside the default set, no description
    assert bpy.ops.facesynth.load_features() == {"FINISHED"}
    expected = default_set()
    by_name = {f.name: f for f in settings.features}
    assert len(settings.features) == len(expected) + 1
    assert by_name["studio_mole"].description == "" and by_name["studio_mole"].side == ""
    for entry in expected:
        assert by_name[entry["name"]].description == entry["description"]
        assert by_name[entry["name"]].side == entry["side"]
    assert len(settings.bindings) == 1  # the features' bindings stay the artist's
    # Loading again changes nothing.
    once = features_of(settings)
    assert bpy.ops.facesynth.load_features() == {"FINISHED"}
    assert features_of(settings) == once


def test_load_a_studio_feature_set_replacing_the_list(empty_scene, tmp_path):
    add_photo(tmp_path)
    settings = empty_scene.facesynth
    svc = point_service()
    for name in ("old_unused", "old_placed", "b"):
        svc.ensure_feature(settings, name)
    svc.set_point(settings.photos[0], "old_placed", (5.0, 5.0))
    studio = tmp_path / "studio_features.json"
    studio.write_text(json.dumps({"features": [
        {"name": "a", "description": "tip of the nose", "side": "centre", "initial": True},
        {"name": "b", "description": "left ear lobe, lowest point", "side": "left",
         "curve": "ear_l", "curve_order": 0},
        {"name": "c"}]}), encoding="utf-8")
    assert bpy.ops.facesynth.load_features(filepath=str(studio), replace=True) == {"FINISHED"}
    assert features_of(settings) == [
        ("a", "tip of the nose", "centre", "", 0, True),
        ("b", "left ear lobe, lowest point", "left", "ear_l", 0, False),
        ("c", "", "", "", 0, False),
        ("old_placed", "", "", "", 0, False)]  # placed on a photo: kept, after the file's
    settings.active_feature = 2
    text = placement().scene_status_text(settings, 0)
    assert "Feature 3/4: c" in text and "3 of 4 not placed yet: a, b, c" in text


@pytest.mark.parametrize("content, message", [
    ('{"features": [{"name": "a"}, {"name": "a"}]}', r"features\[1\]\.name.*already features\[0\]"),
    ('{"features": [{"name": "a", "side": "up"}]}', r"features\[0\]\.side"),
    ('{"features": [', r"bad_features\.json"),
])
def test_a_bad_features_json_is_reported_and_changes_nothing(empty_scene, tmp_path, content, message):
    assert bpy.ops.facesynth.add_generic_head() == {"FINISHED"}
    settings = empty_scene.facesynth
    settings.active_feature = 7
    before = features_of(settings)
    bad = tmp_path / "bad_features.json"
    bad.write_text(content, encoding="utf-8")
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.facesynth.load_features(filepath=str(bad), replace=True)
    assert features_of(settings) == before and settings.active_feature == 7
    with pytest.raises(RuntimeError, match="cannot read"):
        bpy.ops.facesynth.load_features(filepath=str(tmp_path / "missing.json"))
    assert features_of(settings) == before


def test_undo_after_loading_features_restores_the_list(empty_scene):
    settings = empty_scene.facesynth
    point_service().ensure_feature(settings, "studio_mole")
    bpy.ops.ed.undo_push(message="start")
    before = features_of(bpy.context.scene.facesynth)
    assert bpy.ops.facesynth.load_features("EXEC_DEFAULT", True, replace=True) == {"FINISHED"}
    assert features_of(bpy.context.scene.facesynth) != before
    bpy.ops.ed.undo()
    assert features_of(bpy.context.scene.facesynth) == before
