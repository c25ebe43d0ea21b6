"""What each FaceSynth panel shows, as plain data: no ``UILayout`` here, so it runs headless.

A panel's ``draw()`` only lays out what the function of the same name here returns
(``layout.py``), so the tests can read every label, property and button a panel would show for
a real scene (a ``UILayout`` exists only while a window draws). The items:

- ``Label(text, icon, alert)``: a line of text;
- ``Prop(data, name, text, expand)``: a property of ``data`` (its own label unless ``text``);
- ``Search(data, name, search_data, search_name, text)``: a text property of ``data`` picked from
  the names of the collection ``search_data.search_name`` (``UILayout.prop_search``);
- ``Op(idname, text, icon, props)``: an operator button, ``props`` set on it (name, value pairs);
  its ``poll()`` greys it out when it cannot run, as usual;
- ``UIList(list_type, data, prop, active_data, active_prop, rows)``: a list widget;
- ``Group(kind, items, align, enabled, alert)``: a ``row``, ``column`` or ``box`` of items;
  ``enabled=False`` greys the whole group out.
"""
import os
import textwrap
from dataclasses import dataclass, field

import bpy

from .. import strings
from ..operators import placement
from ..services import points as point_service, reprojection, state as state_service

#: Errors above this many pixels are drawn in red in the Fit panel.
WORST_PX = 3.0


@dataclass(frozen=True)
class Label:
    text: str
    icon: str = "NONE"
    alert: bool = False


@dataclass(frozen=True)
class Prop:
    data: object
    name: str
    text: str = None
    expand: bool = False


@dataclass(frozen=True)
class Search:
    data: object
    name: str
    search_data: object
    search_name: str
    text: str = None


@dataclass(frozen=True)
class Op:
    idname: str
    text: str = None
    icon: str = "NONE"
    props: tuple = ()


@dataclass(frozen=True)
class UIList:
    list_type: str
    data: object
    prop: str
    active_data: object
    active_prop: str
    rows: int = 5


@dataclass(frozen=True)
class Thumb:
    """A small picture of ``image`` (an expression's texture in the palette)."""
    image: object


@dataclass(frozen=True)
class Group:
    kind: str                    # "row", "column" or "box"
    items: tuple = field(default_factory=tuple)
    align: bool = False
    enabled: bool = True
    alert: bool = False


def row(*items, **kwargs):
    return Group("row", tuple(i for i in items if i is not None), **kwargs)


def column(*items, **kwargs):
    return Group("column", tuple(i for i in items if i is not None), **kwargs)


def box(*items, **kwargs):
    return Group("box", tuple(i for i in items if i is not None), **kwargs)


def op(idname, **kwargs):
    """An operator button, or a note when the operator is not registered (another part)."""
    module, name = idname.split(".")
    if not hasattr(bpy.types, f"{module.upper()}_OT_{name}"):
        return Label(strings.NOT_AVAILABLE.format(op=idname), icon="INFO")
    return Op(idname, **kwargs)


def walk(items, enabled=True):
    """(item, enabled) for every item, groups opened depth first; ``enabled`` is False inside a
    group that is greyed out."""
    for item in items:
        yield item, enabled
        if isinstance(item, Group):
            yield from walk(item.items, enabled and item.enabled)


def buttons(items):
    """The operator buttons among ``items``: (idname, dict of the properties set, enabled)."""
    return [(i.idname, dict(i.props), on) for i, on in walk(items) if isinstance(i, Op)]


# -- the workflow panels ---------------------------------------------------------------------

def main_panel(scene):
    return [Op("facesynth.system_info", icon="INFO")]


def photo_item(photo):
    """One line of the photo list: name, size and focal length, fit error (red above WORST_PX)."""
    focal = point_service.photo_focal_px(photo)
    items = [Label(photo.name, icon="ERROR" if photo.image is None else "IMAGE_DATA"),
             Label(f"{photo.width}x{photo.height}" + (f"  f {focal:.0f}px" if focal else ""))]
    if photo.rms_px >= 0:
        items.append(row(Label(f"{photo.rms_px:.2f}px", alert=photo.rms_px > WORST_PX)))
    return [row(*items, align=True)]


def feature_item(settings, feature):
    """One line of the feature list: name and side, bound or not, on how many photos, error.
    ``settings``: the active head's ``services.state.workspace`` (or ``scene.facesynth``)."""
    bound = settings.bindings.get(feature.name) is not None
    placed = sum(1 for p in settings.photos if p.points.get(feature.name) is not None)
    side = strings.SIDE_NAMES.get(feature.side, feature.side)
    items = [Label(feature.name + (f" ({side})" if side else ""), icon="CHECKMARK" if bound else "DOT"),
             Label(strings.FEATURE_PLACED.format(n=placed, m=len(settings.photos)))]
    if feature.rms_px >= 0:
        items.append(row(Label(f"{feature.rms_px:.2f}px", alert=feature.rms_px > WORST_PX)))
    return [row(*items, align=True)]


def _workspace(scene):
    return state_service.Workspace(state_service.state_of_settings(scene.facesynth))


def photos_panel(scene):
    """The active head's active photo set: its photos (the set's name above them)."""
    scene_settings = scene.facesynth
    settings = _workspace(scene)
    photo_set = settings.photo_set
    items = [Op("facesynth.import_photos", icon="FILE_IMAGE")]
    if photo_set is not None:
        items.append(Label(strings.PHOTOS_OF_SET.format(name=photo_set.name), icon="OUTLINER_COLLECTION"))
        items.append(row(UIList("FACESYNTH_UL_photos", photo_set, "photos", photo_set, "active_photo", rows=3),
                         Op("facesynth.remove_photo", text="", icon="REMOVE")))
    if 0 <= settings.active_photo < len(settings.photos):
        photo = settings.photos[settings.active_photo]
        missing = None
        if photo.image is not None and not photo.image.packed_file \
                and not os.path.isfile(bpy.path.abspath(photo.image.filepath)):
            missing = Label(strings.PHOTO_MISSING.format(path=photo.image.filepath), icon="ERROR")
        source = strings.PHOTO_FOCAL_SOURCES[photo.focal_source]
        if photo.focal_source == "NONE" and point_service.photo_focal_px(photo):  # a file from before
            source = strings.PHOTO_FOCAL_KNOWN
        focal = [Label(strings.PHOTO_FOCAL_FROM.format(source=source), icon="CAMERA_DATA")]
        if photo.fitted and photo.focal_source == "NONE":
            focal.append(Label(strings.PHOTO_FOCAL_FITTED.format(px=photo.fit_focal_px)))
        items.append(column(Prop(photo, "focal_mm"), Prop(photo, "sensor_width_mm"), Prop(photo, "focal_px"),
                            *focal, missing, align=True))
        items.append(Op("facesynth.view_photo", icon="CAMERA_DATA", props=(("index", settings.active_photo),)))
        items.append(photo_mask(photo))
    items.append(row(Prop(scene_settings, "auto_plane_size"),
                     row(Prop(scene_settings, "plane_height", text=""), enabled=not scene_settings.auto_plane_size),
                     align=True))
    return items


def photo_mask(photo):
    """The active photo's mask (issue 15): the image (or what is wrong with it), load / new /
    paint / remove, and whether it outlines the head (for Refine to Photos)."""
    from ..services import masks as mask_service

    lines = [Prop(photo, "mask")]
    if photo.mask is None:
        lines.append(Label(strings.MASK_NONE, icon="INFO"))
    else:
        problem = mask_service.mask_problem(photo)  # cheap: no pixels read while drawing
        if problem is not None:  # missing file or another size: say so here, Bake would refuse it
            lines.append(Label(problem, icon="ERROR", alert=True))
        lines.append(Prop(photo, "mask_is_silhouette"))
    lines.append(row(Op("facesynth.load_photo_mask", icon="FILEBROWSER"), Op("facesynth.new_photo_mask", icon="ADD"),
                     align=True))
    lines.append(row(Op("facesynth.paint_photo_mask", icon="TPAINT_HLT"),
                     Op("facesynth.remove_photo_mask", icon="X"), align=True))
    return box(*lines)


def colour_reference_line(head_state, photo_set):
    """What the Bake step levels the colours to (``operators.bake.colour_reference``), in words."""
    if photo_set.colour_reference:
        return Label(strings.COLOUR_REFERENCE_PHOTO.format(name=photo_set.colour_reference), icon="COLOR")
    neutral = state_service.neutral_set(head_state)
    if photo_set.kind == "EXPRESSION" and neutral is not None and neutral.texture is not None:
        return Label(strings.COLOUR_REFERENCE_NEUTRAL.format(name=neutral.texture.name), icon="COLOR")
    return Label(strings.COLOUR_REFERENCE_FRONTAL, icon="COLOR")


def head_panel(scene):
    settings = _workspace(scene)
    items = [Prop(scene.facesynth, "head"), op("facesynth.add_generic_head", icon="USER"),
             row(Op("facesynth.import_landmarks", icon="IMPORT"), Op("facesynth.export_landmarks", icon="EXPORT"),
                 align=True)]
    head = scene.facesynth.head
    if head is not None:
        n_vertices = len(head.data.vertices) if head.type == "MESH" else 0
        items.append(Label(strings.HEAD_BINDINGS.format(n=len(settings.bindings), v=n_vertices)))
        if len(head.modifiers):
            items.append(Label(strings.HEAD_MODIFIERS, icon="MODIFIER"))
        if head.type == "MESH" and head.data.uv_layers.active is None:
            items.append(Label(strings.HEAD_NO_UVS, icon="ERROR"))
            items.append(Op("facesynth.cylindrical_uvs", icon="UV"))
    return items


def active_feature(feature, width=300):
    """The active feature: its name and side, and where to click it (wrapped to ``width`` px)."""
    items = [Label(feature.name, icon="RESTRICT_SELECT_OFF")]
    if feature.side:
        items.append(Label(strings.FEATURES_ACTIVE_SIDE.format(side=strings.SIDE_NAMES.get(feature.side, feature.side))))
    if not feature.description:
        items.append(Label(strings.FEATURES_ACTIVE_NONE))
    else:
        items.extend(Label(line) for line in textwrap.wrap(feature.description, max(20, int(width / 7))))
    return column(*items, align=True)


def features_panel(scene, width=300):
    settings = _workspace(scene)
    items = [Op("facesynth.place_points", icon="RESTRICT_SELECT_OFF"),
             UIList("FACESYNTH_UL_features", settings.state, "features", settings.state, "active_feature", rows=5),
             row(Op("facesynth.load_features", icon="PRESET"),
                 Op("facesynth.load_features", text="", icon="FILEBROWSER", props=(("browse", True),)), align=True)]
    if 0 <= settings.active_feature < len(settings.features):
        items.append(box(active_feature(settings.features[settings.active_feature], width)))
    unplaced = point_service.unplaced_features(settings)
    if unplaced:
        items.append(Label(strings.FEATURES_UNPLACED.format(n=len(unplaced)), icon="INFO"))
    if 0 <= settings.active_photo < len(settings.photos):
        photo = settings.photos[settings.active_photo]
        items.append(Label(placement.unplaced_line(point_service.unplaced_features(settings, photo),
                                                   len(settings.features), photo.name, shown=0)))
    items.append(box(Label(strings.FEATURES_TOOL, icon="TOOL_SETTINGS"),
                     row(Op("facesynth.place_point", icon="ADD"), Op("facesynth.select_point", icon="RESTRICT_SELECT_OFF"),
                         align=True),
                     row(Op("facesynth.move_point", icon="VIEW_PAN"), Op("facesynth.remove_point", icon="X"),
                         Op("facesynth.bind_vertex", icon="VERTEXSEL"), align=True),
                     Op("facesynth.next_feature", icon="FORWARD"),
                     row(Op("facesynth.accept_proposal", icon="CHECKMARK"),
                         Op("facesynth.accept_proposal", text=strings.ACCEPT_ALL_LABEL, icon="CHECKBOX_HLT",
                            props=(("all", True),)), align=True),
                     row(Op("facesynth.mirror_point", icon="MOD_MIRROR"),
                         Op("facesynth.mirror_binding", icon="MOD_MIRROR"), align=True)))
    items.append(row(Op("facesynth.import_points", icon="IMPORT"), Op("facesynth.export_points", icon="EXPORT"),
                     align=True))
    items.append(Op("facesynth.import_detector_points", icon="IMPORT"))  # .pts, dlib XML, MediaPipe
    items.append(Op("facesynth.detect_features", icon="VIEWZOOM"))     # needs the detector extension
    return items


def fit_panel(scene):
    settings = scene.facesynth
    work = _workspace(scene)
    photo_set = work.photo_set
    items = [column(Prop(settings, "refine"), Prop(settings, "deform"),
                    row(Prop(settings, "deform_target", expand=True), enabled=settings.deform),
                    Prop(scene, "facesynth_follow_resolution")),
             Op("facesynth.fit", icon="CON_CAMERASOLVER")]
    if photo_set is not None and photo_set.fitted:
        lines = [row(Label(strings.FIT_SUMMARY.format(
            rms=photo_set.fit_rms_px, it=photo_set.fit_iterations,
            state=strings.CONVERGED if photo_set.fit_converged else strings.NOT_CONVERGED)),
            alert=not photo_set.fit_converged)]
        for photo in photo_set.photos:
            lines.append(row(Label(strings.FIT_PHOTO_LINE.format(
                name=photo.name, rms=photo.rms_px, worst=photo.worst_feature, px=photo.worst_px)),
                alert=photo.rms_px > WORST_PX))
        worst = sorted((f for f in work.features if f.rms_px >= 0), key=lambda f: -f.rms_px)[:5]
        if worst:
            lines.append(Label(strings.FIT_WORST_FEATURES))
            for f in worst:
                lines.append(row(Label(f"{f.name}: {f.rms_px:.2f}px ({f.photos})" + (" *" if f.single_view else "")),
                                 alert=f.rms_px > WORST_PX))
        worst_points = reprojection.worst_points(photo_set)
        if worst_points:
            lines.append(Label(strings.FIT_WORST_POINTS))
            for error, index, name in worst_points:
                lines.append(row(Label(f"{error:.2f}px"),
                                 Op("facesynth.go_to_point", text=f"{photo_set.photos[index].name}: {name}",
                                    icon="ZOOM_SELECTED", props=(("photo", index), ("name", name))),
                                 alert=error > WORST_PX, align=True))
        items.append(box(*lines))
    return items


def bake_panel(scene):
    settings = scene.facesynth
    photo_set = _workspace(scene).photo_set
    items = [Op("facesynth.align_cameras", icon="CON_CAMERASOLVER"),  # optional, between fit and bake
             Op("facesynth.refine_to_photos", icon="MOD_SMOOTH"),
             Prop(settings, "bake_resolution"), Prop(settings, "bake_pack"), Prop(settings, "view_dependent")]
    if photo_set is not None:  # the colour levelling (issue 15)
        head_state = state_service.state_of_settings(settings)
        items.append(column(Prop(settings, "bake_level_colours"),
                            column(Search(photo_set, "colour_reference", photo_set, "photos"),
                                   colour_reference_line(head_state, photo_set), enabled=settings.bake_level_colours),
                            align=True))
    items.append(Op("facesynth.bake_texture", icon="TEXTURE"))
    if photo_set is not None and photo_set.texture is not None:
        items.append(Label(photo_set.texture.name, icon="IMAGE_DATA"))
    return items


# -- photo sets and expressions -----------------------------------------------------------------

def photo_set_item(photo_set):
    """One line of the photo-set list: name and kind, how many photos, the fit's error."""
    items = [Label(photo_set.name, icon="USER" if photo_set.kind == "NEUTRAL" else "SHAPEKEY_DATA"),
             Label(strings.SET_PHOTOS.format(n=len(photo_set.photos)))]
    if photo_set.fitted:
        items.append(row(Label(f"{photo_set.fit_rms_px:.2f}px", alert=not photo_set.fit_converged)))
    return [row(*items, align=True)]


def photo_sets_panel(scene):
    """The active head's photo sets (switching hides the others' planes and cameras), capturing
    the active expression set and splitting it left / right."""
    head_state = state_service.state_of_settings(scene.facesynth)
    items = [row(UIList("FACESYNTH_UL_photo_sets", head_state, "photo_sets", head_state, "active_set", rows=3),
                 column(Op("facesynth.add_photo_set", text="", icon="ADD"),
                        Op("facesynth.remove_photo_set", text="", icon="REMOVE"), align=True))]
    if len(head_state.photo_sets):
        items.append(row(*[Op("facesynth.set_active_photo_set", text=s.name, props=(("name", s.name),))
                           for s in head_state.photo_sets], align=True))
    photo_set = state_service.set_of(head_state)
    lines = []
    if photo_set is not None and photo_set.kind == "EXPRESSION":
        lines += [Prop(photo_set, "same_cameras"), Prop(photo_set, "rigid_override")]
    lines.append(Op("facesynth.capture_expression", icon="SHAPEKEY_DATA"))  # its poll greys it out
    if photo_set is not None and photo_set.captured:
        rigid = [n for n in photo_set.rigid_features.split(",") if n.strip()]
        lines.append(Label(strings.SET_CAPTURED.format(n=len(rigid), rms=photo_set.fit_rms_px)))
    name = photo_set.name if photo_set is not None and photo_set.kind == "EXPRESSION" else ""
    lines.append(row(Prop(scene.facesynth, "split_falloff"),
                     Op("facesynth.split_expression", icon="MOD_MIRROR", props=(("name", name),)), align=True))
    items.append(column(*lines))
    return items


def expressions_panel(scene):
    """The palette of the active head's expressions (per expression shape key a thumbnail of its
    texture, its slider and a key button), then the animation, texture blend, region and export
    tools (issue 12's operators)."""
    from ..services import palette

    head_state = state_service.state_of_settings(scene.facesynth)
    head = state_service.owner(head_state)
    target = (head_state.fitted_object or head) if head is not None else None
    rows = palette.palette_rows(target) if target is not None and target.type == "MESH" else []
    items = [] if rows else [Label(strings.EXPRESSIONS_NONE, icon="INFO")]
    for line in rows:
        items.append(row(Thumb(line.image) if line.image is not None else None,
                         Prop(line.key.key_blocks[line.name], "value", text=line.name),
                         Op("facesynth.key_expression", text="", icon="DECORATE_KEYFRAME",
                            props=(("expression", line.name),)), align=True))
    items.append(box(Label(strings.EXPRESSIONS_ANIMATE, icon="ANIM"),
                     row(Op("facesynth.key_mix", icon="KEYINGSET"), Op("facesynth.key_pose", icon="OBJECT_ORIGIN"),
                         align=True),
                     Op("facesynth.key_expression", icon="DECORATE_KEYFRAME"),
                     Op("facesynth.key_transition", icon="IPO_EASE_IN_OUT"),
                     Op("facesynth.share_expression_action", icon="LINKED")))
    items.append(box(Label(strings.EXPRESSIONS_LOOK, icon="MATERIAL"),
                     Op("facesynth.expression_material", icon="NODE_MATERIAL"),
                     Op("facesynth.confine_expression", icon="GROUP_VERTEX")))
    items.append(box(Label(strings.EXPRESSIONS_EXPORT, icon="EXPORT"),
                     row(Op("facesynth.export_gltf", icon="EXPORT"), Op("facesynth.export_fbx", icon="EXPORT"),
                         align=True)))
    return items


# -- eigenfaces --------------------------------------------------------------------------------

def eigenfaces_panel(scene):
    settings = getattr(scene, "facesynth_eigenfaces", None)
    if settings is None:
        return []
    recognise = [Label(strings.EIGENFACES_RECOGNIZE_HEADING, icon="VIEWZOOM"),
                 row(Prop(settings, "method", text=""), Prop(settings, "metric", text="")),
                 Prop(settings, "source", expand=True)]
    if settings.source == "FILE":
        recognise.append(Prop(settings, "image_path"))
    recognise.append(Op("facesynth.eigenfaces_recognize", icon="VIEWZOOM"))
    if settings.has_result:
        known = settings.result_known
        text = (strings.EIGENFACES_UI_KNOWN if known else strings.EIGENFACES_UI_UNKNOWN).format(
            label=settings.result_label)
        top = [Label(strings.EIGENFACES_UI_TOP)] + [Label(f"{i + 1}. {item.name}: {item.distance:.4g}")
                                                   for i, item in enumerate(settings.result_top)]
        recognise.append(box(
            Label(text, icon="CHECKMARK" if known else "QUESTION"),
            Label(strings.EIGENFACES_UI_IMAGE.format(image=settings.result_image)),
            Label(strings.EIGENFACES_UI_DISTANCE.format(distance=settings.result_distance)),
            Label(strings.EIGENFACES_UI_FACE_SPACE.format(distance=settings.result_face_space)),
            column(*top, align=True)))
    return [box(Label(strings.EIGENFACES_TRAIN_HEADING, icon="FILE_FOLDER"), Prop(settings, "gallery_dir"),
                Prop(settings, "components"), Op("facesynth.eigenfaces_train", icon="PLAY")),
            Prop(settings, "model_path"),
            box(*recognise),
            Op("facesynth.eigenfaces_show", icon="IMAGE_DATA")]
