"""``python -m core bake``: files in, texture.png / coverage.png out; bad input -> exit 2, one line."""
import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from core.imageio import read_photo
from core.obj import ObjMesh, obj_text

from texture_scenes import band_texture, psnr, render, ring_cameras, sphere_band, texel_uvs

REPO = __import__("pathlib").Path(__file__).resolve().parents[2]


def srgb_to_linear(c):
    """IEC 61966-2-1 sRGB decoding, written here so that the checks do not use core.colour."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c):
    """IEC 61966-2-1 sRGB encoding (the inverse of the above)."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def _write_srgb_png(path, linear):
    """A linear image as an 8-bit sRGB PNG, by Pillow (not the core's encoder)."""
    from PIL import Image

    Image.fromarray(np.round(linear_to_srgb(linear) * 255).astype(np.uint8)).save(path)


def _core(*args):
    return subprocess.run([sys.executable, "-m", "core", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=300)


def _write_scene(folder, uvs=True, size=(112, 96)):
    V, T, UV = sphere_band(12, 24)
    cams = ring_cameras(4, start=-135, stop=135, size=size, focal=170.0)
    photos = []
    for k, cam in enumerate(cams):
        img, _ = render(V, T, UV, cam)
        name = f"photo{k}.png"
        _write_srgb_png(folder / name, img)
        photos.append({"image": name, "width": cam.width, "height": cam.height, "focal_px": cam.focal_px,
                       "principal_point": cam.principal_point.tolist(), "R": cam.R.tolist(),
                       "t": cam.t.tolist()})
    (folder / "cameras.json").write_text(json.dumps({"photos": photos}))
    n = len(T)
    offsets = np.arange(0, 3 * n + 1, 3, dtype=np.int64)
    mesh = ObjMesh(V, offsets, T.reshape(-1).astype(np.int64), UV if uvs else None,
                   T.reshape(-1).astype(np.int64) if uvs else None)
    (folder / "head.obj").write_text(obj_text(mesh))
    return folder / "cameras.json", folder / "head.obj"


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return _write_scene(tmp_path_factory.mktemp("bake"))


def _decode(path):
    """A written texture, read by Pillow and decoded from sRGB here: (H, W, 3) linear."""
    from PIL import Image

    return srgb_to_linear(np.asarray(Image.open(path).convert("RGB"), dtype=np.float64) / 255.0)


def _coverage(path):
    """A written coverage map, read by Pillow: stored as is (not sRGB), values in [0, 1]."""
    from PIL import Image

    return np.asarray(Image.open(path).convert("L"), dtype=np.float64) / 255.0


def test_bake_writes_texture_and_coverage(scene, tmp_path):
    cameras, mesh = scene
    out = tmp_path / "out"
    run = _core("bake", "--cameras", cameras, "--mesh", mesh, "--out", out, "--size", 64)
    assert run.returncode == 0, run.stderr
    tex = _decode(out / "texture.png")
    coverage = _coverage(out / "coverage.png")
    assert tex.shape == (64, 64, 3) and coverage.shape == (64, 64)
    seen = coverage > 0.5
    # measured: 58.2 % of the map seen, PSNR 53.8 dB against the known texture (8-bit sRGB both
    # ways); the bound is 1.5x the measured squared error (53.8 - 10 log10 1.5 = 52.0 dB)
    assert seen.mean() > 0.55
    assert psnr(tex, band_texture(texel_uvs(64)), seen) > 52.0
    assert "texture" not in run.stdout and "bake:" in run.stderr


def test_per_view_writes_one_texture_and_weight_map_per_photo(scene, tmp_path):
    cameras, mesh = scene
    out = tmp_path / "pv"
    run = _core("bake", "--cameras", cameras, "--mesh", mesh, "--out", out, "--size", 32, "--per-view")
    assert run.returncode == 0, run.stderr
    for k in range(4):
        assert (out / f"texture_photo{k}.png").is_file()
        assert (out / f"weight_photo{k}.png").is_file()
    from PIL import Image

    with Image.open(out / "weight_photo0.png") as img:
        w = np.asarray(img)
    assert w.dtype == np.uint16 and w.max() > 0 and (w == 0).any()


def test_mesh_without_uvs_gets_a_cylindrical_map(tmp_path):
    cameras, mesh = _write_scene(tmp_path, uvs=False, size=(64, 64))
    out = tmp_path / "cyl"
    run = _core("bake", "--cameras", cameras, "--mesh", mesh, "--out", out, "--size", 32)
    assert run.returncode == 0, run.stderr
    assert (out / "texture.png").is_file()
    text = (out / "textured.obj").read_text()
    assert text.count("\nvt ") > 0 and "/" in text.split("\nf ", 1)[1]
    assert f"written with it as {out / 'textured.obj'}" in run.stderr  # the user is told where it went


def _one_error_line(run):
    assert run.returncode == 2, (run.returncode, run.stderr)
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in run.stderr
    return lines[0]


def test_missing_photo_is_exit_2(scene, tmp_path):
    cameras, mesh = scene
    data = json.loads(cameras.read_text())
    data["photos"][1]["image"] = "nowhere.png"
    bad = cameras.parent / "cameras_missing.json"
    bad.write_text(json.dumps(data))
    line = _one_error_line(_core("bake", "--cameras", bad, "--mesh", mesh, "--out", tmp_path / "o"))
    assert "cameras_missing.json" in line and "photos[1].image" in line and "not found" in line
    assert not (tmp_path / "o" / "texture.png").exists()


def test_photo_size_differing_from_cameras_json_is_exit_2(scene, tmp_path):
    cameras, mesh = scene
    data = json.loads(cameras.read_text())
    data["photos"][2]["width"] = 100
    bad = cameras.parent / "cameras_size.json"
    bad.write_text(json.dumps(data))
    line = _one_error_line(_core("bake", "--cameras", bad, "--mesh", mesh, "--out", tmp_path / "o"))
    assert "photos[2]" in line and "112 x 96" in line and "100 x 96" in line


def test_mesh_without_faces_is_exit_2(scene, tmp_path):
    cameras, _ = scene
    empty = tmp_path / "points.obj"
    empty.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    line = _one_error_line(_core("bake", "--cameras", cameras, "--mesh", empty, "--out", tmp_path / "o"))
    assert "points.obj" in line and "no faces" in line


def test_no_faces_in_the_chosen_tile_is_exit_2(scene, tmp_path):
    cameras, mesh = scene
    line = _one_error_line(_core("bake", "--cameras", cameras, "--mesh", mesh, "--out", tmp_path / "o",
                                 "--tile", 1002, "--size", 32))
    assert "head.obj" in line and "no faces in UV tile 1002" in line


def test_failed_run_leaves_previous_results(scene, tmp_path):
    cameras, mesh = scene
    out = tmp_path / "keep"
    out.mkdir()
    (out / "texture.png").write_bytes(b"old")
    _one_error_line(_core("bake", "--cameras", cameras, "--mesh", mesh, "--out", out, "--tile", 1005))
    assert (out / "texture.png").read_bytes() == b"old"


def test_read_photo_16_bit_and_exif_orientation(tmp_path):
    from PIL import Image

    grey = (np.linspace(0, 65535, 40 * 30).reshape(30, 40)).astype(np.uint16)
    Image.fromarray(grey).save(tmp_path / "g16.png")
    img = read_photo(tmp_path / "g16.png")
    assert img.shape == (30, 40, 3) and img.dtype == np.float32
    assert np.allclose(img[..., 0], srgb_to_linear(grey / 65535.0), atol=1e-5)
    rgb = np.zeros((20, 50, 3), np.uint8)
    rgb[:, :10] = 255  # white on the left
    im = Image.fromarray(rgb)
    exif = im.getexif()
    exif[0x0112] = 6  # displayed rotated 90 degrees clockwise
    im.save(tmp_path / "rot.jpg", exif=exif.tobytes())
    shown = read_photo(tmp_path / "rot.jpg")
    assert shown.shape == (50, 20, 3)
    assert shown[:8, :, 0].mean() > 0.8 and shown[-8:, :, 0].mean() < 0.1  # left became top


def _obj_with(folder, name, uv_shift_right=False, materials=False, duplicate=False):
    """The scene's sphere written with UDIM tiles (right half shifted to tile 1002), two
    materials (left / right half), or every face twice (overlapping UVs)."""
    V, T, UV = sphere_band(12, 24)
    corner_uv = UV[T].reshape(-1, 3, 2).copy()
    right = corner_uv[..., 0].mean(axis=1) > 0.5
    if uv_shift_right:
        corner_uv[right, :, 0] += 1.0
    tris = np.concatenate([T, T]) if duplicate else T
    corner_uv = np.concatenate([corner_uv, corner_uv]) if duplicate else corner_uv
    lines = [f"v {x} {y} {z}" for x, y, z in V]
    lines += [f"vt {u} {v}" for u, v in corner_uv.reshape(-1, 2)]
    order = np.argsort(right, kind="stable") if materials else np.arange(len(tris))
    current = None
    for f in order:
        if materials and current != bool(right[f]):
            current = bool(right[f])
            lines.append(f"usemtl {'right' if current else 'left'}")
        a, b, c = tris[f] + 1
        t0 = 3 * f + 1
        lines.append(f"f {a}/{t0} {b}/{t0 + 1} {c}/{t0 + 2}")
    path = folder / name
    path.write_text("\n".join(lines) + "\n")
    return path


def test_udim_bakes_one_image_per_tile(scene, tmp_path):
    cameras, _ = scene
    mesh = _obj_with(tmp_path, "udim.obj", uv_shift_right=True)
    out = tmp_path / "udim"
    run = _core("bake", "--cameras", cameras, "--mesh", mesh, "--out", out, "--size", 32, "--udim")
    assert run.returncode == 0, run.stderr
    assert (out / "texture.1001.png").is_file() and (out / "texture.1002.png").is_file()
    assert (out / "coverage.1002.png").is_file() and not (out / "texture.png").exists()


def test_material_selects_faces_and_overlaps_are_reported(scene, tmp_path):
    cameras, _ = scene
    mesh = _obj_with(tmp_path, "mat.obj", materials=True)
    out = tmp_path / "mat"
    run = _core("bake", "--cameras", cameras, "--mesh", mesh, "--out", out, "--size", 32, "--material", "left")
    assert run.returncode == 0, run.stderr
    coverage = _coverage(out / "coverage.png")
    assert coverage[:, 20:].max() == 0 and coverage[:, :12].max() > 0  # only the left half (u < 0.5)
    line = _one_error_line(_core("bake", "--cameras", cameras, "--mesh", mesh, "--out", out,
                                 "--material", "nose"))
    assert "no material 'nose'" in line and "mat.obj" in line
    twice = _obj_with(tmp_path, "twice.obj", duplicate=True)
    run = _core("bake", "--cameras", cameras, "--mesh", twice, "--out", tmp_path / "tw", "--size", 32)
    assert run.returncode == 0, run.stderr
    assert "overlap in UV space" in run.stderr
    # without usemtl materials the only way to choose faces is --faces
    assert "choose faces with --faces FACES.json" in run.stderr and "--material" not in run.stderr


def test_face_mask_file_selects_faces(scene, tmp_path):
    cameras, mesh = scene
    V, T, UV = sphere_band(12, 24)
    left = np.flatnonzero(UV[T][..., 0].mean(axis=1) < 0.5).tolist()
    faces = tmp_path / "faces.json"
    faces.write_text(json.dumps(left))
    out = tmp_path / "mask"
    run = _core("bake", "--cameras", cameras, "--mesh", mesh, "--out", out, "--size", 32, "--faces", faces)
    assert run.returncode == 0, run.stderr
    coverage = _coverage(out / "coverage.png")
    assert coverage[:, 20:].max() == 0 and coverage[:, :12].max() > 0
    faces.write_text(json.dumps([0, 5, 100000]))
    line = _one_error_line(_core("bake", "--cameras", cameras, "--mesh", mesh, "--out", out, "--faces", faces))
    assert "faces.json" in line and "[2]" in line and "100000" in line


@pytest.mark.parametrize("suffix", [".png", ".tif"])
def test_read_photo_16_bit_colour_keeps_full_precision(tmp_path, suffix):
    import cv2

    rng = np.random.default_rng(7)
    rgb16 = rng.integers(0, 65536, size=(24, 32, 3), dtype=np.uint16)
    path = tmp_path / f"c16{suffix}"
    assert cv2.imwrite(str(path), rgb16[..., ::-1])  # OpenCV writes BGR
    img = read_photo(path)
    np.testing.assert_allclose(img, srgb_to_linear(rgb16 / 65535.0), atol=1e-6)
    # Full precision: values 1/65535 apart stay apart (8 bits would merge them).
    assert len(np.unique(img[..., 0])) > 600


@pytest.mark.parametrize("orientation", range(2, 9))
def test_orientation_used_for_16_bit_photos_matches_pillows_exif_transpose(orientation):
    from PIL import Image, ImageOps

    from core.gallery import apply_orientation

    a = np.arange(5 * 7 * 3, dtype=np.uint8).reshape(5, 7, 3)
    img = Image.fromarray(a)
    exif = img.getexif()
    exif[0x0112] = orientation
    img.info["exif"] = exif.tobytes()
    expected = np.asarray(ImageOps.exif_transpose(img))
    np.testing.assert_array_equal(apply_orientation(a, orientation), expected)


def test_masks_folder_leaves_regions_out_and_bad_masks_are_exit_2(scene, tmp_path):
    from PIL import Image

    cameras, mesh = scene
    photos = json.loads(cameras.read_text())["photos"]
    masks = tmp_path / "masks"
    masks.mkdir()
    w, h = photos[1]["width"], photos[1]["height"]
    # photo1 entirely masked out: the texels only it saw are no longer seen.
    Image.fromarray(np.zeros((h, w), np.uint8)).save(masks / "photo1.png")
    plain, masked = tmp_path / "plain", tmp_path / "masked"
    assert _core("bake", "--cameras", cameras, "--mesh", mesh, "--out", plain, "--size", 64).returncode == 0
    run = _core("bake", "--cameras", cameras, "--mesh", mesh, "--out", masked, "--size", 64, "--masks", masks)
    assert run.returncode == 0, run.stderr
    seen_plain = (_decode(plain / "coverage.png")[..., 0] > 0).sum()
    seen_masked = (_decode(masked / "coverage.png")[..., 0] > 0).sum()
    assert seen_masked < 0.9 * seen_plain
    assert f"masks from {masks} for 1 of {len(photos)} photos (photo1.png)" in run.stderr
    # masks whose names match no photo: said, and every photo is used whole
    misnamed = tmp_path / "misnamed"
    misnamed.mkdir()
    Image.fromarray(np.zeros((h, w), np.uint8)).save(misnamed / "photo_1.png")
    run = _core("bake", "--cameras", cameras, "--mesh", mesh, "--out", tmp_path / "mis", "--size", 64,
                "--masks", misnamed)
    assert run.returncode == 0, run.stderr
    assert f"warning: {misnamed}: no mask matches a photo" in run.stderr
    assert (_decode(tmp_path / "mis" / "coverage.png") == _decode(plain / "coverage.png")).all()
    Image.fromarray(np.zeros((h // 2, w), np.uint8)).save(masks / "photo1.png")
    run = _core("bake", "--cameras", cameras, "--mesh", mesh, "--out", tmp_path / "bad", "--size", 64,
                "--masks", masks)
    assert run.returncode == 2 and "photo1.png" in run.stderr and len(run.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "bad").exists()


def test_reference_photo_by_name_and_unknown_name_is_exit_2(scene, tmp_path):
    cameras, mesh = scene
    run = _core("bake", "--cameras", cameras, "--mesh", mesh, "--out", tmp_path / "a", "--size", 64,
                "--reference", "photo2.png")
    assert run.returncode == 0, run.stderr
    assert "bake: colours of tile 1001 levelled to photo2.png" in run.stderr  # the summary names the reference
    run = _core("bake", "--cameras", cameras, "--mesh", mesh, "--out", tmp_path / "b", "--size", 64,
                "--reference", "nobody.png")
    assert run.returncode == 2 and "nobody.png" in run.stderr and len(run.stderr.strip().splitlines()) == 1


def test_reference_photo_by_file_name_stem_or_path(tmp_path):
    """``--reference`` finds the photo by cameras.json's name, its file name, its stem or a path
    to the same file; a file name two photos share is refused, naming both."""
    from types import SimpleNamespace

    from core.commands.bake import reference_index
    from core.errors import InputError

    images = ["views/front.jpg", "views/side.png", "other/front.png"]
    paths = []
    for image in images:
        (tmp_path / image).parent.mkdir(exist_ok=True)
        (tmp_path / image).write_bytes(b"")
        paths.append(tmp_path / image)
    cameras = [SimpleNamespace(image=image) for image in images]
    where = tmp_path / "cameras.json"
    assert reference_index("views/side.png", cameras, paths, where) == 1
    assert reference_index("side.png", cameras, paths, where) == 1
    assert reference_index("side", cameras, paths, where) == 1
    assert reference_index("front.png", cameras, paths, where) == 2
    assert reference_index(str(tmp_path / "other" / "front.png"), cameras, paths, where) == 2
    with pytest.raises(InputError, match="views/front.jpg, other/front.png"):
        reference_index("front", cameras, paths, where)
    with pytest.raises(InputError, match="is not a photo"):
        reference_index("back.png", cameras, paths, where)


def test_blend_mean_is_the_weighted_mean(scene, tmp_path):
    cameras, mesh = scene
    for blend in ("mean", "select"):
        run = _core("bake", "--cameras", cameras, "--mesh", mesh, "--out", tmp_path / blend, "--size", 64,
                    "--blend", blend)
        assert run.returncode == 0, run.stderr
    truth = band_texture(texel_uvs(64))
    seen = _decode(tmp_path / "select" / "coverage.png")[..., 0] > 0.5
    # Exact renders: both blends reproduce the texture (measured 53.5 dB each).
    for blend in ("mean", "select"):
        assert psnr(_decode(tmp_path / blend / "texture.png"), truth, seen) > 45.0


def test_mask_alpha_is_used_unless_it_is_opaque_throughout(tmp_path):
    from PIL import Image

    from core.camera import Camera
    from core.commands.bake import read_masks

    cam = Camera(np.eye(3), np.zeros(3), 10.0, np.array([4.0, 3.0]), 8, 6, image="front.jpg")
    grey = np.zeros((6, 8), np.uint8)
    grey[:, 4:] = 255
    rgba = np.zeros((6, 8, 4), np.uint8)
    rgba[..., :3] = grey[..., None]
    rgba[..., 3] = 255  # opaque: the grey decides
    Image.fromarray(rgba).save(tmp_path / "front.png")
    assert read_masks(tmp_path, [cam])[0].tolist() == (grey >= 128).tolist()
    rgba[..., 3] = 0
    rgba[:3, :, 3] = 200  # painted alpha: it decides
    Image.fromarray(rgba).save(tmp_path / "front.png")
    assert read_masks(tmp_path, [cam])[0].tolist() == (rgba[..., 3] >= 128).tolist()


def test_reference_texture_levels_another_session_to_its_colour(scene, tmp_path):
    """A second session of the same scene whose photos all have another exposure and white
    balance (gains G, known): baked alone it keeps its own colour (each session is levelled to
    its own photos); with ``--reference-texture`` the first session's texture.png (and the
    coverage.png beside it) it comes out in the first session's colour."""
    from PIL import Image

    cameras, mesh = scene
    first = tmp_path / "first"
    run = _core("bake", "--cameras", cameras, "--mesh", mesh, "--out", first, "--size", 64)
    assert run.returncode == 0, run.stderr
    G = np.array([1.35, 1.0, 0.7])
    session = tmp_path / "session"
    session.mkdir()
    for photo in json.loads(cameras.read_text())["photos"]:
        rgb = srgb_to_linear(np.asarray(Image.open(cameras.parent / photo["image"]).convert("RGB")) / 255.0)
        _write_srgb_png(session / photo["image"], rgb * G)
    (session / "cameras.json").write_text(cameras.read_text())
    own = tmp_path / "own"
    levelled = tmp_path / "levelled"
    assert _core("bake", "--cameras", session / "cameras.json", "--mesh", mesh, "--out", own,
                 "--size", 64).returncode == 0
    run = _core("bake", "--cameras", session / "cameras.json", "--mesh", mesh, "--out", levelled, "--size", 64,
                "--reference-texture", first / "texture.png", "--levelling", "global")
    assert run.returncode == 0, run.stderr
    truth = band_texture(texel_uvs(64))
    seen = _coverage(first / "coverage.png") > 0.5
    # the bands' texture is bright: clipping at 1 after the gains costs a little; measured
    # (PSNR against the known texture): levelled 44.2 dB, the session's own colour 17.2 dB; the bound
    # is 1.5x the levelled squared error (44.2 - 1.8 dB)
    assert psnr(_decode(levelled / "texture.png"), truth, seen) > LEVELLED_DB
    assert psnr(_decode(own / "texture.png"), truth, seen) < 25.0
    # bad input: both references, an unreadable coverage, a texture that is not square
    both = _core("bake", "--cameras", session / "cameras.json", "--mesh", mesh, "--out", tmp_path / "x",
                 "--reference-texture", first / "texture.png", "--reference", "photo1.png")
    assert both.returncode == 2 and len(both.stderr.strip().splitlines()) == 1 and "not both" in both.stderr
    (tmp_path / "bad.png").write_text("not an image")
    bad = _core("bake", "--cameras", session / "cameras.json", "--mesh", mesh, "--out", tmp_path / "y",
                "--reference-texture", first / "texture.png", "--reference-coverage", tmp_path / "bad.png")
    assert bad.returncode == 2 and "bad.png" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    Image.new("RGB", (64, 32)).save(tmp_path / "texture_wide.png")
    wide = _core("bake", "--cameras", session / "cameras.json", "--mesh", mesh, "--out", tmp_path / "z",
                 "--reference-texture", tmp_path / "texture_wide.png")
    assert wide.returncode == 2 and "square" in wide.stderr and len(wide.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists() and not (tmp_path / "z").exists()


LEVELLED_DB = 42.4


def test_local_levelling_with_a_reference_texture_is_exit_2(scene, tmp_path):
    cameras, mesh = scene
    first = tmp_path / "first"
    assert _core("bake", "--cameras", cameras, "--mesh", mesh, "--out", first, "--size", 32).returncode == 0
    run = _core("bake", "--cameras", cameras, "--mesh", mesh, "--out", tmp_path / "x", "--size", 32,
                "--reference-texture", first / "texture.png", "--levelling", "local")
    line = _one_error_line(run)
    # the options are at fault, not the mesh: the line names them and no mesh file
    assert "--levelling local" in line and "--reference-texture" in line and "head.obj" not in line, line
    assert not (tmp_path / "x").exists()
    # and --levelling's help says so (its text: what follows the option's last mention, up to --masks)
    levelling_help = _core("bake", "--help").stdout.split("--levelling {global,local,consensus}")[-1]
    assert "--reference-texture" in levelling_help.split("--masks")[0]


def test_a_mesh_no_photo_sees_is_exit_2_and_writes_nothing(scene, tmp_path):
    """The scene's mesh moved 500 units away (another mesh's units or placement): no texel is
    seen, which is refused naming the mesh, not a black texture with exit 0."""
    from core.obj import read_obj

    cameras, mesh = scene
    fitted = read_obj(mesh)
    away = tmp_path / "away.obj"
    away.write_text(obj_text(fitted, fitted.vertices + np.array([500.0, 0.0, 0.0])))
    out = tmp_path / "o"
    line = _one_error_line(_core("bake", "--cameras", cameras, "--mesh", away, "--out", out, "--size", 32))
    assert "away.obj" in line and "no photo sees the mesh" in line
    assert not out.exists()


def test_a_mesh_no_photo_sees_is_refused_before_the_photos_are_read(scene, tmp_path):
    """As above, with every photo cut short after its header (its size is readable, its pixels
    are not): the mesh is refused first, so the line is about the mesh, not a photo, and the
    bake never starts (it would have been a black texture, after reading every photo)."""
    import shutil

    from core.obj import read_obj

    cameras, mesh = scene
    data = json.loads(pathlib.Path(cameras).read_text())
    for photo in data["photos"]:
        source = pathlib.Path(cameras).parent / photo["image"]
        target = tmp_path / pathlib.Path(photo["image"]).name
        shutil.copy(source, target)
        target.write_bytes(target.read_bytes()[:200])
        photo["image"] = target.name
    (tmp_path / "cameras.json").write_text(json.dumps(data))
    fitted = read_obj(mesh)
    away = tmp_path / "away.obj"
    away.write_text(obj_text(fitted, fitted.vertices + np.array([500.0, 0.0, 0.0])))
    line = _one_error_line(_core("bake", "--cameras", tmp_path / "cameras.json", "--mesh", away,
                                 "--out", tmp_path / "o", "--size", 32))
    assert "away.obj" in line and "no photo sees the mesh" in line, line
    # the same photos with the mesh in place: a photo's pixels are read, and that is the error
    line = _one_error_line(_core("bake", "--cameras", tmp_path / "cameras.json", "--mesh", mesh,
                                 "--out", tmp_path / "o", "--size", 32))
    assert "no photo sees" not in line and ".png" in line, line


def _same_stem_scene(scene, folder):
    """The scene's cameras.json with photos 0 and 1 copied to a/front.png and b/front.png."""
    import shutil

    cameras, _ = scene
    data = json.loads(cameras.read_text())
    for k, sub in ((0, "a"), (1, "b")):
        (folder / sub).mkdir(parents=True)
        shutil.copy(cameras.parent / data["photos"][k]["image"], folder / sub / "front.png")
        data["photos"][k]["image"] = f"{sub}/front.png"
    for photo in data["photos"][2:]:
        shutil.copy(cameras.parent / photo["image"], folder / photo["image"])
    (folder / "cameras.json").write_text(json.dumps(data))
    return folder / "cameras.json", data["photos"]


def test_per_view_and_masks_refuse_two_photos_of_one_stem(scene, tmp_path):
    """``--per-view`` writes texture_<stem>.png and ``--masks`` reads DIR/<stem>.png: two
    photos a/front.png and b/front.png would overwrite each other's outputs or share one mask,
    so those options refuse them, naming both; a plain bake of the same photos is fine."""
    from PIL import Image

    _, mesh = scene
    cameras, photos = _same_stem_scene(scene, tmp_path / "in")
    run = _core("bake", "--cameras", cameras, "--mesh", mesh, "--out", tmp_path / "plain", "--size", 32)
    assert run.returncode == 0, run.stderr
    line = _one_error_line(_core("bake", "--cameras", cameras, "--mesh", mesh, "--out", tmp_path / "pv",
                                 "--size", 32, "--per-view"))
    assert "--per-view" in line and "a/front.png" in line and "b/front.png" in line and "cameras.json" in line
    assert not (tmp_path / "pv").exists()
    masks = tmp_path / "masks"
    masks.mkdir()
    w, h = photos[2]["width"], photos[2]["height"]
    Image.fromarray(np.full((h, w), 255, np.uint8)).save(masks / "photo2.png")
    run = _core("bake", "--cameras", cameras, "--mesh", mesh, "--out", tmp_path / "m1", "--size", 32,
                "--masks", masks)
    assert run.returncode == 0, run.stderr  # no mask named front.png: nothing is ambiguous
    Image.fromarray(np.full((h, w), 255, np.uint8)).save(masks / "front.png")
    line = _one_error_line(_core("bake", "--cameras", cameras, "--mesh", mesh, "--out", tmp_path / "m2",
                                 "--size", 32, "--masks", masks))
    assert "front.png" in line and "a/front.png" in line and "b/front.png" in line
    assert not (tmp_path / "m2").exists()


def test_udim_on_a_mesh_without_uvs_is_exit_2_and_no_tile_none(scene, tmp_path):
    """A mesh without UVs gets one cylindrical map, which has no UDIM tiles: ``--udim`` is
    refused naming the mesh (not texture.None.png); a tiny one whose map covers no texel says
    so without a 'tile None'."""
    cameras, _ = scene
    _, bare = _write_scene(tmp_path, uvs=False, size=(64, 64))
    out = tmp_path / "udim"
    line = _one_error_line(_core("bake", "--cameras", cameras, "--mesh", bare, "--out", out, "--size", 32,
                                 "--udim"))
    assert "--udim" in line and "head.obj" in line and "UVs" in line and "None" not in line
    assert not out.exists()
    speck = tmp_path / "speck.obj"
    speck.write_text("v 1 0 0\nv 1 0 1\nv 1 0 2\nf 1 2 3\n")  # on the axis: no area in the map
    line = _one_error_line(_core("bake", "--cameras", cameras, "--mesh", speck, "--out", out, "--size", 32))
    assert "speck.obj" in line and "cover no texel" in line and "None" not in line


@pytest.mark.parametrize("extra, expected", [
    (["--strictness", "nan"], "--strictness"),     # gave a 0 % texture with exit 0
    (["--strictness", "inf"], "--strictness"),
    (["--strictness", "0"], "--strictness"),
    (["--min-certainty", "nan"], "--min-certainty"),
    (["--padding", "-100"], "--padding"),           # was taken as 0
    (["--padding", "33"], "--padding"),             # more than the 32-texel map
])
def test_bad_option_values_are_exit_2_naming_the_option(scene, tmp_path, extra, expected):
    cameras, mesh = scene
    out = tmp_path / "o"
    line = _one_error_line(_core("bake", "--cameras", cameras, "--mesh", mesh, "--out", out, "--size", 32, *extra))
    assert line.startswith(f"error: {expected} ")
    assert not out.exists()


def test_unknown_keys_are_one_warning_line_each(scene, tmp_path):
    """An unknown key of cameras.json is printed as fit prints it, ``warning: FILE: KEY:
    unknown key ignored``, one line, not as a Python warning (file:line and a source line)."""
    cameras, mesh = scene
    data = json.loads(cameras.read_text())
    data["comment"] = "from another tool"
    data["photos"][0]["lens"] = "50mm"
    extra = cameras.parent / "cameras_extra.json"
    extra.write_text(json.dumps(data))
    run = _core("bake", "--cameras", extra, "--mesh", mesh, "--out", tmp_path / "o", "--size", 32)
    assert run.returncode == 0, run.stderr
    warnings = [line for line in run.stderr.splitlines() if "unknown key" in line]
    assert warnings == [f"warning: {extra}: comment: unknown key ignored",
                        f"warning: {extra}: photos[0].lens: unknown key ignored"], run.stderr
    assert "FormatWarning" not in run.stderr and "warnings.warn" not in run.stderr


def _core_with_memory(limit_bytes, *args):
    """``python -m core ARGS`` in a process that sees ``limit_bytes`` of free memory."""
    code = ("import sys; import core.texture as texture; "
            f"texture.available_memory = lambda: {int(limit_bytes)}; "
            f"from core.cli import main; sys.exit(main({[str(a) for a in args]!r}))")
    return subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300)


def test_a_bake_larger_than_the_free_memory_is_refused_before_it_starts(scene, tmp_path):
    cameras, mesh = scene
    limit = 64 * 2**20
    run = _core_with_memory(limit, "bake", "--cameras", cameras, "--mesh", mesh, "--out", tmp_path / "o",
                            "--size", 4096)
    line = _one_error_line(run)
    assert "4096 x 4096 bake needs about" in line and "0.1 GB is free" in line, line
    assert not (tmp_path / "o").exists()  # nothing written, not even the folder
    suggested = int(line.rsplit("bake at ", 1)[1].split(" x ")[0])
    assert 16 <= suggested < 4096
    # The size it suggests bakes under the same limit, and twice that is refused too.
    ok = _core_with_memory(limit, "bake", "--cameras", cameras, "--mesh", mesh, "--out", tmp_path / "ok",
                           "--size", suggested)
    assert ok.returncode == 0, ok.stderr
    assert _decode(tmp_path / "ok" / "texture.png").shape[:2] == (suggested, suggested)
    _one_error_line(_core_with_memory(limit, "bake", "--cameras", cameras, "--mesh", mesh, "--out", tmp_path / "o2",
                                      "--size", 2 * suggested))


def test_the_memory_estimate_is_near_what_a_bake_takes(scene, tmp_path):
    # The check refuses what would not fit and little that would: its estimate of the growth of a
    # bake from 1024^2 to 2048^2 is within -40 % and +20 % of how much the peak resident memory of a
    # real bake process grows (this scene: +15 %; the default head from 8 photos: +1 %, core.texture).
    from core.texture import bake_memory

    cameras, mesh = scene
    peaks = {}
    for size in (1024, 2048):
        code = ("import resource, subprocess, sys; "
                f"subprocess.run([sys.executable, '-m', 'core', 'bake', '--cameras', {str(cameras)!r}, "
                f"'--mesh', {str(mesh)!r}, '--out', {str(tmp_path / str(size))!r}, '--size', '{size}'], check=True); "
                "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")
        run = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300)
        assert run.returncode == 0, run.stderr
        peaks[size] = int(run.stdout.split()[-1]) * 1024  # ru_maxrss is in KiB on Linux
    n_photos = len(json.loads(cameras.read_text())["photos"])
    grown = peaks[2048] - peaks[1024]
    estimated = bake_memory(2048, n_photos) - bake_memory(1024, n_photos)
    assert 0.6 * grown <= estimated <= 1.2 * grown, (grown / 2**20, estimated / 2**20)


def test_a_bake_under_an_address_space_limit_is_judged_by_that_limit(scene, tmp_path):
    # A batch queue's `ulimit -v` leaves the process less than the machine has free: the check
    # goes by what the process may still take, and a bake that would not fit under it is refused.
    cameras, mesh = scene
    limit = 3 * 2**30
    code = ("import resource, sys; "
            f"resource.setrlimit(resource.RLIMIT_AS, ({limit}, resource.RLIM_INFINITY)); "
            "from core.texture import available_memory; free = available_memory(); "
            f"assert 0 < free < {limit}, free; "
            "from core.cli import main; "
            f"sys.exit(main(['bake', '--cameras', {str(cameras)!r}, '--mesh', {str(mesh)!r}, "
            f"'--out', {str(tmp_path / 'o')!r}, '--size', '8192']))")
    run = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300)
    line = _one_error_line(run)
    assert "8192 x 8192 bake needs about" in line and "GB is free" in line, line
    assert not (tmp_path / "o").exists()
