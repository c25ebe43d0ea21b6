"""What the expression palette shows, as plain rows (the panel only draws them).

One row per expression (shape key but the Basis) of a head: its name, a thumbnail (the
expression's texture image, whose preview the panel draws with ``template_icon``), the slider
(the Key datablock and the RNA path of the key's value, so the panel draws
``layout.prop(row.key.key_blocks[row.name], "value")`` or resolves ``row.data_path``), its range,
whether it is animated, and the operators of its buttons (key this expression over a range,
key the whole current mix), with their arguments.
"""
from dataclasses import dataclass, field

from . import animation


@dataclass
class PaletteRow:
    name: str
    key: object                     # bpy.types.Key
    data_path: str                  # RNA path in ``key`` of the slider: key_blocks["smile"].value
    value: float
    slider_min: float
    slider_max: float
    image: object = None            # bpy.types.Image or None: the thumbnail
    animated: bool = False          # the value has an F-curve in the Key's action
    buttons: list = field(default_factory=list)   # [(operator idname, {property: value})]


def palette_rows(obj, textures=None):
    """The palette of ``obj``: one ``PaletteRow`` per expression key, in key order.

    ``textures``: expression name -> image (the thumbnails), e.g. the head's photo sets' bakes;
    default: ``services.export.expression_textures(obj)``.
    """
    from . import export

    key = animation.shape_keys(obj)
    if key is None:
        return []
    textures = export.expression_textures(obj) if textures is None else textures
    rows = []
    for name in animation.expression_names(obj):
        block = key.key_blocks[name]
        path = block.path_from_id("value")
        rows.append(PaletteRow(
            name=name, key=key, data_path=path, value=float(block.value),
            slider_min=float(block.slider_min), slider_max=float(block.slider_max),
            image=textures.get(name), animated=animation.fcurve(key, path) is not None,
            buttons=[("facesynth.key_expression", {"expression": name}), ("facesynth.key_mix", {})]))
    return rows
