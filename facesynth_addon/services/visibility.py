"""Which features a photo shows: the placement tool advances only to those (issue 14).

With a fit, a feature is visible in a photo when its fitted 3D position projects inside the
photo and its surface faces the photo's camera: with X the feature, n the head's vertex normal
at its bound vertex and C = -R^T t the camera centre (x_c = R X + t, FORMATS.md), visible iff

    n . (C - X) > FACING_COS |C - X|    and    0 <= u < width, 0 <= v < height.

Without a fit (or for a feature without a 3D position) the photo's *view side* decides: a
profile shows the person's left or right side only, and features of the other side are not
visible; a frontal photo shows every feature. How a profile is recognised:

- fitted: from the camera, the direction d = (C - m) / |C - m| from the midline plane's point m
  towards the camera against the plane's normal n_m (towards the person's left,
  ``core.regions.midline_plane``): d . n_m > PROFILE_COS is a left profile, < -PROFILE_COS a
  right profile; it is frontal (for mirroring) within FRONTAL_SIN of the plane;
- not fitted: from the photo's name, a word "left" / "right" in it ("left.png",
  "profile_right.jpg"; the person's side the camera is on, as FORMATS.md's feature sides); any
  other name is frontal.
"""
import re

import numpy as np

#: A surface turned away by more than ~84 degrees from the camera is not clicked on.
FACING_COS = 0.1
#: A camera more than ~37 degrees from the face's front (0.6 = sin 37 towards one side) is a profile.
PROFILE_COS = 0.6
#: A camera within ~20 degrees of the face's front (0.34 = sin 20) is frontal: mirroring across
#: the midline seen in the photo needs a nearly straight-on view.
FRONTAL_SIN = 0.34

_NAME_SIDE = re.compile(r"(?<![a-z])(left|right)(?![a-z])")


def camera_centre(R, t):
    """C = -R^T t of a camera x_c = R X + t."""
    R = np.asarray(R, dtype=np.float64).reshape(3, 3)
    return -R.T @ np.asarray(t, dtype=np.float64).reshape(3)


def project(R, t, focal_px, principal_point, X):
    """Pixels (N, 2) of points X (N, 3): u = f x_c / z_c + c (FORMATS.md, y down); rows behind
    the camera are NaN."""
    R = np.asarray(R, dtype=np.float64).reshape(3, 3)
    Xc = np.asarray(X, dtype=np.float64).reshape(-1, 3) @ R.T + np.asarray(t, dtype=np.float64).reshape(3)
    out = np.full((len(Xc), 2), np.nan)
    front = Xc[:, 2] > 1e-12
    out[front] = focal_px * Xc[front, :2] / Xc[front, 2:3] + np.asarray(principal_point, dtype=np.float64)
    return out


def side_from_name(name):
    """"left" / "right" when the photo's name says it is a profile of that side, else None."""
    found = _NAME_SIDE.findall(str(name).lower().replace("-", "_"))
    sides = set(found)
    return found[0] if len(sides) == 1 else None


def sideways(R, t, midline_point, midline_normal):
    """s = d . n_m: the sine of the camera's angle from the midline plane (+ on the left)."""
    d = camera_centre(R, t) - np.asarray(midline_point, dtype=np.float64)
    length = np.linalg.norm(d)
    n = np.asarray(midline_normal, dtype=np.float64)
    return float(np.dot(d / length, n / np.linalg.norm(n))) if length > 0 else 0.0


def side_from_camera(R, t, midline_point, midline_normal, cos=PROFILE_COS):
    """"left" / "right" for a camera looking at that side of the face, None for a frontal one."""
    s = sideways(R, t, midline_point, midline_normal)
    return "left" if s > cos else ("right" if s < -cos else None)


def frontal_by_camera(R, t, midline_point, midline_normal, sin=FRONTAL_SIN):
    """True for a camera within ~20 degrees of straight in front of the face."""
    return abs(sideways(R, t, midline_point, midline_normal)) < sin


def visible_by_side(sides, view_side):
    """Names (of ``sides``, {name: side}) a photo of ``view_side`` shows: all when frontal
    (None), else all but the other side's."""
    if view_side not in ("left", "right"):
        return set(sides)
    other = "right" if view_side == "left" else "left"
    return {n for n, s in sides.items() if s != other}


def visible_by_fit(points3d, normals, R, t, focal_px, principal_point, width, height, cos=FACING_COS):
    """Names of ``points3d`` ({name: (3,)}) inside the photo and facing its camera (``normals``
    {name: (3,)}: a name without a normal counts as facing)."""
    names = list(points3d)
    if not names:
        return set()
    X = np.array([points3d[n] for n in names], dtype=np.float64).reshape(-1, 3)
    uv = project(R, t, focal_px, principal_point, X)
    inside = np.isfinite(uv).all(axis=1) & (uv[:, 0] >= 0) & (uv[:, 0] < width) & (uv[:, 1] >= 0) \
        & (uv[:, 1] < height)
    C = camera_centre(R, t)
    out = set()
    for k, name in enumerate(names):
        if not inside[k]:
            continue
        n = normals.get(name)
        if n is not None:
            v = C - X[k]
            if np.dot(n, v) <= cos * np.linalg.norm(v) * max(np.linalg.norm(n), 1e-12):
                continue
        out.add(name)
    return out


def next_visible(order, active, placed, visible):
    """The index in ``order`` (feature names) of the first feature after ``active`` (wrapping
    round, ``active`` itself last) that is not in ``placed`` and is in ``visible``; None when
    every visible feature is placed."""
    n = len(order)
    for step in range(1, n + 1):
        k = (active + step) % n
        if order[k] not in placed and order[k] in visible:
            return k
    return None
