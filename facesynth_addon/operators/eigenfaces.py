"""Eigenfaces in Blender: ``facesynth.eigenfaces_train`` (a gallery folder -> a model file),
``facesynth.eigenfaces_recognize`` (the selected image plane's image, or a chosen file: label,
distance, top three) and ``facesynth.eigenfaces_show`` (the mean face, the eigenfaces and the
spectrum as Blender images).

The settings and the last result live in ``Scene.facesynth_eigenfaces``
(:class:`FaceSynthEigenfacesSettings`), so the model path survives save and reload. The maths is
``core.eigenfaces``; files are read through ``services.eigenfaces`` (no Pillow in Blender).
"""
import os
import warnings

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty, IntProperty,
                       PointerProperty, StringProperty)

from .. import strings
from ..services import eigenfaces as service

DEFAULT_MODEL_NAME = "eigenfaces.npz"


class FaceSynthEigenfacesMatch(bpy.types.PropertyGroup):
    """One of the closest classes of the last recognition (``name`` is the label)."""

    distance: FloatProperty(name=strings.EIGENFACES_PROP_DISTANCE)


class FaceSynthEigenfacesSettings(bpy.types.PropertyGroup):
    """Eigenfaces settings and the last result, per scene (``Scene.facesynth_eigenfaces``)."""

    gallery_dir: StringProperty(name=strings.EIGENFACES_PROP_GALLERY, description=strings.EIGENFACES_PROP_GALLERY_TIP,
                                subtype="DIR_PATH", options={"PATH_SUPPORTS_BLEND_RELATIVE"})
    model_path: StringProperty(name=strings.EIGENFACES_PROP_MODEL, description=strings.EIGENFACES_PROP_MODEL_TIP,
                               subtype="FILE_PATH", options={"PATH_SUPPORTS_BLEND_RELATIVE"})
    components: IntProperty(name=strings.EIGENFACES_PROP_COMPONENTS, description=strings.EIGENFACES_PROP_COMPONENTS_TIP,
                            min=0, default=0)
    method: EnumProperty(name=strings.EIGENFACES_PROP_METHOD, items=[
        ("mean", strings.EIGENFACES_METHOD_MEAN, strings.EIGENFACES_METHOD_MEAN_TIP),
        ("nearest", strings.EIGENFACES_METHOD_NEAREST, strings.EIGENFACES_METHOD_NEAREST_TIP)], default="mean")
    metric: EnumProperty(name=strings.EIGENFACES_PROP_METRIC, items=[
        ("l2", "L2", strings.EIGENFACES_METRIC_L2_TIP), ("l1", "L1", strings.EIGENFACES_METRIC_L1_TIP)], default="l2")
    source: EnumProperty(name=strings.EIGENFACES_PROP_SOURCE, items=[
        ("SELECTED", strings.EIGENFACES_SOURCE_SELECTED, strings.EIGENFACES_SOURCE_SELECTED_TIP),
        ("FILE", strings.EIGENFACES_SOURCE_FILE, strings.EIGENFACES_SOURCE_FILE_TIP)], default="SELECTED")
    image_path: StringProperty(name=strings.EIGENFACES_PROP_IMAGE, description=strings.EIGENFACES_PROP_IMAGE_TIP,
                               subtype="FILE_PATH", options={"PATH_SUPPORTS_BLEND_RELATIVE"})
    has_result: BoolProperty(default=False)
    result_image: StringProperty()
    result_label: StringProperty()
    result_known: BoolProperty(default=False)
    result_distance: FloatProperty()
    result_face_space: FloatProperty()
    result_top: CollectionProperty(type=FaceSynthEigenfacesMatch)

    @classmethod
    def register(cls):
        bpy.types.Scene.facesynth_eigenfaces = PointerProperty(type=cls)

    @classmethod
    def unregister(cls):
        del bpy.types.Scene.facesynth_eigenfaces


def _warnings_to_report(operator, caught):
    for warning in caught:
        operator.report({"WARNING"}, str(warning.message))


def _model_path(settings):
    if settings.model_path:
        return bpy.path.abspath(settings.model_path)
    return os.path.join(bpy.path.abspath(settings.gallery_dir), DEFAULT_MODEL_NAME)


_MODEL_CACHE = {}


def load_model(path):
    """The model at ``path``, reloaded when the file changes (a cache of derived data only)."""
    from ...core import eigenfaces as ef

    stamp = os.stat(path).st_mtime_ns if os.path.exists(path) else None
    cached = _MODEL_CACHE.get(path)
    if cached is not None and cached[0] == stamp and stamp is not None:
        return cached[1]
    model = ef.load(path)
    _MODEL_CACHE.clear()
    _MODEL_CACHE[path] = (stamp, model)
    return model


class FACESYNTH_OT_eigenfaces_train(bpy.types.Operator):
    bl_idname = "facesynth.eigenfaces_train"
    bl_label = strings.EIGENFACES_TRAIN_LABEL
    bl_description = strings.EIGENFACES_TRAIN_TIP
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return context.scene is not None

    def execute(self, context):
        from ...core import eigenfaces as ef
        from ...core import gallery
        from ...core.errors import InputError
        from ...core.outputs import StagedOutputs

        settings = context.scene.facesynth_eigenfaces
        if not settings.gallery_dir:
            self.report({"ERROR"}, strings.EIGENFACES_NO_GALLERY)
            return {"CANCELLED"}
        folder = bpy.path.abspath(settings.gallery_dir)
        out_path = _model_path(settings)
        wm = context.window_manager
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            wm.progress_begin(0, 100)
            try:
                model, _ = gallery.train_gallery(folder, service.read_image_file,
                                                 components=settings.components or None,
                                                 progress=lambda f, _text: wm.progress_update(int(100 * f)))
                with StagedOutputs() as out:
                    with open(out.path_for(out_path), "wb") as handle:
                        ef.save(model, handle)
            except (InputError, OSError) as error:
                self.report({"ERROR"}, str(error))
                return {"CANCELLED"}
            finally:
                wm.progress_end()
        _warnings_to_report(self, caught)
        if not settings.model_path:
            settings.model_path = bpy.path.relpath(out_path) if bpy.data.filepath else out_path
        settings.has_result = False
        _MODEL_CACHE.clear()
        self.report({"INFO"}, strings.EIGENFACES_TRAINED.format(
            n=model.n_train, people=len(model.labels), k=model.n_components,
            variance=100 * model.variance_fraction(), path=out_path))
        return {"FINISHED"}


class FACESYNTH_OT_eigenfaces_recognize(bpy.types.Operator):
    bl_idname = "facesynth.eigenfaces_recognize"
    bl_label = strings.EIGENFACES_RECOGNIZE_LABEL
    bl_description = strings.EIGENFACES_RECOGNIZE_TIP
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return context.scene is not None

    def execute(self, context):
        from ...core import eigenfaces as ef
        from ...core.errors import InputError

        settings = context.scene.facesynth_eigenfaces
        if not settings.model_path:
            self.report({"ERROR"}, strings.EIGENFACES_NO_MODEL)
            return {"CANCELLED"}
        try:
            model = load_model(bpy.path.abspath(settings.model_path))
            if settings.source == "FILE":
                if not settings.image_path:
                    self.report({"ERROR"}, strings.EIGENFACES_NO_IMAGE_FILE)
                    return {"CANCELLED"}
                path = bpy.path.abspath(settings.image_path)
                pixels, name = service.read_image_file(path), os.path.basename(path)
            else:
                image = service.selected_image(context)
                if image is None:
                    self.report({"ERROR"}, strings.EIGENFACES_NO_SELECTED_IMAGE)
                    return {"CANCELLED"}
                pixels, name = service.image_array(image), image.name
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                vector = ef.preprocess(pixels, model.preprocessing)
            _warnings_to_report(self, caught)
            result = ef.recognise(model, vector, method=settings.method, metric=settings.metric)[0]
        except (InputError, OSError, ValueError) as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        settings.has_result = True
        settings.result_image = name
        settings.result_label = result.nearest
        settings.result_known = result.known
        settings.result_distance = result.distance
        settings.result_face_space = result.face_space_distance
        settings.result_top.clear()
        for label, distance in result.top:
            item = settings.result_top.add()
            item.name, item.distance = label, distance
        top = ", ".join(f"{label} {distance:.3g}" for label, distance in result.top)
        if result.blank:
            self.report({"WARNING"}, strings.EIGENFACES_RESULT_BLANK.format(image=name))
        elif result.known:
            self.report({"INFO"}, strings.EIGENFACES_RESULT_KNOWN.format(
                image=name, label=result.nearest, distance=result.distance, top=top))
        else:
            self.report({"INFO"}, strings.EIGENFACES_RESULT_UNKNOWN.format(
                image=name, label=result.nearest, distance=result.distance,
                face_space=result.face_space_distance, top=top))
        return {"FINISHED"}


class FACESYNTH_OT_eigenfaces_show(bpy.types.Operator):
    bl_idname = "facesynth.eigenfaces_show"
    bl_label = strings.EIGENFACES_SHOW_LABEL
    bl_description = strings.EIGENFACES_SHOW_TIP
    bl_options = {"REGISTER", "UNDO"}

    count: IntProperty(name=strings.EIGENFACES_PROP_COUNT, min=1, max=64, default=15)

    @classmethod
    def poll(cls, context):
        return context.scene is not None and bool(context.scene.facesynth_eigenfaces.model_path)

    def execute(self, context):
        from ...core import eigenfaces as ef
        from ...core.errors import InputError

        settings = context.scene.facesynth_eigenfaces
        try:
            model = load_model(bpy.path.abspath(settings.model_path))
        except (InputError, OSError) as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        grid = service.array_to_image(strings.EIGENFACES_GRID_IMAGE, ef.eigenface_grid(model, count=self.count))
        plot = ef.spectrum_plot(model.eigenvalues, model.n_components)
        spectrum = service.array_to_image(strings.EIGENFACES_SPECTRUM_IMAGE, plot / 255.0)
        for area in (context.screen.areas if context.screen else []):
            if area.type == "IMAGE_EDITOR":
                area.spaces.active.image = grid
                break
        self.report({"INFO"}, strings.EIGENFACES_SHOWN.format(grid=grid.name, spectrum=spectrum.name))
        return {"FINISHED"}


CLASSES = [FaceSynthEigenfacesMatch, FaceSynthEigenfacesSettings, FACESYNTH_OT_eigenfaces_train,
           FACESYNTH_OT_eigenfaces_recognize, FACESYNTH_OT_eigenfaces_show]
