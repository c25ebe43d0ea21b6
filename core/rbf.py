"""Scattered-data interpolation of feature displacements over a whole mesh (radial basis functions).

Pighin et al. 1998, section 3.2, and the seed's slide "Interpolation": given feature points at
their generic positions p_i^0 (the centres) and at their fitted positions p_i, the displacement
u_i = p_i - p_i^0 of every feature is interpolated to every other point p by

    f(p) = sum_i c_i phi(|p - p_i^0|) + M p + t,      f(p_i^0) = u_i,

with the side conditions sum_i c_i = 0 and sum_i c_i (p_i^0)^T = 0 (12 equations for the 12
affine unknowns M, t; the slide swaps the labels "original" and "updated"). Per coordinate this
is the symmetric saddle-point system

    [ Phi  Q ] [ c ]   [ u ]
    [ Q^T  0 ] [ a ] = [ 0 ],     Phi_ij = phi(|p_i^0 - p_j^0|),  Q = [1, p^0],

which has a unique solution when phi is (conditionally) positive definite of order <= 2 and the
centres are not coplanar (Q has full column rank); at least 4 non-coplanar centres are needed.
Because of the side conditions, f reproduces any affine displacement field exactly.

Kernels (r = |p - p_i^0|, s = ``scale``):

==========================  =====================  ==========================================
``exponential`` (default)   exp(-r / s)            the seed's (Pighin used s = 64 model units)
``gaussian``                exp(-(r / s)^2)
``multiquadric``            sqrt(1 + (r / s)^2)
``inverse_multiquadric``    1 / sqrt(1 + (r / s)^2)
``linear``                  r                      biharmonic spline in 3D (scale-free)
``thin_plate``              r^2 log r              scipy's ``thin_plate_spline`` (scale-free)
``cubic``                   r^3                    triharmonic spline in 3D (scale-free)
==========================  =====================  ==========================================

The scale-free kernels ignore ``scale``: with the side conditions a change of units only scales
the coefficients or adds a constant that the affine part absorbs. In 3D the polyharmonic
splines proper are r and r^3; r^2 log r is offered to match
``scipy.interpolate.RBFInterpolator(kernel="thin_plate_spline")``. ``default_scale`` documents
the default s; ``bench/rbf.py`` measures every kernel on real ICT heads.

Numerics: all coordinates are first shifted to the centres' centroid and divided by their
extent, so that the polynomial block is well scaled and the squared distances
|a|^2 + |b|^2 - 2 a.b, evaluated with one matrix product per chunk of points, lose little to
cancellation; they are clamped at zero, and for the kernels with a kink at r = 0 (exponential,
linear) the few entries within 1 % of the extent of a centre are recomputed from the exact
differences, so that the interpolant stays exact at and near the centres. 100k points cost a
handful of BLAS calls and array loops per chunk of 4096 rows (bounded memory); the system is
checked for coincident or coplanar centres and for its condition number before it is solved.

Examples
--------
>>> rng = np.random.default_rng(0)
>>> centres = rng.normal(size=(10, 3))
>>> warp = RBFWarp().fit(centres, 0.1 * centres @ np.diag([1.0, 2.0, 3.0]), kernel="thin_plate")
>>> bool(np.allclose(warp.displacement(np.ones((1, 3))), [[0.1, 0.2, 0.3]]))  # affine: exact
True
"""
import concurrent.futures
import os
import threading

import numpy as np

from .errors import InputError, report_progress

__all__ = ["KERNELS", "SCALED_KERNELS", "default_scale", "RBFWarp", "FixedCentresWarp", "deform", "deform_landmarks",
           "DEFAULT_KERNEL", "DEFAULT_SCALE_FACTOR", "SCALE_FACTORS"]

DEFAULT_KERNEL = "exponential"
#: ``default_scale`` = this factor times the diagonal of the centres' bounding box.
DEFAULT_SCALE_FACTOR = 0.5
#: Smaller factors for the kernels whose interpolation matrix grows ill-conditioned fast as
#: they widen (Gaussians and multiquadrics: the classic flat-limit trade-off).
#: (Chosen by the ICT identity-mode experiment recorded with ``bench/rbf.py``.)
SCALE_FACTORS = {"gaussian": 0.05, "multiquadric": 0.02, "inverse_multiquadric": 0.05}
#: Largest accepted condition number of the interpolation system.
MAX_CONDITION = 1e13

#: Squared normalised distance below which entries are recomputed from exact differences.
_EXACT_BELOW = 1e-4
#: Rows of points evaluated per chunk (chunk x K doubles of work space).
_CHUNK = 4096


# Each kernel takes squared distances r2 (overwritten), the scale s and a work array of the
# same shape, and returns phi (in r2 or in work): no allocation per chunk.

def _exponential(r2, s, work):
    np.sqrt(r2, out=r2)
    r2 *= -1.0 / s
    return np.exp(r2, out=r2)


def _gaussian(r2, s, work):
    r2 *= -1.0 / (s * s)
    return np.exp(r2, out=r2)


def _multiquadric(r2, s, work):
    r2 *= 1.0 / (s * s)
    r2 += 1.0
    return np.sqrt(r2, out=r2)


def _inverse_multiquadric(r2, s, work):
    q = _multiquadric(r2, s, work)
    return np.divide(1.0, q, out=q)


def _linear(r2, s, work):
    return np.sqrt(r2, out=r2)


def _thin_plate(r2, s, work):
    # r^2 log r = r2 log(r2) / 2; the constant factor 1/2 is left out (the coefficients absorb
    # it: the same interpolant, one pass fewer). 0 at r = 0.
    np.maximum(r2, 1e-300, out=r2)
    np.log(r2, out=work)
    work *= r2
    return work


def _cubic(r2, s, work):
    np.sqrt(r2, out=work)
    work *= r2
    return work


#: Kernel name -> phi evaluated on squared distances (in place), scale s.
KERNELS = {
    "exponential": _exponential,
    "gaussian": _gaussian,
    "multiquadric": _multiquadric,
    "inverse_multiquadric": _inverse_multiquadric,
    "linear": _linear,
    "thin_plate": _thin_plate,
    "cubic": _cubic,
}
#: Kernels whose shape depends on ``scale``.
SCALED_KERNELS = {"exponential", "gaussian", "multiquadric", "inverse_multiquadric"}
#: Kernels with a kink at r = 0 (phi linear in r there): rounding in a squared distance near 0
#: would show up as its square root, so those entries are recomputed exactly.
_KINKED = {"exponential", "linear"}


def default_scale(centres, kernel=DEFAULT_KERNEL):
    """The default kernel scale s: half the diagonal of the centres' bounding box.

    For ``gaussian`` and the multiquadrics, which grow ill-conditioned when wide, a smaller
    fraction (``SCALE_FACTORS``). The exponential's accuracy on real heads saturates from about
    this width on (its wide limit is the biharmonic spline ``linear``); narrower, it turns into
    bumps around each feature.

    Pighin et al. used exp(-r / 64) on a model of unstated size, so the scale is tied to the
    features' own extent instead. For 99 features on the ICT head (68 landmarks and 31 more
    face-area vertices, spanning about 17 x 29 x 16 cm) it is about 19 cm. ``bench/rbf.py`` measures how well it predicts a real head's other
    vertices against other choices.

    >>> default_scale(np.array([[0.0, 0, 0], [3, 4, 0], [0, 0, 12]]))
    6.5
    """
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    factor = SCALE_FACTORS.get(kernel, DEFAULT_SCALE_FACTOR)
    return float(factor * np.linalg.norm(centres.max(axis=0) - centres.min(axis=0)))


def _names_of(names, i):
    return repr(names[i]) if names is not None else f"#{i}"


class RBFWarp:
    """A fitted RBF displacement field f (module docstring).

    Attributes (after ``fit``)
    --------------------------
    centres : (K, 3) the p_i^0;  kernel : str;  scale : float (the s used, in mesh units)
    coefficients : (K, 3) the c_i;  M : (3, 3), t : (3,) the affine part f_aff(p) = M p + t
    """

    def fit(self, centres, displacements, kernel=DEFAULT_KERNEL, scale=None, *, names=None, source=None):
        """Solve for c_i, M, t so that f(p_i^0) = u_i under the side conditions.

        Parameters
        ----------
        centres : (K, 3) array
            Feature positions on the generic mesh, p_i^0.
        displacements : (K, 3) array
            u_i = p_i - p_i^0.
        kernel : str
            A key of ``KERNELS``.
        scale : float, optional
            s for the scaled kernels, in the centres' units; default ``default_scale(centres)``.
        names, source : optional
            Feature names and a file name, only to make error messages specific.

        Raises
        ------
        InputError
            Fewer than 4 centres, NaN/inf, coincident centres, all centres coplanar or
            collinear, an unknown kernel or a non-positive scale.
        """
        if kernel not in KERNELS:
            raise InputError(f"unknown RBF kernel {kernel!r}; expected one of {', '.join(sorted(KERNELS))}",
                             source)
        P = np.asarray(centres, dtype=np.float64)
        U = np.asarray(displacements, dtype=np.float64)
        if P.ndim != 2 or P.shape[1] != 3 or U.shape != P.shape:
            raise ValueError(f"centres and displacements must both be (K, 3), got {P.shape} and {U.shape}")
        K = len(P)
        if K < 4:
            raise InputError(f"the deformation needs at least 4 non-coplanar feature points, got {K}", source)
        for what, array in (("position", P), ("displacement", U)):
            bad = ~np.all(np.isfinite(array), axis=1)
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise InputError(f"feature {_names_of(names, i)}: {what} is not finite", source)
        centroid = P.mean(axis=0)
        extent = float(np.linalg.norm(P.max(axis=0) - P.min(axis=0)))
        if extent == 0.0:
            raise InputError(f"all {K} feature points coincide", source)
        Pn = (P - centroid) / extent
        sv = np.linalg.svd(Pn - Pn.mean(axis=0), compute_uv=False)
        if sv[1] < 1e-9 * sv[0]:
            raise InputError(f"the {K} feature points are collinear: the deformation needs at least 4 "
                             "non-coplanar ones", source)
        if sv[2] < 1e-9 * sv[0]:
            raise InputError(f"the {K} feature points are coplanar: the deformation needs at least 4 "
                             "non-coplanar ones", source)
        sq = np.einsum("ij,ij->i", Pn, Pn)
        r2 = Pn @ Pn.T
        r2 *= -2.0
        r2 += sq[:, None]
        r2 += sq[None, :]
        np.maximum(r2, 0.0, out=r2)
        close = np.nonzero(r2 < _EXACT_BELOW)       # includes the diagonal: recomputed as exact 0
        d = Pn[close[0]] - Pn[close[1]]
        r2[close] = np.einsum("ij,ij->i", d, d)
        np.fill_diagonal(r2, np.inf)
        i, j = np.unravel_index(int(np.argmin(r2)), r2.shape)
        if r2[i, j] < 1e-14:
            raise InputError(f"features {_names_of(names, min(i, j))} and {_names_of(names, max(i, j))} sit at "
                             "the same position: each feature needs its own point", source)
        np.fill_diagonal(r2, 0.0)
        s = default_scale(P, kernel) if scale is None else float(scale)
        if kernel in SCALED_KERNELS and (not np.isfinite(s) or s <= 0):
            raise InputError(f"the RBF scale must be a positive number, got {scale!r}", source)
        self.kernel, self.scale = kernel, s
        self._phi, self._s = KERNELS[kernel], s / extent
        self._centroid, self._extent = centroid, extent
        self._Pn = Pn
        # |x - p|^2 = [x, |x|^2, 1] . [-2 p, 1, |p|^2]: one matrix product per chunk.
        self._Pa = np.column_stack([-2.0 * Pn, np.ones(K), np.einsum("ij,ij->i", Pn, Pn)]).T.copy()

        A = np.zeros((K + 4, K + 4))
        A[:K, :K] = self._phi(r2, self._s, np.empty_like(r2))
        A[:K, K] = A[K, :K] = 1.0
        A[:K, K + 1:] = Pn
        A[K + 1:, :K] = Pn.T
        rhs = np.zeros((K + 4, 3))
        rhs[:K] = U
        # (an SVD: cheap for the ~100 features of a face; skipped beyond 1000 centres, where the
        # residual check below still catches a singular system)
        condition = np.linalg.cond(A) if K <= 1000 else 0.0
        if not condition < MAX_CONDITION:
            raise InputError(f"the interpolation system is ill-conditioned (condition number {condition:.1e}): "
                             "features nearly coincide, or the kernel is too wide; try a smaller scale or "
                             "another kernel", source)
        try:
            sol = np.linalg.solve(A, rhs)
        except np.linalg.LinAlgError:
            raise InputError("the feature points give a singular interpolation system (nearly coincident "
                             "or coplanar features?)", source) from None
        residual = np.abs(A @ sol - rhs).max()
        if not np.all(np.isfinite(sol)) or residual > 1e-6 * max(1.0, np.abs(U).max()):
            raise InputError("the interpolation system is too ill-conditioned for these feature points "
                             f"(residual {residual:.2g}); try another kernel or scale", source)
        self._A = A                    # kept for ``FixedCentresWarp`` (same centres, new displacements)
        self._coef = sol[:K]
        self._poly = sol[K:]           # rows: constant, then x, y, z of normalised coordinates
        self.centres = P.copy()
        self.coefficients = self._coef
        # f_aff(p) = a0 + A1^T (p - centroid) / extent = M p + t.
        self.M = self._poly[1:].T / extent
        self.t = self._poly[0] - self.M @ centroid
        return self

    def _kernel_block(self, Xn, Xa, r2, work):
        """phi(|x - p_i|) for the rows of Xn (normalised), using the work arrays given."""
        Xa[:, :3] = Xn
        np.einsum("ij,ij->i", Xn, Xn, out=Xa[:, 3])
        Xa[:, 4] = 1.0
        np.matmul(Xa, self._Pa, out=r2)
        np.maximum(r2, 0.0, out=r2)
        if self.kernel in _KINKED:
            close = np.nonzero(r2 < _EXACT_BELOW)
            if len(close[0]):
                d = Xn[close[0]] - self._Pn[close[1]]
                r2[close] = np.einsum("ij,ij->i", d, d)
        return self._phi(r2, self._s, work)

    def displacement(self, points, progress=None, workers=None):
        """f(p) for points (N, 3) -> (N, 3), in chunks of a few thousand rows.

        ``workers`` > 1 threads evaluate chunks side by side (numpy releases the GIL in its
        array loops); the default 1 keeps to the calling thread, which is what the benchmark
        compares with scipy. The progress callback is only ever called from the calling thread.
        """
        X = np.asarray(points, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != 3:
            raise ValueError(f"points must be (N, 3), got {X.shape}")
        out = np.empty_like(X)
        n = len(X)
        starts = list(range(0, n, _CHUNK))
        workers = max(1, min(int(workers or 1), len(starts), 4 * (os.cpu_count() or 1)))
        rows, K = min(n, _CHUNK), len(self._Pn)
        local = threading.local()

        def chunk(start):
            if not hasattr(local, "work"):
                local.work = (np.empty((rows, 5)), np.empty((rows, K)), np.empty((rows, K)))
            Xa, r2, work = local.work
            stop = min(n, start + _CHUNK)
            m = stop - start
            Xn = (X[start:stop] - self._centroid) / self._extent
            block = self._kernel_block(Xn, Xa[:m], r2[:m], work[:m])
            res = block @ self._coef
            res += self._poly[0]
            res += Xn @ self._poly[1:]
            out[start:stop] = res
            return stop

        if workers == 1:
            for start in starts:
                report_progress(progress, chunk(start) / n, "deforming")
            return out
        with concurrent.futures.ThreadPoolExecutor(workers) as pool:
            futures = [pool.submit(chunk, start) for start in starts]
            try:
                for future in futures:
                    report_progress(progress, future.result() / n, "deforming")
            except BaseException:
                for future in futures:
                    future.cancel()
                raise
        return out

    def __call__(self, points, progress=None):
        """The warped points p + f(p)."""
        X = np.asarray(points, dtype=np.float64)
        return X + self.displacement(X, progress)


class FixedCentresWarp:
    """RBF warps that keep their centres while their displacements change (a warm refit).

    The system matrix A of ``RBFWarp.fit`` depends on the centres, the kernel and the scale only;
    the displacements u_i enter the right-hand side alone. So A is checked and inverted once
    (K + 4 is about a hundred: a new solution is then one small product, with no LAPACK call
    whose thread start-up would cost more than the product; its residual is checked, and an LU
    solve (scipy.linalg.lu_factor, also kept) takes over where it is not small), and for a fixed
    set of points to move (a mesh's vertices) the rows
    [phi(|x - p_i^0|), 1, x_n] of the interpolant are kept: a new field is then one small solve
    (K + 4 unknowns per coordinate) and one (V, K + 4) x (K + 4, 3) product, instead of the
    kernel evaluation over V x K distances. The result is ``RBFWarp``'s up to rounding.

    Parameters
    ----------
    centres : (K, 3) array
    kernel, scale, names, source :
        As ``RBFWarp.fit`` (which checks the centres the same way).
    """

    def __init__(self, centres, kernel=DEFAULT_KERNEL, scale=None, *, names=None, source=None):
        from scipy.linalg import lu_factor

        self.centres = np.array(centres, dtype=np.float64)
        self.kernel, self.requested_scale = kernel, scale
        self._warp = RBFWarp().fit(self.centres, np.zeros_like(self.centres), kernel, scale, names=names,
                                   source=source)
        self._lu = lu_factor(self._warp._A)
        self._inverse = np.linalg.inv(self._warp._A)
        self._source = source
        self._rows = {}

    def matches(self, centres, kernel, scale):
        """Whether this warp serves these centres, kernel and requested scale."""
        centres = np.asarray(centres, dtype=np.float64)
        return (kernel == self.kernel and scale == self.requested_scale and centres.shape == self.centres.shape
                and np.array_equal(centres, self.centres))

    def solve(self, displacements):
        """The (K + 4, 3) solution [c; a] of the interpolation system for displacements u (K, 3)."""
        from scipy.linalg import lu_solve

        U = np.asarray(displacements, dtype=np.float64)
        if not np.all(np.isfinite(U)):
            raise InputError("a feature displacement is not finite", self._source)
        rhs = np.zeros((len(U) + 4, 3))
        rhs[:len(U)] = U
        sol = self._inverse @ rhs
        # the same acceptance as RBFWarp.fit's, far below it in practice (~1e-15 relative)
        if np.abs(self._warp._A @ sol - rhs).max() > 1e-9 * max(1.0, np.abs(U).max()):
            sol = lu_solve(self._lu, rhs, check_finite=False)  # U checked above; A was checked by fit
        return sol

    def rows(self, points):
        """(n, K + 4) rows [phi(|x - p_i^0|), 1, x_n] of the interpolant at points (n, 3)."""
        w = self._warp
        X = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        K = len(w._Pn)
        out = np.empty((len(X), K + 4))
        for start in range(0, len(X), _CHUNK):
            stop = min(len(X), start + _CHUNK)
            m = stop - start
            Xn = (X[start:stop] - w._centroid) / w._extent
            out[start:stop, :K] = w._kernel_block(Xn, np.empty((m, 5)), np.empty((m, K)), np.empty((m, K)))
            out[start:stop, K] = 1.0
            out[start:stop, K + 1:] = Xn
        return out

    def displacement(self, points, displacements, key=None):
        """f(x) at points (n, 3) for the centres' displacements (K, 3).

        With ``key`` (any hashable) the rows of ``points`` are kept under it and reused when the
        same key comes again (the caller promises the same points).
        """
        sol = self.solve(displacements)
        if key is None:
            return self.rows(points) @ sol
        rows = self._rows.get(key)
        if rows is None:
            rows = self._rows[key] = self.rows(points)
        return rows @ sol


def deform(vertices, centres, targets, kernel=DEFAULT_KERNEL, scale=None, *, names=None, source=None,
           progress=None):
    """Move every vertex by the RBF field taking each centre p_i^0 to its target p_i.

    Parameters
    ----------
    vertices : (N, 3) array
    centres : (K, 3) array, the features' positions on the mesh (p_i^0)
    targets : (K, 3) array, where they should go (p_i)

    Returns
    -------
    (N, 3) ndarray: vertices + f(vertices).
    """
    centres = np.asarray(centres, dtype=np.float64)
    warp = RBFWarp().fit(centres, np.asarray(targets, dtype=np.float64) - centres, kernel, scale,
                         names=names, source=source)
    return warp(vertices, progress)


def deform_landmarks(vertices, landmarks, targets, kernel=DEFAULT_KERNEL, scale=None, *, source=None,
                     progress=None, anchors=None):
    """Deform a mesh so that its landmark vertices land on named target positions.

    Parameters
    ----------
    vertices : (N, 3) array
    landmarks : dict name -> vertex index (landmarks.json)
    targets : dict name -> (3,) target position (a targets file or a cameras.json's points3d)
    anchors : callable (vertices, centres) -> vertex indices, optional
        Vertices held where they are: centres of the same RBF with zero displacement (an
        expression's static anchors, ``core.expression.static_anchors``). ``scale`` None is then
        still ``default_scale`` of the features alone, the kernel they would have without them.

    Returns
    -------
    new_vertices : (N, 3) ndarray
        The deformed mesh; the landmark vertices of the used features are set to their targets
        exactly (the interpolant already puts them there up to rounding).
    used : list of str
        The features in both ``landmarks`` and ``targets`` (the centres), in landmarks order.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    used = [name for name in landmarks if name in targets]
    if len(used) < 4:
        raise InputError(f"the deformation needs at least 4 features with both a landmark and a target, "
                         f"found {len(used)}" + (f" ({', '.join(map(repr, used))})" if used else ""), source)
    index = np.array([landmarks[name] for name in used], dtype=np.int64)
    if index.max() >= len(vertices) or index.min() < 0:
        bad = used[int(np.argmax((index >= len(vertices)) | (index < 0)))]
        raise InputError(f"landmark {bad!r}: vertex index {landmarks[bad]} outside 0..{len(vertices) - 1}", source)
    centres = vertices[index]
    goal = np.array([np.asarray(targets[name], dtype=np.float64).reshape(3) for name in used])
    held = np.zeros(0, dtype=np.int64) if anchors is None else np.setdiff1d(anchors(vertices, centres), index)
    if len(held):
        scale = default_scale(centres, kernel) if scale is None else scale
        centres, goal_all = np.vstack([centres, vertices[held]]), np.vstack([goal, vertices[held]])
        names = used + [f"static vertex {i}" for i in held]
    else:
        goal_all, names = goal, used
    out = deform(vertices, centres, goal_all, kernel, scale, names=names, source=source, progress=progress)
    out[index] = goal
    out[held] = vertices[held]
    return out, used
