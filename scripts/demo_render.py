"""Blender side of the demo's photo shoot: meshes from arrays, cameras in the FORMATS.md
convention, Cycles renders, image files <-> numpy, ray visibility and surface distances.

Image arrays are (H, W, 3) float32, rows top-down, values as stored in the file (sRGB-encoded
for PNG); Blender stores rows bottom-up and this module flips them.
"""
import pathlib

import bpy
import numpy as np
from mathutils import Matrix, Vector
from mathutils.bvhtree import BVHTree

SENSOR_WIDTH_MM = 36.0


# ---------------------------------------------------------------------------------------------
# Meshes
# ---------------------------------------------------------------------------------------------
def mesh_object(name, vertices, face_offsets, face_vertices, corner_uvs=None, collection=None):
    """A new mesh object from arrays (bulk ``foreach_set``), linked to ``collection`` (default
    the scene's)."""
    vertices = np.asarray(vertices, dtype=np.float32)
    offsets = np.asarray(face_offsets, dtype=np.int64)
    corners = np.asarray(face_vertices, dtype=np.int32)
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(vertices))
    mesh.vertices.foreach_set("co", vertices.ravel())
    mesh.loops.add(len(corners))
    mesh.loops.foreach_set("vertex_index", corners)
    mesh.polygons.add(len(offsets) - 1)
    mesh.polygons.foreach_set("loop_start", offsets[:-1].astype(np.int32))
    mesh.polygons.foreach_set("loop_total", np.diff(offsets).astype(np.int32))
    if corner_uvs is not None:
        layer = mesh.uv_layers.new(name="UVMap")
        layer.data.foreach_set("uv", np.asarray(corner_uvs, dtype=np.float32).ravel())
    mesh.update(calc_edges=True)
    mesh.validate()
    obj = bpy.data.objects.new(name, mesh)
    (collection or bpy.context.scene.collection).objects.link(obj)
    return obj


def mesh_arrays(obj):
    """(vertices (N, 3) in world space, face_offsets (F+1,), face_vertices (C,)) of a mesh object."""
    mesh = obj.data
    n = len(mesh.vertices)
    co = np.empty(n * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3).astype(np.float64)
    M = np.array(obj.matrix_world)
    co = co @ M[:3, :3].T + M[:3, 3]
    starts = np.empty(len(mesh.polygons), dtype=np.int32)
    totals = np.empty(len(mesh.polygons), dtype=np.int32)
    mesh.polygons.foreach_get("loop_start", starts)
    mesh.polygons.foreach_get("loop_total", totals)
    loops = np.empty(len(mesh.loops), dtype=np.int32)
    mesh.loops.foreach_get("vertex_index", loops)
    order = np.argsort(starts, kind="stable")
    offsets = np.concatenate([[0], np.cumsum(totals[order])])
    corners = np.concatenate([loops[starts[i]:starts[i] + totals[i]] for i in order]) if len(order) else loops
    return co, offsets.astype(np.int64), corners.astype(np.int64)


def uv_sphere(center, radius, segments=24, rings=16):
    """Arrays of a UV sphere whose pole points toward -Y (the eye's gaze for a face at -Y):
    (vertices, face_offsets, face_vertices)."""
    theta = np.linspace(0.0, np.pi, rings + 1)[1:-1]          # from the front pole
    phi = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    ring = np.column_stack([np.sin(t).ravel() * np.cos(p).ravel(), -np.cos(t).ravel(),
                            np.sin(t).ravel() * np.sin(p).ravel()])
    verts = np.vstack([[0.0, -1.0, 0.0], ring, [0.0, 1.0, 0.0]]) * radius + np.asarray(center)
    faces = []
    idx = lambda r, s: 1 + r * segments + (s % segments)  # noqa: E731
    for s in range(segments):
        faces.append([0, idx(0, s + 1), idx(0, s)])
    for r in range(rings - 2):
        for s in range(segments):
            faces.append([idx(r, s), idx(r, s + 1), idx(r + 1, s + 1), idx(r + 1, s)])
    last = len(verts) - 1
    for s in range(segments):
        faces.append([idx(rings - 2, s), idx(rings - 2, s + 1), last])
    offsets = np.concatenate([[0], np.cumsum([len(f) for f in faces])])
    return verts, offsets, np.concatenate(faces)


class Surface:
    """A BVH of triangles/polygons given as arrays, for ray visibility and nearest-point queries."""

    def __init__(self, vertices, face_offsets, face_vertices):
        vertices = np.asarray(vertices, dtype=np.float64)
        offsets = np.asarray(face_offsets)
        corners = np.asarray(face_vertices).tolist()
        polys = [corners[offsets[i]:offsets[i + 1]] for i in range(len(offsets) - 1)]
        self.tree = BVHTree.FromPolygons(vertices.tolist(), polys, all_triangles=False)

    def visible(self, origin, points, tolerance):
        """(N,) bool: the segment from ``origin`` to each point hits nothing closer than
        ``tolerance`` before the point."""
        origin = Vector(np.asarray(origin, dtype=np.float64))
        out = np.zeros(len(points), dtype=bool)
        for i, p in enumerate(np.asarray(points, dtype=np.float64)):
            d = Vector(p) - origin
            length = d.length
            hit = self.tree.ray_cast(origin, d.normalized(), length + tolerance)
            out[i] = hit[0] is None or hit[3] >= length - tolerance
        return out

    def distances(self, points):
        """(N,) distance from each point to the nearest point of the surface."""
        out = np.empty(len(points))
        for i, p in enumerate(np.asarray(points, dtype=np.float64)):
            out[i] = self.tree.find_nearest(Vector(p))[3]
        return out


def occluders(parts):
    """One ``Surface`` of several meshes, each (vertices, face_offsets, face_vertices)."""
    all_v, all_off, all_c, base = [], [0], [], 0
    for v, off, c in parts:
        all_v.append(np.asarray(v, dtype=np.float64))
        all_c.append(np.asarray(c) + base)
        all_off.extend((np.asarray(off[1:]) + all_off[-1]).tolist())
        base += len(v)
    return Surface(np.vstack(all_v), np.array(all_off), np.concatenate(all_c))


# ---------------------------------------------------------------------------------------------
# Cameras and renders
# ---------------------------------------------------------------------------------------------
def blender_camera(name, camera, clip_end=100.0):
    """A Blender camera object matching a FORMATS.md camera (dict or core Camera with R, t,
    focal_px, principal_point, width, height): matrix_world = [R^T diag(1,-1,-1) | C]
    (shared/NOTES.md)."""
    get = (lambda k: camera[k]) if isinstance(camera, dict) else (lambda k: getattr(camera, k))
    R, t = np.asarray(get("R"), float), np.asarray(get("t"), float)
    width, height = int(get("width")), int(get("height"))
    cx, cy = np.asarray(get("principal_point"), float)
    data = bpy.data.cameras.new(name)
    data.sensor_fit = "HORIZONTAL"
    data.sensor_width = SENSOR_WIDTH_MM
    data.lens = float(get("focal_px")) * SENSOR_WIDTH_MM / width
    data.shift_x = -(cx - width / 2.0) / width
    data.shift_y = (cy - height / 2.0) / width
    data.clip_start = 0.01 * clip_end / 100.0
    data.clip_end = clip_end
    obj = bpy.data.objects.new(name, data)
    bpy.context.scene.collection.objects.link(obj)
    M = np.eye(4)
    M[:3, :3] = R.T @ np.diag([1.0, -1.0, -1.0])
    M[:3, 3] = -R.T @ t
    obj.matrix_world = Matrix(M.tolist())
    return obj


def setup_cycles(scene, samples=16, width=480, height=640):
    """Small, quick, colour-faithful Cycles settings (NOTES.md: Standard view, no denoiser)."""
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.max_bounces = 2             # one diffuse bounce is plenty for a lit head
    scene.cycles.diffuse_bounces = 1
    scene.cycles.glossy_bounces = 1
    scene.cycles.transmission_bounces = 0
    scene.cycles.transparent_max_bounces = 0
    scene.cycles.filter_width = 1.0
    scene.render.resolution_x = width
    scene.render.resolution_y = height
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = False
    scene.render.use_persistent_data = True   # keep the synced scene between the views
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.render.image_settings.color_depth = "8"
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"


def studio_lights(scene, target, distance, background=(0.55, 0.57, 0.6)):
    """Even portrait lighting: a grey world (ambient) and a large soft key light above the
    camera axis, so that the texture taken from the photos is mostly the skin's own colour."""
    world = bpy.data.worlds.new("FaceSynthDemoWorld")
    if world.node_tree is None:  # Blender 5.0 makes it already; 4.x on use_nodes
        world.use_nodes = True
    bg = world.node_tree.nodes["Background"]
    bg.inputs["Color"].default_value = (*background, 1.0)
    bg.inputs["Strength"].default_value = 0.5
    scene.world = world
    light = bpy.data.lights.new("FaceSynthDemoKey", "AREA")
    light.size = distance * 1.5
    light.energy = 22.0 * (distance / 0.6) ** 2
    key = bpy.data.objects.new("FaceSynthDemoKey", light)
    scene.collection.objects.link(key)
    position = np.asarray(target) + distance * np.array([0.25, -1.0, 0.6])
    key.location = Vector(position)
    direction = Vector(np.asarray(target) - position)
    key.rotation_euler = direction.to_track_quat("-Z", "Y").to_euler()
    return key


def render(scene, camera_obj, path, visible_objects):
    """Render ``scene`` through ``camera_obj`` with only ``visible_objects`` (and lights) shown,
    to the PNG ``path``."""
    shown = set(visible_objects)
    hidden = []
    for obj in scene.objects:
        if obj.type == "MESH" and obj not in shown and not obj.hide_render:
            obj.hide_render = True
            hidden.append(obj)
    try:
        scene.camera = camera_obj
        scene.render.filepath = str(path)
        bpy.ops.render.render(write_still=True)
    finally:
        for obj in hidden:
            obj.hide_render = False
    return pathlib.Path(path)


def read_image(path):
    """(H, W, 3) float32 of an image file, rows top-down, values as stored."""
    image = bpy.data.images.load(str(path), check_existing=False)
    try:
        width, height = image.size
        pixels = np.empty(width * height * 4, dtype=np.float32)
        image.pixels.foreach_get(pixels)
    finally:
        bpy.data.images.remove(image)
    return pixels.reshape(height, width, 4)[::-1, :, :3].copy()


def write_png(path, array):
    """Save an (H, W, 3) array with values in [0, 1] (rows top-down, sRGB-encoded) as PNG."""
    array = np.clip(np.asarray(array, dtype=np.float32), 0.0, 1.0)
    height, width = array.shape[:2]
    image = bpy.data.images.new("facesynth_demo_write", width, height, alpha=False)
    try:
        rgba = np.ones((height, width, 4), dtype=np.float32)
        rgba[..., :3] = array[..., :3]
        image.pixels.foreach_set(rgba[::-1].ravel())
        image.filepath_raw = str(path)
        image.file_format = "PNG"
        image.save()
    finally:
        bpy.data.images.remove(image)
    return pathlib.Path(path)


def float_image(name, linear_rgb):
    """A Blender float image (linear light) from an (H, W, 3) array, rows top-down."""
    linear_rgb = np.asarray(linear_rgb, dtype=np.float32)
    height, width = linear_rgb.shape[:2]
    image = bpy.data.images.new(name, width, height, alpha=False, float_buffer=True)
    rgba = np.ones((height, width, 4), dtype=np.float32)
    rgba[..., :3] = linear_rgb[..., :3]
    image.pixels.foreach_set(rgba[::-1].ravel())
    image.pack()
    return image


def srgb_to_linear(c):
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c):
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, None)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)
