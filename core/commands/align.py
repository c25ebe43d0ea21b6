"""``python -m core align``: move the fitted cameras until the head, textured from the other
photos, agrees with each photo (``core.camera_align``).

Reads ``cameras.json`` (a fit's) and the fitted mesh, and writes ``DIR/cameras.json``: the same
photos, sizes and features (``points3d``), each camera's ``R``, ``t`` and (unless
``--keep-focal``) ``focal_px`` aligned, its photo path relative to DIR, ``rms_px`` null (the
aligned cameras were not fitted to the points). Run it after ``fit`` (detected points give
cameras a few degrees off) and before ``refine`` and ``bake``, which take ``--cameras
DIR/cameras.json``. Only the photos of ``cameras.json`` are read: a photo left out of it is
not used. The focal lengths are aligned too, within the fit's range, unless ``--keep-focal``:
give it when the lens was known (the fit held it; cameras.json does not say so).
``--refine-rounds N`` then alternates N times: the head refined to the photos (as ``refine``
does, with its ``--landmarks`` and ``--parts``; in memory, not written) and one more round of
the cameras against it. The cameras written are still for ``--mesh``.
"""
import pathlib
import sys
import time

NAME = "align"
HELP = "align the fitted cameras to the photos photometrically (a new cameras.json)"


def add_arguments(parser):
    from ..camera_align import REFINE_ROUNDS, ROUNDS

    parser.add_argument("--cameras", required=True, help="cameras.json of a fit (photos relative to it)")
    parser.add_argument("--mesh", required=True, help="the fitted OBJ mesh (with UVs)")
    parser.add_argument("--out", required=True, help="output folder (cameras.json)")
    parser.add_argument("--rounds", type=int, default=ROUNDS, help=f"passes over all the cameras (default {ROUNDS})")
    parser.add_argument("--keep-focal", action="store_true", help="keep the focal lengths (align the poses only)")
    parser.add_argument("--size", type=int, default=1024,
                        help="side of the textures the cameras are aligned against (default 1024)")
    parser.add_argument("--masks", default=None, metavar="DIR",
                        help="per-photo masks, as bake's: DIR/<photo stem>.png, white = use, black = leave out")
    parser.add_argument("--refine-rounds", type=int, default=REFINE_ROUNDS,
                        help="after --rounds, this many times: the head refined to the photos (as refine does) "
                             f"and one more round against it (default {REFINE_ROUNDS}; 0: none, faster)")
    from .refine import add_hold_arguments

    add_hold_arguments(parser)  # the refinement's, for --refine-rounds


def run(args):
    import os

    from ..camera import any_in_view, rotation_angle_deg
    from ..camera_align import align_cameras
    from ..errors import InputError
    from ..formats import CamerasFile, cameras_to_json, read_cameras
    from ..obj import read_obj
    from ..outputs import StagedOutputs, json_text
    from .bake import NOTHING_SEEN
    from .refine import read_photos

    start = time.perf_counter()
    if not 1 <= args.rounds <= 10:
        raise InputError(f"--rounds must be between 1 and 10, got {args.rounds}")
    if not 0 <= args.refine_rounds <= 10:
        raise InputError(f"--refine-rounds must be between 0 and 10, got {args.refine_rounds}")
    if not 64 <= args.size <= 8192:
        raise InputError(f"--size must be between 64 and 8192 texels, got {args.size}")
    mesh = read_obj(args.mesh)
    triangles = mesh.triangles()
    if len(triangles) == 0:
        raise InputError("the mesh has no faces with three or more corners", source=str(args.mesh))
    if not mesh.has_full_uvs:
        raise InputError("the mesh has no UVs (the texture it is aligned against needs them)", source=str(args.mesh))
    from .refine import held

    fixed, parts = held(args, mesh)
    cams_file = read_cameras(args.cameras)
    if len(cams_file.cameras) < 2:
        raise InputError(f"{len(cams_file.cameras)} photo; aligning a camera needs a texture from at least one "
                         f"other photo", source=str(args.cameras))
    cameras, images = read_photos(args.cameras)
    if not any_in_view(mesh.vertices, cameras):
        raise InputError(NOTHING_SEEN.format(""), source=str(args.mesh))
    masks = None
    if args.masks is not None:
        from .bake import read_masks

        masks = read_masks(args.masks, cameras, args.cameras)
    out_dir = pathlib.Path(args.out)
    if (out_dir / "cameras.json").resolve() == pathlib.Path(args.cameras).resolve():
        raise InputError("--out would overwrite the cameras.json it aligns (and its rms_px): give another folder",
                         source=str(args.cameras))

    def progress(fraction, text):
        print(f"\ralign: {100 * fraction:3.0f}% {text:40s}", end="", file=sys.stderr)

    tty = sys.stderr.isatty()
    results = align_cameras(mesh.vertices, triangles, mesh.triangle_uvs(), cameras, images, rounds=args.rounds,
                            focal=not args.keep_focal, size=args.size, masks=masks, progress=progress if tty else None,
                            refine_rounds=args.refine_rounds, fixed=fixed, parts=parts)
    aligned = [r.camera for r in results]
    kept = [pathlib.Path(c.image).name for c, r in zip(cameras, results) if not r.moved]
    for cam, before in zip(aligned, cameras):
        photo = (cams_file.base_dir / before.image).resolve()
        cam.image = os.path.relpath(photo, out_dir.resolve())
    data = cameras_to_json(CamerasFile(aligned, [None] * len(aligned), cams_file.points3d, out_dir))
    try:
        with StagedOutputs() as out:
            out.write_text(out_dir / "cameras.json", json_text(data))
    except OSError as error:
        raise InputError(f"cannot write the outputs ({error.strerror or error})", source=str(out_dir)) from None
    moved = [rotation_angle_deg(a.R, b.R) for a, b in zip(cameras, aligned)]
    focal = "" if args.keep_focal else ", focal lengths " + ", ".join(   # named, in cameras.json's order
        f"{os.path.basename(a.image)} {b.focal_px / a.focal_px - 1:+.1%}" for a, b in zip(cameras, aligned))
    kept_text = (f"; kept as fitted (nothing to compare: none of their pixels seen by another photo, or masked out): {', '.join(kept)}" if kept else "")
    refined = f" + {args.refine_rounds} on the refined head" if args.refine_rounds else ""
    print(f"{chr(13) if tty else ''}align: {len(aligned)} cameras, {args.rounds} rounds{refined}, turned "
          f"{min(moved):.2f}-{max(moved):.2f} degrees{focal}{kept_text} ({time.perf_counter() - start:.1f} s) -> "
          f"{out_dir / 'cameras.json'}", file=sys.stderr)
    return 0
