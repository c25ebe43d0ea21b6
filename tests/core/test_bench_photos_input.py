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


def _three_photos(folder):
    from PIL import Image

    folder.mkdir()
    for name in ("front.png", "left.png", "right.png"):
        Image.fromarray(np.full((64, 64, 3), 128, np.uint8)).save(folder / name)
    return folder


def _points_file(path, photos):
    import json

    path.write_text(json.dumps({"photos": [
        {"image": str(photos / name), "width": 64, "height": 64, "points": {"nose_tip": [32.0, 32.0]}}
        for name in ("front.png", "left.png", "right.png")]}))
    return path


def test_a_points_file_or_picture_it_cannot_use_is_one_line_and_exit_2_before_any_work(tmp_path):
    photos = _three_photos(tmp_path / "photos")
    run = _bench("--photos", photos, "--points", tmp_path / "absent.json")
    assert run.returncode == 2 and _one_line(run) and "absent.json" in run.stderr
    typo = tmp_path / "typo.json"
    typo.write_text('{"photos": [')
    run = _bench("--photos", photos, "--points", typo)
    assert run.returncode == 2 and _one_line(run) and "typo.json" in run.stderr and "JSON" in run.stderr
    points = _points_file(tmp_path / "points.json", photos)
    run = _bench("--photos", photos, "--points", points, "--picture", tmp_path / "no" / "such" / "p.png")
    assert run.returncode == 2 and _one_line(run) and "p.png" in run.stderr and "folder" in run.stderr


def test_without_the_benchmarks_requirements_it_says_how_to_add_them(tmp_path):
    # A fresh .venv-core has no requirements/bench.txt (make bench-env adds it): one line saying
    # so, not a traceback. The module is blocked here, as if it were not installed.
    photos = _three_photos(tmp_path / "photos")
    points = _points_file(tmp_path / "points.json", photos)
    code = ("import sys; sys.modules['threadpoolctl'] = None; from bench.__main__ import main; "
            f"sys.exit(main(['leave_one_out_real', '--photos', {str(photos)!r}, '--points', {str(points)!r}]))")
    run = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True)
    assert run.returncode == 2 and _one_line(run), run.stderr
    assert "threadpoolctl" in run.stderr and "make bench-env" in run.stderr
