"""Steps 4 and 5, fit and deform: ``facesynth.fit``.

Runs the core's two-stage fit (``core.fitting``: pose from the initial features, then all of
them, Pighin et al. 1998 section 3.1) on the generic head in its local coordinates, with the
features bound to its vertices (the head's ``bindings``) and the points placed on the
photos of its active (neutral) photo set (clicked or detected points; proposals are left out). Results: one Blender camera per photo (focal, sensor, shift, the photo as background),
the 3D feature positions as empties parented to the head, the per-photo and per-feature
reprojection errors in the panel, and (unless ``deform`` is off) the fitted shape as the shape
key "FaceSynth Fit" on the head (the original stays the Basis) or as a new object (the head's own
``fitted_copy``, which the next New Object fit rewrites; never the head itself). A head that
has expressions gets its refitted neutral as its Basis, each expression keeping its offsets
from it (``services.expressions``).
"""
import json

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, StringProperty

from .. import strings
from ..services import cameras as camera_service, head as head_service, points as point_service
from ..services import expressions as expression_service, state as state_service
from ..services.jobs import JobOperator, UserError

#: Fewest bound features a photo needs to take part in an expression's capture (a pose with an
#: unknown focal length has 7 unknowns; 4 points give 8 equations). The neutral fit asks for the
#: core's own first-stage minimum, ``core.fitting.MIN_FEATURES_PER_PHOTO`` (6), which it would
#: otherwise refuse the whole fit for. A photo with fewer is left out with a warning.
MIN_POINTS_PER_PHOTO = 4
#: Fewest photos a fit runs on (``core.fitting.fit`` refuses fewer: one view does not measure depth).
MIN_PHOTOS = 2


def core_camera(photo):
    """The fitted ``core.camera.Camera`` of a photo (head-local coordinates), or None."""
    from ...core.camera import Camera

    if not photo.fitted:
        return None
    return Camera(np.array(photo.fit_R).reshape(3, 3), np.array(photo.fit_t), photo.fit_focal_px,
                  np.array(photo.fit_principal_point), photo.width, photo.height, image=photo.name)


class FACESYNTH_OT_fit(JobOperator, bpy.types.Operator):
    bl_idname = "facesynth.fit"
    bl_label = strings.FIT_LABEL
    bl_description = strings.FIT_TIP
    bl_options = {"REGISTER", "UNDO"}

    object: StringProperty(name=strings.PROP_OBJECT, description=strings.PROP_OBJECT_TIP)
    deform: BoolProperty(name=strings.PROP_DEFORM, default=True, description=strings.PROP_DEFORM_TIP)
    deform_target: EnumProperty(name=strings.PROP_DEFORM_TARGET, items=[
        ("SETTINGS", strings.DEFORM_SETTINGS, strings.DEFORM_SETTINGS_TIP),
        ("SHAPE_KEY", strings.DEFORM_SHAPE_KEY, strings.DEFORM_SHAPE_KEY_TIP),
        ("NEW_OBJECT", strings.DEFORM_NEW_OBJECT, strings.DEFORM_NEW_OBJECT_TIP)], default="SETTINGS")
    refine: BoolProperty(name=strings.PROP_REFINE, default=True, description=strings.PROP_REFINE_TIP)

    @classmethod
    def poll(cls, context):
        if context.mode.startswith("EDIT"):  # edits not yet in the mesh; a shape key written now is lost
            cls.poll_message_set(strings.POLL_EDIT_MODE)
            return False
        # the head execute fits (resolve_head: the active mesh object, else the Head field), so
        # that the button is never greyed out for one head and then fits another
        try:
            head = head_service.resolve_head(context)
        except head_service.HeadError as error:
            cls.poll_message_set(str(error))
            return False
        work = state_service.Workspace(state_service.state_for_head(context.scene, head))
        if not len(work.photos):
            cls.poll_message_set(strings.FIT_POLL_NO_PHOTOS.format(head=head.name))
            return False
        if not len(work.bindings):
            cls.poll_message_set(strings.FIT_POLL_NO_BINDINGS.format(head=head.name))
            return False
        if not point_service.placed_names(work):
            cls.poll_message_set(strings.FIT_POLL_NO_POINTS.format(head=head.name))
            return False
        return True

    # -- main thread: read the scene -------------------------------------------------------
    def prepare(self, context):
        settings = context.scene.facesynth
        head = head_service.resolve_head(context, self.object)
        target = settings.deform_target if self.deform_target == "SETTINGS" else self.deform_target
        return fit_job(context, head, self.deform and settings.deform, target, self.refine and settings.refine,
                       self.report)

    # -- any thread: the core ----------------------------------------------------------------
    def compute(self, job, progress):
        return compute_fit(job, progress)

    # -- main thread: write the results ------------------------------------------------------
    def apply(self, context, job, outcome):
        photo_set = apply_fit(context, job, outcome)
        result = outcome[0]
        if result.converged:
            self.report({"INFO"}, strings.FIT_DONE.format(head=job["head"], n=len(result.cameras),
                                                          rms=photo_set.fit_rms_px))
        else:
            self.report({"WARNING"}, strings.FIT_NOT_CONVERGED.format(rms=photo_set.fit_rms_px))
        unmeasured = [p["image"] for p in result.report["photos"] if p.get("focal_at_bound")]
        if unmeasured:  # a nearly orthographic view: the points do not measure its focal length
            self.report({"WARNING"}, strings.FIT_FOCAL_AT_BOUND.format(photos=", ".join(unmeasured)))
        return {"FINISHED"}


def fit_job(context, head, deform, target, refine, report=None, start=None, mesh=None):
    """The fit's input read from the scene (main thread): the head's active (neutral) set's
    fit-worthy points, its bindings and mesh, as plain values. ``start``: a previous
    ``FitResult`` to warm-start from, ``mesh``: the head's (Basis vertices, triangles) already
    read (both from ``services.live`` during a drag). Raises UserError."""
    from ...core.fitting import MIN_FEATURES_PER_PHOTO
    from ...core.formats import PointsFile

    scene = context.scene
    report = report or (lambda *_args: None)
    for note in head_service.check_head(head):
        report({"WARNING"}, note)
    camera_service.head_transform(head)  # refuse a non-uniform scale before the work
    head_state = state_service.state_for_head(scene, head)
    work = state_service.Workspace(head_state)
    photo_set = work.photo_set
    if photo_set is None or not len(photo_set.photos):
        raise UserError(strings.POLL_NO_PHOTOS)
    if photo_set.kind == "EXPRESSION":
        raise UserError(strings.FIT_EXPRESSION_SET.format(name=photo_set.name))
    bound = point_service.bindings(work)
    n_vertices = len(head.data.vertices)
    bad = [n for n, v in bound.items() if v >= n_vertices]
    if bad:
        raise UserError(strings.FIT_BAD_BINDINGS.format(head=head.name, n=n_vertices, names=_some(bad)))
    unbound = sorted(point_service.placed_names(work) - set(bound))
    if unbound:
        report({"WARNING"}, strings.FIT_UNBOUND.format(names=", ".join(unbound)))
    initial = [f.name for f in work.features if f.initial and f.name in bound] or None
    photos, indices = photo_points(photo_set, bound, report, min_points=MIN_FEATURES_PER_PHOTO,
                                   min_photos=MIN_PHOTOS, posed_from=initial)
    points_file = PointsFile(photos, initial)
    if mesh is None:
        vertices = head_service.base_vertices(head)
        triangles, _ = head_service.triangles(head.data)
    else:
        vertices, triangles = mesh
    used = sorted({n for p in photos for n in p.points})
    return {"head": head.name, "set": head_state.active_set, "points": points_file, "indices": indices,
            "vertices": vertices, "triangles": triangles,
            "landmarks": {n: bound[n] for n in used}, "deform": deform, "target": target,
            "refine": refine, "start": start,
            # what the core's messages name (there is no points.json in Blender), as the capture's
            "source": f"{photo_set.name} (points of {head.name})", "landmarks_source": f"{head.name} bindings"}


def compute_fit(job, progress=None):
    """The core's fit of a ``fit_job`` (any thread): (FitResult, deformed vertices or None)."""
    from ...core import fitting, head_parts

    landmarks = job["landmarks"]
    start = job.get("start")
    if job["deform"]:
        # the default head's eyeballs move rigidly (issue 15); any other head: none known
        return fitting.fit_and_deform(
            job["points"], (job["vertices"], job["triangles"]), landmarks,
            refine=job["refine"], progress=progress, start=start,
            rigid_parts=head_parts.parts_if_default_head(job["vertices"]),
            source=job.get("source", "points.json"), landmarks_source=job.get("landmarks_source"))
    generic = {n: job["vertices"][v] for n, v in landmarks.items()}
    result = fitting.fit(job["points"], generic, mesh_vertices=job["vertices"],
                         mesh_triangles=job["triangles"], refine=job["refine"], progress=progress, start=start,
                         source=job.get("source", "points.json"))
    return result, None


def apply_fit(context, job, outcome):
    """Write a fit's results into the scene (main thread): cameras, errors, feature empties, the
    fitted shape (``foreach_set``), proposals for the features not placed on a photo; the result
    is kept for the next warm start (``services.live``). Returns the fitted photo set."""
    from ..services import live, proposals

    result, deformed = outcome
    scene = context.scene
    head = bpy.data.objects[job["head"]]
    head_state = state_service.bind_head(scene, head)  # adopts the pending photos it fitted
    photo_set = head_state.photo_sets[job["set"]]
    report = result.report or {}
    write_photo_results(scene, head_state, photo_set, job["indices"], result.cameras, result.points3d,
                        report.get("photos") or [], head)
    write_feature_results(scene, head_state, head, result, report)
    write_set_summary(photo_set, result.converged, result.iterations, report, result.points3d)
    if deformed is not None:
        deformed = np.asarray(deformed, dtype=np.float64)
        if job["target"] == "NEW_OBJECT":
            existing = fitted_copy(head_state, head)
            if existing is not None and len(existing.data.vertices) == len(deformed) \
                    and expression_service.has_expressions(existing):
                expression_service.set_neutral(existing, deformed)  # its expressions keep their offsets
            else:
                existing = head_service.new_fitted_object(head, deformed, existing)
            head_state.fitted_copy = head_state.fitted_object = existing
        else:
            head_service.set_fit_shape_key(head, deformed)
            head_state.fitted_object = head
    view_fitted_photo(scene, photo_set, job["indices"])
    proposals.propose_projected(state_service.Workspace(head_state), head, photo_set)
    live.remember(head, job["set"], job, result)
    return photo_set


def fitted_copy(head_state, head):
    """The object a New Object fit of ``head`` writes into: the head's earlier New Object result
    (``fitted_copy``; for a file saved before it was kept, ``fitted_object`` when that is not the
    head), or None for a new one. Never the head itself, whatever ``fitted_object`` says after a
    Shape Key fit: the New Object target leaves the head as it is."""
    for candidate in (head_state.fitted_copy, head_state.fitted_object):
        if candidate is not None and candidate != head and candidate.type == "MESH" \
                and candidate.name in bpy.data.objects:
            return candidate
    return None


def photo_points(photo_set, bound, report=None, min_points=MIN_POINTS_PER_PHOTO, min_photos=1, posed_from=False):
    """The set's photos as ``core.formats.PhotoPoints`` with their bound, fit-worthy points
    (clicked or detected), and their indices in the set. Photos nobody clicked on yet, and photos
    with fewer than ``min_points`` points (an artist midway through clicking one), are left out
    with a warning naming them, as long as ``min_photos`` photos remain (the fit: ``MIN_PHOTOS``);
    else UserError naming the first too-sparse photo and the features missing there.
    ``posed_from``: the fit's initial features (a list, or None for the core's default), to also
    leave out the photos that show fewer than ``min_points`` features that are initial or placed
    on another photo too (``core.fitting.unposable_photos``: the neutral fit refuses them).
    False: no such check."""
    from ...core.fitting import unposable_photos
    from ...core.formats import PhotoPoints, PointsFile

    from ...core.formats import far_outside

    photos, indices, skipped, sparse, unbound, outside = [], [], [], [], [], []
    for index, photo in enumerate(photo_set.photos):
        placed = point_service.fit_points(photo)
        points = {n: xy for n, xy in placed.items() if n in bound}
        outside += [strings.FIT_POINT_OUTSIDE.format(name=n, photo=photo.name, x=xy[0], y=xy[1])
                    for n, xy in points.items() if far_outside(xy[0], xy[1], photo.width, photo.height)]
        if not points:  # a photo nobody clicked on yet, or its points on no bound feature: left out
            if placed:
                unbound.append((photo.name, sorted(placed)))
            else:
                skipped.append(photo.name)
            continue
        if len(points) < min_points:  # not enough for its pose yet: left out too
            sparse.append((photo.name, points))
            continue
        sources, confidence = point_service.fit_annotations(photo, points)
        photos.append(PhotoPoints(photo.name, photo.width, photo.height, point_service.photo_focal_px(photo),
                                  point_service.photo_principal_point(photo), points,
                                  sources=sources, confidence=confidence))
        indices.append(index)
    unposed = [] if posed_from is False else unposable_photos(PointsFile(photos, posed_from), bound, min_points)
    if unposed:
        out = {k for k, _ in unposed}
        if len(photos) - len(out) < min_photos and not sparse:  # leaving them out leaves no fit
            k, n = unposed[0]
            raise UserError(strings.FIT_TOO_FEW_SHARED.format(photo=photos[k].image, n=n, need=min_points))
        unposed = [(photos[k].image, n) for k, n in unposed]
        kept = [k for k in range(len(photos)) if k not in out]
        photos, indices = [photos[k] for k in kept], [indices[k] for k in kept]
    if sparse and len(photos) < min_photos:  # leaving them out leaves no fit: say what to place
        name, points = sparse[0]
        missing = [n for n in bound if n not in points]
        raise UserError(strings.FIT_TOO_FEW.format(
            photo=name, n=len(points), need=min_points, missing=_some(missing)))
    if report is not None:
        if skipped:
            report({"WARNING"}, strings.FIT_SKIPPED.format(names=", ".join(skipped)))
        if outside:
            report({"WARNING"}, strings.FIT_POINTS_OUTSIDE.format(points="; ".join(outside)))
        if unbound:
            report({"WARNING"}, strings.FIT_UNBOUND_SKIPPED.format(
                names=", ".join(name for name, _ in unbound), features=_some(unbound[0][1])))
        if sparse:
            report({"WARNING"}, strings.FIT_SPARSE_SKIPPED.format(
                need=min_points, photos=", ".join(
                    strings.FIT_SPARSE_PHOTO.format(photo=name, n=len(points)) for name, points in sparse)))
        if unposed:
            report({"WARNING"}, strings.FIT_UNPOSABLE_SKIPPED.format(
                need=min_points, photos=", ".join(
                    strings.FIT_SPARSE_PHOTO.format(photo=name, n=n) for name, n in unposed)))
    return photos, indices


def write_photo_results(scene, head_state, photo_set, indices, result_cameras, points3d, photo_reports, head):
    """Each fitted photo's camera (head-local R, t, focal), its errors, and its Blender camera in
    the set's collection; the set's other photos are marked not fitted."""
    for photo in photo_set.photos:
        photo.fitted = False
        photo.rms_px, photo.worst_px, photo.worst_feature = -1.0, -1.0, ""
    collection = state_service.set_collection(scene, head_state, photo_set)
    start = state_service.prefix(head_state, photo_set)
    for i, (index, camera) in enumerate(zip(indices, result_cameras)):
        photo = photo_set.photos[index]
        photo.fitted = True
        photo.fit_R = tuple(float(v) for v in np.asarray(camera.R).reshape(-1))
        photo.fit_t = tuple(float(v) for v in camera.t)
        photo.fit_focal_px = float(camera.focal_px)
        photo.fit_principal_point = tuple(float(v) for v in camera.principal_point)
        errors = []
        for point in photo.points:
            if point.name in points3d:
                e = float(np.linalg.norm(camera.project(np.asarray(points3d[point.name])[None])[0]
                                         - np.array(point.co)))
                point.error_px = e
                errors.append((e, point.name))
            else:
                point.error_px = -1.0
        entry = photo_reports[i] if i < len(photo_reports) else {}
        rms = entry.get("rms_px")
        photo.rms_px = float(rms) if rms is not None else (
            float(np.sqrt(np.mean([e * e for e, _ in errors]))) if errors else -1.0)
        worst = max(errors) if errors else (-1.0, "")
        photo.worst_px, photo.worst_feature = worst
        photo.camera = camera_service.make_or_update_camera(
            scene, photo.name, camera, head, existing=photo.camera, image=photo.image,
            collection=collection, prefix=start)


def write_feature_results(scene, head_state, head, result, report):
    """The 3D features as empties parented to the head (in "FaceSynth <head> Features") and each
    feature's errors; a feature no longer placed loses its empty."""
    features_coll = state_service.features_collection(scene, head_state)
    feature_reports = report.get("features") or {}
    for name, X in result.points3d.items():
        feature = point_service.ensure_feature(head_state, name)
        empty = feature.empty
        if empty is None or empty.name not in bpy.data.objects:
            empty = bpy.data.objects.new(f"{state_service.prefix(head_state)} Feature {name}", None)
            empty.empty_display_type = "SPHERE"
            features_coll.objects.link(empty)
            feature.empty = empty
        empty.empty_display_size = 0.005 * max(head.dimensions) / max(head.matrix_world.to_scale()[0], 1e-12) \
            if max(head.dimensions) > 0 else 0.01
        empty.parent = head
        empty.matrix_parent_inverse.identity()
        empty.location = tuple(float(v) for v in X)
        info = feature_reports.get(name, {})
        feature.rms_px = float(info.get("rms_px", -1.0) if info.get("rms_px") is not None else -1.0)
        feature.photos = int(info.get("photos", 0) or 0)
        feature.single_view = bool(info.get("single_view", name in (getattr(result, "single_view", None) or ())))
    for feature in head_state.features:
        if feature.name not in result.points3d:
            feature.rms_px = -1.0
            feature.photos = 0
            if feature.empty is not None and feature.empty.name in bpy.data.objects:
                bpy.data.objects.remove(feature.empty)  # no stale position from an earlier fit
            feature.empty = None


def write_set_summary(photo_set, converged, iterations, report, points3d):
    """The set's fit summary: converged, iterations, rms (the last stage's, else the photos'),
    report.json and the 3D features."""
    photo_set.fitted = True
    photo_set.fit_converged = bool(converged)
    photo_set.fit_iterations = int(iterations or 0)
    stages = report.get("stages") or []
    rms_all = [p.rms_px for p in photo_set.photos if p.rms_px >= 0]
    if stages and stages[-1].get("rms_px") is not None:
        photo_set.fit_rms_px = float(stages[-1]["rms_px"])
    elif report.get("rms_px") is not None:
        photo_set.fit_rms_px = float(report["rms_px"])
    else:
        photo_set.fit_rms_px = float(np.sqrt(np.mean(np.square(rms_all)))) if rms_all else -1.0
    photo_set.fit_report = json.dumps(report, default=_json_default)
    photo_set.fit_points3d = json.dumps({n: [float(v) for v in X] for n, X in points3d.items()})


def set_points3d(photo_set):
    """{name: (3,) array} of the set's fitted 3D features (head-local)."""
    if not photo_set.fit_points3d:
        return {}
    return {n: np.asarray(X, dtype=np.float64) for n, X in json.loads(photo_set.fit_points3d).items()}


def view_fitted_photo(scene, photo_set, indices):
    """Look through the active photo's camera (or the first fitted one's)."""
    index = photo_set.active_photo if photo_set.active_photo in indices else indices[0]
    photo = photo_set.photos[index]
    scene.camera = photo.camera
    camera_service.set_render_resolution(scene, photo.width, photo.height)


def _some(names, at_most=12):
    """Names for a one-line report: the first ``at_most``, then how many in all."""
    names = list(names)
    return ", ".join(names[:at_most]) + (f" ... ({len(names)} in all)" if len(names) > at_most else "")


def _json_default(value):
    if isinstance(value, (set, tuple)):
        return list(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return str(value)


CLASSES = [FACESYNTH_OT_fit]
