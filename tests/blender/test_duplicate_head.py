"""A Shift+D copy of a fitted head is an independent head (real headless bpy): the copy's state
(``head.facesynth``, copied with the object) pointed at the original's photo planes, cameras,
feature empties and collections, so a Fit on the copy moved the original's cameras and a Remove
Photo on the copy deleted the original's plane and camera. The first FaceSynth operator on the
copy now gives it its own (``services.own_copies``), in its undo step."""
import numpy as np

import bpy

from workflow_scene import run_fit

#: The copy is moved this far (Shift+D, then X 0.5 m), as an artist sets it beside the original.
OFFSET = (0.5, 0.0, 0.0)


def generated(head):
    """{pointer: name} of every object and collection the head's state points at (not the head)."""
    s = head.facesynth
    ids = [s.collection, s.features_collection] + [f.empty for f in s.features]
    for photo_set in s.photo_sets:
        ids.append(photo_set.collection)
        ids += [p for photo in photo_set.photos for p in (photo.plane, photo.camera)]
    return {i.as_pointer(): i.name for i in ids if i is not None}


def shared_names(head, other):
    """Names of the objects and collections both heads' states point at (the same datablocks)."""
    mine = generated(head)
    return {mine[p] for p in set(mine) & set(generated(other))}


def snapshot(head):
    """What the artist sees of a head's photos and fit: each photo's plane and camera (name,
    world matrix, lens), each feature empty (name, world matrix), its collections' objects."""
    s = head.facesynth
    photos = {p.name: (p.plane.name, np.array(p.plane.matrix_world), p.camera.name,
                       np.array(p.camera.matrix_world), p.camera.data.lens)
              for photo_set in s.photo_sets for p in photo_set.photos}
    empties = {f.name: (f.empty.name, np.array(f.empty.matrix_world)) for f in s.features if f.empty}
    collections = {c.name: sorted(o.name for o in c.all_objects) for c in (s.collection, s.features_collection)}
    return photos, empties, collections


def assert_same(now, before):
    photos, empties, collections = now
    assert sorted(photos) == sorted(before[0]) and sorted(empties) == sorted(before[1])
    for name, (plane, P, camera, C, lens) in photos.items():
        plane0, P0, camera0, C0, lens0 = before[0][name]
        assert (plane, camera) == (plane0, camera0)
        np.testing.assert_allclose(P, P0, atol=1e-9)
        np.testing.assert_allclose(C, C0, atol=1e-9)
        assert lens == lens0
    for name, (empty, E) in empties.items():
        assert empty == before[1][name][0]
        np.testing.assert_allclose(E, before[1][name][1], atol=1e-9)
    assert collections == before[2]


def in_head_space(head, obj):
    return np.linalg.inv(np.array(head.matrix_world)) @ np.array(obj.matrix_world)


def shift_d(head):
    for obj in bpy.context.view_layer.objects:
        obj.select_set(False)
    head.select_set(True)
    bpy.context.view_layer.objects.active = head
    assert bpy.ops.object.duplicate_move(TRANSFORM_OT_translate={"value": OFFSET}) == {"FINISHED"}
    copy = bpy.context.view_layer.objects.active
    assert copy != head and copy.name.startswith(head.name)
    return copy


def test_a_shift_d_copy_of_a_fitted_head_fits_and_removes_photos_on_its_own(project, tmp_path):
    scene, head = run_fit(project)
    original = snapshot(head)
    copy = shift_d(head)
    copy_name = copy.name
    shared = shared_names(head, copy)
    assert shared  # what Shift+D gives: the copy's state points at the original's objects
    bpy.ops.ed.undo_push(message="Shift+D")

    scene.facesynth.head = copy                               # the panel's Head field
    assert bpy.ops.facesynth.fit("EXEC_DEFAULT", True) == {"FINISHED"}
    head, copy = bpy.data.objects["Head"], bpy.data.objects[copy_name]
    assert_same(snapshot(head), original)                     # the original's rig did not move
    assert not set(generated(head)) & set(generated(copy))    # nothing shared any more
    assert all(name.startswith(f"FaceSynth {copy_name}") for name in generated(copy).values())
    # The copy's own cameras are the same fit of the same clicks, in its own space: each stands
    # to the copy as the original's stands to the original (the fit reruns to ~1e-6).
    for photo in copy.facesynth.photo_sets[0].photos:
        theirs = head.facesynth.photo_sets[0].photos[photo.name].camera
        np.testing.assert_allclose(in_head_space(copy, photo.camera), in_head_space(head, theirs), atol=1e-4)
    for feature in copy.facesynth.features:
        if feature.empty is not None:
            assert feature.empty.parent == copy

    copy.facesynth.photo_sets[0].active_photo = 0
    removed = copy.facesynth.photo_sets[0].photos[0].name
    assert bpy.ops.facesynth.remove_photo("EXEC_DEFAULT", True) == {"FINISHED"}
    head, copy = bpy.data.objects["Head"], bpy.data.objects[copy_name]
    assert_same(snapshot(head), original)                     # its photo, plane and camera are there
    assert removed not in copy.facesynth.photo_sets[0].photos

    bpy.ops.ed.undo()                                         # the photo comes back on the copy
    copy = bpy.data.objects[copy_name]
    assert removed in copy.facesynth.photo_sets[0].photos
    bpy.ops.ed.undo()                                         # before the fit: shared as Shift+D left it
    head, copy = bpy.data.objects["Head"], bpy.data.objects[copy_name]
    assert shared_names(head, copy) == shared
    assert_same(snapshot(head), original)
    bpy.ops.ed.redo()

    blend = tmp_path / "two heads.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    head, copy = bpy.data.objects["Head"], bpy.data.objects[copy_name]
    assert_same(snapshot(head), original)
    assert not set(generated(head)) & set(generated(copy))
    for obj in (copy, head):                                  # both heads keep working after reload
        bpy.context.scene.facesynth.head = obj
        bpy.context.view_layer.objects.active = obj
        assert bpy.ops.facesynth.fit() == {"FINISHED"}
    assert len(bpy.data.objects["Head"].facesynth.photo_sets[0].photos) == len(original[0])


def test_a_new_object_fit_on_a_shift_d_copy_leaves_the_originals_result(project):
    """The New Object fit result (``fitted_copy``) is the copy's own after Shift+D too: a New
    Object fit on the copy writes a result of its own, beside the copy, and the original's stays
    where it was (it stood beside the original; rewriting it would move it by the offset)."""
    scene, head = run_fit(project, deform_target="NEW_OBJECT")
    result = head.facesynth.fitted_copy
    assert result is not None and result != head
    where = np.array(result.matrix_world)
    shape = np.array([v.co[:] for v in result.data.vertices])
    copy = shift_d(head)
    scene.facesynth.head = copy
    assert bpy.ops.facesynth.fit(deform_target="NEW_OBJECT") == {"FINISHED"}
    mine = copy.facesynth.fitted_copy
    assert mine is not None and mine not in (result, copy, head) and head.facesynth.fitted_copy == result
    assert copy.facesynth.fitted_object == mine and head.facesynth.fitted_object == result
    np.testing.assert_allclose(np.array(result.matrix_world), where, atol=1e-9)
    np.testing.assert_allclose(np.array([v.co[:] for v in result.data.vertices]), shape, atol=1e-9)
    np.testing.assert_allclose(in_head_space(copy, mine), in_head_space(head, result), atol=1e-6)
    assert mine.data != result.data


def test_baking_a_shift_d_copy_leaves_the_originals_texture(project):
    # The bake rewrites its set's texture, coverage and material in place: a copy that kept the
    # original's would re-bake the original's images and point their files at the copy's. The
    # copy bakes its own; the original's images keep their pixels and files.
    scene, head = run_fit(project)
    assert bpy.ops.facesynth.bake_texture(resolution=32) == {"FINISHED"}
    neutral = head.facesynth.photo_sets[0]
    texture, coverage, material = neutral.texture, neutral.coverage, neutral.material
    pixels = np.array(texture.pixels[:])
    files = (texture.filepath_raw, coverage.filepath_raw)
    copy = shift_d(head)
    copy_name = copy.name
    scene.facesynth.head = copy
    bpy.context.view_layer.objects.active = copy
    assert bpy.ops.facesynth.bake_texture(resolution=64) == {"FINISHED"}
    head, copy = bpy.data.objects["Head"], bpy.data.objects[copy_name]
    mine, theirs = copy.facesynth.photo_sets[0], head.facesynth.photo_sets[0]
    assert (theirs.texture, theirs.coverage, theirs.material) == (texture, coverage, material)
    assert tuple(texture.size) == (32, 32) and np.array_equal(np.array(texture.pixels[:]), pixels)
    assert (texture.filepath_raw, coverage.filepath_raw) == files
    assert mine.texture not in (None, texture) and tuple(mine.texture.size) == (64, 64)
    assert mine.material not in (None, material) and mine.coverage not in (None, coverage)
    assert copy_name in mine.texture.name and copy_name in mine.material.name


def test_switching_a_copys_photo_set_leaves_the_originals_collections(project, tmp_path):
    # Before any operator has run on a Shift+D copy, its state points at the original's set
    # collections; switching the copy's active set (the property the panel's list sets) used to
    # hide and show those, the original's. Now the copy gets its own first: the original's
    # collections keep their visibility, the copy's follow its switch.
    from test_photo_sets import write_photos

    scene, head = run_fit(project)
    assert bpy.ops.facesynth.add_photo_set(name="smile") == {"FINISHED"}
    assert bpy.ops.facesynth.import_photos(directory=write_photos(tmp_path / "smile", ["front.png"])) == {"FINISHED"}
    assert bpy.ops.facesynth.set_active_photo_set(name="neutral") == {"FINISHED"}
    sets = head.facesynth.photo_sets
    before = {s.name: s.collection.hide_viewport for s in sets}
    assert before == {"neutral": False, "smile": True}
    copy = shift_d(head)
    assert shared_names(head, copy)
    copy.facesynth.active_set = list(copy.facesynth.photo_sets.keys()).index("smile")
    assert {s.name: s.collection.hide_viewport for s in head.facesynth.photo_sets} == before
    assert {s.name: s.collection.hide_viewport for s in copy.facesynth.photo_sets} == {"neutral": True, "smile": False}
    assert not shared_names(head, copy)
    assert all(s.collection.name.startswith(f"FaceSynth {copy.name}") for s in copy.facesynth.photo_sets)
    # and so they stay in the file
    copy_name, blend = copy.name, tmp_path / "switched.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    head, copy = bpy.data.objects["Head"], bpy.data.objects[copy_name]
    assert {s.name: s.collection.hide_viewport for s in head.facesynth.photo_sets} == before
    assert {s.name: s.collection.hide_viewport for s in copy.facesynth.photo_sets} == {"neutral": True, "smile": False}
    assert not shared_names(head, copy)
