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


def test_a_closed_stdout_pipe_is_no_traceback():
    """``python -m core eigenfaces recognize ... | head -1`` must not end in a BrokenPipeError."""
    import os

    read_end, write_end = os.pipe()
    os.close(read_end)                               # nobody reads: the first write fails
    try:
        result = subprocess.run([sys.executable, "-m", "core", "info"], cwd=REPO, stdout=write_end,
                                stderr=subprocess.PIPE, text=True)
    finally:
        os.close(write_end)
    assert result.returncode == 1
    assert "Traceback" not in result.stderr and "BrokenPipe" not in result.stderr, result.stderr
