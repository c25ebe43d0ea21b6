"""Photos as Blender images and image planes.

An image plane is a mesh rectangle with the photo's aspect ratio, ``plane_height`` tall, in
its object's local XY plane: local (x, y) maps to the photo's pixel

    u = (x / w + 1/2) * width,    v = (1/2 - y / h) * height

(FORMATS.md pixel convention: origin top-left, y down), w = h * width / height. The object is
stood upright facing -Y (the front view) and the planes are set side by side.
"""
import os

import bpy
import numpy as np

from .. import strings
from .collections import ensure_collection

COLLECTION = "FaceSynth Photos"


class PhotoError(ValueError):
    """A photo that cannot be used; the message is for the artist."""


def load_image(path, pack=False, reuse=True):
    """Load ``path`` as a Blender image, or raise PhotoError if it is not an image. ``reuse``:
    an image already loaded from the same file is returned (False: always a new image, so that
    another head's or set's photo of the same file is not shared)."""
    path = os.path.abspath(path)
    if not os.path.isfile(path):
        raise PhotoError(strings.PHOTO_NO_FILE.format(path=path))
    try:
        image = bpy.data.images.load(path, check_existing=reuse)
    except RuntimeError as error:
        raise PhotoError(strings.PHOTO_NOT_IMAGE.format(name=os.path.basename(path)) + f" ({error})") from None
    width, height = image.size
    if width == 0 or height == 0:
        bpy.data.images.remove(image)
        raise PhotoError(strings.PHOTO_NOT_IMAGE.format(name=os.path.basename(path)))
    upright = _upright(image, path)
    if upright is not None:
        return upright
    if bpy.data.filepath and not image.library:
        # Relative to the .blend, as Blender's file browser stores it (and as masks are): photos
        # imported after the first save stayed absolute, lost once the project folder moved.
        try:
            image.filepath_raw = bpy.path.relpath(path)
        except ValueError:  # another drive (Windows): keep it absolute
            pass
    if pack and not image.packed_file:
        image.pack()
    return image


def _upright(image, path):
    """Blender ignores a JPEG's EXIF orientation; FORMATS.md's pixels are the photo as
    displayed. A photo stored turned or mirrored becomes a packed upright copy (named after the
    file, which the original keeps as its ``filepath`` for reference); None if it is upright."""
    from ...core.gallery import apply_orientation, exif_orientation

    try:
        with open(path, "rb") as handle:
            orientation = exif_orientation(handle.read(256 * 1024))
    except OSError:
        return None
    if orientation == 1:
        return None
    pixels = apply_orientation(image_pixels(image), orientation)
    name = image.name
    bpy.data.images.remove(image)
    upright = bpy.data.images.new(name, pixels.shape[1], pixels.shape[0], alpha=True)
    set_image_pixels(upright, pixels)
    upright.filepath_raw = path
    upright.pack()
    upright["facesynth_exif_orientation"] = int(orientation)
    return upright


def image_is_available(image):
    """True when the image's pixels can be read (packed, or its file is on disk)."""
    if image is None:
        return False
    if image.packed_file:
        return True
    path = bpy.path.abspath(image.filepath, library=image.library)
    return os.path.isfile(path)


def image_pixels(image):
    """The image's pixels as an (H, W, 4) float32 array, top row first (Blender stores rows
    bottom-up). Values are as Blender holds them: sRGB-encoded for byte images."""
    width, height = image.size
    data = np.empty(width * height * image.channels, dtype=np.float32)
    image.pixels.foreach_get(data)
    data = data.reshape(height, width, image.channels)[::-1]
    if image.channels == 4:
        return np.ascontiguousarray(data)
    out = np.ones((height, width, 4), dtype=np.float32)
    out[..., :min(3, image.channels)] = data[..., :3]
    if image.channels == 1:
        out[..., 1] = out[..., 2] = data[..., 0]
    return out


def set_image_pixels(image, rgba_top_first):
    """Set an image's pixels from an (H, W, 4) array whose first row is the top of the image."""
    data = np.ascontiguousarray(np.asarray(rgba_top_first, dtype=np.float32)[::-1]).reshape(-1)
    image.pixels.foreach_set(data)
    image.update()


def plane_size(width, height, plane_height):
    """(w, h) of the plane of a width x height photo."""
    return plane_height * width / height, plane_height


def pixel_to_plane(pixels, width, height, plane_height, plane_width=None):
    """Pixel coordinates (N, 2) -> plane-local (N, 2) (x, y); the plane's width defaults to the
    photo's aspect (``plane_size``)."""
    w, h = plane_size(width, height, plane_height)
    w = w if plane_width is None else plane_width
    p = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    return np.column_stack([(p[:, 0] / width - 0.5) * w, (0.5 - p[:, 1] / height) * h])


def plane_to_pixel(local_xy, width, height, plane_height, plane_width=None):
    """Plane-local (N, 2) (x, y) -> pixel coordinates (N, 2) (the inverse of ``pixel_to_plane``)."""
    w, h = plane_size(width, height, plane_height)
    w = w if plane_width is None else plane_width
    q = np.asarray(local_xy, dtype=np.float64).reshape(-1, 2)
    return np.column_stack([(q[:, 0] / w + 0.5) * width, (0.5 - q[:, 1] / h) * height])


def plane_half_size(plane):
    """(half width, half height) of an image plane's mesh, in its local x and y."""
    co = np.empty(3 * len(plane.data.vertices), dtype=np.float64)
    plane.data.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    return float(co[:, 0].max()), float(co[:, 1].max())


def photo_collection(scene):
    return ensure_collection(scene, COLLECTION)


def image_material(name, image):
    """A material showing ``image`` unlit (emission), for image planes."""
    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):  # 5.0 always uses nodes and deprecates the switch
        mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    emission = nodes.new("ShaderNodeEmission")
    tex = nodes.new("ShaderNodeTexImage")
    tex.image = image
    tex.location = (-400, 0)
    emission.location = (-150, 0)
    links.new(tex.outputs["Color"], emission.inputs["Color"])
    links.new(emission.outputs["Emission"], out.inputs["Surface"])
    nodes.active = tex  # what Solid shading's "Texture" colour shows
    return mat


def show_textures_in_solid(screen):
    """Solid shading colours objects by their material's viewport colour by default, which
    leaves image planes blank: switch the screen's 3D Views in Solid mode from "Material" to
    "Texture" colour (the material's active image node, ``image_material``), so the photos show
    without the artist changing modes. Other colour choices are the artist's and stay."""
    count = 0
    for area in getattr(screen, "areas", ()):
        if area.type == "VIEW_3D":
            shading = area.spaces.active.shading
            if shading.type == "SOLID" and shading.color_type == "MATERIAL":
                shading.color_type = "TEXTURE"
                count += 1
    return count


def make_image_plane(scene, name, image, width, height, plane_height, index, beside=None,
                     collection=None, prefix="FaceSynth"):
    """Create the image plane of one photo, upright facing -Y (the front view), set in a row
    by ``index``: beside the object ``beside`` (the head; then as tall as it) or at the origin.
    Planes are references for the artist: they do not render. Named "<prefix> Photo <name>"
    (its material too), linked into ``collection`` (default "FaceSynth Photos")."""
    origin = np.zeros(3)
    if beside is not None and max(beside.dimensions) > 0:
        corners = np.array([beside.matrix_world @ __import__("mathutils").Vector(c) for c in beside.bound_box])
        plane_height = float(np.ptp(corners[:, 2])) or plane_height
        origin = np.array([corners[:, 0].max() + 0.3 * plane_height, corners[:, 1].mean(), corners[:, 2].mean()])
    w, h = plane_size(width, height, plane_height)
    mesh = bpy.data.meshes.new(f"{prefix} Plane {name}")
    verts = [(-w / 2, -h / 2, 0.0), (w / 2, -h / 2, 0.0), (w / 2, h / 2, 0.0), (-w / 2, h / 2, 0.0)]
    mesh.from_pydata(verts, [], [(0, 1, 2, 3)])
    uv = mesh.uv_layers.new(name="UVMap")
    uv.data.foreach_set("uv", np.array([0, 0, 1, 0, 1, 1, 0, 1], dtype=np.float32))
    mesh.materials.append(image_material(f"{prefix} Photo {name}", image) if image else None)
    mesh.update()
    obj = bpy.data.objects.new(f"{prefix} Photo {name}", mesh)
    obj.rotation_euler = (np.pi / 2, 0.0, 0.0)
    step = 1.1 * max(w, 1.5 * plane_height)  # room for photos up to 3:2 landscape
    obj.location = tuple(origin + np.array([w / 2 + index * step, 0.0, 0.0]))
    obj.hide_render = True
    (collection or photo_collection(scene)).objects.link(obj)
    return obj
