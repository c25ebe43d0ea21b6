"""``python -m core expression``: files in, expression.obj / cameras.json / report.json out, and
``python -m core bake`` on them gives the expression's texture in the neutral's UV layout; bad input
-> exit 2, one line naming the file, nothing written."""
import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from core.formats import read_cameras
from core.imageio import encode_png, read_photo
from core.obj import read_obj

import expression_scenes as es
from texture_scenes import band_texture, psnr, render, texel_uvs

REPO = pathlib.Path(__file__).resolve().parents[2]
PHOTO_SIZE = (240, 320)


def _core(*args):
    return subprocess.run([sys.executable, "-m", "core", *map(str, args)], cwd=REPO, capture_output=True,
                          text=True, timeout=300)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """The neutral fit's folder and a smile session with rendered photos (the band texture on the
    true, moved expression)."""
    scene, fit, fitted = es.tiny_neutral()
    root = tmp_path_factory.mktemp("expression")
    neutral = es.write_neutral(root / "neutral", scene, fit, fitted, uvs=True)
    sess = es.session(scene, es.smile(scene.true_vertices), seed=21, angle_deg=5.0, shift=1.2, noise_px=0.1,
                      n_photos=7, max_yaw=75.0, photo_size=PHOTO_SIZE)
    posed = sess.true_expression @ sess.head_R.T + sess.head_t
    per_vertex_uv = es.tiny_uvs(scene)[0]
    data = sess.points_json()
    for cam, photo in zip(sess.cameras, data["photos"]):
        image, _ = render(posed, scene.triangles, per_vertex_uv, cam, band_texture)
        (root / photo["image"]).write_bytes(encode_png(image, srgb=True))
    (root / "smile.json").write_text(json.dumps(data))
    rig = es.session(scene, es.brow_raise(scene.true_vertices), seed=22, angle_deg=5.0, shift=1.2,
                     noise_px=0.5, same_cameras=True)
    (root / "brow_rig.json").write_text(json.dumps(rig.points_json()))
    return {"root": root, "points": root / "smile.json", "rig": root / "brow_rig.json", "sess": sess,
            "rig_sess": rig, **neutral}


def _expression(files, out, *extra, points=None, mesh=None):
    return _core("expression", "--neutral", files["cameras"], "--mesh", mesh or files["mesh"], "--landmarks",
                 files["landmarks"], "--points", points or files["points"], "--out", out, *extra)


def test_round_trip_and_bake_in_the_neutral_uv_layout(files, tmp_path):
    out = tmp_path / "smile"
    run = _expression(files, out, "--name", "smile")
    assert run.returncode == 0, run.stderr
    assert run.stderr.count("\n") == 1 and "expression smile:" in run.stderr
    neutral, expression = read_obj(files["mesh"]), read_obj(out / "expression.obj")
    assert expression.n_vertices == neutral.n_vertices
    np.testing.assert_array_equal(expression.face_offsets, neutral.face_offsets)
    np.testing.assert_array_equal(expression.face_vertices, neutral.face_vertices)
    np.testing.assert_array_equal(expression.face_uvs, neutral.face_uvs)
    np.testing.assert_allclose(expression.uvs, neutral.uvs, atol=1e-6)
    assert np.abs(expression.vertices - neutral.vertices).max() > 0.3     # the smile, 5 mm
    report = json.loads((out / "report.json").read_text())
    assert report["name"] == "smile" and report["converged"] is True
    assert {"rigid_features", "head_motion", "stages", "photos", "features"} <= set(report)
    assert set(report["head_motion"]) >= {"R", "t", "angle_deg"}
    cams = read_cameras(out / "cameras.json")
    assert len(cams.cameras) == 7 and set(cams.points3d) == set(report["features"])
    assert (out / cams.cameras[0].image).resolve() == (files["root"] / "expr_0.png").resolve()

    bake = _core("bake", "--cameras", out / "cameras.json", "--mesh", out / "expression.obj", "--out",
                 tmp_path / "tex", "--size", 64)
    assert bake.returncode == 0, bake.stderr
    from core.colour import linear_to_srgb

    texture = read_photo(tmp_path / "tex" / "texture.png")
    seen = linear_to_srgb(read_photo(tmp_path / "tex" / "coverage.png")[..., 0]) > 0.5
    assert seen.mean() > 0.4
    # the band texture's own UV layout: the photos were rendered with it on the true expression
    assert psnr(texture, band_texture(texel_uvs(64)), seen) > 37.0     # 39.7 measured; the neutral mesh: 35.8


def test_same_cameras_and_rigid_override_at_the_command_line(files, tmp_path):
    run = _expression(files, tmp_path / "rig", "--same-cameras", points=files["rig"])
    assert run.returncode == 0, run.stderr
    report = json.loads((tmp_path / "rig" / "report.json").read_text())
    assert report["same_cameras"] is True and report["head_motion"]["angle_deg"] == pytest.approx(5.0, abs=0.02)
    assert report["name"] == "brow_rig"       # the points file's name by default
    chosen = sorted(report["rigid_features"])[:8]
    run = _expression(files, tmp_path / "given", "--same-cameras", "--rigid", ",".join(chosen), points=files["rig"])
    assert run.returncode == 0, run.stderr
    given = json.loads((tmp_path / "given" / "report.json").read_text())
    assert given["rigid_features"] == chosen and given["alignment"]["chosen_by"] == "user"


def _refused(run, out, name):
    assert run.returncode == 2
    assert run.stderr.count("\n") == 1 and run.stderr.startswith(f"error: {name}: "), run.stderr
    assert "Traceback" not in run.stderr
    assert sorted(p.name for p in out.iterdir()) == ["cameras.json"]
    assert (out / "cameras.json").read_text() == "old"


@pytest.fixture
def old_out(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "cameras.json").write_text("old")
    return out


def test_another_vertex_count_than_the_neutral_is_exit_2_naming_the_mesh(files, tmp_path, old_out):
    from core.obj import ObjMesh, obj_text

    mesh = read_obj(files["mesh"])
    other = tmp_path / "other.obj"       # one vertex more: another mesh
    other.write_text(obj_text(ObjMesh(np.vstack([mesh.vertices, [[0.0, 0.0, 0.0]]]), mesh.face_offsets,
                                      mesh.face_vertices, mesh.uvs, mesh.face_uvs)))
    run = _expression(files, old_out, mesh=other)
    _refused(run, old_out, other)
    assert "vertices" in run.stderr and "fitted.obj" in run.stderr


def test_another_uv_layout_is_exit_2_naming_the_mesh(files, tmp_path, old_out):
    from core.obj import ObjMesh, obj_text

    mesh = read_obj(files["mesh"])
    other = tmp_path / "other_uvs.obj"
    other.write_text(obj_text(ObjMesh(mesh.vertices, mesh.face_offsets, mesh.face_vertices, mesh.uvs[:, ::-1],
                                      mesh.face_uvs)))
    run = _expression(files, old_out, mesh=other)
    _refused(run, old_out, other)
    assert "UV layout" in run.stderr


def test_the_generic_instead_of_the_fitted_neutral_is_exit_2(files, tmp_path, old_out):
    # the same topology, but not the neutral fit's mesh (no fitted.obj beside cameras.json to compare)
    scene = es.tiny_neutral()[0]
    alone = tmp_path / "alone"
    alone.mkdir()
    (alone / "cameras.json").write_text(files["cameras"].read_text())
    paths = scene.write(tmp_path / "generic")
    run = _core("expression", "--neutral", alone / "cameras.json", "--mesh", paths["mesh"], "--landmarks",
                files["landmarks"], "--points", files["points"], "--out", old_out)
    _refused(run, old_out, paths["mesh"])
    assert "not the neutral fit's mesh" in run.stderr


def test_too_few_stable_features_is_exit_2_naming_the_session(files, tmp_path, old_out):
    keep = sorted(json.loads(files["cameras"].read_text())["points3d"])[:5]
    rig = json.loads(files["rig"].read_text())
    for photo in rig["photos"]:
        photo["points"] = {n: v for n, v in photo["points"].items() if n in keep}
    few_rig = tmp_path / "few_rig.json"
    few_rig.write_text(json.dumps(rig))
    run = _expression(files, old_out, "--same-cameras", points=few_rig)
    _refused(run, old_out, few_rig)
    assert "at least 6" in run.stderr and all(n in run.stderr for n in keep)


def test_unknown_rigid_feature_is_exit_2(files, old_out):
    run = _expression(files, old_out, "--rigid", "f50,f51,nose_tip")
    _refused(run, old_out, files["points"])
    assert "'nose_tip'" in run.stderr
