"""Refine to Photos: ``facesynth.refine_to_photos`` moves the fitted head along its normals to
agree with the fitted photos (``core.refine``: photo-consistency of reprojected patches, coarse
to fine, smoothed; the features' vertices stay put; the photos' masks leave their black regions
out, and outline the head where the artist said so, ``services.refine.scene_masks``) and keeps
the result as its own shape key, "FaceSynth Refined", on top of "FaceSynth Fit" (``services.refine``), so a refit keeps working.
"Choose Smoothness" tries 0.5, 1, 2 and 4 and keeps the one under which the refinement best
predicts each photo from the others (``core.refine_smoothness``; needs the head's UVs, for the
bakes that predict). Undoable; the fit itself is not changed.
"""
import bpy
from bpy.props import BoolProperty, FloatProperty, IntProperty

from .. import strings
from ..services import head as head_service, refine as refine_service
from ..services.jobs import JobOperator, UserError


class FACESYNTH_OT_refine_to_photos(JobOperator, bpy.types.Operator):
    bl_idname = "facesynth.refine_to_photos"
    bl_label = strings.REFINE_LABEL
    bl_description = strings.REFINE_TIP
    bl_options = {"REGISTER", "UNDO"}

    smoothness: FloatProperty(name=strings.PROP_REFINE_SMOOTHNESS, default=0.5, min=0.01, max=100.0,
                              description=strings.PROP_REFINE_SMOOTHNESS_TIP)
    choose_smoothness: BoolProperty(name=strings.PROP_REFINE_CHOOSE, default=False,
                                    description=strings.PROP_REFINE_CHOOSE_TIP)
    levels: IntProperty(name=strings.PROP_REFINE_LEVELS, default=3, min=1, max=6,
                        description=strings.PROP_REFINE_LEVELS_TIP)

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "choose_smoothness")
        row = layout.row()
        row.enabled = not self.choose_smoothness  # the chosen value replaces it
        row.prop(self, "smoothness")
        layout.prop(self, "levels")

    @classmethod
    def poll(cls, context):
        settings = context.scene.facesynth
        if context.mode.startswith("EDIT"):
            cls.poll_message_set(strings.POLL_EDIT_MODE)
            return False
        if not settings.fitted or not any(p.fitted for p in settings.photos):
            cls.poll_message_set(strings.POLL_NOT_FITTED)
            return False
        return True

    def prepare(self, context):
        from ..services import state as state_service

        photo_set = state_service.active_set(context)
        if photo_set is not None and photo_set.kind == "EXPRESSION":
            # the refinement is the neutral's: an expression's photos would pull the neutral toward them
            raise UserError(strings.REFINE_EXPRESSION_SET.format(name=photo_set.name))
        try:
            obj, cameras, images, names, fixed = refine_service.scene_inputs(context.scene.facesynth)
            usable, silhouettes = refine_service.scene_masks(context.scene.facesynth)
        except ValueError as error:
            raise UserError(str(error)) from None
        if obj is None or obj.name not in bpy.data.objects:
            raise UserError(strings.BAKE_NO_OBJECT)
        head_service.check_head(obj)
        if len(cameras) < 2:
            raise UserError(strings.REFINE_TOO_FEW_PHOTOS.format(n=len(cameras)))
        triangles, _ = head_service.triangles(obj.data)
        tri_uvs = face_mask = None
        if self.choose_smoothness:
            if obj.data.uv_layers.active is None:
                raise UserError(strings.REFINE_CHOOSE_NO_UVS.format(name=obj.name))
            # the bakes that predict each photo bake what Bake bakes: the main material's triangles
            triangles, tri_uvs, _, face_mask = head_service.uv_triangles(obj)
        n = len(obj.data.vertices)
        return {"object": obj.name, "vertices": head_service.fitted_vertices(obj), "triangles": triangles,
                "cameras": cameras, "images": images, "fixed": [v for v in fixed if v < n],
                "smoothness": self.smoothness, "choose": self.choose_smoothness, "tri_uvs": tri_uvs,
                "face_mask": face_mask, "levels": self.levels, "usable": usable, "silhouettes": silhouettes}

    def compute(self, job, progress):
        from ...core.head_parts import parts_if_default_head
        from ...core.refine import refine_surface

        # The default head's eyeballs move rigidly, never bent (core.refine, "Rigid parts").
        parts = parts_if_default_head(job["vertices"])
        options = dict(fixed=job["fixed"], parts=parts, levels=job["levels"], usable=job["usable"],
                       masks=job["silhouettes"])

        def scaled(low, high):  # the core's progress over [low, high] of the bar (none without a bar)
            return None if progress is None else (lambda f, text="": progress(low + (high - low) * f, text))

        smoothness, share = job["smoothness"], 0.0
        if job.get("choose"):
            from ...core.refine_smoothness import choose_smoothness

            share = 0.9  # of the progress bar: 4 refinements and bakes per photo, then one
            chosen, job["scores"] = choose_smoothness(
                job["vertices"], job["triangles"], job["tri_uvs"], job["cameras"], job["images"],
                face_mask=job["face_mask"], progress=scaled(0.0, share), **options)
            if job["scores"]:  # with fewer than three photos nothing is held out: the field's value stays
                smoothness = chosen
        job["chosen"] = smoothness
        result = refine_surface(job["vertices"], job["triangles"], job["cameras"], job["images"],
                                smoothness=smoothness, progress=scaled(share, 1.0), **options)
        if max(p["data_vertices"] for p in result.passes) == 0:
            # no vertex scored: the key would be all zeros; say why instead, and change nothing
            raise UserError(strings.REFINE_NOTHING_SCORED_MASKS if job["usable"] is not None
                            else strings.REFINE_NOTHING_SCORED)
        return result

    def apply(self, context, job, result):
        import numpy as np

        obj = bpy.data.objects[job["object"]]
        refine_service.set_refined_key(obj, result.vertices - job["vertices"])
        moved = np.abs(result.offsets)
        self.report({"INFO"}, strings.REFINE_DONE.format(
            name=obj.name, photos=len(job["cameras"]), scored=int((result.confidence > 0).sum()),
            median=float(np.median(moved)), largest=float(moved.max()), key=refine_service.SHAPE_KEY))
        if job["choose"]:
            scores = job.get("scores") or {}
            self.report({"INFO"}, strings.REFINE_CHOSEN.format(
                smoothness=job["chosen"], scores=", ".join(f"{c:g}: {v:.2f} dB" for c, v in scores.items())
                or strings.REFINE_CHOSEN_NONE))
        return {"FINISHED"}


CLASSES = [FACESYNTH_OT_refine_to_photos]
