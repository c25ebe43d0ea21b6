"""Score stored cameras with the held-back check's scorer (``bench.leave_one_out_real.measure``),
without running its detect, fit and align: for comparing alignment settings on the same fit.

    .venv-core/bin/python scripts/score_cameras.py --work W --cameras C.json --photos DIR/photos \\
        --points DIR/detected.json [--no-refine] [--refine-smoothness 0.5 | auto]

``W/fit/fitted.obj`` is the fitted head (``python -m core fit --points P --out W/fit``), ``C.json``
the cameras to score (``python -m core align ... --out A`` then ``A/cameras.json``), ``--points``
the points file whose hull is each photo's face region (as the check's). Prints, per column of
the check's table, the median and lowest dB over the left-out views, then every view.
``--refine-smoothness`` sets the smoothness of the "+ refine" columns: a number, or ``auto`` (the
check's own: chosen per left-out view from the other photos,
``core.refine_smoothness.choose_smoothness``; the choices are printed).
"""
import argparse
import pathlib
import sys

import numpy as np

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--work", required=True, help="folder with fit/fitted.obj")
    parser.add_argument("--cameras", required=True, help="cameras.json to score")
    parser.add_argument("--photos", required=True, help="the photos' folder")
    parser.add_argument("--points", required=True, help="points.json: the face regions (its hulls)")
    parser.add_argument("--no-refine", action="store_true", help="leave out the '+ refine' columns")
    parser.add_argument("--refine-smoothness", default="auto",
                        help="a number, or 'auto' (the check's: core.refine_smoothness.choose_smoothness on the "
                             "other photos of each left-out view)")
    args = parser.parse_args()

    import bench.leave_one_out_real as check

    points, cameras = pathlib.Path(args.points), pathlib.Path(args.cameras)
    # the stored cameras in place of the check's own detect, fit and align
    check.prepare = lambda *_a, **_k: (points, cameras, {"fit": "stored", "align": str(cameras), "pipeline_s": 0.0})
    smoothness = "auto" if args.refine_smoothness in (None, "auto") else float(args.refine_smoothness)
    rows, _, notes = check.measure(pathlib.Path(args.work), pathlib.Path(args.photos), points,
                                   refine=not args.no_refine, diagnostics=False, smoothness=smoothness,
                                   keep_pictures=False)
    for label in [k for k in rows[0] if isinstance(rows[0][k], float)]:
        values = [row[label] for row in rows]
        print(f"{label:26s} median {np.median(values):.2f} lowest {min(values):.2f}   "
              + " ".join(f"{v:.2f}" for v in values))
    print("views: " + " ".join(row["photo"] for row in rows))
    if notes.get("smoothness"):
        print("smoothness per view: " + " ".join(f"{c:g}" for c in notes["smoothness"]))


if __name__ == "__main__":
    main()
