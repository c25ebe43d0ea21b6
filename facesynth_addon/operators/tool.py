"""The placement tool of the 3D View's toolbar (issue 14): ``WorkSpaceTool``s whose keymaps run
small operators, one undo step each.

"FaceSynth Place" (``facesynth.place_tool``): click on a photo places the active feature
(``place_point``; the next feature not yet placed and visible in that photo becomes active,
``services.visibility``; a left/right feature on a frontal photo proposes its partner), click
near a point selects it (``select_point``, tried first: it passes the click on when no point is
near), drag moves it (``move_point``: once fitted, the fit follows warm from the last fit,
``services.live``, on a 30 Hz timer that coalesces the pointer's moves; on release it refits the
last position), Ctrl+click or X removes (``remove_point``), A accepts the proposal under
the pointer (``accept_proposal``); its cursor is the zoom loupe on the photo under the pointer
(``overlays.tool.draw_cursor``). "FaceSynth Bind" (``facesynth.bind_tool``): click binds the
active feature to the head vertex under the pointer (``bind_vertex``) - binding is its own
tool, never a side effect of a click meant for a photo (the head's BVH tree is kept between
clicks, ``services.head_pick``).

The keymaps bind only these keys (without Alt, so "Emulate 3 Button Mouse" still orbits);
navigation, undo, save and search stay Blender's. Every operator's poll wants the pointer in
a 3D View's WINDOW region, so clicks over the sidebar or the header are never taken. The pointer
is an operator property (``mouse``, region pixels) set from the event in ``invoke``, so scripts
and tests run the same path with explicit coordinates.
"""
import bpy
from bpy.props import BoolProperty, FloatVectorProperty, IntProperty, StringProperty

from .. import strings
from ..services import cameras as camera_service, live, placement, points as point_service
from ..services import head_pick, proposals, state as state_service
from .undoable import Undoable

#: What the overlay draws while a point is dragged: {"photo", "name", "mouse"} or empty.
DRAG = {}
#: How often a drag refits (seconds): moves in between are coalesced.
LIVE_INTERVAL_S = 1.0 / 30.0


def in_view_region(context):
    area, region = context.area, context.region
    return (area is not None and area.type == "VIEW_3D" and region is not None and region.type == "WINDOW"
            and context.region_data is not None)


def _event_mouse(event):
    return (float(event.mouse_region_x), float(event.mouse_region_y))


def _ray(context, mouse):
    return placement.region_ray(context.region, context.region_data, mouse)


def _head(context):
    return state_service.active_head(context)


def advance(context, photo):
    """Make the next feature not yet placed and visible in ``photo`` the active one; returns its
    name or None (all placed)."""
    from ..services.visibility import next_visible

    work = state_service.workspace(context)
    order = [f.name for f in work.features]
    if not order:
        return None
    placed = {p.name for p in photo.points if p.source in point_service.FIT_SOURCES}
    visible = proposals.visible_features(work, _head(context), work.photo_set, photo)
    k = next_visible(order, min(work.active_feature, len(order) - 1), placed, visible)
    if k is None:
        return None
    work.active_feature = k
    return order[k]


class _ViewOperator:
    """Runs with the pointer over a 3D View's main region; ``mouse`` from the event."""

    mouse: FloatVectorProperty(name=strings.PROP_MOUSE, size=2, description=strings.PROP_MOUSE_TIP,
                               options={"SKIP_SAVE"})

    @classmethod
    def poll(cls, context):
        if not in_view_region(context):
            cls.poll_message_set(strings.POLL_NEEDS_VIEW_REGION)
            return False
        if not len(state_service.workspace(context).photos):
            cls.poll_message_set(strings.POLL_NO_PHOTOS)
            return False
        return True

    def invoke(self, context, event):
        self.mouse = _event_mouse(event)
        result = self.execute(context)
        return {"PASS_THROUGH"} if result == {"CANCELLED"} else result


class FACESYNTH_OT_place_point(_ViewOperator, Undoable, bpy.types.Operator):
    bl_idname = "facesynth.place_point"
    bl_label = strings.PLACE_POINT_LABEL
    bl_description = strings.PLACE_POINT_TIP

    def execute(self, context):
        work = state_service.workspace(context)
        if not len(work.features):
            return self.fail(strings.POLL_NO_FEATURES)
        hit = placement.photo_under(work, *_ray(context, self.mouse))
        if hit is None:
            return {"CANCELLED"}
        index, pixel = hit
        photo = work.photos[index]
        name = active_name(work)
        point_service.set_point(photo, name, pixel)
        work.active_photo = index
        proposals.propose_mirrored(work, work.photo_set, photo, name)
        following = advance(context, photo)
        return self.done(strings.TOOL_PLACED.format(name=name, photo=photo.name, next=following or "-"))


class FACESYNTH_OT_select_point(_ViewOperator, Undoable, bpy.types.Operator):
    bl_idname = "facesynth.select_point"
    bl_label = strings.SELECT_POINT_LABEL
    bl_description = strings.SELECT_POINT_TIP

    def execute(self, context):
        work = state_service.workspace(context)
        hit = placement.point_under(work, *_ray(context, self.mouse))
        if hit is None:
            return {"CANCELLED"}  # the tool's next click item (place_point) gets the click
        index, name = hit
        work.active_photo = index
        feature_index = work.features.find(name)
        if feature_index >= 0:
            work.active_feature = feature_index
        return {"FINISHED"}


class FACESYNTH_OT_remove_point(_ViewOperator, Undoable, bpy.types.Operator):
    bl_idname = "facesynth.remove_point"
    bl_label = strings.REMOVE_POINT_LABEL
    bl_description = strings.REMOVE_POINT_TIP

    def execute(self, context):
        removed = placement.remove_by_ray(state_service.workspace(context), *_ray(context, self.mouse))
        return {"FINISHED"} if removed is not None else {"CANCELLED"}


class FACESYNTH_OT_move_point(_ViewOperator, Undoable, bpy.types.Operator):
    """Drag a point; ``execute`` runs a whole drag from ``mouse`` to ``end`` in ``steps`` steps."""

    bl_idname = "facesynth.move_point"
    bl_label = strings.MOVE_POINT_LABEL
    bl_description = strings.MOVE_POINT_TIP

    end: FloatVectorProperty(name=strings.PROP_MOUSE_END, size=2, description=strings.PROP_MOUSE_END_TIP,
                             options={"SKIP_SAVE"})
    steps: IntProperty(name=strings.PROP_STEPS, default=0, min=0, max=1000, description=strings.PROP_STEPS_TIP,
                       options={"SKIP_SAVE"})
    live: BoolProperty(name=strings.PROP_LIVE, default=True, description=strings.PROP_LIVE_TIP)

    def _grab(self, context):
        work = state_service.workspace(context)
        hit = placement.point_under(work, *_ray(context, self.mouse))
        if hit is None:
            return False
        self._photo, self._name = hit
        photo = work.photos[self._photo]
        point = photo.points[self._name]
        self._original = (tuple(point.co), point.source, point.confidence)
        self._dirty = False
        work.active_photo = self._photo
        if work.features.find(self._name) >= 0:
            work.active_feature = work.features.find(self._name)
        self._live_ok = self.live and work.photo_set is not None and work.photo_set.fitted \
            and _head(context) is not None
        return True

    def _step(self, context, mouse, refit=True):
        """Move the grabbed point to the photo pixel under ``mouse`` (on its own photo's plane,
        even past its border) and refit live (``refit``; else it is left for ``_refit``)."""
        work = state_service.workspace(context)
        photo = work.photos[self._photo]
        origin, direction = _ray(context, mouse)
        hit = placement.ray_hit_plane(origin, direction, photo.plane.matrix_world, float("inf"), float("inf"))
        if hit is None:
            return
        pixel = placement.plane_pixel(photo, hit[1])
        point_service.set_point(photo, self._name, pixel)  # a moved proposal is the artist's point
        DRAG.update(photo=self._photo, name=self._name, mouse=tuple(mouse), pixel=tuple(pixel))
        self._dirty = True
        if refit:
            self._refit(context)

    def _refit(self, context):
        if self._live_ok and self._dirty:
            self._dirty = False
            try:
                live.refit(context, _head(context))
            except Exception as error:  # noqa: BLE001  (too few points mid-drag: keep dragging)
                from ..services.jobs import user_message

                self.report({"WARNING"}, strings.TOOL_LIVE_FAILED.format(error=user_message(error)))
                self._live_ok = False

    def execute(self, context):
        if not self._grab(context):
            return {"CANCELLED"}
        start, end = tuple(self.mouse), tuple(self.end)
        for k in range(1, self.steps + 2):
            s = k / (self.steps + 1)
            self._step(context, (start[0] + s * (end[0] - start[0]), start[1] + s * (end[1] - start[1])))
        DRAG.clear()
        live.end_drag()
        return {"FINISHED"}

    def invoke(self, context, event):
        # a CLICK_DRAG starts where the button went down, not where the drag was recognised
        press = (getattr(event, "mouse_prev_press_x", event.mouse_x), getattr(event, "mouse_prev_press_y", event.mouse_y))
        self.mouse = (float(press[0] - context.region.x), float(press[1] - context.region.y))
        if not self._grab(context):
            return {"PASS_THROUGH"}
        DRAG.update(photo=self._photo, name=self._name, mouse=tuple(self.mouse))
        # pointer moves only move the point; the refit runs on a timer, so that moves arriving
        # faster than refits are coalesced instead of queued behind each other
        self._timer = context.window_manager.event_timer_add(LIVE_INTERVAL_S, window=context.window)
        context.window_manager.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def _remove_timer(self, context):
        if getattr(self, "_timer", None) is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None

    def modal(self, context, event):
        if context.area is not None:
            context.area.tag_redraw()
        if event.type == "MOUSEMOVE":
            self._step(context, _event_mouse(event), refit=False)
            return {"RUNNING_MODAL"}
        if event.type == "TIMER":
            self._refit(context)
            return {"RUNNING_MODAL"}
        if event.type == "LEFTMOUSE" and event.value == "RELEASE":
            self.end = _event_mouse(event)
            self._step(context, self.end)  # the last position, refitted
            self._remove_timer(context)
            DRAG.clear()
            live.end_drag()
            return {"FINISHED"}
        if event.type in {"ESC", "RIGHTMOUSE"} and event.value == "PRESS":
            self.cancel(context)
            return {"CANCELLED"}
        return {"RUNNING_MODAL"}

    def cancel(self, context):
        """Esc or Blender cancelling: the point goes back where it was (and the fit with it)."""
        self._remove_timer(context)
        DRAG.clear()
        live.end_drag()
        work = state_service.workspace(context)
        if getattr(self, "_name", None) is None or self._photo >= len(work.photos):
            return
        photo = work.photos[self._photo]
        point_service.set_point(photo, self._name, self._original[0], source=self._original[1],
                                confidence=self._original[2])
        if getattr(self, "_live_ok", False):
            self._dirty = True
            self._refit(context)


class FACESYNTH_OT_bind_vertex(_ViewOperator, Undoable, bpy.types.Operator):
    bl_idname = "facesynth.bind_vertex"
    bl_label = strings.BIND_VERTEX_LABEL
    bl_description = strings.BIND_VERTEX_TIP

    @classmethod
    def poll(cls, context):
        if not in_view_region(context):
            cls.poll_message_set(strings.POLL_NEEDS_VIEW_REGION)
            return False
        if _head(context) is None or not len(state_service.workspace(context).features):
            cls.poll_message_set(strings.POLL_NO_FEATURES)
            return False
        return True

    def execute(self, context):
        work = state_service.workspace(context)
        name = active_name(work)
        vertex = placement.bind_by_ray(work, _head(context), *_ray(context, self.mouse), name)
        if vertex is None:
            return {"CANCELLED"}
        return self.done(strings.PLACE_BOUND.format(name=name, vertex=vertex))


def active_name(work):
    """The active feature's name ("" without features; an index past the end: the last)."""
    if not len(work.features):
        return ""
    return work.features[min(work.active_feature, len(work.features) - 1)].name


def _named(work, name):
    return name or active_name(work)


def _active_photo_poll(cls, context):
    work = state_service.workspace(context)
    if not 0 <= work.active_photo < len(work.photos):
        cls.poll_message_set(strings.POLL_NO_ACTIVE_PHOTO)
        return False
    return True


class FACESYNTH_OT_next_feature(Undoable, bpy.types.Operator):
    bl_idname = "facesynth.next_feature"
    bl_label = strings.NEXT_FEATURE_LABEL
    bl_description = strings.NEXT_FEATURE_TIP

    poll = classmethod(_active_photo_poll)

    def execute(self, context):
        work = state_service.workspace(context)
        photo = work.photos[work.active_photo]
        if advance(context, photo) is None:
            return self.fail(strings.TOOL_ALL_VISIBLE_PLACED.format(photo=photo.name), "INFO")
        return {"FINISHED"}


class FACESYNTH_OT_accept_proposal(Undoable, bpy.types.Operator):
    bl_idname = "facesynth.accept_proposal"
    bl_label = strings.ACCEPT_LABEL
    bl_description = strings.ACCEPT_TIP

    name: StringProperty(name=strings.PROP_FEATURE_NAME, description=strings.PROP_FEATURE_NAME_TIP,
                         options={"SKIP_SAVE"})
    all: BoolProperty(name=strings.PROP_ACCEPT_ALL, description=strings.PROP_ACCEPT_ALL_TIP, options={"SKIP_SAVE"})
    at_mouse: BoolProperty(name=strings.PROP_AT_MOUSE, description=strings.PROP_AT_MOUSE_TIP, options={"SKIP_SAVE"})
    mouse: FloatVectorProperty(name=strings.PROP_MOUSE, size=2, description=strings.PROP_MOUSE_TIP,
                               options={"SKIP_SAVE"})

    poll = classmethod(_active_photo_poll)

    def invoke(self, context, event):
        if self.at_mouse:
            if not in_view_region(context):
                return {"PASS_THROUGH"}
            self.mouse = _event_mouse(event)
        return self.execute(context)

    def execute(self, context):
        work = state_service.workspace(context)
        if self.at_mouse:
            if not in_view_region(context):
                return {"CANCELLED"}
            hit = placement.point_under(work, *_ray(context, self.mouse))
            if hit is None:
                return {"CANCELLED"}
            n = int(proposals.accept(work.photos[hit[0]], hit[1]))
        else:
            photo = work.photos[work.active_photo]
            if not self.all and self.name and work.features.get(self.name) is None:
                return self.fail(strings.TOOL_NOT_A_FEATURE.format(name=self.name), "WARNING")
            n = proposals.accept_all(photo) if self.all else int(proposals.accept(photo, _named(work, self.name)))
        if not n:
            return self.fail(strings.TOOL_NO_PROPOSAL, "INFO")
        return self.done(strings.TOOL_ACCEPTED.format(n=n))


class FACESYNTH_OT_mirror_point(Undoable, bpy.types.Operator):
    bl_idname = "facesynth.mirror_point"
    bl_label = strings.MIRROR_POINT_LABEL
    bl_description = strings.MIRROR_POINT_TIP

    name: StringProperty(name=strings.PROP_FEATURE_NAME, description=strings.PROP_FEATURE_NAME_TIP,
                         options={"SKIP_SAVE"})

    poll = classmethod(_active_photo_poll)

    def execute(self, context):
        work = state_service.workspace(context)
        photo = work.photos[work.active_photo]
        name = _named(work, self.name)
        other = proposals.propose_mirrored(work, work.photo_set, photo, name)
        if other is None:
            why = proposals.mirror_refusal(work, work.photo_set, photo, name)
            return self.fail(why or strings.TOOL_NO_PARTNER.format(name=name), "WARNING")
        return self.done(strings.TOOL_MIRRORED.format(name=other, photo=photo.name, source=name))


class FACESYNTH_OT_mirror_binding(Undoable, bpy.types.Operator):
    bl_idname = "facesynth.mirror_binding"
    bl_label = strings.MIRROR_BINDING_LABEL
    bl_description = strings.MIRROR_BINDING_TIP

    name: StringProperty(name=strings.PROP_FEATURE_NAME, description=strings.PROP_FEATURE_NAME_TIP,
                         options={"SKIP_SAVE"})

    @classmethod
    def poll(cls, context):
        if _head(context) is None or not len(state_service.workspace(context).bindings):
            cls.poll_message_set(strings.POLL_NO_BINDINGS)
            return False
        return True

    def execute(self, context):
        work = state_service.workspace(context)
        name = _named(work, self.name)
        if work.features.get(name) is None:
            return self.fail(strings.TOOL_NOT_A_FEATURE.format(name=name), "WARNING")
        done = proposals.mirror_binding(work, _head(context), name)
        if done is None:
            why = (strings.MIRROR_NO_PARTNER.format(name=name) if proposals.partner(work, name) is None
                   else strings.MIRROR_NOT_BOUND.format(name=name))
            return self.fail(why, "WARNING")
        return self.done(strings.TOOL_BOUND_MIRROR.format(name=done[0], vertex=done[1]))


class FACESYNTH_OT_go_to_point(Undoable, bpy.types.Operator):
    bl_idname = "facesynth.go_to_point"
    bl_label = strings.GO_TO_POINT_LABEL
    bl_description = strings.GO_TO_POINT_TIP

    photo: IntProperty(name=strings.PROP_PHOTO_INDEX_GO, default=0, min=0)
    name: StringProperty(name=strings.PROP_FEATURE_NAME, description=strings.PROP_FEATURE_NAME_TIP)

    @classmethod
    def poll(cls, context):
        if not len(state_service.workspace(context).photos):
            cls.poll_message_set(strings.POLL_NO_PHOTOS)
            return False
        return True

    def execute(self, context):
        work = state_service.workspace(context)
        if not self.photo < len(work.photos):
            return self.fail(strings.NO_SUCH_PHOTO.format(index=self.photo, n=len(work.photos)))
        if self.name and work.features.get(self.name) is None:
            return self.fail(strings.TOOL_NOT_A_FEATURE.format(name=self.name))
        work.active_photo = self.photo
        index = work.features.find(self.name)
        if index >= 0:
            work.active_feature = index
        photo = work.photos[self.photo]
        if photo.camera is not None:
            context.scene.camera = photo.camera
            camera_service.set_render_resolution(context.scene, photo.width, photo.height)
            camera_service.look_through_camera(context.screen)
        return {"FINISHED"}


class FACESYNTH_TL_place(bpy.types.WorkSpaceTool):
    bl_space_type = "VIEW_3D"
    bl_context_mode = "OBJECT"
    bl_idname = "facesynth.place_tool"
    bl_label = strings.TOOL_PLACE_LABEL
    bl_description = strings.TOOL_PLACE_TIP
    bl_icon = "ops.gpencil.draw"
    bl_widget = None
    # Order matters: an item whose operator cancels passes the event to the next one.
    @staticmethod
    def draw_settings(context, layout, tool):
        """The tool header: the active feature, its side and where to click it."""
        from ..services.placement import feature_line

        work = state_service.workspace(context)
        if len(work.features):
            index = min(work.active_feature, len(work.features) - 1)
            feature = work.features[index]
            layout.label(text=feature_line(feature.name, feature.description, feature.side, index,
                                           len(work.features)))

    @staticmethod
    def draw_cursor(context, tool, xy):
        """The zoom loupe around the pointer while hovering a photo (``overlays.tool``)."""
        from ..overlays import tool as tool_overlay

        tool_overlay.draw_cursor(context, tool, xy)

    bl_keymap = (
        ("facesynth.remove_point", {"type": "LEFTMOUSE", "value": "CLICK", "ctrl": True}, None),
        ("facesynth.select_point", {"type": "LEFTMOUSE", "value": "CLICK"}, None),
        ("facesynth.place_point", {"type": "LEFTMOUSE", "value": "CLICK"}, None),
        ("facesynth.move_point", {"type": "LEFTMOUSE", "value": "CLICK_DRAG"}, None),
        ("facesynth.remove_point", {"type": "X", "value": "PRESS"}, None),
        ("facesynth.accept_proposal", {"type": "A", "value": "PRESS"}, {"properties": [("at_mouse", True)]}),
    )


class FACESYNTH_TL_bind(bpy.types.WorkSpaceTool):
    bl_space_type = "VIEW_3D"
    bl_context_mode = "OBJECT"
    bl_idname = "facesynth.bind_tool"
    bl_label = strings.TOOL_BIND_LABEL
    bl_description = strings.TOOL_BIND_TIP
    bl_icon = "ops.generic.cursor"
    bl_widget = None
    bl_keymap = (
        ("facesynth.bind_vertex", {"type": "LEFTMOUSE", "value": "CLICK"}, None),
    )


TOOLS = [FACESYNTH_TL_place, FACESYNTH_TL_bind]

CLASSES = [FACESYNTH_OT_place_point, FACESYNTH_OT_select_point, FACESYNTH_OT_remove_point, FACESYNTH_OT_move_point,
           FACESYNTH_OT_bind_vertex, FACESYNTH_OT_next_feature, FACESYNTH_OT_accept_proposal,
           FACESYNTH_OT_mirror_point, FACESYNTH_OT_mirror_binding, FACESYNTH_OT_go_to_point]


def register_extra():
    from ..overlays import tool as tool_overlay

    for i, tool in enumerate(TOOLS):
        bpy.utils.register_tool(tool, after=None if i == 0 else {TOOLS[i - 1].bl_idname}, separator=i == 0)
    tool_overlay.add()


def unregister_extra():
    from ..overlays import tool as tool_overlay

    tool_overlay.remove()
    for tool in reversed(TOOLS):
        bpy.utils.unregister_tool(tool)
    live.forget()
    head_pick.forget()
    DRAG.clear()
