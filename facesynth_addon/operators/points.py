"""Step 3, feature points in and out: ``facesynth.import_points``, ``facesynth.export_points``
(points.json), ``facesynth.import_landmarks`` and ``facesynth.export_landmarks`` (landmarks.json:
features bound to vertices of the generic head). Files are read and validated by ``core.formats``; a file that does not match
is reported and nothing in the scene changes."""
import os
import pathlib

import bpy
import numpy as np
from bpy.props import BoolProperty, StringProperty

from .. import strings
from ..services import head as head_service, photos as photo_service, points as point_service
from ..services import state as state_service
from .photos import add_photo


def _json_filter():
    return StringProperty(default="*.json", options={"HIDDEN"})


class FACESYNTH_OT_import_points(bpy.types.Operator):
    bl_idname = "facesynth.import_points"
    bl_label = strings.IMPORT_POINTS_LABEL
    bl_description = strings.IMPORT_POINTS_TIP
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(subtype="FILE_PATH", options={"SKIP_SAVE"})
    filter_glob: _json_filter()
    replace: BoolProperty(name=strings.PROP_REPLACE_POINTS, default=True, description=strings.PROP_REPLACE_POINTS_TIP)

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        from ...core import formats
        from ...core.errors import InputError

        settings = state_service.workspace(context)
        path = bpy.path.abspath(self.filepath)
        try:
            points_file = formats.read_points(path)
            sources = _sources(formats.load_json(path), len(points_file.photos))
            plan = self._plan(settings, points_file, os.path.basename(path))
        except (InputError, photo_service.PhotoError) as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        missing = []
        for i, (entry, photo, image) in enumerate(plan):
            if photo is None:
                photo = add_photo(context.scene, entry.image, image, width=entry.width, height=entry.height,
                                  state=settings.state)
                photo.name = os.path.basename(entry.image)
                if image is None:
                    missing.append(entry.image)
            if self.replace:
                photo.points.clear()
            if entry.focal_px is not None:
                photo.focal_px = entry.focal_px
                if entry.focal_mm is not None:
                    photo.focal_mm = entry.focal_mm
                    photo.sensor_width_mm = entry.sensor_width_mm or photo.sensor_width_mm
                photo.focal_source = "POINTS"
            centre = np.array([entry.width / 2.0, entry.height / 2.0])
            if np.abs(np.asarray(entry.principal_point) - centre).max() > 1e-9:
                photo.use_principal_point = True
                photo.principal_point = tuple(float(v) for v in entry.principal_point)
            for name, xy in entry.points.items():
                point_service.ensure_feature(settings, name)
                # core.formats parses ``sources`` once it knows them (PhotoPoints.sources); until then
                # they are read from the file here
                found = getattr(entry, "sources", None) or sources[i]
                point_service.set_point(photo, name, xy, source=found.get(name, "clicked"),
                                        confidence=(entry.confidence or {}).get(name))
        if points_file.initial:
            for feature in settings.features:
                feature.initial = feature.name in points_file.initial
        n = sum(len(e.points) for e, _, _ in plan)
        self.report({"INFO"}, strings.IMPORT_POINTS_DONE.format(n=n, photos=len(plan)))
        if missing:
            self.report({"WARNING"}, strings.IMPORT_POINTS_NO_IMAGE.format(images=", ".join(missing)))
        for warning in points_file.warnings:
            self.report({"WARNING"}, warning)
        return {"FINISHED"}

    @staticmethod
    def _plan(settings, points_file, source):
        """Match every photo of the file to a scene photo (by file name) or to its image on disk,
        checking sizes, before anything is changed. Returns [(entry, photo or None, image)]."""
        plan, loaded = [], []
        try:
            for i, entry in enumerate(points_file.photos):
                photo = point_service.find_photo(settings, entry.image)
                image = None
                if photo is not None:
                    if (photo.width, photo.height) != (entry.width, entry.height):
                        raise photo_service.PhotoError(strings.IMPORT_POINTS_SIZE.format(
                            source=source, i=i, image=entry.image, w=entry.width, h=entry.height,
                            pw=photo.width, ph=photo.height))
                else:
                    image_path = points_file.image_path(entry)
                    if image_path.is_file():
                        image = photo_service.load_image(str(image_path))
                        loaded.append(image)
                        if tuple(image.size) != (entry.width, entry.height):
                            raise photo_service.PhotoError(strings.IMPORT_POINTS_SIZE.format(
                                source=source, i=i, image=entry.image, w=entry.width, h=entry.height,
                                pw=image.size[0], ph=image.size[1]))
                plan.append((entry, photo, image))
        except Exception:
            for image in loaded:
                if image.users == 0:
                    bpy.data.images.remove(image)
            raise
        return plan


_SOURCES = {"clicked", "detected", "projected", "mirrored"}


def _sources(data, n_photos):
    """Per photo {feature: source} from a points.json's optional ``sources`` (FORMATS.md); values
    that are not one of the four known sources are left as clicked."""
    photos = data.get("photos") if isinstance(data, dict) else None
    out = []
    for k in range(n_photos):
        entry = photos[k] if isinstance(photos, list) and k < len(photos) and isinstance(photos[k], dict) else {}
        raw = entry.get("sources")
        out.append({str(n): v for n, v in raw.items() if v in _SOURCES} if isinstance(raw, dict) else {})
    return out


class _JsonExport:
    """What the JSON exporters share: a file browser with a default name beside the .blend, the
    ``.json`` suffix, an atomic write (a failed write leaves the old file), and the reports.
    Subclasses set ``default_name`` and define ``data(context, folder) -> (json value, message)``."""

    filepath: StringProperty(subtype="FILE_PATH", options={"SKIP_SAVE"})
    filter_glob: _json_filter()
    check_existing: BoolProperty(default=True, options={"HIDDEN"})
    default_name = "export.json"

    def invoke(self, context, event):
        if not self.filepath:
            name = self.default_name
            self.filepath = bpy.path.abspath("//" + name) if bpy.data.filepath else name
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        from ...core import outputs

        if not self.filepath:
            self.report({"ERROR"}, strings.NO_FILEPATH)
            return {"CANCELLED"}
        path = pathlib.Path(bpy.path.abspath(self.filepath))
        if self.filepath.endswith(("/", "\\")) or path.is_dir():  # a folder: the default name in it
            path = path / self.default_name
        elif path.suffix.lower() != ".json":
            path = path.with_suffix(".json")
        data, message = self.data(context, path)
        try:
            outputs.atomic_write_json(path, data)
        except OSError as error:
            self.report({"ERROR"}, f"{path}: cannot write ({error.strerror or error})")
            return {"CANCELLED"}
        self.report({"INFO"}, message)
        return {"FINISHED"}


class FACESYNTH_OT_export_points(_JsonExport, bpy.types.Operator):
    bl_idname = "facesynth.export_points"
    bl_label = strings.EXPORT_POINTS_LABEL
    bl_description = strings.EXPORT_POINTS_TIP
    bl_options = {"REGISTER"}
    default_name = "points.json"

    @classmethod
    def poll(cls, context):
        if not len(state_service.workspace(context).photos):
            cls.poll_message_set(strings.POLL_NO_PHOTOS)
            return False
        return True

    def data(self, context, path):
        data = point_service.points_json(state_service.workspace(context), str(path.parent))
        return data, strings.EXPORT_POINTS_DONE.format(path=path)


class FACESYNTH_OT_import_landmarks(bpy.types.Operator):
    bl_idname = "facesynth.import_landmarks"
    bl_label = strings.IMPORT_LANDMARKS_LABEL
    bl_description = strings.IMPORT_LANDMARKS_TIP
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(subtype="FILE_PATH", options={"SKIP_SAVE"})
    filter_glob: _json_filter()
    object: StringProperty(name=strings.PROP_OBJECT, description=strings.PROP_OBJECT_TIP)
    replace: BoolProperty(name=strings.PROP_REPLACE_BINDINGS, default=True)

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        from ...core import formats
        from ...core.errors import InputError

        try:
            obj = head_service.resolve_head(context, self.object)
            landmarks = formats.read_landmarks(bpy.path.abspath(self.filepath), n_vertices=len(obj.data.vertices))
        except (InputError, head_service.HeadError) as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        from ...core import generic_head

        settings = state_service.Workspace(state_service.bind_head(context.scene, obj))
        point_service.set_bindings(settings, landmarks, replace=self.replace)
        # Names of FaceSynth's default set get its description and side, as Load Features gives
        # them (the mirror, the profile's visibility and "where to click" need them); not its
        # initial flags, which would change which features start the fit of a studio's own list.
        known = {f["name"]: f for f in generic_head.default_features()}
        undescribed = [{k: known[n][k] for k in ("name", "description", "side") if k in known[n]}
                       for n in landmarks if n in known and not settings.features[n].description]
        if undescribed:
            point_service.set_features(settings, undescribed)
        self.report({"INFO"}, strings.IMPORT_LANDMARKS_DONE.format(n=len(landmarks), head=obj.name))
        return {"FINISHED"}


class FACESYNTH_OT_export_landmarks(_JsonExport, bpy.types.Operator):
    bl_idname = "facesynth.export_landmarks"
    bl_label = strings.EXPORT_LANDMARKS_LABEL
    bl_description = strings.EXPORT_LANDMARKS_TIP
    bl_options = {"REGISTER"}
    default_name = "landmarks.json"

    @classmethod
    def poll(cls, context):
        if not len(state_service.workspace(context).bindings):
            cls.poll_message_set(strings.POLL_NO_BINDINGS)
            return False
        return True

    def data(self, context, path):
        # In the feature list's order, so the file reads like the list the artist stepped through.
        settings = state_service.workspace(context)
        bound = point_service.bindings(settings)
        order = [f.name for f in settings.features if f.name in bound]
        data = {name: bound[name] for name in order + sorted(set(bound) - set(order))}
        return data, strings.EXPORT_LANDMARKS_DONE.format(n=len(data), path=path)


class FACESYNTH_OT_load_features(bpy.types.Operator):
    """Fill the feature list from a features.json (FORMATS.md), FaceSynth's default set when no
    file is given: every feature with its description of where to click and its side, for any
    head mesh (the bindings are the artist's: landmarks.json or clicks on the head)."""

    bl_idname = "facesynth.load_features"
    bl_label = strings.LOAD_FEATURES_LABEL
    bl_description = strings.LOAD_FEATURES_TIP
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(subtype="FILE_PATH", options={"SKIP_SAVE"})
    filter_glob: _json_filter()
    replace: BoolProperty(name=strings.PROP_REPLACE_BINDINGS, default=False,
                          description=strings.LOAD_FEATURES_REPLACE_TIP)
    browse: BoolProperty(default=False, options={"HIDDEN", "SKIP_SAVE"})

    def invoke(self, context, event):
        if self.browse:  # the panel's file button: a studio's own features.json
            context.window_manager.fileselect_add(self)
            return {"RUNNING_MODAL"}
        return self.execute(context)

    def execute(self, context):
        import warnings

        from ...core import formats, generic_head
        from ...core.errors import InputError

        settings = state_service.workspace(context)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", formats.FormatWarning)
            try:
                if self.filepath:
                    path = bpy.path.abspath(self.filepath)
                    features = formats.read_features(path)
                    source = os.path.basename(path)
                else:
                    features = generic_head.default_features()
                    source = strings.LOAD_FEATURES_DEFAULT
            except InputError as error:
                self.report({"ERROR"}, str(error))
                return {"CANCELLED"}
        before = {f.name for f in settings.features}
        kept = point_service.set_features(settings, features, replace=self.replace)
        new = sum(1 for f in features if f["name"] not in before)
        self.report({"INFO"}, strings.LOAD_FEATURES_DONE.format(n=len(features), source=source, new=new))
        for warning in caught:
            if issubclass(warning.category, formats.FormatWarning):
                self.report({"WARNING"}, str(warning.message))
        if kept:
            self.report({"WARNING"}, strings.LOAD_FEATURES_KEPT.format(names=", ".join(kept)))
        return {"FINISHED"}


CLASSES = [FACESYNTH_OT_import_points, FACESYNTH_OT_export_points, FACESYNTH_OT_import_landmarks,
           FACESYNTH_OT_export_landmarks, FACESYNTH_OT_load_features]
