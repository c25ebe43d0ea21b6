"""FaceSynth's data stored in the .blend: ``Scene.facesynth`` (settings and workflow state).

Data kept here survives save and reload and takes part in undo, unlike Python globals.

Layout (``scene.facesynth``):

- ``photos``: one ``FaceSynthPhoto`` per photograph: its image, size as displayed, known focal
  length, principal point, the image plane and camera objects, its feature points (pixels,
  FORMATS.md convention: origin top-left, y down) and, after a fit, its fitted camera (R, t,
  focal_px) and reprojection errors.
- ``features``: the feature list the placement tool steps through (names are free), with each
  feature's description of where to click it and its side ("left", "right", "centre" as the
  photographed person sees it; both empty when a feature set gives none: features.json,
  FORMATS.md), and its fit result (3D position as an empty, rms error).
- ``bindings``: feature name -> vertex index of the generic head (``landmarks.json``).
- ``head``: the generic head object; settings for fit and bake; the last fit's summary.
"""
import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty,
                       FloatVectorProperty, IntProperty, PointerProperty, StringProperty)

from . import strings


def _is_mesh(self, obj):
    return obj.type == "MESH"


class FaceSynthPoint(bpy.types.PropertyGroup):
    """One feature point on one photo; ``name`` is the feature's name."""

    co: FloatVectorProperty(name=strings.PROP_POINT_CO, size=2, description=strings.PROP_POINT_CO_TIP)
    error_px: FloatProperty(name=strings.PROP_ERROR_PX, default=-1.0,
                            description=strings.PROP_ERROR_PX_TIP)


class FaceSynthPhoto(bpy.types.PropertyGroup):
    """One photograph of the person; ``name`` is the photo's file name (points.json ``image``)."""

    image: PointerProperty(type=bpy.types.Image, name=strings.PROP_IMAGE)
    width: IntProperty(name=strings.PROP_WIDTH, min=0)
    height: IntProperty(name=strings.PROP_HEIGHT, min=0)
    focal_px: FloatProperty(name=strings.PROP_FOCAL_PX, min=0.0, default=0.0,
                            description=strings.PROP_FOCAL_PX_TIP)
    focal_mm: FloatProperty(name=strings.PROP_FOCAL_MM, min=0.0, default=0.0,
                            description=strings.PROP_FOCAL_MM_TIP)
    sensor_width_mm: FloatProperty(name=strings.PROP_SENSOR_MM, min=0.0, default=36.0,
                                   description=strings.PROP_SENSOR_MM_TIP)
    use_principal_point: BoolProperty(name=strings.PROP_USE_PP, default=False,
                                      description=strings.PROP_USE_PP_TIP)
    principal_point: FloatVectorProperty(name=strings.PROP_PP, size=2)
    plane: PointerProperty(type=bpy.types.Object, name=strings.PROP_PLANE)
    camera: PointerProperty(type=bpy.types.Object, name=strings.PROP_CAMERA)
    points: CollectionProperty(type=FaceSynthPoint)
    # Fit result, in the head's local coordinates (x_c = R X + t).
    fitted: BoolProperty(default=False)
    fit_R: FloatVectorProperty(size=9)
    fit_t: FloatVectorProperty(size=3)
    fit_focal_px: FloatProperty()
    fit_principal_point: FloatVectorProperty(size=2)
    rms_px: FloatProperty(name=strings.PROP_RMS_PX, default=-1.0)
    worst_feature: StringProperty()
    worst_px: FloatProperty(default=-1.0)


class FaceSynthFeature(bpy.types.PropertyGroup):
    """One feature of the feature list; ``name`` is free (a studio's own names work)."""

    description: StringProperty(name=strings.PROP_DESCRIPTION, description=strings.PROP_DESCRIPTION_TIP)
    side: StringProperty(name=strings.PROP_SIDE, description=strings.PROP_SIDE_TIP)
    curve: StringProperty(name=strings.PROP_CURVE, description=strings.PROP_CURVE_TIP)
    curve_order: IntProperty(name=strings.PROP_CURVE_ORDER, default=0)
    initial: BoolProperty(name=strings.PROP_INITIAL, default=False)
    empty: PointerProperty(type=bpy.types.Object)
    rms_px: FloatProperty(name=strings.PROP_RMS_PX, default=-1.0)
    photos: IntProperty(default=0)
    single_view: BoolProperty(default=False)


class FaceSynthBinding(bpy.types.PropertyGroup):
    """Feature ``name`` sits on vertex ``vertex`` of the generic head (landmarks.json)."""

    vertex: IntProperty(name=strings.PROP_VERTEX, min=0)


class FaceSynthSettings(bpy.types.PropertyGroup):
    """Per-scene settings and state of the FaceSynth workflow."""

    photos: CollectionProperty(type=FaceSynthPhoto)
    active_photo: IntProperty(name=strings.PROP_ACTIVE_PHOTO, default=0, min=0)
    features: CollectionProperty(type=FaceSynthFeature)
    active_feature: IntProperty(name=strings.PROP_ACTIVE_FEATURE, default=0, min=0)
    bindings: CollectionProperty(type=FaceSynthBinding)
    head: PointerProperty(type=bpy.types.Object, poll=_is_mesh, name=strings.PROP_HEAD,
                          description=strings.PROP_HEAD_TIP)
    # Photos
    plane_height: FloatProperty(name=strings.PROP_PLANE_HEIGHT, default=1.0, min=1e-4,
                                description=strings.PROP_PLANE_HEIGHT_TIP)
    auto_plane_size: BoolProperty(name=strings.PROP_AUTO_PLANE, default=True, description=strings.PROP_AUTO_PLANE_TIP)
    # Fit
    deform: BoolProperty(name=strings.PROP_DEFORM, default=True, description=strings.PROP_DEFORM_TIP)
    deform_target: EnumProperty(name=strings.PROP_DEFORM_TARGET, items=[
        ("SHAPE_KEY", strings.DEFORM_SHAPE_KEY, strings.DEFORM_SHAPE_KEY_TIP),
        ("NEW_OBJECT", strings.DEFORM_NEW_OBJECT, strings.DEFORM_NEW_OBJECT_TIP)], default="SHAPE_KEY")
    refine: BoolProperty(name=strings.PROP_REFINE, default=True, description=strings.PROP_REFINE_TIP)
    fitted: BoolProperty(default=False)
    fit_converged: BoolProperty(default=False)
    fit_iterations: IntProperty(default=0)
    fit_rms_px: FloatProperty(default=-1.0)
    fit_report: StringProperty(description="report.json of the last fit (FORMATS.md)")
    fitted_object: PointerProperty(type=bpy.types.Object)
    # Bake
    bake_resolution: IntProperty(name=strings.PROP_RESOLUTION, default=1024, min=16, max=16384)
    bake_pack: BoolProperty(name=strings.PROP_PACK, default=False, description=strings.PROP_PACK_TIP)
    view_dependent: BoolProperty(name=strings.PROP_VIEW_DEPENDENT, default=False,
                                 description=strings.PROP_VIEW_DEPENDENT_TIP)
    texture: PointerProperty(type=bpy.types.Image)


CLASSES = [FaceSynthPoint, FaceSynthPhoto, FaceSynthFeature, FaceSynthBinding, FaceSynthSettings]


@bpy.app.handlers.persistent
def follow_active_photo(scene, depsgraph=None):
    """A Blender camera has no resolution of its own: when the scene camera is a photo's fitted
    camera, the render resolution follows that photo (whichever way the camera was made active)."""
    settings = getattr(scene, "facesynth", None)
    camera = scene.camera
    if settings is None or camera is None or not len(settings.photos):
        return
    if not getattr(scene, "facesynth_follow_resolution", True):
        return
    from .services.cameras import set_render_resolution

    for photo in settings.photos:
        if photo.camera == camera and photo.width > 0 and photo.height > 0:
            set_render_resolution(scene, photo.width, photo.height)  # off once the artist sets their own
            return


def _follow_resolution_changed(scene, context):
    # turned (back) on: the next photo camera takes over again, whatever the size is now
    if scene.facesynth_follow_resolution and "facesynth_followed_resolution" in scene:
        del scene["facesynth_followed_resolution"]


def register_extra():
    bpy.types.Scene.facesynth = bpy.props.PointerProperty(type=FaceSynthSettings)
    bpy.types.Scene.facesynth_follow_resolution = BoolProperty(
        name=strings.PROP_FOLLOW_RESOLUTION, description=strings.PROP_FOLLOW_RESOLUTION_TIP, default=True,
        update=_follow_resolution_changed)
    if follow_active_photo not in bpy.app.handlers.depsgraph_update_post:
        bpy.app.handlers.depsgraph_update_post.append(follow_active_photo)


def unregister_extra():
    for handler in list(bpy.app.handlers.depsgraph_update_post):
        if getattr(handler, "__name__", "") == "follow_active_photo" and \
                getattr(handler, "__module__", "") == __name__:
            bpy.app.handlers.depsgraph_update_post.remove(handler)
    del bpy.types.Scene.facesynth_follow_resolution
    del bpy.types.Scene.facesynth
