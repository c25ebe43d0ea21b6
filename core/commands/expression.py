"""``python -m core expression``: capture one expression against a person's fitted neutral head.

``core.expression.capture_expression`` (Pighin et al. 1998, section 5): the session is fitted
starting from the neutral fit (or triangulated through its cameras with ``--same-cameras``), the
head's rigid motion between the sessions is factored out on the features that did not move (chosen
from the data, or ``--rigid``), and the neutral mesh is deformed onto the session's features.
Writes ``DIR/expression.obj`` (the neutral mesh's vertex count, order, faces and UVs, in the
neutral's frame), ``DIR/cameras.json`` (this session's cameras and features in the neutral's
frame: ``python -m core bake`` on it and the OBJ gives the expression's texture in the same UV
layout) and ``DIR/report.json``; exit 3 (outputs still written) when the fit did not converge.
"""
import json
import os
import pathlib
import sys
import warnings

NAME = "expression"
HELP = ("capture an expression from a new photo session against the fitted neutral head "
        "(expression.obj, cameras.json, report.json)")


def add_arguments(parser):
    from ..rbf import DEFAULT_KERNEL, KERNELS

    parser.add_argument("--neutral", required=True, help="the neutral fit's cameras.json (python -m core fit --out)")
    parser.add_argument("--mesh", required=True, help="the neutral fit's fitted.obj")
    parser.add_argument("--landmarks", default=None,
                        help="landmarks.json: feature name -> vertex index (default: the default head's own, "
                             "when --mesh is a fit of it)")
    parser.add_argument("--points", required=True, help="points.json of the expression's photos")
    parser.add_argument("--name", default=None, help="the expression's name (default: the points file's name)")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--same-cameras", action="store_true",
                        help="a fixed rig: reuse the neutral's cameras (same photos, same order) and estimate only "
                             "the head's motion")
    parser.add_argument("--rigid", default=None, metavar="F1,F2,...",
                        help="the features that do not move with this expression (default: chosen from the data)")
    parser.add_argument("--no-refine", action="store_true",
                        help="new cameras: skip the fit's joint Levenberg-Marquardt refinement (as fit --no-refine)")
    parser.add_argument("--max-passes", type=int, default=100,
                        help="new cameras: most passes of the five-step alternation per stage (default 100)")
    parser.add_argument("--kernel", default=DEFAULT_KERNEL, choices=sorted(KERNELS),
                        help=f"RBF kernel of the deformation (default {DEFAULT_KERNEL}, as the fit's)")
    parser.add_argument("--scale", type=float, default=None, help="RBF kernel scale in mesh units")


def _same_topology(mesh, neutral_mesh, mesh_path, neutral_path):
    """Refuse a mesh whose vertex count, faces or UV layout differ from the neutral's fitted.obj."""
    import numpy as np

    from ..errors import InputError

    if mesh.n_vertices != neutral_mesh.n_vertices:
        raise InputError(f"{mesh.n_vertices} vertices, but the neutral's mesh {neutral_path} has "
                         f"{neutral_mesh.n_vertices}: an expression keeps the neutral's mesh", source=mesh_path)
    if not (np.array_equal(mesh.face_offsets, neutral_mesh.face_offsets)
            and np.array_equal(mesh.face_vertices, neutral_mesh.face_vertices)):
        raise InputError(f"its faces differ from those of the neutral's mesh {neutral_path}: an expression keeps "
                         "the neutral's mesh", source=mesh_path)
    same_uvs = (mesh.uvs is None) == (neutral_mesh.uvs is None) and (
        mesh.uvs is None or (mesh.uvs.shape == neutral_mesh.uvs.shape and np.allclose(mesh.uvs, neutral_mesh.uvs)
                             and np.array_equal(mesh.face_uvs, neutral_mesh.face_uvs)))
    if not same_uvs:
        raise InputError(f"its UV layout differs from that of the neutral's mesh {neutral_path}: the expression's "
                         "texture would not match the neutral's", source=mesh_path)


def _neutral_single_view(path):
    """The features the neutral fit saw in one photo only, from its report.json where there is
    one (optional: a hand-made neutral has none)."""
    try:
        features = json.loads(path.read_text(encoding="utf-8")).get("features", {})
        return sorted(n for n, entry in features.items() if isinstance(entry, dict) and entry.get("single_view"))
    except (OSError, ValueError, AttributeError):
        return []


def run(args):
    from ..errors import InputError
    from ..expression import capture_expression
    from ..formats import CamerasFile, FormatWarning, cameras_to_json, read_cameras, read_landmarks, read_points
    from ..obj import obj_text, read_obj
    from ..outputs import StagedOutputs
    from ..rbf import SCALED_KERNELS
    from .fit import _Progress

    if args.scale is not None and args.kernel in SCALED_KERNELS and not (args.scale > 0 and args.scale < float("inf")):
        raise InputError(f"--scale: the RBF scale must be a positive number, got {args.scale:g}")
    if args.max_passes < 1:
        raise InputError(f"--max-passes must be at least 1, got {args.max_passes}")
    name = args.name if args.name is not None else pathlib.Path(args.points).stem
    if not name.strip() or any(ch in name for ch in "\r\n\t"):
        raise InputError(f"--name: expected a name for the expression, got {name!r}")
    rigid = None
    if args.rigid is not None:
        rigid = [n.strip() for n in args.rigid.split(",") if n.strip()]
        if not rigid:
            raise InputError("--rigid: expected feature names separated by commas")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        neutral = read_cameras(args.neutral)
        mesh = read_obj(args.mesh)
        beside = pathlib.Path(args.neutral).parent / "fitted.obj"
        if beside.is_file() and not os.path.samefile(beside, args.mesh):
            _same_topology(mesh, read_obj(beside), args.mesh, str(beside))
        if len(mesh.face_offsets) < 2:
            raise InputError("the mesh has no faces", source=args.mesh)
        from ..generic_head import landmarks_or_default

        landmarks_source = landmarks_or_default(args.landmarks, mesh.vertices, args.mesh)
        landmarks = read_landmarks(landmarks_source, n_vertices=mesh.n_vertices)
        points = read_points(args.points)
        single = _neutral_single_view(pathlib.Path(args.neutral).parent / "report.json")
        from ..head_parts import parts_if_default_head

        result = capture_expression(
            points, neutral.cameras, neutral.points3d, mesh.vertices, mesh.triangles(), landmarks, name=name,
            rigid_parts=parts_if_default_head(mesh.vertices),
            same_cameras=args.same_cameras, rigid_features=rigid, kernel=args.kernel, scale=args.scale,
            progress=_Progress() if sys.stderr.isatty() else None, source=args.points, mesh_source=args.mesh,
            neutral_source=args.neutral, landmarks_source=landmarks_source, neutral_single_view=single,
            **({} if args.same_cameras else {"refine": not args.no_refine, "max_passes": args.max_passes}))
    notes = [f"warning: {w.message}" for w in caught if issubclass(w.category, (FormatWarning, UserWarning))]

    out_dir = pathlib.Path(args.out)
    cameras = []
    for cam, photo in zip(result.cameras, points.photos):
        image = pathlib.Path(points.base_dir) / photo.image
        cam.image = os.path.relpath(image.resolve(), out_dir.resolve())
        cameras.append(cam)
    rms = [entry["rms_px"] for entry in result.report["photos"]]
    cameras_json = cameras_to_json(CamerasFile(cameras, rms, result.points3d, out_dir))
    header = (f"expression {name!r} captured by FaceSynth (python -m core expression) from {args.mesh} and "
              f"{args.points}\n{len(result.points3d)} features, {len(points.photos)} photos, "
              f"{len(result.rigid_features)} taken as rigid")
    try:
        with StagedOutputs() as out:
            out.write_text(out_dir / "expression.obj", obj_text(mesh, result.vertices, header=header))
            out.write_text(out_dir / "cameras.json", json.dumps(cameras_json, indent=2, allow_nan=False) + "\n")
            out.write_json(out_dir / "report.json", result.report)
    except OSError as error:
        raise InputError(f"cannot write the outputs ({error.strerror or error})", source=str(out_dir)) from None
    for note in notes:
        print(note, file=sys.stderr)
    # Only a fixed rig measures the head's turn: with new cameras, the session's frame is the one
    # its own fit chose, and the turn is relative to that (report.json keeps it all the same).
    turned = f"head turned {result.head_motion['angle_deg']:.2f} deg in the rig, " if args.same_cameras else ""
    print(f"expression {name}: {len(points.photos)} photos, {len(result.points3d)} features, "
          f"{len(result.rigid_features)} rigid, {turned}"
          f"{'converged' if result.converged else 'NOT converged'} -> {out_dir}", file=sys.stderr)
    return 0 if result.converged else 3
