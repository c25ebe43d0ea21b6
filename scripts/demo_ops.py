"""Running FaceSynth from the demo as a batch script does: its operators, its log line, the
stage's "not available yet" and the demo's own collections (shared by scripts/demo*.py)."""
import sys


class Unavailable(RuntimeError):
    """A stage cannot run yet (a part of FaceSynth it needs is missing)."""


def log(message):
    print(f"[demo] {message}", file=sys.stderr, flush=True)


def has_operator(name):
    import bpy
    return hasattr(bpy.types, f"FACESYNTH_OT_{name}")


def move_to(collection_name, objects):
    """Keep the demo's own objects (the truth, the new view) apart from the workflow's in the
    .blend: move them from the scene's collection into a child collection."""
    import bpy

    scene = bpy.context.scene
    coll = bpy.data.collections.get(collection_name) or bpy.data.collections.new(collection_name)
    if coll.name not in scene.collection.children:
        scene.collection.children.link(coll)
    for obj in objects:
        if obj.name not in coll.objects:
            coll.objects.link(obj)
        if obj.name in scene.collection.objects:
            scene.collection.objects.unlink(obj)


def operator(name, /, **kwargs):
    """Run ``bpy.ops.facesynth.<name>`` as a batch script does; fail with its reports."""
    import bpy

    if not has_operator(name):
        raise Unavailable(f"facesynth.{name} does not exist")
    result = getattr(bpy.ops.facesynth, name)("EXEC_DEFAULT", **kwargs)
    if result != {"FINISHED"}:
        raise RuntimeError(f"facesynth.{name} returned {sorted(result)} (its report is printed above)")


