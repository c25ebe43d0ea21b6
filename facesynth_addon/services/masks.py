"""Per-photo masks (issue 15): an image on a photo that says where the photo may give colour.

A mask is a Blender image of the photo's size stored on the photo (``FaceSynthPhoto.mask``):
white where the photo may be used, black where it must not (hair, glasses, a hand), by the
core's one rule (``core.masks``: grey >= 128 of 255, or the alpha where it is not opaque
throughout). Bake leaves the black regions out of that photo (``core.texture``'s ``masks``);
Refine to Photos leaves them out of its photo term (``core.refine``'s ``usable``) and, for a
photo whose mask outlines the whole head (``mask_is_silhouette``), also pulls the head's
outline onto the mask's border (its silhouette term).

How masks are stored, so that they survive save and reload:

- a mask made here (``new_mask``: white, the photo's size, to paint in the Image Editor) is
  packed into the .blend; painting changes the image in memory only, so a ``save_pre`` handler
  (``pack_painted_masks``) packs every painted (dirty) mask again just before the .blend is
  written;
- a mask loaded from a file (``load_mask``) keeps a link to its file (relative to the .blend
  when it is saved), or is packed with ``pack``; if the artist paints over it in Blender, the
  handler packs the painted version (the artist's file is never overwritten).

Masks are read as stored (Non-Color, no colour transform), with ``foreach_get``.
"""
import os

import bpy

from .. import bridge, strings
from .photos import PhotoError, image_is_available


def mask_name(prefix, photo):
    """"FaceSynth <head> <set> Mask <photo>": the name of a photo's mask image."""
    return f"{prefix} Mask {photo.name}"


def _check_size(image, photo, where):
    width, height = image.size
    if (width, height) != (photo.width, photo.height):
        raise PhotoError(strings.MASK_WRONG_SIZE.format(path=where, w=width, h=height, name=photo.name,
                                                        pw=photo.width, ph=photo.height))


def load_mask(path, photo, prefix, pack=False):
    """A new image from ``path`` for ``photo``'s mask (not yet set on it). Raises ``PhotoError``
    (the artist's message) for a file that is missing, unreadable, or not the photo's size;
    nothing is left behind then."""
    path = os.path.abspath(bpy.path.abspath(path))
    if not os.path.isfile(path):
        raise PhotoError(strings.PHOTO_NO_FILE.format(path=path))
    try:
        image = bpy.data.images.load(path, check_existing=False)
    except RuntimeError as error:
        raise PhotoError(strings.MASK_UNREADABLE.format(path=path, error=error)) from None
    try:
        if image.size[0] == 0 or image.size[1] == 0:
            raise PhotoError(strings.MASK_UNREADABLE.format(path=path, error="no pixels"))
        _check_size(image, photo, path)
        image.colorspace_settings.name = "Non-Color"  # read as stored: the rule is on stored values
        image.name = mask_name(prefix, photo)
        if bpy.data.filepath:
            try:
                image.filepath = bpy.path.relpath(path)
            except ValueError:  # another drive (Windows): keep it absolute
                pass
        if pack:
            image.pack()
    except PhotoError:
        bpy.data.images.remove(image)
        raise
    return image


def new_mask(photo, prefix):
    """A white mask of ``photo``'s size (all of the photo used), packed, to paint black in."""
    import numpy as np

    from . import photos as photo_service

    image = bpy.data.images.new(mask_name(prefix, photo), photo.width, photo.height, alpha=False)
    image.colorspace_settings.name = "Non-Color"
    photo_service.set_image_pixels(image, np.ones((photo.height, photo.width, 4), dtype=np.float32))
    image.pack()
    return image


def mask_problem(photo):
    """Why ``photo``'s mask cannot be used (the artist's message), or None; cheap (no pixels
    are read), so the Photos panel can ask on every redraw."""
    image = photo.mask
    if image is None:
        return None
    # a mask the artist made in the Image Editor and picked here is generated: it has no file
    if image.source != "GENERATED" and not image_is_available(image):
        return strings.MASK_MISSING.format(name=photo.name, path=bpy.path.abspath(image.filepath))
    if tuple(image.size) != (photo.width, photo.height):
        return strings.MASK_SIZE_NOW.format(name=photo.name, mask=image.name, w=image.size[0],
                                            h=image.size[1], pw=photo.width, ph=photo.height)
    return None


def usable(photo):
    """(H, W) bool, True where ``photo`` may be used, or None without a mask. Raises
    ``PhotoError`` for a mask whose image is missing or no longer the photo's size."""
    if photo.mask is None:
        return None
    problem = mask_problem(photo)
    if problem is not None:
        raise PhotoError(problem)
    return bridge.mask_usable(photo.mask)


def used_share(photo):
    """Percentage of the photo its mask lets through (100 without a mask); None when unreadable."""
    try:
        allowed = usable(photo)
    except PhotoError:
        return None
    return 100.0 if allowed is None else 100.0 * float(allowed.mean())


def show_in_image_editors(screen, image):
    """Show ``image`` in the screen's Image Editors, in Paint mode (nothing without a window)."""
    for area in getattr(screen, "areas", ()):
        if area.type == "IMAGE_EDITOR":
            space = area.spaces.active
            space.image = image
            space.ui_mode = "PAINT"


def all_masks():
    """Every photo mask image of every head (and the pending state) in the file."""
    from . import state as state_service

    return [p.mask for p in state_service.all_photos() if p.mask is not None]


@bpy.app.handlers.persistent
def pack_painted_masks(*_args):
    """``save_pre``: pack masks painted since they were packed or loaded (painting changes the
    image in memory only), so the painted mask is what the saved .blend holds."""
    for image in all_masks():
        if image.is_dirty:
            image.pack()
