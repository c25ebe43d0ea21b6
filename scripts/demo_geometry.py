"""Pure numpy helpers of ``make demo``: the subject's head shape, the camera rig, the clicks'
noise, alignment and error measures. Nothing here imports ``bpy`` (tests run it directly).

Coordinates are Blender's (Z up, the face looking toward -Y, the person's left at +X); lengths
are in the head's own units, with ``unit_mm`` = millimetres per unit (10 for centimetres, 1000
for metres).
"""
import math

import numpy as np

# ---------------------------------------------------------------------------------------------
# The subject: the generic head varied within anthropometric ranges
# ---------------------------------------------------------------------------------------------
# Standard deviations of adult facial measurements, rounded, after Farkas, L. G. (ed.),
# "Anthropometry of the Head and Face", 2nd ed., Raven Press, 1994 (North American Caucasian
# norms; the figures differ somewhat between sexes and ages, these are typical values). The demo
# draws each change between 0.5 and 1.0 standard deviation, so the subject stays a plausible
# adult face, within about +-1.5 SD of the norms, while clearly not the generic head.
ANTHROPOMETRIC_SD_MM = {
    "head_breadth": 6.0,          # eu-eu, mean about 150 mm
    "head_length": 7.0,           # g-op, mean about 195 mm
    "face_width": 6.0,            # zy-zy (bizygomatic), mean about 137 mm (men)
    "jaw_width": 6.0,             # go-go (bigonial), mean about 97 mm
    "lower_face_height": 5.0,     # sn-gn, mean about 72 mm
    "nose_protrusion": 2.0,       # sn-prn, mean about 20 mm
    "nose_width": 3.0,            # al-al, mean about 35 mm
    "mouth_width": 3.5,           # ch-ch, mean about 52 mm
    "intercanthal_width": 2.5,    # en-en, mean about 32 mm
    "brow_ridge": 2.0,            # forward prominence of the supraorbital region (soft tissue)
}


def face_frame(eye_r, eye_l, mouth):
    """An orthonormal frame of the face: origin midway between the eye centres, x toward the
    person's left eye, z up (from the mouth toward the eyes), y into the head.

    Returns (origin (3,), axes (3, 3) rows x, y, z, interocular distance).
    """
    eye_r, eye_l, mouth = (np.asarray(p, dtype=np.float64) for p in (eye_r, eye_l, mouth))
    origin = (eye_r + eye_l) / 2.0
    x = eye_l - eye_r
    iod = float(np.linalg.norm(x))
    x /= iod
    z = origin - mouth
    z -= x * (z @ x)
    z /= np.linalg.norm(z)
    y = np.cross(z, x)
    return origin, np.vstack([x, y, z]), iod


def _bump(local, centre, radius):
    """Smooth Gaussian weight exp(-|p - c|^2 / (2 r^2)) of (N, 3) local points."""
    d2 = np.sum((local - np.asarray(centre)) ** 2, axis=1)
    return np.exp(-d2 / (2.0 * radius ** 2))


def _smoothstep(t):
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def subject_modes(local, anchors_local, unit_mm):
    """The unit displacement fields (one per anthropometric measure), in face-frame coordinates.

    Each field moves the surface by about 1 mm (scaled later by the measure's standard deviation
    in mm). All are smooth (Gaussian bumps of radius >= 12 mm, or affine ramps), so the subject is
    a non-rigid but plausible change of the generic head.

    Parameters
    ----------
    local : (N, 3) points in the face frame (``face_frame``), head units.
    anchors_local : dict with "nose_tip", "mouth", "eye_r", "eye_l" in the face frame.
    unit_mm : millimetres per head unit.

    Returns
    -------
    dict name -> (N, 3) displacement in head units for a 1 mm change of that measure.
    """
    mm = 1.0 / unit_mm          # one millimetre in head units
    n = len(local)
    x, y, z = local[:, 0], local[:, 1], local[:, 2]
    nose, mouth = anchors_local["nose_tip"], anchors_local["mouth"]
    eye_r, eye_l = anchors_local["eye_r"], anchors_local["eye_l"]
    half_width = 75.0 * mm      # half the head breadth, for normalising ramps
    modes = {}
    # Whole-head breadth and length: affine stretches (1 mm at the sides / at the back of the head).
    modes["head_breadth"] = np.column_stack([x / half_width, np.zeros(n), np.zeros(n)]) * mm
    modes["head_length"] = np.column_stack([np.zeros(n), y / (100.0 * mm), np.zeros(n)]) * mm
    # Face width at the cheekbones (level just below the eyes) and jaw width (at the mouth level).
    cheek = np.exp(-((z - 0.25 * mouth[2]) ** 2) / (2 * (25.0 * mm) ** 2))
    modes["face_width"] = np.column_stack([x / (68.0 * mm) * cheek, np.zeros(n), np.zeros(n)]) * mm
    jaw = np.exp(-((z - (mouth[2] - 20.0 * mm)) ** 2) / (2 * (22.0 * mm) ** 2))
    modes["jaw_width"] = np.column_stack([x / (48.0 * mm) * jaw, np.zeros(n), np.zeros(n)]) * mm
    # Lower face height: everything below the nose moves down, smoothly more toward the chin.
    below = _smoothstep((nose[2] - z) / (60.0 * mm))
    modes["lower_face_height"] = np.column_stack([np.zeros(n), np.zeros(n), -below]) * mm
    # Nose protrusion: the nose tip region comes forward (-y in the frame is out of the face).
    modes["nose_protrusion"] = np.column_stack(
        [np.zeros(n), -_bump(local, nose, 12.0 * mm), np.zeros(n)]) * mm
    # Nose width: the alae move apart.
    alae = _bump(local, nose + np.array([0.0, 8.0 * mm, -5.0 * mm]), 13.0 * mm)
    modes["nose_width"] = np.column_stack([np.tanh(x / (8.0 * mm)) * alae, np.zeros(n), np.zeros(n)]) * mm
    # Mouth width: the corners move apart.
    lips = _bump(local, mouth, 18.0 * mm)
    modes["mouth_width"] = np.column_stack([np.tanh(x / (15.0 * mm)) * lips, np.zeros(n), np.zeros(n)]) * mm
    # Intercanthal width: each eye region moves outward.
    eyes = _bump(local, eye_r, 14.0 * mm) - _bump(local, eye_l, 14.0 * mm)
    modes["intercanthal_width"] = np.column_stack([-eyes, np.zeros(n), np.zeros(n)]) * mm
    # Brow ridge: the region above the eyes comes forward.
    brow = _bump(local, np.array([0.0, 0.0, 18.0 * mm]), 22.0 * mm)
    modes["brow_ridge"] = np.column_stack([np.zeros(n), -brow, np.zeros(n)]) * mm
    return modes


def remove_similarity(reference, moved):
    """``moved`` after the least-squares similarity that brings it back onto ``reference``."""
    s, R, t = similarity_transform(moved, reference)
    return s * moved @ R.T + t


def vary_head(vertices, anchors, unit_mm, rng, min_rms_mm=3.0, max_sd=1.5):
    """The subject to photograph: the generic head changed within anthropometric ranges.

    Each measure of ``ANTHROPOMETRIC_SD_MM`` changes by a random 0.5 to 1.0 standard deviation
    (random sign), through the smooth fields of ``subject_modes``. If the non-rigid part of the
    change (what is left after removing the best similarity) has an rms below ``min_rms_mm``,
    all changes are scaled up, at most to ``max_sd`` standard deviations.

    Parameters
    ----------
    vertices : (N, 3) the generic head.
    anchors : dict with "eye_r", "eye_l" (eye centres), "mouth" (mouth centre), "nose_tip", (3,).
    unit_mm : millimetres per unit of the head.
    rng : numpy Generator.

    Returns
    -------
    (new vertices (N, 3), info dict: per-measure change in mm, rms and max non-rigid change in mm)
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    origin, axes, _ = face_frame(anchors["eye_r"], anchors["eye_l"], anchors["mouth"])
    local = (vertices - origin) @ axes.T
    anchors_local = {k: (np.asarray(v, dtype=np.float64) - origin) @ axes.T for k, v in anchors.items()}
    modes = subject_modes(local, anchors_local, unit_mm)
    names = sorted(modes)
    sds = rng.uniform(0.5, 1.0, len(names)) * rng.choice([-1.0, 1.0], len(names))

    def build(factor):
        d = sum(modes[name] * ANTHROPOMETRIC_SD_MM[name] * sd * factor for name, sd in zip(names, sds))
        return origin + (local + d) @ axes

    factor = 1.0
    new = build(factor)
    rms = _rms_mm(vertices, new, unit_mm)
    if rms < min_rms_mm:
        factor = min(min_rms_mm / max(rms, 1e-9) * 1.05, max_sd / np.max(np.abs(sds)))
        new = build(factor)
        rms = _rms_mm(vertices, new, unit_mm)
    residual = np.linalg.norm(remove_similarity(vertices, new) - vertices, axis=1) * unit_mm
    info = {
        "changes_sd": {name: round(float(sd * factor), 3) for name, sd in zip(names, sds)},
        "changes_mm": {name: round(float(sd * factor * ANTHROPOMETRIC_SD_MM[name]), 2) for name, sd in zip(names, sds)},
        "nonrigid_rms_mm": round(float(rms), 3),
        "nonrigid_max_mm": round(float(residual.max()), 3),
        "source": "Farkas 1994, Anthropometry of the Head and Face (standard deviations, rounded)",
    }
    return new, info


def _rms_mm(before, after, unit_mm):
    residual = remove_similarity(before, after) - before
    return float(np.sqrt(np.mean(np.sum(residual ** 2, axis=1)))) * unit_mm


# ---------------------------------------------------------------------------------------------
# Alignment and errors
# ---------------------------------------------------------------------------------------------
def similarity_transform(src, dst):
    """Least-squares similarity (s, R, t) with dst ~ s R src + t (Umeyama 1991), R proper.

    >>> src = np.eye(3); s, R, t = similarity_transform(src, 2 * src + 1)
    >>> round(s, 6), np.allclose(R, np.eye(3)), np.allclose(t, 1)
    (2.0, True, True)
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - mu_s, dst - mu_d
    cov = b.T @ a / len(src)
    U, S, Vt = np.linalg.svd(cov)
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1.0
    R = U @ D @ Vt
    var = np.mean(np.sum(a ** 2, axis=1))
    s = float(np.trace(np.diag(S) @ D) / var)
    t = mu_d - s * R @ mu_s
    return s, R, t


def rotation_error_deg(R_a, R_b):
    """Angle in degrees of R_a R_b^T."""
    c = (np.trace(np.asarray(R_a) @ np.asarray(R_b).T) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def camera_errors(fitted, truth, similarity=None):
    """Errors of a fitted camera against the true one.

    ``fitted`` and ``truth`` are dicts with R (3, 3), t (3,), focal_px. With ``similarity`` =
    (s, Q, u) mapping the fitted world onto the true one (X_true = s Q X_fit + u), the fitted
    camera is first expressed in the true world: R' = R Q^T, C' = s Q C + u.

    Returns dict: rotation_deg, centre_error (true world units), focal_rel_error.
    """
    R, t = np.asarray(fitted["R"], float), np.asarray(fitted["t"], float)
    C = -R.T @ t
    if similarity is not None:
        s, Q, u = similarity
        R = R @ Q.T
        C = s * Q @ C + u
    Rt, tt = np.asarray(truth["R"], float), np.asarray(truth["t"], float)
    Ct = -Rt.T @ tt
    return {
        "rotation_deg": rotation_error_deg(R, Rt),
        "centre_error": float(np.linalg.norm(C - Ct)),
        "focal_rel_error": float(abs(fitted["focal_px"] - truth["focal_px"]) / truth["focal_px"]),
    }


# ---------------------------------------------------------------------------------------------
# The camera rig and the clicks
# ---------------------------------------------------------------------------------------------
VIEWS = [  # name, azimuth (degrees, toward the person's left = +X), elevation (degrees)
    ("front", 0.0, 4.0),
    ("left_three_quarter", 45.0, 6.0),
    ("right_three_quarter", -45.0, 6.0),
    ("left_profile", 90.0, 2.0),
    ("right_profile", -90.0, 2.0),
    ("front_high", 0.0, 25.0),       # only with --views 6
]
NEW_VIEW = ("new_view", 28.0, 18.0)


def look_at(center, target, up=(0.0, 0.0, 1.0)):
    """(R, t) of a camera at ``center`` looking at ``target``, world ``up`` up in the image
    (FORMATS.md convention: x_c = R X + t, +z_c forward, +y_c down the image)."""
    center = np.asarray(center, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - center
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, dtype=np.float64))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.vstack([x, y, z])
    return R, -R @ center


def orbit_camera(target, distance, azimuth_deg, elevation_deg, focal_px, width, height):
    """A camera on a sphere around ``target``: azimuth 0 in front of the face (at -Y), positive
    toward the person's left (+X); elevation positive above. Returns a dict R, t, focal_px,
    principal_point, width, height."""
    a, e = math.radians(azimuth_deg), math.radians(elevation_deg)
    direction = np.array([math.sin(a) * math.cos(e), -math.cos(a) * math.cos(e), math.sin(e)])
    R, t = look_at(np.asarray(target, dtype=np.float64) + distance * direction, target)
    return {"R": R, "t": t, "focal_px": float(focal_px),
            "principal_point": np.array([width / 2.0, height / 2.0]), "width": int(width), "height": int(height)}


def project(camera, points):
    """World (N, 3) -> pixels (N, 2) and camera depth (N,), FORMATS.md convention."""
    xc = np.asarray(points, dtype=np.float64) @ np.asarray(camera["R"]).T + np.asarray(camera["t"])
    uv = camera["focal_px"] * xc[:, :2] / xc[:, 2:3] + np.asarray(camera["principal_point"])
    return uv, xc[:, 2]


def noisy_clicks(pixels, sigma_px, rng):
    """The feature clicks: projected positions plus Gaussian noise of ``sigma_px`` per axis."""
    pixels = np.asarray(pixels, dtype=np.float64)
    return pixels + rng.normal(0.0, sigma_px, pixels.shape)


def polygon_normals(vertices, face_offsets, face_vertices):
    """Area-weighted polygon normals (Newell's method, vectorised) of polygons given as
    face_offsets (F+1,) into face_vertices (C,)."""
    vertices = np.asarray(vertices, dtype=np.float64)
    offsets = np.asarray(face_offsets)
    corners = np.asarray(face_vertices)
    face_of_corner = np.repeat(np.arange(len(offsets) - 1), np.diff(offsets))
    nxt = np.arange(len(corners)) + 1
    ends = offsets[1:] - 1
    nxt[ends] = offsets[:-1]
    a, b = vertices[corners], vertices[corners[nxt]]
    cross = np.cross(a, b)
    normals = np.zeros((len(offsets) - 1, 3))
    np.add.at(normals, face_of_corner, cross)
    return normals / 2.0


def front_facing_edges(vertices, face_offsets, face_vertices, camera_center):
    """Unique edges (E, 2) of the polygons that face ``camera_center`` (normal toward it)."""
    vertices = np.asarray(vertices, dtype=np.float64)
    offsets = np.asarray(face_offsets)
    corners = np.asarray(face_vertices)
    normals = polygon_normals(vertices, offsets, corners)
    first = corners[offsets[:-1]]
    facing = np.einsum("ij,ij->i", normals, np.asarray(camera_center) - vertices[first]) > 0
    face_of_corner = np.repeat(np.arange(len(offsets) - 1), np.diff(offsets))
    nxt = np.arange(len(corners)) + 1
    nxt[offsets[1:] - 1] = offsets[:-1]
    keep = facing[face_of_corner]
    edges = np.sort(np.column_stack([corners[keep], corners[nxt][keep]]), axis=1)
    return np.unique(edges, axis=0)


def image_difference(a, b, threshold=0.02):
    """How far two renders of the same view differ where both show the head.

    The background is the colour of the top-left pixel; a pixel is "head" where it differs
    from it by more than ``threshold`` in some channel. Returns mean absolute difference per
    channel over the pixels that are head in both (in 8-bit sRGB steps), the fraction of
    such pixels, and the intersection over union of the two head masks (silhouette agreement).
    """
    a = np.asarray(a, dtype=np.float64)[..., :3]
    b = np.asarray(b, dtype=np.float64)[..., :3]
    mask_a = np.any(np.abs(a - a[0, 0]) > threshold, axis=2)
    mask_b = np.any(np.abs(b - b[0, 0]) > threshold, axis=2)
    both = mask_a & mask_b
    union = mask_a | mask_b
    mean = float(np.mean(np.abs(a[both] - b[both]))) * 255.0 if both.any() else None
    return {"mean_abs_srgb_8bit": None if mean is None else round(mean, 2),
            "head_pixels": round(float(both.mean()), 4),
            "silhouette_iou": round(float(both.sum() / max(union.sum(), 1)), 4)}


# ---------------------------------------------------------------------------------------------
# The subject's expressions: displacement fields on the default head
# ---------------------------------------------------------------------------------------------
#: The demo subject's expressions and how far they move the face (mm, degrees). Moderate
#: everyday expressions, after the FACS action units they imitate (Ekman & Friesen 1978):
#: AU12 lip-corner puller (smile), AU26/27 jaw drop, AU1+2 inner and outer brow raiser.
EXPRESSION_PARAMETERS = {
    "smile": {"corner_up_mm": 4.0, "corner_out_mm": 3.0, "corner_back_mm": 2.0, "corner_radius_mm": 13.0,
              "cheek_up_mm": 2.0, "cheek_radius_mm": 16.0},
    "jaw_open": {"angle_deg": 7.0, "hinge_back_mm": 80.0, "hinge_below_eyes_mm": 30.0, "lip_band_mm": 8.0},
    "brow_raise": {"up_mm": 4.5, "radius_mm": 13.0, "forehead_up_mm": 1.5, "forehead_radius_mm": 26.0},
}
EXPRESSIONS = tuple(EXPRESSION_PARAMETERS)


def _rotation_x(angle_deg):
    a = math.radians(angle_deg)
    return np.array([[1.0, 0.0, 0.0], [0.0, math.cos(a), -math.sin(a)], [0.0, math.sin(a), math.cos(a)]])


def expression_fields(vertices, anchors, unit_mm, parameters=None):
    """The subject's true expressions as displacement fields of the head's vertices.

    All fields are smooth and placed from the head's own features, in the face frame
    (``face_frame``: x toward the person's left, y into the head, z up):

    - "smile": each mouth corner (iBUG 49 / 55) pulled up, outward and back by a Gaussian of
      radius ``corner_radius_mm`` around it, and the cheek above it lifted by a wider Gaussian;
    - "jaw_open": the lower face rotated by ``angle_deg`` about a left-right hinge axis behind
      and below the eyes (the temporomandibular joints), weighted by a smooth step across the
      lip line (the upper lip stays) that fades out behind the hinge and down the neck,
      d = w (R (p - h) + h - p);
    - "brow_raise": each eyebrow lifted by a Gaussian around its centre, the forehead above it a
      little.

    Parameters
    ----------
    vertices : (N, 3) the head (the default head's topology), head units.
    anchors : dict with "eye_r", "eye_l", "mouth", "mouth_corner_r", "mouth_corner_l" (3,) and
        "brow_r", "brow_l" ((K, 3) points along each eyebrow), head units.
    unit_mm : millimetres per head unit.
    parameters : dict like ``EXPRESSION_PARAMETERS`` (the default).

    Returns
    -------
    dict name -> (N, 3) displacement in head units (world axes).
    """
    p = EXPRESSION_PARAMETERS if parameters is None else parameters
    vertices = np.asarray(vertices, dtype=np.float64)
    origin, axes, _ = face_frame(anchors["eye_r"], anchors["eye_l"], anchors["mouth"])

    def local(points):
        return (np.asarray(points, dtype=np.float64) - origin) @ axes.T

    v = local(vertices)
    mm = 1.0 / unit_mm
    fields = {}

    s = p["smile"]
    d = np.zeros_like(v)
    for corner in (local(anchors["mouth_corner_r"]), local(anchors["mouth_corner_l"])):
        side = 1.0 if corner[0] > 0 else -1.0
        w = _bump(v, corner, s["corner_radius_mm"] * mm)
        d += w[:, None] * np.array([side * s["corner_out_mm"], s["corner_back_mm"], s["corner_up_mm"]]) * mm
        cheek = corner + np.array([side * 10.0, 0.0, 20.0]) * mm
        d[:, 2] += _bump(v, cheek, s["cheek_radius_mm"] * mm) * s["cheek_up_mm"] * mm
    fields["smile"] = d @ axes

    j = p["jaw_open"]
    mouth = local(anchors["mouth"])
    hinge = np.array([0.0, j["hinge_back_mm"] * mm, -j["hinge_below_eyes_mm"] * mm])
    R = _rotation_x(j["angle_deg"])      # +x rotation: points in front of the hinge go down
    rotated = (v - hinge) @ R.T + hinge
    band = j["lip_band_mm"] * mm
    chin = mouth[2] - 0.75 * (0.0 - mouth[2])          # as _framing: 0.75 eye-mouth below the mouth
    w = _smoothstep(0.5 + (mouth[2] - v[:, 2]) / band)  # the lower lip and below
    w *= _smoothstep((hinge[1] - 15.0 * mm - v[:, 1]) / (40.0 * mm))   # not behind the hinge
    w *= _smoothstep((v[:, 2] - (chin - 60.0 * mm)) / (40.0 * mm))     # fading down the neck
    fields["jaw_open"] = (w[:, None] * (rotated - v)) @ axes

    b = p["brow_raise"]
    d = np.zeros_like(v)
    for brow in (local(anchors["brow_r"]), local(anchors["brow_l"])):
        centre = brow.reshape(-1, 3).mean(axis=0)
        d[:, 2] += _bump(v, centre, b["radius_mm"] * mm) * b["up_mm"] * mm
        d[:, 2] += _bump(v, centre + np.array([0.0, 0.0, 25.0]) * mm, b["forehead_radius_mm"] * mm) \
            * b["forehead_up_mm"] * mm
    fields["brow_raise"] = d @ axes
    return fields


def head_motion(rng, centre, unit_mm, angle_deg=(4.0, 8.0), shift_mm=(10.0, 20.0)):
    """A random rigid motion of the head between photo sessions: a turn of ``angle_deg``
    (uniform in the range) about a random axis through ``centre`` and a shift of ``shift_mm``
    in a random direction. Returns (R (3, 3), t (3,), angle in degrees, shift in mm), with
    X' = R X + t."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = float(rng.uniform(*angle_deg))
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    a = math.radians(angle)
    R = np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    shift = float(rng.uniform(*shift_mm))
    centre = np.asarray(centre, dtype=np.float64)
    return R, centre - R @ centre + direction * shift / unit_mm, angle, shift


def moving_vertex_error(captured, neutral, true_expression, true_neutral, similarity, moving_mm, unit_mm):
    """Issue 11's benchmark measure on one expression: (captured - fitted neutral), mapped to
    the truth's frame by the neutral fit's similarity (s, Q, u) only (the expression itself is
    not aligned), against (true expression - true neutral).

    Returns dict: median error (mm) over the vertices the expression moves by more than
    ``moving_mm``, their median motion, their count, and the median error over the others."""
    s, Q, _ = similarity
    ours = s * (np.asarray(captured) - np.asarray(neutral)) @ np.asarray(Q).T
    truth = np.asarray(true_expression) - np.asarray(true_neutral)
    motion = np.linalg.norm(truth, axis=1) * unit_mm
    error = np.linalg.norm(ours - truth, axis=1) * unit_mm
    moving = motion > moving_mm
    return {"median_error_moving_mm": float(np.median(error[moving])) if moving.any() else None,
            "median_motion_mm": float(np.median(motion[moving])) if moving.any() else None,
            "moving_vertices": int(moving.sum()),
            "median_error_static_mm": float(np.median(error[~moving])) if (~moving).any() else None}
