"""Align Cameras to Photos: ``facesynth.align_cameras`` moves each fitted camera of the active
photo set until the head, textured from the set's other photos, agrees with its own photo
(``core.camera_align``: direct image alignment of the high-passed luminance, damped Jacobi rounds
over the cameras, then rounds alternating with the refinement of the head). Cameras fitted to detected points are a few degrees off (issue 15); the
texture and the refinement inherit it.

What it writes: each photo's fitted camera (pose and, where the lens is not known, focal
length) and its Blender camera, and the features' reprojection errors through the moved
cameras. The head, the features and the points are not changed. Undoable; a refit (Fit, or a
dragged point) puts the fitted cameras back. Run it after Fit and before Refine to Photos and
Bake Texture, as ``python -m core align`` runs between ``fit`` and ``bake``.
"""
import bpy
from bpy.props import BoolProperty, IntProperty

from .. import strings
from ..services import head as head_service, state as state_service
from ..services import points as point_service
from ..services.jobs import JobOperator, UserError


class FACESYNTH_OT_align_cameras(JobOperator, bpy.types.Operator):
    bl_idname = "facesynth.align_cameras"
    bl_label = strings.ALIGN_LABEL
    bl_description = strings.ALIGN_TIP
    bl_options = {"REGISTER", "UNDO"}

    # core.camera_align.ROUNDS, REFINE_ROUNDS (Blender reads the defaults before the core is imported)
    rounds: IntProperty(name=strings.PROP_ALIGN_ROUNDS, default=6, min=1, max=10,
                        description=strings.PROP_ALIGN_ROUNDS_TIP)
    focal: BoolProperty(name=strings.PROP_ALIGN_FOCAL, default=True, description=strings.PROP_ALIGN_FOCAL_TIP)
    size: IntProperty(name=strings.PROP_ALIGN_SIZE, default=1024, min=64, max=8192,
                      description=strings.PROP_ALIGN_SIZE_TIP)
    refine_rounds: IntProperty(name=strings.PROP_ALIGN_REFINE_ROUNDS, default=4, min=0, max=10,
                               description=strings.PROP_ALIGN_REFINE_ROUNDS_TIP)

    @classmethod
    def poll(cls, context):
        settings = context.scene.facesynth
        if context.mode.startswith("EDIT"):
            cls.poll_message_set(strings.POLL_EDIT_MODE)
            return False
        if not settings.fitted or sum(p.fitted for p in settings.photos) < 2:
            cls.poll_message_set(strings.POLL_NOT_FITTED)
            return False
        return True

    def prepare(self, context):
        from .bake import bake_target, checked_head_photos, set_vertices

        work = state_service.workspace(context)
        photo_set = work.photo_set
        if photo_set is None:
            raise UserError(strings.POLL_NOT_FITTED)
        obj = bake_target(work)
        photos = checked_head_photos(obj, photo_set, strings.ALIGN_NO_UVS)
        if len(photos.cameras) < 2:
            raise UserError(strings.ALIGN_TOO_FEW_PHOTOS.format(n=len(photos.cameras)))
        # against the material the bake bakes (the one with most of the UV tile)
        triangles, tri_uvs, _, face_mask = head_service.uv_triangles(obj)
        if face_mask is not None:
            triangles, tri_uvs = triangles[face_mask], tri_uvs[face_mask]
        # a photo whose lens is known (given, or from its EXIF) keeps its focal length
        focal = [self.focal and point_service.photo_focal_px(photo_set.photos[i]) is None for i in photos.indices]
        vertices = set_vertices(obj, photo_set)
        # the refinement rounds hold the features where the fit put them, as Refine to Photos does
        fixed = sorted({b.vertex for b in work.bindings if b.vertex < len(vertices)})
        return {"object": obj.name, "set": work.state.active_set, "vertices": vertices,
                "triangles": triangles, "tri_uvs": tri_uvs, "photos": photos, "focal": focal,
                "rounds": int(self.rounds), "size": int(self.size), "refine_rounds": int(self.refine_rounds),
                "fixed": fixed}

    def compute(self, job, progress):
        from ...core.camera_align import align_cameras
        from ...core.head_parts import parts_if_default_head

        photos = job["photos"]
        return align_cameras(job["vertices"], job["triangles"], job["tri_uvs"], photos.cameras, photos.images,
                             rounds=job["rounds"], focal=job["focal"], size=job["size"], masks=photos.any_mask(),
                             progress=progress, refine_rounds=job["refine_rounds"], fixed=job["fixed"],
                             parts=parts_if_default_head(job["vertices"]))

    def apply(self, context, job, results):
        from ...core.camera import rotation_angle_deg
        from .fit import set_points3d, write_photo_results

        head_state = state_service.head_state(context)
        photo_set = head_state.photo_sets[job["set"]]
        head = state_service.owner(head_state)
        photos = job["photos"]
        aligned = [r.camera for r in results]
        for camera, name in zip(aligned, photos.names):
            camera.image = name
        # the fit's errors and cameras are rewritten for the moved cameras; the features stay
        write_photo_results(context.scene, head_state, photo_set, photos.indices, aligned, set_points3d(photo_set),
                            [], head)
        turned = [rotation_angle_deg(a.R, b.R) for a, b in zip(photos.cameras, aligned)]
        changes = [f"{name} {b.focal_px / a.focal_px - 1:+.1%}"   # named: a photo whose lens is given is left out
                   for name, a, b, f in zip(photos.names, photos.cameras, aligned, job["focal"]) if f]
        self.report({"INFO"}, strings.ALIGN_DONE.format(
            name=head.name if head is not None else job["object"], n=len(aligned), rounds=job["rounds"],
            low=min(turned), high=max(turned),
            focal=strings.ALIGN_FOCAL_CHANGES.format(changes=", ".join(changes)) if changes else ""))
        kept = [name for name, r in zip(photos.names, results) if not r.moved]
        if kept:
            self.report({"WARNING"}, strings.ALIGN_KEPT.format(photos=", ".join(kept)))
        return {"FINISHED"}


CLASSES = [FACESYNTH_OT_align_cameras]
