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
#: measured 39.7 and 42.6 dB; the neutral mesh instead of the rig's expression gives 34.4
PSNR_SMILE, PSNR_RIG = 37.0, 39.5


def _core(*args):
    return subprocess.run([sys.executable, "-m", "core", *map(str, args)], cwd=REPO, capture_output=True,
                          text=True, timeout=300)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """The neutral fit's folder and a smile session with rendered photos (the band texture on the
    true, moved expression)."""
    scene, fit, fitted = es.tiny_neutral(noise_px=0.1, photo_size=PHOTO_SIZE)
    root = tmp_path_factory.mktemp("expression")
    neutral = es.write_neutral(root / "neutral", scene, fit, fitted, uvs=True)
    sess = es.session(scene, es.smile(scene.true_vertices), seed=21, angle_deg=5.0, shift=1.2, noise_px=0.1,
                      n_photos=7, max_yaw=75.0, photo_size=PHOTO_SIZE)
    rig = es.session(scene, es.brow_raise(scene.true_vertices), seed=22, angle_deg=5.0, shift=1.2,
                     noise_px=0.1, same_cameras=True)
    per_vertex_uv = es.tiny_uvs(scene)[0]
    for name, sess_ in (("smile.json", sess), ("brow_rig.json", rig)):
        posed = sess_.true_expression @ sess_.head_R.T + sess_.head_t
        data = sess_.points_json()
        folder = root / name[:-5]
        folder.mkdir()
        for cam, photo in zip(sess_.cameras, data["photos"]):
            image, _ = render(posed, scene.triangles, per_vertex_uv, cam, band_texture)
            (folder / photo["image"]).write_bytes(encode_png(image, srgb=True))
        (folder / name).write_text(json.dumps(data))
    return {"root": root, "points": root / "smile" / "smile.json", "rig": root / "brow_rig" / "brow_rig.json", "sess": sess,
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
    assert (out / cams.cameras[0].image).resolve() == (files["root"] / "smile" / "expr_0.png").resolve()

    texture_psnr, coverage = _bake_psnr(out, tmp_path / "tex")
    assert coverage > 0.4
    assert texture_psnr > PSNR_SMILE


def _bake_psnr(out, tex):
    """``python -m core bake`` on an expression's outputs -> (PSNR against the band texture in its own
    UV layout over the texels a photo sees, the fraction seen): the photos were rendered with it on
    the true expression, moved."""
    from core.colour import linear_to_srgb

    bake = _core("bake", "--cameras", out / "cameras.json", "--mesh", out / "expression.obj", "--out", tex,
                 "--size", 64)
    assert bake.returncode == 0, bake.stderr
    texture = read_photo(tex / "texture.png")
    seen = linear_to_srgb(read_photo(tex / "coverage.png")[..., 0]) > 0.5
    return psnr(texture, band_texture(texel_uvs(64)), seen), float(seen.mean())


def test_same_cameras_and_rigid_override_at_the_command_line(files, tmp_path):
    run = _expression(files, tmp_path / "rig", "--same-cameras", points=files["rig"])
    assert run.returncode == 0, run.stderr
    report = json.loads((tmp_path / "rig" / "report.json").read_text())
    assert report["same_cameras"] is True and report["head_motion"]["angle_deg"] == pytest.approx(5.0, abs=0.02)
    assert report["name"] == "brow_rig"       # the points file's name by default
    texture_psnr, coverage = _bake_psnr(tmp_path / "rig", tmp_path / "rig_tex")
    assert coverage > 0.3 and texture_psnr > PSNR_RIG
    chosen = sorted(report["rigid_features"])[:8]
    run = _expression(files, tmp_path / "given", "--same-cameras", "--rigid", ",".join(chosen), points=files["rig"])
    assert run.returncode == 0, run.stderr
    given = json.loads((tmp_path / "given" / "report.json").read_text())
    assert given["rigid_features"] == chosen and given["alignment"]["chosen_by"] == "user"


def test_a_fit_that_did_not_converge_is_exit_3_with_its_outputs(files, tmp_path):
    out = tmp_path / "unconverged"
    run = _expression(files, out, "--no-refine", "--max-passes", "2")
    assert run.returncode == 3, run.stderr
    assert "NOT converged" in run.stderr
    assert json.loads((out / "report.json").read_text())["converged"] is False
    assert read_obj(out / "expression.obj").n_vertices == read_obj(files["mesh"]).n_vertices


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


def test_points_on_features_the_landmarks_do_not_know_are_exit_2_saying_so(files, tmp_path, old_out):
    # (the session's fit used to say only "too few shared features ... found 0")
    smile = json.loads(files["points"].read_text())
    for photo in smile["photos"]:
        photo["points"] = {f"Other.{n}": v for n, v in photo["points"].items()}
    other = tmp_path / "other.json"
    other.write_text(json.dumps(smile))
    run = _expression(files, old_out, points=other)
    _refused(run, old_out, other)
    assert "only 0 of the session's" in run.stderr and "have a landmark on the neutral mesh" in run.stderr
    assert "another mesh's points" in run.stderr and "Other." in run.stderr
