"""``python -m core morph`` against the blend formula of Pighin et al. 1998 (section 6), computed
here independently: per vertex and per texel with plain loops, the sRGB curve written out."""
import json
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

REPO = pathlib.Path(__file__).resolve().parents[2]
N_GRID = 6
SIZE = 16


def run_core(*args):
    return subprocess.run([sys.executable, "-m", "core", *map(str, args)], cwd=REPO, capture_output=True,
                          text=True, timeout=120)


def decode(c):
    """sRGB 8-bit -> linear, IEC 61966-2-1, written out here (not core.colour)."""
    c = c / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def encode(x):
    x = min(max(x, 0.0), 1.0)
    return 12.92 * x if x <= 0.0031308 else 1.055 * x ** (1 / 2.4) - 0.055


def grid(n=N_GRID, uv_shift=0.0):
    """An n x n quad grid, UVs spanning [0.05, 0.95]^2; returns (vertices, OBJ text builder)."""
    u, v = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    xyz = np.column_stack([u.ravel() * 10, v.ravel() * 10, np.sin(3 * u.ravel()) * 2])
    uv = np.column_stack([0.05 + 0.9 * u.ravel() + uv_shift, 0.05 + 0.9 * v.ravel()])
    faces = []
    for i in range(n - 1):
        for j in range(n - 1):
            a = i * n + j
            faces.append([a, a + 1, a + n + 1, a + n])
    return xyz, uv, faces


def obj(vertices, uv, faces):
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(vertices).tolist()]
    lines += [f"vt {a!r} {b!r}" for a, b in np.asarray(uv).tolist()]
    lines += ["f " + " ".join(f"{k + 1}/{k + 1}" for k in face) for face in faces]
    return "\n".join(lines) + "\n"


@pytest.fixture
def scene(tmp_path):
    """A neutral grid and two expressions (displacements of a third of the grid each: most of a head
    stays put in an expression), 16x16 textures."""
    xyz, uv, faces = grid()
    rng = np.random.default_rng(3)
    (tmp_path / "neutral.obj").write_text(obj(xyz, uv, faces))
    smile = xyz + np.column_stack([np.zeros(len(xyz)), np.zeros(len(xyz)), np.where(xyz[:, 0] > 7, np.exp(-((xyz[:, 0] - 9) ** 2) / 8), 0.0)])
    jaw = xyz + np.column_stack([np.zeros(len(xyz)), -0.8 * (xyz[:, 1] < 4), np.zeros(len(xyz))])
    (tmp_path / "smile").mkdir()
    (tmp_path / "jaw").mkdir()
    (tmp_path / "smile" / "smile.obj").write_text(obj(smile, uv, faces))
    (tmp_path / "jaw" / "jaw.obj").write_text(obj(jaw, uv, faces))
    textures = {name: rng.integers(0, 256, size=(SIZE, SIZE, 3), dtype=np.uint8) for name in ("neutral", "smile", "jaw")}
    Image.fromarray(textures["neutral"]).save(tmp_path / "neutral.png")
    Image.fromarray(textures["smile"]).save(tmp_path / "smile" / "texture.png")
    Image.fromarray(textures["jaw"]).save(tmp_path / "jaw" / "texture.png")
    # The smile's bake saw the left half fully, a band partly, and not the right quarter.
    coverage = np.zeros((SIZE, SIZE), dtype=np.uint8)
    coverage[:, :8] = 255
    coverage[:, 8:12] = 128
    Image.fromarray(coverage).save(tmp_path / "smile" / "coverage.png")
    return {"dir": tmp_path, "N": xyz, "smile": smile, "jaw": jaw, "uv": uv, "faces": faces,
            "textures": textures, "coverage": coverage / 255.0}


def read_png(path):
    return np.asarray(Image.open(path).convert("RGB"), dtype=np.float64)


def read_vertices(path):
    return np.array([[float(t) for t in line.split()[1:4]] for line in pathlib.Path(path).read_text().splitlines()
                     if line.startswith("v ")])


def expected_texel(scene, r, c, weights, regions=None):
    """N + sum_i w_i r_i c_i (E_i - N) at texel (r, c), in linear light, one channel at a time."""
    n = decode(scene["textures"]["neutral"][r, c].astype(np.float64))
    covers = {"smile": scene["coverage"][r, c], "jaw": 1.0}
    out = n.copy()
    for name, w in weights.items():
        e = decode(scene["textures"][name][r, c].astype(np.float64))
        share = w * covers[name] * (1.0 if regions is None or name not in regions else regions[name][r, c])
        out = out + share * (e - n)
    return np.array([encode(x) * 255.0 for x in out])


def test_blend_matches_the_formula_in_geometry_and_texture(scene):
    d = scene["dir"]
    result = run_core("morph", "--neutral", d / "neutral.obj", "--texture", d / "neutral.png",
                      "--expression", f"{d / 'smile' / 'smile.obj'}:{d / 'smile' / 'texture.png'}=0.6",
                      "--expression", f"{d / 'jaw' / 'jaw.obj'}:{d / 'jaw' / 'texture.png'}=0.3",
                      "--out", d / "out")
    assert result.returncode == 0, result.stderr
    got = read_vertices(d / "out" / "morph.obj")
    for v in range(len(scene["N"])):          # per vertex, as the paper writes it
        want = scene["N"][v] + 0.6 * (scene["smile"][v] - scene["N"][v]) + 0.3 * (scene["jaw"][v] - scene["N"][v])
        np.testing.assert_allclose(got[v], want, atol=1e-12)
    texture = read_png(d / "out" / "texture.png")
    worst = 0.0
    for r in range(SIZE):
        for c in range(SIZE):
            worst = max(worst, float(np.abs(texture[r, c] - expected_texel(scene, r, c, {"smile": 0.6, "jaw": 0.3})).max()))
    assert worst <= 0.75           # 8-bit rounding of the written texture: at most half a level, plus float32
    report = json.loads((d / "out" / "report.json").read_text())
    assert report["weights"] == [0.6, 0.3]
    assert report["extrapolation"]["extrapolates"] is False
    assert report["expressions"][0]["coverage"].endswith("coverage.png")
    assert report["expressions"][1]["coverage"] is None


def test_coverage_zero_keeps_the_neutral_colour(scene):
    d = scene["dir"]
    result = run_core("morph", "--neutral", d / "neutral.obj", "--texture", d / "neutral.png",
                      "--expression", f"{d / 'smile' / 'smile.obj'}:{d / 'smile' / 'texture.png'}=1",
                      "--out", d / "out")
    assert result.returncode == 0, result.stderr
    texture = read_png(d / "out" / "texture.png")
    np.testing.assert_allclose(texture[:, 12:], scene["textures"]["neutral"][:, 12:], atol=0.75)  # unseen
    np.testing.assert_allclose(texture[:, :8], scene["textures"]["smile"][:, :8], atol=0.75)       # fully seen


def test_extrapolation_is_allowed_and_reported(scene):
    d = scene["dir"]
    result = run_core("morph", "--neutral", d / "neutral.obj", "--texture", d / "neutral.png",
                      "--expression", f"{d / 'smile' / 'smile.obj'}:{d / 'smile' / 'texture.png'}=1.5",
                      "--expression", f"{d / 'jaw' / 'jaw.obj'}:{d / 'jaw' / 'texture.png'}=-0.25",
                      "--out", d / "out")
    assert result.returncode == 0, result.stderr
    assert "extrapolat" in result.stderr
    report = json.loads((d / "out" / "report.json").read_text())
    extra = report["extrapolation"]
    assert extra["extrapolates"] is True and extra["sum_above_1"] is True
    assert extra["outside_0_1"] == ["smile", "jaw"]
    assert extra["sum"] == pytest.approx(1.25)
    got = read_vertices(d / "out" / "morph.obj")
    want = scene["N"] + 1.5 * (scene["smile"] - scene["N"]) - 0.25 * (scene["jaw"] - scene["N"])
    np.testing.assert_allclose(got, want, atol=1e-12)
    texture = read_png(d / "out" / "texture.png")
    for r, c in [(0, 0), (5, 9), (15, 15)]:
        np.testing.assert_allclose(texture[r, c], expected_texel(scene, r, c, {"smile": 1.5, "jaw": -0.25}), atol=0.75)


def _barycentric_weight(scene, vertex_weights, u, v):
    """The region weight at UV (u, v): find the triangle (fan of each quad) by brute force and
    interpolate its corners' weights with barycentric coordinates from a 2x2 solve."""
    uv = scene["uv"]
    for face in scene["faces"]:
        for tri in ([face[0], face[1], face[2]], [face[0], face[2], face[3]]):
            a, b, c = uv[tri]
            m = np.column_stack([b - a, c - a])
            l1, l2 = np.linalg.solve(m, np.array([u, v]) - a)
            l0 = 1 - l1 - l2
            if min(l0, l1, l2) >= -1e-9:
                return l0 * vertex_weights[tri[0]] + l1 * vertex_weights[tri[1]] + l2 * vertex_weights[tri[2]]
    return None


@pytest.mark.parametrize("kind", ["json", "npy"])
def test_a_region_confines_the_expression_in_geometry_and_texture(scene, kind):
    d = scene["dir"]
    # A soft falloff: full weight on the left columns, none on the right, linear between.
    region = np.clip((6.0 - scene["N"][:, 0]) / 4.0, 0.0, 1.0)
    path = d / f"left.{kind}"
    if kind == "json":
        path.write_text(json.dumps(region.tolist()))
    else:
        np.save(path, region)
    result = run_core("morph", "--neutral", d / "neutral.obj", "--texture", d / "neutral.png",
                      "--expression", f"{d / 'jaw' / 'jaw.obj'}:{d / 'jaw' / 'texture.png'}:{path}=0.8",
                      "--out", d / "out")
    assert result.returncode == 0, result.stderr
    got = read_vertices(d / "out" / "morph.obj")
    for v in range(len(scene["N"])):
        want = scene["N"][v] + 0.8 * region[v] * (scene["jaw"][v] - scene["N"][v])
        np.testing.assert_allclose(got[v], want, atol=1e-12)
    texture = read_png(d / "out" / "texture.png")
    checked = 0
    for r in range(SIZE):
        for c in range(SIZE):
            weight = _barycentric_weight(scene, region, (c + 0.5) / SIZE, 1 - (r + 0.5) / SIZE)
            if weight is None:
                continue            # outside the UV island: any value that avoids a step
            want = expected_texel(scene, r, c, {"jaw": 0.8}, regions={"jaw": np.full((SIZE, SIZE), weight)})
            np.testing.assert_allclose(texture[r, c], want, atol=0.75, err_msg=f"texel {r, c}")
            checked += 1
    assert checked > 100


def test_an_expression_without_texture_uses_the_neutrals_with_a_warning(scene):
    d = scene["dir"]
    result = run_core("morph", "--neutral", d / "neutral.obj", "--texture", d / "neutral.png",
                      "--expression", f"{d / 'jaw' / 'jaw.obj'}=1",
                      "--expression", f"{d / 'smile' / 'smile.obj'}::=1",
                      "--out", d / "out")
    assert result.returncode == 0, result.stderr
    assert "jaw.obj: no texture given" in result.stderr and "smile.obj: no texture given" in result.stderr
    np.testing.assert_allclose(read_png(d / "out" / "texture.png"), scene["textures"]["neutral"], atol=0.75)
    report = json.loads((d / "out" / "report.json").read_text())
    assert len(report["warnings"]) == 2 and report["expressions"][0]["texture"] is None


def test_a_texture_file_that_is_not_there_is_refused_not_replaced_by_the_neutrals(scene):
    # (a typo used to give the neutral's colour with exit 0 and a warning)
    d = scene["dir"]
    stderr = _refused(scene, f"{d / 'smile' / 'smile.obj'}:{d / 'missing.png'}=1")
    assert "missing.png: texture file not found" in stderr
    assert not (d / "out" / "morph.obj").exists()


def test_the_extrapolation_note_tells_expressions_of_one_file_name_apart(scene, tmp_path):
    d, e = scene["dir"], tmp_path / "captures"
    for name in ("smile", "jaw"):
        (e / name).mkdir(parents=True)
        shutil.copy(d / name / f"{name}.obj", e / name / "expression.obj")
    result = run_core("morph", "--neutral", d / "neutral.obj", "--texture", d / "neutral.png",
                      "--expression", f"{e / 'smile' / 'expression.obj'}=1.5",
                      "--expression", f"{e / 'jaw' / 'expression.obj'}=-0.25", "--out", e / "out")
    assert result.returncode == 0, result.stderr
    assert "outside [0, 1]: smile/expression, jaw/expression" in result.stderr


def _refused(scene, expression, *extra):
    d = scene["dir"]
    result = run_core("morph", "--neutral", d / "neutral.obj", "--texture", d / "neutral.png",
                      "--expression", expression, *extra, "--out", d / "out")
    assert result.returncode == 2, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert "Traceback" not in result.stderr
    assert not (d / "out").exists()
    return result.stderr


def test_bad_expressions_are_refused_naming_the_file(scene):
    d = scene["dir"]
    xyz, uv, faces = grid(n=N_GRID + 1)
    (d / "bigger.obj").write_text(obj(xyz, uv, faces))
    assert "bigger.obj: another head: 49 vertices" in _refused(scene, f"{d / 'bigger.obj'}=0.5")

    xyz, uv, faces = grid(uv_shift=0.01)
    (d / "uvs.obj").write_text(obj(scene["smile"], uv, faces))
    assert "uvs.obj: another UV layout" in _refused(scene, f"{d / 'uvs.obj'}=0.5")

    _, uv, faces = grid()
    flipped = [face[::-1] for face in faces]
    (d / "faces.obj").write_text(obj(scene["smile"], uv, flipped))
    assert "faces.obj: another head: its faces differ" in _refused(scene, f"{d / 'faces.obj'}=0.5")

    # Same topology and UVs, but every vertex elsewhere: another person's head, not an expression.
    other = scene["N"] * 1.1 + 0.3
    (d / "other.obj").write_text(obj(other, uv, faces))
    refused = _refused(scene, f"{d / 'other.obj'}=0.5")
    assert "other.obj: another head: its median vertex" in refused and refused.strip().endswith("--any-head blends it all the same")
    result = run_core("morph", "--neutral", d / "neutral.obj", "--texture", d / "neutral.png",
                      "--expression", f"{d / 'other.obj'}=0.5", "--any-head", "--out", d / "any")
    assert result.returncode == 0, result.stderr

    small = np.zeros((8, 8, 3), dtype=np.uint8)
    Image.fromarray(small).save(d / "small.png")
    assert "small.png: texture is 8x8, the neutral's is 16x16" in _refused(
        scene, f"{d / 'smile' / 'smile.obj'}:{d / 'small.png'}=0.5")


def test_bad_weights_and_regions_are_refused(scene):
    d = scene["dir"]
    result = run_core("morph", "--neutral", d / "neutral.obj", "--texture", d / "nope.png",
                      "--expression", f"{d / 'jaw' / 'jaw.obj'}=1", "--out", d / "out")
    assert result.returncode == 2 and "nope.png: the neutral's texture file not found" in result.stderr
    smile = d / "smile" / "smile.obj"
    assert "is not a number" in _refused(scene, f"{smile}=lots")
    assert "MESH[:TEXTURE][:REGION]=WEIGHT" in _refused(scene, str(smile))
    (d / "short.json").write_text(json.dumps([1.0, 0.5]))
    assert f"short.json: expected {N_GRID * N_GRID} weights" in _refused(scene, f"{smile}::{d / 'short.json'}=0.5")
    (d / "words.json").write_text(json.dumps(["a"] * (N_GRID * N_GRID)))
    assert "words.json:" in _refused(scene, f"{smile}::{d / 'words.json'}=0.5")


@pytest.mark.shared_data
def test_ict_expressions_pass_and_another_identity_is_refused(shared_data):
    from core.errors import InputError
    from core.morph import check_same_head
    from core.obj import read_obj

    ict = shared_data("ict_facekit")
    neutral = read_obj(ict / "generic_neutral_mesh.obj")
    for name in ("jawOpen", "mouthSmile_L", "browInnerUp_L"):
        check_same_head(neutral, read_obj(ict / f"{name}.obj"), f"{name}.obj")
    with pytest.raises(InputError, match="identity000.obj: another head"):
        check_same_head(neutral, read_obj(ict / "identity000.obj"), "identity000.obj")
