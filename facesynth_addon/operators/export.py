"""Export the head with its expressions: ``facesynth.export_gltf`` and ``facesynth.export_fbx``
(``services.export``: Blender's own exporters, morph targets, expression textures beside the
file, optional ARKit names). The scene is left as it was."""
import bpy
from bpy.props import EnumProperty, StringProperty
from bpy_extras.io_utils import ExportHelper

from .. import strings
from . import polls
from ..services import export


def _arkit():
    return EnumProperty(name=strings.PROP_ARKIT, description=strings.PROP_ARKIT_TIP, default="NONE",
                        items=[("NONE", strings.ARKIT_NONE, strings.ARKIT_NONE_TIP),
                               ("camel", strings.ARKIT_CAMEL, strings.ARKIT_CAMEL_TIP),
                               ("suffix", strings.ARKIT_SUFFIX, strings.ARKIT_SUFFIX_TIP)])


class _ExportHead(ExportHelper):
    bl_options = {"REGISTER"}
    FORMAT = None

    arkit: _arkit()

    @classmethod
    def poll(cls, context):
        return polls.active_shape_keys(cls, context)

    def execute(self, context):
        obj = context.active_object
        try:
            result = export.export_head(context, obj, self.filepath, self.FORMAT,
                                        arkit_style=None if self.arkit == "NONE" else self.arkit)
        except export.ExportError as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        self.report({"INFO"}, strings.EXPORTED.format(name=obj.name, n=len(result["targets"]), path=result["file"]))
        if result["textures"]:
            self.report({"INFO"}, strings.EXPORTED_TEXTURES.format(n=len(result["textures"]),
                                                                   manifest=result["manifest"]))
        if result["missing"]:
            self.report({"WARNING"}, strings.EXPORT_TEXTURE_MISSING.format(names=", ".join(result["missing"])))
        if result["kept_names"]:
            self.report({"INFO"}, strings.EXPORT_KEPT_NAMES.format(names=", ".join(result["kept_names"])))
        return {"FINISHED"}


class FACESYNTH_OT_export_gltf(_ExportHead, bpy.types.Operator):
    bl_idname = "facesynth.export_gltf"
    bl_label = strings.EXPORT_GLTF_LABEL
    bl_description = strings.EXPORT_GLTF_TIP
    FORMAT = "GLTF"
    filename_ext = ".glb"

    filter_glob: StringProperty(default="*.glb;*.gltf", options={"HIDDEN"})


class FACESYNTH_OT_export_fbx(_ExportHead, bpy.types.Operator):
    bl_idname = "facesynth.export_fbx"
    bl_label = strings.EXPORT_FBX_LABEL
    bl_description = strings.EXPORT_FBX_TIP
    FORMAT = "FBX"
    filename_ext = ".fbx"

    filter_glob: StringProperty(default="*.fbx", options={"HIDDEN"})


CLASSES = [FACESYNTH_OT_export_gltf, FACESYNTH_OT_export_fbx]
