"""The artist's workflow in real headless bpy (issue 6), run as a batch script would.

The session's ``project`` (conftest.py, built by ``workflow_scene``): a person who is not the
generic head, photographed with Cycles from three known cameras at a small resolution, the
known cameras' projections of the person's landmark vertices plus a little noise as the
"clicks" (points.json), and landmarks.json naming the vertices with a studio's own feature
names. The generic ICT head is imported with Blender's OBJ importer (Y-up centimetres, the
importer's default axes put its Y up along Blender's Z through the object's transform); then
the operators run: import_photos, import_landmarks, import_points. The checks here compare
Blender's own camera projection (``world_to_camera_view``) with the core's.
"""
import json
import os
import pathlib

import numpy as np
import pytest

import bpy
import mathutils

from workflow_scene import (CAMERAS, FOCAL_PX, H, W, addon, blender_pixels, local_vertices, run_inputs,
                            scene_state as _state, start, to_world)


# -- photos -------------------------------------------------------------------------------

def test_import_photos_makes_image_planes_in_a_collection(project):
    scene, head = start(project)
    result = bpy.ops.facesynth.import_photos(directory=str(project["photos"]),
                                             files=[{"name": n} for n in project["names"]])
    assert result == {"FINISHED"}
    settings = scene.facesynth
    assert [p.name for p in settings.photos] == project["names"]
    coll = settings.photo_set.collection  # the pending neutral set's (no head bound yet)
    assert coll.name == "FaceSynth neutral" and coll.name in scene.collection.children
    for photo in settings.photos:
        assert (photo.width, photo.height) == (W, H)
        assert photo.plane.name in coll.objects
        xs = [v.co.x for v in photo.plane.data.vertices]
        ys = [v.co.y for v in photo.plane.data.vertices]
        assert (max(xs) - min(xs)) / (max(ys) - min(ys)) == pytest.approx(W / H)
        corners = np.array([head.matrix_world @ mathutils.Vector(c) for c in head.bound_box])
        assert max(ys) - min(ys) == pytest.approx(np.ptp(corners[:, 2]), rel=1e-5)  # as tall as the head
        assert min(v[0] for v in corners) < photo.plane.location.x - (max(xs) - min(xs)) / 2  # beside it
        assert photo.plane.hide_render
        tex = [n for n in photo.plane.active_material.node_tree.nodes if n.type == "TEX_IMAGE"]
        assert tex and tex[0].image == photo.image


def test_a_folder_without_files_imports_every_image_in_it(project):
    scene, _ = start(project)
    assert bpy.ops.facesynth.import_photos(directory=str(project["photos"])) == {"FINISHED"}
    assert sorted(p.name for p in scene.facesynth.photos) == project["names"]


def test_a_file_chosen_twice_is_imported_once(project):
    scene, _ = start(project)
    name = project["names"][0]
    assert bpy.ops.facesynth.import_photos(directory=str(project["photos"]),
                                           files=[{"name": name}, {"name": name}]) == {"FINISHED"}
    assert [p.name for p in scene.facesynth.photos] == [name]


def test_a_folder_that_does_not_exist_is_named_as_missing(project, tmp_path):
    scene, _ = start(project)
    absent = tmp_path / "no_such_folder"
    with pytest.raises(RuntimeError, match="no_such_folder: no such folder"):
        bpy.ops.facesynth.import_photos(directory=str(absent))
    assert len(scene.facesynth.photos) == 0


def test_a_file_that_is_not_an_image_is_an_error_and_nothing_changes(project, tmp_path):
    scene, _ = start(project)
    (tmp_path / "notes.png").write_text("this is not a picture")
    (tmp_path / "good.png").write_bytes((project["photos"] / "front.png").read_bytes())
    objects_before = len(bpy.data.objects)
    with pytest.raises(RuntimeError, match="notes.png: not an image"):
        bpy.ops.facesynth.import_photos(directory=str(tmp_path), files=[{"name": "good.png"}, {"name": "notes.png"}])
    assert len(scene.facesynth.photos) == 0
    assert len(bpy.data.objects) == objects_before
    assert not [i for i in bpy.data.images if i.name in ("good.png", "notes.png")]


# -- cameras: Blender's projection equals the core's ------------------------------------------

def test_camera_from_core_camera_projects_like_the_core(project):
    """The camera service on a head with a non-identity transform (the importer's rotation, plus
    a move and a uniform scale) and an off-centre principal point."""
    scene, head = start(project)
    head.location = (3.0, -2.0, 1.0)
    head.scale = (0.5, 0.5, 0.5)
    bpy.context.view_layer.update()
    cams = addon("facesynth_addon.services.cameras")
    V = local_vertices(head)[:: 97]
    for name, camera in project["truth"].items():
        obj = cams.make_or_update_camera(scene, name, camera, head)
        bpy.context.view_layer.update()
        got = blender_pixels(scene, obj, to_world(head, V), W, H)
        np.testing.assert_allclose(got, camera.project(V), atol=0.01)


def test_non_uniform_scale_is_refused_with_the_reason(project):
    scene, head = start(project)
    head.scale = (1.0, 2.0, 1.0)
    bpy.context.view_layer.update()
    cams = addon("facesynth_addon.services.cameras")
    with pytest.raises(ValueError, match="non-uniform scale"):
        cams.camera_matrix_world(project["truth"]["front.png"], head)


# -- points and landmarks ----------------------------------------------------------------------

def test_import_points_and_landmarks_fill_the_properties(project):
    scene, head = run_inputs(project)
    settings = scene.facesynth
    assert settings.head == head
    assert {b.name: b.vertex for b in settings.bindings} == project["landmark_map"]
    data = json.loads(project["points"].read_text())
    for entry in data["photos"]:
        photo = settings.photos[pathlib.Path(entry["image"]).name]
        got = {p.name: tuple(p.co) for p in photo.points}
        assert set(got) == set(entry["points"])
        for name, xy in entry["points"].items():
            assert got[name] == pytest.approx(tuple(xy), abs=1e-4)
        assert photo.focal_px == pytest.approx(FOCAL_PX)
        # Only the left photo's principal point is off centre: it is used, the others stay at the centre.
        off_centre = tuple(CAMERAS[photo.name][1]) != (W / 2, H / 2)
        assert photo.use_principal_point == off_centre, photo.name
        if off_centre:
            assert tuple(photo.principal_point) == pytest.approx(CAMERAS[photo.name][1])
    assert sum(p.use_principal_point for p in settings.photos) == 1
    assert set(project["landmark_map"]) <= {f.name for f in settings.features}


def test_export_points_round_trips(project, tmp_path):
    scene, _ = run_inputs(project)
    out = tmp_path / "sub" / "exported.json"
    assert bpy.ops.facesynth.export_points(filepath=str(out)) == {"FINISHED"}
    formats = addon("core.formats")
    again = formats.read_points(out)
    original = formats.read_points(project["points"])
    for a, b in zip(sorted(again.photos, key=lambda p: p.image), sorted(original.photos, key=lambda p: p.image)):
        assert (again.base_dir / a.image).resolve() == (original.base_dir / b.image).resolve()
        assert (a.width, a.height, a.focal_px) == (b.width, b.height, pytest.approx(b.focal_px))
        np.testing.assert_allclose(a.principal_point, b.principal_point)
        assert set(a.points) == set(b.points)
        for name in a.points:
            np.testing.assert_allclose(a.points[name], b.points[name], atol=1e-4)


def test_export_points_lists_the_initial_features_it_has_points_of(project, tmp_path):
    # The initial features no photo has a point of are left out: reading the file back warned of
    # each, and the fit's first stage has no use for them.
    import warnings

    scene, _ = run_inputs(project)
    settings = scene.facesynth
    placed = {p.name for photo in settings.photos for p in photo.points}
    first = next(f for f in settings.features if f.name in placed)
    first.initial = True
    extra = settings.features.add()
    extra.name, extra.initial = "not_placed_anywhere", True
    out = tmp_path / "exported.json"
    assert bpy.ops.facesynth.export_points(filepath=str(out)) == {"FINISHED"}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        points = addon("core.formats").read_points(out)
    assert not caught, [str(w.message) for w in caught]
    assert points.initial == [f.name for f in settings.features if f.initial and f.name in placed]
    assert first.name in points.initial and "not_placed_anywhere" not in points.initial


def test_export_to_a_folder_writes_the_default_name_inside_it(project, tmp_path):
    run_inputs(project)
    folder = tmp_path / "exports"
    folder.mkdir()
    assert bpy.ops.facesynth.export_points(filepath=str(folder) + "/") == {"FINISHED"}
    assert bpy.ops.facesynth.export_landmarks(filepath=str(folder)) == {"FINISHED"}
    assert sorted(p.name for p in folder.iterdir()) == ["landmarks.json", "points.json"]
    assert not (tmp_path / "exports.json").exists()   # not a sibling named after the folder
    formats = addon("core.formats")
    assert len(formats.read_points(folder / "points.json").photos) == len(project["names"])


def test_export_landmarks_round_trips_through_the_core_reader(project, tmp_path):
    scene, head = run_inputs(project)
    out = tmp_path / "exported_landmarks.json"
    assert bpy.ops.facesynth.export_landmarks(filepath=str(out)) == {"FINISHED"}
    formats = addon("core.formats")
    assert formats.read_landmarks(out, n_vertices=len(head.data.vertices)) == project["landmark_map"]
    scene.facesynth.bindings.clear()
    assert not bpy.ops.facesynth.export_landmarks.poll()
    assert bpy.ops.facesynth.import_landmarks(filepath=str(out)) == {"FINISHED"}
    assert {b.name: b.vertex for b in scene.facesynth.bindings} == project["landmark_map"]


def test_points_json_that_does_not_match_is_an_error_and_changes_nothing(project, tmp_path):
    scene, head = run_inputs(project)
    settings = scene.facesynth
    before = {p.name: {q.name: tuple(q.co) for q in p.points} for p in settings.photos}
    data = json.loads(project["points"].read_text())
    data["photos"][1]["width"] = W * 2  # another photo's size: not these photos
    data["photos"][1]["points"] = {"Studio.Point-09": [1.0, 2.0]}
    bad = project["folder"] / "mismatch.json"
    bad.write_text(json.dumps(data))
    with pytest.raises(RuntimeError, match=r"photos\[1\].*not the same photo"):
        bpy.ops.facesynth.import_points(filepath=str(bad))
    broken = tmp_path / "broken.json"
    broken.write_text('{"photos": [{"image": "front.png", "width": 160, "height": 200, "points": {"a": [1]}}]}')
    with pytest.raises(RuntimeError, match=r"photos\[0\]\.points\.a: expected \[x, y\]"):
        bpy.ops.facesynth.import_points(filepath=str(broken))
    after = {p.name: {q.name: tuple(q.co) for q in p.points} for p in settings.photos}
    assert after == before


def test_landmarks_outside_the_mesh_or_on_a_non_mesh_are_errors(project, tmp_path):
    scene, head = start(project)
    bad = tmp_path / "landmarks.json"
    bad.write_text(json.dumps({"nose": 10 ** 6}))
    with pytest.raises(RuntimeError, match="outside"):
        bpy.ops.facesynth.import_landmarks(filepath=str(bad))
    empty = bpy.data.objects.new("Not A Mesh", None)
    scene.collection.objects.link(empty)
    with pytest.raises(RuntimeError, match="not a mesh"):
        bpy.ops.facesynth.import_landmarks(filepath=str(project["landmarks"]), object="Not A Mesh")
    assert len(scene.facesynth.bindings) == 0


def test_fit_without_bindings_is_greyed_out_with_the_reason(project):
    scene, _ = start(project)
    assert not bpy.ops.facesynth.fit.poll()
    assert not bpy.ops.facesynth.bake_texture.poll()


def test_expression_animation_and_export_operators_say_why_they_are_greyed_out(project):
    # Without shape keys on the active object (here: none active), each names what it needs, not
    # "context is incorrect".
    start(project)
    bpy.context.view_layer.objects.active = None
    for operator in (bpy.ops.facesynth.expression_material, bpy.ops.facesynth.export_gltf,
                     bpy.ops.facesynth.export_fbx, bpy.ops.facesynth.key_expression):
        assert not operator.poll()
        with pytest.raises(RuntimeError, match="the active object has no shape keys"):
            operator()


def test_save_and_reload_keeps_photos_points_and_bindings(project, tmp_path):
    scene, head = run_inputs(project)
    settings = scene.facesynth
    settings.bake_resolution = 333
    saved = {p.name: {q.name: tuple(q.co) for q in p.points} for p in settings.photos}
    blend = tmp_path / "inputs.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    bpy.ops.wm.read_homefile(use_empty=True)
    assert len(bpy.context.scene.facesynth.photos) == 0
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    settings = bpy.context.scene.facesynth
    assert {p.name: {q.name: tuple(q.co) for q in p.points} for p in settings.photos} == saved
    assert {b.name: b.vertex for b in settings.bindings} == project["landmark_map"]
    assert settings.head.name == "Head" and settings.bake_resolution == 333
    for photo in settings.photos:
        assert photo.image.filepath.startswith("//"), photo.image.filepath  # relative paths
        assert photo.image.size[:] == (W, H)
        assert photo.plane is not None and photo.plane.name in bpy.data.objects


def test_photos_imported_after_the_first_save_are_relative_to_the_blend_too(project, tmp_path):
    # A project folder moved elsewhere must find every photo, the ones imported after the save too.
    import shutil

    scene, _ = start(project)
    folder = tmp_path / "project"
    shutil.copytree(project["photos"], folder / "photos")
    first, rest = project["names"][0], project["names"][1:]
    assert bpy.ops.facesynth.import_photos(directory=str(folder / "photos"), files=[{"name": first}]) == {"FINISHED"}
    bpy.ops.wm.save_as_mainfile(filepath=str(folder / "head.blend"))
    assert bpy.ops.facesynth.import_photos(directory=str(folder / "photos"),
                                           files=[{"name": n} for n in rest]) == {"FINISHED"}
    bpy.ops.wm.save_mainfile()
    moved = tmp_path / "moved"
    shutil.move(str(folder), str(moved))
    bpy.ops.wm.open_mainfile(filepath=str(moved / "head.blend"))
    photos = bpy.context.scene.facesynth.photos
    assert sorted(p.name for p in photos) == sorted(project["names"])
    for photo in photos:
        assert photo.image.filepath.startswith("//"), photo.image.filepath
        assert os.path.isfile(bpy.path.abspath(photo.image.filepath)), photo.image.filepath
        assert photo.image.size[:] == (W, H)


def test_undo_restores_the_state_before_each_input_step(project):
    scene, head = start(project)
    bpy.ops.ed.undo_push(message="start")
    steps = [
        ("import_photos", dict(directory=str(project["photos"]), files=[{"name": n} for n in project["names"]])),
        ("import_landmarks", dict(filepath=str(project["landmarks"]), object="Head")),
        ("import_points", dict(filepath=str(project["points"]))),
    ]
    for name, kwargs in steps:
        before = _state(bpy.context.scene)
        assert getattr(bpy.ops.facesynth, name)("EXEC_DEFAULT", True, **kwargs) == {"FINISHED"}
        assert _state(bpy.context.scene) != before
        bpy.ops.ed.undo()
        assert _state(bpy.context.scene) == before, name
        bpy.ops.ed.redo()


def test_undo_restores_the_state_before_remove_photo_and_cylindrical_uvs(project):
    scene, head = run_inputs(project)
    bpy.ops.ed.undo_push(message="inputs")
    before = _state(scene)
    scene.facesynth.active_photo = 1
    assert bpy.ops.facesynth.remove_photo("EXEC_DEFAULT", True) == {"FINISHED"}
    assert _state(bpy.context.scene) != before
    bpy.ops.ed.undo()
    assert _state(bpy.context.scene) == before
    head = bpy.data.objects["Head"]
    layers = [uv.name for uv in head.data.uv_layers]
    assert bpy.ops.facesynth.cylindrical_uvs("EXEC_DEFAULT", True, object="Head") == {"FINISHED"}
    assert [uv.name for uv in bpy.data.objects["Head"].data.uv_layers] != layers
    bpy.ops.ed.undo()
    assert [uv.name for uv in bpy.data.objects["Head"].data.uv_layers] == layers
    assert _state(bpy.context.scene) == before


def test_import_points_alone_brings_in_the_photos_it_names(project, tmp_path):
    scene, _ = start(project)
    assert bpy.ops.facesynth.import_points(filepath=str(project["points"])) == {"FINISHED"}
    settings = scene.facesynth
    assert sorted(p.name for p in settings.photos) == project["names"]
    assert all(p.image is not None and p.image.size[:] == (W, H) and p.plane for p in settings.photos)
    # Photos that are not on disk still come in (fitting needs only their sizes), with a warning.
    data = json.loads(project["points"].read_text())
    for entry in data["photos"]:
        entry["image"] = "elsewhere/" + pathlib.Path(entry["image"]).name.replace(".png", "_gone.png")
    (tmp_path / "points.json").write_text(json.dumps(data))
    start(project)
    assert bpy.ops.facesynth.import_points(filepath=str(tmp_path / "points.json")) == {"FINISHED"}
    photos = bpy.context.scene.facesynth.photos
    assert len(photos) == 3 and all(p.image is None and (p.width, p.height) == (W, H) for p in photos)


def _jpeg_with_exif(focal_mm, focal_35):
    """A minimal JPEG header with an EXIF block (little-endian TIFF) holding FocalLength and
    FocalLengthIn35mmFilm in the Exif sub-IFD."""
    import struct

    entries_ifd0 = struct.pack("<HHII", 0x8769, 4, 1, 26)            # ExifIFD pointer -> offset 26
    ifd0 = struct.pack("<H", 1) + entries_ifd0 + struct.pack("<I", 0)  # 8 + 2 + 12 + 4 = 26
    exif_entries = struct.pack("<HHII", 0x920A, 5, 1, 26 + 2 + 24 + 4) + struct.pack("<HHIHH", 0xA405, 3, 1, focal_35, 0)
    exif_ifd = struct.pack("<H", 2) + exif_entries + struct.pack("<I", 0)
    rational = struct.pack("<II", int(focal_mm * 10), 10)
    tiff = b"II*\x00" + struct.pack("<I", 8) + ifd0 + exif_ifd + rational
    app1 = b"Exif\x00\x00" + tiff
    return b"\xff\xd8" + b"\xff\xe1" + struct.pack(">H", len(app1) + 2) + app1 + b"\xff\xd9"


def test_exif_focal_length_and_sensor_width_from_the_35mm_equivalent(installed, tmp_path):
    exif = addon("facesynth_addon.services.exif")
    path = tmp_path / "photo.jpg"
    path.write_bytes(_jpeg_with_exif(4.2, 28))
    mm, sensor = exif.focal_from_file(str(path), 4000, 3000)
    # the 35 mm equivalent is on the diagonal: f_px = 28 * 5000 / 43.27 = 3235.6 px, = 4.2 / sensor * 4000
    assert mm == pytest.approx(4.2) and 4.2 / sensor * 4000 == pytest.approx(28 * 5000 / 43.2666, rel=1e-5)
    _, portrait = exif.focal_from_file(str(path), 3000, 4000)
    assert 4.2 / portrait * 3000 == pytest.approx(28 * 5000 / 43.2666, rel=1e-5)
    path.write_bytes(b"\xff\xd8\xff\xd9")
    assert exif.focal_from_file(str(path), 10, 10) is None


def test_packed_photos_survive_save_and_reload_without_their_files(project, tmp_path):
    import shutil

    photos = tmp_path / "photos"
    shutil.copytree(project["photos"], photos)
    scene, _ = start(project)
    assert bpy.ops.facesynth.import_photos(directory=str(photos), pack=True) == {"FINISHED"}
    blend = tmp_path / "packed.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    shutil.rmtree(photos)
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    for photo in bpy.context.scene.facesynth.photos:
        assert photo.image.packed_file is not None
        assert photo.image.size[:] == (W, H)
        # The packed copy is the photo itself: the same pixels as the render on disk.
        original = bpy.data.images.load(str(project["photos"] / photo.name))
        a, b = (np.empty(W * H * 4, dtype=np.float32) for _ in range(2))
        photo.image.pixels.foreach_get(a)
        original.pixels.foreach_get(b)
        assert b.std() > 0.05
        np.testing.assert_allclose(a, b, atol=1e-6)


def test_remove_photo_takes_its_plane_and_points_and_view_photo_waits_for_a_fit(project):
    scene, head = run_inputs(project)
    settings = scene.facesynth
    assert not bpy.ops.facesynth.view_photo.poll()  # no cameras before the fit
    settings.active_photo = 1
    name, plane = settings.photos[1].name, settings.photos[1].plane.name
    assert bpy.ops.facesynth.remove_photo() == {"FINISHED"}
    assert name not in [p.name for p in settings.photos] and plane not in bpy.data.objects
    assert len(settings.photos) == 2


def test_a_photo_stored_turned_comes_in_upright_as_displayed(installed, tmp_path):
    """Blender ignores EXIF orientation; FORMATS.md's pixels are the photo as displayed."""
    import struct

    bpy.ops.wm.read_homefile(use_empty=True)
    w, h = 64, 32  # stored landscape, with a red left half and a blue right half
    image = bpy.data.images.new("stored", w, h)
    pixels = np.zeros((h, w, 4), dtype=np.float32)
    pixels[..., 3] = 1.0
    pixels[:, : w // 2, 0] = 1.0
    pixels[:, w // 2:, 2] = 1.0
    image.pixels.foreach_set(pixels.reshape(-1))
    image.filepath_raw = str(tmp_path / "stored.jpg")
    image.file_format = "JPEG"
    image.save()
    data = (tmp_path / "stored.jpg").read_bytes()
    ifd = struct.pack("<H", 1) + struct.pack("<HHIHH", 0x0112, 3, 1, 6, 0) + struct.pack("<I", 0)
    app1 = b"Exif\x00\x00" + b"II*\x00" + struct.pack("<I", 8) + ifd
    (tmp_path / "phone.jpg").write_bytes(data[:2] + b"\xff\xe1" + struct.pack(">H", len(app1) + 2) + app1 + data[2:])
    assert bpy.ops.facesynth.import_photos(directory=str(tmp_path), files=[{"name": "phone.jpg"}]) == {"FINISHED"}
    photo = bpy.context.scene.facesynth.photos["phone.jpg"]
    assert (photo.width, photo.height) == (h, w)  # orientation 6: displayed turned 90 degrees clockwise
    shown = addon("facesynth_addon.services.photos").image_pixels(photo.image)
    assert shown[2, h // 2, 0] > 0.8 and shown[-3, h // 2, 2] > 0.8  # red on top, blue below
    assert photo.image.packed_file is not None
