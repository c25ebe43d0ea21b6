"""What the sidebar panels show, read headless from ``facesynth_addon.panels.content`` (each
panel's ``draw()`` only lays out what its content function returns: a ``UILayout`` exists only
while a window draws) for real scenes: empty, with the session's photos and points imported,
fitted, baked, a head without UVs, a photo whose file went missing."""
import importlib

import pytest

import bpy

from blender_session import EXTENSION_MODULE
from workflow_scene import FOCAL_PX, H, W, run_fit, run_inputs

PANELS = ("main_panel", "photos_panel", "head_panel", "features_panel", "fit_panel", "bake_panel",
          "eigenfaces_panel", "photo_sets_panel", "expressions_panel")


def content():
    return importlib.import_module(f"{EXTENSION_MODULE}.facesynth_addon.panels.content")


def shown(scene):
    """Every panel's items for ``scene``: {panel function name: items}."""
    c = content()
    return {name: getattr(c, name)(scene) for name in PANELS}


def labels(items):
    c = content()
    return [i.text for i, _ in c.walk(items) if isinstance(i, c.Label)]


def props(items):
    c = content()
    return {(i.data, i.name): on for i, on in c.walk(items) if isinstance(i, c.Prop)}


def all_buttons(scene):
    c = content()
    return [b for items in shown(scene).values() for b in c.buttons(items)]


def registered_operators():
    return {getattr(bpy.types, c).bl_idname for c in dir(bpy.types) if c.startswith("FACESYNTH_OT_")}


def test_every_operator_has_a_button_in_some_panel_and_every_button_is_an_operator(project):
    """Over the states an artist goes through (empty scene, inputs in, fitted and baked, a head
    without UVs), the panels offer a button for each registered operator, and no button names
    an operator that is not registered (it would draw as an error)."""
    ids = registered_operators()
    assert "facesynth.import_detector_points" in ids and len(ids) > 10
    bpy.ops.wm.read_homefile(use_empty=True)
    seen = {b[0] for b in all_buttons(bpy.context.scene)}
    scene, head = run_fit(project)
    assert bpy.ops.facesynth.bake_texture(resolution=32) == {"FINISHED"}
    seen |= {b[0] for b in all_buttons(scene)}
    while head.data.uv_layers:
        head.data.uv_layers.remove(head.data.uv_layers[0])
    seen |= {b[0] for b in all_buttons(scene)}
    assert sorted(ids - seen) == []
    assert sorted(seen - ids) == []


def test_the_photos_panel_shows_the_active_photo_and_views_it(project):
    scene, head = run_inputs(project)
    c = content()
    settings = scene.facesynth
    settings.active_photo = 1
    items = c.photos_panel(scene)
    photo = settings.photos[1]
    assert {(photo, "focal_mm"), (photo, "sensor_width_mm"), (photo, "focal_px")} <= set(props(items))
    assert ("facesynth.view_photo", {"index": 1}, True) in c.buttons(items)
    lists = [i for i, _ in c.walk(items) if isinstance(i, c.UIList)]
    assert [(i.list_type, i.prop, i.active_prop) for i in lists] == [("FACESYNTH_UL_photos", "photos", "active_photo")]
    # The plane height is greyed out while the size is automatic, and editable when it is not.
    settings.auto_plane_size = True
    assert props(c.photos_panel(scene))[(settings, "plane_height")] is False
    settings.auto_plane_size = False
    assert props(c.photos_panel(scene))[(settings, "plane_height")] is True
    assert not any("missing" in text for text in labels(items))
    # A list line: the photo's name, size and focal length; no error before a fit.
    assert labels(c.photo_item(photo)) == [photo.name, f"{W}x{H}  f {FOCAL_PX:.0f}px"]


def test_a_photo_whose_file_went_missing_says_so_in_the_panel(project, tmp_path):
    import shutil

    photos = tmp_path / "photos"
    shutil.copytree(project["photos"], photos)
    scene, _ = run_inputs(project)
    photo = scene.facesynth.photos[0]
    photo.image.filepath = str(photos / "front.png")
    scene.facesynth.active_photo = 0
    assert not [t for t in labels(content().photos_panel(scene)) if "missing" in t]
    (photos / "front.png").unlink()
    missing = [t for t in labels(content().photos_panel(scene)) if "missing" in t]
    assert len(missing) == 1 and str(photos / "front.png") in missing[0]


def test_the_head_panel_counts_bindings_and_offers_uvs_only_when_there_are_none(project):
    scene, head = run_inputs(project)
    c = content()
    text = labels(c.head_panel(scene))
    assert any(t.startswith(f"{len(project['landmark_map'])} features bound") and str(len(head.data.vertices)) in t
               for t in text), text
    assert "facesynth.cylindrical_uvs" not in {b[0] for b in c.buttons(c.head_panel(scene))}
    while head.data.uv_layers:
        head.data.uv_layers.remove(head.data.uv_layers[0])
    assert "facesynth.cylindrical_uvs" in {b[0] for b in c.buttons(c.head_panel(scene))}


def test_the_features_panel_lists_features_and_says_how_many_are_unplaced(project):
    scene, head = run_inputs(project)
    c = content()
    settings = scene.facesynth
    settings.active_photo = 0
    photo = settings.photos[0]
    n_features = len(settings.features)
    assert n_features == len(project["landmark_map"]) == len(photo.points)
    assert not [t for t in labels(c.features_panel(scene)) if "not placed" in t]
    for name in ("Studio.Point-01", "Studio.Point-31", "Studio.Point-58"):
        photo.points.remove(photo.points.find(name))
    text = labels(c.features_panel(scene))
    line = [t for t in text if photo.name in t]
    assert len(line) == 1 and "3" in line[0] and str(n_features) in line[0], text
    buttons = c.buttons(c.features_panel(scene))
    assert ("facesynth.load_features", {"browse": True}, True) in buttons
    m = len(settings.photos)
    for name, placed in (("Studio.Point-01", m - 1), ("Studio.Point-09", m)):
        line = labels(c.feature_item(settings, settings.features[name]))
        assert line[0].startswith(name) and line[1] == f"{placed}/{m} photos", line


def test_the_fit_panel_shows_each_photos_error_and_the_worst_features(project):
    scene, head = run_inputs(project)
    c = content()
    settings = scene.facesynth
    assert not [i for i, _ in c.walk(c.fit_panel(scene)) if isinstance(i, c.Group) and i.kind == "box"]
    settings.deform = False
    assert props(c.fit_panel(scene))[(settings, "deform_target")] is False  # greyed out without deform
    settings.deform = True
    assert props(c.fit_panel(scene))[(settings, "deform_target")] is True
    point = settings.photos["front.png"].points["Studio.Point-31"]
    point.co = (point.co[0] + 25.0, point.co[1] - 20.0)  # a slip of the mouse
    assert bpy.ops.facesynth.fit() == {"FINISHED"}
    items = c.fit_panel(scene)
    text = labels(items)
    for photo in settings.photos:
        line = next(t for t in text if t.startswith(photo.name))
        assert f"{photo.rms_px:.2f}" in line
    feature_lines = [t for t in text if t.startswith("Studio.Point-") and "px (" in t]
    assert len(feature_lines) == 5 and feature_lines[0].startswith("Studio.Point-31")  # worst first
    alerts = [i for i, _ in c.walk(items) if isinstance(i, c.Group) and i.alert]
    assert any("Studio.Point-31" in labels(g.items)[0] for g in alerts)  # and drawn in red
    assert any(labels(g.items)[0].startswith("front.png") for g in alerts)
    assert not any(labels(g.items)[0].startswith("left.png") for g in alerts)
    front = settings.photos["front.png"]
    assert labels(c.photo_item(front))[-1] == f"{front.rms_px:.2f}px"


def test_the_bake_panel_names_the_texture_once_baked(project):
    scene, head = run_fit(project)
    c = content()
    reference = "Colour reference: the most frontal photo"  # what the colours are levelled to
    assert labels(c.bake_panel(scene)) == [reference]
    assert bpy.ops.facesynth.bake_texture(resolution=32) == {"FINISHED"}
    assert labels(c.bake_panel(scene)) == [reference, scene.facesynth.texture.name]


def test_the_eigenfaces_panel_asks_for_a_file_only_when_the_source_is_a_file(empty_scene):
    c = content()
    settings = empty_scene.facesynth_eigenfaces
    settings.source = "SELECTED"
    assert (settings, "image_path") not in props(c.eigenfaces_panel(empty_scene))
    settings.source = "FILE"
    assert (settings, "image_path") in props(c.eigenfaces_panel(empty_scene))
    assert not settings.has_result
    assert {b[0] for b in c.buttons(c.eigenfaces_panel(empty_scene))} == {
        "facesynth.eigenfaces_train", "facesynth.eigenfaces_recognize", "facesynth.eigenfaces_show"}


def test_every_item_names_a_real_property_icon_and_layout_argument(project):
    """What draw() will pass to the UILayout, checked against Blender's own RNA description of
    it: each property exists on its data, each icon is one of Blender's, each operator property
    set on a button exists on the operator."""
    c = content()
    label_icons = {i.identifier for i in bpy.types.UILayout.bl_rna.functions["label"].parameters["icon"].enum_items}
    scene, head = run_fit(project)
    assert bpy.ops.facesynth.bake_texture(resolution=32) == {"FINISHED"}
    scene.facesynth.active_photo = scene.facesynth.active_feature = 0
    items = [i for panel in shown(scene).values() for i, _ in c.walk(panel)]
    items += [i for photo in scene.facesynth.photos for i, _ in c.walk(c.photo_item(photo))]
    items += [i for f in scene.facesynth.features for i, _ in c.walk(c.feature_item(scene.facesynth, f))]
    kinds = {type(i).__name__ for i in items}
    assert kinds == {"Label", "Prop", "Search", "Op", "UIList", "Group"}, kinds
    for item in items:
        if isinstance(item, (c.Label, c.Op)):
            assert item.icon in label_icons, item
        if isinstance(item, c.Prop):
            assert item.name in item.data.bl_rna.properties, item
        if isinstance(item, c.Op):
            module, name = item.idname.split(".")
            rna = getattr(getattr(bpy.ops, module), name).get_rna_type()
            assert all(p in rna.properties for p, _ in item.props), item
        if isinstance(item, c.Search):
            assert item.name in item.data.bl_rna.properties, item
            assert item.search_name in item.search_data.bl_rna.properties, item
        if isinstance(item, c.UIList):
            assert hasattr(bpy.types, item.list_type) and item.prop in item.data.bl_rna.properties, item
        if isinstance(item, c.Group):
            assert item.kind in ("row", "column", "box"), item


def test_the_expression_palette_shows_a_slider_and_key_button_per_expression(installed):
    """A head with two expression shape keys: the palette offers each key's value as a slider and
    a button keying that expression; without keys it says there are none."""
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.mesh.primitive_uv_sphere_add()
    head = bpy.context.view_layer.objects.active
    scene = bpy.context.scene
    scene.facesynth.head = head
    c = content()
    assert any(text.startswith("No expression") for text in labels(c.expressions_panel(scene)))
    assert not [p for p in props(c.expressions_panel(scene)) if p[1] == "value"]
    head.shape_key_add(name="Basis")
    for name in ("smile", "jaw_open"):
        head.shape_key_add(name=name, from_mix=False)
    items = c.expressions_panel(scene)
    sliders = {data.name for data, name in props(items) if name == "value"}
    assert sliders == {"smile", "jaw_open"}
    keyed = {p.get("expression") for idname, p, _ in c.buttons(items) if idname == "facesynth.key_expression"}
    assert {"smile", "jaw_open"} <= keyed


def _jpeg_with_exif_from(jpeg, focal_mm, focal_35):
    """A real JPEG (written by Blender) with an EXIF block holding FocalLength and
    FocalLengthIn35mmFilm spliced in after its start marker."""
    from test_workflow import _jpeg_with_exif

    exif = _jpeg_with_exif(focal_mm, focal_35)[2:-2]   # the APP1 segment alone
    return jpeg[:2] + exif + jpeg[2:]


def test_the_photos_panel_says_where_each_focal_length_came_from(empty_scene, tmp_path):
    """EXIF, typed at import, points.json, typed in the panel, or unknown (the fit estimates it):
    the Photos panel names the source of the active photo's focal length (issue 14)."""
    image = bpy.data.images.new("grey", 64, 48)
    image.pixels.foreach_set([0.5] * (64 * 48 * 4))
    image.filepath_raw = str(tmp_path / "plain.jpg")
    image.file_format = "JPEG"
    image.save()
    plain = (tmp_path / "plain.jpg").read_bytes()
    (tmp_path / "exif.jpg").write_bytes(_jpeg_with_exif_from(plain, 4.2, 28))
    (tmp_path / "typed.jpg").write_bytes(plain)
    c = content()

    def focal_line():
        settings = bpy.context.scene.facesynth
        lines = [t for t in labels(c.photos_panel(bpy.context.scene)) if t.startswith("Focal length")]
        return settings.photos[settings.active_photo], lines

    assert bpy.ops.facesynth.import_photos(directory=str(tmp_path), files=[{"name": "exif.jpg"}]) == {"FINISHED"}
    photo, lines = focal_line()
    assert photo.focal_source == "EXIF" and photo.focal_mm == pytest.approx(4.2) and lines == [
        "Focal length: from the photo's EXIF"]
    photo.focal_mm = 5.0                                  # the artist types another value
    assert focal_line()[1] == ["Focal length: typed in this panel"]
    assert bpy.ops.facesynth.import_photos(directory=str(tmp_path), files=[{"name": "plain.jpg"}]) == {"FINISHED"}
    photo, lines = focal_line()
    assert photo.name == "plain.jpg" and photo.focal_source == "NONE"
    assert lines == ["Focal length: unknown: the fit estimates it"]
    assert bpy.ops.facesynth.import_photos(directory=str(tmp_path), files=[{"name": "typed.jpg"}],
                                           focal_mm=35.0) == {"FINISHED"}
    assert focal_line()[1] == ["Focal length: typed at import"]
    points = {"photos": [{"image": "plain.jpg", "width": 64, "height": 48, "focal_px": 80.0,
                          "points": {"nose_tip": [30.0, 20.0]}}]}
    (tmp_path / "points.json").write_text(__import__("json").dumps(points))
    settings = bpy.context.scene.facesynth
    plain_index = [p.name for p in settings.photos].index("plain.jpg")
    assert bpy.ops.facesynth.import_points(filepath=str(tmp_path / "points.json")) == {"FINISHED"}
    assert settings.photos[plain_index].focal_source == "POINTS"
