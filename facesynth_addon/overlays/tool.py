"""The placement tool's overlay (GPU drawing; the data comes from services): every point of the
active set's photos coloured by how it got there (proposals in their own colours), the active
feature highlighted, each placed point's line to its reprojection coloured by its error
(``services.reprojection.error_lines``), and a zoom loupe around the pointer (a magnified
patch of the photo's image, ``services.placement.loupe_patch``): at the dragged point while a
point is dragged, and at the photo pixel under the pointer while the Place tool hovers a photo.

One draw handler for the add-on's lifetime (added by ``add`` on register, removed by
``remove`` on unregister); it draws only while the active tool is the placement tool or a drag
runs. The hover loupe is the tool's cursor (``draw_cursor``, which Blender calls with the
pointer while the tool is active and redraws as it moves).
"""
import bpy

from ..services import placement, proposals, reprojection, state as state_service

TOOL_ID = "facesynth.place_tool"
SOURCE_COLOURS = {
    "clicked": (1.0, 1.0, 1.0, 1.0),
    "detected": (0.6, 0.85, 1.0, 1.0),
    "projected": (0.85, 0.4, 1.0, 1.0),
    "mirrored": (0.3, 1.0, 0.9, 1.0),
}
ACTIVE_COLOUR = (1.0, 0.8, 0.2, 1.0)
_HANDLES = []


def add():
    if not _HANDLES:
        _HANDLES.append(bpy.types.SpaceView3D.draw_handler_add(_draw_safely, (), "WINDOW", "POST_PIXEL"))


def remove():
    while _HANDLES:
        bpy.types.SpaceView3D.draw_handler_remove(_HANDLES.pop(), "WINDOW")


def tool_active(context):
    workspace = context.workspace
    if workspace is None:
        return False
    tool = workspace.tools.from_space_view3d_mode(context.mode, create=False)
    return tool is not None and tool.idname == TOOL_ID


def _draw_safely():
    from ..operators.tool import DRAG

    context = bpy.context
    try:
        if context.region_data is None or not (DRAG or tool_active(context)):
            return
        draw(context, DRAG)
    except Exception:  # noqa: BLE001  (a drawing error must not break the viewport every redraw)
        import traceback

        traceback.print_exc()


def _to_region(region, rv3d, photo, pixels):
    from bpy_extras import view3d_utils

    out = []
    for pixel in pixels:
        xy = view3d_utils.location_3d_to_region_2d(region, rv3d, tuple(placement.pixel_world(photo, pixel)))
        out.append(None if xy is None else (xy.x, xy.y))
    return out


LINE_WIDTH = 1.5
POINT_SIZE = 6.0


def line_shader(colour, width=LINE_WIDTH):
    """Blender 5.0's shader for lines wider than a pixel (UNIFORM_COLOR with a line width is
    deprecated): it draws them as quads, so it needs the viewport's size."""
    import gpu

    shader = gpu.shader.from_builtin("POLYLINE_UNIFORM_COLOR")
    shader.uniform_float("viewportSize", gpu.state.viewport_get()[2:])
    shader.uniform_float("lineWidth", width)
    shader.uniform_float("color", colour)
    return shader


def draw(context, drag):
    import gpu
    from gpu_extras.batch import batch_for_shader

    work = state_service.workspace(context)
    region, rv3d = context.region, context.region_data
    active = work.features[min(work.active_feature, len(work.features) - 1)].name if len(work.features) else ""
    points3d = proposals.fitted_points3d(work.photo_set)
    lines = {}
    dots = {}
    for photo in work.photos:
        if photo.plane is None:
            continue
        for (a, b, colour, _e, _n) in reprojection.error_lines(photo, points3d):
            ends = _to_region(region, rv3d, photo, (a, b))
            if None not in ends:
                lines.setdefault(colour, []).extend(ends)
        names = [p.name for p in photo.points]
        xys = _to_region(region, rv3d, photo, [tuple(p.co) for p in photo.points])
        for point, name, xy in zip(photo.points, names, xys):
            if xy is not None:
                colour = ACTIVE_COLOUR if name == active else SOURCE_COLOURS.get(point.source, (1, 1, 1, 1))
                dots.setdefault(colour, []).append(xy)
    gpu.state.blend_set("ALPHA")
    for colour, pts in lines.items():
        shader = line_shader(colour)
        batch_for_shader(shader, "LINES", {"pos": pts}).draw(shader)
    gpu.state.point_size_set(POINT_SIZE)
    shader = gpu.shader.from_builtin("POINT_UNIFORM_COLOR")
    for colour, pts in dots.items():
        shader.uniform_float("color", colour)
        batch_for_shader(shader, "POINTS", {"pos": pts}).draw(shader)
    if drag and "pixel" in drag and drag.get("photo", -1) < len(work.photos):
        photo = work.photos[drag["photo"]]
        if photo.image is not None:
            scale = placement.screen_per_photo_px(region, rv3d, photo, drag["pixel"])
            patch = placement.loupe_patch(drag["pixel"], photo.width, photo.height, scale, drag["mouse"])
            if patch is not None:
                _draw_loupe(photo, patch, drag["mouse"])
    gpu.state.blend_set("NONE")


def draw_cursor(context, tool, xy):
    """The Place tool's cursor (``WorkSpaceTool.draw_cursor``; ``xy``: the pointer in window
    pixels, as Blender draws cursors): the loupe at the photo pixel under the pointer, while no
    drag runs (a drag draws its own at the dragged point)."""
    from ..operators.tool import DRAG

    try:
        region, rv3d = context.region, context.region_data
        if DRAG or region is None or rv3d is None or region.type != "WINDOW":
            return
        work = state_service.workspace(context)
        mouse = (xy[0] - region.x, xy[1] - region.y)  # region pixels, which the view ray needs
        found = placement.loupe_at(work, region, rv3d, mouse)
        if found is None:
            return
        import gpu

        gpu.state.blend_set("ALPHA")
        _draw_loupe(work.photos[found[0]], found[2], mouse, offset=(region.x, region.y))
        gpu.state.blend_set("NONE")
    except Exception:  # noqa: BLE001  (a drawing error must not break the viewport every redraw)
        _print_once()


_PRINTED = set()


def _print_once():
    """The current exception's traceback, once per distinct error: a cursor is drawn on every
    pointer move, and the same traceback hundreds of times buries the first one."""
    import traceback

    text = traceback.format_exc()
    if text not in _PRINTED:
        _PRINTED.add(text)
        print(text, end="")


def _draw_loupe(photo, patch, mouse, offset=(0.0, 0.0)):
    """The loupe: ``patch`` (``services.placement.loupe_patch``, region pixels) of the photo's
    image, a cross at the pointer ``mouse`` and a frame; drawn ``offset`` further (the region's
    place in the window, for a cursor drawn in window pixels)."""
    import gpu
    from gpu_extras.batch import batch_for_shader

    (u0, v0, u1, v1), (x0, y0, x1, y1) = patch
    ox, oy = offset
    x0, x1, y0, y1 = x0 + ox, x1 + ox, y0 + oy, y1 + oy
    texture = gpu.texture.from_image(photo.image)
    shader = gpu.shader.from_builtin("IMAGE")
    batch = batch_for_shader(shader, "TRI_STRIP", {"pos": ((x0, y0), (x1, y0), (x0, y1), (x1, y1)),
                                                   "texCoord": ((u0, v0), (u1, v0), (u0, v1), (u1, v1))})
    shader.uniform_sampler("image", texture)
    batch.draw(shader)
    cross = line_shader(ACTIVE_COLOUR)
    cx, cy = mouse[0] + ox, mouse[1] + oy
    batch_for_shader(cross, "LINES", {"pos": ((cx - 8, cy), (cx + 8, cy), (cx, cy - 8), (cx, cy + 8))}).draw(cross)
    batch_for_shader(cross, "LINE_STRIP", {"pos": ((x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0))}).draw(cross)
