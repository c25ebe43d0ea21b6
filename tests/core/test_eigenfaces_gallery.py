"""Eigenfaces galleries on disk (core.gallery): natural order, content-sniffed formats, errors."""
import json
import shutil

import numpy as np
import pytest
from PIL import Image

from core import gallery
from core.errors import InputError


def _save(path, array, fmt):
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(array).save(path, format=fmt)


def test_natural_order_and_labels_from_subfolders(tmp_path):
    rng = np.random.default_rng(0)
    for person in ("s10", "s2"):
        for name in ("10", "2", "1"):
            _save(tmp_path / person / name, (rng.random((6, 5)) * 255).astype(np.uint8), "PNG")
    (tmp_path / "README").write_text("not a person\n")
    (tmp_path / "s2" / ".hidden").write_text("skipped\n")
    (tmp_path / "s2" / "Thumbs.db").write_bytes(b"\xd0\xcf\x11\xe0 Windows' thumbnail cache")   # skipped too
    (tmp_path / "s10" / "desktop.ini").write_text("[.ShellClassInfo]\n")
    entries = gallery.list_gallery(tmp_path)
    assert [e.key for e in entries] == ["s2/1", "s2/2", "s2/10", "s10/1", "s10/2", "s10/10"]
    read = gallery.read_gallery(tmp_path)
    assert read.labels == ["s2"] * 3 + ["s10"] * 3
    assert read.images[0].shape == (6, 5)


def test_formats_are_recognised_by_content_not_name(tmp_path):
    grey = (np.arange(30).reshape(5, 6) * 8).astype(np.uint8)
    colour = np.stack([grey, grey // 2, 255 - grey], axis=2)
    _save(tmp_path / "p" / "a.jpg", grey, "PNG")            # a PNG named .jpg
    _save(tmp_path / "p" / "b", grey, "GIF")                # a GIF without extension
    _save(tmp_path / "p" / "c.png", colour, "PPM")          # a PPM named .png
    _save(tmp_path / "p" / "d", grey, "PPM")                # a PGM
    read = gallery.read_gallery(tmp_path)
    np.testing.assert_allclose(read.images[0], grey / 255.0)
    np.testing.assert_allclose(read.images[1], grey / 255.0, atol=1 / 255)
    assert read.images[2].shape == (5, 6, 3)
    np.testing.assert_allclose(read.images[3], grey / 255.0)


def test_read_pnm_matches_pillow_on_8_and_16_bit_files(tmp_path):
    rng = np.random.default_rng(1)
    grey = (rng.random((7, 9)) * 255).astype(np.uint8)
    _save(tmp_path / "g.pgm", grey, "PPM")
    np.testing.assert_allclose(gallery.read_pnm((tmp_path / "g.pgm").read_bytes()), grey / 255.0)
    deep = (rng.random((4, 3)) * 65535).astype(np.uint16)
    header = b"P5\n# a comment\n3 4\n65535\n"
    data = header + deep.astype(">u2").tobytes()
    np.testing.assert_allclose(gallery.read_pnm(data), deep / 65535.0)
    ascii_pgm = b"P2\n2 2\n4\n0 1\n2 4\n"
    np.testing.assert_allclose(gallery.read_pnm(ascii_pgm), [[0, 0.25], [0.5, 1.0]])
    with pytest.raises(InputError, match="truncated"):
        gallery.read_pnm(data[:-5], source="cut.pgm")


def test_read_pnm_reads_the_orl_files_like_pillow(shared_data):
    path = shared_data("orl_dev") / "s1" / "1.pgm"
    ours = gallery.read_pnm(path.read_bytes())
    np.testing.assert_array_equal(ours, gallery.read_image(path))
    assert ours.shape == (112, 92)


def test_empty_gallery_person_without_images_and_unreadable_image(tmp_path):
    (tmp_path / "g").mkdir()
    (tmp_path / "g" / "notes.txt").write_text("no people here\n")
    with pytest.raises(InputError, match="empty gallery"):
        gallery.list_gallery(tmp_path / "g")
    (tmp_path / "g" / "alice").mkdir()
    with pytest.raises(InputError, match="'alice' has no images"):
        gallery.list_gallery(tmp_path / "g")
    (tmp_path / "g" / "alice" / "1.png").write_text("not really a png\n")
    with pytest.raises(InputError) as info:
        gallery.read_gallery(tmp_path / "g")
    assert "1.png" in str(info.value) and "cannot read as an image" in str(info.value)
    with pytest.raises(InputError, match="no such gallery"):
        gallery.list_gallery(tmp_path / "absent")


def test_eyes_json_is_validated_with_the_offending_key(tmp_path):
    _save(tmp_path / "p" / "1.png", np.zeros((4, 4), np.uint8), "PNG")
    (tmp_path / "eyes.json").write_text(json.dumps({"p/1.png": [[1, 2], [3]]}))
    with pytest.raises(InputError) as info:
        gallery.read_gallery(tmp_path)
    assert "eyes.json" in str(info.value) and "p/1.png" in str(info.value)
    (tmp_path / "eyes.json").write_text(json.dumps({"p/1.png": [[1, 2], [3, 2]], "q/9.png": [[0, 0], [1, 1]]}))
    with pytest.warns(UserWarning, match="name no gallery image"):
        read = gallery.read_gallery(tmp_path)
    np.testing.assert_array_equal(read.eyes[0], [[1, 2], [3, 2]])
    (tmp_path / "eyes.json").write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        gallery.read_gallery(tmp_path)


def test_yale_gifs_without_extension_form_an_expression_gallery(shared_data, tmp_path):
    """One person's expressions as classes: the real GIFs, no extension, sniffed by content."""
    yale = shared_data("yale_dev")
    for subject in ("subject02", "subject03"):
        for condition in ("happy", "sad"):
            target = tmp_path / condition / subject
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(yale / f"{subject}.{condition}", target)
    read = gallery.read_gallery(tmp_path)
    assert read.labels == ["happy", "happy", "sad", "sad"]
    assert read.images[0].shape == (243, 320)
    assert 0.0 <= read.images[0].min() < read.images[0].max() <= 1.0


@pytest.mark.parametrize("colour", [False, True])
@pytest.mark.parametrize("interlace", [False, True])
def test_read_gif_matches_pillow(tmp_path, colour, interlace):
    rng = np.random.default_rng(3)
    array = (rng.random((23, 31, 3) if colour else (23, 31)) * 255).astype(np.uint8)
    path = tmp_path / "t.gif"
    Image.fromarray(array).save(path, interlace=interlace)
    np.testing.assert_array_equal(gallery.read_gif(path.read_bytes()), gallery.read_image(path))
    with pytest.raises(InputError, match="cannot read as a GIF"):
        gallery.read_gif(path.read_bytes()[:40], source="cut.gif")


def test_read_gif_reads_a_yale_face_like_pillow(shared_data):
    path = shared_data("yale_dev") / "subject03.sad"
    np.testing.assert_array_equal(gallery.read_gif(path.read_bytes()), gallery.read_image(path))


def test_damaged_pgm_and_gif_files_raise_only_input_errors(tmp_path):
    """The numpy readers (what Blender uses) meet corrupt files with InputError, never a crash."""
    rng = np.random.default_rng(11)
    grey = (rng.random((9, 7)) * 255).astype(np.uint8)
    _save(tmp_path / "f.gif", grey, "GIF")
    _save(tmp_path / "f.pgm", grey, "PPM")
    sources = [(tmp_path / "f.gif").read_bytes(), (tmp_path / "f.pgm").read_bytes(), b"P2\n2 2\n4\n0 1\n2 4\n"]
    for data in sources:
        for _ in range(300):
            damaged = bytearray(data)
            for _ in range(int(rng.integers(1, 4))):
                where = int(rng.integers(len(damaged) + 1))
                choice = rng.integers(3)
                if choice == 0 and where < len(damaged):
                    damaged[where] = int(rng.integers(256))
                elif choice == 1:
                    del damaged[where:]
                else:
                    damaged.insert(where, int(rng.integers(256)))
            damaged = bytes(damaged)
            try:
                if gallery.is_gif(damaged[:6]):
                    out = gallery.read_gif(damaged)
                elif gallery.is_pnm(damaged[:3]):
                    out = gallery.read_pnm(damaged)
                else:
                    continue
            except InputError:
                continue
            assert out.ndim in (2, 3) and np.all(np.isfinite(out))


@pytest.mark.parametrize("orientation", range(1, 9))
def test_exif_orientation_without_pillow_matches_pillows_transpose(tmp_path, orientation):
    import io

    from PIL import ImageOps

    rng = np.random.default_rng(orientation)
    image = Image.fromarray((rng.random((12, 20, 3)) * 255).astype(np.uint8))
    exif = image.getexif()
    exif[0x0112] = orientation
    buffer = io.BytesIO()
    image.save(buffer, "JPEG", exif=exif.tobytes(), quality=95)
    data = buffer.getvalue()
    assert gallery.exif_orientation(data) == orientation
    stored = np.asarray(Image.open(io.BytesIO(data)))
    shown = np.asarray(ImageOps.exif_transpose(Image.open(io.BytesIO(data))))
    np.testing.assert_array_equal(gallery.apply_orientation(stored, orientation), shown)
    path = tmp_path / "photo.jpg"
    path.write_bytes(data)
    assert gallery.read_image(path).shape[:2] == shown.shape[:2]


def test_exif_orientation_is_1_for_files_without_it():
    assert gallery.exif_orientation(b"P5\n1 1\n255\n\x00") == 1
    assert gallery.exif_orientation(b"\xff\xd8\xff\xd9") == 1


@pytest.mark.parametrize("progressive", [False, True], ids=["baseline", "progressive"])
def test_a_jpeg_cut_short_is_told_from_a_whole_one_even_with_a_thumbnail_inside(tmp_path, progressive):
    # Pillow refuses a cut JPEG (the independent truth here); Blender's reader loads one with grey rows.
    rng = np.random.default_rng(3)
    picture = Image.fromarray((rng.random((64, 80, 3)) * 255).astype(np.uint8))
    thumb = tmp_path / "thumb.jpg"
    picture.resize((16, 12)).save(thumb)
    whole = tmp_path / "whole.jpg"
    picture.save(whole, progressive=progressive, quality=90)
    data = whole.read_bytes()
    # An APP1 block holding a whole JPEG (as an EXIF thumbnail does), with its own scan and end marker.
    block = b"Exif\x00\x00" + thumb.read_bytes()
    data = data[:2] + b"\xff\xe1" + (len(block) + 2).to_bytes(2, "big") + block + data[2:]
    assert not gallery.jpeg_truncated(data)
    for keep in (0.9, 0.6):
        cut = data[:int(len(data) * keep)]
        (tmp_path / "cut.jpg").write_bytes(cut)
        with pytest.raises(OSError):
            with Image.open(tmp_path / "cut.jpg") as image:
                image.load()
        assert gallery.jpeg_truncated(cut)
    assert not gallery.jpeg_truncated(b"\x89PNG\r\n\x1a\n")
