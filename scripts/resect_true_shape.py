"""An experiment, not part of the product: are the detected cameras' errors the fit's or the
detector's? (issue 15, docs/benchmarks.md, "A dry run of the held-back check").

    .venv-core/bin/python scripts/resect_true_shape.py DIR/detected.json DIR/truth_cameras.json

``DIR`` from ``scripts/detect_renders.py``. Each photo's camera is resected from its detected
points alone against the TRUE 3D positions of the same features (``truth_cameras.json``'s
``points3d``: the shape is exact, only the 2D points are the detector's): a robust least-squares
fit of the pose (soft L1 with scale 3 on each coordinate's residual times sqrt(confidence), so
3 / sqrt(c) px), with the focal length held at the true one or free, started at the true camera
(so the check with the true points, 0 degrees, shows that the conventions agree, not that the
solver finds the pose from afar). Printed per photo (in the points file's order): the rotation
error against the true camera, relative (``align_cameras_photometric.relative_rotation_errors``:
after the one world rotation that best maps the set onto the true one). If these are no better
than the fit's, an exact shape does not make the points give better cameras: the points limit them.
"""
import argparse
import json
import pathlib
import sys

import numpy as np

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "scripts"))


def resect(P, uv, weights, cam, known_focal):
    """(R, t, f) minimising the weighted soft-L1 reprojection error of P (n, 3) onto uv (n, 2)."""
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    pp = np.asarray(cam["principal_point"], float)

    def unpack(x):
        f = cam["focal_px"] * (1.0 if known_focal else np.exp(x[6]))
        return Rotation.from_rotvec(x[:3]).as_matrix(), x[3:6], f

    def residuals(x):
        R, t, f = unpack(x)
        xc = P @ R.T + t
        return ((f * xc[:, :2] / xc[:, 2:3] + pp - uv) * weights[:, None]).ravel()

    x0 = np.r_[Rotation.from_matrix(np.asarray(cam["R"])).as_rotvec(), cam["t"], [] if known_focal else [0.0]]
    return unpack(least_squares(residuals, x0, loss="soft_l1", f_scale=3.0).x)


def main(argv=None):
    from align_cameras_photometric import relative_rotation_errors

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("points")
    parser.add_argument("truth")
    args = parser.parse_args(argv)
    detected = json.loads(pathlib.Path(args.points).read_text())
    truth = json.loads(pathlib.Path(args.truth).read_text())
    by_name = {pathlib.Path(p["image"]).name: p for p in truth["photos"]}
    names = [pathlib.Path(p["image"]).name for p in detected["photos"]]
    for known_focal in (True, False):
        rotations = []
        for photo, name in zip(detected["photos"], names):
            common = [n for n in photo["points"] if n in truth["points3d"]]
            P = np.array([truth["points3d"][n] for n in common])
            uv = np.array([photo["points"][n] for n in common])
            confidence = photo.get("confidence", {})
            weights = np.sqrt([confidence.get(n, 1.0) for n in common])
            rotations.append(resect(P, uv, weights, by_name[name], known_focal)[0])
        errors = relative_rotation_errors(rotations, names, truth)
        print(f"focal {'true' if known_focal else 'free'}: " + " ".join(f"{n} {e:.1f}" for n, e in zip(names, errors))
              + f"; median {np.median(errors):.1f} degrees")
    return 0


if __name__ == "__main__":
    sys.exit(main())
