"""tests/conftest.py's rule for real data: absent ../shared/data skips with the reason, but
fails when CI is set; tests that use it are marked ``shared_data``."""
import os
import pathlib
import shutil
import subprocess
import sys

REPO = pathlib.Path(__file__).resolve().parents[2]

PROBE = '''
def test_uses_real_data(shared_data):
    assert shared_data("orl_dev").is_dir()

def test_needs_nothing():
    assert True
'''


def _run(tmp_path, *args, ci):
    """Run a probe test file under the project's conftest with FACESYNTH_SHARED_DATA absent."""
    (tmp_path / "tests").mkdir(exist_ok=True)
    shutil.copy(REPO / "tests" / "conftest.py", tmp_path / "tests" / "conftest.py")
    shutil.copy(REPO / "pyproject.toml", tmp_path / "pyproject.toml")
    (tmp_path / "tests" / "test_probe.py").write_text(PROBE)
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    env["FACESYNTH_SHARED_DATA"] = str(tmp_path / "absent")
    if ci:
        env["CI"] = "true"
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-rs", "tests", *args],
                          cwd=tmp_path, env=env, capture_output=True, text=True)


def test_absent_data_skips_with_the_reason_outside_ci(tmp_path):
    result = _run(tmp_path, ci=False)
    assert result.returncode == 0, result.stdout
    assert "1 passed, 1 skipped" in result.stdout
    assert f"{tmp_path / 'absent' / 'orl_dev'} is absent" in result.stdout


def test_absent_data_fails_in_ci(tmp_path):
    result = _run(tmp_path, ci=True)
    assert result.returncode == 1, result.stdout
    assert "1 failed, 1 passed" in result.stdout and "CI must have it" in result.stdout


def test_tests_using_real_data_are_marked(tmp_path):
    result = _run(tmp_path, "-m", "not shared_data", ci=True)
    assert result.returncode == 0, result.stdout
    assert "1 passed, 1 deselected" in result.stdout
