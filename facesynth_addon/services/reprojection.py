"""Each placed point's error where the artist looks (issue 14): the line from the clicked
pixel to where the fit reprojects its feature, coloured by the error, and the worst points.

Plain data for ``overlays/placement.py`` (which maps pixels to the viewport) and the Fit panel.
"""
import numpy as np

from . import points as point_service, proposals, visibility

#: Errors at or below this many pixels are green; red from ``BAD_PX`` (the panel's WORST_PX).
GOOD_PX = 1.0
BAD_PX = 3.0


def error_colour(error_px, good=GOOD_PX, bad=BAD_PX):
    """RGBA from green (<= ``good``) through yellow to red (>= ``bad``), linear in between."""
    s = float(np.clip((error_px - good) / max(bad - good, 1e-12), 0.0, 1.0))
    return (min(1.0, 2.0 * s), min(1.0, 2.0 * (1.0 - s)), 0.0, 1.0)


def error_lines(photo, points3d):
    """[(clicked pixel (2,), reprojected pixel (2,), rgba, error px, name)] for the fit-worthy
    points of a fitted ``photo`` whose feature has a fitted 3D position ({name: (3,)})."""
    camera = proposals.photo_camera(photo)
    if camera is None:
        return []
    placed = point_service.fit_points(photo)
    names = [n for n in placed if n in points3d]
    if not names:
        return []
    uv = visibility.project(*camera, np.array([points3d[n] for n in names]))
    out = []
    for name, reprojected in zip(names, uv):
        if not np.isfinite(reprojected).all():
            continue
        error = float(np.linalg.norm(reprojected - placed[name]))
        out.append((placed[name], reprojected, error_colour(error), error, name))
    return out


def worst_points(photo_set, count=5):
    """[(error px, photo index, feature name)] of the ``count`` largest point errors of the set
    (from the last fit, ``point.error_px``), largest first."""
    found = [(p.error_px, i, p.name) for i, photo in enumerate(photo_set.photos)
             for p in photo.points if p.error_px >= 0 and p.source in point_service.FIT_SOURCES]
    return sorted(found, key=lambda e: (-e[0], e[1], e[2]))[:count]
