"""Eigenfaces galleries on disk (``../shared/FORMATS.md``, "Eigenfaces galleries").

A gallery is a folder with one subfolder per person: the subfolder's name is the label, and it
holds that person's images, any file Pillow opens, recognised by its content and not its name
(PGM, PNG, JPEG, GIF, with or without an extension). Names are taken in natural order (``2``
before ``10``); hidden files (a leading ``.``) are skipped, and so are the files an operating
system leaves in folders of pictures (``Thumbs.db``, ``desktop.ini``: ``SYSTEM_FILES``) and files
at the gallery's top level (a README, checksums), except the optional eye-point file.

Optional eye points: ``eyes.json`` in the gallery folder (or a file given with ``--eyes``) maps an image's path relative to the
gallery (with ``/``) to its two eye points in pixel coordinates (FORMATS.md image coordinates:
origin at the top-left corner, the centre of the top-left pixel at (0.5, 0.5)), in either order::

    {"s1/1.pgm": [[30.5, 45.0], [62.0, 44.5]]}

Images that are not listed are cropped and resized instead of aligned.

:func:`list_gallery` and :func:`read_eyes` need nothing but the standard library, so that the
Blender add-on can use them and load the pixels through ``bpy``; :func:`read_image` and
:func:`read_gallery` import Pillow (lazily), for the command line. :func:`read_pnm` and
:func:`read_gif` read PGM/PPM and GIF with numpy alone (Blender reads neither).
"""
import json
import pathlib
import re
import warnings
from dataclasses import dataclass

import numpy as np

from .errors import InputError, report_progress

EYES_FILE = "eyes.json"


def natural_key(name):
    """Sort key that orders digit runs by value: ``2`` before ``10``, case-insensitively.

    >>> sorted(["10.pgm", "2.pgm", "1.pgm"], key=natural_key)
    ['1.pgm', '2.pgm', '10.pgm']
    """
    return [(0, int(part), part) if part.isdigit() else (1, 0, part.lower())
            for part in re.split(r"(\d+)", name) if part]


@dataclass
class GalleryEntry:
    label: str
    path: pathlib.Path
    key: str            # the path relative to the gallery, with "/" (the eyes.json key)


#: What Windows writes into a folder of pictures (thumbnail cache, folder settings), lower-cased:
#: not a face, and not the artist's to delete before training.
SYSTEM_FILES = frozenset({"thumbs.db", "ehthumbs.db", "desktop.ini"})


def _is_image_candidate(path):
    return path.is_file() and not path.name.startswith(".") and path.name.lower() not in SYSTEM_FILES


def list_gallery(folder):
    """The gallery's (label, path) entries in natural order, without reading any image.

    Raises
    ------
    InputError
        When the folder does not exist, has no person subfolder, or a person has no file.
    """
    folder = pathlib.Path(folder)
    if not folder.is_dir():
        raise InputError("no such gallery folder", source=str(folder))
    people = sorted((p for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".")),
                    key=lambda p: natural_key(p.name))
    if not people:
        raise InputError("empty gallery: expected one subfolder per person, each holding that "
                         "person's images", source=str(folder))
    entries = []
    for person in people:
        files = sorted((f for f in person.iterdir() if _is_image_candidate(f)),
                       key=lambda f: natural_key(f.name))
        if not files:
            raise InputError(f"person '{person.name}' has no images", source=str(person))
        entries.extend(GalleryEntry(person.name, f, f"{person.name}/{f.name}") for f in files)
    return entries


def parse_eyes(data, source=EYES_FILE):
    """Validate eyes.json content -> {relative path: (2, 2) array}."""
    if not isinstance(data, dict):
        raise InputError(f"expected an object mapping image paths to [[x, y], [x, y]], got {type(data).__name__}",
                         source=source)
    eyes = {}
    for key, value in data.items():
        ok = (isinstance(value, list) and len(value) == 2
              and all(isinstance(p, list) and len(p) == 2 for p in value)
              and all(isinstance(c, (int, float)) and not isinstance(c, bool) for p in value for c in p))
        if ok:
            array = np.asarray(value, dtype=np.float64)
            ok = bool(np.all(np.isfinite(array))) and np.linalg.norm(array[1] - array[0]) > 0
        if not ok:
            raise InputError(f"{key}: expected [[x, y], [x, y]], two distinct eye points of finite numbers, "
                             f"got {json.dumps(value)[:60]}", source=source)
        eyes[str(key).replace("\\", "/")] = array
    return eyes


def read_eyes(path):
    """Read an eyes.json file (see the module docstring); InputError naming the file if bad."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise InputError("no such eye-point file", source=str(path))
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise InputError(f"cannot read ({error.strerror or error})", source=str(path)) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise InputError(f"not valid JSON ({error})", source=str(path)) from None
    return parse_eyes(data, source=path.name)


def gallery_eyes(folder, entries, eyes_path=None):
    """The eye points of the gallery's entries: a list with a (2, 2) array or None per entry.

    ``eyes_path`` defaults to the gallery's own eyes.json. Returns None when there is none (a
    given ``eyes_path`` must exist). Keys naming no image are warned about.
    """
    path = pathlib.Path(eyes_path) if eyes_path else pathlib.Path(folder) / EYES_FILE
    if not eyes_path and not path.is_file():
        return None
    eyes = read_eyes(path)
    keys = {entry.key for entry in entries}
    unknown = sorted(set(eyes) - keys)
    if unknown:
        warnings.warn(f"{path}: {len(unknown)} entries name no gallery image, e.g. {unknown[0]!r}")
    return [eyes.get(entry.key) for entry in entries]


_PNM_MAGIC = {b"P2": (1, False), b"P5": (1, True), b"P3": (3, False), b"P6": (3, True)}


def is_pnm(head):
    return head[:2] in _PNM_MAGIC and len(head) > 2 and head[2:3].isspace()


def read_pnm(data, source="image"):
    """Decode PGM/PPM bytes (P2, P5, P3, P6; 8 or 16 bits) -> float64 array in [0, 1], numpy only.

    (H, W) for PGM, (H, W, 3) for PPM. InputError for a truncated or malformed file.
    """
    magic = data[:2]
    if magic not in _PNM_MAGIC:
        raise InputError("not a PGM/PPM file", source=source)
    channels, binary = _PNM_MAGIC[magic]
    fields, pos = [], 2
    while len(fields) < 3:
        while pos < len(data) and data[pos:pos + 1].isspace():
            pos += 1
        if data[pos:pos + 1] == b"#":
            while pos < len(data) and data[pos:pos + 1] not in (b"\n", b"\r"):
                pos += 1
            continue
        start = pos
        while pos < len(data) and data[pos:pos + 1].isdigit():
            pos += 1
        if start == pos:
            raise InputError("malformed PGM/PPM header", source=source)
        fields.append(int(data[start:pos]))
    width, height, maxval = fields
    if width < 1 or height < 1 or not 0 < maxval < 65536:
        raise InputError(f"bad PGM/PPM header {width} x {height}, maxval {maxval}", source=source)
    count = width * height * channels
    if binary:
        dtype = np.dtype(">u2") if maxval > 255 else np.dtype("u1")
        body = data[pos + 1:pos + 1 + count * dtype.itemsize]
        if len(body) < count * dtype.itemsize:
            raise InputError("truncated PGM/PPM file", source=source)
        values = np.frombuffer(body, dtype=dtype).astype(np.float64)
    else:
        try:
            values = np.array([int(token) for token in data[pos:].split()[:count]], dtype=np.float64)
        except ValueError:
            raise InputError("malformed PGM/PPM pixel values", source=source) from None
        if values.size < count:
            raise InputError("truncated PGM/PPM file", source=source)
    shape = (height, width) if channels == 1 else (height, width, 3)
    return values.reshape(shape) / maxval


def is_gif(head):
    return head[:6] in (b"GIF87a", b"GIF89a")


def _lzw_decode(data, min_code_size, count):
    """GIF's variable-width LZW (codes up to 12 bits, least significant bit first)."""
    clear, end = 1 << min_code_size, (1 << min_code_size) + 1
    out = bytearray()
    table = [bytes([i]) for i in range(clear)] + [b"", b""]
    width, previous = min_code_size + 1, None
    buffer = nbits = 0
    stream = iter(data)
    while len(out) < count:
        while nbits < width:
            byte = next(stream, None)
            if byte is None:
                return bytes(out)
            buffer |= byte << nbits
            nbits += 8
        code = buffer & ((1 << width) - 1)
        buffer >>= width
        nbits -= width
        if code == clear:
            table = table[:end + 1]
            width, previous = min_code_size + 1, None
            continue
        if code == end:
            break
        if code < len(table):
            entry = table[code]
            if previous is not None:
                table.append(previous + entry[:1])
        elif code == len(table) and previous is not None:
            entry = previous + previous[:1]
            table.append(entry)
        else:
            raise ValueError("corrupt LZW data")
        out += entry
        previous = entry
        if len(table) == (1 << width) and width < 12:
            width += 1
    return bytes(out)


def read_gif(data, source="image"):
    """Decode the first frame of a GIF (87a/89a) -> float64 in [0, 1], numpy and Python only.

    (H, W) when the palette is grey (as in the Yale faces), else (H, W, 3). Blender cannot read
    GIF; this lets the add-on use such galleries. InputError for a malformed file.
    """
    try:
        if not is_gif(data):
            raise ValueError("not a GIF file")
        flags = data[10]
        pos = 13
        palette = None
        if flags & 0x80:
            size = 3 << ((flags & 7) + 1)
            palette = np.frombuffer(data[pos:pos + size], dtype=np.uint8).reshape(-1, 3)
            pos += size
        while True:
            block = data[pos]
            if block == 0x21:                      # extension: label, then sub-blocks
                pos += 2
                while data[pos]:
                    pos += data[pos] + 1
                pos += 1
            elif block == 0x2C:                    # image descriptor
                w = int.from_bytes(data[pos + 5:pos + 7], "little")
                h = int.from_bytes(data[pos + 7:pos + 9], "little")
                packed = data[pos + 9]
                pos += 10
                if packed & 0x80:
                    size = 3 << ((packed & 7) + 1)
                    palette = np.frombuffer(data[pos:pos + size], dtype=np.uint8).reshape(-1, 3)
                    pos += size
                min_code_size = data[pos]
                pos += 1
                chunks = []
                while data[pos]:
                    chunks.append(data[pos + 1:pos + 1 + data[pos]])
                    pos += data[pos] + 1
                indices = _lzw_decode(b"".join(chunks), min_code_size, w * h)
                if len(indices) < w * h:
                    raise ValueError("truncated image data")
                index = np.frombuffer(indices[:w * h], dtype=np.uint8).reshape(h, w)
                if packed & 0x40:                  # interlaced: rows stored in four passes
                    order = np.concatenate([np.arange(0, h, 8), np.arange(4, h, 8),
                                            np.arange(2, h, 4), np.arange(1, h, 2)])
                    deinterlaced = np.empty_like(index)
                    deinterlaced[order] = index
                    index = deinterlaced
                break
            else:
                raise ValueError("no image in the file")
    except (IndexError, ValueError) as error:
        raise InputError(f"cannot read as a GIF ({error})", source=source) from None
    if palette is None:
        palette = np.repeat(np.arange(256, dtype=np.uint8)[:, None], 3, axis=1)
    if index.max() >= len(palette):
        palette = np.vstack([palette, np.zeros((256 - len(palette), 3), np.uint8)])
    rgb = palette[index].astype(np.float64) / 255.0
    if np.array_equal(rgb[..., 0], rgb[..., 1]) and np.array_equal(rgb[..., 0], rgb[..., 2]):
        return rgb[..., 0].copy()
    return rgb


def exif_orientation(data):
    """The EXIF Orientation (tag 0x0112, 1-8) of JPEG bytes; 1 when there is none.

    Standard library only, so that the add-on can show files the way the command line (Pillow's
    ``ImageOps.exif_transpose``) does; Blender itself ignores the tag.
    """
    import struct

    if data[:2] != b"\xff\xd8":
        return 1
    i = 2
    while i + 4 <= len(data) and data[i] == 0xFF:
        marker = data[i + 1]
        length = struct.unpack(">H", data[i + 2:i + 4])[0]
        if marker == 0xE1 and data[i + 4:i + 10] == b"Exif\x00\x00":
            tiff = data[i + 10:i + 2 + length]
            if tiff[:2] not in (b"II", b"MM") or len(tiff) < 8:
                return 1
            end = "<" if tiff[:2] == b"II" else ">"
            ifd = struct.unpack(end + "I", tiff[4:8])[0]
            if ifd + 2 > len(tiff):
                return 1
            count = struct.unpack(end + "H", tiff[ifd:ifd + 2])[0]
            for k in range(count):
                entry = tiff[ifd + 2 + 12 * k: ifd + 14 + 12 * k]
                if len(entry) < 12:
                    break
                tag, kind = struct.unpack(end + "HH", entry[:4])
                if tag == 0x0112 and kind == 3:
                    value = struct.unpack(end + "H", entry[8:10])[0]
                    return value if 1 <= value <= 8 else 1
            return 1
        if marker in (0xDA, 0xD9):
            return 1
        i += 2 + length
    return 1


def apply_orientation(array, orientation):
    """Turn an (H, W[, C]) array stored with EXIF ``orientation`` into the image as displayed."""
    a = np.asarray(array)
    ops = {
        1: lambda x: x,
        2: lambda x: x[:, ::-1],                      # mirrored left-right
        3: lambda x: x[::-1, ::-1],                   # rotated 180
        4: lambda x: x[::-1],                         # mirrored top-bottom
        5: lambda x: x.swapaxes(0, 1),                # transposed
        6: lambda x: np.rot90(x, k=-1),               # stored rotated: turn 90 degrees clockwise
        7: lambda x: x[::-1, ::-1].swapaxes(0, 1),    # transversed
        8: lambda x: np.rot90(x, k=1),                # turn 90 degrees anticlockwise
    }
    return np.ascontiguousarray(ops.get(int(orientation), ops[1])(a))


def check_finite(array, source):
    """``array`` itself, or InputError naming ``source`` when a pixel is NaN or infinite (a float
    TIFF or EXR can hold them; the distances would be NaN, and JSON has no NaN)."""
    if not np.all(np.isfinite(array)):
        bad = int(np.count_nonzero(~np.isfinite(array)))
        raise InputError(f"{bad} pixel value{'s' if bad != 1 else ''} not finite (NaN or infinity)", source=source)
    return array


def jpeg_truncated(data):
    """Whether ``data``, a JPEG file's bytes, stops before its image ends.

    Pillow refuses such a file; Blender's reader loads it with the missing rows grey and only a
    console message. A JPEG's image data follows its last start-of-scan marker (FF DA) and ends
    with the end-of-image marker (FF D9); entropy-coded data holds neither (an FF there is
    followed by 00 or a restart marker). A thumbnail in the EXIF block has its own pair, before
    the main image's scan. So the file is cut short when no FF D9 follows the last FF DA.
    """
    if data[:2] != b"\xff\xd8":
        return False
    return data.rfind(b"\xff\xd9") < data.rfind(b"\xff\xda")


def read_image(path):
    """Read an image file with Pillow (by content, EXIF orientation applied) -> float64 in [0, 1].

    Grey images come back (H, W); colour ones (H, W, 3) (alpha dropped, palettes expanded).
    The first frame of an animation is used. InputError naming the file if it is no image.
    """
    from PIL import Image, ImageOps, UnidentifiedImageError

    try:
        with Image.open(path) as image:
            image.seek(0)
            image = ImageOps.exif_transpose(image)
            if image.mode in ("I;16", "I;16B", "I;16L", "I"):
                array = np.asarray(image, dtype=np.float64)
                scale = 65535.0 if image.mode.startswith("I;16") or array.max() > 255 else 255.0
                return array / scale
            if image.mode == "F":
                return check_finite(np.asarray(image, dtype=np.float64), str(path))
            if image.mode in ("1", "L", "LA", "La"):
                return np.asarray(image.convert("L"), dtype=np.float64) / 255.0
            rgb = np.asarray(image.convert("RGB"), dtype=np.float64) / 255.0
            if image.mode == "P" and np.array_equal(rgb[..., 0], rgb[..., 1]) and np.array_equal(rgb[..., 0], rgb[..., 2]):
                return rgb[..., 0].copy()      # a grey palette (GIFs such as Yale's)
            return rgb
    except FileNotFoundError:
        raise InputError("no such image file", source=str(path)) from None
    except UnidentifiedImageError:
        raise InputError("cannot read as an image (not a format Pillow knows)", source=str(path)) from None
    except (OSError, ValueError, SyntaxError) as error:
        raise InputError(f"cannot read as an image ({error})", source=str(path)) from None


@dataclass
class Gallery:
    """A gallery read from disk: images (each (H, W) or (H, W, 3), [0, 1]), labels, paths, eyes."""

    images: list
    labels: list
    entries: list
    eyes: list          # None, or per image a (2, 2) array or None

    @property
    def paths(self):
        return [entry.path for entry in self.entries]


def read_gallery(folder, progress=None, eyes_path=None):
    """Read a whole gallery with Pillow (see the module docstring). InputError on any bad file."""
    entries = list_gallery(folder)
    eyes = gallery_eyes(folder, entries, eyes_path)
    images = []
    for i, entry in enumerate(entries):
        images.append(read_image(entry.path))
        if i % 16 == 0 or i == len(entries) - 1:
            report_progress(progress, (i + 1) / len(entries), "reading the gallery")
    return Gallery(images, [entry.label for entry in entries], entries, eyes)


def train_gallery(folder, read=read_image, *, eyes_path=None, size=None, intensity="none",
                  gate_intensity="zscore", components=None, variance=None, percentile=None, progress=None):
    """Train an eigenfaces model on the gallery ``folder``: the command line's and the add-on's
    one way (``python -m core eigenfaces train``, Eigenfaces > Train).

    Parameters
    ----------
    folder : the gallery (module docstring)
    read : path -> (H, W) or (H, W, 3) array in [0, 1]; :func:`read_image` (Pillow) by default,
        the add-on's reader in Blender
    eyes_path, size, intensity, gate_intensity, components, variance, percentile :
        as ``core.eigenfaces.Preprocessing`` and ``core.eigenfaces.train`` take them; ``size``
        None is the first image's (``default_size``), ``eyes_path`` None ``folder/eyes.json``
        when it is there

    Returns
    -------
    (model, aligned): the ``core.eigenfaces.EigenfaceModel`` and how many images were aligned
    by their eye points. Warnings (``warnings.warn``) say what makes the model's answers weak:
    eye points for only some images, one person only, and each person's images alike to the
    pixel (the leave-one-out thresholds are then zero, and every new image unknown).
    InputError names the file, or the gallery when the problem is the gallery as a whole (a
    single image, say).
    """
    import dataclasses

    from . import eigenfaces as ef

    entries = list_gallery(folder)
    eyes = gallery_eyes(folder, entries, eyes_path)
    spec, vectors = None, []
    for i, entry in enumerate(entries):
        image = read(entry.path)
        if spec is None:
            grey = ef.to_grey(image)
            spec = ef.Preprocessing(size=size or ef.default_size(grey.shape[1], grey.shape[0]),
                                    intensity=intensity, gate_intensity=gate_intensity)
        try:
            vectors.append(ef.preprocess(image, spec, None if eyes is None else eyes[i]))
        except ValueError as error:
            raise InputError(f"cannot preprocess ({error})", source=str(entry.path)) from None
        if i % 16 == 0 or i == len(entries) - 1:
            report_progress(progress, 0.5 * (i + 1) / len(entries), "reading the gallery")
    aligned = sum(e is not None for e in eyes) if eyes else 0
    if 0 < aligned < len(entries):
        warnings.warn(f"eye points are given for {aligned} of {len(entries)} images; the others are cropped and resized")
    if aligned:
        spec = dataclasses.replace(spec, alignment="eyes")
    X, labels = np.stack(vectors), [entry.label for entry in entries]
    try:
        model = ef.train(X, labels, spec, components=components, variance=variance,
                         percentile=ef.DEFAULT_PERCENTILE if percentile is None else percentile,
                         progress=None if progress is None else lambda f, text: progress(0.5 + 0.5 * f, text))
    except InputError as error:
        if error.source is not None:
            raise
        raise InputError(str(error), source=str(folder)) from None   # e.g. a single image: name the gallery
    if len(model.labels) == 1:
        warnings.warn(f"one person only ('{model.labels[0]}'): recognition can only say whether a face is close to "
                      "them, and other people's faces close to them are taken for them")
    if model.heldout_face_space is not None and model.distance_thresholds["mean-l2"] <= 1e-6 * model.spread:
        warnings.warn("each person's images are alike to the pixel (the distance threshold is "
                      f"{model.distance_thresholds['mean-l2']:.3g}): any image not in the gallery will be unknown")
    return model, aligned
