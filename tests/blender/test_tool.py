"""The placement tool of the 3D View's toolbar (issue 14), driven headless through real regions.

``bpy.ops.wm.read_homefile()`` (not ``use_empty``) gives the startup screens with 3D View areas
and their ``region_3d``; each test points such a view straight at a photo plane and runs the
tool's operators under ``bpy.context.temp_override(area=..., region=...)`` with explicit pointer
coordinates (region pixels) found by Blender's own projection (``bpy_extras.view3d_utils``) of
the place aimed at: the pointer-to-ray path runs as it does for a click. Undo steps are pushed as
an artist's (``'EXEC_DEFAULT', True``) and undone with ``bpy.ops.ed.undo``.

Truths: the pixel aimed at (placing, moving), the person's true cameras and landmark vertices of
the session's photographed person (``workflow_scene``: proposals), a plain ``facesynth.fit`` of
the same points (the live refit's end state), Blender's own camera projection of the feature
empties (the error lines), the landmark vertices the studio bound (mirrored bindings).
"""
import importlib
import json

import numpy as np
import pytest

import bpy
from bpy_extras import view3d_utils
import mathutils

from blender_session import EXTENSION_MODULE
from workflow_scene import FIT_KEY, blender_pixels, import_head, key_vertices, to_world

pytestmark = pytest.mark.shared_data

#: iBUG-68 left/right pairs among the session's features (workflow_scene.IBUG), with a studio's
#: ``*_l`` / ``*_r`` names here so that they pair (core.regions.mirror_name); iBUG numbers are
#: the image's left/right, the person's is the other way round: 37 is the person's right eye.
PAIRS = {37: "eye_outer_r", 46: "eye_outer_l", 40: "eye_inner_r", 43: "eye_inner_l", 49: "mouth_r",
         55: "mouth_l", 18: "brow_outer_r", 27: "brow_outer_l", 32: "nostril_r", 36: "nostril_l",
         1: "jaw_r", 17: "jaw_l"}
CENTRE = (9, 28, 31, 34, 52, 58)
#: Pixel aimed at vs pixel placed through Blender's projection and back through the view ray
#: (measured 0.077 photo px, the startup view showing a photo pixel as ~1.6 screen pixels).
AIM_PX = 0.12


def svc(name):
    return importlib.import_module(f"{EXTENSION_MODULE}.facesynth_addon.{name}")


def view_of():
    """The screen, 3D View area, its WINDOW region and region_3d of the startup window."""
    screen = bpy.context.window_manager.windows[0].screen
    area = next(a for a in screen.areas if a.type == "VIEW_3D")
    region = next(r for r in area.regions if r.type == "WINDOW")
    return screen, area, region, area.spaces.active.region_3d


def aim_at(obj, fill=0.8):
    """Bring ``obj`` (a photo plane, the head) in front of the startup 3D View, its local +Z
    towards the viewer, filling ``fill`` of the view's height. The object moves, not the view:
    a view's matrices are computed when it draws, which a headless session never does, so the
    saved view (its stored ``perspective_matrix``) is the one the pointer goes through."""
    view = view_of()
    rv3d = view[3]
    eye = rv3d.view_matrix.inverted()
    winmat = rv3d.perspective_matrix @ rv3d.view_matrix.inverted()
    half = 0.5 * max(obj.dimensions)
    distance = half * winmat[1][1] / fill
    forward = -(eye.to_3x3() @ mathutils.Vector((0.0, 0.0, 1.0)))
    rotation = eye.to_quaternion().to_matrix().to_4x4()
    obj.matrix_world = mathutils.Matrix.Translation(eye.translation + distance * forward) @ rotation \
        @ mathutils.Matrix.Diagonal(obj.matrix_world.to_scale().to_4d())
    bpy.context.view_layer.update()
    return view


def override(view):
    screen, area, region, _ = view
    window = bpy.context.window_manager.windows[0]
    return bpy.context.temp_override(window=window, screen=screen, area=area, region=region)


def pointer(view, world):
    """Region pixels where a world point is seen (Blender's projection)."""
    _, _, region, rv3d = view
    xy = view3d_utils.location_3d_to_region_2d(region, rv3d, mathutils.Vector(tuple(world)))
    assert xy is not None and 0 <= xy.x < region.width and 0 <= xy.y < region.height, (xy, region.width)
    return (xy.x, xy.y)


def photo_pointer(view, photo, pixel):
    return pointer(view, svc("services.placement").pixel_world(photo, pixel))


def run(idname, **props):
    """An operator as the tool runs it, and the undo step its UNDO option makes Blender push.

    Headless, Blender 5.0 crashes when an operator with REGISTER and UNDO is called with
    ``undo=True`` under a region override (checked with a minimal operator: REGISTER alone or
    UNDO alone are fine), so the step is pushed here as Blender does after a FINISHED undoable
    operator (``ed.undo_push`` with its label). Call inside ``override``."""
    module, name = idname.split(".")
    operator = getattr(getattr(bpy.ops, module), name)
    assert {"REGISTER", "UNDO"} <= set(getattr(bpy.types, operator.idname()).bl_options)
    result = operator("EXEC_DEFAULT", False, **props)
    if result == {"FINISHED"}:
        bpy.ops.ed.undo_push(message=operator.get_rna_type().name)
    return result


def renamed_project(project, tmp_path):
    """The session's points.json and landmarks.json with the pairs and centre features renamed
    (the same clicks and vertices, new names) and a features.json giving their sides."""
    rename = {f"Studio.Point-{n:02d}": name for n, name in PAIRS.items()}
    rename.update({f"Studio.Point-{n:02d}": f"centre_{n}" for n in CENTRE})
    points = json.loads(project["points"].read_text())
    for entry in points["photos"]:
        entry["image"] = str(project["photos"] / entry["image"].split("/")[-1])
        entry["points"] = {rename.get(k, k): v for k, v in entry["points"].items()}
    landmarks = {rename.get(k, k): v for k, v in json.loads(project["landmarks"].read_text()).items()}
    (tmp_path / "points.json").write_text(json.dumps(points))
    (tmp_path / "landmarks.json").write_text(json.dumps(landmarks))
    sides = [{"name": n, "side": "right" if n.endswith("_r") else ("left" if n.endswith("_l") else
                                                                   ("centre" if n.startswith("centre") else ""))}
             for n in landmarks]
    (tmp_path / "features.json").write_text(json.dumps({"features": sides}))
    return tmp_path, landmarks


def inputs(project, tmp_path, fit=False):
    """The startup file (3D Views) with the person's photos, the renamed points and landmarks,
    the sides, and optionally fitted."""
    folder, landmarks = renamed_project(project, tmp_path)
    bpy.ops.wm.read_homefile()
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)
    head = import_head(project["mesh"])
    scene = bpy.context.scene
    assert bpy.ops.facesynth.import_photos(directory=str(project["photos"]),
                                           files=[{"name": n} for n in project["names"]]) == {"FINISHED"}
    bpy.context.view_layer.objects.active = head
    assert bpy.ops.facesynth.import_landmarks(filepath=str(folder / "landmarks.json")) == {"FINISHED"}
    assert bpy.ops.facesynth.import_points(filepath=str(folder / "points.json")) == {"FINISHED"}
    sides = {f["name"]: f["side"] for f in json.loads((folder / "features.json").read_text())["features"]}
    for feature in scene.facesynth.features:
        feature.side = sides.get(feature.name, "")
    if fit:
        assert bpy.ops.facesynth.fit() == {"FINISHED"}
    bpy.ops.ed.undo_push(message="inputs")
    return scene, head, landmarks


def photo_named(scene, name):
    photos = scene.facesynth.photos
    return list(photos).index(photos[name]), photos[name]


# -- the tool in the toolbar -------------------------------------------------------------------

def toolbar_ids():
    from bl_ui.space_toolsystem_common import ToolSelectPanelHelper

    cls = ToolSelectPanelHelper._tool_class_from_space_type("VIEW_3D")
    out = []
    for item in cls._tools["OBJECT"]:
        items = item if type(item) is tuple else (item,)  # a ToolDef is a namedtuple itself
        out += [getattr(i, "idname", None) for i in items if i is not None]
    return out


def test_the_tools_are_in_the_3d_views_toolbar_and_bind_only_their_keys(installed):
    ids = toolbar_ids()
    assert {"facesynth.place_tool", "facesynth.bind_tool"} <= set(ids), ids[-6:]
    tool = svc("operators.tool").FACESYNTH_TL_place
    keys = {(spec["type"], spec["value"], spec.get("ctrl", False), spec.get("alt", False))
            for _op, spec, _props in tool.bl_keymap}
    assert keys == {("LEFTMOUSE", "CLICK", True, False), ("LEFTMOUSE", "CLICK", False, False),
                    ("LEFTMOUSE", "CLICK_DRAG", False, False), ("X", "PRESS", False, False),
                    ("A", "PRESS", False, False)}  # no navigation, undo, save or search key, no Alt


def test_the_tool_operators_want_the_pointer_over_the_views_main_region(project, tmp_path):
    scene, head, _ = inputs(project, tmp_path)
    window = bpy.context.window_manager.windows[0]
    screen, area, region, _ = view_of()
    sidebar = next(r for r in area.regions if r.type == "UI")
    with bpy.context.temp_override(screen=screen, area=area, region=region):
        assert bpy.ops.facesynth.place_point.poll() and bpy.ops.facesynth.move_point.poll()
    with bpy.context.temp_override(screen=screen, area=area, region=sidebar):
        for name in ("place_point", "select_point", "move_point", "remove_point", "bind_vertex"):
            assert not getattr(bpy.ops.facesynth, name).poll(), name
    # The Features panel's Place Points button (run in the sidebar) switches the view to the tool.
    window = bpy.context.window_manager.windows[0]
    workspace = window.workspace
    before = workspace.tools.from_space_view3d_mode("OBJECT")
    assert before is None or before.idname != "facesynth.place_tool"
    with bpy.context.temp_override(window=window, screen=window.screen, area=area, region=sidebar):
        assert bpy.ops.facesynth.place_points("INVOKE_DEFAULT") == {"FINISHED"}
    assert workspace.tools.from_space_view3d_mode("OBJECT").idname == "facesynth.place_tool"


# -- place, select, move, remove, each one undo step ----------------------------------------------

def test_click_places_the_active_feature_where_aimed_and_one_undo_removes_it(project, tmp_path):
    scene, head, _ = inputs(project, tmp_path)
    work = scene.facesynth
    index, front = photo_named(scene, "front.png")
    original = tuple(front.points["nostril_l"].co)
    front.points.remove(front.points.find("nostril_l"))
    work.active_feature = work.features.find("nostril_l")
    bpy.ops.ed.undo_push(message="before")
    view = aim_at(front.plane)
    aimed = (original[0] + 3.0, original[1] - 2.0)
    with override(view):
        assert run("facesynth.place_point", mouse=photo_pointer(view, front, aimed)) == {"FINISHED"}
    point = scene.facesynth.photos["front.png"].points["nostril_l"]
    assert tuple(point.co) == pytest.approx(aimed, abs=AIM_PX) and point.source == "clicked"
    bpy.ops.ed.undo()
    assert bpy.context.scene.facesynth.photos["front.png"].points.get("nostril_l") is None
    # a click off every photo plane places nothing (and would pass the click on)
    with override(view):
        assert run("facesynth.place_point", mouse=(2.0, 2.0)) == {"CANCELLED"}


def test_click_near_a_point_selects_it_drag_moves_it_ctrl_click_removes_it(project, tmp_path):
    scene, head, _ = inputs(project, tmp_path)
    index, left = photo_named(scene, "left.png")
    work = scene.facesynth
    work.active_feature = 0
    view = aim_at(left.plane)
    start = tuple(left.points["mouth_r"].co)
    with override(view):
        near = photo_pointer(view, left, (start[0] + 2.0, start[1] + 1.0))
        assert run("facesynth.select_point", mouse=near) == {"FINISHED"}
        assert work.features[work.active_feature].name == "mouth_r" and work.active_photo == index
        assert run("facesynth.select_point", mouse=(3.0, 3.0)) == {"CANCELLED"}
        bpy.ops.ed.undo_push(message="selected")
        target = (start[0] + 6.0, start[1] - 4.0)
        assert run("facesynth.move_point", mouse=near, end=photo_pointer(view, left, target), steps=2,
                   live=False) == {"FINISHED"}
    moved = tuple(bpy.context.scene.facesynth.photos["left.png"].points["mouth_r"].co)
    assert moved == pytest.approx(target, abs=AIM_PX)  # where the drag ends
    bpy.ops.ed.undo()
    assert tuple(bpy.context.scene.facesynth.photos["left.png"].points["mouth_r"].co) == pytest.approx(start)
    view = aim_at(bpy.context.scene.facesynth.photos["left.png"].plane)
    with override(view):
        left = bpy.context.scene.facesynth.photos["left.png"]
        assert run("facesynth.remove_point", mouse=photo_pointer(view, left, start)) == {"FINISHED"}
    assert bpy.context.scene.facesynth.photos["left.png"].points.get("mouth_r") is None
    bpy.ops.ed.undo()
    assert bpy.context.scene.facesynth.photos["left.png"].points.get("mouth_r") is not None
