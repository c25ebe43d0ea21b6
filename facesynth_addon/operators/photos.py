"""Step 1, photos: ``facesynth.import_photos`` (``directory`` + ``files``), ``facesynth.view_photo``
(make a photo's camera active; the render resolution follows the photo), ``facesynth.remove_photo``.

Photos go into the active head's active photo set (a "neutral" set is made when the head has
none; the scene's pending state when no head is active, ``services.state``)."""
import os

import bpy
from bpy.props import BoolProperty, CollectionProperty, FloatProperty, IntProperty, StringProperty

from .. import strings
from ..services import cameras, exif, photos as photo_service, state as state_service

IMAGE_EXTENSIONS = {".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp", ".exr", ".hdr", ".tga", ".webp"}


class FACESYNTH_OT_import_photos(bpy.types.Operator):
    bl_idname = "facesynth.import_photos"
    bl_label = strings.IMPORT_PHOTOS_LABEL
    bl_description = strings.IMPORT_PHOTOS_TIP
    bl_options = {"REGISTER", "UNDO"}

    directory: StringProperty(subtype="DIR_PATH", options={"HIDDEN", "SKIP_SAVE"})
    files: CollectionProperty(type=bpy.types.OperatorFileListElement, options={"HIDDEN", "SKIP_SAVE"})
    filter_image: BoolProperty(default=True, options={"HIDDEN", "SKIP_SAVE"})
    filter_folder: BoolProperty(default=True, options={"HIDDEN", "SKIP_SAVE"})
    focal_mm: FloatProperty(name=strings.PROP_FOCAL_MM, description=strings.IMPORT_FOCAL_TIP, min=0.0, default=0.0)
    sensor_width_mm: FloatProperty(name=strings.PROP_SENSOR_MM, description=strings.PROP_SENSOR_MM_TIP,
                                   min=0.0, default=36.0)
    pack: BoolProperty(name=strings.PROP_PACK_PHOTOS, description=strings.PROP_PACK_PHOTOS_TIP, default=False)

    @classmethod
    def poll(cls, context):
        return context.scene is not None

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        head_state = state_service.head_state(context)
        photo_set = state_service.active_set(context)
        directory = bpy.path.abspath(self.directory)
        names = list(dict.fromkeys(f.name for f in self.files if f.name))  # a file chosen twice: once
        if not names and directory and os.path.isdir(directory):  # a whole folder (batch use)
            names = sorted(n for n in os.listdir(directory)
                           if os.path.splitext(n)[1].lower() in IMAGE_EXTENSIONS)
        if directory and not os.path.isdir(directory):
            self.report({"ERROR"}, strings.IMPORT_PHOTOS_NO_FOLDER.format(directory=directory))
            return {"CANCELLED"}
        if not names:
            self.report({"ERROR"}, strings.IMPORT_PHOTOS_NONE)
            return {"CANCELLED"}
        paths = [os.path.join(directory, n) for n in names]
        loaded, restore = [], []
        try:
            for path in paths:
                known = photo_set.photos.get(os.path.basename(path)) if photo_set is not None else None
                if known is not None and plane_missing(known, context.scene):
                    # its plane was deleted by hand: importing it again gives it back its plane,
                    # its points kept (refusing left a photo whose points nobody could see)
                    restore.append(known)
                    continue
                if known is not None:
                    raise photo_service.PhotoError(strings.IMPORT_PHOTOS_DUPLICATE.format(name=os.path.basename(path)))
                existed = bpy.data.images.get(os.path.basename(path))
                image = photo_service.load_image(path, pack=self.pack, reuse=image_reusable(path, photo_set))
                loaded.append((path, image, existed is None))
        except photo_service.PhotoError as error:
            for _, image, new in loaded:  # nothing half-done: drop what this call loaded
                if new and image.users == 0:
                    bpy.data.images.remove(image)
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        for path, image, _ in loaded:
            add_photo(context.scene, path, image, self.focal_mm, self.sensor_width_mm, state=head_state)
        for photo in restore:
            restore_plane(context.scene, head_state, photo_set, photo)
        if restore:
            self.report({"INFO"}, strings.IMPORT_PHOTOS_RESTORED.format(
                n=len(loaded), names=", ".join(p.name for p in restore)))
        else:
            self.report({"INFO"}, strings.IMPORT_PHOTOS_DONE.format(n=len(loaded)))
        return {"FINISHED"}


def plane_missing(photo, scene):
    """Whether a photo's image plane is gone: deleted, or no longer in the scene."""
    plane = photo.plane
    try:
        return plane is None or plane.name not in bpy.data.objects or scene not in plane.users_scene
    except ReferenceError:
        return True


def restore_plane(scene, state, photo_set, photo):
    """A new image plane for ``photo`` (its image, size and place in the row as it had), in its
    set's collection; the photo's points, camera and fit are untouched."""
    settings = scene.facesynth
    index = list(photo_set.photos).index(photo)
    head = state_service.owner(state)
    photo.plane = photo_service.make_image_plane(
        scene, photo.name, photo.image, photo.width, photo.height, settings.plane_height, index,
        beside=head if settings.auto_plane_size else None,
        collection=state_service.set_collection(scene, state, photo_set),
        prefix=state_service.prefix(state, photo_set))


def image_reusable(path, photo_set):
    """Whether an image already loaded from ``path`` may be used: not when a photo of another set
    or head shows it (each set keeps its own images)."""
    target = os.path.normcase(os.path.abspath(path))
    ours = {p.image for p in photo_set.photos} if photo_set is not None else set()
    for photo in state_service.all_photos():
        image = photo.image
        if image is None or image in ours or not image.filepath:
            continue
        if os.path.normcase(os.path.abspath(bpy.path.abspath(image.filepath))) == target:
            return False
    return True


def add_photo(scene, path, image, focal_mm=0.0, sensor_width_mm=36.0, width=None, height=None, state=None):
    """Add one photo entry (and its image plane, in its set's collection) to the active set of
    ``state`` (default: the active head's, or the pending state)."""
    settings = scene.facesynth
    state = state if state is not None else state_service.state_of_settings(settings)
    photo_set = state_service.ensure_set(state)
    photo = photo_set.photos.add()
    photo.name = os.path.basename(path)
    photo.image = image
    if image is not None:
        photo.width, photo.height = image.size
    else:
        photo.width, photo.height = int(width), int(height)
    photo.sensor_width_mm = sensor_width_mm if sensor_width_mm > 0 else 36.0
    if focal_mm > 0:
        photo.focal_mm = focal_mm
        photo.focal_source = "IMPORT"
    elif image is not None:
        found = exif.focal_from_file(path, photo.width, photo.height)
        if found is not None:
            photo.focal_mm, photo.sensor_width_mm = found
            photo.focal_source = "EXIF"
    head = state_service.owner(state)
    if head is None:
        active = bpy.context.view_layer.objects.active if bpy.context.view_layer else None
        planes = {p.plane.name for p in state_service.all_photos() if p.plane is not None}
        head = active if active is not None and active.type == "MESH" and active.name not in planes else None
    photo.plane = photo_service.make_image_plane(
        scene, photo.name, image, photo.width, photo.height, settings.plane_height, len(photo_set.photos) - 1,
        beside=head if settings.auto_plane_size else None,
        collection=state_service.set_collection(scene, state, photo_set),
        prefix=state_service.prefix(state, photo_set))
    if image is not None:
        photo_service.show_textures_in_solid(bpy.context.screen)
    photo_set.active_photo = len(photo_set.photos) - 1
    return photo


class FACESYNTH_OT_view_photo(bpy.types.Operator):
    bl_idname = "facesynth.view_photo"
    bl_label = strings.VIEW_PHOTO_LABEL
    bl_description = strings.VIEW_PHOTO_TIP
    bl_options = {"REGISTER", "UNDO"}

    index: IntProperty(name=strings.PROP_PHOTO_INDEX, default=-1, description=strings.PROP_PHOTO_INDEX_TIP)

    @classmethod
    def poll(cls, context):
        settings = state_service.workspace(context)
        if not any(p.camera for p in settings.photos):
            cls.poll_message_set(strings.POLL_NO_CAMERAS)
            return False
        return True

    def execute(self, context):
        settings = state_service.workspace(context)
        index = settings.active_photo if self.index < 0 else self.index
        if not 0 <= index < len(settings.photos):
            self.report({"ERROR"}, strings.NO_SUCH_PHOTO.format(index=index, n=len(settings.photos)))
            return {"CANCELLED"}
        photo = settings.photos[index]
        if photo.camera is None:
            self.report({"ERROR"}, strings.PHOTO_NOT_FITTED.format(name=photo.name))
            return {"CANCELLED"}
        settings.active_photo = index
        context.scene.camera = photo.camera
        cameras.set_render_resolution(context.scene, photo.width, photo.height)
        cameras.look_through_camera(context.screen)
        return {"FINISHED"}


class FACESYNTH_OT_remove_photo(bpy.types.Operator):
    bl_idname = "facesynth.remove_photo"
    bl_label = strings.REMOVE_PHOTO_LABEL
    bl_description = strings.REMOVE_PHOTO_TIP
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        settings = state_service.workspace(context)
        if not 0 <= settings.active_photo < len(settings.photos):
            cls.poll_message_set(strings.POLL_NO_PHOTOS)
            return False
        return True

    def execute(self, context):
        settings = state_service.workspace(context)
        photo = settings.photos[settings.active_photo]
        for obj in (photo.plane, photo.camera):
            if obj is not None:
                bpy.data.objects.remove(obj)
        name = photo.name
        photo_set = settings.photo_set
        photo_set.photos.remove(settings.active_photo)
        settings.active_photo = max(0, min(settings.active_photo, len(settings.photos) - 1))
        if photo_set.colour_reference == name:   # the set's colour reference goes with its photo
            photo_set.colour_reference = ""
            self.report({"INFO"}, strings.REMOVED_COLOUR_REFERENCE.format(photo=name, name=photo_set.name))
        return {"FINISHED"}


CLASSES = [FACESYNTH_OT_import_photos, FACESYNTH_OT_view_photo, FACESYNTH_OT_remove_photo]
