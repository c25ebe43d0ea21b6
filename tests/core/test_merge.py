"""One merge rule for new points (core.merge, FORMATS.md ``sources``): a detection never replaces
a click; ``import-points --append`` follows it; points.json ``sources``/``confidence`` read back and
proposals stay out of the fit."""
import json
import pathlib
import subprocess
import sys

import pytest

from core.errors import InputError
from core.formats import fit_points, parse_points, points_to_json, read_points
from core.merge import merge_entry, merge_points, replaces

REPO = pathlib.Path(__file__).resolve().parents[2]


def run_core(*args):
    return subprocess.run([sys.executable, "-m", "core", *map(str, args)], cwd=REPO, capture_output=True,
                          text=True, timeout=120)


# The rule, written out as a table: (new source, old source) -> replaced?
TABLE = {
    ("clicked", "clicked"): True, ("clicked", "detected"): True, ("clicked", "projected"): True,
    ("detected", "clicked"): False, ("detected", "detected"): True, ("detected", "projected"): True,
    ("detected", "mirrored"): True, ("projected", "clicked"): False, ("projected", "detected"): False,
    ("projected", "mirrored"): True, ("mirrored", "projected"): True,
}


@pytest.mark.parametrize("new, old", sorted(TABLE))
def test_rule_table(new, old):
    assert replaces(new, old) is TABLE[(new, old)]
    merged = merge_points({"p": [1.0, 1.0]}, {"p": old}, {"p": [5.0, 5.0]}, new)
    assert merged["points"]["p"] == ([5.0, 5.0] if TABLE[(new, old)] else [1.0, 1.0])
    assert (merged["kept"] == ["p"]) is not TABLE[(new, old)]


def test_unlisted_points_are_clicked_and_sources_written_sparsely():
    entry = {"points": {"a": [1, 1], "b": [2, 2]}, "sources": {"b": "detected"}, "confidence": {"b": 0.5}}
    merged = merge_entry(entry, {"a": [9, 9], "b": [8, 8], "c": [7, 7]}, "detected", {"b": 0.9, "c": 0.8})
    assert entry["points"] == {"a": [1, 1], "b": [8, 8], "c": [7, 7]}
    assert entry["sources"] == {"b": "detected", "c": "detected"}        # "a" stays unlisted: clicked
    assert entry["confidence"] == {"b": 0.9, "c": 0.8}
    assert (merged["added"], merged["replaced"], merged["kept"]) == (["c"], ["b"], ["a"])
    merge_entry(entry, {"b": [0, 0], "c": [0, 0]}, "clicked")               # accepting: now clicked
    assert "sources" not in entry and "confidence" not in entry


def test_points_json_sources_confidence_round_trip_and_fit_leaves_proposals_out():
    data = {"photos": [{"image": "a.jpg", "width": 10, "height": 10,
                        "points": {"x": [1, 1], "y": [2, 2], "z": [3, 3], "w": [4, 4]},
                        "sources": {"y": "detected", "z": "projected", "w": "clicked"},
                        "confidence": {"y": 0.75}}]}
    points = parse_points(data)
    photo = points.photos[0]
    assert [photo.source(n) for n in "xyzw"] == ["clicked", "detected", "projected", "clicked"]
    assert photo.confidence == {"y": 0.75}
    again = parse_points(points_to_json(points)).photos[0]
    assert again.sources == {"y": "detected", "z": "projected"} and again.confidence == {"y": 0.75}
    assert set(fit_points(points).photos[0].points) == {"x", "y", "w"}
    assert set(points.photos[0].points) == {"x", "y", "z", "w"}             # the file's own is untouched


@pytest.mark.parametrize("key, value, pattern", [
    ("sources", {"x": "guessed"}, r"photos\[0\].sources.x: expected one of"),
    ("confidence", {"x": 1.5}, r"photos\[0\].confidence.x: expected a number in \[0, 1\]"),
    ("confidence", {"x": "high"}, r"photos\[0\].confidence.x: expected a number"),
])
def test_bad_sources_and_confidence_are_named(key, value, pattern):
    data = {"photos": [{"image": "a.jpg", "width": 10, "height": 10, "points": {"x": [1, 1]}, key: value}]}
    with pytest.raises(InputError, match=pattern):
        parse_points(data, source="points.json")


def _mediapipe_file(path, value):
    path.write_text(json.dumps([[value, value]] * 468))
    return path


def test_import_points_append_never_replaces_clicked(tmp_path, ):
    out = tmp_path / "points.json"
    clicked = {"image": "face.jpg", "width": 100, "height": 100, "points": {"nose_tip": [1.0, 2.0]}}
    out.write_text(json.dumps({"photos": [clicked]}))
    mp = _mediapipe_file(tmp_path / "mp.json", 0.5)
    result = run_core("import-points", "--mediapipe", mp, "--width", 100, "--height", 100, "--image", "face.jpg",
                      "--append", out)
    assert result.returncode == 0, result.stderr
    assert "1 clicked points not replaced" in result.stderr
    (photo,) = read_points(out).photos
    assert photo.points["nose_tip"].tolist() == [1.0, 2.0]                 # the click stays
    assert photo.source("nose_tip") == "clicked"
    others = [n for n in photo.points if n != "nose_tip"]
    assert len(others) > 50 and all(photo.source(n) == "detected" for n in others)
    assert photo.points[others[0]].tolist() == [50.0, 50.0]
    # a second detection replaces the first detection, still not the click
    mp2 = _mediapipe_file(tmp_path / "mp2.json", 0.25)
    assert run_core("import-points", "--mediapipe", mp2, "--width", 100, "--height", 100, "--image", "face.jpg",
                    "--append", out).returncode == 0
    (photo,) = read_points(out).photos
    assert photo.points["nose_tip"].tolist() == [1.0, 2.0]
    assert photo.points[others[0]].tolist() == [25.0, 25.0]
    # --source clicked (a human's annotation) does replace it
    assert run_core("import-points", "--mediapipe", mp2, "--width", 100, "--height", 100, "--image", "face.jpg",
                    "--append", out, "--source", "clicked").returncode == 0
    (photo,) = read_points(out).photos
    assert photo.points["nose_tip"].tolist() == [25.0, 25.0] and not photo.sources


def test_append_to_a_file_not_there_yet_starts_it_and_says_so(tmp_path):
    # A batch loop appends photo by photo from nothing; a misspelt --append must show, not pass.
    mp = _mediapipe_file(tmp_path / "mp.json", 0.5)
    out = tmp_path / "points.json"
    args = ("import-points", "--mediapipe", mp, "--width", 100, "--height", 100, "--image", "face.jpg", "--append", out)
    first = run_core(*args)
    assert first.returncode == 0 and "(a new file: there was none to append to)" in first.stderr, first.stderr
    assert len(read_points(out).photos) == 1
    second = run_core(*args)
    assert second.returncode == 0 and "a new file" not in second.stderr, second.stderr
