"""The placement tool's logic, plain functions testable without a window (issue 6, step 3).

Ray <-> image plane hits, pixel <-> plane coordinates (``services.photos``), picking the point
under the cursor, stepping through the feature list, spreading a polyline's points by arc
length over a curve's features (Pighin et al. 1998 section 3: feature curves on the lips,
eyelids and eyebrows), binding a feature to the head vertex under the cursor, placing / moving /
removing points through a ray, and the text the tool shows (``status_text`` /
``scene_status_text``: the active feature with its side and its description of where to click,
and how many and which features are not placed yet on the photo under the cursor). The modal
operator (``operators/placement.py``) turns events into these calls; ``overlays/placement.py``
draws.
"""
import bpy
import numpy as np

from .. import strings
from . import photos as photo_service
from . import points as point_service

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
    if not count:  # no feature list yet: "all 0 placed" would read as done
        return strings.PLACE_NO_FEATURE_LIST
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
        half_w, half_h = photo_service.plane_half_size(plane)
        out.append((i, np.array(plane.matrix_world), half_w, half_h))
    return out


def plane_pixel(photo, local_xy):
    """Plane-local (x, y) of a photo's plane -> pixel (FORMATS.md convention)."""
    half_w, half_h = photo_service.plane_half_size(photo.plane)
    return photo_service.plane_to_pixel(local_xy, photo.width, photo.height, 2 * half_h, 2 * half_w)[0]


def pixel_world(photo, pixel):
    """A pixel of a photo -> world position on its image plane."""
    plane = photo.plane
    half_w, half_h = photo_service.plane_half_size(plane)
    x, y = photo_service.pixel_to_plane(pixel, photo.width, photo.height, 2 * half_h, 2 * half_w)[0]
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
    """Where a world-space ray first hits the head (``services.head_pick``: the head as shown
    when it has the mesh's own faces, else its generic shape; the BVH tree kept between calls):
    (world distance, polygon index of the mesh, local point) or None."""
    from .head_pick import ray_hit

    hit = ray_hit(head, origin, direction)
    return None if hit is None else hit[:3]


def bind_by_ray(settings, head, origin, direction, name):
    """Bind ``name`` to the head vertex nearest where the ray hits the head: the vertex or None."""
    from .head_pick import ray_hit

    hit = ray_hit(head, origin, direction)
    if hit is None:
        return None
    _, face, location, surface = hit
    corners = surface.loops[surface.starts[face]:surface.starts[face] + surface.totals[face]]
    vertex = nearest_vertex(surface.vertices, corners, location)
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


# -- the tool in a 3D View region (issue 14) ------------------------------------------------------

def region_ray(region, rv3d, xy):
    """(origin, direction) of the view ray through region pixel ``xy`` (``bpy_extras.view3d_utils``)."""
    from bpy_extras import view3d_utils

    origin = view3d_utils.region_2d_to_origin_3d(region, rv3d, tuple(xy))
    direction = view3d_utils.region_2d_to_vector_3d(region, rv3d, tuple(xy))
    return np.array(origin), np.array(direction)


def photo_under(settings, origin, direction):
    """(photo index, photo pixel) where the ray hits a photo plane, or None."""
    hit = pick_plane(origin, direction, photo_planes(settings))
    if hit is None:
        return None
    return hit[0], plane_pixel(settings.photos[hit[0]], hit[1])


def point_under(settings, origin, direction, radius_px=PICK_RADIUS_PX):
    """(photo index, feature name) of the placed point (or proposal) under the ray, or None."""
    hit = photo_under(settings, origin, direction)
    if hit is None:
        return None
    index, pixel = hit
    name = nearest_point(point_service.photo_points(settings.photos[index]), pixel, radius_px)
    return (index, name) if name is not None else None


#: The loupe: its radius on screen (pixels) and its magnification over the view's own.
LOUPE_RADIUS = 80.0
LOUPE_ZOOM = 4.0


def loupe_patch(pixel, width, height, screen_per_photo_px, pointer, radius=LOUPE_RADIUS, zoom=LOUPE_ZOOM):
    """The zoom loupe's geometry: the patch of the photo around ``pixel`` shown magnified in a
    square of half-side ``radius`` screen pixels centred on the region point ``pointer``.

    The view shows one photo pixel as ``screen_per_photo_px`` screen pixels; the loupe shows it
    ``zoom`` times larger, so its patch has half-side h = radius / (zoom * screen_per_photo_px)
    photo pixels. The patch is clipped to the photo and the screen square clipped alike, so the
    magnification stays exact at the photo's border.

    Returns ``((u0, v0, u1, v1), (x0, y0, x1, y1))``: texture coordinates (u = x / width, v = 1 -
    y / height, the texture's origin bottom-left) and the screen rectangle (region pixels, y up),
    or None when the patch lies outside the photo.
    """
    scale = zoom * float(screen_per_photo_px)  # screen pixels per photo pixel in the loupe
    if scale <= 0 or width <= 0 or height <= 0:
        return None
    h = radius / scale
    px, py = float(pixel[0]), float(pixel[1])
    x0, x1 = max(px - h, 0.0), min(px + h, float(width))
    y0, y1 = max(py - h, 0.0), min(py + h, float(height))
    if x0 >= x1 or y0 >= y1:
        return None
    cx, cy = float(pointer[0]), float(pointer[1])
    screen = (cx + (x0 - px) * scale, cy - (y1 - py) * scale, cx + (x1 - px) * scale, cy - (y0 - py) * scale)
    uv = (x0 / width, 1.0 - y1 / height, x1 / width, 1.0 - y0 / height)
    return uv, screen


def screen_per_photo_px(region, rv3d, photo, pixel):
    """How many region pixels one photo pixel covers at ``pixel`` in this view (along x)."""
    from bpy_extras import view3d_utils

    a = view3d_utils.location_3d_to_region_2d(region, rv3d, tuple(pixel_world(photo, pixel)))
    b = view3d_utils.location_3d_to_region_2d(region, rv3d, tuple(pixel_world(photo, (pixel[0] + 1.0, pixel[1]))))
    if a is None or b is None:
        return 0.0
    return float((b - a).length)


def loupe_at(settings, region, rv3d, mouse):
    """What the loupe shows with the pointer at region pixel ``mouse`` (hovering with the Place
    tool): ``(photo index, photo pixel under the pointer, loupe_patch(...))`` for the nearest
    photo plane under the pointer that has its image, or None."""
    hit = photo_under(settings, *region_ray(region, rv3d, mouse))
    if hit is None:
        return None
    index, pixel = hit
    photo = settings.photos[index]
    if photo.image is None:
        return None
    patch = loupe_patch(pixel, photo.width, photo.height, screen_per_photo_px(region, rv3d, photo, pixel), mouse)
    return None if patch is None else (index, pixel, patch)
