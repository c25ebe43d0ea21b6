"""``python -m core propose``: the fit's features projected into a photo that has only a few points
(a profile the detector could not read). Truth: the synthetic scene's true cameras and feature
positions (``synthetic.default_head_scene``) and its own visibility (a ray test on the true head)."""
import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from core.formats import fit_points, read_points

from synthetic import default_head_scene

REPO = pathlib.Path(__file__).resolve().parents[2]


def run_core(*args):
    return subprocess.run([sys.executable, "-m", "core", *map(str, args)], cwd=REPO, capture_output=True, text=True,
                          timeout=300)


@pytest.fixture(scope="module")
def proposed(tmp_path_factory):
    scene = default_head_scene(3, n_photos=4, noise_px=0.5)
    data = scene.points_json()
    k = int(np.argmax([abs(c.R[2, 0]) for c in scene.cameras]))       # the most side-on view
    full = dict(data["photos"][k]["points"])
    from core.generic_head import default_features

    initial = [f["name"] for f in default_features() if f["initial"] and f["name"] in full]
    few = (initial + [n for n in full if n not in initial])[:8]             # what an artist clicks on a profile
    data["photos"][k]["points"] = {n: xy for n, xy in full.items() if n in few}
    folder = tmp_path_factory.mktemp("propose")
    (folder / "points.json").write_text(json.dumps(data))
    fit = run_core("fit", "--points", folder / "points.json", "--out", folder / "fit")
    assert fit.returncode == 0, fit.stderr
    result = run_core("propose", "--points", folder / "points.json", "--fit", folder / "fit",
                      "--out", folder / "proposed.json")
    return scene, k, full, data, folder, result


def test_proposals_land_on_the_true_projections(proposed):
    scene, k, full, data, folder, result = proposed
    assert result.returncode == 0, result.stderr
    points = read_points(folder / "proposed.json")
    photo = points.photos[k]
    projected = [n for n in photo.points if photo.source(n) == "projected"]
    kept = set(data["photos"][k]["points"])
    assert kept <= set(photo.points) and not kept & set(projected)          # the clicks stay clicked
    for name in kept:
        np.testing.assert_allclose(photo.points[name], data["photos"][k]["points"][name])
    # the scene's own visibility (true head, ray test) is the truth for what can be proposed
    truly_seen = set(full) - kept
    assert len(projected) >= 0.6 * len(truly_seen)
    assert len(set(projected) - set(full)) <= 0.1 * len(projected)          # few hidden ones proposed
    true = scene.cameras[k]
    errors = [np.linalg.norm(photo.points[n] - true.project(scene.points3d[n][None])[0]) for n in projected]
    # measured (seed 3, 0.5 px noise, 8 clicks on the side-on photo): 49 of 55, median 0.93 px, 90th 1.99 px
    assert np.median(errors) < 1.5 and np.percentile(errors, 90) < 3.0
    # proposals stay out of the fit until accepted
    assert set(fit_points(points).photos[k].points) == kept
