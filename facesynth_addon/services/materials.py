"""Materials for the baked texture: a plain textured material and the view-dependent one
(per-photo textures blended by view direction in a node group).

View-dependent blending (Pighin et al. 1998, section 4.2; the seed's V^k): photo k's weight at
a shading point is w_k = a_k max(0, d . c_k)^p, with d the direction from the point toward
the viewer (Geometry > Incoming, world space), c_k the unit direction from the head toward
photo k's camera, a_k photo k's coverage (its texture's alpha) and p a sharpness; the colour
is sum_k w_k C_k / sum_k w_k (the blended texture where the sum is zero). This is a smooth
stand-in for the seed's V^k (``core.view_dependent.view_weights``, barycentric over the
nearest photo directions), which a shader node tree cannot express compactly.
"""
import bpy
import numpy as np

GROUP = "FaceSynth View Blend"
#: p in w_k = max(0, d . c_k)^p: photos 35 degrees apart then weigh 10 : 1 when the view is
#: along one of them, and the blend still changes smoothly between them.
SHARPNESS = 12.0


def textured_material(name, image, uv_map="", existing=None):
    """A material showing ``image`` through ``uv_map``: ``existing`` rebuilt, else a new one named
    ``name`` (never another head's material found by its name)."""
    mat = existing if existing is not None and existing.name in bpy.data.materials else bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):  # 5.0 always uses nodes and deprecates the switch
        mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    out.location = (400, 0)
    bsdf = nodes.new("ShaderNodeBsdfPrincipled")
    bsdf.location = (100, 0)
    tex = nodes.new("ShaderNodeTexImage")
    tex.location = (-300, 0)
    tex.image = image
    uv = nodes.new("ShaderNodeUVMap")
    uv.location = (-550, 0)
    uv.uv_map = uv_map
    links.new(uv.outputs["UV"], tex.inputs["Vector"])
    links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    return mat


def assign_material(obj, mat, slot=None):
    """Use ``mat`` on the faces the texture covers: material slot ``slot`` when the bake was
    limited to it, else the slots whose faces lie in the UV square [0, 1]^2 (UDIM tile 1001,
    the tile the core bakes), or every slot if none does (meshes with one material). Slot
    assignments are kept; other tiles keep their materials. Returns the slot indices given
    ``mat``."""
    mesh = obj.data
    if len(obj.material_slots) == 0:
        mesh.materials.append(mat)
        return [0]
    if slot is not None:
        obj.material_slots[slot].material = mat
        return [slot]
    from .. import bridge

    uvs = bridge.mesh_loop_uvs(mesh)
    starts, totals, _ = bridge.mesh_faces(mesh)
    index = np.empty(len(mesh.polygons), dtype=np.int32)
    mesh.polygons.foreach_get("material_index", index)
    slots = list(range(len(obj.material_slots)))
    if uvs is not None and len(index):
        centre_u = np.add.reduceat(uvs[:, 0], starts) / totals
        centre_v = np.add.reduceat(uvs[:, 1], starts) / totals
        in_tile = (centre_u >= 0) & (centre_u <= 1) & (centre_v >= 0) & (centre_v <= 1)
        chosen = [k for k in slots if np.any(index == k) and np.mean(in_tile[index == k]) > 0.5]
        slots = chosen or slots
    for k in slots:
        obj.material_slots[k].material = mat
    return slots


def view_blend_group(directions, sharpness=SHARPNESS, name=GROUP, existing=None):
    """The node group: inputs "Blended" and "Photo k" colours and "Alpha k" coverages, output
    "Color". ``directions`` (K, 3): unit world directions from the head toward each camera.
    ``existing`` (this set's earlier group) is replaced; others are never looked up by name."""
    directions = np.asarray(directions, dtype=np.float64)
    if existing is not None and existing.name in bpy.data.node_groups:
        bpy.data.node_groups.remove(existing)
    group = bpy.data.node_groups.new(name, "ShaderNodeTree")
    iface = group.interface
    iface.new_socket("Blended", in_out="INPUT", socket_type="NodeSocketColor")
    for k in range(len(directions)):
        iface.new_socket(f"Photo {k}", in_out="INPUT", socket_type="NodeSocketColor")
        iface.new_socket(f"Alpha {k}", in_out="INPUT", socket_type="NodeSocketFloat")
    iface.new_socket("Color", in_out="OUTPUT", socket_type="NodeSocketColor")
    nodes, links = group.nodes, group.links
    gin = nodes.new("NodeGroupInput")
    gout = nodes.new("NodeGroupOutput")
    geo = nodes.new("ShaderNodeNewGeometry")
    colour_sum = weight_sum = None
    for k, c in enumerate(directions):
        dot = nodes.new("ShaderNodeVectorMath")
        dot.operation = "DOT_PRODUCT"
        links.new(geo.outputs["Incoming"], dot.inputs[0])
        dot.inputs[1].default_value = tuple(float(v) for v in c)
        clamp = nodes.new("ShaderNodeMath")
        clamp.operation = "MAXIMUM"
        links.new(dot.outputs["Value"], clamp.inputs[0])
        clamp.inputs[1].default_value = 0.0
        power = nodes.new("ShaderNodeMath")
        power.operation = "POWER"
        links.new(clamp.outputs[0], power.inputs[0])
        power.inputs[1].default_value = sharpness
        weight = nodes.new("ShaderNodeMath")
        weight.operation = "MULTIPLY"
        links.new(power.outputs[0], weight.inputs[0])
        links.new(gin.outputs[f"Alpha {k}"], weight.inputs[1])
        scaled = nodes.new("ShaderNodeVectorMath")
        scaled.operation = "SCALE"
        links.new(gin.outputs[f"Photo {k}"], scaled.inputs[0])
        links.new(weight.outputs[0], scaled.inputs["Scale"])
        if colour_sum is None:
            colour_sum, weight_sum = scaled.outputs[0], weight.outputs[0]
        else:
            add_c = nodes.new("ShaderNodeVectorMath")
            add_c.operation = "ADD"
            links.new(colour_sum, add_c.inputs[0])
            links.new(scaled.outputs[0], add_c.inputs[1])
            add_w = nodes.new("ShaderNodeMath")
            add_w.operation = "ADD"
            links.new(weight_sum, add_w.inputs[0])
            links.new(weight.outputs[0], add_w.inputs[1])
            colour_sum, weight_sum = add_c.outputs[0], add_w.outputs[0]
    safe = nodes.new("ShaderNodeMath")
    safe.operation = "MAXIMUM"
    links.new(weight_sum, safe.inputs[0])
    safe.inputs[1].default_value = 1e-6
    divide = nodes.new("ShaderNodeVectorMath")
    divide.operation = "SCALE"
    inverse = nodes.new("ShaderNodeMath")
    inverse.operation = "DIVIDE"
    inverse.inputs[0].default_value = 1.0
    links.new(safe.outputs[0], inverse.inputs[1])
    links.new(colour_sum, divide.inputs[0])
    links.new(inverse.outputs[0], divide.inputs["Scale"])
    has = nodes.new("ShaderNodeMath")
    has.operation = "GREATER_THAN"
    links.new(weight_sum, has.inputs[0])
    has.inputs[1].default_value = 1e-6
    mix = nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    links.new(has.outputs[0], mix.inputs["Factor"])
    links.new(gin.outputs["Blended"], mix.inputs[6])
    links.new(divide.outputs[0], mix.inputs[7])
    links.new(mix.outputs[2], gout.inputs["Color"])
    return group


def view_dependent_material(name, blended, per_view, directions, uv_map="", existing=None,
                            group_name=GROUP, existing_group=None):
    """A material whose colour is the view-dependent blend of the per-photo textures."""
    mat = textured_material(name, blended, uv_map, existing)
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    bsdf = next(n for n in nodes if n.type == "BSDF_PRINCIPLED")
    base = next(n for n in nodes if n.type == "TEX_IMAGE")
    uv = next(n for n in nodes if n.type == "UVMAP")
    group_node = nodes.new("ShaderNodeGroup")
    group_node.node_tree = view_blend_group(directions, name=group_name, existing=existing_group)
    group_node.location = (-100, 300)
    links.new(base.outputs["Color"], group_node.inputs["Blended"])
    for k, image in enumerate(per_view):
        tex = nodes.new("ShaderNodeTexImage")
        tex.image = image
        tex.location = (-400, 300 - 250 * (k + 1))
        links.new(uv.outputs["UV"], tex.inputs["Vector"])
        links.new(tex.outputs["Color"], group_node.inputs[f"Photo {k}"])
        links.new(tex.outputs["Alpha"], group_node.inputs[f"Alpha {k}"])
    links.new(group_node.outputs["Color"], bsdf.inputs["Base Color"])
    return mat
