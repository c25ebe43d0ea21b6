"""core.detect without the detector: what the core's own environments do and the geometry that
decides which detected points a photo keeps.

The detector itself (MediaPipe) lives in .venv-detect only; its tests are tests/detect. Here
(.venv-core and .venv-numpy2) ``detect`` must exit 2 with one line saying how to get it. The
facing test is checked against MediaPipe's canonical face model (../shared/data/
mediapipe_face_model, vertex i = landmark i), whose file winding is an independent truth for
the triangles and normals built from the tessellation's edges.
"""
import importlib.util
import math
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from core import detect
from core.errors import InputError

REPO = pathlib.Path(__file__).resolve().parents[2]


def run_core(*args):
    return subprocess.run([sys.executable, "-m", "core", *map(str, args)], cwd=REPO, capture_output=True,
                          text=True, timeout=120)


def test_detect_without_the_detector_says_how_to_get_it(tmp_path):
    assert importlib.util.find_spec("mediapipe") is None, "the core's environments must not carry the detector"
    (tmp_path / "a.jpg").write_bytes(b"")
    out = tmp_path / "points.json"
    result = run_core("detect", "--photos", tmp_path, "--out", out)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "make .venv-detect" in lines[0] and "Traceback" not in result.stderr
    assert not out.exists()


def canonical(shared_data):
    path = shared_data("mediapipe_face_model") / "canonical_face_model.obj"
    v, f = [], []
    for line in path.read_text().splitlines():
        parts = line.split()
        if parts and parts[0] == "v":
            v.append([float(x) for x in parts[1:4]])
        elif parts and parts[0] == "f":
            f.append([int(p.split("/")[0]) - 1 for p in parts[1:4]])
    return np.array(v), np.array(f)


def test_triangles_from_edges_and_winding_match_the_canonical_face(shared_data):
    V, F = canonical(shared_data)
    assert len(V) == 468
    edges = {tuple(sorted((int(a), int(b)))) for tri in F for a, b in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0]))}
    T = detect.triangles_from_edges(sorted(edges), 468)
    file_faces = {tuple(sorted(t)) for t in F.tolist()}
    assert file_faces <= {tuple(sorted(t)) for t in T.tolist()}
    # orient the clique triangles; each one that is a file face must agree with the file's winding,
    # all in the same sense (the global sign is vertex_normals' business)
    O = detect.orient_triangles(T)
    cyclic = {tuple(np.roll(t, -int(np.argmin(t)))) for t in F.tolist()}
    agree = [tuple(np.roll(t, -int(np.argmin(t)))) in cyclic for t in O.tolist() if tuple(sorted(t)) in file_faces]
    assert np.mean(agree) in (0.0, 1.0)


def file_normals(V, F):
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    out = np.zeros_like(V)
    for k in range(3):
        np.add.at(out, F[:, k], n)
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def test_normals_point_out_of_the_face(shared_data):
    V, F = canonical(shared_data)
    truth = file_normals(V, F)                      # the canonical file's own winding, face toward +Z
    if np.mean(truth[:, 2]) < 0:
        truth = -truth
    ours = detect.vertex_normals(V, detect.orient_triangles(F), rings=1)
    cos = np.einsum("ij,ij->i", ours, truth)
    assert np.median(cos) > 0.999 and cos.min() > 0.99


@pytest.mark.parametrize("yaw_deg", [0.0, 40.0, 80.0])
def test_facing_camera_keeps_the_near_side(shared_data, yaw_deg):
    """The canonical face turned by ``yaw_deg`` in front of a camera looking along +Z (image axes:
    y down, so canonical Y up becomes -Y, and its face, toward +Z, turns toward the camera, -Z)."""
    V, F = canonical(shared_data)
    a = math.radians(yaw_deg)
    R = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    P = (V @ R.T) * np.array([1.0, -1.0, -1.0])     # canonical -> camera axes (x right, y down, z away)
    truth_n = (file_normals(V, F) @ R.T) * np.array([1.0, -1.0, -1.0])
    if yaw_deg == 0:
        assert np.mean(truth_n[:, 2]) < 0          # the face looks at the camera
    cosine, keep = detect.facing_camera(P, detect.orient_triangles(F), rings=1)
    truth_keep = -truth_n[:, 2] >= detect.FACING_MIN
    assert np.mean(keep == truth_keep) > 0.97
    if yaw_deg == 80.0:                              # the face turned nearly side-on: the far half is dropped
        far = V[:, 0] > 2.0                         # canonical +X turns away with this rotation
        assert keep[far].mean() < 0.1 and keep[~far].mean() > 0.2


def jpeg(path, size, exif=None, colour=(120, 90, 60)):
    from PIL import Image

    img = Image.new("RGB", size, colour)
    img.save(path, format="JPEG", exif=exif if exif is not None else b"")
    return path


def test_exif_focal_and_orientation(tmp_path):
    from PIL import Image

    exif = Image.Exif()
    exif[0x0112] = 6                                 # rotated 90 degrees: shown as 400 wide, 600 tall
    exif.get_ifd(0x8769)[0xA405] = 50               # FocalLengthIn35mmFilm
    exif.get_ifd(0x8769)[0x920A] = 8.0              # FocalLength, mm
    photo = detect.read_photo_rgb8(jpeg(tmp_path / "a.jpg", (600, 400), exif.tobytes()))
    assert (photo.width, photo.height) == (400, 600)
    assert photo.focal_35mm == 50 and photo.focal_mm == 8.0
    # 50 mm on the 36 x 24 mm frame's 43.2666 mm diagonal; the image's diagonal is 721.11 px
    assert detect.exif_camera(photo)["focal_px"] == pytest.approx(50 * 721.110255 / 43.266615, rel=1e-6)
    # a sensor width (along x as displayed, FORMATS.md) with the EXIF focal length
    assert detect.camera_keys(photo, sensor_width_mm=4.8) == {"focal_mm": 8.0, "sensor_width_mm": 4.8}
    assert detect.camera_keys(photo, 35.0, 36.0)["focal_mm"] == 35.0
    plain = detect.read_photo_rgb8(jpeg(tmp_path / "b.jpg", (64, 48)))
    assert detect.camera_keys(plain) == {} and (plain.width, plain.height) == (64, 48)


def test_bad_photos_are_named(tmp_path):
    with pytest.raises(InputError, match=r"small\.png: the photo is 20 x 40 pixels: too small"):
        detect.read_photo_rgb8(jpeg(tmp_path / "small.png", (20, 40)))
    (tmp_path / "broken.jpg").write_bytes(b"\xff\xd8\xff not really a jpeg")
    with pytest.raises(InputError, match=r"broken\.jpg: cannot read the image"):
        detect.read_photo_rgb8(tmp_path / "broken.jpg")
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "LICENSE").write_text("not a photo")
    with pytest.raises(InputError, match=r"empty: no photos in the folder"):
        detect.list_photos(empty)
    for name in ("10.jpg", "2.JPG", "LICENSE", "1.png"):
        (empty / name).write_bytes(b"")
    assert [p.name for p in detect.list_photos(empty)] == ["1.png", "2.JPG", "10.jpg"]
