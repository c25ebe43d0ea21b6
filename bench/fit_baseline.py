"""The fit benchmark's baseline as a user would run it: one process, files in, cameras out.

    python -m bench.fit_baseline --points points.json --mesh generic.obj --landmarks landmarks.json --out cameras.json

Reads the clicked points (FORMATS.md points.json; principal point the image centre unless given),
the generic mesh's vertex positions (the OBJ's ``v`` lines, read with numpy, nothing of FaceSynth)
and the feature -> vertex bindings; keeps the features seen on two or more photos; a normalised
DLT pose per photo from the generic positions, then scipy's trust-region bundle adjustment
(``bench.fit.baseline_bundle_adjust``); writes each camera's R, t, focal length and the rms.
``bench/fit.py`` times this process against ``python -m core fit`` on the same files.
"""
import argparse
import json
import sys

import numpy as np


def read_obj_vertices(path):
    with open(path, encoding="utf-8") as handle:
        rows = [line.split()[1:4] for line in handle if line.startswith("v ")]
    return np.array(rows, dtype=np.float64)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for name in ("points", "mesh", "landmarks", "out"):
        parser.add_argument(f"--{name}", required=True)
    args = parser.parse_args(argv)
    from .fit import baseline_from_observations

    photos = json.load(open(args.points, encoding="utf-8"))["photos"]
    landmarks = json.load(open(args.landmarks, encoding="utf-8"))
    vertices = read_obj_vertices(args.mesh)
    seen = {}
    for photo in photos:
        for name in photo["points"]:
            seen[name] = seen.get(name, 0) + 1
    names = sorted(n for n, count in seen.items() if count >= 2 and n in landmarks)
    index = {n: i for i, n in enumerate(names)}
    cam, pt, xy = [], [], []
    for k, photo in enumerate(photos):
        centre = np.array(photo.get("principal_point", [photo["width"] / 2.0, photo["height"] / 2.0]), float)
        for name, uv in photo["points"].items():
            if name in index:
                cam.append(k)
                pt.append(index[name])
                xy.append(np.asarray(uv, float) - centre)
    cam, pt, xy = np.array(cam), np.array(pt), np.array(xy)
    G = vertices[[landmarks[n] for n in names]]
    R, t, f, P, sol = baseline_from_observations(cam, pt, xy, G)
    rms = float(np.sqrt(np.mean(np.sum(sol.fun.reshape(-1, 2) ** 2, axis=1))))
    cameras = [{"R": R[k].tolist(), "t": t[k].tolist(), "focal_px": float(f[k])} for k in range(len(R))]
    with open(args.out, "w", encoding="utf-8") as handle:
        json.dump({"cameras": cameras, "rms_px": rms, "points3d": dict(zip(names, P.tolist()))}, handle)
    return 0


if __name__ == "__main__":
    sys.exit(main())
