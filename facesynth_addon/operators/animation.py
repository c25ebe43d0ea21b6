"""Animate expressions and the head: ``facesynth.key_expression``, ``facesynth.key_transition``,
``facesynth.key_mix``, ``facesynth.key_pose`` and ``facesynth.share_expression_action``.

They act on the active object (any mesh with shape keys; the head) through
``services.animation``; the keys are ordinary F-curve keyframes, undoable and saved with the
.blend.
"""
import bpy
from bpy.props import EnumProperty, FloatProperty, StringProperty

from .. import strings
from . import polls
from ..services import animation
from .undoable import Undoable


def _expression_search(self, context, edit_text):
    return [name for name in animation.expression_names(context.active_object)
            if edit_text.lower() in name.lower()]


def _interpolation():
    return EnumProperty(name=strings.PROP_INTERPOLATION, description=strings.PROP_INTERPOLATION_TIP,
                        items=[(k, k.replace("_", " ").title(), "") for k in animation.INTERPOLATIONS],
                        default="BEZIER")


def _easing():
    return EnumProperty(name=strings.PROP_EASING, description=strings.PROP_EASING_TIP,
                        items=[(k, k.replace("_", " ").title(), "") for k in animation.EASINGS], default="AUTO")


class _AnimationOperator(Undoable):
    """An operator over ``services.animation``: its AnimationError is the operator's error."""

    def keyed(self, key, message):
        """Run ``key()``; an AnimationError is reported and cancels, else ``message(result)``
        (one line, or several (level, line) pairs) is reported and the operator finishes."""
        try:
            result = key()
        except animation.AnimationError as error:
            return self.fail(error)
        lines = message(result)
        if isinstance(lines, str):
            return self.done(lines)
        for level, line in lines:
            self.report({level}, line)
        return {"FINISHED"}


class FACESYNTH_OT_key_expression(_AnimationOperator, bpy.types.Operator):
    bl_idname = "facesynth.key_expression"
    bl_label = strings.KEY_EXPRESSION_LABEL
    bl_description = strings.KEY_EXPRESSION_TIP

    expression: StringProperty(name=strings.PROP_EXPRESSION, description=strings.PROP_EXPRESSION_TIP,
                               search=_expression_search)
    frame_start: FloatProperty(name=strings.PROP_FRAME_START, default=1.0)
    frame_end: FloatProperty(name=strings.PROP_FRAME_END, default=25.0)
    frame_peak: FloatProperty(name=strings.PROP_FRAME_PEAK, description=strings.PROP_FRAME_PEAK_TIP, default=-1.0)
    peak: FloatProperty(name=strings.PROP_PEAK, description=strings.PROP_PEAK_TIP, default=1.0,
                        soft_min=0.0, soft_max=1.0)
    interpolation: _interpolation()
    easing: _easing()

    @classmethod
    def poll(cls, context):
        return polls.active_shape_keys(cls, context)

    def execute(self, context):
        obj = context.active_object
        peak_frame = None if self.frame_peak < 0 else self.frame_peak
        return self.keyed(lambda: animation.key_expression(obj, self.expression, self.frame_start, self.frame_end,
                                                           self.peak, peak_frame, self.interpolation, self.easing),
                          lambda _: strings.KEYED_EXPRESSION.format(name=self.expression, start=self.frame_start,
                                                                    end=self.frame_end))


class FACESYNTH_OT_key_transition(_AnimationOperator, bpy.types.Operator):
    bl_idname = "facesynth.key_transition"
    bl_label = strings.KEY_TRANSITION_LABEL
    bl_description = strings.KEY_TRANSITION_TIP

    expression_from: StringProperty(name=strings.PROP_EXPRESSION_FROM, description=strings.PROP_EXPRESSION_FROM_TIP,
                                    search=_expression_search)
    expression_to: StringProperty(name=strings.PROP_EXPRESSION_TO, description=strings.PROP_EXPRESSION_TO_TIP,
                                  search=_expression_search)
    frame_start: FloatProperty(name=strings.PROP_FRAME_START, default=1.0)
    frame_end: FloatProperty(name=strings.PROP_FRAME_END, default=25.0)
    interpolation: _interpolation()
    easing: _easing()

    @classmethod
    def poll(cls, context):
        return polls.active_shape_keys(cls, context)

    def execute(self, context):
        return self.keyed(lambda: animation.key_transition(context.active_object, self.expression_from,
                                                           self.expression_to, self.frame_start, self.frame_end,
                                                           self.interpolation, self.easing),
                          lambda _: strings.KEYED_TRANSITION.format(a=self.expression_from, b=self.expression_to,
                                                                    start=self.frame_start, end=self.frame_end))


class FACESYNTH_OT_key_mix(_AnimationOperator, bpy.types.Operator):
    bl_idname = "facesynth.key_mix"
    bl_label = strings.KEY_MIX_LABEL
    bl_description = strings.KEY_MIX_TIP

    interpolation: _interpolation()
    easing: _easing()

    @classmethod
    def poll(cls, context):
        return polls.active_shape_keys(cls, context)

    def execute(self, context):
        frame = context.scene.frame_current
        return self.keyed(lambda: animation.key_mix(context.active_object, frame, self.interpolation, self.easing),
                          lambda names: strings.KEYED_MIX.format(n=len(names), frame=frame))


class FACESYNTH_OT_key_pose(_AnimationOperator, bpy.types.Operator):
    bl_idname = "facesynth.key_pose"
    bl_label = strings.KEY_POSE_LABEL
    bl_description = strings.KEY_POSE_TIP

    interpolation: _interpolation()
    easing: _easing()

    @classmethod
    def poll(cls, context):
        return polls.active_mesh(cls, context)

    def execute(self, context):
        obj, frame = context.active_object, context.scene.frame_current
        return self.keyed(lambda: animation.key_pose(obj, frame, self.interpolation, self.easing),
                          lambda _: strings.KEYED_POSE.format(name=obj.name, frame=frame))


class FACESYNTH_OT_share_expression_action(_AnimationOperator, bpy.types.Operator):
    bl_idname = "facesynth.share_expression_action"
    bl_label = strings.SHARE_ACTION_LABEL
    bl_description = strings.SHARE_ACTION_TIP

    @classmethod
    def poll(cls, context):
        return polls.active_shape_keys(cls, context)

    def execute(self, context):
        source = context.active_object
        targets = [o for o in context.selected_objects if o != source and o.type == "MESH"]
        if not targets:
            return self.fail(strings.SHARE_NEEDS_TARGETS)

        def shared(missing):
            action = source.data.shape_keys.animation_data.action
            return [("INFO", strings.SHARED_ACTION.format(action=action.name, n=len(missing)))] + [
                ("WARNING", strings.SHARED_ACTION_MISSING.format(name=name, keys=", ".join(keys)))
                for name, keys in missing.items() if keys]

        return self.keyed(lambda: animation.share_action(source, targets), shared)


CLASSES = [
    FACESYNTH_OT_key_expression,
    FACESYNTH_OT_key_transition,
    FACESYNTH_OT_key_mix,
    FACESYNTH_OT_key_pose,
    FACESYNTH_OT_share_expression_action,
]
