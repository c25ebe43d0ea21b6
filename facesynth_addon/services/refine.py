"""The refinement to the photos as a shape key: "FaceSynth Refined", on top of the fit.

``core.refine`` moves the fitted head along its normals to agree with the photos. The result is
kept as its own shape key holding only the refinement's displacement d_i n_i: its coordinates
are Basis + d_i n_i and its reference is Basis, so the head shows

    Basis + 1 (Fit - Basis) + 1 (Refined - Basis) = Fit + d_i n_i.

A key whose reference is the "FaceSynth Fit" key itself would store Fit + d n and subtract the
Fit key of the moment: a later (live) refit would then be cancelled by it. Stored this way, a
refit rewrites "FaceSynth Fit" and the refinement stays on top of the new fit; muting or
deleting "FaceSynth Refined" shows the fit alone.
"""
import numpy as np

from .. import bridge
from . import head as head_service
from . import photos as photo_service

SHAPE_KEY = head_service.REFINED_KEY


def scene_inputs(settings):
    """What the refinement reads from the add-on's state, in one place (the state is being
    reorganised): the head, its fitted cameras and photos (linear light), their names, and the
    features' vertices (they stay where the fit put them). Raises ``ValueError`` with the
    artist's message; the caller formats it."""
    from . import fitted_photos

    obj = settings.fitted_object or settings.head
    photos = fitted_photos.read(settings, with_masks=False)  # the masks: scene_masks
    cameras, images, names = photos.cameras, photos.images, photos.names
    fixed = sorted({b.vertex for b in settings.bindings})
    return obj, cameras, images, names, fixed


def scene_masks(settings):
    """The fitted photos' masks for the refinement, in ``scene_inputs``' order (issue 15):
    ``usable`` (per photo (H, W) bool or None: where the photo may be used, for the photo term)
    and ``silhouettes`` (per photo the same mask where the artist said it outlines the whole
    head, ``mask_is_silhouette``, else None: for the silhouette term), each None when no photo
    has one. Raises ``ValueError`` with the artist's message (a missing or resized mask)."""
    from . import masks as mask_service

    usable, silhouettes = [], []
    for photo in settings.photos:
        if not photo.fitted:
            continue
        try:
            allowed = mask_service.usable(photo)
        except photo_service.PhotoError as error:
            raise ValueError(str(error)) from None
        usable.append(allowed)
        silhouettes.append(allowed if allowed is not None and photo.mask_is_silhouette else None)
    if not any(m is not None for m in usable):
        return None, None
    return usable, silhouettes if any(m is not None for m in silhouettes) else None


def set_refined_key(obj, displacement):
    """Store the (N, 3) displacement as the shape key "FaceSynth Refined" (value 1) on Basis."""
    if obj.data.shape_keys is None:
        obj.shape_key_add(name="Basis", from_mix=False)
    keys = obj.data.shape_keys
    basis = keys.reference_key
    key = keys.key_blocks.get(SHAPE_KEY)
    if key is None:
        key = obj.shape_key_add(name=SHAPE_KEY, from_mix=False)
    key.relative_key = basis
    bridge.set_shape_key_coordinates(key, bridge.shape_key_coordinates(basis) + np.asarray(displacement))
    key.value = 1.0
    key.mute = False
    obj.data.update()
    return key


def refined_displacement(obj):
    """The stored displacement (N, 3), zeros without a "FaceSynth Refined" key."""
    keys = obj.data.shape_keys
    if keys is None or SHAPE_KEY not in keys.key_blocks:
        return np.zeros((len(obj.data.vertices), 3))
    return bridge.shape_key_coordinates(keys.key_blocks[SHAPE_KEY]) - bridge.shape_key_coordinates(keys.reference_key)


def refined_vertices(obj):
    """The neutral as the viewport shows it: the fit plus the refinement's displacement times the
    key's value (none while the key is muted: muting it shows, and bakes, the fit alone); local
    coordinates."""
    keys = obj.data.shape_keys
    key = keys.key_blocks.get(SHAPE_KEY) if keys is not None else None
    shown = 0.0 if key is None or key.mute else float(key.value)
    fitted = head_service.fitted_vertices(obj)
    return fitted + shown * refined_displacement(obj) if shown else fitted
