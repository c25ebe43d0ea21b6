"""Similarity transforms (rotation, translation, uniform scale) between point sets.

Used to fix the gauge of a fit: the seven degrees of freedom (rotation, translation, scale) that
photographs alone cannot determine are chosen so that the fitted initial features lie as close as
possible to the generic mesh's own positions of them (issue 3, "Gauge").
"""
import numpy as np


def umeyama(source, target, with_scale=True, weights=None):
    """Least-squares similarity mapping ``source`` onto ``target``.

    Finds (scale c, rotation Q, translation d) minimising sum_i w_i |c Q a_i + d - b_i|^2
    (Umeyama, "Least-squares estimation of transformation parameters between two point
    patterns", PAMI 1991): with the sets centred on their (weighted) means, A, B, and the SVD
    B^T W A / sum w = U S V^T, Q = U D V^T with D = diag(1, 1, det(U V^T)),
    c = trace(S D) / var(A), d = mean(b) - c Q mean(a).

    Parameters
    ----------
    source, target : (N, 3) array_like
        Corresponding points, N >= 3 and not all collinear.
    with_scale : bool
        False fixes c = 1 (a rigid motion).
    weights : (N,) array_like of w_i >= 0, sum > 0, or None (all 1)

    Returns
    -------
    c : float
    Q : (3, 3) ndarray, a proper rotation
    d : (3,) ndarray

    Examples
    --------
    >>> a = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> c, Q, d = umeyama(a, 2.0 * a + 1.0)
    >>> round(c, 6), np.allclose(Q, np.eye(3)), np.allclose(d, 1.0)
    (2.0, True, True)
    """
    a = np.asarray(source, dtype=np.float64)
    b = np.asarray(target, dtype=np.float64)
    w = np.ones(len(a)) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    mean_a, mean_b = w @ a, w @ b
    A, B = a - mean_a, b - mean_b
    var_a = float(w @ (A * A).sum(axis=1))
    U, S, Vt = np.linalg.svd((B * w[:, None]).T @ A)
    D = np.ones(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2] = -1.0
    Q = (U * D) @ Vt
    c = float((S * D).sum() / var_a) if (with_scale and var_a > 0) else 1.0
    d = mean_b - c * Q @ mean_a
    return c, Q, d


def apply_similarity(points, c, Q, d):
    """c Q p + d for each row p of ``points`` (N, 3)."""
    return c * np.asarray(points, dtype=np.float64) @ Q.T + d


def transform_camera(R, t, c, Q, d):
    """The camera (R', t') that sees the transformed world p' = c Q p + d as (R, t) saw p.

    x_c = R p + t = R Q^T (p' - d) / c + t, and scaling camera coordinates by c changes no
    projection, so R' = R Q^T and t' = c t - R' d.
    """
    R2 = np.asarray(R) @ Q.T
    return R2, c * np.asarray(t) - R2 @ d
