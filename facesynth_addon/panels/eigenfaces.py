"""View3D > Sidebar > FaceSynth > Eigenfaces: train from a gallery folder, recognise an image."""
import bpy

from .. import strings


class FACESYNTH_PT_eigenfaces(bpy.types.Panel):
    bl_idname = "FACESYNTH_PT_eigenfaces"
    bl_label = strings.EIGENFACES_PANEL
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = strings.CATEGORY
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        settings = getattr(context.scene, "facesynth_eigenfaces", None)
        if settings is None:
            return
        box = layout.box()
        box.label(text=strings.EIGENFACES_TRAIN_HEADING, icon="FILE_FOLDER")
        box.prop(settings, "gallery_dir")
        box.prop(settings, "components")
        box.operator("facesynth.eigenfaces_train", icon="PLAY")
        layout.prop(settings, "model_path")
        box = layout.box()
        box.label(text=strings.EIGENFACES_RECOGNIZE_HEADING, icon="VIEWZOOM")
        row = box.row()
        row.prop(settings, "method", text="")
        row.prop(settings, "metric", text="")
        box.prop(settings, "source", expand=True)
        if settings.source == "FILE":
            box.prop(settings, "image_path")
        box.operator("facesynth.eigenfaces_recognize", icon="VIEWZOOM")
        if settings.has_result:
            result = box.box()
            if settings.result_known:
                result.label(text=strings.EIGENFACES_UI_KNOWN.format(label=settings.result_label), icon="CHECKMARK")
            else:
                result.label(text=strings.EIGENFACES_UI_UNKNOWN.format(label=settings.result_label), icon="QUESTION")
            result.label(text=strings.EIGENFACES_UI_IMAGE.format(image=settings.result_image))
            result.label(text=strings.EIGENFACES_UI_DISTANCE.format(distance=settings.result_distance))
            result.label(text=strings.EIGENFACES_UI_FACE_SPACE.format(distance=settings.result_face_space))
            column = result.column(align=True)
            column.label(text=strings.EIGENFACES_UI_TOP)
            for i, item in enumerate(settings.result_top):
                column.label(text=f"{i + 1}. {item.name}: {item.distance:.4g}")
        layout.operator("facesynth.eigenfaces_show", icon="IMAGE_DATA")


CLASSES = [FACESYNTH_PT_eigenfaces]
