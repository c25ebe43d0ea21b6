"""Step 3, placing feature points: the modal tool ``facesynth.place_points`` and its logic.

The logic is plain functions, testable without a window: ray <-> image plane hits, pixel <->
plane coordinates (``services.photos``), picking the point under the cursor, stepping through
the feature list, spreading a polyline's points by arc length over a curve's features (Pighin
et al. 1998 section 3: feature curves on the lips, eyelids and eyebrows), binding a feature to
the head vertex under the cursor, placing / moving / removing points through a ray, and the
text the tool shows (``status_text`` / ``scene_status_text``: the active feature with its side
and its description of where to click, and how many and which features are not placed yet on
the photo under the cursor). Only the modal operator itself (events, drawing) needs a window.

Keys in the tool: left click places or moves the active feature on the photo under the cursor
(or binds it to the nearest vertex when the click hits the generic head); right click or X
removes the point under the cursor; Tab / Shift+Tab or the arrows step through the features;
P starts a polyline for the active feature's curve (clicks add its corners, Enter spreads the
curve's features along it, Backspace removes the last corner); Enter or Esc ends the tool.
Navigation (middle mouse, wheel) passes through. The header shows the active feature and what is
left to place; the status bar shows the keys.
"""
import bpy
import numpy as np

from .. import strings
from ..services import points as point_service

PICK_RADIUS_PX = 12.0


# -- pure logic -----------------------------------------------------------------------------

def ray_hit_plane(origin, direction, matrix_world, half_width, half_height):
    """Where a ray hits a rectangle in the local XY plane of ``matrix_world``.

    Returns ``(distance along the ray, (x, y) local)`` or None (parallel, behind the origin or
    outside the rectangle). The ray is mapped into the plane's local space by the inverse
    matrix, so scaled or rotated planes work.
    """
    M = np.asarray(matrix_world, dtype=np.float64)
    inv = np.linalg.inv(M)
    o = inv[:3, :3] @ np.asarray(origin, dtype=np.float64) + inv[:3, 3]
    d = inv[:3, :3] @ np.asarray(direction, dtype=np.float64)
    if abs(d[2]) < 1e-12:
        return None
    s = -o[2] / d[2]
    if s < 0:
        return None
    local = o + s * d
    if abs(local[0]) > half_width or abs(local[1]) > half_height:
        return None
    world_hit = M[:3, :3] @ local + M[:3, 3]
    distance = float(np.linalg.norm(world_hit - np.asarray(origin, dtype=np.float64)))
    return distance, (float(local[0]), float(local[1]))


def pick_plane(origin, direction, planes):
    """The nearest hit among ``planes`` [(key, matrix_world, half_width, half_height)]:
    ``(key, (x, y) local, distance)`` or None."""
    best = None
    for key, matrix, hw, hh in planes:
        hit = ray_hit_plane(origin, direction, matrix, hw, hh)
        if hit is not None and (best is None or hit[0] < best[2]):
            best = (key, hit[1], hit[0])
    return best


def nearest_point(points, pixel, radius):
    """The name of the point (``{name: (x, y)}``) nearest ``pixel`` within ``radius``, or None."""
    if not points:
        return None
    names = list(points)
    xy = np.array([points[n] for n in names], dtype=np.float64).reshape(-1, 2)
    d = np.linalg.norm(xy - np.asarray(pixel, dtype=np.float64), axis=1)
    k = int(np.argmin(d))
    return names[k] if d[k] <= radius else None


def step_index(index, count, delta):
    """Step ``index`` by ``delta`` through ``count`` items, wrapping around."""
    if count <= 0:
        return 0
    return (int(index) + int(delta)) % count


def resample_polyline(polyline, n):
    """``n`` points spread evenly by arc length along a polyline (M, 2), first and last on its
    ends (n = 1: its arc-length midpoint)."""
    p = np.asarray(polyline, dtype=np.float64).reshape(-1, 2)
    if len(p) == 0 or n <= 0:
        return np.zeros((0, 2))
    if len(p) == 1:
        return np.repeat(p, n, axis=0)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return np.repeat(p[:1], n, axis=0)
    targets = np.array([0.5]) * s[-1] if n == 1 else np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(targets, s, p[:, 0]), np.interp(targets, s, p[:, 1])])


def curve_features(features, curve):
    """Names of the features on ``curve``, by ``curve_order``; ``features`` is an iterable of
    (name, curve, curve_order)."""
    members = [(order, name) for name, c, order in features if c and c == curve]
    return [name for _, name in sorted(members)]


def spread_curve(polyline, names):
    """{name: (x, y)}: the curve's features spread along the polyline by arc length, in order."""
    return {name: tuple(xy) for name, xy in zip(names, resample_polyline(polyline, len(names)))}


def nearest_vertex(vertices, candidates, point):
    """The index among ``candidates`` of the vertex nearest ``point`` (e.g. the hit face's)."""
    candidates = np.asarray(candidates, dtype=np.int64)
    d = np.linalg.norm(np.asarray(vertices, dtype=np.float64)[candidates] - np.asarray(point), axis=1)
    return int(candidates[int(np.argmin(d))])


UNPLACED_SHOWN = 8


def feature_line(name, description="", side="", index=None, count=None):
    """The active feature as the artist reads it: ``Feature 3/101: eye_outer_r (right) - outer
    corner of the person's right eye, ...`` (side and description left out when empty)."""
    if not name:
        return strings.PLACE_NO_FEATURE
    text = strings.PLACE_FEATURE.format(index=(index or 0) + 1, count=count or 1, name=name)
    if side:
        text += strings.PLACE_FEATURE_SIDE.format(side=strings.SIDE_NAMES.get(side, side))
    if description:
        text += strings.PLACE_FEATURE_DESCRIPTION.format(description=description)
    return text


def unplaced_line(unplaced, count, photo=None, shown=UNPLACED_SHOWN):
    """How many and which of ``count`` features are not placed yet on ``photo`` (a name; None:
    on any photo), naming the first ``shown`` in list order."""
    unplaced = list(unplaced)
    if not unplaced:
        if photo is None:
            return strings.PLACE_ALL_PLACED_ANY.format(count=count)
        return strings.PLACE_ALL_PLACED_ON_PHOTO.format(photo=photo, count=count)
    if photo is None:
        text = strings.PLACE_UNPLACED_ANY.format(n=len(unplaced), count=count)
    else:
        text = strings.PLACE_UNPLACED_ON_PHOTO.format(photo=photo, n=len(unplaced), count=count)
    if shown > 0:
        text += strings.PLACE_UNPLACED_NAMES.format(names=", ".join(unplaced[:shown]))
        if len(unplaced) > shown:
            text += strings.PLACE_UNPLACED_MORE.format(n=len(unplaced) - shown)
    return text


def status_lines(name, description="", side="", unplaced=(), count=0, index=None, photo=None,
                 shown=UNPLACED_SHOWN):
    """The placement tool's text, plain values in: [active feature line, unplaced line]."""
    return [feature_line(name, description, side, index, count), unplaced_line(unplaced, count, photo, shown)]


def status_text(name, description="", side="", unplaced=(), count=0, index=None, photo=None,
                shown=UNPLACED_SHOWN):
    """The viewport header of the placement tool: ``status_lines`` on one line."""
    return strings.PLACE_SEPARATOR.join(status_lines(name, description, side, unplaced, count, index, photo, shown))


def scene_status_lines(settings, photo_index=None, shown=UNPLACED_SHOWN):
    """``status_lines`` of the scene: the active feature and the features not placed yet on photo
    ``photo_index`` (None or out of range: not placed on any photo)."""
    features = settings.features
    if not len(features):
        return [strings.PLACE_NO_FEATURE]
    index = min(settings.active_feature, len(features) - 1)
    feature = features[index]
    photo = None
    if photo_index is not None and 0 <= photo_index < len(settings.photos):
        photo = settings.photos[photo_index]
    unplaced = point_service.unplaced_features(settings, photo)
    return status_lines(feature.name, feature.description, feature.side, unplaced, len(features), index,
                        photo.name if photo is not None else None, shown)


def scene_status_text(settings, photo_index=None, shown=UNPLACED_SHOWN):
    """``scene_status_lines`` on one line (the header text the tool shows)."""
    return strings.PLACE_SEPARATOR.join(scene_status_lines(settings, photo_index, shown))


# -- the scene through rays (no window needed) -------------------------------------------------

def photo_planes(settings):
    """[(photo index, matrix_world, half width, half height)] of the photos' image planes."""
    out = []
    for i, photo in enumerate(settings.photos):
        plane = photo.plane
        if plane is None or plane.name not in bpy.data.objects or photo.width <= 0 or photo.height <= 0:
            continue
        xs = [v.co.x for v in plane.data.vertices]
        ys = [v.co.y for v in plane.data.vertices]
        out.append((i, np.array(plane.matrix_world), max(xs), max(ys)))
    return out


def plane_pixel(photo, local_xy):
    """Plane-local (x, y) of a photo's plane -> pixel (FORMATS.md convention)."""
    plane = photo.plane
    half_w = max(v.co.x for v in plane.data.vertices)
    half_h = max(v.co.y for v in plane.data.vertices)
    return np.array([(local_xy[0] / (2 * half_w) + 0.5) * photo.width,
                     (0.5 - local_xy[1] / (2 * half_h)) * photo.height])


def pixel_world(photo, pixel):
    """A pixel of a photo -> world position on its image plane."""
    plane = photo.plane
    half_w = max(v.co.x for v in plane.data.vertices)
    half_h = max(v.co.y for v in plane.data.vertices)
    x = (pixel[0] / photo.width - 0.5) * 2 * half_w
    y = (0.5 - pixel[1] / photo.height) * 2 * half_h
    M = np.array(plane.matrix_world)
    return M[:3, :3] @ np.array([x, y, 0.0]) + M[:3, 3]


def place_by_ray(settings, origin, direction, name):
    """Place (or move) feature ``name`` where the ray hits a photo: (photo index, pixel) or None."""
    hit = pick_plane(origin, direction, photo_planes(settings))
    if hit is None:
        return None
    index, local, _ = hit
    photo = settings.photos[index]
    pixel = plane_pixel(photo, local)
    point_service.ensure_feature(settings, name)
    point_service.set_point(photo, name, pixel)
    return index, pixel


def remove_by_ray(settings, origin, direction, radius_px=PICK_RADIUS_PX):
    """Remove the point under the ray (within ``radius_px`` pixels): (photo index, name) or None."""
    hit = pick_plane(origin, direction, photo_planes(settings))
    if hit is None:
        return None
    index, local, _ = hit
    photo = settings.photos[index]
    name = nearest_point(point_service.photo_points(photo), plane_pixel(photo, local), radius_px)
    if name is None:
        return None
    point_service.remove_point(photo, name)
    return index, name


def head_ray_hit(head, origin, direction):
    """Where a world-space ray first hits the head's own mesh (its Basis shape, without
    modifiers, so face indices are the mesh's): (world distance, polygon index, local point)
    or None."""
    from mathutils import Vector
    from mathutils.bvhtree import BVHTree

    from ..services.head import base_vertices

    M = np.array(head.matrix_world)
    inv = np.linalg.inv(M)
    o = inv[:3, :3] @ np.asarray(origin, dtype=np.float64) + inv[:3, 3]
    d = inv[:3, :3] @ np.asarray(direction, dtype=np.float64)
    polygons = [tuple(p.vertices) for p in head.data.polygons]
    tree = BVHTree.FromPolygons([tuple(v) for v in base_vertices(head)], polygons)
    location, _normal, face, _ = tree.ray_cast(Vector(tuple(o)), Vector(tuple(d / np.linalg.norm(d))))
    if location is None or face is None:
        return None
    world = M[:3, :3] @ np.array(location) + M[:3, 3]
    return float(np.linalg.norm(world - np.asarray(origin, dtype=np.float64))), int(face), np.array(location)


def bind_by_ray(settings, head, origin, direction, name):
    """Bind ``name`` to the head vertex nearest where the ray hits the head: the vertex or None."""
    hit = head_ray_hit(head, origin, direction)
    if hit is None:
        return None
    from ..services.head import base_vertices

    _, face, location = hit
    vertex = nearest_vertex(base_vertices(head), list(head.data.polygons[face].vertices), location)
    point_service.bind(settings, name, vertex)
    return vertex


def spread_polyline_on_photo(settings, photo_index, polyline_px, curve):
    """Set the features of ``curve`` on a photo from a polyline in pixels: {name: (x, y)}."""
    names = curve_features([(f.name, f.curve, f.curve_order) for f in settings.features], curve)
    placed = spread_curve(polyline_px, names)
    photo = settings.photos[photo_index]
    for name, xy in placed.items():
        point_service.set_point(photo, name, xy)
    return placed


# -- the modal tool (needs a window) ----------------------------------------------------------

#: The tool's live draw handlers: a running tool's overlay must not outlive the add-on.
_DRAW_HANDLES = []


def add_draw_handler(op, context):
    """Add the tool's overlay (``_draw``) to the 3D Views; the handle is kept until removed."""
    handle = bpy.types.SpaceView3D.draw_handler_add(_draw, (op, context), "WINDOW", "POST_PIXEL")
    _DRAW_HANDLES.append(handle)
    return handle


def remove_draw_handler(handle):
    if handle in _DRAW_HANDLES:
        _DRAW_HANDLES.remove(handle)
        bpy.types.SpaceView3D.draw_handler_remove(handle, "WINDOW")


def unregister_extra():
    """Disabling the add-on while the tool runs: remove its overlay (Blender would keep calling
    a draw function of an unloaded module)."""
    for handle in list(_DRAW_HANDLES):
        remove_draw_handler(handle)


class FACESYNTH_OT_place_points(bpy.types.Operator):
    bl_idname = "facesynth.place_points"
    bl_label = strings.PLACE_LABEL
    bl_description = strings.PLACE_TIP
    bl_options = {"REGISTER", "UNDO"}

    _handle = None

    @classmethod
    def poll(cls, context):
        settings = context.scene.facesynth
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
        self._polyline = None
        self._mouse = (0, 0)
        settings = context.scene.facesynth
        self._photo = settings.active_photo if len(settings.photos) else None
        self._handle = add_draw_handler(self, context)
        context.window_manager.modal_handler_add(self)
        self._status(context)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        self.report({"ERROR"}, strings.PLACE_NEEDS_WINDOW)
        return {"CANCELLED"}

    def _ray(self, context, event):
        from bpy_extras import view3d_utils

        coord = (event.mouse_region_x, event.mouse_region_y)
        region, rv3d = context.region, context.region_data
        origin = view3d_utils.region_2d_to_origin_3d(region, rv3d, coord)
        direction = view3d_utils.region_2d_to_vector_3d(region, rv3d, coord)
        return np.array(origin), np.array(direction)

    def _active(self, context):
        settings = context.scene.facesynth
        if not len(settings.features):
            return None
        settings.active_feature = min(settings.active_feature, len(settings.features) - 1)
        return settings.features[settings.active_feature]

    def _status(self, context):
        """Header: the active feature with its description and what is not placed yet on the
        photo under the cursor (or the last one clicked); status bar: the keys."""
        feature = self._active(context)
        text = scene_status_text(context.scene.facesynth, self._photo)
        keys = strings.PLACE_KEYS
        if self._polyline is not None and feature is not None:
            keys = strings.PLACE_POLYLINE_STATUS.format(curve=feature.curve, n=len(self._polyline))
        if context.area:
            context.area.header_text_set(text)
        if context.workspace is not None:
            context.workspace.status_text_set(keys)

    def _hover(self, context, event):
        """Follow the photo under the cursor; True if it changed."""
        hit = pick_plane(*self._ray(context, event), photo_planes(context.scene.facesynth))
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
        settings = context.scene.facesynth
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
            else:
                plane_hit = pick_plane(origin, direction, photo_planes(settings))
                head = settings.head
                head_hit = None
                if head is not None and head.name in bpy.data.objects and head.type == "MESH":
                    hit = head_ray_hit(head, origin, direction)
                    head_hit = hit[0] if hit is not None else None
                if head_hit is not None and (plane_hit is None or head_hit < plane_hit[2]):
                    vertex = bind_by_ray(settings, head, origin, direction, feature.name)
                    self.report({"INFO"}, strings.PLACE_BOUND.format(name=feature.name, vertex=vertex))
                elif plane_hit is not None:
                    placed = place_by_ray(settings, origin, direction, feature.name)
                    if placed is not None:
                        self._photo = settings.active_photo = placed[0]
        elif event.type in {"RIGHTMOUSE", "X", "DEL"}:
            origin, direction = self._ray(context, event)
            remove_by_ray(settings, origin, direction)
        self._status(context)
        return {"RUNNING_MODAL"}

    def cancel(self, context):
        self._finish(context)


def _draw(op, context):
    """Points over the photos with their names, the active one highlighted; unplaced listed."""
    import blf
    import gpu
    from bpy_extras import view3d_utils
    from gpu_extras.batch import batch_for_shader

    settings = context.scene.facesynth
    region, rv3d = context.region, context.region_data
    active = settings.features[settings.active_feature].name if len(settings.features) else ""
    shader = gpu.shader.from_builtin("UNIFORM_COLOR")
    font = 0
    blf.size(font, 12)
    normal, highlight = [], []
    for photo in settings.photos:
        if photo.plane is None:
            continue
        for point in photo.points:
            xy = view3d_utils.location_3d_to_region_2d(region, rv3d, tuple(pixel_world(photo, point.co)))
            if xy is None:
                continue
            (highlight if point.name == active else normal).append((xy.x, xy.y))
            blf.color(font, 1.0, 1.0 if point.name != active else 0.8, 0.2 if point.name == active else 1.0, 1.0)
            blf.position(font, xy.x + 6, xy.y + 4, 0)
            blf.draw(font, point.name)
    if op._polyline:
        photo = settings.photos[op._polyline_photo]
        line = [tuple(view3d_utils.location_3d_to_region_2d(region, rv3d, tuple(pixel_world(photo, p))) or (0, 0))
                for p in op._polyline]
        shader.uniform_float("color", (0.2, 0.8, 1.0, 1.0))
        batch_for_shader(shader, "LINE_STRIP", {"pos": line}).draw(shader)
    gpu.state.point_size_set(6.0)
    for pts, colour in ((normal, (1.0, 1.0, 1.0, 1.0)), (highlight, (1.0, 0.8, 0.2, 1.0))):
        if pts:
            shader.uniform_float("color", colour)
            batch_for_shader(shader, "POINTS", {"pos": pts}).draw(shader)
    blf.color(font, 1.0, 1.0, 1.0, 1.0)
    y = region.height - 60
    for line in scene_status_lines(settings, getattr(op, "_photo", None), shown=12):
        blf.position(font, 20, y, 0)
        blf.draw(font, line)
        y -= 16


CLASSES = [FACESYNTH_OT_place_points]
