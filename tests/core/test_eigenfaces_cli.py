"""``python -m core eigenfaces train|recognize|show`` on real ORL images, and its exit-2 errors."""
import json
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

REPO = pathlib.Path(__file__).resolve().parents[2]


def run_core(*args):
    return subprocess.run([sys.executable, "-m", "core", "eigenfaces", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True)


def assert_one_line_error(result, *words):
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    for word in words:
        assert word in lines[0], lines[0]
    assert result.stdout == ""


@pytest.fixture(scope="module")
def orl_gallery(shared_data, tmp_path_factory):
    """Five people, images 1-4 each, as a gallery; image 5 of each kept back as probes."""
    orl = shared_data("orl_dev")
    root = tmp_path_factory.mktemp("orl")
    for s in range(1, 6):
        for i in range(1, 5):
            (root / "gallery" / f"s{s}").mkdir(parents=True, exist_ok=True)
            shutil.copy(orl / f"s{s}" / f"{i}.pgm", root / "gallery" / f"s{s}" / f"{i}.pgm")
    return root


@pytest.fixture(scope="module")
def trained(orl_gallery):
    model = orl_gallery / "model.npz"
    result = run_core("train", "--gallery", orl_gallery / "gallery", "--out", model, "--components", "12")
    assert result.returncode == 0, result.stderr
    return model


def test_train_then_recognize_prints_one_json_object_per_image(trained, shared_data, orl_gallery):
    orl = shared_data("orl_dev")
    probes = [orl / f"s{s}" / f"{i}.pgm" for s in range(1, 6) for i in range(5, 11)]
    noise = orl_gallery / "noise.png"
    Image.fromarray((np.random.default_rng(0).random((112, 92)) * 255).astype(np.uint8)).save(noise)
    result = run_core("recognize", "--model", trained, *probes, noise)
    assert result.returncode == 0, result.stderr
    records = [json.loads(line) for line in result.stdout.splitlines()]
    assert len(records) == 31
    for record, image in zip(records, [*probes, noise]):
        assert record["image"] == str(image)
        assert {"label", "distance", "face_space_distance", "known", "top"} <= set(record)
        assert len(record["top"]) == 3
        assert record["top"][0]["distance"] == record["distance"]
    # 30 unseen photos of the 5 people (chance: 6 of 30); measured: all 30 recognised (K = 12,
    # default settings), one miss allowed
    right = sum(r["nearest"] == f"s{(k // 6) + 1}" for k, r in enumerate(records[:30]))
    assert right >= 29, f"{right} of 30 recognised"
    assert records[30]["known"] is False and records[30]["label"] is None


def test_show_writes_the_grid_and_the_spectrum(trained, tmp_path):
    result = run_core("show", "--model", trained, "--out", tmp_path / "pictures", "--count", "7")
    assert result.returncode == 0, result.stderr
    grid = Image.open(tmp_path / "pictures" / "eigenfaces.png")
    assert grid.size == (4 * 92 + 3 * 2, 2 * 112 + 2)          # mean + 7 eigenfaces, 4 columns
    spectrum = Image.open(tmp_path / "pictures" / "spectrum.png")
    assert spectrum.format == "PNG" and spectrum.size == (640, 400)


def test_components_beyond_what_exists_are_clipped_with_a_warning(orl_gallery, tmp_path):
    result = run_core("train", "--gallery", orl_gallery / "gallery", "--out", tmp_path / "m.npz",
                      "--components", "500")
    assert result.returncode == 0, result.stderr
    assert "warning: 500 eigenfaces asked for" in result.stderr
    assert "K = 19 of 19" in result.stderr                    # 20 images: at most n - 1


def test_exit_2_for_an_empty_gallery_and_a_person_without_images(tmp_path):
    (tmp_path / "empty").mkdir()
    assert_one_line_error(run_core("train", "--gallery", tmp_path / "empty", "--out", tmp_path / "m.npz"),
                          "empty gallery")
    (tmp_path / "empty" / "bob").mkdir()
    assert_one_line_error(run_core("train", "--gallery", tmp_path / "empty", "--out", tmp_path / "m.npz"),
                          "'bob' has no images")
    assert not (tmp_path / "m.npz").exists()


def test_exit_2_for_an_unreadable_image_leaves_the_old_model_untouched(orl_gallery, trained, tmp_path):
    broken = tmp_path / "broken"
    shutil.copytree(orl_gallery / "gallery", broken)
    (broken / "s3" / "9.pgm").write_bytes(b"P5\n92 112\n255\n" + b"\x00" * 10)
    model = tmp_path / "model.npz"
    shutil.copy(trained, model)
    before = model.read_bytes()
    assert_one_line_error(run_core("train", "--gallery", broken, "--out", model), "9.pgm")
    assert model.read_bytes() == before
    assert_one_line_error(run_core("recognize", "--model", model, broken / "s3" / "9.pgm"), "9.pgm")


def test_exit_2_for_an_image_size_beyond_1024_a_side_before_any_image_is_read(tmp_path):
    # 100000x100000 asked numpy for 7.28 TiB; no gallery is needed to refuse it.
    for size in ("100000x100000", "92x1025"):
        assert_one_line_error(run_core("train", "--gallery", tmp_path / "absent", "--out", tmp_path / "m.npz",
                                       "--size", size), "--size", "at most 1024 pixels a side", size)
    assert not (tmp_path / "m.npz").exists()


def test_exit_2_for_a_model_file_that_is_not_ours(tmp_path, shared_data):
    probe = shared_data("orl_dev") / "s1" / "1.pgm"
    other = tmp_path / "other.npz"
    np.savez(other, weights=np.ones(3))
    assert_one_line_error(run_core("recognize", "--model", other, probe), "not a FaceSynth eigenfaces model")
    text = tmp_path / "notes.npz"
    text.write_text("hello")
    assert_one_line_error(run_core("show", "--model", text, "--out", tmp_path / "o"), "notes.npz")


def test_eye_points_beside_the_gallery_align_training_and_are_asked_for_at_recognition(orl_gallery, shared_data, tmp_path):
    from core import eigenfaces as ef

    gallery = tmp_path / "gallery"
    shutil.copytree(orl_gallery / "gallery", gallery)
    # Rough eye positions of ORL's centred faces (the same for every image is enough here).
    eyes = {f"s{s}/{i}.pgm": [[31.5, 47.5], [61.5, 47.5]] for s in range(1, 6) for i in range(1, 5)}
    (gallery / "eyes.json").write_text(json.dumps(eyes))
    model = tmp_path / "aligned.npz"
    result = run_core("train", "--gallery", gallery, "--out", model)
    assert result.returncode == 0, result.stderr
    assert "(20 aligned by eye points)" in result.stderr
    assert ef.load(model).preprocessing.alignment == "eyes"
    probe = shared_data("orl_dev") / "s2" / "5.pgm"
    plain = run_core("recognize", "--model", model, probe)
    assert plain.returncode == 0 and "eye points" in plain.stderr
    probe_eyes = tmp_path / "probe_eyes.json"
    probe_eyes.write_text(json.dumps({str(probe): [[31.5, 47.5], [61.5, 47.5]]}))
    given = run_core("recognize", "--model", model, "--eyes", probe_eyes, probe)
    assert given.returncode == 0 and given.stderr == ""
    assert json.loads(given.stdout)["nearest"] == "s2"


def test_exit_2_naming_the_gallery_for_a_single_image_and_naming_an_output_that_is_a_folder(orl_gallery, trained, tmp_path):
    one = tmp_path / "one"
    (one / "s1").mkdir(parents=True)
    shutil.copy(orl_gallery / "gallery" / "s1" / "1.pgm", one / "s1" / "1.pgm")
    assert_one_line_error(run_core("train", "--gallery", one, "--out", tmp_path / "m.npz"), str(one), "two images")
    folder = tmp_path / "taken"
    folder.mkdir()
    assert_one_line_error(run_core("train", "--gallery", orl_gallery / "gallery", "--out", folder), str(folder))
    (tmp_path / "file").write_text("x")
    assert_one_line_error(run_core("show", "--model", trained, "--out", tmp_path / "file"), "cannot write")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "one", "taken"]    # no temporaries left
    assert list(folder.iterdir()) == []


def test_variance_chooses_k_and_method_metric_options_reach_recognition(orl_gallery, trained, shared_data, tmp_path):
    from core import eigenfaces as ef
    from core.gallery import read_image

    model_path = tmp_path / "v.npz"
    result = run_core("train", "--gallery", orl_gallery / "gallery", "--out", model_path, "--variance", "0.8")
    assert result.returncode == 0, result.stderr
    model = ef.load(model_path)
    cumulative = np.cumsum(model.eigenvalues) / model.eigenvalues.sum()
    k = model.n_components
    assert cumulative[k - 1] >= 0.8 and (k == 1 or cumulative[k - 2] < 0.8) and k < model.eigenvalues.size
    assert f"K = {k} of {model.eigenvalues.size}" in result.stderr
    assert_one_line_error(run_core("train", "--gallery", orl_gallery / "gallery", "--out", model_path,
                                   "--variance", "1.5"), "--variance")
    probe = shared_data("orl_dev") / "s3" / "5.pgm"
    reference = ef.load(trained)
    vector = ef.preprocess(read_image(probe), reference.preprocessing)
    for method, metric in (("mean", "l1"), ("nearest", "l2")):
        result = run_core("recognize", "--model", trained, "--method", method, "--metric", metric, probe)
        assert result.returncode == 0, result.stderr
        record = json.loads(result.stdout)
        expected = ef.recognise(reference, vector, method=method, metric=metric)[0]
        assert record["distance"] == pytest.approx(expected.distance) and record["nearest"] == expected.nearest
    l1, l2 = (json.loads(run_core("recognize", "--model", trained, "--metric", m, probe).stdout)["distance"]
              for m in ("l1", "l2"))
    assert l1 > l2          # an L1 distance in K > 1 dimensions exceeds the L2 one: the option is used


def test_a_blank_image_is_unknown_whatever_its_distances(trained, orl_gallery):
    # A picture of one grey level shows no face. Z-scored, it is the zero vector, whose distance
    # from face space is that of the mean face, and the gate let it through.
    blanks = []
    for level in (0, 64, 112, 124, 136, 255):
        path = orl_gallery / f"blank_{level}.png"
        Image.fromarray(np.full((112, 92), level, np.uint8)).save(path)
        blanks.append(path)
    result = run_core("recognize", "--model", trained, *blanks)
    assert result.returncode == 0, result.stderr
    records = [json.loads(line) for line in result.stdout.splitlines()]
    assert [r["known"] for r in records] == [False] * len(blanks)
    assert [r["label"] for r in records] == [None] * len(blanks)
    for path in blanks:
        assert f"warning: {path}: one grey level, no face to recognise: unknown" in result.stderr


def test_exit_2_naming_the_image_for_a_pixel_that_is_not_a_number(orl_gallery, trained, tmp_path):
    values = np.asarray(Image.open(orl_gallery / "gallery" / "s1" / "1.pgm"), dtype=np.float32) / 255.0
    values[50, 40] = np.nan
    bad = tmp_path / "nan.tif"
    Image.fromarray(values, mode="F").save(bad)
    assert_one_line_error(run_core("recognize", "--model", trained, bad), str(bad), "not finite")
    gallery = tmp_path / "g"
    shutil.copytree(orl_gallery / "gallery", gallery)
    shutil.copy(bad, gallery / "s2" / "nan.tif")
    assert_one_line_error(run_core("train", "--gallery", gallery, "--out", tmp_path / "m.npz"),
                          str(gallery / "s2" / "nan.tif"), "not finite")
    assert not (tmp_path / "m.npz").exists()


@pytest.mark.parametrize("change, words", [
    ({"format_version": np.array("two")}, ["format_version 'two' is not a number"]),
    ({"mean": "nan"}, ["non-finite"]),
], ids=["version-not-a-number", "nan-mean"])
def test_exit_2_for_a_damaged_model_naming_it(trained, shared_data, tmp_path, change, words):
    with np.load(trained, allow_pickle=False) as data:
        arrays = {key: data[key] for key in data.files}
    for key, value in change.items():
        if isinstance(value, str):
            arrays[key] = np.full_like(arrays[key], np.nan)
        else:
            arrays[key] = value
    damaged = tmp_path / "damaged.npz"
    np.savez(damaged, **arrays)
    assert_one_line_error(run_core("recognize", "--model", damaged, shared_data("orl_dev") / "s1" / "5.pgm"),
                          str(damaged), "not a FaceSynth eigenfaces model", *words)


def test_training_warns_of_one_person_and_of_images_alike_to_the_pixel(shared_data, tmp_path):
    orl = shared_data("orl_dev")
    one = tmp_path / "one"
    (one / "s1").mkdir(parents=True)
    for i in range(1, 6):
        shutil.copy(orl / "s1" / f"{i}.pgm", one / "s1" / f"{i}.pgm")
    result = run_core("train", "--gallery", one, "--out", tmp_path / "one.npz")
    assert result.returncode == 0, result.stderr
    assert "warning: one person only ('s1')" in result.stderr
    copies = tmp_path / "copies"
    for s in ("s1", "s2", "s3"):
        (copies / s).mkdir(parents=True)
        for i in range(3):
            shutil.copy(orl / s / "1.pgm", copies / s / f"{i}.pgm")
    result = run_core("train", "--gallery", copies, "--out", tmp_path / "copies.npz")
    assert result.returncode == 0, result.stderr
    assert "warning: each person's images are alike to the pixel" in result.stderr
    assert "one person" not in result.stderr


def test_every_training_image_is_recognised_as_its_person_and_a_changed_copy_is_not_waived(shared_data, tmp_path):
    # 11 of ORL's 100 images (7 with 20 eigenfaces) lay further from their class mean than the
    # thresholds (taken from images held out) allow, and came back unknown; with 20, one was
    # nearer another person's class mean.
    orl = shared_data("orl_dev")
    full = tmp_path / "full"
    for s in range(1, 11):
        (full / f"s{s}").mkdir(parents=True)
        for i in range(1, 11):
            shutil.copy(orl / f"s{s}" / f"{i}.pgm", full / f"s{s}" / f"{i}.pgm")
    images = sorted(full.glob("*/*.pgm"))
    for components in ([], ["--components", "20"]):
        model = tmp_path / f"m{len(components)}.npz"
        assert run_core("train", "--gallery", full, "--out", model, *components).returncode == 0
        records = [json.loads(line) for line in run_core("recognize", "--model", model, *images).stdout.splitlines()]
        assert [r["label"] for r in records] == [p.parent.name for p in images]
    # The images that the class distance rejects, each changed by one grey level in a few pixels:
    # no longer a training image, so the thresholds decide again.
    model = tmp_path / "m0.npz"
    changed = []
    rng = np.random.default_rng(1)
    for path in images:
        grey = np.asarray(Image.open(path), dtype=np.int16)
        at = rng.integers(0, grey.size, 20)
        grey.flat[at] = np.clip(grey.flat[at] + 1, 0, 255)
        out = tmp_path / "changed" / path.parent.name / path.name
        out.parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(grey.astype(np.uint8)).save(out.with_suffix(".png"))
        changed.append(out.with_suffix(".png"))
    records = [json.loads(line) for line in run_core("recognize", "--model", model, *changed).stdout.splitlines()]
    assert 5 <= sum(not r["known"] for r in records) <= 20
