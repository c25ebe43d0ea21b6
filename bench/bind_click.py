"""The Bind tool's click (issue 14): the head's BVH tree kept between clicks vs built per click.

``bench/blender_bind_click.py`` (Blender's Python) times one click of the Bind tool
(``services.head_pick.ray_hit``) on FaceSynth's default generic head, interleaved: the tree kept
(the geometry read with ``foreach_get`` and compared, the cost of every click now), a tree built
each click as ``head_pick`` builds one, and the code before the cache (Python tuples, a tree each
click); and the first click after a mesh edit, which rebuilds. Medians over ``REPEATS`` rounds.
"""
import json
import pathlib
import subprocess

import numpy as np

NAME = "bind_click"
TITLE = "Bind tool click (issue 14): the head's BVH kept between clicks vs built per click"

REPO = pathlib.Path(__file__).resolve().parents[1]
BLENDER_PY = REPO / ".venv-blender" / "bin" / "python"
HELPER = REPO / "bench" / "blender_bind_click.py"
REPEATS = 20
QUICK_REPEATS = 5
#: The issue's figure for a click that builds the tree was about 50 ms; a kept tree should cost
#: a small fraction of one.
TARGET_RATIO = 0.2


def run(quick=False):
    proc = subprocess.run([str(BLENDER_PY), str(HELPER), str(QUICK_REPEATS if quick else REPEATS)],
                          capture_output=True, text=True, check=True)
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    median = {k: 1e3 * float(np.median(result[k])) for k in ("kept", "rebuilt", "before", "after_edit")}
    ratio = median["kept"] / median["before"]
    lines = [f"Head: core/data/generic_head.obj, {result['vertices']} vertices, {result['polygons']} polygons; "
             f"{len(result['kept'])} rounds, interleaved, one process.", "",
             "| one click | median ms |", "|---|---|",
             f"| kept tree (now) | {median['kept']:.2f} |",
             f"| a tree built every click (what the cache saves) | {median['rebuilt']:.1f} |",
             f"| before the cache (tuples, a tree per click) | {median['before']:.1f} |",
             f"| first click after a mesh edit (rebuilds) | {median['after_edit']:.1f} |", "",
             f"Kept / before: {ratio:.3f} (target <= {TARGET_RATIO}: {'met' if ratio <= TARGET_RATIO else 'NOT met'})."]
    return "\n".join(lines)
