"""Eigenfaces: train on a gallery of face images and recognise who a new image shows.

The second system of the seed (slides "Face Recognition" to "MATLAB Program"; Turk and Pentland,
"Eigenfaces for Recognition", J. Cognitive Neuroscience 3(1), 1991). Arrays in, arrays out:
reading image files is :mod:`core.gallery`'s job (Pillow at the command-line edge; ``bpy``
inside Blender).

Preprocessing (:class:`Preprocessing`, :func:`preprocess`)
    An image (H, W) grey or (H, W, 3|4) colour, values in [0, 1], is turned to grey with the
    ITU-R 601 luma weights (0.299, 0.587, 0.114; what Pillow's ``convert("L")`` uses), then
    brought to the model's size (width, height):

    * without eye points: cropped about its centre to the model's aspect ratio (the longer
      side is cut, nothing is stretched), then resized with an area-weighted (antialiased)
      triangle filter;
    * with two eye points: warped by the similarity transform (rotation, uniform scale,
      shift) that puts the eyes at fixed places of the output (by default 30 % and 70 % of
      the width, 40 % of the height; the eye further left in the image goes left), with a
      Gaussian prefilter when it shrinks.

    The image is flattened row by row to the vector u = (I(1,1), ..., I(1,N), I(2,1), ...,
    I(M,N))^T (seed), its grey levels kept (``intensity="none"``, the default: recognition is
    plain PCA, the seed's method) or normalised per image (``"zscore"``: mean 0 and standard
    deviation 1 over the image). The face-space gate (below) z-scores every image whatever
    ``intensity`` says (``gate_intensity="zscore"``): raw distances from face space favour flat,
    low-contrast images, so a gate on raw vectors lets more non-faces through. The default
    recognition used to z-score too; on a 26-class gallery that cost accuracy against plain
    PCA (issue 10; ``docs/benchmarks.md``).

Training (:func:`train`)
    With the n training vectors u_j and their mean psi, A = [u_1 - psi, ..., u_n - psi]
    (D x n). The eigenvectors f of the large matrix L = A A^T are found through the small matrix
    C = A^T A (n x n): if C l = lambda l then L (A l) = lambda (A l) (seed, slide after "L is a
    large matrix"; the slides misprint this as "L(Aa) = L(Aa)" and call them "eigenvectors of
    A"). ``numpy.linalg.eigh`` gives the eigenpairs of C in ascending order; they are sorted
    descending, eigenvalues at numerical zero (below ``max(D, n) * eps * lambda_max``) are
    dropped, and at most n - 1 remain, because subtracting the mean removes one dimension.
    The eigenfaces are e_i = A l_i / sqrt(lambda_i), of unit length since
    ||A l_i||^2 = l_i^T C l_i = lambda_i. The seed's MATLAB program forms C from A without
    subtracting the mean (and uses ``A * vectorC`` without the 1/sqrt(lambda) scaling); here the
    mean is subtracted, as in Turk and Pentland. The eigendecomposition of C is used (not an
    SVD of A: equivalent, slower for D >> n). The K most significant eigenfaces are kept: K
    given (clipped, with a warning, to the number that exist) or the smallest K whose
    eigenvalues hold a given fraction of the variance.

Recognition (:func:`recognise`)
    The coefficient vector is w = E^T (u - psi) (seed: a_i = u^T f_i, with the mean subtracted).
    The image is given the label of the nearest class mean of the training coefficients (the
    seed's default; L2 distance, L1 as an option: the seed's MATLAB uses ``norm(., 1)``) or,
    as an option, of the nearest training image. The distance from face space is
    ||(u - psi) - E w||, how far the image is from its reconstruction.

Unknown images (thresholds)
    An image is *unknown* when its distance from face space, or its distance to the nearest
    class, exceeds a threshold. The distance from face space is measured in the gate's own face
    space: the same PCA (same K) of the training images z-scored per image, when
    ``gate_intensity`` differs from ``intensity``; else in the recognition face space. Each
    threshold is derived from the training gallery by leave-one-out: each
    training image is left out in turn (in galleries of more than ``max_folds`` = 50 images, each
    of 50 interleaved folds instead, which keeps the cost near 50 small eigendecompositions), the eigenfaces are recomputed from the others
    (with the same K), and the held-out image's distance from that face space and its distance
    to the nearest class of the others (its own class mean computed without it) are measured,
    exactly as recognition would measure a new image. The thresholds are the ``percentile``
    (default 97.5) of those held-out distances; the distances themselves are kept in the
    model, so that another percentile can be chosen later (:func:`set_thresholds`).
    An image of one grey level (no contrast at all once preprocessed) is unknown whatever its
    distances: it is no face, and the z-scored gate would make it the zero vector, whose
    distance from face space (that of the mean face) passes the gate.
    A training image itself (its coefficients those of a training image, to 1e-6 of the
    gallery's spread) is its own person, and needs only the face-space gate. The thresholds are
    those of images held out; an image in the training set has coefficients of its own that the
    held-out face spaces project away, so its distance to its class mean can exceed theirs: 11
    of ORL's 100 images came back unknown with every eigenface, 7 with 20, and with 20 the
    class-mean rule gave one of them another person.
    The leave-one-out models come cheaply from the full model: leaving image o out is a rank-one
    downdate of the scatter matrix (S - n/(n-1) a_o a_o^T), diagonal plus rank one in the full
    face space's coordinates, so each fold needs only its K largest eigenvalues (roots of a
    secular equation, or a batched ``eigvalsh`` when K is nearly the whole spectrum) and its
    eigenvectors follow in closed form, checked, with a batched ``eigh`` of the fold's Gram
    matrix for any fold failing the check and for folds of several images (issue 10).

Example
-------
>>> rng = np.random.default_rng(0)
>>> images = rng.random((6, 12, 10))
>>> spec = Preprocessing(size=(10, 12))
>>> X = preprocess_many(images, spec)
>>> model = train(X, ["a", "a", "a", "b", "b", "b"], spec, components=3)
>>> model.n_components
3
>>> recognise(model, X[:1])[0].nearest
'a'
"""
from dataclasses import dataclass, field
import warnings

import numpy as np

from .errors import InputError

FORMAT_NAME = "facesynth-eigenfaces"
#: A preprocessed image whose values span at most this is flat (one grey level; resampling a
#: constant image leaves rounding of about 1e-16; one 8-bit grey level is 0.0039, z-scored 1).
FLAT_RANGE = 1e-9
#: Coefficients within this fraction of the gallery's spread (the root of the eigenvalues' sum)
#: of a training image's are that image (on ORL its coefficients come back within 4e-15 of those stored).
TRAINING_IMAGE_MATCH = 1e-6
FORMAT_VERSION = 2          # 2: the face-space gate's own mean and eigenfaces (1 still reads)
LUMA = (0.299, 0.587, 0.114)
INTENSITY_MODES = ("zscore", "none")
METRICS = ("l2", "l1")
METHODS = ("mean", "nearest")
THRESHOLD_KEYS = tuple(f"{method}-{metric}" for method in METHODS for metric in METRICS)
DEFAULT_EYES = ((0.30, 0.40), (0.70, 0.40))
DEFAULT_PERCENTILE = 97.5
MAX_SIDE = 128
SECULAR_MAX_FRACTION = 0.9   # leave-one-out: secular equation while K <= this fraction of the spectrum, else eigvalsh


# --------------------------------------------------------------------------------------------
# Preprocessing


@dataclass(frozen=True)
class Preprocessing:
    """How images are brought to vectors; stored in the model, applied again at recognition.

    Attributes
    ----------
    size : (int, int)
        (width, height) of the vectors' images.
    intensity : str
        What recognition compares: ``"none"`` (grey levels, plain PCA; default) or ``"zscore"``
        (each image to mean 0, standard deviation 1).
    gate_intensity : str
        What the face-space gate (the distance from face space, rejecting non-faces) measures:
        ``"zscore"`` (default) or ``"none"``; a gate of its own when it differs from ``intensity``.
    eye_positions : ((x, y), (x, y))
        Where eye points, when given, are put, as fractions of width and height.
    alignment : str
        ``"eyes"`` when the training images were aligned by eye points (new images should then
        come with theirs), ``"crop"`` when they were cropped and resized.
    """

    size: tuple
    intensity: str = "none"
    eye_positions: tuple = DEFAULT_EYES
    alignment: str = "crop"
    gate_intensity: str = "zscore"

    def __post_init__(self):
        w, h = (int(v) for v in self.size)
        if w < 1 or h < 1:
            raise ValueError(f"size must be positive, got {self.size}")
        if self.intensity not in INTENSITY_MODES:
            raise ValueError(f"intensity must be one of {INTENSITY_MODES}, got {self.intensity!r}")
        if self.gate_intensity not in INTENSITY_MODES:
            raise ValueError(f"gate_intensity must be one of {INTENSITY_MODES}, got {self.gate_intensity!r}")
        if self.alignment not in ("crop", "eyes"):
            raise ValueError(f"alignment must be 'crop' or 'eyes', got {self.alignment!r}")
        object.__setattr__(self, "size", (w, h))
        object.__setattr__(self, "eye_positions", tuple(tuple(float(c) for c in p) for p in self.eye_positions))

    @property
    def n_pixels(self):
        return self.size[0] * self.size[1]

    @property
    def separate_gate(self):
        """Whether the face-space gate has a face space of its own (``gate_intensity`` differs)."""
        return self.gate_intensity != self.intensity


def default_size(width, height, max_side=MAX_SIDE):
    """The model size for a gallery whose first image is ``width`` x ``height``.

    The first image's own size, scaled down (aspect kept) so that its longer side is at most
    ``max_side`` pixels: ORL's 92 x 112 stays, a 320 x 243 Yale image becomes 128 x 97.

    >>> default_size(92, 112), default_size(320, 243)
    ((92, 112), (128, 97))
    """
    scale = min(1.0, max_side / max(width, height))
    return (max(1, int(round(width * scale))), max(1, int(round(height * scale))))


def to_grey(image):
    """(H, W) or (H, W, C) image -> (H, W) float64 grey with the ITU-R 601 luma weights.

    Two channels are read as grey + alpha, four as RGBA; alpha is ignored.

    >>> to_grey(np.ones((2, 3, 3))).shape
    (2, 3)
    """
    image = np.asarray(image, dtype=np.float64)
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] in (1, 2):
        return image[:, :, 0]
    if image.ndim == 3 and image.shape[2] in (3, 4):
        return image[:, :, :3] @ np.asarray(LUMA)
    raise ValueError(f"expected an (H, W) or (H, W, 1-4) image, got shape {image.shape}")


def _resample_matrix(n_in, n_out):
    """(n_out, n_in) weights of a triangle filter widened by the shrink factor (area-like)."""
    scale = n_in / n_out
    support = max(scale, 1.0)
    centres = (np.arange(n_out) + 0.5) * scale
    x = np.arange(n_in) + 0.5
    w = np.maximum(0.0, 1.0 - np.abs(x[None, :] - centres[:, None]) / support)
    empty = w.sum(axis=1) == 0
    if np.any(empty):  # enlarging by a lot: nearest input pixel
        w[empty, np.clip(np.floor(centres[empty]).astype(int), 0, n_in - 1)] = 1.0
    return w / w.sum(axis=1, keepdims=True)


def resize(grey, size):
    """Resize an (H, W) array to ``size`` = (width, height), antialiased, as two matrix products.

    >>> resize(np.ones((10, 20)), (5, 4)).shape
    (4, 5)
    """
    grey = np.asarray(grey, dtype=np.float64)
    w, h = size
    if grey.shape == (h, w):
        return grey.copy()
    return _resample_matrix(grey.shape[0], h) @ grey @ _resample_matrix(grey.shape[1], w).T


def centre_crop(grey, aspect):
    """Crop an (H, W) array about its centre to width / height = ``aspect`` (longer side cut)."""
    H, W = grey.shape
    if W > H * aspect:
        new_w = max(1, int(round(H * aspect)))
        x0 = (W - new_w) // 2
        return grey[:, x0:x0 + new_w]
    new_h = max(1, int(round(W / aspect)))
    y0 = (H - new_h) // 2
    return grey[y0:y0 + new_h, :]


def align_eyes(grey, eyes, size, eye_positions=DEFAULT_EYES):
    """Warp an (H, W) grey image so that two eye points land at ``eye_positions``.

    Parameters
    ----------
    grey : (H, W) array
    eyes : (2, 2) array
        The two eye points in pixel coordinates (FORMATS.md: origin top-left, pixel centres at
        +0.5), in any order: the one further left in the image goes to the left position.
    size : (width, height) of the output.
    eye_positions : the target places as fractions of (width, height).

    The similarity transform q = s R p + t through both point pairs is inverted to sample the
    input bilinearly at each output pixel centre (edges extend the border pixels).
    """
    from scipy import ndimage

    grey = np.asarray(grey, dtype=np.float64)
    eyes = np.asarray(eyes, dtype=np.float64).reshape(2, 2)
    eyes = eyes[np.argsort(eyes[:, 0], kind="stable")]
    w, h = size
    targets = np.asarray(eye_positions, dtype=np.float64) * [w, h]
    # Complex numbers make the similarity a + b z: z_out = a z_in + b.
    p = eyes[:, 0] + 1j * eyes[:, 1]
    q = targets[:, 0] + 1j * targets[:, 1]
    if abs(p[1] - p[0]) < 1e-9:
        raise ValueError("the two eye points coincide")
    a = (q[1] - q[0]) / (p[1] - p[0])
    b = q[0] - a * p[0]
    scale = abs(a)
    if scale < 1.0:
        grey = ndimage.gaussian_filter(grey, sigma=0.5 / scale, mode="nearest")
    v, u = np.mgrid[0:h, 0:w] + 0.5
    src = ((u + 1j * v) - b) / a
    coords = np.stack([src.imag - 0.5, src.real - 0.5])
    return ndimage.map_coordinates(grey, coords, order=1, mode="nearest")


def normalise_intensity(vectors, mode="zscore"):
    """Per-image intensity normalisation of (n, D) vectors: ``"zscore"`` or ``"none"``.

    A flat image (standard deviation 0) becomes all zeros under ``"zscore"``.
    """
    vectors = np.asarray(vectors, dtype=np.float64)
    if mode == "none":
        return vectors
    if mode != "zscore":
        raise ValueError(f"intensity must be one of {INTENSITY_MODES}, got {mode!r}")
    centred = vectors - vectors.mean(axis=-1, keepdims=True)
    # the standard deviation from one pass of products (ndarray.std subtracts the mean again)
    std = np.sqrt(np.einsum("...i,...i->...", centred, centred) / centred.shape[-1])[..., None]
    # in place, and flat images zeroed afterwards: a masked divide into a zeroed array cost three
    # times as much, most of the default training without thresholds (issue 10)
    flat = std <= 1e-12
    centred /= np.where(flat, 1.0, std)
    if flat.any():
        centred[np.broadcast_to(flat, centred.shape)] = 0.0
    return centred


def preprocess(image, spec, eyes=None):
    """One image (grey or colour, values in [0, 1]) -> its (D,) vector under ``spec``.

    Grey, then eye alignment (if ``eyes``) or centre crop + resize, then intensity
    normalisation, then row-by-row flattening (see the module docstring).
    """
    grey = to_grey(image)
    if eyes is None and spec.alignment == "eyes":
        warnings.warn("the model was trained on images aligned by their eye points; an image given without "
                      "eye points is only cropped and resized, and may be recognised worse", stacklevel=2)
    if grey.size == 0:
        raise ValueError("empty image")
    w, h = spec.size
    if eyes is not None:
        small = align_eyes(grey, eyes, spec.size, spec.eye_positions)
    else:
        small = resize(centre_crop(grey, w / h), spec.size)
    return normalise_intensity(small.reshape(-1), spec.intensity)


def preprocess_many(images, spec, eyes=None, progress=None):
    """Images -> (n, D) vectors; ``eyes`` is None or a list of (2, 2) arrays / None per image."""
    from .errors import report_progress

    out = np.empty((len(images), spec.n_pixels))
    for i, image in enumerate(images):
        out[i] = preprocess(image, spec, None if eyes is None else eyes[i])
        if progress is not None and (i % 16 == 0 or i == len(images) - 1):
            report_progress(progress, (i + 1) / len(images), "preprocessing images")
    return out


# --------------------------------------------------------------------------------------------
# The model


@dataclass
class EigenfaceModel:
    """A trained Eigenfaces model (see the module docstring for the maths).

    Attributes
    ----------
    preprocessing : Preprocessing
    mean : (D,) mean training vector psi.
    eigenfaces : (K, D) unit eigenfaces e_i, most significant first.
    eigenvalues : (r,) every non-zero eigenvalue lambda_i of C = A^T A, descending (r <= n - 1);
        the first K belong to the kept eigenfaces; the variance along e_i is lambda_i / (n - 1).
    labels : (P,) the class labels, in gallery order.
    class_means : (P, K) mean coefficient vector of each class.
    train_coefficients : (n, K), train_classes : (n,) class index of each training image.
    face_space_threshold : float; distance_thresholds : {"mean-l2": float, ...} (THRESHOLD_KEYS).
    heldout_face_space : (n,), heldout_distances : {key: (n,)}: the leave-one-out distances the
        thresholds are percentiles of (NaN where an image could not be held out).
    percentile : float the thresholds were taken at.
    gate_mean : (D,), gate_eigenfaces : (K', D) or None: the face-space gate's own PCA (of the
        training vectors under ``preprocessing.gate_intensity``), when it has one.
    """

    preprocessing: Preprocessing
    mean: np.ndarray
    eigenfaces: np.ndarray
    eigenvalues: np.ndarray
    labels: np.ndarray
    class_means: np.ndarray
    train_coefficients: np.ndarray
    train_classes: np.ndarray
    face_space_threshold: float = np.inf
    distance_thresholds: dict = field(default_factory=lambda: {k: np.inf for k in THRESHOLD_KEYS})
    heldout_face_space: np.ndarray = None
    heldout_distances: dict = None
    percentile: float = DEFAULT_PERCENTILE
    gate_mean: np.ndarray = None
    gate_eigenfaces: np.ndarray = None

    @property
    def n_components(self):
        return self.eigenfaces.shape[0]

    @property
    def n_train(self):
        return self.train_coefficients.shape[0]

    def project(self, vectors):
        """(m, D) preprocessed vectors -> (m, K) coefficients w = E^T (u - psi)."""
        return (np.atleast_2d(vectors) - self.mean) @ self.eigenfaces.T

    def reconstruct(self, coefficients):
        """(m, K) coefficients -> (m, D) vectors psi + E w."""
        return self.mean + np.atleast_2d(coefficients) @ self.eigenfaces

    def face_space_distance(self, vectors):
        """(m,) distances ||(u - psi) - E E^T (u - psi)|| from face space (the gate's, if it has one:
        u z-scored, psi and E the gate's)."""
        vectors = np.atleast_2d(vectors)
        if self.gate_mean is None:
            mean, eigenfaces = self.mean, self.eigenfaces
        else:
            vectors = normalise_intensity(vectors, self.preprocessing.gate_intensity)
            mean, eigenfaces = self.gate_mean, self.gate_eigenfaces
        centred = vectors - mean
        w = centred @ eigenfaces.T
        residual = np.einsum("ij,ij->i", centred, centred) - np.einsum("ij,ij->i", w, w)
        return np.sqrt(np.maximum(residual, 0.0))

    @property
    def spread(self):
        """The gallery's spread in face space: the root of the eigenvalues' sum (the scale the
        near-zero tests of ``recognise`` and ``core.gallery.train_gallery`` are relative to)."""
        return float(np.sqrt(np.sum(self.eigenvalues))) if self.eigenvalues.size else 0.0

    def variance_fraction(self):
        """Fraction of the training variance held by the kept K eigenfaces."""
        total = float(np.sum(self.eigenvalues))
        return float(np.sum(self.eigenvalues[:self.n_components]) / total) if total > 0 else 1.0


def _eig_small(gram_centred, tol_scale):
    """Eigenpairs of the centred Gram matrix C, descending, numerical zeros dropped."""
    values, vectors = np.linalg.eigh(gram_centred)
    values, vectors = values[::-1], vectors[:, ::-1]
    n = gram_centred.shape[0]
    lam_max = max(float(values[0]), 0.0) if n else 0.0
    keep = values > lam_max * tol_scale
    keep[max(n - 1, 0):] = False  # at most n - 1 after subtracting the mean
    return values[keep], vectors[:, keep]


def _centre_gram(gram):
    """H G H with H = I - 11^T/n: the Gram matrix of the mean-subtracted vectors."""
    row = gram.mean(axis=0)
    return gram - row[None, :] - row[:, None] + gram.mean()


def _choose_k(available, components, variance, eigenvalues):
    if components is not None and variance is not None:
        raise ValueError("give components or variance, not both")
    if variance is not None:
        if not 0.0 < variance <= 1.0:
            raise ValueError(f"variance must be in (0, 1], got {variance}")
        cumulative = np.cumsum(eigenvalues) / np.sum(eigenvalues)
        return int(min(available, np.searchsorted(cumulative, variance - 1e-12) + 1))
    if components is None:
        return available
    components = int(components)
    if components < 1:
        raise ValueError(f"components must be at least 1, got {components}")
    if components > available:
        warnings.warn(f"{components} eigenfaces asked for, but the training set has only {available}: "
                      f"using {available}", stacklevel=3)
        return available
    return components


def _class_distances(coefficients, class_means, metric):
    diff = coefficients[:, None, :] - class_means[None, :, :]
    if metric == "l1":
        return np.abs(diff).sum(axis=2)
    return np.sqrt(np.sum(diff * diff, axis=2))


def _pairwise(a, b, metric):
    if metric == "l1":
        return np.abs(a[:, None, :] - b[None, :, :]).sum(axis=2)
    d2 = np.sum(a * a, 1)[:, None] + np.sum(b * b, 1)[None, :] - 2.0 * a @ b.T
    return np.sqrt(np.maximum(d2, 0.0))


def train(vectors, labels, preprocessing, *, components=None, variance=None, thresholds=True,
          percentile=DEFAULT_PERCENTILE, max_folds=50, progress=None):
    """Train Eigenfaces on (n, D) preprocessed vectors with their labels.

    Parameters
    ----------
    vectors : (n, D) array, from :func:`preprocess_many` with ``preprocessing``.
    labels : n labels (str); classes keep the order in which they first appear.
    preprocessing : Preprocessing, stored in the model.
    components : int or None. K; None keeps all; more than exist is clipped with a warning.
    variance : float in (0, 1] or None. Choose the smallest K holding this fraction instead.
    thresholds : bool. Derive the unknown-image thresholds by leave-one-out (module docstring).
    percentile : float. The percentile of the held-out distances the thresholds are set at.
    max_folds : int. Beyond this many training images, hold out interleaved folds instead.
    progress : optional callback, see ``core.errors.report_progress``.

    Returns
    -------
    EigenfaceModel

    Raises
    ------
    InputError
        With fewer than two images (no face space exists), or vectors not of the size expected.
    """
    from .errors import report_progress

    X = np.asarray(vectors, dtype=np.float64)
    labels = [str(label) for label in labels]
    if X.ndim != 2 or X.shape[1] != preprocessing.n_pixels:
        raise InputError(f"expected ({len(labels)}, {preprocessing.n_pixels}) vectors, got shape {X.shape}")
    n, D = X.shape
    if n != len(labels):
        raise InputError(f"{n} images but {len(labels)} labels")
    if n < 2:
        raise InputError(f"training needs at least two images, got {n}")
    if not np.all(np.isfinite(X)):
        raise InputError("the training images contain non-finite values")
    report_progress(progress, 0.0, "training eigenfaces")
    tol_scale = max(D, n) * np.finfo(float).eps
    # C = A^T A, A = [u_j - psi] (D x n), is the centred Gram matrix: from X X^T, which the
    # leave-one-out thresholds reuse, without forming A twice
    gram = X @ X.T
    mean = X.mean(axis=0)
    centred_gram = _centre_gram(gram)
    values, vectors_c = _eig_small(centred_gram, tol_scale)
    if values.size == 0:
        raise InputError("the training images are all the same after preprocessing: no face space")
    K = _choose_k(values.size, components, variance, values)
    # e_i = A l_i / sqrt(lambda_i) = (X^T - psi 1^T) l_i / sqrt(lambda_i)
    basis = vectors_c[:, :K] / np.sqrt(values[:K])
    eigenfaces = basis.T @ X - np.outer(basis.sum(axis=0), mean)
    class_names = list(dict.fromkeys(labels))
    classes = np.array([class_names.index(label) for label in labels], dtype=np.int64)
    # Training coefficients: E^T A = diag(sqrt(lambda)) L^T, no D-sized product needed.
    coefficients = vectors_c[:, :K] * np.sqrt(values[:K])
    class_means = np.stack([coefficients[classes == c].mean(axis=0) for c in range(len(class_names))])
    model = EigenfaceModel(preprocessing, mean, eigenfaces, values.copy(), np.array(class_names),
                           class_means, coefficients, classes, percentile=float(percentile))
    spectrum = (values, vectors_c, np.diag(centred_gram).copy())
    gate_gram, gate_k, gate_spectrum = gram, K, spectrum
    if preprocessing.separate_gate:
        Z = normalise_intensity(X, preprocessing.gate_intensity)
        gate_gram = Z @ Z.T
        gate_centred = _centre_gram(gate_gram)
        gate_values, gate_vectors = _eig_small(gate_centred, tol_scale)
        gate_spectrum = (gate_values, gate_vectors, np.diag(gate_centred).copy())
        if gate_values.size == 0:
            raise InputError("the training images are all the same after preprocessing: no face space")
        gate_k = min(K, gate_values.size)
        model.gate_mean = Z.mean(axis=0)
        gate_basis = gate_vectors[:, :gate_k] / np.sqrt(gate_values[:gate_k])
        model.gate_eigenfaces = gate_basis.T @ Z - np.outer(gate_basis.sum(axis=0), model.gate_mean)
    report_progress(progress, 0.3, "eigenfaces computed")
    if thresholds:
        model.heldout_face_space, model.heldout_distances = _heldout_distances(
            gram, classes, K, tol_scale, max_folds, progress, gate_gram=gate_gram, gate_k=gate_k,
            spectrum=spectrum, gate_spectrum=gate_spectrum)
        set_thresholds(model, percentile)
    report_progress(progress, 1.0, "trained")
    return model


def _heldout_distances(gram, classes, K, tol_scale, max_folds, progress, gate_gram=None, gate_k=None,
                       spectrum=None, gate_spectrum=None):
    """Leave-one-out (or interleaved-fold) distances of each training image, from the Gram matrix.

    For a fold F held out of the rest R: the rest's centred Gram matrix gives its eigenpairs
    (lambda', l'); a held-out u has coefficients w_k = l'_k^T A_R^T (u - psi_R) / sqrt(lambda'_k),
    where A_R^T (u - psi_R) and ||u - psi_R||^2 come from Gram entries, and the rest's training
    coefficients are sqrt(lambda'_k) l'_k. Class distances come from ``gram`` (the recognition
    vectors), distances from face space from ``gate_gram`` (the gate's vectors, K = ``gate_k``;
    default the same). Folds of one size are done together: one batched ``eigh`` of their
    (F, r, r) centred Gram matrices and array operations over the F folds, instead of a Python
    loop of small calls (which cost more than the arithmetic: issue 10).

    When each fold is one image and ``spectrum`` (and ``gate_spectrum``) give the full training
    set's eigenpairs and centred Gram diagonal, the folds' eigenpairs come from a rank-one
    downdate of those instead (:func:`_loo_face_spaces`): no eigenvectors are computed per fold.
    """
    from .errors import report_progress

    gate_gram = gram if gate_gram is None else gate_gram
    gate_k = K if gate_k is None else gate_k
    n = gram.shape[0]
    folds = n if n <= max_folds else max_folds
    fold_of = np.arange(n) % folds
    sizes = np.bincount(fold_of, minlength=folds)
    face_space = np.full(n, np.nan)
    distances = {key: np.full(n, np.nan) for key in THRESHOLD_KEYS}
    n_classes = int(classes.max()) + 1
    done = 0
    for size in np.unique(sizes):
        group = np.flatnonzero(sizes == size)
        out = np.stack([np.flatnonzero(fold_of == f) for f in group])         # (F, s)
        rest = np.stack([np.flatnonzero(fold_of != f) for f in group])        # (F, r)
        if rest.shape[1] < 2:
            continue
        # chunks of folds, so that the (F, s, r, K) L1 distances to the rest's images stay small
        step = max(1, int(4e6 // max(1, out.shape[1] * rest.shape[1] * K)))
        for lo in range(0, len(group), step):
            o, r_ = out[lo:lo + step], rest[lo:lo + step]
            if o.shape[1] == 1 and spectrum is not None:
                _, _, fs, ok = _loo_face_spaces(gate_gram, gate_spectrum, o, r_, gate_k, tol_scale)
                face_space[o[ok]] = fs[ok]
                w_out, w_rest, _, ok = _loo_face_spaces(gram, spectrum, o, r_, K, tol_scale)
            else:
                _, _, fs, ok = _fold_face_spaces(gate_gram, o, r_, gate_k, tol_scale)
                face_space[o[ok]] = fs[ok]
                w_out, w_rest, _, ok = _fold_face_spaces(gram, o, r_, K, tol_scale)
            rest_classes = classes[r_]                                        # (F, r)
            onehot = (rest_classes[:, :, None] == np.arange(n_classes)).astype(np.float64)
            counts = onehot.sum(axis=1)                                       # (F, P)
            means = np.einsum("frp,frk->fpk", onehot, w_rest) / np.maximum(counts, 1.0)[:, :, None]
            own = (np.take_along_axis(counts, classes[o], axis=1) > 0) & ok[:, None]    # (F, s)
            absent = counts[:, None, :] == 0
            for metric in METRICS:
                diff = w_out[:, :, None, :] - means[:, None, :, :]
                to_means = np.abs(diff).sum(-1) if metric == "l1" else np.sqrt(np.einsum("fspk,fspk->fsp", diff, diff))
                to_means[np.broadcast_to(absent, to_means.shape)] = np.inf
                if metric == "l1":
                    to_images = np.abs(w_out[:, :, None, :] - w_rest[:, None, :, :]).sum(-1)
                else:
                    d2 = (np.einsum("fsk,fsk->fs", w_out, w_out)[:, :, None]
                          + np.einsum("frk,frk->fr", w_rest, w_rest)[:, None, :]
                          - 2.0 * np.einsum("fsk,frk->fsr", w_out, w_rest))
                    to_images = np.sqrt(np.maximum(d2, 0.0))
                distances[f"mean-{metric}"][o[own]] = to_means.min(axis=2)[own]
                distances[f"nearest-{metric}"][o[own]] = to_images.min(axis=2)[own]
            done += len(o)
            report_progress(progress, 0.3 + 0.7 * done / folds, "leave-one-out thresholds")
    return face_space, distances


def _secular_roots(values, w, rho, k):
    """The k largest eigenvalues mu_i of Lambda - rho w w^T (F folds) and lambda_j - mu_i.

    They are the roots of the secular equation f(mu) = 1 - rho sum_j w_j^2 / (lambda_j - mu) = 0,
    one in each interval (lambda_{i+1}, lambda_i) (the last in (lambda_m - rho ||w||^2, lambda_m)),
    where f falls from +inf to -inf. Each is found relative to the nearer end, mu = origin + tau,
    so that lambda_j - mu = (lambda_j - origin) - tau keeps its relative precision near a pole
    (Bunch, Nielsen and Sorensen 1978; LAPACK's dlaed4 does the same). Iteration: the zero of a
    one-pole rational model a + s / tau of f matched in value and slope at tau (exact when one
    pole dominates), kept inside a bisection bracket. Returns mu (F, k) and delta (F, m, k).
    """
    F, m = w.shape
    z2 = rho * w * w                                                # (F, m)
    hi = np.broadcast_to(values[:k], (F, k))
    below = np.append(values[1:], 0.0)[:k]
    lo = np.where(np.arange(k) + 1 < m, below[None, :], values[m - 1] - z2.sum(axis=1)[:, None])
    gap = hi - lo
    mid = lo + 0.5 * gap
    f_mid = 1.0 - np.sum(z2[:, :, None] / (values[None, :, None] - mid[:, None, :]), axis=1)
    right = f_mid > 0.0                                             # the root is in (mid, hi)
    origin = np.where(right, hi, lo)
    offsets = values[None, :, None] - origin[:, None, :]            # (F, m, k): lambda_j - origin
    t_lo = np.where(right, -0.5 * gap, 0.0)
    t_hi = np.where(right, 0.0, 0.5 * gap)
    tau = 0.5 * (t_lo + t_hi)
    eps = np.finfo(float).eps
    z2_row = z2[:, None, :]
    active = np.arange(F)                      # folds with a root still moving: the rest stop early
    for _ in range(100):
        a_tau, a_lo, a_hi = tau[active], t_lo[active], t_hi[active]
        inverse = 1.0 / (offsets[active] - a_tau[:, None, :])
        f = 1.0 - (z2_row[active] @ inverse)[:, 0, :]
        slope = -(z2_row[active] @ (inverse * inverse))[:, 0, :]    # df/dtau < 0
        a_lo = np.where(f > 0.0, a_tau, a_lo)
        a_hi = np.where(f < 0.0, a_tau, a_hi)
        s = -slope * a_tau * a_tau
        new = -s / (f - s / a_tau)
        done = ((np.abs(new - a_tau) <= 4.0 * eps * np.abs(a_tau)) | (f == 0.0)
                | (a_hi - a_lo <= 4.0 * eps * np.maximum(np.abs(a_lo), np.abs(a_hi))))
        outside = ~((new > a_lo) & (new < a_hi)) & ~done
        tau[active] = np.where(done, a_tau, np.where(outside, 0.5 * (a_lo + a_hi), new))
        t_lo[active], t_hi[active] = a_lo, a_hi
        active = active[~done.all(axis=1)]
        if active.size == 0:
            break
    return origin + tau, offsets - tau[:, None, :]


def _loo_face_spaces(gram, spectrum, out, rest, K, tol_scale):
    """:func:`_fold_face_spaces` for folds of one image, by a rank-one downdate of the full PCA.

    With A = [a_1, ..., a_n] the centred training vectors and U the full face space's orthonormal
    basis (eigenvalues Lambda, coordinates W = L Lambda^(1/2): row j holds U^T a_j), leaving out
    image o moves the mean by a_o / (n - 1), and the rest's scatter matrix is
    S_R = sum_{j != o} (a_j + a_o/(n-1)) (...)^T = S - rho a_o a_o^T with rho = n / (n - 1)
    (the usual leave-one-out downdate of a covariance matrix). In U's coordinates,
    M = Lambda - rho w w^T with w = W_o, and the fold's eigenfaces are U v_i with M v_i = mu_i v_i.
    M is diagonal plus rank one, so its eigenvectors are known from its eigenvalues:
    v_i proportional to (Lambda - mu_i I)^(-1) w (Golub 1973; Bunch, Nielsen and Sorensen 1978).
    Only the K largest eigenvalues are computed per fold (:func:`_secular_roots`, or a batched
    ``eigvalsh`` when K exceeds ``SECULAR_MAX_FRACTION`` of the spectrum, where it is cheaper;
    both several times cheaper than ``eigh``). The held-out image is x_o - psi_R = rho a_o, so
    its coefficients are rho V^T w and its squared length rho^2 C_oo; the rest's coefficients
    are V^T (W_j + w / (n - 1)).

    The formula loses orthogonality where eigenvalues nearly coincide or w has a component at
    numerical zero; every fold is checked (eigen-residual and orthonormality, relative to the
    largest eigenvalue) and those failing it are computed again by :func:`_fold_face_spaces`.
    """
    values, vecs_c, centred_diag = spectrum
    n = gram.shape[0]
    o = out[:, 0]
    F, r = rest.shape
    m = values.size
    rho = n / (n - 1.0)
    W = vecs_c * np.sqrt(values)                                    # (n, m)
    w = W[o]                                                        # (F, m)
    k = min(K, r, m)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if k <= SECULAR_MAX_FRACTION * m:
            mu, delta = _secular_roots(values, w, rho, k)
        else:
            M = -rho * w[:, :, None] * w[:, None, :]
            M[:, np.arange(m), np.arange(m)] += values
            mu = np.linalg.eigvalsh(M)[:, ::-1][:, :k]              # (F, k) descending
            delta = values[None, :, None] - mu[:, None, :]
    keep = mu > np.maximum(mu[:, :1], 0.0) * tol_scale
    keep[:, max(r - 1, 0):] = False                                 # at most r - 1 after the mean
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        V = w[:, :, None] / delta                                   # (F, m, k)
        norm = np.sqrt(np.einsum("fmk,fmk->fk", V, V))
        V /= norm[:, None, :]
        V = np.where(keep[:, None, :], V, 0.0)
        # M v - mu v = (Lambda - mu) v - rho w (w.v) = w (1 / norm - rho w.v), as V = w / delta / norm
        along_w = (w[:, None, :] @ V)[:, 0, :]                     # (F, k)
        residual = np.abs(w).max(axis=1)[:, None] * np.where(keep, 1.0 / norm - rho * along_w, 0.0)
        orthonormal = np.swapaxes(V, 1, 2) @ V - keep[:, :, None] * np.eye(k)
        scale = np.maximum(values[0], np.finfo(float).tiny)
        good = ((np.abs(residual).max(axis=1, initial=0.0) <= 1e-10 * scale)
                & (np.abs(orthonormal).max(axis=(1, 2), initial=0.0) <= 1e-10))
    V = np.where(good[:, None, None], V, 0.0)
    w_out = rho * np.where(good[:, None], along_w, 0.0)[:, None, :]  # (F, 1, k)
    w_rest = (W[rest] + w[:, None, :] / (n - 1.0)) @ V              # (F, r, k)
    norm2 = rho * rho * centred_diag[out]                           # (F, 1)
    face_space = np.sqrt(np.maximum(norm2 - np.einsum("fsk,fsk->fs", w_out, w_out), 0.0))
    ok = keep[:, 0]
    if k < min(K, r):                                               # the layout _fold_face_spaces returns
        pad = min(K, r) - k
        w_out = np.concatenate([w_out, np.zeros((F, 1, pad))], axis=2)
        w_rest = np.concatenate([w_rest, np.zeros((F, r, pad))], axis=2)
    bad = np.flatnonzero(~good)
    if bad.size:
        w_out[bad], w_rest[bad], face_space[bad], ok[bad] = _fold_face_spaces(gram, out[bad], rest[bad], K, tol_scale)
    return w_out, w_rest, face_space, ok


def _fold_face_spaces(gram, out, rest, K, tol_scale):
    """Each fold's face space of its rest, batched: the held-out images' coefficients (F, s, K),
    the rest's (F, r, K), the held-out distances from face space (F, s) and which folds have a
    face space at all (F,). Coefficients of eigenvalues at numerical zero (``_eig_small``'s
    rule, per fold) are 0, which is the same as leaving them out."""
    r = rest.shape[1]
    G_rr = gram[rest[:, :, None], rest[:, None, :]]                 # (F, r, r)
    G_or = gram[out[:, :, None], rest[:, None, :]]                  # (F, s, r)
    row_mean = G_rr.mean(axis=1)                                    # (F, r)
    all_mean = row_mean.mean(axis=1)                                # (F,)
    centred = G_rr - row_mean[:, None, :] - row_mean[:, :, None] + all_mean[:, None, None]
    values, vecs = np.linalg.eigh(centred)
    values, vecs = values[:, ::-1], vecs[:, :, ::-1]
    keep = values > np.maximum(values[:, :1], 0.0) * tol_scale
    keep[:, max(r - 1, 0):] = False                                 # at most r - 1 after the mean
    k = min(K, r)
    values, vecs, keep = values[:, :k], vecs[:, :, :k], keep[:, :k]
    root = np.sqrt(np.where(keep, values, 1.0))
    # A_R^T (u - psi_R) for each held-out u: <x_j - psi, u - psi>
    proj = G_or - G_or.mean(axis=2, keepdims=True) - row_mean[:, None, :] + all_mean[:, None, None]
    w_out = np.einsum("fsr,frk->fsk", proj, vecs) * np.where(keep, 1.0 / root, 0.0)[:, None, :]
    diag = gram[out, out]                                           # (F, s)
    norm2 = diag - 2.0 * G_or.mean(axis=2) + all_mean[:, None]
    face_space = np.sqrt(np.maximum(norm2 - np.einsum("fsk,fsk->fs", w_out, w_out), 0.0))
    w_rest = vecs * np.where(keep, root, 0.0)[:, None, :]
    return w_out, w_rest, face_space, keep[:, 0]


def _percentile(values, q):
    values = values[np.isfinite(values)] if values is not None else np.array([])
    return float(np.percentile(values, q)) if values.size else float("inf")


def set_thresholds(model, percentile=DEFAULT_PERCENTILE):
    """Set the model's thresholds to ``percentile`` of its held-out distances (in place).

    A threshold with no held-out distance to take it from (every class a single image, say) is
    infinite: that test then accepts everything. Returns the model.
    """
    if not 0.0 <= percentile <= 100.0:
        raise ValueError(f"percentile must be in [0, 100], got {percentile}")
    if model.heldout_face_space is None:
        raise ValueError("the model was trained without thresholds")
    model.percentile = float(percentile)
    model.face_space_threshold = _percentile(model.heldout_face_space, percentile)
    model.distance_thresholds = {key: _percentile(model.heldout_distances[key], percentile)
                                 for key in THRESHOLD_KEYS}
    if not np.isfinite(model.face_space_threshold) or not np.isfinite(model.distance_thresholds["mean-l2"]):
        warnings.warn("too few training images per person to hold any out: no image will be reported unknown "
                      "(give each person at least two images, and the gallery at least three)", stacklevel=2)
    return model


@dataclass
class Recognition:
    """What :func:`recognise` says about one image.

    ``label`` is None when the image is unknown; ``nearest`` is the closest class regardless;
    ``top`` lists (label, distance) of the closest classes, nearest first; ``blank`` says the
    image has one grey level (no contrast), which makes it unknown whatever its distances.
    """

    label: object
    nearest: str
    distance: float
    face_space_distance: float
    known: bool
    top: list
    coefficients: np.ndarray
    blank: bool = False

    def as_json(self, image=None):
        record = {} if image is None else {"image": image}
        record.update(label=self.label, distance=self.distance,
                      face_space_distance=self.face_space_distance, known=self.known,
                      nearest=self.nearest,
                      top=[{"label": label, "distance": d} for label, d in self.top])
        return record


def class_distances(model, vectors, method="mean", metric="l2"):
    """(m, P) distance of each image to each class: to its mean, or to its nearest image."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if metric not in METRICS:
        raise ValueError(f"metric must be one of {METRICS}, got {metric!r}")
    return _distances_from_coefficients(model, model.project(vectors), method, metric)


def _distances_from_coefficients(model, w, method, metric):
    if method == "mean":
        return _class_distances(w, model.class_means, metric)
    to_images = _pairwise(w, model.train_coefficients, metric)
    out = np.empty((w.shape[0], len(model.labels)))
    for c in range(len(model.labels)):
        out[:, c] = to_images[:, model.train_classes == c].min(axis=1)
    return out


def recognise(model, vectors, *, method="mean", metric="l2", top=3):
    """Recognise (m, D) preprocessed vectors (or one (D,) vector): a list of :class:`Recognition`.

    ``method`` "mean" (nearest class mean, the seed's) or "nearest" (nearest training image);
    ``metric`` "l2" or "l1". An image is unknown when its distance from face space exceeds
    ``model.face_space_threshold`` or its distance to the nearest class exceeds
    ``model.distance_thresholds[f"{method}-{metric}"]`` (except for a training image itself: the
    module docstring), and when it has no contrast (every preprocessed value the same: a blank
    image).
    """
    vectors = np.atleast_2d(np.asarray(vectors, dtype=np.float64))
    if vectors.shape[1] != model.mean.shape[0]:
        raise ValueError(f"expected vectors of length {model.mean.shape[0]}, got {vectors.shape[1]}")
    if method not in METHODS or metric not in METRICS:
        raise ValueError(f"method must be one of {METHODS} and metric one of {METRICS}, got {method!r}, {metric!r}")
    centred = vectors - model.mean
    w = centred @ model.eigenfaces.T
    d = _distances_from_coefficients(model, w, method, metric)
    if model.gate_mean is None:
        fs = np.sqrt(np.maximum(np.einsum("ij,ij->i", centred, centred) - np.einsum("ij,ij->i", w, w), 0.0))
    else:
        fs = model.face_space_distance(vectors)
    threshold = model.distance_thresholds[f"{method}-{metric}"]
    flat = np.ptp(vectors, axis=1) <= FLAT_RANGE
    to_train = _pairwise(w, model.train_coefficients, "l2")   # (a model has two training images or more)
    match = to_train.argmin(axis=1)
    trained = to_train.min(axis=1) <= TRAINING_IMAGE_MATCH * model.spread
    results = []
    for i in range(vectors.shape[0]):
        order = np.argsort(d[i], kind="stable")
        # A training image is its own person, even where another's class mean is nearer.
        best = int(model.train_classes[match[i]]) if trained[i] else int(order[0])
        known = bool(fs[i] <= model.face_space_threshold and (d[i, best] <= threshold or trained[i]) and not flat[i])
        nearest = str(model.labels[best])
        results.append(Recognition(
            label=nearest if known else None, nearest=nearest, distance=float(d[i, best]),
            face_space_distance=float(fs[i]), known=known,
            top=[(str(model.labels[c]), float(d[i, c])) for c in order[:top]],
            coefficients=w[i], blank=bool(flat[i])))
    return results


# --------------------------------------------------------------------------------------------
# Saving and loading


def save_arrays(model):
    """The model as a dict of plain arrays (what :func:`save` writes to ``.npz``)."""
    spec = model.preprocessing
    has_heldout = model.heldout_face_space is not None
    n = model.n_train
    return {
        "format": np.array(FORMAT_NAME),
        "format_version": np.array(FORMAT_VERSION),
        "size": np.array(spec.size, dtype=np.int64),
        "intensity": np.array(spec.intensity),
        "eye_positions": np.array(spec.eye_positions, dtype=np.float64),
        "alignment": np.array(spec.alignment),
        "mean": model.mean,
        "eigenfaces": model.eigenfaces,
        "eigenvalues": model.eigenvalues,
        "labels": np.array([str(label) for label in model.labels]),
        "class_means": model.class_means,
        "train_coefficients": model.train_coefficients,
        "train_classes": model.train_classes.astype(np.int64),
        "face_space_threshold": np.array(model.face_space_threshold, dtype=np.float64),
        "threshold_keys": np.array(THRESHOLD_KEYS),
        "distance_thresholds": np.array([model.distance_thresholds[k] for k in THRESHOLD_KEYS]),
        "percentile": np.array(model.percentile, dtype=np.float64),
        "heldout_face_space": model.heldout_face_space if has_heldout else np.full(n, np.nan),
        "heldout_distances": (np.stack([model.heldout_distances[k] for k in THRESHOLD_KEYS])
                              if has_heldout else np.full((len(THRESHOLD_KEYS), n), np.nan)),
        "has_thresholds": np.array(has_heldout),
        "gate_intensity": np.array(spec.gate_intensity),
        "gate_mean": model.gate_mean if model.gate_mean is not None else np.zeros(0),
        "gate_eigenfaces": (model.gate_eigenfaces if model.gate_eigenfaces is not None
                            else np.zeros((0, spec.n_pixels))),
    }


def save(model, path_or_file):
    """Write the model as an ``.npz`` (uncompressed) that loads with ``allow_pickle=False``."""
    np.savez(path_or_file, **save_arrays(model))


def _not_ours(source, why):
    return InputError(f"not a FaceSynth eigenfaces model ({why})", source=source)


def load(path_or_file, source=None):
    """Read a model written by :func:`save`; ``InputError`` for anything else.

    The file is opened with ``allow_pickle=False``; its format marker, version, keys and array
    shapes are checked.
    """
    import zipfile

    source = source or str(path_or_file)
    try:
        data = np.load(path_or_file, allow_pickle=False)
        if not hasattr(data, "files"):
            raise _not_ours(source, "a single array, not an .npz archive")
        with data:
            arrays = {key: data[key] for key in data.files}
    except InputError:
        raise
    except FileNotFoundError:
        raise InputError("no such model file", source=source) from None
    except (ValueError, OSError, zipfile.BadZipFile, EOFError):
        raise _not_ours(source, "not an .npz archive of plain arrays") from None
    if str(arrays.get("format", "")) != FORMAT_NAME:
        raise _not_ours(source, f"no '{FORMAT_NAME}' marker")
    try:
        version = int(arrays.get("format_version", -1))
    except (TypeError, ValueError):
        raise _not_ours(source, f"format_version '{arrays['format_version']}' is not a number") from None
    if version not in (1, FORMAT_VERSION):
        raise InputError(f"eigenfaces model version {version}, this FaceSynth reads versions 1 to {FORMAT_VERSION}",
                         source=source)
    try:
        size = tuple(int(v) for v in arrays["size"])
        intensity = str(arrays["intensity"])
        # version 1 had no gate of its own: it measured face space under its one intensity
        spec = Preprocessing(size=size, intensity=intensity,
                             eye_positions=tuple(map(tuple, arrays["eye_positions"])),
                             alignment=str(arrays.get("alignment", "crop")),
                             gate_intensity=str(arrays["gate_intensity"]) if version >= 2 else intensity)
        keys = [str(k) for k in arrays["threshold_keys"]]
        thresholds = dict(zip(keys, (float(v) for v in arrays["distance_thresholds"])))
        heldout = dict(zip(keys, arrays["heldout_distances"]))
        has = bool(arrays["has_thresholds"])
        model = EigenfaceModel(
            preprocessing=spec, mean=arrays["mean"].astype(np.float64),
            eigenfaces=arrays["eigenfaces"].astype(np.float64),
            eigenvalues=arrays["eigenvalues"].astype(np.float64),
            labels=arrays["labels"].astype(str), class_means=arrays["class_means"].astype(np.float64),
            train_coefficients=arrays["train_coefficients"].astype(np.float64),
            train_classes=arrays["train_classes"].astype(np.int64),
            face_space_threshold=float(arrays["face_space_threshold"]),
            distance_thresholds={k: thresholds[k] for k in THRESHOLD_KEYS},
            heldout_face_space=arrays["heldout_face_space"] if has else None,
            heldout_distances={k: heldout[k] for k in THRESHOLD_KEYS} if has else None,
            percentile=float(arrays["percentile"]))
        if spec.separate_gate:
            model.gate_mean = arrays["gate_mean"].astype(np.float64)
            model.gate_eigenfaces = arrays["gate_eigenfaces"].astype(np.float64)
    except (KeyError, ValueError, TypeError) as error:
        raise _not_ours(source, f"missing or bad entry: {error}") from None
    D, K, P = spec.n_pixels, model.eigenfaces.shape[0], len(model.labels)
    checks = [
        (model.mean.shape == (D,), f"mean of shape {model.mean.shape}, expected ({D},)"),
        (model.eigenfaces.ndim == 2 and model.eigenfaces.shape[1] == D, "eigenfaces of the wrong shape"),
        (model.eigenvalues.ndim == 1 and model.eigenvalues.shape[0] >= K, "fewer eigenvalues than eigenfaces"),
        (model.class_means.shape == (P, K), "class_means of the wrong shape"),
        (model.train_coefficients.ndim == 2 and model.train_coefficients.shape[1] == K,
         "train_coefficients of the wrong shape"),
        (model.train_classes.shape == (model.train_coefficients.shape[0],), "train_classes of the wrong shape"),
        (P > 0 and K > 0, "no classes or no eigenfaces"),
        (all(np.all(np.isfinite(a)) for a in (model.mean, model.eigenfaces, model.eigenvalues, model.class_means,
                                               model.train_coefficients)),
         "non-finite values (NaN or infinity) in its arrays"),
        (not spec.separate_gate or (model.gate_mean.shape == (D,) and model.gate_eigenfaces.ndim == 2
                                    and model.gate_eigenfaces.shape[1] == D and 0 < model.gate_eigenfaces.shape[0] <= K),
         "the face-space gate's arrays of the wrong shape"),
        (not spec.separate_gate or (np.all(np.isfinite(model.gate_mean)) and np.all(np.isfinite(model.gate_eigenfaces))),
         "non-finite values (NaN or infinity) in the face-space gate's arrays"),
    ]
    for ok, why in checks:
        if not ok:
            raise _not_ours(source, why)
    if model.train_classes.size and (model.train_classes.min() < 0 or model.train_classes.max() >= P):
        raise _not_ours(source, "train_classes out of range")
    return model


# --------------------------------------------------------------------------------------------
# Pictures (arrays; the command line writes them with Pillow, the add-on as Blender images)


def _to_unit(image):
    lo, hi = float(image.min()), float(image.max())
    return (image - lo) / (hi - lo) if hi > lo else np.zeros_like(image)


def eigenface_grid(model, count=15, columns=4, gap=2):
    """A grid image (H, W) float in [0, 1]: the mean face, then the first ``count`` eigenfaces.

    Each tile is stretched to its own full range (eigenfaces are signed: mid grey is 0 only
    roughly); tiles are in row-major order separated by ``gap`` white pixels.
    """
    w, h = model.preprocessing.size
    tiles = [model.mean] + list(model.eigenfaces[:count])
    rows = -(-len(tiles) // columns)
    grid = np.ones((rows * h + (rows - 1) * gap, columns * w + (columns - 1) * gap))
    for i, tile in enumerate(tiles):
        r, c = divmod(i, columns)
        grid[r * (h + gap):r * (h + gap) + h, c * (w + gap):c * (w + gap) + w] = _to_unit(tile.reshape(h, w))
    return grid


def _draw_line(canvas, x0, y0, x1, y1, colour, thickness=2):
    steps = int(max(abs(x1 - x0), abs(y1 - y0))) + 1
    xs = np.round(np.linspace(x0, x1, steps)).astype(int)
    ys = np.round(np.linspace(y0, y1, steps)).astype(int)
    H, W = canvas.shape[:2]
    for dy in range(-(thickness // 2), thickness - thickness // 2):
        for dx in range(-(thickness // 2), thickness - thickness // 2):
            yy, xx = np.clip(ys + dy, 0, H - 1), np.clip(xs + dx, 0, W - 1)
            canvas[yy, xx] = colour


def spectrum_plot(eigenvalues, n_components=None, size=(640, 400), margin=(60, 20, 20, 40)):
    """An RGB (H, W, 3) uint8 plot of the eigenvalue spectrum, drawn with numpy.

    Blue bars: each eigenvalue lambda_i over the largest, on a log scale spanning six decades
    (the top of the plot is lambda_1, the bottom 1e-6 lambda_1). Orange curve: the cumulative
    fraction of the variance, linear from 0 (bottom) to 1 (top). A grey vertical line marks
    the K kept eigenfaces. ``margin`` = (left, top, right, bottom) in pixels is left for
    labels (see :func:`spectrum_layout`).
    """
    values = np.asarray(eigenvalues, dtype=np.float64)
    W, H = size
    left, top, right, bottom = margin
    canvas = np.full((H, W, 3), 255, dtype=np.uint8)
    x0, x1, y0, y1 = left, W - right, top, H - bottom
    canvas[y0:y1 + 1, x0] = canvas[y1, x0:x1 + 1] = (0, 0, 0)
    if values.size == 0 or values[0] <= 0:
        return canvas
    for decade in range(1, 6):  # light grid lines at each decade
        y = int(round(y0 + (y1 - y0) * decade / 6))
        canvas[y, x0 + 1:x1 + 1] = (225, 225, 225)
    n = values.size
    logs = np.log10(np.maximum(values / values[0], 1e-6))
    heights = (1.0 + logs / 6.0) * (y1 - y0)
    slot = (x1 - x0) / n
    for i in range(n):
        xa = int(round(x0 + 1 + i * slot))
        xb = max(xa + 1, int(round(x0 + (i + 1) * slot)) - (1 if slot > 3 else 0))
        canvas[int(round(y1 - heights[i])):y1, xa:xb] = (70, 110, 200)
    cumulative = np.cumsum(values) / values.sum()
    xs = x0 + (np.arange(n) + 0.5) * slot
    ys = y1 - cumulative * (y1 - y0)
    for i in range(n - 1):
        _draw_line(canvas, xs[i], ys[i], xs[i + 1], ys[i + 1], (230, 120, 20))
    if n_components is not None and 0 < n_components <= n:
        xk = int(round(x0 + n_components * slot))
        canvas[y0:y1, min(xk, W - 1)] = (120, 120, 120)
    return canvas


def spectrum_layout(n, size=(640, 400), margin=(60, 20, 20, 40)):
    """Where :func:`spectrum_plot` puts things, for labelling: a dict of pixel positions."""
    W, H = size
    left, top, right, bottom = margin
    slot = (W - right - left) / max(n, 1)
    return {"plot": (left, top, W - right, H - bottom), "slot": slot,
            "decade_y": [top + (H - bottom - top) * d / 6 for d in range(7)]}
