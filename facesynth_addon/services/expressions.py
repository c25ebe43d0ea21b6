"""A head's expressions as shape keys, relative to the person's fitted neutral.

Before any expression, a fitted head has the generic shape as its Basis and the fitted neutral as
the key "FaceSynth Fit" (value 1). The first capture turns that round (``make_neutral_basis``):
the Basis becomes the fitted neutral, the generic shape is kept as the key "FaceSynth Generic"
(value 0, so exports and other tools carry the person), "FaceSynth Fit" is removed, and every
other key relative to the Basis keeps its offsets. Each expression is then a key named after its
photo set, relative to the Basis, so that at value 1 with the others at 0 the head is exactly the
expression's fitted mesh; its slider goes from -1 to 2 (extrapolation).

A refit of the neutral (``set_neutral``) moves the Basis to the new neutral and every key with it:
each key keeps its offset from the Basis (E_i' = N' + (E_i - N)), so an expression stays the same
displacement of the person's face; the generic key keeps its absolute shape.

All coordinates move with ``foreach_get`` / ``foreach_set`` (``bridge``).
"""
import numpy as np

from .. import bridge
from .head import GENERIC_KEY, SHAPE_KEY

SLIDER_MIN, SLIDER_MAX = -1.0, 2.0


def has_expressions(obj):
    keys = obj.data.shape_keys
    return keys is not None and GENERIC_KEY in keys.key_blocks


def _set_basis(obj, vertices):
    keys = obj.data.shape_keys
    bridge.set_shape_key_coordinates(keys.reference_key, vertices)
    bridge.set_mesh_vertices(obj.data, vertices)


def make_neutral_basis(obj):
    """Make the fitted neutral the Basis and keep the generic shape as "FaceSynth Generic"."""
    if has_expressions(obj):
        return obj.data.shape_keys.reference_key
    if obj.data.shape_keys is None:
        obj.shape_key_add(name="Basis", from_mix=False)
    keys = obj.data.shape_keys
    basis = keys.reference_key
    generic = bridge.shape_key_coordinates(basis)
    fit = keys.key_blocks.get(SHAPE_KEY)
    neutral = bridge.shape_key_coordinates(fit) if fit is not None else generic
    delta = neutral - generic
    for key in keys.key_blocks:
        if key != basis and key != fit and key.relative_key == basis:
            bridge.set_shape_key_coordinates(key, bridge.shape_key_coordinates(key) + delta)
    _set_basis(obj, neutral)
    if fit is not None:
        obj.shape_key_remove(fit)
    generic_key = obj.shape_key_add(name=GENERIC_KEY, from_mix=False)
    bridge.set_shape_key_coordinates(generic_key, generic)
    generic_key.relative_key = keys.reference_key
    generic_key.value = 0.0
    obj.data.update()
    return keys.reference_key


def set_expression_key(obj, name, vertices):
    """The expression ``name`` as a key at ``vertices`` (absolute, head-local), value 0."""
    basis = make_neutral_basis(obj)
    keys = obj.data.shape_keys
    key = keys.key_blocks.get(name)
    if key is None:
        key = obj.shape_key_add(name=name, from_mix=False)
    bridge.set_shape_key_coordinates(key, np.asarray(vertices, dtype=np.float64))
    key.relative_key = basis
    key.slider_min, key.slider_max = SLIDER_MIN, SLIDER_MAX
    key.value = 0.0
    obj.data.update()
    return key


def set_neutral(obj, vertices):
    """A refitted neutral on a head with expressions: the Basis moves, every key keeps its
    offset from it (the generic key keeps its absolute shape)."""
    keys = obj.data.shape_keys
    basis = keys.reference_key
    delta = np.asarray(vertices, dtype=np.float64) - bridge.shape_key_coordinates(basis)
    for key in keys.key_blocks:
        if key != basis and key.name != GENERIC_KEY:
            bridge.set_shape_key_coordinates(key, bridge.shape_key_coordinates(key) + delta)
    _set_basis(obj, vertices)
    obj.data.update()


def expression_offsets(obj, name):
    """(N, 3) the key ``name`` minus the Basis."""
    keys = obj.data.shape_keys
    return bridge.shape_key_coordinates(keys.key_blocks[name]) - bridge.shape_key_coordinates(keys.reference_key)


def split_key(obj, name, left_weights):
    """Keys ``<name>_L`` and ``<name>_R``: the expression's offsets times w and 1 - w (they sum
    to the original); the original key stays. Returns the two keys."""
    keys = obj.data.shape_keys
    basis = bridge.shape_key_coordinates(keys.reference_key)
    offsets = expression_offsets(obj, name)
    w = np.asarray(left_weights, dtype=np.float64)[:, None]
    made = []
    for suffix, share in (("_L", w), ("_R", 1.0 - w)):
        key = keys.key_blocks.get(name + suffix) or obj.shape_key_add(name=name + suffix, from_mix=False)
        bridge.set_shape_key_coordinates(key, basis + share * offsets)
        key.relative_key = keys.reference_key
        key.slider_min, key.slider_max = SLIDER_MIN, SLIDER_MAX
        key.value = 0.0
        made.append(key)
    obj.data.update()
    return made
