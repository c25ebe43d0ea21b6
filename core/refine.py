"""Refine a fitted head to agree with its photos: photo-consistency along the normals, smoothed.

The fit (RBF deformation of the generic head, ``core.rbf``) places the clicked features; between
them the surface is only interpolated. This step moves every vertex along the fitted surface's
normal so that the photos reprojected through the surface agree, as in multi-view-stereo mesh
refinement. We follow the photo-consistency of Vu, Labatut, Pons and Keriven 2012, "High
accuracy and visibility-consistent dense multiview stereo" (IEEE PAMI 34(5)): the zero-mean
normalised cross-correlation (ZNCC) of image patches reprojected through the surface, with the
mesh's own visibility; and the patch model of Furukawa and Ponce 2010, "Accurate, dense and
robust multiview stereopsis" (IEEE PAMI 32(8)): a reference view per surface point, its score
the mean ZNCC of the other visible views against it, the patch on the tangent plane. Instead of
Vu et al.'s gradient flow we search each vertex's offset on a few candidates and regularise
afterwards with one sparse least-squares solve, coarse to fine: fewer iterations, no step size
to tune, and the smoothness and the fixed features enter as exact constraints.

The maths
---------
Let v_i be the fitted vertices, n_i their unit (area-weighted) normals on the fitted mesh, kept
fixed, and d_i a scalar offset, so the refined surface is x_i = v_i + d_i n_i (one unknown per
vertex; the mesh's topology and UVs are untouched).

Visibility. For photo k with camera pi_k (``core.camera``), vertex i is visible when it lies in
front of the camera, inside the photo, its current normal faces the camera with
cos theta_ik = n_i . (c_k - x_i) / |c_k - x_i| >= ``min_cos``, and its depth is within a
tolerance of the z-buffer of the front-facing triangles (``core.raster.depth_buffer``).

Data term. For each vertex seen by at least two photos, the reference photo r(i) is the one
seeing it most frontally (largest cos theta). A p x p patch of points on the tangent plane,

    X_ab(delta) = x_i + delta n_i + h_i (a t1 + b t2),   a, b in {-(p-1)/2, ..., (p-1)/2},

with t1, t2 an orthonormal tangent basis aligned with photo r(i)'s image axes and h_i the
world size of ``step`` pixels of photo r(i) at x_i (h_i = step z_ir / f_r), is projected into
every visible photo and the grey levels I_k(pi_k(X_ab)) sampled bilinearly. The score of an
offset delta is the mean over the other visible photos k of

    ZNCC(I_r, I_k) = sum (I_r - mean I_r)(I_k - mean I_k)
                     / sqrt(sum (I_r - mean I_r)^2 sum (I_k - mean I_k)^2),

invariant to each photo's exposure and white balance. The best of ``candidates`` offsets evenly
spaced in [-s, s] (refined by a parabola through its neighbours) gives a target offset
d*_i = d_i + delta*_i and a confidence w_i = max(0, (score - min_score) / (1 - min_score)),
halved when the best is at the end of the range, and scaled by
min(1, (score - median score of the candidates) / ``peak``), so that an ambiguous match (a
flat score curve: an edge along the epipolar line, a repeated pattern) counts less. Patches
with no texture (the reference patch's standard deviation below ``min_contrast``) give no data.

Silhouettes (optional, where a foreground mask of a photo is known: a matte, or a known
background). A vertex on the current mesh's outline in photo k (|cos theta_ik| < ``rim_cos``
and its pixel on the border of the mesh's z-buffer footprint) should project onto the mask's
border. With D_k the signed distance to that border in pixels (positive outside the
foreground) and g = d pi_k(x_i + delta n_i) / d delta the image velocity of the point moving
along its normal, the linearisation D_k(pi_k(x_i)) + (grad D_k . g) delta = 0 gives the target
d*_i = d_i - D_k / (grad D_k . g) (the mean over the photos whose outline the vertex is on),
with weight ``silhouette_weight``; it is combined with the photo target by their weights. This
is the silhouette force of Hernandez and Schmitt 2004, "Silhouette and stereo fusion for 3D
object modeling" (CVIU 96(3)), in the same discrete form as the photo term.

Masks (optional, ``usable``: the bake's per-photo masks, True where the photo may be used). A
vertex whose pixel in photo k is masked out (hair, glasses, a hand in front of the face) is not
seen by photo k for the photo term: the patches there would match the hand, not the face.

Regularisation. The offsets minimise

    E(d) = sum_i w_i (d_i - d*_i)^2 + lambda d^T L d + epsilon |d|^2,   epsilon = prior lambda,

L = D - A the graph Laplacian of the mesh's edges (the membrane energy sum over edges of
(d_i - d_j)^2), subject to d_f = 0 (or a given value) at the clicked features f, which stay
where the fit put them. The sparse normal equations (W + lambda L + epsilon I) d = W d* are
solved by ``scipy.sparse.linalg.spsolve`` on the free vertices. Vertices no photo sees get
their neighbours' offsets fading to 0 (the fit) over about sqrt(1 / prior) edges (a screened
Poisson extension): by the maximum principle it stays within the range of the seen offsets, so
unseen parts of the head follow smoothly, return to the fit and never move wildly.

Rigid parts (``parts``, ``core.head_parts``: the default head's eyeballs, which the fit places
by a similarity from the eye's features) are not bent. In each pass a rigid part moves by the
rigid motion (R, t) minimising sum_i w_i |R x_i + t - (x_i + delta*_i n_i)|^2 over its vertices
(weighted Umeyama 1991, ``core.similarity``; a vertex without data weighs 1e-3 of the part's
largest weight, so a part seen only through a slit does not turn freely): the photos move it
where they see it, as a whole, and it keeps the size the fit gave it. A part holding a fixed
vertex stays where it is. Other parts (the mouth's backing) are refined as the skin is, as the
fit deforms them with the skin.

Working resolution. Each photo is first block-averaged to where the head is at most 800 pixels
across (``core.working_resolution``; the photos the defaults were measured on are that size), its
camera scaled to match: "photo pixels" below (the patch spacing, the z-buffers' ``zbuffer_size``,
the silhouettes' distances, ``passes``' ``step_px``) are pixels of that resolution.

Coarse to fine. ``levels`` passes; pass l (0 = coarsest) searches +-search / 2^l around the
current offsets, with patch spacing ``step`` = 2^(levels - 1 - l) photo pixels on photos
blurred by a Gaussian of sigma 0.5 x step, and recomputes visibility and normals for the
patches on the current surface.
"""
from dataclasses import dataclass, field

import numpy as np

from .raster import depth_buffer, sample_bilinear
from .texture import vertex_normals  # noqa: F401  (area-weighted unit normals; re-exported)
from .working_resolution import working_mask, working_photo


@dataclass
class RefineResult:
    """The refined surface and what each pass found.

    Attributes
    ----------
    vertices : (N, 3) refined positions v_i + d_i n_i (a rigid part's: where its motion put it)
    offsets : (N,) the offsets d_i along the fitted normals (world units; in a rigid part, the normal
        components of its motion)
    normals : (N, 3) the fitted mesh's unit normals n_i the offsets are along
    confidence : (N,) the last pass's data weight w_i (0 where no photo pair scored the vertex)
    passes : list of dicts, per pass: search range, vertices with data, median |delta|
    working_blocks : per photo, the block size of its working resolution (1: full resolution)
    """

    vertices: np.ndarray
    offsets: np.ndarray
    normals: np.ndarray
    confidence: np.ndarray
    passes: list
    working_blocks: list = field(default_factory=list)


def edge_laplacian(n_vertices, triangles):
    """The graph Laplacian L = D - A of the triangles' edges (scipy CSR, N x N)."""
    from scipy import sparse

    t = np.asarray(triangles, dtype=np.int64)
    i = np.concatenate([t[:, 0], t[:, 1], t[:, 2]])
    j = np.concatenate([t[:, 1], t[:, 2], t[:, 0]])
    a = sparse.coo_matrix((np.ones(len(i)), (i, j)), shape=(n_vertices, n_vertices)).tocsr()
    a = ((a + a.T) > 0).astype(np.float64)
    return (sparse.diags(np.asarray(a.sum(axis=1)).ravel()) - a).tocsr()


def grey(image):
    """(H, W, 3) linear RGB -> (H, W) float32 luminance (Rec. 709 weights)."""
    image = np.asarray(image, dtype=np.float32)
    if image.ndim == 2:
        return image
    return image[..., :3] @ np.array([0.2126, 0.7152, 0.0722], dtype=np.float32)


def _visibility(V, N, tris, cam, tolerance, zbuffer_size):
    """Per vertex: visible in ``cam`` (bool), cos theta, pixels, depth; and the z-buffer
    (at ``scale``) for the outline test."""
    scale = min(1.0, zbuffer_size / max(cam.width, cam.height))
    bw, bh = max(1, int(round(cam.width * scale))), max(1, int(round(cam.height * scale)))
    xc = cam.to_camera(V)
    z = xc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        pix = cam.focal_px * xc[:, :2] / z[:, None] + cam.principal_point
    pix = np.nan_to_num(pix, nan=-1e9, posinf=-1e9, neginf=-1e9)
    fn = np.cross(V[tris[:, 1]] - V[tris[:, 0]], V[tris[:, 2]] - V[tris[:, 0]])
    front = np.einsum("ij,ij->i", fn, cam.center - V[tris].mean(axis=1)) >= 0
    zbuf = depth_buffer(pix * scale, z, tris[front], bw, bh)
    d = cam.center - V
    cos = np.einsum("ij,ij->i", N, d) / np.maximum(np.linalg.norm(d, axis=1), 1e-30)
    inside = (z > 0) & (pix[:, 0] >= 1) & (pix[:, 0] <= cam.width - 1) & (pix[:, 1] >= 1) \
        & (pix[:, 1] <= cam.height - 1)
    bx = np.clip((pix[:, 0] * scale).astype(np.int64), 0, bw - 1)
    by = np.clip((pix[:, 1] * scale).astype(np.int64), 0, bh - 1)
    # A vertex is in front of the nearest surface of its pixel's neighbourhood (the buffer's
    # quantisation: take the farthest of the 3 x 3 nearest depths, as a slope-scaled bias).
    from scipy import ndimage

    finite = np.where(np.isfinite(zbuf), zbuf, -np.inf)
    near_max = ndimage.maximum_filter(finite, size=3)
    unoccluded = inside & (z <= np.maximum(near_max[by, bx], zbuf[by, bx]) + tolerance)
    return unoccluded, cos, pix, z, zbuf, (bx, by, scale)


def _tangent_basis(N, cam):
    """Orthonormal t1, t2 perpendicular to N, t1 along the camera's image x axis."""
    x_axis = cam.R[0]
    t1 = x_axis - np.einsum("ij,j->i", N, x_axis)[:, None] * N
    bad = np.linalg.norm(t1, axis=1) < 1e-6
    if bad.any():
        alt = cam.R[1]
        t1[bad] = alt - np.einsum("ij,j->i", N[bad], alt)[:, None] * N[bad]
    t1 /= np.maximum(np.linalg.norm(t1, axis=1, keepdims=True), 1e-30)
    t2 = np.cross(N, t1)
    return t1, t2


def _photo_targets(V, N_fit, N_now, cameras, greys, visible, cos, depth, search, candidates, patch,
                   step, min_score, min_contrast, peak, chunk=2048):
    """Per vertex the best offset delta* in [-search, search] along N_fit and its confidence."""
    K = len(cameras)
    n = len(V)
    delta = np.zeros(n)
    weight = np.zeros(n)
    vis = visible & (cos > 0)
    count = vis.sum(axis=0)
    cand = np.flatnonzero(count >= 2)
    if len(cand) == 0:
        return delta, weight
    ref = np.argmax(np.where(vis, cos, -np.inf), axis=0)
    offsets = np.linspace(-search, search, candidates)
    half = (patch - 1) / 2.0
    a, b = np.meshgrid(np.arange(patch) - half, np.arange(patch) - half)
    a, b = a.ravel(), b.ravel()
    P = len(a)
    t1 = np.zeros_like(V)
    t2 = np.zeros_like(V)
    for k, cam in enumerate(cameras):
        here = cand[ref[cand] == k]
        if len(here):
            t1[here], t2[here] = _tangent_basis(N_now[here], cam)
    focal = np.array([c.focal_px for c in cameras])
    h = step * depth[ref, np.arange(n)] / focal[ref]
    for start in range(0, len(cand), chunk):
        idx = cand[start:start + chunk]
        m = len(idx)
        # (m, C, P, 3) patch points for every candidate offset
        centre = V[idx, None, :] + offsets[None, :, None] * N_fit[idx, None, :]
        tang = (a[None, :, None] * t1[idx, None, :] + b[None, :, None] * t2[idx, None, :]) * h[idx, None, None]
        pts = centre[:, :, None, :] + tang[:, None, :, :]
        samples = np.full((K, m, candidates, P), np.nan, dtype=np.float32)
        for k, cam in enumerate(cameras):
            sel = np.flatnonzero(vis[k, idx])
            if len(sel) == 0:
                continue
            q = pts[sel].reshape(-1, 3)
            px = cam.project(q)
            samples[k, sel] = sample_bilinear(greys[k], px[:, 0], px[:, 1]).reshape(len(sel), candidates, P)
        centred = samples - samples.mean(axis=3, keepdims=True)  # NaN where a photo does not see it
        energy = np.sqrt(np.einsum("kmcp,kmcp->kmc", centred, centred))
        r = ref[idx]
        ref_c = centred[r, np.arange(m)]  # (m, C, P)
        ref_e = energy[r, np.arange(m)]  # (m, C)
        dot = np.einsum("kmcp,mcp->kmc", centred, ref_c)
        with np.errstate(divide="ignore", invalid="ignore"):
            zncc = dot / (energy * ref_e[None])
        others = vis[:, idx] & (np.arange(K)[:, None] != r[None, :])  # (K, m)
        zncc = np.where(others[:, :, None] & np.isfinite(zncc), zncc, 0.0)
        score = zncc.sum(axis=0) / np.maximum(others.sum(axis=0), 1)[:, None]  # (m, C)
        contrast = ref_e / np.sqrt(P)
        textured = contrast.min(axis=1) >= min_contrast
        best = np.argmax(score, axis=1)
        s_best = score[np.arange(m), best]
        # Parabola through the best and its neighbours: sub-step offset.
        inner = (best > 0) & (best < candidates - 1)
        sub = np.zeros(m)
        if inner.any():
            i = np.flatnonzero(inner)
            y0 = score[i, best[i] - 1]
            y1 = score[i, best[i]]
            y2 = score[i, best[i] + 1]
            den = y0 - 2 * y1 + y2
            with np.errstate(divide="ignore", invalid="ignore"):
                sub[i] = np.where(den < 0, 0.5 * (y0 - y2) / den, 0.0)
        spacing = offsets[1] - offsets[0] if candidates > 1 else 0.0
        delta[idx] = offsets[best] + np.clip(sub, -0.5, 0.5) * spacing
        w = np.clip((s_best - min_score) / (1.0 - min_score), 0.0, 1.0)
        w = np.where(inner, w, 0.5 * w)
        if peak > 0:
            # Ambiguous matches (a score curve without a clear maximum: an edge along the
            # epipolar line, a repeated pattern) count less.
            w = w * np.clip((s_best - np.median(score, axis=1)) / peak, 0.0, 1.0)
        weight[idx] = np.where(textured, w, 0.0)
    return delta, weight


def _silhouette_targets(V, N_fit, cameras, masks, visible, cos, pix, zinfo, search, rim_cos):
    """Per vertex an offset delta that brings its outline projection onto the mask's border."""
    from scipy import ndimage

    n = len(V)
    delta_sum = np.zeros(n)
    count = np.zeros(n)
    for k, cam in enumerate(cameras):
        if masks is None or masks[k] is None:
            continue
        mask = np.asarray(masks[k], dtype=bool)
        zbuf, (bx, by, scale) = zinfo[k]
        footprint = np.isfinite(zbuf)
        # Pixels of the mesh's footprint that touch its outside: the current outline.
        outline = footprint & ~ndimage.binary_erosion(footprint, iterations=2, border_value=0)
        outline |= ~footprint & ndimage.binary_dilation(footprint, iterations=2)
        rim = visible[k] & (np.abs(cos[k]) < rim_cos) & outline[by, bx]
        idx = np.flatnonzero(rim)
        if len(idx) == 0:
            continue
        outside = ndimage.distance_transform_edt(~mask)
        inside = ndimage.distance_transform_edt(mask)
        signed = (outside - inside).astype(np.float32)  # pixels, > 0 outside the foreground
        p = pix[k, idx]
        s = sample_bilinear(signed, p[:, 0], p[:, 1]).astype(np.float64)
        # Image speed of the point along its normal: finite difference of the projection.
        eps = 1e-3 * search
        moved = cam.project(V[idx] + eps * N_fit[idx])
        g = (moved - p) / eps
        # The rate of change of the signed distance along the normal (its gradient . g), so the
        # linearised step -D / (grad D . g) moves the point onto the border from either side.
        gy, gx = np.gradient(signed)
        grad = np.column_stack([sample_bilinear(gx, p[:, 0], p[:, 1]),
                                sample_bilinear(gy, p[:, 0], p[:, 1])]).astype(np.float64)
        speed = np.einsum("ij,ij->i", g, grad)  # d(signed distance)/d delta
        ok = np.abs(speed) > 1e-6 * np.linalg.norm(g, axis=1).clip(1e-12)
        d = np.zeros(len(idx))
        d[ok] = -s[ok] / speed[ok]
        ok &= np.abs(d) <= 2 * search
        delta_sum[idx[ok]] += d[ok]
        count[idx[ok]] += 1
    delta = np.divide(delta_sum, count, out=np.zeros(n), where=count > 0)
    return delta, count > 0


def refine_surface(vertices, triangles, cameras, images, *, fixed=None, parts=None, masks=None, search=None,
                   levels=3, candidates=9, patch=5, smoothness=0.5, min_score=0.3, min_contrast=2e-3, peak=0.3,
                   min_cos=0.25, rim_cos=0.2, silhouette_weight=1.0, prior=0.02, depth_tolerance=0.003,
                   zbuffer_size=1024, progress=None, usable=None):
    """Move the vertices along their normals to agree with the photos (module docstring).

    Parameters
    ----------
    vertices : (N, 3) the fitted mesh, in the cameras' world coordinates
    triangles : (M, 3) vertex indices
    cameras : list of K ``core.camera.Camera``; only these photos are used
    images : list of K (H, W, 3) or (H, W) float arrays in linear light, the cameras' sizes
    fixed : vertex indices that keep their position (the clicked features), or a dict
        {vertex index: offset}; default none
    parts : the mesh's parts (``core.head_parts``: the parts file's content, e.g.
        ``parts_if_default_head(vertices)``) or None: each rigid part moves by rigid motions,
        never bent (module docstring, "Rigid parts"); its vertices' ``offsets`` are the normal
        components of its motion
    masks : list of K (H, W) bool foreground masks or None each (no silhouette term for it)
    search : the coarsest pass's range +-search along the normal, world units
        (default 1.5 % of the bounding box's diagonal: 3-4 mm on a head)
    levels : coarse-to-fine passes (each halves the range and the patch spacing)
    candidates : offsets tried per pass (odd)
    patch : p, the patch is p x p points
    smoothness : lambda > 0, the membrane weight against the data weights (each at most 1); chosen
        from the photos by ``core.refine_smoothness.choose_smoothness``
    prior : epsilon / lambda, the pull of every offset toward 0 (the fit): unseen vertices
        return to the fit within about sqrt(1 / prior) edges of the seen ones
    min_score, min_contrast : ZNCC below ``min_score`` gives no data; nor does a reference
        patch whose grey standard deviation is below ``min_contrast`` (linear light)
    peak : a match counts fully only when its score exceeds the median score of the
        candidates by ``peak`` (0: no such test)
    min_cos : a photo sees a vertex only from at least this cos theta
    rim_cos : |cos theta| below which a vertex on the outline counts for the silhouette term
    silhouette_weight : data weight of a silhouette target
    depth_tolerance : the visibility test's depth tolerance, a fraction of the diagonal
    zbuffer_size : the z-buffers' longer side in pixels
    progress : ``progress(fraction, text)``
    usable : list of K (H, W) bool arrays or None each: True where photo k may be used (the
        bake's masks, ``core.texture.bake_texture``: hair, glasses or a hand painted False).
        A vertex whose pixel in photo k is False counts as not seen by photo k for the photo
        term (its patches would compare the hand, not the face); the silhouette term is not
        affected (it uses ``masks``)

    Returns
    -------
    RefineResult

    Examples
    --------
    A flat square seen by nobody stays where it is:

    >>> from core.camera import Camera
    >>> V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    >>> cam = Camera(np.eye(3), [0, 0, -5], 100, [50, 50], 100, 100)
    >>> r = refine_surface(V, [[0, 1, 2], [0, 2, 3]], [cam], [np.zeros((100, 100))])
    >>> float(np.abs(r.offsets).max())
    0.0
    """
    from scipy import ndimage, sparse
    from scipy.sparse.linalg import spsolve

    from .similarity import apply_similarity, umeyama

    V0 = np.asarray(vertices, dtype=np.float64)
    tris = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    n = len(V0)
    K = len(cameras)
    if len(images) != K:
        raise ValueError(f"{K} cameras but {len(images)} images")
    if masks is not None and len(masks) != K:
        raise ValueError(f"{K} cameras but {len(masks)} masks")
    greys0 = [grey(img) for img in images]
    for k, (cam, g) in enumerate(zip(cameras, greys0)):
        if g.shape != (cam.height, cam.width):
            raise ValueError(f"image {k} is {g.shape[1]} x {g.shape[0]}, its camera {cam.width} x {cam.height}")
    if usable is not None:
        if len(usable) != K:
            raise ValueError(f"{K} cameras but {len(usable)} usable masks")
        usable = [None if u is None else np.asarray(u, dtype=bool) for u in usable]
        for k, (cam, u) in enumerate(zip(cameras, usable)):
            if u is not None and u.shape != (cam.height, cam.width):
                raise ValueError(f"usable mask {k} is {u.shape[1]} x {u.shape[0]}, its camera "
                                 f"{cam.width} x {cam.height}")
    # Each photo at its working resolution (``core.working_resolution``): the patches' spacing and
    # the outline test count pixels, and were measured where the head is a few hundred across.
    working = [working_photo(V0, cam, g) for cam, g in zip(cameras, greys0)]
    cameras, greys0 = [w[0] for w in working], [w[1] for w in working]
    if masks is not None:
        masks = [working_mask(m, w[2], 0.5) for m, w in zip(masks, working)]
    if usable is not None:
        usable = [working_mask(u, w[2], 1.0) for u, w in zip(usable, working)]
    diagonal = float(np.linalg.norm(V0.max(axis=0) - V0.min(axis=0))) or 1.0
    if search is None:
        search = 0.015 * diagonal
    tolerance = depth_tolerance * diagonal
    N_fit = vertex_normals(V0, tris)
    L = edge_laplacian(n, tris)
    fixed_value = {}
    if fixed is not None:
        if isinstance(fixed, dict):
            fixed_value = {int(i): float(d) for i, d in fixed.items()}
        else:
            fixed_value = {int(i): 0.0 for i in np.asarray(fixed, dtype=np.int64).ravel()}
    rigid = []  # vertex ranges of the rigid parts
    for part in (parts or {}).get("parts", []):
        first, count = int(part["first"]), int(part["count"])
        if first < 0 or count < 1 or first + count > n:
            raise ValueError(f"part {part.get('name')!r}: vertices {first}..{first + count - 1} outside the "
                             f"mesh's 0..{n - 1}")
        if part.get("rigid"):
            rigid.append(slice(first, first + count))
    # Each rigid part's current vertex positions (its rigid motion is the state, not offsets).
    placed = [V0[part].copy() for part in rigid]

    def surface(D):
        """The refined positions: x_i = v_i + d_i n_i, a rigid part's where its motion put it."""
        X = V0 + D[:, None] * N_fit
        for part, X_part in zip(rigid, placed):
            X[part] = X_part
        return X

    is_fixed = np.zeros(n, dtype=bool)
    fixed_idx = np.array(sorted(fixed_value), dtype=np.int64)
    is_fixed[fixed_idx] = True
    held = [bool(is_fixed[part].any()) for part in rigid]  # a part with a fixed vertex stays put
    free = np.flatnonzero(~is_fixed)
    d_fixed = np.array([fixed_value[i] for i in fixed_idx.tolist()])
    used = np.bincount(tris.ravel(), minlength=n) > 0
    D = np.zeros(n)
    D[fixed_idx] = d_fixed
    confidence = np.zeros(n)
    passes = []
    for level in range(levels):
        step = 2.0 ** (levels - 1 - level)
        s = search / 2.0 ** level
        if progress is not None:
            progress(level / levels, f"refine pass {level + 1} of {levels}")
        greys = [ndimage.gaussian_filter(g, 0.5 * step) if step > 1 else g for g in greys0]
        V = surface(D)
        N_now = vertex_normals(V, tris)
        visible = np.zeros((K, n), dtype=bool)
        cos = np.zeros((K, n))
        pix = np.zeros((K, n, 2))
        depth = np.ones((K, n))
        zinfo = []
        for k, cam in enumerate(cameras):
            vis_k, cos[k], pix[k], depth[k], zbuf, where = _visibility(V, N_now, tris, cam, tolerance, zbuffer_size)
            visible[k] = vis_k & used
            zinfo.append((zbuf, where))
        seen = visible & (cos >= min_cos)
        if usable is not None:
            for k, u in enumerate(usable):
                if u is not None:
                    px = np.clip(pix[k].astype(np.int64), 0, [u.shape[1] - 1, u.shape[0] - 1])
                    seen[k] &= u[px[:, 1], px[:, 0]]
        delta, w = _photo_targets(V, N_fit, N_now, cameras, greys, seen, cos, depth, s, candidates, patch,
                                  step, min_score, min_contrast, peak)
        target = D + delta
        if masks is not None:
            d_sil, has_sil = _silhouette_targets(V, N_fit, cameras, masks, visible, cos, pix, zinfo, s, rim_cos)
            ws = np.where(has_sil, silhouette_weight, 0.0)
            total = w + ws
            with np.errstate(invalid="ignore", divide="ignore"):
                target = np.where(total > 0, (w * (D + delta) + ws * (D + d_sil)) / np.where(total > 0, total, 1), D)
            w = total
        for j, part in enumerate(rigid):
            # The rigid motion taking the part's vertices closest to their targets, weighted by
            # the targets' confidence; the vertices without data ask (faintly) to stay, so that a
            # part seen through a slit does not turn freely about it.
            wp = w[part]
            if held[j] or not wp.max() > 0:
                continue
            goal = V[part] + (target[part] - D[part])[:, None] * N_fit[part]
            motion = umeyama(V[part], goal, with_scale=False, weights=np.maximum(wp, 1e-3 * wp.max()))
            placed[j] = apply_similarity(V[part], *motion)
        # (W + lambda L + eps I) d = W d*, fixed offsets moved to the right-hand side.
        eps = prior * smoothness
        A = (sparse.diags(w) + smoothness * L + eps * sparse.identity(n)).tocsr()
        rhs = w * target
        if len(fixed_idx):
            rhs = rhs - A[:, fixed_idx] @ d_fixed
        A_ff = A[free][:, free]
        D_new = D.copy()
        D_new[free] = spsolve(A_ff.tocsc(), rhs[free])
        D_new[fixed_idx] = d_fixed
        passes.append({"search": float(s), "step_px": float(step), "data_vertices": int((w > 0).sum()),
                       "median_abs_delta": float(np.median(np.abs(delta[w > 0]))) if (w > 0).any() else 0.0})
        D = D_new
        for part, X_part in zip(rigid, placed):  # reported: the normal part of the motion
            D[part] = np.einsum("ij,ij->i", X_part - V0[part], N_fit[part])
        confidence = w
    if progress is not None:
        progress(1.0, "refined")
    return RefineResult(vertices=surface(D), offsets=D, normals=N_fit, confidence=confidence,
                        passes=passes, working_blocks=[w[2] for w in working])
