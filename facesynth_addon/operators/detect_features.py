"""``facesynth.detect_features``: feature points found on the photos by MediaPipe's face mesh.

The detector comes with the separate FaceSynth Detector extension (``facesynth_detector``, its
wheels carry mediapipe and the models); without it the operator reports how to get it and
changes nothing. The photos are those whose image planes are selected, or all of them. Each is
read from its Blender image (already upright: FORMATS.md's pixels), the largest face's landmarks
facing the camera are named through the default feature set (``core.detect``) and placed where
the photo has no point of that name yet: a detection never replaces a placed point
(``core.merge``'s rule, through ``bridge.merge_detected_points``). Photos without a face are
named in the report.
"""
import numpy as np

import bpy
from bpy.props import BoolProperty

from .. import bridge, strings
from ..services import photos as photo_service
from ..services import points as point_service, state as state_service


def target_photos(settings, context, all_photos=False):
    """The photos whose image planes are selected, or every photo when none is (or ``all_photos``)."""
    photos = list(settings.photos)
    if all_photos:
        return photos
    selected = [p for p in photos if p.plane is not None and p.plane.select_get(view_layer=context.view_layer)]
    return selected or photos


def photo_rgb8(photo):
    """The photo's Blender image as (H, W, 3) uint8, top row first, sRGB-encoded as stored."""
    rgba = photo_service.image_pixels(photo.image)
    return (np.clip(rgba[..., :3], 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


class FACESYNTH_OT_detect_features(bpy.types.Operator):
    bl_idname = "facesynth.detect_features"
    bl_label = strings.DETECT_FEATURES_LABEL
    bl_description = strings.DETECT_FEATURES_TIP
    bl_options = {"REGISTER", "UNDO"}

    # SKIP_SAVE: Blender would otherwise keep the last value, and a later call on the selected
    # photo would detect on every photo again (over points the artist had removed)
    all_photos: BoolProperty(name=strings.PROP_DETECT_ALL, description=strings.PROP_DETECT_ALL_TIP, default=False,
                             options={"SKIP_SAVE"})

    @classmethod
    def poll(cls, context):
        if not len(state_service.workspace(context).photos):
            cls.poll_message_set(strings.POLL_NO_PHOTOS)
            return False
        return True

    def execute(self, context):
        from ...core import detect, generic_head

        available, _ = detect.detector_status()
        if not available:
            self.report({"ERROR"}, strings.DETECT_FEATURES_MISSING)
            return {"CANCELLED"}
        settings = state_service.workspace(context)
        features = generic_head.default_features()
        found, no_face, unreadable, placed, kept = [], [], [], 0, 0
        with detect.FaceMeshDetector() as detector:
            for photo in target_photos(settings, context, self.all_photos):
                if not photo_service.image_is_available(photo.image):
                    unreadable.append(photo.name)
                    continue
                rgb = photo_rgb8(photo)
                face = detector.largest(rgb) if min(rgb.shape[:2]) >= detect.MIN_SIDE else None
                points = detect.detected_points(face, features)[0] if face is not None else {}
                if not points:
                    no_face.append(photo.name)
                    continue
                if (rgb.shape[1], rgb.shape[0]) != (photo.width, photo.height):   # pixels in the photo's size
                    scale = np.array([photo.width / rgb.shape[1], photo.height / rgb.shape[0]])
                    points = {n: (np.asarray(xy) * scale).tolist() for n, xy in points.items()}
                sources = {p.name: p.source for p in photo.points if p.source != "clicked"}
                place, kept_here = bridge.merge_detected_points(point_service.photo_points(photo), points, sources)
                missing = [f for f in features if f["name"] in place and settings.features.get(f["name"]) is None]
                if missing:
                    point_service.set_features(settings, missing)
                confidence = detect.point_confidence(list(place), face.score, features)
                for name, xy in place.items():
                    point_service.set_point(photo, name, xy, source="detected", confidence=confidence.get(name))
                found.append(photo.name)
                placed += len(place)
                kept += len(kept_here)
        if not found:
            self.report({"ERROR"}, strings.DETECT_FEATURES_NONE.format(photos=", ".join(no_face + unreadable)))
            return {"CANCELLED"}
        message = strings.DETECT_FEATURES_DONE.format(n=placed, k=len(found))
        if kept:
            message += strings.IMPORT_DETECTOR_POINTS_KEPT.format(n=kept)
        if no_face:
            message += strings.DETECT_FEATURES_NO_FACE.format(photos=", ".join(no_face))
        if unreadable:
            message += strings.DETECT_FEATURES_UNREADABLE.format(photos=", ".join(unreadable))
        self.report({"WARNING"} if no_face or unreadable else {"INFO"}, message)
        return {"FINISHED"}


CLASSES = [FACESYNTH_OT_detect_features]
