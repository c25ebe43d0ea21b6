"""View3D > Sidebar > FaceSynth > Eigenfaces: train from a gallery folder, recognise an image.
What it shows comes from ``content.eigenfaces_panel``; ``draw()`` only lays it out."""
import bpy

from .. import strings
from . import content
from .layout import draw


class FACESYNTH_PT_eigenfaces(bpy.types.Panel):
    bl_idname = "FACESYNTH_PT_eigenfaces"
    bl_label = strings.EIGENFACES_PANEL
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = strings.CATEGORY
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        draw(self.layout, content.eigenfaces_panel(context.scene))


CLASSES = [FACESYNTH_PT_eigenfaces]
