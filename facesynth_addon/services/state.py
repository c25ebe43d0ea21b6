"""Where FaceSynth's state is: the active head, its active photo set, photo and feature.

Every operator and panel reaches the state through this module, never through
``scene.facesynth.photos``: the state is per head (``head.facesynth``, properties.py), the scene
only says which head is active (``scene.facesynth.head``), and while none is, the scene's
``pending`` state collects photos and points until a head is bound (``bind_head`` adopts them).

``workspace(context)`` gives the operators one object with what the older one-head-per-scene code
called ``settings``: ``photos`` (the active set's), ``features``, ``bindings``,
``active_photo``, ``active_feature``; the pure functions of ``services.points`` and
``operators.placement`` take it (``scene.facesynth`` has the same attributes, read through the
active head, for scripts).

Generated data is named after the head and the set ("FaceSynth <head> <set> Photo front.jpg",
collection "FaceSynth <head> <set>") and kept by pointer, so two heads never find each other's
datablocks by name.
"""
import bpy

NEUTRAL = "neutral"


# -- finding the state ---------------------------------------------------------------------------

def _valid(obj):
    try:
        return obj is not None and obj.name in bpy.data.objects and obj.type == "MESH"
    except ReferenceError:
        return False


def state_of_settings(settings):
    """The ``FaceSynthHeadState`` of the scene settings' active head, else the pending one."""
    head = settings.head
    if _valid(head):
        return head.facesynth
    return settings.pending


def active_head(context):
    """The active head object (``scene.facesynth.head``) or None."""
    head = context.scene.facesynth.head
    return head if _valid(head) else None


def head_state(context):
    return state_of_settings(context.scene.facesynth)


def owner(state):
    """The head object of a state, or None for the scene's pending state."""
    owner_id = state.id_data
    return owner_id if isinstance(owner_id, bpy.types.Object) else None


def set_of(state):
    """The active ``FaceSynthPhotoSet`` of a state, or None when it has none."""
    if state is None or not len(state.photo_sets):
        return None
    return state.photo_sets[min(state.active_set, len(state.photo_sets) - 1)]


def active_set(context):
    return set_of(head_state(context))


def active_photo(context):
    photo_set = active_set(context)
    if photo_set is None or not len(photo_set.photos):
        return None
    return photo_set.photos[min(photo_set.active_photo, len(photo_set.photos) - 1)]


def active_feature(context):
    state = head_state(context)
    if not len(state.features):
        return None
    return state.features[min(state.active_feature, len(state.features) - 1)]


def neutral_set(state):
    """The state's neutral set (the first of kind NEUTRAL), or None."""
    for photo_set in state.photo_sets:
        if photo_set.kind == "NEUTRAL":
            return photo_set
    return None


def all_states(scene=None):
    """Every head's state in the file, then each scene's pending state."""
    out = [obj.facesynth for obj in bpy.data.objects if obj.type == "MESH" and len(obj.facesynth.photo_sets)]
    scenes = [scene] if scene is not None else list(bpy.data.scenes)
    out += [s.facesynth.pending for s in scenes if getattr(s, "facesynth", None) is not None]
    return out


def all_photos(scene=None):
    return [photo for state in all_states(scene) for photo_set in state.photo_sets for photo in photo_set.photos]


class ActiveSetView:
    """What the older one-head-per-scene code called ``settings``, read through ``self.state`` (a
    ``FaceSynthHeadState``): the active set's photos and active photo, the head's features and
    bindings. Shared by ``Workspace`` and ``scene.facesynth`` (properties.py), so both see alike."""

    @property
    def photo_set(self):
        return set_of(self.state)

    @property
    def photos(self):
        photo_set = self.photo_set
        return photo_set.photos if photo_set is not None else ()

    @property
    def active_photo(self):
        photo_set = self.photo_set
        return photo_set.active_photo if photo_set is not None else 0

    @active_photo.setter
    def active_photo(self, value):
        ensure_set(self.state).active_photo = value

    @property
    def features(self):
        return self.state.features

    @property
    def active_feature(self):
        return self.state.active_feature

    @active_feature.setter
    def active_feature(self, value):
        self.state.active_feature = value

    @property
    def bindings(self):
        return self.state.bindings

    @property
    def fitted_object(self):
        return self.state.fitted_object


class Workspace(ActiveSetView):
    """The active head's state as the operators use it (see the module docstring)."""

    def __init__(self, state):
        self.state = state
        self.head = owner(state)

    @property
    def all_photos(self):
        return [p for s in self.state.photo_sets for p in s.photos]


def workspace(context):
    return Workspace(head_state(context))


# -- names and collections -----------------------------------------------------------------------

def prefix(state, photo_set=None):
    """"FaceSynth <head> <set>" (pending: "FaceSynth <set>"): the start of every generated name."""
    head = owner(state)
    parts = ["FaceSynth"] + ([head.name] if head is not None else []) + ([photo_set.name] if photo_set else [])
    return " ".join(parts)


def _link_child(parent, coll):
    if coll.name not in parent.children:
        parent.children.link(coll)


def _unlink_elsewhere(scene, coll, keep):
    for parent in [scene.collection] + list(bpy.data.collections):
        if parent != keep and coll.name in parent.children:
            parent.children.unlink(coll)


def head_collection(scene, state):
    """"FaceSynth <head>" under the scene's collection (pending: the scene collection itself)."""
    if owner(state) is None:
        return scene.collection
    coll = state.collection
    if coll is None:
        coll = bpy.data.collections.new(prefix(state))
        state.collection = coll
    if coll.name not in scene.collection.children and not any(coll.name in c.children for c in bpy.data.collections):
        scene.collection.children.link(coll)
    return coll


def set_collection(scene, state, photo_set):
    """The collection of a set's planes and cameras, made when missing."""
    coll = photo_set.collection
    if coll is None:
        coll = bpy.data.collections.new(prefix(state, photo_set))
        photo_set.collection = coll
    parent = head_collection(scene, state)
    if not any(coll.name in c.children for c in [scene.collection] + list(bpy.data.collections)):
        _link_child(parent, coll)
    return coll


def features_collection(scene, state):
    coll = state.features_collection
    if coll is None:
        coll = bpy.data.collections.new(prefix(state) + " Features")
        state.features_collection = coll
    parent = head_collection(scene, state)
    if not any(coll.name in c.children for c in [scene.collection] + list(bpy.data.collections)):
        _link_child(parent, coll)
    return coll


def show_active_set(state):
    """Hide every set's collection but the active one's (planes and cameras of other sessions)."""
    active = set_of(state)
    for photo_set in state.photo_sets:
        if photo_set.collection is not None:
            hidden = photo_set != active
            if photo_set.collection.hide_viewport != hidden:
                photo_set.collection.hide_viewport = hidden


# -- sets ------------------------------------------------------------------------------------------

def add_set(state, name, kind="EXPRESSION"):
    photo_set = state.photo_sets.add()
    photo_set.name = name
    photo_set.kind = kind
    return photo_set


def ensure_set(state):
    """The active set, a "neutral" one made when the state has none."""
    if not len(state.photo_sets):
        add_set(state, NEUTRAL, "NEUTRAL")
        state.active_set = 0
    return set_of(state)


def remove_set(state, index):
    """Remove set ``index`` with its planes, cameras, collection and plane materials."""
    photo_set = state.photo_sets[index]
    for photo in photo_set.photos:
        for obj in (photo.plane, photo.camera):
            if obj is not None:
                data = obj.data
                bpy.data.objects.remove(obj)
                if data is not None and data.users == 0:
                    for material in getattr(data, "materials", ()):
                        if material is not None and material.users <= 1:
                            bpy.data.materials.remove(material)
                    if isinstance(data, bpy.types.Mesh):
                        bpy.data.meshes.remove(data)
                    elif isinstance(data, bpy.types.Camera):
                        bpy.data.cameras.remove(data)
    if photo_set.collection is not None and not len(photo_set.collection.all_objects):
        bpy.data.collections.remove(photo_set.collection)
    state.photo_sets.remove(index)
    state.active_set = max(0, min(state.active_set, len(state.photo_sets) - 1))
    show_active_set(state)


def rename_generated(scene, state):
    """Name every generated datablock of a state after its head and sets (after adoption or
    migration), and file each set's collection under the head's."""
    head_coll = head_collection(scene, state)
    if owner(state) is not None:
        head_coll.name = prefix(state)
    for photo_set in state.photo_sets:
        start = prefix(state, photo_set)
        coll = set_collection(scene, state, photo_set)
        coll.name = start
        _unlink_elsewhere(scene, coll, head_coll)
        _link_child(head_coll, coll)
        for photo in photo_set.photos:
            if photo.plane is not None:
                photo.plane.name = f"{start} Photo {photo.name}"
                photo.plane.data.name = f"{start} Plane {photo.name}"
                for material in photo.plane.data.materials:
                    if material is not None:
                        material.name = f"{start} Photo {photo.name}"
                _move_object(photo.plane, coll)
            if photo.camera is not None:
                photo.camera.name = photo.camera.data.name = f"{start} Camera {photo.name}"
                _move_object(photo.camera, coll)
        if photo_set.texture is not None:
            photo_set.texture.name = f"{start} Texture"
        if photo_set.material is not None:
            photo_set.material.name = start
        if photo_set.view_group is not None:
            photo_set.view_group.name = f"{start} View Blend"
    if state.features_collection is not None and owner(state) is not None:
        state.features_collection.name = prefix(state) + " Features"
        _unlink_elsewhere(scene, state.features_collection, head_coll)
        _link_child(head_coll, state.features_collection)
    show_active_set(state)


def _move_object(obj, coll):
    for other in list(obj.users_collection):
        if other != coll:
            other.objects.unlink(obj)
    if obj.name not in coll.objects:
        coll.objects.link(obj)


# -- copying state (adoption, migration) -----------------------------------------------------------

def copy_group(src, dst):
    """Copy every RNA property of PropertyGroup ``src`` into ``dst`` (same type), collections and
    nested groups included; pointers to datablocks are copied as pointers."""
    for prop in src.bl_rna.properties:
        key = prop.identifier
        if key == "rna_type":
            continue
        if prop.type == "COLLECTION":
            target = getattr(dst, key)
            target.clear()
            for item in getattr(src, key):
                copy_group(item, target.add())
        elif prop.type == "POINTER":
            value = getattr(src, key)
            if isinstance(value, bpy.types.PropertyGroup):
                copy_group(value, getattr(dst, key))
            elif not prop.is_readonly:
                setattr(dst, key, value)
        elif not prop.is_readonly:
            setattr(dst, key, getattr(src, key))


def copy_raw(raw, dst):
    """Fill PropertyGroup ``dst`` from a raw ID-property dict (``IDPropertyGroup.to_dict()``):
    keys the RNA does not define are skipped, enums stored as numbers become identifiers."""
    props = dst.bl_rna.properties
    for key, value in raw.items():
        prop = props.get(key)
        if prop is None or key == "rna_type":
            continue
        if prop.type == "COLLECTION":
            target = getattr(dst, key)
            for item in value or ():
                copy_raw(item, target.add())
        elif prop.type == "POINTER" and isinstance(value, dict):
            copy_raw(value, getattr(dst, key))
        elif prop.type == "ENUM" and isinstance(value, int):
            items = [item.identifier for item in prop.enum_items]
            if 0 <= value < len(items):
                setattr(dst, key, items[value])
        elif not prop.is_readonly:
            try:
                setattr(dst, key, value)
            except (TypeError, ValueError):
                pass


def _has_content(state):
    return any(len(s.photos) for s in state.photo_sets) or len(state.features) or len(state.bindings)


def has_state(obj):
    """True when the object holds FaceSynth state (photo sets, features or bindings)."""
    return obj is not None and obj.type == "MESH" and _has_content(obj.facesynth)


def state_for_head(scene, obj):
    """The state a head works on: its own, or the scene's pending state it will adopt when it
    becomes the active head (``bind_head``) and has no photos of its own."""
    pending = scene.facesynth.pending
    if not any(len(s.photos) for s in obj.facesynth.photo_sets) and _has_content(pending):
        return pending
    return obj.facesynth


def bind_head(scene, obj):
    """Make ``obj`` the active head; it adopts the scene's pending state when it has no photos of
    its own (properties.py). Returns the head's state."""
    settings = scene.facesynth
    if settings.head != obj:
        settings.head = obj  # its update adopts (``adopt_pending``)
    return adopt_pending(scene, obj)


def adopt_pending(scene, obj):
    """Move the scene's pending photo sets, features and bindings to head ``obj`` when it has no
    photos of its own; its generated data is renamed after it. Returns the head's state."""
    settings = scene.facesynth
    state = obj.facesynth
    pending = settings.pending
    if _has_content(pending) and not any(len(s.photos) for s in state.photo_sets):
        features_kept = len(state.features) > 0
        bindings_kept = len(state.bindings) > 0
        state.photo_sets.clear()
        for photo_set in pending.photo_sets:
            copy_group(photo_set, state.photo_sets.add())
        state.active_set = pending.active_set
        if not features_kept:
            for feature in pending.features:
                copy_group(feature, state.features.add())
            state.active_feature = pending.active_feature
        else:
            for feature in pending.features:
                if state.features.get(feature.name) is None:
                    copy_group(feature, state.features.add())
        if not bindings_kept:
            for binding in pending.bindings:
                copy_group(binding, state.bindings.add())
        pending.photo_sets.clear()
        pending.features.clear()
        pending.bindings.clear()
        pending.active_set = 0
        rename_generated(scene, state)
    return state
