"""Blender cameras that see exactly what a ``core.camera.Camera`` sees.

A core camera maps a point X of the head's local space to x_c = R X + t, u = f x_c/z_c + c_x,
v = f y_c/z_c + c_y (FORMATS.md, cameras.json). A Blender camera looks down its local -Z with
+Y up, so its local frame is the core camera frame turned by diag(1, -1, -1): in the head's
space its matrix is [R^T diag(1, -1, -1) | C], C = -R^T t (NOTES.md). The head's own object
transform M (translation, rotation, uniform scale) is composed on the left and its scale
dropped (a perspective view does not change under a uniform scale about its centre).

Intrinsics: ``sensor_fit = 'HORIZONTAL'``, ``lens = f * sensor_width / width``; the principal
point's offset from the centre becomes ``shift_x = -(c_x - W/2) / W`` and
``shift_y = (c_y - H/2) / W`` (shift is in units of the fitted sensor side, the width; image y
is down, Blender's shift_y up). The scene's render resolution must be the photo's size.
"""
import bpy
import mathutils
import numpy as np

from .. import strings
from .collections import ensure_collection

COLLECTION = "FaceSynth Cameras"
SENSOR_WIDTH_MM = 36.0


class TransformError(ValueError):
    pass


def head_transform(obj):
    """(rotation 3x3, translation 3, uniform scale) of ``obj.matrix_world``; raises
    TransformError for a non-uniform scale or a shear."""
    M = np.array(obj.matrix_world, dtype=np.float64)
    A = M[:3, :3]
    scales = np.linalg.norm(A, axis=0)
    if np.ptp(scales) > 1e-6 * max(scales.max(), 1e-12):
        raise TransformError(strings.HEAD_NON_UNIFORM.format(name=obj.name, scale=tuple(np.round(scales, 6))))
    rot = A / scales
    if np.abs(rot.T @ rot - np.eye(3)).max() > 1e-5 or np.linalg.det(rot) < 0:
        raise TransformError(strings.HEAD_SHEARED.format(name=obj.name))
    return rot, M[:3, 3].copy(), float(scales[0])


def camera_matrix_world(camera, head_obj=None):
    """The 4x4 Blender ``matrix_world`` of a core camera given in ``head_obj``'s local space."""
    D = np.diag([1.0, -1.0, -1.0])
    rot = camera.R.T @ D
    centre = camera.center
    if head_obj is not None:
        hr, ht, hs = head_transform(head_obj)
        rot = hr @ rot
        centre = hr @ (hs * centre) + ht
    M = np.eye(4)
    M[:3, :3] = rot
    M[:3, 3] = centre
    return mathutils.Matrix(M.tolist())


def set_intrinsics(cam_data, camera, sensor_width=SENSOR_WIDTH_MM):
    cam_data.type = "PERSP"
    cam_data.sensor_fit = "HORIZONTAL"
    cam_data.sensor_width = sensor_width
    cam_data.lens = camera.focal_px * sensor_width / camera.width
    cx, cy = camera.principal_point
    cam_data.shift_x = -(cx - camera.width / 2.0) / camera.width
    cam_data.shift_y = (cy - camera.height / 2.0) / camera.width


def camera_collection(scene):
    return ensure_collection(scene, COLLECTION)


def make_or_update_camera(scene, name, camera, head_obj=None, existing=None, image=None,
                          collection=None, prefix="FaceSynth"):
    """Create (or update ``existing``) the Blender camera object of a core camera, named
    "<prefix> Camera <name>" in ``collection`` (default "FaceSynth Cameras"); the photo
    ``image`` becomes its background image."""
    if existing is not None and existing.type == "CAMERA" and existing.name in bpy.data.objects:
        obj = existing
    else:
        obj = bpy.data.objects.new(f"{prefix} Camera {name}", bpy.data.cameras.new(f"{prefix} Camera {name}"))
        (collection or camera_collection(scene)).objects.link(obj)
    set_intrinsics(obj.data, camera)
    obj.matrix_world = camera_matrix_world(camera, head_obj)
    obj.data.clip_start = 0.01
    obj.data.clip_end = 1e5
    if image is not None:
        obj.data.show_background_images = True
        bg = obj.data.background_images[0] if len(obj.data.background_images) else obj.data.background_images.new()
        bg.image = image
        bg.alpha = 1.0
    return obj


#: ID property of the scene: the render size FaceSynth last set, to tell the artist's own change.
FOLLOWED_SIZE = "facesynth_followed_resolution"


def set_render_resolution(scene, width, height):
    """A Blender camera has no resolution of its own: the scene's follows the active photo.

    Only while ``scene.facesynth_follow_resolution`` is on; a render size that differs from the
    one set here last means the artist chose their own, which turns the option off (and the size
    is left alone). Returns whether the size now follows the photo.
    """
    if not getattr(scene, "facesynth_follow_resolution", True):
        return False
    render = scene.render
    current = (int(render.resolution_x), int(render.resolution_y))
    last = scene.get(FOLLOWED_SIZE)
    if last is not None and tuple(int(v) for v in last) != current:
        scene.facesynth_follow_resolution = False
        return False
    size = (int(width), int(height))
    if current != size:
        render.resolution_x, render.resolution_y = size
        render.resolution_percentage = 100
        render.pixel_aspect_x = render.pixel_aspect_y = 1.0
    if last is None or tuple(int(v) for v in last) != size:
        scene[FOLLOWED_SIZE] = size
    return True


def look_through_camera(screen):
    """Put the 3D Views of ``screen`` into camera view (Numpad 0) of the scene camera; a screen
    without a 3D View (or none, in a batch script) is left as it is. Returns how many."""
    count = 0
    for area in getattr(screen, "areas", ()):
        if area.type == "VIEW_3D":
            space = area.spaces.active
            if space.region_3d is not None:
                space.region_3d.view_perspective = "CAMERA"
                count += 1
    return count
