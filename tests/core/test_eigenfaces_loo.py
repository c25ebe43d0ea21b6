"""The leave-one-out thresholds' fast path (core.eigenfaces._loo_face_spaces) against retraining.

Each fold's eigenpairs come from a rank-one downdate of the full PCA: the secular equation for
K up to 90 % of the spectrum (SECULAR_MAX_FRACTION), batched ``eigvalsh`` beyond, a checked closed form for the
eigenvectors, and the old batched ``eigh`` for folds failing the check. Every branch is compared
with retraining without the held-out image (an independent path: ``train`` on n - 1 images).
"""
import warnings

import numpy as np
import pytest

from core import eigenfaces as ef

from test_eigenfaces import _random_faces


def _gallery(duplicate=False):
    images, labels = _random_faces()                 # 4 people x 5 images, 12 x 14: n = 20, 19 eigenfaces
    if duplicate:                                    # an image twice: held out, it lies in the rest's span
        images, labels = images + [images[3]], labels + [labels[3]]
    spec = ef.Preprocessing(size=(12, 14))
    return ef.preprocess_many(images, spec), labels, spec


def _retrained(X, labels, spec, K):
    """Each image's face-space distance and four class distances from a model trained without it."""
    n = len(labels)
    face_space, distances = np.empty(n), {key: np.empty(n) for key in ef.THRESHOLD_KEYS}
    for i in range(n):
        keep = [j for j in range(n) if j != i]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m = ef.train(X[keep], [labels[j] for j in keep], spec, components=K, thresholds=False)
        face_space[i] = m.face_space_distance(X[i:i + 1])[0]
        for method in ef.METHODS:
            for metric in ef.METRICS:
                distances[f"{method}-{metric}"][i] = ef.class_distances(m, X[i:i + 1], method, metric)[0].min()
    return face_space, distances


def _worst_error(model, face_space, distances):
    """Largest difference over every held-out distance, relative to that distance's largest value."""
    worst = np.max(np.abs(model.heldout_face_space - face_space)) / face_space.max()
    for key in ef.THRESHOLD_KEYS:
        worst = max(worst, np.max(np.abs(model.heldout_distances[key] - distances[key])) / distances[key].max())
    return worst


# K = 3, 9 and 17 solve the secular equation (K <= 0.9 x 19), 18 and 19 use eigvalsh.
# Measured (numpy 1.26, x86-64): at most 7.8e-13 of each distance's scale, float rounding; the
# tolerance is 1e-11, not 1.5x that, so that the test does not hang on the last bits of a machine.
@pytest.mark.parametrize("K", [3, 9, 17, 18, 19])
def test_every_held_out_distance_equals_retraining_without_the_image(K, monkeypatch):
    X, labels, spec = _gallery()
    fallbacks = []
    fold_face_spaces = ef._fold_face_spaces
    monkeypatch.setattr(ef, "_fold_face_spaces", lambda *args: fallbacks.append(1) or fold_face_spaces(*args))
    model = ef.train(X, labels, spec, components=K)
    monkeypatch.undo()
    assert not fallbacks                                      # the fast path itself, no fold recomputed
    assert _worst_error(model, *_retrained(X, labels, spec, K)) < 1e-11


# A duplicated image held out is in the rest's face space and at distance 0 from its copy: those
# distances are square roots of cancelled sums, sqrt(eps) of the scale in any path (measured
# 3.4e-7 here, 1.0e-7 by the old eigh path).
@pytest.mark.parametrize("K", [3, 19])
def test_a_duplicated_image_is_held_out_as_retraining_does(K):
    X, labels, spec = _gallery(duplicate=True)
    model = ef.train(X, labels, spec, components=K)
    assert _worst_error(model, *_retrained(X, labels, spec, K)) < 5e-7


def test_folds_failing_the_eigenvector_check_are_computed_again(monkeypatch):
    # eigenvalues off by a relative 1e-6 make the closed-form eigenvectors fail the check in every
    # fold: all of them must then come from the batched eigh, and still equal retraining
    X, labels, spec = _gallery()
    exact = ef._secular_roots
    recomputed = []
    fold_face_spaces = ef._fold_face_spaces

    def perturbed(values, w, rho, k):
        mu, _ = exact(values, w, rho, k)
        mu = mu * (1.0 + 1e-6)
        return mu, values[None, :, None] - mu[:, None, :]

    def counted(gram, out, rest, K, tol_scale):
        recomputed.append(len(out))
        return fold_face_spaces(gram, out, rest, K, tol_scale)

    monkeypatch.setattr(ef, "_secular_roots", perturbed)
    monkeypatch.setattr(ef, "_fold_face_spaces", counted)
    model = ef.train(X, labels, spec, components=5)
    assert recomputed == [len(labels), len(labels)]          # the gate's folds, then recognition's
    monkeypatch.undo()
    assert _worst_error(model, *_retrained(X, labels, spec, 5)) < 1e-11
