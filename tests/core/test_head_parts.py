"""The default head's separate parts (issue 15, "Eyes"): eyeballs and the mouth's backing appended
after the skin, rigid eyeballs in a fit, their UV islands baked from photos.

The checks work from the stored mesh's arrays (components, distances, rays), not from what the
generator says it built, except where a test is about the parts file itself."""
import numpy as np
import pytest

from core import generic_head
from core.fitting import fit_and_deform
from core.generic_head import build_generic_head, load_generic_head, load_generic_head_parts
from core.head_parts import parts_if_default_head, place_rigid_parts, read_parts
from core.raycast import first_hits

from head_checks import boundary_loops, faces_of, polygon_areas_2d, vertex_components
from synthetic import align_to_truth, default_head_scene

# What the default head was before issue 15: every binding, shape key and texture made for it
# refers to these vertex, face and UV ids.
SKIN_VERTICES, SKIN_FACES, SKIN_UVS = 14352, 14266, 14767


@pytest.fixture(scope="module")
def stored():
    return load_generic_head()


@pytest.fixture(scope="module")
def parts():
    return load_generic_head_parts()


def _component_ranges(mesh):
    """[(first, count)] of each connected component, in vertex order; each must be contiguous."""
    labels = vertex_components(mesh)
    out = []
    for k in range(labels.max() + 1):
        ids = np.nonzero(labels == k)[0]
        assert ids[-1] - ids[0] + 1 == len(ids), f"component {k} is not a contiguous range of vertices"
        out.append((int(ids[0]), len(ids)))
    return out


def test_the_skin_is_unchanged_and_the_parts_come_after_it(stored, parts):
    mesh, landmarks = stored
    skin = build_generic_head(with_parts=False).mesh
    assert (skin.n_vertices, skin.n_faces, len(skin.uvs)) == (SKIN_VERTICES, SKIN_FACES, SKIN_UVS)
    # numerically the same first vertices, faces and UVs as the skin built alone
    n_corners = skin.face_offsets[-1]
    assert np.abs(mesh.vertices[:SKIN_VERTICES] - skin.vertices).max() <= 1.5e-5
    assert np.abs(mesh.uvs[:SKIN_UVS] - skin.uvs).max() <= 1.5e-7
    assert np.array_equal(mesh.face_offsets[:SKIN_FACES + 1], skin.face_offsets)
    assert np.array_equal(mesh.face_vertices[:n_corners], skin.face_vertices)
    assert np.array_equal(mesh.face_uvs[:n_corners], skin.face_uvs)
    assert max(landmarks.values()) < SKIN_VERTICES
    assert max(generic_head.load_ibug68().values()) < SKIN_VERTICES
    # the faces after the skin's use only the new vertices and new UVs
    assert mesh.face_vertices[n_corners:].min() >= SKIN_VERTICES
    assert mesh.face_uvs[n_corners:].min() >= SKIN_UVS
    # the mesh's components are the skin, two eyeballs and the backing, as the parts file says
    ranges = _component_ranges(mesh)
    assert ranges[0] == (0, SKIN_VERTICES) and parts["n_skin"] == SKIN_VERTICES
    assert ranges[1:] == [(p["first"], p["count"]) for p in parts["parts"]]
    assert [p["name"] for p in parts["parts"]] == ["eyeball_r", "eyeball_l", "mouth_backing"]


def _eyeball(mesh, part):
    first, count = part["first"], part["count"]
    return mesh.vertices[first:first + count]


def _margin(mesh, landmarks, side):
    names = ("eye_outer", "eye_upper_outer", "eye_upper", "eye_upper_inner", "eye_inner",
             "eye_lower_inner", "eye_lower", "eye_lower_outer")
    return mesh.vertices[[landmarks[f"{n}_{side}"] for n in names]]


@pytest.mark.parametrize("side", ["r", "l"])
def test_eyeballs_are_closed_quad_spheres_of_24_mm_behind_the_lids(stored, parts, side):
    mesh, landmarks = stored
    part = next(p for p in parts["parts"] if p["name"] == f"eyeball_{side}")
    ball = _eyeball(mesh, part)
    # a sphere: fit its centre by least squares (|x|^2 = 2 c.x + k), independent of the file's
    A = np.column_stack([2 * ball, np.ones(len(ball))])
    sol, *_ = np.linalg.lstsq(A, np.sum(ball ** 2, axis=1), rcond=None)
    centre = sol[:3]
    radius = np.linalg.norm(ball - centre, axis=1)
    assert np.ptp(radius) < 2e-5 and radius.mean() == pytest.approx(1.2, abs=1e-4)   # 24 mm
    assert np.allclose(centre, part["centre"], atol=1e-4)
    # closed, all quads, wound outward
    first, count = part["first"], part["count"]
    faces = [f for f in faces_of(mesh) if first <= f[0] < first + count]
    assert all(len(f) == 4 for f in faces) and boundary_loops(faces) == []
    tri = np.array([[f[0], f[1], f[2]] for f in faces] + [[f[0], f[2], f[3]] for f in faces])
    v = mesh.vertices
    volume = np.sum(np.einsum("ij,ij->i", v[tri[:, 0]] - centre, np.cross(v[tri[:, 1]] - centre, v[tri[:, 2]] - centre))) / 6
    assert volume == pytest.approx(4 / 3 * np.pi * 1.2 ** 3, rel=0.03)
    # in the opening: between its corners and lids seen from the front, behind the lid margin,
    # on the person's own side (left = +X)
    margin = _margin(mesh, landmarks, side)
    assert np.sign(centre[0]) == (1 if side == "l" else -1)
    assert margin[:, 0].min() < centre[0] < margin[:, 0].max()
    assert margin[:, 2].min() < centre[2] < margin[:, 2].max()
    front = ball[np.argmin(ball[:, 1])]
    assert margin[:, 1].min() - 0.3 < front[1] < margin[:, 1].max(), "the cornea near the lid margin's depth"
    # the lids rest on the globe: their margin is outside it and the only skin inside it is the
    # short tunnel behind the margin (within 0.6 cm of the opening's far end, the boundary loop),
    # which the globe closes
    assert np.linalg.norm(margin - centre, axis=1).min() > 1.2
    skin = mesh.vertices[:SKIN_VERTICES]
    inside = np.nonzero(np.linalg.norm(skin - centre, axis=1) < 1.2)[0]
    loops = boundary_loops(faces_of(mesh)[:SKIN_FACES])
    end = min(loops, key=lambda loop: np.linalg.norm(skin[loop].mean(0) - centre))
    gap = np.linalg.norm(skin[inside][:, None] - skin[end][None], axis=2).min(axis=1)
    assert len(inside) > 0 and gap.max() < 0.6


_OPENING_FEATURES = {
    side: [f"eye_{n}_{side[-1]}" for n in ("outer", "upper_outer", "upper", "upper_inner", "inner",
                                            "lower_inner", "lower", "lower_outer")]
    for side in ("eye_l", "eye_r")}
_OPENING_FEATURES["mouth"] = ["inner_lip_corner_r", "inner_upper_lip_r", "inner_upper_lip_centre",
                              "inner_upper_lip_l", "inner_lip_corner_l", "inner_lower_lip_l",
                              "inner_lower_lip_centre", "inner_lower_lip_r"]


def _opening_samples(vertices, landmarks, opening):
    """Points filling the opening between the lids (or lips): the polygon through its eight
    margin features, densified, and shrunk toward its centre by 0.05 .. 0.95."""
    m = vertices[[landmarks[n] for n in _OPENING_FEATURES[opening]]]
    t = np.linspace(0, 1, 8, endpoint=False)[:, None, None]
    m = (m[None] * (1 - t) + np.roll(m, -1, axis=0)[None] * t).reshape(-1, 3)
    c = m.mean(axis=0)
    return np.concatenate([c + t * (m - c) for t in np.linspace(0.05, 0.95, 6)]), c


def _views(target, distance=40.0):
    """Camera centres around ``target``: yaw -40..40 and pitch -20..20 degrees, from the front."""
    out = []
    for yaw in (-40, -20, 0, 20, 40):
        for pitch in (-20, 0, 20):
            a, b = np.radians(yaw), np.radians(pitch)
            out.append(target + distance * np.array([np.sin(a) * np.cos(b), -np.cos(a) * np.cos(b), np.sin(b)]))
    return out


def _see_through(mesh, landmarks, opening):
    """For each of 15 views, the fraction of rays into the opening that see the head's inside:
    their first hit is a face turned away from the camera (or nothing)."""
    v, tri = mesh.vertices, mesh.triangles()
    pts, c = _opening_samples(v, landmarks, opening)
    normal = np.cross(v[tri[:, 1]] - v[tri[:, 0]], v[tri[:, 2]] - v[tri[:, 0]])
    centroid = v[tri].mean(axis=1)
    near = np.linalg.norm(centroid - c, axis=1) < 4.0
    out = []
    for eye in _views(c):
        facing = np.einsum("ij,ij->i", normal, eye - centroid) > 0
        first = first_hits(eye, pts - eye, v, tri[near])
        front = first_hits(eye, pts - eye, v, tri[near & facing])
        out.append(np.mean(~np.isfinite(first) | (first < front - 1e-6)))
    return np.array(out)


@pytest.fixture(scope="module")
def skin_only():
    return build_generic_head(with_parts=False).mesh


@pytest.mark.parametrize("opening", ["eye_l", "eye_r", "mouth"])
def test_a_new_view_into_the_eyes_and_mouth_sees_no_hole(stored, skin_only, opening):
    """Rays from 15 views (yaw +-40, pitch +-20 degrees) through the opening between the lids: with
    the parts, almost none sees the head's inside; without them (the skin alone) most do.
    Measured: eyes worst 1.8 %, mean 0.4 %; mouth worst 2.9 %, mean 0.5 % (at 40 degrees the rays
    graze the lips' corner); the skin alone 68 % (eyes), 30 % (mouth)."""
    mesh, landmarks = stored
    holes = _see_through(mesh, landmarks, opening)
    without = _see_through(skin_only, landmarks, opening)
    worst, mean = (0.043, 0.007) if opening == "mouth" else (0.027, 0.0057)
    assert holes.max() <= worst and holes.mean() <= mean, holes.round(3)
    assert without.mean() > 0.2, "the check sees a hole where there is one"


def test_parts_uv_islands_lie_outside_the_face_and_skin_islands(stored):
    mesh, _ = stored
    o = mesh.face_offsets
    uv_faces = [mesh.face_uvs[o[f]:o[f + 1]].tolist() for f in range(mesh.n_faces)]
    areas = polygon_areas_2d(mesh.uvs, uv_faces)
    assert np.all(areas > 0)
    parts_uv = mesh.uvs[SKIN_UVS:]
    assert parts_uv[:, 0].min() > generic_head.FACE_U_MAX, "not on the face's island"
    face = generic_head.face_region_faces(mesh)
    assert not face[SKIN_FACES:].any() and face[:SKIN_FACES].sum() > 0.3 * SKIN_FACES
    # the face's faces (u < FACE_U_MAX) keep their 0.677 of the UV square; the parts add 2.1 %
    assert areas[:SKIN_FACES][face[:SKIN_FACES]].sum() == pytest.approx(0.677, abs=0.002)
    assert 0.015 < areas[SKIN_FACES:].sum() < 0.03
    # (no overlap with anything: test_generic_head's UV test checks the whole map)


def test_parts_file_reader_names_the_problem(tmp_path, parts):
    from core.errors import InputError

    bad = tmp_path / "parts.json"
    bad.write_text('{"parts": [{"name": "x", "first": 10, "count": 5, "rigid": true, "features": ["a", "b", "c"]}]}')
    with pytest.raises(InputError, match="outside the mesh's 0..11"):
        read_parts(bad, n_vertices=12)
    bad.write_text('{"parts": [{"name": "x", "first": 0, "count": 5, "rigid": true, "features": ["a"]}]}')
    with pytest.raises(InputError, match="at least 3 features"):
        read_parts(bad)
    assert read_parts(generic_head.GENERIC_HEAD_PARTS, n_vertices=15429)["parts"][0]["first"] == SKIN_VERTICES


def test_the_default_head_is_recognised_in_any_unit_and_place_and_nothing_else(stored, parts):
    mesh, _ = stored
    v = mesh.vertices
    rng = np.random.default_rng(3)
    assert parts_if_default_head(v) == parts
    assert parts_if_default_head(0.01 * v + [1.0, 2.0, 3.0]) == parts          # metres, moved
    assert parts_if_default_head(v[:-1]) is None                               # another count
    squashed = v.copy()
    first = parts["parts"][0]["first"]
    squashed[first:first + 458, 2] *= 0.9                                      # eyeball not a sphere
    assert parts_if_default_head(squashed) is None
    assert parts_if_default_head(rng.normal(size=v.shape)) is None


@pytest.fixture(scope="module")
def fitted():
    """The default head fitted to a synthetic person (a smooth non-rigid warp of the head),
    with and without the rigid parts."""
    scene = default_head_scene(1)
    mesh = (scene.generic_vertices, scene.triangles)
    parts = load_generic_head_parts()
    result, rigid = fit_and_deform(scene.points_file(), mesh, scene.landmarks, rigid_parts=parts)
    _, plain = fit_and_deform(scene.points_file(), mesh, scene.landmarks)
    return scene, parts, result, rigid, plain


def _distances(points, pairs):
    return np.linalg.norm(points[pairs[:, 0]] - points[pairs[:, 1]], axis=1)


def test_after_a_fit_the_eyeballs_are_still_spheres_in_their_openings(fitted):
    scene, parts, result, rigid, plain = fitted
    G = scene.generic_vertices
    rng = np.random.default_rng(0)
    c, Q, d = align_to_truth(result.points3d, scene.points3d)   # the fit's frame onto the person's
    skin_before_rigid = np.abs(rigid[:SKIN_VERTICES] - plain[:SKIN_VERTICES]).max()
    assert skin_before_rigid == 0.0, "the rigid step leaves the skin to the RBF"
    for part in parts["parts"][:2]:
        first, count = part["first"], part["count"]
        pairs = rng.integers(first, first + count, size=(2000, 2))
        pairs = pairs[pairs[:, 0] != pairs[:, 1]]
        ratio = _distances(rigid, pairs) / _distances(G, pairs)
        # rigid with a uniform scale: every distance scaled by the same factor
        assert np.ptp(ratio) < 1e-9 * ratio.mean() and 0.8 < ratio.mean() < 1.25
        # the RBF alone bends it (measured: ratio spread 0.084): the step is what keeps it a sphere
        plain_ratio = _distances(plain, pairs) / _distances(G, pairs)
        assert np.ptp(plain_ratio) > 0.01
        # in the fitted opening: the eyeball's centre, in the person's frame, where the person's
        # eyeball centre is (the person is a smooth warp of the whole head, eyes included);
        # measured 0.05-0.06 cm off (the person's warp bends the eyeball too, which the RBF
        # follows to 0.004 cm: the price of keeping it a sphere)
        centre = (c * Q @ rigid[first:first + count].mean(axis=0)) + d
        truth = scene.true_vertices[first:first + count].mean(axis=0)
        assert np.linalg.norm(centre - truth) < 0.09
        # and between the fitted lids as seen along the eye's axis (x, z within the margin)
        side = part["name"][-1]
        margin = np.array([result.points3d[f"eye_{n}_{side}"] for n in ("outer", "inner", "upper", "lower")])
        fitted_centre = rigid[first:first + count].mean(axis=0)
        to_face = margin.mean(0) - fitted_centre
        across = margin[0] - margin[1]
        assert abs(np.dot(to_face, across / np.linalg.norm(across))) < 0.5 * np.linalg.norm(across)


def test_place_rigid_parts_is_the_similarity_of_the_features():
    """On a hand-made case: a part's features moved by a known similarity carry the part with
    them exactly, whatever the deformed positions say."""
    from core.camera import rodrigues

    rng = np.random.default_rng(5)
    G = rng.normal(size=(20, 3))
    landmarks = {f"f{i}": i for i in range(5)}
    parts = {"parts": [{"name": "p", "rigid": True, "first": 10, "count": 10, "features": list(landmarks)}]}
    R = rodrigues(np.array([0.2, -0.4, 0.3]))
    targets = {n: 1.3 * R @ G[i] + [1.0, 2.0, -1.0] for n, i in landmarks.items()}
    garbage = rng.normal(size=G.shape)
    out, placed = place_rigid_parts(G, garbage, parts, landmarks, targets)
    np.testing.assert_allclose(out[10:], 1.3 * G[10:] @ R.T + [1.0, 2.0, -1.0], atol=1e-9)
    np.testing.assert_array_equal(out[:10], garbage[:10])
    assert placed["p"][0] == pytest.approx(1.3)
    # fewer than 3 of its features fitted: the part keeps the RBF's positions
    out, placed = place_rigid_parts(G, garbage, parts, landmarks, {"f0": targets["f0"], "f1": targets["f1"]})
    np.testing.assert_array_equal(out, garbage) and not placed


IRIS = np.array([0.15, 0.3, 0.7])
SCLERA = np.array([0.85, 0.82, 0.78])


def _eye_texture(parts):
    """A known texture: the skin's band pattern, and on each eyeball's front disc a white with a
    blue iris (UV radius below 0.3 of the disc's: about 20 degrees of the globe's front)."""
    from texture_scenes import band_texture

    discs = [p["uv_front_disc"] for p in parts["parts"] if p["kind"] == "eyeball"]

    def texture(uv):
        out = band_texture(uv)
        for u, v, r in discs:
            rho = np.hypot(uv[..., 0] - u, uv[..., 1] - v) / r
            out = np.where((rho < 1)[..., None], SCLERA, out)
            out = np.where((rho < 0.3)[..., None], IRIS, out)
        return out

    return texture, discs


def _front_cameras(target, yaws, pitch=0.0, size=240, distance=40.0, focal=560.0):
    from core.camera import Camera, look_at

    cams = []
    for yaw in yaws:
        a, b = np.radians(yaw), np.radians(pitch)
        centre = target + distance * np.array([np.sin(a) * np.cos(b), -np.cos(a) * np.cos(b), np.sin(b)])
        R, t = look_at(centre, target)
        cams.append(Camera(R, t, focal, [size / 2.0, size / 2.0], size, size))
    return cams


def _face_triangles(mesh):
    """The unwelded triangles of the front of the face (per-corner UVs become per-vertex): what
    front cameras see of the eyes, lids, nose and mouth (texture_scenes.render takes vertex UVs)."""
    tri, tri_uv = mesh.triangles(), mesh.triangle_uvs()
    c = mesh.vertices[tri].mean(axis=1)
    front = (c[:, 1] < -5.0) & (np.abs(c[:, 0]) < 7.0) & (c[:, 2] > -8.0) & (c[:, 2] < 4.0)
    V = mesh.vertices[tri[front]].reshape(-1, 3)
    return V, np.arange(len(V)).reshape(-1, 3), tri_uv[front].reshape(-1, 2)


@pytest.fixture(scope="module")
def eye_bake(stored, parts):
    from core.texture import bake_texture
    from texture_scenes import render

    mesh, _ = stored
    texture, discs = _eye_texture(parts)
    V, T, UV = _face_triangles(mesh)
    target = np.array([0.0, -8.0, -1.0])
    cams = _front_cameras(target, (-25.0, 0.0, 25.0))
    images = [render(V, T, UV, cam, texture)[0] for cam in cams]
    result = bake_texture(mesh.vertices, mesh.triangles(), mesh.triangle_uvs(), cams, images, size=512,
                          equalise=False)
    return result, texture, discs, (V, T, UV), target, cams


def _disc_texels(size, disc, r_max):
    u, v, r = disc
    c = (np.arange(size) + 0.5) / size
    U, Vv = np.meshgrid(c, 1.0 - c)                   # row 0 = v near 1
    return np.hypot(U - u, Vv - v) < r_max * r


def test_bake_fills_the_eyeballs_uv_discs_with_the_photos_eyes(eye_bake):
    """Photos of the head with a known eye texture, baked by the core (nothing eye-specific): the
    eyeballs' front discs are seen and get the photos' iris and sclera colours where the photos
    show the eyeball. Measured: iris texels all covered, mean colour off by at most 0.004 per
    channel; the sclera the photos show (pixels 3 px inside the lids), 0.001-0.004. Texels of the
    disc under the lids, which no photo shows, get colours near the lids' (not checked here)."""
    from texture_scenes import render

    result, texture, discs, (V, T, UV), _, _ = eye_bake
    S = result.texture.shape[0]
    for disc in discs:
        iris = _disc_texels(S, disc, 0.2)
        assert result.coverage[iris].min() > 0, "every iris texel is seen by some photo"
        err = np.abs(result.texture[iris].mean(axis=0) - IRIS)
        assert err.max() < 0.01, err
    # the sclera where a photo sees it: the UVs the renderer shows in the disc, away from the lids
    errors = []
    for cam in result_cameras(eye_bake):
        uv_image, hit = render(V, T, UV, cam, lambda uv: np.concatenate([uv, np.zeros_like(uv[..., :1])], -1))
        for u, v, r in discs:
            rho = np.hypot(uv_image[..., 0] - u, uv_image[..., 1] - v) / r
            on = hit & (rho < 1)
            inner = on.copy()
            for dy in range(-3, 4):
                for dx in range(-3, 4):
                    inner &= np.roll(np.roll(on, dy, 0), dx, 1)
            sclera = inner & (rho > 0.35)
            uv = uv_image[sclera][:, :2]
            col = np.clip((uv[:, 0] * S).astype(int), 0, S - 1)
            row = np.clip(((1 - uv[:, 1]) * S).astype(int), 0, S - 1)
            if sclera.sum() > 20:
                errors.append(np.abs(result.texture[row, col].mean(axis=0) - SCLERA).max())
    print("sclera errors", np.round(errors, 4))
    assert len(errors) >= 4 and max(errors) < 0.006


def result_cameras(eye_bake):
    return eye_bake[5]


def test_a_new_view_shows_the_baked_eyes(eye_bake):
    """The fitted-head view problem of issue 15 on known geometry: render a view between the
    photos with the baked map; around the eyes it matches the truth. Measured: 22.6 dB over the
    eye boxes (the error is along the lids' edges and the corners, where the new view sees
    parts of the globe the photos hardly show; a stricter bake depth tolerance, 0.001 instead of
    0.005, does not help: 20.6 dB); the same view with the eyeballs removed from the render:
    7.8 dB (the hole shows the black background)."""
    from texture_scenes import psnr, render

    result, texture, discs, (V, T, UV), target, _ = eye_bake
    baked = result.texture

    def lookup(uv):
        S = baked.shape[0]
        col = np.clip((uv[..., 0] * S).astype(int), 0, S - 1)
        row = np.clip(((1 - uv[..., 1]) * S).astype(int), 0, S - 1)
        return baked[row, col]

    cam = _front_cameras(target, (12.0,), pitch=8.0)[0]
    truth, _ = render(V, T, UV, cam, texture)
    got, _ = render(V, T, UV, cam, lookup)
    eyes = [np.asarray(p) for p in (cam.project(np.array([[-2.7, -8.9, 0.1], [2.7, -8.9, 0.1]])))]
    box = np.zeros(truth.shape[:2], dtype=bool)
    for x, y in eyes[0] if eyes[0].ndim == 2 else eyes:
        box[int(y) - 10:int(y) + 10, int(x) - 22:int(x) + 22] = True
    quality = psnr(got, truth, box)
    # without the eyeballs (their triangles: UVs in the parts' islands, u > 0.79, v 0.50-0.73)
    tri_uv = UV.reshape(-1, 3, 2)
    keep = ~((tri_uv[:, :, 0].min(axis=1) > 0.79) & (np.abs(tri_uv[:, :, 1].mean(axis=1) - 0.615) < 0.11))
    holes, _ = render(V, T[keep], UV, cam, texture)
    print(f"new view around the eyes: {quality:.1f} dB; without eyeballs {psnr(holes, truth, box):.1f} dB")
    assert quality > 20
    assert psnr(holes, truth, box) < quality - 8


def _sphere_spread(points):
    """Relative spread of the distances from the least-squares sphere's centre."""
    x = points - points.mean(axis=0)
    sol = np.linalg.lstsq(np.column_stack([2 * x, np.ones(len(x))]), np.sum(x ** 2, axis=1), rcond=None)[0]
    r = np.linalg.norm(x - sol[:3], axis=1)
    return np.ptp(r) / r.mean()


def test_fit_command_keeps_the_default_heads_eyeballs_rigid_and_reads_parts(tmp_path, parts):
    """``python -m core fit`` on the default head (here a copy of it, not the stored path) keeps
    its eyeballs spheres; ``--parts`` names another parts file; a bad one exits 2 with one line."""
    from core.obj import read_obj
    from test_fit_cli import run_fit

    scene = default_head_scene(1)
    paths = scene.write(tmp_path / "in")
    result = run_fit(paths, tmp_path / "out")
    assert result.returncode == 0, result.stderr
    fitted = read_obj(tmp_path / "out" / "fitted.obj").vertices
    for p in parts["parts"][:2]:
        assert _sphere_spread(fitted[p["first"]:p["first"] + p["count"]]) < 1e-4
    # an empty parts file: nothing rigid, the RBF bends the eyeballs (measured spread 0.08)
    empty = tmp_path / "none.json"
    empty.write_text('{"parts": []}')
    result = run_fit(paths, tmp_path / "out2", "--parts", str(empty))
    assert result.returncode == 0, result.stderr
    bent = read_obj(tmp_path / "out2" / "fitted.obj").vertices
    assert _sphere_spread(bent[parts["parts"][0]["first"]:parts["parts"][0]["first"] + 458]) > 0.01
    # ``--parts none`` says the same without a file
    result = run_fit(paths, tmp_path / "out4", "--parts", "none")
    assert result.returncode == 0, result.stderr
    bent = read_obj(tmp_path / "out4" / "fitted.obj").vertices
    assert _sphere_spread(bent[parts["parts"][0]["first"]:parts["parts"][0]["first"] + 458]) > 0.01
    bad = tmp_path / "bad.json"
    bad.write_text('{"parts": [{"name": "x", "first": 99999, "count": 5}]}')
    result = run_fit(paths, tmp_path / "out3", "--parts", str(bad))
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1
    assert "bad.json" in result.stderr and "outside the mesh" in result.stderr
    assert not (tmp_path / "out3").exists()
