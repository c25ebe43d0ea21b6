"""The default generic head, built procedurally from anthropometric averages.

FaceSynth fits a *generic* face mesh to a person's photographs (Pighin et al. 1998, section 3:
"we start with a generic face model" and deform it by scattered-data interpolation of the
fitted feature points). This module makes that generic mesh with code, so that nothing is
downloaded and no mesh from elsewhere is needed.

Construction
------------
1. A parameter plane (s, z): ``s`` is the arc length around the head along a reference
   horizontal section (s = 0 at the front midline, s > 0 toward the person's left, +X) and
   ``z`` the height. The skin is a quad grid on this plane, periodic in ``s``, open at the
   bottom of the neck and closed at the top by a Coons patch (the crown).
2. Blocks of grid cells are cut out around each eye, the mouth and each nostril and refilled
   with concentric rings of quads that run from the block's rectangular border to an
   elliptic opening: the edge loops that follow orbicularis oculi and orbicularis oris.
   Eye and mouth rings end in openings (the lid margins and the lips, whose upper and lower
   vertices are separate, so the mouth can open); nostril rings end in a blind cavity.
3. Every parameter point is lifted to 3D by a smooth analytic head: superelliptic horizontal
   sections whose half-width, front depth and back depth vary with height (PCHIP splines
   through the anthropometric levels below), plus local relief for the nose, brow ridges,
   eye sockets, cheekbones, lips, chin and ears.

The face (the front part of the grid and all the rings in it) is mapped to the UV square
with one uniform scale and takes more than half of it; the rest of the scalp and neck and
the crown have their own islands.

4. After the skin's vertices, faces and UVs (so that every id the bindings use stays valid), two
   eyeballs (24 mm quad spheres resting behind the lids) and a backing sheet behind the lips
   close the openings for new views (issue 15). Their UV islands fill the scalp island's empty
   rectangle (where the face would be in its (z, s) map): each eyeball's front cap a disc,
   its back a small disc, the backing a strip. ``core/data/generic_head_parts.json`` lists
   them; a fit keeps the eyeballs rigid (``core.head_parts``).

Sides: "left" and "right" are always the photographed person's own (the left eye is on the
right of a frontal photo), in feature names (``_l`` / ``_r``), ``side`` and descriptions.

Axes and units: Blender's, Z up, the face looking toward -Y, the person's left at +X;
centimetres. The origin is on the midline, level with the inner eye corners (endocanthion),
above the ear openings (y = 0 is the tragion's plane).

Sources of the proportions
--------------------------
Farkas, L. G. (ed.), *Anthropometry of the Head and Face*, 2nd ed., Raven Press, 1994,
norms for North American Caucasian young adults. ``FARKAS_CM`` holds the average of the
male and female means, rounded to a millimetre (e.g. exocanthion-exocanthion 8.9 cm,
cheilion-cheilion 5.2 cm, alare-alare 3.3 cm, nasion-subnasale 5.2 cm, subnasale-stomion
2.1 cm, nasion-gnathion 11.7 cm, ear length 6.1 cm). They are the commonly quoted values and
were not re-read from the printed tables when this module was written: correct them here if
they differ, and the head, its feature bindings and ``core/data`` follow on a rebuild.
Depths (how far features stand forward of the ears) and the shape of the relief between
landmarks (superellipses, Gaussian bumps) are our own modelling choices, checked against the
ICT-FaceKit neutral head by ``tests/core/test_generic_head.py`` (median distance after the
landmark RBF about 1 mm) but not fitted to it.

Examples
--------
>>> head = build_generic_head()
>>> 5000 <= head.mesh.n_vertices <= 20000
True
>>> sorted(head.openings)
['eye_l', 'eye_r', 'mouth']
"""
from dataclasses import dataclass, field
import functools
import pathlib

import numpy as np

DATA_DIR = pathlib.Path(__file__).resolve().parent / "data"
GENERIC_HEAD_OBJ = DATA_DIR / "generic_head.obj"
GENERIC_HEAD_LANDMARKS = DATA_DIR / "generic_head_landmarks.json"
GENERIC_HEAD_IBUG68 = DATA_DIR / "generic_head_ibug68.json"
FEATURES_JSON = DATA_DIR / "features.json"
GENERIC_HEAD_PARTS = DATA_DIR / "generic_head_parts.json"
# Decimals the stored mesh's positions (cm) and UVs are rounded to; a stored file may differ from
# a fresh build by one unit in that last digit (another processor's last bits can round the other
# way), so ``stale_files`` accepts 1.5 units and no more.
VERTEX_DECIMALS = 5
UV_DECIMALS = 7

# Farkas (1994) adult means, (male + female) / 2, centimetres. Names follow Farkas's landmarks:
# ex exocanthion, en endocanthion, ch cheilion, al alare, n nasion, sn subnasale, sto stomion,
# gn gnathion, prn pronasale, eu euryon, g glabella, op opisthocranion, zy zygion, go gonion,
# tr trichion, v vertex, ls/li labrale superius/inferius, ps/pi palpebrale superius/inferius.
FARKAS_CM = {
    "ex_ex": 8.9,        # biocular width
    "en_en": 3.25,       # intercanthal width
    "ps_pi": 1.05,       # eye fissure height
    "ch_ch": 5.2,        # mouth width
    "al_al": 3.3,        # nose width
    "n_sn": 5.2,         # nose height
    "sn_prn": 2.0,       # nasal tip protrusion
    "sn_sto": 2.1,       # upper lip height
    "ls_sto": 0.85,      # upper vermilion height
    "sto_li": 0.9,       # lower vermilion height
    "sto_sl": 1.9,       # lower lip height (stomion - sublabiale)
    "n_gn": 11.7,        # face height
    "tr_n": 6.0,         # forehead height
    "v_gn": 22.4,        # head height (vertex - gnathion)
    "eu_eu": 14.8,       # head width
    "g_op": 19.2,        # head length
    "zy_zy": 13.4,       # face width
    "go_go": 9.6,        # mandible width
    "ear_length": 6.1,   # superaurale - subaurale
    "ear_width": 3.3,    # preaurale - postaurale
    "ear_protrusion": 1.8,
    "neck_width": 11.4,
}
F = FARKAS_CM

# Heights (z) of the midline levels, from the endocanthion level (z = 0) and the Farkas figures.
Z_N = 0.9                                   # nasion, about 9 mm above the eye corners
Z_SN = Z_N - F["n_sn"]                      # subnasale
Z_PRN = Z_SN + 1.1                          # pronasale, the nose tip
Z_STO = Z_SN - F["sn_sto"]                  # stomion
Z_GN = Z_N - F["n_gn"]                      # gnathion / menton
Z_TR = Z_N + F["tr_n"]                      # trichion (hairline)
Z_V = Z_GN + F["v_gn"]                      # vertex, top of the head
Z_BROW = 2.0                                # eyebrow centre
Z_NECK = -20.0                              # bottom of the neck (an opening)
Z_TOP = 8.5                                 # where the side grid meets the crown patch
EYE_X = (F["en_en"] + (F["ex_ex"] - F["en_en"]) / 2) / 2   # eye centre, |x|
EYE_HALF_W = (F["ex_ex"] - F["en_en"]) / 4                   # half fissure length
MOUTH_HALF_W = F["ch_ch"] / 2
CANTHAL_TILT = 4.0      # degrees: the outer eye corners sit a little higher than the inner ones

# Superelliptic horizontal sections. For height z: half-width a (at the ears' plane), front
# depth bf (midline, without relief, from the tragion plane), back depth bb, and the
# exponent nf of the front half (flatter than an ellipse across the face).
_SECTION_KNOTS = {
    #        z:     a      bf     bb    nf
    Z_NECK:      (5.7,   5.1,   5.6,  2.1),
    -15.0:       (5.6,   5.0,   5.3,  2.1),
    -13.0:       (5.5,   5.6,   5.2,  2.0),
    -12.0:       (5.5,   6.6,   5.2,  1.85),
    Z_GN - 0.4:  (5.55,  8.3,   5.3,  1.7),
    Z_GN + 0.4:  (5.65,  9.4,   5.5,  1.75),
    -8.5:        (6.1,   9.9,   6.0,  2.1),
    Z_STO:       (6.6,   10.2,  6.5,  2.2),
    Z_SN:        (7.1,   10.2,  7.1,  2.3),
    -2.0:        (7.4,   10.0,  7.9,  2.4),
    0.0:         (7.5,   9.9,   8.5,  2.4),
    Z_BROW:      (7.5,   10.45, 9.0,  2.4),
    4.5:         (7.4,   10.2,  9.3,  2.3),
    Z_TR:        (7.0,   9.6,   8.9,  2.2),
    Z_TOP:       (6.2,   8.5,   7.7,  2.1),
}


def landmarks_or_default(given, vertices, mesh_source):
    """The landmarks.json a command binds the features with: ``given`` when there is one, else the
    default head's own when ``vertices`` are (a fit of) the default head; otherwise an
    ``InputError`` naming ``mesh_source``, since those bindings fit no other mesh."""
    if given is not None:
        return str(given)
    from .errors import InputError
    from .head_parts import parts_if_default_head

    if parts_if_default_head(vertices) is None:
        raise InputError("not a fit of the default head: give --landmarks, the landmarks.json its fit was given",
                         source=str(mesh_source))
    return str(GENERIC_HEAD_LANDMARKS)


@functools.lru_cache(maxsize=1)
def _section_splines():
    from scipy.interpolate import PchipInterpolator

    z = np.array(sorted(_SECTION_KNOTS))
    values = np.array([_SECTION_KNOTS[k] for k in z])
    return [PchipInterpolator(z, values[:, k], extrapolate=True) for k in range(4)]


def _section(z):
    a, bf, bb, nf = (f(z) for f in _section_splines())
    return a, bf, bb, nf


def _base_radius(theta, z):
    """Distance of the base head from the vertical axis at angle ``theta`` (0 = front, -Y;
    pi/2 = the person's left, +X) and height ``z``: |x/a|^n + |y/b|^n = 1."""
    a, bf, bb, nf = _section(z)
    s, c = np.abs(np.sin(theta)), np.cos(theta)
    front = c >= 0
    n = np.where(front, nf, 2.0)
    b = np.where(front, bf, bb)
    term = (s / a) ** n + (np.abs(c) / b) ** n
    return term ** (-1.0 / n)


def _bump(x, z, cx, cz, sx, sz):
    return np.exp(-((x - cx) / sx) ** 2 - ((z - cz) / sz) ** 2)


def _smoothstep(e0, e1, x):
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def _nose_relief(x, z):
    """Nose above the base face: dorsum from the nasion to the tip, alae, columella."""
    ax = np.abs(x)
    # Height profile along the midline (cm above the base), through n, tip and sn.
    zk = np.array([Z_N + 0.8, Z_N, -1.0, Z_PRN + 0.4, Z_PRN, Z_SN + 0.35, Z_SN])
    hk = np.array([0.0, 0.45, 1.2, 2.05, 2.2, 1.0, 0.0])
    wn = np.array([0.7, 0.6, 0.6, 0.8, 0.9, 0.8, 0.7])        # the ridge's half-width ...
    ww = np.array([1.3, 1.4, 1.7, 1.8, 1.6, 1.3, 1.0])        # ... and the side walls'
    inside = (z <= zk[0]) & (z >= zk[-1])
    h = np.interp(-z, -zk, hk) * inside
    ridge = np.clip(1 - (ax / np.interp(-z, -zk, wn)) ** 2, 0, None) ** 2
    walls = np.clip(1 - (ax / np.interp(-z, -zk, ww)) ** 2, 0, None) ** 2
    dorsum = h * (0.45 * ridge + 0.55 * walls)
    # Alae: the wings of the nose either side of the tip, merged by a smooth maximum.
    al_x = F["al_al"] / 2 - 0.45
    alae = 1.15 * _bump(ax, z, al_x, Z_SN + 0.6, 0.55, 0.55)
    k = 8.0
    top = np.maximum(dorsum, alae)
    merged = top + np.log(np.exp(k * (dorsum - top)) + np.exp(k * (alae - top))) / k - np.log(2) / k
    return np.maximum(merged, 0) + 0.35 * _bump(ax, z, 0.0, -1.0, 0.9, 1.6)


def _face_relief(x, z):
    """Local relief of the face (cm, outward), as a function of frontal position."""
    ax = np.abs(x)
    r = _nose_relief(x, z)
    # Eye sockets and the eyeballs in them.
    r -= 1.05 * _bump(ax, z, EYE_X, 0.15, 1.9, 1.35)
    r += 0.55 * _bump(ax, z, EYE_X, 0.0, 1.15, 0.7)
    # Brow ridges and cheekbones.
    r += 0.25 * _bump(ax, z, EYE_X - 0.5, Z_BROW - 0.1, 1.8, 0.7)
    r += 0.3 * _bump(ax, z, EYE_X + 1.2, -2.2, 1.5, 1.1)
    # Lips, philtrum, labiomental fold, chin.
    # The lips: raised along the vermilion, between the lip line and the stomion, tapering
    # into the corners (heights from the vermilion border, _lip_line).
    t = np.clip(1 - (ax / (MOUTH_HALF_W * 1.02)) ** 2, 0, 1)
    for side, amp in ((1, 0.55), (-1, 0.5)):
        height = (F["ls_sto"] if side > 0 else F["sto_li"]) * t ** (0.6 if side > 0 else 0.8)
        centre = Z_STO + side * height * 0.55
        sigma = 0.25 + 0.45 * height
        r += amp * t ** 0.35 * np.exp(-((z - centre) / sigma) ** 2)
    r -= 0.25 * _bump(ax, z, 0.0, Z_STO - F["sto_sl"], 2.0, 0.45)
    r += 0.45 * _bump(ax, z, 0.0, Z_GN + 1.2, 1.8, 0.9)
    r -= 0.2 * _bump(ax, z, MOUTH_HALF_W + 0.2, Z_STO, 0.5, 0.6)   # mouth corners (modiolus)
    # Fade to nothing toward the sides of the head.
    return r * (1 - _smoothstep(6.0, 7.5, ax))


EAR_Y, EAR_Z = 1.2, -0.6      # ear centre: behind the tragion, from brow level to nose base


def head_surface(theta, z):
    """3D points of the head's skin, without the ears, for angles ``theta`` and heights ``z``.

    ``theta`` is measured around the vertical axis from the front (-Y) toward the person's
    left (+X); returns (N, 3) Blender coordinates in cm. The ears are flaps that
    ``build_generic_head`` adds on rings of their own (``EAR_FLAP``).
    """
    theta = np.asarray(theta, dtype=np.float64)
    z = np.asarray(z, dtype=np.float64)
    r = _base_radius(theta, z)
    s, c = np.sin(theta), np.cos(theta)
    xb = r * s
    r = r + _face_relief(xb, z) * (c > 0) * np.clip(c * 3, 0, 1)
    return np.column_stack([r * s, -r * c, z])


# --------------------------------------------------------------------------------------
# The parameter grid


def _spacing_positions(lo, hi, knots):
    """Positions from lo to hi with a spacing that varies piecewise-linearly: ``knots`` =
    [(position, spacing), ...]. Returns increasing positions starting at lo, ending at hi."""
    xs = np.array([k[0] for k in knots], dtype=float)
    hs = np.array([k[1] for k in knots], dtype=float)
    grid = np.linspace(lo, hi, 4001)
    density = 1.0 / np.interp(grid, xs, hs)
    cum = np.concatenate([[0], np.cumsum((density[1:] + density[:-1]) / 2 * np.diff(grid))])
    n = max(int(round(cum[-1])), 1)
    return np.interp(np.linspace(0, cum[-1], n + 1), cum, grid)


@functools.lru_cache(maxsize=1)
def _arc_table():
    """Arc length s(theta) around the reference section at z = 0 (theta in [-pi, pi])."""
    theta = np.linspace(-np.pi, np.pi, 4001)
    p = head_surface(theta, np.zeros_like(theta))[:, :2]
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    s -= np.interp(0.0, theta, s)
    return theta, s


def theta_of_s(s):
    theta, ss = _arc_table()
    return np.interp(s, ss, theta)


def s_of_x(x, z=0.0):
    """Parameter ``s`` of the point of the front of the face at frontal position x, height z."""
    theta = np.linspace(-1.25, 1.25, 2001)     # the front, short of the ears
    xs = np.maximum.accumulate(head_surface(theta, np.full_like(theta, z))[:, 0])
    t = np.interp(x, xs, theta)
    th, ss = _arc_table()
    return np.interp(t, th, ss)


@dataclass
class _Hole:
    name: str
    centre: tuple          # (s, z) of the opening's centre
    block: tuple           # (s0, s1, z0, z1) the cells cut out
    ellipse: tuple         # (half-width, half-height) of the opening in the (s, z) plane
    rings: int             # rings from the block's border to the opening
    inner: list            # further rings into the opening: [(depth cm, shrink), ...]
    close: bool            # True: end in a blind cavity (a fan), False: leave an opening
    upper_weight: float = 1.0   # shape of the opening's upper half (eyelid arch)
    flap: list = None           # ears: [(radius, height), ...] rings of a flap standing out
    tilt: float = 0.0           # degrees the opening turns counter-clockwise in (s, z)


@dataclass
class GenericHead:
    """The generic head: an ``ObjMesh`` plus what is known about its parts.

    Attributes
    ----------
    mesh : core.obj.ObjMesh
        Vertices (cm, Blender axes), quads (and a few triangles), one UV map.
    landmarks : dict[str, int]
        The default feature set's vertex bindings (``landmarks.json``).
    ibug68 : dict[str, int]
        300-W 68-point bindings, names ``ibug_01`` .. ``ibug_68`` (the jaw line 1-17 as the
        frontal outline).
    openings : dict[str, list[list[int]]]
        For each opening (eyes, mouth), its rings of vertex indices from the block border
        inward; the last ring is the opening's boundary.
    face_region : (F,) bool
        Faces of the face's UV island.
    params : (N, 2) float
        Each vertex's (s, z) parameter (NaN for the crown patch).
    nostrils, ring_params, grid
        The nostrils' rings; for each cut-out block, the ring vertices' angles and rings;
        the grid's (columns s, rows z, vertex ids).
    """

    mesh: object
    landmarks: dict
    ibug68: dict
    openings: dict
    face_region: np.ndarray
    params: np.ndarray
    nostrils: dict = field(default_factory=dict)
    ring_params: dict = field(default_factory=dict)
    grid: tuple = None
    n_skin: int = None
    parts: dict = None


FACE_S = 8.2                 # the face island spans s in [-FACE_S, FACE_S] ...
FACE_Z0 = -12.6              # ... and z from under the chin to the top of the side grid


def _holes():
    ex = s_of_x(EYE_X, 0.0)
    mx = s_of_x(MOUTH_HALF_W, Z_STO)
    nose_s = s_of_x(0.62, Z_SN + 0.35)
    ear_s = _s_of_side_y(EAR_Y, EAR_Z)
    ry, rz = F["ear_width"] / 2, F["ear_length"] / 2
    return [
        _Hole("eye_r", (-ex, 0.05), (-ex - 2.55, -ex + 2.35, -1.9, 1.75),
              (EYE_HALF_W * 1.03, F["ps_pi"] / 2), 5, [(0.25, 0.96), (0.55, 0.9)], False, 1.25,
              tilt=-CANTHAL_TILT),
        _Hole("eye_l", (ex, 0.05), (ex - 2.35, ex + 2.55, -1.9, 1.75),
              (EYE_HALF_W * 1.03, F["ps_pi"] / 2), 5, [(0.25, 0.96), (0.55, 0.9)], False, 1.25,
              tilt=CANTHAL_TILT),
        _Hole("mouth", (0.0, Z_STO), (-mx - 1.3, mx + 1.3, Z_STO - 1.55, Z_STO + 1.75),
              (mx * 1.0, 0.05), 6, [(0.35, 0.97), (0.8, 0.93)], False, 1.0),
        _Hole("nostril_r", (-nose_s, Z_SN + 0.35), (-nose_s - 0.4, -nose_s + 0.4, Z_SN - 0.05, Z_SN + 0.75),
              (0.27, 0.19), 1, [(0.22, 0.7)], True, 1.0),
        _Hole("nostril_l", (nose_s, Z_SN + 0.35), (nose_s - 0.4, nose_s + 0.4, Z_SN - 0.05, Z_SN + 0.75),
              (0.27, 0.19), 1, [(0.22, 0.7)], True, 1.0),
    ] + [
        _Hole(f"ear_{side}", (sign * ear_s, EAR_Z),
              (sign * ear_s - ry - 0.5, sign * ear_s + ry + 0.5, EAR_Z - rz - 0.5, EAR_Z + rz + 0.5),
              (0.7 * ry, 0.7 * rz), 2, [], True, 1.0, flap=EAR_FLAP)
        for side, sign in (("r", -1.0), ("l", 1.0))
    ]


# The ear as a flap (radius as a fraction of the ear's half-width/half-length, height above
# the side of the head in cm): out from the attachment to the rim (helix), back in over the
# antihelix into the hollow (concha); the flap ends in the ear opening.
EAR_FLAP = [(0.8, 0.3), (0.93, 0.85), (1.0, 1.4), (0.99, 1.75), (0.92, 1.7), (0.8, 1.35),
            (0.63, 1.1), (0.45, 0.75), (0.27, 0.4)]


def _s_of_side_y(y, z):
    """Parameter ``s`` (> 0, the person's left) of the point on the side of the head at y, z."""
    theta = np.linspace(0.5, 2.6, 2001)
    ys = np.maximum.accumulate(head_surface(theta, np.full_like(theta, z))[:, 1])
    t = np.interp(y, ys, theta)
    th, ss = _arc_table()
    return float(np.interp(t, th, ss))


def _snap(values, grid):
    return int(np.argmin(np.abs(grid - values)))


def _rect_loop(j0, j1, i0, i1):
    """Grid (row, col) pairs around a block of cells, counter-clockwise in (s, z)."""
    loop = [(j0, i) for i in range(i0, i1)]
    loop += [(j, i1) for j in range(j0, j1)]
    loop += [(j1, i) for i in range(i1, i0, -1)]
    loop += [(j, i0) for j in range(j1, j0, -1)]
    return loop


def _coons(bottom, top, left, right):
    """Transfinite (Coons) interpolation on an (A+1) x (B+1) grid from its four borders.

    bottom/top: (A+1, D) at b = 0 / b = B; left/right: (B+1, D) at a = 0 / a = A."""
    A, B = len(bottom) - 1, len(left) - 1
    u = np.linspace(0, 1, A + 1)[:, None, None]
    v = np.linspace(0, 1, B + 1)[None, :, None]
    C0, C1 = bottom[:, None, :], top[:, None, :]
    D0, D1 = left[None, :, :], right[None, :, :]
    P00, P10, P01, P11 = bottom[0], bottom[-1], top[0], top[-1]
    return ((1 - v) * C0 + v * C1 + (1 - u) * D0 + u * D1
            - ((1 - u) * (1 - v) * P00 + u * (1 - v) * P10 + (1 - u) * v * P01 + u * v * P11))


def build_generic_head(with_parts=True):
    """Build the default generic head (deterministic; a few seconds).

    ``with_parts=False`` leaves out the eyeballs and the mouth's backing (``_append_parts``),
    which come after the skin's vertices, faces and UVs: the skin alone, as before issue 15.

    Returns
    -------
    GenericHead
        ``.mesh`` is a ``core.obj.ObjMesh`` in cm, Blender axes; ``.landmarks`` the default
        features' vertex bindings; ``.openings`` the ring loops around the eyes and mouth.
    """
    from .obj import ObjMesh

    th, ss = _arc_table()
    L = ss[-1] - ss[0]
    half = L / 2
    face_front = s_of_x(6.8, 0.0)
    # Columns: fine across the face and around the ears, coarse at the back.
    ear_s = float(np.interp(np.pi / 2, th, ss)) + 1.0
    pos = _spacing_positions(0.0, half, [(0, 0.27), (face_front, 0.3), (face_front + 2.0, 0.42),
                                         (ear_s - 3.5, 0.42), (ear_s, 0.36), (ear_s + 3.5, 0.42),
                                         (ear_s + 6.0, 0.75), (half, 0.8)])
    cols = np.concatenate([-pos[-2:0:-1], pos])          # symmetric, s = half once (the back)
    NC = len(cols)
    rows = _spacing_positions(Z_NECK, Z_TOP, [(Z_NECK, 0.9), (-14.0, 0.6), (-12.5, 0.3),
                                              (Z_TOP - 1.5, 0.3), (Z_TOP, 0.4)])
    NR = len(rows) - 1

    holes = _holes()
    blocks = []
    for h in holes:
        s0, s1, z0, z1 = h.block
        i0, i1 = _snap(s0, cols), _snap(s1, cols)
        j0, j1 = _snap(z0, rows), _snap(z1, rows)
        i1 = max(i1, i0 + 2)
        j1 = max(j1, j0 + 2)
        blocks.append((j0, j1, i0, i1))

    alive = np.ones((NR + 1, NC), dtype=bool)
    cell = np.ones((NR, NC), dtype=bool)
    for (j0, j1, i0, i1), h in zip(blocks, holes):
        if not cell[j0:j1, i0:i1].all():
            raise RuntimeError(f"the {h.name} block overlaps another one")
        alive[j0 + 1:j1, i0 + 1:i1] = False
        cell[j0:j1, i0:i1] = False

    params = []          # (s, z) per vertex, NaN for the crown
    offsets3d = []       # extra displacement per vertex (cm, along an inward direction)
    inward_dir = []      # 0: none, 1: toward the axis, 2: up into the nose
    grid_id = -np.ones((NR + 1, NC), dtype=np.int64)
    for j in range(NR + 1):
        for i in range(NC):
            if alive[j, i]:
                grid_id[j, i] = len(params)
                params.append((cols[i], rows[j]))
                offsets3d.append(0.0)
                inward_dir.append(0)

    faces = []
    for j in range(NR):
        for i in range(NC):
            if cell[j, i]:
                i2 = (i + 1) % NC
                faces.append([grid_id[j, i], grid_id[j, i2], grid_id[j + 1, i2], grid_id[j + 1, i]])

    openings, nostrils, ring_params, flaps = {}, {}, {}, {}
    for h, (j0, j1, i0, i1) in zip(holes, blocks):
        border = [grid_id[j, i] for j, i in _rect_loop(j0, j1, i0, i1)]
        b = np.array([params[v] for v in border])
        cs, cz = h.centre
        hs = (cols[i1] - cols[i0]) / 2
        hz = (rows[j1] - rows[j0]) / 2
        mid = np.array([(cols[i0] + cols[i1]) / 2, (rows[j0] + rows[j1]) / 2])
        phi = np.arctan2((b[:, 1] - mid[1]) / hz, (b[:, 0] - mid[0]) / hs)
        A, Bh = h.ellipse
        up = np.sin(phi) > 0
        w = h.upper_weight
        bz = np.where(up, Bh * 2 * w / (1 + w), Bh * 2 / (1 + w))
        c_t, s_t = np.cos(np.radians(h.tilt)), np.sin(np.radians(h.tilt))
        ox, oz = A * np.cos(phi), bz * np.sin(phi)
        ox, oz = c_t * ox - s_t * oz, s_t * ox + c_t * oz
        e = np.column_stack([cs + ox, cz + oz])
        loops = [border]
        prev = border
        n_out = h.rings
        opening = e - np.array([cs, cz])
        inscribed = np.column_stack([0.94 * hs * np.cos(phi), 0.94 * hz * np.sin(phi)])
        for k in range(1, n_out + 1):
            # Ring k: from the block's border toward concentric ellipses (the sphincter
            # muscles' loops) that shrink from the block's inscribed ellipse to the opening.
            f = k / n_out
            g = f ** 0.85
            centre = mid + (np.array([cs, cz]) - mid) * g
            ellipse = centre + inscribed + (opening - inscribed) * g
            w = np.sqrt(f)
            p = b * (1 - w) + ellipse * w
            ring = list(range(len(params), len(params) + len(p)))
            params.extend(map(tuple, p))
            offsets3d.extend([0.0] * len(p))
            inward_dir.extend([0] * len(p))
            loops.append(ring)
        flap_vertices = []
        for ring_index, (radius, height) in enumerate(h.flap or []):
            shrink = 0.92 - 0.8 * ring_index / len(h.flap)
            p = np.array([cs, cz]) + (e - np.array([cs, cz])) * shrink
            ring = list(range(len(params), len(params) + len(p)))
            params.extend(map(tuple, p))
            offsets3d.extend([0.0] * len(p))
            inward_dir.extend([3] * len(p))
            flap_vertices.extend(zip(ring, phi, [radius] * len(p), [height] * len(p)))
            loops.append(ring)
        for depth, shrink in h.inner:
            p = np.array([cs, cz]) + (e - np.array([cs, cz])) * shrink
            ring = list(range(len(params), len(params) + len(p)))
            params.extend(map(tuple, p))
            offsets3d.extend([depth] * len(p))
            inward_dir.extend([2 if h.close else 1] * len(p))
            loops.append(ring)
        M = len(border)
        for outer, inner in zip(loops[:-1], loops[1:]):
            for m in range(M):
                m2 = (m + 1) % M
                faces.append([outer[m], outer[m2], inner[m2], inner[m]])
        if h.close:
            c = len(params)
            params.append((cs, cz))
            if h.flap:
                offsets3d.append(0.0)
                inward_dir.append(3)
                flap_vertices.append((c, 0.0, 0.0, 0.2))
                flaps[h.name] = flap_vertices
            else:
                offsets3d.append(h.inner[-1][0] + 0.2)
                inward_dir.append(2)
            last = loops[-1]
            for m in range(M):
                faces.append([last[m], last[(m + 1) % M], c])
            nostrils[h.name] = loops
        else:
            openings[h.name] = loops
        ring_params[h.name] = (phi, loops)

    params = np.array(params, dtype=np.float64)
    n_side = len(params)
    theta = theta_of_s(params[:, 0])
    verts = head_surface(theta, params[:, 1])
    off = np.array(offsets3d)
    kind = np.array(inward_dir)
    radial = np.column_stack([np.sin(theta), -np.cos(theta), np.zeros_like(theta)])
    verts[kind == 1] -= radial[kind == 1] * off[kind == 1, None]
    nose_in = np.array([0.0, 0.45, 1.0]) / np.linalg.norm([0.0, 0.45, 1.0])
    verts[kind == 2] += nose_in[None, :] * off[kind == 2, None]
    # Ear flaps, in the frame of the side of the head at the ear's centre.
    ry, rz = F["ear_width"] / 2, F["ear_length"] / 2
    for h in holes:
        if not h.flap:
            continue
        cs, cz = h.centre
        eps = 1e-3
        c3, cs3, cz3 = head_surface(theta_of_s(np.array([cs, cs + eps, cs])), np.array([cz, cz, cz + eps]))
        t_s = (cs3 - c3) / np.linalg.norm(cs3 - c3)
        t_z = cz3 - c3
        t_z -= t_s * (t_z @ t_s)
        t_z /= np.linalg.norm(t_z)
        normal = np.cross(t_s, t_z)
        back = np.sign(cs)              # +s is toward the back on the left ear, the front on the right
        for vid, ph, radius, height in flaps[h.name]:
            tilt = 0.45 + 0.55 * _smoothstep(-1.0, 1.0, back * np.cos(ph))
            # wider at the top than at the lobe, its long axis leaning back by 15 degrees
            a_s, a_z = ry * np.cos(ph) * (0.85 + 0.15 * np.sin(ph)), rz * np.sin(ph)
            lean = np.radians(15.0) * back
            a_s, a_z = a_s * np.cos(lean) + a_z * np.sin(lean), -a_s * np.sin(lean) + a_z * np.cos(lean)
            verts[vid] = c3 + radius * (a_s * t_s + a_z * t_z) + normal * height * tilt

    # The crown: a Coons patch on the top row of the side grid, lifted into a dome.
    top_ids = grid_id[NR]
    A_cap = 2 * int(round(NC * 0.105))          # even: a row of the crown on the midline
    B_cap = NC // 2 - A_cap
    c0 = int(np.argmin(np.abs(cols))) - A_cap // 2
    loop_idx = [(c0 + k) % NC for k in range(NC)]
    top = verts[top_ids[loop_idx]]
    front = top[0:A_cap + 1]
    leftside = top[A_cap:A_cap + B_cap + 1]
    back = top[A_cap + B_cap:2 * A_cap + B_cap + 1][::-1]
    rightside = np.vstack([top[2 * A_cap + B_cap:], top[:1]])[::-1]
    xy = _coons(front[:, :2], back[:, :2], rightside[:, :2], leftside[:, :2])
    u = np.linspace(0, 1, A_cap + 1)[:, None]
    v = np.linspace(0, 1, B_cap + 1)[None, :]
    wdome = (1 - (2 * u - 1) ** 2) * (1 - (2 * v - 1) ** 2)
    # An ellipsoidal cap: the side grid stops where the skull's section is 0.82 of its widest.
    c_dome = (Z_V - Z_TOP) / (1 - np.sqrt(1 - 0.82 ** 2))
    zc = Z_V - c_dome + c_dome * np.sqrt(1 - 0.82 ** 2 * (1 - np.clip(wdome, 0, 1)))
    cap_id = -np.ones((A_cap + 1, B_cap + 1), dtype=np.int64)
    for a in range(A_cap + 1):
        cap_id[a, 0] = top_ids[loop_idx[a]]
        cap_id[a, B_cap] = top_ids[loop_idx[(2 * A_cap + B_cap - a) % NC]]
    for bb in range(B_cap + 1):
        cap_id[A_cap, bb] = top_ids[loop_idx[A_cap + bb]]
        cap_id[0, bb] = top_ids[loop_idx[(2 * A_cap + 2 * B_cap - bb) % NC]]
    new = []
    for a in range(1, A_cap):
        for bb in range(1, B_cap):
            cap_id[a, bb] = n_side + len(new)
            new.append([xy[a, bb, 0], xy[a, bb, 1], zc[a, bb]])
    verts = np.vstack([verts, np.array(new)])
    n_faces_side = len(faces)
    for a in range(A_cap):
        for bb in range(B_cap):
            faces.append([cap_id[a, bb], cap_id[a + 1, bb], cap_id[a + 1, bb + 1], cap_id[a, bb + 1]])
    all_params = np.vstack([params, np.full((len(new), 2), np.nan)])

    # UVs, per corner. Face island: one uniform scale of the (s, z) plane.
    sizes = np.array([len(f) for f in faces])
    face_offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    face_vertices = np.array([v for f in faces for v in f], dtype=np.int64)
    face_of_corner = np.repeat(np.arange(len(faces)), sizes)
    P = all_params[face_vertices]
    k_face = 0.96 / (Z_TOP - FACE_Z0)
    side = np.arange(len(faces)) < n_faces_side
    with np.errstate(invalid="ignore"):
        ok = (np.abs(P[:, 0]) <= FACE_S + 1e-9) & (P[:, 1] >= FACE_Z0 - 1e-9)
    in_face = np.logical_and.reduceat(ok, face_offsets[:-1]) & side
    region = np.where(in_face, 0, np.where(side, 1, 2))
    corner_region = region[face_of_corner]
    flat_uv = np.zeros((len(face_vertices), 2))
    m = corner_region == 0
    flat_uv[m] = np.column_stack([0.02 + k_face * (P[m, 0] + FACE_S), 0.02 + k_face * (P[m, 1] - FACE_Z0)])
    m = corner_region == 1
    sp = P[:, 0] + half
    spread = np.maximum.reduceat(np.nan_to_num(sp), face_offsets[:-1]) - np.minimum.reduceat(
        np.nan_to_num(sp), face_offsets[:-1])
    wrap = (spread > half)[face_of_corner] & (sp < half)
    sp = np.where(wrap, sp + L, sp)
    flat_uv[m] = np.column_stack([0.79 + 0.19 * (Z_TOP - P[m, 1]) / (Z_TOP - Z_NECK), 0.25 + 0.73 * sp[m] / L])
    m = corner_region == 2
    k = face_of_corner[m] - n_faces_side
    a, bb = np.divmod(k, B_cap)
    j = np.arange(len(face_vertices))[m] - face_offsets[face_of_corner[m]]   # corner 0..3
    a = a + np.array([0, 1, 1, 0])[j]
    bb = bb + np.array([0, 0, 1, 1])[j]
    flat_uv[m] = np.column_stack([0.79 + 0.19 * a / A_cap, 0.02 + 0.21 * bb / B_cap])
    flat_uv = np.round(flat_uv, UV_DECIMALS)
    uvs, face_uvs = np.unique(flat_uv, axis=0, return_inverse=True)

    mesh = ObjMesh(np.round(verts, VERTEX_DECIMALS), face_offsets, face_vertices, uvs, face_uvs.reshape(-1).astype(np.int64))
    head = GenericHead(mesh=mesh, landmarks={}, ibug68={}, openings=openings,
                       face_region=region == 0, params=all_params, nostrils=nostrils,
                       ring_params=ring_params, grid=(cols, rows, grid_id))
    # bind on the skin alone, then append the parts after it: the skin's vertex ids, faces and
    # UVs (and so every binding) are the same with or without them
    head.landmarks, head.ibug68 = bind_features(head)
    if with_parts:
        _append_parts(head, half, L)
    return head


# --------------------------------------------------------------------------------------
# Eyeballs and the mouth's backing, after the skin (core.head_parts)

# Eyeball diameter 24 mm: Bekerman, Gottlieb and Vaiman, "Variations in eyeball diameters of the
# healthy adults", Journal of Ophthalmology 2014, article 503645 (axial 23.7 mm, transverse 24.2,
# sagittal 23.5 mm, means over 250 adults); the emmetropic adult eye is 24 mm in the textbooks.
EYEBALL_RADIUS = 1.2
# The fissure (2.8 cm, Farkas) is wider than the globe and its inner end is 1.2 cm forward of the
# outer: centred on the fissure's middle the globe leaves the inner corner's tunnel open to
# views from the other side (rays through the opening reach the head's inside: 10 % of the
# opening from 40 degrees, 3 % on average over 15 views, tests/core/test_head_parts.py's
# check); 3 mm toward the nose closes it to 1.8 % at worst, 0.4 % on average.
EYEBALL_MEDIAL_SHIFT = 0.3
LID_CLEARANCE = 0.02        # cm between the globe and the lids' skin (the lids rest on it)
MOUTH_BACKING_DEPTH = 1.1   # cm behind the skin: 0.3 cm behind the lips' innermost ring (0.8)
UV_PAD = 0.005              # UV units between the parts' islands and everything else


def _parts_uv_layout(half, L):
    """The parts' UV islands, in the side island's empty rectangle (where the face would be in the
    scalp's (z, s) map: u for heights FACE_Z0..Z_TOP, v for s in [-FACE_S, FACE_S]).

    Returns {"eye_r" / "eye_l": ((u, v, R) front disc, (u, v, R) back disc), "mouth": (u0, v0,
    u1, v1)}: the front discs as large as the rectangle allows (two stacked), the backs and the
    mouth's backing in the column beside them."""
    u0 = 0.79
    u1 = 0.79 + 0.19 * (Z_TOP - FACE_Z0) / (Z_TOP - Z_NECK)
    v0 = 0.25 + 0.73 * (half - FACE_S) / L
    v1 = 0.25 + 0.73 * (half + FACE_S) / L
    p = UV_PAD
    rf = min((u1 - u0) * 0.68 - 1.5 * p, (v1 - v0 - 3 * p) / 4) // 0.001 * 0.001
    uf = u0 + p + rf
    c0, c1 = uf + rf + p, u1 - p                     # the column beside the front discs
    rb = min(0.0125, (c1 - c0) / 2)
    ub = (c0 + c1) / 2
    return {"eye_r": ((uf, v0 + p + rf, rf), (ub, v0 + p + rb, rb)),
            "eye_l": ((uf, v1 - p - rf, rf), (ub, v0 + 2 * p + 3 * rb, rb)),
            "mouth": (c0, v0 + 3 * p + 4 * rb, c1, v1 - p)}


def _eyeball_centre(head, name, radius=EYEBALL_RADIUS, clearance=LID_CLEARANCE):
    """Centre of the eyeball behind the ``name`` opening: level with the opening's middle
    (halfway between its corners across, then ``EYEBALL_MEDIAL_SHIFT`` toward the nose; the lid
    margin's mean height), looking straight ahead
    (-Y), as far forward as it goes without coming nearer than ``clearance`` to the lids' skin
    (the rings from the block's border to the lid margin): the lids rest on the globe."""
    v = head.mesh.vertices
    loops = head.openings[name]
    margin_ring = [h for h in _holes() if h.name == name][0].rings
    margin = v[loops[margin_ring]]
    lids = np.concatenate([v[loop] for loop in loops[:margin_ring + 1]])
    cx = (margin[:, 0].min() + margin[:, 0].max()) / 2
    cx -= np.sign(cx) * EYEBALL_MEDIAL_SHIFT
    cz = float(margin[:, 2].mean())
    reach = radius + clearance
    d2 = (lids[:, 0] - cx) ** 2 + (lids[:, 2] - cz) ** 2
    near = d2 < reach ** 2
    cy = float(np.max(lids[near, 1] + np.sqrt(reach ** 2 - d2[near])))
    return np.array([cx, cy, cz])


EYE_FEATURES = ("eye_outer", "eye_upper_outer", "eye_upper", "eye_upper_inner", "eye_inner",
                "eye_lower_inner", "eye_lower", "eye_lower_outer")


def _append_parts(head, half, L):
    """Append the eyeballs and the mouth's backing to ``head.mesh`` (vertices, faces and UVs
    after the skin's) and record them in ``head.parts`` (the parts file's content)."""
    from .head_parts import eyeball, grid_sheet
    from .obj import ObjMesh

    mesh = head.mesh
    layout = _parts_uv_layout(half, L)
    n_skin = mesh.n_vertices
    new_v, new_f, new_uv, parts = [], [], [], []
    start = n_skin
    for name in ("eye_r", "eye_l"):
        centre = _eyeball_centre(head, name)
        front, back = layout[name]
        v, f, uv = eyeball(centre, EYEBALL_RADIUS, (0.0, -1.0, 0.0), (0.0, 0.0, 1.0), front, back)
        side = name[-1]
        parts.append({"name": f"eyeball_{side}", "kind": "eyeball", "rigid": True, "first": start,
                      "count": len(v), "features": [f"{n}_{side}" for n in EYE_FEATURES],
                      "centre": [round(float(x), VERTEX_DECIMALS) for x in centre],
                      "radius": EYEBALL_RADIUS,
                      "uv_front_disc": [round(float(x), UV_DECIMALS) for x in front]})
        new_v.append(v), new_f.append(f + start), new_uv.append(uv)
        start += len(v)
    # the mouth's backing: parallel to the skin, MOUTH_BACKING_DEPTH inside it, a little wider
    # and taller than the opening
    mx = s_of_x(MOUTH_HALF_W, Z_STO)
    s = np.linspace(-mx - 0.6, mx + 0.6, 23)
    z = np.linspace(Z_STO - 0.7, Z_STO + 0.7, 7)
    S, Zs = np.meshgrid(s, z, indexing="ij")
    theta = theta_of_s(S.ravel())
    skin = head_surface(theta, Zs.ravel())
    radial = np.column_stack([np.sin(theta), -np.cos(theta), np.zeros_like(theta)])
    points = (skin - MOUTH_BACKING_DEPTH * radial).reshape(S.shape + (3,))
    v, f, uv = grid_sheet(points, layout["mouth"])
    parts.append({"name": "mouth_backing", "kind": "backing", "rigid": False, "first": start,
                  "count": len(v), "features": []})
    new_v.append(v), new_f.append(f + start), new_uv.append(uv)

    faces = np.concatenate(new_f)
    corner_uv = np.round(np.concatenate(new_uv).reshape(-1, 2), UV_DECIMALS)
    part_uvs, part_face_uvs = np.unique(corner_uv, axis=0, return_inverse=True)
    n_uv = len(mesh.uvs)
    sizes = np.full(len(faces), 4)
    offsets = np.concatenate([mesh.face_offsets, mesh.face_offsets[-1] + np.cumsum(sizes)])
    head.mesh = ObjMesh(np.vstack([mesh.vertices, np.round(np.concatenate(new_v), VERTEX_DECIMALS)]),
                        offsets.astype(np.int64),
                        np.concatenate([mesh.face_vertices, faces.reshape(-1)]).astype(np.int64),
                        np.vstack([mesh.uvs, part_uvs]),
                        np.concatenate([mesh.face_uvs, n_uv + part_face_uvs.reshape(-1)]).astype(np.int64))
    head.face_region = np.concatenate([head.face_region, np.zeros(len(faces), dtype=bool)])
    head.params = np.vstack([head.params, np.full((head.mesh.n_vertices - n_skin, 2), np.nan)])
    head.n_skin = n_skin
    head.parts = {"n_skin": n_skin, "parts": parts}


# --------------------------------------------------------------------------------------
# Binding named points to vertices


def vertex_normals(vertices, triangles):
    """Area-weighted vertex normals (N, 3) of a triangle mesh."""
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles)
    fn = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, t[:, k], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


class _Binder:
    """Finds the vertex for a named point: on a ring of an opening, or nearest in (s, z)."""

    def __init__(self, head):
        self.head = head
        self.params = head.params
        n = len(self.params)
        inner = np.zeros(n, dtype=bool)
        for name, (phi, loops) in head.ring_params.items():
            h = [x for x in _holes() if x.name == name][0]
            for ring in loops[h.rings + 1:]:
                inner[ring] = True
        self.surface = np.isfinite(self.params[:, 0]) & ~inner

    def ring(self, hole, k, phi):
        phis, loops = self.head.ring_params[hole]
        d = np.abs(np.angle(np.exp(1j * (phis - phi))))
        return int(loops[k][int(np.argmin(d))])

    def margin(self, hole):
        return [h for h in _holes() if h.name == hole][0].rings

    def param(self, s, z):
        d = np.hypot(self.params[:, 0] - s, self.params[:, 1] - z)
        d[~self.surface] = np.inf
        return int(np.argmin(d))

    def front(self, x, z):
        """The surface vertex nearest the frontal position (x, z) on the front of the face."""
        return self.param(s_of_x(x, z), z)

    def point3d(self, p, mask=None):
        d = np.linalg.norm(self.head.mesh.vertices - np.asarray(p), axis=1)
        d[~self.surface[:len(d)] if len(self.surface) == len(d) else slice(0)] = np.inf
        if mask is not None:
            d[~mask] = np.inf
        return int(np.argmin(d))


def _jaw_outline(head, binder):
    """300-W points 1-17: the face's outline in a frontal view (where the skin turns away
    from a camera in front), from the person's right at eye level, under the chin, to the
    left. Point k sits at angle (k - 1) * 11.25 degrees around the ellipse through the eye
    corners' level and the chin."""
    v = head.mesh.vertices
    ok = np.zeros(len(v), dtype=bool)
    ok[:len(head.params)] = binder.surface
    cand = ok & (v[:, 1] < -3.0) & (v[:, 2] > Z_GN - 0.2) & (v[:, 2] < 1.0) & (np.abs(v[:, 0]) < 7.6)
    cz = 0.3
    half_w = np.abs(v[cand, 0]).max()
    ex, ez = v[:, 0] / half_w, (v[:, 2] - cz) / (cz - Z_GN)
    ang = np.arctan2(-ez, ex)
    rho = np.hypot(ex, ez)
    out = {}
    for k in range(17):
        alpha = np.radians(180 - k * 11.25)          # point 1 at the person's right (-X)
        window = cand & (np.abs(np.angle(np.exp(1j * (ang - alpha)))) < np.radians(3.0))
        idx = np.nonzero(window)[0]
        best = idx[rho[idx] >= rho[idx].max() - 0.015]
        out[f"ibug_{k + 1:02d}"] = int(best[np.argmin(v[best, 1])])
    return out


def _ibug68(head):
    b = _Binder(head)
    out = _jaw_outline(head, b)
    brow_x = [5.8, 4.85, 3.75, 2.45, 1.2]
    brow_z = [1.9, 2.55, 2.8, 2.75, 2.5]
    for k in range(5):
        out[f"ibug_{18 + k:02d}"] = b.front(-brow_x[k], brow_z[k])
        out[f"ibug_{27 - k:02d}"] = b.front(brow_x[k], brow_z[k])
    top, tip = 0.35, Z_PRN
    for k in range(4):
        out[f"ibug_{28 + k:02d}"] = b.front(0.0, top + (tip - top) * k / 3)
    for k, (x, dz) in enumerate([(-1.25, 0.35), (-0.6, 0.1), (0.0, 0.0), (0.6, 0.1), (1.25, 0.35)]):
        out[f"ibug_{32 + k:02d}"] = b.front(x, Z_SN + dz)
    third = np.pi / 3
    m = b.margin("eye_r")
    for k, phi in enumerate([np.pi, 2 * third, third, 0.0, -third, -2 * third]):
        out[f"ibug_{37 + k:02d}"] = b.ring("eye_r", m, phi)
    for k, phi in enumerate([np.pi, 2 * third, third, 0.0, -third, -2 * third]):
        out[f"ibug_{43 + k:02d}"] = b.ring("eye_l", m, phi)
    m = b.margin("mouth")
    out["ibug_49"] = b.ring("mouth", m - 1, np.pi)
    out["ibug_55"] = b.ring("mouth", m - 1, 0.0)
    for k, x in zip([50, 51, 52, 53, 54], [-1.75, -0.6, 0.0, 0.6, 1.75]):
        out[f"ibug_{k}"] = b.param(s_of_x(x, Z_STO), _lip_line(x, +1))
    for k, x in zip([56, 57, 58, 59, 60], [1.75, 0.6, 0.0, -0.6, -1.75]):
        out[f"ibug_{k}"] = b.param(s_of_x(x, Z_STO), _lip_line(x, -1))
    out["ibug_61"] = b.ring("mouth", m, np.pi)
    out["ibug_65"] = b.ring("mouth", m, 0.0)
    for k, phi in zip([62, 63, 64, 66, 67, 68], [2 * third, np.pi / 2, third, -third, -np.pi / 2, -2 * third]):
        out[f"ibug_{k}"] = b.ring("mouth", m, phi)
    return dict(sorted(out.items()))


def _lip_line(x, side):
    """Height of the vermilion border (side=+1 upper, -1 lower) at frontal position x."""
    t = np.clip(1 - (abs(x) / MOUTH_HALF_W) ** 2, 0, 1)
    if side > 0:
        return Z_STO + F["ls_sto"] * t ** 0.6
    return Z_STO - F["sto_li"] * t ** 0.8


# --------------------------------------------------------------------------------------
# The default feature set
#
# "left" and "right" are always the photographed person's own: the person's left eye is on
# the right of a frontal photograph and at +X on the head. Each entry: name, where to click,
# initial, 300-W index (1-based) or None, MediaPipe index (0-based) or None, curve, order,
# and how the generic head binds it (see ``_bind``). Names ending in "_r" / "_l" are made for
# both sides from one entry; MediaPipe indices are (right, left) pairs, the left one the right
# one's mirror on the canonical face (x < 0 is the person's right there).

_T3 = np.pi / 3
# (name, description, initial, ibug_right, ibug_left, mp_right, curve, order, binding)
_SIDED = [
    ("eye_outer", "outer corner of the {side} eye, where the eyelids meet", True, 37, 46, (33, 263),
     "eye_{s}_upper_lid", 0, ("ring", "eye", "m", "outer")),
    ("eye_upper_outer", "{side} upper eyelid margin, a third of the way from the outer to the inner corner",
     False, 38, 45, (160, 387), "eye_{s}_upper_lid", 1, ("ring", "eye", "m", "upper_outer")),
    ("eye_upper", "{side} upper eyelid margin, at its highest point above the pupil", False, None, None, (159, 386),
     "eye_{s}_upper_lid", 2, ("ring", "eye", "m", "upper")),
    ("eye_upper_inner", "{side} upper eyelid margin, a third of the way from the inner to the outer corner",
     False, 39, 44, (158, 385), "eye_{s}_upper_lid", 3, ("ring", "eye", "m", "upper_inner")),
    ("eye_inner", "inner corner of the {side} eye, where the eyelids meet beside the nose", True, 40, 43, (133, 362),
     "eye_{s}_upper_lid", 4, ("ring", "eye", "m", "inner")),
    ("eye_lower_outer", "{side} lower eyelid margin, a third of the way from the outer to the inner corner",
     False, 42, 47, (144, 373), "eye_{s}_lower_lid", 0, ("ring", "eye", "m", "lower_outer")),
    ("eye_lower", "{side} lower eyelid margin, at its lowest point below the pupil", False, None, None, (145, 374),
     "eye_{s}_lower_lid", 1, ("ring", "eye", "m", "lower")),
    ("eye_lower_inner", "{side} lower eyelid margin, a third of the way from the inner to the outer corner",
     False, 41, 48, (153, 380), "eye_{s}_lower_lid", 2, ("ring", "eye", "m", "lower_inner")),
    ("eye_crease", "{side} upper eyelid crease (the fold above the lid), above the pupil", False, None, None, (27, 257),
     None, None, ("front", EYE_X + 0.05, 0.85)),
    ("below_eye", "{side} lower rim of the eye socket, below the pupil, where the cheek begins", False, None,
     None, (230, 450), None, None, ("front", EYE_X, -1.2)),
    ("brow_outer", "outer (temple) end of the {side} eyebrow", False, 18, 27, (70, 300), "brow_{s}", 0,
     ("front", 5.8, 1.9)),
    ("brow_outer_mid", "{side} eyebrow, upper edge halfway between its outer end and its peak", False, 19, 26, (63, 293), "brow_{s}", 1, ("front", 4.85, 2.55)),
    ("brow_peak", "{side} eyebrow, upper edge at its highest point, above the outer part of the pupil",
     False, 20, 25, (105, 334), "brow_{s}", 2, ("front", 3.75, 2.8)),
    ("brow_inner_mid", "{side} eyebrow, upper edge halfway between its peak and its inner end", False, 21, 24, (66, 296), "brow_{s}", 3, ("front", 2.45, 2.75)),
    ("brow_inner", "inner (nose) end of the {side} eyebrow, upper edge", False, 22, 23, (107, 336), "brow_{s}", 4,
     ("front", 1.2, 2.5)),
    ("forehead", "{side} half of the forehead, above the eyebrow's peak, halfway to the hairline", False, None,
     None, (69, 299), None, None, ("front", 3.3, 4.6)),
    ("temple", "{side} temple, the hollow beside the outer end of the eyebrow", False, None, None, (71, 301), None,
     None, ("front", 6.5, 2.3)),
    ("nose_base", "{side} outer end of the nose's base, where the nostril's wing meets the lip", False, 32, 36, (98, 327), "nose_base", 0, ("front", 1.25, Z_SN + 0.35)),
    ("nose_base_inner", "{side} nostril's lower rim, between the nostril and the column under the tip",
     False, 33, 35, (97, 326), "nose_base", 1, ("front", 0.6, Z_SN + 0.1)),
    ("alar", "widest point of the {side} wing of the nose (alare)", False, None, None, (129, 358), None, None,
     ("front", F["al_al"] / 2, Z_SN + 0.65)),
    ("alar_top", "top of the {side} wing of the nose, where its groove turns toward the tip", False, None,
     None, (49, 279), None, None, ("front", 1.35, Z_SN + 1.35)),
    ("mouth_corner", "{side} corner of the mouth (cheilion), where the upper and lower lips meet outside",
     True, 49, 55, (61, 291), "lip_upper_outer", 0, ("ring", "mouth", "m-1", "corner")),
    ("upper_lip_outer", "{side} upper lip's outer edge (vermilion border), halfway between the corner and "
     "the peak of the cupid's bow", False, 50, 54, (40, 270), "lip_upper_outer", 1, ("lip", 1.75, 1)),
    ("upper_lip_peak", "{side} peak of the cupid's bow on the upper lip's outer edge", False, 51, 53, (37, 267),
     "lip_upper_outer", 2, ("lip", 0.6, 1)),
    ("lower_lip_outer", "{side} lower lip's outer edge, halfway between the corner and the middle", False,
     60, 56, (91, 321), "lip_lower_outer", 0, ("lip", 1.75, -1)),
    ("lower_lip_mid", "{side} lower lip's outer edge, a third of the way from the middle to the corner",
     False, 59, 57, (84, 314), "lip_lower_outer", 1, ("lip", 0.6, -1)),
    ("inner_lip_corner", "{side} inner corner of the lips, where the lips part", False, 61, 65, (78, 308),
     "lip_upper_inner", 0, ("ring", "mouth", "m", "corner")),
    ("inner_upper_lip", "{side} upper lip's inner edge (where the lips touch), halfway to the corner",
     False, 62, 64, (81, 311), "lip_upper_inner", 1, ("ring", "mouth", "m", "inner_upper")),
    ("inner_lower_lip", "{side} lower lip's inner edge (where the lips touch), halfway to the corner",
     False, 68, 66, (178, 402), "lip_lower_inner", 0, ("ring", "mouth", "m", "inner_lower")),
    ("modiolus", "{side} cheek just outside the mouth corner, where the smile fold starts", False, None,
     None, (57, 287), None, None, ("front", MOUTH_HALF_W + 0.65, Z_STO + 0.05)),
    ("nasolabial", "{side} top of the smile fold, in the groove beside the nose's wing", False, None, None, (203, 423), None, None, ("front", 2.3, Z_SN + 0.55)),
    ("chin_side", "{side} side of the chin, below the lower lip's corner, on the jaw's lower edge", False,
     None, None, (176, 400), None, None, ("front", 2.4, Z_GN + 0.4)),
    ("jaw", "{side} jaw's lower edge, halfway between the chin and the angle of the jaw", False, None, None, (150, 379), None, None, ("front", 4.2, Z_GN + 1.4)),
    ("gonion", "{side} angle of the jaw (gonion), below the ear lobe", False, None, None, (172, 397), None, None,
     ("front", 5.3, Z_STO - 2.0)),
    ("cheekbone", "{side} cheekbone's most prominent point, below the outer corner of the eye", False, None,
     None, (117, 346), None, None, ("front", EYE_X + 1.7, -1.9)),
    ("cheek", "middle of the {side} cheek, below the pupil at the level of the nose's wing", False, None,
     None, (50, 280), None, None, ("front", EYE_X + 0.9, -3.0)),
    ("tragus", "{side} ear's tragus, the small flap in front of the ear opening", True, None, None, None,
     None, None, ("ear", -0.95, -0.15)),
    ("ear_top", "top of the {side} ear (superaurale)", False, None, None, None, None, None, ("ear", 0.15, 0.97)),
    ("ear_bottom", "bottom of the {side} ear lobe (subaurale)", False, None, None, None, None, None,
     ("ear", -0.15, -0.97)),
    ("ear_back", "back of the {side} ear's rim (postaurale), at its widest", False, None, None, None, None,
     None, ("ear", 0.97, 0.1)),
]
# (name, description, initial, ibug, mp, curve, order, binding)
_CENTRE = [
    ("glabella", "between the eyebrows, the most prominent point above the nose", False, None, 9, None,
     None, ("front", 0.0, Z_BROW)),
    ("forehead_centre", "middle of the forehead, halfway between the eyebrows and the hairline", True, None,
     151, None, None, ("front", 0.0, 4.6)),
    ("hairline", "middle of the hairline at the top of the forehead (trichion)", False, None, 10, None, None,
     ("front", 0.0, Z_TR)),
    ("nasion", "deepest point of the nose's root, between the eyes", True, None, 168, None, None,
     ("front", 0.0, Z_N)),
    ("nose_bridge_upper", "nose bridge at the level of the inner eye corners", False, 28, 6, "nose_bridge", 0,
     ("ibug", 28)),
    ("nose_bridge_mid", "nose bridge, a third of the way from the eyes to the tip", False, 29, 197,
     "nose_bridge", 1, ("ibug", 29)),
    ("nose_bridge_lower", "nose bridge, two thirds of the way from the eyes to the tip", False, 30, 5,
     "nose_bridge", 2, ("ibug", 30)),
    ("nose_tip", "tip of the nose, its most prominent point (pronasale)", True, 31, 4, "nose_bridge", 3,
     ("ibug", 31)),
    ("columella", "underside of the nose tip, on the column between the nostrils", False, None, 94, None, None,
     ("front", 0.0, Z_SN + 0.45)),
    ("subnasale", "where the column under the nose meets the upper lip (subnasale)", True, 34, 2, "nose_base",
     2, ("ibug", 34)),
    ("philtrum", "middle of the groove of the upper lip, halfway from the nose to the lip", False, None, 164,
     None, None, ("front", 0.0, Z_SN - 0.6)),
    ("upper_lip_centre", "middle of the upper lip's outer edge, at the bottom of the cupid's bow", False, 52,
     0, "lip_upper_outer", 3, ("lip", 0.0, 1)),
    ("lower_lip_centre", "middle of the lower lip's outer edge, its lowest point", False, 58, 17,
     "lip_lower_outer", 2, ("lip", 0.0, -1)),
    ("inner_upper_lip_centre", "middle of the upper lip's inner edge, where the lips touch", False, 63, 13,
     "lip_upper_inner", 2, ("ring", "mouth", "m", "upper")),
    ("inner_lower_lip_centre", "middle of the lower lip's inner edge, where the lips touch", False, 67, 14,
     "lip_lower_inner", 1, ("ring", "mouth", "m", "lower")),
    ("sublabiale", "deepest point of the fold between the lower lip and the chin", False, None, 18, None, None,
     ("front", 0.0, Z_STO - F["sto_sl"])),
    ("chin", "most prominent point of the chin, seen in profile (pogonion)", True, None, 199, None, None,
     ("front", 0.0, Z_GN + 1.0)),
    ("menton", "lowest point of the chin, on the jaw's lower edge (menton)", False, None, 152, None, None,
     ("ibug", 9)),
    ("throat", "front of the neck, where the skin under the chin turns down", False, None, None, None, None,
     ("front", 0.0, -13.0)),
    ("head_top", "top of the head (vertex), seen in profile", False, None, None, None, None, ("top",)),
    ("occiput", "back of the head, its most prominent point seen in profile", False, None, None, None, None,
     ("back",)),
]

_PHI = {"outer": 0.0, "upper_outer": _T3, "upper": np.pi / 2, "upper_inner": 2 * _T3, "inner": np.pi,
        "lower_inner": -2 * _T3, "lower": -np.pi / 2, "lower_outer": -_T3,
        "corner": 0.0, "inner_upper": _T3, "inner_lower": -_T3}
# The curve order of the mirrored entries runs from the person's right to the left along
# the lips: right-side entries keep their order, left-side ones count back from the end.
_LIP_CURVE_LENGTH = {"nose_base": 5, "lip_upper_outer": 7, "lip_lower_outer": 5, "lip_upper_inner": 5, "lip_lower_inner": 3}


def feature_table():
    """The default features as (feature dict for features.json, binding spec) pairs, in the
    order the placement tool steps through them.

    MediaPipe indices come in (right, left) pairs: the left one is the right one's mirror
    (x -> -x) on MediaPipe's canonical face, as ``tests/core/test_features.py`` checks."""
    rows = []

    def add(name, description, side, initial, ibug, mp, curve, order, binding):
        rows.append(({"name": name, "description": description, "side": side, "initial": initial,
                      "ibug68": ibug, "mediapipe468": mp, "curve": curve,
                      "curve_order": order if curve else None}, binding))

    for name, desc, initial, ib_r, ib_l, mp_r, curve, order, binding in _SIDED:
        for s, side in (("r", "right"), ("l", "left")):
            c = curve.format(s=s) if curve else None
            o = order
            if c in _LIP_CURVE_LENGTH and s == "l":
                o = _LIP_CURVE_LENGTH[c] - 1 - order
            mp = None if mp_r is None else mp_r[0 if s == "r" else 1]
            add(f"{name}_{s}", desc.format(side="person's " + side), side, initial,
                ib_r if s == "r" else ib_l, mp, c, o, (s,) + binding)
    for name, desc, initial, ib, mp, curve, order, binding in _CENTRE:
        add(name, desc, "centre", initial, ib, mp, curve, order, ("c",) + binding)
    # The placement order: region by region, each outline followed along its curve, then the
    # region's other points in the order of the tables above.
    def region(name):
        for k, prefixes in enumerate(_REGIONS):
            if name.startswith(prefixes):
                return k
        return len(_REGIONS)

    curves = []
    for f, _ in rows:
        if f["curve"] and f["curve"] not in curves:
            curves.append(f["curve"])
    keyed = [((region(f["name"]), curves.index(f["curve"]) if f["curve"] else len(curves),
               f["curve_order"] if f["curve"] else 0, i), (f, b)) for i, (f, b) in enumerate(rows)]
    return [row for _, row in sorted(keyed, key=lambda item: item[0])]


_REGIONS = [
    ("eye_", "below_eye"), ("brow_",), ("glabella", "forehead", "hairline", "temple"),
    ("nasion", "nose_bridge", "nose_tip", "columella", "subnasale", "nose_base", "alar"),
    ("philtrum", "mouth_corner", "upper_lip", "lower_lip", "inner_", "modiolus", "nasolabial",
     "sublabiale"),
    ("chin", "menton", "jaw", "gonion", "throat"), ("cheek",), ("tragus", "ear_"),
    ("head_top", "occiput"),
]


def _bind(head, table, ibug):
    """Vertex index of every feature of ``table`` on ``head``."""
    b = _Binder(head)
    v = head.mesh.vertices
    out = {}
    for feature, spec in table:
        side, kind, args = spec[0], spec[1], spec[2:]
        sign = -1.0 if side == "r" else 1.0
        if kind == "ring":
            hole, ring, where = args
            name = f"{hole}_{side}" if hole == "eye" else hole
            m = b.margin(name)
            k = m if ring == "m" else m - 1
            phi = _PHI[where]
            if hole == "eye" and side == "r":
                phi = np.pi - phi           # the right eye's outer corner is toward -s
            if hole == "mouth" and side == "r" and where in ("corner", "inner_upper", "inner_lower"):
                phi = np.pi - phi if where != "inner_lower" else -np.pi - phi
            out[feature["name"]] = b.ring(name, k, phi)
        elif kind == "front":
            x, z = args
            out[feature["name"]] = b.front(sign * x if side != "c" else x, z)
        elif kind == "lip":
            x, up = args
            xs = sign * x if side != "c" else 0.0
            out[feature["name"]] = b.param(s_of_x(xs, Z_STO), _lip_line(xs, up))
        elif kind == "ibug":
            k = args[0]
            if side == "l":
                k = 18 - k if k <= 17 else k
            out[feature["name"]] = ibug[f"ibug_{k:02d}"]
        elif kind == "ear":
            dy, dz = args
            ry, rz = F["ear_width"] / 2, F["ear_length"] / 2
            target = np.array([EAR_Y + dy * ry, EAR_Z + dz * rz])
            mask = (np.sign(v[:, 0]) == sign) & (np.abs(v[:, 0]) > 5.0)
            d = np.hypot(v[:, 1] - target[0], v[:, 2] - target[1]) - 0.05 * np.abs(v[:, 0])
            d[~mask] = np.inf
            out[feature["name"]] = int(np.argmin(d))
        elif kind == "top":
            mask = np.abs(v[:, 0]) < 0.05
            out[feature["name"]] = int(np.nonzero(mask)[0][np.argmax(v[mask, 2])])
        elif kind == "back":
            mask = (np.abs(v[:, 0]) < 0.3) & (v[:, 2] > -2)
            out[feature["name"]] = int(np.nonzero(mask)[0][np.argmax(v[mask, 1])])
        else:
            raise ValueError(kind)
    return out


def default_feature_dicts():
    """The default feature set as features.json content (``{"features": [...]}``), built
    from the table in this module (``core/data/features.json`` is this, written by
    ``scripts/build_generic_head.py``)."""
    return {"features": [f for f, _ in feature_table()]}


def bind_features(head):
    """(landmarks, ibug68): the default features' and the 300-W points' vertex indices."""
    ibug = _ibug68(head)
    return _bind(head, feature_table(), ibug), ibug


def generated_files(head=None):
    """{file name in core/data: text} of everything ``scripts/build_generic_head.py`` writes
    (from ``head``, default a fresh ``build_generic_head()``)."""
    from .obj import obj_text
    from .outputs import json_text

    head = head if head is not None else build_generic_head()
    landmarks, ibug = head.landmarks, head.ibug68
    header = ("FaceSynth default generic head, generated by scripts/build_generic_head.py from\n"
              "core/generic_head.py (anthropometric averages: Farkas 1994). Centimetres, Z up,\n"
              "the face toward -Y. Do not edit by hand: change the generator and rebuild.")
    dump = lambda value: json_text(value, indent=1)
    return {
        GENERIC_HEAD_OBJ.name: obj_text(head.mesh, header=header),
        GENERIC_HEAD_LANDMARKS.name: dump(landmarks),
        GENERIC_HEAD_IBUG68.name: dump(ibug),
        FEATURES_JSON.name: dump(default_feature_dicts()),
        GENERIC_HEAD_PARTS.name: dump(head.parts),
    }


def stale_files(files=None, data_dir=None):
    """{file name: what differs} for each stored file that is not what the generator makes.

    ``files`` is ``generated_files()`` (built afresh if not given); ``data_dir`` where the stored
    files are (default ``core/data``). The comparison is numeric (``core.numeric_compare``):
    faces, UV corners, bindings, names and every string exact; positions within 1.5 units of
    the 5th decimal (cm) and UVs of the 7th, the digits they are rounded to, because another
    processor may round a value the other way (issue 10). A missing file is stale.
    """
    from .numeric_compare import json_difference, obj_difference

    files = files if files is not None else generated_files()
    data_dir = pathlib.Path(data_dir) if data_dir is not None else DATA_DIR
    vertex_tolerance, uv_tolerance = 1.5 * 10.0 ** -VERTEX_DECIMALS, 1.5 * 10.0 ** -UV_DECIMALS
    stale = {}
    for name, text in files.items():
        path = data_dir / name
        if not path.is_file():
            stale[name] = "missing"
            continue
        stored = path.read_text(encoding="utf-8")
        if name.endswith(".obj"):
            message = obj_difference(stored, text, vertex_tolerance, uv_tolerance)
        else:
            message = json_difference(stored, text, vertex_tolerance)
        if message:
            stale[name] = message
    return stale


def load_generic_head():
    """The stored default head: (``core.obj.ObjMesh``, landmarks dict[str, int]).

    Reads ``core/data/generic_head.obj`` and ``generic_head_landmarks.json`` (both produced
    by ``scripts/build_generic_head.py``; a test checks they match the generator).

    >>> mesh, landmarks = load_generic_head()
    >>> mesh.n_vertices > 5000 and "nose_tip" in landmarks
    True
    """
    from .formats import read_landmarks
    from .obj import read_obj

    mesh = read_obj(GENERIC_HEAD_OBJ)
    return mesh, read_landmarks(GENERIC_HEAD_LANDMARKS, n_vertices=mesh.n_vertices)


def load_generic_head_parts():
    """The stored head's parts (``core/data/generic_head_parts.json``, ``core.head_parts``): the
    skin's vertex count ``n_skin`` and the eyeballs (rigid, placed from their eye's features) and
    the mouth's backing appended after it. Pass it as ``rigid_parts`` to
    ``core.fitting.fit_and_deform`` when deforming the default head."""
    from .head_parts import read_parts

    return read_parts(GENERIC_HEAD_PARTS)


def load_ibug68():
    """The stored head's 300-W 68-point binding: dict ``ibug_01`` .. ``ibug_68`` -> vertex."""
    from .formats import read_landmarks

    return read_landmarks(GENERIC_HEAD_IBUG68)


def default_features():
    """The default feature set: the validated list of feature dicts of
    ``core/data/features.json`` (FORMATS.md, features.json)."""
    from .formats import read_features

    return read_features(FEATURES_JSON)


FACE_U_MAX = 0.775     # the face's UV island lies in u < FACE_U_MAX; the scalp, neck and crown beyond


def face_region_faces(mesh):
    """(F,) bool: the faces of the generic head's face (its UV island, u < ``FACE_U_MAX``):
    forehead to under the chin, between the cheeks, with the eyes, nose and mouth."""
    o = mesh.face_offsets
    u = mesh.uvs[mesh.face_uvs, 0]
    corner_max = np.maximum.reduceat(u, o[:-1])
    return corner_max < FACE_U_MAX
