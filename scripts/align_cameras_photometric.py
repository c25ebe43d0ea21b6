"""An experiment, not part of the product: does photometric camera alignment close the gap between
detected and clicked points in issue 15's held-back check? (docs/benchmarks.md, "A dry run of the
held-back check".)

    OPENBLAS_NUM_THREADS=1 FACESYNTH_SHARED_DATA=/work/shared/data \\
    .venv-core/bin/python scripts/align_cameras_photometric.py --photos DIR/photos \\
        --points DIR/detected.json [--truth DIR/truth_cameras.json] \\
        [--variants fit,own,joint,strict,joint_refined] [--rounds 2] [--focal] [--refine] [--score-rounds] \\
        [--feature-weight 0] [--hull-points P.json] [--size S] [--out OUT.json] \\
        [--cameras-from OUT.json:VARIANT] [--realign-refined] [--geo-rounds 2] [--seidel]
    .venv-core/bin/python scripts/align_cameras_photometric.py --summarise OUT.json ... [--truth T.json]

(``DIR`` from ``scripts/detect_renders.py``; ``--summarise`` prints the tables of ``--out`` files.)

The fit is the held-back check's own (``bench.leave_one_out_real.prepare``: ``python -m core fit``
on all the photos, the default head). Then each camera is moved (6 dof, and the focal length with
``--focal``) so that the fitted head, textured by a bake from OTHER photos only, seen through it,
agrees with its photo: direct image alignment (the photometric term of Zhou and Koltun 2014,
"Color Map Optimization for 3D Reconstruction", with the geometry and the texture held fixed).

Alignment of camera k against a texture ``A`` (``align_camera``):

- the head is rasterised through camera k (full resolution, ``bench.leave_one_out.rasterise``, the
  scorer's own renderer), giving per pixel the surface point X_i and the texture's colour;
- both the rendering and photo k become the signal ``g = sqrt(luminance)`` (roughly perceptual),
  block-averaged to pyramid level s (8, 4, 2, 1 by default), high-passed by a masked Gaussian
  (``g - G_sigma * (g m) / G_sigma * m``, sigma 3 level pixels, m the head's region at the current
  pose): the low frequencies carry the light, which differs between photos (a head turning under
  fixed lights) and which no pose can explain;
- the cost is sum_i rho(D_k(pi(X_i; p)) - a c_i) over the head's pixels (eroded 2 px, normals
  facing the camera with cos > 0.25, texels that some other photo saw), D_k the photo's signal,
  c_i the rendering's, a one contrast ratio (fixed per rendering), rho Huber (1.345 sigma_MAD),
  p the pose increment x_c' = exp([w]_x) x_c + v (and the focal f);
- Levenberg-Marquardt on p (7 or 6 parameters; Jacobian grad D_k . d pi / d x_c . d x_c / dp),
  the rendering (X_i, c_i, the mask) redone from the moved camera 3 times per level.

What each variant's cameras see (the texture of every prediction is then baked, as the scorer
does, from the photos other than the left-out one k, through the variant's cameras):

- ``fit``: the fit's cameras (today; reproduces the held-back check's numbers).
- ``own``: for left-out k, camera k alone aligned to photo k against the texture baked from the
  other 7 photos through the fit's cameras; the other cameras stay the fit's. Photo k's colours
  touch only camera k's pose, never the texture of its prediction.
- ``joint``: ``--rounds`` rounds, all 8 cameras at once (Jacobi): camera j aligned to photo j against
  the texture baked from the other 7 through the previous round's cameras. One set of cameras for
  all left-out views: like the fit, it uses every photo, so the other cameras of left-out k were
  moved partly by photo k's colours (in the textures they were aligned against); the texture of
  k's prediction is still baked only from the others' pixels.
  With ``--seidel``, Gauss-Seidel instead: camera j against the others as already moved in the
  round (what ``core.camera_align.align_cameras`` does).
- ``joint_refined`` (with ``--cameras-from OUT.json:joint``, an earlier run's joint cameras): then
  ``--geo-rounds`` times the fitted head refined (``core.refine``) to all the photos through the
  current cameras and one joint round on that head. The head of every prediction is still the
  fit's (refined, for "+ refine", from the other photos only): the refined head only moves the
  cameras, as the joint rounds' textures do.
- ``strict``: for each left-out k separately, the ``joint`` rounds among the 7 others only (photo k
  never read), then camera k aligned to photo k against the texture of the 7 aligned cameras.
  Photo k's colours reach nothing but camera k's pose.

Scored exactly as ``python -m bench leave_one_out_real``: face region = the rendered head's pixels
through camera k (the variant's) inside the hull of photo k's points, eroded 1 px; PSNR in sRGB;
the texture's side as the scorer picks it (1024 here); variants before (mean), after (select),
view-dependent (the add-on's material on the after bake), after, local levelling; with
``--refine`` also after + refine and view-dependent + refine (the refinement keeps the default
head's eyeballs rigid, as the scorer's does); with ``--realign-refined`` camera k alone is then aligned
to photo k again against the refined head's bake of the others before its "+ refine" predictions
(photo k's colours reach only camera k's pose). ``--cameras-from OUT.json:VARIANT`` scores that
variant with the cameras an earlier ``--out`` stored instead of aligning again. With ``--truth`` each camera's rotation error against the true camera is
printed (``scripts/match_cameras.py``'s ``errors``: the fitted features aligned to the true ones
by a similarity first).
"""
import argparse
import copy
import json
import pathlib
import shutil
import sys
import tempfile
import time

import numpy as np

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "scripts"))



# ------------------------------------------------------------------------------------------------
# Signals


# The signals and the camera increment are the product's (core.camera_align, which this
# experiment led to); the alignment below is the experiment's own (Jacobi by default, the feature
# anchor, the per-round scoring).
from core.camera_align import grey, masked_highpass, moved  # noqa: E402
from core.working_resolution import block_mean, scaled  # noqa: E402


# ------------------------------------------------------------------------------------------------
# Alignment


def model_view(V, T, tri_uvs, N, cam, texture, seen_map, s):
    """Per level-s pixel: surface point, rendering's grey, validity (see the module docstring)."""
    from bench.leave_one_out import rasterise, render_texture_map

    rgb, tid_full = render_texture_map(V, T, tri_uvs, cam, texture)
    seen, _ = render_texture_map(V, T, tri_uvs, cam, np.repeat(seen_map[..., None], 3, axis=2).astype(np.float32))
    cover = block_mean((tid_full >= 0).astype(np.float64), s)
    g = block_mean(grey(rgb), s)
    seen_s = block_mean(seen[..., 0].astype(np.float64), s)
    cs = scaled(cam, s)
    tid, bary = rasterise(V, T, cs, 1)
    tid, bary = tid[: g.shape[0], : g.shape[1]], bary[: g.shape[0], : g.shape[1]]
    hit = tid >= 0
    X = np.zeros(tid.shape + (3,))
    X[hit] = np.einsum("nk,nkc->nc", bary[hit], V[T[tid[hit]]])
    n = np.zeros(tid.shape + (3,))
    n[hit] = np.einsum("nk,nkc->nc", bary[hit], N[T[tid[hit]]])
    d = cam.center - X
    cos = (n * d).sum(axis=2) / np.maximum(np.linalg.norm(n, axis=2) * np.linalg.norm(d, axis=2), 1e-12)
    region = hit & (cover > 0.999)
    return X, g, region, cos, seen_s


def align_camera(V, T, tri_uvs, N, cam, texture, seen_map, photo, levels=(8, 4, 2, 1), renders=3, inner=4,
                 sigma=3.0, focal=False, log=None, features=None, feature_weight=0.0, feature_px=2.4):
    """Camera ``cam`` moved so that the head textured with ``texture`` agrees with ``photo`` (the
    module docstring). ``seen_map`` (S, S) in [0, 1]: where some photo of the texture saw the
    texel. ``features`` = (P (n, 3) fitted feature positions, uv (n, 2) the photo's points) and
    ``feature_weight`` lam > 0 add lam sum_f |pi(P_f) - uv_f|^2 / feature_px^2 to the cost, the
    photometric term counted in units of its own robust variance (an anchor to the detected points
    against the weak mode of moving every camera round the head together). Returns the moved camera."""
    from scipy import ndimage

    from core.raster import sample_bilinear

    photo_g = grey(photo)
    npar = 7 if focal else 6
    for s in levels:
        P = block_mean(photo_g, s)
        for _ in range(renders):
            X, g, region, cos, seen_s = model_view(V, T, tri_uvs, N, cam, texture, seen_map, s)
            c_img = masked_highpass(g, region, sigma)
            D = masked_highpass(P, region, sigma)
            use = ndimage.binary_erosion(region, iterations=2) & (cos > 0.25) & (seen_s > 0.5)
            if use.sum() < 50:
                break
            Dy, Dx = np.gradient(D)
            Xi, ci = X[use], c_img[use]
            a = np.std(D[use]) / max(np.std(ci), 1e-9)
            cs = scaled(cam, s)
            grad = np.dstack([Dx, Dy]).astype(np.float32)
            Df = D.astype(np.float32)

            use_features = features is not None and feature_weight > 0
            if use_features:
                FP, Fuv = features[0], features[1] / s

            def evaluate(p):
                c2 = moved(cs, p)
                xc = c2.to_camera(Xi)
                px = c2.focal_px * xc[:, :2] / xc[:, 2:3] + c2.principal_point
                r = sample_bilinear(Df, px[:, 0], px[:, 1]).astype(np.float64) - a * ci
                return r, xc, px

            def feature_terms(p):
                c2 = moved(cs, p)
                xc = c2.to_camera(FP)
                e = c2.focal_px * xc[:, :2] / xc[:, 2:3] + c2.principal_point - Fuv
                return e, xc, c2.focal_px

            def robust_cost(r, delta, p=None):
                ar = np.abs(r)
                cost = np.where(ar <= delta, 0.5 * r * r, delta * (ar - 0.5 * delta)).sum()
                if use_features:
                    e = feature_terms(p)[0]
                    cost += 0.5 * feature_weight * (delta / 1.345) ** 2 * (e ** 2).sum() / (feature_px / s) ** 2
                return cost

            p = np.zeros(npar)
            r, xc, px = evaluate(p)
            delta = 1.345 * 1.4826 * np.median(np.abs(r - np.median(r))) + 1e-9
            cost = robust_cost(r, delta, p)
            lam = 1e-3
            for _ in range(inner):
                gxy = sample_bilinear(grad, px[:, 0], px[:, 1]).astype(np.float64)
                f = cs.focal_px * np.exp(p[6]) if focal else cs.focal_px
                z = xc[:, 2]
                # d pi / d x_c = f / z [[1, 0, -x/z], [0, 1, -y/z]]
                dpi = np.zeros((len(z), 2, 3))
                dpi[:, 0, 0] = f / z
                dpi[:, 1, 1] = f / z
                dpi[:, 0, 2] = -f * xc[:, 0] / z ** 2
                dpi[:, 1, 2] = -f * xc[:, 1] / z ** 2
                gx = np.einsum("nk,nkc->nc", gxy, dpi)  # d r / d x_c
                J = np.zeros((len(z), npar))
                # the increment is composed on the left of the current (moved) camera: d x_c = -[x_c]_x dw + dv
                J[:, 0:3] = np.cross(xc, gx)  # gx . (-[x_c]_x dw) = (x_c x gx) . dw
                J[:, 3:6] = gx
                if focal:
                    J[:, 6] = (gxy * (f * xc[:, :2] / z[:, None])).sum(axis=1)
                w = np.where(np.abs(r) <= delta, 1.0, delta / np.maximum(np.abs(r), 1e-12))
                A = J.T @ (J * w[:, None])
                b = J.T @ (w * r)
                if use_features:
                    e, fxc, ff = feature_terms(p)
                    fz = fxc[:, 2]
                    Jf = np.zeros((len(fz), 2, npar))
                    for row in range(2):
                        d = np.zeros((len(fz), 3))
                        d[:, row] = ff / fz
                        d[:, 2] = -ff * fxc[:, row] / fz ** 2
                        Jf[:, row, 0:3] = np.cross(fxc, d)
                        Jf[:, row, 3:6] = d
                        if focal:
                            Jf[:, row, 6] = ff * fxc[:, row] / fz
                    Jf = Jf.reshape(-1, npar)
                    scale_f = feature_weight * (delta / 1.345) ** 2 / (feature_px / s) ** 2
                    A = A + scale_f * Jf.T @ Jf
                    b = b + scale_f * Jf.T @ e.reshape(-1)
                improved = False
                for _ in range(6):
                    step = -np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), b)
                    # compose: the new increment on top of p (exact for the camera, see ``moved``)
                    trial_cam = moved(moved(cs, p), np.r_[step[:6], step[6:] if focal else []])
                    q = _increment_between(cs, trial_cam, focal)
                    r2, xc2, px2 = evaluate(q)
                    c2 = robust_cost(r2, delta, q)
                    if c2 < cost:
                        p, r, xc, px, cost = q, r2, xc2, px2, c2
                        lam = max(lam / 3, 1e-6)
                        improved = True
                        break
                    lam *= 4
                if not improved:
                    break
            # the level-s increment, applied to the full-resolution camera: rotation and
            # translation are the same, the focal ratio too
            cam = moved(cam, p)
            if log is not None:
                log.append((s, int(use.sum()), float(np.degrees(np.linalg.norm(p[:3]))), float(a)))
    return cam


def _increment_between(base, target, focal):
    """p with moved(base, p) == target."""
    from core.camera import rotation_vector

    dR = target.R @ base.R.T
    v = target.t - dR @ base.t
    p = np.r_[rotation_vector(dR), v]
    if focal:
        p = np.r_[p, np.log(target.focal_px / base.focal_px)]
    return p


# ------------------------------------------------------------------------------------------------
# The pipeline


class Scene:
    """The held-back check's fit: cameras, photos, head, face hulls, texture size."""

    def __init__(self, photos_dir, points_file, work):
        from bench.leave_one_out import render_texture_map
        from bench.leave_one_out_real import REFERENCE_FACE_PIXELS, SIZE, hull_mask, prepare
        from core.formats import read_cameras
        from core.imageio import read_photo
        from core.obj import read_obj
        from core.texture import vertex_normals

        points_path, _, self.notes = prepare(work, photos_dir, points_file, align=False)  # it aligns itself
        points = json.loads(points_path.read_text())
        cams_file = read_cameras(work / "fit" / "cameras.json")
        self.cams_file = cams_file
        self.cameras = cams_file.cameras
        self.points3d = cams_file.points3d
        self.names = [pathlib.Path(c.image).name for c in self.cameras]
        self.images = [read_photo(cams_file.base_dir / c.image) for c in self.cameras]
        named = {pathlib.Path(p["image"]).name: p["points"] for p in points["photos"]}
        self.named = named
        mesh = read_obj(work / "fit" / "fitted.obj")
        self.V, self.T, self.tri_uvs = mesh.vertices, mesh.triangles(), mesh.triangle_uvs()
        self.N = vertex_normals(self.V, self.T)
        self.hulls = [hull_mask(list(named[n].values()), c.width, c.height) for n, c in zip(self.names, self.cameras)]
        face_pixels = np.median([(h & (render_texture_map(self.V, self.T, self.tri_uvs, c, np.zeros((4, 4, 3), np.float32))[1]
                                       >= 0)).sum() for h, c in zip(self.hulls, self.cameras)])
        scale = max(1.0, float(np.sqrt(face_pixels / REFERENCE_FACE_PIXELS)))
        self.size = int(min(2048, SIZE * 2 ** max(0, int(np.ceil(np.log2(scale) - 1e-9)))))

    def bake(self, cams, views, **kwargs):
        from core.texture import bake_texture

        return bake_texture(self.V, self.T, self.tri_uvs, [cams[j] for j in views], [self.images[j] for j in views],
                            self.size, **kwargs)

    feature_weight = 0.0

    def align(self, cams, k, views, focal, log=None):
        """Camera k aligned to photo k against the select bake of ``views`` (k not among them); with
        ``feature_weight`` > 0 also to photo k's own points (the fit's 3D features)."""
        assert k not in views
        result = self.bake(cams, views, blend="select")
        seen = (result.coverage > 0.05).astype(np.float32)
        own = self.named[self.names[k]]
        common = [n for n in own if n in self.points3d]
        features = (np.array([self.points3d[n] for n in common]), np.array([own[n] for n in common]))
        return align_camera(self.V, self.T, self.tri_uvs, self.N, cams[k], result.texture, seen, self.images[k],
                            focal=focal, log=log, features=features, feature_weight=self.feature_weight)

    def joint(self, cams, members, rounds, focal, tag="", score_rounds=False):
        """``rounds`` Jacobi rounds over ``members``: each aligned against the bake of the other members.
        ``score_rounds``: print the after (select) median over all views after each round."""
        cams = list(cams)
        for r in range(rounds):
            new = list(cams)
            for j in members:
                log = []
                # Gauss-Seidel (--seidel): against the cameras already moved in this round.
                new[j] = self.align(new if self.seidel else cams, j, [i for i in members if i != j], focal, log)
                print(f"  {tag}round {r + 1} camera {self.names[j]}: moved {_angle(cams[j], new[j]):.2f} deg "
                      f"(levels: {' '.join(f'{s}:{d:.2f}' for s, _, d, _ in log)})", flush=True)
            cams = new
            if score_rounds and r < rounds - 1:
                after = [self.score(cams, k, labels=("after",))["after"] for k in range(len(cams))]
                print(f"  {tag}after round {r + 1}: after (select) median {np.median(after):.2f} dB, lowest "
                      f"{min(after):.2f} dB ({' '.join(f'{v:.2f}' for v in after)})", flush=True)
        return cams

    refine = False
    realign_refined = False
    seidel = False
    realigned = {}
    focal = False

    def score(self, cams, k, labels=None):
        """The scorer's before / after / local levelling (and, with ``refine``, after + refine) PSNR
        of left-out k with the cameras ``cams``."""
        from scipy import ndimage

        from bench.leave_one_out import render_texture_map
        from bench.leave_one_out_real import psnr, variants
        from core.colour import linear_to_srgb

        others = [j for j in range(len(cams)) if j != k]
        photo_s = linear_to_srgb(self.images[k]).astype(np.float64)
        _, tid = render_texture_map(self.V, self.T, self.tri_uvs, cams[k], np.zeros((4, 4, 3), np.float32))
        face = ndimage.binary_erosion((tid >= 0) & self.hulls[k], iterations=1)
        row = {}
        for label, kwargs in variants().items():
            if labels is not None and label not in labels:
                continue
            result = self.bake(cams, others, per_view=label == "after" and labels is None, **kwargs)
            pred = render_texture_map(self.V, self.T, self.tri_uvs, cams[k], result.texture)[0]
            row[label] = psnr(linear_to_srgb(pred), photo_s, face)
            if label == "after" and labels is None:
                row["view-dependent"] = psnr(linear_to_srgb(self.view_dependent(self.V, cams, k, others, result)),
                                             photo_s, face)
        if self.refine and labels is None:
            from core.formats import read_landmarks
            from core.head_parts import parts_if_default_head
            from core.refine import refine_surface
            from core.texture import bake_texture

            landmarks = read_landmarks(REPO / "core" / "data" / "generic_head_landmarks.json", n_vertices=len(self.V))
            ocams, oimgs = [cams[j] for j in others], [self.images[j] for j in others]
            refined = refine_surface(self.V, self.T, ocams, oimgs, fixed=sorted(landmarks.values()),
                                     parts=parts_if_default_head(self.V)).vertices
            if self.realign_refined:
                # Camera k (only) aligned to photo k against the refined head's bake of the others: photo
                # k's colours reach nothing but camera k's pose, as in ``own``.
                from core.texture import vertex_normals

                sel = bake_texture(refined, self.T, self.tri_uvs, ocams, oimgs, self.size, blend="select")
                ck = align_camera(refined, self.T, self.tri_uvs, vertex_normals(refined, self.T), cams[k],
                                  sel.texture, (sel.coverage > 0.05).astype(np.float32), self.images[k],
                                  focal=self.focal)
                print(f"  realigned {self.names[k]} on the refined head: moved {_angle(cams[k], ck):.2f} deg", flush=True)
                cams = [ck if j == k else c for j, c in enumerate(cams)]
                self.realigned[k] = ck  # its error is reported with the row (the face mask stays camera k's before)
            result = bake_texture(refined, self.T, self.tri_uvs, ocams, oimgs, self.size, per_view=True,
                                  **variants()["after"])
            pred = render_texture_map(refined, self.T, self.tri_uvs, cams[k], result.texture)[0]
            row["after + refine"] = psnr(linear_to_srgb(pred), photo_s, face)
            row["view-dependent + refine"] = psnr(linear_to_srgb(self.view_dependent(refined, cams, k, others, result)),
                                                  photo_s, face)
        return row

    def view_dependent(self, V, cams, k, others, result):
        """The view-dependent material's picture of left-out k (``bench.leave_one_out_real``'s)."""
        from bench.leave_one_out import render_view_dependent
        from core.view_dependent import photo_directions, view_cells

        ocams = [cams[j] for j in others]
        cells = view_cells(photo_directions(V, ocams), up=(0.0, 0.0, 1.0))  # the default head: Z up
        return render_view_dependent(V, self.T, self.tri_uvs, cams[k], result, cells)[0]


def stored_cameras(scene, spec):
    """The cameras of ``--cameras-from OUT.json:VARIANT``: one set, the same for every left-out view
    (a ``fit`` or ``joint`` run; ``own`` and ``strict`` store one set per view and are refused)."""
    path, name = spec.rsplit(":", 1)
    sets = json.loads(pathlib.Path(path).read_text())["cameras"][name]
    first = next(iter(sets.values()))
    if any(d != first for d in sets.values()):
        raise SystemExit(f"{path}: the {name!r} cameras differ per left-out view; give a fit or joint run")
    if len(first) != len(scene.cameras):
        raise SystemExit(f"{path}: {len(first)} cameras stored, the fit has {len(scene.cameras)}")
    cams = []
    for c0, d in zip(scene.cameras, first):
        c = copy.copy(c0)
        c.R, c.t, c.focal_px = np.array(d["R"]), np.array(d["t"]), float(d["f"])
        cams.append(c)
    return cams


def orbited(cam, centre, degrees, seed=0):
    """``cam`` turned by ``degrees`` about a random axis through ``centre`` (the head stays in view):
    a known misplacement for the self-check ``--perturb``."""
    from core.camera import rodrigues

    axis = np.random.default_rng(seed).normal(size=3)
    Q = rodrigues(np.radians(degrees) * axis / np.linalg.norm(axis))
    out = copy.deepcopy(cam)
    # world points X seen as before from the orbited camera when X' = centre + Q (X - centre)
    out.R = cam.R @ Q.T
    out.t = cam.t - out.R @ centre + cam.R @ centre
    return out


def _angle(a, b):
    from core.camera import rotation_angle_deg

    return rotation_angle_deg(a.R, b.R)


def rotation_errors(scene, cams, truth):
    """Per camera (rotation error, true features' reprojection px): ``match_cameras.errors``."""
    from match_cameras import errors

    return errors(cams, scene.points3d, truth, cams)


def relative_rotation_errors(rotations, names, truth):
    """Per camera, degrees: angle(R_i Q, R_i^true), Q the one rotation of the world that best takes
    the fitted cameras' rotations onto the true ones (Q = polar(sum_i R_i^T R_i^true), the chordal
    L2 mean). Free of the gauge and of the head's shape: how well the cameras agree with each
    other (their relative rotations), which is what a bake from several of them needs."""
    by_name = {pathlib.Path(p["image"]).name: np.array(p["R"]) for p in truth["photos"]}
    true = [by_name[n] for n in names]
    M = sum(np.asarray(R).T @ Rt for R, Rt in zip(rotations, true))
    u, _, vt = np.linalg.svd(M)
    Q = u @ np.diag([1, 1, np.linalg.det(u @ vt)]) @ vt
    out = []
    for R, Rt in zip(rotations, true):
        d = np.asarray(R) @ Q @ Rt.T
        out.append(float(np.degrees(np.arccos(np.clip((np.trace(d) - 1) / 2, -1, 1)))))
    return out


def summarise(paths, truth_path, labels=("before", "after", "after, local levelling", "after + refine")):
    """Tables from the ``--out`` files: PSNR per left-out view for every (file, variant), then the
    camera errors: camera k's in the set its prediction used (``match_cameras.errors``'s rotation
    error and its true features' reprojection, px; and ``relative_rotation_errors``)."""
    truth = json.loads(pathlib.Path(truth_path).read_text()) if truth_path else None
    runs = []
    for path in paths:
        data = json.loads(pathlib.Path(path).read_text())
        for variant, rows in data["rows"].items():
            runs.append((f"{pathlib.Path(path).stem}:{variant}", rows, data["errors"].get(variant, {}),
                         data.get("cameras", {}).get(variant, {})))
    for name, rows, errs, cams in runs:
        names = list(rows)
        present = [lab for lab in labels if lab in rows[names[0]]]
        print(f"\n{name}\n\n| left out | " + " | ".join(present) + " |\n|---|" + "---|" * len(present))
        for n in names:
            print(f"| {n} | " + " | ".join(f"{rows[n][lab]:.2f}" for lab in present) + " |")
        print("| median (lowest) | " + " | ".join(
            f"{np.median([rows[n][lab] for n in names]):.2f} ({min(rows[n][lab] for n in names):.2f})"
            for lab in present) + " |")
    if truth is None:
        return
    print("\nCamera k's errors in the set its prediction used (rotation against truth, degrees / true features' "
          "reprojection, px / relative rotation, degrees):\n")
    first = runs[0][1]
    names = list(first)
    print("| cameras | " + " | ".join(n.split("_")[0] for n in names) + " | median |\n|---|" + "---|" * (len(names) + 1))
    for name, rows, errs, cams in runs:
        if not errs or not cams:
            continue
        order = list(cams[names[0]] and rows)
        cells, rot = [], []
        for k, n in enumerate(order):
            rel = relative_rotation_errors([c["R"] for c in cams[n]], order, truth)[k]
            a, px = errs[n][k]
            cells.append(f"{a:.1f} / {px:.1f} / {rel:.1f}")
            rot.append((a, px, rel))
        med = np.median(np.array(rot), axis=0)
        print(f"| {name} | " + " | ".join(cells) + f" | {med[0]:.1f} / {med[1]:.1f} / {med[2]:.1f} |")


def main(argv=None):
    if argv is None and len(sys.argv) > 1 and sys.argv[1] == "--summarise":
        truth = sys.argv[sys.argv.index("--truth") + 1] if "--truth" in sys.argv else None
        summarise([a for a in sys.argv[2:] if a.endswith(".json") and a != truth], truth)
        return 0
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--photos", required=True)
    parser.add_argument("--points", required=True)
    parser.add_argument("--truth")
    parser.add_argument("--variants", default="fit,own,joint,strict")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--focal", action="store_true", help="also align the focal length")
    parser.add_argument("--views", help="comma-separated indices of the left-out views to score (default all)")
    parser.add_argument("--feature-weight", type=float, default=0.0,
                        help="anchor to photo k's own points (0: photometric only)")
    parser.add_argument("--refine", action="store_true", help="also score after + refine (core.refine, the others)")
    parser.add_argument("--score-rounds", action="store_true", help="joint: the after median after each round")
    parser.add_argument("--hull-points", help="score over the hulls of THIS points file's points instead "
                        "(e.g. exact points' fit scored over the detected points' face region)")
    parser.add_argument("--perturb", type=float, default=0.0,
                        help="own: first orbit camera k by this many degrees about the head (a self-check)")
    parser.add_argument("--size", type=int, help="the texture's side (default: the scorer's choice)")
    parser.add_argument("--seidel", action="store_true",
                        help="joint rounds Gauss-Seidel (each camera against the others' latest) instead of Jacobi")
    parser.add_argument("--geo-rounds", type=int, default=2, help="joint_refined: refine-then-align rounds")
    parser.add_argument("--realign-refined", action="store_true",
                        help="with --refine: camera k aligned again on the refined head before its prediction")
    parser.add_argument("--cameras-from", help="OUT.json:VARIANT: take that variant's cameras from an earlier --out "
                        "instead of aligning (the variant named VARIANT here is then scored with them)")
    parser.add_argument("--out", help="JSON of the rows and the cameras' errors")
    args = parser.parse_args(argv)
    if "joint_refined" in args.variants.split(",") and not args.cameras_from:
        parser.error("joint_refined starts from stored cameras: give --cameras-from OUT.json:joint")
    if args.realign_refined and not args.refine:
        parser.error("--realign-refined acts on the + refine predictions: give --refine too")
    from threadpoolctl import threadpool_limits

    truth = json.loads(pathlib.Path(args.truth).read_text()) if args.truth else None
    work = pathlib.Path(tempfile.mkdtemp(prefix="photoalign-"))
    out = {"args": vars(args), "rows": {}, "errors": {}}
    try:
        t0 = time.perf_counter()
        scene = Scene(args.photos, args.points, work)
        scene.feature_weight, scene.refine = args.feature_weight, args.refine
        scene.realign_refined, scene.focal, scene.seidel = args.realign_refined, args.focal, args.seidel
        if args.hull_points:
            from bench.leave_one_out_real import hull_mask

            other = {pathlib.Path(p["image"]).name: p["points"]
                     for p in json.loads(pathlib.Path(args.hull_points).read_text())["photos"]}
            scene.hulls = [hull_mask(list(other[n].values()), c.width, c.height)
                           for n, c in zip(scene.names, scene.cameras)]
        if args.size:
            scene.size = args.size
        print(f"fit: {scene.notes['fit']}; texture {scene.size}^2; photos {' '.join(scene.names)}", flush=True)
        K = len(scene.cameras)
        views = [int(v) for v in args.views.split(",")] if args.views else list(range(K))
        with threadpool_limits(limits=1):
            for variant in args.variants.split(","):
                rows, errs = {}, {}
                if args.cameras_from and variant == args.cameras_from.rsplit(":", 1)[1]:
                    stored = stored_cameras(scene, args.cameras_from)
                    sets = {k: stored for k in views}
                elif variant == "fit":
                    sets = {k: scene.cameras for k in views}
                elif variant == "own":
                    sets = {}
                    for k in views:
                        log = []
                        start = scene.cameras
                        if args.perturb:
                            start = list(start)
                            start[k] = orbited(start[k], scene.V.mean(axis=0), args.perturb, seed=k)
                        ck = scene.align(start, k, [j for j in range(K) if j != k], args.focal, log)
                        print(f"  own {scene.names[k]}: moved {_angle(start[k], ck):.2f} deg"
                              + (f"; from the fit's camera: {_angle(scene.cameras[k], start[k]):.2f} deg before, "
                                 f"{_angle(scene.cameras[k], ck):.2f} deg after; its centre "
                                 f"{np.linalg.norm(scene.cameras[k].center - start[k].center):.2f} -> "
                                 f"{np.linalg.norm(scene.cameras[k].center - ck.center):.2f} units"
                                 if args.perturb else ""), flush=True)
                        sets[k] = [ck if j == k else c for j, c in enumerate(scene.cameras)]
                elif variant == "joint_refined":
                    # The stored joint cameras (--cameras-from F:joint), then --geo-rounds times: the fitted
                    # head refined to all the photos through them, and one Jacobi round on that head.
                    from core.formats import read_landmarks
                    from core.head_parts import parts_if_default_head
                    from core.refine import refine_surface
                    from core.texture import vertex_normals

                    cams = stored_cameras(scene, args.cameras_from)
                    V0, N0 = scene.V, scene.N
                    landmarks = read_landmarks(REPO / "core" / "data" / "generic_head_landmarks.json", n_vertices=len(V0))
                    for g in range(args.geo_rounds):
                        Vr = refine_surface(V0, scene.T, cams, scene.images, fixed=sorted(landmarks.values()),
                                            parts=parts_if_default_head(V0)).vertices
                        print(f"  geometry round {g + 1}: refined, moved {np.abs(Vr - V0).max():.3f} at most", flush=True)
                        scene.V, scene.N = Vr, vertex_normals(Vr, scene.T)
                        try:
                            cams = scene.joint(cams, list(range(K)), 1, args.focal, tag=f"[geo {g + 1}] ")
                        finally:
                            scene.V, scene.N = V0, N0
                    sets = {k: cams for k in views}
                elif variant == "joint":
                    cams = scene.joint(scene.cameras, list(range(K)), args.rounds, args.focal, score_rounds=args.score_rounds)
                    sets = {k: cams for k in views}
                elif variant == "strict":
                    sets = {}
                    for k in views:
                        others = [j for j in range(K) if j != k]
                        cams = scene.joint(scene.cameras, others, args.rounds, args.focal, tag=f"[k={k}] ")
                        ck = scene.align(cams, k, others, args.focal)
                        sets[k] = [ck if j == k else c for j, c in enumerate(cams)]
                else:
                    raise SystemExit(f"unknown variant {variant!r}")
                for k in views:
                    rows[scene.names[k]] = scene.score(sets[k], k)
                    if truth:
                        errs[scene.names[k]] = rotation_errors(scene, sets[k], truth)
                        if k in scene.realigned:
                            realigned = [scene.realigned[k] if j == k else c for j, c in enumerate(sets[k])]
                            rows[scene.names[k]]["camera k realigned: its rotation error, degrees (not dB)"] = \
                                rotation_errors(scene, realigned, truth)[k][0]
                    print(f"{variant} {scene.names[k]}: " + ", ".join(f"{lab} {v:.2f} dB" for lab, v in
                                                                     rows[scene.names[k]].items())
                          + (f"; camera k's rotation error {errs[scene.names[k]][k][0]:.2f} deg" if truth else ""),
                          flush=True)
                out["rows"][variant], out["errors"][variant] = rows, errs
                out.setdefault("cameras", {})[variant] = {
                    scene.names[k]: [dict(R=c.R.tolist(), t=c.t.tolist(), f=c.focal_px) for c in sets[k]] for k in views}
                print(report(variant, rows, errs, scene.names, views), flush=True)
                if args.out:
                    pathlib.Path(args.out).write_text(json.dumps(out, indent=1))
        print(f"total {time.perf_counter() - t0:.0f} s")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


def report(variant, rows, errs, names, views):
    labels = list(next(iter(rows.values())))
    lines = [f"### {variant}", "| left out | " + " | ".join(labels) + (" | camera k's rotation error |" if errs else " |"),
             "|---|" + "---|" * (len(labels) + (1 if errs else 0))]
    for k in views:
        n = names[k]
        lines.append(f"| {n} | " + " | ".join(f"{rows[n][lab]:.2f}" for lab in labels)
                     + (f" | {errs[n][k][0]:.1f} deg |" if errs else " |"))
    lines.append("| median (lowest) | " + " | ".join(
        f"{np.median([r[lab] for r in rows.values()]):.2f} ({min(r[lab] for r in rows.values()):.2f})" for lab in labels)
        + (f" | {np.median([errs[names[k]][k][0] for k in views]):.1f} deg |" if errs else " |"))
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
