"""``facesynth.system_info``: say which core, numpy and scipy the add-on runs on."""
import bpy

from .. import strings


class FACESYNTH_OT_system_info(bpy.types.Operator):
    bl_idname = "facesynth.system_info"
    bl_label = strings.SYSTEM_INFO_LABEL
    bl_description = strings.SYSTEM_INFO_TIP
    bl_options = {"REGISTER"}

    def execute(self, context):
        import numpy
        import scipy

        from ... import core

        self.report({"INFO"}, strings.SYSTEM_INFO_REPORT.format(
            core=core.__version__, numpy=numpy.__version__, scipy=scipy.__version__,
            scipy_path=scipy.__file__))
        return {"FINISHED"}


CLASSES = [FACESYNTH_OT_system_info]
