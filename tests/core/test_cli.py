"""Command-line conventions (FORMATS.md): bad arguments exit 2 with one line and no traceback."""
import json
import pathlib
import subprocess
import sys

REPO = pathlib.Path(__file__).resolve().parents[2]


def run_core(*args):
    return subprocess.run([sys.executable, "-m", "core", *args], cwd=REPO, capture_output=True, text=True)


def test_info_prints_json_with_versions():
    result = run_core("info")
    assert result.returncode == 0, result.stderr
    info = json.loads(result.stdout)
    import numpy

    assert info["numpy"] == numpy.__version__


def test_unknown_command_is_exit_2_one_line():
    result = run_core("no-such-command")
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1
    assert "Traceback" not in result.stderr
