"""The photographed person the workflow tests fit, and the checks against that person's truth.

A person who is *not* the generic head: the generic head moved three times along the ICT
identity mode ``identity000`` (the same topology as ``generic_neutral_mesh.obj``). At weight 1
the mode moves the face area by 0.33 cm in the median, but mostly as a change of size, which
no fit can see (the fit's frame has a free scale); at weight 3 the generic head, taken to the
person by the fit's similarity, is 0.185 cm off in the median over the face, twice what the fit
leaves. The person is photographed with Cycles from three known cameras at a small resolution.
The clicks (points.json) are the known cameras' projections of that person's landmark vertices
plus a little noise; landmarks.json names the vertices with a studio's own feature names. The tests
then fit the *generic* head through the add-on's operators, so a fit that deforms nothing, or
cameras that stay where they started, are measurably wrong against the person's true surface
and the true cameras.

Both meshes are imported with Blender's OBJ importer and its default axes (Y-up centimetres,
the importer's rotation in the object's transform): the mesh data, the cameras of ``CAMERAS``
and the fitted results are all in the OBJ's own (head-local) space.

The checks here read what the add-on made in Blender (the shape key's coordinates, the camera
objects' ``matrix_world`` and lens) and compare it with the person's OBJ and the cameras that
rendered the photos, through a similarity estimated here (Umeyama 1991) from the fitted
feature empties to the person's landmark vertices: the fit's frame is only defined up to a
similarity (known focal lengths fix nothing else), so that similarity is the fit's gauge, not
a correction of its shape.
"""
import importlib
import json

import numpy as np

import bpy
from bpy_extras.object_utils import world_to_camera_view
import mathutils

from blender_session import EXTENSION_MODULE

W, H = 384, 480          # photo size (small: three Cycles renders in a few seconds; the bake's
FOCAL_PX = 720.0         # z-buffers are at photo resolution, so much smaller loses coverage)
NOISE_PX = 0.3
# iBUG-68 numbers (1-based) of the features used; vertex indices from vertex_indices.json.
IBUG = [1, 4, 9, 14, 17, 18, 20, 22, 23, 25, 27, 28, 31, 32, 34, 36, 37, 40, 43, 46, 49, 52, 55, 58]
# Cameras in the head's local (OBJ, Y-up) space: centre, principal point.
CAMERAS = {
    "front.png": ((0.0, 0.0, 70.0), (W / 2, H / 2)),
    "left.png": ((70.0 * np.sin(0.6), 5.0, 70.0 * np.cos(0.6)), (W / 2 + 17.0, H / 2 - 12.0)),
    "right.png": ((-70.0 * np.sin(0.6), -5.0, 70.0 * np.cos(0.6)), (W / 2, H / 2)),
}
TARGET = (0.0, -2.0, 2.0)
IDENTITY_MODE = "identity000.obj"   # the person = generic + MODE_WEIGHT x (this - generic)
GENERIC = "generic_neutral_mesh.obj"   # what is fitted
MODE_WEIGHT = 3.0
FACE = slice(0, 9409)        # the ICT face area (UV tile [0, 1]), SOURCE.md
FIT_KEY = "FaceSynth Fit"


def addon(name):
    return importlib.import_module(f"{EXTENSION_MODULE}.{name}")


def truth_cameras():
    cam = addon("core.camera")
    out = {}
    for name, (centre, pp) in CAMERAS.items():
        R, t = cam.look_at(centre, TARGET, up=(0.0, 1.0, 0.0))
        out[name] = cam.Camera(R, t, FOCAL_PX, np.array(pp), W, H, image=name)
    return out


def import_head(path, name="Head"):
    bpy.ops.wm.obj_import(filepath=str(path))  # default axes: -Z forward, Y up -> Blender Z up
    head = bpy.context.view_layer.objects.active
    head.name = name
    return head


def local_vertices(obj):
    co = np.empty(len(obj.data.vertices) * 3, dtype=np.float32)
    obj.data.vertices.foreach_get("co", co)
    return co.reshape(-1, 3).astype(np.float64)


def key_vertices(obj, name=FIT_KEY):
    block = obj.data.shape_keys.key_blocks[name]
    co = np.empty(len(block.data) * 3, dtype=np.float32)
    block.data.foreach_get("co", co)
    return co.reshape(-1, 3).astype(np.float64)


def emission_world(colour=(0.0, 0.0, 0.0)):
    world = bpy.data.worlds.new("FS World")
    if world.node_tree is None:  # Blender 5.0 makes it already; 4.x on use_nodes
        world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (*colour, 1.0)
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.0
    return world


def cycles_settings(scene, samples=4):
    scene.render.engine = "CYCLES"
    scene.cycles.samples = samples
    scene.cycles.use_denoising = False
    scene.cycles.device = "CPU"
    scene.cycles.pixel_filter_type = "BOX"
    scene.cycles.filter_width = 1.0
    scene.view_settings.view_transform = "Standard"
    scene.render.film_transparent = False
    scene.world = emission_world()


def render(scene, camera_obj, path, width, height):
    scene.camera = camera_obj
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)


#: The photos' two checker colours (linear), an emission pattern in object space.
CHECKER = ((0.8, 0.5, 0.3), (0.2, 0.4, 0.7))


def checker_material(detail=False):
    """A procedural emission pattern, so that the photos (and the bake) have something to show.
    ``detail``: the checker darkened by fractal noise (features from about 1 cm down to a few
    pixels), for the camera alignment, which needs texture everywhere: the checker
    alone has a few long edges, along which a camera can slide."""
    mat = bpy.data.materials.new("Skin")
    if mat.node_tree is None:  # Blender 5.0 makes it already; 4.x on use_nodes
        mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    emission = nodes.new("ShaderNodeEmission")
    checker = nodes.new("ShaderNodeTexChecker")
    coords = nodes.new("ShaderNodeTexCoord")
    checker.inputs["Scale"].default_value = 0.25
    checker.inputs["Color1"].default_value = (*CHECKER[0], 1.0)
    checker.inputs["Color2"].default_value = (*CHECKER[1], 1.0)
    links.new(coords.outputs["Object"], checker.inputs["Vector"])
    links.new(checker.outputs["Color"], emission.inputs["Color"])
    if detail:  # the checker's colour times a brightness of fractal noise, stretched to 0.25-1
        noise = nodes.new("ShaderNodeTexNoise")
        noise.inputs["Scale"].default_value = 0.8
        noise.inputs["Detail"].default_value = 8.0
        ramp = nodes.new("ShaderNodeValToRGB")
        ramp.color_ramp.elements[0].position, ramp.color_ramp.elements[1].position = 0.4, 0.6
        ramp.color_ramp.elements[0].color = (0.25, 0.25, 0.25, 1.0)
        mix = nodes.new("ShaderNodeMix")
        mix.data_type, mix.blend_type = "RGBA", "MULTIPLY"
        mix.inputs["Factor"].default_value = 1.0
        links.new(coords.outputs["Object"], noise.inputs["Vector"])
        links.new(noise.outputs["Fac"], ramp.inputs["Fac"])
        links.new(checker.outputs["Color"], mix.inputs["A"])
        links.new(ramp.outputs["Color"], mix.inputs["B"])
        links.new(mix.outputs["Result"], emission.inputs["Color"])
    links.new(emission.outputs["Emission"], out.inputs["Surface"])
    return mat


def build_project(folder, ict, mode_weight=MODE_WEIGHT, ibug_numbers=IBUG, detail=False):
    """Render the person from the known cameras and write points.json and landmarks.json
    (``detail``: the skin of ``checker_material(detail=True)``)."""
    photos = folder / "photos"
    photos.mkdir()
    ibug = json.loads((ict / "vertex_indices.json").read_text())["idx_to_landmark_verts"]
    landmarks = {f"Studio.Point-{n:02d}": int(ibug[n - 1]) for n in ibug_numbers}  # a studio's own names
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    person = import_head(ict / IDENTITY_MODE, "Person")
    if mode_weight != 1.0:
        generic = import_head(ict / GENERIC, "Generic")
        G = local_vertices(generic)
        bpy.data.objects.remove(generic)
        P = G + mode_weight * (local_vertices(person) - G)
        person.data.vertices.foreach_set("co", P.astype(np.float32).reshape(-1))
        person.data.update()
    person.data.materials.clear()
    person.data.materials.append(checker_material(detail))
    cycles_settings(scene)
    cams = addon("facesynth_addon.services.cameras")
    truth = truth_cameras()
    V = local_vertices(person)
    rng = np.random.default_rng(6)
    entries = []
    for name, camera in truth.items():
        obj = cams.make_or_update_camera(scene, name, camera, person)
        render(scene, obj, photos / name, W, H)
        clicks = camera.project(V[list(landmarks.values())]) + rng.normal(0.0, NOISE_PX, (len(landmarks), 2))
        entries.append({"image": f"photos/{name}", "width": W, "height": H, "focal_px": FOCAL_PX,
                        "principal_point": [float(v) for v in camera.principal_point],
                        "points": {n: [float(x), float(y)] for n, (x, y) in zip(landmarks, clicks)}})
    (folder / "points.json").write_text(json.dumps({"photos": entries}, indent=1))
    (folder / "landmarks.json").write_text(json.dumps(landmarks))
    return {"folder": folder, "photos": photos, "mesh": ict / GENERIC, "person_vertices": V, "points": folder / "points.json", "landmarks": folder / "landmarks.json",
            "names": sorted(CAMERAS), "landmark_map": landmarks, "truth": truth}


def start(project):
    """A fresh scene with the generic head imported and active, as a batch script begins."""
    bpy.ops.wm.read_homefile(use_empty=True)
    head = import_head(project["mesh"])
    return bpy.context.scene, head


def run_inputs(project):
    scene, head = start(project)
    assert bpy.ops.facesynth.import_photos(directory=str(project["photos"]),
                                           files=[{"name": n} for n in project["names"]]) == {"FINISHED"}
    bpy.context.view_layer.objects.active = head
    assert bpy.ops.facesynth.import_landmarks(filepath=str(project["landmarks"])) == {"FINISHED"}
    assert bpy.ops.facesynth.import_points(filepath=str(project["points"])) == {"FINISHED"}
    return scene, head


def fitted_then_photo_missing(project, folder, missing="left.png"):
    """A fitted scene saved with its photos copied into ``folder``, one photo's file then deleted
    and the .blend opened again (a photo moved away since the fit)."""
    import shutil

    photos = folder / "photos"
    shutil.copytree(project["photos"], photos)
    scene, head = start(project)
    bpy.ops.facesynth.import_photos(directory=str(photos), files=[{"name": n} for n in project["names"]])
    bpy.context.view_layer.objects.active = head
    bpy.ops.facesynth.import_landmarks(filepath=str(project["landmarks"]))
    bpy.ops.facesynth.import_points(filepath=str(project["points"]))
    bpy.ops.facesynth.fit()
    blend = folder / "moved.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    (photos / missing).unlink()
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    return bpy.context.scene


def run_fit(project, **kwargs):
    scene, head = run_inputs(project)
    assert bpy.ops.facesynth.fit.poll()
    assert bpy.ops.facesynth.fit(**kwargs) == {"FINISHED"}
    return scene, head


def blender_pixels(scene, camera_obj, world_points, width, height):
    """Blender's own projection (world_to_camera_view at the photo's resolution) in FORMATS.md
    pixels (origin top-left, y down)."""
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    out = []
    for p in world_points:
        v = world_to_camera_view(scene, camera_obj, mathutils.Vector(tuple(p)))
        out.append((v.x * width, (1.0 - v.y) * height))
    return np.array(out)


def to_world(obj, local):
    M = np.array(obj.matrix_world)
    return np.asarray(local) @ M[:3, :3].T + M[:3, 3]


def scene_state(scene):
    s = scene.facesynth
    return (tuple((p.name, p.width, tuple((q.name, tuple(q.co)) for q in p.points)) for p in s.photos),
            tuple((b.name, b.vertex) for b in s.bindings), tuple(sorted(o.name for o in bpy.data.objects)))


# -- checks against the person's truth ---------------------------------------------------------

def similarity(source, target):
    """(s, Q, d) minimising sum |s Q source_i + d - target_i|^2 over rotations Q (Umeyama 1991,
    "Least-squares estimation of transformation parameters between two point patterns")."""
    source, target = np.asarray(source, float), np.asarray(target, float)
    ms, mt = source.mean(axis=0), target.mean(axis=0)
    a, b = source - ms, target - mt
    U, S, Vt = np.linalg.svd(b.T @ a / len(a))
    E = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    Q = U @ E @ Vt
    s = float(np.trace(np.diag(S) @ E) / (a ** 2).sum(axis=1).mean())
    return s, Q, mt - s * Q @ ms


def fitted_frame_to_truth(scene, project):
    """The similarity from the fit's frame to the person's: fitted feature empties (head-local
    ``location``) onto the person's landmark vertices."""
    settings = scene.facesynth
    names = [f.name for f in settings.features if f.empty is not None and f.name in project["landmark_map"]]
    assert len(names) >= 6, names
    fitted = np.array([settings.features[n].empty.location[:] for n in names])
    truth = project["person_vertices"][[project["landmark_map"][n] for n in names]]
    return similarity(fitted, truth)


def surface_error_cm(head, project, gauge, vertices=None):
    """Median distance (cm) over the face area between the head's "FaceSynth Fit" shape key (or
    ``vertices``, head-local), taken to the person's frame by ``gauge``, and the person's own
    vertices (same topology)."""
    s, Q, d = gauge
    fitted = (key_vertices(head) if vertices is None else np.asarray(vertices))[FACE] @ (s * Q).T + d
    return float(np.median(np.linalg.norm(fitted - project["person_vertices"][FACE], axis=1)))


def blender_camera_pose(camera_obj, head):
    """(R, C, f_px) of a Blender camera object in the head's local space, read from Blender's
    own data (NOTES.md's convention: matrix_world = [R^T diag(1, -1, -1) | C] in head space,
    f = lens * width / sensor_width with a horizontal sensor fit; this returns lens / sensor_width,
    the photo's width is not stored on the camera)."""
    M = np.array(head.matrix_world.inverted() @ camera_obj.matrix_world)
    A = M[:3, :3]
    A = A / np.linalg.norm(A, axis=0)
    R = np.diag([1.0, -1.0, -1.0]) @ A.T
    data = camera_obj.data
    assert data.sensor_fit == "HORIZONTAL"
    return R, M[:3, 3], data.lens / data.sensor_width


def camera_errors(scene, head, project, gauge):
    """Per photo: (rotation error in degrees, centre error in cm, relative focal error) of its
    Blender camera against the camera that rendered it, after the fit-to-truth similarity."""
    s, Q, d = gauge
    out = {}
    for photo in scene.facesynth.photos:
        true = project["truth"][photo.name]
        R, C, lens_per_sensor = blender_camera_pose(photo.camera, head)
        R_truth_frame = R @ Q.T
        C_truth_frame = s * Q @ C + d
        cos = (np.trace(R_truth_frame @ true.R.T) - 1.0) / 2.0
        angle = float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
        focal = lens_per_sensor * photo.width
        out[photo.name] = (angle, float(np.linalg.norm(C_truth_frame - true.center)),
                           abs(focal - true.focal_px) / true.focal_px)
    return out

