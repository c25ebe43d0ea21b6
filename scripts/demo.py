"""``make demo``: FaceSynth's main job, headless: photographs to a textured head, end to end.

Installs the built extension zip into an isolated Blender user directory under ``--out`` (the
real user's Blender is never touched), then runs a list of stages (``STAGES``) and writes
``out/report.json`` (per-stage time, status and errors), ``out/demo.blend`` and pictures.

Without ``--photos`` the demo makes its own subject: the default head, varied within
anthropometric ranges (scripts/demo_geometry.py), with procedural skin, eyebrows and eyes
(scripts/demo_subject.py), photographed with Cycles from five viewpoints; the clicks are its
feature vertices projected by the true cameras plus 1 px noise. The results are then checked
against the truth, and the demo exits 1 if a recovered camera is more than 1 degree off or the
median surface distance is above 2 mm (so a regression cannot hide behind a pretty picture).

Then the subject's expressions (scripts/demo_expressions.py, issue 12): a smile, a jaw drop and
a brow raise, displacement fields on the default head placed from its features
(``demo_geometry.expression_fields``), each photographed in its own small session (three Cycles
photos, 300x400) with the head turned 4-8 degrees and moved 1-2 cm, and captured from those
photos and their clicks alone through the operators (``add_photo_set``, ``import_photos``,
``import_points``, ``capture_expression``, ``bake_texture``); the driven texture blend
(``expression_material``), 96 frames of animation (``key_expression``, ``key_transition``,
``key_mix``), a glTF and an FBX with the expressions as morph targets (``export_gltf``,
``export_fbx``), and the jaw drop confined to the lower face (``confine_expression``). Checked:
per expression, the median error on the vertices it truly moves by more than 1 mm (issue 11's
benchmark measure, limits in demo_expressions.LIMIT_MOVING_MM); the animated shape against
``core.morph``'s blend; the Cycles frame at the 50/50 blend against the texture blend computed
from the photo sets' bakes at the texels its pixels see (within 2/255); the glTF's morph targets and the re-imported FBX's blend shapes; the
region read by the material and followed live when repainted; the drivers after reopening the
saved .blend with Auto Run off.

With ``--photos DIR --points points.json`` it runs the same workflow on real photos (no truth:
the checks are skipped, and so are the expressions).

Outputs in ``--out``: ``photos/*.png`` (synthetic mode), ``points.json`` and ``landmarks.json``
(what the operators imported), ``truth_cameras.json`` (the true cameras and feature positions),
``fit_report.json`` (facesynth.fit's report), ``pictures/wireframe_<view>.png`` (the fitted mesh's
front-facing edges projected by the fitted cameras; green: the clicks, red: the fitted features
reprojected), ``pictures/texture.png`` (the baked texture), ``pictures/new_view_fitted_vs_subject.png``
(left: the fitted head with its baked texture, right: the subject, from a view no photo was
taken from), ``expressions/<name>/`` (each expression session's photos and points.json),
``pictures/expression_<name>_captured_vs_true.png`` (left: the fitted head with the captured
expression's key at 1 and its texture through the blend; right: the subject's true expression),
``pictures/animation_frame_67_blend_50_50_vs_true.png`` (the animation half-way through its
brow raise -> smile transition beside the subject at the same true blend), ``demo.glb`` with
``demo_<expression>.png`` and ``demo.glb.expressions.json`` beside it, ``demo.fbx``, ``demo.blend`` and
``report.json``.

Each run starts from an empty ``--out``: what a previous run left there goes, so photos, pictures
and expressions of another mode never stand beside this run's. A previous run that passed is kept
in ``<out>.previous`` until this one passes too, so a failed run (bad points, say) does not take
the last good ``demo.blend`` with it. A non-empty ``--out`` that no demo wrote is refused.

Extending it (expressions, ...): write ``stage_<name>(demo) -> dict`` (what it returns goes
into report.json; raise ``Unavailable`` when a part it needs is missing; add truth checks with
``demo.check``) and insert a ``Stage`` into ``STAGES``.

Exit codes: 0 all stages ran and the checks passed; 1 a check failed or a stage failed or
could not run; 2 bad arguments.
"""
import argparse
import dataclasses
import importlib
import json
import os
import pathlib
import platform
import shutil
import sys
import tempfile
import time
import traceback

SCRIPTS = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(SCRIPTS))

import numpy as np  # noqa: E402  (bpy's numpy)

import demo_expressions  # noqa: E402
import demo_geometry as geo  # noqa: E402
from demo_draw import draw_crosses, draw_segments, side_by_side  # noqa: E402
from demo_ops import Unavailable, has_operator, log  # noqa: E402,F401  (Unavailable: the stages' API)
from demo_ops import move_to as _move_to, operator as _operator  # noqa: E402

EXTENSION = "bl_ext.user_default.facesynth"
LIMIT_CAMERA_DEG = 1.0
LIMIT_SURFACE_MM = 2.0
CLICK_TOLERANCE_MM = 2.0


@dataclasses.dataclass
class Stage:
    name: str
    run: object                   # run(demo) -> dict of results for report.json
    synthetic_only: bool = False  # skipped with --photos (no ground truth)
    required: bool = False        # if it fails, the later stages are skipped (else they still run)


class Demo:
    """The state the stages share."""

    def __init__(self, args):
        self.args = args
        self.out = pathlib.Path(args.out).resolve()
        self.synthetic = args.photos is None
        self.rng = np.random.default_rng(args.seed)
        self.core = None
        self.head = None          # dict: obj, vertices, offsets, corners, landmarks, features, unit_mm
        self.subject = None       # dict: obj, vertices, info, surface, eyes
        self.truth = []           # true cameras (dicts, demo_geometry convention), one per photo
        self.photos = []          # dicts: name, path, width, height
        self.points_path = None
        self.points = None        # core.formats.PointsFile
        self.images = None        # linear float32 arrays, one per photo
        self.fitted = None        # dict: cameras (dicts), points3d, vertices, obj, converged, rms
        self.baked = None         # dict: image (the Blender image), srgb (H, W, 3) array
        self.checks = []

    def module(self, name):
        """A core module of the installed extension, or None while it does not exist."""
        try:
            return importlib.import_module(f"{EXTENSION}.core.{name}")
        except ModuleNotFoundError as error:
            if name in str(error):
                return None
            raise

    def check(self, name, value, limit, unit):
        passed = bool(value is not None and np.isfinite(value) and value <= limit)
        self.checks.append({"name": name, "value": None if value is None else round(float(value), 4),
                            "limit": limit, "unit": unit, "passed": passed})
        log(f"check {name}: {value:.3f} {unit} (limit {limit}) {'ok' if passed else 'FAILED'}")
        return passed


# ---------------------------------------------------------------------------------------------
# Stages
# ---------------------------------------------------------------------------------------------
def stage_install(demo):
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    zip_path = pathlib.Path(demo.args.zip).resolve()
    result = bpy.ops.extensions.package_install_files(filepath=str(zip_path), repo="user_default",
                                                      enable_on_install=True)
    if result != {"FINISHED"}:
        raise RuntimeError(f"installing {zip_path} gave {result}")
    demo.core = importlib.import_module(f"{EXTENSION}.core")
    bpy.ops.facesynth.system_info()
    return {"zip": str(zip_path), "core_version": demo.core.__version__}


def stage_generic_head(demo):
    import bpy
    import demo_render

    if not has_operator("add_generic_head"):
        raise Unavailable("facesynth.add_generic_head does not exist")
    before = set(bpy.data.objects)
    _operator("add_generic_head")
    obj = next(o for o in bpy.data.objects if o not in before and o.type == "MESH")
    generic = demo.module("generic_head")
    if "facesynth_landmarks" in obj:          # the bindings the operator made, as it stored them
        landmarks = {name: int(v) for name, v in obj["facesynth_landmarks"].items()}
    else:
        _, landmarks = generic.load_generic_head()
    features = generic.default_features()     # for the iBUG-68 equivalents and the initial subset
    source = "facesynth.add_generic_head"
    vertices, offsets, corners = demo_render.mesh_arrays(obj)
    extent = float(np.ptp(vertices[:, 2]))
    unit_mm = 1000.0 if extent < 2.0 else (10.0 if extent < 200.0 else 1.0)
    by_ibug = {f["ibug68"]: f["name"] for f in features if f.get("ibug68") and f["name"] in landmarks}
    # The default head's skin comes first, then its eyeballs and mouth backing (issue 15): the
    # subject is made from the skin alone (it gets the demo's own eyeballs) and the surface
    # checks are over the skin's vertices.
    n_skin = len(vertices)
    if hasattr(generic, "load_generic_head_parts"):
        parts = generic.load_generic_head_parts()
        if len(vertices) == max(p["first"] + p["count"] for p in parts["parts"]):
            n_skin = int(parts["n_skin"])
    face_max = np.maximum.reduceat(np.asarray(corners), np.asarray(offsets[:-1]))
    skin_faces = int(np.argmin(face_max < n_skin)) if (face_max >= n_skin).any() else len(face_max)
    demo.head = {"obj": obj, "vertices": vertices, "offsets": offsets, "corners": corners,
                 "landmarks": dict(landmarks), "features": features, "unit_mm": unit_mm,
                 "by_ibug": by_ibug, "source": source, "n_skin": n_skin,
                 "skin_offsets": np.asarray(offsets[:skin_faces + 1]),
                 "skin_corners": np.asarray(corners[:offsets[skin_faces]])}
    obj.name = "Generic head"  # its generated data: "FaceSynth Generic head neutral ..."
    return {"source": source, "vertices": len(vertices), "faces": len(offsets) - 1,
            "features": len(landmarks), "unit_mm": unit_mm, "height_mm": round(extent * unit_mm, 1)}


def _anchors(head, vertices):
    """Eye centres, mouth, mouth corners, nose tip and eyebrows of a head with the given vertex
    positions, from the features' iBUG-68 equivalents (1-based: right eye 37-42, left eye 43-48,
    brows 18-22 / 23-27, nose tip 31, mouth 49-68 with corners 49 and 55; "right" and "left"
    as the person sees it)."""
    by_ibug, landmarks = head["by_ibug"], head["landmarks"]

    def point(numbers):
        found = [vertices[landmarks[by_ibug[n]]] for n in numbers if n in by_ibug]
        if not found:
            raise RuntimeError(f"the feature set maps none of iBUG points {list(numbers)}")
        return np.mean(found, axis=0)

    def chain(numbers):
        return np.array([vertices[landmarks[by_ibug[n]]] for n in numbers if n in by_ibug])

    return {"eye_r": point(range(37, 43)), "eye_l": point(range(43, 49)),
            "mouth": point(range(49, 69)), "mouth_corner_r": point([49]), "mouth_corner_l": point([55]),
            "nose_tip": point([31]), "brow_r": chain(range(18, 23)), "brow_l": chain(range(23, 28))}


TRUTH = "FaceSynth demo: subject and true cameras"
REST_ATTRIBUTE = "facesynth_demo_rest"


def stage_subject(demo):
    import bpy
    import demo_render
    import demo_subject

    head = demo.head
    anchors = _anchors(head, head["vertices"])
    vertices, info = geo.vary_head(head["vertices"], {k: anchors[k] for k in ("eye_r", "eye_l", "mouth", "nose_tip")},
                                   head["unit_mm"], demo.rng)
    obj = demo_render.mesh_object("FaceSynth demo subject", vertices, head["skin_offsets"], head["skin_corners"])
    for poly in obj.data.polygons:
        poly.use_smooth = True
    subject_anchors = _anchors(head, vertices)
    # The skin's pattern sits on the neutral's positions, so that it moves with the skin when an
    # expression (a shape key, stage_expressions) moves the surface.
    rest = obj.data.attributes.new(REST_ATTRIBUTE, "FLOAT_VECTOR", "POINT")
    rest.data.foreach_set("vector", np.asarray(vertices, dtype=np.float32).ravel())
    obj.data.materials.append(demo_subject.skin_material(subject_anchors, head["unit_mm"],
                                                         rest_attribute=REST_ATTRIBUTE))
    eyes, eye_arrays = demo_subject.eyeballs(subject_anchors, head["unit_mm"])
    for eye in eyes:
        eye.parent = obj
    head["obj"].hide_render = True
    # Occluders for the clicks' visibility: the skin and the eyeballs.
    surface = demo_render.occluders([(vertices, head["skin_offsets"], head["skin_corners"])] + eye_arrays)
    skin = demo_render.Surface(vertices, head["skin_offsets"], head["skin_corners"])
    demo.subject = {"obj": obj, "vertices": vertices, "info": info, "occluders": surface, "skin": skin,
                    "eyes": eyes, "eye_arrays": eye_arrays, "anchors": subject_anchors}
    head["anchors"] = anchors
    _move_to(TRUTH, [obj, *eyes])
    bpy.context.view_layer.update()
    return info


def _framing(vertices, anchors, focal_px, width, height, views, fill=0.9):
    """Where the cameras look and from how far: the head above the chin (the chin taken 0.75 of
    the eye-mouth distance below the mouth) is centred on the target and, seen from the
    farthest-needing view, spans ``fill`` of the frame. One distance for all views, as a
    photographer on a fixed tripod ring would do."""
    eyes = (anchors["eye_r"] + anchors["eye_l"]) / 2
    chin = anchors["mouth"][2] - 0.75 * (eyes[2] - anchors["mouth"][2])
    head = vertices[vertices[:, 2] >= chin]
    target = (head.min(axis=0) + head.max(axis=0)) / 2
    distance = focal_px * float(np.ptp(head[:, 2])) / height
    for _ in range(4):
        need = 0.0
        for _, azimuth, elevation in views:
            cam = geo.orbit_camera(target, distance, azimuth, elevation, focal_px, width, height)
            uv, _ = geo.project(cam, head)
            half = np.abs(uv - cam["principal_point"]).max(axis=0)
            need = max(need, half[0] / (fill * width / 2), half[1] / (fill * height / 2))
        distance *= need
    return target, distance


def stage_photographs(demo):
    import bpy
    import demo_render

    scene = bpy.context.scene
    head, subject = demo.head, demo.subject
    width, height = demo.args.width, demo.args.height
    focal_px = demo.args.focal_mm / demo_render.SENSOR_WIDTH_MM * width
    anchors = _anchors(head, subject["vertices"])
    views = geo.VIEWS[:demo.args.views]
    target, distance = _framing(subject["vertices"], anchors, focal_px, width, height, views)
    demo_render.setup_cycles(scene, samples=demo.args.samples, width=width, height=height)
    light = demo_render.studio_lights(scene, target, distance)
    _move_to(TRUTH, [light])
    photo_dir = demo.out / "photos"
    photo_dir.mkdir(parents=True, exist_ok=True)
    demo.truth, demo.photos = [], []
    for k, (name, azimuth, elevation) in enumerate(views):
        camera = geo.orbit_camera(target, distance, azimuth, elevation, focal_px, width, height)
        camera["name"] = name
        cam_obj = demo_render.blender_camera(f"FaceSynth true camera {name}", camera, clip_end=distance * 10)
        _move_to(TRUTH, [cam_obj])
        path = photo_dir / f"{name}.png"
        started = time.perf_counter()
        demo_render.render(scene, cam_obj, path, [subject["obj"], *subject["eyes"]])
        log(f"  rendered {path.name} ({width}x{height}, {demo.args.samples} samples) "
            f"in {time.perf_counter() - started:.1f} s")
        demo.truth.append(camera)
        demo.photos.append({"name": name, "path": path, "width": width, "height": height})
    demo.target, demo.distance = target, distance
    return {"views": [p["name"] for p in demo.photos], "width": width, "height": height,
            "samples": demo.args.samples, "focal_mm": demo.args.focal_mm,
            "distance_mm": round(float(distance * head["unit_mm"]), 1)}


def stage_clicks(demo):
    head, subject = demo.head, demo.subject
    names = list(head["landmarks"])
    indices = np.array([head["landmarks"][n] for n in names])
    positions = subject["vertices"][indices]
    # A feature is clicked where the ray to it hits nothing more than 2 mm before it, so that
    # points on the silhouette (the nose tip and chin in a profile), where the ray grazes the
    # skin, are clicked as a person would click them.
    tolerance = CLICK_TOLERANCE_MM / head["unit_mm"]
    photos_json, counts = [], []
    for photo, camera in zip(demo.photos, demo.truth):
        pixels, depth = geo.project(camera, positions)
        centre = -camera["R"].T @ camera["t"]
        seen = subject["occluders"].visible(centre, positions, tolerance)
        inside = (depth > 0) & np.all(pixels >= 0, axis=1) & (pixels[:, 0] < photo["width"]) & \
            (pixels[:, 1] < photo["height"])
        keep = seen & inside
        clicks = geo.noisy_clicks(pixels[keep], demo.args.noise_px, demo.rng)
        photos_json.append({
            "image": f"photos/{photo['path'].name}", "width": photo["width"], "height": photo["height"],
            **({} if demo.args.unknown_focal else {"focal_mm": demo.args.focal_mm, "sensor_width_mm": 36.0}),
            "points": {n: [round(float(x), 3), round(float(y), 3)]
                       for n, (x, y) in zip(np.array(names)[keep], clicks)}})
        counts.append(int(keep.sum()))
    initial = [f["name"] for f in head["features"] if f.get("initial") and f["name"] in head["landmarks"]]
    data = {"photos": photos_json}
    if initial:
        data["initial"] = initial
    demo.points_path = demo.out / "points.json"
    demo.points_path.write_text(json.dumps(data, indent=1) + "\n")
    truth = {"photos": [{"image": f"photos/{p['path'].name}", "width": c["width"], "height": c["height"],
                         "focal_px": c["focal_px"], "principal_point": c["principal_point"].tolist(),
                         "R": c["R"].tolist(), "t": c["t"].tolist()} for p, c in zip(demo.photos, demo.truth)],
             "points3d": {n: p.tolist() for n, p in zip(names, positions)}}
    (demo.out / "truth_cameras.json").write_text(json.dumps(truth, indent=1) + "\n")
    in_profile = {p["name"]: len(set(ph["points"]) & set(initial))
                  for p, ph in zip(demo.photos, photos_json)}
    return {"features": len(names), "clicks_per_photo": dict(zip([p["name"] for p in demo.photos], counts)),
            "initial": len(initial), "initial_visible_per_photo": in_profile, "noise_px": demo.args.noise_px,
            "points": str(demo.points_path)}


def stage_import(demo):
    import bpy

    formats = demo.module("formats")
    if demo.synthetic:
        points_path, photo_dir = demo.points_path, demo.out / "photos"
    else:
        points_path, photo_dir = pathlib.Path(demo.args.points).resolve(), pathlib.Path(demo.args.photos).resolve()
        demo.points_path = points_path
    demo.points = formats.read_points(points_path)     # to know the photos' names and files
    names = [pathlib.Path(p.image).name for p in demo.points.photos]
    on_disk = [n for n in names if (photo_dir / n).is_file()]
    _operator("import_photos", directory=str(photo_dir) + os.sep, files=[{"name": n} for n in on_disk],
              focal_mm=demo.args.focal_mm if demo.synthetic and not demo.args.unknown_focal else 0.0,
              sensor_width_mm=36.0)
    _operator("import_points", filepath=str(points_path))
    head = demo.head
    settings = bpy.context.scene.facesynth
    landmarks_path = demo.out / "landmarks.json"
    landmarks_path.write_text(json.dumps(head["landmarks"], indent=1) + "\n")
    if len(settings.bindings):
        bindings = "the head's own (facesynth.add_generic_head)"
    else:
        _operator("import_landmarks", filepath=str(landmarks_path), object=head["obj"].name)
        bindings = "facesynth.import_landmarks"
    scene_photos = {p.name: p for p in settings.photos}
    if not demo.synthetic:
        demo.photos = [{"name": pathlib.Path(p.image).stem, "path": demo.points.image_path(p),
                        "width": p.width, "height": p.height} for p in demo.points.photos]
    demo.scene_photos = [scene_photos[n] for n in names]
    return {"photos": len(settings.photos), "points": sum(len(p.points) for p in settings.photos),
            "bindings": len(settings.bindings), "bindings_from": bindings, "points_file": str(points_path),
            "via": "facesynth.import_photos, facesynth.import_points"}


def stage_fit(demo):
    import bpy

    if demo.module("fitting") is None:
        raise Unavailable("core.fitting has not landed")
    head = demo.head
    _operator("fit", object=head["obj"].name, deform=True, deform_target="NEW_OBJECT")
    settings = bpy.context.scene.facesynth
    cameras = []
    for photo in demo.scene_photos:
        if not photo.fitted:
            raise RuntimeError(f"facesynth.fit left photo {photo.name} without a camera")
        cameras.append({"R": np.array(photo.fit_R).reshape(3, 3), "t": np.array(photo.fit_t),
                        "focal_px": float(photo.fit_focal_px), "principal_point": np.array(photo.fit_principal_point),
                        "width": photo.width, "height": photo.height, "rms_px": float(photo.rms_px)})
    points3d = {f.name: np.array(f.empty.location) for f in settings.features if f.empty is not None}
    fitted_obj = settings.fitted_object
    if fitted_obj is None or fitted_obj == head["obj"]:
        raise RuntimeError("facesynth.fit made no fitted object")
    fitted_obj.name = "FaceSynth fitted head"
    import demo_render
    vertices, _, _ = demo_render.mesh_arrays(fitted_obj)
    report = json.loads(settings.fit_report or "{}")
    (demo.out / "fit_report.json").write_text(json.dumps(report, indent=1) + "\n")
    demo.fitted = {"cameras": cameras, "points3d": points3d, "vertices": vertices, "obj": fitted_obj,
                   "converged": bool(settings.fit_converged)}
    if not settings.fit_converged:
        demo.checks.append({"name": "fit converged", "value": 0, "limit": 1, "unit": "", "passed": False})
    return {"converged": bool(settings.fit_converged), "iterations": int(settings.fit_iterations),
            "rms_px": round(float(settings.fit_rms_px), 4),
            "per_photo_rms_px": {p.name: round(float(p.rms_px), 4) for p in demo.scene_photos},
            "single_view": sorted(n for n, f in (report.get("features") or {}).items() if f.get("single_view")),
            "via": "facesynth.fit (deform_target NEW_OBJECT)"}


def stage_bake(demo):
    import bpy

    if demo.fitted is None:
        raise Unavailable("needs the fit")
    if demo.module("texture") is None:
        raise Unavailable("core.texture has not landed")
    _operator("bake_texture", resolution=demo.args.texture_size, object=demo.fitted["obj"].name, pack="PACK",
              view_dependent="OFF")
    settings = bpy.context.scene.facesynth
    image = settings.texture
    if image is None:
        raise RuntimeError("facesynth.bake_texture made no texture")
    width, height = image.size
    pixels = np.empty(width * height * 4, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    srgb = pixels.reshape(height, width, 4)[::-1, :, :3].copy()
    demo.baked = {"image": image, "srgb": srgb}
    filled = float(np.mean(np.any(np.abs(srgb - srgb[0, 0]) > 1e-3, axis=2)))
    return {"size": [width, height], "texels_not_background": round(filled, 4),
            "via": "facesynth.bake_texture"}


def stage_evaluate(demo):
    if demo.fitted is None:
        raise Unavailable("needs the fit")
    head, subject, fitted = demo.head, demo.subject, demo.fitted
    unit_mm = head["unit_mm"]
    names = [n for n in fitted["points3d"] if n in head["landmarks"]]
    fit_pts = np.array([fitted["points3d"][n] for n in names])
    true_pts = subject["vertices"][[head["landmarks"][n] for n in names]]
    similarity = geo.similarity_transform(fit_pts, true_pts)
    s, Q, u = similarity
    errors = []
    for photo, fit_cam, true_cam in zip(demo.photos, fitted["cameras"], demo.truth):
        raw = geo.camera_errors(fit_cam, true_cam)
        aligned = geo.camera_errors(fit_cam, true_cam, similarity)
        errors.append({"photo": photo["name"], "rotation_deg": round(aligned["rotation_deg"], 4),
                       "rotation_deg_unaligned": round(raw["rotation_deg"], 4),
                       "centre_error_mm": round(aligned["centre_error"] * unit_mm, 2),
                       "focal_rel_error": round(aligned["focal_rel_error"], 5)})
    # Surface distance: the fitted mesh, brought into the subject's frame by the similarity of
    # the features, against the subject's skin; over the vertices seen in at least one photo.
    # Over the skin's vertices only: the head's eyeballs and mouth backing are not skin.
    n_skin = head.get("n_skin", len(head["vertices"]))
    fitted_true = s * fitted["vertices"][:n_skin] @ Q.T + u
    seen = _seen_vertices(demo)[:n_skin]
    distance = subject["skin"].distances(fitted_true) * unit_mm
    generic_sim = geo.similarity_transform(head["vertices"][[head["landmarks"][n] for n in names]], true_pts)
    generic_true = generic_sim[0] * head["vertices"][:n_skin] @ generic_sim[1].T + generic_sim[2]
    baseline = subject["skin"].distances(generic_true) * unit_mm
    correspondence = np.linalg.norm(fitted_true - subject["vertices"][:n_skin], axis=1) * unit_mm
    demo.similarity = similarity
    worst = max(e["rotation_deg"] for e in errors)
    median_seen = float(np.median(distance[seen]))
    demo.check("worst recovered-camera rotation error", worst, LIMIT_CAMERA_DEG, "deg")
    demo.check("median surface distance to the subject (seen vertices)", median_seen, LIMIT_SURFACE_MM, "mm")
    return {
        "cameras": errors, "worst_rotation_deg": round(worst, 4),
        "alignment": {"scale": round(float(s), 5), "rotation_deg": round(geo.rotation_error_deg(Q, np.eye(3)), 4),
                      "features": len(names)},
        "surface_distance_mm": {
            "median_seen": round(median_seen, 3), "p90_seen": round(float(np.percentile(distance[seen], 90)), 3),
            "median_all": round(float(np.median(distance)), 3), "seen_vertices": int(seen.sum()),
            "all_vertices": len(distance)},
        "baseline_generic_head_distance_mm": {"median_seen": round(float(np.median(baseline[seen])), 3),
                                              "median_all": round(float(np.median(baseline)), 3)},
        "vertex_correspondence_error_mm": {"median_seen": round(float(np.median(correspondence[seen])), 3)},
    }


def _seen_vertices(demo):
    """Subject vertices visible in at least one true photo (front-facing and unoccluded)."""
    head, subject = demo.head, demo.subject
    vertices = subject["vertices"]
    seen = np.zeros(len(vertices), dtype=bool)
    tolerance = 1.0 / head["unit_mm"]
    for camera in demo.truth:
        centre = -camera["R"].T @ camera["t"]
        pixels, depth = geo.project(camera, vertices)
        inside = (depth > 0) & np.all(pixels >= 0, axis=1) & (pixels[:, 0] < camera["width"]) & \
            (pixels[:, 1] < camera["height"])
        candidates = np.flatnonzero(inside & ~seen)
        seen[candidates] = subject["occluders"].visible(centre, vertices[candidates], tolerance)
    return seen


def stage_pictures(demo):
    import bpy
    import demo_render

    if demo.fitted is None:
        raise Unavailable("needs the fit")
    head, fitted = demo.head, demo.fitted
    folder = demo.out / "pictures"
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for k, (photo, camera) in enumerate(zip(demo.photos, fitted["cameras"])):
        image = demo_render.read_image(photo["path"])
        centre = -np.asarray(camera["R"]).T @ np.asarray(camera["t"])
        edges = geo.front_facing_edges(fitted["vertices"], head["offsets"], head["corners"], centre)
        pixels, depth = geo.project(camera, fitted["vertices"])
        ok = (depth[edges[:, 0]] > 0) & (depth[edges[:, 1]] > 0)
        draw_segments(image, pixels[edges[ok, 0]], pixels[edges[ok, 1]], (0.1, 0.9, 1.0), alpha=0.35)
        # Each clicked feature of this photo: the click (green) and the fitted 3D feature
        # reprojected by the fitted camera (red).
        clicked = {p.name: tuple(p.co) for p in demo.scene_photos[k].points if p.name in fitted["points3d"]}
        if clicked:
            draw_crosses(image, np.array(list(clicked.values())), (0.1, 1.0, 0.1))
            reproj, _ = geo.project(camera, np.array([fitted["points3d"][n] for n in clicked]))
            draw_crosses(image, reproj, (1.0, 0.15, 0.1), size=2.0)
        written.append(demo_render.write_png(folder / f"wireframe_{photo['name']}.png", image))
    result = {}
    if demo.baked is not None:
        written.append(demo_render.write_png(folder / "texture.png", demo.baked["srgb"]))
        written.append(_new_view(demo, folder))
        if demo.synthetic:
            result["new_view_difference"] = demo.new_view_error
    else:
        result["missing"] = "texture.png and the new view: there is no baked texture"
        log(f"  {result['missing']}")
    result["pictures"] = [str(p.relative_to(demo.out)) for p in written]
    return result


def _new_view(demo, folder):
    """The fitted textured head and the subject, rendered from a view no photo was taken from.

    The fitted head is shown through its baked texture as an emission (the texture already holds
    the photos' light), on a linked copy placed in the subject's frame by the similarity of the
    features (the fit's frame is the generic head's)."""
    import bpy
    import demo_render
    from mathutils import Matrix

    scene = bpy.context.scene
    fitted = demo.fitted
    material = bpy.data.materials.new("FaceSynth demo baked (emission)")
    if material.node_tree is None:  # Blender 5.0 makes it already; 4.x on use_nodes
        material.use_nodes = True
    nodes, links = material.node_tree.nodes, material.node_tree.links
    nodes.clear()
    tex = nodes.new("ShaderNodeTexImage")
    tex.image = demo.baked["image"]
    emission = nodes.new("ShaderNodeEmission")
    out = nodes.new("ShaderNodeOutputMaterial")
    links.new(tex.outputs["Color"], emission.inputs["Color"])
    links.new(emission.outputs["Emission"], out.inputs["Surface"])
    mesh = fitted["obj"].data.copy()
    mesh.materials.clear()
    mesh.materials.append(material)
    copy = bpy.data.objects.new("FaceSynth demo fitted head (new view)", mesh)
    scene.collection.objects.link(copy)
    name, azimuth, elevation = geo.NEW_VIEW
    width, height = demo.args.width, demo.args.height
    focal_px = demo.args.focal_mm / demo_render.SENSOR_WIDTH_MM * width
    if demo.synthetic:
        s, Q, u = demo.similarity
        M = np.eye(4)
        M[:3, :3] = s * Q
        M[:3, 3] = u
        copy.matrix_world = Matrix(M.tolist())
        camera = geo.orbit_camera(demo.target, demo.distance, azimuth, elevation, focal_px, width, height)
        clip = demo.distance * 10
    else:
        # Real photos: no subject to render, and no photo shoot set the renderer up.
        demo_render.setup_cycles(scene, samples=demo.args.samples, width=width, height=height)
        c0 = fitted["cameras"][0]
        centre = -np.asarray(c0["R"]).T @ np.asarray(c0["t"])
        target = np.mean(fitted["vertices"], axis=0)
        distance = float(np.linalg.norm(centre - target))
        camera = geo.orbit_camera(target, distance, azimuth, elevation, focal_px, width, height)
        clip = distance * 10
    cam_obj = demo_render.blender_camera(f"FaceSynth {name} camera", camera, clip_end=clip)
    _move_to("FaceSynth demo: new view", [copy, cam_obj])
    tmp = folder / f".{name}_fitted.png"
    demo_render.render(scene, cam_obj, tmp, [copy])
    pictures = [demo_render.read_image(tmp)]
    tmp.unlink()
    if demo.synthetic:
        tmp = folder / f".{name}_subject.png"
        demo_render.render(scene, cam_obj, tmp, [demo.subject["obj"], *demo.subject["eyes"]])
        pictures.append(demo_render.read_image(tmp))
        tmp.unlink()
    copy.hide_render = True
    copy.hide_set(True)
    if demo.synthetic:
        demo.new_view_error = geo.image_difference(pictures[0], pictures[1])
    stem = f"{name}_fitted_vs_subject" if demo.synthetic else f"{name}_fitted"
    return demo_render.write_png(folder / f"{stem}.png", side_by_side(pictures))


def stage_save(demo):
    import bpy

    path = demo.out / "demo.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), check_existing=False, copy=False)
    return {"blend": str(path)}


STAGES = [
    Stage("install", stage_install, required=True),
    Stage("generic_head", stage_generic_head, required=True),
    Stage("subject", stage_subject, synthetic_only=True, required=True),
    Stage("photographs", stage_photographs, synthetic_only=True, required=True),
    Stage("clicks", stage_clicks, synthetic_only=True, required=True),
    Stage("import", stage_import, required=True),
    Stage("fit", stage_fit),
    Stage("bake", stage_bake),
    Stage("evaluate", stage_evaluate, synthetic_only=True),
    Stage("pictures", stage_pictures),
    Stage("expressions", demo_expressions.stage_expressions, synthetic_only=True),
    Stage("expression_blend", demo_expressions.stage_expression_blend, synthetic_only=True),
    Stage("animation", demo_expressions.stage_animation, synthetic_only=True),
    Stage("export", demo_expressions.stage_export, synthetic_only=True),
    Stage("regions", demo_expressions.stage_regions, synthetic_only=True),
    Stage("save", stage_save),
    Stage("reload", demo_expressions.stage_reload, synthetic_only=True),
]


def run(demo, stages=STAGES):
    """Run the stages in order. A failed required stage stops the run; after any other failure
    the later stages still run where they have what they need (they raise ``Unavailable``
    otherwise). The report is written in every case."""
    report = {"mode": "synthetic" if demo.synthetic else "photos", "stages": [], "checks": demo.checks,
              "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                          "python": platform.python_version()}}
    started, cpu_started = time.perf_counter(), time.process_time()
    failed = False
    active = [s for s in stages if demo.synthetic or not s.synthetic_only]
    for k, stage in enumerate(active, 1):
        entry = {"name": stage.name}
        if failed and stage.name != "save":
            entry["status"] = "skipped"
            report["stages"].append(entry)
            continue
        log(f"stage {k}/{len(active)}: {stage.name}")
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            entry.update(stage.run(demo) or {})
            entry["status"] = "ok"
        except Unavailable as error:
            entry["status"] = "unavailable"
            entry["reason"] = str(error)
        except Exception as error:  # noqa: BLE001 - the report must say what broke
            entry["status"] = "failed"
            entry["error"] = f"{type(error).__name__}: {error}"
            if type(error).__name__ != "InputError":  # bad input: the one line below says it all
                traceback.print_exc()
            failed = failed or stage.required
        entry["seconds"] = round(time.perf_counter() - t0, 3)
        entry["cpu_seconds"] = round(time.process_time() - c0, 3)
        log(f"  {stage.name}: {entry['status']} in {entry['seconds']:.1f} s"
            + (f" ({entry.get('reason') or entry.get('error')})" if entry["status"] != "ok" else ""))
        report["stages"].append(entry)
    report["seconds"] = round(time.perf_counter() - started, 3)
    report["cpu_seconds"] = round(time.process_time() - cpu_started, 3)   # all threads (Cycles too)
    report["load_average"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    complete = all(s["status"] == "ok" for s in report["stages"])
    report["complete"] = complete
    report["passed"] = complete and all(c["passed"] for c in demo.checks)
    return report


#: Written into ``--out`` at the start of a run: the folder is the demo's to empty next time.
OUT_MARKER = ".facesynth-demo"


def _is_demo_out(out):
    return (out / OUT_MARKER).is_file() or (out / "report.json").is_file()


def _passed(out):
    try:
        return bool(json.loads((out / "report.json").read_text()).get("passed"))
    except (OSError, ValueError, AttributeError):
        return False


def fresh_out(out):
    """Empty ``out`` for a new run. A previous run there that passed moves to ``<out>.previous``
    (replacing an older one); one that did not is deleted. Returns the ``.previous`` folder, or
    None. ``ValueError`` when ``out`` is not empty and no demo wrote it (it is not ours to empty)."""
    previous = out.with_name(out.name + ".previous")
    if out.is_dir() and any(out.iterdir()):
        if not _is_demo_out(out):
            raise ValueError(f"--out {out}: the folder is not empty and no demo wrote it; give a new or empty folder")
        if _passed(out):
            shutil.rmtree(previous, ignore_errors=True)
            out.rename(previous)
        else:
            shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / OUT_MARKER).write_text("Written by scripts/demo.py: its next run empties this folder.\n")
    return previous if previous.is_dir() else None


def finish_out(previous, passed):
    """After a run: a run that passed makes the ``.previous`` one redundant; one that did not
    leaves it, and says where the last good results are."""
    if previous is None:
        return
    if passed:
        shutil.rmtree(previous, ignore_errors=True)
    else:
        log(f"the last run that passed is kept in {previous}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--zip", required=True, help="the built extension zip")
    parser.add_argument("--out", default="out", help="output folder")
    parser.add_argument("--photos", help="a folder of real photos (with --points)")
    parser.add_argument("--points", help="points.json for --photos")
    parser.add_argument("--seed", type=int, default=1998, help="random seed of the subject and the click noise")
    parser.add_argument("--views", type=int, default=5, choices=range(4, 7), metavar="{4,5,6}",
                        help="number of photographs (front, three-quarters, profiles)")
    parser.add_argument("--width", type=int, default=600)
    parser.add_argument("--height", type=int, default=800)
    parser.add_argument("--samples", type=int, default=8, help="Cycles samples per pixel")
    parser.add_argument("--focal-mm", type=float, default=85.0, help="lens on a 36 mm wide sensor")
    parser.add_argument("--unknown-focal", action="store_true",
                        help="leave the focal length out of points.json: the fit estimates it")
    parser.add_argument("--noise-px", type=float, default=1.0, help="click noise, standard deviation per axis")
    parser.add_argument("--texture-size", type=int, default=1024)
    parser.add_argument("--expression-width", type=int, default=300, help="the expression sessions' photos")
    parser.add_argument("--expression-height", type=int, default=400)
    parser.add_argument("--expression-samples", type=int, default=4)
    parser.add_argument("--expression-texture-size", type=int, default=512)
    args = parser.parse_args(argv)
    if (args.photos is None) != (args.points is None):
        parser.error("--photos and --points go together")
    if args.points and not pathlib.Path(args.points).is_file():
        parser.error(f"--points {args.points}: no such file")
    if args.photos and not pathlib.Path(args.photos).is_dir():
        parser.error(f"--photos {args.photos}: no such folder")
    args.views = min(args.views, len(geo.VIEWS))
    out = pathlib.Path(args.out).resolve()
    for given, name in ((args.photos, "--photos"), (args.points, "--points")):
        if given and pathlib.Path(given).resolve().is_relative_to(out):
            parser.error(f"{name} {given} is inside --out {out}, which each run empties: copy it elsewhere first")
    try:
        previous = fresh_out(out)
    except ValueError as error:
        parser.error(str(error))
    os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp(prefix="blender-user-", dir=out)
    demo = Demo(args)
    try:
        report = run(demo)
    finally:
        shutil.rmtree(os.environ["BLENDER_USER_RESOURCES"], ignore_errors=True)
    (out / "report.json").write_text(json.dumps(report, indent=2, default=_json_default) + "\n")
    _summary(report)
    log(f"wrote {out / 'report.json'} ({report['seconds']:.1f} s wall, {report['cpu_seconds']:.1f} s CPU)")
    failed_checks = [c for c in demo.checks if not c["passed"]]
    if failed_checks:
        log("FAILED checks: " + "; ".join(f"{c['name']} {c['value']} > {c['limit']} {c['unit']}" for c in failed_checks))
    if not report["complete"]:
        log("INCOMPLETE: " + ", ".join(f"{s['name']} {s['status']}" for s in report["stages"] if s["status"] != "ok"))
    finish_out(previous, report["passed"])
    if failed_checks or not report["complete"]:
        return 1
    log("all stages ran" + (" and all checks passed" if demo.checks else ""))
    return 0


def _summary(report):
    """One line per stage on stderr: status, time, the figures that matter."""
    keys = {"generic_head": ("source", "vertices", "features"), "subject": ("nonrigid_rms_mm",),
            "clicks": ("clicks_per_photo",), "fit": ("converged", "rms_px"),
            "evaluate": ("worst_rotation_deg", "surface_distance_mm"), "bake": ("size",),
            "export": ("morph_targets",)}
    for stage in report["stages"]:
        extra = {k: stage[k] for k in keys.get(stage["name"], ()) if k in stage}
        log(f"  {stage['name']:<13} {stage['status']:<11} {stage.get('seconds', 0):7.1f} s  "
            + json.dumps(extra, default=_json_default))


def _json_default(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, (set, frozenset)):
        return sorted(value)
    return str(value)


if __name__ == "__main__":
    sys.exit(main())
