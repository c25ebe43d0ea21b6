"""``python -m core fit`` without ``--mesh``/``--landmarks``: the bundled default head and its
bindings; ``fitted.obj`` keeps the default head's UVs so that ``bake`` takes it as it is.

The photos are synthetic (``synthetic.default_head_scene``: the default head made a smoothly
different person, photographed by known cameras, points = projections of the true landmark
positions): the fit's cameras are checked against those true cameras.
"""
import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from core.formats import read_cameras
from core.generic_head import GENERIC_HEAD_OBJ, load_generic_head
from core.obj import read_obj

from synthetic import default_head_scene, errors_against_truth

REPO = pathlib.Path(__file__).resolve().parents[2]


def run_core(*args, cwd=REPO):
    return subprocess.run([sys.executable, "-m", "core", *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=300)


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    scene = default_head_scene(2, n_photos=3, noise_px=0.5)
    folder = tmp_path_factory.mktemp("default_head")
    data = scene.points_json()
    for k, entry in enumerate(data["photos"]):            # smooth photos: colour = position in the image
        from PIL import Image

        w, h = entry["width"] // 8, entry["height"] // 8
        x, y = np.meshgrid(np.linspace(0, 255, w), np.linspace(0, 255, h))
        rgb = np.dstack([x, y, np.full_like(x, 80.0 * k)]).astype(np.uint8)
        Image.fromarray(rgb).resize((entry["width"], entry["height"])).save(folder / entry["image"])
    (folder / "points.json").write_text(json.dumps(data))
    out = folder / "fit"
    result = run_core("fit", "--points", folder / "points.json", "--out", out)
    return scene, folder, out, result


def test_fit_uses_the_default_head(fitted):
    scene, folder, out, result = fitted
    assert result.returncode == 0, result.stderr
    cams = read_cameras(out / "cameras.json")
    rot, foc, err3d, _ = errors_against_truth(scene, cams.cameras, cams.points3d)
    # measured (seed 2, 3 photos, 0.5 px noise): rotations 0.29-0.34 degrees, focal lengths 0.2-5.3 % off
    assert rot.max() < 0.5 and foc.max() < 0.08
    head, landmarks = load_generic_head()
    mesh = read_obj(out / "fitted.obj")
    assert mesh.n_vertices == head.n_vertices
    np.testing.assert_array_equal(mesh.face_vertices, head.face_vertices)
    np.testing.assert_array_equal(mesh.uvs, head.uvs)                    # the default head's own UVs
    np.testing.assert_array_equal(mesh.face_uvs, head.face_uvs)
    for name, p in cams.points3d.items():                               # bound by the default landmarks
        np.testing.assert_allclose(mesh.vertices[landmarks[name]], p, atol=1e-4)


def test_bake_takes_the_fitted_head_directly(fitted):
    scene, folder, out, result = fitted
    assert result.returncode == 0, result.stderr
    baked = run_core("bake", "--cameras", out / "cameras.json", "--mesh", out / "fitted.obj", "--out", out,
                     "--size", 256)
    assert baked.returncode == 0, baked.stderr
    assert (out / "texture.png").is_file() and (out / "coverage.png").is_file()
    assert not (out / "textured.obj").exists()          # no cylindrical fallback: the UVs were used


def test_mesh_without_landmarks_is_an_argument_error(tmp_path):
    result = run_core("fit", "--points", tmp_path / "p.json", "--mesh", GENERIC_HEAD_OBJ, "--out", tmp_path / "o")
    assert result.returncode == 2
    assert "give both --mesh and --landmarks" in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_expression_takes_the_default_heads_landmarks_when_none_are_given(fitted, tmp_path):
    # fit, refine and align fill --landmarks in for the default head; expression does too, so a
    # default-head user never needs to find core/data/generic_head_landmarks.json.
    from core.generic_head import GENERIC_HEAD_LANDMARKS

    scene, folder, out, result = fitted
    assert result.returncode == 0, result.stderr
    session = folder / "points.json"  # the neutral's own photos as the session: no expression
    common = ("expression", "--neutral", out / "cameras.json", "--mesh", out / "fitted.obj", "--points", session)
    implicit = run_core(*common, "--out", tmp_path / "implicit")
    assert implicit.returncode == 0, implicit.stderr
    explicit = run_core(*common, "--landmarks", GENERIC_HEAD_LANDMARKS, "--out", tmp_path / "explicit")
    assert explicit.returncode == 0, explicit.stderr
    np.testing.assert_allclose(read_obj(tmp_path / "implicit" / "expression.obj").vertices,
                               read_obj(tmp_path / "explicit" / "expression.obj").vertices, rtol=0, atol=1e-9)


def test_expression_without_landmarks_on_another_mesh_is_exit_2_naming_it(fitted, tmp_path):
    scene, folder, out, result = fitted
    assert result.returncode == 0, result.stderr
    alone = tmp_path / "alone"
    alone.mkdir()
    (alone / "cameras.json").write_text((out / "cameras.json").read_text())
    other = tmp_path / "other.obj"
    other.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\n")
    run = run_core("expression", "--neutral", alone / "cameras.json", "--mesh", other, "--points",
                   folder / "points.json", "--out", tmp_path / "o")
    assert run.returncode == 2 and len(run.stderr.strip().splitlines()) == 1, run.stderr
    assert "other.obj" in run.stderr and "give --landmarks" in run.stderr
    assert not (tmp_path / "o").exists()


def test_fit_bake_names_a_bad_photo_by_its_own_path(fitted, tmp_path):
    # fit bakes through DIR/cameras.json, whose photo paths run DIR/../photo.png: the error names
    # the photo where it is, not through a folder that was never made.
    import shutil

    scene, folder, out, result = fitted
    work = tmp_path / "work"
    shutil.copytree(folder, work, ignore=shutil.ignore_patterns("fit"))
    data = json.loads((work / "points.json").read_text())
    bad = work / data["photos"][1]["image"]
    bad.write_bytes(bad.read_bytes()[:200])   # truncated
    run = run_core("fit", "--points", work / "points.json", "--out", work / "head", "--bake", "--size", 64)
    assert run.returncode == 2 and len(run.stderr.strip().splitlines()) == 1, run.stderr
    assert str(bad) in run.stderr and "/../" not in run.stderr, run.stderr
