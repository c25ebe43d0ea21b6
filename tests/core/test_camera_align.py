"""``core.camera_align`` and ``python -m core align``: the default head with a known noise texture,
photographed through three known cameras by the independent renderer of ``texture_scenes`` (a
loop over triangles, not ``core.raster``). The middle camera is orbited about the head by some
degrees, as a fit from detected points misplaces it (issue 15's dry run: the fit's cameras agree
with a slightly wrong orbit), and its focal length made 5 % longer; aligned against the texture of
the other photos it must come back to the true camera, and the exact ones must stay."""
import copy
import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest
from scipy import ndimage

from core.camera import Camera, look_at, rodrigues, rotation_angle_deg
from core.camera_align import ALIGN_FEATHER, align_camera, align_cameras
from core.formats import CamerasFile, cameras_to_json, read_cameras
from core.head_parts import parts_if_default_head
from core.imageio import encode_png
from core.obj import ObjMesh, obj_text, read_obj
from core.raster import sample_bilinear
from core.texture import bake_texture, vertex_normals

from test_refine import _front_triangles
from texture_scenes import render

REPO = pathlib.Path(__file__).resolve().parents[2]
OFF = 1  # the camera misplaced: the frontal one
TEXTURE_SIDE = 512


def _noise_texture():
    """Smooth noise at 1.5, 5 and 16 texels (a 512 texture), tinted: detail at every scale the
    pyramid uses, and no period (a periodic texture has false minima one period away)."""
    rng = np.random.default_rng(5)
    g = sum(w * ndimage.gaussian_filter(rng.normal(size=(TEXTURE_SIDE,) * 2), s, mode="wrap")
            for w, s in ((4.0, 1.5), (10.0, 5.0), (30.0, 16.0)))
    return (0.5 + 0.35 * g / np.abs(g).max()).astype(np.float32)


def orbited(cam, centre, degrees, axis):
    """``cam`` moved round ``centre`` by ``degrees`` about ``axis``, still looking at the head the
    same way (the head turned in front of a fixed camera)."""
    dR = rodrigues(np.radians(degrees) * np.asarray(axis, float) / np.linalg.norm(axis))
    out = copy.deepcopy(cam)
    out.R = cam.R @ dR.T
    out.t = -out.R @ (centre + dR @ (cam.center - centre))
    return out


@pytest.fixture(scope="module")
def scene():
    mesh = read_obj(REPO / "core" / "data" / "generic_head.obj")
    V, T, tri_uvs = mesh.vertices, mesh.triangles(), mesh.triangle_uvs()
    noise = _noise_texture()

    def texture(uv):
        g = sample_bilinear(noise, uv[:, 0] * TEXTURE_SIDE, (1 - uv[:, 1]) * TEXTURE_SIDE).astype(np.float64)
        return np.stack([g, 0.8 * g + 0.1, 0.6 * g + 0.2], axis=-1)

    # The independent renderer takes per-vertex UVs: one vertex per triangle corner.
    Vc, UVc = V[T].reshape(-1, 3), tri_uvs.reshape(-1, 2)
    Tc = np.arange(len(Vc)).reshape(-1, 3)
    centre = np.array([0.0, -3.0, 0.0])
    cams = []
    for azimuth in np.radians([-35.0, 0.0, 35.0]):
        R, t = look_at(centre + 60 * np.array([np.sin(azimuth), -np.cos(azimuth), 0.05]), centre)
        cams.append(Camera(R, t, 700.0, [100.0, 130.0], 200, 260))
    images = [render(Vc, _front_triangles(Vc, Tc, c), UVc, c, texture=texture)[0] for c in cams]
    return {"mesh": mesh, "V": V, "T": T, "tri_uvs": tri_uvs, "truth": cams, "images": images,
            "centre": V.mean(axis=0), "corners": {"V": Vc, "T": Tc, "uv": UVc}, "texture": texture}


def _misplaced(scene, degrees, axis):
    start = [copy.deepcopy(c) for c in scene["truth"]]
    start[OFF] = orbited(start[OFF], scene["centre"], degrees, axis)
    start[OFF].focal_px *= 1.05
    return start


@pytest.mark.parametrize("degrees, axis", [(6.0, (0, 0, 1)), (4.0, (1, 0, 0.3))])
def test_an_orbited_camera_comes_back_to_the_true_one(scene, degrees, axis):
    start = _misplaced(scene, degrees, axis)
    truth = scene["truth"][OFF]
    assert rotation_angle_deg(start[OFF].R, truth.R) == pytest.approx(degrees)
    others = [j for j in range(3) if j != OFF]
    baked = bake_texture(scene["V"], scene["T"], scene["tri_uvs"], [scene["truth"][j] for j in others],
                         [scene["images"][j] for j in others], 512, fill=True,
                         feather_against=ALIGN_FEATHER)  # align_cameras' bake
    result = align_camera(scene["V"], scene["T"], scene["tri_uvs"], start[OFF], baked.texture,
                          (baked.coverage > 0.05).astype(np.float32), scene["images"][OFF])
    cam = result.camera
    assert rotation_angle_deg(cam.R, truth.R) < 0.05
    assert np.linalg.norm(cam.center - truth.center) < 0.05  # distance 60: under 0.1 %
    assert abs(cam.focal_px / truth.focal_px - 1) < 0.005
    assert start[OFF].focal_px == pytest.approx(735.0)  # the start is not changed
    # The log says what each rendering used: coarse to fine.
    assert [level for level, _, _ in result.log][::3] == [8, 4, 2, 1]


def magnified(cam, f):
    """``cam`` for a photo of f times the pixels each way (focal length and principal point times f)."""
    out = copy.deepcopy(cam)
    out.focal_px, out.principal_point = cam.focal_px * f, cam.principal_point * f
    out.width, out.height = cam.width * f, cam.height * f
    return out


def test_a_large_photo_aligns_at_a_working_resolution_to_the_true_camera(scene):
    """The frontal photo rendered at 4 x 4 times the pixels (800 x 1040, the camera magnified to
    match): the head is about 930 pixels tall in it, so the pyramid works in blocks of 2
    (``working_block``) and the camera must come back as at the photo's own size. Measured: the
    head's vertices land 0.013 pixels (median; 0.06 at most) from where the true camera puts them;
    with the working resolution's pixel centres a quarter of its pixel off the photo's blocks,
    0.7. A mask (a hand over the face) is reduced with the photo.
    (Repeating each pixel 4 x 4 instead of rendering is no truth: the blocky photo alone moves the
    centre 0.10, at full resolution too.)"""
    start = _misplaced(scene, 6.0, (0, 0, 1))
    truth = magnified(scene["truth"][OFF], 4)
    others = [j for j in range(3) if j != OFF]
    baked = bake_texture(scene["V"], scene["T"], scene["tri_uvs"], [scene["truth"][j] for j in others],
                         [scene["images"][j] for j in others], 512, fill=True,
                         feather_against=ALIGN_FEATHER)  # align_cameras' bake
    photo = render(scene["corners"]["V"], _front_triangles(scene["corners"]["V"], scene["corners"]["T"], truth),
                   scene["corners"]["uv"], truth, texture=scene["texture"])[0]
    result = align_camera(scene["V"], scene["T"], scene["tri_uvs"], magnified(start[OFF], 4), baked.texture,
                          (baked.coverage > 0.05).astype(np.float32), photo)
    assert [level for level, _, _ in result.log][::3] == [16, 8, 4, 2]
    cam = result.camera
    miss = np.linalg.norm(cam.project(scene["V"]) - truth.project(scene["V"]), axis=1)
    assert np.median(miss) < 0.1 and miss.max() < 0.25, (np.median(miss), miss.max())
    assert rotation_angle_deg(cam.R, truth.R) < 0.05
    assert abs(cam.focal_px / truth.focal_px - 1) < 0.005
    # A photo the block does not divide (799 x 1039: the last column and row cropped; the head is
    # far from them): the ragged edge is dropped alike from the photo and the scaled camera.
    ragged = copy.deepcopy(magnified(start[OFF], 4))
    ragged.width, ragged.height = 799, 1039
    result = align_camera(scene["V"], scene["T"], scene["tri_uvs"], ragged, baked.texture,
                          (baked.coverage > 0.05).astype(np.float32), photo[:1039, :799])
    miss = np.linalg.norm(result.camera.project(scene["V"]) - truth.project(scene["V"]), axis=1)
    assert np.median(miss) < 0.1 and miss.max() < 0.25, (np.median(miss), miss.max())
    # A band of noise across the face (a hand), masked out: the mask is reduced with the photo.
    # Measured: 0.017 px median, 0.071 at most; the band not masked: 0.087, 0.38.
    hand = photo.copy()
    hand[:, 300:500] = np.clip(0.5 + 0.3 * np.random.default_rng(2).normal(size=hand[:, 300:500].shape), 0, 1)
    mask = np.ones(photo.shape[:2], bool)
    mask[:, 300:500] = False
    result = align_camera(scene["V"], scene["T"], scene["tri_uvs"], magnified(start[OFF], 4), baked.texture,
                          (baked.coverage > 0.05).astype(np.float32), hand, mask=mask)
    miss = np.linalg.norm(result.camera.project(scene["V"]) - truth.project(scene["V"]), axis=1)
    assert np.median(miss) < 0.05 and miss.max() < 0.15, (np.median(miss), miss.max())


def relative_errors(cameras, truth):
    """Degrees per camera: angle(R_i Q, R_i^true), Q the one rotation that best takes the set onto
    the true one (the polar factor of sum R_i^T R_i^true): the cameras against each other, free of
    the set's common turn about the head, which the photos do not pin (module docstring of
    ``core.camera_align``)."""
    u, _, vt = np.linalg.svd(sum(c.R.T @ t.R for c, t in zip(cameras, truth)))
    Q = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    return [rotation_angle_deg(c.R @ Q, t.R) for c, t in zip(cameras, truth)]


@pytest.mark.parametrize("degrees", [3.0, 4.0, 5.0])
def test_rounds_bring_the_misplaced_camera_back_and_keep_the_exact_ones(scene, degrees):
    start = _misplaced(scene, degrees, (0, 0, 1))
    before = relative_errors(start, scene["truth"])
    assert before[OFF] > 0.6 * degrees  # relative: the set's common turn taken out
    results = align_cameras(scene["V"], scene["T"], scene["tri_uvs"], start, scene["images"], rounds=2, size=512,
                            refine_rounds=0)
    assert all(r.moved for r in results)
    aligned = [r.camera for r in results]
    after = relative_errors(aligned, scene["truth"])
    # Measured, 2 damped Jacobi rounds from 5 degrees: 0.32, 0.15, 0.21 degrees. (Gauss-Seidel
    # rounds, each camera against the others as already moved, came back from 5 degrees but ran
    # away from 3 and 4: 17-40 degrees after 3 rounds; undamped Jacobi rounds swap the error.)
    assert max(after) < 0.6, (before, after)
    # The set trades its focal lengths against its distances (the texture follows the cameras;
    # a 200 x 260 view of the head is nearly orthographic): measured 637-662 px against the true
    # 700 after 2 rounds, 608-634 after 6. One camera against exact others: 0.5 % (above).
    focal_errors = [abs(a.focal_px / t.focal_px - 1) for a, t in zip(aligned, scene["truth"])]
    assert max(focal_errors) < 0.12, focal_errors
    assert rotation_angle_deg(start[OFF].R, scene["truth"][OFF].R) == pytest.approx(degrees)  # inputs unchanged


def test_refinement_rounds_bring_the_cameras_closer_on_a_wrong_head(scene):
    """A head whose nose is pushed 1 unit in (a fit's shape error the photos can see): one round
    and one refinement round against two plain rounds, the same number of camera passes."""
    V, T = scene["V"], scene["T"]
    nose = V[np.argmin(V[:, 1])]
    dent = np.exp(-(np.linalg.norm(V - nose, axis=1) / 4.0) ** 2)
    wrong = V - dent[:, None] * vertex_normals(V, T)
    start = _misplaced(scene, 4.0, (0, 0, 1))
    plain = align_cameras(wrong, T, scene["tri_uvs"], start, scene["images"], rounds=2, size=512, refine_rounds=0)
    refined = align_cameras(wrong, T, scene["tri_uvs"], start, scene["images"], rounds=1, size=512,
                            refine_rounds=1, fixed=[], parts=parts_if_default_head(V))
    plain_errors = relative_errors([r.camera for r in plain], scene["truth"])
    refined_errors = relative_errors([r.camera for r in refined], scene["truth"])
    # Measured: 0.52, 0.31, 0.33 degrees plain; 0.40, 0.38, 0.05 with the refinement round.
    assert max(refined_errors) < 0.85 * max(plain_errors), (plain_errors, refined_errors)
    assert max(refined_errors) < 0.5, refined_errors


def test_a_photo_masked_out_leaves_its_camera_as_it_was(scene):
    start = _misplaced(scene, 4.0, (0, 0, 1))
    others = [j for j in range(3) if j != OFF]
    baked = bake_texture(scene["V"], scene["T"], scene["tri_uvs"], [scene["truth"][j] for j in others],
                         [scene["images"][j] for j in others], 256, fill=True,
                         feather_against=ALIGN_FEATHER)
    seen = (baked.coverage > 0.05).astype(np.float32)
    hidden = np.zeros(scene["images"][OFF].shape[:2], bool)  # nothing of the photo may be compared
    result = align_camera(scene["V"], scene["T"], scene["tri_uvs"], start[OFF], baked.texture, seen,
                          scene["images"][OFF], mask=hidden)
    assert not result.moved
    assert np.array_equal(result.camera.R, start[OFF].R) and result.camera.focal_px == start[OFF].focal_px
    # Half the photo masked: it still comes back, from the other half.
    half = np.zeros_like(hidden)
    half[:, : hidden.shape[1] // 2] = True
    result = align_camera(scene["V"], scene["T"], scene["tri_uvs"], start[OFF], baked.texture, seen,
                          scene["images"][OFF], mask=half)
    assert result.moved and all(used < 0.6 * full for (_, used, _), (_, full, _) in
                                zip(result.log, align_camera(scene["V"], scene["T"], scene["tri_uvs"], start[OFF],
                                                             baked.texture, seen, scene["images"][OFF]).log))
    assert rotation_angle_deg(result.camera.R, scene["truth"][OFF].R) < 0.1


def _write_scene(scene, folder, start, with_uvs=True):
    photos = folder / "photos"
    photos.mkdir()
    cams = []
    for k, (cam, image) in enumerate(zip(start, scene["images"])):
        (photos / f"p{k}.png").write_bytes(encode_png(image, srgb=True))
        cam = copy.deepcopy(cam)
        cam.image = f"photos/p{k}.png"
        cams.append(cam)
    points3d = {"nose_tip": [0.0, -12.0, 0.0]}
    (folder / "cameras.json").write_text(json.dumps(cameras_to_json(CamerasFile(cams, [0.5] * 3, points3d))))
    mesh = scene["mesh"]
    if with_uvs:
        (folder / "fitted.obj").write_text(obj_text(mesh, mesh.vertices))
    else:
        bare = ObjMesh(mesh.vertices, mesh.face_offsets, mesh.face_vertices, None, None)
        (folder / "fitted.obj").write_text(obj_text(bare, mesh.vertices))


def _core(*args, cwd):
    return subprocess.run([sys.executable, "-m", "core", *map(str, args)], cwd=cwd, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(REPO)})


def test_the_command_writes_aligned_cameras_that_keep_the_photos_and_features(scene, tmp_path):
    start = _misplaced(scene, 5.0, (0, 0, 1))
    start[OFF].focal_px = scene["truth"][OFF].focal_px  # a known lens: the fit held it
    _write_scene(scene, tmp_path, start)
    proc = _core("align", "--cameras", tmp_path / "cameras.json", "--mesh", tmp_path / "fitted.obj",
                 "--out", tmp_path / "aligned", "--rounds", "2", "--refine-rounds", "1", "--size", "512", "--keep-focal",
                 cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.startswith("align: 3 cameras, 2 rounds + 1 on the refined head")
    out = read_cameras(tmp_path / "aligned" / "cameras.json")
    assert [(out.base_dir / c.image).resolve() for c in out.cameras] == \
        [(tmp_path / "photos" / f"p{k}.png").resolve() for k in range(3)]
    # Two rounds and a refinement round: the set is within half a degree, and
    # --keep-focal (a known lens) keeps every focal length exactly.
    assert max(relative_errors(out.cameras, scene["truth"])) < 0.5, relative_errors(out.cameras, scene["truth"])
    assert [c.focal_px for c in out.cameras] == [c.focal_px for c in start]
    assert "kept as fitted" not in proc.stderr
    assert out.rms_px == [None] * 3  # not fitted to the points
    assert {k: list(v) for k, v in out.points3d.items()} == {"nose_tip": [0.0, -12.0, 0.0]}


@pytest.mark.parametrize("args, message", [
    (["--rounds", "0"], "--rounds must be between 1 and 10, got 0"),
    (["--size", "16"], "--size must be between 64 and 8192 texels, got 16"),
    (["--refine-rounds", "11"], "--refine-rounds must be between 0 and 10, got 11"),
])
def test_bad_settings_are_one_line_and_exit_2(scene, tmp_path, args, message):
    _write_scene(scene, tmp_path, scene["truth"])
    proc = _core("align", "--cameras", "cameras.json", "--mesh", "fitted.obj", "--out", "aligned", *args,
                 cwd=tmp_path)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and message in proc.stderr
    assert not (tmp_path / "aligned").exists()


def test_out_onto_the_input_is_refused(scene, tmp_path):
    _write_scene(scene, tmp_path, scene["truth"])
    proc = _core("align", "--cameras", "cameras.json", "--mesh", "fitted.obj", "--out", ".", cwd=tmp_path)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "cameras.json" in proc.stderr and "overwrite" in proc.stderr


def test_a_mesh_without_uvs_is_named_and_nothing_is_written(scene, tmp_path):
    _write_scene(scene, tmp_path, scene["truth"], with_uvs=False)
    proc = _core("align", "--cameras", "cameras.json", "--mesh", "fitted.obj", "--out", "aligned", cwd=tmp_path)
    assert proc.returncode == 2
    line = proc.stderr.strip()
    assert len(line.splitlines()) == 1 and "fitted.obj" in line and "no UVs" in line
    assert not (tmp_path / "aligned").exists()
