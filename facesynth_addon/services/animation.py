"""Keying expressions (shape keys) and the head's pose over the timeline, with editable easing.

Works on any mesh object with shape keys: an "expression" is any key block but the reference
key (Basis). The keys are ordinary F-curve keyframes on the mesh's Key datablock
(``mesh.shape_keys.animation_data.action``, data paths ``key_blocks["smile"].value``), so the
artist edits them in the Graph Editor like any other; the interpolation (``BEZIER``, ``SINE``,
``QUAD`` ...) and easing (``AUTO``, ``EASE_IN``, ``EASE_OUT``, ``EASE_IN_OUT``) given here are
set on the keyframes, and the artist can change them there.

Because the action's F-curves name the keys, not the mesh, one action plays on every head
whose keys have the same names: ``share_action`` assigns it (with its slot: Blender 4.4+
actions are slotted, and assigning an action to a second ID picks no slot by itself).
"""
import bpy

from .head import OWN_KEYS

# Keyframe interpolation and easing, as Blender names them (bpy.types.Keyframe).
INTERPOLATIONS = ("BEZIER", "LINEAR", "CONSTANT", "SINE", "QUAD", "CUBIC", "QUART", "QUINT", "EXPO", "CIRC",
                  "BACK", "BOUNCE", "ELASTIC")
EASINGS = ("AUTO", "EASE_IN", "EASE_OUT", "EASE_IN_OUT")


class AnimationError(ValueError):
    pass


def shape_keys(obj):
    """The Key datablock of a mesh object, or None."""
    if obj is None or obj.type != "MESH":
        return None
    return obj.data.shape_keys


#: Keys that are the head's own, not expressions: the fit's result before expressions, the
#: generic head kept once the Basis is the person's neutral and the refinement to the photos
#: (``services.head.OWN_KEYS``, the one list of them).
NOT_EXPRESSIONS = OWN_KEYS


def expression_names(obj):
    """Names of the object's expression keys: every key block but the reference (Basis) and
    FaceSynth's own keys (fit, generic head, refinement)."""
    key = shape_keys(obj)
    if key is None:
        return []
    return [block.name for block in key.key_blocks if block != key.reference_key and block.name not in NOT_EXPRESSIONS]


def _expression(obj, name):
    key = shape_keys(obj)
    if key is None:
        raise AnimationError(f"{obj.name if obj else 'nothing'} has no shape keys")
    block = key.key_blocks.get(name)
    if block is None or block == key.reference_key or name in NOT_EXPRESSIONS:
        raise AnimationError(f"{obj.name} has no expression key {name!r} (its keys: "
                             f"{', '.join(expression_names(obj)) or 'none'})")
    return key, block


def _clear_inside(id_data, block, frame_start, frame_end):
    """Remove ``block``'s value keys strictly between the two frames: a new pulse or transition
    over a range replaces what was keyed inside it (else an earlier peak there stays, and 0 -> 1
    -> 0 becomes a plateau). Returns how many were removed."""
    curve = fcurve(id_data, block.path_from_id("value"))
    if curve is None:
        return 0
    inside = [point for point in curve.keyframe_points if frame_start + 1e-6 < point.co[0] < frame_end - 1e-6]
    for point in reversed(inside):
        curve.keyframe_points.remove(point, fast=True)
    if inside:
        curve.update()
    return len(inside)


def _channelbag(id_data):
    """The F-curves of the action and slot assigned to ``id_data`` (None if not animated)."""
    from bpy_extras import anim_utils

    anim = id_data.animation_data
    if anim is None or anim.action is None or anim.action_slot is None:
        return None
    return anim_utils.action_get_channelbag_for_slot(anim.action, anim.action_slot)


def fcurve(id_data, data_path, index=0):
    """The F-curve of ``data_path`` in ``id_data``'s assigned action, or None."""
    bag = _channelbag(id_data)
    return None if bag is None else bag.fcurves.find(data_path, index=index)


def _key(id_data, target, path, frame, value, interpolation, easing):
    """Insert keyframes ``target.path = value`` at ``frame`` (every component of a vector) and
    give them the interpolation and easing."""
    if value is not None:
        setattr(target, path, value)
    target.keyframe_insert(path, frame=frame)
    try:
        components = len(getattr(target, path))
    except TypeError:           # a single float
        components = 1
    full = target.path_from_id(path)
    for index in range(components):
        curve = fcurve(id_data, full, index)
        if curve is None:
            continue
        for point in curve.keyframe_points:
            if abs(point.co[0] - frame) < 1e-6:
                point.interpolation = interpolation
                point.easing = easing
        curve.update()


def _check(interpolation, easing, frames):
    if interpolation not in INTERPOLATIONS:
        raise AnimationError(f"interpolation must be one of {', '.join(INTERPOLATIONS)}, got {interpolation!r}")
    if easing not in EASINGS:
        raise AnimationError(f"easing must be one of {', '.join(EASINGS)}, got {easing!r}")
    if any(b <= a for a, b in zip(frames, frames[1:])):
        raise AnimationError(f"frames must increase, got {', '.join(f'{f:g}' for f in frames)}")


def key_expression(obj, name, frame_start, frame_end, peak=1.0, frame_peak=None,
                   interpolation="BEZIER", easing="AUTO"):
    """Key expression ``name`` 0 -> ``peak`` -> 0 from ``frame_start`` to ``frame_end``.

    The peak is at ``frame_peak`` (default: half-way). Returns the F-curve.
    """
    key, block = _expression(obj, name)
    if frame_peak is None:
        frame_peak = 0.5 * (frame_start + frame_end)
    _check(interpolation, easing, (frame_start, frame_peak, frame_end))
    _clear_inside(key, block, frame_start, frame_end)
    for frame, value in ((frame_start, 0.0), (frame_peak, peak), (frame_end, 0.0)):
        _key(key, block, "value", frame, value, interpolation, easing)
    return fcurve(key, block.path_from_id("value"))


def key_transition(obj, name_from, name_to, frame_start, frame_end, interpolation="BEZIER", easing="AUTO"):
    """From expression ``name_from`` (1) to ``name_to`` (1) over the frame range: the first
    falls 1 -> 0 while the second rises 0 -> 1. Returns the two F-curves."""
    key, block_from = _expression(obj, name_from)
    _, block_to = _expression(obj, name_to)
    if block_from == block_to:
        raise AnimationError(f"a transition needs two expressions, got {name_from!r} twice")
    _check(interpolation, easing, (frame_start, frame_end))
    for block, (a, b) in ((block_from, (1.0, 0.0)), (block_to, (0.0, 1.0))):
        _clear_inside(key, block, frame_start, frame_end)
        _key(key, block, "value", frame_start, a, interpolation, easing)
        _key(key, block, "value", frame_end, b, interpolation, easing)
    return fcurve(key, block_from.path_from_id("value")), fcurve(key, block_to.path_from_id("value"))


def key_mix(obj, frame, interpolation="BEZIER", easing="AUTO"):
    """Key every expression at its current value at ``frame`` (the mix the sliders show).
    Returns the names keyed."""
    names = expression_names(obj)
    if not names:
        raise AnimationError(f"{obj.name if obj else 'nothing'} has no expression keys")
    _check(interpolation, easing, (frame,))
    key = shape_keys(obj)
    for name in names:
        _key(key, key.key_blocks[name], "value", frame, None, interpolation, easing)
    return names


def key_pose(obj, frame, interpolation="BEZIER", easing="AUTO"):
    """Key the head's location and rotation (in its rotation mode) at ``frame``."""
    if obj is None or obj.type != "MESH":
        raise AnimationError(f"{obj.name if obj else 'nothing'} is no head to key: select the head")
    _check(interpolation, easing, (frame,))
    rotation = {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}.get(
        obj.rotation_mode, "rotation_euler")
    for path in ("location", rotation):
        _key(obj, obj, path, frame, None, interpolation, easing)
    return ("location", rotation)


def share_action(source, targets):
    """Play ``source``'s expression action on other heads (the same action, not a copy).

    Returns ``{target name: [expression names the action keys that the target lacks]}``; a
    target missing some names still gets the action (those curves then do nothing on it).
    """
    key = shape_keys(source)
    anim = key.animation_data if key is not None else None
    if anim is None or anim.action is None:
        raise AnimationError(f"{source.name if source else 'nothing'} has no expression animation to share")
    action, slot = anim.action, anim.action_slot
    bag = _channelbag(key)
    keyed = []
    for curve in (bag.fcurves if bag is not None else ()):
        if curve.data_path.startswith('key_blocks["') and curve.data_path.endswith('"].value'):
            keyed.append(bpy.utils.unescape_identifier(curve.data_path[len('key_blocks["'):-len('"].value')]))
    missing = {}
    for target in targets:
        target_key = shape_keys(target)
        if target_key is None:
            raise AnimationError(f"{target.name} has no shape keys")
        if target_key == key:
            continue
        target_anim = target_key.animation_data or target_key.animation_data_create()
        target_anim.action = action
        target_anim.action_slot = slot
        missing[target.name] = [name for name in keyed if name not in target_key.key_blocks]
    return missing
