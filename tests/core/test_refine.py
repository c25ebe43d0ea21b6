"""``core.refine`` and ``python -m core refine``: a sphere with a structured known texture,
photographed through known cameras by the independent renderer of ``texture_scenes``; the
refinement starts from the sphere with a low-frequency normal displacement (standing for a
fit's misregistration) and must come back toward the true sphere (radius 1: the distance of a
vertex to the truth is | |x| - 1 |, independent of the refinement's own code)."""
import json
import subprocess
import sys

import numpy as np
import pytest

from core.imageio import encode_png, read_photo
from core.obj import ObjMesh, obj_text, read_obj
from core.refine import refine_surface, vertex_normals

from texture_scenes import render, ring_cameras, sphere_band

REPO = __import__("pathlib").Path(__file__).resolve().parents[2]
AMPLITUDE = 0.03  # 3 % of the radius: 3 mm on a 10 cm head, ~3 px in these photos


def structured_texture(uv):
    """Grey detail at several scales (9 to 53 cycles around), tinted: ZNCC needs structure."""
    u, v = uv[..., 0], uv[..., 1]
    g = (0.5 + 0.15 * np.sin(2 * np.pi * (9 * u + 0.2)) * np.sin(2 * np.pi * 7 * v)
         + 0.12 * np.sin(2 * np.pi * (23 * u + 11 * v)) + 0.1 * np.cos(2 * np.pi * (37 * u - 29 * v) + 0.4)
         + 0.08 * np.sin(2 * np.pi * 53 * u) * np.cos(2 * np.pi * 41 * v))
    return np.stack([g, 0.8 * g + 0.1, 0.6 * g + 0.2], axis=-1)


def flat_texture(uv):
    return np.full(uv.shape[:-1] + (3,), 0.5)


def _front_triangles(V, T, cam):
    """The triangles facing ``cam`` (the renderer loops over triangles: half the work)."""
    fn = np.cross(V[T[:, 1]] - V[T[:, 0]], V[T[:, 2]] - V[T[:, 0]])
    return T[np.einsum("ij,ij->i", fn, cam.center - V[T].mean(axis=1)) > 0]


def _radial_error(X):
    return np.abs(np.linalg.norm(X, axis=1) - 1.0)


@pytest.fixture(scope="module")
def scene():
    V, T, UV = sphere_band(24, 48, lat_max=75.0)
    cams = ring_cameras(4, size=(256, 256), focal=420.0, start=-80, stop=80)
    shots = [render(V, _front_triangles(V, T, c), UV, c, texture=structured_texture) for c in cams]
    N = vertex_normals(V, T)
    lat = np.arcsin(np.clip(V[:, 2], -1, 1))
    lon = np.arctan2(V[:, 0], V[:, 1])
    bump = np.cos(2 * lon + 0.3) * np.cos(1.5 * lat) + 0.5 * np.sin(2 * lat)
    start = V + AMPLITUDE * bump[:, None] * N
    # Seen: a camera faces the vertex (cos > 0.25, the refinement's own threshold is not used).
    facing = np.stack([np.einsum("ij,ij->i", N, (c.center - V) / np.linalg.norm(c.center - V, axis=1)[:, None])
                       for c in cams])
    return {"V": V, "T": T, "UV": UV, "cams": cams, "images": [s[0] for s in shots],
            "masks": [s[1] for s in shots], "start": start, "seen": (facing > 0.25).sum(axis=0) >= 2,
            "unseen": (facing < 0.0).all(axis=0)}


@pytest.fixture(scope="module")
def refined(scene):
    return refine_surface(scene["start"], scene["T"], scene["cams"], scene["images"])


def test_refinement_brings_the_seen_surface_closer_to_the_truth(scene, refined):
    seen = scene["seen"]
    before = np.median(_radial_error(scene["start"])[seen])
    after = np.median(_radial_error(refined.vertices)[seen])
    # Measured: 0.0165 -> 0.0027 (6x closer); allow 1.5x that error.
    assert before > 0.012
    assert after < 1.5 * 0.0027, (before, after)


def test_unseen_vertices_do_not_move_wildly(scene, refined):
    unseen = scene["unseen"]
    assert unseen.sum() > 100
    moved = np.abs(refined.offsets)
    # The smoothed offsets stay within the range of the seen ones and fade back to the fit.
    assert moved[unseen].max() <= moved[scene["seen"]].max()
    before = np.median(_radial_error(scene["start"])[unseen])
    after = np.median(_radial_error(refined.vertices)[unseen])
    assert after < 1.05 * before, (before, after)  # measured 0.0139 -> 0.0129


def test_fixed_vertices_stay_where_the_fit_put_them(scene):
    seen = np.flatnonzero(scene["seen"])
    fixed = seen[::7]
    r = refine_surface(scene["start"], scene["T"], scene["cams"], scene["images"], fixed=fixed, levels=1)
    assert np.array_equal(r.vertices[fixed], scene["start"][fixed])
    others = np.setdiff1d(seen, fixed)
    assert np.median(np.abs(r.offsets[others])) > 0.003  # the rest still moves


def test_a_rigid_part_moves_as_a_whole_toward_the_photos(scene):
    # The whole sphere as one rigid part, started 0.02 (2 % of its radius, ~2 px) off the truth
    # along x: the photos move it back as a whole. The truth is independent of the code: the
    # true sphere's centre is the origin (the mean of its vertices). Measured: 0.0029 of the
    # 0.02 left (held where it started: all of it; a motion fitted to every vertex alike, seen or
    # not: 0.010-0.015), every distance within the part kept.
    V = scene["V"]
    parts = {"parts": [{"name": "ball", "rigid": True, "first": 0, "count": len(V)}]}
    result = refine_surface(V + np.array([0.02, 0.0, 0.0]), scene["T"], scene["cams"], scene["images"], parts=parts)
    left = np.linalg.norm(result.vertices.mean(axis=0) - V.mean(axis=0))
    assert left < 1.5 * 0.0029, left
    edges = np.linalg.norm(result.vertices[1:] - result.vertices[:-1], axis=1)
    np.testing.assert_allclose(edges, np.linalg.norm(V[1:] - V[:-1], axis=1), rtol=1e-9)


def test_silhouettes_pull_a_textureless_surface_onto_the_outline(scene):
    """No texture, so no photo-consistency: only the masks' outlines can move the surface."""
    V, T, UV, cams = scene["V"], scene["T"], scene["UV"], scene["cams"]
    flat = [render(V, _front_triangles(V, T, c), UV, c, texture=flat_texture) for c in cams]
    start = V * 1.03  # 3 % too large everywhere
    images = [f[0] for f in flat]
    plain = refine_surface(start, T, cams, images)
    with_masks = refine_surface(start, T, cams, images, masks=[f[1] for f in flat])
    assert np.abs(plain.offsets).max() == 0.0
    before = np.median(_radial_error(start))
    after = np.median(_radial_error(with_masks.vertices)[with_masks.confidence > 0])
    assert after < 1.5 * 0.0039, (before, after)  # measured 0.030 -> 0.0039 where outlines gave data


def test_photos_of_16_times_the_pixels_refine_as_close_at_their_working_resolution(scene):
    """The same cameras magnified 4 x each way (1024 x 1024 photos, rendered anew, the sphere about
    1000 pixels across): each photo is worked at blocks of 2 (``core.working_resolution``) and
    the surface must come back as close to the truth as from the photos at their own size.
    Measured: 0.0165 -> 0.0029 (0.0027 at their own size, 0.0031 at full resolution in 4 times
    the time); the silhouettes alone 0.030 -> 0.0024 (0.0039; 0.0010 at full resolution). The
    pixel convention of the working resolution is checked to the pixel by
    ``test_camera_align.py`` (a sphere does not see a quarter pixel)."""
    V, T, UV = scene["V"], scene["T"], scene["UV"]
    cams = ring_cameras(4, size=(1024, 1024), focal=4 * 420.0, start=-80, stop=80)
    shots = [render(V, _front_triangles(V, T, c), UV, c, texture=structured_texture) for c in cams]
    result = refine_surface(scene["start"], T, cams, [s[0] for s in shots])
    assert result.working_blocks == [2, 2, 2, 2]
    after = np.median(_radial_error(result.vertices)[scene["seen"]])
    assert after < 1.5 * 0.0027, after
    flat = [render(V, _front_triangles(V, T, c), UV, c, texture=flat_texture) for c in cams]
    with_masks = refine_surface(V * 1.03, T, cams, [f[0] for f in flat], masks=[f[1] for f in flat])
    after = np.median(_radial_error(with_masks.vertices)[with_masks.confidence > 0])
    assert after < 1.5 * 0.0039, after


# ---- the command line ------------------------------------------------------------------------


def _core(*args):
    return subprocess.run([sys.executable, "-m", "core", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def files(scene, tmp_path_factory):
    """Photos 0-2 in cameras.json; photo 3 lies in the same folder but is left out of it, and is
    noise, so that using it would show."""
    folder = tmp_path_factory.mktemp("refine")
    photos = []
    for k, (cam, img) in enumerate(zip(scene["cams"], scene["images"])):
        name = f"photo{k}.png"
        if k == 3:
            img = np.random.default_rng(3).random(img.shape).astype(np.float32)
        (folder / name).write_bytes(encode_png(img, srgb=True))
        photos.append({"image": name, "width": cam.width, "height": cam.height, "focal_px": cam.focal_px,
                       "principal_point": cam.principal_point.tolist(), "R": cam.R.tolist(), "t": cam.t.tolist()})
    (folder / "cameras.json").write_text(json.dumps({"photos": photos[:3]}))
    T = scene["T"]
    mesh = ObjMesh(scene["start"], np.arange(0, 3 * len(T) + 1, 3, dtype=np.int64), T.reshape(-1).astype(np.int64),
                   scene["UV"], T.reshape(-1).astype(np.int64))
    (folder / "fitted.obj").write_text(obj_text(mesh))
    return folder


def test_cli_writes_refined_obj_with_the_inputs_topology_and_uvs(files, scene):
    out = files / "out"
    run = _core("refine", "--cameras", files / "cameras.json", "--mesh", files / "fitted.obj", "--out", out)
    assert run.returncode == 0, run.stderr
    fitted = read_obj(files / "fitted.obj")
    refined = read_obj(out / "refined.obj")
    assert np.array_equal(refined.face_offsets, fitted.face_offsets)
    assert np.array_equal(refined.face_vertices, fitted.face_vertices)
    assert np.array_equal(refined.face_uvs, fitted.face_uvs)
    assert np.array_equal(refined.uvs, fitted.uvs)
    seen = scene["seen"]
    assert np.median(_radial_error(refined.vertices)[seen]) < 0.5 * np.median(_radial_error(fitted.vertices)[seen])


def test_cli_background_adds_the_silhouette_term(files, scene):
    """The photos' background is black: --background 0,0,0 makes masks, whose outlines move the
    rim vertices too (a different result), and the surface still comes closer to the truth."""
    plain, masked = files / "plain", files / "masked"
    args = ("refine", "--cameras", files / "cameras.json", "--mesh", files / "fitted.obj")
    assert _core(*args, "--out", plain).returncode == 0
    run = _core(*args, "--out", masked, "--background", "0,0,0")
    assert run.returncode == 0, run.stderr
    a = read_obj(plain / "refined.obj").vertices
    b = read_obj(masked / "refined.obj").vertices
    assert np.abs(a - b).max() > 1e-3
    seen = scene["seen"]
    assert np.median(_radial_error(b)[seen]) < 0.5 * np.median(_radial_error(scene["start"])[seen])


def test_cli_uses_only_the_photos_in_cameras_json(files, scene):
    out = files / "only"
    run = _core("refine", "--cameras", files / "cameras.json", "--mesh", files / "fitted.obj", "--out", out)
    assert run.returncode == 0, run.stderr
    got = read_obj(out / "refined.obj").vertices
    photos = [read_photo(files / f"photo{k}.png") for k in range(4)]
    start = read_obj(files / "fitted.obj").vertices
    three = refine_surface(start, scene["T"], scene["cams"][:3], photos[:3]).vertices
    four = refine_surface(start, scene["T"], scene["cams"], photos).vertices
    assert np.abs(got - three).max() < 1e-9
    assert np.abs(got - four).max() > 1e-3  # the noise photo would have changed it


def test_cli_smoothness_auto_prints_its_choice_and_refines_with_it(files, scene):
    """``--smoothness auto`` on the three exact photos: the chosen value is printed with each
    value's score, and refined.obj is the refinement at that value (its own run)."""
    auto, fixed = files / "auto", files / "at_choice"
    args = ("refine", "--cameras", files / "cameras.json", "--mesh", files / "fitted.obj")
    run = _core(*args, "--out", auto, "--smoothness", "auto")
    assert run.returncode == 0, run.stderr
    chosen = run.stderr.split("smoothness ")[1].split(" chosen")[0]
    assert all(f"{c}: " in run.stderr for c in ("0.5", "1", "2", "4")), run.stderr
    assert _core(*args, "--out", fixed, "--smoothness", chosen).returncode == 0
    assert np.abs(read_obj(auto / "refined.obj").vertices - read_obj(fixed / "refined.obj").vertices).max() < 1e-6


def test_cli_landmarks_keep_their_vertices(files, scene):
    fixed = np.flatnonzero(scene["seen"])[::11][:20]
    (files / "landmarks.json").write_text(json.dumps({f"f{i}": int(v) for i, v in enumerate(fixed)}))
    out = files / "fixed"
    run = _core("refine", "--cameras", files / "cameras.json", "--mesh", files / "fitted.obj", "--out", out,
                "--landmarks", files / "landmarks.json", "--levels", "1")
    assert run.returncode == 0, run.stderr
    fitted = read_obj(files / "fitted.obj").vertices
    refined = read_obj(out / "refined.obj").vertices
    assert np.abs(refined[fixed] - fitted[fixed]).max() < 1e-12


@pytest.mark.parametrize("extra, expected", [
    (["--background", "0,0"], "--background"),
    (["--smoothness", "0"], "--smoothness"),
    (["--smoothness", "fast"], "--smoothness"),
    (["--levels", "9"], "--levels"),
    (["--background", "0,0,0", "--background-tolerance", "-5"], "--background-tolerance"),   # no background
    (["--background", "0,0,0", "--background-tolerance", "300"], "--background-tolerance"),  # all background
    (["--background", "0,0,0", "--background-tolerance", "nan"], "--background-tolerance"),
    (["--background-tolerance", "20"], "--background-tolerance"),  # without --background it does nothing
    (["--parts", "no_such_parts.json"], "no_such_parts.json"),
])
def test_cli_bad_arguments_exit_2_with_one_line(files, tmp_path, extra, expected):
    run = _core("refine", "--cameras", files / "cameras.json", "--mesh", files / "fitted.obj",
                "--out", tmp_path / "out", *extra)
    assert run.returncode == 2
    assert expected in run.stderr and len(run.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_cli_missing_photo_exit_2_naming_it(files, tmp_path):
    data = json.loads((files / "cameras.json").read_text())
    data["photos"][0]["image"] = "absent.png"
    (tmp_path / "cameras.json").write_text(json.dumps(data))
    run = _core("refine", "--cameras", tmp_path / "cameras.json", "--mesh", files / "fitted.obj",
                "--out", tmp_path / "out")
    assert run.returncode == 2
    assert "absent.png" in run.stderr and len(run.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_cli_a_mesh_no_photo_sees_is_exit_2_and_writes_nothing(files, tmp_path):
    """The fitted mesh moved 500 units away: no vertex is scored, which is refused naming the
    mesh rather than written back unchanged with exit 0."""
    fitted = read_obj(files / "fitted.obj")
    away = tmp_path / "away.obj"
    away.write_text(obj_text(fitted, fitted.vertices + np.array([500.0, 0.0, 0.0])))
    run = _core("refine", "--cameras", files / "cameras.json", "--mesh", away, "--out", tmp_path / "out")
    assert run.returncode == 2, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "away.obj" in lines[0] and "no photo sees the mesh" in lines[0]
    assert not (tmp_path / "out").exists()


def test_cli_unknown_keys_are_one_warning_line_each(files, tmp_path):
    """As fit prints them: ``warning: FILE: KEY: unknown key ignored``, not a Python warning."""
    data = json.loads((files / "cameras.json").read_text())
    data["comment"] = "from another tool"
    extra = files / "cameras_extra.json"
    extra.write_text(json.dumps(data))
    run = _core("refine", "--cameras", extra, "--mesh", files / "fitted.obj", "--out", tmp_path / "out",
                "--levels", "1")
    assert run.returncode == 0, run.stderr
    assert [line for line in run.stderr.splitlines() if "unknown key" in line] == \
        [f"warning: {extra}: comment: unknown key ignored"], run.stderr
    assert "FormatWarning" not in run.stderr


def _default_head_through_noise(tmp_path, *options):
    """The default head (as fit leaves it: here the generic shape itself) through three cameras
    whose photos are smooth noise, so that the photo-consistency moves vertices somewhere; the
    mesh refined by ``python -m core refine`` without --landmarks (and with ``options``).
    (generic vertices, refined)."""
    from scipy import ndimage

    from core.camera import Camera

    mesh = read_obj(REPO / "core" / "data" / "generic_head.obj")
    V = mesh.vertices
    centre, size = V.mean(axis=0), np.ptp(V, axis=0).max()
    rng = np.random.default_rng(11)
    photos = []
    for k, yaw in enumerate((-30.0, 0.0, 30.0)):
        a = np.radians(yaw)
        # the default head looks along -y with z up (Blender's front view): cameras on a ring
        eye = centre + 3.0 * size * np.array([np.sin(a), -np.cos(a), 0.0])
        forward = (centre - eye) / np.linalg.norm(centre - eye)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        R = np.stack([right, down, forward])
        cam = Camera(R, -R @ eye, 600.0, np.array([128.0, 128.0]), 256, 256)
        noise = ndimage.gaussian_filter(rng.random((256, 256, 3)), (2, 2, 0))
        img = np.clip((noise - noise.mean()) * 6 + 0.5, 0, 1).astype(np.float32)
        (tmp_path / f"p{k}.png").write_bytes(encode_png(img, srgb=True))
        photos.append({"image": f"p{k}.png", "width": 256, "height": 256, "focal_px": 600.0,
                       "principal_point": [128.0, 128.0], "R": R.tolist(), "t": (-R @ eye).tolist()})
    (tmp_path / "cameras.json").write_text(json.dumps({"photos": photos}))
    run = _core("refine", "--cameras", tmp_path / "cameras.json", "--mesh", REPO / "core" / "data" / "generic_head.obj",
                "--out", tmp_path / "out", "--levels", "1", *options)
    assert run.returncode == 0, run.stderr
    refined = read_obj(tmp_path / "out" / "refined.obj").vertices
    assert np.abs(refined - V).max() > 1e-4 * size  # the photos moved the surface somewhere
    return V, refined


def test_cli_keeps_the_default_heads_features_without_landmarks(tmp_path):
    # Without --landmarks the default head's feature vertices (core/data/generic_head_landmarks.json,
    # read here by the test itself) must stay exactly where they were, and others must move.
    V, refined = _default_head_through_noise(tmp_path)
    features = sorted(json.loads((REPO / "core" / "data" / "generic_head_landmarks.json").read_text()).values())
    assert len(features) > 50
    assert np.abs(refined[features] - V[features]).max() == 0.0


def test_cli_keeps_the_default_heads_eyeballs_spheres(tmp_path):
    # The rigid parts (core/data/generic_head_parts.json: the two eyeballs, placed by a
    # similarity in the fit) are moved by one rigid motion each, not bent nor resized: every
    # distance between two of an eyeball's vertices stays (measured: to 5e-15 relative; bent
    # vertex by vertex, with --parts none below, by 0.27). The skin moves, a few mm.
    V, refined = _default_head_through_noise(tmp_path)
    parts = json.loads((REPO / "core" / "data" / "generic_head_parts.json").read_text())
    assert sum(p["kind"] == "eyeball" and p["rigid"] for p in parts["parts"]) == 2
    assert _eyeball_distance_change(V, refined) < 1e-9
    assert np.abs(refined[:parts["n_skin"]] - V[:parts["n_skin"]]).max() > 1e-3 * np.ptp(V, axis=0).max()


def _eyeball_distance_change(V, refined):
    """The largest relative change of a distance between two vertices of one of the default
    head's eyeballs (core/data/generic_head_parts.json, read here by the test itself)."""
    parts = json.loads((REPO / "core" / "data" / "generic_head_parts.json").read_text())
    change = 0.0
    for part in (p for p in parts["parts"] if p["kind"] == "eyeball"):
        pairs = np.random.default_rng(0).integers(0, part["count"], size=(2000, 2))
        pairs = pairs[pairs[:, 0] != pairs[:, 1]]
        first = part["first"]
        before = np.linalg.norm(V[first + pairs[:, 0]] - V[first + pairs[:, 1]], axis=1)
        after = np.linalg.norm(refined[first + pairs[:, 0]] - refined[first + pairs[:, 1]], axis=1)
        change = max(change, float(np.abs(after / before - 1.0).max()))
    return change


def test_cli_parts_none_refines_the_eyeballs_like_the_skin(tmp_path):
    # ``--parts none`` turns the default head's rigid parts off: the eyeball vertices then move
    # one by one along their normals, so distances within an eyeball change (measured: by up
    # to 0.27 of themselves; kept rigid, as by default, by 5e-15), while the features still
    # keep their fitted positions.
    V, refined = _default_head_through_noise(tmp_path, "--parts", "none")
    assert _eyeball_distance_change(V, refined) > 0.05
    features = sorted(json.loads((REPO / "core" / "data" / "generic_head_landmarks.json").read_text()).values())
    assert np.abs(refined[features] - V[features]).max() == 0.0


def test_cli_masks_leave_the_painted_regions_out(files, scene):
    # photo1's left half masked out: refined.obj is refine_surface's with that usable region,
    # and differs from the unmasked refinement (the masks reached it).
    from PIL import Image

    cam = scene["cams"][1]
    mask = np.full((cam.height, cam.width), 255, np.uint8)
    mask[:, : cam.width // 2] = 0
    folder = files / "masks"
    folder.mkdir(exist_ok=True)
    Image.fromarray(mask).save(folder / "photo1.png")
    out = files / "masked_out"
    run = _core("refine", "--cameras", files / "cameras.json", "--mesh", files / "fitted.obj", "--out", out,
                "--masks", folder, "--levels", "1")
    assert run.returncode == 0, run.stderr
    got = read_obj(out / "refined.obj").vertices
    start = read_obj(files / "fitted.obj").vertices
    photos = [read_photo(files / f"photo{k}.png") for k in range(3)]
    usable = [None, mask >= 128, None]
    expected = refine_surface(start, scene["T"], scene["cams"][:3], photos, levels=1, usable=usable).vertices
    unmasked = refine_surface(start, scene["T"], scene["cams"][:3], photos, levels=1).vertices
    assert np.abs(got - expected).max() < 1e-9
    assert np.abs(got - unmasked).max() > 1e-3
    bad = files / "badmasks"
    bad.mkdir(exist_ok=True)
    Image.fromarray(mask[: cam.height // 2]).save(bad / "photo1.png")  # the wrong size: exit 2
    run = _core("refine", "--cameras", files / "cameras.json", "--mesh", files / "fitted.obj",
                "--out", files / "bad_out", "--masks", bad)
    assert run.returncode == 2 and "photo1.png" in run.stderr and len(run.stderr.strip().splitlines()) == 1
    assert not (files / "bad_out").exists()


def test_cli_one_photo_or_masks_that_leave_nothing_are_exit_2_saying_so(files, tmp_path):
    # Both used to say "no photo sees the mesh ... is it the mesh these cameras were fitted to?"
    from PIL import Image

    data = json.loads((files / "cameras.json").read_text())
    one = tmp_path / "one.json"
    one.write_text(json.dumps({"photos": [dict(data["photos"][0], image=str(files / data["photos"][0]["image"]))]}))
    run = _core("refine", "--cameras", one, "--mesh", files / "fitted.obj", "--out", tmp_path / "out")
    assert run.returncode == 2, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "one.json: 1 photo; refining compares what two photos or more see" in lines[0]
    black = tmp_path / "black"
    black.mkdir()
    for photo in data["photos"]:
        Image.fromarray(np.zeros((photo["height"], photo["width"]), np.uint8)).save(black / photo["image"])
    for command, what in (("refine", "vertex that two photos see"), ("bake", "texel")):
        run = _core(command, "--cameras", files / "cameras.json", "--mesh", files / "fitted.obj",
                    "--out", tmp_path / command, "--masks", black, *(["--size", "64"] if command == "bake" else []))
        assert run.returncode == 2, run.stderr
        lines = run.stderr.strip().splitlines()
        assert len(lines) == 1 and f"black: the masks leave no {what} of the mesh" in lines[0], lines
        assert not (tmp_path / command).exists()
