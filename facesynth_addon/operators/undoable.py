"""What FaceSynth's small undoable operators share (animation.py, tool.py, masks.py): one undo step and a
redo panel (``bl_options`` REGISTER and UNDO), and the two ways an ``execute`` ends with a line for
the artist: ``done`` (the report, FINISHED: Blender pushes the step) or ``fail`` (the report,
CANCELLED: nothing changed, no step).
"""


class Undoable:
    """Mixin before ``bpy.types.Operator``: ``class FACESYNTH_OT_x(Undoable, bpy.types.Operator)``."""

    bl_options = {"REGISTER", "UNDO"}

    def done(self, message, level="INFO"):
        """Report ``message`` and finish (one undo step)."""
        self.report({level}, str(message))
        return {"FINISHED"}

    def fail(self, message, level="ERROR"):
        """Report ``message`` (an exception: its text) and cancel (no undo step)."""
        self.report({level}, str(message))
        return {"CANCELLED"}
