"""Step 3, placing feature points: the modal tool ``facesynth.place_points``.

Thin: events in, calls of the placement logic (``services/placement.py``, re-exported here),
drawing by ``overlays/placement.py``. Only this operator needs a window.

Keys in the tool: left click places or moves the active feature on the photo under the cursor
(binding is the toolbar's Bind tool, ``operators/tool.py``; the toolbar's Place tool is the
recommended way to place points, this keyboard modal is kept for polylines); right click or X
removes the point under the cursor; Tab / Shift+Tab or the arrows step through the features;
P starts a polyline for the active feature's curve (clicks add its corners, Enter spreads the
curve's features along it, Backspace removes the last corner); Enter or Esc ends the tool.
Navigation (middle mouse, wheel) passes through. The header shows the active feature and what is
left to place; the status bar shows the keys.
"""
import bpy
import numpy as np

from .. import strings
from ..services import state as state_service
from ..overlays.placement import add_draw_handler, remove_draw_handler, remove_draw_handlers
from ..services.placement import (  # noqa: F401  (re-exported: the tool's logic lived here)
    PICK_RADIUS_PX,
    ray_hit_plane,
    pick_plane,
    nearest_point,
    step_index,
    resample_polyline,
    curve_features,
    spread_curve,
    nearest_vertex,
    UNPLACED_SHOWN,
    feature_line,
    unplaced_line,
    status_lines,
    status_text,
    scene_status_lines,
    scene_status_text,
    photo_planes,
    plane_pixel,
    pixel_world,
    place_by_ray,
    remove_by_ray,
    head_ray_hit,
    bind_by_ray,
    spread_polyline_on_photo,
)


def unregister_extra():
    """Disabling the add-on while the tool runs: remove its overlay."""
    remove_draw_handlers()


def _over_view(context, event):
    """True when the event is over a 3D View's main (WINDOW) region: the modal keeps the region it
    was started in (the sidebar, from the panel button), so the region under the pointer is
    looked up and made the one the ray goes through."""
    area = context.area
    if area is None or area.type != "VIEW_3D":
        return False
    for region in area.regions:
        if region.type == "WINDOW" and region.x <= event.mouse_x < region.x + region.width \
                and region.y <= event.mouse_y < region.y + region.height:
            return context.region is not None and context.region.type == "WINDOW" and context.region_data is not None
    return False


class FACESYNTH_OT_place_points(bpy.types.Operator):
    bl_idname = "facesynth.place_points"
    bl_label = strings.PLACE_LABEL
    bl_description = strings.PLACE_TIP
    bl_options = {"REGISTER", "UNDO"}

    _handle = None

    @classmethod
    def poll(cls, context):
        settings = state_service.workspace(context)
        if context.area is None or context.area.type != "VIEW_3D":
            cls.poll_message_set(strings.POLL_NEEDS_VIEWPORT)
            return False
        if not len(settings.photos) and settings.head is None:
            cls.poll_message_set(strings.POLL_NO_PHOTOS)
            return False
        if not len(settings.features):
            cls.poll_message_set(strings.POLL_NO_FEATURES)
            return False
        return True

    def invoke(self, context, event):
        if context.region is None or context.region.type != "WINDOW":
            return self.execute(context)  # from the panel (the sidebar region): the toolbar's tool
        self._polyline = None
        self._mouse = (0, 0)
        settings = state_service.workspace(context)
        self._photo = settings.active_photo if len(settings.photos) else None
        self._handle = add_draw_handler(self, context)
        context.window_manager.modal_handler_add(self)
        self._status(context)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        """Not over the view's main region (the panel's button, a script): switch the 3D View to
        the toolbar's FaceSynth Place tool, which is what clicks in the view."""
        try:
            bpy.ops.wm.tool_set_by_id(name="facesynth.place_tool", space_type="VIEW_3D")
        except RuntimeError as error:
            self.report({"ERROR"}, f"{strings.PLACE_NEEDS_WINDOW}: {error}")
            return {"CANCELLED"}
        return {"FINISHED"}

    def _ray(self, context, event):
        from bpy_extras import view3d_utils

        coord = (event.mouse_region_x, event.mouse_region_y)
        region, rv3d = context.region, context.region_data
        origin = view3d_utils.region_2d_to_origin_3d(region, rv3d, coord)
        direction = view3d_utils.region_2d_to_vector_3d(region, rv3d, coord)
        return np.array(origin), np.array(direction)

    def _active(self, context):
        settings = state_service.workspace(context)
        if not len(settings.features):
            return None
        settings.active_feature = min(settings.active_feature, len(settings.features) - 1)
        return settings.features[settings.active_feature]

    def _status(self, context):
        """Header: the active feature with its description and what is not placed yet on the
        photo under the cursor (or the last one clicked); status bar: the keys."""
        feature = self._active(context)
        text = scene_status_text(state_service.workspace(context), self._photo)
        keys = strings.PLACE_KEYS
        if self._polyline is not None and feature is not None:
            keys = strings.PLACE_POLYLINE_STATUS.format(curve=feature.curve, n=len(self._polyline))
        if context.area:
            context.area.header_text_set(text)
        if context.workspace is not None:
            context.workspace.status_text_set(keys)

    def _hover(self, context, event):
        """Follow the photo under the cursor; True if it changed."""
        hit = pick_plane(*self._ray(context, event), photo_planes(state_service.workspace(context)))
        if hit is None or hit[0] == self._photo:
            return False
        self._photo = hit[0]
        return True

    def _finish(self, context):
        if self._handle is not None:
            remove_draw_handler(self._handle)
            self._handle = None
        if context.area:
            context.area.header_text_set(None)
            context.area.tag_redraw()
        if context.workspace is not None:
            context.workspace.status_text_set(None)

    def modal(self, context, event):
        settings = state_service.workspace(context)
        if context.area:
            context.area.tag_redraw()
        if event.type in {"MIDDLEMOUSE", "WHEELUPMOUSE", "WHEELDOWNMOUSE", "TRACKPADPAN", "TRACKPADZOOM"} \
                or event.type.startswith("NDOF"):
            return {"PASS_THROUGH"}
        if event.type == "MOUSEMOVE":
            self._mouse = (event.mouse_region_x, event.mouse_region_y)
            if context.region_data is not None and self._hover(context, event):
                self._status(context)
            return {"RUNNING_MODAL"}
        if event.value != "PRESS":
            return {"RUNNING_MODAL"}
        feature = self._active(context)
        if event.type in {"LEFTMOUSE", "RIGHTMOUSE", "X", "DEL"} and not _over_view(context, event):
            return {"PASS_THROUGH"}  # a click over the sidebar, header or another area is not ours
        if event.type == "ESC" or (event.type in {"RET", "NUMPAD_ENTER"} and self._polyline is None):
            self._finish(context)
            return {"FINISHED"}
        if event.type in {"TAB", "RIGHT_ARROW", "DOWN_ARROW", "LEFT_ARROW", "UP_ARROW"}:
            back = event.shift or event.type in {"LEFT_ARROW", "UP_ARROW"}
            settings.active_feature = step_index(settings.active_feature, len(settings.features), -1 if back else 1)
        elif event.type == "P" and feature is not None:
            if not feature.curve:
                self.report({"WARNING"}, strings.PLACE_NO_CURVE.format(name=feature.name))
            else:
                self._polyline = []
                self._polyline_photo = None
        elif event.type in {"RET", "NUMPAD_ENTER"} and self._polyline is not None:
            if len(self._polyline) >= 2 and self._polyline_photo is not None:
                spread_polyline_on_photo(settings, self._polyline_photo, self._polyline, feature.curve)
            self._polyline = None
        elif event.type == "BACK_SPACE" and self._polyline:
            self._polyline.pop()
        elif event.type == "LEFTMOUSE" and feature is not None:
            origin, direction = self._ray(context, event)
            if self._polyline is not None:
                hit = pick_plane(origin, direction, photo_planes(settings))
                if hit is not None and (self._polyline_photo in (None, hit[0])):
                    self._polyline_photo = hit[0]
                    self._polyline.append(tuple(plane_pixel(settings.photos[hit[0]], hit[1])))
            else:  # binding is the Bind tool's (facesynth.bind_vertex), never a side effect of a click
                placed = place_by_ray(settings, origin, direction, feature.name)
                if placed is not None:
                    self._photo = placed[0]
                    settings.active_photo = placed[0]
        elif event.type in {"RIGHTMOUSE", "X", "DEL"}:
            origin, direction = self._ray(context, event)
            remove_by_ray(settings, origin, direction)
        self._status(context)
        return {"RUNNING_MODAL"}

    def cancel(self, context):
        self._finish(context)


CLASSES = [FACESYNTH_OT_place_points]
