"""Separate parts of a head mesh: eyeballs and the mouth's backing, and how a fit moves them.

The default head's skin has openings at the eyes and the mouth (``core.generic_head``). Without
anything behind them, a new view of the fitted head shows whatever is behind the openings (issue
15, "Eyes"). This module builds what closes them and keeps them right through a fit:

- an **eyeball**: a sphere of quads (no triangle fans at the poles: each pole is a small square
  grid mapped onto a spherical cap, the rest are rings of constant polar angle), its front cap
  mapped to a disc of the UV map (Lambert's azimuthal equal-area projection about the eye's
  axis, so every texel of the disc covers the same area of the eye), its back to a small disc;
- the **mouth's backing**: a sheet of quads behind the lips, parallel to the skin, mapped to a
  rectangle of the UV map, so that a closed mouth's slit shows a surface baked from the photos;
- **rigid parts**: the description (``generic_head_parts.json``, FORMATS.md proposal in the
  branch's report) of which vertex ranges of a mesh are rigid bodies and which features place
  them, and ``place_rigid_parts``, the step of a fit that moves each rigid part by the
  similarity (rotation, translation, uniform scale) taking its features from the generic to the
  fitted positions (Umeyama 1991, ``core.similarity``) instead of the RBF, so that an eyeball
  stays a sphere wherever the lids around it go.

Parts file
----------
``{"n_skin": N, "parts": [{"name", "kind", "rigid", "first", "count", "features", ...}]}``:
vertices ``first .. first + count - 1`` belong to the part; ``rigid`` parts are moved by the
similarity of their ``features`` (names of the landmarks file); other parts (the mouth backing)
are deformed with the skin. Eyeballs also record ``centre`` and ``radius`` (cm, generic head).
"""
import json
import pathlib

import numpy as np

from .errors import InputError


def _squircle_grid(n):
    """(n+1)^2 points of a square grid [-1, 1]^2 mapped onto the unit disc (the elliptical grid
    mapping x = a sqrt(1 - b^2/2), y = b sqrt(1 - a^2/2): the grid's border lands on the circle),
    the grid's vertex ids (n+1, n+1), and the border as a counter-clockwise loop of 4n ids."""
    t = np.linspace(-1.0, 1.0, n + 1)
    a, b = np.meshgrid(t, t, indexing="ij")            # a along x, b along y
    x = a * np.sqrt(1 - b ** 2 / 2)
    y = b * np.sqrt(1 - a ** 2 / 2)
    ids = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    loop = [ids[i, 0] for i in range(n)] + [ids[n, j] for j in range(n)]
    loop += [ids[i, n] for i in range(n, 0, -1)] + [ids[0, j] for j in range(n, 0, -1)]
    return np.column_stack([x.ravel(), y.ravel()]), ids, np.array(loop)


def quad_sphere(thetas, n_grid=6):
    """A unit sphere of quads about the +Z axis: pole grids and rings of constant polar angle.

    Parameters
    ----------
    thetas : (K,) increasing polar angles (radians) of the rings; the first is the front pole
        grid's border, the last must be pi minus it (the back pole grid's border).
    n_grid : int
        Cells along a side of each pole's grid; every ring has 4 n_grid vertices.

    Returns
    -------
    directions : (V, 3) unit vectors (the front pole is +Z)
    theta, phi : (V,) polar angle from +Z and azimuth from +X toward +Y
    faces : (F, 4) vertex ids, counter-clockwise seen from outside
    """
    disc, ids, loop = _squircle_grid(n_grid)
    m = len(loop)
    rho = np.hypot(disc[:, 0], disc[:, 1])
    phi_grid = np.arctan2(disc[:, 1], disc[:, 0])
    phi_ring = phi_grid[loop]
    # front grid, rings (the front grid's border is ring 0, the back grid's the last), back grid
    cap_angle = float(thetas[0])
    theta = [rho * cap_angle]
    phi = [phi_grid]
    n_front = len(disc)
    ring_ids = [loop]
    start = n_front
    for th in thetas[1:-1]:
        theta.append(np.full(m, th))
        phi.append(phi_ring)
        ring_ids.append(np.arange(start, start + m))
        start += m
    back_ids = ids + start
    theta.append(np.pi - rho * cap_angle)
    phi.append(phi_grid)
    ring_ids.append(back_ids.ravel()[loop])
    theta, phi = np.concatenate(theta), np.concatenate(phi)
    directions = np.column_stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])
    faces = []
    n = n_grid
    for grid, flip in ((ids, False), (back_ids, True)):
        for i in range(n):
            for j in range(n):
                q = [grid[i, j], grid[i + 1, j], grid[i + 1, j + 1], grid[i, j + 1]]
                faces.append(q[::-1] if flip else q)
    for outer, inner in zip(ring_ids[:-1], ring_ids[1:]):
        for k in range(m):
            k2 = (k + 1) % m
            # seen from outside, going away from the front pole: (inner-side ring, outer) ccw
            faces.append([outer[k], inner[k], inner[k2], outer[k2]])
    faces = np.array(faces, dtype=np.int64)
    return directions, theta, phi, faces


def eyeball(centre, radius, axis, up, uv_front, uv_back, seam_angle=np.radians(75.0), **grid):
    """An eyeball's vertices, quads and per-corner UVs.

    Parameters
    ----------
    centre : (3,) the sphere's centre; radius : float
    axis : (3,) the direction the eye looks (its front pole); up : (3,) roughly up
    uv_front : (u, v, R) the disc the front cap (polar angle <= ``seam_angle``) maps to; its
        +u is the head's screen-right seen from the front (``up`` x ``axis``), +v is ``up``
    uv_back : (u, v, R) the disc for the rest of the sphere (never seen through the lids)
    seam_angle : float
        Polar angle of the seam between the front and the back discs (a ring of the mesh).

    Returns
    -------
    vertices (V, 3), faces (F, 4), corner_uvs (F, 4, 2)

    The front cap maps by Lambert's azimuthal equal-area projection, r = R sin(theta / 2) /
    sin(seam / 2) (Snyder, "Map Projections: A Working Manual", USGS 1987, p. 182), the back by
    the same about the back pole.
    """
    # rings about 7.5 degrees apart, one of them exactly at the seam
    cap = np.radians(22.0)
    front = np.linspace(cap, seam_angle, int(round((seam_angle - cap) / np.radians(7.5))) + 1)
    back = np.linspace(seam_angle, np.pi - cap, int(round((np.pi - cap - seam_angle) / np.radians(9.0))) + 1)
    d, theta, phi, faces = quad_sphere(np.concatenate([front, back[1:]]), **grid)
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    up = np.asarray(up, float) - axis * np.dot(up, axis)
    up /= np.linalg.norm(up)
    right = np.cross(up, axis)                 # (right, up, axis) right-handed: axis toward the viewer
    frame = np.column_stack([right, up, axis])
    vertices = np.asarray(centre, float) + radius * d @ frame.T
    # per-corner UVs: a face is on the front disc when all its corners are within the seam
    th = theta[faces]
    front = np.all(th <= seam_angle + 1e-9, axis=1)
    corner_uvs = np.zeros(faces.shape + (2,))
    ph = phi[faces]
    uf, vf, rf = uv_front
    r = rf * np.sin(th / 2) / np.sin(seam_angle / 2)
    corner_uvs[front] = np.stack([uf + r * np.cos(ph), vf + r * np.sin(ph)], axis=-1)[front]
    ub, vb, rb = uv_back
    tb = np.pi - th
    r = rb * np.sin(tb / 2) / np.sin((np.pi - seam_angle) / 2)
    # seen from behind the screen's right is -right: mirror u so the back disc is counter-clockwise
    corner_uvs[~front] = np.stack([ub - r * np.cos(ph), vb + r * np.sin(ph)], axis=-1)[~front]
    return vertices, faces, corner_uvs


def grid_sheet(points, uv_rect):
    """A sheet of quads through an (A+1, B+1, 3) grid of points, mapped to a UV rectangle.

    ``uv_rect`` = (u0, v0, u1, v1): grid index a runs along +v and b along -u (b = 0 at u1), as
    in the generic head's side island (s along v, height down u), which keeps the UV faces
    counter-clockwise. Returns vertices (V, 3), faces (F, 4) and corner UVs (F, 4, 2); faces
    are counter-clockwise in (a, b), so the sheet faces along (d/da x d/db).
    """
    A, B = points.shape[0] - 1, points.shape[1] - 1
    ids = np.arange((A + 1) * (B + 1)).reshape(A + 1, B + 1)
    u0, v0, u1, v1 = uv_rect
    faces, uvs = [], []
    for a in range(A):
        for b in range(B):
            q = [(a, b), (a + 1, b), (a + 1, b + 1), (a, b + 1)]
            faces.append([ids[i, j] for i, j in q])
            uvs.append([(u1 - (u1 - u0) * j / B, v0 + (v1 - v0) * i / A) for i, j in q])
    return points.reshape(-1, 3), np.array(faces, dtype=np.int64), np.array(uvs)


# --------------------------------------------------------------------------------------
# Rigid parts in a fit


def read_parts(path, n_vertices=None):
    """The parts file (module docstring) as a dict; InputError naming the file on bad content."""
    path = pathlib.Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        parts = data["parts"]
        for p in parts:
            first, count = int(p["first"]), int(p["count"])
            if first < 0 or count < 1:
                raise ValueError(f"part {p['name']!r}: bad vertex range")
            if n_vertices is not None and first + count > n_vertices:
                raise ValueError(f"part {p['name']!r}: vertices {first}..{first + count - 1} "
                                 f"outside the mesh's 0..{n_vertices - 1}")
            if p.get("rigid") and len(p.get("features", [])) < 3:
                raise ValueError(f"rigid part {p['name']!r} needs at least 3 features")
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise InputError(f"bad parts file: {error}", source=str(path)) from None
    return data


def place_rigid_parts(generic_vertices, deformed_vertices, parts, landmarks, targets):
    """Move each rigid part by the similarity of its features instead of the RBF.

    For a rigid part with features F (landmark names), the similarity (c, Q, d) minimising
    sum_{f in F} |c Q g_f + d - p_f|^2 between the generic positions g_f (the landmark vertices
    of ``generic_vertices``) and the targets p_f (Umeyama 1991, ``core.similarity.umeyama``)
    replaces the part's deformed vertices by c Q x + d for x its generic vertices: pairwise
    distances within the part scale by c and nothing else changes (a sphere stays a sphere).

    Parameters
    ----------
    generic_vertices, deformed_vertices : (V, 3) the mesh before and after the RBF
    parts : dict, the parts file's content (``read_parts``), or None (nothing to do)
    landmarks : dict name -> vertex index; targets : dict name -> (3,) fitted position

    Returns
    -------
    (V, 3) ndarray, a copy of ``deformed_vertices`` with the rigid parts placed; and a dict
    part name -> (c, Q, d) of the parts placed. A part with fewer than 3 of its features in
    ``targets`` keeps the RBF's deformation (and is not in the dict).
    """
    from .similarity import apply_similarity, umeyama

    out = np.array(deformed_vertices, dtype=np.float64, copy=True)
    placed = {}
    if not parts:
        return out, placed
    G = np.asarray(generic_vertices, dtype=np.float64)
    for part in parts["parts"]:
        if not part.get("rigid"):
            continue
        names = [n for n in part["features"] if n in landmarks and n in targets]
        if len(names) < 3:
            continue
        src = G[[int(landmarks[n]) for n in names]]
        dst = np.array([np.asarray(targets[n], dtype=np.float64).reshape(3) for n in names])
        c, Q, d = umeyama(src, dst)
        first, count = int(part["first"]), int(part["count"])
        out[first:first + count] = apply_similarity(G[first:first + count], c, Q, d)
        placed[part["name"]] = (c, Q, d)
    return out, placed


def parts_option(value, vertices):
    """The rigid parts a command's ``--parts VALUE`` asks for, for a mesh of ``vertices``.

    ``None`` (the option not given): the default head's parts when the mesh is the default head
    (``parts_if_default_head``), else none. ``"none"``: no rigid parts, even on the default head
    (its eyeballs are then bent with the skin, as any other vertices). Anything else: a parts
    file, read by ``read_parts`` (a file that is named ``none`` is given as ``./none``).

    Returns the parts dict, or None for no rigid parts.
    """
    if value is None:
        return parts_if_default_head(vertices)
    if str(value) == "none":
        return None
    return read_parts(value, len(vertices))


def parts_if_default_head(vertices, parts=None, tolerance=1e-3):
    """The default head's parts when ``vertices`` are the default head's (in any unit, place or
    fitted shape), else None.

    Recognised by the vertex count (the skin's and the parts' together) and by each eyeball's
    vertices lying on a sphere: their distances from their mean vary by less than ``tolerance``
    of their mean. A mesh that merely has as many vertices is not taken for the default head.

    Parameters
    ----------
    vertices : (V, 3) array_like
    parts : dict, optional
        The parts to check against (default: ``core.generic_head.load_generic_head_parts()``).
    """
    if parts is None:
        from .generic_head import load_generic_head_parts

        parts = load_generic_head_parts()
    v = np.asarray(vertices, dtype=np.float64)
    total = max(int(p["first"]) + int(p["count"]) for p in parts["parts"])
    if v.ndim != 2 or len(v) != total:
        return None
    for p in parts["parts"]:
        if p.get("kind") != "eyeball":
            continue
        ball = v[int(p["first"]):int(p["first"]) + int(p["count"])]
        # the least-squares sphere |x|^2 = 2 c.x + k (linear in c and k), about the part's mean
        # for conditioning
        x = ball - ball.mean(axis=0)
        sol = np.linalg.lstsq(np.column_stack([2 * x, np.ones(len(x))]), np.sum(x ** 2, axis=1), rcond=None)[0]
        r = np.linalg.norm(x - sol[:3], axis=1)
        if not r.mean() > 0 or np.ptp(r) > tolerance * r.mean():
            return None
    return parts
