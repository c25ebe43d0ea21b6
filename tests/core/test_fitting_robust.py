"""Odd but valid inputs end in a result or a clean InputError, never a traceback or a hang."""
import copy
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from core.errors import InputError
from core.fitting import fit
from core.formats import parse_points

from synthetic import tiny_scene

SCENE = tiny_scene(8, noise_px=0.5)
BASE = SCENE.points_json()


def _mutate(data, choice, rng):
    photos = data["photos"]
    k = int(rng.integers(len(photos)))
    names = sorted(photos[k]["points"])
    if choice == "drop_features" and names:
        for n in rng.choice(names, size=int(rng.integers(1, len(names) + 1)), replace=False):
            del photos[k]["points"][n]
    elif choice == "same_pixel" and names:
        for n in names:
            photos[k]["points"][n] = [700.0, 900.0]
    elif choice == "far_away_pixels" and names:
        for n in names[: max(1, len(names) // 3)]:
            photos[k]["points"][n] = [float(rng.uniform(-1e5, 1e5)), float(rng.uniform(-1e5, 1e5))]
    elif choice == "swap_photos_points" and len(photos) > 1:
        j = (k + 1) % len(photos)
        photos[k]["points"], photos[j]["points"] = photos[j]["points"], photos[k]["points"]
    elif choice == "tiny_focal":
        photos[k]["focal_px"] = 1e-3
    elif choice == "huge_focal":
        photos[k]["focal_px"] = 1e9
    elif choice == "duplicate_photo":
        photos.append(copy.deepcopy(photos[k]))
    elif choice == "mirror_photo" and names:
        w = photos[k]["width"]
        for n in names:
            x, y = photos[k]["points"][n]
            photos[k]["points"][n] = [w - x, y]
    elif choice == "no_initial":
        data.pop("initial", None)
    elif choice == "few_photos":
        del photos[1:]
        data.pop("initial", None)
    return data


CHOICES = ["drop_features", "same_pixel", "far_away_pixels", "swap_photos_points", "tiny_focal", "huge_focal",
           "duplicate_photo", "mirror_photo", "no_initial", "few_photos"]


@pytest.mark.filterwarnings("ignore::UserWarning")
# derandomised, no example database (tests/core/conftest.py's profile): a failure reproduces
@settings(max_examples=int(__import__("os").environ.get("FIT_FUZZ_EXAMPLES", 25)), suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.sampled_from(CHOICES), min_size=1, max_size=3), st.integers(0, 2**31 - 1))
def test_odd_inputs_give_a_result_or_a_clean_error(choices, seed):
    rng = np.random.default_rng(seed)
    data = copy.deepcopy(BASE)
    for choice in choices:
        data = _mutate(data, choice, rng)
    try:
        points = parse_points(data)
    except InputError:
        return
    try:
        result = fit(points, SCENE.generic, max_passes=30)
    except InputError as error:
        assert str(error).strip() and "\n" not in str(error)
        return
    assert len(result.cameras) == len(points.photos)
    for cam in result.cameras:
        assert np.all(np.isfinite(cam.R)) and np.all(np.isfinite(cam.t)) and np.isfinite(cam.focal_px)
        assert cam.focal_px > 0
    for p in result.points3d.values():
        assert np.all(np.isfinite(p))


def test_hypothesis_runs_reproducibly():
    # tests/core/conftest.py's profile (issue 10): a failure here is a failure everywhere
    if os.environ.get("HYPOTHESIS_PROFILE", "ci") == "ci":
        used = test_odd_inputs_give_a_result_or_a_clean_error._hypothesis_internal_use_settings
        assert used.derandomize and used.database is None
