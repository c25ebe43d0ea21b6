"""Per-photo masks (issue 15): ``facesynth.load_photo_mask`` (an image file), ``facesynth.new_photo_mask``
(a white mask of the photo's size to paint, shown in the Image Editors in Paint mode),
``facesynth.paint_photo_mask`` (show the mask again) and ``facesynth.remove_photo_mask``.

Each works on the active photo of the active set, or the photo ``index``; all are undoable and
replace nothing but the photo's ``mask`` pointer (an earlier mask image stays in the file until
Blender purges it, so undo and the artist can get it back). ``services.masks`` says how masks are
stored; ``pack_painted_masks`` (a ``save_pre`` handler, registered here) keeps painted masks.
"""
import bpy
from bpy.props import BoolProperty, IntProperty, StringProperty

from .. import strings
from ..services import masks as mask_service, state as state_service
from ..services.photos import PhotoError
from .undoable import Undoable


def _no_photo(context, index):
    """What a mask operator says when ``_photo`` finds none: the index given, or no active photo."""
    photo_set = state_service.active_set(context)
    if index >= 0:
        return strings.NO_SUCH_PHOTO.format(index=index, n=len(photo_set.photos) if photo_set is not None else 0)
    return strings.MASK_NO_PHOTO


def _photo(context, index):
    photo_set = state_service.active_set(context)
    if photo_set is None or not len(photo_set.photos):
        return None, photo_set
    index = photo_set.active_photo if index < 0 else index
    if not 0 <= index < len(photo_set.photos):
        return None, photo_set
    return photo_set.photos[index], photo_set


class _OnePhoto:
    """What the mask operators share: the photo ``index`` of the active set (-1, the default:
    the active photo), and a poll on the active photo (with ``needs_mask``: one that has a mask)."""

    index: IntProperty(name=strings.PROP_PHOTO_INDEX, default=-1, description=strings.PROP_PHOTO_INDEX_TIP)
    needs_mask = False

    @classmethod
    def poll(cls, context):
        photo = state_service.active_photo(context)
        if cls.needs_mask:
            return photo is not None and photo.mask is not None
        if photo is None:
            cls.poll_message_set(strings.MASK_NO_PHOTO)
            return False
        return True


class FACESYNTH_OT_load_photo_mask(_OnePhoto, Undoable, bpy.types.Operator):
    bl_idname = "facesynth.load_photo_mask"
    bl_label = strings.MASK_LOAD_LABEL
    bl_description = strings.MASK_LOAD_TIP

    filepath: StringProperty(subtype="FILE_PATH", options={"SKIP_SAVE"})
    filter_image: BoolProperty(default=True, options={"HIDDEN", "SKIP_SAVE"})
    filter_folder: BoolProperty(default=True, options={"HIDDEN", "SKIP_SAVE"})
    pack: BoolProperty(name=strings.MASK_PACK, default=False, description=strings.MASK_PACK_TIP)

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        photo, photo_set = _photo(context, self.index)
        if photo is None:
            return self.fail(_no_photo(context, self.index))
        prefix = state_service.prefix(state_service.head_state(context), photo_set)
        try:
            image = mask_service.load_mask(self.filepath, photo, prefix, pack=self.pack)
        except PhotoError as error:
            return self.fail(str(error))
        photo.mask = image
        share = mask_service.used_share(photo)
        if share is None:  # loaded, but its pixels cannot be read: say so rather than fail here
            return self.done(strings.MASK_LOADED_UNREAD.format(name=photo.name, mask=image.name), "WARNING")
        return self.done(strings.MASK_LOADED.format(name=photo.name, mask=image.name, share=share))


class FACESYNTH_OT_new_photo_mask(_OnePhoto, Undoable, bpy.types.Operator):
    bl_idname = "facesynth.new_photo_mask"
    bl_label = strings.MASK_NEW_LABEL
    bl_description = strings.MASK_NEW_TIP

    def execute(self, context):
        photo, photo_set = _photo(context, self.index)
        if photo is None:
            return self.fail(_no_photo(context, self.index))
        if photo.width <= 0 or photo.height <= 0:  # a photo known only from points.json
            return self.fail(strings.MASK_NO_SIZE.format(name=photo.name))
        prefix = state_service.prefix(state_service.head_state(context), photo_set)
        photo.mask = mask_service.new_mask(photo, prefix)
        mask_service.show_in_image_editors(context.screen, photo.mask)
        return self.done(strings.MASK_CREATED.format(name=photo.name, mask=photo.mask.name))


class FACESYNTH_OT_paint_photo_mask(_OnePhoto, bpy.types.Operator):
    bl_idname = "facesynth.paint_photo_mask"
    bl_label = strings.MASK_PAINT_LABEL
    bl_description = strings.MASK_PAINT_TIP
    bl_options = {"REGISTER"}
    needs_mask = True

    def execute(self, context):
        photo, _ = _photo(context, self.index)
        if photo is None or photo.mask is None:
            self.report({"ERROR"}, _no_photo(context, self.index) if photo is None else strings.MASK_NO_PHOTO)
            return {"CANCELLED"}
        mask_service.show_in_image_editors(context.screen, photo.mask)
        return {"FINISHED"}


class FACESYNTH_OT_remove_photo_mask(_OnePhoto, Undoable, bpy.types.Operator):
    bl_idname = "facesynth.remove_photo_mask"
    bl_label = strings.MASK_REMOVE_LABEL
    bl_description = strings.MASK_REMOVE_TIP
    needs_mask = True

    def execute(self, context):
        photo, _ = _photo(context, self.index)
        if photo is None:
            return self.fail(_no_photo(context, self.index))
        photo.mask = None
        return {"FINISHED"}


CLASSES = [FACESYNTH_OT_load_photo_mask, FACESYNTH_OT_new_photo_mask, FACESYNTH_OT_paint_photo_mask,
           FACESYNTH_OT_remove_photo_mask]


def register_extra():
    if mask_service.pack_painted_masks not in bpy.app.handlers.save_pre:
        bpy.app.handlers.save_pre.append(mask_service.pack_painted_masks)


def unregister_extra():
    for handler in list(bpy.app.handlers.save_pre):
        if getattr(handler, "__name__", "") == "pack_painted_masks" \
                and getattr(handler, "__module__", "") == mask_service.__name__:
            bpy.app.handlers.save_pre.remove(handler)
