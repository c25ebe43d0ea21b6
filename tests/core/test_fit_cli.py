"""``python -m core fit``: outputs per FORMATS.md, exit 2 on bad input (one line), exit 3 unconverged."""
import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from core.formats import read_cameras
from core.obj import read_obj

from synthetic import errors_against_truth, tiny_scene

REPO = pathlib.Path(__file__).resolve().parents[2]


def run_fit(paths, out, *extra):
    return subprocess.run([sys.executable, "-m", "core", "fit", "--points", str(paths["points"]),
                           "--mesh", str(paths["mesh"]), "--landmarks", str(paths["landmarks"]),
                           "--out", str(out), *extra], cwd=REPO, capture_output=True, text=True)


@pytest.fixture(scope="module")
def scene():
    return tiny_scene(2, noise_px=0.5)


def test_fit_writes_cameras_mesh_and_report(tmp_path, scene):
    paths = scene.write(tmp_path / "in")
    out = tmp_path / "out"
    result = run_fit(paths, out)
    assert result.returncode == 0, result.stderr
    cams = read_cameras(out / "cameras.json")
    assert len(cams.cameras) == len(scene.cameras)
    rot, foc, err3d, _ = errors_against_truth(scene, cams.cameras, cams.points3d)
    assert np.median(rot) < 0.14         # measured 0.0909 degrees (0.5 px noise); 1.5x that
    # images are relative to cameras.json
    assert (out / cams.cameras[0].image).resolve() == (paths["points"].parent / "photo_0.png").resolve()
    generic, fitted = read_obj(paths["mesh"]), read_obj(out / "fitted.obj")
    assert fitted.vertices.shape == generic.vertices.shape
    np.testing.assert_array_equal(fitted.face_vertices, generic.face_vertices)
    assert len(cams.points3d) >= 20
    for name, p in cams.points3d.items():  # the landmark vertices sit on the fitted points
        np.testing.assert_allclose(fitted.vertices[scene.landmarks[name]], p, atol=1e-5)
    report = json.loads((out / "report.json").read_text())
    assert report["converged"] is True
    assert {"iterations", "seconds", "stages", "photos", "features"} <= set(report)
    assert [p["rms_px"] for p in report["photos"]] == pytest.approx(cams.rms_px, abs=1e-4)


def _bad(data_change, tmp_path, scene):
    paths = scene.write(tmp_path / "in")
    data = json.loads(paths["points"].read_text())
    data_change(data)
    paths["points"].write_text(json.dumps(data))
    out = tmp_path / "out"
    out.mkdir()
    (out / "cameras.json").write_text("old")
    result = run_fit(paths, out)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr
    assert (out / "cameras.json").read_text() == "old"   # nothing written on failure
    return lines[0]


def test_one_photo_is_exit_2(tmp_path, scene):
    def one(data):
        data["photos"] = data["photos"][:1]
        data.pop("initial")
    line = _bad(one, tmp_path, scene)
    assert "points.json" in line and "at least 2 photos" in line


def test_too_few_shared_features_is_exit_2(tmp_path, scene):
    def few(data):
        keep = sorted(data["photos"][0]["points"])[:3]
        for photo in data["photos"]:
            photo["points"] = {n: v for n, v in photo["points"].items() if n in keep}
        data.pop("initial")
    line = _bad(few, tmp_path, scene)
    assert "too few shared features" in line and "at least 6" in line


def test_unconverged_fit_is_exit_3_with_outputs(tmp_path, scene):
    paths = scene.write(tmp_path / "in")
    out = tmp_path / "out"
    result = run_fit(paths, out, "--no-refine", "--max-passes", "2")
    assert result.returncode == 3, result.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["converged"] is False
    assert (out / "cameras.json").exists() and (out / "fitted.obj").exists()


def _surface_uv(points, centre):
    """Where the photos' texture is read for a surface point: its direction from ``centre``,
    x and z (no seam, no pole; the test's own, not the bake's cylindrical map)."""
    d = points - centre
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    return np.stack([0.5 + 0.5 * d[..., 0], 0.5 + 0.5 * d[..., 2]], axis=-1)


def _srgb_decode(values):
    """IEC 61966-2-1 sRGB decoding of 8-bit values, written here (not core.colour)."""
    c = np.asarray(values, dtype=np.float64) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _texture_error(folder, scene, centre):
    """Median colour error (linear) of the baked texture against the colour the photos show,
    sampled at each textured triangle's centre (Pillow reads the PNGs)."""
    from PIL import Image

    from texture_scenes import band_texture

    texture = _srgb_decode(np.asarray(Image.open(folder / "texture.png").convert("RGB")))
    coverage = np.asarray(Image.open(folder / "coverage.png").convert("L"), dtype=np.float64) / 255.0
    mesh = read_obj(folder / "textured.obj")
    size = texture.shape[0]
    uv = mesh.uvs[mesh.face_uvs].reshape(-1, 3, 2).mean(axis=1)
    tris = mesh.face_vertices.reshape(-1, 3)
    inside = np.all((uv > 0) & (uv < 1), axis=1)
    col = np.clip((uv[:, 0] * size).astype(int), 0, size - 1)
    row = np.clip(((1 - uv[:, 1]) * size).astype(int), 0, size - 1)
    seen = inside & (coverage[row, col] > 0.5)
    truth = band_texture(_surface_uv(scene.true_vertices[tris].mean(axis=1), centre))
    error = np.abs(texture[row, col] - truth).mean(axis=1)
    return float(np.median(error[seen])), int(seen.sum())


def test_fit_bake_writes_the_texture_the_photos_show(tmp_path, scene):
    # The photos show the true head with a known, structured texture (rendered by the tests'
    # own renderer through the true cameras), so only right cameras and a right mesh bring the
    # colour back where it belongs; the texture is read with Pillow and decoded here.
    from PIL import Image

    from texture_scenes import band_texture, render

    paths = scene.write(tmp_path / "in")
    centre = scene.true_vertices.mean(axis=0)
    uv = _surface_uv(scene.true_vertices, centre)
    for k, cam in enumerate(scene.cameras):
        small = type(cam)(cam.R, cam.t, cam.focal_px / 8, cam.principal_point / 8, cam.width // 8, cam.height // 8)
        img, _ = render(scene.true_vertices, scene.triangles, uv, small, texture=band_texture, background=0.0)
        encoded = np.where(img <= 0.0031308, 12.92 * img, 1.055 * np.power(np.maximum(img, 0), 1 / 2.4) - 0.055)
        Image.fromarray(np.round(encoded * 255).astype(np.uint8)).resize((cam.width, cam.height), Image.BILINEAR) \
            .save(tmp_path / "in" / f"photo_{k}.png")
    out = tmp_path / "out"
    result = run_fit(paths, out, "--bake", "--size", "64")
    assert result.returncode == 0, result.stderr
    assert Image.open(out / "texture.png").size == (64, 64)
    report = json.loads((out / "report.json").read_text())
    assert report["bake"]["size"] == 64 and report["bake"]["photos"] == len(scene.cameras)
    # fit --bake says what the bake did, as bake does: the coverage (checked against the
    # coverage.png Pillow reads) and, the mesh having no UVs, where its cylindrical map went
    (line,) = [line for line in result.stderr.splitlines() if line.startswith("bake: cylindrical map: ")]
    share, island = line.split(": ")[2].split("% of ")
    coverage = np.asarray(Image.open(out / "coverage.png").convert("L"))
    assert abs(float(share) / 100 - (coverage > 0).sum() / int(island.split()[0])) < 0.01, line
    assert f"written with it as {out / 'textured.obj'}" in result.stderr
    error, n = _texture_error(out, scene, centre)
    # measured: median error 0.0179 (linear, per channel) over 290 seen triangles; 1.5x that
    assert n >= 200 and error < 0.027, (error, n)
    # the same photos baked through the wrong cameras (each photo given the next one's camera)
    cams = json.loads((out / "cameras.json").read_text())
    images = [photo["image"] for photo in cams["photos"]]
    for photo, image in zip(cams["photos"], images[1:] + images[:1]):
        photo["image"] = image
    (out / "wrong.json").write_text(json.dumps(cams))
    wrong = subprocess.run([sys.executable, "-m", "core", "bake", "--cameras", str(out / "wrong.json"),
                            "--mesh", str(out / "fitted.obj"), "--out", str(tmp_path / "wrong"), "--size", "64"],
                           cwd=REPO, capture_output=True, text=True)
    assert wrong.returncode == 0, wrong.stderr
    wrong_error, _ = _texture_error(tmp_path / "wrong", scene, centre)
    assert wrong_error > 0.1, wrong_error          # measured 0.148: the structure shows it


def test_fit_bake_without_the_photos_is_exit_2_and_writes_nothing(tmp_path, scene):
    paths = scene.write(tmp_path / "in")
    out = tmp_path / "out"
    result = run_fit(paths, out, "--bake", "--size", "32")
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and "not found" in result.stderr
    assert not (out / "cameras.json").exists() and not (out / "fitted.obj").exists()


def test_fit_bake_with_a_bad_size_is_exit_2_before_the_fit(tmp_path, scene):
    paths = scene.write(tmp_path / "in")
    out = tmp_path / "out"
    result = run_fit(paths, out, "--bake", "--size", "8")  # (the photos are missing too: checked later)
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and "--size must be between 16 and 16384" in result.stderr
    assert not out.exists()


def test_fit_bake_with_a_photo_of_another_size_is_exit_2_before_the_fit(tmp_path, scene):
    from PIL import Image

    paths = scene.write(tmp_path / "in")
    for k, cam in enumerate(scene.cameras):
        size = (cam.width, cam.height) if k else (cam.width // 2, cam.height // 2)
        Image.new("RGB", size, (200, 120, 90)).save(tmp_path / "in" / f"photo_{k}.png")
    out = tmp_path / "out"
    result = run_fit(paths, out, "--bake", "--size", "32")
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "points.json: photos[0]" in lines[0]
    assert f"is {scene.cameras[0].width // 2} x {scene.cameras[0].height // 2} pixels" in lines[0]
    assert not out.exists()


def test_fit_with_another_kernel_and_a_bad_one(tmp_path, scene):
    paths = scene.write(tmp_path / "in")
    out = tmp_path / "out"
    result = run_fit(paths, out, "--kernel", "thin_plate")
    assert result.returncode == 0, result.stderr
    fitted = read_obj(out / "fitted.obj")
    cams = read_cameras(out / "cameras.json")
    for name, p in cams.points3d.items():
        np.testing.assert_allclose(fitted.vertices[scene.landmarks[name]], p, atol=1e-5)
    bad = run_fit(paths, tmp_path / "out2", "--kernel", "no_such_kernel")
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out2").exists()
    bad = run_fit(paths, tmp_path / "out3", "--scale", "0")
    assert bad.returncode == 2 and bad.stderr.strip() == "error: --scale: the RBF scale must be a positive number, got 0"
    assert not (tmp_path / "out3").exists()


def test_landmarks_on_coincident_vertices_are_exit_2_before_the_fit(tmp_path, scene):
    paths = scene.write(tmp_path / "in")
    landmarks = json.loads(paths["landmarks"].read_text())
    first, second = sorted(landmarks)[:2]
    mesh = read_obj(paths["mesh"])
    mesh.vertices[landmarks[second]] = mesh.vertices[landmarks[first]]
    from core.obj import obj_text

    paths["mesh"].write_text(obj_text(mesh))
    out = tmp_path / "out"
    result = run_fit(paths, out)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr
    assert "landmarks.json" in lines[0] and "same position" in lines[0] and repr(first) in lines[0]
    assert not out.exists()


def test_an_orthographic_view_holds_its_focal_at_the_upper_bound_and_says_so(tmp_path, scene):
    """Photo 2's points replaced by an orthographic projection of the truth (a camera at
    infinity, the image scale kept): nothing measures its focal length. The fit converges
    (exit 0), holds that focal at the 1000 mm-equivalent end of its range, flags it in
    report.json (``photos[].focal_at_bound``) and names the photo on stderr; the other photos
    are measured and not flagged."""
    from core.fitting import REFINE_FOCAL_RANGE_MM
    from core.pose_init import FULL_FRAME_DIAGONAL_MM

    paths = scene.write(tmp_path / "in")
    data = json.loads(paths["points"].read_text())
    cam = scene.cameras[2]
    photo = data["photos"][2]
    centre = np.mean([scene.points3d[n] for n in photo["points"]], axis=0)
    scale = cam.focal_px / float(np.linalg.norm(cam.center - centre))
    for name in photo["points"]:
        X = cam.R @ (np.asarray(scene.points3d[name]) - centre)
        photo["points"][name] = [float(cam.width / 2 + scale * X[0]), float(cam.height / 2 + scale * X[1])]
    paths["points"].write_text(json.dumps(data))
    run = run_fit(paths, tmp_path / "out")
    assert run.returncode == 0, run.stderr
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert [p["focal_at_bound"] for p in report["photos"]] == [False, False, True, False]
    upper = REFINE_FOCAL_RANGE_MM[1] / FULL_FRAME_DIAGONAL_MM * np.hypot(cam.width, cam.height)
    assert report["photos"][2]["focal_px"] == pytest.approx(upper, rel=1e-4)
    named = [line for line in run.stderr.splitlines() if "focal length" in line]
    assert len(named) == 1 and photo["image"] in named[0] and "upper bound" in named[0]


def test_fit_checks_the_size_of_a_photo_that_is_there(tmp_path, scene):
    """points.json says photo 0 is twice as large as its file: the principal point and focal
    length would be fitted in the wrong pixel frame, and bake would then refuse cameras.json.
    Plain fit (no --bake) refuses it too; the other photos' files are missing, which plain fit
    allows (FORMATS.md lets them be absent), so the fit runs once photo 0 has its size."""
    from PIL import Image

    paths = scene.write(tmp_path / "in")
    cam = scene.cameras[0]
    Image.new("RGB", (cam.width // 2, cam.height // 2), (200, 120, 90)).save(tmp_path / "in" / "photo_0.png")
    out = tmp_path / "out"
    result = run_fit(paths, out)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "points.json: photos[0]" in lines[0]
    assert f"is {cam.width // 2} x {cam.height // 2} pixels but points.json says {cam.width} x {cam.height}" \
        in lines[0]
    assert not out.exists()
    Image.new("RGB", (cam.width, cam.height), (200, 120, 90)).save(tmp_path / "in" / "photo_0.png")
    result = run_fit(paths, out)
    assert result.returncode == 0, result.stderr


def test_a_refit_into_a_folder_says_which_outputs_are_from_an_earlier_run(tmp_path, scene):
    # refine and bake write into the fit's folder; a new fit there rewrites cameras.json and
    # fitted.obj only, and a new view would render the old refined.obj (FORMATS.md): say so.
    paths = scene.write(tmp_path / "in")
    out = tmp_path / "out"
    assert run_fit(paths, out).returncode == 0
    assert "earlier run" not in run_fit(paths, out).stderr  # a refit of a plain fit: nothing to say
    for name in ("refined.obj", "texture.png", "texture_photo_0.png"):
        (out / name).write_text("from before")
    result = run_fit(paths, out)
    assert result.returncode == 0, result.stderr
    warning = [line for line in result.stderr.splitlines() if "earlier run" in line]
    assert len(warning) == 1 and warning[0].startswith("warning: ")
    for name in ("refined.obj", "texture.png", "texture_photo_0.png"):
        assert name in warning[0]
    assert (out / "refined.obj").read_text() == "from before"  # told, not deleted


def test_too_few_shared_features_names_the_initial_features_that_have_no_point(tmp_path, scene):
    # An ``initial`` list with a misspelt name and names nobody placed: the error says which.
    def misspelt(data):
        names = sorted(data["photos"][0]["points"])
        data["initial"] = names[:2] + ["nose_tipp", "not_placed_anywhere"]
    line = _bad(misspelt, tmp_path, scene)
    assert "too few shared features" in line
    assert "nose_tipp" in line and "not_placed_anywhere" in line
