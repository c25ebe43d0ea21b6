"""``facesynth.import_detector_points``: a landmark detector's points onto the active photo.

Reads an iBUG 300-W ``.pts`` file, a dlib XML landmark file (``.xml``: the image named like the
active photo, or the file's only image; ``face`` -1 takes the largest box) or MediaPipe Face
Mesh JSON (``.json``, normalised by the photo's width and height) with ``core.landmark_import``,
which converts them to FORMATS.md's pixel convention (.pts - 0.5, dlib + 0.5, MediaPipe x * W,
y * H), and names them through the default feature set's ``ibug68`` / ``mediapipe468``
equivalents. The features found are placed on the active photo where it has no point of that
name yet: a detection never replaces a point the artist placed (``core.merge``'s rule, through
``bridge.merge_detected_points``); its other points stay. A bad file is reported and nothing
changes.
"""
import os

import bpy
from bpy.props import IntProperty, StringProperty

from .. import bridge, strings
from ..services import points as point_service, state as state_service


class FACESYNTH_OT_import_detector_points(bpy.types.Operator):
    bl_idname = "facesynth.import_detector_points"
    bl_label = strings.IMPORT_DETECTOR_POINTS_LABEL
    bl_description = strings.IMPORT_DETECTOR_POINTS_TIP
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(subtype="FILE_PATH", options={"SKIP_SAVE"})
    filter_glob: StringProperty(default="*.pts;*.xml;*.json", options={"HIDDEN"})
    face: IntProperty(name=strings.PROP_DETECTOR_FACE, description=strings.PROP_DETECTOR_FACE_TIP,
                      default=-1, min=-1)

    @classmethod
    def poll(cls, context):
        settings = state_service.workspace(context)
        if not len(settings.photos):
            cls.poll_message_set(strings.POLL_NO_PHOTOS)
            return False
        return True

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        from ...core import generic_head, landmark_import
        from ...core.errors import InputError

        settings = state_service.workspace(context)
        if not self.filepath:
            self.report({"ERROR"}, strings.NO_FILEPATH)
            return {"CANCELLED"}
        photo = settings.photos[min(settings.active_photo, len(settings.photos) - 1)]
        path = bpy.path.abspath(self.filepath)
        kind = os.path.splitext(path)[1].lower()
        try:
            if kind == ".pts":
                points, scheme = landmark_import.read_pts(path), "ibug68"
            elif kind == ".xml":
                images = landmark_import.read_dlib_xml(path)
                wanted = photo.name if len(images) > 1 else None
                _, _, face = landmark_import.select_dlib_face(
                    images, wanted, None if self.face < 0 else self.face, source=path)
                points, scheme = face.points, "ibug68"
            elif kind == ".json":
                points = landmark_import.read_mediapipe(path, photo.width, photo.height)
                scheme = "mediapipe468"
            else:
                self.report({"ERROR"}, strings.IMPORT_DETECTOR_POINTS_KIND.format(path=path))
                return {"CANCELLED"}
            features = generic_head.default_features()
        except InputError as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        named = landmark_import.map_to_features(points, features, scheme)
        sources = {p.name: p.source for p in photo.points if p.source != "clicked"}
        named, kept = bridge.merge_detected_points(point_service.photo_points(photo), named, sources)
        # Features new to the list come with their description and side; existing ones are left as they are.
        missing = [f for f in features if f["name"] in named and settings.features.get(f["name"]) is None]
        if missing:
            point_service.set_features(settings, missing)
        for name, xy in named.items():
            point_service.set_point(photo, name, xy, source="detected")
        message = strings.IMPORT_DETECTOR_POINTS_DONE.format(n=len(named), photo=photo.name,
                                                             source=os.path.basename(path))
        if kept:
            message += strings.IMPORT_DETECTOR_POINTS_KEPT.format(n=len(kept))
        self.report({"INFO"}, message)
        return {"FINISHED"}


CLASSES = [FACESYNTH_OT_import_detector_points]
