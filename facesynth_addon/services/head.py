"""The generic head's mesh data as arrays, shape keys and result objects.

The fit works on the head in its local coordinates, on the mesh itself: modifiers are not
applied (their names are reported). The generic shape a fit starts from is the key "FaceSynth
Generic" once the head has expressions (its Basis is then the person's fitted neutral,
``services.expressions``), else the reference key (Basis) when the mesh has shape keys, so a
refit starts from the original again.
"""
import bpy
import numpy as np

from .. import bridge
from .. import strings

SHAPE_KEY = "FaceSynth Fit"
GENERIC_KEY = "FaceSynth Generic"
REFINED_KEY = "FaceSynth Refined"  # services.refine's displacement to the photos, on the Basis
#: Every shape key FaceSynth itself makes on a head, none of them an expression: the one list the
#: Expressions panel, keying, the expression material and the exports leave out
#: (``services.animation.NOT_EXPRESSIONS``), and that a photo set cannot be named.
OWN_KEYS = (SHAPE_KEY, GENERIC_KEY, REFINED_KEY)


class HeadError(ValueError):
    pass


def check_head(obj):
    """Raise HeadError unless ``obj`` is a usable mesh object; return notes for the artist."""
    if obj is None:
        raise HeadError(strings.HEAD_NONE)
    if obj.type != "MESH":
        raise HeadError(strings.HEAD_NOT_MESH.format(name=obj.name, kind=obj.type.lower()))
    if not obj.users_scene:  # deleted (X): the Head field still holds it, in no scene
        raise HeadError(strings.HEAD_NOT_IN_SCENE.format(name=obj.name))
    if len(obj.data.vertices) == 0:
        raise HeadError(strings.HEAD_EMPTY.format(name=obj.name))
    notes = []
    if len(obj.modifiers):
        names = ", ".join(m.name for m in obj.modifiers)
        notes.append(strings.HEAD_MODIFIERS_NOTE.format(name=obj.name, modifiers=names))
    return notes


def base_vertices(obj):
    """Local (N, 3) coordinates of the generic shape: the "FaceSynth Generic" key, else the
    Basis key if there are shape keys, else the mesh's vertices."""
    mesh = obj.data
    keys = mesh.shape_keys
    if keys is not None and GENERIC_KEY in keys.key_blocks:
        return bridge.shape_key_coordinates(keys.key_blocks[GENERIC_KEY])
    if keys is not None and keys.reference_key is not None:
        return bridge.shape_key_coordinates(keys.reference_key)
    return bridge.mesh_vertices(mesh)


def _fans(mesh):
    """The polygons split as fans: (M, 3) loop indices and (M,) the polygon of each triangle."""
    starts, totals, loops = bridge.mesh_faces(mesh)
    counts = np.maximum(totals - 2, 0)
    poly = np.repeat(np.arange(len(starts)), counts)
    k = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    s = starts[poly]
    corner = np.column_stack([s, s + k + 1, s + k + 2]).astype(np.int64)
    return loops, corner, poly


def triangles(mesh):
    """(M, 3) vertex indices and (M, 3) loop indices of the polygons split as fans."""
    loops, corner, _ = _fans(mesh)
    return loops[corner].astype(np.int64), corner


def triangle_materials(mesh):
    """(M,) the material slot index of each fan triangle (same order as ``triangles``)."""
    _, _, poly = _fans(mesh)
    index = np.empty(len(mesh.polygons), dtype=np.int32)
    mesh.polygons.foreach_get("material_index", index)
    return index[poly].astype(np.int64)


def triangle_uvs(mesh, corner):
    uvs = bridge.mesh_loop_uvs(mesh)
    if uvs is None:
        return None
    return uvs[corner]


def uv_triangles(obj):
    """(triangles, tri_uvs, main_slot, face_mask) of a head to bake or align against: its fan
    triangles and their UVs, and with several materials the slot that has most of the UV tile
    and the (M,) bool of its triangles (else None, None). Parts that reuse the face's tile (the
    ICT head's eyeballs) would take texels from the face: only the main material is baked."""
    from ...core.texture import main_material

    tris, corners = triangles(obj.data)
    tri_uvs = triangle_uvs(obj.data, corners)
    if len(obj.material_slots) <= 1:
        return tris, tri_uvs, None, None
    tri_materials = triangle_materials(obj.data)
    main_slot = main_material(tri_materials, tri_uvs)
    return tris, tri_uvs, main_slot, tri_materials == main_slot


def set_fit_shape_key(obj, vertices):
    """Store ``vertices`` as the shape key "FaceSynth Fit" (value 1); the original stays Basis.
    A head with expressions (Basis = the fitted neutral) gets the new neutral as its Basis,
    every expression keeping its offsets (``services.expressions.set_neutral``)."""
    keys = obj.data.shape_keys
    if keys is not None and GENERIC_KEY in keys.key_blocks:
        from . import expressions

        expressions.set_neutral(obj, vertices)
        return keys.reference_key
    if obj.data.shape_keys is None:
        obj.shape_key_add(name="Basis", from_mix=False)
    key = obj.data.shape_keys.key_blocks.get(SHAPE_KEY)
    if key is None:
        key = obj.shape_key_add(name=SHAPE_KEY, from_mix=False)
    bridge.set_shape_key_coordinates(key, vertices)
    key.value = 1.0
    obj.data.update()
    return key


def fitted_vertices(obj):
    """The fitted (neutral) shape of a head: its "FaceSynth Fit" key, its Basis once it has
    expressions (the Basis is then the fitted neutral), or its vertices."""
    keys = obj.data.shape_keys
    if keys is not None and SHAPE_KEY in keys.key_blocks:
        return bridge.shape_key_coordinates(keys.key_blocks[SHAPE_KEY])
    if keys is not None and GENERIC_KEY in keys.key_blocks:
        return bridge.shape_key_coordinates(keys.reference_key)
    return bridge.mesh_vertices(obj.data)


def new_fitted_object(obj, vertices, existing=None):
    """A copy of the head with ``vertices`` as its mesh (no shape keys), same transform."""
    mesh = obj.data.copy()
    mesh.name = f"{obj.data.name} FaceSynth Fit"
    if existing is not None and existing.name in bpy.data.objects and existing.type == "MESH":
        new = existing
        old = new.data
        new.data = mesh
        if old.users == 0:
            bpy.data.meshes.remove(old)
    else:
        new = bpy.data.objects.new(f"{obj.name} FaceSynth Fit", mesh)
        for coll in obj.users_collection:
            coll.objects.link(new)
    if mesh.shape_keys is not None:
        new.shape_key_clear()
    bridge.set_mesh_vertices(mesh, vertices)
    new.matrix_world = obj.matrix_world.copy()
    return new


def set_uvs(mesh, per_vertex_uvs, name="FaceSynth Cylindrical"):
    """Add a UV map from per-vertex UVs (N, 2) and make it active."""
    layer = mesh.uv_layers.get(name) or mesh.uv_layers.new(name=name)
    _, _, loops = bridge.mesh_faces(mesh)
    layer.data.foreach_set("uv", np.ascontiguousarray(np.asarray(per_vertex_uvs)[loops], dtype=np.float32).reshape(-1))
    mesh.uv_layers.active = layer
    return layer


def resolve_head(context, name=""):
    """The generic head: the object ``name`` if given, else the active mesh object (not an
    image plane; and not a mesh without FaceSynth state of its own while the active head has
    some, such as a fitted copy), else ``scene.facesynth.head``. Raises HeadError for a missing
    or non-mesh object."""
    from . import state

    settings = context.scene.facesynth
    if name:
        obj = bpy.data.objects.get(name)
        if obj is None:
            raise HeadError(strings.NO_SUCH_OBJECT.format(name=name))
    else:
        obj = context.view_layer.objects.active if context.view_layer else None
        planes = {p.plane.name for p in state.all_photos() if p.plane is not None}
        head = settings.head
        if obj is None or obj.name in planes or (obj.type != "MESH" and head is not None):
            obj = head
        elif head is not None and obj != head and obj.type == "MESH" and not state.has_state(obj) \
                and state.has_state(head):
            obj = head
    check_head(obj)
    return obj
