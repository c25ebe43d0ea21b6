"""Materials for the baked texture: a plain textured material and the view-dependent one
(per-photo textures blended by view direction in a node group).

View-dependent texture mapping (Pighin et al. 1998, section 4.2; the seed's slide: m^k(u, v) =
F^k P^k V^k(d)): at a shading point the colour is

    C = sum_k m^k V^k(d) C^k / sum_k m^k V^k(d),

with C^k photo k's own texture, m^k = F^k P^k S^k its per-texel weight map from the bake
(visibility x positional certainty x feathering, ``core.texture.bake_texture(per_view=True)``,
stored as the "Weight k" image), and V^k(d) the seed's view similarity
(``core.view_dependent.view_weights``: only the photos bracketing the view direction d count,
V^k = d . d^k - d^l . d^(l+1), normalised to sum 1). The node tree evaluates V^k as the
fixed list of cells of ``core.view_dependent.view_cells`` (the smallest spherical triangle of
photo directions containing d, else the pair of photos whose azimuths bracket d's, else the
nearest photo), one chain of "first cell that contains d" selections, with plain Math and
Vector Math nodes: no OSL, no drivers. Everything is in the head's object space: d is
Geometry > Incoming turned by a Vector Transform (world to object), the photo directions d^k
(from the head's centre toward each camera) are stored in object space, so moving, turning or
animating the head object keeps the same photos for the same view of the face.
Where the weights of the chosen photos are faint (sum_k m^k V^k under m0, ``SOFT_WEIGHT``,
as the core bake's ``soft_weight``) the blend fades into the view-independent texture:
C = (sum_k m^k V^k C^k + max(0, m0 - W) B) / max(W, m0), W = sum_k m^k V^k.
"""
import bpy
import numpy as np

GROUP = "FaceSynth View Blend"
#: m0 of the fade into the view-independent texture (``core.texture.bake_texture``'s default
#: ``soft_weight``).
SOFT_WEIGHT = 0.1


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


class _Builder:
    """Small helpers that add Math / Vector Math nodes to a node tree and return output sockets;
    an argument is a socket or a constant."""

    def __init__(self, tree):
        self.nodes, self.links = tree.nodes, tree.links

    def _node(self, kind, operation, inputs, clamp=False):
        node = self.nodes.new(kind)
        node.operation = operation
        if clamp:
            node.use_clamp = True
        for socket, value in zip(node.inputs, inputs):
            if isinstance(value, bpy.types.NodeSocket):
                self.links.new(value, socket)
            elif value is not None:
                socket.default_value = tuple(float(v) for v in value) if np.ndim(value) else float(value)
        return node

    def math(self, operation, a, b=None, c=None, clamp=False):
        return self._node("ShaderNodeMath", operation, [a, b, c], clamp).outputs[0]

    def dot(self, a, b):
        return self._node("ShaderNodeVectorMath", "DOT_PRODUCT", [a, b]).outputs["Value"]

    def vector(self, operation, a, b=None, scale=None):
        node = self._node("ShaderNodeVectorMath", operation, [a, b])
        if scale is not None:
            value = node.inputs["Scale"]
            if isinstance(scale, bpy.types.NodeSocket):
                self.links.new(scale, value)
            else:
                value.default_value = float(scale)
        return node.outputs["Vector"]

    def total(self, values):
        out = values[0]
        for v in values[1:]:
            out = self.math("ADD", out, v)
        return out

    def largest(self, values):
        out = values[0]
        for v in values[1:]:
            out = self.math("MAXIMUM", out, v)
        return out


def _view_similarity(b, d, cells):
    """Sockets V^k (unnormalised, sum > 0) of ``cells`` (``core.view_dependent.view_cells``) at
    the unit object-space direction socket ``d``: the first cell containing d gives them.
    Clamps use Math's own clamp to [0, 1] on (x / 2), exact for x in [-2, 2]: the weights are
    halved, which the normalisation undoes."""
    D = cells["directions"]
    K = len(D)
    dots = [b.dot(d, D[k]) for k in range(K)]
    V = [0.0] * K
    taken = None                      # 1 once a cell has claimed d

    def claim(inside):
        nonlocal taken
        if taken is None:
            selected, taken = inside, inside
        else:
            selected = b.math("MULTIPLY", inside, b.math("SUBTRACT", 1.0, taken))
            taken = b.math("MAXIMUM", taken, inside)
        return selected

    def add(k, weight, selected):
        V[k] = b.math("MULTIPLY_ADD", weight, selected, V[k]) if isinstance(V[k], bpy.types.NodeSocket) \
            else b.math("MULTIPLY", weight, selected)

    for tri in cells["triangles"]:
        coef = [b.dot(d, row) for row in tri["inverse"]]
        inside = b.math("GREATER_THAN", b.math("MINIMUM", b.math("MINIMUM", coef[0], coef[1]), coef[2]), -1e-7)
        selected = claim(inside)
        corner = [b.math("MULTIPLY_ADD", dots[k], 0.5, -0.5 * tri["s"], clamp=True) for k in tri["corners"]]
        # Obtuse triangles where d . d^k <= s at all three corners: the coefficients instead.
        none = b.math("LESS_THAN", b.total(corner), 1e-9)
        for k, w, c in zip(tri["corners"], corner, coef):
            add(k, b.math("MULTIPLY_ADD", b.math("MULTIPLY", c, 0.5, clamp=True), none, w), selected)
    if cells["pairs"]:
        e1, e2 = cells["frame"]
        azimuth = b.math("ARCTAN2", b.dot(d, e2), b.dot(d, e1))
        for pair in cells["pairs"]:
            from_low = b.math("SUBTRACT", 1.0, b.math("LESS_THAN", azimuth, pair["low"]))  # az >= low
            to_high = b.math("LESS_THAN", azimuth, pair["high"])                            # az < high
            inside = b.math("MAXIMUM" if pair["wraps"] else "MULTIPLY", from_low, to_high)
            selected = claim(inside)
            for k in pair["corners"]:
                add(k, b.math("MULTIPLY_ADD", dots[k], 0.5, -0.5 * pair["c"], clamp=True), selected)
    # Nothing left (outside the photos' range, far above the bracketing arc): the nearest photo.
    live = [v for v in V if isinstance(v, bpy.types.NodeSocket)]
    empty = b.math("LESS_THAN", b.total(live), 1e-9) if live else 1.0
    best = b.largest(dots)
    for k in range(K):
        nearest = b.math("GREATER_THAN", b.math("SUBTRACT", dots[k], best), -1e-7)
        V[k] = b.math("MULTIPLY_ADD", nearest, empty, V[k]) if isinstance(V[k], bpy.types.NodeSocket) \
            else b.math("MULTIPLY", nearest, empty)
    return V


def view_blend_group(cells, soft_weight=SOFT_WEIGHT, name=GROUP, existing=None):
    """The node group: inputs "Blended" (the view-independent texture), "Photo k" colours and
    "Weight k" (m^k, the bake's per-texel weight of photo k); output "Color", and "Weight" (the
    normalised W = sum_k m^k V^k). ``cells``: ``core.view_dependent.view_cells`` of the photo
    directions in the head's object space. ``existing`` (this set's earlier group) is replaced;
    others are never looked up by name."""
    if existing is not None and existing.name in bpy.data.node_groups:
        bpy.data.node_groups.remove(existing)
    K = len(cells["directions"])
    group = bpy.data.node_groups.new(name, "ShaderNodeTree")
    iface = group.interface
    iface.new_socket("Blended", in_out="INPUT", socket_type="NodeSocketColor")
    for k in range(K):
        iface.new_socket(f"Photo {k}", in_out="INPUT", socket_type="NodeSocketColor")
        iface.new_socket(f"Weight {k}", in_out="INPUT", socket_type="NodeSocketFloat")
    iface.new_socket("Color", in_out="OUTPUT", socket_type="NodeSocketColor")
    iface.new_socket("Weight", in_out="OUTPUT", socket_type="NodeSocketFloat")
    group["facesynth_directions"] = [float(v) for v in np.ravel(cells["directions"])]
    nodes = group.nodes
    gin = nodes.new("NodeGroupInput")
    gout = nodes.new("NodeGroupOutput")
    b = _Builder(group)
    geo = nodes.new("ShaderNodeNewGeometry")
    to_object = nodes.new("ShaderNodeVectorTransform")
    to_object.vector_type, to_object.convert_from, to_object.convert_to = "VECTOR", "WORLD", "OBJECT"
    b.links.new(geo.outputs["Incoming"], to_object.inputs["Vector"])
    d = b.vector("NORMALIZE", to_object.outputs["Vector"])
    V = _view_similarity(b, d, cells)
    norm = b.total(V)
    m = [b.math("MULTIPLY", gin.outputs[f"Weight {k}"], V[k]) for k in range(K)]
    colour = None
    for k in range(K):
        scaled = b.vector("SCALE", gin.outputs[f"Photo {k}"], scale=m[k])
        colour = scaled if colour is None else b.vector("ADD", colour, scaled)
    total = b.math("DIVIDE", b.total(m), norm)              # W, with V normalised to sum 1
    fade = b.math("MAXIMUM", b.math("SUBTRACT", soft_weight, total), 0.0)
    colour = b.vector("ADD", b.vector("SCALE", colour, scale=b.math("DIVIDE", 1.0, norm)),
                      b.vector("SCALE", gin.outputs["Blended"], scale=fade))
    colour = b.vector("SCALE", colour, scale=b.math("DIVIDE", 1.0, b.math("MAXIMUM", total, soft_weight)))
    b.links.new(colour, gout.inputs["Color"])
    b.links.new(total, gout.inputs["Weight"])
    return group


def view_dependent_material(name, blended, per_view, weights, cells, uv_map="", existing=None,
                            group_name=GROUP, existing_group=None, soft_weight=SOFT_WEIGHT):
    """A material whose colour is the view-dependent blend of the per-photo textures
    ``per_view`` weighted by the per-photo weight images ``weights`` (m^k, Non-Color)."""
    mat = textured_material(name, blended, uv_map, existing)
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    bsdf = next(n for n in nodes if n.type == "BSDF_PRINCIPLED")
    base = next(n for n in nodes if n.type == "TEX_IMAGE")
    uv = next(n for n in nodes if n.type == "UVMAP")
    group_node = nodes.new("ShaderNodeGroup")
    group_node.node_tree = view_blend_group(cells, soft_weight, name=group_name, existing=existing_group)
    group_node.location = (-100, 300)
    links.new(base.outputs["Color"], group_node.inputs["Blended"])
    for k, (image, weight) in enumerate(zip(per_view, weights)):
        tex = nodes.new("ShaderNodeTexImage")
        tex.image = image
        tex.location = (-400, 300 - 500 * (k + 1))
        links.new(uv.outputs["UV"], tex.inputs["Vector"])
        links.new(tex.outputs["Color"], group_node.inputs[f"Photo {k}"])
        weight_tex = nodes.new("ShaderNodeTexImage")
        weight_tex.image = weight
        weight_tex.location = (-400, 50 - 500 * (k + 1))
        links.new(uv.outputs["UV"], weight_tex.inputs["Vector"])
        links.new(weight_tex.outputs["Color"], group_node.inputs[f"Weight {k}"])
    links.new(group_node.outputs["Color"], bsdf.inputs["Base Color"])
    return mat
