"""``python -m core detect``: feature points found on a folder of photos -> points.json.

MediaPipe's face mesh (``core.detect``; it lives in its own environment: ``make .venv-detect``,
then ``.venv-detect/bin/python -m core detect ...``; without it this command exits 2 saying
so). Every photo of ``--photos`` (files ending .jpg, .png, .tif ...) is read as displayed
(EXIF orientation), the largest face's landmarks are named through the feature set's
``mediapipe468`` equivalents, those whose surface faces the camera are kept and written with
``sources`` "detected" and ``confidence`` the face detection's score (FORMATS.md). A known camera
(``--focal-mm`` with ``--sensor-width-mm``, or EXIF) is recorded. Photos with no face are
named on stderr; exit 0 when two or more photos have points (enough for a fit), else 2.
``--append points.json`` merges into an existing file by ``core.merge``'s rule: detected points
replace earlier detections, never clicked points.
"""
import os
import pathlib
import sys
import warnings

NAME = "detect"
# --append names a file that is not there yet: said, so that a misspelt name shows (a batch
# loop that appends photo by photo starts its file this way).
NEW_FILE = " (a new file: there was none to append to)"
HELP = "find the feature points on a folder of photos with a face-landmark detector (MediaPipe) -> points.json"


def add_arguments(parser):
    parser.add_argument("--photos", required=True, metavar="DIR", help="the folder of photos")
    parser.add_argument("--out", metavar="points.json", help="the points.json to write (default: the --append file)")
    parser.add_argument("--features", metavar="features.json",
                        help="the feature set naming the points (default: FaceSynth's default set)")
    parser.add_argument("--focal-mm", type=float, help="the lens's focal length in mm, for every photo "
                                                        "(with --sensor-width-mm)")
    parser.add_argument("--sensor-width-mm", type=float,
                        help="the sensor's width in mm along the photos' x axis as displayed (FORMATS.md; a portrait "
                             "photo's is the short side): with --focal-mm, or with each photo's EXIF focal length")
    parser.add_argument("--append", metavar="points.json",
                        help="an existing points.json to merge into (detected points never replace clicked ones)")


def _relative(path, folder):
    try:
        rel = os.path.relpath(os.path.abspath(path), os.path.abspath(folder))
    except ValueError:  # another drive on Windows
        rel = os.path.abspath(path)
    return pathlib.PurePath(rel).as_posix()


def _check_camera(args):
    from ..errors import InputError

    for key, value in (("--focal-mm", args.focal_mm), ("--sensor-width-mm", args.sensor_width_mm)):
        if value is not None and not 0 < value < float("inf"):
            raise InputError(f"{key} must be a positive number of millimetres, got {value:g}")
    if args.focal_mm is not None and args.sensor_width_mm is None:
        raise InputError("--focal-mm needs --sensor-width-mm (the sensor's width, to turn mm into pixels)")


def run(args):
    from ..errors import InputError

    out_path = args.out or args.append
    if out_path is None:
        raise InputError("give --out points.json (or --append points.json to merge into it)", source="detect")
    _check_camera(args)
    from .. import detect
    from ..formats import FormatWarning, load_json, parse_points, read_features
    from ..generic_head import default_features
    from ..merge import merge_entry

    available, message = detect.detector_status()
    if not available:
        raise InputError(message, source="detect")
    photos = detect.list_photos(args.photos)
    out_dir = pathlib.Path(out_path).parent
    notes = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", FormatWarning)
        features = read_features(args.features) if args.features else default_features()
        if not any(f.get("mediapipe468") is not None for f in features):
            raise InputError("no feature has a mediapipe468 equivalent: the detector cannot name any",
                             source=args.features)
        existing = raw_existing = None
        if args.append and pathlib.Path(args.append).exists():
            raw_existing = load_json(args.append)
            existing = parse_points(raw_existing, source=args.append, base_dir=pathlib.Path(args.append).parent)
        elif args.append and args.append != out_path:
            raise InputError("file not found (--append needs an existing points.json)", source=args.append)
    notes += [f"warning: {warning.message}" for warning in caught]

    progress = None
    if sys.stderr.isatty():
        progress = lambda fraction, text: print(f"detect: {fraction * 100:3.0f}% {text}", file=sys.stderr)
    result = detect.detect_folder(photos, features, image_path=lambda p: _relative(p, out_dir),
                                  focal_mm=args.focal_mm, sensor_width_mm=args.sensor_width_mm, progress=progress)
    no_face = [f"{path}: no face found" for path in result.no_face]

    summary = []
    if existing is not None:
        data = raw_existing
        base = pathlib.Path(args.append).parent
        by_path = {}
        for raw, photo in zip(data["photos"], existing.photos):
            by_path[os.path.normpath(os.path.abspath(base / photo.image))] = raw
            if base.resolve() != out_dir.resolve():
                raw["image"] = _relative(base / photo.image, out_dir)
        for entry in result.entries:
            target = by_path.get(os.path.normpath(os.path.abspath(out_dir / entry["image"])))
            if target is None:
                data["photos"].append(entry)
                continue
            if (target["width"], target["height"]) != (entry["width"], entry["height"]):
                raise InputError(f"{target['image']!r} is {target['width']} x {target['height']} there, but the photo "
                                 f"is {entry['width']} x {entry['height']}", source=args.append)
            merged = merge_entry(target, entry["points"], "detected", entry["confidence"])
            if not any(k in target for k in ("focal_px", "focal_mm")):   # a camera already given stays
                target.update({k: entry[k] for k in ("focal_px", "focal_mm", "sensor_width_mm") if k in entry})
            if merged["kept"]:
                summary.append(f"{target['image']}: {len(merged['kept'])} clicked points kept")
    else:
        data = {"photos": result.entries}
    with_points = sum(1 for entry in data["photos"] if entry.get("points"))
    if with_points < 2:
        missing = ", ".join(p.name for p in result.no_face[:5]) + (", ..." if len(result.no_face) > 5 else "")
        raise InputError(f"faces found on {len(result.entries)} of {len(photos)} photos"
                         f"{f' (none on {missing})' if missing else ''}: a fit needs points on two or more "
                         "(nothing written)", source=args.photos)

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
    for note in no_face + notes + summary:
        print(note, file=sys.stderr)
    counts = ", ".join(f"{pathlib.PurePath(e['image']).name} {len(e['points'])}" for e in result.entries)
    print(f"detect: features on {len(result.entries)} of {len(photos)} photos ({counts}) -> {out_path}"
          f"{NEW_FILE if args.append and existing is None else ''}", file=sys.stderr)
    return 0
