"""``python -m core eigenfaces train|recognize|show``: Eigenfaces on the command line.

* ``train --gallery DIR --out model.npz [--components K | --variance F]`` reads a gallery
  (FORMATS.md, "Eigenfaces galleries"; eye points from ``DIR/eyes.json`` if present), trains
  (``core.eigenfaces.train``) and writes the model. A summary goes to stderr.
* ``recognize --model model.npz IMAGE...`` prints one JSON object per image on stdout:
  ``image`` (as given), ``label`` (null when unknown), ``distance``, ``face_space_distance``,
  ``known``, and also ``nearest`` (the closest class, known or not) and ``top`` (the three
  closest classes with their distances). Every image is read before anything is printed.
* ``show --model model.npz --out DIR`` writes ``DIR/eigenfaces.png`` (the mean face and the
  first eigenfaces) and ``DIR/spectrum.png`` (the eigenvalue spectrum).

Bad input (an empty gallery, a person with no images, an unreadable image, a model file that
is not ours) exits 2 with one line on stderr.
"""
import argparse
import json
import sys
import warnings

NAME = "eigenfaces"
HELP = "Eigenfaces: train on a gallery, recognise images, show the eigenfaces"
MAX_SIDE = 1024  # --size's largest side


def _size(text):
    try:
        w, h = (int(v) for v in text.lower().split("x"))
        if w < 1 or h < 1:
            raise ValueError
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 92x112, got {text!r}") from None
    if max(w, h) > MAX_SIDE:  # every image is held as a float64 row of w x h: 8 MB each at 1024 x 1024
        raise argparse.ArgumentTypeError(f"at most {MAX_SIDE} pixels a side (Eigenfaces compare small images; "
                                         f"the default's longer side is 128), got {text!r}")
    return (w, h)


def _fraction(text):
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not 0.0 < value <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a fraction in (0, 1], got {text!r}")
    return value


def _positive(text):
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _percent(text):
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not 0.0 <= value <= 100.0:
        raise argparse.ArgumentTypeError(f"expected a percentile in [0, 100], got {text!r}")
    return value


def add_arguments(parser):
    sub = parser.add_subparsers(dest="action", metavar="ACTION", parser_class=type(parser))
    sub.required = True
    train = sub.add_parser("train", help="train a model on a gallery folder")
    train.add_argument("--gallery", required=True, help="folder with one subfolder of images per person")
    train.add_argument("--out", required=True, help="the model file to write (.npz)")
    k = train.add_mutually_exclusive_group()
    k.add_argument("--components", type=_positive, help="number of eigenfaces K (default: all there are)")
    k.add_argument("--variance", type=_fraction, help="choose K to hold this fraction of the variance")
    train.add_argument("--size", type=_size, help="image size WIDTHxHEIGHT (default: the first image's, "
                       "its longer side at most 128)")
    train.add_argument("--intensity", choices=("zscore", "none"), default="none",
                       help="per-image intensity normalisation of what recognition compares (default none: "
                            "plain PCA, the seed's)")
    train.add_argument("--gate-intensity", choices=("zscore", "none"), default="zscore",
                       help="per-image intensity normalisation of the face-space gate that rejects non-faces "
                            "(default zscore)")
    train.add_argument("--eyes", help="eye points of the gallery's images (default: GALLERY/eyes.json if present)")
    train.add_argument("--percentile", type=_percent, default=None,
                       help="percentile of the leave-one-out distances the unknown thresholds are set at "
                            "(default 97.5)")
    recognize = sub.add_parser("recognize", help="say who each image shows, as JSON lines")
    recognize.add_argument("--model", required=True)
    recognize.add_argument("--method", choices=("mean", "nearest"), default="mean",
                           help="nearest class mean (default) or nearest training image")
    recognize.add_argument("--metric", choices=("l2", "l1"), default="l2")
    recognize.add_argument("--eyes", help="eye points of the images, JSON keyed by the IMAGE as given")
    recognize.add_argument("images", nargs="+", metavar="IMAGE")
    show = sub.add_parser("show", help="write pictures of the mean face, the eigenfaces and the spectrum")
    show.add_argument("--model", required=True)
    show.add_argument("--out", required=True, help="folder for eigenfaces.png and spectrum.png")
    show.add_argument("--count", type=_positive, default=15, help="eigenfaces in the grid (default 15)")


def run(args):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            return {"train": _train, "recognize": _recognize, "show": _show}[args.action](args)
        finally:
            for warning in caught:
                print(f"warning: {warning.message}", file=sys.stderr)


def _train(args):
    from .. import eigenfaces as ef
    from ..gallery import train_gallery
    from ..outputs import StagedOutputs

    with StagedOutputs() as out:
        staged = out.path_for(args.out)  # an output that cannot be written is said before the work
        model, aligned = train_gallery(args.gallery, eyes_path=args.eyes, size=args.size, intensity=args.intensity,
                                       gate_intensity=args.gate_intensity, components=args.components,
                                       variance=args.variance, percentile=args.percentile)
        with open(staged, "wb") as handle:
            ef.save(model, handle)
    size, percentile = model.preprocessing.size, model.percentile
    print(f"trained on {model.n_train} images of {len(model.labels)} people at {size[0]}x{size[1]}"
          f"{f' ({aligned} aligned by eye points)' if aligned else ''}: K = {model.n_components} of "
          f"{model.eigenvalues.size} eigenfaces ({100 * model.variance_fraction():.1f} % of the variance); "
          f"thresholds at the {percentile:g}th percentile: face space {model.face_space_threshold:.4g}, "
          f"class distance {model.distance_thresholds['mean-l2']:.4g}; wrote {args.out}", file=sys.stderr)
    return 0


def _recognize(args):
    import numpy as np

    from .. import eigenfaces as ef
    from ..errors import InputError
    from ..gallery import read_eyes, read_image
    from ..outputs import plain_zeros

    model = ef.load(args.model)
    eyes = read_eyes(args.eyes) if args.eyes else {}
    vectors = np.empty((len(args.images), model.preprocessing.n_pixels))
    for i, name in enumerate(args.images):
        image = read_image(name)
        try:
            vectors[i] = ef.preprocess(image, model.preprocessing, eyes.get(name.replace("\\", "/")))
        except ValueError as error:
            raise InputError(f"cannot preprocess ({error})", source=name) from None
    for name, result in zip(args.images, ef.recognise(model, vectors, method=args.method, metric=args.metric)):
        if result.blank:
            warnings.warn(f"{name}: one grey level, no face to recognise: unknown")
        print(json.dumps(plain_zeros(result.as_json(name))))
    return 0


def _show(args):
    import pathlib

    import numpy as np
    from PIL import Image, ImageDraw, ImageFont

    from .. import eigenfaces as ef
    from ..outputs import StagedOutputs

    model = ef.load(args.model)
    grid = ef.eigenface_grid(model, count=args.count)
    size = (640, 400)
    plot = ef.spectrum_plot(model.eigenvalues, model.n_components, size=size)
    layout = ef.spectrum_layout(model.eigenvalues.size, size=size)
    picture = Image.fromarray(plot)
    draw = ImageDraw.Draw(picture)
    font = ImageFont.load_default()
    x0, y0, x1, y1 = layout["plot"]
    for decade, y in enumerate(layout["decade_y"][:-1]):
        draw.text((4, y - 6), "1" if decade == 0 else f"1e-{decade}", fill=(0, 0, 0), font=font)
    n = model.eigenvalues.size
    for i in sorted({1, max(1, n // 2), n}):
        draw.text((x0 + (i - 0.5) * layout["slot"] - 6, y1 + 4), str(i), fill=(0, 0, 0), font=font)
    draw.text((x0, 2), f"eigenvalues / largest (blue, log); cumulative variance (orange, 0-1); "
                       f"K = {model.n_components}", fill=(0, 0, 0), font=font)
    draw.text(((x0 + x1) // 2 - 40, size[1] - 16), "eigenface number", fill=(0, 0, 0), font=font)
    out_dir = pathlib.Path(args.out)
    with StagedOutputs() as out:
        Image.fromarray(np.round(grid * 255).astype(np.uint8)).save(
            out.path_for(out_dir / "eigenfaces.png"), format="PNG")
        picture.save(out.path_for(out_dir / "spectrum.png"), format="PNG")
    print(f"wrote {out_dir / 'eigenfaces.png'} (mean and {min(args.count, model.n_components)} eigenfaces) "
          f"and {out_dir / 'spectrum.png'}", file=sys.stderr)
    return 0
