"""CPU seconds per stage of the default bake, in one process on one thread (docs/benchmarks.md,
"Where the default bake's time goes").

    .venv-core/bin/python scripts/bake_stages.py SIZE [--scene DIR] [--runs N]

The scene is ``bench/bake_speed.py``'s (the ICT head, five 2000 x 1500 PNG photos), written to
``DIR`` (default: a folder under the system's temporary one) unless it is there already. The
stages are the bake's own progress reports; the photo loop runs on one worker
(``os.cpu_count`` reads 1, as ``core.texture._parallel`` sees it) and BLAS on one thread, so
that the figures add up to the process's CPU time and do not depend on the other users of the
machine's cores. To compare two versions, run this from each checkout alternately and keep the
smallest of each stage.
"""
import argparse
import json
import os
import pathlib
import re
import sys
import tempfile
import time

REPO = pathlib.Path(__file__).resolve().parents[1]


def scene(folder):
    """The bake_speed scene in ``folder`` (written once): (cameras.json, head.obj)."""
    from bench import bake_speed, texture as tb

    folder.mkdir(parents=True, exist_ok=True)
    if not (folder / "cameras.json").is_file():
        tb.scene_mesh(bake_speed.SHARED / "ict_facekit" / "generic_neutral_mesh.obj", folder / "head.obj")
        bake_speed.photos(folder, 5, 2000, 1500)
        (folder / "cameras.json").write_text(json.dumps(tb.cameras(2000, 1500, 3000.0), indent=1))
    return folder / "cameras.json", folder / "head.obj"


def stages(cameras_path, mesh_path, size):
    """[(stage, CPU seconds)] of one bake as ``python -m core bake --material M_Face`` does it."""
    marks, last = [], [time.process_time()]

    def mark(name):
        now = time.process_time()
        marks.append((name, now - last[0]))
        last[0] = now

    import numpy as np

    from core import texture
    from core.formats import read_cameras
    from core.imageio import encode_png, read_photo
    from core.obj import read_obj

    mark("imports")
    cams = read_cameras(cameras_path)
    mesh = read_obj(mesh_path)
    face = np.isin(mesh.face_materials[mesh.triangle_faces()], [mesh.material_names.index("M_Face")])
    mark("read mesh + cameras")
    images = [read_photo(cams.base_dir / c.image, keep_8bit=True) for c in cams.cameras]
    mark("read photos")
    stage = ["start"]

    def progress(fraction, text):
        name = re.sub(r"( of)?( photo)? \d+ of \d+$", "", text)  # "sampling photo 2 of 5" -> "sampling"
        if name != stage[0]:
            mark(stage[0])
            stage[0] = name
        return True

    result = texture.bake_texture(mesh.vertices, mesh.triangles(), mesh.triangle_uvs(), cams.cameras, images,
                                  size, face_mask=face, progress=progress)
    mark(stage[0])
    encode_png(result.texture, True)
    encode_png(result.coverage, False)
    mark("encode PNGs")
    return [(name, seconds) for name, seconds in marks if name not in ("start", "done")]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("size", type=int)
    parser.add_argument("--scene", type=pathlib.Path,
                        default=pathlib.Path(tempfile.gettempdir()) / "facesynth-bake-stages")
    parser.add_argument("--runs", type=int, default=1, help="bakes in this process; the smallest per stage")
    args = parser.parse_args(argv)
    os.environ.setdefault("FACESYNTH_SHARED_DATA", str(REPO.parent / "shared" / "data"))
    sys.path.insert(0, str(REPO))
    from threadpoolctl import threadpool_limits

    os.cpu_count = lambda: 1  # the photo loop on one worker (core.texture._parallel)
    cameras_path, mesh_path = scene(args.scene)
    best = {}
    with threadpool_limits(limits=1):
        for _ in range(args.runs):
            for name, seconds in stages(cameras_path, mesh_path, args.size):
                best[name] = min(best.get(name, seconds), seconds)
    for name, seconds in best.items():
        print(f"{name:45s} {seconds:6.2f}")
    print(f"{'total':45s} {sum(best.values()):6.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
