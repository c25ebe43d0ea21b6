"""Rendered photos with known cameras for the detector's per-feature study (issue 13).

    .venv-blender/bin/python scripts/detect_renders.py --zip dist/facesynth-X.zip --out DIR \
        [--subject demo --seed 7 | --subject ict] [--yaws -60,-40,...] [--elevations -12,4,20]

Photographs one subject from every (yaw, elevation) of a grid, with the demo's camera ring,
lights and Cycles settings (scripts/demo.py), and writes ``DIR/photos/*.png``,
``DIR/truth_cameras.json`` (true cameras and feature positions, FORMATS.md conventions) and
``DIR/points.json`` (the true projections of the features a ray reaches, no noise).

Subjects:

- ``demo``: the demo's subject (the default head varied within anthropometric ranges by
  ``--seed``, procedural skin and eyes, scripts/demo_subject.py); its features are the default
  head's bindings, so every default feature has a truth.
- ``ict``: the ICT-FaceKit neutral head (``$FACESYNTH_SHARED_DATA/ict_facekit``, face, head and
  neck) with the same procedural skin and eyes placed from its 68 landmark vertices; only the
  default features with an ``ibug68`` equivalent have a truth here (ICT's
  ``idx_to_landmark_verts``): an independent head, not made from the default one.

The study that reads these is ``bench/detect_offsets.py``.
"""
import argparse
import json
import os
import pathlib
import shutil
import sys
import tempfile

SCRIPTS = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(SCRIPTS))

import numpy as np  # noqa: E402

import demo  # noqa: E402
import demo_geometry as geo  # noqa: E402

ICT_HEAD_VERTICES = 11248      # ICT's face [0:9408] and head and neck [9409:11247]


def ict_subject(state):
    """Replace the demo's subject with the ICT neutral head (Blender axes, cm like the default
    head) wearing the demo's skin and eyes; the features are the default ones with an iBUG-68
    equivalent, bound to ICT's landmark vertices."""
    import bpy
    import demo_render
    import demo_subject

    shared = pathlib.Path(os.environ.get("FACESYNTH_SHARED_DATA", SCRIPTS.parents[1] / "shared" / "data"))
    core_obj = state.module("obj")
    mesh = core_obj.read_obj(shared / "ict_facekit" / "generic_neutral_mesh.obj")
    lm = json.loads((shared / "ict_facekit" / "vertex_indices.json").read_text())["idx_to_landmark_verts"]
    head = state.head
    vertices = core_obj.ict_to_blender(mesh.vertices) * (10.0 / head["unit_mm"])     # cm -> the head's units
    offsets, corners = np.asarray(mesh.face_offsets), np.asarray(mesh.face_vertices)
    keep = np.maximum.reduceat(corners, offsets[:-1]) < ICT_HEAD_VERTICES
    sizes = np.diff(offsets)[keep]
    new_corners = np.concatenate([corners[offsets[f]:offsets[f + 1]] for f in np.nonzero(keep)[0]])
    new_offsets = np.concatenate([[0], np.cumsum(sizes)])
    vertices = vertices[:ICT_HEAD_VERTICES]
    by_ibug = head["by_ibug"]
    landmarks = {name: int(lm[ib - 1]) for ib, name in by_ibug.items()}
    head["landmarks"] = landmarks
    anchors = demo._anchors(head, vertices)
    obj = demo_render.mesh_object("FaceSynth ICT subject", vertices, new_offsets, new_corners)
    for poly in obj.data.polygons:
        poly.use_smooth = True
    obj.data.materials.append(demo_subject.skin_material(anchors, head["unit_mm"]))
    eyes, eye_arrays = demo_subject.eyeballs(anchors, head["unit_mm"])
    head["obj"].hide_render = True
    surface = demo_render.occluders([(vertices, new_offsets, new_corners)] + eye_arrays)
    state.subject = {"obj": obj, "vertices": vertices, "occluders": surface, "eyes": eyes,
                     "eye_arrays": eye_arrays, "anchors": anchors}
    bpy.context.view_layer.update()
    return {"vertices": len(vertices), "features": len(landmarks)}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--zip", required=True)
    parser.add_argument("--out", required=True)
    parser.add_argument("--subject", choices=("demo", "ict"), default="demo")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--yaws", default="-60,-40,-20,0,20,40,60")
    parser.add_argument("--elevations", default="-12,4,20")
    parser.add_argument("--width", type=int, default=600)
    parser.add_argument("--height", type=int, default=800)
    parser.add_argument("--samples", type=int, default=8)
    parser.add_argument("--focal-mm", type=float, default=85.0)
    parser.add_argument("--noise-px", type=float, default=0.0, help="noise of points.json's clicks (the demo's: 1)")
    parser.add_argument("--demo-views", action="store_true",
                        help="the demo's five views (front, three-quarters, profiles) instead of the grid: with "
                             "--subject demo --seed 1998 --noise-px 1 the demo's photos and clicks, for "
                             "$FACESYNTH_BENCH_DEMO (bench/detect.py)")
    args = parser.parse_args(argv)
    views = [(f"y{int(y):+03d}_e{int(e):+03d}", float(y), float(e))
             for e in map(float, args.elevations.split(",")) for y in map(float, args.yaws.split(","))]
    if args.demo_views:
        views = list(geo.VIEWS[:5])
    out = pathlib.Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp(prefix="blender-user-", dir=out)
    demo_args = argparse.Namespace(zip=args.zip, out=str(out), photos=None, points=None, seed=args.seed,
                                   views=len(views), width=args.width, height=args.height, samples=args.samples,
                                   focal_mm=args.focal_mm, unknown_focal=False, noise_px=args.noise_px)
    state = demo.Demo(demo_args)
    geo.VIEWS = views            # the demo's ring, at this grid's angles
    try:
        info = {"install": demo.stage_install(state), "generic_head": demo.stage_generic_head(state)}
        info["subject"] = ict_subject(state) if args.subject == "ict" else demo.stage_subject(state)
        info["photographs"] = demo.stage_photographs(state)
        info["clicks"] = demo.stage_clicks(state)
    finally:
        shutil.rmtree(os.environ["BLENDER_USER_RESOURCES"], ignore_errors=True)
    info["subject_kind"] = args.subject
    info["seed"] = args.seed
    (out / "renders.json").write_text(json.dumps(info, indent=1, default=demo._json_default) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
