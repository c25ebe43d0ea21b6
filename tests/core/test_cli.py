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


def test_the_fast_exit_loses_no_output(tmp_path):
    # ``core.cli.run`` ends the process with os._exit once ``main`` returns: everything written
    # to a file, a pipe and stderr before it is there (a small output stays in the buffer until
    # flushed), and the exit code is main's.
    import os

    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}  # (buffered, as usual)

    def core(*args, **kw):
        return subprocess.run([sys.executable, "-m", "core", *args], cwd=REPO, env=env, **kw)

    for command in ("info", "features"):  # a small output and a large one
        out = tmp_path / f"{command}.json"
        with open(out, "w") as handle:
            assert core(command, stdout=handle).returncode == 0
        piped = core(command, capture_output=True, text=True)
        assert piped.returncode == 0
        assert json.loads(out.read_text()) == json.loads(piped.stdout)
    bad = core("bake", "--cameras", str(tmp_path / "none.json"), "--mesh", "m.obj", "--out", str(tmp_path / "o"),
               capture_output=True, text=True)
    assert bad.returncode == 2 and "none.json" in bad.stderr
    # under a profiler the interpreter exits as usual, so the profiler reports
    profiled = subprocess.run([sys.executable, "-m", "cProfile", "-m", "core", "info"], cwd=REPO, capture_output=True,
                              text=True, env=env)
    assert profiled.returncode == 0 and "function calls" in profiled.stdout
    # an uncaught exception ends the usual way: its traceback, exit 1
    crash = subprocess.run([sys.executable, "-c", "import core.cli, sys; core.cli.main = lambda: 1 / 0; core.cli.run()"],
                           cwd=REPO, capture_output=True, text=True)
    assert crash.returncode == 1 and "ZeroDivisionError" in crash.stderr
