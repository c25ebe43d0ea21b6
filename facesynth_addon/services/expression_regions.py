"""Local blending (Pighin et al. 1998, section 6): an expression confined to a region of the face
with a soft falloff, in geometry and texture alike, through one vertex group.

Geometry: the shape key's ``vertex_group`` (Blender scales the key's offsets by the group's
weight per vertex: N + w r_v (E_v - N_v)). Texture: the head's expression material reads the
same group through an Attribute node (``services.expression_material``), interpolated over each
face as any vertex attribute, so weight painting the group (the paper's "painting" of an
expression onto the face) changes shape and colour live.
"""
import bpy
import numpy as np

from . import expression_material
from .animation import NOT_EXPRESSIONS, expression_names

REGION_NODE_PREFIX = "FaceSynth Region "
#: Weights are written in groups of equal value (one ``VertexGroup.add`` call each, no loop
#: over vertices); more distinct values than this are rounded to this many levels.
LEVELS = 4096


def set_vertex_group(obj, name, weights):
    """Create (or overwrite) vertex group ``name`` with per-vertex ``weights`` (N,) in [0, 1];
    vertices of weight 0 are left out of the group. Returns the group."""
    weights = np.clip(np.asarray(weights, dtype=np.float64).reshape(-1), 0.0, 1.0)
    if len(weights) != len(obj.data.vertices):
        raise ValueError(f"expected {len(obj.data.vertices)} weights, got {len(weights)}")
    group = obj.vertex_groups.get(name)
    if group is not None:
        obj.vertex_groups.remove(group)
    group = obj.vertex_groups.new(name=name)
    values, inverse = np.unique(weights, return_inverse=True)
    if len(values) > LEVELS:
        weights = np.round(weights * (LEVELS - 1)) / (LEVELS - 1)
        values, inverse = np.unique(weights, return_inverse=True)
    order = np.argsort(inverse, kind="stable")
    bounds = np.searchsorted(inverse[order], np.arange(len(values) + 1))
    for k, value in enumerate(values.tolist()):
        if value > 0.0:
            group.add(order[bounds[k]:bounds[k + 1]].tolist(), value, "REPLACE")
    return group


#: The object's custom property naming, for each key ``split_expression`` made, the expression it
#: was split from and the vertex group of its share: {"smile_L": ["smile", "FaceSynth Split smile_L"]}.
SPLIT_PROPERTY = "facesynth_split_of"
SPLIT_GROUP_PREFIX = "FaceSynth Split "


def record_split(obj, expression, shares):
    """After ``services.expressions.split_key``: each split key's share of ``expression`` per vertex
    (``shares``: key name -> (N,) weights, w and 1 - w) as a vertex group, and the key's parent, so
    that the texture blend shows the expression's colour on that side only: the key's region there
    is its share, with the parent's texture and coverage (a split key has no photos of its own).
    The keys' shapes already hold their share; the groups are for the colour."""
    table = dict(obj.get(SPLIT_PROPERTY) or {})
    for name, weights in shares.items():
        group = f"{SPLIT_GROUP_PREFIX}{name}"
        set_vertex_group(obj, group, weights)
        table[name] = [expression, group]
    obj[SPLIT_PROPERTY] = table


def split_parents(obj):
    """Split key name -> (the expression it was split from, its share's vertex group)."""
    return {str(k): (str(v[0]), str(v[1])) for k, v in dict(obj.get(SPLIT_PROPERTY) or {}).items()}


def parent_textures(obj, names, textures):
    """The split keys among ``names`` that show their parent's texture (a split key has no photos
    of its own): key -> (parent, its share's vertex group), for those without a texture in
    ``textures`` whose parent has one (the expression blend and the exports use it alike)."""
    return {name: (parent, group) for name, (parent, group) in split_parents(obj).items()
            if name in names and name not in textures and parent in textures}


def confine(obj, expression, group_name, weights=None):
    """Confine ``expression`` to vertex group ``group_name`` in geometry and in the head's
    expression materials (made with ``services.expression_material``); with ``weights``,
    (re)write the group first. An empty ``group_name`` frees the expression again."""
    key = obj.data.shape_keys
    if key is None or expression not in key.key_blocks or expression in NOT_EXPRESSIONS \
            or key.key_blocks[expression] == key.reference_key:
        raise ValueError(f"{obj.name} has no expression key {expression!r} (its keys: "
                         f"{', '.join(expression_names(obj)) or 'none'})")
    if weights is not None:
        set_vertex_group(obj, group_name, weights)
    if group_name and group_name not in obj.vertex_groups:
        raise ValueError(f"{obj.name} has no vertex group {group_name!r}")
    key.key_blocks[expression].vertex_group = group_name
    for slot in obj.material_slots:
        if slot.material is not None and slot.material.node_tree is not None:
            link_region(slot.material, expression, group_name)


def link_region(mat, expression, group_name):
    """Feed vertex group ``group_name`` (or nothing, for "") into the blend group's
    "<expression> Region" input of ``mat``, if ``mat`` is an expression material."""
    tree = mat.node_tree
    blend = next((n for n in tree.nodes if n.type == "GROUP" and n.node_tree is not None
                  and n.node_tree.name.startswith(expression_material.GROUP_PREFIX)
                  and f"{expression} Region" in n.inputs), None)
    if blend is None:
        return False
    socket = blend.inputs[f"{expression} Region"]
    for link in list(socket.links):
        tree.links.remove(link)
    name = f"{REGION_NODE_PREFIX}{expression}"
    node = tree.nodes.get(name)
    if not group_name:
        if node is not None:
            tree.nodes.remove(node)
        return True
    if node is None:
        node = tree.nodes.new("ShaderNodeAttribute")
        node.name = node.label = name
        node.location = (blend.location[0] - 450, blend.location[1] - 200)
    node.attribute_type = "GEOMETRY"
    node.attribute_name = group_name
    tree.links.new(node.outputs["Fac"], socket)
    return True


def group_weights(context, obj, group_name):
    """(N,) weight of every vertex of ``obj`` in vertex group ``group_name`` (0 outside it).

    Blender offers no bulk read of vertex groups, so the group is read through what it drives:
    on a scratch copy of the mesh (no modifiers, its own keys muted), a shape key moving every
    vertex by 1 along x, confined to the group, evaluated; each vertex moves by its weight
    (``foreach_get`` both ways, no loop over vertices)."""
    from .. import bridge

    if group_name not in obj.vertex_groups:
        raise ValueError(f"{obj.name} has no vertex group {group_name!r}")
    mesh = obj.data.copy()
    scratch = obj.copy()
    scratch.data = mesh
    scratch.modifiers.clear()
    scratch.animation_data_clear()
    try:
        context.scene.collection.objects.link(scratch)
        # (the copied keys are muted, not cleared: clearing would leave the copy's Key orphaned)
        if mesh.shape_keys is None:
            scratch.shape_key_add(name="Basis", from_mix=False)
        for block in mesh.shape_keys.key_blocks:
            block.mute = True
        base = bridge.shape_key_coordinates(mesh.shape_keys.reference_key)
        probe = scratch.shape_key_add(name="\x01facesynth-probe", from_mix=False)
        probe.relative_key = mesh.shape_keys.reference_key
        bridge.set_shape_key_coordinates(probe, base + np.array([1.0, 0.0, 0.0]))
        probe.vertex_group = group_name
        probe.mute = False
        probe.value = 1.0
        depsgraph = context.evaluated_depsgraph_get()
        depsgraph.update()
        evaluated = scratch.evaluated_get(depsgraph).data
        moved = bridge.mesh_vertices(evaluated)
        return np.clip(moved[:, 0] - base[:, 0], 0.0, 1.0)
    finally:
        bpy.data.objects.remove(scratch)
        bpy.data.meshes.remove(mesh)   # (its shape keys go with it)
        context.view_layer.update()    # (else the view layer still lists the removed object, as None)


def resplit(context, obj, expression):
    """After ``expression`` is captured again: each key split from it (``record_split``) made anew
    from the new shape and its recorded share, relative_k + share (E - relative_k), so that the
    left and right keys still add up to it. Returns the keys made anew."""
    from .. import bridge

    blocks = obj.data.shape_keys.key_blocks
    if expression not in blocks:
        return []
    made = []
    for name, (parent, group) in split_parents(obj).items():
        if parent != expression or name not in blocks or group not in obj.vertex_groups:
            continue
        block = blocks[name]
        relative = bridge.shape_key_coordinates(block.relative_key)
        share = group_weights(context, obj, group)
        whole = bridge.shape_key_coordinates(blocks[expression]) - relative
        bridge.set_shape_key_coordinates(block, relative + share[:, None] * whole)
        made.append(name)
    if made:
        obj.data.update()
    return made
