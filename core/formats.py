"""Readers, validators and writers of FaceSynth's JSON files (``../shared/FORMATS.md``).

``points.json`` (features clicked on photos), ``landmarks.json`` (feature -> mesh vertex),
``cameras.json`` (fitted cameras and 3D feature positions), target files for ``deform``
(``{"name": [x, y, z]}`` or a ``cameras.json``) and ``features.json`` (a feature set).

A file that does not match FORMATS.md raises ``InputError`` naming the file, the JSON path of
the offending value and what was expected, e.g.::

    points.json: photos[2].points.nose_tip: expected [x, y] of two finite numbers, got [12.0]

Unknown keys are ignored with a ``FormatWarning`` (``warnings.warn``; the parsed objects also
keep them in ``.warnings``), never an error. Booleans are never accepted as numbers, NaN and
infinities never as coordinates, duplicated JSON keys are an error (which value was meant?).

Examples
--------
>>> pts = parse_points({"photos": [{"image": "a.jpg", "width": 100, "height": 80,
...                                 "points": {"nose_tip": [50.5, 40.0]}}]})
>>> pts.photos[0].principal_point.tolist(), pts.photos[0].focal_px
([50.0, 40.0], None)
>>> parse_landmarks({"nose_tip": 3}, "landmarks.json", n_vertices=2)
Traceback (most recent call last):
...
core.errors.InputError: landmarks.json: nose_tip: vertex index 3 outside 0..1 (the mesh has 2 vertices)
"""
from dataclasses import dataclass, field
import json
import math
import os
import pathlib
import re
import warnings

import numpy as np

from .camera import Camera
from .errors import InputError

__all__ = [
    "FormatWarning", "PhotoPoints", "PointsFile", "CamerasFile",
    "load_json", "loads_json", "read_points", "parse_points", "points_to_json",
    "read_landmarks", "parse_landmarks", "landmarks_to_json",
    "read_cameras", "parse_cameras", "cameras_to_json",
    "read_targets", "parse_targets", "read_features", "parse_features",
    "MAX_IMAGE_SIZE", "proper_rotation",
]

#: Largest accepted photo width or height, in pixels (a 1-gigapixel panorama is still fine).
MAX_IMAGE_SIZE = 1_000_000
#: Largest accepted magnitude of any coordinate (pixels or mesh units); beyond it is garbage.
MAX_COORDINATE = 1e12
#: How far from orthonormal a cameras.json ``R`` may be (max |R^T R - I|) before it is rejected;
#: within it, R is replaced by the nearest rotation (hand-written files carry 4-6 decimals).
ROTATION_TOLERANCE = 1e-3

FEATURE_NAME = re.compile(r"[a-z0-9_]+")
SIDES = ("left", "right", "centre")


class FormatWarning(UserWarning):
    """Something in an input file was ignored (an unknown key) or looks odd but is valid."""


# --------------------------------------------------------------------------- helpers

class _Ctx:
    """The file being read: its name for messages and the warnings collected."""

    def __init__(self, source):
        self.source = str(source)
        self.warnings = []

    def fail(self, path, expected, value=...):
        got = "" if value is ... else f", got {_show(value)}"
        where = f"{path}: " if path else ""
        raise InputError(f"{where}{expected}{got}", source=self.source)

    def warn(self, message):
        text = f"{self.source}: {message}"
        self.warnings.append(text)
        warnings.warn(text, FormatWarning, stacklevel=4)

    def unknown(self, path, obj, known):
        for key in obj:
            if key not in known:
                self.warn(f"{_join(path, key)}: unknown key ignored")


_LINE_BREAKS = {ord(c): f"\\u{ord(c):04x}" for c in "\n\r\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029"}


def _show(value, limit=60):
    try:
        text = json.dumps(value, allow_nan=True, ensure_ascii=False)
    except (TypeError, ValueError, RecursionError):
        try:
            text = repr(value)
        except RecursionError:
            text = "a deeply nested value"
    # Keep the message on one line whatever the file holds (str.splitlines breaks at all of these).
    text = text.translate(_LINE_BREAKS)
    return text if len(text) <= limit else text[:limit - 3] + "..."


_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_\-]*")


def _join(path, key):
    """JSON path of ``key`` inside ``path``: ``photos[2].points.nose_tip``, ``points["a b"]``."""
    if isinstance(key, int):
        return f"{path}[{key}]"
    if not _IDENT.fullmatch(key):
        return f"{path}[{_show(key)}]"
    return f"{path}.{key}" if path else key


def _is_number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _ok(value, limit=MAX_COORDINATE):
    """A JSON number (not a bool), finite and within +-limit (huge integers included)."""
    if isinstance(value, bool):
        return False
    if isinstance(value, int):
        return -limit <= value <= limit
    return isinstance(value, float) and math.isfinite(value) and -limit <= value <= limit


def _finite(ctx, path, value, what="a finite number"):
    if not _ok(value):
        ctx.fail(path, f"expected {what}", value)
    return float(value)


def _positive(ctx, path, value, what="a positive finite number"):
    if not _ok(value) or not value > 0:
        ctx.fail(path, f"expected {what}", value)
    return float(value)


def _vector(ctx, path, value, n, what):
    if (not isinstance(value, list) or len(value) != n
            or not all(_ok(v) for v in value)):
        ctx.fail(path, f"expected {what}", value)
    return np.array(value, dtype=np.float64)


def _size(ctx, path, value):
    if not _ok(value, MAX_IMAGE_SIZE) or value != int(value) or not 1 <= value:
        ctx.fail(path, f"expected a whole number of pixels from 1 to {MAX_IMAGE_SIZE}", value)
    return int(value)


def _name(ctx, path, value):
    if not isinstance(value, str) or not value.strip():
        ctx.fail(path, "expected a non-empty feature name (a string)", value)
    return value


def _object(ctx, path, value, what="a JSON object {...}"):
    if not isinstance(value, dict):
        ctx.fail(path, f"expected {what}", value)
    return value


class _Duplicated(dict):
    """A decoded JSON object in which ``key`` appeared more than once."""

    duplicate = None


def _no_duplicates(pairs):
    seen = {}
    for key, value in pairs:
        if key in seen:
            seen = _Duplicated(seen)
            seen.duplicate = key
            break
        seen[key] = value
    return seen


def _find_duplicate(node, path=""):
    """(JSON path, key) of the first object that had a key twice, or None."""
    stack = [(node, path)]
    while stack:
        node, path = stack.pop()
        if isinstance(node, _Duplicated):
            return path, node.duplicate
        if isinstance(node, dict):
            stack.extend((v, _join(path, k)) for k, v in reversed(list(node.items())))
        elif isinstance(node, list):
            stack.extend((v, f"{path}[{i}]") for i, v in reversed(list(enumerate(node))))
    return None


def _reject_constant(name):
    raise ValueError(f"{name} is not a number JSON allows")


def load_json(path):
    """Read a JSON file strictly: UTF-8 (a BOM is allowed), no NaN/Infinity, no duplicate keys.

    Returns the decoded value; raises ``InputError`` naming the file (and the line for syntax
    errors).
    """
    path = pathlib.Path(path)
    try:
        data = path.read_bytes()
    except OSError as error:
        raise InputError(f"cannot read the file ({error.strerror or error})", source=str(path)) from None
    return loads_json(data, str(path))


def loads_json(data, source):
    """``load_json`` on bytes or text already in memory."""
    if isinstance(data, (bytes, bytearray)):
        try:
            data = bytes(data).decode("utf-8-sig")
        except UnicodeDecodeError as error:
            raise InputError(f"not UTF-8 text (byte {error.start})", source=source) from None
    elif data.startswith("\ufeff"):
        data = data[1:]
    try:
        value = json.loads(data, object_pairs_hook=_no_duplicates, parse_constant=_reject_constant)
    except json.JSONDecodeError as error:
        raise InputError(f"not valid JSON: {error.msg} at line {error.lineno} column {error.colno}",
                         source=source) from None
    except RecursionError:
        raise InputError("not valid JSON: nested too deeply", source=source) from None
    except ValueError as error:  # NaN/Infinity constants, integers beyond Python's digit limit
        text = "an integer with too many digits" if "digits" in str(error) else str(error)
        raise InputError(f"not valid JSON: {text}", source=source) from None
    found = _find_duplicate(value)
    if found is not None:
        path, key = found
        raise InputError(f"{path + ': ' if path else ''}the key {_show(key)} appears twice (which one is meant?)",
                         source=source)
    return value


# --------------------------------------------------------------------------- points.json

@dataclass
class PhotoPoints:
    """One photo of a points.json.

    ``focal_px`` is None when unknown (the fit estimates it); it is computed from ``focal_mm``
    and ``sensor_width_mm`` when only those are given (f_px = focal_mm / sensor_width_mm * width).
    ``principal_point`` defaults to the image centre (width / 2, height / 2).
    """

    image: str
    width: int
    height: int
    focal_px: float
    principal_point: np.ndarray
    points: dict
    focal_mm: float = None
    sensor_width_mm: float = None
    sources: dict = field(default_factory=dict)      # name -> source, the points not clicked only
    confidence: dict = field(default_factory=dict)   # name -> [0, 1]

    def source(self, name):
        """How the point got there (FORMATS.md ``sources``): "clicked" unless listed."""
        return self.sources.get(name, "clicked")

    def names(self):
        return list(self.points)

    def array(self, names):
        """(len(names), 2) pixel positions of ``names`` (all must be in this photo)."""
        return np.array([self.points[n] for n in names], dtype=np.float64).reshape(-1, 2)


@dataclass
class PointsFile:
    photos: list
    initial: list = None
    base_dir: pathlib.Path = field(default_factory=pathlib.Path)
    warnings: list = field(default_factory=list)

    def feature_names(self):
        """Every feature name, in order of first appearance."""
        seen = {}
        for photo in self.photos:
            for name in photo.points:
                seen.setdefault(name, None)
        return list(seen)

    def image_path(self, photo):
        """The photo's image path resolved against the JSON file's folder."""
        return self.base_dir / photo.image


_WHAT = {"image": "the image's path", "width": "the photo's width in pixels",
         "height": "the photo's height in pixels", "points": "an object of feature name -> [x, y]",
         "R": "a 3 x 3 rotation matrix", "t": "[tx, ty, tz]"}

_PHOTO_KEYS = {"image", "width", "height", "focal_px", "focal_mm", "sensor_width_mm", "principal_point", "points",
               "sources", "confidence"}
#: FORMATS.md ``sources``: how a point got there ("clicked" when not listed).
POINT_SOURCES = ("clicked", "detected", "projected", "mirrored")
#: The sources a fit uses; "projected" and "mirrored" points are proposals until accepted.
FIT_SOURCES = ("clicked", "detected")


def read_points(path):
    """Read and validate a points.json (FORMATS.md) -> ``PointsFile``."""
    path = pathlib.Path(path)
    return parse_points(load_json(path), source=str(path), base_dir=path.parent)



def _top_level_list(ctx, data, key, what, shape, other_keys=()):
    """The non-empty list under ``key`` of a file whose top level is the object ``shape``;
    warns of keys other than ``key`` and ``other_keys``."""
    _object(ctx, "", data, f"a JSON object {shape} at the top level")
    ctx.unknown("", data, {key, *other_keys})
    if key not in data:
        ctx.fail(key, f"missing: expected a list of {what}")
    items = data[key]
    if not isinstance(items, list) or not items:
        ctx.fail(key, f"expected a non-empty list of {what}", items)
    return items


def parse_points(data, source="points.json", base_dir=None):
    """Validate decoded points.json content -> ``PointsFile``.

    Requires at least one photo; each needs ``image``, ``width``, ``height`` and ``points``
    (feature -> [x, y], finite). ``initial`` (optional) is a list of names; a repeated one, or
    one that occurs in no photo, only warns. How many photos and shared features a fit needs is the fit's check.
    """
    ctx = _Ctx(source)
    photos_raw = _top_level_list(ctx, data, "photos", "photos", "{\"photos\": [...]}", {"initial"})
    photos = []
    first_of = {}  # image path -> the first photo naming it
    for i, raw in enumerate(photos_raw):
        photo = _parse_photo_points(ctx, f"photos[{i}]", raw)
        # One image under two photos is a copy-paste slip: the second camera would be fitted to
        # the first photo's points and its pixels baked through the wrong camera.
        key = os.path.normpath(os.path.join(str(base_dir or ""), photo.image))
        if key in first_of:
            ctx.fail(f"photos[{i}].image", f"{_show(photo.image)} is photos[{first_of[key]}]'s image too; "
                     "each photo needs its own")
        first_of[key] = i
        photos.append(photo)
    initial = None
    if data.get("initial") is not None:
        raw = data["initial"]
        if not isinstance(raw, list):
            ctx.fail("initial", "expected a list of feature names", raw)
        known = {name for photo in photos for name in photo.points}
        initial = []
        for j, name in enumerate(raw):
            _name(ctx, f"initial[{j}]", name)
            if name in initial:
                ctx.warn(f"initial[{j}]: {_show(name)} is listed twice")
                continue
            if name not in known:
                # The add-on exports every feature marked initial, placed or not: not an error.
                ctx.warn(f"initial[{j}]: {_show(name)} is in no photo's points")
            initial.append(name)
    return PointsFile(photos, initial, pathlib.Path(base_dir) if base_dir is not None else pathlib.Path("."),
                      ctx.warnings)


def _parse_photo_points(ctx, path, raw):
    _object(ctx, path, raw, "a photo object {\"image\": ..., \"width\": ..., \"height\": ..., \"points\": {...}}")
    ctx.unknown(path, raw, _PHOTO_KEYS)
    for key in ("image", "width", "height", "points"):
        if key not in raw:
            ctx.fail(_join(path, key), f"missing: expected {_WHAT[key]}")
    image = raw["image"]
    if not isinstance(image, str) or not image:
        ctx.fail(_join(path, "image"), "expected the image's path (a non-empty string)", image)
    width = _size(ctx, _join(path, "width"), raw["width"])
    height = _size(ctx, _join(path, "height"), raw["height"])
    focal_px, focal_mm, sensor = _focal(ctx, path, raw, width)
    if raw.get("principal_point") is not None:
        pp = _vector(ctx, _join(path, "principal_point"), raw["principal_point"], 2,
                     "[cx, cy] of two finite numbers")
    else:
        pp = np.array([width / 2.0, height / 2.0])
    points_raw = _object(ctx, _join(path, "points"), raw["points"], "an object of feature name -> [x, y]")
    points = {}
    for name, xy in points_raw.items():
        where = _join(_join(path, "points"), name)
        _name(ctx, where, name)
        points[name] = _vector(ctx, where, xy, 2, "[x, y] of two finite numbers")
        x, y = points[name]
        if far_outside(x, y, width, height):
            ctx.warn(f"{where}: [{x:g}, {y:g}] lies far outside the {width} x {height} image")
    sources, confidence = _point_annotations(ctx, path, raw, points)
    return PhotoPoints(image, width, height, focal_px, pp, points, focal_mm, sensor, sources, confidence)


def _point_annotations(ctx, path, raw, points):
    """The optional ``sources`` (name -> one of POINT_SOURCES) and ``confidence`` (name -> [0, 1])
    of a photo; names not in its points only warn. ``sources`` keeps the non-clicked ones."""
    sources, confidence = {}, {}
    if raw.get("sources") is not None:
        for name, value in _object(ctx, _join(path, "sources"), raw["sources"],
                                   "an object of feature name -> source").items():
            where = _join(_join(path, "sources"), name)
            if value not in POINT_SOURCES:
                ctx.fail(where, f"expected one of {', '.join(repr(v) for v in POINT_SOURCES)}", value)
            if name not in points:
                ctx.warn(f"{where}: no point of that name in this photo")
            elif value != "clicked":
                sources[name] = value
    if raw.get("confidence") is not None:
        for name, value in _object(ctx, _join(path, "confidence"), raw["confidence"],
                                   "an object of feature name -> a number in [0, 1]").items():
            where = _join(_join(path, "confidence"), name)
            if not _is_number(value) or not 0.0 <= value <= 1.0:
                ctx.fail(where, "expected a number in [0, 1]", value)
            if name not in points:
                ctx.warn(f"{where}: no point of that name in this photo")
            else:
                confidence[name] = float(value)
    return sources, confidence


def fit_points(points):
    """The ``PointsFile`` a fit uses: each photo's clicked and detected points only (FORMATS.md:
    projected and mirrored points are proposals until accepted). The same object when no photo
    has a proposal."""
    import dataclasses

    if not any(s not in FIT_SOURCES for p in points.photos for s in p.sources.values()):
        return points
    photos = []
    for p in points.photos:
        keep = {n: xy for n, xy in p.points.items() if p.source(n) in FIT_SOURCES}
        photos.append(dataclasses.replace(p, points=keep, sources={n: s for n, s in p.sources.items() if n in keep},
                                          confidence={n: c for n, c in p.confidence.items() if n in keep}))
    return dataclasses.replace(points, photos=photos)


def _focal(ctx, path, raw, width):
    focal_px = focal_mm = sensor = None
    if raw.get("focal_mm") is not None:
        focal_mm = _positive(ctx, _join(path, "focal_mm"), raw["focal_mm"], "a positive focal length in mm")
    if raw.get("sensor_width_mm") is not None:
        sensor = _positive(ctx, _join(path, "sensor_width_mm"), raw["sensor_width_mm"],
                           "a positive sensor width in mm")
    if raw.get("focal_px") is not None:
        focal_px = _positive(ctx, _join(path, "focal_px"), raw["focal_px"], "a positive focal length in pixels")
    elif focal_mm is not None:
        if sensor is None:
            ctx.fail(_join(path, "sensor_width_mm"), "missing: focal_mm needs sensor_width_mm (or give focal_px)")
        focal_px = focal_mm / sensor * width
    return focal_px, focal_mm, sensor


def points_to_json(points):
    """``PointsFile`` -> JSON-ready dict (``parse_points`` of it gives the same content)."""
    photos = []
    for p in points.photos:
        entry = {"image": p.image, "width": int(p.width), "height": int(p.height)}
        if p.focal_mm is not None and p.sensor_width_mm is not None:
            entry["focal_mm"] = float(p.focal_mm)
            entry["sensor_width_mm"] = float(p.sensor_width_mm)
        if p.focal_px is not None:
            entry["focal_px"] = float(p.focal_px)
        entry["principal_point"] = [float(v) for v in p.principal_point]
        entry["points"] = {name: [float(v) for v in xy] for name, xy in p.points.items()}
        if p.sources:
            entry["sources"] = dict(p.sources)
        if p.confidence:
            entry["confidence"] = {name: float(v) for name, v in p.confidence.items()}
        photos.append(entry)
    out = {"photos": photos}
    if points.initial is not None:
        out["initial"] = list(points.initial)
    return out


# --------------------------------------------------------------------------- landmarks.json

def read_landmarks(path, n_vertices=None):
    """Read a landmarks.json -> {feature name: 0-based vertex index}.

    With ``n_vertices`` every index must lie in 0..n_vertices-1. Two features on one vertex
    are an error (they could not move apart).
    """
    path = pathlib.Path(path)
    return parse_landmarks(load_json(path), source=str(path), n_vertices=n_vertices)


def parse_landmarks(data, source="landmarks.json", n_vertices=None):
    """Validate decoded landmarks.json content (see ``read_landmarks``)."""
    ctx = _Ctx(source)
    _object(ctx, "", data, "a JSON object of feature name -> vertex index at the top level")
    if not data:
        ctx.fail("", "expected at least one feature -> vertex index, got an empty object")
    out, by_vertex = {}, {}
    for name, index in data.items():
        where = _join("", name)
        _name(ctx, where, name)
        if not isinstance(index, int) or isinstance(index, bool) or index < 0:
            ctx.fail(where, "expected a 0-based vertex index (a non-negative integer)", index)
        if n_vertices is not None and index >= n_vertices:
            ctx.fail(where, f"vertex index {index} outside 0..{n_vertices - 1} (the mesh has {n_vertices} vertices)")
        if index in by_vertex:
            ctx.fail(where, f"vertex {index} is already feature {_show(by_vertex[index])}: "
                            "each feature needs its own vertex")
        by_vertex[index] = name
        out[name] = int(index)
    return out


def landmarks_to_json(landmarks):
    return {str(name): int(index) for name, index in landmarks.items()}


# --------------------------------------------------------------------------- cameras.json

@dataclass
class CamerasFile:
    """A cameras.json: one ``Camera`` per photo (``image``, size and intrinsics inside), the
    per-photo ``rms_px`` (None where unknown) and the feature positions ``points3d``."""

    cameras: list
    rms_px: list
    points3d: dict
    base_dir: pathlib.Path = field(default_factory=pathlib.Path)
    warnings: list = field(default_factory=list)


_CAMERA_KEYS = {"image", "width", "height", "focal_px", "focal_mm", "sensor_width_mm", "principal_point",
                "R", "t", "rms_px"}


def proper_rotation(R, tolerance=ROTATION_TOLERANCE):
    """The rotation nearest to ``R`` (SVD), or None if R is not within ``tolerance`` of one.

    R must be close to orthonormal (max |R^T R - I| <= tolerance) with determinant +1
    (a reflection is not a camera rotation).
    """
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        return None
    if np.max(np.abs(R.T @ R - np.eye(3))) > tolerance or np.linalg.det(R) <= 0:
        return None
    u, _, vt = np.linalg.svd(R)
    return u @ vt


def read_cameras(path):
    """Read and validate a cameras.json -> ``CamerasFile``."""
    path = pathlib.Path(path)
    return parse_cameras(load_json(path), source=str(path), base_dir=path.parent)


def parse_cameras(data, source="cameras.json", base_dir=None):
    """Validate decoded cameras.json content -> ``CamerasFile``.

    Each photo needs ``image``, ``width``, ``height``, ``focal_px`` (or ``focal_mm`` with
    ``sensor_width_mm``), ``R`` (a proper rotation, see ``proper_rotation``) and ``t``;
    ``principal_point`` defaults to the image centre and ``rms_px`` is optional (null or >= 0).
    ``points3d`` (optional) maps feature names to [x, y, z].
    """
    ctx = _Ctx(source)
    photos_raw = _top_level_list(ctx, data, "photos", "cameras", "{\"photos\": [...], \"points3d\": {...}}",
                                 {"points3d"})
    cameras, rms = [], []
    for i, raw in enumerate(photos_raw):
        path = f"photos[{i}]"
        _object(ctx, path, raw, "a camera object")
        ctx.unknown(path, raw, _CAMERA_KEYS)
        for key in ("image", "width", "height", "R", "t"):
            if key not in raw:
                ctx.fail(_join(path, key), f"missing: expected {_WHAT[key]}")
        image = raw["image"]
        if not isinstance(image, str) or not image:
            ctx.fail(_join(path, "image"), "expected the image's path (a non-empty string)", image)
        width = _size(ctx, _join(path, "width"), raw["width"])
        height = _size(ctx, _join(path, "height"), raw["height"])
        focal_px, _, _ = _focal(ctx, path, raw, width)
        if focal_px is None:
            ctx.fail(_join(path, "focal_px"), "missing: a camera needs its focal length")
        if raw.get("principal_point") is not None:
            pp = _vector(ctx, _join(path, "principal_point"), raw["principal_point"], 2,
                         "[cx, cy] of two finite numbers")
        else:
            pp = np.array([width / 2.0, height / 2.0])
        R_raw = raw["R"]
        if not isinstance(R_raw, list) or len(R_raw) != 3:
            ctx.fail(_join(path, "R"), "expected a 3 x 3 rotation matrix (three rows of three numbers)", R_raw)
        rows = [_vector(ctx, f"{_join(path, 'R')}[{r}]", row, 3, "a row of three finite numbers")
                for r, row in enumerate(R_raw)]
        R = proper_rotation(np.array(rows))
        if R is None:
            ctx.fail(_join(path, "R"), "expected a proper rotation (orthonormal rows, determinant +1)", R_raw)
        t = _vector(ctx, _join(path, "t"), raw["t"], 3, "[tx, ty, tz] of three finite numbers")
        r = raw.get("rms_px")
        if r is not None:
            if not _ok(r) or r < 0:
                ctx.fail(_join(path, "rms_px"), "expected a non-negative number of pixels or null", r)
            r = float(r)
        cameras.append(Camera(R, t, focal_px, pp, width, height, image=image))
        rms.append(r)
    points3d = _points3d(ctx, "points3d", data.get("points3d", {}))
    return CamerasFile(cameras, rms, points3d,
                       pathlib.Path(base_dir) if base_dir is not None else pathlib.Path("."), ctx.warnings)


def _points3d(ctx, path, raw):
    if raw is None:
        return {}
    _object(ctx, path, raw, "an object of feature name -> [x, y, z]")
    out = {}
    for name, xyz in raw.items():
        where = _join(path, name)
        _name(ctx, where, name)
        out[name] = _vector(ctx, where, xyz, 3, "[x, y, z] of three finite numbers")
    return out


def cameras_to_json(cameras_file):
    """``CamerasFile`` -> JSON-ready dict in FORMATS.md's layout.

    Raises ``ValueError`` (a programming error, not bad input) if a camera has no image path,
    its R is not a proper rotation or a value is not finite; R is written as the nearest exact
    rotation.
    """
    photos = []
    rms_list = list(cameras_file.rms_px) + [None] * (len(cameras_file.cameras) - len(cameras_file.rms_px))
    for cam, rms in zip(cameras_file.cameras, rms_list):
        R = proper_rotation(cam.R, tolerance=1e-6)
        if R is None:
            raise ValueError(f"camera {cam.image!r}: R is not a proper rotation")
        values = [cam.focal_px, *cam.principal_point, *cam.t]
        if not all(math.isfinite(v) for v in values) or cam.focal_px <= 0:
            raise ValueError(f"camera {cam.image!r}: focal length, principal point and t must be finite")
        if not isinstance(cam.image, str) or not cam.image:
            raise ValueError("every camera written to a cameras.json needs its image path (Camera.image)")
        entry = {"image": cam.image}
        entry.update({"width": int(cam.width), "height": int(cam.height), "focal_px": float(cam.focal_px),
                 "principal_point": [float(v) for v in cam.principal_point],
                      "R": R.tolist(), "t": [float(v) for v in cam.t]})
        if rms is not None:
            if not math.isfinite(rms):
                raise ValueError(f"camera {cam.image!r}: rms_px must be finite")
            entry["rms_px"] = float(rms)
        else:
            entry["rms_px"] = None
        photos.append(entry)
    points3d = {}
    for name, xyz in cameras_file.points3d.items():
        xyz = np.asarray(xyz, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(xyz)):
            raise ValueError(f"points3d {name!r} must be finite")
        points3d[str(name)] = [float(v) for v in xyz]
    return {"photos": photos, "points3d": points3d}


# --------------------------------------------------------------------------- targets

def read_targets(path):
    """Target feature positions for ``deform``: {name: (3,) array}.

    The file is either ``{"name": [x, y, z], ...}`` or a cameras.json (recognised by its
    ``points3d`` key), whose ``points3d`` are used.
    """
    path = pathlib.Path(path)
    return parse_targets(load_json(path), source=str(path))


def parse_targets(data, source="targets.json"):
    ctx = _Ctx(source)
    _object(ctx, "", data, "a JSON object of feature name -> [x, y, z] (or a cameras.json)")
    if "points3d" in data and isinstance(data["points3d"], dict):
        if "photos" in data:
            targets = parse_cameras(data, source).points3d
        else:
            targets = _points3d(ctx, "points3d", data["points3d"])
        where = "points3d"
    else:
        targets = _points3d(ctx, "", data)
        where = ""
    if not targets:
        ctx.fail(where, "expected at least one feature -> [x, y, z], got none")
    return targets


def far_outside(x, y, width, height):
    """Whether a point at (x, y) lies more than the image's own size beyond a ``width`` x
    ``height`` image: no feature of the photographed face is there; a slip of the hand or a
    point of another photo is (the points reader warns, and so does the add-on's Fit)."""
    return not (-width <= x <= 2 * width and -height <= y <= 2 * height)


# --------------------------------------------------------------------------- features.json

_FEATURE_DEFAULTS = {"description": "", "side": None, "initial": False, "ibug68": None, "mediapipe468": None,
                     "curve": None, "curve_order": None}


def read_features(path):
    """Read and validate a features.json -> list of feature dicts (every key of FORMATS.md
    present, missing optional ones filled with their defaults; unknown keys dropped with a
    warning)."""
    path = pathlib.Path(path)
    return parse_features(load_json(path), source=str(path))


def parse_features(data, source="features.json"):
    """Validate decoded features.json content (see ``read_features``).

    ``name``: required, unique, ``[a-z0-9_]+``. ``side``: "left", "right", "centre" or absent.
    ``initial``: true/false. ``ibug68``: 1..68 or null; ``mediapipe468``: 0..467 or null; each
    used by at most one feature. ``curve``: a string or null; ``curve_order``: a non-negative
    integer, required with ``curve``, and unique along each curve.
    """
    ctx = _Ctx(source)
    raw_list = _top_level_list(ctx, data, "features", "features", "{\"features\": [...]}")
    out, names, ibug, mp, curve_slots = [], {}, {}, {}, {}
    for i, raw in enumerate(raw_list):
        path = f"features[{i}]"
        _object(ctx, path, raw, "a feature object {\"name\": ...}")
        ctx.unknown(path, raw, {"name", *_FEATURE_DEFAULTS})
        feature = dict(_FEATURE_DEFAULTS)
        if "name" not in raw:
            ctx.fail(_join(path, "name"), "missing: expected the feature's name")
        name = raw["name"]
        if not isinstance(name, str) or not FEATURE_NAME.fullmatch(name):
            ctx.fail(_join(path, "name"), "expected a name of lower-case letters, digits and underscores", name)
        if name in names:
            ctx.fail(_join(path, "name"), f"{_show(name)} is already features[{names[name]}]")
        names[name] = i
        feature["name"] = name
        if "description" in raw:
            if not isinstance(raw["description"], str):
                ctx.fail(_join(path, "description"), "expected a string", raw["description"])
            feature["description"] = raw["description"]
        if raw.get("side") is not None:
            if raw["side"] not in SIDES:
                ctx.fail(_join(path, "side"), 'expected "left", "right" or "centre"', raw["side"])
            feature["side"] = raw["side"]
        if "initial" in raw:
            if not isinstance(raw["initial"], bool):
                ctx.fail(_join(path, "initial"), "expected true or false", raw["initial"])
            feature["initial"] = raw["initial"]
        for key, low, high, used in (("ibug68", 1, 68, ibug), ("mediapipe468", 0, 467, mp)):
            value = raw.get(key)
            if value is None:
                continue
            if not isinstance(value, int) or isinstance(value, bool) or not (low <= value <= high):
                ctx.fail(_join(path, key), f"expected an integer {low}..{high} or null", value)
            if value in used:
                ctx.fail(_join(path, key), f"{value} is already features[{used[value]}]'s")
            used[value] = i
            feature[key] = value
        if raw.get("curve") is not None:
            if not isinstance(raw["curve"], str) or not raw["curve"]:
                ctx.fail(_join(path, "curve"), "expected a curve name (a non-empty string) or null", raw["curve"])
            feature["curve"] = raw["curve"]
            order = raw.get("curve_order")
            if not isinstance(order, int) or isinstance(order, bool) or order < 0:
                ctx.fail(_join(path, "curve_order"), "expected the place along the curve (an integer >= 0)", order)
            slot = (feature["curve"], order)
            if slot in curve_slots:
                ctx.fail(_join(path, "curve_order"),
                         f"{order} on curve {_show(feature['curve'])} is already features[{curve_slots[slot]}]'s")
            curve_slots[slot] = i
            feature["curve_order"] = order
        elif raw.get("curve_order") is not None:
            ctx.fail(_join(path, "curve"), "missing: curve_order needs a curve")
        out.append(feature)
    return out
