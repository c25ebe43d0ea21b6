"""Feature points found on photos by a face-landmark detector (MediaPipe's face mesh), offline.

The detector is Google's MediaPipe face mesh (Kartynnik et al. 2019, "Real-time Facial Surface
Geometry from Monocular Video on Mobile GPUs"; ``mediapipe==0.10.14``, whose wheel carries both
models: ``face_detection_short_range.tflite`` / ``face_detection_full_range_sparse.tflite`` and
``face_landmark.tflite``; nothing is downloaded). It is an optional dependency: it lives in its
own environment (``make .venv-detect``, ``requirements/detect.txt``) and is imported only when a
detection runs; ``detector_status()`` says whether it is there and how to get it.

Per photo:

1. The photo as displayed (EXIF orientation applied), 8-bit RGB.
2. Faces: MediaPipe's full-range face detector (BlazeFace; it finds small faces in group
   photos, which the face mesh's own short-range detector misses). Several faces: the largest
   box is taken (then the next largest if the mesh finds nothing in it).
3. A square crop ``CROP_SCALE`` times the box's side around it goes to the face mesh (whose own
   short-range detector then sees a face filling the frame): 468 landmarks ``(x, y, z)``, x and y
   normalised by the crop's side, z the depth relative to the head's centre in about x's scale
   (smaller is nearer the camera). In photo pixels: ``X = x0 + x s``, ``Y = y0 + y s``,
   ``Z = z s``. The crop's short-range detection score is the face's ``confidence``
   (FORMATS.md: MediaPipe gives no score per point).
4. Which points to keep: MediaPipe places all 468 points, hidden ones too (a profile's far
   cheek, the far eye's outer corner). A point is kept only where the surface around it faces
   the camera, judged by the detector's own 3D landmarks: the normal at landmark i is the
   area-weighted sum of the normals of the face-mesh triangles around it (``mesh_triangles``,
   from the mesh's own tessellation, each oriented away from the face's centroid), and
   the point is kept when ``-n_z >= FACING_MIN`` (the cosine between the normal and the direction
   to the camera, weak perspective: the camera looks along +Z). Grazing points (within about
   78 degrees of the silhouette) are left out: not guessed.
5. The features are placed on the landmarks. MediaPipe's landmark i and the default head's
   feature named after it are not the same anatomical point (the mesh's "hairline" 10 sits
   on the forehead, its jaw-angle points slide along the silhouette as the head turns): each
   default feature is placed at a learned affine combination of a few landmarks
   (``core/data/mediapipe_mapping.json``, ``load_mapping``; learned on rendered photos of one
   subject with known cameras by scripts/detect_mapping.py, validated on others), kept only
   where its landmarks face the camera at least as much as its learned threshold asks, and
   given a ``confidence`` that is the face's score over its learned variance
   (``point_confidence``); features placed too unreliably are left out. A feature set whose
   feature maps another landmark than the one learned keeps its own ``mediapipe468`` landmark.

``detect_folder`` does this for every photo of a folder and returns the points.json entries
(FORMATS.md: ``sources`` "detected", ``confidence`` per point; a known camera from the arguments or
the photo's EXIF: ``focal_px = FocalLengthIn35mmFilm x diagonal_px / 43.27``, the 35 mm
frame's diagonal being 43.27 mm, or ``FocalLength`` with a given sensor width).
"""
import contextlib
from dataclasses import dataclass, field
import math
import os
import pathlib

import numpy as np

from .errors import InputError, report_progress

__all__ = [
    "IMAGE_SUFFIXES", "MIN_SIDE", "FACING_MIN", "CROP_SCALE", "FRAME_35MM_DIAGONAL_MM", "INSTALL_HINT",
    "detector_status", "list_photos", "read_photo_rgb8", "PhotoImage", "exif_camera", "camera_keys",
    "NORMAL_RINGS", "triangles_from_edges", "orient_triangles", "vertex_normals", "facing_camera", "mesh_triangles",
    "DetectedFace", "FaceMeshDetector", "MAPPING_JSON", "load_mapping", "detected_points", "SPREAD_FULL",
    "point_confidence", "DetectionResult", "detect_folder",
]

#: File name endings taken as photos (other files in the folder, such as a LICENSE, are ignored).
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp", ".webp", ".ppm", ".pgm")
#: Photos with a side under this many pixels are refused: on a face that small, MediaPipe's 468
#: points lie closer than a pixel apart (its landmark model itself works on a 192 px crop).
MIN_SIDE = 32
#: A point is kept where cos(angle between its surface normal and the direction to the camera)
#: is at least this (0.2: within about 78 degrees of facing the camera).
FACING_MIN = 0.2
#: The face mesh sees a square crop of this many times the detected box's side.
CROP_SCALE = 2.0
#: Rings of neighbours whose triangles make a landmark's normal (``vertex_normals``).
NORMAL_RINGS = 2
#: The diagonal of the 36 x 24 mm frame that FocalLengthIn35mmFilm refers to.
FRAME_35MM_DIAGONAL_MM = math.hypot(36.0, 24.0)
N_MESH = 468

INSTALL_HINT = ("the face detector (MediaPipe) is not installed in this Python: make the detector's environment "
                "with `make .venv-detect` in the FaceSynth repository and run `.venv-detect/bin/python -m core "
                "detect ...` (or `pip install --no-deps -r requirements/detect.txt` into a Python 3.11 environment)")


def detector_status():
    """(available, message): whether MediaPipe's face mesh can be imported here, and if not,
    the one line saying how to get it (``INSTALL_HINT``)."""
    # MediaPipe's C++ logging (absl, TFLite): errors only, set before its library loads.
    os.environ.setdefault("GLOG_minloglevel", "2")
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    try:
        import mediapipe  # noqa: F401
        from mediapipe.python.solutions import face_mesh  # noqa: F401
    except Exception as error:  # ImportError, or a broken install (wrong numpy, protobuf)
        reason = "" if isinstance(error, ModuleNotFoundError) else f" ({type(error).__name__}: {error})"
        return False, INSTALL_HINT + reason
    return True, "MediaPipe " + getattr(mediapipe, "__version__", "?")


# --------------------------------------------------------------------------- photos

def _natural_key(name):
    from .gallery import natural_key

    return natural_key(name)


def list_photos(folder):
    """The photos of ``folder`` (files ending in ``IMAGE_SUFFIXES``, any case), in natural order.

    Raises ``InputError`` naming the folder when it is missing or holds no photo.
    """
    folder = pathlib.Path(folder)
    if not folder.is_dir():
        raise InputError("not a folder" if folder.exists() else "folder not found", source=str(folder))
    photos = [p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES]
    if not photos:
        raise InputError(f"no photos in the folder (expected files ending in {', '.join(IMAGE_SUFFIXES)})",
                         source=str(folder))
    return sorted(photos, key=lambda p: _natural_key(p.name))


@dataclass
class PhotoImage:
    """A photo as displayed: ``rgb`` (H, W, 3) uint8, and what its EXIF says of the camera."""

    path: pathlib.Path
    rgb: np.ndarray
    focal_mm: float = None          # EXIF FocalLength
    focal_35mm: float = None        # EXIF FocalLengthIn35mmFilm

    @property
    def width(self):
        return int(self.rgb.shape[1])

    @property
    def height(self):
        return int(self.rgb.shape[0])


def _rational(value):
    try:
        number = float(value)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    return number if math.isfinite(number) and number > 0 else None


def read_photo_rgb8(path):
    """Read a photo -> ``PhotoImage``: 8-bit RGB as displayed (EXIF orientation applied, grey
    and 16-bit images turned into 8-bit RGB), with the EXIF focal lengths where present.

    Raises ``InputError`` naming the file when it is not a readable image or is smaller than
    ``MIN_SIDE`` pixels on a side.
    """
    from PIL import Image, ImageOps

    path = pathlib.Path(path)
    try:
        with Image.open(path) as img:
            img.load()
            exif = img.getexif()
            shown = ImageOps.exif_transpose(img)
            if shown.mode in ("I;16", "I;16B", "I;16L", "I"):
                grey = np.asarray(shown, dtype=np.float64)
                grey = grey / (65535.0 if shown.mode.startswith("I;16") or grey.max() > 255 else 255.0)
                rgb = np.repeat((np.clip(grey, 0, 1) * 255 + 0.5).astype(np.uint8)[..., None], 3, axis=2)
            else:
                rgb = np.asarray(shown.convert("RGB"), dtype=np.uint8)
    except FileNotFoundError:
        raise InputError("photo file not found", source=str(path)) from None
    except (OSError, ValueError, SyntaxError) as error:  # Pillow: OSError/UnidentifiedImageError, bad EXIF
        raise InputError(f"cannot read the image ({error})", source=str(path)) from None
    h, w = rgb.shape[:2]
    if min(w, h) < MIN_SIDE:
        raise InputError(f"the photo is {w} x {h} pixels: too small for the face detector (at least {MIN_SIDE} "
                         "pixels on each side)", source=str(path))
    sub = exif.get_ifd(0x8769) if exif else {}
    return PhotoImage(path, np.ascontiguousarray(rgb), _rational(sub.get(0x920A)), _rational(sub.get(0xA405)))


def exif_camera(photo):
    """What the photo's EXIF says of its focal length -> dict of points.json keys, or {}.

    ``FocalLengthIn35mmFilm`` F35 gives ``focal_px = F35 * hypot(W, H) / 43.27`` (the
    35 mm-equivalent focal length is defined by the diagonal of the 36 x 24 mm frame, so the
    image's diagonal in pixels plays the 43.27 mm; exact where the photo is the sensor's whole
    frame, not a crop).
    """
    if photo.focal_35mm is None:
        return {}
    return {"focal_px": photo.focal_35mm * math.hypot(photo.width, photo.height) / FRAME_35MM_DIAGONAL_MM}


def camera_keys(photo, focal_mm=None, sensor_width_mm=None):
    """The known camera of one photo as points.json keys (FORMATS.md), or {} if unknown.

    ``focal_mm`` and ``sensor_width_mm`` (the command line's, both or neither) win;
    ``sensor_width_mm`` alone is used with the photo's EXIF ``FocalLength``; otherwise EXIF
    ``FocalLengthIn35mmFilm`` (``exif_camera``). ``sensor_width_mm`` is, as in points.json, the
    sensor's extent along the photo's x axis as displayed (a portrait photo's is the short side).
    """
    focal = focal_mm if focal_mm is not None else photo.focal_mm
    if sensor_width_mm is not None and focal is not None:
        return {"focal_mm": float(focal), "sensor_width_mm": float(sensor_width_mm)}
    return exif_camera(photo)


# --------------------------------------------------------------------------- facing the camera

def triangles_from_edges(edges, n_vertices):
    """The triangles of a triangulated surface given by its edges -> (T, 3) int array.

    Every 3-cycle of the edge graph (vertices a < b < c pairwise joined) is a face, except a
    separating triangle: three edges that close a cycle around faces without being one. Each of
    its edges then borders three 3-cycles, while a face has at least one edge that borders two
    or fewer (on MediaPipe's canonical face, the 3-cycles are its 898 faces plus 2 such).
    """
    neighbours = [set() for _ in range(n_vertices)]
    for a, b in edges:
        if a != b:
            neighbours[a].add(b)
            neighbours[b].add(a)
    triangles = []
    for a in range(n_vertices):
        for b in neighbours[a]:
            if b <= a:
                continue
            for c in neighbours[a] & neighbours[b]:
                if c > b:
                    triangles.append((a, b, c))
    count = {}
    for a, b, c in triangles:
        for edge in ((a, b), (b, c), (a, c)):
            count[edge] = count.get(edge, 0) + 1
    faces = [(a, b, c) for a, b, c in triangles if min(count[(a, b)], count[(b, c)], count[(a, c)]) < 3]
    return np.asarray(faces, dtype=np.int64).reshape(-1, 3)


def orient_triangles(triangles):
    """Give a triangulated surface one consistent winding -> (T, 3) int array.

    Breadth-first over the triangles sharing an edge with exactly one other (a manifold edge): a
    neighbour must run through the shared edge in the opposite direction (as two faces of an
    oriented surface do), else it is flipped.
    Each connected piece starts from its first triangle's winding; ``vertex_normals`` then picks
    the outward side by the centroid.
    """
    from collections import deque

    T = np.array(triangles, dtype=np.int64).reshape(-1, 3)
    by_edge = {}
    for t, (a, b, c) in enumerate(T):
        for u, v in ((a, b), (b, c), (c, a)):
            by_edge.setdefault((min(u, v), max(u, v)), []).append(t)
    done = np.zeros(len(T), dtype=bool)
    for start in range(len(T)):
        if done[start]:
            continue
        done[start] = True
        queue = deque([start])
        while queue:
            t = queue.popleft()
            a, b, c = T[t]
            for u, v in ((a, b), (b, c), (c, a)):
                sharing = by_edge[(min(u, v), max(u, v))]
                if len(sharing) != 2:
                    continue
                for other in sharing:
                    if done[other]:
                        continue
                    o = T[other]
                    # the same directed edge u -> v in the neighbour means opposite windings
                    if any((o[k], o[(k + 1) % 3]) == (u, v) for k in range(3)):
                        T[other] = o[::-1]
                    done[other] = True
                    queue.append(other)
    return T


def vertex_normals(points3d, triangles, rings=1):
    """(N, 3) unit normals: area-weighted sums of the normals of the triangles within ``rings``
    edges of each vertex (1: the triangles around it; 2 also those around its neighbours, which
    smooths over the lids and lips, whose first ring curls into the eye or mouth opening).

    ``triangles`` must be consistently wound (``orient_triangles``); the sign is chosen so that
    most normals point away from the centroid of ``points3d`` (outward on a face, a shell
    curved around the head's centre). A vertex in no triangle gets (0, 0, 0).
    """
    P = np.asarray(points3d, dtype=np.float64)
    T = np.asarray(triangles, dtype=np.int64)
    a, b, c = P[T[:, 0]], P[T[:, 1]], P[T[:, 2]]
    n = np.cross(b - a, c - a)                       # |n| = twice the area: area weighting
    outward = (a + b + c) / 3.0 - P.mean(axis=0)
    if np.einsum("ij,ij->", n, outward) < 0:
        n = -n
    normals = np.zeros_like(P)
    for k in range(3):
        np.add.at(normals, T[:, k], n)
    for _ in range(rings - 1):                       # spread over one more ring of neighbours
        spread = normals.copy()
        for i, j in ((0, 1), (1, 2), (2, 0)):
            np.add.at(spread, T[:, i], normals[T[:, j]])
            np.add.at(spread, T[:, j], normals[T[:, i]])
        normals = spread
    length = np.linalg.norm(normals, axis=1)
    return np.divide(normals, length[:, None], out=np.zeros_like(normals), where=length[:, None] > 0)


def facing_camera(points3d, triangles, facing_min=FACING_MIN, rings=NORMAL_RINGS):
    """(N,) cosines ``-n_z`` of the surface at each landmark toward the camera (which looks
    along +Z, image coordinates: x right, y down, z away), and the (N,) bool ``>= facing_min``."""
    cosine = -vertex_normals(points3d, triangles, rings)[:, 2]
    return cosine, cosine >= facing_min


_TRIANGLES = None


def mesh_triangles():
    """The face mesh's triangles, (T, 3), from MediaPipe's own tessellation
    (``mediapipe.solutions.face_mesh_connections.FACEMESH_TESSELATION``)."""
    global _TRIANGLES
    if _TRIANGLES is None:
        from mediapipe.python.solutions.face_mesh_connections import FACEMESH_TESSELATION

        _TRIANGLES = orient_triangles(triangles_from_edges(FACEMESH_TESSELATION, N_MESH))
    return _TRIANGLES


# --------------------------------------------------------------------------- the detector

@dataclass
class DetectedFace:
    """One face: ``points`` (468, 2) photo pixels (FORMATS.md convention: MediaPipe's normalised
    coordinates are continuous, 0 at the crop's edge), ``points3d`` (468, 3) pixels with Z the
    depth (larger is farther), ``score`` the face detection's, ``box`` (x0, y0, w, h) pixels."""

    points: np.ndarray
    points3d: np.ndarray
    score: float
    box: tuple

    @property
    def area(self):
        return self.box[2] * self.box[3]


_QUIET_DEPTH = [0]


@contextlib.contextmanager
def native_stderr_quiet():
    """Send the process's file descriptor 2 to the null device for a while, keeping Python's
    ``sys.stderr`` on the real one: MediaPipe's C++ layers (absl, TFLite) print notes there
    ("Created TensorFlow Lite XNNPACK delegate", "Feedback manager requires a model ...") from
    their own threads, whatever GLOG_minloglevel says. Reentrant: only the outermost acts."""
    import sys

    if _QUIET_DEPTH[0]:
        _QUIET_DEPTH[0] += 1
        try:
            yield
        finally:
            _QUIET_DEPTH[0] -= 1
        return
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):   # no real descriptor 2 (an embedding host)
        yield
        return
    python_stderr = sys.stderr
    _QUIET_DEPTH[0] = 1
    try:
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 2)
        os.close(null)
        sys.stderr = os.fdopen(saved, "w", closefd=False, buffering=1)
        yield
    finally:
        try:
            sys.stderr.flush()
        finally:
            sys.stderr = python_stderr
            os.dup2(saved, 2)
            os.close(saved)
            _QUIET_DEPTH[0] = 0


def _box_pixels(detection, width, height):
    box = detection.location_data.relative_bounding_box
    return (box.xmin * width, box.ymin * height, box.width * width, box.height * height)


class FaceMeshDetector:
    """MediaPipe's full-range face detector and face mesh, loaded once (a context manager).

    ``faces(rgb)``: every face found (largest first) with its landmarks; ``largest(rgb)``: the
    largest face with landmarks, or None. Needs ``mediapipe`` (``detector_status``).
    """

    def __init__(self, min_detection_confidence=0.5):
        available, message = detector_status()
        if not available:
            raise InputError(message)
        import warnings

        with warnings.catch_warnings(), native_stderr_quiet():
            warnings.simplefilter("ignore")
            import mediapipe as mp

            solutions = mp.solutions
            self._finder = solutions.face_detection.FaceDetection(
                model_selection=1, min_detection_confidence=min_detection_confidence)
            self._scorer = solutions.face_detection.FaceDetection(
                model_selection=0, min_detection_confidence=min_detection_confidence)
            self._mesh = solutions.face_mesh.FaceMesh(
                static_image_mode=True, max_num_faces=1, refine_landmarks=False,
                min_detection_confidence=min_detection_confidence)
        self.min_detection_confidence = min_detection_confidence

    def close(self):
        for part in (self._finder, self._scorer, self._mesh):
            part.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _process(self, part, rgb):
        import warnings

        with warnings.catch_warnings(), native_stderr_quiet():
            warnings.simplefilter("ignore")      # protobuf's deprecation notes, on every call
            return part.process(rgb)

    def _mesh_in(self, rgb, x0, y0, side):
        """The face mesh of the square crop (x0, y0, side) of ``rgb`` (outside: black)."""
        h, w = rgb.shape[:2]
        crop = np.zeros((side, side, 3), dtype=np.uint8)
        xa, ya, xb, yb = max(x0, 0), max(y0, 0), min(x0 + side, w), min(y0 + side, h)
        if xb <= xa or yb <= ya:
            return None
        crop[ya - y0:yb - y0, xa - x0:xb - x0] = rgb[ya:yb, xa:xb]
        result = self._process(self._mesh, crop)
        if not result.multi_face_landmarks:
            return None
        lm = result.multi_face_landmarks[0].landmark
        xyz = np.array([(p.x, p.y, p.z) for p in lm[:N_MESH]], dtype=np.float64) * side
        xyz[:, 0] += x0
        xyz[:, 1] += y0
        scored = self._process(self._scorer, crop).detections or []
        score = max((d.score[0] for d in scored), default=None)
        return xyz, score

    def faces(self, rgb, first=False):
        """Faces of an (H, W, 3) uint8 photo with their landmarks, largest box first
        (``first``: stop at the first box the mesh places)."""
        rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
        h, w = rgb.shape[:2]
        found = self._process(self._finder, rgb).detections or []
        boxes = sorted(((_box_pixels(d, w, h), float(d.score[0])) for d in found),
                       key=lambda item: -item[0][2] * item[0][3])
        scale = CROP_SCALE
        if not boxes:
            # No box: the face may fill the frame beyond what the full-range model expects.
            boxes, scale = [((0.0, 0.0, float(w), float(h)), None)], 1.0
        out = []
        for box, box_score in boxes:
            side = int(round(max(box[2], box[3]) * scale))
            if side < 8:
                continue
            cx, cy = box[0] + box[2] / 2.0, box[1] + box[3] / 2.0
            meshed = self._mesh_in(rgb, int(round(cx - side / 2.0)), int(round(cy - side / 2.0)), side)
            if meshed is None:
                continue
            xyz, score = meshed
            score = score if score is not None else box_score
            if score is None:
                score = self.min_detection_confidence
            out.append(DetectedFace(xyz[:, :2].copy(), xyz, float(score), tuple(float(v) for v in box)))
            if first:
                break
        return out

    def largest(self, rgb):
        """The largest face with landmarks (the first box, by size, that the mesh places), or None."""
        faces = self.faces(rgb, first=True)
        return faces[0] if faces else None


MAPPING_JSON = pathlib.Path(__file__).resolve().parent / "data" / "mediapipe_mapping.json"
_MAPPING = {}


def load_mapping(path=None):
    """The learned placement of the default features on the face mesh (``core/data/
    mediapipe_mapping.json``, its README) -> {feature name: entry}, or {} when the file is absent.

    Entry: ``mediapipe468`` (the feature set's equivalent it refines), ``landmarks`` and
    ``weights`` (an affine combination, the weights sum to 1), ``spread`` (rms error over the
    training views, in outer-eye-corner distances), ``facing_min`` (the smallest facing cosine
    of the combination's landmarks at which the feature is placed) and ``omit`` (true: the
    detector places this feature too unreliably to give it; it is left out, not guessed).
    """
    path = MAPPING_JSON if path is None else pathlib.Path(path)
    key = str(path)
    if key not in _MAPPING:
        import json

        try:
            raw = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raw = {"features": {}}
        _MAPPING[key] = raw["features"]
    return _MAPPING[key]


def _placements(features, mapping):
    """Per feature with a ``mediapipe468`` equivalent: (name, landmarks (K,), weights (K,),
    facing_min or None, spread or None). A learned entry serves a feature only where it refines
    the same equivalent (a feature set that maps the name elsewhere keeps its own landmark)."""
    out = []
    for f in features:
        k = f.get("mediapipe468")
        if k is None or not 0 <= k < N_MESH:
            continue
        entry = mapping.get(f["name"])
        if entry is not None and entry.get("mediapipe468") == k:
            if entry.get("omit"):
                continue
            out.append((f["name"], np.asarray(entry["landmarks"], dtype=np.int64),
                        np.asarray(entry["weights"], dtype=np.float64), entry.get("facing_min"), entry.get("spread")))
        else:
            out.append((f["name"], np.array([k]), np.array([1.0]), None, None))
    return out


def detected_points(face, features, facing_min=FACING_MIN, triangles=None, mapping=None):
    """Name a detected face's landmarks through a feature set, keeping those facing the camera.

    Each feature is placed at its learned combination of landmarks (``load_mapping``; ``mapping``
    {} uses the feature set's ``mediapipe468`` landmark alone): ``x_f = sum_j w_j p_j`` with
    ``sum_j w_j = 1``, under the mesh's weak perspective the projection of one fixed point of its
    3D landmarks, which carries the consistent offset between MediaPipe's landmark and the
    default head's feature into every view. A feature is kept where the smallest facing
    cosine of its landmarks (``facing_camera``) is at least ``facing_min`` and the entry's own
    ``facing_min`` where it has one; features the mapping marks ``omit`` (the silhouette and
    hairline ones, which MediaPipe slides along the contour as the head turns) are not given.

    Returns (points {name: [x, y]}, cosines {name: smallest -n_z of its landmarks}).
    """
    triangles = mesh_triangles() if triangles is None else triangles
    mapping = load_mapping() if mapping is None else mapping
    cosine, _ = facing_camera(face.points3d, triangles, facing_min)
    points, cosines = {}, {}
    for name, landmarks, weights, own_min, _ in _placements(features, mapping):
        c = float(cosine[landmarks].min())
        if c < max(facing_min, own_min if own_min is not None else facing_min):
            continue
        points[name] = [float(v) for v in weights @ face.points[landmarks]]
        cosines[name] = c
    return points, cosines


#: Spread (outer-eye-corner distances) at or below which a detected point gets the face's full
#: score as its confidence; a larger spread s scales it by (SPREAD_FULL / s)^2.
SPREAD_FULL = 0.03


def point_confidence(names, score, features, mapping=None):
    """{name: confidence in [0, 1]} of detected points (FORMATS.md ``confidence``): the face's
    detection score times ``min(1, (SPREAD_FULL / spread)^2)`` with the feature's learned spread
    (``load_mapping``; the score alone without one). The fit weighs a point's squared error by
    its confidence, so this is an inverse variance relative to the best-placed features."""
    mapping = load_mapping() if mapping is None else mapping
    spread = {name: s for name, _, _, _, s in _placements(features, mapping)}
    score = min(max(float(score), 0.0), 1.0)
    out = {}
    for name in names:
        s = spread.get(name)
        factor = 1.0 if s is None or s <= SPREAD_FULL else (SPREAD_FULL / s) ** 2
        out[name] = round(score * factor, 4)
    return out


# --------------------------------------------------------------------------- a folder

@dataclass
class DetectionResult:
    """``entries``: points.json photo entries (with ``sources`` and ``confidence``) of the
    photos where a face was found; ``no_face``: paths of the others; ``seconds``: detection time
    per photo (path -> seconds, reading excluded)."""

    entries: list = field(default_factory=list)
    no_face: list = field(default_factory=list)
    seconds: dict = field(default_factory=dict)


def detect_folder(photos, features, image_path=str, focal_mm=None, sensor_width_mm=None,
                  facing_min=FACING_MIN, progress=None, detector=None):
    """Detect the features on every photo -> ``DetectionResult``.

    ``photos``: paths (``list_photos``), read one at a time; an unreadable or too small photo
    fails the run (``InputError`` naming it; the caller writes nothing then). ``image_path``:
    path -> the ``image`` string to record. A photo whose face is found but none of whose
    features face the camera counts as no face.
    """
    import time

    result = DetectionResult()
    own = detector is None
    with native_stderr_quiet(), contextlib.ExitStack() as stack:
        if own:
            detector = stack.enter_context(FaceMeshDetector())
        triangles = mesh_triangles()
        for k, path in enumerate(photos):
            photo = read_photo_rgb8(path)
            report_progress(progress, k / len(photos), f"detecting on {photo.path.name}")
            start = time.perf_counter()
            face = detector.largest(photo.rgb)
            points = detected_points(face, features, facing_min, triangles)[0] if face is not None else {}
            result.seconds[str(photo.path)] = time.perf_counter() - start
            if not points:
                result.no_face.append(photo.path)
                continue
            entry = {"image": image_path(photo.path), "width": photo.width, "height": photo.height}
            entry.update(camera_keys(photo, focal_mm, sensor_width_mm))
            entry["points"] = points
            entry["sources"] = {name: "detected" for name in points}
            entry["confidence"] = point_confidence(points, face.score, features)
            result.entries.append(entry)
        report_progress(progress, 1.0, "detected")
    return result
