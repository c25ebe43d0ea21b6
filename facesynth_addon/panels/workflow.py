"""The workflow panels of the sidebar tab, in workflow order: Photos, Generic Head, Features,
Fit, Bake. What each shows comes from ``content.py`` (plain data, tested headless); ``draw()``
only lays it out. The operators' poll() greys out what cannot run yet and says why in the
tooltip."""
import bpy

from .. import strings
from . import content
from .layout import draw


class _Panel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = strings.CATEGORY


class FACESYNTH_UL_photos(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0, flt_flag=0):
        draw(layout, content.photo_item(item))


class FACESYNTH_UL_features(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0, flt_flag=0):
        draw(layout, content.feature_item(content._workspace(context.scene), item))


class FACESYNTH_PT_photos(_Panel, bpy.types.Panel):
    bl_idname = "FACESYNTH_PT_photos"
    bl_label = strings.PANEL_PHOTOS

    def draw(self, context):
        draw(self.layout, content.photos_panel(context.scene))


class FACESYNTH_PT_head(_Panel, bpy.types.Panel):
    bl_idname = "FACESYNTH_PT_head"
    bl_label = strings.PANEL_HEAD

    def draw(self, context):
        draw(self.layout, content.head_panel(context.scene))


class FACESYNTH_PT_features(_Panel, bpy.types.Panel):
    bl_idname = "FACESYNTH_PT_features"
    bl_label = strings.PANEL_FEATURES

    def draw(self, context):
        width = context.region.width if context.region is not None else 300
        draw(self.layout, content.features_panel(context.scene, width))


class FACESYNTH_PT_fit(_Panel, bpy.types.Panel):
    bl_idname = "FACESYNTH_PT_fit"
    bl_label = strings.PANEL_FIT

    def draw(self, context):
        draw(self.layout, content.fit_panel(context.scene))


class FACESYNTH_PT_bake(_Panel, bpy.types.Panel):
    bl_idname = "FACESYNTH_PT_bake"
    bl_label = strings.PANEL_BAKE

    def draw(self, context):
        draw(self.layout, content.bake_panel(context.scene))


CLASSES = [FACESYNTH_UL_photos, FACESYNTH_UL_features, FACESYNTH_PT_photos, FACESYNTH_PT_head,
           FACESYNTH_PT_features, FACESYNTH_PT_fit, FACESYNTH_PT_bake]
