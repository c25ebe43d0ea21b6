"""The paper's view-dependent texture mapping in Blender (issue 15): the material built by
``facesynth.bake_texture(view_dependent="ON")`` on the session's photographed person, rendered
with Cycles (emission, Standard view transform, box filter of one pixel, linear EXR) from
views *between* the photos, against the blend predicted here from the core's own
``core.view_dependent.view_weights`` (the seed's V^k, the independent truth of the node tree)
and the bake's per-photo images:

    C = (sum_k m^k V^k C^k + max(0, m0 - W) B) / max(W, m0),  W = sum_k m^k V^k,

m^k the per-photo weight image and C^k the per-photo texture at the pixel's UV (a UV pass of
the same camera), B the view-independent texture, V^k = view_weights(d, d^k) with d toward the
camera through the pixel and d^k toward each fitted camera from the head's centre, both in the
head's object space. Moving and turning the head with the camera keeps the picture."""
import itertools

import numpy as np
import pytest

import bpy
import mathutils

from pixel_values import image_rgba, linear as srgb_to_linear
from workflow_scene import H, W, addon, cycles_settings, key_vertices, run_fit

pytestmark = pytest.mark.shared_data

SET = "FaceSynth Head neutral"
RES = 64
w, h = W // 4, H // 4


def bilinear(rgba, uv):
    """Blender's Linear image interpolation at ``uv`` (n, 2): texel centres at (i + 0.5) / S."""
    S_y, S_x = rgba.shape[:2]
    x = np.clip(uv[:, 0] * S_x - 0.5, 0, S_x - 1)
    y = np.clip(uv[:, 1] * S_y - 0.5, 0, S_y - 1)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    x1, y1 = np.minimum(x0 + 1, S_x - 1), np.minimum(y0 + 1, S_y - 1)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    return ((rgba[y0, x0] * (1 - fx) + rgba[y0, x1] * fx) * (1 - fy) +
            (rgba[y1, x0] * (1 - fx) + rgba[y1, x1] * fx) * fy)


@pytest.fixture(scope="module")
def baked(project):
    scene, head = run_fit(project)
    assert bpy.ops.facesynth.bake_texture(resolution=RES, view_dependent="ON") == {"FINISHED"}
    names = project["names"]
    mat = scene.facesynth.photo_set.material
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    out = next(n for n in nodes if n.type == "OUTPUT_MATERIAL")
    emission = nodes.new("ShaderNodeEmission")
    links.new(emission.outputs["Emission"], out.inputs["Surface"])
    uv_node = next(n for n in nodes if n.type == "UVMAP")
    group = next(n for n in nodes if n.type == "GROUP")
    uv_pass = nodes.new("ShaderNodeVectorMath")       # (u, v, 1): the third channel is coverage
    uv_pass.operation = "ADD"
    links.new(uv_node.outputs["UV"], uv_pass.inputs[0])
    uv_pass.inputs[1].default_value = (0.0, 0.0, 1.0)
    cycles_settings(scene, samples=1)   # one camera ray a pixel: the UV pass sees the same points
    scene.render.image_settings.file_format = "OPEN_EXR"   # linear: the colours as computed
    scene.render.image_settings.color_depth = "32"
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = w, h, 100
    camera = bpy.data.objects.new("Probe", bpy.data.cameras.new("Probe"))
    scene.collection.objects.link(camera)
    camera.data.sensor_fit, camera.data.lens = "HORIZONTAL", 50.0
    scene.camera = camera
    # The truth's inputs, from the fit (not from the node tree): the photo directions in the head's
    # object space and world up there.
    centre = key_vertices(head).mean(axis=0)
    D = []
    for name in names:
        photo = scene.facesynth.photos[name]
        R, t = np.array(photo.fit_R).reshape(3, 3), np.array(photo.fit_t)
        D.append(-R.T @ t - centre)
    D = np.array(D) / np.linalg.norm(D, axis=1, keepdims=True)
    up = np.linalg.inv(np.array(head.matrix_world)[:3, :3]) @ np.array([0.0, 0.0, 1.0])
    return {"scene": scene, "head": head, "names": names, "links": links, "emission": emission,
            "uv_pass": uv_pass.outputs["Vector"], "group": group, "camera": camera, "D": D, "up": up / np.linalg.norm(up),
            "centre": centre, "folder": project["folder"]}


def place_camera(b, view_object, distance=70.0):
    """The probe camera ``distance`` cm from the head's centre along the object-space direction
    ``view_object``, looking at the centre."""
    M = np.array(b["head"].matrix_world)
    centre = M[:3, :3] @ b["centre"] + M[:3, 3]
    view = M[:3, :3] @ view_object
    view /= np.linalg.norm(view)
    up = M[:3, :3] @ b["up"]
    z = view                                 # the camera looks along its -Z, toward the head
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([x, np.cross(z, x), z])   # upright: the head's up is the picture's
    pose[:3, 3] = centre + distance * view
    b["camera"].matrix_world = mathutils.Matrix(pose.tolist())
    bpy.context.view_layer.update()


def render(b, socket, name):
    """Render the probe camera with ``socket`` as the emission colour: (h, w, 3), top row first."""
    b["links"].new(socket, b["emission"].inputs["Color"])
    path = b["folder"] / f"{name}.exr"
    b["scene"].render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    image = bpy.data.images.load(str(path))
    rgb = image_rgba(image)[::-1, :, :3]
    bpy.data.images.remove(image)
    return rgb


def toward_camera(b):
    """(h, w, 3) unit directions from the surface toward the camera through each pixel (Cycles'
    Incoming), in the head's object space, from the camera's own data."""
    camera = b["camera"]
    f = camera.data.lens / camera.data.sensor_width * w
    ys, xs = np.mgrid[0:h, 0:w] + 0.5
    rays = np.stack([(xs - w / 2) / f, -(ys - h / 2) / f, -np.ones_like(xs)], axis=-1) @ \
        np.array(camera.matrix_world)[:3, :3].T
    to_object = np.linalg.inv(np.array(b["head"].matrix_world)[:3, :3])
    toward = -rays @ to_object.T
    return toward / np.linalg.norm(toward, axis=-1, keepdims=True)


def interior(face, uv, tolerance=0.25 / RES):
    """Pixels of ``face`` whose four neighbours are on it too (no silhouette mix) and whose UV is
    within ``tolerance`` of their neighbours' mean (not across a UV seam, where the pixel's mean
    UV is a point of neither side)."""
    mean = (uv[:-2, 1:-1] + uv[2:, 1:-1] + uv[1:-1, :-2] + uv[1:-1, 2:]) / 4.0
    smooth = np.zeros_like(face)
    smooth[1:-1, 1:-1] = np.abs(uv[1:-1, 1:-1, :2] - mean[..., :2]).max(axis=-1) < tolerance
    inner = face & smooth
    inner[1:] &= face[:-1]
    inner[:-1] &= face[1:]
    inner[:, 1:] &= face[:, :-1]
    inner[:, :-1] &= face[:, 1:]
    inner[[0, -1]] = False
    inner[:, [0, -1]] = False
    return inner


def predicted(b, uv, toward, flat=None):
    """The blend per pixel from view_weights and the bake's images (``flat``: the photos'
    textures replaced by these (K, 3) colours and the blended one by black)."""
    view_weights = addon("core.view_dependent").view_weights
    V = np.array([view_weights(d, b["D"], up=b["up"]) for d in toward])
    m = np.stack([bilinear(image_rgba(bpy.data.images[f"{SET} Weight {n}"]), uv)[:, 0]
                  for n in b["names"]], axis=1)
    if flat is None:
        C = np.stack([srgb_to_linear(bilinear(image_rgba(bpy.data.images[f"{SET} Texture {n}"]), uv)[:, :3])
                      for n in b["names"]], axis=1)
        B = srgb_to_linear(bilinear(image_rgba(bpy.data.images[f"{SET} Texture"]), uv)[:, :3])
    else:
        C, B = np.broadcast_to(flat, (len(uv),) + flat.shape), np.zeros((len(uv), 3))
    mv = m * V
    total = mv.sum(axis=1)
    soft = 0.1   # m0, the core bake's default soft_weight
    return ((mv[..., None] * C).sum(axis=1) + np.maximum(soft - total, 0.0)[:, None] * B) / \
        np.maximum(total, soft)[:, None], V


def between_views(D):
    """Object-space view directions between the photos (front, left, right = D[0], D[1], D[2]):
    halfway front-left, a third of the way front-right and raised, two thirds front-left."""
    def unit(v):
        return v / np.linalg.norm(v)
    return {"front_left_half": unit(D[0] + D[1]),
            "front_right_third_raised": unit(2 * D[0] + D[2] + 0.15 * np.array([0.0, 1.0, 0.0])),
            "front_left_two_thirds": unit(D[0] + 2 * D[1])}


def flat_inputs(b):
    """Unlink the photos' textures from the group and give photo k the k-th primary colour and
    the blended texture black: the picture is then the weights sum_k m^k V^k e_k / max(W, m0).
    Returns the function that links them back."""
    node, links = b["group"], b["links"]
    undo = []
    for k, name in enumerate(["Blended"] + [f"Photo {k}" for k in range(len(b["names"]))]):
        socket = node.inputs[name]
        for link in list(socket.links):
            undo.append((link.from_socket, socket))
            links.remove(link)
        colour = np.zeros(4)
        colour[3] = 1.0
        if k:
            colour[k - 1] = 1.0
        socket.default_value = tuple(colour)

    def restore():
        for source, socket in undo:
            links.new(source, socket)
    return restore


def measure(b, key, view):
    """Render at the object-space view ``view``: errors (n,) of the real blend, errors (n,) of the
    flat-colour blend (the weights alone), V (n, K), the face's pixels and which of them look
    from inside the photos' spherical triangle."""
    place_camera(b, view)
    uv = render(b, b["uv_pass"], f"vd_uv_{key}")
    rgb = render(b, b["group"].outputs["Color"], f"vd_{key}")
    restore = flat_inputs(b)
    flat = render(b, b["group"].outputs["Color"], f"vd_flat_{key}")
    restore()
    # Only pixels all of whose samples are this material (not the eyes', the lashes' or the
    # background), away from the silhouette.
    face = interior(uv[..., 2] > 0.999, uv)
    toward = toward_camera(b)[face]
    expected, V = predicted(b, uv[face][:, :2], toward)
    expected_flat, _ = predicted(b, uv[face][:, :2], toward, flat=np.eye(3))
    # Pixels whose direction lies in a spherical triangle of the three photos (the seed's rule
    # above or below the ring; here a sliver, as the cameras are nearly on one circle).
    corners = b["D"]
    in_triangle = (toward @ np.linalg.inv(corners.T).T).min(axis=1) >= 0
    if key == "front_left_half":
        cells = addon("core.view_dependent").view_cells(b["D"], up=b["up"])
        print("cells", len(cells["triangles"]), len(cells["pairs"]))
    return (np.abs(rgb[face] - expected).max(axis=-1), np.abs(flat[face] - expected_flat).max(axis=-1),
            V, face, in_triangle)


def test_the_photos_are_blended_by_the_papers_weights_at_views_between_them(baked):
    b = baked
    errors, triangle_pixels = {}, 0
    for key, view in between_views(b["D"]).items():
        error, error_flat, V, face, in_triangle = measure(b, key, view)
        assert face.sum() > 800, face.sum()
        assert np.mean((V > 0.1).sum(axis=1) >= 2) > 0.9   # between photos: two share most pixels
        errors[key] = (float(error_flat.max()), float(error.max()))
        triangle_pixels += int(in_triangle.sum())
    print("largest differences (weights alone, real textures):", errors, "triangle pixels:", triangle_pixels)
    # Measured (linear colour, over the ~900 face pixels of each view, one camera ray a pixel):
    # the weights alone (photos as flat primaries) at most 0.52e-5 / 3.77e-5 / 0.78e-5 (the
    # views in between_views' order), the real textures at most 2.8e-6 / 5.3e-6 / 3.8e-6:
    # float32 rounding, nodes against the core in float64. 16 pixels use the triangle rule.
    # (1.23e-5 / 2.13e-5 / 0.78e-5 flat before the bake's feather stopped at the texels the face
    # hides, which changed the weights next to the eyes, nostrils and lips.)
    for key, (flat, real) in errors.items():
        assert flat < 5.6e-5 and real < 8e-6, (key, errors[key])
    assert triangle_pixels > 5


def test_moving_and_turning_the_head_keeps_the_picture_of_the_same_view(baked):
    """The blend lives in the head's object space: the head turned 50 degrees about the world's
    up and moved, the camera with it, gives the same picture (photos as flat primaries, so any
    change of weights shows). Directions in world space would pick other photos."""
    b = baked
    head = b["head"]
    view = between_views(b["D"])["front_left_half"]
    place_camera(b, view)
    restore = flat_inputs(b)
    try:
        before = render(b, b["group"].outputs["Color"], "vd_before_move")
        uv_before = render(b, b["uv_pass"], "vd_uv_before_move")
        saved = head.matrix_world.copy()
        head.matrix_world = mathutils.Matrix.Translation((12.0, -30.0, 5.0)) @ \
            mathutils.Matrix.Rotation(np.radians(50.0), 4, "Z") @ saved
        bpy.context.view_layer.update()
        place_camera(b, view)
        after = render(b, b["group"].outputs["Color"], "vd_after_move")
        uv_after = render(b, b["uv_pass"], "vd_uv_after_move")
    finally:
        head.matrix_world = saved
        bpy.context.view_layer.update()
        restore()
    face = (uv_before[..., 2] > 0.5) & (uv_after[..., 2] > 0.5)
    assert face.sum() > 800, face.sum()
    assert np.median(np.sort(before[face], axis=-1)[:, -2]) > 0.2   # two photos share the view
    assert np.abs(uv_after[face] - uv_before[face]).max() < 1.2e-5  # the same points of the face
    difference = np.abs(after[face] - before[face]).max(axis=-1)
    # Measured: at most 3.5e-4 (the moved surface's hit points round differently: UVs within
    # 8.2e-6, and the weight images are steep at the photos' visibility edges).
    assert difference.max() < 5.2e-4, difference.max()


def test_the_weight_maps_are_saved_beside_the_blend_and_come_back_on_reopening(project, tmp_path):
    """A saved .blend: each photo's weight map m^k goes to a 16-bit PNG next to it and reopens
    as the same float, Non-Color weights in the material."""
    scene, head = run_fit(project)
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "head.blend"))
    assert bpy.ops.facesynth.bake_texture(resolution=32, view_dependent="ON") == {"FINISHED"}
    names = project["names"]
    before = {n: image_rgba(bpy.data.images[f"{SET} Weight {n}"])[..., 0] for n in names}
    assert all(0.3 < (m > 0).mean() < 0.8 and m.max() <= 1.0 for m in before.values())
    bpy.ops.wm.save_mainfile()
    png = tmp_path / "facesynth_Head_neutral_texture_front_weight.png"
    assert png.is_file() and png.read_bytes()[24] == 16   # the PNG header's bit depth
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "head.blend"))
    group = bpy.context.scene.facesynth.photo_set.view_group
    node = next(n for n in bpy.context.scene.facesynth.photo_set.material.node_tree.nodes if n.type == "GROUP")
    assert node.node_tree == group
    for n in names:
        image = bpy.data.images[f"{SET} Weight {n}"]
        assert image.colorspace_settings.name == "Non-Color" and image.packed_file is None
        # 16 bits: within half a step of 1/65535
        assert np.abs(image_rgba(image)[..., 0] - before[n]).max() < 1e-5, n


def test_the_node_tree_is_the_seeds_rule_over_the_whole_sphere_of_views(installed, tmp_path):
    """Every branch of the rule (spherical triangles, obtuse ones, bracketing pairs, the nearest
    photo outside their range) for eight photo directions around, above and below a head (two
    of them 5 degrees apart): the
    group on a sphere rendered from its centre by an equirectangular camera, so the pixels look
    in every direction. One pass emits the shading point's object-space view direction d, the
    others the weights of photos 3 at a time; view_weights(d) is the truth."""
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    materials = addon("facesynth_addon.services.materials")
    vd = addon("core.view_dependent")
    az = np.radians([-90.0, -35.0, 20.0, 80.0, -50.0, 40.0, 10.0, 24.0])
    el = np.radians([5.0, 2.0, 6.0, 0.0, -25.0, -30.0, 60.0, 9.0])
    D = np.column_stack([np.sin(az) * np.cos(el), -np.cos(az) * np.cos(el), np.sin(el)])
    cells = vd.view_cells(D)
    group = materials.view_blend_group(cells)
    bpy.ops.mesh.primitive_uv_sphere_add(segments=64, ring_count=32, radius=10.0)
    sphere = bpy.context.active_object
    sphere.rotation_euler = (0.3, -0.2, 0.7)   # object space is not world space
    mat = bpy.data.materials.new("Probe")
    sphere.data.materials.append(mat)
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    emission = nodes.new("ShaderNodeEmission")
    links.new(emission.outputs["Emission"], out.inputs["Surface"])
    node = nodes.new("ShaderNodeGroup")
    node.node_tree = group
    node.inputs["Blended"].default_value = (0.0, 0.0, 0.0, 1.0)
    for k in range(len(D)):
        node.inputs[f"Weight {k}"].default_value = 1.0
    geo = nodes.new("ShaderNodeNewGeometry")
    to_object = nodes.new("ShaderNodeVectorTransform")
    to_object.vector_type, to_object.convert_from, to_object.convert_to = "VECTOR", "WORLD", "OBJECT"
    links.new(geo.outputs["Incoming"], to_object.inputs["Vector"])
    camera = bpy.data.objects.new("Pano", bpy.data.cameras.new("Pano"))
    scene.collection.objects.link(camera)
    camera.data.type = "PANO"
    camera.data.panorama_type = "EQUIRECTANGULAR"
    scene.camera = camera
    cycles_settings(scene, samples=1)
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = 64, 32, 100

    def render_pass(socket, name):
        links.new(socket, emission.inputs["Color"])
        scene.render.filepath = str(tmp_path / f"{name}.exr")
        bpy.ops.render.render(write_still=True)
        image = bpy.data.images.load(scene.render.filepath)
        rgb = image_rgba(image)[..., :3].reshape(-1, 3)
        bpy.data.images.remove(image)
        return rgb

    d = render_pass(to_object.outputs["Vector"], "direction")   # unit: Incoming is
    rendered = []
    for first in range(0, len(D), 3):
        for k in range(len(D)):
            colour = np.zeros(4)
            colour[3] = 1.0
            if first <= k < first + 3:
                colour[k - first] = 1.0
            node.inputs[f"Photo {k}"].default_value = tuple(colour)
        rendered.append(render_pass(node.outputs["Color"], f"weights_{first}"))
    rendered = np.concatenate(rendered, axis=1)[:, :len(D)]
    expected = np.array([vd.view_weights(v, D) for v in d])
    error = np.abs(rendered - expected).max(axis=1)
    rules = np.array([rule(v / np.linalg.norm(v), D) for v in d], dtype=object)
    other = rules == "pair_or_nearest"
    rules[other] = np.where((expected[other] > 0).sum(axis=1) == 1, "nearest", "pair")
    shares = {r: float(np.mean(rules == r)) for r in ("triangle", "obtuse", "pair", "nearest")}
    print("sphere: cells", len(cells["triangles"]), len(cells["pairs"]), "nodes", len(group.nodes), shares,
          "largest", error.max())
    # Measured: at most 4.5e-6 over the 2048 directions (float32 nodes against float64; 1.3e-5
    # at 96 x 48), with 10 triangles and 7 pairs in 416 nodes; the pixels by rule: triangle
    # 31.3 %, obtuse 0.6 %, pair 3.9 %, nearest 64.2 % (far above or below the ring, behind).
    assert error.max() < 6.8e-6, error.max()
    assert all(share > 0 for share in shares.values()), shares


def rule(d, D):
    """Which branch of view_weights decides direction d (written out from its docstring)."""
    best = None
    for corners in itertools.combinations(range(len(D)), 3):
        M = D[list(corners)].T
        if abs(np.linalg.det(M)) < 1e-3 or np.linalg.solve(M, d).min() < -1e-12:
            continue
        dots = [D[i] @ D[j] for i, j in itertools.combinations(corners, 2)]
        if best is None or -min(dots) < best[0]:
            best = (-min(dots), corners, max(dots))
    if best is not None:
        _, corners, s = best
        return "triangle" if max(D[k] @ d - s for k in corners) > 0 else "obtuse"
    return "pair_or_nearest"
