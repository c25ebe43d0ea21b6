"""Fixtures shared by the core tests and the Blender tests.

Real assets live outside the repository in ``../shared/data`` (each folder has a SOURCE.md).
A test that needs one asks ``shared_data("ict_facekit")``: on a user's machine without that
folder the test skips with the reason; with ``CI`` set it fails instead, so that CI can never
pass by skipping. Every test that uses the ``shared_data`` fixture is marked ``shared_data``
(``pytest -m "not shared_data"`` runs the rest).
"""
import os
import pathlib

import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
SHARED_DATA = pathlib.Path(os.environ.get("FACESYNTH_SHARED_DATA", REPO.parent / "shared" / "data"))


def require_shared_data(name):
    path = SHARED_DATA / name
    if not path.is_dir():
        reason = f"real data {path} is absent (see the project's README, 'Test data')"
        if os.environ.get("CI"):
            pytest.fail(f"{reason}; CI must have it")
        pytest.skip(reason)
    return path


@pytest.fixture(scope="session")
def shared_data():
    """``shared_data(name)`` -> path of ``../shared/data/<name>``, or skip/fail as above."""
    return require_shared_data


@pytest.fixture(scope="session")
def repo_root():
    return REPO


def pytest_collection_modifyitems(config, items):
    for item in items:
        if "shared_data" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.shared_data)
