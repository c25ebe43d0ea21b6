"""How the left-out prediction scales with the number of photos, on rendered photos (issue 15):
the ICT head with bench/leave_one_out.py's detailed known texture, the geometry exact (the
upper bound: a fit with perfect points) or misregistered by 3 px worth (bench/leave_one_out.py's
smooth displacement field, standing for a fit from detected points), photos 400 x 300 (focal 600 px, so the face is
about as many pixels wide as in the real 224 px photos' crops), 3 views at -40, 0, 40 degrees
or N views evenly spread over -60..60 degrees; every inner view left out in turn (the outer
ones would be extrapolations; with 3 views all three); the selection bake (default), the same
with local colour levelling (``levelling="local"``, core.seam_levelling) and the weighted
mean, 512^2, rendered through the left-out camera; PSNR over the face as in
bench/leave_one_out.py.

Refined: what the product does next (``python -m core refine``, issue 15's "closer geometry"):
for each left-out view, ``core.refine.refine_surface`` with its default settings (what
``python -m core refine`` without ``--landmarks`` or ``--background`` runs) moves the fitted
head along its normals to agree with the OTHER photos only (the left-out photo never enters
it); the selection and the weighted mean are baked from those photos onto the refined head
and rendered through the left-out camera as the refined head (the fitted head the product
would show); the left-out photo itself is always rendered from the true head. Also the face's
distance to the true surface before and after (``bench.refine.surface_distance``, median over
the face vertices, mm; median over the left-out views). With exact geometry the selection,
refined shows what the refinement costs when there is nothing to correct (the weighted mean is
not refined there, to keep the bench near 10 minutes).

View-dependent (and refined): the add-on's view-dependent material (Pighin et al. 1998, section
4.2; ``bench.leave_one_out.render_view_dependent``) on the selection's bake (and on the refined
head's): the other photos' own textures blended per pixel by the view similarity of the
direction toward the left-out camera; where a static texture cannot carry the light of a new
view, the photos bracketing it can.

Two lightings: none (the texture alone: the photos differ only by the misregistration and
sampling) and a light at the camera, the photo being texture x cos^0.8 (cos between the
normal and the direction to the camera; gamma 0.8 is about what ``leave_one_out_real`` fits
on the real photos): shading that moves with the view, which no static texture can carry to
a new view.
"""
import os
import pathlib
import shutil
import tempfile
import time

import numpy as np

from bench.leave_one_out import SHARED

NAME = "leave_one_out_views"
TITLE = "Left-out rendered photo vs the number of photos, with and without a light at the camera (issue 15)"
WIDTH, HEIGHT, FOCAL = 400, 300, 600.0
GAMMAS = (0.0, 0.8)


def run(quick=False):
    from scipy import ndimage
    from threadpoolctl import threadpool_limits

    from bench import texture as tb
    from bench.leave_one_out import _psnr, detailed_texture, displaced, rasterise, render_texture_map, render_view_dependent
    from bench.refine import surface_distance
    from core.colour import linear_to_srgb, srgb8_to_linear
    from core.formats import parse_cameras
    from core.obj import read_obj
    from core.refine import refine_surface
    from core.texture import bake_texture, vertex_normals
    from core.view_dependent import photo_directions, view_cells

    source = SHARED / "ict_facekit" / "generic_neutral_mesh.obj"
    if not source.is_file():
        return f"Skipped: {source} is absent (see README, 'Test data')."
    work = pathlib.Path(tempfile.mkdtemp(prefix="facesynth-bench-views-"))
    try:
        mesh = read_obj(tb.scene_mesh(source, work / "head.obj"))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    V, T, UV = mesh.vertices, mesh.triangles(), mesh.triangle_uvs()
    face = mesh.face_materials[mesh.triangle_faces()] == mesh.material_names.index("M_Face")
    N = vertex_normals(V, T)
    face_vertices = np.unique(T[face])
    geometries = {"exact": V, "3 px off": displaced(V, 3.0, 65.0, FOCAL)}

    def render(cam, gamma, s=2):
        tid, bary = rasterise(V, T, cam, s)
        hit = tid >= 0
        uv = np.einsum("nk,nkc->nc", bary[hit], UV[tid[hit]])
        P = np.einsum("nk,nkc->nc", bary[hit], V[T[tid[hit]]])
        n = np.einsum("nk,nkc->nc", bary[hit], N[T[tid[hit]]])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        d = cam.center - P
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        img = np.zeros(tid.shape + (3,))
        img[hit] = detailed_texture(uv) * (np.maximum((n * d).sum(axis=1), 0.0) ** gamma)[:, None]
        img = img.reshape(HEIGHT, s, WIDTH, s, 3).mean(axis=(1, 3))
        return srgb8_to_linear(np.round(linear_to_srgb(img) * 255).astype(np.uint8)), tid[s // 2::s, s // 2::s]

    counts = (3, 5) if quick else (3, 5, 8)
    refine_s = []
    rows = []
    with threadpool_limits(limits=2):
        for gamma in GAMMAS:
            for count in counts:
                azimuths = (-40.0, 0.0, 40.0) if count == 3 else tuple(np.linspace(-60.0, 60.0, count))
                cams = parse_cameras(tb.cameras(WIDTH, HEIGHT, FOCAL, azimuths=azimuths)).cameras
                shots = [render(c, gamma) for c in cams]
                left_out = list(range(3)) if count == 3 else list(range(1, count - 1))
                for gname, Vfit in geometries.items():
                    values = {"select": [], "local": [], "mean": [], "select refined": [],
                              "view-dependent": [], "view-dependent refined": []}
                    if gname != "exact":  # the noise floor needs one column; the bench's time is the limit
                        values["mean refined"] = []
                    distance = {"before": [], "refined": []}
                    for j in left_out:
                        others = [k for k in range(count) if k != j]
                        ocams, oshots = [cams[k] for k in others], [shots[k][0] for k in others]
                        # The product's refinement, default settings, the other photos only.
                        start = time.perf_counter()
                        refined = refine_surface(Vfit, T, ocams, oshots).vertices
                        refine_s.append(time.perf_counter() - start)
                        distance["before"].append(np.median(surface_distance(Vfit[face_vertices], V, N)) * 10)
                        distance["refined"].append(np.median(surface_distance(refined[face_vertices], V, N)) * 10)
                        baked = {}
                        for blend in values:
                            shown = refined if blend.endswith(" refined") else Vfit
                            kind = blend.split()[0]
                            if kind == "view-dependent":
                                # The add-on's view-dependent material on the selection's own bake
                                # (per_view=True leaves its texture as it is).
                                result = baked["select refined" if blend.endswith(" refined") else "select"]
                                cells = view_cells(photo_directions(shown, ocams), up=(0.0, 1.0, 0.0))  # the ICT head: Y up
                                pred, tid = render_view_dependent(shown, T, UV, cams[j], result, cells)
                            else:
                                kwargs = dict(blend="select", levelling="local") if kind == "local" else dict(blend=kind)
                                result = bake_texture(shown, T, UV, ocams, oshots, 512, face_mask=face,
                                                      per_view=kind == "select", **kwargs)
                                baked[blend] = result
                                pred, tid = render_texture_map(shown, T, UV, cams[j], result.texture)
                            ptid = shots[j][1]
                            on = (face[np.maximum(tid, 0)] & (tid >= 0) & face[np.maximum(ptid, 0)] & (ptid >= 0))
                            on = ndimage.binary_erosion(on, iterations=2)
                            values[blend].append(_psnr(linear_to_srgb(pred), linear_to_srgb(shots[j][0]), on))
                    rows.append((gamma, gname, count, azimuths, left_out, values, distance))
    lines = ["| light | geometry | photos (azimuths, degrees) | left out | selection: median (lowest) | "
             "selection, local levelling | weighted mean | selection, refined | weighted mean, refined | "
             "view-dependent | view-dependent, refined | "
             "face's distance to the true surface, median: fitted -> refined |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for gamma, gname, count, azimuths, left_out, values, distance in rows:
        light = "none" if gamma == 0 else f"at the camera, cos^{gamma:g}"
        lines.append(f"| {light} | {gname} | {count} ({', '.join(f'{a:.0f}' for a in azimuths)}) | {len(left_out)} views | "
                     + " | ".join(f"{np.median(values[b]):.2f} dB ({min(values[b]):.2f})" if b in values else "-"
                                  for b in ("select", "local", "mean", "select refined", "mean refined",
                                            "view-dependent", "view-dependent refined"))
                     + f" | {np.median(distance['before']):.2f} -> {np.median(distance['refined']):.2f} mm |")
    med = lambda gamma, gname, count, b: next(float(np.median(r[5][b])) for r in rows
                                              if r[0] == gamma and r[1] == gname and r[2] == count)
    last = counts[-1]
    reading = (f"From 3 to {last} photos, the selection's median with the geometry 3 px off goes from "
               f"{med(0.0, '3 px off', 3, 'select'):.2f} to {med(0.0, '3 px off', last, 'select'):.2f} dB without "
               f"light and from {med(0.8, '3 px off', 3, 'select'):.2f} to {med(0.8, '3 px off', last, 'select'):.2f} dB "
               f"with a light at the camera; exact geometry at {last} photos: {med(0.0, 'exact', last, 'select'):.2f} / "
               f"{med(0.8, 'exact', last, 'select'):.2f} dB. The light at the camera costs "
               f"{med(0.0, '3 px off', last, 'select') - med(0.8, '3 px off', last, 'select'):.1f} dB at {last} photos "
               f"(3 px off): a static texture carries the light of the photos it was baked from.")
    recovered = []
    for gamma in GAMMAS:
        parts = []
        for count in counts:
            off, fixed = med(gamma, "3 px off", count, "select"), med(gamma, "3 px off", count, "select refined")
            exact = med(gamma, "exact", count, "select")
            share = (fixed - off) / (exact - off) if exact - off > 0.05 else float("nan")
            parts.append(f"{count} photos {off:.2f} -> {fixed:.2f} dB (exact {exact:.2f}: {100 * share:.0f} %)")
        light = "without light" if gamma == 0 else f"with the light at the camera (cos^{gamma:g})"
        recovered.append(f"{light}: " + ", ".join(parts))
    reading += (" The refinement (default settings, the other photos only) recovers, of the selection's loss to "
                "the 3 px misregistration, " + "; ".join(recovered) + ". On exact geometry it moves the selection by "
                + ", ".join(f"{med(g, 'exact', c, 'select refined') - med(g, 'exact', c, 'select'):+.2f}"
                            for g in GAMMAS for c in counts)
                + " dB (" + ", ".join(f"{'no light' if g == 0 else 'light'} {c}" for g in GAMMAS for c in counts) + ").")
    dist = lambda gamma, count, which="refined": next(float(np.median(r[6][which])) for r in rows
                                                      if r[0] == gamma and r[1] == "3 px off" and r[2] == count)
    reading += (" With 3 photos each refinement has two photos, one pair, to compare (the face's median distance to "
                f"the true surface goes from {dist(0.0, 3, 'before'):.2f} to {dist(0.0, 3):.2f} mm, against "
                f"{dist(0.0, last):.2f} mm with {last - 1} photos); "
                f"the ZNCC does not see the light's gain, so the geometry gets about as close with the light "
                f"({dist(0.8, last):.2f} mm at {last} photos), and what the light costs stays.")
    vd = lambda gamma, gname, blend="view-dependent": (med(gamma, gname, last, blend)
                                                      - med(gamma, gname, last, blend.replace("view-dependent", "select")))
    reading += (f" The view-dependent material (the photos that bracket the left-out view, blended by view "
                f"similarity) against the selection at {last} photos: with the light at the camera "
                f"{med(0.8, 'exact', last, 'view-dependent'):.2f} against {med(0.8, 'exact', last, 'select'):.2f} dB "
                f"exact ({vd(0.8, 'exact'):+.2f}), {vd(0.8, '3 px off'):+.2f} dB 3 px off and "
                f"{vd(0.8, '3 px off', 'view-dependent refined'):+.2f} dB refined; without light "
                f"{vd(0.0, 'exact'):+.2f} dB exact, {vd(0.0, '3 px off'):+.2f} dB 3 px off and "
                f"{vd(0.0, '3 px off', 'view-dependent refined'):+.2f} dB refined. The neighbours' light is "
                f"nearer the new view's than the selected photo's, and two misregistered photos averaged "
                f"score better than one (softer, not sharper); where the geometry and the light are already "
                f"right the blend of two only softens.")
    reading += (f" Refinement {np.median(refine_s):.1f} s per left-out view (median of {len(refine_s)}, "
                f"2 BLAS threads, {os.cpu_count()} cores, shared).")
    return "\n".join(lines) + ("\n\nBakes 512^2 from the other photos; PSNR in sRGB over the face. " + reading + "\n")
