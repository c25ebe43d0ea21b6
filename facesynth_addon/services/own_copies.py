"""Every head has its own generated objects: a Shift+D copy gets its own before FaceSynth writes.

``bpy.ops.object.duplicate`` copies the head object with its ``head.facesynth`` state (ID
properties), and the state's pointers still name the original's photo planes, cameras, feature
empties, collections and New Object fit result (only a pointer at the original head itself is
remapped to the copy). Without this module a Fit on the copy moves the original's cameras and a
Remove Photo on the copy deletes the original's plane and camera.

``separate_shared`` finds the objects and collections that the states of two or more heads point
at and gives every head but one (the owner, ``owner_of``) its own copies, named after it as the
add-on names generated data (``services.state.prefix``): the copy ends up with what the original
had at the moment of the Shift+D, and the original keeps its own untouched. It runs before every
undoable FaceSynth operator (``operators.own_copies_first``), in the operator's own undo step.

What stays shared, by choice: the photos and masks (``bpy.types.Image``: inputs the add-on reads
and never rewrites). The bake's outputs (texture, coverage, material, view group) are not
copied: the copy's photo sets let go of the original's (``_let_go_of_outputs``), so that its
first bake makes its own, named after it, instead of rewriting the original's images in place
(and pointing their files at the copy's); until then the copy's mesh slots (Shift+D copied the
mesh) still show the original's material, so it looks as the original does.

Known limits. The separation runs when an undoable operator starts (its ``invoke`` too: the
placement tool's live refit moves cameras from its modal handler), so an operator that then
cancels (Esc during a job, a refused input, a file browser closed) leaves the copies made without
an undo step of their own: Ctrl+Z then goes back to the shared state, and the next operator
separates again; nothing of the original is touched either way. Switching a head's active set
or picking a head in the panel (properties, not operators) separates too, before it shows the
set's collections (``properties._own_copies_before_showing``). A copy that shows the original's
expression blend material is driven by the original's shape keys until it bakes and blends its
own; an Alt+D copy shares the mesh itself, shape keys included, and is not separated.
"""
import bpy
import numpy as np

from . import state as state_service
from .cameras import TransformError, head_transform


def generated_ids(head):
    """The objects and collections ``head``'s state points at that FaceSynth made for it
    (not the head itself): collections, photo planes, cameras, feature empties, New Object fit."""
    head_state = head.facesynth
    out = [head_state.collection, head_state.features_collection, head_state.fitted_copy,
           head_state.fitted_object]
    for photo_set in head_state.photo_sets:
        out.append(photo_set.collection)
        for photo in photo_set.photos:
            out += [photo.plane, photo.camera]
    out += [feature.empty for feature in head_state.features]
    return [ident for ident in out if ident is not None and ident != head]


def _heads():
    return [obj for obj in bpy.data.objects if state_service.has_state(obj)]


def shared_groups():
    """{pointer: [heads]} of every generated object or collection two or more heads point at."""
    users = {}
    for head in _heads():
        for ident in generated_ids(head):
            heads = users.setdefault(ident.as_pointer(), [])
            if head not in heads:
                heads.append(head)
    return {pointer: heads for pointer, heads in users.items() if len(heads) > 1}


def owner_of(heads):
    """Which of ``heads`` (all pointing at the same generated data) keeps it: the one the data
    is named after (its "FaceSynth <head>" collection), else the one its feature empties are
    parented to, else the first by name (a Shift+D copy is "<name>.001")."""
    def rank(head):
        head_state = head.facesynth
        named = head_state.collection is not None and head_state.collection.name == state_service.prefix(head_state)
        parented = any(f.empty is not None and f.empty.parent == head for f in head_state.features)
        return (not named, not parented, head.name)

    return min(heads, key=rank)


def separate_shared():
    """Give every head that shares generated data with another its own copies (the owner,
    ``owner_of``, keeps the originals). Returns [(head, owner)] of the heads given copies."""
    separated = []
    groups = shared_groups()
    while groups:
        heads = next(iter(groups.values()))
        owner = owner_of(heads)
        for head in heads:
            if head != owner:
                give_own_copies(head, owner)
                separated.append((head, owner))
        left = shared_groups()
        if set(left) >= set(groups):  # nothing came apart (cannot happen: a guard, not a loop of reports)
            break
        groups = left
    return separated


def _relative(owner, head):
    """f(M) -> the matrix_world that stands to ``head`` as M stands to ``owner``: rotation and
    translation of the heads' transforms, and position scaled by their uniform scales, as
    ``cameras.camera_matrix_world`` composes a camera with its head (no scale on the result's
    axes). None when either head is not a similarity (then objects stay where they are)."""
    try:
        ro, to, so = head_transform(owner)
        rh, th, sh = head_transform(head)
    except TransformError:
        return None

    def moved(matrix):
        from mathutils import Matrix

        M = np.array(matrix, dtype=np.float64)
        out = np.eye(4)
        out[:3, :3] = rh @ ro.T @ M[:3, :3]
        out[:3, 3] = rh @ (sh / so * (ro.T @ (M[:3, 3] - to))) + th
        return Matrix(out.tolist())

    return moved


def give_own_copies(head, owner):
    """Replace every generated object and collection ``head``'s state shares with another head by
    a copy of its own: collections (in the same places in the hierarchy), planes (with their mesh
    and material, so resizing one does not resize the other), cameras (with their camera data,
    which the fit rewrites), feature empties (parented to ``head``), the New Object fit result
    (with its mesh). Cameras and planes are moved to stand to ``head`` as they stood to ``owner``."""
    head_state = head.facesynth
    shared = set(shared_groups())
    start = state_service.prefix(head_state)
    moved = _relative(owner, head)
    collections = {}  # original collection pointer -> head's copy

    def own_collection(coll, name, parent=None):
        if coll is None or coll.as_pointer() not in shared:
            return coll
        new = bpy.data.collections.new(name)
        new.hide_viewport, new.hide_render = coll.hide_viewport, coll.hide_render
        parents = [parent] if parent is not None else [
            c for c in [s.collection for s in bpy.data.scenes] + list(bpy.data.collections)
            if coll.name in c.children]
        for target in parents or [bpy.context.scene.collection]:
            if new.name not in target.children:
                target.children.link(new)
        collections[coll.as_pointer()] = new
        return new

    def own_object(obj, name, data_name=None):
        if obj is None or obj.as_pointer() not in shared:
            return obj
        new = obj.copy()
        new.name = name
        if obj.data is not None:
            new.data = obj.data.copy()
            new.data.name = data_name or name
        for coll in obj.users_collection:
            target = collections.get(coll.as_pointer(), coll)
            if new.name not in target.objects:
                target.objects.link(new)
        return new

    head_coll = own_collection(head_state.collection, start)
    head_state.collection = head_coll
    for photo_set in head_state.photo_sets:
        set_start = state_service.prefix(head_state, photo_set)
        photo_set.collection = own_collection(photo_set.collection, set_start, head_coll)
        for photo in photo_set.photos:
            plane = own_object(photo.plane, f"{set_start} Photo {photo.name}", f"{set_start} Plane {photo.name}")
            if plane is not None and plane != photo.plane:
                for i, material in enumerate(plane.data.materials):
                    if material is not None:
                        plane.data.materials[i] = material.copy()
                        plane.data.materials[i].name = f"{set_start} Photo {photo.name}"
                if moved is not None:
                    plane.matrix_world = moved(photo.plane.matrix_world)
                photo.plane = plane
            camera = own_object(photo.camera, f"{set_start} Camera {photo.name}")
            if camera is not None and camera != photo.camera:
                if moved is not None:
                    camera.matrix_world = moved(photo.camera.matrix_world)
                photo.camera = camera
    head_state.features_collection = own_collection(head_state.features_collection, start + " Features", head_coll)
    for feature in head_state.features:
        empty = own_object(feature.empty, f"{start} Feature {feature.name}")
        if empty is not None and empty != feature.empty:
            if empty.parent == owner:
                empty.parent = head  # matrix_parent_inverse copied: the same place on this head
            feature.empty = empty
    # The New Object fit's result: fitted_copy, and fitted_object when that is another object
    # (both are in generated_ids, so both must come out unshared, or separate_shared would go on).
    results = {}
    for attribute in ("fitted_copy", "fitted_object"):
        result = getattr(head_state, attribute)
        if result is None or result == head:
            continue
        key = result.as_pointer()
        if key not in results:
            new = own_object(result, f"{head.name} FaceSynth Fit", f"{head.data.name} FaceSynth Fit")
            if new != result:  # where it stood to the owner, scale included (new_fitted_object)
                new.matrix_world = head.matrix_world @ owner.matrix_world.inverted() @ result.matrix_world
            results[key] = new
        setattr(head_state, attribute, results[key])
    _let_go_of_outputs(head_state, owner.facesynth)
    state_service.show_active_set(head_state)


def _let_go_of_outputs(head_state, owner_state):
    """Clear the bake outputs of ``head_state``'s photo sets that are ``owner_state``'s: the
    bake rewrites its set's texture, coverage, material and view group in place, so a copy that
    kept the original's would re-bake the original's (``bake.apply``)."""
    theirs = {ident.as_pointer() for s in owner_state.photo_sets
              for ident in (s.texture, s.coverage, s.material, s.view_group) if ident is not None}
    for photo_set in head_state.photo_sets:
        for attribute in ("texture", "coverage", "material", "view_group"):
            ident = getattr(photo_set, attribute)
            if ident is not None and ident.as_pointer() in theirs:
                setattr(photo_set, attribute, None)
