"""The sidebar tab View3D > Sidebar > FaceSynth, its panels in workflow order."""
import bpy

from .. import strings
from . import content
from .layout import draw


class FACESYNTH_PT_main(bpy.types.Panel):
    bl_idname = "FACESYNTH_PT_main"
    bl_label = strings.PANEL_MAIN
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = strings.CATEGORY
    # last in the tab, after the workflow panels (it is registered first, which alone would put it
    # first; Blender orders a region's panels by bl_order, then by registration)
    bl_order = 100

    def draw(self, context):
        draw(self.layout, content.main_panel(context.scene))


CLASSES = [FACESYNTH_PT_main]
