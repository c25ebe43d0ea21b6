"""A photographed person with expressions, for the expression tests (issue 11), rendered once.

The person is the ICT FaceKit's ``identity000`` (the truth neutral); their expressions are the
shipped FaceKit shapes moved onto them (E = identity000 + (shape - generic neutral)): a smile
(``mouthSmile_L`` + ``mouthSmile_R``) and a jaw drop (``jawOpen``). The generic head the artist
fits is the ICT generic neutral. Three sessions (neutral, smile, jaw) with three Cycles photos each
(small, 1 sample), every session with its own cameras and the head turned a few degrees and moved
1-2 cm from the neutral session. The clicks are the true projections of the 68 iBUG landmark
vertices plus 0.5 px noise, rounded to float32 (what Blender stores), written as points.json.
"""
import json

import numpy as np

import bpy

from blender_session import EXTENSION_MODULE

W, H = 320, 400
FOCAL_PX = 620.0
NOISE_PX = 0.5
TARGET = (0.0, -2.0, 2.0)
#: Per session: camera centres (head-local, OBJ Y-up, cm) and the head's motion from the neutral
#: session (rotation axis, angle in degrees, shift in cm).
SESSIONS = {
    "neutral": {"cameras": {"front.png": (0.0, 0.0, 70.0), "left.png": (70 * np.sin(0.6), 5.0, 70 * np.cos(0.6)),
                            "right.png": (-70 * np.sin(0.6), -5.0, 70 * np.cos(0.6))},
                "motion": ((0.0, 1.0, 0.0), 0.0, (0.0, 0.0, 0.0))},
    "smile": {"cameras": {"front.png": (3.0, 4.0, 68.0), "left.png": (72 * np.sin(0.5), -3.0, 72 * np.cos(0.5)),
                          "right.png": (-66 * np.sin(0.55), 6.0, 66 * np.cos(0.55))},
              "motion": ((0.3, 1.0, 0.2), 6.0, (1.2, -0.6, 0.8))},
    "jaw": {"cameras": {"front.png": (-4.0, 2.0, 71.0), "left.png": (69 * np.sin(0.62), 2.0, 69 * np.cos(0.62)),
                        "right.png": (-70 * np.sin(0.5), -2.0, 70 * np.cos(0.5))},
            "motion": ((1.0, 0.4, -0.2), 5.0, (-0.9, 1.1, 0.5))},
}
#: A fixed camera rig: the smile again, through the neutral session's own cameras, the head
#: turned 7 degrees and moved 1.5 cm (``same_cameras``: the head's motion is then observable).
SESSIONS["rig"] = {"cameras": SESSIONS["neutral"]["cameras"], "motion": ((0.2, 1.0, -0.3), 7.0, (1.0, 0.8, -0.7))}
EXPRESSIONS = {"smile": ("mouthSmile_L", "mouthSmile_R"), "jaw": ("jawOpen",)}
TRUTH_OF = {"rig": "smile"}


def addon(name):
    import importlib

    return importlib.import_module(f"{EXTENSION_MODULE}.{name}")


def rotation(axis, angle_deg):
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    a = np.radians(angle_deg)
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


def obj_vertices(path):
    return addon("core.obj").read_obj(path).vertices.astype(np.float64)


def mesh_vertices(obj):
    co = np.empty(len(obj.data.vertices) * 3, dtype=np.float32)
    obj.data.vertices.foreach_get("co", co)
    return co.reshape(-1, 3).astype(np.float64)


def evaluated_vertices(obj):
    """The object's shape as Blender evaluates it (shape keys at their values), local space."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    evaluated.to_mesh_clear()
    return co.reshape(-1, 3).astype(np.float64)


def session_cameras(name):
    """{photo: core Camera} of a session as they see the moved head, in the head's own frame:
    a camera (Rc, tc) looking at the head moved by X' = Rm X + tm is (Rc Rm, Rc tm + tc)."""
    cam = addon("core.camera")
    axis, angle, shift = SESSIONS[name]["motion"]
    Rm, tm = rotation(axis, angle), np.asarray(shift, dtype=np.float64)
    out = {}
    for photo, centre in SESSIONS[name]["cameras"].items():
        R, t = cam.look_at(centre, TARGET, up=(0.0, 1.0, 0.0))
        out[photo] = cam.Camera(R @ Rm, R @ tm + t, FOCAL_PX, np.array([W / 2, H / 2]), W, H, image=photo)
    return out


def build(folder, ict):
    """Render the three sessions into ``folder/<session>/`` and write their points.json and one
    landmarks.json; returns the project dict (paths, truth)."""
    from workflow_scene import checker_material, cycles_settings, render

    ibug = json.loads((ict / "vertex_indices.json").read_text())["idx_to_landmark_verts"]
    landmarks = {f"ibug_{n + 1:02d}": int(v) for n, v in enumerate(ibug)}
    generic = obj_vertices(ict / "generic_neutral_mesh.obj")
    neutral = obj_vertices(ict / "identity000.obj")
    truth = {"neutral": neutral}
    for name, shapes in EXPRESSIONS.items():
        truth[name] = neutral + sum(obj_vertices(ict / f"{s}.obj") - generic for s in shapes)
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    bpy.ops.wm.obj_import(filepath=str(ict / "identity000.obj"))
    subject = bpy.context.view_layer.objects.active
    subject.data.materials.clear()
    subject.data.materials.append(checker_material())  # workflow_scene's pattern
    cycles_settings(scene, samples=1)
    cams = addon("facesynth_addon.services.cameras")
    rng = np.random.default_rng(11)
    ids = list(landmarks.values())
    for name in SESSIONS:
        photos = folder / name
        photos.mkdir(parents=True)
        shape = truth[TRUTH_OF.get(name, name)]
        subject.data.vertices.foreach_set("co", shape.astype(np.float32).reshape(-1))
        subject.data.update()
        entries = []
        for photo, camera in session_cameras(name).items():
            obj = cams.make_or_update_camera(scene, f"{name} {photo}", camera, subject)
            render(scene, obj, photos / photo, W, H)
            clicks = camera.project(shape[ids]) + rng.normal(0.0, NOISE_PX, (len(ids), 2))
            clicks = clicks.astype(np.float32).astype(np.float64)
            entries.append({"image": photo, "width": W, "height": H, "focal_px": FOCAL_PX,
                            "points": {n: [float(x), float(y)] for n, (x, y) in zip(landmarks, clicks)}})
        (photos / "points.json").write_text(json.dumps({"photos": entries}, indent=1))
    (folder / "landmarks.json").write_text(json.dumps(landmarks))
    return {"folder": folder, "ict": ict, "mesh": ict / "generic_neutral_mesh.obj", "landmarks": landmarks,
            "landmarks_path": folder / "landmarks.json", "truth": truth, "sessions": list(SESSIONS)}


def photos_of(project, session):
    folder = project["folder"] / session
    return str(folder), [{"name": n} for n in SESSIONS[session]["cameras"]], folder / "points.json"


def fitted_person(project, expressions=("smile", "jaw"), head_name="Head"):
    """A fresh scene: the generic head imported, the neutral session fitted, then each of
    ``expressions`` added as a photo set and captured. Returns (scene, head)."""
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.wm.obj_import(filepath=str(project["mesh"]))
    head = bpy.context.view_layer.objects.active
    head.name = head_name
    add_session(project, "neutral", head)
    assert bpy.ops.facesynth.import_landmarks(filepath=str(project["landmarks_path"])) == {"FINISHED"}
    assert bpy.ops.facesynth.fit() == {"FINISHED"}
    for name in expressions:
        assert bpy.ops.facesynth.add_photo_set(name=name) == {"FINISHED"}
        add_session(project, name, head)
        assert bpy.ops.facesynth.capture_expression() == {"FINISHED"}
    return bpy.context.scene, head


def add_session(project, session, head):
    directory, files, points = photos_of(project, session)
    assert bpy.ops.facesynth.import_photos(directory=directory, files=files) == {"FINISHED"}
    bpy.context.view_layer.objects.active = head
    assert bpy.ops.facesynth.import_points(filepath=str(points)) == {"FINISHED"}


def core_capture(project, head, names=("smile", "jaw")):
    """The same captures computed by the core alone, from the files: the neutral fit
    (``core.fitting.fit_and_deform`` on the head's generic shape) and each expression."""
    formats, fitting, expression = addon("core.formats"), addon("core.fitting"), addon("core.expression")
    head_service = addon("facesynth_addon.services.head")
    generic = head_service.base_vertices(head)
    triangles, _ = head_service.triangles(head.data)
    landmarks = project["landmarks"]
    neutral_points = formats.read_points(project["folder"] / "neutral" / "points.json")
    result, fitted = fitting.fit_and_deform(neutral_points, (generic, triangles), landmarks)
    fitted = np.asarray(fitted, dtype=np.float32).astype(np.float64)  # as the Basis stores it
    single = sorted(n for n, f in (result.report.get("features") or {}).items() if f.get("single_view"))
    out = {"neutral": fitted, "fit": result}
    for name in names:
        points = formats.read_points(project["folder"] / name / "points.json")
        out[name] = expression.capture_expression(points, result.cameras, result.points3d, fitted, triangles,
                                                  landmarks, name=name, neutral_single_view=single)
    return out


def to_truth_frame(project, points3d):
    """(c, Q, d): the neutral fit's similarity onto the true neutral (its landmarks)."""
    similarity = addon("core.similarity")
    names = sorted(points3d)
    truth = project["truth"]["neutral"]
    return similarity.umeyama(np.array([points3d[n] for n in names]),
                              np.array([truth[project["landmarks"][n]] for n in names]))
