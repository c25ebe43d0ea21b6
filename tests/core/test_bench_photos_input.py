"""``python -m bench leave_one_out_real --photos DIR`` is how a maintainer scores held-back photos:
a folder it cannot use is one line naming the folder and exit 2, before any work."""
import pathlib
import subprocess
import sys

import numpy as np

REPO = pathlib.Path(__file__).resolve().parents[2]


def _bench(*args):
    return subprocess.run([sys.executable, "-m", "bench", "leave_one_out_real", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True)


def _one_line(run):
    lines = [line for line in run.stderr.strip().splitlines() if not line.startswith("[bench]")]
    return len(lines) == 1 and "Traceback" not in run.stderr


def test_empty_missing_or_too_few_photos_is_one_line_and_exit_2(tmp_path):
    from PIL import Image

    empty = tmp_path / "empty"
    empty.mkdir()
    run = _bench("--photos", empty)
    assert run.returncode == 2 and _one_line(run) and str(empty) in run.stderr and "no photos" in run.stderr
    run = _bench("--photos", tmp_path / "absent")
    assert run.returncode == 2 and _one_line(run) and "folder not found" in run.stderr
    two = tmp_path / "two"
    two.mkdir()
    for name in ("front.png", "left.png"):
        Image.fromarray(np.full((64, 64, 3), 128, np.uint8)).save(two / name)
    run = _bench("--photos", two)
    assert run.returncode == 2 and _one_line(run) and "2 photo(s)" in run.stderr and str(two) in run.stderr
