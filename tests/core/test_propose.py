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


def test_another_fit_or_nothing_to_propose_leaves_the_points_file_as_it_was(proposed, tmp_path):
    scene, k, full, data, folder, result = proposed
    assert result.returncode == 0, result.stderr
    # Another set of photos (same content, other files): none has a camera in this fit.
    other = tmp_path / "other.json"
    moved = json.loads((folder / "points.json").read_text())
    for entry in moved["photos"]:
        entry["image"] = "elsewhere_" + pathlib.PurePath(entry["image"]).name
    text = json.dumps(moved)
    other.write_text(text)
    run = run_core("propose", "--points", other, "--fit", folder / "fit")
    assert run.returncode == 2 and len(run.stderr.strip().splitlines()) == 1, run.stderr
    assert "cameras.json" in run.stderr and "none of the photos" in run.stderr
    assert other.read_text() == text                                    # not rewritten
    # Proposed already: nothing new, and the file in place is not rewritten either.
    again = folder / "proposed.json"
    before = again.read_text()
    run = run_core("propose", "--points", again, "--fit", folder / "fit")
    assert run.returncode == 0 and "0 projected points" in run.stderr and "left as it was" in run.stderr, run.stderr
    assert again.read_text() == before


def test_a_fit_of_another_mesh_needs_its_landmarks(proposed, tmp_path):
    scene, k, full, data, folder, result = proposed
    fit = tmp_path / "fit"
    fit.mkdir()
    (fit / "cameras.json").write_text((folder / "fit" / "cameras.json").read_text())
    (fit / "fitted.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\n")
    before = (folder / "points.json").read_text()
    run = run_core("propose", "--points", folder / "points.json", "--fit", fit)
    assert run.returncode == 2 and len(run.stderr.strip().splitlines()) == 1, run.stderr
    assert "fitted.obj" in run.stderr and "give --landmarks" in run.stderr
    assert (folder / "points.json").read_text() == before
