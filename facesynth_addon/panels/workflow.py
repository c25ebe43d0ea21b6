"""The workflow panels of the sidebar tab, in workflow order: Photos, Generic Head, Features,
Fit, Bake. They only draw ``scene.facesynth`` and offer the operators; the operators' poll()
greys out what cannot run yet and says why in the tooltip."""
import textwrap

import bpy

from .. import strings
from ..operators import placement
from ..services import points as point_service

#: Errors above this many pixels are drawn in red in the Fit panel.
WORST_PX = 3.0


class _Panel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = strings.CATEGORY


def _op(layout, idname, **kwargs):
    """An operator button, or a note when the operator is not registered (another part)."""
    module, name = idname.split(".")
    if not hasattr(bpy.types, f"{module.upper()}_OT_{name}"):
        layout.label(text=strings.NOT_AVAILABLE.format(op=idname), icon="INFO")
        return None
    return layout.operator(idname, **kwargs)


class FACESYNTH_UL_photos(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0, flt_flag=0):
        row = layout.row(align=True)
        missing = item.image is None
        row.label(text=item.name, icon="ERROR" if missing else "IMAGE_DATA")
        focal = point_service.photo_focal_px(item)
        row.label(text=f"{item.width}x{item.height}" + (f"  f {focal:.0f}px" if focal else ""))
        if item.rms_px >= 0:
            sub = row.row()
            sub.alert = item.rms_px > WORST_PX
            sub.label(text=f"{item.rms_px:.2f}px")


class FACESYNTH_UL_features(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0, flt_flag=0):
        settings = context.scene.facesynth
        row = layout.row(align=True)
        bound = settings.bindings.get(item.name) is not None
        placed = sum(1 for p in settings.photos if p.points.get(item.name) is not None)
        side = strings.SIDE_NAMES.get(item.side, item.side)
        row.label(text=item.name + (f" ({side})" if side else ""), icon="CHECKMARK" if bound else "DOT")
        row.label(text=strings.FEATURE_PLACED.format(n=placed, m=len(settings.photos)))
        if item.rms_px >= 0:
            sub = row.row()
            sub.alert = item.rms_px > WORST_PX
            sub.label(text=f"{item.rms_px:.2f}px")


class FACESYNTH_PT_photos(_Panel, bpy.types.Panel):
    bl_idname = "FACESYNTH_PT_photos"
    bl_label = strings.PANEL_PHOTOS

    def draw(self, context):
        settings = context.scene.facesynth
        layout = self.layout
        layout.operator("facesynth.import_photos", icon="FILE_IMAGE")
        row = layout.row()
        row.template_list("FACESYNTH_UL_photos", "", settings, "photos", settings, "active_photo", rows=3)
        row.operator("facesynth.remove_photo", text="", icon="REMOVE")
        if 0 <= settings.active_photo < len(settings.photos):
            photo = settings.photos[settings.active_photo]
            col = layout.column(align=True)
            col.prop(photo, "focal_mm")
            col.prop(photo, "sensor_width_mm")
            col.prop(photo, "focal_px")
            if photo.image is not None and not photo.image.packed_file:
                import os
                if not os.path.isfile(bpy.path.abspath(photo.image.filepath)):
                    col.label(text=strings.PHOTO_MISSING.format(path=photo.image.filepath), icon="ERROR")
            layout.operator("facesynth.view_photo", icon="CAMERA_DATA").index = settings.active_photo
        row = layout.row(align=True)
        row.prop(settings, "auto_plane_size")
        sub = row.row()
        sub.enabled = not settings.auto_plane_size
        sub.prop(settings, "plane_height", text="")


class FACESYNTH_PT_head(_Panel, bpy.types.Panel):
    bl_idname = "FACESYNTH_PT_head"
    bl_label = strings.PANEL_HEAD

    def draw(self, context):
        settings = context.scene.facesynth
        layout = self.layout
        layout.prop(settings, "head")
        _op(layout, "facesynth.add_generic_head", icon="USER")
        row = layout.row(align=True)
        row.operator("facesynth.import_landmarks", icon="IMPORT")
        row.operator("facesynth.export_landmarks", icon="EXPORT")
        head = settings.head
        if head is not None:
            layout.label(text=strings.HEAD_BINDINGS.format(n=len(settings.bindings), v=len(head.data.vertices)))
            if len(head.modifiers):
                layout.label(text=strings.HEAD_MODIFIERS, icon="MODIFIER")
            if head.type == "MESH" and head.data.uv_layers.active is None:
                layout.label(text=strings.HEAD_NO_UVS, icon="ERROR")
                layout.operator("facesynth.cylindrical_uvs", icon="UV")


class FACESYNTH_PT_features(_Panel, bpy.types.Panel):
    bl_idname = "FACESYNTH_PT_features"
    bl_label = strings.PANEL_FEATURES

    def draw(self, context):
        settings = context.scene.facesynth
        layout = self.layout
        layout.operator("facesynth.place_points", icon="RESTRICT_SELECT_OFF")
        layout.template_list("FACESYNTH_UL_features", "", settings, "features", settings, "active_feature", rows=5)
        row = layout.row(align=True)
        row.operator("facesynth.load_features", icon="PRESET")
        row.operator("facesynth.load_features", text="", icon="FILEBROWSER").browse = True
        if 0 <= settings.active_feature < len(settings.features):
            self._draw_active(context, layout.box(), settings.features[settings.active_feature])
        unplaced = point_service.unplaced_features(settings)
        if unplaced:
            layout.label(text=strings.FEATURES_UNPLACED.format(n=len(unplaced)), icon="INFO")
        if 0 <= settings.active_photo < len(settings.photos):
            photo = settings.photos[settings.active_photo]
            layout.label(text=placement.unplaced_line(point_service.unplaced_features(settings, photo),
                                                      len(settings.features), photo.name, shown=0))
        row = layout.row(align=True)
        row.operator("facesynth.import_points", icon="IMPORT")
        row.operator("facesynth.export_points", icon="EXPORT")
        layout.operator("facesynth.import_detector_points", icon="IMPORT")  # .pts, dlib XML, MediaPipe
        layout.operator("facesynth.detect_features", icon="VIEWZOOM")      # needs the detector extension

    @staticmethod
    def _draw_active(context, box, feature):
        """The active feature: its name and side, and where to click it (wrapped to the panel)."""
        col = box.column(align=True)
        col.label(text=feature.name, icon="RESTRICT_SELECT_OFF")
        if feature.side:
            col.label(text=strings.FEATURES_ACTIVE_SIDE.format(side=strings.SIDE_NAMES.get(feature.side, feature.side)))
        if not feature.description:
            col.label(text=strings.FEATURES_ACTIVE_NONE)
            return
        width = context.region.width if context.region is not None else 300
        for line in textwrap.wrap(feature.description, max(20, int(width / 7))):
            col.label(text=line)


class FACESYNTH_PT_fit(_Panel, bpy.types.Panel):
    bl_idname = "FACESYNTH_PT_fit"
    bl_label = strings.PANEL_FIT

    def draw(self, context):
        settings = context.scene.facesynth
        layout = self.layout
        col = layout.column()
        col.prop(settings, "refine")
        col.prop(settings, "deform")
        sub = col.row()
        sub.enabled = settings.deform
        sub.prop(settings, "deform_target", expand=True)
        layout.operator("facesynth.fit", icon="CON_CAMERASOLVER")
        if settings.fitted:
            box = layout.box()
            row = box.row()
            row.alert = not settings.fit_converged
            row.label(text=strings.FIT_SUMMARY.format(
                rms=settings.fit_rms_px, it=settings.fit_iterations,
                state=strings.CONVERGED if settings.fit_converged else strings.NOT_CONVERGED))
            for photo in settings.photos:
                row = box.row()
                row.alert = photo.rms_px > WORST_PX
                row.label(text=strings.FIT_PHOTO_LINE.format(
                    name=photo.name, rms=photo.rms_px, worst=photo.worst_feature, px=photo.worst_px))
            worst = sorted((f for f in settings.features if f.rms_px >= 0), key=lambda f: -f.rms_px)[:5]
            if worst:
                box.label(text=strings.FIT_WORST_FEATURES)
                for f in worst:
                    row = box.row()
                    row.alert = f.rms_px > WORST_PX
                    row.label(text=f"{f.name}: {f.rms_px:.2f}px ({f.photos})" + (" *" if f.single_view else ""))


class FACESYNTH_PT_bake(_Panel, bpy.types.Panel):
    bl_idname = "FACESYNTH_PT_bake"
    bl_label = strings.PANEL_BAKE

    def draw(self, context):
        settings = context.scene.facesynth
        layout = self.layout
        layout.prop(settings, "bake_resolution")
        layout.prop(settings, "bake_pack")
        layout.prop(settings, "view_dependent")
        layout.operator("facesynth.bake_texture", icon="TEXTURE")
        if settings.texture is not None:
            layout.label(text=settings.texture.name, icon="IMAGE_DATA")


CLASSES = [FACESYNTH_UL_photos, FACESYNTH_UL_features, FACESYNTH_PT_photos, FACESYNTH_PT_head,
           FACESYNTH_PT_features, FACESYNTH_PT_fit, FACESYNTH_PT_bake]
