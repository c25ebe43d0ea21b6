"""Bake speed (issue 15, "Faster bake"): ``python -m core bake`` against Blender baking five
plain projections, whole process against whole process, in CPU seconds, at 1024^2 and 2048^2.

Scene (as ``bench/texture.py``): the ICT-FaceKit head without its overlay shells, five cameras
(2000 x 1500, azimuths -60..60 degrees), the face material baked. The photos are smooth random
colour fields written as 8-bit PNGs (no Cycles render: speed does not depend on what the photos
show, and both sides read the same files). FaceSynth: ``python -m core bake --material M_Face``
(default blend, photo selection). Blender: ``bench/blender_bake.py project`` (five UV Project
modifiers + Cycles EMIT bakes in one process, Cycles threads fixed to FaceSynth's, ``THREADS``). Each is run
``repeats`` times alternately; the table gives the smallest CPU time (user + system of the
process, ``resource.getrusage(RUSAGE_CHILDREN)``) of each, because the machine is shared and
wall-clock time measures the other users as much as the work. Issue 15's target: FaceSynth's
CPU time at most half of Blender's at both sizes.
"""
import json
import os
import pathlib
import shutil
import sys
import tempfile

import numpy as np

NAME = "bake_speed"
TITLE = "Bake speed (issue 15): python -m core bake vs Blender's five projection bakes, CPU seconds"

REPO = pathlib.Path(__file__).resolve().parents[1]
# Threads of both sides: FaceSynth's photo loop uses min(photos, cores, 4) threads
# (``core.texture._parallel``); Cycles is pinned to as many (``threads`` of blender_bake.py).
THREADS = max(1, min(5, os.cpu_count() or 1, 4))
SHARED = pathlib.Path(os.environ.get("FACESYNTH_SHARED_DATA", REPO.parent / "shared" / "data"))


def photos(folder, count, width, height, seed=0):
    """Smooth random colour fields (a Gaussian-blurred noise, contrast stretched), 8-bit PNG."""
    from PIL import Image
    from scipy import ndimage

    rng = np.random.default_rng(seed)
    for k in range(count):
        img = ndimage.gaussian_filter(rng.random((height, width, 3)), (3, 3, 0))
        img = np.clip((img - img.mean()) * 8 + 0.5, 0, 1)
        Image.fromarray((img * 255).astype(np.uint8)).save(folder / f"photo{k}.png")


def run(quick=False):
    from bench import texture as tb

    source = SHARED / "ict_facekit" / "generic_neutral_mesh.obj"
    if not source.is_file():
        return f"Skipped: {source} is absent (see README, 'Test data')."
    sizes = (512,) if quick else (1024, 2048)
    repeats = 1 if quick else 5
    work = pathlib.Path(tempfile.mkdtemp(prefix="facesynth-bench-speed-"))
    mesh = tb.scene_mesh(source, work / "head.obj")
    (work / "cameras.json").write_text(json.dumps(tb.cameras(2000, 1500, 3000.0), indent=1))
    photos(work, 5, 2000, 1500)
    # An installed FaceSynth runs from bytecode (pip and the first import write it; numpy's and
    # scipy's here were compiled at install); this machine sets PYTHONDONTWRITEBYTECODE, so
    # without this every timed run would compile core's sources again (about 0.1 s).
    import compileall

    compileall.compile_dir(str(REPO / "core"), quiet=1)
    best = {}
    for size in sizes:
        cfg = {"mesh": str(mesh), "cameras": str(work / "cameras.json"), "out": str(work / "blender"),
               "size": size, "material": "M_Face", "threads": THREADS}
        (work / "project.json").write_text(json.dumps(cfg))
        for _ in range(repeats):
            _, wall, cpu = tb._run([sys.executable, "-m", "core", "bake", "--cameras", work / "cameras.json",
                                    "--mesh", mesh, "--out", work / "fs", "--size", size, "--material", "M_Face"])
            best.setdefault((size, "fs"), []).append((cpu, wall))
            proc, wall, cpu = tb._run([tb.BLENDER_PY, tb.HELPER, "project", work / "project.json"])
            best.setdefault((size, "blender"), []).append((cpu, wall))
            cycles_threads = json.loads(proc.stdout.strip().splitlines()[-1]).get("threads")
    shutil.rmtree(work, ignore_errors=True)
    lines = ["| size | FaceSynth bake, CPU (wall) | Blender 5 projection bakes, CPU (wall) | FaceSynth / Blender (CPU) | target <= 0.5 |",
             "|---|---|---|---|---|"]
    for size in sizes:
        fs, bl = min(best[(size, "fs")]), min(best[(size, "blender")])
        ratio = fs[0] / bl[0]
        lines.append(f"| {size}^2 | {fs[0]:.1f} s ({fs[1]:.1f} s) | {bl[0]:.1f} s ({bl[1]:.1f} s) | {ratio:.2f} | "
                     f"{'met' if ratio <= 0.5 else 'NOT met'} |")
    body = "\n".join(lines)
    body += (f"\n\nSmallest of {repeats} runs each, alternating; load average {tb._load()} on {os.cpu_count()} shared "
             "cores (wall-clock times in brackets are inflated by the other users). Threads: FaceSynth's bake "
             f"{THREADS} (its photo loop, ``core.texture._parallel``; BLAS {tb.BLAS_THREADS}), Cycles {cycles_threads} "
             "(fixed); both processes with BLAS pinned by OPENBLAS_NUM_THREADS / MKL_NUM_THREADS. "
             "core's bytecode compiled before the runs, as an installed package has it.\n")
    return body
