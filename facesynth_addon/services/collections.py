"""The collections FaceSynth keeps its objects in (photos, cameras, feature empties)."""
import bpy


def ensure_collection(scene, name):
    """The collection ``name``, made if missing and linked under the scene's own collection."""
    coll = bpy.data.collections.get(name)
    if coll is None:
        coll = bpy.data.collections.new(name)
    if coll.name not in scene.collection.children:
        scene.collection.children.link(coll)
    return coll
