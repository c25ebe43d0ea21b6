"""Old .blend files (one head per scene, everything in ``scene.facesynth``) to per-head state.

Before photo sets (layout version 0) ``scene.facesynth`` held ``photos``, ``active_photo``,
``features``, ``active_feature``, ``bindings``, ``head``, the fit summary (``fitted``,
``fit_converged``, ``fit_iterations``, ``fit_rms_px``, ``fit_report``), ``fitted_object`` and
``texture``. The RNA no longer defines those, but Blender keeps their stored values as raw ID
properties of the same group (``scene.facesynth.get("photos")``). On load (a persistent
``load_post`` handler, properties.py) they are copied into the head's state: the photos into its
"neutral" set with the fit summary and texture, the features and bindings into the head (the
scene's pending state when the old file had no head); the planes, cameras and feature empties
move into the head's collections and take per-head names, the material "FaceSynth Head" and the
node group "FaceSynth View Blend" become the set's. The raw values are left as they were (the
file stays readable by an older FaceSynth) and ``layout_version`` marks the scene as migrated.
"""
import json

import bpy

from . import state as state_service

SET_KEYS = ("photos", "active_photo", "fitted", "fit_converged", "fit_iterations", "fit_rms_px", "fit_report",
            "texture")
HEAD_KEYS = ("features", "active_feature", "bindings", "fitted_object")
OLD_MATERIAL = "FaceSynth Head"
OLD_GROUP = "FaceSynth View Blend"
OLD_COLLECTIONS = ("FaceSynth Photos", "FaceSynth Cameras", "FaceSynth Features")


def _plain(value):
    """An ID property value as plain Python (groups -> dicts, arrays -> lists; IDs stay IDs)."""
    if hasattr(value, "to_dict"):
        return value.to_dict()
    if hasattr(value, "to_list"):
        return value.to_list()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def old_values(settings):
    """{key: plain value} of the old layout's raw values in ``scene.facesynth`` (empty if none)."""
    out = {}
    for key in SET_KEYS + HEAD_KEYS:
        value = settings.get(key)
        if value is not None:
            out[key] = _plain(value)
    return out


def migrate_all():
    from ..properties import LAYOUT_VERSION

    migrated = []
    for scene in bpy.data.scenes:
        settings = getattr(scene, "facesynth", None)
        if settings is None or settings.layout_version >= LAYOUT_VERSION:
            continue
        raw = old_values(settings)
        if not raw:
            continue  # nothing of the old layout (a file made without FaceSynth, or a new one)
        migrated.append(migrate_scene(scene, raw))
        settings.layout_version = LAYOUT_VERSION
    return migrated


def migrate_scene(scene, raw):
    """Copy one scene's old values into its head's state; returns (scene, head name, photos)."""
    settings = scene.facesynth
    head = settings.head
    head_state = head.facesynth if head is not None and head.type == "MESH" else settings.pending
    if any(len(s.photos) for s in head_state.photo_sets):
        return scene.name, head.name if head else "", 0  # already has its own: nothing overwritten
    photo_set = state_service.ensure_set(head_state)
    state_service.copy_raw({k: raw[k] for k in SET_KEYS if k in raw}, photo_set)
    state_service.copy_raw({k: raw[k] for k in HEAD_KEYS if k in raw}, head_state)
    points3d = {f.name: list(f.empty.location) for f in head_state.features if f.empty is not None}
    if photo_set.fitted and points3d:
        photo_set.fit_points3d = json.dumps(points3d)
    material = bpy.data.materials.get(OLD_MATERIAL)
    if material is not None and photo_set.texture is not None and material.node_tree is not None and \
            any(getattr(n, "image", None) == photo_set.texture for n in material.node_tree.nodes):
        photo_set.material = material
        photo_set.view_group = next((n.node_tree for n in material.node_tree.nodes
                                     if n.type == "GROUP" and n.node_tree is not None
                                     and n.node_tree.name == OLD_GROUP), None)
    if head is not None and head.type == "MESH":
        for feature in head_state.features:
            if feature.empty is not None:
                coll = state_service.features_collection(scene, head_state)
                for other in list(feature.empty.users_collection):
                    if other != coll:
                        other.objects.unlink(feature.empty)
                if feature.empty.name not in coll.objects:
                    coll.objects.link(feature.empty)
                feature.empty.name = f"{state_service.prefix(head_state)} Feature {feature.name}"
    state_service.rename_generated(scene, head_state)
    for name in OLD_COLLECTIONS:  # emptied by the move: tidy them away
        coll = bpy.data.collections.get(name)
        if coll is not None and not len(coll.all_objects) and not len(coll.children):
            bpy.data.collections.remove(coll)
    return scene.name, head.name if head else "", len(photo_set.photos)
