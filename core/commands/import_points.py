"""``python -m core import-points``: a detector's or annotation tool's landmarks -> points.json.

Reads one face's landmarks from an iBUG 300-W ``.pts`` file, a dlib XML landmark file or
MediaPipe Face Mesh JSON (``core.landmark_import``), converts them to FaceSynth's pixel
convention (FORMATS.md "Image coordinates": ``.pts`` minus 0.5, dlib plus 0.5, MediaPipe
``x * width``, ``y * height``), names them through a feature set's ``ibug68`` /
``mediapipe468`` equivalents (default: the default set, ``python -m core features``) and
writes one photo's entry of a points.json. Jaw-line points and features without an
equivalent are left out. The points are written with ``sources`` "detected" (``--source
clicked`` for a human's annotations, which then count as clicked). ``--append`` adds the photo
to an existing points.json, or updates its entry (matched by the image's path) by
``core.merge``'s rule: an imported point replaces one of the same name only where its source
ranks as high (detected points never replace clicked ones); the entry's other features and keys
are kept.
"""
import os
import pathlib
import sys
import warnings

NAME = "import-points"
# --append names a file that is not there yet: said, so that a misspelt name shows (a batch
# loop that appends photo by photo starts its file this way).
NEW_FILE = " (a new file: there was none to append to)"
HELP = "import 68-point (.pts, dlib XML) or MediaPipe landmarks of one photo into a points.json"


def add_arguments(parser):
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--pts", metavar="F.pts", help="an iBUG 300-W .pts file (1-based: 0.5 is subtracted)")
    source.add_argument("--dlib-xml", metavar="F.xml",
                        help="a dlib landmark XML file (0-based pixel indices: 0.5 is added)")
    source.add_argument("--mediapipe", metavar="F.json",
                        help="MediaPipe Face Mesh landmarks: a JSON list of 468 or 478 normalised [x, y(, z)] "
                             "(pixels = x * width, y * height)")
    parser.add_argument("--image", metavar="NAME",
                        help="with --dlib-xml: which <image file=...> (its path as written, or its file name; "
                             "default: the only one, or the one named like --photo). Otherwise: the image path "
                             "to record when --photo is not given")
    parser.add_argument("--face", type=int, metavar="N",
                        help="with --dlib-xml: the 0-based box index within the image (default: the largest box)")
    parser.add_argument("--photo", metavar="IMAGE",
                        help="the photo the landmarks were found on: its displayed size (EXIF orientation applied) "
                             "and its path in points.json")
    parser.add_argument("--width", type=int, help="the photo's displayed width in pixels (instead of --photo)")
    parser.add_argument("--height", type=int, help="the photo's displayed height in pixels (instead of --photo)")
    parser.add_argument("--features", metavar="features.json",
                        help="the feature set naming the points (default: FaceSynth's default set)")
    parser.add_argument("--append", metavar="points.json",
                        help="an existing points.json to add this photo to (or whose entry for it to update)")
    parser.add_argument("--out", metavar="points.json",
                        help="the points.json to write (default: the --append file)")
    parser.add_argument("--source", choices=("detected", "clicked"), default="detected",
                        help="what the points count as (FORMATS.md sources; default detected: they never replace "
                             "clicked points; clicked: a human's annotations)")


def _relative(path, folder):
    """``path`` as points.json stores it: relative to the JSON file's folder, '/'-separated."""
    try:
        rel = os.path.relpath(os.path.abspath(path), os.path.abspath(folder))
    except ValueError:  # another drive on Windows
        rel = os.path.abspath(path)
    return pathlib.PurePath(rel).as_posix()


def _new_entry(image, width, height, points, source):
    """A points.json photo entry of imported points (their ``sources`` listed unless clicked)."""
    entry = {"image": image, "width": width, "height": height, "points": points}
    if source != "clicked":
        entry["sources"] = {name: source for name in points}
    return entry


def _size(args, parser_source):
    from ..errors import InputError

    if args.photo is not None:
        if args.width is not None or args.height is not None:
            raise InputError("give either --photo or --width and --height, not both", source=parser_source)
        from ..imageio import photo_size

        return photo_size(args.photo)
    if args.width is None or args.height is None:
        return None
    for key, value in (("--width", args.width), ("--height", args.height)):
        if value <= 0:
            raise InputError(f"{key} {value}: expected a positive number of pixels", source=parser_source)
    return args.width, args.height


def run(args):
    from ..errors import InputError
    from ..formats import FormatWarning, load_json, parse_points, read_features
    from ..generic_head import default_features
    from .. import landmark_import as li

    source = args.pts or args.dlib_xml or args.mediapipe
    out_path = args.out or args.append
    if out_path is None:
        raise InputError("give --out points.json (or --append points.json to update it in place)",
                         source="import-points")
    if args.dlib_xml is None and args.face is not None:
        raise InputError("--face is only for --dlib-xml (a .pts or MediaPipe file holds one face)", source=source)
    out_dir = pathlib.Path(out_path).parent

    notes = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", FormatWarning)
        features = read_features(args.features) if args.features else default_features()
        existing = None
        if args.append and pathlib.Path(args.append).exists():
            raw_existing = load_json(args.append)
            existing = parse_points(raw_existing, source=args.append, base_dir=pathlib.Path(args.append).parent)
        elif args.append and args.append != out_path:
            raise InputError("file not found (--append needs an existing points.json)", source=args.append)
    notes += [f"warning: {warning.message}" for warning in caught]

    size = _size(args, source)
    if args.pts or args.dlib_xml:
        scheme = "ibug68"
        if args.pts:
            points = li.read_pts(args.pts)
            what = "iBUG .pts"
            image_rel = _relative(args.photo, out_dir) if args.photo else args.image
        else:
            images = li.read_dlib_xml(args.dlib_xml)
            wanted = args.image
            if wanted is None and args.photo is not None and len(images) > 1:
                wanted = pathlib.Path(args.photo).name
            chosen, index, face = li.select_dlib_face(images, wanted, args.face, source=args.dlib_xml)
            points = face.points
            what = f"dlib face {index} of {len(chosen.faces)} ({chosen.file})"
            image_rel = _relative(args.photo or pathlib.Path(args.dlib_xml).parent / chosen.file, out_dir)
            if size is None and chosen.width and chosen.height:
                size = (int(chosen.width), int(chosen.height))
                notes.append(f"note: the photo's size {size[0]} x {size[1]} is taken from {args.dlib_xml}")
            elif size is not None and chosen.width and chosen.height and (chosen.width, chosen.height) != tuple(size):
                notes.append(f"warning: {args.dlib_xml}: {chosen.file!r} is {chosen.width} x {chosen.height} there, "
                             f"but the photo is {size[0]} x {size[1]}")
        if size is None:
            raise InputError("the photo's size is unknown: give --photo IMAGE or --width W --height H", source=source)
    else:
        scheme = "mediapipe468"
        if size is None:
            raise InputError("MediaPipe's normalised coordinates need the photo's size: give --photo IMAGE "
                             "or --width W --height H", source=source)
        points = li.read_mediapipe(args.mediapipe, *size)
        what = f"MediaPipe ({len(points)} points)"
        image_rel = _relative(args.photo, out_dir) if args.photo else args.image
    if image_rel is None:
        raise InputError("which photo are these points on? give --photo IMAGE (or --image NAME with --width "
                         "and --height)", source=source)

    named = li.map_to_features(points, features, scheme)
    if not named:
        raise InputError(f"no feature of the feature set has a {scheme} equivalent", source=args.features or source)
    width, height = int(size[0]), int(size[1])
    new_points = {name: [float(v) for v in xy] for name, xy in named.items()}

    if existing is not None:
        data = raw_existing
        base = pathlib.Path(args.append).parent
        target = os.path.normpath(os.path.abspath(out_dir / image_rel))
        entry = None
        for raw, photo in zip(data["photos"], existing.photos):
            if os.path.normpath(os.path.abspath(base / photo.image)) == target:
                entry = raw
            if base.resolve() != out_dir.resolve():
                raw["image"] = _relative(base / photo.image, out_dir)
        if entry is None:
            data["photos"].append(_new_entry(image_rel, width, height, new_points, args.source))
            action = "added to"
        else:
            if (entry["width"], entry["height"]) != (width, height):
                notes.append(f"warning: {args.append}: {entry['image']!r} was {entry['width']} x {entry['height']}; "
                             f"its old points are dropped")
                entry["points"] = {}
            entry["width"], entry["height"] = width, height
            from ..merge import merge_entry

            merged = merge_entry(entry, new_points, args.source)
            others = len(entry["points"]) - len(merged["added"]) - len(merged["replaced"]) - len(merged["kept"])
            action = f"updated in ({others} other features kept"
            if merged["kept"]:
                action += f"; {len(merged['kept'])} clicked points not replaced"
            action += ")"
    else:
        data = {"photos": [_new_entry(image_rel, width, height, new_points, args.source)]}
        action = "written to"

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", FormatWarning)
        parse_points(data, source=out_path, base_dir=out_dir)   # what we write must read back
    notes += [f"warning: {warning.message}" for warning in caught]

    from ..outputs import StagedOutputs

    try:
        with StagedOutputs() as out:
            out.write_json(out_path, data)
    except OSError as error:
        raise InputError(f"cannot write the output ({error.strerror or error})", source=out_path) from None
    for note in notes:
        print(note, file=sys.stderr)
    print(f"import-points: {len(new_points)} features from {what} on {image_rel} ({width} x {height}) "
          f"{action} {out_path}{NEW_FILE if args.append and existing is None else ''}", file=sys.stderr)
    return 0
