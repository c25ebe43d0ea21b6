"""The core as a Python distribution (pyproject.toml): a wheel named ``facesynth`` whose import
package is ``facesynth_core`` (never a top-level ``core``), with its data files, providing the
``facesynth`` command, equal to ``python -m core``, from any folder.

The wheel is built once per run and installed into a fresh virtual environment with
``--no-deps``; that environment sees the running environment's numpy, scipy and Pillow through a
``.pth`` file (not the repository), so that the test needs no download but setuptools' own.
"""
import json
import pathlib
import site
import subprocess
import sys
import sysconfig
import venv
import zipfile

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    work = tmp_path_factory.mktemp("wheel")
    # built from a copy of what the distribution is made of, so that no stale build/ folder of the
    # repository can slip old files in (setuptools builds in the source tree)
    import shutil

    source = work / "source"
    shutil.copytree(REPO / "core", source / "core", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(REPO / "pyproject.toml", source / "pyproject.toml")
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(work / "dist"),
                            str(source)], capture_output=True, text=True, timeout=600, cwd=work)
    assert build.returncode == 0, build.stderr
    (wheel,) = (work / "dist").glob("facesynth-*.whl")
    env = work / "env"
    venv.EnvBuilder(with_pip=True).create(env)
    python = env / "bin" / "python"
    pure = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          capture_output=True, text=True, check=True).stdout.strip()
    # numpy, scipy, Pillow from this environment (site-packages only: the repository stays out of reach)
    deps = [p for p in site.getsitepackages() if "site-packages" in p]
    (pathlib.Path(pure) / "deps_from_test.pth").write_text("\n".join(deps) + "\n")
    install = subprocess.run([str(python), "-m", "pip", "install", "-q", "--no-deps", str(wheel)],
                             capture_output=True, text=True, timeout=300)
    assert install.returncode == 0, install.stderr
    return wheel, env, work


def test_wheel_holds_facesynth_core_and_its_data(installed):
    wheel, _, _ = installed
    names = zipfile.ZipFile(wheel).namelist()
    top = {name.split("/")[0] for name in names if not name.split("/")[0].endswith(".dist-info")}
    assert top == {"facesynth_core"}
    for data in ("features.json", "generic_head.obj", "generic_head_landmarks.json", "generic_head_ibug68.json"):
        assert f"facesynth_core/data/{data}" in names
    assert "facesynth_core/commands/detect.py" in names


def test_facesynth_command_from_another_folder(installed, tmp_path):
    _, env, _ = installed
    command = env / "bin" / "facesynth"
    help_text = subprocess.run([str(command), "--help"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert help_text.returncode == 0, help_text.stderr
    assert help_text.stdout.startswith("usage: facesynth ")
    for name in ("fit", "bake", "detect", "import-points", "features"):
        assert name in help_text.stdout
    features = subprocess.run([str(command), "features"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert features.returncode == 0, features.stderr
    ours = subprocess.run([sys.executable, "-m", "core", "features"], cwd=REPO, capture_output=True, text=True)
    assert features.stdout == ours.stdout and len(features.stdout.splitlines()) > 50
    no_core = subprocess.run([str(env / "bin" / "python"), "-c", "import core"], cwd=tmp_path,
                             capture_output=True, text=True)
    assert no_core.returncode != 0 and "No module named 'core'" in no_core.stderr
