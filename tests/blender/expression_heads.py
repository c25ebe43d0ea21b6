"""Heads with expression shape keys for the animation and export tests, independent of how
FaceSynth captures expressions: the default head with synthetic displacement fields as keys."""
import bpy
import numpy as np

from blender_session import REPO
from pixel_values import linear, srgb  # noqa: F401  (the expression tests import them from here)

SIZE = 16          # side of the flat textures and of the test renders, pixels

# name -> displacement (N, 3) of the head's vertices (centimetres; the head is about 30 cm tall)
def displacements(co):
    """A left smile (the person's left cheek, +X, lifted and pulled out) and a jaw drop (the
    lower face moved down), each zero on most of the head, as an expression is."""
    x, y, z = co[:, 0], co[:, 1], co[:, 2]
    cheek = np.exp(-((x - 4.0) ** 2 + (z + 4.0) ** 2) / 8.0) * (y < 0)
    smile = np.column_stack([0.6 * cheek, 0.2 * cheek, 0.8 * cheek])
    jaw = np.clip((-6.0 - z) / 4.0, 0.0, 1.0) * (y < 2) * (np.abs(x) < 7)
    drop = np.column_stack([np.zeros_like(x), 0.3 * jaw, -1.5 * jaw])
    return {"smile_L": smile, "jaw_drop": drop}


def add_head(name="Head", key_order=("smile_L", "jaw_drop"), extra_keys=()):
    """The default head (core/data/generic_head.obj, as it is: centimetres, Z up) with a Basis and
    the expression keys in ``key_order`` (plus ``extra_keys``, copies of the Basis)."""
    bpy.ops.wm.obj_import(filepath=str(REPO / "core" / "data" / "generic_head.obj"), forward_axis="Y", up_axis="Z")
    obj = bpy.context.view_layer.objects.active
    obj.name = name
    mesh = obj.data
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3).astype(np.float64)
    obj.shape_key_add(name="Basis", from_mix=False)
    fields = displacements(co)
    for key_name in key_order:
        block = obj.shape_key_add(name=key_name, from_mix=False)
        block.slider_min, block.slider_max = -1.0, 2.0
        block.data.foreach_set("co", (co + fields[key_name]).astype(np.float32).ravel())
    for key_name in extra_keys:
        obj.shape_key_add(name=key_name, from_mix=False)
    for block in obj.data.shape_keys.key_blocks[1:]:
        block.value = 0.0
    mesh.update()
    return obj


def evaluated_world_vertices(obj, values):
    """World-space vertices of ``obj`` evaluated with its shape keys set to ``values`` (others 0)."""
    key = obj.data.shape_keys
    for block in key.key_blocks:
        if block != key.reference_key:
            block.value = values.get(block.name, 0.0)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    depsgraph.update()
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        co = np.empty(len(mesh.vertices) * 3, dtype=np.float64)
        mesh.vertices.foreach_get("co", co)
        co = co.reshape(-1, 3)
    finally:
        evaluated.to_mesh_clear()
    matrix = np.array(obj.matrix_world, dtype=np.float64)
    return co @ matrix[:3, :3].T + matrix[:3, 3]


def flat_image(name, rgb, coverage_left_only=False):
    image = bpy.data.images.new(name, SIZE, SIZE)
    pixels = np.empty((SIZE, SIZE, 4), dtype=np.float32)
    pixels[...] = (*rgb, 1.0)
    if coverage_left_only:        # a coverage map: 1 on the left half (u < 0.5), 0 on the right
        pixels[..., :3] = 0.0
        pixels[:, : SIZE // 2, :3] = 1.0
    image.pixels.foreach_set(pixels.ravel())
    image.pack()
    return image


def plane_head():
    """A 2 x 2 plane with UVs (0..1) and two expression keys that do not move it."""
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    obj = bpy.context.active_object
    obj.name = "Plane Head"
    obj.shape_key_add(name="Basis")
    for name in ("smile", "jaw"):
        obj.shape_key_add(name=name).value = 0.0
    return obj


def render(scene, path, samples=4, filter_width=0.01):
    """A SIZE x SIZE Cycles frame (sRGB values, row 0 at the top). A box filter one pixel wide
    with many samples averages a pixel, which for a colour varying linearly is its centre's."""
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.use_denoising = False
    scene.cycles.pixel_filter_type = "BOX"
    scene.cycles.filter_width = filter_width
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.render.resolution_x = scene.render.resolution_y = SIZE
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    image = bpy.data.images.load(str(path))
    pixels = np.empty(SIZE * SIZE * 4, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    bpy.data.images.remove(image)
    return pixels.reshape(SIZE, SIZE, 4)[::-1, :, :3]      # row 0 at the top
