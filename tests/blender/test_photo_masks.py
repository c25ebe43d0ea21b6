"""Issue 15 in real headless bpy: per-photo masks and the colour reference of the Bake step.

The photographed person of ``workflow_scene`` (three Cycles photos of a two-colour emission
checker, black background) fitted with the generic head; the expression person of
``expression_scene`` for the expression sessions. The independent truths are the checker's two
known colours (``CHECKER``, what the photos show where nothing was changed) and the known gains
this test multiplies photos by; masks are painted here by writing pixels (``foreach_set``: a
brush stroke needs a window), which is what a stroke leaves in the image.
"""
import numpy as np
import pytest

import bpy

import expression_scene as es
from pixel_values import linear, srgb
from workflow_scene import CHECKER, H, W, addon, run_fit

#: Known per-channel exposure / white balance changes (linear light).
GAINS = np.array([1.45, 1.0, 0.62])
#: The "hand": a block of one photo (rows, columns of the photo as displayed), over the cheek and
#: nose of the frontal photo.
HAND = (slice(190, 290), slice(130, 215))
GREEN = np.array([0.0, 1.0, 0.0])


def pixels(image):
    """(height, width, 4) float pixels, top row first (Blender stores the bottom row first)."""
    data = np.empty(image.size[0] * image.size[1] * 4, dtype=np.float32)
    image.pixels.foreach_get(data)
    return data.reshape(image.size[1], image.size[0], 4)[::-1].copy()


def set_pixels(image, rgba_top_first):
    image.pixels.foreach_set(np.ascontiguousarray(np.asarray(rgba_top_first, np.float32)[::-1]).reshape(-1))
    image.update()


def scale_exposure(image, gains):
    """Multiply an sRGB photo's linear colours by per-channel ``gains`` (a camera's exposure and
    white balance), in Blender's own pixels."""
    rgba = pixels(image)
    rgba[..., :3] = srgb(linear(rgba[..., :3]) * gains)
    set_pixels(image, rgba)


def texture_rgb(scene):
    return pixels(scene.facesynth.photo_set.texture)[..., :3]


def near(rgb, colours, tolerance=0.06):
    """(n, len(colours)) bool: texels within ``tolerance`` (sRGB) of each colour."""
    return np.linalg.norm(np.asarray(rgb).reshape(-1, 1, 3) - np.asarray(colours)[None], axis=2) < tolerance


def greenish(rgb):
    """(n,) bool: texels whose green exceeds red and blue by 0.1 (the checker's colours are
    0.17 and 0.19 below; the hand's green 1 above)."""
    rgb = np.asarray(rgb).reshape(-1, 3)
    return rgb[:, 1] - np.maximum(rgb[:, 0], rgb[:, 2]) > 0.1


def bake(size=128, **kwargs):
    assert bpy.ops.facesynth.bake_texture(resolution=size, **kwargs) == {"FINISHED"}


# -- masks ------------------------------------------------------------------------------------

def test_a_masked_hand_is_not_baked_the_other_photos_give_its_colour(project):
    """A "hand" (flat green) over the frontal photo's cheek: baked as it is, green texels appear;
    with a mask painted black over it (New Mask, then the pixels a stroke leaves), no texel is
    green and those texels show the checker's colours again, from the side photos."""
    scene, head = run_fit(project)
    settings = scene.facesynth
    bake()
    clean = texture_rgb(scene)
    front = settings.photos["front.png"]
    rgba = pixels(front.image)
    rgba[HAND[0], HAND[1], :3] = GREEN
    set_pixels(front.image, rgba)
    bake()
    green = greenish(texture_rgb(scene))
    # Measured: 461 greenish texels of 128^2 with the hand baked in (the photo selection already
    # avoids the frontal photo where the others disagree with it, but not everywhere).
    assert green.sum() > 300, green.sum()
    settings.active_photo = list(settings.photos).index(front)
    assert bpy.ops.facesynth.new_photo_mask() == {"FINISHED"}
    mask = front.mask
    assert mask is not None and tuple(mask.size) == (W, H) and mask.packed_file is not None
    assert np.all(pixels(mask) == 1.0)  # white: the whole photo is used until painted
    painted_mask = pixels(mask)
    painted_mask[HAND[0], HAND[1], :3] = 0.0
    set_pixels(mask, painted_mask)
    bake()
    masked = texture_rgb(scene)
    assert greenish(masked).sum() == 0
    # Where the hand was baked in, the masked bake shows the checker as the other photos see it.
    # Measured over those texels: 74.6 % within 0.06 of a checker colour (the clean bake: 85.5 %;
    # the rest are the squares' edges), colour 0.0039 (one 8-bit step) from the clean bake's in
    # the median, 0.073 at the 90th percentile (edges of squares from another photo).
    checker = near(masked.reshape(-1, 3)[green], srgb(np.array(CHECKER))).any(axis=1)
    difference = np.linalg.norm(masked.reshape(-1, 3)[green] - clean.reshape(-1, 3)[green], axis=1)
    assert 1.0 - checker.mean() < 1.5 * 0.254, checker.mean()
    assert np.median(difference) < 0.01 and np.percentile(difference, 90) < 1.5 * 0.073, \
        (np.median(difference), np.percentile(difference, 90))


def test_a_mask_from_a_file_bad_masks_and_undo(project, tmp_path):
    scene, head = run_fit(project)
    active = scene.facesynth.active_photo  # an index: RNA references do not survive undo

    def photo():
        return bpy.context.scene.facesynth.photos[active]

    # A mask file of the photo's size: black on the left half.
    image = bpy.data.images.new("mask file", W, H, alpha=False)
    rgba = np.ones((H, W, 4), np.float32)
    rgba[:, : W // 2, :3] = 0.0
    set_pixels(image, rgba)
    image.filepath_raw = str(tmp_path / "mask.png")
    image.file_format = "PNG"
    image.save()
    bpy.data.images.remove(image)
    images_before = {i.name for i in bpy.data.images}
    bpy.ops.ed.undo_push(message="before the mask")
    assert bpy.ops.facesynth.load_photo_mask("EXEC_DEFAULT", True, filepath=str(tmp_path / "mask.png")) == {"FINISHED"}
    usable = addon("facesynth_addon.services.masks").usable(photo())
    assert usable.shape == (H, W) and not usable[:, : W // 2].any() and usable[:, W // 2:].all()
    assert photo().mask.packed_file is None  # a link to the file (pack=False)
    bpy.ops.ed.undo()
    assert photo().mask is None
    # Bad input: another size, a file that is no image; nothing is set, no image is left behind.
    small = bpy.data.images.new("small", 40, 30, alpha=False)
    small.filepath_raw = str(tmp_path / "small.png")
    small.file_format = "PNG"
    small.save()
    bpy.data.images.remove(small)
    with pytest.raises(RuntimeError, match=r"small\.png: the mask is 40 x 30 pixels but the photo .* is 384 x 480"):
        bpy.ops.facesynth.load_photo_mask(filepath=str(tmp_path / "small.png"))
    (tmp_path / "broken.png").write_text("not a picture")
    with pytest.raises(RuntimeError, match=r"broken\.png: cannot read the mask"):
        bpy.ops.facesynth.load_photo_mask(filepath=str(tmp_path / "broken.png"))
    assert photo().mask is None
    assert {i.name for i in bpy.data.images} - images_before == set()
    # A mask picked in the panel's Mask field that is not the photo's size: Bake refuses it.
    photo().mask = bpy.data.images.new("wrong size", 50, 50)
    with pytest.raises(RuntimeError, match=r"its mask wrong size is 50 x 50 pixels but the photo is 384 x 480"):
        bpy.ops.facesynth.bake_texture(resolution=32)
    assert bpy.context.scene.facesynth.texture is None


def test_new_and_remove_mask_are_undoable(project):
    scene, head = run_fit(project)
    active = scene.facesynth.active_photo

    def photo():
        return bpy.context.scene.facesynth.photos[active]

    bpy.ops.ed.undo_push(message="fitted")
    assert bpy.ops.facesynth.new_photo_mask("EXEC_DEFAULT", True) == {"FINISHED"}
    name = photo().mask.name
    assert name == f"FaceSynth Head neutral Mask {photo().name}"
    bpy.ops.ed.undo()
    assert photo().mask is None and name not in bpy.data.images
    bpy.ops.ed.redo()
    assert photo().mask.name == name
    assert bpy.ops.facesynth.remove_photo_mask("EXEC_DEFAULT", True) == {"FINISHED"}
    assert photo().mask is None
    bpy.ops.ed.undo()
    assert photo().mask.name == name
    # ``index`` picks another photo than the active one, for each operator
    photos = bpy.context.scene.facesynth.photos
    other = (active + 1) % len(photos)
    assert photos[other].mask is None
    assert bpy.ops.facesynth.new_photo_mask(index=other) == {"FINISHED"}
    assert photos[other].mask is not None and photo().mask.name == name
    assert bpy.ops.facesynth.remove_photo_mask(index=other) == {"FINISHED"}
    assert photos[other].mask is None and photo().mask.name == name


def test_painted_and_file_masks_survive_save_and_reload(project, tmp_path):
    scene, head = run_fit(project)
    settings = scene.facesynth
    settings.active_photo = 0
    assert bpy.ops.facesynth.new_photo_mask() == {"FINISHED"}
    painted = pixels(settings.photos[0].mask)
    painted[HAND[0], HAND[1], :3] = 0.0  # painted after New Mask packed it: only in memory
    set_pixels(settings.photos[0].mask, painted)
    settings.photos[0].mask_is_silhouette = True
    # photo 1: a mask file, linked (kept as a path relative to the .blend)
    blend = tmp_path / "masks.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    file_mask = bpy.data.images.new("file mask", W, H, alpha=False)
    rgba = np.ones((H, W, 4), np.float32)
    rgba[:100, :, :3] = 0.0
    set_pixels(file_mask, rgba)
    file_mask.filepath_raw = str(tmp_path / "hair.png")
    file_mask.file_format = "PNG"
    file_mask.save()
    bpy.data.images.remove(file_mask)
    settings.active_photo = 1
    assert bpy.ops.facesynth.load_photo_mask(filepath=str(tmp_path / "hair.png")) == {"FINISHED"}
    assert settings.photos[1].mask.filepath == "//hair.png"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    masks = addon("facesynth_addon.services.masks")
    photos = bpy.context.scene.facesynth.photos
    first, second = masks.usable(photos[0]), masks.usable(photos[1])
    expected = np.ones((H, W), bool)
    expected[HAND] = False
    assert np.array_equal(first, expected)  # the painted mask, packed on save
    assert photos[0].mask.packed_file is not None and photos[0].mask_is_silhouette
    assert not second[:100].any() and second[100:].all() and photos[1].mask.packed_file is None
    assert photos[2].mask is None


def test_masks_leave_their_regions_out_of_refine_to_photos(project):
    """Refine to Photos needs two photos seeing a vertex: with the left and right photos masked
    out entirely, only the frontal one is left anywhere, so nothing would move: the refinement
    says so and writes no key (it used to write one of zeros); without masks the photos move the
    surface (test_refine_to_photos)."""
    scene, head = run_fit(project)
    settings = scene.facesynth
    for index in (1, 2):
        settings.active_photo = index
        assert bpy.ops.facesynth.new_photo_mask() == {"FINISHED"}
        black = np.zeros((H, W, 4), np.float32)
        black[..., 3] = 1.0
        set_pixels(settings.photos[index].mask, black)
    with pytest.raises(RuntimeError, match="masks leave no vertex that two photos see: nothing was changed"):
        bpy.ops.facesynth.refine_to_photos(levels=1)
    assert "FaceSynth Refined" not in head.data.shape_keys.key_blocks


def _outline_distance(scene, head, vertices, photo, foreground, rim=None):
    """Per vertex (head-local ``vertices``) the distance in pixels from its projection through
    the photo's Blender camera (``world_to_camera_view``) to the nearest border pixel centre of
    the photo's true ``foreground``; and, unless given, the outline vertices: their normal at
    most 0.15 from perpendicular to the camera, and within 12 px of that border."""
    from workflow_scene import blender_pixels, to_world

    inner = foreground.copy()
    inner[1:-1, 1:-1] &= (foreground[:-2, 1:-1] & foreground[2:, 1:-1] & foreground[1:-1, :-2]
                          & foreground[1:-1, 2:])
    ys, xs = np.nonzero(foreground & ~inner)
    border = np.column_stack([xs, ys]) + 0.5
    world = to_world(head, vertices)
    P = blender_pixels(scene, photo.camera, world, W, H)
    distance = np.array([np.sqrt(((border - p) ** 2).sum(axis=1)).min() for p in P])
    if rim is None:
        head_service = addon("facesynth_addon.services.head")
        N = addon("core.texture").vertex_normals(vertices, head_service.triangles(head.data)[0])
        N = N @ np.array(head.matrix_world)[:3, :3].T
        N /= np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-12)
        to_camera = np.array(photo.camera.matrix_world.translation) - world
        to_camera /= np.linalg.norm(to_camera, axis=1, keepdims=True)
        rim = (np.abs((N * to_camera).sum(axis=1)) < 0.15) & (distance < 12.0)
    return distance, rim


def test_masks_that_outline_the_head_pull_the_refined_outline_onto_them(project):
    """Masks of the head's true outline in each photo (its pixels against the black
    background), "Mask Outlines the Head" on: Refine to Photos pulls the head's outline vertices
    onto the photos' outlines, closer than the photos' colours alone bring them."""
    scene, head = run_fit(project)
    settings = scene.facesynth
    keys = head.data.shape_keys.key_blocks

    def key(name):
        data = np.empty(len(keys[name].data) * 3, dtype=np.float32)
        keys[name].data.foreach_get("co", data)
        return data.reshape(-1, 3).astype(np.float64)

    foregrounds = [pixels(photo.image)[..., :3].sum(axis=-1) > 0.02 for photo in settings.photos]
    fit = key("FaceSynth Fit")
    assert bpy.ops.facesynth.refine_to_photos() == {"FINISHED"}
    colours_only = fit + key("FaceSynth Refined") - key("Basis")
    for index, photo in enumerate(settings.photos):
        settings.active_photo = index
        assert bpy.ops.facesynth.new_photo_mask() == {"FINISHED"}
        mask = np.ones((H, W, 4), np.float32)
        mask[..., :3] = foregrounds[index][..., None]
        set_pixels(photo.mask, mask)
        photo.mask_is_silhouette = True
    assert bpy.ops.facesynth.refine_to_photos() == {"FINISHED"}
    outlined = fit + key("FaceSynth Refined") - key("Basis")
    medians = {"fit": [], "colours": [], "outlines": []}
    for photo, foreground in zip(settings.photos, foregrounds):
        distance, rim = _outline_distance(scene, head, fit, photo, foreground)
        assert rim.sum() > 500
        medians["fit"].append(np.median(distance[rim]))
        for name, vertices in (("colours", colours_only), ("outlines", outlined)):
            medians[name].append(np.median(_outline_distance(scene, head, vertices, photo, foreground, rim)[0][rim]))
    mean = {name: float(np.mean(values)) for name, values in medians.items()}
    # Measured (pixels, the mean over the three photos of the median over the outline vertices):
    # the fit 3.85, refined from the colours 3.46, with the outlines 2.35 (0.68 of the colours';
    # front 0.97, the sides 3.6 and 2.4: their outlines are the ears and the back of the head).
    assert mean["outlines"] < 0.85 * mean["colours"] and mean["colours"] <= mean["fit"], mean


# -- the colour reference ---------------------------------------------------------------------

def test_a_photo_with_another_exposure_is_levelled_to_the_reference(project):
    """The left photo's exposure and white balance scaled by known gains: baked with Level
    Colours (the default, reference the most frontal photo), the texture shows the checker's
    true colours; without, the left photo's texels are off; with the left photo as the colour
    reference (the Bake panel's Colour Reference), the texture takes its colours: the checker
    times the gains."""
    scene, head = run_fit(project)
    settings = scene.facesynth
    scale_exposure(settings.photos["left.png"].image, GAINS)
    truth = srgb(np.array(CHECKER))
    scaled = srgb(np.array(CHECKER) * GAINS)
    bake()
    levelled = near(texture_rgb(scene), truth).any(axis=1).mean()
    settings.bake_level_colours = False
    bake()
    raw = texture_rgb(scene)
    unlevelled = near(raw, truth).any(axis=1).mean()
    left_coloured = near(raw, scaled).any(axis=1).mean()
    settings.bake_level_colours = True
    settings.photo_set.colour_reference = "left.png"
    bake()
    to_left = near(texture_rgb(scene), scaled).any(axis=1).mean()
    to_left_truth = near(texture_rgb(scene), truth).any(axis=1).mean()
    # Measured shares of the 128^2 texels near a checker colour (0.06): levelled 0.836, not
    # levelled 0.481 (and 0.362 near the left photo's colours), levelled to the left photo 0.849
    # near its colours and 0.027 near the true ones. Held at 1.5x the share that is off.
    assert levelled > 1.0 - 1.5 * (1.0 - 0.836), levelled
    assert unlevelled < 0.6 and left_coloured > 0.362 / 1.5, (unlevelled, left_coloured)
    assert to_left > 1.0 - 1.5 * (1.0 - 0.849) and to_left_truth < 1.5 * 0.027, (to_left, to_left_truth)
    settings.photo_set.colour_reference = "nobody.png"
    with pytest.raises(RuntimeError, match="Colour reference 'nobody.png' is not a fitted photo of set neutral"):
        bake(32)


MEASURED_TO_FRONT = 0.851


def test_by_default_the_colours_follow_the_most_frontal_photo(project):
    """The default reference is the most frontal photo: scale the FRONT photo's exposure and the
    whole texture, the side photos' texels too, takes the front's colours."""
    scene, head = run_fit(project)
    settings = scene.facesynth
    assert settings.photo_set.colour_reference == ""  # the default: the most frontal
    scale_exposure(settings.photos["front.png"].image, GAINS)
    bake()
    rgb = texture_rgb(scene)
    to_front = near(rgb, srgb(np.array(CHECKER) * GAINS)).any(axis=1).mean()
    to_truth = near(rgb, srgb(np.array(CHECKER))).any(axis=1).mean()
    # Measured shares of the 128^2 texels near a checker colour (0.06): near the front's scaled
    # colours 0.851, near the true ones 0.027 (a reference taken from a side photo gives the reverse)
    assert to_front > 1.0 - 1.5 * (1.0 - MEASURED_TO_FRONT) and to_truth < 1.5 * 0.027, (to_front, to_truth)


@pytest.mark.shared_data
def test_an_expression_session_with_another_exposure_is_levelled_to_the_neutral(expression_project):
    """The smile session's three photos all with another exposure (the session's): its bake is
    levelled to the neutral's texture (the neutral's reference photo's colours), so it shows the
    checker's true colours; levelled to one of its own photos instead, the session's colours."""
    scene, head = es.fitted_person(expression_project, expressions=("smile",))
    assert bpy.ops.facesynth.set_active_photo_set(name="neutral") == {"FINISHED"}
    bake()
    neutral = scene.facesynth.photo_set
    assert neutral.coverage is not None and neutral.coverage.colorspace_settings.name == "Non-Color"
    assert bpy.ops.facesynth.set_active_photo_set(name="smile") == {"FINISHED"}
    smile = scene.facesynth.photo_set
    for photo in smile.photos:
        scale_exposure(photo.image, GAINS)
    truth = srgb(np.array(CHECKER))
    scaled = srgb(np.array(CHECKER) * GAINS)
    bake()
    content = addon("facesynth_addon.panels.content")
    line = content.colour_reference_line(head.facesynth, smile).text
    assert line == "Colour reference: the neutral's texture (FaceSynth Head neutral Texture)"
    seen = pixels(smile.coverage)[..., 0].reshape(-1) > 0.5
    to_neutral = near(texture_rgb(scene).reshape(-1, 3)[seen], truth).any(axis=1).mean()
    smile.colour_reference = "front.png"
    bake()
    own = texture_rgb(scene).reshape(-1, 3)[seen]
    own_truth, own_scaled = near(own, truth).any(axis=1).mean(), near(own, scaled).any(axis=1).mean()
    # Measured over the texels the smile's bake saw (near a checker colour, 0.06): levelled to the
    # neutral 0.943 near the true colours; levelled to its own front photo 0.013 near the true
    # and 0.948 near the session's. Held at 1.5x the share that is off.
    assert to_neutral > 1.0 - 1.5 * (1.0 - 0.943), to_neutral
    assert own_truth < 1.5 * 0.013 and own_scaled > 1.0 - 1.5 * (1.0 - 0.948), (own_truth, own_scaled)


def test_the_panels_show_the_mask_and_the_colour_reference(project):
    scene, head = run_fit(project)
    content = addon("facesynth_addon.panels.content")
    photos = content.photos_panel(scene)
    buttons = {b[0] for b in content.buttons(photos)}
    assert {"facesynth.load_photo_mask", "facesynth.new_photo_mask", "facesynth.remove_photo_mask"} <= buttons
    bake_items = content.bake_panel(scene)
    searches = [i for i, _ in content.walk(bake_items) if isinstance(i, content.Search)]
    assert [(s.name, s.search_name) for s in searches] == [("colour_reference", "photos")]
    texts = [i.text for i, _ in content.walk(bake_items) if isinstance(i, content.Label)]
    assert "Colour reference: the most frontal photo" in texts
    photo = scene.facesynth.photos[scene.facesynth.active_photo]
    photo.mask = bpy.data.images.new("too small", 10, 10)
    texts = [i.text for i, _ in content.walk(content.photos_panel(scene)) if isinstance(i, content.Label)]
    assert any("its mask too small is 10 x 10 pixels" in t for t in texts), texts


def test_masks_that_leave_nothing_refuse_bake_and_refine_and_change_nothing(project):
    # "Baked a 256 px texture (0% covered)" replaced the good texture with an empty one, and
    # Refine wrote an all-zero key.
    scene, head = run_fit(project)
    settings = scene.facesynth
    bake(32)
    texture = settings.photo_set.texture
    before = pixels(texture)
    for index, photo in enumerate(settings.photos):
        settings.active_photo = index
        assert bpy.ops.facesynth.new_photo_mask() == {"FINISHED"}
        black = pixels(photo.mask)
        black[..., :3] = 0.0
        set_pixels(photo.mask, black)
    with pytest.raises(RuntimeError, match="masks leave none of the head: nothing was baked"):
        bake(32)
    assert settings.photo_set.texture == texture and np.array_equal(pixels(texture), before)
    with pytest.raises(RuntimeError, match="masks leave no vertex that two photos see: nothing was changed"):
        bpy.ops.facesynth.refine_to_photos()
    assert "FaceSynth Refined" not in head.data.shape_keys.key_blocks


def test_removing_the_colour_reference_photo_clears_the_reference(project):
    scene, head = run_fit(project)
    settings = scene.facesynth
    settings.photo_set.colour_reference = "left.png"
    settings.active_photo = list(settings.photos).index(settings.photos["left.png"])
    assert bpy.ops.facesynth.remove_photo() == {"FINISHED"}
    assert settings.photo_set.colour_reference == ""
    bake(32)   # (used to fail: "Colour reference 'left.png' is not a fitted photo of set neutral")


def test_a_mask_operator_given_a_photo_index_that_is_not_there_names_it(project):
    # ("No active photo to give a mask", with an active photo there)
    scene, head = run_fit(project)
    with pytest.raises(RuntimeError, match="No photo 7: there are 3"):
        bpy.ops.facesynth.new_photo_mask(index=7)
    with pytest.raises(RuntimeError, match="No photo 7: there are 3"):
        bpy.ops.facesynth.load_photo_mask(index=7, filepath="/nonexistent.png")
