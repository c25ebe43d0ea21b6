"""Seeded synthetic fitting scenes with known cameras and points (OpenSfM-style fixtures).

Two kinds, used by the tests and by ``bench/fit.py``:

``ict_scene(seed, ...)``
    A real head: the ICT Face Model (``../shared/data/ict_facekit``) in Blender axes
    ((x, y, z) -> (x, -z, y), centimetres, face toward -Y, Z up). The subject is
    neutral + ``alpha`` x (identity000 - neutral), the generic is the neutral mesh. 99 features:
    ICT's 68 landmark vertices (``ibug_01`` .. ``ibug_68``, the 300-W numbering) and 31 further
    face-surface vertices (``surface_00`` ..) chosen by farthest-point sampling. 3-7 photos of
    1500 x 2000 pixels from one full profile over frontal to the other, 15 degrees below to 15
    above, focal lengths 35-100 mm equivalent (on the diagonal), optional camera roll. A feature
    is left out of a photo when it faces away from the camera, is hidden by the head, or falls
    outside the image. Gaussian noise (default 1 px) on every click.

``tiny_scene(seed, ...)``
    No data needed: a bumpy ellipsoid "head" with random surface features, the generic a
    smoothly different ellipsoid; a feature is seen where its surface faces the camera.

Both return a ``Scene``; ``scene.points_json()`` is its points.json content (FORMATS.md).
"""
from dataclasses import dataclass, field
import functools
import json
import os
import pathlib

import numpy as np

from core.camera import Camera, look_at, rodrigues

REPO = pathlib.Path(__file__).resolve().parents[2]
SHARED_DATA = pathlib.Path(os.environ.get("FACESYNTH_SHARED_DATA", REPO.parent / "shared" / "data"))
ICT = SHARED_DATA / "ict_facekit"

WIDTH, HEIGHT = 1500, 2000
FULL_FRAME_DIAGONAL_MM = float(np.hypot(36.0, 24.0))
#: The first stage's 13 features (300-W numbers): eye corners, nose bridge, tip and wings, mouth
#: corners, upper and lower lip, chin.
INITIAL_IBUG = (37, 40, 43, 46, 28, 31, 32, 36, 49, 55, 52, 58, 9)
FACE_VERTICES = 9409  # ICT face area: vertices 0-9408
SELF_OCCLUSION_CM = 0.5


@dataclass
class Scene:
    """A synthetic multi-view scene with its ground truth."""

    cameras: list            # true Camera per photo
    points3d: dict           # feature -> true (3,) position
    generic: dict            # feature -> generic mesh (3,) position
    observations: list       # per photo: feature -> (2,) clicked pixel (noisy)
    initial: list
    known_focal: bool = False
    landmarks: dict = None   # feature -> vertex index (ICT scenes)
    generic_vertices: np.ndarray = None
    true_vertices: np.ndarray = None
    triangles: np.ndarray = None
    info: dict = field(default_factory=dict)

    def points_json(self, order=None):
        """points.json content; ``order`` permutes the photos."""
        order = range(len(self.cameras)) if order is None else order
        photos = []
        for k in order:
            cam = self.cameras[k]
            entry = {"image": f"photo_{k}.png", "width": cam.width, "height": cam.height,
                     "points": {n: [float(v[0]), float(v[1])] for n, v in sorted(self.observations[k].items())}}
            if self.known_focal:
                entry["focal_px"] = cam.focal_px
            if cam.extra.get("principal_point_given"):
                entry["principal_point"] = [float(v) for v in cam.principal_point]
            photos.append(entry)
        return {"photos": photos, "initial": list(self.initial)} if self.initial else {"photos": photos}

    def points_file(self, order=None):
        from core.formats import parse_points

        return parse_points(self.points_json(order), source="synthetic points.json")

    def write(self, folder, order=None):
        """Write points.json, landmarks.json and generic.obj into ``folder`` -> their paths."""
        from core.obj import ObjMesh, obj_text

        folder = pathlib.Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        paths = {"points": folder / "points.json", "landmarks": folder / "landmarks.json",
                 "mesh": folder / "generic.obj"}
        paths["points"].write_text(json.dumps(self.points_json(order)))
        paths["landmarks"].write_text(json.dumps(self.landmarks))
        if "face_offsets" in self.info:
            mesh = ObjMesh(self.generic_vertices, self.info["face_offsets"], self.info["face_vertices"])
        else:
            tris = self.triangles
            mesh = ObjMesh(self.generic_vertices, np.arange(0, 3 * len(tris) + 1, 3, dtype=np.int64),
                           tris.reshape(-1).astype(np.int64))
        paths["mesh"].write_text(obj_text(mesh))
        return paths


def focal_px_for_mm(mm, width=WIDTH, height=HEIGHT):
    """35 mm-equivalent focal length (on the diagonal) -> pixels."""
    return mm / FULL_FRAME_DIAGONAL_MM * float(np.hypot(width, height))


def _camera(rng, yaw_deg, elev_deg, roll_deg, focal_mm, target, size_cm, width=WIDTH, height=HEIGHT):
    """A camera looking at ``target`` from yaw/elevation around the face's -Y direction."""
    f = focal_px_for_mm(focal_mm, width, height)
    distance = f * size_cm / (0.8 * height)
    yaw, elev = np.radians(yaw_deg), np.radians(elev_deg)
    direction = np.array([np.sin(yaw) * np.cos(elev), -np.cos(yaw) * np.cos(elev), np.sin(elev)])
    R, t = look_at(target + distance * direction, target)
    roll = rodrigues(np.array([0.0, 0.0, np.radians(roll_deg)]))
    R = roll @ R
    t = roll @ t
    pp = np.array([width / 2.0, height / 2.0])
    return Camera(R, t, f, pp, width, height)


def _observe(rng, cameras, points, normals, noise_px, occluder=None):
    """Clicked points per camera: seen where not hidden by the surface and inside the image."""
    from core.raycast import first_hits

    names = sorted(points)
    X = np.array([points[n] for n in names])
    Nrm = np.array([normals[n] for n in names])
    out = []
    for cam in cameras:
        C = cam.center
        to_cam = C - X
        dist = np.linalg.norm(to_cam, axis=1)
        # silhouette points count as seen (a user clicks the nose tip of a profile); points
        # facing clearly away, or hidden by more than SELF_OCCLUSION_CM of surface, do not
        facing = np.einsum("ij,ij->i", Nrm, to_cam) / dist > -0.5
        uv = cam.project(X)
        inside = (uv[:, 0] > 0) & (uv[:, 0] < cam.width) & (uv[:, 1] > 0) & (uv[:, 1] < cam.height)
        visible = facing & inside
        if occluder is not None and visible.any():
            verts, tris = occluder
            # only triangles whose image bounding box holds the point can hide it
            tv = cam.project(verts)
            front = cam.to_camera(verts)[:, 2] > 0
            tri_uv = tv[tris]
            lo, hi = tri_uv.min(axis=1), tri_uv.max(axis=1)
            usable = np.all(front[tris], axis=1)
            for i in np.nonzero(visible)[0]:
                near = usable & np.all((lo <= uv[i]) & (hi >= uv[i]), axis=1)
                if near.any():
                    hit = first_hits(C[None], (-to_cam[i] / dist[i])[None], verts, tris[near])[0]
                    visible[i] = hit >= dist[i] - SELF_OCCLUSION_CM
        noisy = uv + rng.normal(scale=noise_px, size=uv.shape) if noise_px else uv
        out.append({names[i]: noisy[i] for i in np.nonzero(visible)[0]})
    return out


def _yaws(rng, n, max_yaw=90.0):
    yaws = np.linspace(-max_yaw, max_yaw, n) + rng.uniform(-8.0, 8.0, n)
    return np.clip(yaws, -max_yaw, max_yaw)


# --------------------------------------------------------------------------- tiny scene

def ellipsoid_mesh(radii, n_lat=14, n_lon=24):
    """A UV-sphere mesh scaled to ``radii``: (vertices (V, 3), face_offsets, face_vertices, triangles)."""
    lat = np.linspace(0.0, np.pi, n_lat + 1)[1:-1]
    lon = np.linspace(0.0, 2.0 * np.pi, n_lon, endpoint=False)
    ring = np.stack([np.outer(np.sin(lat), np.cos(lon)), np.outer(np.sin(lat), np.sin(lon)),
                     np.outer(np.cos(lat), np.ones_like(lon))], axis=-1).reshape(-1, 3)
    unit = np.vstack([[0.0, 0.0, 1.0], ring, [0.0, 0.0, -1.0]])
    faces = []
    top, bottom = 0, len(unit) - 1
    for j in range(n_lon):
        faces.append([top, 1 + (j + 1) % n_lon, 1 + j])
    for i in range(n_lat - 2):
        for j in range(n_lon):
            a, b = 1 + i * n_lon + j, 1 + i * n_lon + (j + 1) % n_lon
            faces.append([a, b, b + n_lon, a + n_lon])
    base = 1 + (n_lat - 2) * n_lon
    for j in range(n_lon):
        faces.append([base + j, base + (j + 1) % n_lon, bottom])
    # the loops above run clockwise seen from outside: reverse them, so that normals point
    # outward (the features' visibility in ``_observe`` and the bake rely on it)
    faces = [f[::-1] for f in faces]
    offsets = np.cumsum([0] + [len(f) for f in faces]).astype(np.int64)
    corners = np.concatenate(faces).astype(np.int64)
    tris = []
    for f in faces:
        for k in range(1, len(f) - 1):
            tris.append([f[0], f[k], f[k + 1]])
    return unit * radii, offsets, corners, np.array(tris, dtype=np.int64), unit


def _tiny_warp(unit, radii, bump):
    """The tiny subject: an ellipsoid of other radii with smooth bumps, as a function of the
    unit-sphere direction."""
    d = unit
    return d * radii + bump * np.column_stack([np.sin(1.3 * d[:, 0] + 0.4), -np.cos(2.1 * d[:, 2]),
                                               np.sin(0.7 * d[:, 1])])


def tiny_scene(seed=0, n_photos=4, n_features=50, noise_px=0.0, known_focal=False, roll_deg=0.0,
               max_yaw=60.0, elevation_deg=15.0, sizes=None):
    """A synthetic ellipsoid "head" (no data needed); see the module docstring.

    The generic is a UV-sphere mesh of an ellipsoid; the features are ``n_features`` of its
    vertices on the front (-Y) side (``landmarks``); the subject is a smoothly different
    ellipsoid with bumps (``true_vertices``, same topology). ``sizes``: (width, height) per
    photo (default 1500 x 2000 each); a photo's principal point is then moved off centre by
    5 % of its size, as the optional ``principal_point`` of points.json allows.
    """
    rng = np.random.default_rng(seed)
    radii = np.array([7.5, 9.0, 11.0])
    verts, offsets, corners, tris, unit = ellipsoid_mesh(radii)
    true_r = radii * (1.0 + rng.uniform(-0.05, 0.05, 3))
    truth_v = _tiny_warp(unit, true_r, 0.3)
    front = np.nonzero(unit[:, 1] < -0.2)[0]
    chosen = np.sort(rng.choice(front, size=min(n_features, len(front)), replace=False))
    names = [f"f{i:02d}" for i in range(len(chosen))]
    landmarks = {n: int(v) for n, v in zip(names, chosen)}
    truth = {n: truth_v[v] for n, v in landmarks.items()}
    generic = {n: verts[v] for n, v in landmarks.items()}
    normals = vertex_normals(truth_v, tris)
    cams = []
    for k, yaw in enumerate(_yaws(rng, n_photos, max_yaw)):
        w, h = (WIDTH, HEIGHT) if sizes is None else sizes[k]
        cam = _camera(rng, yaw, rng.uniform(-elevation_deg, elevation_deg),
                      rng.uniform(-roll_deg, roll_deg) if roll_deg else 0.0,
                      rng.uniform(35.0, 100.0), rng.normal(scale=0.5, size=3), 28.0, w, h)
        if sizes is not None:
            cam.principal_point = cam.principal_point + 0.05 * np.array([w, -h])
            cam.extra["principal_point_given"] = True
        cams.append(cam)
    obs = _observe(rng, cams, truth, {n: normals[v] for n, v in landmarks.items()}, noise_px,
                   (truth_v, tris))
    # initial: the 13 features seen most often, then by name; every photo shows at least 7
    counts = {n: sum(n in o for o in obs) for n in names}
    ranked = sorted(sorted(names), key=lambda n: -counts[n])
    initial = ranked[:13]
    for o in obs:
        for n in ranked:
            if sum(m in o for m in initial) >= 7:
                break
            if n in o and n not in initial:
                initial.append(n)
    scene = Scene(cams, truth, generic, obs, sorted(initial), known_focal=known_focal, landmarks=landmarks,
                  generic_vertices=verts, true_vertices=truth_v, triangles=tris,
                  info={"seed": seed, "face_offsets": offsets, "face_vertices": corners})
    return scene


# --------------------------------------------------------------------------- ICT scene

@functools.lru_cache(maxsize=1)
def load_ict():
    """(neutral vertices, identity000 vertices, triangles, landmark vertex indices) in Blender axes."""
    from core.obj import ict_to_blender, read_obj

    neutral = read_obj(ICT / "generic_neutral_mesh.obj")
    identity = read_obj(ICT / "identity000.obj")
    lm = json.loads((ICT / "vertex_indices.json").read_text())["idx_to_landmark_verts"]
    return (ict_to_blender(neutral.vertices), ict_to_blender(identity.vertices), neutral.triangles(),
            np.array(lm, dtype=np.int64))


def vertex_normals(vertices, triangles):
    """Area-weighted vertex normals (unit)."""
    v0, v1, v2 = (vertices[triangles[:, i]] for i in range(3))
    fn = np.cross(v1 - v0, v2 - v0)
    n = np.zeros_like(vertices)
    for i in range(3):
        for axis in range(3):
            n[:, axis] += np.bincount(triangles[:, i], fn[:, axis], minlength=len(vertices))
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


@functools.lru_cache(maxsize=1)
def ict_features(n_extra=31):
    """Feature name -> ICT vertex index: the 68 landmarks and ``n_extra`` surface vertices."""
    neutral, _, triangles, lm = load_ict()
    features = {f"ibug_{i + 1:02d}": int(v) for i, v in enumerate(lm)}
    # farthest-point sampling over the front of the face area, away from the landmarks
    normals = vertex_normals(neutral, triangles)
    face = np.arange(FACE_VERTICES)
    front = face[normals[face, 1] < -0.3]
    chosen = list(lm)
    d = np.min(np.linalg.norm(neutral[front][:, None, :] - neutral[chosen][None, :, :], axis=2), axis=1)
    for j in range(n_extra):
        i = int(np.argmax(d))
        features[f"surface_{j:02d}"] = int(front[i])
        d = np.minimum(d, np.linalg.norm(neutral[front] - neutral[front[i]], axis=1))
    return features


@functools.lru_cache(maxsize=64)
def ict_scene(seed=0, n_photos=None, alpha=3.0, noise_px=1.0, known_focal=False, roll_deg=0.0,
              max_yaw=90.0, elevation_deg=15.0, occlusion=True):
    """A synthetic scene of a real head (ICT Face Model); see the module docstring.

    Cached by its arguments: treat the returned scene as read-only."""
    rng = np.random.default_rng(seed)
    neutral, identity, triangles, _ = load_ict()
    subject = neutral + alpha * (identity - neutral)
    features = ict_features()
    n_photos = int(rng.integers(3, 8)) if n_photos is None else n_photos
    truth = {n: subject[v] for n, v in features.items()}
    generic = {n: neutral[v] for n, v in features.items()}
    normals_all = vertex_normals(subject, triangles)
    normals = {n: normals_all[v] for n, v in features.items()}
    target = subject[:FACE_VERTICES].mean(axis=0)
    cams = []
    for yaw in _yaws(rng, n_photos, max_yaw):
        cams.append(_camera(rng, yaw, rng.uniform(-elevation_deg, elevation_deg),
                            rng.uniform(-roll_deg, roll_deg) if roll_deg else 0.0,
                            rng.uniform(35.0, 100.0), target + rng.normal(scale=1.0, size=3), 30.0))
    occluder = None
    if occlusion:
        head = np.all(triangles < 11248, axis=1)  # face, head and neck
        occluder = (subject, triangles[head])
    obs = _observe(rng, cams, truth, normals, noise_px, occluder)
    initial = [f"ibug_{i:02d}" for i in INITIAL_IBUG]
    return Scene(cams, truth, generic, obs, initial, known_focal=known_focal, landmarks=dict(features),
                 generic_vertices=neutral, true_vertices=subject, triangles=triangles,
                 info={"alpha": alpha, "seed": seed})


# --------------------------------------------------------------------------- comparing with the truth

def align_to_truth(points3d, truth, names=None):
    """(c, Q, d) of the 7-DoF similarity mapping fitted points onto the true ones."""
    from core.similarity import umeyama

    names = sorted(set(points3d) & set(truth)) if names is None else names
    return umeyama(np.array([points3d[n] for n in names]), np.array([truth[n] for n in names]))


def errors_against_truth(scene, cameras, points3d, names=None):
    """Rotation errors (deg), relative focal errors, 3D errors per feature after 7-DoF alignment."""
    from core.camera import rotation_angle_deg
    from core.similarity import apply_similarity

    if names is None:
        names = sorted(n for n in points3d if sum(n in o for o in scene.observations) >= 2)
    c, Q, d = align_to_truth(points3d, scene.points3d, names)
    rot = np.array([rotation_angle_deg(cam.R @ Q.T, true.R) for cam, true in zip(cameras, scene.cameras)])
    foc = np.array([abs(cam.focal_px - true.focal_px) / true.focal_px for cam, true in zip(cameras, scene.cameras)])
    P = apply_similarity(np.array([points3d[n] for n in names]), c, Q, d)
    err3d = np.linalg.norm(P - np.array([scene.points3d[n] for n in names]), axis=1)
    return rot, foc, err3d, (c, Q, d)


def default_head_scene(seed=0, n_photos=4, noise_px=0.0, max_yaw=75.0):
    """FaceSynth's own default generic head (``core.generic_head``, no data needed) photographed
    as a smoothly different person; points.json carries no ``initial``, so the fit must pick the
    default feature set's initial subset by name."""
    from core.generic_head import load_generic_head

    rng = np.random.default_rng(seed)
    mesh, landmarks = load_generic_head()
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    tris = mesh.triangles()
    centre = verts.mean(axis=0)
    size = float(np.ptp(verts, axis=0).max())
    rel = (verts - centre) / size
    subject = centre + (verts - centre) * (1.0 + rng.uniform(-0.05, 0.05, 3)) \
        + 0.01 * size * np.column_stack([np.sin(3 * rel[:, 2]), np.cos(2 * rel[:, 0]), np.sin(2 * rel[:, 1])])
    truth = {n: subject[v] for n, v in landmarks.items()}
    generic = {n: verts[v] for n, v in landmarks.items()}
    normals = vertex_normals(subject, tris)
    cams = []
    for yaw in _yaws(rng, n_photos, max_yaw):
        cams.append(_camera(rng, yaw, rng.uniform(-10, 10), 0.0, rng.uniform(35.0, 100.0),
                            subject.mean(axis=0), 1.2 * size))
    obs = _observe(rng, cams, truth, {n: normals[v] for n, v in landmarks.items()}, noise_px, (subject, tris))
    scene = Scene(cams, truth, generic, obs, [], landmarks=dict(landmarks), generic_vertices=verts,
                  true_vertices=subject, triangles=tris,
                  info={"face_offsets": mesh.face_offsets, "face_vertices": mesh.face_vertices})
    return scene
