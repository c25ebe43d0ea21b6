"""Proposed points (FORMATS.md ``sources``): projections of the fit, mirrored partners.

- ``projected``: once a set is fitted, every feature with a fitted 3D position that is not placed
  on a photo (and is visible in it, ``services.visibility``) is proposed at its projection
  through that photo's fitted camera; each fit refreshes the proposals it made.
- ``mirrored``: a feature of a left/right pair (``core.regions.feature_pairs``: sides left/right
  and mirrored names ``*_l`` / ``*_r``) placed on a frontal photo proposes its partner at the
  reflection across the face's vertical midline in the photo (``midline_in_photo``).
- Bindings likewise: a bound feature's partner is proposed on the vertex nearest the bound
  vertex reflected across the plane the head's bound left/right pairs define.

Proposals never enter a fit (``services.points.fit_points`` takes clicked and detected points)
until accepted (``accept``: they become "clicked") or moved (a moved point is clicked).
"""
import json

import numpy as np

from .. import bridge
from . import points as point_service, visibility

PROPOSALS = ("projected", "mirrored")


# -- pure maths ------------------------------------------------------------------------------

def reflect_across_line(xy, point, direction):
    """The reflection of pixel(s) ``xy`` across the line through ``point`` along ``direction``:
    x' = 2 (p + ((x - p) . d) d) - x with d the unit direction."""
    xy = np.asarray(xy, dtype=np.float64)
    p = np.asarray(point, dtype=np.float64)
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    rel = xy - p
    foot = p + np.multiply.outer(rel @ d, d) if rel.ndim > 1 else p + (rel @ d) * d
    return 2.0 * foot - xy


def reflect_across_plane(X, point, normal):
    """The reflection of 3D point(s) ``X`` across the plane (point, normal)."""
    X = np.asarray(X, dtype=np.float64)
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    return X - 2.0 * np.multiply.outer((X - np.asarray(point, dtype=np.float64)) @ n, n)


def midline_from_pixels(centre_xy=(), pair_midpoints=(), width=None):
    """The photo's vertical midline before a fit: (point, direction (0, 1)) through the mean x
    of the centre features' pixels, else of the placed pairs' midpoints, else the photo's centre
    column (``width`` / 2); None when nothing says where it is."""
    for group in (centre_xy, pair_midpoints):
        group = np.asarray(list(group), dtype=np.float64).reshape(-1, 2)
        if len(group):
            return np.array([group[:, 0].mean(), group[:, 1].mean()]), np.array([0.0, 1.0])
    if width:
        return np.array([width / 2.0, 0.0]), np.array([0.0, 1.0])
    return None


def midline_from_fit(R, t, focal_px, principal_point, plane_point, plane_normal):
    """The fitted midline plane seen in a photo: the image line through the projections of the
    plane's point m and of m + s u, u the camera's up direction made parallel to the plane (s a
    tenth of the camera distance). Returns (point, unit direction) in pixels, or None."""
    R = np.asarray(R, dtype=np.float64).reshape(3, 3)
    n = np.asarray(plane_normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    up = R.T @ np.array([0.0, -1.0, 0.0])  # image up (y down) in head space
    u = up - np.dot(up, n) * n
    if np.linalg.norm(u) < 1e-9:
        return None
    m = np.asarray(plane_point, dtype=np.float64)
    s = 0.1 * np.linalg.norm(visibility.camera_centre(R, t) - m)
    uv = visibility.project(R, t, focal_px, principal_point, np.array([m, m + s * u / np.linalg.norm(u)]))
    if not np.isfinite(uv).all():
        return None
    d = uv[1] - uv[0]
    length = np.linalg.norm(d)
    return (uv[0], d / length) if length > 0 else None


# -- the scene -------------------------------------------------------------------------------

def sides(work):
    return {f.name: f.side for f in work.features}


def pairs(work):
    """[(left, right)] feature names."""
    return bridge.feature_pairs(sides(work))


def partner(work, name):
    """The other feature of ``name``'s left/right pair, or None."""
    for left, right in pairs(work):
        if name == left:
            return right
        if name == right:
            return left
    return None


def fitted_points3d(photo_set):
    if photo_set is None or not photo_set.fit_points3d:
        return {}
    return {n: np.asarray(X, dtype=np.float64) for n, X in json.loads(photo_set.fit_points3d).items()}


def fitted_midline(work, points3d):
    """The midline plane of the fitted left/right pairs (head-local), or None."""
    ps = [(a, b) for a, b in pairs(work) if a in points3d and b in points3d]
    if not ps:
        return None
    return bridge.midline_plane([points3d[a] for a, _ in ps], [points3d[b] for _, b in ps])


def feature_normals(head, work):
    """{feature name: the head's vertex normal (head-local) at its bound vertex} (one lookup per
    bound feature, ~100: the whole mesh's normals are not read)."""
    if head is None:
        return {}
    normals = head.data.vertex_normals
    n = len(normals)
    return {b.name: np.array(normals[b.vertex].vector) for b in work.bindings if b.vertex < n}


def photo_camera(photo):
    """(R, t, focal_px, principal point) of a fitted photo, or None."""
    if not photo.fitted:
        return None
    return (np.array(photo.fit_R).reshape(3, 3), np.array(photo.fit_t), float(photo.fit_focal_px),
            np.array(photo.fit_principal_point))


def view_side(work, photo, points3d=None):
    """"left" / "right" for a profile photo, None for a frontal one (``services.visibility``)."""
    camera = photo_camera(photo)
    if camera is not None and points3d:
        plane = fitted_midline(work, points3d)
        if plane is not None:
            return visibility.side_from_camera(camera[0], camera[1], *plane)
    return visibility.side_from_name(photo.name)


def is_frontal(work, photo, points3d=None):
    """A frontal photo (mirroring needs one): by the fitted camera (``visibility.FRONTAL_SIN``),
    else by its name (no "left" / "right" in it)."""
    camera = photo_camera(photo)
    if camera is not None and points3d:
        plane = fitted_midline(work, points3d)
        if plane is not None:
            return visibility.frontal_by_camera(camera[0], camera[1], *plane)
    return visibility.side_from_name(photo.name) is None


def visible_features(work, head, photo_set, photo, normals=None, points3d=None):
    """Names of the features ``photo`` shows (``services.visibility``): by the fit where the
    photo and the feature are fitted, by the photo's view side for the rest. ``normals`` and
    ``points3d``: ``feature_normals`` and ``fitted_points3d`` when already read."""
    points3d = fitted_points3d(photo_set) if points3d is None else points3d
    names = {f.name for f in work.features}
    camera = photo_camera(photo)
    by_side = visibility.visible_by_side(sides(work), view_side(work, photo, points3d))
    if camera is None:
        return by_side
    fitted = {n: X for n, X in points3d.items() if n in names}
    normals = feature_normals(head, work) if normals is None else normals
    seen = visibility.visible_by_fit(fitted, normals, *camera, photo.width, photo.height)
    return seen | (by_side - set(fitted))


def propose_projected(work, head, photo_set):
    """Propose (source "projected") every fitted, visible feature not placed on each fitted
    photo of ``photo_set`` at its projection; earlier projected proposals are refreshed (or
    removed when no longer visible). Returns how many were proposed."""
    points3d = fitted_points3d(photo_set)
    normals = feature_normals(head, work)
    count = 0
    for photo in photo_set.photos:
        camera = photo_camera(photo)
        if camera is None:
            continue
        stale = [p.name for p in photo.points if p.source == "projected"]
        for name in stale:
            point_service.remove_point(photo, name)
        visible = visible_features(work, head, photo_set, photo, normals, points3d)
        names = [n for n in points3d if n in visible and photo.points.get(n) is None]
        if not names:
            continue
        uv = visibility.project(*camera, np.array([points3d[n] for n in names]))
        for name, xy in zip(names, uv):
            point_service.set_point(photo, name, xy, source="projected")
            count += 1
    return count


def midline_in_photo(work, photo_set, photo):
    """The face's vertical midline in ``photo``: the fitted midline plane projected (when the
    photo is fitted), else through the centre features' (side "centre") clicked pixels, else the
    placed pairs' midpoints. (point, unit direction) in pixels or None."""
    camera = photo_camera(photo)
    points3d = fitted_points3d(photo_set)
    if camera is not None and points3d:
        plane = fitted_midline(work, points3d)
        if plane is not None:
            line = midline_from_fit(*camera, *plane)
            if line is not None:
                return line
    placed = point_service.fit_points(photo)
    centre = [xy for n, xy in placed.items() if (work.features.get(n) is not None
                                                  and work.features[n].side in ("centre", "center"))]
    mids = [(placed[a] + placed[b]) / 2.0 for a, b in pairs(work) if a in placed and b in placed]
    return midline_from_pixels(centre, mids)


def propose_mirrored(work, photo_set, photo, name):
    """Propose ``name``'s partner (source "mirrored") on a frontal ``photo`` at the reflection of
    ``name``'s point across the midline, unless the partner is clicked or detected there already.
    Returns the partner's name or None."""
    other = partner(work, name)
    point = photo.points.get(name)
    if other is None or point is None or not is_frontal(work, photo, fitted_points3d(photo_set)):
        return None
    existing = photo.points.get(other)
    if existing is not None and existing.source not in PROPOSALS:
        return None
    line = midline_in_photo(work, photo_set, photo)
    if line is None:
        return None
    point_service.set_point(photo, other, reflect_across_line(np.array(point.co), *line), source="mirrored")
    return other


def mirror_refusal(work, photo_set, photo, name):
    """Why ``propose_mirrored`` proposes nothing for ``name`` on ``photo``: one line for the
    artist (the strings are ``strings.MIRROR_*``), or None when it would propose."""
    from .. import strings

    if work.features.get(name) is None:
        return strings.TOOL_NOT_A_FEATURE.format(name=name)
    other = partner(work, name)
    if other is None:
        return strings.MIRROR_NO_PARTNER.format(name=name)
    if photo.points.get(name) is None:
        return strings.MIRROR_NOT_PLACED.format(name=name, photo=photo.name)
    existing = photo.points.get(other)
    if existing is not None and existing.source not in PROPOSALS:
        return strings.MIRROR_PARTNER_PLACED.format(name=other, photo=photo.name, source=existing.source)
    if not is_frontal(work, photo, fitted_points3d(photo_set)):
        return strings.MIRROR_NOT_FRONTAL.format(photo=photo.name)
    if midline_in_photo(work, photo_set, photo) is None:
        return strings.MIRROR_NO_MIDLINE.format(photo=photo.name)
    return None


def mirror_binding(work, head, name):
    """Bind ``name``'s partner to the head vertex nearest ``name``'s bound vertex reflected across
    the midline plane of the head's bound left/right pairs (generic mesh, head-local). Returns
    (partner, vertex) or None."""
    from .head import base_vertices

    other = partner(work, name)
    binding = work.bindings.get(name)
    if other is None or binding is None:
        return None
    vertices = base_vertices(head)
    bound = point_service.bindings(work)
    ps = [(a, b) for a, b in pairs(work) if a in bound and b in bound]
    if not ps:
        return None
    plane = bridge.midline_plane(vertices[[bound[a] for a, _ in ps]], vertices[[bound[b] for _, b in ps]])
    target = reflect_across_plane(vertices[binding.vertex], *plane)
    vertex = int(np.argmin(np.linalg.norm(vertices - target, axis=1)))
    point_service.bind(work, other, vertex)
    return other, vertex


def accept(photo, name):
    """A proposal becomes a clicked point (it enters the next fit). True if it was a proposal."""
    point = photo.points.get(name)
    if point is None or point.source not in PROPOSALS:
        return False
    point.source = "clicked"
    return True


def accept_all(photo):
    """Accept every proposal of ``photo``; returns how many."""
    names = [p.name for p in photo.points if p.source in PROPOSALS]
    for name in names:
        accept(photo, name)
    return len(names)
