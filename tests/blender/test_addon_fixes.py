"""Small add-on fixes of issue 14, on the real ``bpy`` headless with the extension installed:
a job's cancel(), the placement overlay on unregister, the System Info panel's place, "Look
Through Photo Camera" entering camera view, the render size following photos only until the
artist sets their own, and image planes visible in the default Solid shading.

``read_homefile()`` (not ``use_empty``) loads the default startup file, whose screens hold real
3D View areas with their ``region_3d``, and a window: what the artist's UI has.
"""
import importlib
import threading

import addon_utils
import bpy
import numpy as np
import pytest

from blender_session import EXTENSION_MODULE


def addon(name):
    return importlib.import_module(f"{EXTENSION_MODULE}.{name}")


@pytest.fixture
def startup(installed):
    """The default startup file (its screens have 3D Views) with the extension enabled."""
    bpy.ops.wm.read_homefile()
    return bpy.context.scene


def _views(screen):
    return [a for a in screen.areas if a.type == "VIEW_3D"]


# --------------------------------------------------------------------------- JobOperator.cancel

def test_a_cancelled_job_stops_its_computation_and_removes_its_timer(startup):
    jobs = addon("facesynth_addon.services.jobs")
    errors = addon("core.errors")
    applied = []

    class Probe(jobs.JobOperator):
        def compute(self, job, progress):
            while progress(0.5, "working"):
                threading.Event().wait(0.005)
            raise errors.Cancelled("stopped")

        def apply(self, context, job, result):
            applied.append(result)

    # what invoke() starts (a modal handler itself cannot be added headless)
    probe = Probe()
    probe._state = {"fraction": 0.0, "text": "", "cancel": False, "result": None, "error": None}
    wm = bpy.context.window_manager

    def work():
        try:
            probe._state["result"] = probe.compute(None, lambda f, t="": not probe._state["cancel"])
        except Exception as error:  # noqa: BLE001
            probe._state["error"] = error

    probe._thread = threading.Thread(target=work, daemon=True)
    probe._thread.start()
    timer = probe._timer = wm.event_timer_add(0.1, window=bpy.context.window)
    wm.progress_begin(0, 1000)
    assert probe._thread.is_alive()
    probe.cancel(bpy.context)
    assert probe._timer is None
    probe._thread.join(timeout=5.0)
    assert not probe._thread.is_alive() and isinstance(probe._state["error"], errors.Cancelled)
    assert applied == []
    probe.cancel(bpy.context)  # a second cancel (or a finish after it) is harmless
    assert timer is not None


# --------------------------------------------------------------------------- placement overlay

def test_disabling_the_add_on_removes_a_running_placement_overlay(startup):
    placement = addon("facesynth_addon.operators.placement")
    handle = placement.add_draw_handler(None, bpy.context)
    addon_utils.disable(EXTENSION_MODULE, default_set=True)
    try:
        with pytest.raises(ValueError):   # already removed: Blender refuses a second removal
            bpy.types.SpaceView3D.draw_handler_remove(handle, "WINDOW")
    finally:
        addon_utils.enable(EXTENSION_MODULE, default_set=True)


# --------------------------------------------------------------------------- panel order

def test_system_info_comes_after_the_workflow_panels(startup):
    tab = [cls for cls in bpy.types.Panel.__subclasses__()
           if getattr(cls, "bl_category", "") == addon("facesynth_addon.strings").CATEGORY and not getattr(cls, "bl_parent_id", "")]
    tab = [cls for cls in tab if cls.__name__.startswith("FACESYNTH_PT_")]
    info = [cls for cls in tab if cls.__name__ == "FACESYNTH_PT_main"]
    assert len(info) == 1 and len(tab) >= 4
    assert all(getattr(cls, "bl_order", 0) < info[0].bl_order for cls in tab if cls is not info[0])


# --------------------------------------------------------------------------- photo cameras

def _photo_with_camera(scene, name="front.png", width=640, height=480):
    cam = bpy.data.objects.new(f"cam {name}", bpy.data.cameras.new(f"cam {name}"))
    scene.collection.objects.link(cam)
    pending = scene.facesynth.pending   # no head yet: photos wait in the pending state's neutral set
    if not len(pending.photo_sets):
        neutral = pending.photo_sets.add()
        neutral.name, neutral.kind = "neutral", "NEUTRAL"
    photo = pending.photo_sets[0].photos.add()
    photo.name, photo.width, photo.height, photo.camera = name, width, height, cam
    return photo


def test_look_through_photo_camera_enters_camera_view(startup):
    scene = startup
    photo = _photo_with_camera(scene)
    views = _views(bpy.context.screen)
    assert views and all(v.spaces.active.region_3d.view_perspective != "CAMERA" for v in views)
    assert bpy.ops.facesynth.view_photo(index=0) == {"FINISHED"}
    assert scene.camera == photo.camera
    assert all(v.spaces.active.region_3d.view_perspective == "CAMERA" for v in views)
    assert (scene.render.resolution_x, scene.render.resolution_y) == (640, 480)


def test_render_size_follows_photo_cameras_until_the_artist_sets_one(startup):
    scene = startup
    front = _photo_with_camera(scene, "front.png", 640, 480)
    side = _photo_with_camera(scene, "side.png", 480, 640)
    scene.camera = front.camera
    bpy.context.view_layer.update()
    assert (scene.render.resolution_x, scene.render.resolution_y) == (640, 480)
    scene.camera = side.camera          # FaceSynth's own size is followed photo to photo
    bpy.context.view_layer.update()
    assert (scene.render.resolution_x, scene.render.resolution_y) == (480, 640)
    scene.render.resolution_x, scene.render.resolution_y = 1920, 1080   # the artist's own
    scene.camera = front.camera
    bpy.context.view_layer.update()
    assert (scene.render.resolution_x, scene.render.resolution_y) == (1920, 1080)
    assert not scene.facesynth_follow_resolution
    scene.facesynth_follow_resolution = True
    bpy.context.view_layer.update()
    assert (scene.render.resolution_x, scene.render.resolution_y) == (640, 480)


# --------------------------------------------------------------------------- image planes in Solid

def test_imported_photos_show_on_their_planes_in_solid_shading(startup, tmp_path):
    scene = startup
    for obj in list(scene.objects):
        if obj.type == "MESH":
            bpy.data.objects.remove(obj)
    image = bpy.data.images.new("red photo", 40, 30)
    image.pixels.foreach_set(np.tile([0.9, 0.05, 0.05, 1.0], 40 * 30).astype(np.float32))
    image.filepath_raw = str(tmp_path / "red.png")
    image.file_format = "PNG"
    image.save()
    bpy.data.images.remove(image)
    views = _views(bpy.context.screen)
    assert all(v.spaces.active.shading.color_type == "MATERIAL" for v in views)  # Blender's default
    assert bpy.ops.facesynth.import_photos(directory=str(tmp_path)) == {"FINISHED"}
    plane = scene.facesynth.photos[0].plane
    assert plane.type == "MESH"
    assert all(v.spaces.active.shading.color_type == "TEXTURE" for v in views)
    # what those views show: a Workbench render with their shading, through an orthographic
    # camera filling the frame with the plane (planes do not render by default: this one does)
    shading = views[0].spaces.active.shading
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.display.shading.light = shading.light
    scene.display.shading.color_type = shading.color_type
    plane.hide_render = False
    cam = scene.camera
    cam.data.type = "ORTHO"
    cam.data.ortho_scale = 0.5 * min(plane.dimensions[0], plane.dimensions[1])
    cam.location = plane.matrix_world.translation + plane.matrix_world.to_3x3() @ __import__("mathutils").Vector(
        (0.0, 0.0, 3.0 * max(plane.dimensions)))
    cam.rotation_euler = plane.matrix_world.to_euler()
    scene.render.resolution_x = scene.render.resolution_y = 16
    scene.render.resolution_percentage = 100
    scene.render.filepath = str(tmp_path / "solid.png")
    bpy.ops.render.render(write_still=True)
    shot = bpy.data.images.load(str(tmp_path / "solid.png"))
    pix = np.empty(16 * 16 * shot.channels, dtype=np.float32)
    shot.pixels.foreach_get(pix)
    r, g, b = pix.reshape(16 * 16, shot.channels)[:, :3].mean(axis=0)
    assert r > 2.5 * g and r > 2.5 * b, (r, g, b)   # the photo's red, not the grey of a blank plane
