"""View3D > Sidebar > FaceSynth > Photo Sets: the active head's sessions (neutral, expressions),
switching between them, capturing an expression and splitting it left / right."""
import bpy

from .. import strings
from ..services import state as state_service


class FACESYNTH_UL_photo_sets(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0, flt_flag=0):
        row = layout.row(align=True)
        row.label(text=item.name, icon="USER" if item.kind == "NEUTRAL" else "SHAPEKEY_DATA")
        row.label(text=f"{len(item.photos)}")
        if item.fitted:
            sub = row.row()
            sub.alert = not item.fit_converged
            sub.label(text=f"{item.fit_rms_px:.2f}px")


class FACESYNTH_PT_photo_sets(bpy.types.Panel):
    bl_idname = "FACESYNTH_PT_photo_sets"
    bl_label = strings.PANEL_SETS
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = strings.CATEGORY

    def draw(self, context):
        layout = self.layout
        head_state = state_service.head_state(context)
        row = layout.row()
        row.template_list("FACESYNTH_UL_photo_sets", "", head_state, "photo_sets", head_state, "active_set", rows=3)
        col = row.column(align=True)
        col.operator("facesynth.add_photo_set", text="", icon="ADD")
        col.operator("facesynth.remove_photo_set", text="", icon="REMOVE")
        if len(head_state.photo_sets) > 1:  # one button per set: switch (the others' planes hide)
            row = layout.row(align=True)
            for photo_set in head_state.photo_sets:
                row.operator("facesynth.set_active_photo_set", text=photo_set.name).name = photo_set.name
        photo_set = state_service.set_of(head_state)
        if photo_set is None or photo_set.kind != "EXPRESSION":
            return
        col = layout.column()
        col.prop(photo_set, "same_cameras")
        col.prop(photo_set, "rigid_override")
        col.operator("facesynth.capture_expression", icon="SHAPEKEY_DATA")
        if photo_set.captured:
            col.label(text=strings.CAPTURE_DONE.format(
                name=photo_set.name, object="", n=len([n for n in photo_set.rigid_features.split(",") if n.strip()]),
                rigid=photo_set.rigid_features, angle=photo_set.head_motion_deg, rms=photo_set.fit_rms_px))
            row = col.row(align=True)
            row.prop(context.scene.facesynth, "split_falloff")
            row.operator("facesynth.split_expression", icon="MOD_MIRROR").name = photo_set.name


CLASSES = [FACESYNTH_UL_photo_sets, FACESYNTH_PT_photo_sets]
