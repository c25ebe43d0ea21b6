"""The placement tool's viewport overlay: its points over the photos, names, the polyline
being drawn and what is left to place (GPU drawing; the logic is ``services/placement.py``).

The draw handler is added while the tool runs and removed when it ends, and by
``remove_draw_handlers`` when the add-on is disabled while it runs.
"""
import bpy

from . import tool as tool_overlay
from ..services import state as state_service
from ..services.placement import pixel_world, scene_status_lines

#: The tool's live draw handlers: a running tool's overlay must not outlive the add-on.
_DRAW_HANDLES = []


def add_draw_handler(op, context):
    """Add the tool's overlay (``draw``) to the 3D Views; the handle is kept until removed."""
    handle = bpy.types.SpaceView3D.draw_handler_add(draw, (op, context), "WINDOW", "POST_PIXEL")
    _DRAW_HANDLES.append(handle)
    return handle


def remove_draw_handler(handle):
    if handle in _DRAW_HANDLES:
        _DRAW_HANDLES.remove(handle)
        bpy.types.SpaceView3D.draw_handler_remove(handle, "WINDOW")


def remove_draw_handlers():
    """Disabling the add-on while the tool runs: remove its overlay (Blender would keep calling
    a draw function of an unloaded module)."""
    for handle in list(_DRAW_HANDLES):
        remove_draw_handler(handle)


def draw(op, context):
    """Points over the photos with their names, the active one highlighted; unplaced listed."""
    import blf
    import gpu
    from bpy_extras import view3d_utils
    from gpu_extras.batch import batch_for_shader

    settings = state_service.workspace(context)
    region, rv3d = context.region, context.region_data
    active = settings.features[settings.active_feature].name if len(settings.features) else ""
    font = 0
    blf.size(font, 12)
    normal, highlight = [], []
    for photo in settings.photos:
        if photo.plane is None:
            continue
        for point in photo.points:
            xy = view3d_utils.location_3d_to_region_2d(region, rv3d, tuple(pixel_world(photo, point.co)))
            if xy is None:
                continue
            (highlight if point.name == active else normal).append((xy.x, xy.y))
            blf.color(font, 1.0, 1.0 if point.name != active else 0.8, 0.2 if point.name == active else 1.0, 1.0)
            blf.position(font, xy.x + 6, xy.y + 4, 0)
            blf.draw(font, point.name)
    if op._polyline:
        photo = settings.photos[op._polyline_photo]
        line = [tuple(view3d_utils.location_3d_to_region_2d(region, rv3d, tuple(pixel_world(photo, p))) or (0, 0))
                for p in op._polyline]
        shader = tool_overlay.line_shader((0.2, 0.8, 1.0, 1.0))
        batch_for_shader(shader, "LINE_STRIP", {"pos": line}).draw(shader)
    # Blender 5.0 deprecates points and wide lines through UNIFORM_COLOR: the tool's shaders
    gpu.state.point_size_set(tool_overlay.POINT_SIZE)
    shader = gpu.shader.from_builtin("POINT_UNIFORM_COLOR")
    for pts, colour in ((normal, (1.0, 1.0, 1.0, 1.0)), (highlight, (1.0, 0.8, 0.2, 1.0))):
        if pts:
            shader.uniform_float("color", colour)
            batch_for_shader(shader, "POINTS", {"pos": pts}).draw(shader)
    blf.color(font, 1.0, 1.0, 1.0, 1.0)
    y = region.height - 60
    for line in scene_status_lines(settings, getattr(op, "_photo", None), shown=12):
        blf.position(font, 20, y, 0)
        blf.draw(font, line)
        y -= 16
