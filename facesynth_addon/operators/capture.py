"""Photo sets and expressions: ``facesynth.add_photo_set``, ``facesynth.remove_photo_set``,
``facesynth.set_active_photo_set``, ``facesynth.capture_expression`` and
``facesynth.split_expression``.

A head has one neutral photo set and one set per expression (properties.py). The artist adds an
expression set (its name is the expression's: "smile"), makes it active (the other sets' planes and
cameras are hidden), imports its photos and places or imports its points as for the neutral, then
captures it: ``core.expression.capture_expression`` fits the session from the person's fitted
neutral (Pighin et al. 1998 section 5), the head's rigid motion between sessions factored out on
the features that did not move, and the result becomes the shape key named after the set
(``services.expressions``: the Basis is then the fitted neutral). ``split_expression`` makes
``<name>_L`` / ``<name>_R`` keys with a soft falloff across the face's midline (``core.regions``).
"""
import json
import re

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from .. import bridge, strings
from ..services import expressions as expression_service, head as head_service, points as point_service
from ..services import expression_regions, state as state_service
from ..services.jobs import JobOperator, UserError
from .fit import (core_camera, photo_points, set_points3d, view_fitted_photo, write_photo_results,
                  write_set_summary, _some)

#: Names a set cannot take: they are the head's own shape keys.
RESERVED = {"basis"} | {name.lower() for name in head_service.OWN_KEYS}


def _name_problem(head_state, name):
    if not name.strip():
        return strings.SET_NAME_EMPTY
    if name.strip().lower() in RESERVED or name.endswith(("_L", "_R")):
        return strings.SET_NAME_RESERVED.format(name=name)
    if head_state.photo_sets.get(name) is not None:
        return strings.SET_NAME_TAKEN.format(name=name)
    return None


class FACESYNTH_OT_add_photo_set(bpy.types.Operator):
    bl_idname = "facesynth.add_photo_set"
    bl_label = strings.ADD_SET_LABEL
    bl_description = strings.ADD_SET_TIP
    bl_options = {"REGISTER", "UNDO"}

    name: StringProperty(name=strings.PROP_SET_NAME, default="smile", description=strings.PROP_SET_NAME_TIP)
    kind: EnumProperty(name=strings.PROP_SET_KIND, items=[
        ("EXPRESSION", strings.SET_EXPRESSION, strings.SET_EXPRESSION_TIP),
        ("NEUTRAL", strings.SET_NEUTRAL, strings.SET_NEUTRAL_TIP)], default="EXPRESSION")
    same_cameras: BoolProperty(name=strings.PROP_SAME_CAMERAS, default=False,
                               description=strings.PROP_SAME_CAMERAS_TIP)

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        head_state = state_service.head_state(context)
        name = self.name.strip()
        problem = _name_problem(head_state, name)
        if problem is None and self.kind == "NEUTRAL" and state_service.neutral_set(head_state) is not None:
            problem = strings.SET_NEUTRAL_EXISTS
        if problem:
            self.report({"ERROR"}, problem)
            return {"CANCELLED"}
        photo_set = state_service.add_set(head_state, name, self.kind)
        photo_set.same_cameras = self.same_cameras
        state_service.set_collection(context.scene, head_state, photo_set)
        head_state.active_set = len(head_state.photo_sets) - 1
        self.report({"INFO"}, strings.ADD_SET_DONE.format(name=name))
        return {"FINISHED"}


class FACESYNTH_OT_remove_photo_set(bpy.types.Operator):
    """Remove a photo set with its planes and cameras; a captured expression's shape key stays."""

    bl_idname = "facesynth.remove_photo_set"
    bl_label = strings.REMOVE_SET_LABEL
    bl_description = strings.REMOVE_SET_TIP
    bl_options = {"REGISTER", "UNDO"}

    index: IntProperty(name=strings.PROP_SET_INDEX, default=-1, description=strings.PROP_SET_INDEX_TIP)

    @classmethod
    def poll(cls, context):
        if not len(state_service.head_state(context).photo_sets):
            cls.poll_message_set(strings.POLL_NO_SETS)
            return False
        return True

    def execute(self, context):
        head_state = state_service.head_state(context)
        index = head_state.active_set if self.index < 0 else self.index
        if not 0 <= index < len(head_state.photo_sets):
            self.report({"ERROR"}, strings.NO_SUCH_SET.format(index=index, n=len(head_state.photo_sets)))
            return {"CANCELLED"}
        name = head_state.photo_sets[index].name
        state_service.remove_set(head_state, index)
        self.report({"INFO"}, strings.REMOVE_SET_DONE.format(name=name))
        return {"FINISHED"}


class FACESYNTH_OT_set_active_photo_set(bpy.types.Operator):
    """Work on another photo set of the head: its planes and cameras show, the others' hide."""

    bl_idname = "facesynth.set_active_photo_set"
    bl_label = strings.SET_ACTIVE_SET_LABEL
    bl_description = strings.SET_ACTIVE_SET_TIP
    bl_options = {"REGISTER", "UNDO"}

    name: StringProperty(name=strings.PROP_SET_NAME, description=strings.PROP_SET_NAME_TIP)
    index: IntProperty(name=strings.PROP_SET_INDEX, default=-1, description=strings.PROP_SET_INDEX_TIP)

    def execute(self, context):
        head_state = state_service.head_state(context)
        index = head_state.photo_sets.find(self.name) if self.name else self.index
        if not 0 <= index < len(head_state.photo_sets):
            self.report({"ERROR"}, strings.NO_SUCH_SET_NAMED.format(
                name=self.name or index, names=", ".join(s.name for s in head_state.photo_sets) or "-"))
            return {"CANCELLED"}
        head_state.active_set = index  # its update hides the other sets
        state_service.show_active_set(head_state)
        photo_set = head_state.photo_sets[index]
        fitted = [i for i, p in enumerate(photo_set.photos) if p.fitted and p.camera is not None]
        if fitted:
            view_fitted_photo(context.scene, photo_set, fitted)
        return {"FINISHED"}


def _rigid_names(text):
    return [n for n in re.split(r"[\s,]+", text or "") if n]


class FACESYNTH_OT_capture_expression(JobOperator, bpy.types.Operator):
    bl_idname = "facesynth.capture_expression"
    bl_label = strings.CAPTURE_LABEL
    bl_description = strings.CAPTURE_TIP
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        photo_set = state_service.active_set(context)
        if context.mode.startswith("EDIT"):
            cls.poll_message_set(strings.POLL_EDIT_MODE)
            return False
        if photo_set is None or photo_set.kind != "EXPRESSION":
            cls.poll_message_set(strings.POLL_NOT_EXPRESSION)
            return False
        if not len(photo_set.photos):
            cls.poll_message_set(strings.POLL_NO_PHOTOS)
            return False
        return True

    def prepare(self, context):
        from ...core.formats import PointsFile

        head = state_service.active_head(context)
        if head is None:
            raise UserError(strings.CAPTURE_NO_HEAD)
        head_state = head.facesynth
        photo_set = state_service.set_of(head_state)
        if photo_set is None or photo_set.kind != "EXPRESSION":
            raise UserError(strings.POLL_NOT_EXPRESSION)
        neutral = state_service.neutral_set(head_state)
        neutral_cameras = [core_camera(p) for p in neutral.photos if p.fitted] if neutral is not None else []
        if neutral is None or not neutral.fitted or not neutral_cameras:
            raise UserError(strings.CAPTURE_NO_NEUTRAL.format(head=head.name, name=photo_set.name))
        target = head_state.fitted_object or head
        if target.name not in bpy.data.objects:
            target = head
        if len(target.data.vertices) != len(head.data.vertices):
            raise UserError(strings.CAPTURE_OTHER_MESH.format(
                object=target.name, n=len(target.data.vertices), head=head.name, m=len(head.data.vertices)))
        bound = point_service.bindings(state_service.Workspace(head_state))
        photos, indices = photo_points(photo_set, bound, self.report)
        if not photos:
            placed = sorted(point_service.placed_names(photo_set))
            raise UserError(strings.CAPTURE_NO_POINTS.format(name=photo_set.name, head=head.name,
                                                             names=_some(placed) or "-"))
        neutral_points3d = set_points3d(neutral)
        if not neutral_points3d:
            neutral_points3d = {f.name: np.array(f.empty.location, dtype=np.float64)
                                for f in head_state.features if f.empty is not None}
        rigid = _rigid_names(photo_set.rigid_override) or None  # the core checks them (known, enough)
        neutral_report = json.loads(neutral.fit_report or "{}")
        single_view = sorted(n for n, f in (neutral_report.get("features") or {}).items() if f.get("single_view"))
        triangles, _ = head_service.triangles(target.data)
        initial = [f.name for f in head_state.features if f.initial and f.name in bound] or None
        return {"head": head.name, "target": target.name, "set": head_state.active_set, "name": photo_set.name,
                "points": PointsFile(photos, initial), "indices": indices, "neutral_cameras": neutral_cameras,
                "neutral_points3d": neutral_points3d, "neutral_vertices": head_service.fitted_vertices(target),
                "triangles": triangles, "landmarks": dict(bound),   # (as the command line's landmarks.json)
                "same_cameras": bool(photo_set.same_cameras), "rigid": rigid, "single_view": single_view,
                "sources": {"source": f"{photo_set.name} (points of {head.name})", "mesh_source": target.name,
                            "neutral_source": f"{head.name} neutral fit",
                            "landmarks_source": f"{head.name} bindings"}}

    def compute(self, job, progress):
        from ...core import head_parts

        # the default head's eyeballs stay where the neutral fit put them (they move with the skull)
        return bridge.capture_expression(
            job["points"], job["neutral_cameras"], job["neutral_points3d"], job["neutral_vertices"],
            job["triangles"], job["landmarks"], name=job["name"], same_cameras=job["same_cameras"],
            rigid_features=job["rigid"], progress=progress, neutral_single_view=job["single_view"],
            rigid_parts=head_parts.parts_if_default_head(job["neutral_vertices"]), **job["sources"])

    def apply(self, context, job, result):
        scene = context.scene
        head = bpy.data.objects[job["head"]]
        target = bpy.data.objects[job["target"]]
        head_state = head.facesynth
        photo_set = head_state.photo_sets[job["set"]]
        report = dict(getattr(result, "report", None) or {})
        write_photo_results(scene, head_state, photo_set, job["indices"], result.cameras, result.points3d,
                            report.get("photos") or [], head)
        write_set_summary(photo_set, result.converged, report.get("iterations", 0), report, result.points3d)
        photo_set.rigid_features = ", ".join(result.rigid_features or ())
        motion = result.head_motion or {}
        if motion.get("R") is not None:
            photo_set.head_motion_R = tuple(float(v) for v in np.asarray(motion["R"]).reshape(-1))
        if motion.get("t") is not None:
            photo_set.head_motion_t = tuple(float(v) for v in np.asarray(motion["t"]).reshape(-1))
        photo_set.head_motion_deg = float(motion.get("angle_deg") or 0.0)
        expression_service.set_expression_key(target, photo_set.name, np.asarray(result.vertices))
        resplit = expression_regions.resplit(context, target, photo_set.name)
        photo_set.captured = True
        view_fitted_photo(scene, photo_set, job["indices"])
        message = strings.CAPTURE_DONE.format(
            name=photo_set.name, object=target.name, n=len(result.rigid_features or ()),
            rigid=_some(result.rigid_features or ()), rms=photo_set.fit_rms_px,
            motion=strings.CAPTURE_HEAD_TURNED.format(angle=photo_set.head_motion_deg) if report.get("same_cameras") else "")
        if resplit:
            message += strings.CAPTURE_RESPLIT.format(keys=", ".join(resplit))
        self.report({"INFO"} if result.converged else {"WARNING"},
                    message if result.converged else strings.CAPTURE_NOT_CONVERGED + " " + message)
        return {"FINISHED"}


def midline(obj, head_state, width_fraction):
    """(point, normal toward the person's left, falloff width) in ``obj``'s local space: the plane
    bisecting the bound left/right feature pairs on the Basis (else local x = 0, normal +x), and
    ``width_fraction`` of the face's width across it (the pairs' spread, else the mesh's)."""
    basis = head_service.fitted_vertices(obj) if not expression_service.has_expressions(obj) else \
        bridge.shape_key_coordinates(obj.data.shape_keys.reference_key)
    bound = {b.name: b.vertex for b in head_state.bindings if b.vertex < len(basis)}
    sides = {f.name: f.side for f in head_state.features if f.name in bound}
    pairs = bridge.feature_pairs(sides)
    if pairs:
        left = basis[[bound[a] for a, _ in pairs]]
        right = basis[[bound[b] for _, b in pairs]]
        point, normal = bridge.midline_plane(left, right)
        spread = float(np.ptp(np.concatenate([left, right]) @ normal))
    else:
        point, normal = np.zeros(3), np.array([1.0, 0.0, 0.0])
        spread = float(np.ptp(basis[:, 0]))
    return point, normal, max(width_fraction * spread, 1e-9), bool(pairs)


class FACESYNTH_OT_split_expression(bpy.types.Operator):
    bl_idname = "facesynth.split_expression"
    bl_label = strings.SPLIT_LABEL
    bl_description = strings.SPLIT_TIP
    bl_options = {"REGISTER", "UNDO"}

    name: StringProperty(name=strings.PROP_SET_NAME, description=strings.SPLIT_NAME_TIP)
    falloff: FloatProperty(name=strings.PROP_SPLIT_FALLOFF, default=0.0, min=0.0, max=2.0,
                           description=strings.SPLIT_FALLOFF_TIP)

    @classmethod
    def poll(cls, context):
        head = state_service.active_head(context)
        target = (head.facesynth.fitted_object or head) if head is not None else None
        if target is None or not expression_service.has_expressions(target):
            cls.poll_message_set(strings.POLL_NO_EXPRESSIONS)
            return False
        return True

    def execute(self, context):
        head = state_service.active_head(context)
        if head is None:
            self.report({"ERROR"}, strings.CAPTURE_NO_HEAD)
            return {"CANCELLED"}
        head_state = head.facesynth
        photo_set = state_service.set_of(head_state)
        name = self.name or (photo_set.name if photo_set is not None else "")
        target = head_state.fitted_object or head
        keys = target.data.shape_keys
        if not name or keys is None or name not in keys.key_blocks or not expression_service.has_expressions(target):
            self.report({"ERROR"}, strings.SPLIT_NOT_CAPTURED.format(name=name or "-", object=target.name))
            return {"CANCELLED"}
        fraction = self.falloff or context.scene.facesynth.split_falloff
        point, normal, width, from_pairs = midline(target, head_state, fraction)
        weights = bridge.split_weights(bridge.shape_key_coordinates(keys.reference_key), point, normal, width)
        made = expression_service.split_key(target, name, weights)
        left = np.asarray(weights, dtype=np.float64)
        expression_regions.record_split(target, name, {made[0].name: left, made[1].name: 1.0 - left})
        self.report({"INFO"}, strings.SPLIT_DONE.format(
            left=made[0].name, right=made[1].name, width=width,
            plane=strings.SPLIT_FROM_PAIRS if from_pairs else strings.SPLIT_FROM_X))
        return {"FINISHED"}


CLASSES = [FACESYNTH_OT_add_photo_set, FACESYNTH_OT_remove_photo_set, FACESYNTH_OT_set_active_photo_set,
           FACESYNTH_OT_capture_expression, FACESYNTH_OT_split_expression]
