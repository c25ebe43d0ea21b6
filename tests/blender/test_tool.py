"""The placement tool of the 3D View's toolbar (issue 14), driven headless through real regions.

``bpy.ops.wm.read_homefile()`` (not ``use_empty``) gives the startup screens with 3D View areas
and their ``region_3d``; each test points such a view straight at a photo plane and runs the
tool's operators under ``bpy.context.temp_override(window=..., screen=..., area=...,
region=...)`` with explicit pointer coordinates (region pixels) found by Blender's own projection
(``bpy_extras.view3d_utils``) of the place aimed at: the pointer-to-ray path runs as it does for a
click. Each operator is called as a click calls it, ``'EXEC_DEFAULT', True`` (with undo), so the
undo step checked is the one the operator's own ``UNDO`` option makes Blender push
(``assert_undo_steps``: exactly one per placed, moved, selected ... point, none for a click that
does nothing; ``ed.undo`` restores the state before it, ``ed.redo`` the state after).

Truths: the pixel aimed at (placing, moving), the person's true cameras and landmark vertices of
the session's photographed person (``workflow_scene``: proposals), a plain ``facesynth.fit`` of
the same points (the live refit's end state), Blender's own camera projection of the feature
empties (the error lines, computed and as drawn), the landmark vertices the studio bound
(mirrored bindings), the photo's own pixels magnified as the loupe must show them.

Drawing: the overlay and the tool's cursor draw into a ``gpu.types.GPUOffScreen`` (the GPU
started by a tiny Workbench render, ``gpu_drawing``) with the projection Blender gives them, and
the pixels are read back.
"""
import importlib
import json
import types

import numpy as np
import pytest

import bpy
from bpy_extras import view3d_utils
import mathutils

from blender_session import EXTENSION_MODULE
from workflow_scene import blender_pixels, import_head, key_vertices, to_world

pytestmark = pytest.mark.shared_data

#: iBUG-68 left/right pairs among the session's features (workflow_scene.IBUG), with a studio's
#: ``*_l`` / ``*_r`` names here so that they pair (core.regions.mirror_name); iBUG numbers are
#: the image's left/right, the person's is the other way round: 37 is the person's right eye.
PAIRS = {37: "eye_outer_r", 46: "eye_outer_l", 40: "eye_inner_r", 43: "eye_inner_l", 49: "mouth_r",
         55: "mouth_l", 18: "brow_outer_r", 27: "brow_outer_l", 32: "nostril_r", 36: "nostril_l",
         1: "jaw_r", 17: "jaw_l"}
CENTRE = (9, 28, 31, 34, 52, 58)
#: Pixel aimed at vs pixel placed through Blender's projection and back through the view ray
#: (measured at most 0.14 photo px, the startup view showing a photo pixel as ~1.6 screen pixels).
AIM_PX = 0.2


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


def ready_view():
    """Make the startup window's 3D View able to take an undoable operator headless.

    An operator with REGISTER and UNDO that finishes with an area in the context makes Blender
    show its "Adjust Last Operation" panel in that area (``wm_operator_finished`` ->
    ``ED_area_type_hud_ensure``). Headless, areas are never initialised (``ED_screen_refresh``
    skips them in background mode), so ``area->type`` is NULL and Blender 5.0 segfaults in
    ``BKE_regiontype_from_id``; a plain ``bpy.ops.object.add('EXEC_DEFAULT', True)`` under an area
    override does the same (rc 139; tests/blender/README.md). Switching the area's type away and
    back (``ED_area_newspace`` initialises it) gives it its SpaceType; the panel's layout would
    then need a GPU context, which a headless session has not, so the panel is hidden as an
    artist can (View > Adjust Last Operation: ``show_region_hud``), which makes Blender skip it.
    The view (its ``region_3d``) is kept. Nothing of the add-on is involved: this is the
    window Blender has not drawn."""
    window = bpy.context.window_manager.windows[0]
    area = next(a for a in window.screen.areas if a.type == "VIEW_3D")
    with bpy.context.temp_override(window=window, screen=window.screen, area=area):
        area.type = "IMAGE_EDITOR"
        area.type = "VIEW_3D"
    area.spaces.active.show_region_hud = False


def run(idname, **props):
    """An operator called as the tool's keymap calls it: with undo, so that its UNDO option makes
    Blender push its step. Call inside ``override``."""
    module, name = idname.split(".")
    operator = getattr(getattr(bpy.ops, module), name)
    assert {"REGISTER", "UNDO"} <= set(getattr(bpy.types, operator.idname()).bl_options)
    result = operator("EXEC_DEFAULT", True, **props)
    if result == {"FINISHED"}:  # registered, as Blender does for the redo panel
        assert bpy.context.window_manager.operators[-1].bl_idname == operator.idname()
    return result


def tool_state():
    """What the tool's operators change: the active photo and feature, every point (where, how
    it got there) and every binding. Read anew each time (an undo replaces the scene's data)."""
    work = bpy.context.scene.facesynth
    points = {p.name: {q.name: (tuple(q.co), q.source) for q in p.points} for p in work.photos}
    return work.active_photo, work.active_feature, points, {b.name: b.vertex for b in work.bindings}


def assert_undo_steps(call, steps=1, state=tool_state):
    """Run ``call`` (one operator call) and check the undo steps it pushed: exactly ``steps``
    (1 or 0); one ``ed.undo`` goes back to the state before it (1) and no further, ``ed.redo``
    to the state after it. Returns what ``call`` returned.

    Two steps are pushed first, told apart by a scene property (2 then 3): with one step pushed
    by the call, one undo lands on "3" with the state before, a second on "2"; with none, the
    first undo already lands on "2"; with two, the second undo still lands on "3"."""
    bpy.context.scene["undo_marker"] = 2
    bpy.ops.ed.undo_push(message="marker 2")
    bpy.context.scene["undo_marker"] = 3
    bpy.ops.ed.undo_push(message="marker 3")
    before = state()
    result = call()
    after = state()
    if steps == 0:
        assert after == before
        bpy.ops.ed.undo()
        assert bpy.context.scene["undo_marker"] == 2  # the call pushed nothing on "3"
        bpy.ops.ed.redo()
        return result
    assert steps == 1 and after != before
    bpy.ops.ed.undo()
    assert bpy.context.scene["undo_marker"] == 3 and state() == before
    bpy.ops.ed.undo()
    assert bpy.context.scene["undo_marker"] == 2  # one undo took back the whole call: one step
    bpy.ops.ed.redo()
    bpy.ops.ed.redo()
    assert bpy.context.scene["undo_marker"] == 3 and state() == after
    return result


def renamed_project(project, tmp_path):
    """The session's points.json and landmarks.json with the pairs and centre features renamed
    (the same clicks and vertices, new names), and the features' sides."""
    rename = {f"Studio.Point-{n:02d}": name for n, name in PAIRS.items()}
    rename.update({f"Studio.Point-{n:02d}": f"centre_{n}" for n in CENTRE})
    points = json.loads(project["points"].read_text())
    for entry in points["photos"]:
        entry["image"] = str(project["photos"] / entry["image"].split("/")[-1])
        entry["points"] = {rename.get(k, k): v for k, v in entry["points"].items()}
    landmarks = {rename.get(k, k): v for k, v in json.loads(project["landmarks"].read_text()).items()}
    (tmp_path / "points.json").write_text(json.dumps(points))
    (tmp_path / "landmarks.json").write_text(json.dumps(landmarks))
    sides = {n: "right" if n.endswith("_r") else ("left" if n.endswith("_l") else
                                                  ("centre" if n.startswith("centre") else ""))
             for n in landmarks}
    return tmp_path, landmarks, sides


def inputs(project, tmp_path, fit=False):
    """The startup file (3D Views) with the person's photos, the renamed points and landmarks,
    the sides, and optionally fitted."""
    folder, landmarks, sides = renamed_project(project, tmp_path)
    bpy.ops.wm.read_homefile()
    ready_view()
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)
    head = import_head(project["mesh"])
    scene = bpy.context.scene
    assert bpy.ops.facesynth.import_photos(directory=str(project["photos"]),
                                           files=[{"name": n} for n in project["names"]]) == {"FINISHED"}
    bpy.context.view_layer.objects.active = head
    assert bpy.ops.facesynth.import_landmarks(filepath=str(folder / "landmarks.json")) == {"FINISHED"}
    assert bpy.ops.facesynth.import_points(filepath=str(folder / "points.json")) == {"FINISHED"}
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

def test_click_places_the_active_feature_where_aimed_in_one_undo_step(project, tmp_path):
    scene, head, _ = inputs(project, tmp_path)
    work = scene.facesynth
    index, front = photo_named(scene, "front.png")
    original = tuple(front.points["nostril_l"].co)
    front.points.remove(front.points.find("nostril_l"))
    work.active_feature = work.features.find("nostril_l")
    view = aim_at(front.plane)
    aimed = (original[0] + 3.0, original[1] - 2.0)
    at = photo_pointer(view, front, aimed)
    with override(view):
        assert assert_undo_steps(lambda: run("facesynth.place_point", mouse=at)) == {"FINISHED"}
    point = bpy.context.scene.facesynth.photos["front.png"].points["nostril_l"]
    assert tuple(point.co) == pytest.approx(aimed, abs=AIM_PX) and point.source == "clicked"
    bpy.ops.ed.undo()  # the click's own step: the point goes
    assert bpy.context.scene.facesynth.photos["front.png"].points.get("nostril_l") is None
    # a click off every photo plane places nothing, pushes no step (and would pass the click on)
    with override(view):
        assert assert_undo_steps(lambda: run("facesynth.place_point", mouse=(2.0, 2.0)), steps=0) == {"CANCELLED"}


def test_click_near_a_point_selects_it_drag_moves_it_ctrl_click_removes_it_each_one_undo_step(project, tmp_path):
    scene, head, _ = inputs(project, tmp_path)
    index, left = photo_named(scene, "left.png")
    scene.facesynth.active_feature = 0
    view = aim_at(left.plane)
    start = tuple(left.points["mouth_r"].co)
    target = (start[0] + 6.0, start[1] - 4.0)
    near = photo_pointer(view, left, (start[0] + 2.0, start[1] + 1.0))
    end = photo_pointer(view, left, target)
    on = photo_pointer(view, left, start)
    with override(view):
        assert assert_undo_steps(lambda: run("facesynth.select_point", mouse=near)) == {"FINISHED"}
        work = bpy.context.scene.facesynth
        assert work.features[work.active_feature].name == "mouth_r" and work.active_photo == index
        assert assert_undo_steps(lambda: run("facesynth.select_point", mouse=(3.0, 3.0)), steps=0) == {"CANCELLED"}
        # a whole drag (three pointer positions) is one step
        assert assert_undo_steps(lambda: run("facesynth.move_point", mouse=near, end=end, steps=2,
                                             live=False)) == {"FINISHED"}
        moved = tuple(bpy.context.scene.facesynth.photos["left.png"].points["mouth_r"].co)
        assert moved == pytest.approx(target, abs=AIM_PX)  # where the drag ends
        bpy.ops.ed.undo()
        assert tuple(bpy.context.scene.facesynth.photos["left.png"].points["mouth_r"].co) == pytest.approx(start)
        assert assert_undo_steps(lambda: run("facesynth.remove_point", mouse=on)) == {"FINISHED"}
        assert bpy.context.scene.facesynth.photos["left.png"].points.get("mouth_r") is None
        bpy.ops.ed.undo()
        assert bpy.context.scene.facesynth.photos["left.png"].points.get("mouth_r") is not None


# -- live refit while dragging ---------------------------------------------------------------------

def fitted_state(scene, head):
    """The fit's results as Blender holds them: the shape key, the feature empties (head-local)
    and the photos' camera objects' world matrices."""
    work = scene.facesynth
    empties = {f.name: np.array(f.empty.location[:]) for f in work.features if f.empty is not None}
    cameras = {p.name: np.array(p.camera.matrix_world) for p in work.photos}
    lens = {p.name: p.camera.data.lens for p in work.photos}
    return key_vertices(head), empties, cameras, lens


#: The live drag's end state vs a plain fit of the same points, as a fraction of the head's size
#: (issue 14 asks for 1e-4; the core's warm start lands within 2e-9 of a cold fit in
#: tests/core/test_fitting_warm.py; the shape key is float32: measured below 1e-6).
LIVE_AGREE = 1e-4


def test_dragging_a_point_refits_live_and_ends_where_a_plain_fit_of_the_same_points_lands(project, tmp_path):
    live = svc("services.live")
    scene, head, _ = inputs(project, tmp_path, fit=True)
    size = float(max(head.dimensions) / max(head.matrix_world.to_scale()))
    index, left = photo_named(scene, "left.png")
    before = fitted_state(scene, head)
    assert live.previous(head, scene.facesynth.state.active_set) is not None  # the fit kept its result
    view = aim_at(left.plane)
    start = tuple(left.points["mouth_r"].co)
    target = (start[0] + 6.0, start[1] + 4.0)
    live.TIMINGS.clear()
    grab, end = photo_pointer(view, left, start), photo_pointer(view, left, target)

    def state():  # the points and the fit's shape key: the drag and its refits are one step
        return tool_state(), key_vertices(bpy.context.scene.facesynth.head).tobytes()

    with override(view):
        assert assert_undo_steps(lambda: run("facesynth.move_point", mouse=grab, end=end, steps=3),
                                 state=state) == {"FINISHED"}
    assert len(live.TIMINGS) == 4  # three steps and the end, each a refit
    head = bpy.context.scene.facesynth.head  # the undo and redo replaced the scene's data
    dragged = fitted_state(bpy.context.scene, head)
    moved = tuple(bpy.context.scene.facesynth.photos["left.png"].points["mouth_r"].co)
    assert moved == pytest.approx(target, abs=AIM_PX)
    # The head followed: its shape moved by much more than the agreement below.
    assert np.linalg.norm(dragged[0] - before[0], axis=1).max() > 20 * LIVE_AGREE * size
    # A plain fit of the same points (cold: the cache forgotten) lands where the drag ended.
    live.forget()
    assert bpy.ops.facesynth.fit() == {"FINISHED"}
    plain = fitted_state(bpy.context.scene, head)
    assert np.linalg.norm(dragged[0] - plain[0], axis=1).max() <= LIVE_AGREE * size
    assert set(dragged[1]) == set(plain[1])
    assert max(np.linalg.norm(dragged[1][n] - plain[1][n]) for n in plain[1]) <= LIVE_AGREE * size
    for name in plain[2]:
        assert np.abs(dragged[2][name][:3, 3] - plain[2][name][:3, 3]).max() <= LIVE_AGREE * 10 * size
        assert dragged[3][name] == pytest.approx(plain[3][name], rel=1e-4)
    # One undo step takes the point and the whole fit back.
    bpy.ops.ed.undo()
    scene = bpy.context.scene
    assert tuple(scene.facesynth.photos["left.png"].points["mouth_r"].co) == pytest.approx(start)
    assert np.linalg.norm(key_vertices(scene.facesynth.head) - before[0], axis=1).max() <= 1e-6 * size


# -- proposals --------------------------------------------------------------------------------------

def test_a_fit_proposes_unplaced_features_at_their_projection_and_proposals_stay_out_of_fits(project, tmp_path):
    scene, head, landmarks = inputs(project, tmp_path)
    work = scene.facesynth
    index, right = photo_named(scene, "right.png")
    for name in ("eye_outer_l", "mouth_l"):
        right.points.remove(right.points.find(name))
    assert bpy.ops.facesynth.fit() == {"FINISHED"}
    right = work.photos["right.png"]
    truth = project["truth"]["right.png"]
    for name in ("eye_outer_l", "mouth_l"):
        point = right.points[name]
        assert point.source == "projected"
        true_pixel = truth.project(project["person_vertices"][[landmarks[name]]])[0]
        # the fitted 3D feature seen by the fitted camera vs the person's landmark seen by the
        # true camera: the fit's accuracy (the clicks' noise is 0.3 px)
        assert np.linalg.norm(np.array(point.co) - true_pixel) < PROPOSAL_PX
    points = svc("services.points")
    assert "eye_outer_l" not in points.fit_points(right)
    assert "eye_outer_l" in points.unplaced_features(work, right)
    # refitting with the proposals there gives the same fit: they are not in it
    first = fitted_state(scene, head)
    svc("services.live").forget()
    assert bpy.ops.facesynth.fit() == {"FINISHED"}
    again = fitted_state(scene, head)
    assert np.abs(first[0] - again[0]).max() <= 1e-9 * max(head.dimensions) + 1e-6
    # A over a proposal (the tool's key) accepts it: it becomes a clicked point, enters the
    # next fit, one undo step; by name and all at once likewise
    work.active_photo = index
    view = aim_at(work.photos["right.png"].plane)
    over = photo_pointer(view, work.photos["right.png"], tuple(work.photos["right.png"].points["eye_outer_l"].co))
    with override(view):
        assert assert_undo_steps(lambda: run("facesynth.accept_proposal", at_mouse=True, mouse=over)) == {"FINISHED"}
        right = bpy.context.scene.facesynth.photos["right.png"]
        assert right.points["eye_outer_l"].source == "clicked" and "eye_outer_l" in points.fit_points(right)
        assert right.points["mouth_l"].source == "projected"  # only the one under the pointer
        bpy.ops.ed.undo()
        assert assert_undo_steps(lambda: run("facesynth.accept_proposal", name="eye_outer_l")) == {"FINISHED"}
        assert bpy.context.scene.facesynth.photos["right.png"].points["eye_outer_l"].source == "clicked"
        assert assert_undo_steps(lambda: run("facesynth.accept_proposal", all=True)) == {"FINISHED"}
        assert {p.source for p in bpy.context.scene.facesynth.photos["right.png"].points} == {"clicked"}
        bpy.ops.ed.undo()  # "all" undone: mouth_l is a proposal again
    right = bpy.context.scene.facesynth.photos["right.png"]
    assert right.points["eye_outer_l"].source == "clicked" and right.points["mouth_l"].source == "projected"
    # moving a proposal makes it the artist's point
    at = tuple(right.points["mouth_l"].co)
    grab, end = photo_pointer(view, right, at), photo_pointer(view, right, (at[0] + 3.0, at[1]))
    with override(view):
        assert assert_undo_steps(lambda: run("facesynth.move_point", mouse=grab, end=end, live=False)) == {"FINISHED"}
    assert bpy.context.scene.facesynth.photos["right.png"].points["mouth_l"].source == "clicked"


#: Proposal vs the true projection (pixels; measured 0.09 and 0.63).
PROPOSAL_PX = 0.95


def test_a_left_right_feature_placed_on_the_frontal_photo_proposes_its_partner_mirrored(project, tmp_path):
    scene, head, landmarks = inputs(project, tmp_path)
    work = scene.facesynth
    index, front = photo_named(scene, "front.png")
    truth = {n: tuple(front.points[n].co) for n in ("eye_outer_l", "mouth_l")}
    for name in truth:
        front.points.remove(front.points.find(name))
    work.active_photo = index
    work.active_feature = work.features.find("eye_outer_r")
    view = aim_at(front.plane)
    at = photo_pointer(view, front, tuple(front.points["eye_outer_r"].co))
    front.points.remove(front.points.find("eye_outer_r"))
    with override(view):  # placing eye_outer_r again proposes eye_outer_l (before any fit): one step
        assert assert_undo_steps(lambda: run("facesynth.place_point", mouse=at)) == {"FINISHED"}
    front = bpy.context.scene.facesynth.photos["front.png"]
    mirrored = front.points["eye_outer_l"]
    assert mirrored.source == "mirrored"
    # the person is near symmetric and faces the frontal camera: the mirror lands near the true
    # click (before a fit the midline is the vertical through the centre features' mean x)
    assert np.linalg.norm(np.array(mirrored.co) - truth["eye_outer_l"]) < MIRROR_PX
    # after a fit: the fitted midline plane seen by the photo's camera
    assert bpy.ops.facesynth.fit() == {"FINISHED"}
    work = bpy.context.scene.facesynth
    work.active_photo = index
    with override(view):
        assert assert_undo_steps(lambda: run("facesynth.mirror_point", name="mouth_r")) == {"FINISHED"}
    front = bpy.context.scene.facesynth.photos["front.png"]
    assert front.points["mouth_l"].source == "mirrored"
    assert np.linalg.norm(np.array(front.points["mouth_l"].co) - truth["mouth_l"]) < MIRROR_PX
    # a photo from the side (left.png: 34 degrees, fitted) is not frontal: no mirror there
    bpy.context.scene.facesynth.active_photo = photo_named(bpy.context.scene, "left.png")[0]
    with override(view):
        assert assert_undo_steps(lambda: run("facesynth.mirror_point", name="mouth_r"), steps=0) == {"CANCELLED"}


#: Mirrored proposal vs the true click of the partner (pixels; measured over four pairs at most
#: 0.53 before a fit, 0.56 after).
MIRROR_PX = 0.85


def test_a_binding_mirrors_across_the_plane_of_the_bound_pairs(project, tmp_path):
    scene, head, landmarks = inputs(project, tmp_path)
    work = scene.facesynth
    vertex = work.bindings["eye_outer_l"].vertex
    work.bindings.remove(work.bindings.find("eye_outer_l"))
    with override(view_of()):
        assert assert_undo_steps(lambda: run("facesynth.mirror_binding", name="eye_outer_r")) == {"FINISHED"}
    # the studio's own vertex for that landmark (the ICT generic head is symmetric; measured: the
    # same vertex for eye corners, mouth corners and nostrils)
    work = bpy.context.scene.facesynth
    assert work.bindings["eye_outer_l"].vertex == vertex
    assert work.bindings["eye_outer_r"].vertex == landmarks["eye_outer_r"]  # the source kept


def test_refusals_say_why_and_a_point_far_off_its_photo_is_warned_of_at_the_fit(project, tmp_path, capfd):
    # A script's call named an unknown feature or a placed partner and heard "no left/right
    # partner (or the photo is not frontal)", or nothing at all.
    scene, head, _ = inputs(project, tmp_path, fit=True)
    work = scene.facesynth
    index, front = photo_named(scene, "front.png")
    work.active_photo = index
    with override(view_of()):
        with pytest.raises(RuntimeError, match="no_such_feature is not in the feature list"):
            run("facesynth.go_to_point", photo=index, name="no_such_feature")
        capfd.readouterr()
        assert run("facesynth.mirror_point", name="no_such_feature") == {"CANCELLED"}
        assert run("facesynth.accept_proposal", name="no_such_feature") == {"CANCELLED"}
        assert run("facesynth.mirror_binding", name="no_such_feature") == {"CANCELLED"}
        assert capfd.readouterr().out.count("no_such_feature is not in the feature list") == 3
        assert front.points["eye_outer_l"].source == "clicked"
        assert run("facesynth.mirror_point", name="eye_outer_r") == {"CANCELLED"}
        assert "eye_outer_l is placed on front.png already (clicked)" in capfd.readouterr().out
    # A point dragged far off its photo: the fit keeps it, and says so, as the points reader does.
    front = bpy.context.scene.facesynth.photos["front.png"]
    slipped = front.points[-1].name
    front.points[slipped].co = (front.width / 2, 3.5 * front.height)
    capfd.readouterr()
    assert bpy.ops.facesynth.fit() == {"FINISHED"}
    out = capfd.readouterr().out
    assert "Points far outside their photo, kept in the fit" in out and f"{slipped} on front.png" in out


def test_landmarks_of_the_default_features_bring_their_sides_and_descriptions(installed):
    from bl_ext.user_default.facesynth.core import generic_head

    bpy.ops.wm.read_homefile(use_empty=True)
    head = import_head(generic_head.GENERIC_HEAD_OBJ)
    bpy.context.view_layer.objects.active = head
    assert bpy.ops.facesynth.import_landmarks(filepath=str(generic_head.GENERIC_HEAD_LANDMARKS)) == {"FINISHED"}
    features = {f.name: f for f in bpy.context.scene.facesynth.features}
    truth = {f["name"]: f for f in generic_head.default_features()}
    assert set(features) == set(truth)
    assert all(features[n].side == truth[n].get("side", "") for n in truth)
    assert all(features[n].description == truth[n].get("description", "") for n in truth)
    assert features["eye_outer_l"].side == "left" and features["eye_outer_l"].description
    # Blender remembers an operator's last properties unless told not to: All Photos must not stick.
    assert bpy.ops.facesynth.detect_features.get_rna_type().properties["all_photos"].is_skip_save


# -- advance to the next visible feature -----------------------------------------------------------

def test_after_a_placement_the_next_unplaced_feature_visible_in_that_photo_is_active(project, tmp_path):
    scene, head, _ = inputs(project, tmp_path)
    work = scene.facesynth
    names = [f.name for f in work.features]
    index, left = photo_named(scene, "left.png")
    # the left profile (by its name, not fitted yet) does not show the person's right side
    k = names.index("eye_outer_l")
    after = [n for n in names[k + 1:] + names[:k]]
    hidden = next(n for n in after if n.endswith("_r"))
    shown = next(n for n in after if not n.endswith("_r"))
    for name in (hidden, shown):
        left.points.remove(left.points.find(name))
    work.active_feature = k
    view = aim_at(left.plane)
    at = photo_pointer(view, left, tuple(left.points["eye_outer_l"].co))
    with override(view):
        assert assert_undo_steps(lambda: run("facesynth.place_point", mouse=at)) == {"FINISHED"}
    work = bpy.context.scene.facesynth
    assert work.features[work.active_feature].name == shown
    # Next Visible Feature: with the shown one placed too, nothing visible is left on this photo
    left = work.photos["left.png"]
    svc("services.points").set_point(left, shown, (10.0, 10.0))
    with override(view):
        assert assert_undo_steps(lambda: run("facesynth.next_feature"), steps=0) == {"CANCELLED"}
        work = bpy.context.scene.facesynth
        left = work.photos["left.png"]
        left.points.remove(left.points.find(shown))
        work.active_feature = 0
        assert assert_undo_steps(lambda: run("facesynth.next_feature")) == {"FINISHED"}
    work = bpy.context.scene.facesynth
    assert work.features[work.active_feature].name == shown
    # with a fit, a feature turned away from the camera is skipped too; here every feature
    # faces every photo (34 degrees at most), so the fitted visibility keeps both
    proposals = svc("services.proposals")
    left = work.photos["left.png"]
    assert {hidden, shown} <= proposals.visible_features(work, head, work.photo_set, work.photos["front.png"])
    assert hidden not in proposals.visible_features(work, head, work.photo_set, left)


def fit_with_nostril_moved(scene, pixels):
    """Move the front photo's nostril_l ``pixels`` to the right (a point off the others) and
    fit; returns (index, front photo), re-read after the fit."""
    index, front = photo_named(scene, "front.png")
    front.points["nostril_l"].co = (front.points["nostril_l"].co[0] + pixels, front.points["nostril_l"].co[1])
    assert bpy.ops.facesynth.fit() == {"FINISHED"}
    return index, scene.facesynth.photos["front.png"]


# -- errors where the artist looks --------------------------------------------------------------------

def test_error_lines_join_each_point_to_blenders_own_reprojection_and_the_worst_are_listed(project, tmp_path):
    scene, head, _ = inputs(project, tmp_path)
    index, front = fit_with_nostril_moved(scene, 8.0)
    work = scene.facesynth
    points3d = svc("services.proposals").fitted_points3d(work.photo_set)
    lines = svc("services.reprojection").error_lines(front, points3d)
    assert {n for *_, n in lines} == set(svc("services.points").fit_points(front))
    names = [n for *_, n in lines]
    world = to_world(head, [work.features[n].empty.location[:] for n in names])
    truth = blender_pixels(scene, front.camera, world, front.width, front.height)
    for (a, b, colour, error, name), expected in zip(lines, truth):
        assert np.linalg.norm(b - expected) < 0.01  # Blender's projection of the empty
        assert error == pytest.approx(front.points[name].error_px, abs=1e-3)
        assert colour == svc("services.reprojection").error_colour(error)
    worst = max(lines, key=lambda line: line[3])
    assert worst[4] == "nostril_l" and worst[2][0] == 1.0 and worst[2][1] == 0.0  # red
    # the Fit panel lists it first with a button that goes there
    c = svc("panels.content")
    go = [b for b in c.buttons(c.fit_panel(scene)) if b[0] == "facesynth.go_to_point"]
    assert go[0][1] == {"photo": index, "name": "nostril_l"}
    work.active_photo = (index + 1) % 3
    window = bpy.context.window_manager.windows[0]
    with bpy.context.temp_override(window=window, screen=window.screen):
        assert bpy.ops.facesynth.go_to_point(photo=index, name="nostril_l") == {"FINISHED"}
    assert work.active_photo == index and work.features[work.active_feature].name == "nostril_l"
    assert scene.camera == front.camera
    assert any(a.spaces.active.region_3d.view_perspective == "CAMERA"
               for a in window.screen.areas if a.type == "VIEW_3D")


# -- the overlay as drawn: into an offscreen buffer, read back ----------------------------------------

@pytest.fixture(scope="module")
def gpu_drawing(installed):
    """Blender's GPU backend started headless: ``gpu`` refuses to draw ("not available in
    background mode") until something starts it, and a Workbench render of an 8x8 frame does
    (EGL, software GL here, about 1 s). Returns ``gpu``."""
    bpy.ops.wm.read_homefile()
    render = bpy.context.scene.render
    render.engine, render.resolution_x, render.resolution_y = "BLENDER_WORKBENCH", 8, 8
    bpy.ops.render.render()
    import gpu

    return gpu


def drawn(gpu, view, draw, window_pixels=False):
    """Run ``draw`` (under ``override(view)``) into an offscreen buffer the size of the view's
    WINDOW region, with the projection Blender gives a POST_PIXEL handler (region pixels) or a
    cursor (``window_pixels``: window pixels); returns the (h, w, 4) RGBA in [0, 1], row y is
    region pixel row y (bottom-up). (``np.asarray`` of a ``gpu.types.Buffer`` repeats its first
    channel in Blender 5.0; ``to_list`` reads it right.)"""
    _, _, region, _ = view
    w, h = region.width, region.height
    x0, y0 = (region.x, region.y) if window_pixels else (0, 0)
    ortho = mathutils.Matrix(((2.0 / w, 0, 0, -1.0 - 2.0 * x0 / w), (0, 2.0 / h, 0, -1.0 - 2.0 * y0 / h),
                              (0, 0, -1.0, 0), (0, 0, 0, 1.0)))
    offscreen = gpu.types.GPUOffScreen(w, h)
    with offscreen.bind():
        framebuffer = gpu.state.active_framebuffer_get()
        framebuffer.clear(color=(0.0, 0.0, 0.0, 1.0))
        with gpu.matrix.push_pop(), gpu.matrix.push_pop_projection():
            gpu.matrix.load_matrix(mathutils.Matrix.Identity(4))
            gpu.matrix.load_projection_matrix(ortho)
            with override(view):
                draw()
        pixels = np.array(offscreen.texture_color.read().to_list(), dtype=np.float64) / 255.0
    offscreen.free()
    return pixels


def redness(rgba):
    return rgba[..., 0] - np.maximum(rgba[..., 1], rgba[..., 2])


def test_the_overlay_draws_a_red_line_from_the_worst_point_to_blenders_reprojection(project, tmp_path, gpu_drawing):
    scene, head, _ = inputs(project, tmp_path)
    index, front = fit_with_nostril_moved(scene, 25.0)
    work = scene.facesynth
    view = aim_at(front.plane)
    # the truth: the clicked point, and the fitted empty through the fitted camera (Blender's projection)
    empty = to_world(head, [work.features["nostril_l"].empty.location[:]])
    reprojected = blender_pixels(scene, front.camera, empty, front.width, front.height)[0]
    a = np.array(photo_pointer(view, front, tuple(front.points["nostril_l"].co)))
    b = np.array(photo_pointer(view, front, tuple(reprojected)))
    assert np.linalg.norm(b - a) > 12.0  # a line long enough to look along (screen pixels)
    work.active_feature = work.features.find("eye_outer_r")  # the dot on nostril_l in its source colour
    pixels = drawn(gpu_drawing, view, lambda: svc("overlays.tool").draw(bpy.context, {}))
    along = [a + t * (b - a) for t in (0.35, 0.5, 0.65)]  # away from the dots at the ends
    normal = np.array([a[1] - b[1], b[0] - a[0]]) / np.linalg.norm(b - a)

    def red_near(xy, r=1):
        x, y = int(round(xy[0])), int(round(xy[1]))
        return redness(pixels[y - r:y + r + 1, x - r:x + r + 1]).max()

    for xy in along:
        # red (the worst error) over black: red minus the other channels is its coverage, measured
        # 0.80-0.87 along the antialiased 1.5 px line and 0.0 beside it (a white line gives 0)
        assert red_near(xy) > 0.55
        assert red_near(xy + 6.0 * normal) < 0.2 and red_near(xy - 6.0 * normal) < 0.2  # a line, not a smear
    # the clicked point's dot, white ("clicked"), where the point is
    x, y = np.round(a).astype(int)
    assert pixels[y - 1:y + 2, x - 1:x + 2, :3].min(axis=2).max() > 0.9


def test_the_keyboard_tools_overlay_draws_each_placed_point_where_it_is(project, tmp_path, gpu_drawing):
    # the older modal tool (facesynth.place_points) draws its own overlay: white dots for the
    # placed points, yellow for the active one, through Blender 5.0's point shader
    scene, head, _ = inputs(project, tmp_path)
    index, front = photo_named(scene, "front.png")
    view = aim_at(front.plane)
    work = scene.facesynth
    work.active_feature = work.features.find("nostril_l")
    operator_state = types.SimpleNamespace(_polyline=[], _polyline_photo=None, _photo=index)
    pixels = drawn(gpu_drawing, view, lambda: svc("overlays.placement").draw(operator_state, bpy.context))
    for name, colour in (("nostril_l", (1.0, 0.8, 0.2)), ("eye_outer_r", (1.0, 1.0, 1.0))):
        x, y = np.round(photo_pointer(view, front, tuple(front.points[name].co))).astype(int)
        box = pixels[y - 1:y + 2, x - 1:x + 2, :3].reshape(-1, 3)
        nearest = np.abs(box - colour).max(axis=1).min()
        assert nearest < 0.1, (name, box.max(axis=0))  # the dot, in its colour
    # far from any point and from the status text, nothing
    assert pixels[5:15, region_width(view) // 2 - 5:region_width(view) // 2 + 5, :3].max() < 0.01


def region_width(view):
    return view[2].width


def test_hovering_with_the_place_tool_shows_the_loupe_of_the_photo_under_the_pointer(project, tmp_path, gpu_drawing):
    scene, head, _ = inputs(project, tmp_path)
    index, front = photo_named(scene, "front.png")
    view = aim_at(front.plane)
    _, _, region, rv3d = view
    placement = svc("services.placement")
    aimed = (0.5 * front.width + 31.0, 0.45 * front.height)
    mouse = np.array(photo_pointer(view, front, aimed))
    found = placement.loupe_at(scene.facesynth, region, rv3d, tuple(mouse))
    assert found is not None and found[0] == index
    assert tuple(found[1]) == pytest.approx(aimed, abs=AIM_PX)  # the photo pixel under the pointer
    assert placement.loupe_at(scene.facesynth, region, rv3d, (2.0, 2.0)) is None  # off every photo
    # what the loupe shows: photo pixels (Blender's projection: one photo pixel is `scale` screen
    # pixels here) magnified LOUPE_ZOOM times around the pointer
    scale = np.linalg.norm(np.array(photo_pointer(view, front, (aimed[0] + 10.0, aimed[1]))) - mouse) / 10.0
    zoom = placement.LOUPE_ZOOM * scale
    xy = (region.x + mouse[0], region.y + mouse[1])  # a cursor is drawn in window pixels
    pixels = drawn(gpu_drawing, view, lambda: svc("overlays.tool").draw_cursor(bpy.context, None, xy),
                   window_pixels=True)
    image = np.empty(front.width * front.height * 4, dtype=np.float32)
    front.image.pixels.foreach_get(image)
    image = image.reshape(front.height, front.width, 4)[::-1]  # rows top-down, as FORMATS.md's y
    r = int(placement.LOUPE_RADIUS) - 12  # inside the frame
    ys, xs = np.mgrid[-r:r, -r:r]
    ys, xs = ys[(np.abs(xs) > 10) | (np.abs(ys) > 10)], xs[(np.abs(xs) > 10) | (np.abs(ys) > 10)]  # not the cross
    shown = pixels[np.round(mouse[1]).astype(int) + ys, np.round(mouse[0]).astype(int) + xs, :3].mean(axis=1)
    px = np.clip(np.floor(aimed[0] + xs / zoom).astype(int), 0, front.width - 1)
    py = np.clip(np.floor(aimed[1] - ys / zoom).astype(int), 0, front.height - 1)  # screen y up, photo y down
    photo = image[py, px, :3].mean(axis=1)
    assert photo.std() > 0.02  # the patch has detail to compare (measured 0.035: the face)
    # measured 0.989 (the GPU texture is linear where image.pixels is sRGB, and filtered)
    assert np.corrcoef(shown, photo)[0, 1] > 0.97
    # its frame and cross (the active colour, yellow) centred on the pointer: the loupe is where
    # the artist looks, whatever the region's place in the window (98 px up here)
    cx, cy = np.round(mouse).astype(int)
    R = int(placement.LOUPE_RADIUS)

    def yellow_near(x, y):
        box = pixels[y - 1:y + 2, x - 1:x + 2]
        return (np.minimum(box[..., 0], box[..., 1]) - box[..., 2]).max()

    for x, y in ((cx - R, cy), (cx + R, cy), (cx, cy - R), (cx, cy + R), (cx + 5, cy), (cx, cy - 5)):
        assert yellow_near(x, y) > 0.35, (x - cx, y - cy)  # measured 0.59-0.60 (skin: below 0.2)
    # outside the loupe nothing is drawn; a drag draws its own loupe, so the cursor draws none
    far = pixels[np.round(mouse[1]).astype(int), min(region.width - 1, int(mouse[0] + 3 * placement.LOUPE_RADIUS))]
    assert far[:3].max() < 0.01
    svc("operators.tool").DRAG.update(photo=index, name="x", mouse=tuple(mouse))
    try:
        blank = drawn(gpu_drawing, view, lambda: svc("overlays.tool").draw_cursor(bpy.context, None, xy),
                      window_pixels=True)
    finally:
        svc("operators.tool").DRAG.clear()
    assert blank[..., :3].max() < 0.01


# -- binding is its own tool ------------------------------------------------------------------------

def test_the_bind_tool_binds_the_active_feature_to_the_vertex_under_the_pointer(project, tmp_path):
    scene, head, landmarks = inputs(project, tmp_path)
    work = scene.facesynth
    for photo in work.photos:  # nothing in front of the head
        photo.plane.hide_set(True)
    work.active_feature = work.features.find("nostril_l")
    vertex = landmarks["nostril_l"]
    work.bindings.remove(work.bindings.find("nostril_l"))
    view = aim_at(head, fill=0.5)
    V = svc("services.head").base_vertices(head)
    at = pointer(view, to_world(head, V[[vertex]])[0])
    with override(view):
        assert assert_undo_steps(lambda: run("facesynth.bind_vertex", mouse=at)) == {"FINISHED"}
    got = bpy.context.scene.facesynth.bindings["nostril_l"].vertex
    assert np.linalg.norm(V[got] - V[vertex]) < 0.3  # cm: the vertex aimed at or a neighbour
    bpy.ops.ed.undo()
    assert bpy.context.scene.facesynth.bindings.get("nostril_l") is None


# -- pure maths: loupe, visibility -----------------------------------------------------------------

def test_the_loupe_magnifies_a_patch_around_the_pointer_and_clips_it_at_the_photos_border(installed):
    p = svc("services.placement")
    (u0, v0, u1, v1), (x0, y0, x1, y1) = p.loupe_patch((100.0, 50.0), 400, 200, 2.0, (500.0, 300.0),
                                                         radius=80.0, zoom=4.0)
    # 8 screen pixels per photo pixel: a patch of +-10 photo pixels in a +-80 px square
    assert (u0 * 400, u1 * 400) == pytest.approx((90.0, 110.0))
    assert ((1 - v1) * 200, (1 - v0) * 200) == pytest.approx((40.0, 60.0))
    assert (x0, y0, x1, y1) == pytest.approx((420.0, 220.0, 580.0, 380.0))
    # at the corner the patch is clipped, the magnification and the pointer's place kept
    (u0, v0, u1, v1), (x0, y0, x1, y1) = p.loupe_patch((3.0, 2.0), 400, 200, 2.0, (500.0, 300.0))
    assert (u0, 1 - v1) == pytest.approx((0.0, 0.0))
    assert (x1 - x0) / ((u1 - u0) * 400) == pytest.approx(8.0)
    assert (x0, y1) == pytest.approx((500.0 - 3.0 * 8.0, 300.0 + 2.0 * 8.0))
    assert p.loupe_patch((-50.0, 2.0), 400, 200, 2.0, (0, 0)) is None


def test_visibility_by_facing_and_frame_and_profiles_by_camera_or_name(installed):
    v = svc("services.visibility")
    R, t = np.eye(3), np.array([0.0, 0.0, 10.0])  # camera at (0, 0, -10) looking along +z
    points = {"front": (0.0, 0.0, 0.0), "back": (0.0, 0.1, 0.0), "out": (5.0, 0.0, 0.0)}
    normals = {"front": (0.0, 0.0, -1.0), "back": (0.0, 0.0, 1.0), "out": (0.0, 0.0, -1.0)}
    assert v.visible_by_fit(points, normals, R, t, 100.0, (50.0, 50.0), 100, 100) == {"front"}
    assert v.side_from_name("left.png") == "left" and v.side_from_name("Profile-Right.JPG") == "right"
    assert v.side_from_name("front.png") is None and v.side_from_name("left_right.png") is None
    # a camera on the person's left (+x, the midline normal) at 60 degrees: a left profile
    a = np.radians(60.0)
    C = np.array([10 * np.sin(a), 0.0, 10 * np.cos(a)])
    assert v.side_from_camera(np.eye(3), -C, (0, 0, 0), (1, 0, 0)) == "left"
    assert v.side_from_camera(np.eye(3), C * np.array([1, 1, 1]), (0, 0, 0), (1, 0, 0)) == "right"
    assert v.frontal_by_camera(np.eye(3), -np.array([0.0, 0.0, 10.0]), (0, 0, 0), (1, 0, 0))
    assert not v.frontal_by_camera(np.eye(3), -C, (0, 0, 0), (1, 0, 0))
    assert v.visible_by_side({"a_l": "left", "a_r": "right", "c": "centre"}, "left") == {"a_l", "c"}
    assert v.next_visible(["a", "b", "c", "d"], 1, {"c"}, {"a", "c", "d"}) == 3
    assert v.next_visible(["a", "b"], 0, {"a", "b"}, {"a", "b"}) is None
