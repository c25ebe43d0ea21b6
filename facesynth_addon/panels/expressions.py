"""View3D > Sidebar > FaceSynth > Photo Sets and Expressions: the active head's sessions (switch,
capture, split left / right) and the palette of its expressions. What each shows comes from
``content.py`` (plain data, tested headless); ``draw()`` only lays it out."""
import bpy

from .. import strings
from . import content
from .layout import draw


class FACESYNTH_UL_photo_sets(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0, flt_flag=0):
        draw(layout, content.photo_set_item(item))


class FACESYNTH_PT_photo_sets(bpy.types.Panel):
    bl_idname = "FACESYNTH_PT_photo_sets"
    bl_label = strings.PANEL_SETS
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = strings.CATEGORY

    def draw(self, context):
        draw(self.layout, content.photo_sets_panel(context.scene))


class FACESYNTH_PT_expressions(bpy.types.Panel):
    bl_idname = "FACESYNTH_PT_expressions"
    bl_label = strings.PANEL_EXPRESSIONS
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = strings.CATEGORY
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        draw(self.layout, content.expressions_panel(context.scene))


CLASSES = [FACESYNTH_UL_photo_sets, FACESYNTH_PT_photo_sets, FACESYNTH_PT_expressions]
