"""Eigenfaces maths (core.eigenfaces): preprocessing, training, recognition, thresholds, files."""
import io
import warnings

import numpy as np
import pytest

from core import eigenfaces as ef
from core.errors import InputError


def _random_faces(n_people=4, per_person=5, size=(12, 14), seed=0, spread=0.3):
    """Synthetic 'people': each a random base image, its images that base plus small noise."""
    rng = np.random.default_rng(seed)
    w, h = size
    images, labels = [], []
    for p in range(n_people):
        base = rng.random((h, w))
        for _ in range(per_person):
            images.append(np.clip(base + spread * rng.standard_normal((h, w)) * 0.3, 0, 1))
            labels.append(f"p{p}")
    return images, labels


@pytest.fixture(scope="module")
def small():
    images, labels = _random_faces()
    spec = ef.Preprocessing(size=(12, 14))
    X = ef.preprocess_many(images, spec)
    return X, labels, spec


# ---------------------------------------------------------------------------- preprocessing

def test_to_grey_uses_pillows_luma_weights():
    from PIL import Image

    rng = np.random.default_rng(1)
    rgb = (rng.random((5, 7, 3)) * 255).astype(np.uint8)
    pillow = np.asarray(Image.fromarray(rgb).convert("L"), dtype=float)
    ours = ef.to_grey(rgb.astype(float))
    assert np.max(np.abs(ours - pillow)) <= 1.0  # Pillow rounds to integers


def test_resize_keeps_a_constant_image_constant_and_averages_when_shrinking():
    out = ef.resize(np.full((40, 30), 0.25), (7, 9))
    assert out.shape == (9, 7)
    np.testing.assert_allclose(out, 0.25)
    stripes = np.tile([0.0, 1.0], (20, 20))          # 1-pixel stripes, shrunk 4x: no aliasing
    np.testing.assert_allclose(ef.resize(stripes, (10, 5)), 0.5, atol=0.05)


def test_centre_crop_cuts_the_longer_side_about_the_centre():
    image = np.arange(20 * 10, dtype=float).reshape(10, 20)
    crop = ef.centre_crop(image, 1.0)
    assert crop.shape == (10, 10)
    np.testing.assert_array_equal(crop, image[:, 5:15])
    assert ef.centre_crop(image.T, 1.0).shape == (10, 10)


def test_align_eyes_puts_the_eye_points_at_the_target_positions():
    H, W = 60, 80
    image = np.zeros((H, W))
    eyes = np.array([[50.5, 22.5], [20.5, 30.5]])        # right-hand one first: order is free
    for x, y in eyes:
        image[int(y), int(x)] = 1.0
    size = (40, 50)
    out = ef.align_eyes(image, eyes, size)
    for tx, ty in np.array(ef.DEFAULT_EYES) * size:
        patch = out[int(ty) - 2:int(ty) + 3, int(tx) - 2:int(tx) + 3]
        assert patch.max() > 0.05, "no eye point near its target"
    assert out[:5].max() < 1e-3 and out[-5:].max() < 1e-3


def test_zscore_normalisation_and_flat_images():
    assert ef.Preprocessing(size=(6, 5)).intensity == "none"            # the default: plain PCA (issue 10)
    spec = ef.Preprocessing(size=(6, 5), intensity="zscore")
    v = ef.preprocess(np.random.default_rng(2).random((10, 12)), spec)
    assert v.shape == (30,)
    assert abs(v.mean()) < 1e-12 and abs(v.std() - 1.0) < 1e-12
    np.testing.assert_array_equal(ef.preprocess(np.full((10, 12), 0.7), spec), 0.0)
    raw = ef.preprocess(np.full((10, 12), 0.7), ef.Preprocessing(size=(6, 5), intensity="none"))
    np.testing.assert_allclose(raw, 0.7)


def test_flattening_is_row_by_row_as_in_the_seed():
    spec = ef.Preprocessing(size=(3, 2), intensity="none")
    image = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    np.testing.assert_array_equal(ef.preprocess(image, spec), [1, 2, 3, 4, 5, 6])


def test_default_size_caps_the_longer_side():
    assert ef.default_size(92, 112) == (92, 112)
    w, h = ef.default_size(1000, 500)
    assert max(w, h) == ef.MAX_SIDE and abs(w / h - 2.0) < 0.05


# ---------------------------------------------------------------------------- training

def test_eigenfaces_are_orthonormal_sorted_and_match_an_svd_of_the_centred_data(small):
    X, labels, spec = small
    model = ef.train(X, labels, spec, thresholds=False)
    n = X.shape[0]
    E = model.eigenfaces
    assert model.n_components <= n - 1
    np.testing.assert_allclose(E @ E.T, np.eye(model.n_components), atol=1e-10)
    assert np.all(np.diff(model.eigenvalues) <= 0)
    np.testing.assert_allclose(model.mean, X.mean(axis=0))
    s = np.linalg.svd(X - X.mean(axis=0), compute_uv=False)
    np.testing.assert_allclose(model.eigenvalues, (s ** 2)[:model.eigenvalues.size], rtol=1e-8)
    # Same subspace as the SVD's right singular vectors (signs may differ).
    _, _, Vt = np.linalg.svd(X - X.mean(axis=0), full_matrices=False)
    np.testing.assert_allclose(np.abs(np.sum(E * Vt[:model.n_components], axis=1)), 1.0, atol=1e-8)


def test_eigenfaces_are_A_l_over_sqrt_lambda_with_the_mean_subtracted(small):
    X, labels, spec = small
    model = ef.train(X, labels, spec, components=5, thresholds=False)
    A = (X - X.mean(axis=0)).T
    L = A @ A.T
    for e, lam in zip(model.eigenfaces, model.eigenvalues):
        np.testing.assert_allclose(L @ e, lam * e, rtol=1e-8, atol=1e-8 * lam)
    # The training coefficients sum to zero because the mean was subtracted.
    np.testing.assert_allclose(model.train_coefficients.sum(axis=0), 0.0, atol=1e-8)
    np.testing.assert_allclose(model.project(X), model.train_coefficients, atol=1e-8)


def test_numerical_zero_eigenvalues_are_dropped():
    rng = np.random.default_rng(3)
    base = rng.standard_normal((3, 40))
    X = np.repeat(base, 4, axis=0)                     # 12 images, only 3 distinct: rank 2 after the mean
    spec = ef.Preprocessing(size=(8, 5), intensity="none")
    model = ef.train(X, [f"p{i // 4}" for i in range(12)], spec, thresholds=False)
    assert model.eigenvalues.size == 2 and model.n_components == 2


def test_too_many_components_are_clipped_with_a_warning(small):
    X, labels, spec = small
    with pytest.warns(UserWarning, match="using"):
        model = ef.train(X, labels, spec, components=500, thresholds=False)
    assert model.n_components == model.eigenvalues.size


def test_variance_fraction_chooses_the_smallest_sufficient_k(small):
    X, labels, spec = small
    model = ef.train(X, labels, spec, variance=0.8, thresholds=False)
    fractions = np.cumsum(model.eigenvalues) / model.eigenvalues.sum()
    k = model.n_components
    assert fractions[k - 1] >= 0.8 - 1e-12 and (k == 1 or fractions[k - 2] < 0.8)


def test_training_rejects_too_few_images_and_wrong_sizes(small):
    X, labels, spec = small
    with pytest.raises(InputError, match="at least two"):
        ef.train(X[:1], labels[:1], spec)
    with pytest.raises(InputError, match="vectors"):
        ef.train(X[:, :10], labels, spec)


# ---------------------------------------------------------------------------- thresholds

def _brute_force_heldout(X, labels, K):
    """Retrain without each image in turn: its face-space distance and nearest-class-mean distance."""
    spec = ef.Preprocessing(size=(12, 14))
    fs, dist = [], []
    for i in range(len(labels)):
        keep = [j for j in range(len(labels)) if j != i]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m = ef.train(X[keep], [labels[j] for j in keep], spec, components=K, thresholds=False)
        fs.append(m.face_space_distance(X[i:i + 1])[0])
        dist.append(ef.class_distances(m, X[i:i + 1])[0].min())
    return np.array(fs), np.array(dist)


def test_leave_one_out_distances_equal_a_brute_force_retraining(small):
    X, labels, spec = small
    model = ef.train(X, labels, spec, components=6)
    fs, dist = _brute_force_heldout(X, labels, 6)
    np.testing.assert_allclose(model.heldout_face_space, fs, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(model.heldout_distances["mean-l2"], dist, rtol=1e-6, atol=1e-8)
    assert model.face_space_threshold == pytest.approx(np.percentile(fs, ef.DEFAULT_PERCENTILE), rel=1e-6)


def test_folds_instead_of_leave_one_out_for_large_galleries(small):
    # interleaved folds (image i in fold i % 5), every distance, against retraining per fold
    X, labels, spec = small
    model = ef.train(X, labels, spec, components=6, max_folds=5)
    assert np.all(np.isfinite(model.heldout_face_space))
    fold_of = np.arange(len(labels)) % 5
    for f in range(5):
        out, keep = np.flatnonzero(fold_of == f), np.flatnonzero(fold_of != f)
        m = ef.train(X[keep], [labels[j] for j in keep], spec, components=6, thresholds=False)
        np.testing.assert_allclose(model.heldout_face_space[out], m.face_space_distance(X[out]), rtol=1e-6)
        for method in ef.METHODS:
            for metric in ef.METRICS:
                d = ef.class_distances(m, X[out], method, metric).min(axis=1)
                np.testing.assert_allclose(model.heldout_distances[f"{method}-{metric}"][out], d, rtol=1e-6)


def test_set_thresholds_percentile_100_accepts_every_held_out_image(small):
    X, labels, spec = small
    model = ef.set_thresholds(ef.train(X, labels, spec), 100.0)
    assert model.face_space_threshold == pytest.approx(np.nanmax(model.heldout_face_space))
    lower = ef.set_thresholds(ef.train(X, labels, spec), 50.0)
    assert lower.face_space_threshold < model.face_space_threshold


# ---------------------------------------------------------------------------- recognition

def test_recognition_distances_match_a_direct_computation(small):
    X, labels, spec = small
    model = ef.train(X, labels, spec, components=8)
    rng = np.random.default_rng(5)
    probes = X[::3] + 0.2 * rng.standard_normal(X[::3].shape)
    # plain PCA by an SVD of the centred training vectors (not the model's Gram route): the
    # coefficients agree up to each axis's sign, which no distance sees
    basis = np.linalg.svd(X - X.mean(axis=0), full_matrices=False)[2][:8]
    w = (probes - X.mean(axis=0)) @ basis.T
    train_w = (X - X.mean(axis=0)) @ basis.T
    names = list(dict.fromkeys(labels))
    means = np.stack([train_w[[l == name for l in labels]].mean(axis=0) for name in names])
    for metric, norm in (("l2", 2), ("l1", 1)):
        results = ef.recognise(model, probes, metric=metric)
        for r, wi in zip(results, w):
            d = np.linalg.norm(means - wi, ord=norm, axis=1)
            assert r.nearest == names[int(np.argmin(d))]
            assert r.distance == pytest.approx(d.min())
            assert [t[0] for t in r.top] == [names[i] for i in np.argsort(d)[:3]]
    nn = ef.recognise(model, probes, method="nearest")
    for r, wi in zip(nn, w):
        d = np.linalg.norm(train_w - wi, axis=1)
        assert r.nearest == labels[int(np.argmin(d))] and r.distance == pytest.approx(d.min())
    # the face-space gate: the distance of the z-scored probe from the PCA (same K) of the
    # z-scored training vectors
    zscore = lambda V: (V - V.mean(1, keepdims=True)) / V.std(1, keepdims=True)
    Z = zscore(X)
    gate = np.linalg.svd(Z - Z.mean(axis=0), full_matrices=False)[2][:8]
    centred = zscore(probes) - Z.mean(axis=0)
    expected = np.linalg.norm(centred - (centred @ gate.T) @ gate, axis=1)
    np.testing.assert_allclose([r.face_space_distance for r in results], expected, rtol=1e-8)
    np.testing.assert_allclose(model.face_space_distance(probes), expected, rtol=1e-8)


def test_noise_is_unknown_and_new_images_of_known_people_are_known():
    images, labels = _random_faces(per_person=10)
    spec = ef.Preprocessing(size=(12, 14))
    X = ef.preprocess_many(images, spec)
    train, probe = np.arange(len(labels)) % 10 < 5, np.arange(len(labels)) % 10 >= 5
    model = ef.train(X[train], [l for l, t in zip(labels, train) if t], spec, components=8)
    results = ef.recognise(model, X[probe])
    assert np.mean([r.known for r in results]) >= 0.8
    assert all(r.nearest == l for r, l in zip(results, [l for l, p in zip(labels, probe) if p]))
    noise = ef.preprocess_many(np.random.default_rng(9).random((5, 14, 12)), spec)
    verdicts = ef.recognise(model, noise)
    assert not any(r.known for r in verdicts) and all(r.label is None for r in verdicts)


# ---------------------------------------------------------------------------- files

def test_save_and_load_round_trip_without_pickle(small, tmp_path):
    X, labels, spec = small
    model = ef.train(X, labels, spec, components=7)
    path = tmp_path / "m.npz"
    ef.save(model, path)
    with np.load(path, allow_pickle=False) as data:
        assert str(data["format"]) == ef.FORMAT_NAME
    loaded = ef.load(path)
    assert loaded.preprocessing == spec
    np.testing.assert_array_equal(loaded.eigenfaces, model.eigenfaces)
    assert list(loaded.labels) == list(dict.fromkeys(labels))
    assert loaded.distance_thresholds == model.distance_thresholds
    a, b = ef.recognise(model, X[:3]), ef.recognise(loaded, X[:3])
    assert [(r.label, r.distance, r.known) for r in a] == [(r.label, r.distance, r.known) for r in b]


@pytest.mark.parametrize("content", ["text", "other-npz", "pickle", "single-array", "missing"])
def test_load_rejects_files_that_are_not_ours(tmp_path, content):
    path = tmp_path / "m.npz"
    if content == "text":
        path.write_text("hello\n")
    elif content == "other-npz":
        np.savez(path, a=np.arange(3))
    elif content == "pickle":
        np.savez(path, format=np.array([{"x": 1}], dtype=object))
    elif content == "single-array":
        np.save(tmp_path / "m.npy", np.arange(3))
        path = tmp_path / "m.npy"
    with pytest.raises(InputError) as info:
        ef.load(path)
    assert str(path) in str(info.value)


def test_a_truncated_model_is_rejected(small, tmp_path):
    X, labels, spec = small
    buffer = io.BytesIO()
    ef.save(ef.train(X, labels, spec, thresholds=False), buffer)
    path = tmp_path / "cut.npz"
    path.write_bytes(buffer.getvalue()[: len(buffer.getvalue()) // 2])
    with pytest.raises(InputError, match="not a FaceSynth eigenfaces model"):
        ef.load(path)


def test_pictures_have_the_stated_layout(small):
    X, labels, spec = small
    model = ef.train(X, labels, spec, thresholds=False)
    grid = ef.eigenface_grid(model, count=5, columns=3, gap=2)
    w, h = spec.size
    assert grid.shape == (2 * h + 2, 3 * w + 4)
    assert grid.min() >= 0.0 and grid.max() <= 1.0
    # The first tile is the mean face, stretched to [0, 1].
    mean = model.mean.reshape(h, w)
    np.testing.assert_allclose(grid[:h, :w], (mean - mean.min()) / (mean.max() - mean.min()))
    plot = ef.spectrum_plot(model.eigenvalues, model.n_components, size=(320, 200))
    assert plot.shape == (200, 320, 3) and plot.dtype == np.uint8
    blue = np.all(plot == (70, 110, 200), axis=2)
    # The first bar (largest eigenvalue) is the tallest, reaching the top of the plot area.
    cols = np.flatnonzero(blue.any(axis=0))
    assert blue[:, cols[0]].sum() >= blue[:, cols[-1]].sum()
