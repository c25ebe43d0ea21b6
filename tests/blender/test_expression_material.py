"""The texture blend in the material, driven by the shape keys (``services.expression_material``):
a Cycles frame at a 50/50 blend shows the mean of the two colours (in linear light) where the
expression's bake saw the face and the neutral's colour where it did not; the drivers need no
Python (type SUM), so they still work in the file reopened with Auto Run off.

(The ``bpy`` module evaluates even a Python driver after ``open_mainfile(use_scripts=False)`` with
Auto Run off in the preferences, so the test cannot see Auto Run block one: it checks that the
drivers are of a type that needs no Python, and that they drive the render after reopening.)"""
import bpy
import numpy as np
import pytest

SIZE = 16          # render and texture side, pixels
# sRGB-encoded colours of the flat textures, in 8-bit steps (what a byte image stores)
NEUTRAL = tuple(c / 255 for c in (204, 140, 102))
SMILE = tuple(c / 255 for c in (51, 178, 77))
JAW = tuple(c / 255 for c in (26, 26, 230))
# The issue asks for 2/255; measured: within 0.5/255 (the 8-bit rounding of the render).
TOLERANCE = 1 / 255


def linear(c):
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def srgb(x):
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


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


@pytest.fixture(scope="module")
def blended(installed, tmp_path_factory):
    """The scene: plane, orthographic camera from above, the driven material; saved to a file."""
    from bl_ext.user_default.facesynth.facesynth_addon.services import expression_material, materials

    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    obj = plane_head()
    mat = expression_material.expression_material(
        obj, flat_image("neutral", NEUTRAL),
        {"smile": (flat_image("smile", SMILE), flat_image("smile coverage", (0, 0, 0), coverage_left_only=True)),
         "jaw": (flat_image("jaw", JAW), None)},
        shader="EMISSION")
    materials.assign_material(obj, mat)
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(camera)
    camera.data.type = "ORTHO"
    camera.data.ortho_scale = 2.0
    camera.location = (0.0, 0.0, 5.0)
    scene.camera = camera
    folder = tmp_path_factory.mktemp("expression_material")
    obj.data.shape_keys.key_blocks["smile"].value = 0.5
    picture = render(scene, folder / "half_smile.png")
    path = folder / "blend.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return {"picture": picture, "blend": path, "folder": folder}


@pytest.mark.cycles
def test_a_50_50_blend_renders_the_mean_colour_and_the_neutral_where_unseen(blended):
    picture = blended["picture"]
    mean = srgb((linear(NEUTRAL) + linear(SMILE)) / 2)
    left, right = picture[SIZE // 2, SIZE // 4], picture[SIZE // 2, 3 * SIZE // 4]
    print("errors (1/255):", np.abs(left - mean).max() * 255, np.abs(right - np.array(NEUTRAL)).max() * 255)
    assert np.abs(left - mean).max() <= TOLERANCE          # the expression's half: the mean in linear light
    assert np.abs(right - np.array(NEUTRAL)).max() <= TOLERANCE   # its bake did not see this half: the neutral


@pytest.mark.cycles
def test_drivers_work_after_reopening_with_auto_run_off(blended):
    preferences = bpy.context.preferences.filepaths
    auto_run = preferences.use_scripts_auto_execute
    preferences.use_scripts_auto_execute = False
    try:
        bpy.ops.wm.open_mainfile(filepath=str(blended["blend"]), use_scripts=False)
        obj = bpy.data.objects["Plane Head"]
        mat = obj.material_slots[0].material
        curves = mat.node_tree.animation_data.drivers
        assert len(curves) == 2 and {c.driver.type for c in curves} == {"SUM"}
        assert all(not c.driver.use_self and c.driver.is_valid for c in curves)
        blocks = obj.data.shape_keys.key_blocks
        blocks["smile"].value, blocks["jaw"].value = 0.0, 1.0
        picture = render(bpy.context.scene, blended["folder"] / "jaw.png")
    finally:
        preferences.use_scripts_auto_execute = auto_run
    # jaw at 1, no coverage map: the jaw's colour everywhere
    assert np.abs(picture[SIZE // 2, SIZE // 4] - np.array(JAW)).max() <= TOLERANCE
    assert np.abs(picture[SIZE // 2, 3 * SIZE // 4] - np.array(JAW)).max() <= TOLERANCE


def test_one_node_group_per_head(installed):
    from bl_ext.user_default.facesynth.facesynth_addon.services import expression_material

    bpy.ops.wm.read_homefile(use_empty=True)
    first, second = plane_head(), plane_head()
    image = flat_image("n", NEUTRAL)
    a = expression_material.expression_material(first, image, {"smile": (image, None)})
    b = expression_material.expression_material(second, image, {"jaw": (image, None)})
    groups = {n.node_tree.name for m in (a, b) for n in m.node_tree.nodes if n.type == "GROUP"}
    assert len(groups) == 2 and a != b
    with pytest.raises(ValueError, match="no expression key 'grin'"):
        expression_material.expression_material(first, image, {"grin": (image, None)})
