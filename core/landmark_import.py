"""Landmarks from other detectors and annotation tools, in FaceSynth's pixel convention.

Three sources are read, and each is converted to FaceSynth's image coordinates
(``../shared/FORMATS.md``, "Image coordinates": continuous pixels, origin at the top-left
corner of the displayed image, x right, y down, the top-left pixel's centre at (0.5, 0.5)):

- iBUG 300-W ``.pts`` files (``version: 1``, ``n_points: 68``, ``{``, 68 lines ``x y``, ``}``).
  Their coordinates are 1-based (the top-left pixel's centre is (1, 1)), so
  ``x_fs = x_pts - 0.5``, ``y_fs = y_pts - 0.5`` (``PTS_SHIFT``).
- dlib's XML landmark files (``<image file=...><box ...><part name='00' x=.. y=../>``). Their
  parts are 0-based integer pixel indices (column, row; the top-left pixel is (0, 0)), whose
  centre is at ``index + 0.5``: ``x_fs = x + 0.5``, ``y_fs = y + 0.5`` (``DLIB_SHIFT``).
- MediaPipe Face Mesh landmarks: 468 (or 478, with the 10 iris points) normalised coordinates,
  x divided by the image width and y by its height, 0 at the left/top edge and 1 at the
  right/bottom edge of the image. That is already the continuous convention, so
  ``x_fs = x * W``, ``y_fs = y * H`` with no half-pixel shift (``z``, if present, is dropped).

The points are then named through a feature set (``features.json``: each feature's ``ibug68``,
1-based, and ``mediapipe468``, 0-based, FORMATS.md) by ``map_to_features``: features without
an equivalent, and the 300-W jaw-line points 1-17, which no feature uses, are simply absent.

Bad input raises ``core.errors.InputError`` naming the file and the problem (the line for
``.pts`` files, the parser's message and line for XML, the count for wrong point counts).

Examples
--------
>>> text = "version: 1\\nn_points: 68\\n{\\n" + "1 1\\n" * 68 + "}\\n"
>>> parse_pts(text, "a.pts")[0].tolist()            # the top-left pixel's centre
[0.5, 0.5]
>>> feats = [{"name": "nose_tip", "ibug68": 31, "mediapipe468": 4}, {"name": "x", "ibug68": None}]
>>> pts = np.arange(136, dtype=float).reshape(68, 2)
>>> {k: v.tolist() for k, v in map_to_features(pts, feats, "ibug68").items()}
{'nose_tip': [60.0, 61.0]}
"""
from dataclasses import dataclass, field
import json
import math
import pathlib
import xml.etree.ElementTree as ElementTree

import numpy as np

from .errors import InputError

__all__ = [
    "PTS_SHIFT", "DLIB_SHIFT", "N_IBUG", "MEDIAPIPE_COUNTS", "SCHEMES",
    "read_pts", "parse_pts", "DlibFace", "DlibImage", "read_dlib_xml", "parse_dlib_xml", "select_dlib_face",
    "read_mediapipe", "parse_mediapipe", "map_to_features",
]

#: Added to iBUG .pts coordinates (1-based pixel centres) to give FaceSynth's convention.
PTS_SHIFT = -0.5
#: Added to dlib XML part coordinates (0-based integer pixel indices).
DLIB_SHIFT = 0.5
N_IBUG = 68
#: MediaPipe Face Mesh point counts: 468, or 478 with refine_landmarks (10 iris points).
MEDIAPIPE_COUNTS = (468, 478)
#: features.json key of each scheme and the index of its first point.
SCHEMES = {"ibug68": 1, "mediapipe468": 0}


def _read_text(path):
    path = pathlib.Path(path)
    try:
        data = path.read_bytes()
    except OSError as error:
        raise InputError(f"cannot read the file ({error.strerror or error})", source=str(path)) from None
    return data


# --------------------------------------------------------------------------- iBUG .pts

def read_pts(path):
    """Read an iBUG 300-W ``.pts`` file -> (68, 2) float64 pixel positions, FaceSynth convention.

    The file's 1-based coordinates are shifted by ``PTS_SHIFT`` (-0.5) on both axes. Row ``i``
    is 300-W point ``i + 1``.
    """
    data = _read_text(path)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        raise InputError(f"not a text file (byte {error.start} is not UTF-8)", source=str(path)) from None
    return parse_pts(text, str(path))


def parse_pts(text, source="landmarks.pts"):
    """``read_pts`` on text already in memory.

    Accepts blank lines, CRLF line ends and ``key: value`` header lines other than
    ``n_points`` (e.g. ``version``) before ``{``. Requires ``n_points: 68``, exactly 68
    lines of two finite numbers, then ``}``.
    """
    lines = text.splitlines()
    n_points = None
    i = 0
    while i < len(lines):
        line = lines[i].strip()
        i += 1
        if not line:
            continue
        if line == "{":
            break
        key, colon, value = line.partition(":")
        if not colon:
            raise InputError(f"line {i}: expected a header line 'key: value' or '{{', got {line[:40]!r}",
                             source=source)
        if key.strip() == "n_points":
            try:
                n_points = int(value.strip())
            except ValueError:
                raise InputError(f"line {i}: expected n_points: <integer>, got {line[:40]!r}", source=source) from None
    else:
        raise InputError("no '{' opening the point list: not an iBUG .pts file", source=source)
    if n_points is None:
        raise InputError("no 'n_points:' line before '{': not an iBUG .pts file", source=source)
    if n_points != N_IBUG:
        raise InputError(f"n_points is {n_points}: expected the 68 points of the iBUG 300-W scheme", source=source)
    points = []
    while i < len(lines):
        line = lines[i].strip()
        i += 1
        if not line:
            continue
        if line == "}":
            break
        fields = line.split()
        try:
            xy = [float(v) for v in fields]
        except ValueError:
            xy = None
        if xy is None or len(xy) != 2 or not all(math.isfinite(v) for v in xy):
            raise InputError(f"line {i}: expected 'x y' (two finite numbers) or '}}', got {line[:40]!r}",
                             source=source)
        points.append(xy)
    else:
        raise InputError(f"truncated: the file ends at line {len(lines)} after {len(points)} of its "
                         f"{n_points} points, without the closing '}}'", source=source)
    if len(points) != n_points:
        raise InputError(f"line {i}: '}}' after {len(points)} points: expected {n_points}", source=source)
    return np.asarray(points, dtype=np.float64) + PTS_SHIFT


# --------------------------------------------------------------------------- dlib XML

@dataclass
class DlibFace:
    """One ``<box>`` of a dlib XML file: ``box`` = (left, top, width, height) in the file's
    integer pixel units; ``points`` (68, 2) in FaceSynth's convention (parts + 0.5)."""

    box: tuple
    points: np.ndarray

    @property
    def area(self):
        return self.box[2] * self.box[3]


@dataclass
class DlibImage:
    """One ``<image>``: ``file`` as written in the XML (relative to the XML's folder),
    ``width``/``height`` if the XML gives them (else None), and its faces in file order."""

    file: str
    width: int = None
    height: int = None
    faces: list = field(default_factory=list)


def read_dlib_xml(path):
    """Read a dlib landmark XML file -> list of ``DlibImage`` (faces with 68 landmarks).

    Every part ``x``, ``y`` (0-based integer pixel indices) becomes ``x + 0.5``, ``y + 0.5``.
    Boxes must have all 68 parts named 0..67 (``'00'``..``'67'``); a box without parts (a
    detector-only file such as dlib's training.xml) is an error naming it.
    """
    data = _read_text(path)
    return parse_dlib_xml(data, str(path))


def _number_attr(node, key, where, source, required=True):
    value = node.get(key)
    if value is None:
        if required:
            raise InputError(f"{where}: missing the attribute {key!r}", source=source)
        return None
    try:
        return int(value)
    except ValueError:
        try:
            number = float(value)
        except ValueError:
            number = None
        if number is None or not math.isfinite(number):
            raise InputError(f"{where}: attribute {key}={value[:20]!r} is not a number", source=source) from None
        return number


def parse_dlib_xml(data, source="landmarks.xml"):
    """``read_dlib_xml`` on bytes or text already in memory (parsed with ``xml.etree``)."""
    try:
        root = ElementTree.fromstring(data)
    except ElementTree.ParseError as error:
        raise InputError(f"not valid XML: {error}", source=source) from None
    images_node = root.find("images") if root.tag == "dataset" else None
    if images_node is None:
        raise InputError(f"expected dlib's <dataset><images>...</images></dataset>, found <{root.tag}>",
                         source=source)
    images = []
    for i, node in enumerate(images_node.findall("image")):
        file = node.get("file")
        where = f"image {i + 1}" + (f" ({file!r})" if file else "")
        if not file:
            raise InputError(f"{where}: missing the attribute 'file'", source=source)
        image = DlibImage(file, _number_attr(node, "width", where, source, False),
                          _number_attr(node, "height", where, source, False))
        for j, box in enumerate(node.findall("box")):
            bwhere = f"{where}, box {j}"
            rect = tuple(_number_attr(box, key, bwhere, source) for key in ("left", "top", "width", "height"))
            parts = box.findall("part")
            if len(parts) != N_IBUG:
                raise InputError(f"{bwhere}: {len(parts)} <part> landmarks: expected the 68 of the iBUG 300-W "
                                 "scheme", source=source)
            points = np.full((N_IBUG, 2), np.nan)
            for part in parts:
                name = part.get("name", "")
                if not name.isdigit() or not 0 <= int(name) < N_IBUG:
                    raise InputError(f"{bwhere}: part name {name[:20]!r}: expected '00'..'67'", source=source)
                k = int(name)
                if not np.isnan(points[k, 0]):
                    raise InputError(f"{bwhere}: part {name!r} appears twice", source=source)
                points[k] = [_number_attr(part, "x", f"{bwhere}, part {name}", source),
                             _number_attr(part, "y", f"{bwhere}, part {name}", source)]
            image.faces.append(DlibFace(rect, points + DLIB_SHIFT))
        images.append(image)
    if not images:
        raise InputError("no <image> in <images>", source=source)
    return images


def select_dlib_face(images, image=None, face=None, source="landmarks.xml"):
    """Choose one face of ``read_dlib_xml``'s images -> (DlibImage, face index, DlibFace).

    ``image``: the XML's ``file`` value, or its file name alone; None is fine when the file
    has one image. ``face``: the 0-based box index within that image, in file order; None
    chooses the largest box (by area; the first of equal ones).
    """
    if image is None:
        if len(images) != 1:
            names = ", ".join(repr(im.file) for im in images[:6])
            raise InputError(f"{len(images)} images: choose one with --image NAME ({names}"
                             f"{', ...' if len(images) > 6 else ''})", source=source)
        chosen = images[0]
    else:
        matches = [im for im in images if im.file == image] or \
                  [im for im in images if pathlib.PurePath(im.file).name == pathlib.PurePath(image).name]
        if not matches:
            raise InputError(f"no <image file={image!r}>", source=source)
        if len(matches) > 1:
            raise InputError(f"{len(matches)} images named {image!r}: give the path as the XML writes it",
                             source=source)
        chosen = matches[0]
    if not chosen.faces:
        raise InputError(f"image {chosen.file!r} has no face box with landmarks", source=source)
    if face is None:
        index = max(range(len(chosen.faces)), key=lambda k: (chosen.faces[k].area, -k))
    else:
        if not 0 <= face < len(chosen.faces):
            raise InputError(f"image {chosen.file!r} has {len(chosen.faces)} faces (0..{len(chosen.faces) - 1}): "
                             f"no face {face}", source=source)
        index = face
    return chosen, index, chosen.faces[index]


# --------------------------------------------------------------------------- MediaPipe

def read_mediapipe(path, width, height):
    """Read MediaPipe Face Mesh landmarks from JSON -> (468 or 478, 2) pixel positions.

    The file holds a list of 468 or 478 landmarks, each ``[x, y]``, ``[x, y, z]`` or
    ``{"x": .., "y": .., "z": ..}`` (MediaPipe's NormalizedLandmark), optionally under a
    top-level ``{"landmarks": [...]}``. x, y are normalised by the image's width and
    height (0 = left/top edge, 1 = right/bottom edge), so the pixel position is
    ``(x * width, y * height)`` in FaceSynth's continuous convention, no half-pixel shift.
    """
    from .formats import load_json

    return parse_mediapipe(load_json(path), width, height, str(path))


def parse_mediapipe(data, width, height, source="landmarks.json"):
    """``read_mediapipe`` on decoded JSON content."""
    if isinstance(data, dict) and "landmarks" in data:
        data = data["landmarks"]
        where = "landmarks"
    else:
        where = ""
    if not isinstance(data, list):
        raise InputError("expected a JSON list of 468 (or 478) MediaPipe landmarks [x, y(, z)]", source=source)
    if len(data) not in MEDIAPIPE_COUNTS:
        raise InputError(f"{where or 'the list'} has {len(data)} landmarks: expected 468 (or 478 with the iris "
                         "points) of MediaPipe's face mesh", source=source)
    out = np.empty((len(data), 2))
    for i, raw in enumerate(data):
        if isinstance(raw, dict):
            xy = [raw.get("x"), raw.get("y")]
        elif isinstance(raw, list) and len(raw) in (2, 3):
            xy = raw[:2]
        else:
            xy = None
        ok = xy is not None and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                                    for v in xy)
        if not ok:
            text = json.dumps(raw)[:40]
            raise InputError(f"{where}[{i}]: expected [x, y] or [x, y, z] of finite normalised numbers, got {text}",
                             source=source)
        out[i] = xy
    return out * np.array([float(width), float(height)])


# --------------------------------------------------------------------------- naming

def map_to_features(points, features, scheme):
    """Name detector points through a feature set -> {feature name: (2,) float64 array}.

    ``points``: (N, 2) positions in the scheme's order; ``features``: a features.json list
    (``core.formats.read_features``); ``scheme``: ``"ibug68"`` (1-based indices: feature
    index k is ``points[k - 1]``) or ``"mediapipe468"`` (0-based: ``points[k]``). Features
    whose index is null, or beyond ``points``, are absent; so are points no feature names
    (300-W's jaw line, MediaPipe's iris points). Order follows the feature set.
    """
    if scheme not in SCHEMES:
        raise ValueError(f"unknown scheme {scheme!r}: expected one of {sorted(SCHEMES)}")
    base = SCHEMES[scheme]
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    out = {}
    for feature in features:
        k = feature.get(scheme)
        if k is None or not 0 <= k - base < len(points):
            continue
        out[feature["name"]] = points[k - base].copy()
    return out
