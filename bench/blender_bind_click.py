"""Helper for bench/bind_click.py, run with the Blender Python (``.venv-blender/bin/python``):

    python bench/blender_bind_click.py REPEATS

Loads the add-on's modules from this checkout (under a package name of its own, whatever the
folder is called), imports FaceSynth's default generic head (``core/data/generic_head.obj``) and
times one Bind-tool click (``services.head_pick.ray_hit``, a ray through the nose) three ways,
interleaved: ``kept`` (the tree kept, the geometry read and compared), ``rebuilt`` (a tree built
every click as ``head_pick`` builds one: the cost the cache saves) and ``before`` (the code before the
cache: vertices and polygons as Python tuples, a tree every click). Also the click right after a
mesh edit (the tree rebuilt by the comparison). Prints one JSON line of seconds.
"""
import importlib.util
import json
import pathlib
import sys
import time

import bpy
import numpy as np

REPO = pathlib.Path(__file__).resolve().parents[1]


def addon_modules():
    spec = importlib.util.spec_from_file_location("facesynth_bench", REPO / "__init__.py",
                                                  submodule_search_locations=[str(REPO)])
    package = importlib.util.module_from_spec(spec)
    sys.modules["facesynth_bench"] = package
    spec.loader.exec_module(package)
    return (importlib.import_module("facesynth_bench.facesynth_addon.services.head_pick"),
            importlib.import_module("facesynth_bench.facesynth_addon.services.head"))


def main(repeats):
    head_pick, head_service = addon_modules()
    from mathutils import Vector
    from mathutils.bvhtree import BVHTree

    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.wm.obj_import(filepath=str(REPO / "core" / "data" / "generic_head.obj"), forward_axis="Y", up_axis="Z")
    head = bpy.context.selected_objects[0]
    box = np.array([list(v) for v in head.bound_box])
    centre, corner = box.mean(axis=0), box.min(axis=0)
    origin = (float(centre[0]), float(corner[1] - 50.0), float(centre[2]))  # in front, looking along +y
    direction = (0.0, 1.0, 0.0)

    def kept():
        return head_pick.ray_hit(head, origin, direction)

    def rebuilt():
        depsgraph = bpy.context.evaluated_depsgraph_get()
        vertices, (starts, totals, loops), shown = head_pick.shown_geometry(head, depsgraph)
        tree = head_pick._build(head, depsgraph, vertices, starts, totals, loops, shown)
        return tree.ray_cast(Vector(origin), Vector(direction))

    def before():
        polygons = [tuple(p.vertices) for p in head.data.polygons]
        tree = BVHTree.FromPolygons([tuple(v) for v in head_service.base_vertices(head)], polygons)
        return tree.ray_cast(Vector(origin), Vector(direction))

    assert kept() is not None, "the ray misses the head"
    times = {"kept": [], "rebuilt": [], "before": [], "after_edit": []}
    co = np.empty(len(head.data.vertices) * 3, dtype=np.float32)
    head.data.vertices.foreach_get("co", co)
    for k in range(repeats):
        for name, call in (("kept", kept), ("rebuilt", rebuilt), ("before", before)):
            start = time.perf_counter()
            call()
            times[name].append(time.perf_counter() - start)
        co[0] += 1e-3 * (1 if k % 2 else -1)  # an edit: the next click must rebuild
        head.data.vertices.foreach_set("co", co)
        head.data.update()
        start = time.perf_counter()
        kept()
        times["after_edit"].append(time.perf_counter() - start)
    print(json.dumps({"vertices": len(head.data.vertices), "polygons": len(head.data.polygons), **times}))


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 20)
