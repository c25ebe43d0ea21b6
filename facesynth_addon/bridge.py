"""Blender data <-> numpy arrays, in bulk (``foreach_get`` / ``foreach_set``), never per vertex."""
import numpy as np


def mesh_vertices(mesh):
    """Vertex coordinates of a ``bpy.types.Mesh`` (local space) as an (N, 3) float64 array."""
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    position = mesh.attributes.get("position")
    if position is not None and len(position.data) == len(mesh.vertices):
        # the same floats: the attribute is a plain array, read at memory speed, where
        # ``vertices.foreach_get("co")`` goes item by item (26k vertices: 0.02 ms vs 1.9 ms)
        position.data.foreach_get("vector", co)
    else:
        mesh.vertices.foreach_get("co", co)
    return co.reshape(-1, 3).astype(np.float64)


def set_mesh_vertices(mesh, coordinates):
    """Set a mesh's vertex coordinates from an (N, 3) array."""
    co = np.ascontiguousarray(coordinates, dtype=np.float32).reshape(-1)
    mesh.vertices.foreach_set("co", co)
    mesh.update()


def shape_key_coordinates(key_block):
    """A shape key's coordinates as an (N, 3) float64 array."""
    co = np.empty(len(key_block.data) * 3, dtype=np.float32)
    key_block.data.foreach_get("co", co)
    return co.reshape(-1, 3).astype(np.float64)


def set_shape_key_coordinates(key_block, coordinates):
    co = np.ascontiguousarray(coordinates, dtype=np.float32).reshape(-1)
    key_block.data.foreach_set("co", co)


def mesh_faces(mesh):
    """Polygons as (loop_start, loop_total) arrays and the flat loop vertex indices.

    Since Blender 4.0 a mesh stores its faces as sorted offsets into its corners, so a face's
    corner count is the next face's start minus its own; the corners' vertices are the
    ``.corner_vert`` attribute, a plain array (26k faces: 0.03 ms, where
    ``loops.foreach_get("vertex_index")`` takes 14 ms item by item)."""
    n = len(mesh.polygons)
    starts = np.empty(n, dtype=np.int32)
    mesh.polygons.foreach_get("loop_start", starts)
    totals = np.diff(np.append(starts, np.int32(len(mesh.loops)))).astype(np.int32)
    loops = np.empty(len(mesh.loops), dtype=np.int32)
    corner_vert = mesh.attributes.get(".corner_vert")
    if corner_vert is not None and len(corner_vert.data) == len(loops):
        corner_vert.data.foreach_get("value", loops)
    else:
        mesh.loops.foreach_get("vertex_index", loops)
    return starts, totals, loops


def mesh_loop_uvs(mesh, layer=None):
    """Per-loop UVs of the active (or named) UV map as an (L, 2) array, or None without one."""
    uv_layers = mesh.uv_layers
    uv = uv_layers.get(layer) if layer else uv_layers.active
    if uv is None:
        return None
    data = np.empty(len(mesh.loops) * 2, dtype=np.float32)
    uv.data.foreach_get("uv", data)
    return data.reshape(-1, 2).astype(np.float64)


def mesh_uv_triangles(mesh, layer=None):
    """The mesh's triangles (Blender's loop triangles) as (M, 3) vertex indices and their corners'
    (M, 3, 2) UVs of the active (or named) UV map; (triangles, None) without a UV map."""
    mesh.calc_loop_triangles()
    n = len(mesh.loop_triangles)
    vertices = np.empty(n * 3, dtype=np.int32)
    loops = np.empty(n * 3, dtype=np.int32)
    mesh.loop_triangles.foreach_get("vertices", vertices)
    mesh.loop_triangles.foreach_get("loops", loops)
    uvs = mesh_loop_uvs(mesh, layer)
    return vertices.reshape(n, 3), None if uvs is None else uvs[loops].reshape(n, 3, 2)


# -- the core's expression capture (``core.expression``), the add-on's one call into it ----------

def capture_expression(points, neutral_cameras, neutral_points3d, neutral_vertices, triangles, landmarks, **options):
    """``core.expression.capture_expression`` on plain arrays (see its docstring): the expression
    session's points fitted from the person's fitted neutral, the head's motion factored out."""
    from ..core import expression

    return expression.capture_expression(points, neutral_cameras, neutral_points3d, neutral_vertices,
                                         triangles, landmarks, **options)


def split_weights(vertices, point, normal, width):
    """``core.regions.split_weights``: the left key's share per vertex."""
    from ..core import regions

    return regions.split_weights(vertices, point, normal, width)


def midline_plane(left, right):
    from ..core import regions

    return regions.midline_plane(left, right)


def feature_pairs(sides):
    from ..core import regions

    return regions.feature_pairs(sides)


def merge_detected_points(existing, detected, sources=None):
    """Which detected points to place on a photo, by the core's one merge rule (``core.merge``,
    FORMATS.md ``sources``: a detection never replaces a clicked point).

    ``existing``: the photo's points (name -> xy); ``sources``: name -> source for those not
    clicked (None: all clicked, as the add-on records no source per point yet); ``detected``:
    name -> xy. Returns (name -> xy to place, names kept against the detector).
    """
    from ..core.merge import merge_points

    merged = merge_points(existing, sources, detected, "detected")
    place = {name: merged["points"][name] for name in merged["added"] + merged["replaced"]}
    return place, merged["kept"]


# -- per-photo masks (issue 15) -------------------------------------------------------------------

def mask_usable(image):
    """(H, W) bool, top row first: where a photo may be used, from its mask image's pixels as
    stored (``foreach_get``), by the core's rule (``core.masks.usable_from_pixels``)."""
    from ..core.masks import usable_from_pixels

    width, height = image.size
    channels = image.channels
    data = np.empty(width * height * channels, dtype=np.float32)
    image.pixels.foreach_get(data)
    data = data.reshape(height, width, channels)[::-1]  # Blender stores the bottom row first
    if channels == 1:
        return usable_from_pixels(data[..., 0])
    alpha = data[..., 3] if channels == 4 else None
    return usable_from_pixels(data[..., :3] if channels >= 3 else data[..., 0], alpha=alpha)
