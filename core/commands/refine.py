"""``python -m core refine``: move a fitted mesh along its normals to agree with its photos.

``core.refine`` (photo-consistency of reprojected patches, coarse to fine, smoothed): reads the
fitted mesh and the photos of ``cameras.json`` (only those: a photo left out of it is not
used), and writes ``DIR/refined.obj``, the input's vertex order, faces and UVs with refined
positions (FORMATS.md, "Bake outputs": a new view renders ``refined.obj`` when it is there;
``python -m core bake --mesh DIR/refined.obj`` bakes its texture). ``--landmarks`` keeps the
features' vertices where the fit put them; without it, a mesh that is FaceSynth's default head
(fitted by ``python -m core fit`` without ``--mesh``) keeps the default head's feature vertices,
as Refine to Photos keeps the bound ones in Blender. ``--background R,G,B`` (sRGB 0-255) marks the
photos' pixels of that colour as background, which adds the silhouette term. ``--masks DIR``
leaves the regions of a photo its mask paints black out of the comparison (``bake --masks``'
files: ``DIR/<photo stem>.png``). ``--smoothness auto`` chooses the smoothness from the photos
(``core.refine_smoothness``: of 0.5, 1, 2 and 4, the one under which the refinement best
predicts each photo from the others: four refinements and bakes per photo held out, at most 8
held out, so about 4 x min(K, 8) times as long for K photos) and prints the choice.
"""
import pathlib
import sys
import time
import warnings

NAME = "refine"
HELP = "refine a fitted mesh to agree with the photos in cameras.json (refined.obj)"


def add_arguments(parser):
    parser.add_argument("--cameras", required=True, help="cameras.json (photos relative to it)")
    parser.add_argument("--mesh", required=True, help="the fitted OBJ mesh")
    parser.add_argument("--out", required=True, help="output folder (refined.obj)")
    add_hold_arguments(parser)
    parser.add_argument("--search", type=float, default=None,
                        help="largest offset along the normal, mesh units (default 1.5%% of the mesh's diagonal)")
    parser.add_argument("--smoothness", default="0.5",
                        help="weight of the smoothness term (default 0.5), or 'auto': the one of 0.5, 1, 2, 4 "
                             "that best predicts each photo from the others (4 refinements per photo, at most 8 "
                             "photos held out)")
    parser.add_argument("--levels", type=int, default=3, help="coarse-to-fine passes (default 3)")
    parser.add_argument("--masks", default=None, metavar="DIR",
                        help="per-photo masks, as bake's: DIR/<photo stem>.png, white = use, black = leave out "
                             "(hair, glasses, a hand: not compared there); photos without one are used whole")
    parser.add_argument("--background", default=None, metavar="R,G,B",
                        help="the photos' known background colour (sRGB 0-255): adds the silhouette term")
    parser.add_argument("--background-tolerance", type=float, default=None,
                        help="largest sRGB 0-255 difference still counted as background (0 to less than 255, "
                             "default 10)")


def _background(text):
    from ..errors import InputError

    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 3 or not all(0 <= x <= 255 for x in values):
        raise InputError(f"--background: expected R,G,B with values 0 to 255, got {text!r}")
    return values


def smoothness_option(text):
    """``--smoothness``: a positive number, or "auto"."""
    from ..errors import InputError

    if str(text).strip().lower() == "auto":
        return "auto"
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0 < value < float("inf"):
        raise InputError(f"--smoothness must be a positive number or auto, got {text!r}")
    return value


def prediction_uvs(mesh, triangles):
    """The per-triangle UVs and triangle selection ``--smoothness auto``'s bakes use: the mesh's
    own UVs and, on a mesh with materials, the faces of its main material in tile 1001 (the
    default head's skin, the ICT head's M_Face), as ``bake --material <that one>`` bakes them,
    without the parts that reuse the tile (the prediction leaves other tiles out itself,
    ``core.refine_smoothness``); a mesh without UVs gets ``bake``'s cylindrical map about its
    default up axis, z."""
    from ..texture import cylindrical_tri_uvs, main_material

    if not mesh.has_full_uvs:
        return cylindrical_tri_uvs(mesh.vertices, triangles, "z"), None
    tri_uvs = mesh.triangle_uvs()
    if mesh.face_materials is None:
        return tri_uvs, None
    tri_materials = mesh.face_materials[mesh.triangle_faces()]
    best = main_material(tri_materials, tri_uvs, 1001)
    return tri_uvs, (None if best is None else tri_materials == best)


def held(args, mesh):
    """(fixed, parts) of ``--landmarks`` and ``--parts`` (``add_hold_arguments``): the features'
    vertices that keep their fitted position, and the rigid parts; for the default head by
    default its own (as in Blender: there is no landmarks file to give for it but the package's)."""
    from ..formats import read_landmarks
    from ..head_parts import parts_if_default_head, parts_option

    default_parts = parts_if_default_head(mesh.vertices)  # None: not the default head
    parts = default_parts if args.parts is None else parts_option(args.parts, mesh.vertices)
    fixed = None
    if args.landmarks is not None:
        fixed = sorted(read_landmarks(args.landmarks, n_vertices=mesh.n_vertices).values())
    elif default_parts is not None:
        from ..generic_head import GENERIC_HEAD_LANDMARKS

        fixed = sorted(read_landmarks(GENERIC_HEAD_LANDMARKS, n_vertices=mesh.n_vertices).values())
    return fixed, parts


def add_hold_arguments(parser):
    """``--landmarks`` and ``--parts``, as ``refine`` and ``align --refine-rounds`` take them."""
    parser.add_argument("--landmarks", default=None,
                        help="landmarks.json: the features' vertices, which keep their fitted position "
                             "(default: the default head's, when the mesh is the default head; else none)")
    parser.add_argument("--parts", default=None,
                        help="parts.json: the mesh's rigid parts (eyeballs), moved rigidly, never bent (default: "
                             "the default head's, when the mesh is the default head, "
                             "core/data/generic_head_parts.json); 'none': no rigid parts (a file named none: ./none)")


def read_photos(cameras_path):
    """The cameras of ``cameras_path`` and their photos (linear light), sizes checked first."""
    from ..errors import InputError
    from ..formats import read_cameras
    from ..imageio import photo_size, read_photo

    cams_file = read_cameras(cameras_path)
    paths = []
    for i, cam in enumerate(cams_file.cameras):
        path = cams_file.base_dir / cam.image
        if not path.is_file():
            raise InputError(f"photos[{i}].image: photo file {str(path)!r} not found", source=str(cameras_path))
        w, h = photo_size(path)
        if (w, h) != (cam.width, cam.height):
            raise InputError(f"photos[{i}]: the photo {cam.image} is {w} x {h} pixels but cameras.json "
                             f"says {cam.width} x {cam.height}", source=str(cameras_path))
        paths.append(path)
    return cams_file.cameras, [read_photo(p) for p in paths]


def run(args):
    import numpy as np

    from ..colour import linear_to_srgb
    from ..errors import InputError
    from ..formats import FormatWarning
    from ..obj import obj_text, read_obj
    from ..outputs import StagedOutputs
    from ..refine import refine_surface

    start = time.perf_counter()
    if args.search is not None and not 0 < args.search < float("inf"):
        raise InputError(f"--search must be a positive number, got {args.search:g}")
    smoothness = smoothness_option(args.smoothness)
    if not 1 <= args.levels <= 6:
        raise InputError(f"--levels must be between 1 and 6, got {args.levels}")
    if args.background_tolerance is not None and args.background is None:
        raise InputError("--background-tolerance needs --background R,G,B (the colour it is a tolerance of)")
    tolerance = 10.0 if args.background_tolerance is None else args.background_tolerance
    if not 0 <= tolerance < 255:
        # sRGB differences are 0 to 255: a negative tolerance marks no pixel as background and
        # one of 255 or more every pixel, and the silhouette term then does nothing
        raise InputError(f"--background-tolerance must be from 0 to less than 255 (sRGB levels), "
                         f"got {tolerance:g}")
    background = _background(args.background) if args.background is not None else None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", FormatWarning)
        mesh = read_obj(args.mesh)
        triangles = mesh.triangles()
        if len(triangles) == 0:
            raise InputError("the mesh has no faces with three or more corners", source=str(args.mesh))
        fixed, parts = held(args, mesh)
        cameras, images = read_photos(args.cameras)
        if len(cameras) < 2:   # (before any work: the photo term compares photos)
            raise InputError(f"{len(cameras)} photo; refining compares what two photos or more see of each vertex",
                             source=str(args.cameras))
        usable = None
        if args.masks is not None:
            from .bake import read_masks  # the same files, names and checks as bake's --masks

            usable = read_masks(args.masks, cameras, args.cameras)
    # Printed as fit prints them, once the run has succeeded (a failure is one line).
    notes = [f"warning: {w.message}" for w in caught if issubclass(w.category, UserWarning)]
    for warning in caught:
        if not issubclass(warning.category, UserWarning):  # numpy's: as Python shows it
            warnings.showwarning(warning.message, warning.category, warning.filename, warning.lineno)
    from ..camera import any_in_view
    from .bake import MASKS_LEAVE_NOTHING, NOTHING_SEEN as unseen

    if not any_in_view(mesh.vertices, cameras):
        raise InputError(unseen.format(""), source=str(args.mesh))
    masks = None
    if background is not None:
        colour = np.asarray(background, dtype=np.float32)
        masks = [np.abs(linear_to_srgb(img) * np.float32(255) - colour).max(axis=2) > tolerance
                 for img in images]
    options = dict(fixed=fixed, parts=parts, masks=masks, search=args.search, levels=args.levels, usable=usable)
    chosen = None
    if smoothness == "auto":
        from ..refine_smoothness import choose_smoothness

        tri_uvs, face_mask = prediction_uvs(mesh, triangles)
        smoothness, scores = choose_smoothness(mesh.vertices, triangles, tri_uvs, cameras, images,
                                               face_mask=face_mask, **options)
        chosen = (f"smoothness {smoothness:g} chosen (" + ", ".join(f"{c:g}: {v:.2f} dB" for c, v in scores.items())
                  + ")" if scores else f"smoothness {smoothness:g} (auto needs 3 photos or more)")
    result = refine_surface(mesh.vertices, triangles, cameras, images, smoothness=smoothness, **options)
    if max(p["data_vertices"] for p in result.passes) == 0:
        # No pass scored a vertex: refined.obj would be the input unchanged.
        if usable is not None and any(m is not None for m in usable):
            raise InputError(MASKS_LEAVE_NOTHING.format(what="vertex that two photos see"), source=str(args.masks))
        raise InputError(unseen.format(" well enough to score any vertex"), source=str(args.mesh))
    out = pathlib.Path(args.out)
    header = (f"refined to agree with {len(cameras)} photos by FaceSynth (python -m core refine) from {args.mesh}")
    try:
        with StagedOutputs() as staged:
            staged.write_text(out / "refined.obj", obj_text(mesh, result.vertices, header=header))
    except OSError as error:
        raise InputError(f"cannot write the output ({error.strerror or error})", source=str(args.out)) from None
    for note in notes:
        print(note, file=sys.stderr)
    moved = np.abs(result.offsets)
    print(f"refine: {len(cameras)} photos, {int((result.confidence > 0).sum())} of {mesh.n_vertices} vertices "
          f"scored; {chosen + '; ' if chosen else ''}offsets median {np.median(moved):.3g}, "
          f"largest {moved.max():.3g} -> {out / 'refined.obj'} ({time.perf_counter() - start:.1f} s)", file=sys.stderr)
    return 0
