"""``python -m core propose``: the fit's features projected into the photos that lack them.

For a photo the detector could not read (a full profile), click a handful of features by hand,
fit, then ``propose``: every fitted 3D feature (``DIR/cameras.json``) that photo lacks and can
see (``core.propose``: inside the image, its surface on the fitted mesh ``DIR/fitted.obj``
facing the camera, not hidden behind it) is added with ``sources`` "projected", to be moved or
accepted in the placement tool. Proposals never replace clicked or detected points, and the
fit leaves them out until they are accepted (FORMATS.md).
"""
import pathlib
import sys
import warnings

NAME = "propose"
HELP = "propose the fitted features a photo lacks, projected by its fitted camera (sources \"projected\")"


def add_arguments(parser):
    parser.add_argument("--points", required=True, help="the points.json the fit was made from")
    parser.add_argument("--fit", required=True, metavar="DIR", help="the fit's output folder (cameras.json, fitted.obj)")
    parser.add_argument("--landmarks", help="landmarks.json of the fitted mesh (default: the default head's)")
    parser.add_argument("--out", help="the points.json to write (default: --points, updated in place)")


def run(args):
    from ..errors import InputError
    from ..formats import FormatWarning, load_json, parse_points, read_cameras, read_landmarks
    from ..generic_head import landmarks_or_default
    from ..obj import read_obj
    from ..propose import propose_into

    out_path = args.out or args.points
    fit = pathlib.Path(args.fit)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", FormatWarning)
        data = load_json(args.points)
        parse_points(data, source=args.points)
        cameras = read_cameras(fit / "cameras.json")
        mesh = read_obj(fit / "fitted.obj")
        landmarks = read_landmarks(landmarks_or_default(args.landmarks, mesh.vertices, fit / "fitted.obj"),
                                   n_vertices=mesh.n_vertices)
    notes = [f"warning: {w.message}" for w in caught]
    base = pathlib.Path(args.points).parent
    counts = propose_into(data, base, cameras, landmarks, mesh.vertices, mesh.triangles())
    if not counts:  # nothing to propose into: most likely another set of photos' fit
        raise InputError(f"none of the photos of {args.points} has a camera here: give the folder of the fit "
                         "made from them", source=str(fit / "cameras.json"))
    if not sum(counts.values()) and pathlib.Path(out_path).resolve() == pathlib.Path(args.points).resolve():
        for note in notes:
            print(note, file=sys.stderr)
        print(f"propose: 0 projected points (every photo has every feature its camera sees): "
              f"{args.points} left as it was", file=sys.stderr)
        return 0
    out_dir = pathlib.Path(out_path).parent
    if out_dir.resolve() != base.resolve():
        import os

        for entry in data["photos"]:
            entry["image"] = pathlib.PurePath(os.path.relpath(os.path.abspath(base / entry["image"]),
                                                              os.path.abspath(out_dir))).as_posix()
    parse_points(data, source=out_path, base_dir=out_dir)
    from ..outputs import StagedOutputs

    try:
        with StagedOutputs() as out:
            out.write_json(out_path, data)
    except OSError as error:
        raise InputError(f"cannot write the output ({error.strerror or error})", source=out_path) from None
    for note in notes:
        print(note, file=sys.stderr)
    summary = ", ".join(f"{pathlib.PurePath(k).name} {v}" for k, v in counts.items())
    print(f"propose: {sum(counts.values())} projected points ({summary or 'no photo with a fitted camera'}) "
          f"-> {out_path}", file=sys.stderr)
    return 0
