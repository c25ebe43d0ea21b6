"""Blender test session: the real ``bpy`` module, headless, with FaceSynth installed from its zip.

The zip (``FACESYNTH_ZIP``, built by ``make extension``) is installed the way an artist does,
``bpy.ops.extensions.package_install_files``, into a temporary Blender user directory
(``BLENDER_USER_RESOURCES`` set before ``bpy`` is imported), so the real user's Blender is
never touched. This environment has ``bpy`` and pytest only: scipy must come from the wheels
inside the zip.
"""
import os
import pathlib
import shutil
import sys

import pytest

from blender_session import EXTENSION_MODULE, REPO, USER_RESOURCES

import addon_utils
import bpy


def _zip_path():
    zip_path = os.environ.get("FACESYNTH_ZIP")
    if zip_path:
        return pathlib.Path(zip_path).resolve()
    built = sorted((REPO / "dist").glob("facesynth-*.zip"))
    built = [p for p in built if not any(p.stem.endswith(s) for s in ("_x64", "_arm64"))]
    if not built:
        pytest.fail("no extension zip: run `make extension` (or `make test`, which builds it)")
    return built[-1]


@pytest.fixture(scope="session")
def extension_zip():
    return _zip_path()


@pytest.fixture(scope="session")
def installed(extension_zip):
    """Install and enable the extension once for the session; uninstall it at the end."""
    bpy.ops.wm.read_homefile(use_empty=True)
    result = bpy.ops.extensions.package_install_files(
        filepath=str(extension_zip), repo="user_default", enable_on_install=True)
    assert result == {"FINISHED"}, result
    assert EXTENSION_MODULE in {m.__name__ for m in addon_utils.modules()}
    yield sys.modules[EXTENSION_MODULE]


@pytest.fixture(scope="session")
def project(tmp_path_factory, installed, shared_data):
    """The photographed person (``workflow_scene``): three Cycles photos of the ICT identity000
    head from known cameras, points.json (their noisy projected landmarks) and landmarks.json.
    Session scope, defined here only: every module that asks for it shares the one render."""
    import workflow_scene

    return workflow_scene.build_project(tmp_path_factory.mktemp("workflow"), shared_data("ict_facekit"))


@pytest.fixture(scope="session")
def detailed_project(tmp_path_factory, installed, shared_data):
    """The same person, cameras and clicks as ``project``, the checker's colours mixed by fractal
    noise: a skin with detail everywhere, which the camera alignment needs (test_align_cameras).
    Session scope, defined here only."""
    import workflow_scene

    return workflow_scene.build_project(tmp_path_factory.mktemp("detailed"), shared_data("ict_facekit"), detail=True)


@pytest.fixture
def empty_scene(installed):
    """A fresh empty scene with the extension enabled."""
    bpy.ops.wm.read_homefile(use_empty=True)
    return bpy.context.scene


def pytest_sessionfinish(session, exitstatus):
    shutil.rmtree(USER_RESOURCES, ignore_errors=True)


@pytest.fixture(scope="session")
def expression_project(tmp_path_factory, installed, shared_data):
    """The person with expressions (``expression_scene``): ICT identity000 with FaceKit smile and
    jaw drop, three sessions of three Cycles photos each, the head moved between sessions.
    Session scope, defined here only."""
    import expression_scene

    return expression_scene.build(tmp_path_factory.mktemp("expressions"), shared_data("ict_facekit"))
