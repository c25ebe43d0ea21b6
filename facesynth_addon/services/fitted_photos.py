"""What the steps after a fit read from a photo set: each fitted photo's camera, its pixels in
linear light and its mask, in the set's order (Align Cameras, Refine to Photos and Bake Texture
read the same photos the same way).
"""
from dataclasses import dataclass, field

import numpy as np

from . import photos as photo_service


@dataclass
class FittedPhotos:
    """The fitted photos of a set, in the set's order: ``indices`` into ``photo_set.photos``,
    ``cameras`` (``core.camera.Camera``, head-local), ``images`` ((H, W, 3) float32 linear),
    ``names`` and ``masks`` (per photo (H, W) bool or None, ``masks.usable``)."""

    indices: list = field(default_factory=list)
    cameras: list = field(default_factory=list)
    images: list = field(default_factory=list)
    names: list = field(default_factory=list)
    masks: list = field(default_factory=list)

    def any_mask(self):
        """The masks when some photo has one, else None (what the core takes)."""
        return self.masks if any(m is not None for m in self.masks) else None


def read(photo_set, with_masks=True):
    """The set's fitted photos (``FittedPhotos``). Raises ``photos.PhotoError`` naming the photo
    and the problem: its image missing, resized since the fit, or its mask unreadable."""
    from .. import strings
    from ...core.colour import srgb_to_linear
    from ..operators.fit import core_camera
    from . import masks as mask_service

    out = FittedPhotos()
    for index, photo in enumerate(photo_set.photos):
        if not photo.fitted:
            continue
        if not photo_service.image_is_available(photo.image):
            import bpy

            where = bpy.path.abspath(photo.image.filepath) if photo.image else "(no image)"
            raise photo_service.PhotoError(strings.BAKE_MISSING_PHOTO.format(name=photo.name, path=where))
        if tuple(photo.image.size) != (photo.width, photo.height):
            raise photo_service.PhotoError(strings.BAKE_PHOTO_SIZE.format(
                name=photo.name, w=photo.image.size[0], h=photo.image.size[1], pw=photo.width, ph=photo.height))
        pixels = photo_service.image_pixels(photo.image)[..., :3]
        if not photo.image.is_float and photo.image.colorspace_settings.name != "Non-Color":
            pixels = srgb_to_linear(pixels).astype(np.float32)
        out.masks.append(mask_service.usable(photo) if with_masks else None)
        out.indices.append(index)
        out.cameras.append(core_camera(photo))
        out.images.append(np.ascontiguousarray(pixels, dtype=np.float32))
        out.names.append(photo.name)
    return out
