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


def test_the_fit_operator_keeps_the_added_heads_eyeballs_rigid(empty_scene):
    """The add-on's fit (``FACESYNTH_OT_fit.compute``, the core call the operator makes off the main
    thread) on the added default head: its eyeballs come out spheres (issue 15), as the head's
    vertices are recognised as the default head's. The photos: the head itself, enlarged by 6 %
    and bent a little, its features projected into three cameras."""
    assert bpy.ops.facesynth.add_generic_head() == {"FINISHED"}
    obj = bpy.context.view_layer.objects.active
    mesh = obj.data
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    vertices = co.reshape(-1, 3).astype(np.float64)
    landmarks = dict(obj["facesynth_landmarks"].to_dict())
    core = lambda name: importlib.import_module(f"{EXTENSION_MODULE}.core.{name}")
    camera, formats = core("camera"), core("formats")
    head_service = importlib.import_module(f"{EXTENSION_MODULE}.facesynth_addon.services.head")
    fit_op = importlib.import_module(f"{EXTENSION_MODULE}.facesynth_addon.operators.fit")
    person = 1.06 * vertices + 0.002 * np.sin(40 * vertices[:, [2, 0, 1]])
    centre = person[[landmarks["nose_tip"]]].mean(axis=0)
    photos = []
    for k, yaw in enumerate((-35.0, 0.0, 35.0)):
        a = np.radians(yaw)
        R, t = camera.look_at(centre + 0.6 * np.array([np.sin(a), -np.cos(a), 0.1]), centre)
        cam = camera.Camera(R, t, 900.0, [300.0, 400.0], 600, 800)
        xy = cam.project(np.array([person[v] for v in landmarks.values()]))
        points = {n: p for n, p in zip(landmarks, xy.tolist())
                  if ("_l" not in n[-2:] or yaw >= 0) and ("_r" not in n[-2:] or yaw <= 0)}
        photos.append(formats.PhotoPoints(f"p{k}.png", 600, 800, 900.0, np.array([300.0, 400.0]), points))
    triangles, _ = head_service.triangles(mesh)
    job = {"points": formats.PointsFile(photos), "vertices": vertices, "triangles": triangles,
           "landmarks": landmarks, "deform": True, "refine": True}
    _, deformed = fit_op.FACESYNTH_OT_fit.compute(None, job, None)
    parts = json.loads((REPO / "core" / "data" / "generic_head_parts.json").read_text())
    # the same fit without the rigid step bends them: what the check below would see
    _, bent = core("fitting").fit_and_deform(job["points"], (vertices, triangles), landmarks)
    for part in parts["parts"][:2]:
        for shape, rigid in ((deformed, True), (bent, False)):
            ball = shape[part["first"]:part["first"] + part["count"]]
            generic = vertices[part["first"]:part["first"] + part["count"]]
            pairs = np.random.default_rng(0).integers(0, part["count"], size=(500, 2))
            pairs = pairs[pairs[:, 0] != pairs[:, 1]]
            ratio = (np.linalg.norm(ball[pairs[:, 0]] - ball[pairs[:, 1]], axis=1)
                     / np.linalg.norm(generic[pairs[:, 0]] - generic[pairs[:, 1]], axis=1))
            # rigid with a uniform scale (float32 input); the RBF alone: measured spread > 1e-3
            assert (np.ptp(ratio) < 1e-5 * ratio.mean()) == rigid, (rigid, np.ptp(ratio))


def test_refine_to_photos_keeps_the_added_heads_eyeballs_spheres(empty_scene):
    """The add-on's Refine to Photos (``FACESYNTH_OT_refine_to_photos.compute``, the core call the
    operator makes off the main thread) on the added default head: its rigid parts (the parts
    file, read by the test: the two eyeballs) move rigidly, every distance within an eyeball
    kept; the skin moves. The photos: blocky noise through three cameras."""
    assert bpy.ops.facesynth.add_generic_head() == {"FINISHED"}
    obj = bpy.context.view_layer.objects.active
    co = np.empty(len(obj.data.vertices) * 3, dtype=np.float32)
    obj.data.vertices.foreach_get("co", co)
    vertices = co.reshape(-1, 3).astype(np.float64)
    core = lambda name: importlib.import_module(f"{EXTENSION_MODULE}.core.{name}")
    camera = core("camera")
    head_service = importlib.import_module(f"{EXTENSION_MODULE}.facesynth_addon.services.head")
    refine_op = importlib.import_module(f"{EXTENSION_MODULE}.facesynth_addon.operators.refine")
    centre = vertices.mean(axis=0)
    rng = np.random.default_rng(5)
    cameras, images = [], []
    for yaw in (-30.0, 0.0, 30.0):
        a = np.radians(yaw)
        R, t = camera.look_at(centre + 0.6 * np.array([np.sin(a), -np.cos(a), 0.05]), centre)
        cameras.append(camera.Camera(R, t, 700.0, [160.0, 160.0], 320, 320))
        # noise smoothed over ~3 px by a 2 x 2 box repeated (no scipy here: Blender has none)
        noise = rng.random((80, 80, 3)).repeat(4, axis=0).repeat(4, axis=1)
        images.append(np.clip((noise - 0.5) * 0.8 + 0.5, 0, 1).astype(np.float32))
    triangles, _ = head_service.triangles(obj.data)
    job = {"vertices": vertices, "triangles": triangles, "cameras": cameras, "images": images, "fixed": [],
           "smoothness": 0.5, "levels": 1, "usable": None, "silhouettes": None}
    result = refine_op.FACESYNTH_OT_refine_to_photos.compute(None, job, None)
    parts = json.loads((REPO / "core" / "data" / "generic_head_parts.json").read_text())
    moved = np.linalg.norm(result.vertices - vertices, axis=1)
    assert moved[:parts["n_skin"]].max() > 1e-3 * np.ptp(vertices, axis=0).max()
    balls = [p for p in parts["parts"] if p["kind"] == "eyeball"]
    assert len(balls) == 2
    pairs = np.random.default_rng(0).integers(0, balls[0]["count"], size=(2000, 2))
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    for part in balls:
        a, b = part["first"] + pairs[:, 0], part["first"] + pairs[:, 1]
        ratio = (np.linalg.norm(result.vertices[a] - result.vertices[b], axis=1)
                 / np.linalg.norm(vertices[a] - vertices[b], axis=1))
        # rigid: kept to 1e-14 or so; bent vertex by vertex, as before, they spread by 0.05 and more
        assert np.abs(ratio - 1.0).max() < 1e-9, (part["name"], np.abs(ratio - 1.0).max())
