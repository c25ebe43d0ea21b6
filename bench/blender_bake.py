"""Helper for bench/texture.py, run with the Blender Python (``.venv-blender/bin/python``):

    python bench/blender_bake.py render  CONFIG.json   # Cycles renders of the known texture
    python bench/blender_bake.py project CONFIG.json   # the artist's baseline: UV Project + bake

CONFIG (JSON): ``mesh`` (OBJ, read as is), ``cameras`` (a FORMATS.md cameras.json), ``out``
(folder), ``size`` (texture side), and for ``render`` ``samples``; for ``project`` the photos
named in cameras.json (relative to it), ``material`` (bake only that material's faces) and
optionally ``threads`` (Cycles threads, fixed; default: Blender's, one per core). Prints one
JSON line with the timings and the threads Cycles used.

Render: every face gets an emission shader showing the known band-limited texture (computed
here with numpy, the same formula as bench/texture.py ``known_texture``) through its UVs; the
Standard view transform, no denoising, a 0.01 px pixel filter, black world; 8-bit sRGB PNGs.

Project: for each photo, a UV Project modifier with that photo's camera as projector writes a
"Projected" UV map; an emission material shows the photo through it; Cycles bakes EMIT into a
size x size image in the mesh's own UV map, saved as PNG. All photos in this one process.
"""
import json
import pathlib
import sys
import time

T0 = time.perf_counter()

import bpy  # noqa: E402
import mathutils  # noqa: E402
import numpy as np  # noqa: E402


def known_texture(uv):
    u, v = uv[..., 0], uv[..., 1]
    r = 0.45 + 0.3 * np.sin(2 * np.pi * (3 * u + 0.1)) * np.cos(2 * np.pi * (2 * v))
    g = 0.45 + 0.25 * np.cos(2 * np.pi * (5 * u - 3 * v) + 1.0)
    b = 0.4 + 0.25 * np.sin(2 * np.pi * (4 * v + 0.5)) * np.sin(2 * np.pi * (2 * u + 0.3))
    return np.stack([r, g, b], axis=-1)


def blender_camera(name, photo):
    """A Blender camera matching a FORMATS.md camera (NOTES.md: matrix_world = R^T diag(1,-1,-1))."""
    R = np.array(photo["R"], dtype=float)
    t = np.array(photo["t"], dtype=float)
    C = -R.T @ t
    data = bpy.data.cameras.new(name)
    data.sensor_fit = "HORIZONTAL"
    data.sensor_width = 36.0
    data.lens = photo["focal_px"] * data.sensor_width / photo["width"]
    cx, cy = photo.get("principal_point", [photo["width"] / 2, photo["height"] / 2])
    data.shift_x = -(cx - photo["width"] / 2) / photo["width"]
    data.shift_y = (cy - photo["height"] / 2) / photo["width"]
    data.clip_start = 0.1
    data.clip_end = 10000.0
    obj = bpy.data.objects.new(name, data)
    bpy.context.scene.collection.objects.link(obj)
    M = np.eye(4)
    M[:3, :3] = R.T @ np.diag([1.0, -1.0, -1.0])
    M[:3, 3] = C
    obj.matrix_world = mathutils.Matrix(M.tolist())  # rows (a plain list would be taken as columns)
    return obj


def import_mesh(path, keep_material=None):
    bpy.ops.wm.obj_import(filepath=str(path), forward_axis="Y", up_axis="Z")
    obj = [o for o in bpy.context.scene.objects if o.type == "MESH"][0]
    if keep_material:  # the artist bakes the face only (the eyes reuse its UV tile)
        import bmesh

        index = [m.name for m in obj.data.materials].index(keep_material)
        bm = bmesh.new()
        bm.from_mesh(obj.data)
        bmesh.ops.delete(bm, geom=[f for f in bm.faces if f.material_index != index], context="FACES")
        bm.to_mesh(obj.data)
        bm.free()
    obj.data.materials.clear()
    obj.data.polygons.foreach_set("material_index", np.zeros(len(obj.data.polygons), dtype=np.int32))
    return obj


def emission_material(name, image, uv_map):
    mat = bpy.data.materials.new(name)
    if not mat.node_tree:  # Blender < 5 builds node trees only on request
        if mat.node_tree is None:  # Blender 5.0 makes it already; 4.x on use_nodes
            mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    emit = nodes.new("ShaderNodeEmission")
    tex = nodes.new("ShaderNodeTexImage")
    tex.image = image
    tex.interpolation = "Linear"
    uv = nodes.new("ShaderNodeUVMap")
    uv.uv_map = uv_map
    links.new(uv.outputs["UV"], tex.inputs["Vector"])
    links.new(tex.outputs["Color"], emit.inputs["Color"])
    links.new(emit.outputs["Emission"], out.inputs["Surface"])
    return mat, nodes


def common_scene(samples):
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.use_denoising = False
    scene.cycles.max_bounces = 0
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.filter_width = 0.01
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    scene.display_settings.display_device = "sRGB"
    world = bpy.data.worlds.new("black")
    if world.node_tree is None:  # Blender 5.0 makes it already; 4.x on use_nodes
        world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0, 0, 0, 1)
    scene.world = world
    return scene


def render(cfg):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = common_scene(cfg.get("samples", 4))
    obj = import_mesh(cfg["mesh"])
    size = int(cfg["size"])
    image = bpy.data.images.new("known", size, size, float_buffer=True)
    image.colorspace_settings.name = "Linear Rec.709"
    c = (np.arange(size) + 0.5) / size
    u, v = np.meshgrid(c, c)  # Blender rows are bottom-up: row j has v = (j + 0.5) / size
    rgba = np.ones((size, size, 4), dtype=np.float32)
    rgba[..., :3] = known_texture(np.stack([u, v], axis=-1))
    image.pixels.foreach_set(rgba.ravel())
    image.pack()
    mat, _ = emission_material("known", image, obj.data.uv_layers[0].name)
    obj.data.materials.append(mat)
    cams = json.loads(pathlib.Path(cfg["cameras"]).read_text())["photos"]
    out = pathlib.Path(cfg["out"])
    out.mkdir(parents=True, exist_ok=True)
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.render.image_settings.color_depth = "8"
    times = []
    for k, photo in enumerate(cams):
        cam = blender_camera(f"cam{k}", photo)
        scene.camera = cam
        scene.render.resolution_x = photo["width"]
        scene.render.resolution_y = photo["height"]
        scene.render.resolution_percentage = 100
        scene.render.filepath = str(out / photo["image"])
        start = time.perf_counter()
        bpy.ops.render.render(write_still=True)
        times.append(time.perf_counter() - start)
    print(json.dumps({"render_seconds": times}))


def project(cfg):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = common_scene(1)
    if cfg.get("threads"):
        # Pinned (bench/bake_speed.py passes the threads FaceSynth's bake uses) so that both
        # sides of the speed comparison run on the same number of threads.
        scene.render.threads_mode = "FIXED"
        scene.render.threads = int(cfg["threads"])
    cameras_path = pathlib.Path(cfg["cameras"])
    cams = json.loads(cameras_path.read_text())["photos"]
    obj = import_mesh(cfg["mesh"], cfg.get("material"))
    base_uv = obj.data.uv_layers[0].name
    obj.data.uv_layers.new(name="Projected")
    obj.data.uv_layers.active = obj.data.uv_layers[base_uv]
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    size = int(cfg["size"])
    out = pathlib.Path(cfg["out"])
    out.mkdir(parents=True, exist_ok=True)
    scene.cycles.bake_type = "EMIT"
    scene.render.bake.margin = 4
    mod = obj.modifiers.new("Project", "UV_PROJECT")
    mod.uv_layer = "Projected"
    mod.projector_count = 1
    times = []
    for k, photo in enumerate(cams):
        start = time.perf_counter()
        cam = blender_camera(f"cam{k}", photo)
        mod.projectors[0].object = cam
        mod.aspect_x = photo["width"] / photo["height"]
        mod.aspect_y = 1.0
        image = bpy.data.images.load(str(cameras_path.parent / photo["image"]))
        mat, nodes = emission_material(f"photo{k}", image, "Projected")
        target = bpy.data.images.new(f"bake{k}", size, size)
        node = nodes.new("ShaderNodeTexImage")
        node.image = target
        nodes.active = node
        obj.data.materials.clear()
        obj.data.materials.append(mat)
        bpy.ops.object.bake(type="EMIT", use_clear=True, margin=4)
        target.filepath_raw = str(out / f"blender_{pathlib.Path(photo['image']).stem}.png")
        target.file_format = "PNG"
        target.save()
        times.append(time.perf_counter() - start)
    print(json.dumps({"bake_seconds": times, "process_seconds": time.perf_counter() - T0,
                      "threads": scene.render.threads}))


if __name__ == "__main__":
    mode, config = sys.argv[1], json.loads(pathlib.Path(sys.argv[2]).read_text())
    {"render": render, "project": project}[mode](config)
