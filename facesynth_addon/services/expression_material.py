"""The texture blend in the head's material, driven by its shape keys (Pighin et al. 1998,
section 6: geometry and texture blended with the same weights).

A node group per head computes, per shading point and in linear RGB (image textures are
converted to the scene's linear space by Blender before any node sees them),

    colour = N + sum_i w_i c_i r_i (E_i - N)

with N the neutral's texture, E_i expression i's, c_i its bake coverage (1 without a coverage
map: the neutral's colour is kept where the expression's photos did not see the face, as in
``core.morph``), r_i its region (the shape key's vertex group, read by an Attribute node, so
weight painting the group changes the look live; 1 without a group) and w_i its weight.

Each w_i is a Value node in the material whose value is driven by the shape key's value. The
drivers are of type SUM with one Single Property variable (``key_blocks["smile"].value`` of
the head's Key): no Python expression, so they run in a file opened with Auto Run off.
"""
import bpy

GROUP_PREFIX = "FaceSynth Expression Blend"
WEIGHT_PREFIX = "FaceSynth Weight "


def _socket(group, name, in_out, kind, default=None):
    socket = group.interface.new_socket(name, in_out=in_out, socket_type=kind)
    if default is not None:
        socket.default_value = default
    return socket


def blend_group(name, expressions):
    """A node group: inputs "Neutral" and, per expression, its colour, "<e> Weight",
    "<e> Coverage" and "<e> Region" (both 1 by default); output "Color" (N + sum_i ...)."""
    group = bpy.data.node_groups.get(name)
    if group is not None:
        # Rebuilt in place, not removed and made anew: a new node group put into a material that
        # came from the file, by an operator run without an undo step (a script's plain
        # bpy.ops call), crashed Blender 5.0 at the next undo.
        group.nodes.clear()
        group.interface.clear()
    else:
        group = bpy.data.node_groups.new(name, "ShaderNodeTree")
    _socket(group, "Color", "OUTPUT", "NodeSocketColor")
    _socket(group, "Neutral", "INPUT", "NodeSocketColor", (0.5, 0.5, 0.5, 1.0))
    for e in expressions:
        _socket(group, e, "INPUT", "NodeSocketColor", (0.5, 0.5, 0.5, 1.0))
        _socket(group, f"{e} Weight", "INPUT", "NodeSocketFloat", 0.0)
        _socket(group, f"{e} Coverage", "INPUT", "NodeSocketFloat", 1.0)
        _socket(group, f"{e} Region", "INPUT", "NodeSocketFloat", 1.0)
    nodes, links = group.nodes, group.links
    inp = nodes.new("NodeGroupInput")
    inp.location = (-900, 0)
    out = nodes.new("NodeGroupOutput")
    total = inp.outputs["Neutral"]
    for i, e in enumerate(expressions):
        y = -250 * i
        diff = nodes.new("ShaderNodeVectorMath")
        diff.operation = "SUBTRACT"
        diff.location = (-600, y)
        links.new(inp.outputs[e], diff.inputs[0])
        links.new(inp.outputs["Neutral"], diff.inputs[1])
        share = nodes.new("ShaderNodeMath")
        share.operation = "MULTIPLY"
        share.location = (-600, y - 120)
        links.new(inp.outputs[f"{e} Weight"], share.inputs[0])
        links.new(inp.outputs[f"{e} Coverage"], share.inputs[1])
        share_region = nodes.new("ShaderNodeMath")
        share_region.operation = "MULTIPLY"
        share_region.location = (-400, y - 120)
        links.new(share.outputs[0], share_region.inputs[0])
        links.new(inp.outputs[f"{e} Region"], share_region.inputs[1])
        scaled = nodes.new("ShaderNodeVectorMath")
        scaled.operation = "SCALE"
        scaled.location = (-200, y)
        links.new(diff.outputs["Vector"], scaled.inputs[0])
        links.new(share_region.outputs[0], scaled.inputs["Scale"])
        add = nodes.new("ShaderNodeVectorMath")
        add.operation = "ADD"
        add.location = (0, y)
        links.new(total, add.inputs[0])
        links.new(scaled.outputs["Vector"], add.inputs[1])
        total = add.outputs["Vector"]
    out.location = (250, 0)
    links.new(total, out.inputs["Color"])
    return group


def add_weight_driver(socket, key, expression):
    """Drive ``socket.default_value`` by shape key ``expression``'s value: a SUM driver with
    one Single Property variable (no Python, so it works with Auto Run off)."""
    socket.driver_remove("default_value")
    curve = socket.driver_add("default_value")
    driver = curve.driver
    driver.type = "SUM"
    variable = driver.variables.new()
    variable.name = "weight"
    variable.type = "SINGLE_PROP"
    target = variable.targets[0]
    target.id_type = "KEY"
    target.id = key
    target.data_path = f'key_blocks["{bpy.utils.escape_identifier(expression)}"].value'
    # The driver's own F-curve would otherwise map through generator modifiers: keep it identity.
    for modifier in list(curve.modifiers):
        curve.modifiers.remove(modifier)
    return curve


def _blend_node(mat):
    """The blend's group node in ``mat`` (a "FaceSynth Expression Blend ..." group), or None."""
    if mat is None or mat.node_tree is None:
        return None
    return next((n for n in mat.node_tree.nodes if n.type == "GROUP" and n.node_tree is not None
                 and n.node_tree.name.startswith(GROUP_PREFIX)), None)


def blend_in_use(obj):
    """The expression blend material on one of ``obj``'s material slots, or None."""
    return next((slot.material for slot in obj.material_slots if _blend_node(slot.material) is not None), None)


def neutral_slots(obj, neutral):
    """The material slots the blend belongs on: those whose material shows the neutral texture
    (the neutral bake's, which textures only its main slot when the head has several: the ICT
    head's eyeballs reuse the face's UV tile) or already is a blend. Empty when none does."""
    def shows(mat):
        return mat is not None and mat.node_tree is not None and (_blend_node(mat) is not None or any(
            n.type == "TEX_IMAGE" and n.image == neutral for n in mat.node_tree.nodes))

    return [i for i, slot in enumerate(obj.material_slots) if shows(slot.material)]


def set_neutral_texture(mat, image):
    """Make ``image`` the blend's neutral texture N: every image node that showed the old one
    (the group's Neutral input, and the expressions without a texture of their own, which show
    the neutral's). A neutral re-bake updates its image in place, so this matters when the blend
    was made from another image (``neutral_image``)."""
    group = _blend_node(mat)
    old = {link.from_node.image.name for link in mat.node_tree.links
           if link.to_node == group and link.to_socket.name == "Neutral"
           and link.from_node.type == "TEX_IMAGE" and link.from_node.image is not None}
    for node in mat.node_tree.nodes:
        if node.type == "TEX_IMAGE" and node.image is not None and node.image.name in old:
            node.image = image


def _image_node(nodes, image, colorspace, location):
    node = nodes.new("ShaderNodeTexImage")
    node.image = image
    node.location = location
    if colorspace and image is not None and image.colorspace_settings.name != colorspace:
        image.colorspace_settings.name = colorspace
    return node


def expression_material(obj, neutral, expressions, name=None, shader="PRINCIPLED", uv_map=""):
    """A material for ``obj`` whose colour is the driven texture blend of its expressions.

    Parameters
    ----------
    obj : mesh object with shape keys
    neutral : bpy.types.Image, the neutral's texture
    expressions : dict
        Expression (shape key) name -> (texture image, coverage image or None).
    name : str, optional
        The material's name (default ``"FaceSynth Expressions <object>"``); the node group is
        ``"FaceSynth Expression Blend <object>"``, one per head, so heads never share them.
    shader : "PRINCIPLED" or "EMISSION"
        The colour feeds a Principled BSDF's base colour, or an Emission (for renders that must
        reproduce the texture exactly).

    Returns
    -------
    bpy.types.Material (not assigned: ``services.materials.assign_material`` does that).
    """
    key = obj.data.shape_keys
    if key is None:
        raise ValueError(f"{obj.name} has no shape keys to drive the texture blend")
    missing = [e for e in expressions if e not in key.key_blocks or key.key_blocks[e] == key.reference_key]
    if missing:
        raise ValueError(f"{obj.name} has no expression key {missing[0]!r}")
    names = list(expressions)
    group = blend_group(f"{GROUP_PREFIX} {obj.name}", names)
    mat_name = name or f"FaceSynth Expressions {obj.name}"
    mat = bpy.data.materials.get(mat_name) or bpy.data.materials.new(mat_name)
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    tree = mat.node_tree
    if tree.animation_data is not None:
        for curve in list(tree.animation_data.drivers):
            tree.animation_data.drivers.remove(curve)
    nodes, links = tree.nodes, tree.links
    nodes.clear()
    uv = nodes.new("ShaderNodeUVMap")
    uv.uv_map = uv_map
    uv.location = (-1400, 0)
    blend = nodes.new("ShaderNodeGroup")
    blend.node_tree = group
    blend.location = (-200, 0)
    neutral_node = _image_node(nodes, neutral, None, (-900, 300))
    links.new(uv.outputs["UV"], neutral_node.inputs["Vector"])
    links.new(neutral_node.outputs["Color"], blend.inputs["Neutral"])
    for i, e in enumerate(names):
        image, coverage = expressions[e]
        y = -300 * i
        colour = _image_node(nodes, image, None, (-900, y))
        links.new(uv.outputs["UV"], colour.inputs["Vector"])
        links.new(colour.outputs["Color"], blend.inputs[e])
        if coverage is not None:
            cov = _image_node(nodes, coverage, "Non-Color", (-650, y - 60))
            links.new(uv.outputs["UV"], cov.inputs["Vector"])
            links.new(cov.outputs["Color"], blend.inputs[f"{e} Coverage"])
        group_name = key.key_blocks[e].vertex_group
        if group_name:
            region = nodes.new("ShaderNodeAttribute")
            region.name = region.label = f"FaceSynth Region {e}"   # services.expression_regions finds it
            region.attribute_type = "GEOMETRY"
            region.attribute_name = group_name
            region.location = (-650, y - 160)
            links.new(region.outputs["Fac"], blend.inputs[f"{e} Region"])
        weight = nodes.new("ShaderNodeValue")
        weight.name = weight.label = f"{WEIGHT_PREFIX}{e}"
        weight.location = (-650, y - 240)
        links.new(weight.outputs[0], blend.inputs[f"{e} Weight"])
        add_weight_driver(weight.outputs[0], key, e)
    out = nodes.new("ShaderNodeOutputMaterial")
    out.location = (400, 0)
    if shader == "EMISSION":
        surface = nodes.new("ShaderNodeEmission")
        links.new(blend.outputs["Color"], surface.inputs["Color"])
        surface.inputs["Strength"].default_value = 1.0
        links.new(surface.outputs["Emission"], out.inputs["Surface"])
    else:
        surface = nodes.new("ShaderNodeBsdfPrincipled")
        links.new(blend.outputs["Color"], surface.inputs["Base Color"])
        links.new(surface.outputs["BSDF"], out.inputs["Surface"])
    surface.location = (100, 0)
    return mat
