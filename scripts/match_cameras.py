"""An experiment, not part of the product: do photo-to-photo matches make detected cameras agree?
(issue 15, docs/benchmarks.md, after "A dry run of the held-back check").

    .venv-core/bin/python scripts/match_cameras.py DIR/detected.json DIR/truth_cameras.json [--rounds N]

``DIR`` from ``scripts/detect_renders.py`` (``truth_cameras.json``) and ``python -m core detect``
(``detected.json``). The default head is fitted to the points (``core.fitting.fit_and_deform``);
then, ``--rounds`` times: for every pair of photos whose optical axes are within ``--pair-degrees``
of each other, the strongest corners of the first photo (one per 12 px cell, at most
``--per-pair``) among the fitted head's vertices that both photos see are matched in the second
photo by normalised cross-correlation of a (2 H + 1)^2 patch, the second photo resampled through
the fitted surface's tangent plane at the vertex (the plane-induced homography from the first
camera to the second) and searched over +-``SEARCH`` px; a match is kept when its peak is above
0.7 and 0.05 above any other peak more than 2 px away, at a sub-pixel position from a parabola
through the peak. One bundle adjustment (``core.bundle.adjust_schur``) of the cameras (focal
lengths free where the lens is unknown), the features and one point per match, the matches
weighted ``--match-weight`` times a detected point, matches with a residual above 1.5 px dropped
and adjusted again; the result moved back onto the fitted features by a similarity.

Printed per camera, before and after: the rotation error against the true camera (the fitted
features aligned to the true ones by a similarity first), and the median distance in pixels
between the true features' projections through the fitted and through the true camera.
"""
import argparse
import copy
import json
import pathlib
import sys

import numpy as np

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

H, SEARCH = 8, 14  # patch half-size and search radius, pixels


def grey(image):
    """Square root of the linear luminance: roughly perceptual, for the correlation."""
    luminance = image @ np.array([0.2126, 0.7152, 0.0722], np.float32)
    return np.sqrt(np.maximum(luminance, 0)).astype(np.float32)


def visible_vertices(cam, V, T, N):
    """(seen (V,) bool, pixels (V, 2)): in the photo (20 px in), unoccluded, cos > 0.35."""
    from core.raster import depth_buffer

    xc = cam.to_camera(V)
    pix = cam.project(V)
    face_normal = np.cross(V[T[:, 1]] - V[T[:, 0]], V[T[:, 2]] - V[T[:, 0]])
    front = np.einsum("ij,ij->i", face_normal, cam.center - V[T].mean(axis=1)) >= 0
    zbuf = depth_buffer(np.nan_to_num(pix), xc[:, 2], T[front], cam.width, cam.height)
    xi = np.clip(pix[:, 0].astype(int), 0, cam.width - 1)
    yi = np.clip(pix[:, 1].astype(int), 0, cam.height - 1)
    to_cam = cam.center - V
    cos = np.einsum("ij,ij->i", N, to_cam) / np.linalg.norm(to_cam, axis=1)
    inside = (pix[:, 0] > 20) & (pix[:, 0] < cam.width - 20) & (pix[:, 1] > 20) & (pix[:, 1] < cam.height - 20)
    return inside & (xc[:, 2] <= zbuf[yi, xi] * 1.003) & (cos > 0.35), pix


def corner_strength(g):
    """Shi-Tomasi: the smaller eigenvalue of the 7 x 7 structure tensor."""
    from scipy import ndimage

    gy, gx = np.gradient(g)
    a, b, c = (ndimage.uniform_filter(v, 7) for v in (gx * gx, gy * gy, gx * gy))
    return (a + b) / 2 - np.sqrt(((a - b) / 2) ** 2 + c * c)


def on_plane(cam, X, n, pix):
    """(m, P, 3): the points of the planes (X_m, n_m) that ``cam`` sees at pixels (m, P, 2)."""
    f = cam.focal_px
    cx, cy = cam.principal_point
    rays = np.stack([(pix[..., 0] - cx) / f, (pix[..., 1] - cy) / f, np.ones(pix.shape[:2])], axis=-1) @ cam.R
    depth = np.einsum("mk,mk->m", n, X - cam.center)[:, None] / np.einsum("mk,mpk->mp", n, rays)
    return cam.center + depth[..., None] * rays


def match_pair(ci, cj, gi, gj, X, n, pi):
    """Matches of the pixels ``pi`` of photo i in photo j: (kept indices, their pixels in j)."""
    from core.raster import sample_bilinear

    m, r = len(X), H + SEARCH
    grid = np.arange(-r, r + 1)
    ox, oy = np.meshgrid(grid, grid)
    offsets = np.stack([ox.ravel(), oy.ravel()], axis=-1).astype(np.float64)
    pj = cj.project(on_plane(ci, X, n, pi[:, None, :] + offsets[None]).reshape(-1, 3)).reshape(m, -1, 2)
    rect = sample_bilinear(gj[..., None], pj[..., 0].ravel().astype(np.float32),
                           pj[..., 1].ravel().astype(np.float32)).reshape(m, 2 * r + 1, 2 * r + 1)
    tx, ty = np.meshgrid(np.arange(-H, H + 1), np.arange(-H, H + 1))
    tmpl = sample_bilinear(gi[..., None], (pi[:, 0, None] + tx.ravel()).ravel().astype(np.float32),
                           (pi[:, 1, None] + ty.ravel()).ravel().astype(np.float32)).reshape(m, 2 * H + 1, 2 * H + 1)
    tmpl = tmpl - tmpl.mean(axis=(1, 2), keepdims=True)
    tmpl /= np.maximum(np.linalg.norm(tmpl.reshape(m, -1), axis=1), 1e-9)[:, None, None]
    win = np.lib.stride_tricks.sliding_window_view(rect, (2 * H + 1, 2 * H + 1), axis=(1, 2))
    centred = win - win.mean(axis=(3, 4), keepdims=True)
    ncc = np.einsum("msthw,mhw->mst", centred, tmpl) / np.maximum(
        np.sqrt(np.einsum("msthw,msthw->mst", centred, centred)), 1e-9)
    S = ncc.shape[1]
    flat = ncc.reshape(m, -1)
    best = flat.argmax(axis=1)
    by, bx = np.divmod(best, S)
    peak = flat[np.arange(m), best]
    yy, xx = np.divmod(np.arange(S * S), S)
    far = (np.abs(yy[None] - by[:, None]) > 2) | (np.abs(xx[None] - bx[:, None]) > 2)
    second = np.where(far, flat, -1.0).max(axis=1)
    ok = np.flatnonzero((by > 0) & (by < S - 1) & (bx > 0) & (bx < S - 1) & (peak > 0.7) & (peak - second > 0.05))
    b_y, b_x = by[ok], bx[ok]
    c = ncc[ok, b_y, b_x]
    left, right = ncc[ok, b_y, b_x - 1], ncc[ok, b_y, b_x + 1]
    up, down = ncc[ok, b_y - 1, b_x], ncc[ok, b_y + 1, b_x]
    shift = np.column_stack([b_x - SEARCH + 0.5 * (left - right) / np.minimum(left - 2 * c + right, -1e-9),
                             b_y - SEARCH + 0.5 * (up - down) / np.minimum(up - 2 * c + down, -1e-9)])
    # pixel pi of photo i is seen in photo j where the plane puts pi + shift
    return ok, cj.project(on_plane(ci, X[ok], n[ok], (pi[ok] + shift)[:, None, :])[:, 0])


def adjust_with_matches(points, result, cams, V, T, N, images, corners, args):
    """One round: matches with the current cameras, then the bundle adjustment (see top)."""
    from core.bundle import adjust_schur, residuals
    from core.fitting import _confidence_weight, refine_focal_bounds
    from core.similarity import apply_similarity, transform_camera, umeyama

    K = len(cams)
    seen = [visible_vertices(c, V, T, N) for c in cams]
    tracks = []
    for i in range(K):
        for j in range(i + 1, K):
            angle = np.degrees(np.arccos(np.clip(cams[i].R[2] @ cams[j].R[2], -1, 1)))
            both = np.flatnonzero(seen[i][0] & seen[j][0])
            if angle > args.pair_degrees or len(both) == 0:
                continue
            pi = seen[i][1][both]
            score = corners[i][pi[:, 1].astype(int), pi[:, 0].astype(int)]
            cell = (pi[:, 1] // 12).astype(int) * 100000 + (pi[:, 0] // 12).astype(int)
            order = np.lexsort((-score, cell))
            first = order[np.r_[True, cell[order][1:] != cell[order][:-1]]]
            chosen = first[np.argsort(-score[first])][: args.per_pair]
            vertices = both[chosen[score[chosen] > 1e-4]]
            ok, pj = match_pair(cams[i], cams[j], images[i], images[j], V[vertices], N[vertices],
                                seen[i][1][vertices])
            tracks += [(i, a, j, b, V[v]) for a, b, v in zip(seen[i][1][vertices[ok]], pj, vertices[ok])]
            print(f"  photos {i}-{j} ({angle:.0f} degrees): {len(vertices)} tried, {len(ok)} matched")
    names = sorted(result.points3d)
    index = {name: k for k, name in enumerate(names)}
    nf = len(names)
    cam_l, pt_l, xy_l, w_l = [], [], [], []
    for k, photo in enumerate(points.photos):
        for name, uv in photo.points.items():
            if name in index:
                cam_l.append(k)
                pt_l.append(index[name])
                xy_l.append(np.asarray(uv) - photo.principal_point)
                w_l.append(_confidence_weight(photo, name))
    n_seen = np.bincount(pt_l, minlength=nf)
    for m, (i, a, j, b, _) in enumerate(tracks):
        for k, p in ((i, a), (j, b)):
            cam_l.append(k)
            pt_l.append(nf + m)
            xy_l.append(p - points.photos[k].principal_point)
            w_l.append(args.match_weight)
    cam_a, pt_a, xy_a, w_a = np.array(cam_l), np.array(pt_l), np.array(xy_l), np.array(w_l)
    P = np.array([result.points3d[name] for name in names])
    P_all = np.vstack([P, np.array([tr[4] for tr in tracks]).reshape(-1, 3)])
    R = np.array([c.R for c in cams])
    t = np.array([c.t for c in cams])
    f = np.array([c.focal_px for c in cams])
    known = np.array([bool(p.focal_px) for p in points.photos])
    free = np.r_[n_seen >= 2, np.ones(len(tracks), bool)]
    use = free[pt_a]
    for _ in range(2):
        R2, t2, f2, P2, _info = adjust_schur(R, t, f, P_all, cam_a[use], pt_a[use], xy_a[use], focal_free=~known,
                                             point_free=free, weights=w_a[use],
                                             focal_bounds=refine_focal_bounds(points.photos))
        error = np.linalg.norm(residuals(R2, t2, f2, P2, cam_a, pt_a, xy_a)[0], axis=1)
        is_match = pt_a >= nf
        print(f"  {len(tracks)} matches: residual median {np.median(error[is_match & use]):.2f} px, "
              f"features rms {np.sqrt(np.mean(error[~is_match & use] ** 2)):.2f} px")
        use = free[pt_a] & ~np.isin(pt_a, np.unique(pt_a[is_match & (error > 1.5)]))
    c, Q, d = umeyama(P2[:nf][n_seen >= 2], P[n_seen >= 2])
    adjusted = []
    for k in range(K):
        cam = copy.deepcopy(cams[k])
        cam.R, cam.t = transform_camera(R2[k], t2[k], c, Q, d)
        cam.focal_px = float(f2[k])
        adjusted.append(cam)
    return adjusted


def errors(cams, points3d, truth, photos):
    """Per camera: (rotation error in degrees, median reprojection distance of the true features)."""
    from core.camera import Camera
    from core.similarity import transform_camera, umeyama

    true_points = truth["points3d"]
    common = [name for name in points3d if name in true_points]
    c, Q, d = umeyama(np.array([points3d[n] for n in common]), np.array([true_points[n] for n in common]))
    by_name = {pathlib.Path(p["image"]).name: p for p in truth["photos"]}
    every = np.array(list(true_points.values()))
    out = []
    for cam, photo in zip(cams, photos):
        tc = by_name[pathlib.Path(photo.image).name]
        R, t = transform_camera(cam.R, cam.t, c, Q, d)
        dR = R @ np.array(tc["R"]).T
        angle = np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
        fitted = Camera(R, t, cam.focal_px, cam.principal_point, cam.width, cam.height)
        true = Camera(tc["R"], tc["t"], tc["focal_px"], tc["principal_point"], tc["width"], tc["height"])
        out.append((angle, float(np.median(np.linalg.norm(fitted.project(every) - true.project(every), axis=1)))))
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("points")
    parser.add_argument("truth")
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--pair-degrees", type=float, default=40.0)
    parser.add_argument("--per-pair", type=int, default=150)
    parser.add_argument("--match-weight", type=float, default=25.0)
    args = parser.parse_args(argv)

    from core.fitting import fit_and_deform
    from core.formats import fit_points, read_landmarks, read_points
    from core.generic_head import GENERIC_HEAD_LANDMARKS, GENERIC_HEAD_OBJ
    from core.head_parts import parts_if_default_head
    from core.imageio import read_photo
    from core.obj import read_obj
    from core.texture import vertex_normals

    points = fit_points(read_points(args.points))
    mesh = read_obj(GENERIC_HEAD_OBJ)
    landmarks = read_landmarks(GENERIC_HEAD_LANDMARKS, n_vertices=mesh.n_vertices)
    result, V = fit_and_deform(points, mesh, landmarks, rigid_parts=parts_if_default_head(mesh.vertices))
    T = mesh.triangles()
    N = vertex_normals(V, T)
    images = [grey(read_photo(pathlib.Path(points.base_dir) / p.image)) for p in points.photos]
    corners = [corner_strength(g) for g in images]
    truth = json.loads(pathlib.Path(args.truth).read_text())
    cams = result.cameras
    rows = [("feature fit", errors(cams, result.points3d, truth, points.photos))]
    for r in range(args.rounds):
        print(f"round {r + 1}")
        cams = adjust_with_matches(points, result, cams, V, T, N, images, corners, args)
        rows.append((f"with matches, round {r + 1}", errors(cams, result.points3d, truth, points.photos)))
    print("photos: " + " ".join(pathlib.Path(p.image).stem for p in points.photos))
    for label, errs in rows:
        print(f"{label}: rotation error (degrees) {' '.join(f'{a:.1f}' for a, _ in errs)}; "
              f"true features' reprojection, median px {' '.join(f'{e:.1f}' for _, e in errs)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
