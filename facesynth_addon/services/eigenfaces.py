"""Eigenfaces inside Blender: image files and Blender images to the core's arrays.

Blender has no Pillow, so files are read by content: PGM/PPM and GIF with the core's numpy
readers (Blender reads neither), everything else through ``bpy.data.images.load`` and
``foreach_get`` (the temporary image is removed again), turned as its EXIF orientation says
(Blender ignores it; Pillow on the command line applies it). Pixel values are the file's own
levels, as Pillow gives them on the command line: Blender holds 8-bit files that way, but
linearises the float buffers of 16-bit and float files in the sRGB colour space, so those are
encoded back to sRGB (``core.colour.linear_to_srgb``).
"""
import os

import bpy
import numpy as np

from ...core import gallery
from ...core.errors import InputError
from . import photos


def image_array(image, source=None):
    """A Blender image's pixels as an (H, W, 3) float array, top row first; InputError naming
    ``source`` (default: the image's name) when it has no pixels or a pixel is not finite."""
    if image is None or image.size[0] == 0 or image.size[1] == 0:
        raise InputError("the image has no pixels (is its file missing?)",
                         source=image.name if image is not None else None)
    pixels = photos.image_pixels(image)[..., :3].astype(np.float64)
    if image.is_float and image.colorspace_settings.name == "sRGB":
        from ...core.colour import linear_to_srgb

        pixels = linear_to_srgb(pixels)
    return gallery.check_finite(pixels, source or image.name)


def read_image_file(path):
    """Read an image file by its content -> (H, W) or (H, W, 3) float array in [0, 1]."""
    path = os.path.abspath(path)
    try:
        with open(path, "rb") as handle:
            data = handle.read()
    except OSError as error:
        raise InputError(f"cannot read ({error.strerror or error})", source=path) from None
    if gallery.is_pnm(data[:3]):
        return gallery.read_pnm(data, source=path)
    if gallery.is_gif(data[:6]):
        return gallery.read_gif(data, source=path)
    if gallery.jpeg_truncated(data):
        raise InputError("cannot read as an image (the JPEG file is truncated)", source=path)
    image = None
    try:
        image = bpy.data.images.load(path, check_existing=False)
        if image.size[0] == 0 or image.size[1] == 0:
            raise InputError("cannot read as an image (not a format Blender knows)", source=path)
        return gallery.apply_orientation(image_array(image, path), gallery.exif_orientation(data))
    except RuntimeError as error:
        raise InputError(f"cannot read as an image ({error})", source=path) from None
    finally:
        if image is not None:
            bpy.data.images.remove(image)


def selected_image(context):
    """The image of the active object: an image empty's, or the first image texture of an image
    plane's (any mesh's) materials. None when there is none."""
    obj = context.active_object
    if obj is None:
        return None
    if obj.type == "EMPTY" and getattr(obj, "data", None) is not None:
        return obj.data
    if obj.type != "MESH":
        return None
    for slot in obj.material_slots:
        material = slot.material
        if material is None or material.node_tree is None:
            continue
        for node in material.node_tree.nodes:
            if node.type == "TEX_IMAGE" and node.image is not None:
                return node.image
    return None


def array_to_image(name, grey_or_rgb):
    """Show an (H, W) or (H, W, 3) array in [0, 1] as the Blender image ``name`` (made or reused)."""
    array = np.asarray(grey_or_rgb, dtype=np.float32)
    if array.ndim == 2:
        array = np.repeat(array[..., None], 3, axis=2)
    h, w = array.shape[:2]
    rgba = np.ones((h, w, 4), dtype=np.float32)
    rgba[..., :3] = array[..., :3]
    image = bpy.data.images.get(name)
    if image is not None and tuple(image.size) != (w, h):
        bpy.data.images.remove(image)
        image = None
    if image is None:
        image = bpy.data.images.new(name, width=w, height=h, alpha=False)
    photos.set_image_pixels(image, rgba)
    return image
