"""Step 6, texture: ``facesynth.bake_texture`` (``resolution``) and ``facesynth.cylindrical_uvs``.

The core blends the active photo set's photos into one texture in the head's UV space
(``core.texture``, Pighin et al. 1998 section 4), on the shape those photos saw (the neutral fit,
or the expression's captured key). The result becomes the set's Blender image "FaceSynth <head>
<set> Texture", saved as ``facesynth_<head>_<set>_texture.png`` next to the .blend (or packed
into it when the .blend is unsaved or ``pack`` is set; a re-bake writes ``..._texture_2.png``
while the image it replaces still reads the first, so that undo gives that one back), and the
set's material "FaceSynth <head> <set>", which the neutral set's bake puts on the fitted head (an
expression's waits for the expression blend; once the head wears that blend,
``facesynth.expression_material``, a neutral re-bake keeps it and makes the new neutral texture
its N instead). ``view_dependent`` also keeps each photo's own texture ("... Texture <photo>")
and its per-texel weight m^k ("... Weight <photo>", float, Non-Color, a 16-bit PNG) and builds the
view-dependent material (``services.materials``: the paper's m^k V^k blend, the photo
directions in the head's object space, azimuths around the world up at bake time).

Issue 15: each photo's mask (``services.masks``) leaves its black regions out of that photo;
with Level Colours (``bake_level_colours``, default on) every photo's exposure and white balance
is levelled to the set's Colour Reference photo (``colour_reference``; empty: the most frontal),
and an expression set's to the neutral set's texture (``colour_reference`` below).
"""
import os

import bpy
import numpy as np
from bpy.props import EnumProperty, IntProperty, StringProperty

from .. import strings
from ..services import (expression_material, fitted_photos, head as head_service, materials,
                        photos as photo_service, state as state_service)
from ..services.jobs import JobOperator, UserError


def bake_target(settings):
    """The object a bake textures: the head's fitted object (the head itself or its fitted copy)."""
    obj = settings.fitted_object or settings.head
    if obj is None or obj.name not in bpy.data.objects:
        return None
    return obj


def checked_head_photos(obj, photo_set, no_uvs):
    """The active set's fitted photos (``services.fitted_photos.read``), once ``obj`` is known to be
    a head with UVs that a bake or an alignment can work on; otherwise a ``UserError`` saying what
    is missing (``no_uvs``: the message for a head without UVs, with ``{name}``)."""
    if obj is None:
        raise UserError(strings.BAKE_NO_OBJECT)
    head_service.check_head(obj)
    if obj.data.uv_layers.active is None:
        raise UserError(no_uvs.format(name=obj.name))
    try:
        return fitted_photos.read(photo_set)
    except photo_service.PhotoError as error:
        raise UserError(str(error)) from None


def _file_stem(head_state, photo_set):
    """"facesynth_<head>_<set>_texture" (pending: "facesynth_<set>_texture"), safe as a file name."""
    head = state_service.owner(head_state)
    parts = ["facesynth"] + ([head.name] if head is not None else []) + [photo_set.name, "texture"]
    return bpy.path.clean_name("_".join(parts))


def set_vertices(obj, photo_set):
    """The shape a set's photos saw: the neutral fit, or the expression's captured key."""
    keys = obj.data.shape_keys
    if photo_set.kind == "EXPRESSION":
        if keys is None or photo_set.name not in keys.key_blocks:
            raise UserError(strings.BAKE_NOT_CAPTURED.format(name=photo_set.name, object=obj.name))
        from .. import bridge

        return bridge.shape_key_coordinates(keys.key_blocks[photo_set.name])
    # the refined shape where Refine to Photos ran (the fit plus its key), else the fit
    from ..services.refine import refined_vertices

    return refined_vertices(obj)


def _to_blender_image(name, rgb_linear, alpha):
    """A new byte (sRGB) image from a linear (S, S, 3) texture whose row 0 is the top (v = 1).
    Always new: a re-bake leaves the image it replaces as it was, for undo to give back."""
    from ...core.colour import linear_to_srgb

    size_y, size_x = rgb_linear.shape[:2]
    image = bpy.data.images.new(name, size_x, size_y, alpha=True)
    rgba = np.empty((size_y, size_x, 4), dtype=np.float32)
    rgba[..., :3] = np.clip(linear_to_srgb(np.asarray(rgb_linear, dtype=np.float64)), 0.0, 1.0)
    rgba[..., 3] = 1.0 if alpha is None else np.clip(alpha, 0.0, 1.0)
    photo_service.set_image_pixels(image, rgba)
    return image


def _file_in_use(path, image):
    """Whether an image other than ``image`` reads ``path``: the images a re-bake replaces stay in
    ``bpy.data`` (without users) until the .blend is reloaded, and undo gives them back."""
    target = os.path.normcase(os.path.abspath(path))
    for other in bpy.data.images:
        if other != image and other.filepath_raw and other.library is None and \
                os.path.normcase(os.path.abspath(bpy.path.abspath(other.filepath_raw))) == target:
            return True
    return False


def _free_file_name(filename, image):
    """``filename`` beside the .blend, else ``<stem>_2.png``, ``_3`` ...: the first no other image
    reads, so that a re-bake never writes over the file of the bake it replaces."""
    stem, ext = os.path.splitext(filename)
    candidate, n = filename, 1
    while _file_in_use(bpy.path.abspath("//" + candidate), image):
        n += 1
        candidate = f"{stem}_{n}{ext}"
    return candidate


def _store(image, filename, pack, written):
    """Save ``image`` as ``filename`` (or a free variant) beside the .blend, or pack it when the
    .blend is unsaved or ``pack`` is set. ``written``: the list the saved file's path joins, for a
    failed bake to remove. A file that cannot be written is a ``UserError`` naming it."""
    if not pack and bpy.data.filepath:
        image.filepath_raw = "//" + _free_file_name(filename, image)
        image.file_format = "PNG"
        path = bpy.path.abspath(image.filepath_raw)
        try:
            image.save()
        except RuntimeError as error:
            lines = [line for line in str(error).splitlines() if line.strip()]
            raise UserError(strings.BAKE_CANNOT_WRITE.format(path=path, error=lines[-1] if lines else error)) \
                from None
        written.append(path)
        if image.packed_file:
            image.unpack(method="REMOVE")
    else:
        image.pack()


def _take_name(image, name):
    """Give the new ``image`` the ``name`` the image it replaces had ("... Texture", not ".001"),
    and its users: every material that showed the old one (the set's own, and the head's
    expression blend, which ``facesynth.expression_material`` made from it) shows the new one.
    The old image, kept for undo, becomes "... (replaced)", its pixels freed from memory (a 4096²
    view-dependent bake's are gigabytes; undo reads them again from its file or packed PNG)."""
    old = bpy.data.images.get(name)
    if old is not None and old != image:
        old.user_remap(image)
        old.name = f"{name[:50]} (replaced)"
        if old.filepath_raw or old.packed_file:
            old.buffers_free()
    image.name = name


def _register_expression_texture(obj, name, image, cover):
    """Tell the expression blend (``facesynth.expression_material``) this expression's texture and
    where its bake saw the face (``cover``, or None): the object's ``facesynth_expression_textures``
    and ``facesynth_expression_coverages`` (expression name -> image name)."""
    from ..services.export import TEXTURES_PROPERTY
    from .expressions import COVERAGES_PROPERTY

    table = dict(obj.get(TEXTURES_PROPERTY) or {})
    table[name] = image.name
    obj[TEXTURES_PROPERTY] = table
    if cover is None:
        return None
    table = dict(obj.get(COVERAGES_PROPERTY) or {})
    table[name] = cover.name
    obj[COVERAGES_PROPERTY] = table
    return cover


def colour_reference(head_state, photo_set, names):
    """What a bake of ``photo_set`` levels its photos' colour to (issue 15), as ``bake_texture``
    arguments: ``reference`` (an index into ``names``, the fitted photos baked, or "frontal"),
    ``reference_texture`` and ``reference_weight`` (linear (S, S, 3) and (S, S), or None).

    - The set's ``colour_reference``, a photo's name: that photo.
    - Empty, an expression set whose neutral set has a texture: the neutral's texture (linear),
      weighted by the neutral bake's coverage (``photo_set.coverage``; 1 everywhere when that
      bake is older than coverage images), so every session has the neutral reference photo's
      exposure and white balance and the expression blend shows no change of colour.
    - Otherwise: the most frontal photo (the core's default).
    """
    out = {"reference": "frontal", "reference_texture": None, "reference_weight": None}
    if photo_set.colour_reference:
        if photo_set.colour_reference not in names:
            raise UserError(strings.BAKE_NO_REFERENCE.format(name=photo_set.colour_reference, set=photo_set.name,
                                                             photos=", ".join(names)))
        out["reference"] = names.index(photo_set.colour_reference)
        return out
    neutral = state_service.neutral_set(head_state)
    if photo_set.kind != "EXPRESSION" or neutral is None or not photo_service.image_is_available(neutral.texture):
        return out
    from ...core.colour import srgb_to_linear

    texture = photo_service.image_pixels(neutral.texture)[..., :3]
    if not neutral.texture.is_float:
        texture = srgb_to_linear(texture)
    out["reference_texture"] = np.ascontiguousarray(texture, dtype=np.float32)
    coverage = neutral.coverage
    if coverage is not None and photo_service.image_is_available(coverage) \
            and tuple(coverage.size) == tuple(neutral.texture.size):
        out["reference_weight"] = np.ascontiguousarray(photo_service.image_pixels(coverage)[..., 0])
    return out


def _coverage_image(start, coverage):
    """The bake's coverage (1 - prod_k (1 - m^k), 0 unseen) as a new Non-Color image (stored as
    ``<stem>_coverage.png``, or packed, like the texture)."""
    seen = np.clip(np.asarray(coverage, dtype=np.float32), 0.0, 1.0)
    cover = bpy.data.images.new(f"{start} Coverage", seen.shape[1], seen.shape[0], alpha=False)
    cover.colorspace_settings.name = "Non-Color"
    rgba = np.ones(seen.shape + (4,), dtype=np.float32)
    rgba[..., :3] = seen[..., None]
    photo_service.set_image_pixels(cover, rgba)
    return cover


#: The custom properties naming the photo a per-photo texture, or weight image (m^k), belongs to.
VIEW_TAG = "facesynth_view_of"
WEIGHT_TAG = "facesynth_weight_of"


def _weight_image(name, weight):
    """A new float, Non-Color image of a photo's per-texel weight m^k (row 0 of ``weight`` the
    top), saved as a 16-bit PNG: the view-dependent material multiplies it with V^k."""
    weight = np.clip(np.asarray(weight, dtype=np.float32), 0.0, 1.0)
    size_y, size_x = weight.shape
    image = bpy.data.images.new(name, size_x, size_y, alpha=False, float_buffer=True)
    image.colorspace_settings.name = "Non-Color"
    rgba = np.ones((size_y, size_x, 4), dtype=np.float32)
    rgba[..., :3] = weight[..., None]
    photo_service.set_image_pixels(image, rgba)
    return image


def _object_up(obj):
    """World up (+Z) in ``obj``'s object space at bake time: the axis the photos' azimuths are
    measured around (an OBJ imported Y-up carries its turn in the object's transform)."""
    up = np.linalg.inv(np.array(obj.matrix_world)[:3, :3]) @ np.array([0.0, 0.0, 1.0])
    return up / np.linalg.norm(up)


class FACESYNTH_OT_bake_texture(JobOperator, bpy.types.Operator):
    bl_idname = "facesynth.bake_texture"
    bl_label = strings.BAKE_LABEL
    bl_description = strings.BAKE_TIP
    bl_options = {"REGISTER", "UNDO"}

    resolution: IntProperty(name=strings.PROP_RESOLUTION, default=0, min=0, max=16384,
                            description=strings.PROP_RESOLUTION_TIP)
    pack: EnumProperty(name=strings.PROP_PACK, items=[
        ("SETTINGS", strings.DEFORM_SETTINGS, strings.DEFORM_SETTINGS_TIP),
        ("PACK", strings.PACK_PACK, ""), ("SAVE", strings.PACK_SAVE, "")], default="SETTINGS")
    view_dependent: EnumProperty(name=strings.PROP_VIEW_DEPENDENT, items=[
        ("SETTINGS", strings.DEFORM_SETTINGS, strings.DEFORM_SETTINGS_TIP),
        ("ON", strings.ON, ""), ("OFF", strings.OFF, "")], default="SETTINGS")
    object: StringProperty(name=strings.PROP_OBJECT, description=strings.PROP_BAKE_OBJECT_TIP)

    @classmethod
    def poll(cls, context):
        photo_set = state_service.active_set(context)
        if context.mode.startswith("EDIT"):  # the mesh's UVs are empty while it is edited
            cls.poll_message_set(strings.POLL_EDIT_MODE)
            return False
        if photo_set is None or not photo_set.fitted or not any(p.fitted for p in photo_set.photos):
            cls.poll_message_set(strings.POLL_NOT_FITTED)
            return False
        return True

    def prepare(self, context):
        settings = context.scene.facesynth
        work = state_service.workspace(context)
        photo_set = work.photo_set
        if photo_set is None:
            raise UserError(strings.POLL_NOT_FITTED)
        obj = bpy.data.objects.get(self.object) if self.object else bake_target(work)
        photos = checked_head_photos(obj, photo_set, strings.BAKE_NO_UVS)
        mesh = obj.data
        cameras, images, names, masks = photos.cameras, photos.images, photos.names, photos.masks
        # without levelling there is no reference to find (nor a neutral texture to read)
        colour = (colour_reference(work.state, photo_set, names) if settings.bake_level_colours
                  else {"reference": "frontal", "reference_texture": None, "reference_weight": None})
        triangles, tri_uvs, main_slot, face_mask = head_service.uv_triangles(obj)
        size = self.resolution or settings.bake_resolution
        view_dependent = settings.view_dependent if self.view_dependent == "SETTINGS" else self.view_dependent == "ON"
        pack = settings.bake_pack if self.pack == "SETTINGS" else self.pack == "PACK"
        return {"object": obj.name, "set": work.state.active_set, "vertices": set_vertices(obj, photo_set),
                "triangles": triangles,
                "tri_uvs": tri_uvs, "cameras": cameras, "images": images, "names": names, "size": int(size),
                "view_dependent": view_dependent, "pack": pack, "uv_map": mesh.uv_layers.active.name,
                "face_mask": face_mask, "main_slot": main_slot,
                "masks": masks if any(m is not None for m in masks) else None,
                "equalise": settings.bake_level_colours, **colour}

    def compute(self, job, progress):
        from ...core import texture

        result = texture.bake_texture(job["vertices"], job["triangles"], job["tri_uvs"], job["cameras"],
                                      job["images"], size=job["size"], per_view=job["view_dependent"],
                                      face_mask=job["face_mask"], progress=progress, masks=job["masks"],
                                      equalise=job["equalise"], reference=job["reference"],
                                      reference_texture=job["reference_texture"],
                                      reference_weight=job["reference_weight"])
        if not np.any(np.asarray(result.coverage) > 0):
            # a black texture would replace the head's: say why instead, and change nothing
            raise UserError(strings.BAKE_NOTHING_SEEN_MASKS if job["masks"] is not None else strings.BAKE_NOTHING_SEEN)
        return result

    def apply(self, context, job, result):
        head_state = state_service.head_state(context)
        photo_set = head_state.photo_sets[job["set"]]
        start = state_service.prefix(head_state, photo_set)
        obj = bpy.data.objects[job["object"]]
        # First every new image and file, then the scene: a file that cannot be written leaves
        # the scene as it was, and the images a re-bake replaces are left as they were, for undo.
        made, written = [], []
        try:
            images = self._make_images(job, result, start, _file_stem(head_state, photo_set), made, written)
        except BaseException:
            for image in made:
                if image.name in bpy.data.images:
                    bpy.data.images.remove(image)
            for path in written:
                try:
                    os.remove(path)
                except OSError:
                    pass
            raise
        for image, name in images["names"]:
            _take_name(image, name)
        image = images["texture"]
        photo_set.texture = image
        if images["per_view"] is not None:
            from ...core.view_dependent import photo_directions, view_cells

            cells = view_cells(photo_directions(job["vertices"], job["cameras"]), up=_object_up(obj))
            mat = materials.view_dependent_material(start, image, images["per_view"], images["weights"], cells,
                                                    job["uv_map"], existing=photo_set.material,
                                                    group_name=f"{start} View Blend",
                                                    existing_group=photo_set.view_group,
                                                    soft_weight=result.soft_weight)
            group = next(n.node_tree for n in mat.node_tree.nodes if n.type == "GROUP")
            photo_set.view_group = group
        else:
            mat = materials.textured_material(start, image, job["uv_map"], existing=photo_set.material)
        photo_set.material = mat
        if photo_set.kind == "NEUTRAL":  # an expression's texture waits for the blend (issue 12)
            blend = expression_material.blend_in_use(obj)
            if blend is None:
                materials.assign_material(obj, mat, slot=job["main_slot"])
            else:  # the head keeps its expressions' blend, now blending from the new neutral
                expression_material.set_neutral_texture(blend, image)
                self.report({"INFO"}, strings.BAKE_KEPT_BLEND.format(material=blend.name, name=image.name))
            # where it saw the face: the weight of the expressions' colour levelling to it
            photo_set.coverage = images["coverage"]
        else:
            photo_set.coverage = _register_expression_texture(obj, photo_set.name, image, images["coverage"])
        covered = float(np.mean(np.asarray(result.coverage) > 0)) if result.coverage is not None else 0.0
        self.report({"INFO"}, strings.BAKE_DONE.format(size=job["size"], cover=100 * covered, name=image.name))
        return {"FINISHED"}

    @staticmethod
    def _make_images(job, result, start, stem, made, written):
        """The bake's new images, each stored (``_store``): the texture, with ``view_dependent`` each
        photo's texture and weight, and the coverage. ``made`` and ``written`` collect the images
        and files as they come, for a failure to remove. Returns their roles, and (image, name)
        pairs: the names they take once the bake is applied."""
        pack, names = job["pack"], []
        texture = _to_blender_image(f"{start} Texture", np.asarray(result.texture), None)
        made.append(texture)
        names.append((texture, f"{start} Texture"))
        _store(texture, f"{stem}.png", pack, written)
        per_view = weights = None
        if job["view_dependent"] and result.per_view_textures is not None:
            per_view, weights = [], []
            for k, (name, tex) in enumerate(zip(job["names"], result.per_view_textures)):
                file_stem = f"{stem}_{bpy.path.clean_name(os.path.splitext(name)[0])}"
                view_image = _to_blender_image(f"{start} Texture {name}", np.asarray(tex), None)
                made.append(view_image)
                names.append((view_image, f"{start} Texture {name}"))
                view_image[VIEW_TAG] = name
                _store(view_image, f"{file_stem}.png", pack, written)
                per_view.append(view_image)
                weight = _weight_image(f"{start} Weight {name}", result.weights[k])
                made.append(weight)
                names.append((weight, f"{start} Weight {name}"))
                weight[WEIGHT_TAG] = name
                _store(weight, f"{file_stem}_weight.png", pack, written)
                weights.append(weight)
        coverage = None
        if result.coverage is not None:
            coverage = _coverage_image(start, result.coverage)
            made.append(coverage)
            names.append((coverage, f"{start} Coverage"))
            _store(coverage, f"{stem}_coverage.png", pack, written)
        return {"texture": texture, "per_view": per_view, "weights": weights, "coverage": coverage,
                "names": names}


class FACESYNTH_OT_cylindrical_uvs(bpy.types.Operator):
    bl_idname = "facesynth.cylindrical_uvs"
    bl_label = strings.CYLINDRICAL_LABEL
    bl_description = strings.CYLINDRICAL_TIP
    bl_options = {"REGISTER", "UNDO"}

    object: StringProperty(name=strings.PROP_OBJECT, description=strings.PROP_OBJECT_TIP)
    up_axis: EnumProperty(name=strings.PROP_UP_AXIS, items=[("z", "Z", ""), ("y", "Y", "")], default="z")

    @classmethod
    def poll(cls, context):
        if context.mode.startswith("EDIT"):  # UVs written now would be lost on leaving Edit Mode
            cls.poll_message_set(strings.POLL_EDIT_MODE)
            return False
        return True

    def execute(self, context):
        from ...core import texture

        settings = state_service.workspace(context)
        try:
            obj = bpy.data.objects.get(self.object) if self.object else (bake_target(settings) or
                                                                         head_service.resolve_head(context))
            head_service.check_head(obj)
        except head_service.HeadError as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        uvs = texture.cylindrical_uvs(head_service.fitted_vertices(obj), up_axis=self.up_axis)
        head_service.set_uvs(obj.data, uvs)
        self.report({"INFO"}, strings.CYLINDRICAL_DONE.format(name=obj.name))
        return {"FINISHED"}


CLASSES = [FACESYNTH_OT_bake_texture, FACESYNTH_OT_cylindrical_uvs]
