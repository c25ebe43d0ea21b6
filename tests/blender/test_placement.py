"""The placement tool's logic, through its functions (issue 6, step 3).

Tested here without a window: ray <-> image plane hits, pixel <-> plane coordinates, picking,
placing, moving and removing points through a ray, stepping through the features, polylines
spread by arc length over a curve's features, binding a feature to the head vertex under a ray.
Needs a window, so not tested headless: the modal operator's event loop (``modal``: mouse and
key events cannot be driven in background mode) and its drawing (``_draw``: gpu/blf); what they
call is what is tested here. Its ``execute`` (from a script) reports that it is interactive.
"""
import importlib

import numpy as np
import pytest

import bpy

from blender_session import EXTENSION_MODULE


def placement():
    return importlib.import_module(f"{EXTENSION_MODULE}.facesynth_addon.operators.placement")


def photos_service():
    return importlib.import_module(f"{EXTENSION_MODULE}.facesynth_addon.services.photos")


@pytest.fixture
def two_photos(empty_scene, tmp_path):
    """Two imported photos (300 x 200 and 100 x 150) on their image planes."""
    for name, (w, h) in {"wide.png": (300, 200), "tall.png": (100, 150)}.items():
        image = bpy.data.images.new(name, w, h)
        image.filepath_raw = str(tmp_path / name)
        image.file_format = "PNG"
        image.save()
        bpy.data.images.remove(image)
    assert bpy.ops.facesynth.import_photos(directory=str(tmp_path),
                                           files=[{"name": "wide.png"}, {"name": "tall.png"}]) == {"FINISHED"}
    settings = empty_scene.facesynth
    for name in ("brow_1", "brow_2", "brow_3", "brow_4", "nose"):
        feature = settings.features.add()
        feature.name = name
        if name.startswith("brow"):
            feature.curve, feature.curve_order = "brow", 5 - int(name[-1])  # reversed order on purpose
    return empty_scene


def ray_to(photo, pixel, distance=5.0):
    """A ray from in front of the photo's plane (on its -Y side, where it faces) to a pixel."""
    target = placement().pixel_world(photo, pixel)
    normal = np.array(photo.plane.matrix_world)[:3, 2]  # the plane's local +Z in world
    origin = target + distance * normal
    return origin, target - origin


def test_pixel_and_plane_coordinates_are_inverse_and_follow_formats_md(installed):
    svc = photos_service()
    px = np.array([[0.0, 0.0], [300.0, 200.0], [150.0, 100.0], [0.5, 0.5]])
    local = svc.pixel_to_plane(px, 300, 200, 2.0)
    np.testing.assert_allclose(local[:3], [[-1.5, 1.0], [1.5, -1.0], [0.0, 0.0]])  # top-left is (-w/2, +h/2)
    np.testing.assert_allclose(svc.plane_to_pixel(local, 300, 200, 2.0), px)


def test_ray_hits_a_rotated_scaled_plane_and_misses_outside_or_behind(installed):
    p = placement()
    M = np.eye(4)
    M[:3, :3] = 2.0 * np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float)  # upright, scaled 2
    M[:3, 3] = (1.0, 3.0, 0.0)
    hit = p.ray_hit_plane((1.5, -5.0, 0.4), (0.0, 1.0, 0.0), M, 0.5, 0.5)
    assert hit is not None
    distance, local = hit
    assert distance == pytest.approx(8.0)
    assert local == pytest.approx((0.25, 0.2))
    assert p.ray_hit_plane((3.5, -5.0, 0.0), (0.0, 1.0, 0.0), M, 0.5, 0.5) is None  # outside
    assert p.ray_hit_plane((1.5, -5.0, 0.0), (0.0, -1.0, 0.0), M, 0.5, 0.5) is None  # behind
    assert p.ray_hit_plane((1.5, -5.0, 0.0), (1.0, 0.0, 0.0), M, 0.5, 0.5) is None  # parallel


def test_pick_plane_takes_the_nearest_hit(installed):
    p = placement()
    near, far = np.eye(4), np.eye(4)
    near[2, 3], far[2, 3] = 1.0, -1.0
    hit = p.pick_plane((0, 0, 5), (0, 0, -1), [("far", far, 1, 1), ("near", near, 1, 1)])
    assert hit[0] == "near" and hit[2] == pytest.approx(4.0)


def test_nearest_point_step_index_and_polyline_resampling(installed):
    p = placement()
    pts = {"a": (10.0, 10.0), "b": (20.0, 10.0)}
    assert p.nearest_point(pts, (18.0, 11.0), 5.0) == "b"
    assert p.nearest_point(pts, (50.0, 50.0), 5.0) is None
    assert p.nearest_point({}, (0, 0), 5.0) is None
    assert [p.step_index(3, 4, 1), p.step_index(0, 4, -1), p.step_index(2, 0, 1)] == [0, 3, 0]
    line = [(0.0, 0.0), (10.0, 0.0), (10.0, 30.0)]  # length 40
    got = p.resample_polyline(line, 5)
    np.testing.assert_allclose(got, [[0, 0], [10, 0], [10, 10], [10, 20], [10, 30]])
    steps = np.linalg.norm(np.diff(p.resample_polyline([(0, 0), (3, 4), (3, 14)], 4), axis=0), axis=1)
    np.testing.assert_allclose(steps, 5.0)
    assert p.curve_features([("x", "lip", 2), ("y", "lip", 0), ("z", "", 0), ("w", "brow", 1)], "lip") == ["y", "x"]


def test_place_move_and_remove_points_through_rays(two_photos):
    p = placement()
    settings = two_photos.facesynth
    wide = settings.photos["wide.png"]
    origin, direction = ray_to(wide, (75.0, 40.0))
    index, pixel = p.place_by_ray(settings, origin, direction, "nose")
    assert settings.photos[index] == wide
    assert tuple(pixel) == pytest.approx((75.0, 40.0), abs=1e-4)
    assert tuple(wide.points["nose"].co) == pytest.approx((75.0, 40.0), abs=1e-4)
    origin, direction = ray_to(wide, (200.0, 150.0))  # moving: the same feature, a new place
    p.place_by_ray(settings, origin, direction, "nose")
    assert len(wide.points) == 1 and tuple(wide.points["nose"].co) == pytest.approx((200.0, 150.0), abs=1e-4)
    tall = settings.photos["tall.png"]
    origin, direction = ray_to(tall, (10.0, 140.0))
    p.place_by_ray(settings, origin, direction, "nose")
    assert tuple(tall.points["nose"].co) == pytest.approx((10.0, 140.0), abs=1e-4)
    # Removing: a miss far from the point removes nothing; a click near it removes it.
    origin, direction = ray_to(wide, (20.0, 20.0))
    assert p.remove_by_ray(settings, origin, direction) is None
    origin, direction = ray_to(wide, (203.0, 148.0))
    assert p.remove_by_ray(settings, origin, direction) == (list(settings.photos).index(wide), "nose")
    assert len(wide.points) == 0 and len(tall.points) == 1
    # A ray that misses every plane places nothing.
    assert p.place_by_ray(settings, (0, 1000, 0), (0, 1, 0), "nose") is None


def test_polyline_spreads_a_curves_features_by_arc_length_in_curve_order(two_photos):
    p = placement()
    settings = two_photos.facesynth
    index = list(settings.photos).index(settings.photos["wide.png"])
    placed = p.spread_polyline_on_photo(settings, index, [(10.0, 50.0), (40.0, 50.0), (40.0, 110.0)], "brow")
    photo = settings.photos[index]
    # curve_order: brow_4 = 1, brow_3 = 2, brow_2 = 3, brow_1 = 4; the curve is 90 px long.
    expected = {"brow_4": (10.0, 50.0), "brow_3": (40.0, 50.0), "brow_2": (40.0, 80.0), "brow_1": (40.0, 110.0)}
    assert set(placed) == set(expected)
    for name, xy in expected.items():
        assert tuple(photo.points[name].co) == pytest.approx(xy, abs=1e-4)
    assert "nose" not in photo.points


def test_binding_by_a_ray_picks_the_nearest_vertex_of_the_hit_face(empty_scene):
    p = placement()
    bpy.ops.mesh.primitive_plane_add(size=2.0, location=(0.0, 0.0, 0.0))
    head = bpy.context.active_object
    head.location = (5.0, 0.0, 0.0)
    bpy.context.view_layer.update()
    settings = empty_scene.facesynth
    vertex = p.bind_by_ray(settings, head, (5.9, 0.8, 3.0), (0.0, 0.0, -1.0), "chin")
    corner = np.array([v.co[:] for v in head.data.vertices])
    assert vertex == int(np.argmin(np.linalg.norm(corner - (0.9, 0.8, 0.0), axis=1)))
    assert settings.bindings["chin"].vertex == vertex and "chin" in settings.features
    assert p.bind_by_ray(settings, head, (50.0, 0.0, 3.0), (0.0, 0.0, -1.0), "chin") is None


def test_the_tool_needs_a_viewport_and_says_so_from_a_script(two_photos):
    assert not bpy.ops.facesynth.place_points.poll()  # no 3D viewport in background mode
    assert placement().FACESYNTH_OT_place_points.bl_options >= {"REGISTER", "UNDO"}


def test_unplaced_features_are_listed(two_photos):
    points = importlib.import_module(f"{EXTENSION_MODULE}.facesynth_addon.services.points")
    settings = two_photos.facesynth
    points.set_point(settings.photos[0], "nose", (1.0, 2.0))
    assert points.unplaced_features(settings) == ["brow_1", "brow_2", "brow_3", "brow_4"]
    assert "nose" in points.unplaced_features(settings, settings.photos[1])


def test_binding_ignores_modifiers_and_uses_the_meshs_own_faces(empty_scene):
    p = placement()
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    head = bpy.context.active_object
    head.modifiers.new("Subdivide", "SUBSURF").levels = 2  # would renumber faces if evaluated
    vertex = p.bind_by_ray(empty_scene.facesynth, head, (-0.95, -0.95, 1.0), (0.0, 0.0, -1.0), "corner")
    corner = np.array([v.co[:] for v in head.data.vertices])
    assert vertex == int(np.argmin(np.linalg.norm(corner - (-1.0, -1.0, 0.0), axis=1)))
    hit = p.head_ray_hit(head, (0.2, 0.3, 5.0), (0.0, 0.0, -1.0))
    assert hit[0] == pytest.approx(5.0) and hit[1] == 0


def test_the_bind_tools_kept_bvh_follows_the_head_as_shown_when_its_mesh_or_keys_change(empty_scene):
    """The Bind tool keeps the head's BVH tree between clicks (services.head_pick); a stale tree
    would bind the vertex that was under the pointer before the mesh changed. Truth: the vertex
    nearest the ray's foot among the coordinates the test itself gave the mesh."""
    p = placement()
    pick = importlib.import_module(f"{EXTENSION_MODULE}.facesynth_addon.services.head_pick")
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=10, y_subdivisions=10, size=2.0)  # 0.2 spacing
    head = bpy.context.active_object
    settings = empty_scene.facesynth
    foot = np.array([0.33, 0.27, 0.0])  # where the ray along -z meets the plane z = 0

    def bound():
        return p.bind_by_ray(settings, head, tuple(foot + (0.0, 0.0, 3.0)), (0.0, 0.0, -1.0), "chin")

    def nearest(vertices):
        return int(np.argmin(np.linalg.norm(vertices - foot, axis=1)))

    grid = np.array([v.co[:] for v in head.data.vertices])
    first = bound()
    assert first == nearest(grid)
    kept = pick.surface(head)
    assert pick.surface(head) is kept  # nothing changed: the same tree, not built again
    # the mesh edited (every vertex 0.1 along x, 0.1 along y: another vertex is under the ray)
    head.data.vertices.foreach_set("co", (grid + (0.1, 0.1, 0.0)).ravel().astype(np.float32))
    head.data.update()
    assert bound() == nearest(grid + (0.1, 0.1, 0.0)) != first
    assert pick.surface(head) is not kept
    # a shape key shown (the fitted key is one): the shape as shown, not the Basis
    head.shape_key_add(name="Basis")
    shifted = head.shape_key_add(name="Shifted", from_mix=False)
    moved = grid + (0.1, 0.1, 0.0) + (-0.2, 0.0, 0.0)
    shifted.data.foreach_set("co", moved.ravel().astype(np.float32))
    shifted.value = 0.0  # (a new key starts at 1 in Blender 5.0)
    assert bound() == nearest(grid + (0.1, 0.1, 0.0))  # the key's value is 0: not shown
    shifted.value = 1.0
    assert bound() == nearest(moved) != nearest(grid + (0.1, 0.1, 0.0))
    shifted.value = 0.0
    assert bound() == nearest(grid + (0.1, 0.1, 0.0))
