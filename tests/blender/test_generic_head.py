"""``facesynth.add_generic_head`` in real headless Blender, from the installed extension zip."""
import importlib
import json

import bpy
import numpy as np

from blender_session import EXTENSION_MODULE, REPO


def _stored_obj_counts():
    v = f = 0
    with open(REPO / "core" / "data" / "generic_head.obj", encoding="utf-8") as handle:
        for line in handle:
            v += line.startswith("v ")
            f += line.startswith("f ")
    return v, f


def test_adds_the_head_with_uvs_and_bindings(empty_scene):
    scene = empty_scene
    result = bpy.ops.facesynth.add_generic_head()
    assert result == {"FINISHED"}
    obj = bpy.context.view_layer.objects.active
    assert obj.type == "MESH" and obj.name in scene.collection.all_objects
    mesh = obj.data
    n_v, n_f = _stored_obj_counts()
    assert len(mesh.vertices) == n_v and len(mesh.polygons) == n_f
    assert mesh.uv_layers.active is not None
    uv = np.empty(len(mesh.loops) * 2, dtype=np.float32)
    mesh.uv_layers.active.data.foreach_get("uv", uv)
    assert 0.0 <= uv.min() and uv.max() <= 1.0 and np.ptp(uv) > 0.9
    # Life size in metres by default: about 32 cm from the neck to the top of the head.
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    assert 0.25 < np.ptp(co[:, 2]) < 0.40
    # Bindings: in the workflow's storage and on the object, every default feature.
    landmarks = json.loads((REPO / "core" / "data" / "generic_head_landmarks.json").read_text())
    settings = scene.facesynth
    assert settings.head == obj
    assert {b.name: b.vertex for b in settings.bindings} == landmarks
    assert dict(obj["facesynth_landmarks"].to_dict()) == landmarks
    features = json.loads((REPO / "core" / "data" / "features.json").read_text())["features"]
    assert [f.name for f in settings.features] == [f["name"] for f in features]
    assert sum(f.initial for f in settings.features) == sum(f["initial"] for f in features)
    # The nose tip is the most forward vertex (-Y) and the person's left eye is at +X.
    assert co[landmarks["nose_tip"], 1] <= co[:, 1].min() + 1e-4
    assert co[landmarks["eye_outer_l"], 0] > 0 > co[landmarks["eye_outer_r"], 0]
    # The eyeballs and the mouth backing come along after the skin (issue 15), and the fit will
    # recognise this object's vertices (float32, metres) as the default head's and keep them rigid.
    parts = json.loads((REPO / "core" / "data" / "generic_head_parts.json").read_text())
    assert len(mesh.vertices) == max(p["first"] + p["count"] for p in parts["parts"]) > parts["n_skin"]
    head_parts = importlib.import_module(f"{EXTENSION_MODULE}.core.head_parts")
    assert head_parts.parts_if_default_head(co) == parts
    eye = parts["parts"][0]
    ball = co[eye["first"]:eye["first"] + eye["count"]]
    radius = np.linalg.norm(ball - 0.01 * np.array(eye["centre"]), axis=1)
    assert np.allclose(radius, 0.012, atol=1e-6)


def test_centimetres_and_undo(empty_scene):
    bpy.ops.ed.undo_push(message="before")
    assert bpy.ops.facesynth.add_generic_head("EXEC_DEFAULT", True, unit="CENTIMETRES") == {"FINISHED"}
    obj = bpy.context.view_layer.objects.active
    co = np.empty(len(obj.data.vertices) * 3, dtype=np.float32)
    obj.data.vertices.foreach_get("co", co)
    assert 25 < np.ptp(co.reshape(-1, 3)[:, 2]) < 40
    bpy.ops.ed.undo()
    assert not [o for o in bpy.data.objects if o.type == "MESH"]
