"""Expression sessions with known truth (not a test module: imported by test_expression*.py and
``bench/expression.py``).

A neutral session (``synthetic.tiny_scene`` or ``synthetic.ict_scene``) is fitted as a user would
(``core.fitting.fit_and_deform``); the same person is then photographed again with an expression:
the true neutral plus a known displacement field, the whole head moved by a known rigid motion
(turned about its centre and shifted), seen by new cameras or by the neutral's own (a fixed rig),
clicked with Gaussian noise, features hidden as ``synthetic._observe`` hides them.
"""
from dataclasses import dataclass
import functools
import json
import pathlib

import numpy as np

import synthetic
from core.camera import rodrigues


@dataclass
class ExpressionScene:
    neutral: synthetic.Scene          # the neutral session (truth, cameras, clicks)
    true_expression: np.ndarray       # (V, 3) the expression in the neutral's pose (world frame)
    head_R: np.ndarray                # world: X_session = head_R X + head_t
    head_t: np.ndarray
    cameras: list                     # the session's true cameras
    observations: list                # per photo: feature -> (2,) clicked pixel
    moving: set                       # features whose true displacement exceeds ``moving_threshold``

    def points_json(self):
        photos = []
        for k, (cam, obs) in enumerate(zip(self.cameras, self.observations)):
            photos.append({"image": f"expr_{k}.png", "width": cam.width, "height": cam.height,
                           "points": {n: [float(v[0]), float(v[1])] for n, v in sorted(obs.items())}})
        data = {"photos": photos}
        if self.neutral.initial:
            data["initial"] = list(self.neutral.initial)
        return data

    def points_file(self):
        from core.formats import parse_points

        return parse_points(self.points_json(), source="expression points.json")

    def true_displacement(self):
        return self.true_expression - self.neutral.true_vertices


def head_motion(rng, centre, angle_deg, shift):
    """A rigid motion turning by ``angle_deg`` about a random axis through ``centre`` and
    shifting by ``shift`` in a random direction: (R, t) with X' = R X + t."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    R = rodrigues(np.radians(angle_deg) * axis)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    t = centre - R @ centre + shift * direction
    return R, t


def session(neutral, true_expression, *, seed, angle_deg, shift, same_cameras=False, n_photos=None,
            noise_px=1.0, size_cm=28.0, max_yaw=60.0, head_triangles=None, moving_threshold=0.1,
            occlusion=True, photo_size=(synthetic.WIDTH, synthetic.HEIGHT)):
    """The expression session of ``neutral`` (a synthetic.Scene with ``true_vertices``); new
    cameras of ``photo_size`` pixels unless ``same_cameras``."""
    rng = np.random.default_rng(seed)
    centre = neutral.true_vertices.mean(axis=0)
    R, t = head_motion(rng, centre, angle_deg, shift)
    posed = true_expression @ R.T + t
    if same_cameras:
        cams = neutral.cameras
    else:
        n = n_photos or len(neutral.cameras)
        cams = [synthetic._camera(rng, yaw, rng.uniform(-12.0, 12.0), 0.0, rng.uniform(35.0, 100.0),
                                  posed.mean(axis=0) + rng.normal(scale=0.5, size=3), size_cm, *photo_size)
                for yaw in synthetic._yaws(rng, n, max_yaw)]
    lm = neutral.landmarks
    truth = {n: posed[v] for n, v in lm.items()}
    tris = neutral.triangles if head_triangles is None else head_triangles
    normals_all = outward_normals(posed, neutral.triangles)
    normals = {n: normals_all[v] for n, v in lm.items()}
    obs = synthetic._observe(rng, cams, truth, normals, noise_px, (posed, tris) if occlusion else None)
    moved = np.linalg.norm(true_expression - neutral.true_vertices, axis=1)
    moving = {n for n, v in lm.items() if moved[v] > moving_threshold}
    return ExpressionScene(neutral, true_expression, R, t, list(cams), obs, moving)


# --------------------------------------------------------------------------- tiny scenes (no data)

def brow_raise(vertices, amount=0.6):
    """The tiny head's "brow raise": the upper front of the ellipsoid moves up (+Z) by up to
    ``amount`` cm with a smooth falloff; nothing else moves."""
    rel = (vertices - vertices.mean(axis=0)) / np.ptp(vertices, axis=0)
    w = np.clip((rel[:, 2] - 0.2) / 0.15, 0.0, 1.0) * np.clip(-rel[:, 1] / 0.2, 0.0, 1.0)
    w = w * w * (3.0 - 2.0 * w)   # smoothstep
    return vertices + amount * w[:, None] * np.array([0.0, 0.0, 1.0])


def smile(vertices, amount=0.5):
    """The tiny head's "smile": the lower front moves sideways out and up."""
    rel = (vertices - vertices.mean(axis=0)) / np.ptp(vertices, axis=0)
    w = np.clip((-rel[:, 2] - 0.15) / 0.2, 0.0, 1.0) * np.clip(-rel[:, 1] / 0.2, 0.0, 1.0)
    w = w * w * (3.0 - 2.0 * w)
    out = vertices.copy()
    out[:, 0] += amount * w * np.sign(rel[:, 0]) * np.minimum(np.abs(rel[:, 0]) / 0.15, 1.0)
    out[:, 2] += 0.6 * amount * w
    return out


def outward_normals(vertices, triangles):
    """Vertex normals pointing out of the head, whichever way its triangles wind
    (``synthetic.vertex_normals`` follows the winding)."""
    normals = synthetic.vertex_normals(vertices, triangles)
    if np.mean(np.einsum("ij,ij->i", normals, vertices - vertices.mean(axis=0))) < 0:
        normals = -normals
    return normals


@functools.lru_cache(maxsize=8)
def tiny_neutral(seed=3, noise_px=0.5, n_photos=5, photo_size=None):
    """A tiny neutral session (60 features) and its fit: (scene, FitResult, fitted vertices).

    ``synthetic.tiny_scene``'s head, cameras and truth (photos of ``photo_size`` pixels, default
    1500 x 2000), its clicks re-drawn with the surface's outward normals (a feature is seen where it
    faces the camera)."""
    import dataclasses

    from core.fitting import fit_and_deform

    scene = synthetic.tiny_scene(seed, n_photos=n_photos, n_features=60, noise_px=noise_px,
                                 sizes=None if photo_size is None else [tuple(photo_size)] * n_photos)
    rng = np.random.default_rng(seed + 1000)
    normals = outward_normals(scene.true_vertices, scene.triangles)
    obs = synthetic._observe(rng, scene.cameras, scene.points3d,
                             {n: normals[v] for n, v in scene.landmarks.items()}, noise_px,
                             (scene.true_vertices, scene.triangles))
    counts = {n: sum(n in o for o in obs) for n in scene.landmarks}
    initial = sorted(sorted(counts), key=lambda n: -counts[n])[:13]
    scene = dataclasses.replace(scene, observations=obs, initial=sorted(initial))
    result, fitted = fit_and_deform(scene.points_file(), (scene.generic_vertices, scene.triangles),
                                    scene.landmarks)
    return scene, result, fitted


def outward_faces(scene):
    """The tiny head's polygons wound outward (positive signed volume): (face_offsets, face_vertices)."""
    offsets, corners = scene.info["face_offsets"], scene.info["face_vertices"]
    v, t = scene.generic_vertices, np.asarray(scene.triangles)   # the triangles follow the faces' winding
    if np.einsum("ij,ij->i", v[t[:, 0]], np.cross(v[t[:, 1]], v[t[:, 2]])).sum() > 0:
        return offsets, corners
    flipped = np.concatenate([corners[offsets[f]:offsets[f + 1]][::-1] for f in range(len(offsets) - 1)])
    return offsets, flipped


def tiny_uvs(scene):
    """Lat-long texture coordinates of the tiny ellipsoid head: per vertex (V, 2), u = 0.5 at the
    front (-Y), the seam at the back; and per face corner (C,) indices into a UV list (C, 2) where
    the faces across the seam get their own copies (u + 1 on the seam's far side: outside the
    [0, 1] tile, so no face spans the whole texture)."""
    unit = scene.generic_vertices / np.abs(scene.generic_vertices).max(axis=0)
    unit /= np.linalg.norm(unit, axis=1, keepdims=True)
    per_vertex = np.column_stack([0.5 + np.arctan2(unit[:, 0], -unit[:, 1]) / (2 * np.pi),
                                  0.5 + np.arcsin(np.clip(unit[:, 2], -1, 1)) / np.pi])
    offsets, corners = outward_faces(scene)
    uv = per_vertex[corners].copy()
    for f in range(len(offsets) - 1):
        u = uv[offsets[f]:offsets[f + 1], 0]
        if np.ptp(u) > 0.5:
            u[u < 0.5] += 1.0
    return per_vertex, uv


def write_neutral(folder, scene, result, fitted, uvs=False):
    """The neutral fit's outputs as ``python -m core fit`` writes them: cameras.json, fitted.obj
    (with ``tiny_uvs`` if ``uvs``), landmarks.json, report.json -> their paths."""
    from core.formats import CamerasFile, cameras_to_json
    from core.obj import ObjMesh, obj_text

    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    cams = []
    for k, cam in enumerate(result.cameras):
        cam.image = cam.image or f"photo_{k}.png"
        cams.append(cam)
    (folder / "cameras.json").write_text(json.dumps(cameras_to_json(CamerasFile(cams, [None] * len(cams),
                                                                                 result.points3d))))
    if "face_offsets" in scene.info:
        mesh = ObjMesh(fitted, *outward_faces(scene))
        if uvs:
            corner_uvs = tiny_uvs(scene)[1]
            mesh.uvs, mesh.face_uvs = corner_uvs, np.arange(len(corner_uvs), dtype=np.int64)
    else:
        tris = scene.triangles
        mesh = ObjMesh(fitted, np.arange(0, 3 * len(tris) + 1, 3, dtype=np.int64), tris.reshape(-1).astype(np.int64))
    (folder / "fitted.obj").write_text(obj_text(mesh))
    (folder / "landmarks.json").write_text(json.dumps(scene.landmarks))
    (folder / "report.json").write_text(json.dumps(result.report))
    return {"cameras": folder / "cameras.json", "mesh": folder / "fitted.obj", "landmarks": folder / "landmarks.json"}


def to_truth(result_points3d, scene):
    """The neutral fit's similarity onto the truth: (c, Q, d)."""
    names = sorted(n for n in result_points3d if sum(n in o for o in scene.observations) >= 2)
    return synthetic.align_to_truth(result_points3d, scene.points3d, names)
