"""Eigenfaces in a real headless Blender: train from a folder, recognise a file and an image plane,
errors reported, the model path kept through save and reload. No Pillow here: PGM and GIF files
are read by the core's numpy readers, PNG through bpy."""
import importlib
import pathlib
import shutil

import bpy
import numpy as np
import pytest

from blender_session import EXTENSION_MODULE

PEOPLE = ("s1", "s2", "s3")


def _core(name):
    return importlib.import_module(f"{EXTENSION_MODULE}.core.{name}")


def _save_png(grey, path, file_format="PNG"):
    """Write an (H, W) array in [0, 1] as a PNG (or ``file_format``) through Blender."""
    h, w = grey.shape
    image = bpy.data.images.new(path.stem, width=w, height=h, alpha=False)
    rgba = np.ones((h, w, 4), dtype=np.float32)
    rgba[..., :3] = grey[::-1, :, None]
    image.pixels.foreach_set(rgba.reshape(-1))
    image.filepath_raw = str(path)
    image.file_format = file_format
    image.save()
    bpy.data.images.remove(image)


@pytest.fixture(scope="module")
def galleries(shared_data, tmp_path_factory):
    """The same ORL images (1-4 of three people) as a PGM gallery and as a PNG gallery."""
    orl = shared_data("orl_dev")
    root = tmp_path_factory.mktemp("eigenfaces")
    gallery = _core("gallery")
    for person in PEOPLE:
        (root / "pgm" / person).mkdir(parents=True)
        (root / "png" / person).mkdir(parents=True)
        for i in range(1, 5):
            source = orl / person / f"{i}.pgm"
            shutil.copy(source, root / "pgm" / person / f"{i}.pgm")
            _save_png(gallery.read_pnm(source.read_bytes()), root / "png" / person / f"{i}")  # no extension
    return root


def _train(scene, folder, model):
    settings = scene.facesynth_eigenfaces
    settings.gallery_dir = str(folder)
    settings.model_path = str(model)
    return bpy.ops.facesynth.eigenfaces_train("EXEC_DEFAULT")


def test_train_from_a_folder_writes_a_model_the_core_reads(empty_scene, galleries, tmp_path):
    model_path = tmp_path / "model.npz"
    assert _train(empty_scene, galleries / "pgm", model_path) == {"FINISHED"}
    model = _core("eigenfaces").load(model_path)
    assert list(model.labels) == list(PEOPLE)
    assert model.n_train == 12 and model.n_components == 11
    assert np.isfinite(model.face_space_threshold)


def test_png_through_bpy_and_pgm_through_numpy_give_the_same_model(empty_scene, galleries, tmp_path):
    assert _train(empty_scene, galleries / "pgm", tmp_path / "a.npz") == {"FINISHED"}
    assert _train(empty_scene, galleries / "png", tmp_path / "b.npz") == {"FINISHED"}
    ef = _core("eigenfaces")
    a, b = ef.load(tmp_path / "a.npz"), ef.load(tmp_path / "b.npz")
    np.testing.assert_allclose(a.mean, b.mean, atol=1e-4)
    np.testing.assert_allclose(a.eigenvalues, b.eigenvalues, rtol=1e-3)


def test_recognise_a_chosen_file_reports_label_distance_and_top_three(empty_scene, galleries, tmp_path, shared_data):
    assert _train(empty_scene, galleries / "pgm", tmp_path / "m.npz") == {"FINISHED"}
    settings = empty_scene.facesynth_eigenfaces
    settings.source = "FILE"
    for person in PEOPLE:
        settings.image_path = str(shared_data("orl_dev") / person / "5.pgm")    # not in the gallery
        assert bpy.ops.facesynth.eigenfaces_recognize("EXEC_DEFAULT") == {"FINISHED"}
        assert settings.has_result and settings.result_image == "5.pgm"
        assert len(settings.result_top) == 3
        assert settings.result_top[0].name == settings.result_label
        assert settings.result_top[0].distance == pytest.approx(settings.result_distance, rel=1e-6)
        assert settings.result_top[0].distance <= settings.result_top[1].distance <= settings.result_top[2].distance
        assert settings.result_face_space > 0
        assert settings.result_label in PEOPLE
    # How often it is right: test_ten_people_are_recognised_far_above_chance_and_near_plain_eigenfaces.


def test_recognise_the_selected_image_plane(empty_scene, galleries, tmp_path, shared_data):
    assert _train(empty_scene, galleries / "png", tmp_path / "m.npz") == {"FINISHED"}
    gallery = _core("gallery")
    probe = tmp_path / "probe.png"
    _save_png(gallery.read_pnm((shared_data("orl_dev") / "s2" / "6.pgm").read_bytes()), probe)
    image = bpy.data.images.load(str(probe))
    material = bpy.data.materials.new("probe")
    if material.node_tree is None:  # Blender 5.0 makes it already; 4.x on use_nodes
        material.use_nodes = True
    material.node_tree.nodes.new("ShaderNodeTexImage").image = image
    mesh = bpy.data.meshes.new("plane")
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], [], [(0, 1, 2, 3)])
    mesh.materials.append(material)
    obj = bpy.data.objects.new("plane", mesh)
    empty_scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    settings = empty_scene.facesynth_eigenfaces
    settings.source = "SELECTED"
    assert bpy.ops.facesynth.eigenfaces_recognize("EXEC_DEFAULT") == {"FINISHED"}
    assert settings.result_image == image.name
    assert {item.name for item in settings.result_top} <= set(PEOPLE)
    assert settings.result_label == "s2"


def test_errors_are_reported_not_raised_as_tracebacks(empty_scene, tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(RuntimeError, match="empty gallery"):
        _train(empty_scene, tmp_path / "empty", tmp_path / "m.npz")
    (tmp_path / "g" / "alice").mkdir(parents=True)
    (tmp_path / "g" / "alice" / "1.png").write_text("not an image")
    with pytest.raises(RuntimeError, match="1.png"):
        _train(empty_scene, tmp_path / "g", tmp_path / "m.npz")
    assert not (tmp_path / "m.npz").exists()
    not_ours = tmp_path / "other.npz"
    np.savez(not_ours, weights=np.ones(2))
    settings = empty_scene.facesynth_eigenfaces
    settings.model_path = str(not_ours)
    settings.source = "FILE"
    settings.image_path = str(not_ours)
    with pytest.raises(RuntimeError, match="not a FaceSynth eigenfaces model"):
        bpy.ops.facesynth.eigenfaces_recognize("EXEC_DEFAULT")
    settings.source = "SELECTED"
    settings.model_path = ""
    with pytest.raises(RuntimeError, match="No model"):
        bpy.ops.facesynth.eigenfaces_recognize("EXEC_DEFAULT")


def test_model_path_survives_save_and_reload_and_show_makes_images(empty_scene, galleries, tmp_path):
    model = tmp_path / "kept.npz"
    assert _train(empty_scene, galleries / "pgm", model) == {"FINISHED"}
    blend = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    bpy.ops.wm.read_homefile(use_empty=True)
    assert bpy.context.scene.facesynth_eigenfaces.model_path == ""
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    settings = bpy.context.scene.facesynth_eigenfaces
    assert bpy.path.abspath(settings.model_path) == str(model)
    assert bpy.ops.facesynth.eigenfaces_show("EXEC_DEFAULT", count=5) == {"FINISHED"}
    grid = bpy.data.images["FaceSynth Eigenfaces"]
    assert tuple(grid.size) == (4 * 92 + 3 * 2, 2 * 112 + 2)
    assert "FaceSynth Eigenvalue Spectrum" in bpy.data.images


def test_gif_gallery_without_extensions_trains_in_blender(empty_scene, shared_data, tmp_path):
    """Yale's GIFs (which Blender cannot load) as an expression gallery: labels are expressions."""
    yale = shared_data("yale_dev")
    for condition in ("happy", "sleepy"):
        (tmp_path / "g" / condition).mkdir(parents=True)
        for subject in ("subject02", "subject03"):
            shutil.copy(yale / f"{subject}.{condition}", tmp_path / "g" / condition / subject)
    assert _train(empty_scene, tmp_path / "g", tmp_path / "m.npz") == {"FINISHED"}
    model = _core("eigenfaces").load(tmp_path / "m.npz")
    assert list(model.labels) == ["happy", "sleepy"]
    assert model.preprocessing.size == (128, 97)


def test_a_jpeg_file_is_turned_as_its_exif_orientation_says(empty_scene, tmp_path):
    """Blender ignores EXIF orientation; the add-on applies it, as Pillow does on the command line."""
    import struct

    service = importlib.import_module(f"{EXTENSION_MODULE}.facesynth_addon.services.eigenfaces")
    h, w = 12, 20
    grey = np.tile(np.linspace(0.1, 0.9, w), (h, 1))
    grey[:3] = 0.0                                   # a dark band along the top
    _save_png(grey, tmp_path / "plain.jpg", "JPEG")
    jpeg = (tmp_path / "plain.jpg").read_bytes()
    tiff = b"II*\x00" + struct.pack("<I", 8) + struct.pack("<H", 1) + struct.pack("<HHIHH", 0x0112, 3, 1, 6, 0) \
        + struct.pack("<I", 0)
    app1 = b"Exif\x00\x00" + tiff
    (tmp_path / "turned.jpg").write_bytes(jpeg[:2] + b"\xff\xe1" + struct.pack(">H", len(app1) + 2) + app1 + jpeg[2:])
    plain = service.read_image_file(tmp_path / "plain.jpg")
    turned = service.read_image_file(tmp_path / "turned.jpg")
    assert plain.shape[:2] == (h, w) and turned.shape[:2] == (w, h)
    np.testing.assert_allclose(turned, np.rot90(plain, k=-1), atol=1e-6)
    assert turned[:, -3:].mean() < 0.05 < turned[:, :-3].mean()   # the top band is now on the right


def test_undo_restores_the_scene_before_training_and_recognition(empty_scene, galleries, tmp_path, shared_data):
    settings = empty_scene.facesynth_eigenfaces
    settings.gallery_dir = str(galleries / "pgm")
    bpy.ops.ed.undo_push(message="start")
    assert bpy.ops.facesynth.eigenfaces_train("EXEC_DEFAULT", True) == {"FINISHED"}
    settings = bpy.context.scene.facesynth_eigenfaces
    assert settings.model_path                      # training filled in the default model path
    bpy.ops.ed.undo()
    settings = bpy.context.scene.facesynth_eigenfaces
    assert settings.model_path == "" and settings.gallery_dir == str(galleries / "pgm")
    bpy.ops.ed.redo()
    settings = bpy.context.scene.facesynth_eigenfaces
    settings.source = "FILE"
    settings.image_path = str(shared_data("orl_dev") / "s1" / "5.pgm")
    bpy.ops.ed.undo_push(message="before recognise")
    assert bpy.ops.facesynth.eigenfaces_recognize("EXEC_DEFAULT", True) == {"FINISHED"}
    assert bpy.context.scene.facesynth_eigenfaces.has_result
    bpy.ops.ed.undo()
    assert not bpy.context.scene.facesynth_eigenfaces.has_result


def _png16(grey, path):
    """Write an (H, W) array in [0, 1] as a 16-bit grey PNG (standard library only)."""
    import struct
    import zlib

    h, w = grey.shape
    levels = np.round(np.clip(grey, 0, 1) * 65535).astype(">u2")
    raw = b"".join(b"\x00" + row.tobytes() for row in levels)
    chunk = lambda kind, data: (struct.pack(">I", len(data)) + kind + data  # noqa: E731
                                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 16, 0, 0, 0, 0))
                     + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def test_a_16_bit_png_gives_the_files_levels_as_pillow_does(empty_scene, galleries, tmp_path, shared_data):
    """Blender linearises 16-bit PNGs (float buffers); the add-on encodes them back, so the
    vectors are those of the same picture as an 8-bit PGM (and of Pillow on the command line)."""
    service = importlib.import_module(f"{EXTENSION_MODULE}.facesynth_addon.services.eigenfaces")
    grey = _core("gallery").read_pnm((shared_data("orl_dev") / "s1" / "5.pgm").read_bytes())
    _png16(grey, tmp_path / "deep.png")
    pixels = service.read_image_file(tmp_path / "deep.png")
    assert pixels.shape[:2] == grey.shape
    np.testing.assert_allclose(_core("eigenfaces").to_grey(pixels), grey, atol=1e-3)
    assert _train(empty_scene, galleries / "pgm", tmp_path / "m.npz") == {"FINISHED"}
    settings = empty_scene.facesynth_eigenfaces
    settings.source = "FILE"
    distances = []
    for name in ("deep.png", "5.pgm"):
        settings.image_path = str(tmp_path / name) if name == "deep.png" else str(shared_data("orl_dev") / "s1" / name)
        assert bpy.ops.facesynth.eigenfaces_recognize("EXEC_DEFAULT") == {"FINISHED"}
        distances.append((settings.result_label, settings.result_distance, settings.result_face_space))
    assert distances[0][0] == distances[1][0]
    np.testing.assert_allclose(distances[0][1:], distances[1][1:], rtol=1e-3)


def test_recognise_a_photo_plane_made_by_import_photos(empty_scene, galleries, tmp_path, shared_data):
    """The workflow's own image planes (facesynth.import_photos) are what 'selected' reads."""
    assert _train(empty_scene, galleries / "png", tmp_path / "m.npz") == {"FINISHED"}
    photos = tmp_path / "photos"
    photos.mkdir()
    for person in ("s3", "s1"):
        _save_png(_core("gallery").read_pnm((shared_data("orl_dev") / person / "7.pgm").read_bytes()),
                  photos / f"{person}.png")
    assert bpy.ops.facesynth.import_photos(directory=str(photos), files=[{"name": "s3.png"}, {"name": "s1.png"}]) \
        == {"FINISHED"}
    settings = empty_scene.facesynth_eigenfaces
    settings.source = "SELECTED"
    for photo in empty_scene.facesynth.photos:
        bpy.context.view_layer.objects.active = photo.plane
        assert bpy.ops.facesynth.eigenfaces_recognize("EXEC_DEFAULT") == {"FINISHED"}
        assert settings.result_image == photo.image.name
        assert settings.result_label == pathlib.Path(photo.image.filepath).stem


def read_pgm(path):
    """A binary PGM (P5, 8-bit) read here, not by the core: (H, W) floats in [0, 1]."""
    data = path.read_bytes()
    fields, pos = [], 0
    while len(fields) < 4:  # magic, width, height, maxval; '#' comments to the end of the line
        while data[pos:pos + 1].isspace():
            pos += 1
        if data[pos:pos + 1] == b"#":
            pos = data.index(b"\n", pos) + 1
            continue
        end = pos
        while not data[end:end + 1].isspace():
            end += 1
        fields.append(data[pos:end])
        pos = end
    assert fields[0] == b"P5" and int(fields[3]) == 255
    w, h = int(fields[1]), int(fields[2])
    return np.frombuffer(data[pos + 1:pos + 1 + w * h], dtype=np.uint8).reshape(h, w) / 255.0


def plain_pca_nearest(train, labels, probes, k):
    """Turk and Pentland's eigenfaces in a few lines of numpy: the k leading principal
    directions of the training images, each probe given the label of the nearest training
    image in face space."""
    X = np.array([t.reshape(-1) for t in train])
    mean = X.mean(axis=0)
    _, _, Vt = np.linalg.svd(X - mean, full_matrices=False)
    basis = Vt[:k]
    W = (X - mean) @ basis.T
    out = []
    for p in probes:
        w = (p.reshape(-1) - mean) @ basis.T
        out.append(labels[int(np.argmin(np.linalg.norm(W - w, axis=1)))])
    return out


def test_ten_people_are_recognised_far_above_chance_and_near_plain_eigenfaces(empty_scene, shared_data, tmp_path):
    """All ten ORL people of the shared subset, images 1-4 each as the gallery, images 5-10 as
    probes (60; chance is 1 in 10), through the operators, next to plain eigenfaces written out
    here (numpy PCA with the model's number of components, nearest training image) on the same
    split as the reference."""
    orl = shared_data("orl_dev")
    people = sorted((p.name for p in orl.iterdir() if p.is_dir()), key=lambda n: int(n[1:]))
    assert len(people) == 10
    for person in people:
        (tmp_path / "g" / person).mkdir(parents=True)
        for i in range(1, 5):
            shutil.copy(orl / person / f"{i}.pgm", tmp_path / "g" / person / f"{i}.pgm")
    assert _train(empty_scene, tmp_path / "g", tmp_path / "m.npz") == {"FINISHED"}
    model = _core("eigenfaces").load(tmp_path / "m.npz")
    settings = empty_scene.facesynth_eigenfaces
    settings.source = "FILE"
    probes = [(person, orl / person / f"{i}.pgm") for person in people for i in range(5, 11)]
    got = []
    for person, path in probes:
        settings.image_path = str(path)
        assert bpy.ops.facesynth.eigenfaces_recognize("EXEC_DEFAULT") == {"FINISHED"}
        got.append(settings.result_label)
    truth = [person for person, _ in probes]
    right = sum(g == t for g, t in zip(got, truth))
    train = [read_pgm(orl / person / f"{i}.pgm") for person in people for i in range(1, 5)]
    labels = [person for person in people for _ in range(1, 5)]
    plain = plain_pca_nearest(train, labels, [read_pgm(p) for _, p in probes], model.n_components)
    right_plain = sum(g == t for g, t in zip(plain, truth))
    # Measured: the add-on 56 of 60 (its default per-image normalisation), plain eigenfaces 59
    # of 60 (issue 10, item 6, is about that gap); at most 1.5x the add-on's 4 misses allowed.
    assert 60 - right <= 6, (right, right_plain)
    assert 60 - right_plain <= 2, right_plain  # the reference itself works on this split
    assert len(set(got)) == 10  # every person is recognised somewhere, not one label for all


def test_a_cut_jpeg_a_blank_image_and_a_single_image_gallery_are_reported(empty_scene, galleries, tmp_path, shared_data):
    import warnings

    # A JPEG cut short: Blender's reader loads it with grey rows; the add-on refuses it, as the
    # command line's Pillow does, and writes no model.
    gallery = tmp_path / "g"
    shutil.copytree(galleries / "png", gallery)
    grey = _core("gallery").read_pnm((galleries / "pgm" / "s1" / "1.pgm").read_bytes())
    _save_png(grey, tmp_path / "whole.jpg", "JPEG")
    data = (tmp_path / "whole.jpg").read_bytes()
    (gallery / "s2" / "cut.jpg").write_bytes(data[:len(data) // 2])
    with pytest.raises(RuntimeError, match=r"cut\.jpg: cannot read as an image \(the JPEG file is truncated\)"):
        _train(empty_scene, gallery, tmp_path / "m.npz")
    assert not (tmp_path / "m.npz").exists()
    # A gallery of one image is named in the message (the command line's words).
    (tmp_path / "one" / "alice").mkdir(parents=True)
    shutil.copy(galleries / "pgm" / "s1" / "1.pgm", tmp_path / "one" / "alice" / "1.pgm")
    with pytest.raises(RuntimeError, match=r"one: .*two images"):
        _train(empty_scene, tmp_path / "one", tmp_path / "m.npz")
    # A blank image is no face: unknown. (Five people, 12 eigenfaces: mid-grey passed both
    # thresholds, as grey levels 104 to 132 did.)
    for person in ("s1", "s2", "s3", "s4", "s5"):
        (tmp_path / "five" / person).mkdir(parents=True)
        for i in range(1, 5):
            shutil.copy(shared_data("orl_dev") / person / f"{i}.pgm", tmp_path / "five" / person / f"{i}.pgm")
    settings = empty_scene.facesynth_eigenfaces
    settings.components = 12
    assert _train(empty_scene, tmp_path / "five", tmp_path / "m.npz") == {"FINISHED"}
    _save_png(np.full((112, 92), 0.5), tmp_path / "blank.png")
    settings.source, settings.image_path = "FILE", str(tmp_path / "blank.png")
    assert bpy.ops.facesynth.eigenfaces_recognize("EXEC_DEFAULT") == {"FINISHED"}
    assert settings.has_result and not settings.result_known
    # Paths relative to the .blend are the paths' own kind: no warning when one is set.
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "scene.blend"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        settings.gallery_dir = "//g"
        settings.model_path = "//m.npz"
        settings.image_path = "//blank.png"
