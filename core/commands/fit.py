"""``python -m core fit``: cameras, 3D feature points and the deformed mesh from clicked photos.

Pighin et al. 1998, section 3 (``core.fitting``): a pose per photo from the generic mesh, the
five-step alternation on the initial features, all features with the cameras fixed, an
optional joint refinement, then the RBF deformation of the whole mesh (``core.rbf``). Writes
``DIR/cameras.json``, ``DIR/fitted.obj`` (the input's vertex order, faces and UVs) and
``DIR/report.json`` (FORMATS.md); without ``--mesh`` and ``--landmarks``, the default head
(``core/data/generic_head.obj``, whose UVs ``fitted.obj`` keeps, so ``bake`` takes it as it is)
and its feature bindings. Points whose ``sources`` say "projected" or "mirrored" (proposals) are
left out of the fit. A photo file that is there must have the size points.json gives (read
from its header; a missing one is allowed unless ``--bake``). Exit 3 (outputs still written)
when the fit did not converge.
``--bake --size N`` also bakes ``DIR/texture.png`` and ``DIR/coverage.png`` from the photos
(``core.texture``, as ``python -m core bake`` does on the fitted mesh), and prints bake's lines
(coverage, UV overlaps, the cylindrical map's textured.obj).
"""
import os
import pathlib
import sys
import warnings

NAME = "fit"
HELP = "fit cameras and 3D features to points clicked on photos, deform the mesh (cameras.json, fitted.obj, report.json)"


def add_arguments(parser):
    parser.add_argument("--points", required=True, help="points.json: features clicked on 2 or more photos")
    parser.add_argument("--mesh", help="the generic head (OBJ; default: FaceSynth's default head, with its UVs)")
    parser.add_argument("--landmarks",
                        help="landmarks.json: feature name -> vertex index (default: the default head's, with --mesh "
                             "not given)")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--parts", default=None,
                        help="parts.json: the mesh's rigid parts, moved rigidly by the fit (default: the default "
                             "head's eyeballs when --mesh is the default head, core/data/generic_head_parts.json); "
                             "'none': no rigid parts (a file named none: ./none)")
    parser.add_argument("--no-refine", action="store_true",
                        help="skip the joint Levenberg-Marquardt refinement (the paper's two stages only)")
    parser.add_argument("--max-passes", type=int, default=100,
                        help="most passes of the five-step alternation per stage (default 100)")
    from ..rbf import DEFAULT_KERNEL, KERNELS

    parser.add_argument("--kernel", default=DEFAULT_KERNEL, choices=sorted(KERNELS),
                        help=f"RBF kernel of the deformation (default {DEFAULT_KERNEL}, the seed's exp(-r/s))")
    parser.add_argument("--scale", type=float, default=None, help="RBF kernel scale in mesh units")
    parser.add_argument("--bake", action="store_true",
                        help="also bake the texture map from the photos (texture.png, coverage.png; core.texture)")
    parser.add_argument("--size", type=int, default=2048, help="texture side in texels with --bake (default 2048)")


class _Progress:
    """Progress on stderr (a terminal only), at most one line per tenth."""

    def __init__(self):
        self.shown = -1

    def __call__(self, fraction, text):
        tenth = int(fraction * 10)
        if tenth > self.shown:
            self.shown = tenth
            print(f"fit: {fraction * 100:3.0f}% {text}", file=sys.stderr)
        return True


def run(args):
    from ..errors import InputError
    from ..fitting import REFINE_FOCAL_RANGE_MM, fit_and_deform, refine_focal_bounds
    from ..formats import CamerasFile, FormatWarning, cameras_to_json, fit_points, read_landmarks, read_points
    from ..obj import obj_text, read_obj
    from ..outputs import StagedOutputs, json_text

    if (args.mesh is None) != (args.landmarks is None):
        raise InputError("give both --mesh and --landmarks (a mesh's own feature bindings), or neither for the "
                         "default head", source=args.mesh or args.landmarks)
    if args.mesh is None:
        from ..generic_head import GENERIC_HEAD_LANDMARKS, GENERIC_HEAD_OBJ

        args.mesh, args.landmarks = str(GENERIC_HEAD_OBJ), str(GENERIC_HEAD_LANDMARKS)
    if args.max_passes < 1:
        raise InputError(f"--max-passes must be at least 1, got {args.max_passes}")
    from ..rbf import SCALED_KERNELS

    if args.scale is not None and args.kernel in SCALED_KERNELS and not (args.scale > 0 and args.scale < float("inf")):
        raise InputError(f"--scale: the RBF scale must be a positive number, got {args.scale:g}")
    if not 16 <= args.size <= 16384:  # as bake checks it, but before the fit
        raise InputError(f"--size must be between 16 and 16384 texels, got {args.size}")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        points = fit_points(read_points(args.points))   # proposals (projected, mirrored) left out
        if args.bake:  # the memory a bake of this size needs, also checked before the fit
            from ..texture import check_bake_memory

            check_bake_memory(args.size, len(points.photos), sum(p.width * p.height for p in points.photos))
        mesh = read_obj(args.mesh)
        landmarks = read_landmarks(args.landmarks, n_vertices=mesh.n_vertices)
        if len(mesh.face_offsets) < 2:
            raise InputError("the mesh has no faces", source=args.mesh)
        from ..head_parts import parts_option

        parts = parts_option(args.parts, mesh.vertices)
        from ..imageio import photo_size

        # Fail before the fit, not after it. A photo that is there must have points.json's
        # size (the principal point and focal length are fitted in its pixels, and bake checks
        # cameras.json's size); one that is not is allowed (FORMATS.md) unless --bake needs it.
        for i, photo in enumerate(points.photos):
            path = pathlib.Path(points.base_dir) / photo.image
            if not path.is_file():
                if args.bake:
                    raise InputError(f"photos[{i}].image: photo file {photo.image!r} not found (--bake needs it)",
                                     source=args.points)
            else:
                w, h = photo_size(path)  # the header only
                if (w, h) != (photo.width, photo.height):
                    raise InputError(f"photos[{i}]: the photo {photo.image} is {w} x {h} pixels but points.json "
                                     f"says {photo.width} x {photo.height}", source=args.points)
        result, deformed = fit_and_deform(points, mesh, landmarks, kernel=args.kernel, scale=args.scale,
                                          refine=not args.no_refine, max_passes=args.max_passes,
                                          progress=_Progress() if sys.stderr.isatty() else None,
                                          source=args.points, landmarks_source=args.landmarks, rigid_parts=parts)
    notes = [f"warning: {w.message}" for w in caught if issubclass(w.category, (FormatWarning, UserWarning))]

    out_dir = pathlib.Path(args.out)
    cameras = []
    for cam, photo in zip(result.cameras, points.photos):
        image = pathlib.Path(points.base_dir) / photo.image
        cam.image = os.path.relpath(image, out_dir.resolve()) if image.is_absolute() else \
            os.path.relpath(image.resolve(), out_dir.resolve())
        cameras.append(cam)
    rms = [entry["rms_px"] for entry in result.report["photos"]]
    cameras_json = cameras_to_json(CamerasFile(cameras, rms, result.points3d, out_dir))
    header = (f"fitted by FaceSynth (python -m core fit) from {args.mesh} and {args.points}\n"
              f"{len(result.points3d)} features, {len(points.photos)} photos")
    try:
        with StagedOutputs() as out:
            cameras_tmp = out.path_for(out_dir / "cameras.json")
            cameras_tmp.write_text(json_text(cameras_json))
            out.write_text(out_dir / "fitted.obj", obj_text(mesh, deformed, header=header))
            if args.bake:
                from .bake import bake_files

                # the staged cameras.json sits in out_dir, so its photo paths resolve as the final one's
                summary = bake_files(cameras_tmp, args.mesh, out_dir, size=args.size, staged=out, mesh=mesh,
                                     vertices=deformed)
                result.report["bake"] = summary
            out.write_json(out_dir / "report.json", result.report)
    except OSError as error:
        raise InputError(f"cannot write the outputs ({error.strerror or error})", source=str(out_dir)) from None
    for note in notes:
        print(note, file=sys.stderr)
    stale = stale_outputs(out_dir, baked=args.bake)
    if stale:
        print(f"warning: {out_dir}: {', '.join(stale)} {'is' if len(stale) == 1 else 'are'} from an earlier run, "
              f"not from this fit (a new view renders refined.obj when it is there): refine or bake again, or "
              f"remove {'it' if len(stale) == 1 else 'them'}", file=sys.stderr)
    if args.bake:
        from .bake import print_summary

        print_summary(result.report["bake"], args.mesh, out_dir, rebake=out_dir / "fitted.obj")
    lo_mm, hi_mm = REFINE_FOCAL_RANGE_MM
    bounds = refine_focal_bounds(points.photos)
    for photo, (lo, hi) in zip(result.report["photos"], bounds):
        if photo.get("focal_at_bound"):
            upper = abs(photo["focal_px"] - hi) < abs(photo["focal_px"] - lo)
            end = f"the {hi_mm:.0f} mm-equivalent upper" if upper else f"the {lo_mm:.0f} mm-equivalent lower"
            print(f"fit: {photo['image']}: the points do not measure this photo's focal length; it is held at "
                  f"{photo['focal_px']:.0f} px, {end} bound: give its lens in points.json (focal_px, or focal_mm "
                  f"with sensor_width_mm; detect --focal-mm F --sensor-width-mm W)", file=sys.stderr)
    stages = result.report["stages"]
    print(f"fit: {len(points.photos)} photos, {len(result.points3d)} features, rms {stages[-1]['rms_px']} px, "
          f"{'converged' if result.converged else 'NOT converged'} -> {out_dir}", file=sys.stderr)
    return 0 if result.converged else 3


#: Outputs of the commands that work on a fit (FORMATS.md "Bake outputs", refine, bake
#: --per-view), which a new fit into the same folder does not rewrite.
_DERIVED = ("refined.obj", "texture.png", "coverage.png", "textured.obj")
_DERIVED_PATTERNS = ("texture_*.png", "weight_*.png", "texture.*.png", "coverage.*.png")


def stale_outputs(out_dir, baked=False):
    """The files in ``out_dir`` made from an earlier fit (by refine or bake) that this fit did not
    rewrite, sorted by name; with ``baked`` (fit --bake) texture.png, coverage.png and
    textured.obj are this fit's own."""
    out_dir = pathlib.Path(out_dir)
    own = {"texture.png", "coverage.png", "textured.obj"} if baked else set()
    names = {name for name in _DERIVED if name not in own and (out_dir / name).is_file()}
    for pattern in _DERIVED_PATTERNS:
        names.update(p.name for p in out_dir.glob(pattern) if p.is_file())
    return sorted(names)
