"""``python -m core deform``: warp a mesh so that its landmark vertices land on target positions.

The deformation step of Pighin et al. 1998 (section 3.2, the seed's "Interpolation") on its
own: the displacements of the features named in both ``--landmarks`` and ``--targets`` are
interpolated over every vertex with radial basis functions (``core.rbf``). ``--targets`` is
``{"name": [x, y, z]}`` or a ``cameras.json`` (its ``points3d``). The output keeps the input's
vertex count, order, faces and UVs, so it can become a shape key of the input.
"""
import sys
import warnings

NAME = "deform"
HELP = "warp a mesh onto target feature positions with radial basis functions (writes one OBJ)"


def add_arguments(parser):
    from ..rbf import DEFAULT_KERNEL, KERNELS

    parser.add_argument("--mesh", required=True, help="the OBJ mesh to deform")
    parser.add_argument("--landmarks", required=True, help="landmarks.json: feature name -> vertex index")
    parser.add_argument("--targets", required=True,
                        help='target positions: {"name": [x, y, z]} or a cameras.json (its points3d)')
    parser.add_argument("--out", required=True, help="the deformed OBJ to write")
    parser.add_argument("--kernel", default=DEFAULT_KERNEL, choices=sorted(KERNELS),
                        help=f"radial basis function (default {DEFAULT_KERNEL}, the seed's exp(-r/s))")
    parser.add_argument("--scale", type=float, default=None,
                        help="kernel scale s in mesh units, for the exponential, gaussian and multiquadric "
                             "kernels (default: relative to the features' extent, see core.rbf.default_scale)")


def run(args):
    from ..errors import InputError
    from ..formats import FormatWarning, read_landmarks, read_targets
    from ..obj import obj_text, read_obj
    from ..outputs import StagedOutputs
    from ..rbf import SCALED_KERNELS, deform_landmarks

    if args.scale is not None and args.kernel in SCALED_KERNELS and not (args.scale > 0 and args.scale < float("inf")):
        # an argument mistake: say so before reading anything, without blaming a file
        raise InputError(f"--scale: the RBF scale must be a positive number, got {args.scale:g}")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", FormatWarning)
        mesh = read_obj(args.mesh)
        landmarks = read_landmarks(args.landmarks, n_vertices=mesh.n_vertices)
        targets = read_targets(args.targets)
    # Warnings are printed only once the run has succeeded: a failure is one line on stderr.
    notes = [f"warning: {warning.message}" for warning in caught]

    used = [name for name in landmarks if name in targets]
    if len(used) < 4:
        raise InputError(f"{len(used)} of its {len(targets)} features have a landmark in {args.landmarks}; "
                         "the deformation needs at least 4 (not coplanar)", source=args.targets)
    unplaced = [name for name in targets if name not in landmarks]
    if unplaced:
        notes.append(f"warning: {args.targets}: {len(unplaced)} feature(s) without a landmark ignored: "
                     f"{', '.join(map(repr, unplaced[:5]))}{' ...' if len(unplaced) > 5 else ''}")
    if args.scale is not None and args.kernel not in SCALED_KERNELS:
        notes.append(f"warning: --scale does not change the scale-free {args.kernel} kernel")

    vertices, used = deform_landmarks(mesh.vertices, landmarks, targets, args.kernel, args.scale,
                                      source=args.landmarks)
    header = (f"deformed by FaceSynth (python -m core deform) from {args.mesh}\n"
              f"{len(used)} features, kernel {args.kernel}" + (f", scale {args.scale:g}" if args.scale else ""))
    try:
        with StagedOutputs() as out:
            out.write_text(args.out, obj_text(mesh, vertices, header=header))
    except OSError as error:
        raise InputError(f"cannot write the output ({error.strerror or error})", source=args.out) from None
    for note in notes:
        print(note, file=sys.stderr)
    print(f"deform: {mesh.n_vertices} vertices moved by {len(used)} features -> {args.out}", file=sys.stderr)
    return 0
