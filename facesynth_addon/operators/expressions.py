"""The expressions' texture blend and regions on the head: ``facesynth.expression_material``
(a material whose colour is the neutral's texture blended with each expression's by its shape
key's value, through drivers) and ``facesynth.confine_expression`` (local blending: an expression
confined to a vertex group, in shape and colour).

Which image is an expression's texture is its photo set's baked texture (``services.export.
expression_textures``: the head's state, else the object's ``facesynth_expression_textures``
custom property); its coverage is read from ``facesynth_expression_coverages`` (expression name
-> image name, written by the bake). An expression without a texture falls back to the
neutral's, with a warning.
"""
import bpy
from bpy.props import EnumProperty, FloatProperty, StringProperty

from .. import strings
from . import polls
from ..services import animation, expression_material, expression_regions, export, head as head_service
from ..services import materials

COVERAGES_PROPERTY = "facesynth_expression_coverages"


def _expression_search(self, context, edit_text):
    return [n for n in animation.expression_names(context.active_object) if edit_text.lower() in n.lower()]


def _image_search(self, context, edit_text):
    return [i.name for i in bpy.data.images if edit_text.lower() in i.name.lower()]


def _group_search(self, context, edit_text):
    obj = context.active_object
    return [g.name for g in obj.vertex_groups if edit_text.lower() in g.name.lower()] if obj else []


def _material_image(obj):
    """The first image of an Image Texture node in the object's materials (its baked texture)."""
    for slot in obj.material_slots:
        mat = slot.material
        if mat is not None and mat.node_tree is not None:
            for node in mat.node_tree.nodes:
                if node.type == "TEX_IMAGE" and node.image is not None:
                    return node.image
    return None


class FACESYNTH_OT_expression_material(bpy.types.Operator):
    bl_idname = "facesynth.expression_material"
    bl_label = strings.EXPRESSION_MATERIAL_LABEL
    bl_description = strings.EXPRESSION_MATERIAL_TIP
    bl_options = {"REGISTER", "UNDO"}

    neutral_image: StringProperty(name=strings.PROP_NEUTRAL_IMAGE, description=strings.PROP_NEUTRAL_IMAGE_TIP,
                                  search=_image_search)
    shader: EnumProperty(name=strings.PROP_SHADER, items=[("PRINCIPLED", "Principled BSDF", ""),
                                                          ("EMISSION", "Emission", "")], default="PRINCIPLED")

    @classmethod
    def poll(cls, context):
        return polls.active_shape_keys(cls, context)

    def execute(self, context):
        obj = context.active_object
        neutral = bpy.data.images.get(self.neutral_image) if self.neutral_image else _material_image(obj)
        if neutral is None:
            self.report({"ERROR"}, strings.EXPRESSION_NO_NEUTRAL.format(name=obj.name))
            return {"CANCELLED"}
        textures = export.expression_textures(obj)
        coverages = {str(k): bpy.data.images.get(str(v)) for k, v in dict(obj.get(COVERAGES_PROPERTY, {})).items()}
        names = animation.expression_names(obj)
        # A split key (smile_L) has no photos: its colour is its parent's, on its side only.
        regions = {}
        for name, (parent, group) in expression_regions.parent_textures(obj, names, textures).items():
            textures[name], coverages[name] = textures[parent], coverages.get(parent)
            regions[name] = group
        if not any(n in textures for n in names):
            self.report({"ERROR"}, strings.EXPRESSION_NO_TEXTURES.format(name=obj.name,
                                                                         prop=export.TEXTURES_PROPERTY))
            return {"CANCELLED"}
        # An expression without a texture keeps the neutral's colour (its share of the blend is
        # then 0), and the artist is told which.
        missing = [n for n in names if n not in textures]
        if missing:
            self.report({"WARNING"}, strings.EXPRESSION_TEXTURE_MISSING.format(
                names=", ".join(missing), neutral=neutral.name))
        try:
            mat = expression_material.expression_material(
                obj, neutral, {n: (textures[n], coverages.get(n)) if n in textures else (neutral, None)
                               for n in names}, shader=self.shader)
        except ValueError as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        # where the neutral's material was (the bake's slot), else the slots of the texture's UV tile
        slots = expression_material.neutral_slots(obj, neutral)
        for index in slots:
            obj.material_slots[index].material = mat
        if not slots:
            materials.assign_material(obj, mat)
        for name in names:
            group = obj.data.shape_keys.key_blocks[name].vertex_group or regions.get(name, "")
            expression_regions.link_region(mat, name, group)
        self.report({"INFO"}, strings.EXPRESSION_MATERIAL_DONE.format(n=len(names), material=mat.name))
        return {"FINISHED"}


class FACESYNTH_OT_confine_expression(bpy.types.Operator):
    bl_idname = "facesynth.confine_expression"
    bl_label = strings.CONFINE_EXPRESSION_LABEL
    bl_description = strings.CONFINE_EXPRESSION_TIP
    bl_options = {"REGISTER", "UNDO"}

    expression: StringProperty(name=strings.PROP_EXPRESSION, description=strings.PROP_EXPRESSION_TIP,
                               search=_expression_search)
    vertex_group: StringProperty(name=strings.PROP_REGION_GROUP, description=strings.PROP_REGION_GROUP_TIP,
                                 search=_group_search)
    preset: EnumProperty(name=strings.PROP_REGION_PRESET, description=strings.PROP_REGION_PRESET_TIP,
                         items=[("GROUP", strings.REGION_GROUP, strings.REGION_GROUP_TIP),
                                ("UPPER", strings.REGION_UPPER, strings.REGION_UPPER_TIP),
                                ("LOWER", strings.REGION_LOWER, strings.REGION_LOWER_TIP)], default="GROUP")
    edge: FloatProperty(name=strings.PROP_REGION_EDGE, description=strings.PROP_REGION_EDGE_TIP,
                        default=0.5, min=0.0, max=1.0, subtype="FACTOR")
    width: FloatProperty(name=strings.PROP_REGION_WIDTH, description=strings.PROP_REGION_WIDTH_TIP,
                         default=0.15, min=0.001, max=1.0, subtype="FACTOR")

    @classmethod
    def poll(cls, context):
        return polls.active_shape_keys(cls, context)

    def execute(self, context):
        from ...core.morph import soft_region

        obj = context.active_object
        group, weights = self.vertex_group, None
        if self.preset != "GROUP":
            z = head_service.base_vertices(obj)[:, 2]
            low, high = float(z.min()), float(z.max())
            height = max(high - low, 1e-12)
            upper = soft_region(z, low + self.edge * height, self.width * height)
            weights = upper if self.preset == "UPPER" else 1.0 - upper
            group = group or f"{self.expression} {self.preset.lower()} face"
        try:
            expression_regions.confine(obj, self.expression, group, weights)
        except ValueError as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        if group:
            self.report({"INFO"}, strings.CONFINED.format(name=self.expression, group=group))
        else:
            self.report({"INFO"}, strings.UNCONFINED.format(name=self.expression))
        return {"FINISHED"}


CLASSES = [FACESYNTH_OT_expression_material, FACESYNTH_OT_confine_expression]
