"""Regions of the face: the midline plane and the left/right split of an expression.

Animators control an asymmetric expression with two keys, ``smile_L`` and ``smile_R``, each the
expression confined to one side of the face with a soft blend across the midline. With
displacements D = E - N (expression minus neutral), the split keys are

    D_L = w D,    D_R = (1 - w) D,    so that D_L + D_R = D exactly,

with w the smoothstep of the signed distance d of each vertex from the midline plane,

    t = clip(1/2 + d / width, 0, 1),    w = t^2 (3 - 2 t),

d > 0 on the person's left. w is 1/2 on the plane and reaches 0 and 1 at half the falloff
``width`` on either side; its derivative is 0 there, so the keys have no crease. (A smoothstep
falloff is the usual choice in facial rigging for a "split" blendshape.)

The midline plane comes from the left/right feature pairs of a head (``eye_outer_l`` /
``eye_outer_r``, ...; names paired by their ``_l`` / ``_r`` ending, or by ``left`` / ``right``):
for mirror-symmetric pairs (L_i, R_i) the plane bisects every pair, so its normal is the mean of
L_i - R_i, normalised, and it passes through the mean of the midpoints (L_i + R_i) / 2.
"""
import numpy as np

__all__ = ["mirror_name", "feature_pairs", "midline_plane", "split_weights"]


def mirror_name(name):
    """The name of the mirrored feature (``eye_outer_l`` <-> ``eye_outer_r``), or None."""
    for a, b in (("_l", "_r"), ("_left", "_right")):
        if name.endswith(a):
            return name[:-len(a)] + b
        if name.endswith(b):
            return name[:-len(b)] + a
    for a, b in (("left_", "right_"),):
        if name.startswith(a):
            return b + name[len(a):]
        if name.startswith(b):
            return a + name[len(b):]
    return None


def feature_pairs(sides):
    """[(left name, right name)] of the features with a ``side`` ({name: "left"/"right"/...})
    whose mirrored name has the other side."""
    pairs = []
    for name, side in sides.items():
        if side != "left":
            continue
        other = mirror_name(name)
        if other is not None and sides.get(other) == "right":
            pairs.append((name, other))
    return sorted(pairs)


def midline_plane(left, right):
    """The plane bisecting the pairs: ``(point (3,), unit normal (3,) toward the left)``.

    Parameters
    ----------
    left, right : (P, 3) array_like
        The positions of the pairs' left and right features, in the same order (P >= 1).
    """
    left = np.asarray(left, dtype=np.float64).reshape(-1, 3)
    right = np.asarray(right, dtype=np.float64).reshape(-1, 3)
    if len(left) == 0 or len(left) != len(right):
        raise ValueError("the midline needs at least one left/right pair of equal counts")
    normal = np.mean(left - right, axis=0)
    length = np.linalg.norm(normal)
    if length <= 0:
        raise ValueError("the left and right features coincide: no midline")
    return np.mean((left + right) / 2.0, axis=0), normal / length


def split_weights(vertices, point, normal, width):
    """w in [0, 1] per vertex: the share of the left key (the right key's is 1 - w).

    Parameters
    ----------
    vertices : (N, 3) array_like
    point, normal : (3,) array_like
        The midline plane; ``normal`` points to the person's left (need not be unit).
    width : float
        The falloff's full width across the plane (same units as the vertices), > 0.
    """
    if not width > 0:
        raise ValueError(f"the falloff width must be positive, got {width}")
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    d = (np.asarray(vertices, dtype=np.float64).reshape(-1, 3) - np.asarray(point, dtype=np.float64)) @ n
    t = np.clip(0.5 + d / float(width), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)
