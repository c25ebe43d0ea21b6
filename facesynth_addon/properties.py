"""FaceSynth's data stored in the .blend: the state of each head (``Object.facesynth``) and the
scene's settings (``Scene.facesynth``).

Data kept here survives save and reload and takes part in undo, unlike Python globals.

Per head (``head.facesynth``, a ``FaceSynthHeadState`` on the head mesh object), so that several
people's heads live in one .blend without sharing anything (a Shift+D copy of a head copies its
state, pointers included: ``services.own_copies`` gives it its own objects before FaceSynth writes):

- ``photo_sets``: one ``FaceSynthPhotoSet`` per photo session of the person: the neutral one
  (``kind`` NEUTRAL, named "neutral") and one per expression (``kind`` EXPRESSION, named after it:
  "smile", ...). A set holds its ``photos`` (``FaceSynthPhoto``: image, size, known focal length,
  principal point, image plane, camera, feature points in pixels with the FORMATS.md convention
  (origin top-left, y down) and each point's ``source``, and after a fit its camera and errors),
  ``active_photo``, ``same_cameras`` (an expression taken with the neutral's camera rig), its
  ``collection`` (its planes and cameras), its fit summary (``fitted``, ``fit_converged``,
  ``fit_iterations``, ``fit_rms_px``, ``fit_report``, ``fit_points3d``), its ``texture`` and
  ``material``, and for an expression the rigid features chosen (``rigid_features``; the
  artist's override ``rigid_override``) and the head's motion since the neutral session.
- ``active_set``: the set placing, fitting and baking work on; switching it hides the other
  sets' collections (``facesynth.set_active_photo_set`` or setting ``active_set``).
- ``features`` / ``active_feature``: the feature list the placement tool steps through (names
  are free), each feature's description, side ("left", "right", "centre" as the photographed
  person sees it) and its last fit result (3D position as an empty, rms error).
- ``bindings``: feature name -> vertex index of the generic head (``landmarks.json``).
- ``collection``: "FaceSynth <head>", holding one collection per set and the feature empties.
- ``fitted_object``: the object the neutral fit wrote (the head itself with the "FaceSynth Fit"
  key, or a new object).
- ``fitted_copy``: the head's own New Object fit result, which the next New Object fit rewrites
  (never the head: a Shape Key fit in between points ``fitted_object`` at the head).
- The generic head once the head has expressions: the head's Basis is then the person's fitted
  neutral and the generic shape is kept as the shape key "FaceSynth Generic" (value 0,
  ``services.expressions``).

Per scene (``scene.facesynth``): ``head`` (the active head), the photo and fit and bake settings,
``pending`` (a ``FaceSynthHeadState`` for photos, points and features given while no head is
active: the README's batch order imports photos before it binds the head) and read-only
compatibility views of the active head's active set (``photos``, ``active_photo``,
``features``, ``bindings``, ``fitted``, ``fit_converged``, ``fit_iterations``, ``fit_rms_px``,
``fit_report``, ``texture``, ``fitted_object``), so that scripts written for one head per scene
(the README's batch script prints ``settings.fit_rms_px``) keep working.

Pending state: while ``scene.facesynth.head`` is empty, ``import_photos``, ``import_points``,
``load_features`` and placing work on ``scene.facesynth.pending``. The next head that becomes the
active head by ``import_landmarks``, ``add_generic_head``, ``fit`` or being picked as
``scene.facesynth.head`` (the panel's Head field) adopts it: when that head
has no photos of its own, the pending sets, features and bindings move to the head (its planes,
cameras and collections renamed after it) and the pending state is emptied; a head that already
has photos keeps its own and the pending state stays for the next head.

Old files (version 0: everything in ``scene.facesynth``) are migrated on load by
``services.migrate`` (a persistent ``load_post`` handler): the old values stay readable as raw ID
properties (``scene.facesynth.get("photos")``) but the RNA no longer defines them.
"""
import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty,
                       FloatVectorProperty, IntProperty, PointerProperty, StringProperty)

from . import strings
from .services.state import ActiveSetView

#: The layout of the stored data: 0 is everything in ``scene.facesynth`` (before photo sets).
LAYOUT_VERSION = 2

POINT_SOURCES = [
    ("clicked", strings.SOURCE_CLICKED, strings.SOURCE_CLICKED_TIP),
    ("detected", strings.SOURCE_DETECTED, strings.SOURCE_DETECTED_TIP),
    ("projected", strings.SOURCE_PROJECTED, strings.SOURCE_PROJECTED_TIP),
    ("mirrored", strings.SOURCE_MIRRORED, strings.SOURCE_MIRRORED_TIP),
]


def _is_mesh(self, obj):
    return obj.type == "MESH"


class FaceSynthPoint(bpy.types.PropertyGroup):
    """One feature point on one photo; ``name`` is the feature's name."""

    co: FloatVectorProperty(name=strings.PROP_POINT_CO, size=2, description=strings.PROP_POINT_CO_TIP)
    error_px: FloatProperty(name=strings.PROP_ERROR_PX, default=-1.0,
                            description=strings.PROP_ERROR_PX_TIP)
    source: EnumProperty(name=strings.PROP_SOURCE, items=POINT_SOURCES, default="clicked",
                         description=strings.PROP_SOURCE_TIP)
    confidence: FloatProperty(name=strings.PROP_CONFIDENCE, default=-1.0, min=-1.0, max=1.0,
                              description=strings.PROP_CONFIDENCE_TIP)


def _focal_typed(photo, context):
    photo.focal_source = "TYPED" if photo.focal_px > 0 or photo.focal_mm > 0 else "NONE"


class FaceSynthPhoto(bpy.types.PropertyGroup):
    """One photograph of the person; ``name`` is the photo's file name (points.json ``image``)."""

    image: PointerProperty(type=bpy.types.Image, name=strings.PROP_IMAGE)
    width: IntProperty(name=strings.PROP_WIDTH, min=0)
    height: IntProperty(name=strings.PROP_HEIGHT, min=0)
    focal_px: FloatProperty(name=strings.PROP_FOCAL_PX, min=0.0, default=0.0,
                            description=strings.PROP_FOCAL_PX_TIP, update=_focal_typed)
    focal_mm: FloatProperty(name=strings.PROP_FOCAL_MM, min=0.0, default=0.0,
                            description=strings.PROP_FOCAL_MM_TIP, update=_focal_typed)
    sensor_width_mm: FloatProperty(name=strings.PROP_SENSOR_MM, min=0.0, default=36.0,
                                   description=strings.PROP_SENSOR_MM_TIP, update=_focal_typed)
    # Where the known focal length came from, shown in the Photos panel. Whoever sets the focal
    # length from a file (EXIF, points.json, the import dialog) sets this after it; any other change
    # of the three values above (the artist typing) makes it "TYPED".
    focal_source: EnumProperty(name=strings.PROP_FOCAL_SOURCE, default="NONE", items=[
        (key, key.title(), text) for key, text in strings.PHOTO_FOCAL_SOURCES.items()])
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
    # Issue 15: the photo's mask (``services.masks``), white where the photo may give colour,
    # black where not (hair, glasses, a hand); and whether its white outlines the head (then
    # Refine to Photos also pulls the head's outline onto the mask's border).
    mask: PointerProperty(type=bpy.types.Image, name=strings.PROP_MASK, description=strings.PROP_MASK_TIP)
    mask_is_silhouette: BoolProperty(name=strings.PROP_MASK_SILHOUETTE, default=False,
                                     description=strings.PROP_MASK_SILHOUETTE_TIP)


class FaceSynthPhotoSet(bpy.types.PropertyGroup):
    """One photo session of a person (``name``: "neutral", "smile", ...)."""

    kind: EnumProperty(name=strings.PROP_SET_KIND, items=[
        ("NEUTRAL", strings.SET_NEUTRAL, strings.SET_NEUTRAL_TIP),
        ("EXPRESSION", strings.SET_EXPRESSION, strings.SET_EXPRESSION_TIP)], default="NEUTRAL")
    photos: CollectionProperty(type=FaceSynthPhoto)
    active_photo: IntProperty(name=strings.PROP_ACTIVE_PHOTO, default=0, min=0)
    same_cameras: BoolProperty(name=strings.PROP_SAME_CAMERAS, default=False,
                               description=strings.PROP_SAME_CAMERAS_TIP)
    collection: PointerProperty(type=bpy.types.Collection)
    # Fit summary (the neutral's fit, or the expression's capture)
    fitted: BoolProperty(default=False)
    fit_converged: BoolProperty(default=False)
    fit_iterations: IntProperty(default=0)
    fit_rms_px: FloatProperty(default=-1.0)
    fit_report: StringProperty(description="report.json of the last fit (FORMATS.md)")
    fit_points3d: StringProperty(description="the fitted 3D features, JSON {name: [x, y, z]}, head-local")
    # Bake
    texture: PointerProperty(type=bpy.types.Image)
    material: PointerProperty(type=bpy.types.Material)
    view_group: PointerProperty(type=bpy.types.NodeTree)
    coverage: PointerProperty(type=bpy.types.Image, description=strings.PROP_SET_COVERAGE_TIP)
    # The photo the bake levels the others' colour to (issue 15); empty: the most frontal one
    # (a neutral set), the neutral set's texture (an expression set, once the neutral is baked).
    colour_reference: StringProperty(name=strings.PROP_COLOUR_REFERENCE, description=strings.PROP_COLOUR_REFERENCE_TIP)
    # Expressions
    rigid_override: StringProperty(name=strings.PROP_RIGID_OVERRIDE, description=strings.PROP_RIGID_OVERRIDE_TIP)
    rigid_features: StringProperty(description="the features the capture held rigid (comma separated)")
    head_motion_R: FloatVectorProperty(size=9, default=(1, 0, 0, 0, 1, 0, 0, 0, 1))
    head_motion_t: FloatVectorProperty(size=3)
    head_motion_deg: FloatProperty(default=0.0)
    captured: BoolProperty(default=False, description="the expression is a shape key of the head")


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


def _own_copies_before_showing():
    """Switching the active set, or picking a head, shows one set's collections and hides the
    others': on a Shift+D copy not yet separated those are the original's too, so every head
    gets its own first, as before every undoable operator (``services.own_copies``)."""
    from .services import own_copies

    if own_copies.shared_groups():
        own_copies.separate_shared()


def _set_index_changed(self, context):
    from .services import state

    _own_copies_before_showing()
    state.show_active_set(self)


class FaceSynthHeadState(bpy.types.PropertyGroup):
    """Everything FaceSynth keeps about one head (see the module docstring)."""

    photo_sets: CollectionProperty(type=FaceSynthPhotoSet)
    active_set: IntProperty(name=strings.PROP_ACTIVE_SET, default=0, min=0, update=_set_index_changed)
    features: CollectionProperty(type=FaceSynthFeature)
    active_feature: IntProperty(name=strings.PROP_ACTIVE_FEATURE, default=0, min=0)
    bindings: CollectionProperty(type=FaceSynthBinding)
    collection: PointerProperty(type=bpy.types.Collection)
    features_collection: PointerProperty(type=bpy.types.Collection)
    fitted_object: PointerProperty(type=bpy.types.Object)
    fitted_copy: PointerProperty(type=bpy.types.Object)


def _head_changed(self, context):
    """A head picked in the panel adopts the photos waiting for one and shows its active set."""
    from .services import state

    head = self.head
    if head is not None and head.type == "MESH":
        _own_copies_before_showing()
        state.adopt_pending(self.id_data, head)
        state.show_active_set(head.facesynth)


class FaceSynthSettings(ActiveSetView, bpy.types.PropertyGroup):
    """Per-scene settings, the active head, and views of that head's active set (``ActiveSetView``:
    ``photos``, ``features``, ``bindings``, ``active_photo`` ... as scripts written for one head see them)."""

    head: PointerProperty(type=bpy.types.Object, poll=_is_mesh, name=strings.PROP_HEAD,
                          description=strings.PROP_HEAD_TIP, update=_head_changed)
    pending: PointerProperty(type=FaceSynthHeadState)
    layout_version: IntProperty(default=0)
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
    # Expressions
    split_falloff: FloatProperty(name=strings.PROP_SPLIT_FALLOFF, default=0.1, min=1e-4, max=2.0,
                                 description=strings.PROP_SPLIT_FALLOFF_TIP)
    # Bake
    bake_resolution: IntProperty(name=strings.PROP_RESOLUTION, default=1024, min=16, max=16384)
    bake_pack: BoolProperty(name=strings.PROP_PACK, default=False, description=strings.PROP_PACK_TIP)
    view_dependent: BoolProperty(name=strings.PROP_VIEW_DEPENDENT, default=False,
                                 description=strings.PROP_VIEW_DEPENDENT_TIP)
    bake_level_colours: BoolProperty(name=strings.PROP_LEVEL_COLOURS, default=True,
                                     description=strings.PROP_LEVEL_COLOURS_TIP)

    # -- compatibility: one head per scene, as scripts written before photo sets see it ----------
    @property
    def state(self):
        """The active head's ``FaceSynthHeadState`` (the pending one while no head is active)."""
        from .services import state

        return state.state_of_settings(self)

    def _set_value(self, name, default):
        photo_set = self.photo_set
        return getattr(photo_set, name) if photo_set is not None else default

    fitted = property(lambda self: self._set_value("fitted", False))
    fit_converged = property(lambda self: self._set_value("fit_converged", False))
    fit_iterations = property(lambda self: self._set_value("fit_iterations", 0))
    fit_rms_px = property(lambda self: self._set_value("fit_rms_px", -1.0))
    fit_report = property(lambda self: self._set_value("fit_report", ""))
    texture = property(lambda self: self._set_value("texture", None))


CLASSES = [FaceSynthPoint, FaceSynthPhoto, FaceSynthPhotoSet, FaceSynthFeature, FaceSynthBinding,
           FaceSynthHeadState, FaceSynthSettings]


@bpy.app.handlers.persistent
def follow_active_photo(scene, depsgraph=None):
    """A Blender camera has no resolution of its own: when the scene camera is a photo's fitted
    camera, the render resolution follows that photo (whichever way the camera was made active)."""
    camera = scene.camera
    if getattr(scene, "facesynth", None) is None or camera is None:
        return
    if not getattr(scene, "facesynth_follow_resolution", True):
        return
    from .services import state
    from .services.cameras import set_render_resolution

    for photo in state.all_photos(scene):
        if photo.camera == camera and photo.width > 0 and photo.height > 0:
            set_render_resolution(scene, photo.width, photo.height)  # off once the artist sets their own
            return


@bpy.app.handlers.persistent
def migrate_on_load(*_args):
    """Old .blend files (everything in ``scene.facesynth``) get the per-head layout on load."""
    from .services import migrate

    migrate.migrate_all()


def _remove_handler(handlers, name):
    for handler in list(handlers):
        if getattr(handler, "__name__", "") == name and getattr(handler, "__module__", "") == __name__:
            handlers.remove(handler)


def _follow_resolution_changed(scene, context):
    # turned (back) on: the next photo camera takes over again, whatever the size is now
    if scene.facesynth_follow_resolution and "facesynth_followed_resolution" in scene:
        del scene["facesynth_followed_resolution"]


def register_extra():
    bpy.types.Scene.facesynth = bpy.props.PointerProperty(type=FaceSynthSettings)
    bpy.types.Object.facesynth = bpy.props.PointerProperty(type=FaceSynthHeadState)
    bpy.types.Scene.facesynth_follow_resolution = BoolProperty(
        name=strings.PROP_FOLLOW_RESOLUTION, description=strings.PROP_FOLLOW_RESOLUTION_TIP, default=True,
        update=_follow_resolution_changed)
    if follow_active_photo not in bpy.app.handlers.depsgraph_update_post:
        bpy.app.handlers.depsgraph_update_post.append(follow_active_photo)
    if migrate_on_load not in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.append(migrate_on_load)


def unregister_extra():
    _remove_handler(bpy.app.handlers.depsgraph_update_post, "follow_active_photo")
    _remove_handler(bpy.app.handlers.load_post, "migrate_on_load")
    del bpy.types.Object.facesynth
    del bpy.types.Scene.facesynth_follow_resolution
    del bpy.types.Scene.facesynth
