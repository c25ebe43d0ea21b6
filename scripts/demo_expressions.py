"""The demo's expressions (issue 12): the subject's own expressions captured from their photos,
blended in shape and texture, animated and exported, checked against the truth.

The default head has no expressions of its own, so the subject's are displacement fields on it
(``demo_geometry.expression_fields``: a smile, a jaw drop, a brow raise), kept as shape keys
"true <name>" of the subject object, which only the renders see. Each expression is one photo
session: the subject's head turned and moved (``demo_geometry.head_motion``: 4-8 degrees, 1-2 cm)
and photographed from three viewpoints with small Cycles renders; the clicks are the moved
expression's feature vertices projected by the true cameras plus noise. The capture then gets
only the photos and the clicks, through the add-on's operators as a batch script runs them:
``facesynth.add_photo_set``, ``import_photos``, ``import_points``, ``capture_expression``,
``bake_texture``; then ``expression_material`` (the driven texture blend), the animation
operators (``key_expression``, ``key_transition``, ``key_mix``) and ``export_gltf``.

Checked (``demo.check``): per expression, issue 11's benchmark measure, the median error over
the vertices the expression moves by more than 1 mm of (captured - fitted neutral), brought into
the subject's frame by the neutral fit's similarity only, against (true - true neutral).
"""
import json
import os
import struct
import time

import numpy as np

import demo_geometry as geo
from demo_draw import side_by_side
from demo_ops import Unavailable, log, move_to, operator

EXTENSION = "bl_ext.user_default.facesynth"

TRUTH = "FaceSynth demo: subject and true cameras"
PICTURES = "FaceSynth demo: expression pictures"
#: The session views: the front and both three-quarters of the neutral's rig, each azimuth
#: moved by up to 3 degrees (the photographer does not stand on the same spot twice).
SESSION_VIEWS = ("front", "left_three_quarter", "right_three_quarter")
MOVING_MM = 1.0
#: Median error (mm) over the vertices an expression truly moves by more than 1 mm; exit 1
#: beyond. Measured by ``make demo`` (seed 1998; neutral 5 photos 600x800, sessions 3 photos
#: 300x400 at 4 samples, clicks with 0.5 px noise, the neutral's 1 px in mm): smile 0.575 mm
#: (its median true motion 2.37 mm), jaw_open 1.140 (7.58), brow_raise 0.634 (1.60); the limits
#: are about 2x those, each below the expression's own median motion (what capturing no
#: expression at all would score).
LIMIT_MOVING_MM = {"smile": 1.2, "jaw_open": 2.3, "brow_raise": 1.3}
LIMIT_NOTE = ("about 2x the median errors measured by make demo (smile 0.575, jaw_open 1.140, brow_raise 0.634 mm), "
              "each below the expression's median true motion (2.37, 7.58, 1.60 mm)")
#: The blend frame's render against the texture blend computed from the photo sets' bakes, in
#: 8-bit steps: the issue's 2/255, held by 90 % of the face-on pixels where the blend differs
#: from the neutral by more than 2/255 (measured: median 0.66, 90th percentile about 1.3).
LIMIT_TEXEL_8BIT = 2.0
#: The animation: 96 frames through the three expressions (24 fps: 4 s).
FRAME_END = 96
BLEND_FRAME = 67      # half-way through the brow raise -> smile transition: 50 % each


def _true_key_name(name):
    return f"true {name}"


def _mesh_key_coordinates(obj, name):
    block = obj.data.shape_keys.key_blocks[name]
    co = np.empty(len(block.data) * 3, dtype=np.float32)
    block.data.foreach_get("co", co)
    return co.reshape(-1, 3).astype(np.float64)


def _add_true_expressions(demo, fields):
    """The subject's expressions as shape keys "true <name>" of the subject object (value 0)."""
    obj = demo.subject["obj"]
    if obj.data.shape_keys is None:
        obj.shape_key_add(name="Basis", from_mix=False)
    truth = {}
    for name, field in fields.items():
        key = obj.data.shape_keys.key_blocks.get(_true_key_name(name)) or \
            obj.shape_key_add(name=_true_key_name(name), from_mix=False)
        shape = demo.subject["vertices"] + field
        key.data.foreach_set("co", shape.astype(np.float32).ravel())
        key.value = 0.0
        truth[name] = shape
    obj.data.update()
    return truth


def _show_true(demo, values):
    for block in demo.subject["obj"].data.shape_keys.key_blocks[1:]:
        block.value = values.get(block.name[len("true "):], 0.0)


def _session(demo, name, shape, motion, folder):
    """Photograph the subject with expression ``name`` (its vertices ``shape``) and the head
    moved by ``motion`` (R, t); write the photos and points.json into ``folder``."""
    import bpy
    from mathutils import Matrix

    import demo_render

    scene = bpy.context.scene
    head, subject = demo.head, demo.subject
    R_m, t_m = motion
    width, height = demo.args.expression_width, demo.args.expression_height
    focal_px = demo.args.focal_mm / demo_render.SENSOR_WIDTH_MM * width
    noise_px = demo.args.noise_px * width / demo.args.width        # the same noise in mm as the neutral's
    samples = demo.args.expression_samples
    demo_render.setup_cycles(scene, samples=samples, width=width, height=height)
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = R_m, t_m
    subject["obj"].matrix_world = Matrix(M.tolist())
    _show_true(demo, {name: 1.0})
    target = R_m @ demo.target + t_m
    names = list(head["landmarks"])
    indices = np.array([head["landmarks"][n] for n in names])
    positions = shape[indices]                                   # head frame
    occluders = demo_render.occluders([(shape, head["skin_offsets"], head["skin_corners"])] + subject["eye_arrays"])
    tolerance = 2.0 / head["unit_mm"]
    views = {v[0]: v for v in geo.VIEWS}
    entries, seconds = [], 0.0
    folder.mkdir(parents=True, exist_ok=True)
    for view in SESSION_VIEWS:
        _, azimuth, elevation = views[view]
        azimuth += float(demo.rng.uniform(-3.0, 3.0))
        camera = geo.orbit_camera(target, demo.distance, azimuth, elevation, focal_px, width, height)
        cam_obj = demo_render.blender_camera(f"FaceSynth true camera {name} {view}", camera,
                                             clip_end=demo.distance * 10)
        move_to(TRUTH, [cam_obj])
        path = folder / f"{view}.png"
        started = time.perf_counter()
        demo_render.render(scene, cam_obj, path, [subject["obj"], *subject["eyes"]])
        seconds += time.perf_counter() - started
        # The same camera as it sees the unmoved head: X_world = R_m X + t_m.
        in_head = dict(camera, R=camera["R"] @ R_m, t=camera["R"] @ t_m + camera["t"])
        pixels, depth = geo.project(in_head, positions)
        centre = -in_head["R"].T @ in_head["t"]
        keep = occluders.visible(centre, positions, tolerance) & (depth > 0) & np.all(pixels >= 0, axis=1) & \
            (pixels[:, 0] < width) & (pixels[:, 1] < height)
        clicks = geo.noisy_clicks(pixels[keep], noise_px, demo.rng)
        entries.append({"image": path.name, "width": width, "height": height, "focal_mm": demo.args.focal_mm,
                        "sensor_width_mm": demo_render.SENSOR_WIDTH_MM,
                        "points": {n: [round(float(x), 3), round(float(y), 3)]
                                   for n, (x, y) in zip(np.array(names)[keep], clicks)}})
    subject["obj"].matrix_world = Matrix(np.eye(4).tolist())
    _show_true(demo, {})
    points = folder / "points.json"
    points.write_text(json.dumps({"photos": entries}, indent=1) + "\n")
    log(f"  photographed {name}: {len(entries)} photos ({width}x{height}, {samples} samples) in {seconds:.1f} s")
    return points, [e["image"] for e in entries], {e["image"]: len(e["points"]) for e in entries}


def stage_expressions(demo):
    """Define, photograph, capture and bake the subject's expressions; check them."""
    import bpy

    if demo.fitted is None or getattr(demo, "similarity", None) is None:
        raise Unavailable("needs the fit and its evaluation")
    for needed in ("add_photo_set", "capture_expression"):
        if not hasattr(bpy.types, f"FACESYNTH_OT_{needed}"):
            raise Unavailable(f"facesynth.{needed} does not exist")
    head, subject, fitted_obj = demo.head, demo.subject, demo.fitted["obj"]
    unit_mm = head["unit_mm"]
    # The fields are the default head's (its features' positions), moved onto the subject.
    fields = geo.expression_fields(head["vertices"], head["anchors"], unit_mm)
    truth = _add_true_expressions(demo, fields)
    demo.expression_truth = truth
    settings = bpy.context.scene.facesynth
    results, checks = {}, {}
    for name in geo.EXPRESSIONS:
        R_m, t_m, angle, shift = geo.head_motion(demo.rng, demo.target, unit_mm)
        folder = demo.out / "expressions" / name
        points, files, clicks = _session(demo, name, truth[name], (R_m, t_m), folder)
        operator("add_photo_set", name=name)
        operator("import_photos", directory=str(folder) + os.sep, files=[{"name": f} for f in files],
                 focal_mm=demo.args.focal_mm, sensor_width_mm=36.0)
        bpy.context.view_layer.objects.active = head["obj"]
        operator("import_points", filepath=str(points))
        started = time.perf_counter()
        operator("capture_expression")
        capture_s = time.perf_counter() - started
        started = time.perf_counter()
        operator("bake_texture", resolution=demo.args.expression_texture_size, object=fitted_obj.name,
                 pack="PACK", view_dependent="OFF")
        bake_s = time.perf_counter() - started
        photo_set = settings.head.facesynth.photo_sets[name]
        captured = _mesh_key_coordinates(fitted_obj, name)
        neutral = _mesh_key_coordinates(fitted_obj, fitted_obj.data.shape_keys.reference_key.name)
        skin = slice(0, head.get("n_skin", len(subject["vertices"])))   # the subject is the skin alone
        error = geo.moving_vertex_error(captured[skin], neutral[skin], truth[name][skin], subject["vertices"][skin],
                                        demo.similarity, MOVING_MM, unit_mm)
        results[name] = {
            # (no recovered turn beside it: each session has its own cameras, so the capture's turn
            # is relative to the frame the session's own fit chose, not the head's; a rig measures it)
            "true_head_motion": {"angle_deg": round(angle, 3), "shift_mm": round(shift, 2)},
            "clicks_per_photo": clicks, "rigid_features": len([n for n in photo_set.rigid_features.split(",") if n]),
            "rms_px": round(float(photo_set.fit_rms_px), 4), "converged": bool(photo_set.fitted),
            "texture": photo_set.texture.name if photo_set.texture else None,
            "capture_seconds": round(capture_s, 2), "bake_seconds": round(bake_s, 2),
            **{k: (round(v, 3) if isinstance(v, float) else v) for k, v in error.items()}}
        checks[name] = error["median_error_moving_mm"]
    for name, value in checks.items():
        demo.check(f"{name}: median error on moving vertices (> {MOVING_MM:g} mm true motion)", value,
                   LIMIT_MOVING_MM[name], "mm")
    demo.expressions = list(results)
    return {"expressions": results, "limit_mm": LIMIT_MOVING_MM, "limit_note": LIMIT_NOTE,
            "session_photos": {"views": list(SESSION_VIEWS), "width": demo.args.expression_width,
                               "height": demo.args.expression_height, "samples": demo.args.expression_samples},
            "measure": "median |s Q (captured - fitted neutral) - (true - true neutral)| over the vertices the true "
                       f"expression moves by more than {MOVING_MM:g} mm; (s, Q) the neutral fit's similarity "
                       "onto the subject (issue 11's benchmark)",
            "via": "facesynth.add_photo_set, import_photos, import_points, capture_expression, bake_texture"}


def _fitted_view(demo, name):
    """A linked duplicate of the fitted head (its mesh, keys and material shared) placed in the
    subject's frame by the neutral fit's similarity, for the comparison pictures."""
    import bpy
    from mathutils import Matrix

    obj = bpy.data.objects.get(name)
    if obj is None:
        obj = bpy.data.objects.new(name, demo.fitted["obj"].data)
        bpy.context.scene.collection.objects.link(obj)
        move_to(PICTURES, [obj])
    s, Q, u = demo.similarity
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = s * Q, u
    obj.matrix_world = Matrix(M.tolist())
    obj.hide_render = False
    return obj


def _picture_camera(demo):
    import bpy

    import demo_render

    width, height = demo.args.expression_width, demo.args.expression_height
    focal_px = demo.args.focal_mm / demo_render.SENSOR_WIDTH_MM * width
    camera = geo.orbit_camera(demo.target, demo.distance, 20.0, 5.0, focal_px, width, height)
    cam_obj = demo_render.blender_camera("FaceSynth expression picture camera", camera, clip_end=demo.distance * 10)
    demo.picture_camera_dict = camera
    move_to(PICTURES, [cam_obj])
    demo_render.setup_cycles(bpy.context.scene, samples=demo.args.expression_samples, width=width, height=height)
    return cam_obj


def _render(demo, cam_obj, objects, path):
    import bpy

    import demo_render

    tmp = path.with_name(f".{path.name}")
    demo_render.render(bpy.context.scene, cam_obj, tmp, objects)
    image = demo_render.read_image(tmp)
    tmp.unlink()
    return image


def _set_values(obj, values):
    for block in obj.data.shape_keys.key_blocks[1:]:
        block.value = values.get(block.name, 0.0)


def stage_expression_blend(demo):
    """The driven texture blend on the fitted head (``facesynth.expression_material``) and a
    picture per expression: the captured one (its shape key at 1, its texture through the
    blend) beside the subject's true one, from a view between the photos."""
    import bpy

    import demo_render

    if not getattr(demo, "expressions", None):
        raise Unavailable("needs the captured expressions")
    fitted_obj = demo.fitted["obj"]
    bpy.context.view_layer.objects.active = fitted_obj
    # Emission: the baked textures already hold the photos' light (as the new view's picture).
    operator("expression_material", shader="EMISSION")
    material = fitted_obj.material_slots[0].material
    drivers = material.node_tree.animation_data.drivers
    folder = demo.out / "pictures"
    folder.mkdir(parents=True, exist_ok=True)
    view = _fitted_view(demo, "FaceSynth demo fitted head (expressions)")
    cam_obj = _picture_camera(demo)
    subject = [demo.subject["obj"], *demo.subject["eyes"]]
    written = []
    for name in demo.expressions:
        _set_values(fitted_obj, {name: 1.0})
        _show_true(demo, {name: 1.0})
        pictures = [_render(demo, cam_obj, [view], folder / f"expression_{name}.png"),
                    _render(demo, cam_obj, subject, folder / f"expression_{name}.png")]
        written.append(demo_render.write_png(folder / f"expression_{name}_captured_vs_true.png",
                                             side_by_side(pictures)))
    _set_values(fitted_obj, {})
    _show_true(demo, {})
    view.hide_render = True
    demo.picture_camera, demo.picture_view = cam_obj, view
    import importlib

    rows = importlib.import_module(f"{EXTENSION}.facesynth_addon.services.palette").palette_rows(fitted_obj)
    return {"palette": [{"name": r.name, "thumbnail": r.image.name if r.image else None} for r in rows],
            "material": material.name, "drivers": len(drivers),
            "driver_types": sorted({c.driver.type for c in drivers}),
            "pictures": [str(p.relative_to(demo.out)) for p in written],
            "via": "facesynth.expression_material (EMISSION)"}


def stage_animation(demo):
    """Key 96 frames through the expressions with the animation operators, and picture the
    frame half-way through a transition (50 % brow raise, 50 % smile) beside the subject at the
    same true blend."""
    import bpy

    import demo_render

    if not getattr(demo, "expressions", None):
        raise Unavailable("needs the captured expressions")
    scene = bpy.context.scene
    fitted_obj = demo.fitted["obj"]
    bpy.context.view_layer.objects.active = fitted_obj
    smile, jaw, brow = "smile", "jaw_open", "brow_raise"
    operator("key_expression", expression=smile, frame_start=1, frame_end=25, frame_peak=13)
    operator("key_expression", expression=jaw, frame_start=25, frame_end=49, frame_peak=37, easing="EASE_IN_OUT")
    operator("key_expression", expression=brow, frame_start=49, frame_end=73, frame_peak=61)
    operator("key_transition", expression_from=brow, expression_to=smile, frame_start=61, frame_end=73)
    _set_values(fitted_obj, {})
    scene.frame_set(FRAME_END)
    _set_values(fitted_obj, {})
    operator("key_mix")                        # everything back to the neutral at the end
    scene.frame_start, scene.frame_end = 1, FRAME_END
    scene.frame_set(BLEND_FRAME)
    values = {b.name: round(float(b.value), 4) for b in fitted_obj.data.shape_keys.key_blocks[1:]}
    # The shape Blender shows at that frame is the core's blend N + sum_i w_i (E_i - N) with the
    # animated weights (core.morph, the formula of Pighin et al. 1998 section 6).
    morph = demo.module("morph")
    keys = fitted_obj.data.shape_keys
    basis = _mesh_key_coordinates(fitted_obj, keys.reference_key.name)
    blended = morph.blend_vertices(basis, [_mesh_key_coordinates(fitted_obj, e) for e in demo.expressions],
                                   [float(keys.key_blocks[e].value) for e in demo.expressions])
    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = fitted_obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    shown = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", shown)
    evaluated.to_mesh_clear()
    size = float(np.linalg.norm(np.ptp(basis, axis=0)))
    geometry_error = float(np.abs(shown.reshape(-1, 3) - blended).max()) / size
    demo.check("frame 67 shape minus core.morph's blend (of the head's size)", geometry_error, 1e-6, "")
    material = fitted_obj.material_slots[0].material
    weights = {n.name: round(float(n.outputs[0].default_value), 4) for n in material.node_tree.nodes
               if n.type == "VALUE"}
    folder = demo.out / "pictures"
    view = demo.picture_view
    view.hide_render = False
    true_blend = {smile: values.get(smile, 0.0), brow: values.get(brow, 0.0), jaw: values.get(jaw, 0.0)}
    _show_true(demo, true_blend)
    pictures = [_render(demo, demo.picture_camera, [view], folder / "blend.png"),
                _render(demo, demo.picture_camera, [demo.subject["obj"], *demo.subject["eyes"]], folder / "blend.png")]
    _show_true(demo, {})
    texel = _blend_texel_check(demo, view, pictures[0])
    view.hide_render = True
    path = demo_render.write_png(folder / f"animation_frame_{BLEND_FRAME}_blend_50_50_vs_true.png",
                                 side_by_side(pictures))
    action = fitted_obj.data.shape_keys.animation_data.action
    scene.frame_set(1)
    return {"frames": [1, FRAME_END], "action": action.name, "blend_frame": BLEND_FRAME,
            "shape_vs_core_morph_relative": geometry_error, "texels": texel,
            "values_at_blend_frame": values, "material_weights_at_blend_frame": weights,
            "picture": str(path.relative_to(demo.out)),
            "via": "facesynth.key_expression, key_transition, key_mix"}


def _image_linear(image):
    """(H, W, 3) linear-light float array of a Blender image, row 0 at the bottom (v = 0)."""
    import demo_render

    width, height = image.size
    pixels = np.empty(width * height * 4, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    rgb = pixels.reshape(height, width, 4)[..., :3].astype(np.float64)
    return rgb if image.colorspace_settings.name == "Non-Color" or image.is_float else demo_render.srgb_to_linear(rgb)


def _bilinear(texture, uv):
    """Sample (H, W, C) ``texture`` (row 0 at v = 0) at (N, 2) ``uv`` as Blender's Linear
    interpolation does (texel centres at (i + 0.5) / W), clamped at the border."""
    height, width = texture.shape[:2]
    x = np.clip(uv[:, 0] * width - 0.5, 0, width - 1)
    y = np.clip(uv[:, 1] * height - 0.5, 0, height - 1)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    x1, y1 = np.minimum(x0 + 1, width - 1), np.minimum(y0 + 1, height - 1)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    return ((1 - fx) * (1 - fy) * texture[y0, x0] + fx * (1 - fy) * texture[y0, x1]
            + (1 - fx) * fy * texture[y1, x0] + fx * fy * texture[y1, x1])


def _blend_texel_check(demo, view, picture, step=3):
    """The rendered blend frame against the texture blend computed here: for every ``step``-th
    pixel whose ray (through the picture camera) meets the head face-on, the surface point's UV
    (ray cast on the evaluated mesh), the neutral's and each expression's texture and coverage
    sampled there (the photo sets' bakes, not the material), T = N + sum_i w_i c_i (E_i - N) in
    linear light, then sRGB; compared with the picture's pixel (emission, Standard view)."""
    import bpy
    from mathutils import Vector
    from mathutils.bvhtree import BVHTree

    import demo_render

    obj = demo.fitted["obj"]
    head_state = bpy.context.scene.facesynth.head.facesynth
    sets = {s.name: s for s in head_state.photo_sets}
    neutral = next(s for s in head_state.photo_sets if s.kind == "NEUTRAL").texture
    coverages = dict(obj.get("facesynth_expression_coverages") or {})
    keys = obj.data.shape_keys.key_blocks
    weights = {e: float(keys[e].value) for e in demo.expressions if abs(keys[e].value) > 1e-6}
    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = view.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        mesh.calc_loop_triangles()
        n_tri = len(mesh.loop_triangles)
        co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
        mesh.vertices.foreach_get("co", co)
        tri_v = np.empty(n_tri * 3, dtype=np.int32)
        mesh.loop_triangles.foreach_get("vertices", tri_v)
        tri_l = np.empty(n_tri * 3, dtype=np.int32)
        mesh.loop_triangles.foreach_get("loops", tri_l)
        uv = np.empty(len(mesh.loops) * 2, dtype=np.float32)
        mesh.uv_layers.active.data.foreach_get("uv", uv)
    finally:
        evaluated.to_mesh_clear()
    M = np.array(view.matrix_world)
    world = co.reshape(-1, 3).astype(np.float64) @ M[:3, :3].T + M[:3, 3]
    tri_v, tri_l, uv = tri_v.reshape(-1, 3), tri_l.reshape(-1, 3), uv.reshape(-1, 2).astype(np.float64)
    tree = BVHTree.FromPolygons(world.tolist(), tri_v.tolist(), all_triangles=True)
    camera = demo.picture_camera_dict
    R, t = np.asarray(camera["R"]), np.asarray(camera["t"])
    centre = -R.T @ t
    height, width = picture.shape[:2]
    hits, pixels = [], []
    for row in range(1, height - 1, step):
        for col in range(1, width - 1, step):
            ray = R.T @ np.array([(col + 0.5 - camera["principal_point"][0]) / camera["focal_px"],
                                  (row + 0.5 - camera["principal_point"][1]) / camera["focal_px"], 1.0])
            ray /= np.linalg.norm(ray)
            location, normal, index, _ = tree.ray_cast(Vector(centre), Vector(ray))
            if index is None or -float(np.dot(normal, ray)) < 0.6:
                continue
            hits.append((index, *location))
            pixels.append((row, col))
    if not hits:
        return {"texels": 0}
    hits = np.array(hits)
    index, points = hits[:, 0].astype(int), hits[:, 1:]
    a, b, c = (world[tri_v[index, k]] for k in range(3))
    # barycentric coordinates of the hit points
    v0, v1, v2 = b - a, c - a, points - a
    d00, d01, d11 = (v0 * v0).sum(1), (v0 * v1).sum(1), (v1 * v1).sum(1)
    d20, d21 = (v2 * v0).sum(1), (v2 * v1).sum(1)
    denom = d00 * d11 - d01 * d01
    beta, gamma = (d11 * d20 - d01 * d21) / denom, (d00 * d21 - d01 * d20) / denom
    alpha = 1.0 - beta - gamma
    at = alpha[:, None] * uv[tri_l[index, 0]] + beta[:, None] * uv[tri_l[index, 1]] + \
        gamma[:, None] * uv[tri_l[index, 2]]
    base = _bilinear(_image_linear(neutral), at)
    expected = base.copy()
    for name, w in weights.items():
        colour = _bilinear(_image_linear(sets[name].texture), at)
        cover_image = bpy.data.images.get(str(coverages.get(name, "")))
        cover = _bilinear(_image_linear(cover_image), at)[:, :1] if cover_image is not None else 1.0
        expected += w * cover * (colour - base)
    expected = demo_render.linear_to_srgb(expected)
    rows, cols = np.array(pixels).T
    error = np.abs(picture[rows, cols] - expected).max(axis=1) * 255.0
    differs = np.abs(expected - demo_render.linear_to_srgb(base)).max(axis=1) * 255.0
    moved = differs > 2.0
    result = {"texels": int(len(error)), "weights": weights,
              "median_error_8bit": round(float(np.median(error)), 3),
              "p90_error_8bit": round(float(np.percentile(error, 90)), 3),
              "texels_where_blend_differs_from_neutral_by_2_8bit": int(moved.sum()),
              "median_error_there_8bit": round(float(np.median(error[moved])), 3) if moved.any() else None,
              "p90_error_there_8bit": round(float(np.percentile(error[moved], 90)), 3) if moved.any() else None}
    demo.check("frame 67: rendered colour minus the texture blend, 90th percentile over the texels the blend "
               "changes by > 2/255", result["p90_error_there_8bit"], LIMIT_TEXEL_8BIT, "/255")
    return result


def _glb_targets(path):
    """The morph target names of a .glb's first mesh (its JSON chunk's extras.targetNames)."""
    data = path.read_bytes()
    length, kind = struct.unpack_from("<I4s", data, 12)
    gltf = json.loads(data[20:20 + length].decode("utf-8"))
    return [name for mesh in gltf.get("meshes", []) for name in (mesh.get("extras") or {}).get("targetNames", [])]


def stage_export(demo):
    """The fitted head with its expressions as glTF morph targets, beside out/demo.blend."""
    import bpy

    if not getattr(demo, "expressions", None):
        raise Unavailable("needs the captured expressions")
    fitted_obj = demo.fitted["obj"]
    bpy.context.view_layer.objects.active = fitted_obj
    path = demo.out / "demo.glb"
    operator("export_gltf", filepath=str(path))
    targets = _glb_targets(path)
    beside = sorted(p.name for p in demo.out.glob("demo_*.png")) + sorted(p.name for p in demo.out.glob("demo_*.json"))
    fbx = demo.out / "demo.fbx"
    operator("export_fbx", filepath=str(fbx))
    before = set(bpy.data.objects)
    bpy.ops.import_scene.fbx(filepath=str(fbx))
    imported = [o for o in bpy.data.objects if o not in before]
    fbx_targets = [b.name for o in imported if o.type == "MESH" and o.data.shape_keys is not None
                   for b in o.data.shape_keys.key_blocks[1:]]
    for obj in imported:
        bpy.data.objects.remove(obj)
    same = sorted(targets) == sorted(demo.expressions) == sorted(fbx_targets)
    demo.checks.append({"name": "glTF morph targets and FBX blend shapes are the captured expressions",
                        "value": int(same), "limit": 1, "unit": "", "passed": same})
    log(f"check glTF morph targets {targets}, FBX blend shapes {fbx_targets}: {'ok' if same else 'FAILED'}")
    return {"file": path.name, "morph_targets": targets, "fbx": fbx.name, "fbx_blend_shapes": fbx_targets,
            "beside": beside, "via": "facesynth.export_gltf, facesynth.export_fbx (FBX re-imported)"}


def stage_regions(demo):
    """Local blending: the jaw drop confined to the lower face (``facesynth.confine_expression``,
    a soft edge), in shape (the key's vertex group) and colour (the material reads the group);
    then the group repainted as weight paint would (its weights rewritten) and the shape follows
    live. Runs after the pictures and exports, so those show the expressions unconfined."""
    import bpy

    if not getattr(demo, "expressions", None):
        raise Unavailable("needs the captured expressions")
    fitted_obj = demo.fitted["obj"]
    bpy.context.view_layer.objects.active = fitted_obj
    name = "jaw_open"
    operator("confine_expression", expression=name, preset="LOWER", edge=0.5, width=0.08)
    key = fitted_obj.data.shape_keys.key_blocks[name]
    group = fitted_obj.vertex_groups[key.vertex_group]
    material = fitted_obj.material_slots[0].material
    region = material.node_tree.nodes.get(f"FaceSynth Region {name}")
    linked = region is not None and region.attribute_name == group.name and region.outputs["Fac"].is_linked

    def moved():
        _set_values(fitted_obj, {name: 1.0})
        depsgraph = bpy.context.evaluated_depsgraph_get()
        evaluated = fitted_obj.evaluated_get(depsgraph)
        mesh = evaluated.to_mesh()
        co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
        mesh.vertices.foreach_get("co", co)
        evaluated.to_mesh_clear()
        basis = _mesh_key_coordinates(fitted_obj, fitted_obj.data.shape_keys.reference_key.name)
        return float(np.linalg.norm(co.reshape(-1, 3) - basis, axis=1).max()) * demo.head["unit_mm"]

    # The animation would set the key's value on evaluation: set it aside while measuring.
    anim = fitted_obj.data.shape_keys.animation_data
    action, slot = (anim.action, anim.action_slot) if anim is not None else (None, None)
    if action is not None:
        anim.action = None
    try:
        confined = moved()
        group.add(list(range(len(fitted_obj.data.vertices))), 0.0, "REPLACE")   # painted out everywhere
        painted_out = moved()
        fitted_obj.vertex_groups.remove(group)
        operator("confine_expression", expression=name, preset="LOWER", edge=0.5, width=0.08)
        _set_values(fitted_obj, {})
    finally:
        if action is not None:
            anim.action = action
            anim.action_slot = slot
    bpy.context.scene.frame_set(1)
    ok = linked and confined > 1.0 and painted_out < 1e-6
    demo.checks.append({"name": "region: material reads the group, repainting moves the shape live",
                        "value": int(ok), "limit": 1, "unit": "", "passed": ok})
    return {"expression": name, "vertex_group": key.vertex_group, "material_reads_group": linked,
            "max_motion_mm_confined": round(confined, 3), "max_motion_mm_group_painted_out": round(painted_out, 6),
            "via": "facesynth.confine_expression (LOWER)"}


def stage_reload(demo):
    """The saved out/demo.blend reopened with Auto Run off: at the blend frame the expression
    material's weights are again the shape keys' values (its drivers need no Python)."""
    import bpy

    if not getattr(demo, "expressions", None):
        raise Unavailable("needs the captured expressions")
    path = demo.out / "demo.blend"
    name = demo.fitted["obj"].name
    preferences = bpy.context.preferences.filepaths
    auto_run = preferences.use_scripts_auto_execute
    preferences.use_scripts_auto_execute = False
    try:
        bpy.ops.wm.open_mainfile(filepath=str(path), use_scripts=False)
    finally:
        preferences.use_scripts_auto_execute = auto_run
    obj = bpy.data.objects[name]
    bpy.context.scene.frame_set(BLEND_FRAME)
    material = obj.material_slots[0].material
    values = {b.name: float(b.value) for b in obj.data.shape_keys.key_blocks[1:]}
    weights = {n.name[len("FaceSynth Weight "):]: float(n.outputs[0].default_value)
               for n in material.node_tree.nodes if n.type == "VALUE" and n.name.startswith("FaceSynth Weight ")}
    worst = max(abs(weights[e] - values[e]) for e in demo.expressions) if set(demo.expressions) <= set(weights) \
        else float("inf")
    demo.check("reloaded .blend: material weight minus shape key value at the blend frame", worst, 1e-6, "")
    demo.fitted["obj"] = obj          # the reopened file's objects are new Python objects
    return {"blend": path.name, "frame": BLEND_FRAME, "values": {k: round(v, 4) for k, v in values.items()},
            "weights": {k: round(v, 4) for k, v in weights.items()},
            "driver_types": sorted({c.driver.type for c in material.node_tree.animation_data.drivers})}
