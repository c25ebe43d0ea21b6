"""The demo's subject in Blender: procedural skin with eyebrows and lips, and eyeballs.

The skin is a shader-node material on object coordinates (in mm, through ``unit_mm``): two skin
tones mixed by large-scale noise, fine pore noise, redder cheeks and lips, and dark eyebrows
with hair-like streaks, each region a soft ellipsoid placed from the subject's own landmarks.
The eyes are spheres with sclera, iris and pupil. All parameters come from the landmarks, so the
same code dresses any head the demo is given.
"""
import math

import bpy
import numpy as np

import demo_render
from demo_render import srgb_to_linear


def _rgba(srgb):
    return (*[float(v) for v in srgb_to_linear(srgb)], 1.0)


class _Tree:
    """Tiny helper to build a node tree left to right."""

    def __init__(self, material):
        if material.node_tree is None:  # Blender 5.0 makes it already; 4.x on use_nodes
            material.use_nodes = True
        self.nodes = material.node_tree.nodes
        self.links = material.node_tree.links
        self.nodes.clear()
        self.x = 0

    def add(self, kind, **inputs):
        node = self.nodes.new(kind)
        node.location = (self.x, 0)
        self.x += 40
        for key, value in inputs.items():
            if hasattr(value, "is_output") or isinstance(value, bpy.types.NodeSocket):
                self.links.new(value, node.inputs[key])
            else:
                node.inputs[key].default_value = value
        return node

    def link(self, out_socket, in_socket):
        self.links.new(out_socket, in_socket)


def _ellipsoid(tree, coord_mm, centre_mm, semi_axes_mm, tilt_deg=0.0, soft=0.35):
    """A factor 1 inside an ellipsoid (object coordinates in mm), fading to 0 over ``soft`` of its
    size at the border."""
    mapping = tree.nodes.new("ShaderNodeMapping")
    mapping.vector_type = "TEXTURE"   # inverse mapping: (p - centre) rotated back, divided by axes
    tree.link(coord_mm, mapping.inputs["Vector"])
    mapping.inputs["Location"].default_value = [float(v) for v in centre_mm]
    mapping.inputs["Rotation"].default_value = (0.0, math.radians(tilt_deg), 0.0)
    mapping.inputs["Scale"].default_value = [float(v) for v in semi_axes_mm]
    length = tree.add("ShaderNodeVectorMath")
    length.operation = "LENGTH"
    tree.link(mapping.outputs["Vector"], length.inputs[0])
    ramp = tree.add("ShaderNodeMapRange")
    ramp.interpolation_type = "SMOOTHSTEP"
    tree.link(length.outputs["Value"], ramp.inputs["Value"])
    ramp.inputs["From Min"].default_value = 1.0 - soft
    ramp.inputs["From Max"].default_value = 1.0
    ramp.inputs["To Min"].default_value = 1.0
    ramp.inputs["To Max"].default_value = 0.0
    return ramp.outputs["Result"]


def _mix(tree, factor, a, b):
    mix = tree.add("ShaderNodeMix")
    mix.data_type = "RGBA"
    tree.link(factor, mix.inputs["Factor"])
    for socket, value in ((mix.inputs[6], a), (mix.inputs[7], b)):
        if isinstance(value, tuple):
            socket.default_value = value
        else:
            tree.link(value, socket)
    return mix.outputs[2]


def skin_material(anchors, unit_mm, name="FaceSynthDemoSkin", rest_attribute=None):
    """The subject's skin.

    ``anchors`` (object coordinates, head units): "eye_r", "eye_l", "mouth", "mouth_corner_r",
    "mouth_corner_l", "brow_r" and "brow_l" ((K, 3) points along each eyebrow, inner to outer),
    "nose_tip". With ``rest_attribute`` (a point attribute holding the neutral's vertex
    positions) the pattern is laid on those instead of the object coordinates, so that it moves
    with the skin when an expression (a shape key) moves the surface.
    """
    mm = lambda p: np.asarray(p, dtype=np.float64) * unit_mm  # noqa: E731
    material = bpy.data.materials.new(name)
    tree = _Tree(material)
    if rest_attribute:
        coords = tree.add("ShaderNodeAttribute")
        coords.attribute_type = "GEOMETRY"
        coords.attribute_name = rest_attribute
        position = coords.outputs["Vector"]
    else:
        position = tree.add("ShaderNodeTexCoord").outputs["Object"]
    scale = tree.add("ShaderNodeVectorMath")
    scale.operation = "SCALE"
    tree.link(position, scale.inputs[0])
    scale.inputs["Scale"].default_value = float(unit_mm)
    p = scale.outputs["Vector"]                       # object coordinates in mm

    tone = tree.add("ShaderNodeTexNoise")
    tree.link(p, tone.inputs["Vector"])
    tone.inputs["Scale"].default_value = 0.03          # blotches of about 30 mm
    tone.inputs["Detail"].default_value = 3.0
    pores = tree.add("ShaderNodeTexNoise")
    tree.link(p, pores.inputs["Vector"])
    pores.inputs["Scale"].default_value = 0.9          # about 1 mm
    pores.inputs["Detail"].default_value = 1.0
    base = _mix(tree, tone.outputs["Fac"], _rgba((0.80, 0.58, 0.46)), _rgba((0.66, 0.45, 0.35)))
    pore_dark = tree.add("ShaderNodeMapRange")
    tree.link(pores.outputs["Fac"], pore_dark.inputs["Value"])
    pore_dark.inputs["From Min"].default_value = 0.55
    pore_dark.inputs["From Max"].default_value = 0.8
    pore_dark.inputs["To Min"].default_value = 0.0
    pore_dark.inputs["To Max"].default_value = 0.35
    colour = _mix(tree, pore_dark.outputs["Result"], base, _rgba((0.55, 0.36, 0.29)))

    eye_r, eye_l, mouth = mm(anchors["eye_r"]), mm(anchors["eye_l"]), mm(anchors["mouth"])
    iod = float(np.linalg.norm(eye_l - eye_r))
    # Cheeks: a little redder, below and outside the eyes.
    for eye in (eye_r, eye_l):
        side = np.sign(eye[0] - (eye_r[0] + eye_l[0]) / 2)
        centre = eye + np.array([side * 0.25 * iod, -0.1 * iod, -0.55 * iod])
        colour = _mix(tree, _scaled(tree, _ellipsoid(tree, p, centre, (0.4 * iod, 0.5 * iod, 0.35 * iod), soft=0.8), 0.35),
                      colour, _rgba((0.85, 0.45, 0.42)))
    # Lips: an ellipsoid spanning the mouth corners.
    corner_r, corner_l = mm(anchors["mouth_corner_r"]), mm(anchors["mouth_corner_l"])
    half_width = float(np.linalg.norm(corner_l - corner_r)) / 2
    tilt = math.degrees(math.atan2(corner_l[2] - corner_r[2], corner_l[0] - corner_r[0]))
    lips = _ellipsoid(tree, p, mouth, (half_width * 1.02, 0.5 * half_width, 0.38 * half_width), -tilt, soft=0.3)
    colour = _mix(tree, _scaled(tree, lips, 0.85), colour, _rgba((0.66, 0.27, 0.27)))
    # Eyebrows: ellipsoids through each brow's landmarks, with hair-like streaks.
    hair = tree.add("ShaderNodeTexNoise")          # streaks: noise stretched along x
    stretch = tree.add("ShaderNodeVectorMath")
    stretch.operation = "MULTIPLY"
    tree.link(p, stretch.inputs[0])
    stretch.inputs[1].default_value = (0.15, 1.0, 1.0)
    tree.link(stretch.outputs["Vector"], hair.inputs["Vector"])
    hair.inputs["Scale"].default_value = 1.2
    hair.inputs["Detail"].default_value = 2.0
    for key in ("brow_r", "brow_l"):
        brow = mm(anchors[key])
        a, b = brow[0], brow[-1]
        centre = brow.mean(axis=0) + np.array([0.0, 0.0, 1.0])
        half_length = float(np.linalg.norm(b - a)) / 2 * 1.15
        angle = math.degrees(math.atan2(b[2] - a[2], b[0] - a[0]))
        shape = _ellipsoid(tree, p, centre, (half_length, 25.0, 6.5), -angle, soft=0.5)
        streaks = tree.add("ShaderNodeMath")
        streaks.operation = "MULTIPLY"
        tree.link(shape, streaks.inputs[0])
        ramp = tree.add("ShaderNodeMapRange")
        tree.link(hair.outputs["Fac"], ramp.inputs["Value"])
        ramp.inputs["From Min"].default_value = 0.3
        ramp.inputs["From Max"].default_value = 0.7
        ramp.inputs["To Min"].default_value = 0.6
        ramp.inputs["To Max"].default_value = 1.0
        tree.link(ramp.outputs["Result"], streaks.inputs[1])
        colour = _mix(tree, streaks.outputs["Value"], colour, _rgba((0.16, 0.10, 0.07)))

    bsdf = tree.add("ShaderNodeBsdfPrincipled")
    tree.link(colour, bsdf.inputs["Base Color"])
    bsdf.inputs["Roughness"].default_value = 0.55
    out = tree.add("ShaderNodeOutputMaterial")
    tree.link(bsdf.outputs["BSDF"], out.inputs["Surface"])
    return material


def _scaled(tree, factor, amount):
    node = tree.add("ShaderNodeMath")
    node.operation = "MULTIPLY"
    tree.link(factor, node.inputs[0])
    node.inputs[1].default_value = amount
    return node.outputs["Value"]


def eye_material(radius, iris_srgb=(0.32, 0.22, 0.12), name="FaceSynthDemoEye"):
    """Sclera, iris (radius 0.5 of the eyeball's) and pupil, on a sphere whose gaze is local -Y.
    Object coordinates are the sphere's own (its origin at the eye centre)."""
    material = bpy.data.materials.new(name)
    tree = _Tree(material)
    coords = tree.add("ShaderNodeTexCoord")
    normal = tree.add("ShaderNodeVectorMath")
    normal.operation = "NORMALIZE"
    tree.link(coords.outputs["Object"], normal.inputs[0])
    dot = tree.add("ShaderNodeVectorMath")
    dot.operation = "DOT_PRODUCT"
    tree.link(normal.outputs["Vector"], dot.inputs[0])
    dot.inputs[1].default_value = (0.0, -1.0, 0.0)
    iris = tree.add("ShaderNodeMath")
    iris.operation = "GREATER_THAN"
    tree.link(dot.outputs["Value"], iris.inputs[0])
    iris.inputs[1].default_value = math.cos(math.asin(0.5))
    pupil = tree.add("ShaderNodeMath")
    pupil.operation = "GREATER_THAN"
    tree.link(dot.outputs["Value"], pupil.inputs[0])
    pupil.inputs[1].default_value = math.cos(math.asin(0.18))
    noise = tree.add("ShaderNodeTexNoise")
    tree.link(coords.outputs["Object"], noise.inputs["Vector"])
    noise.inputs["Scale"].default_value = 3.0 / radius
    iris_colour = _mix(tree, noise.outputs["Fac"], _rgba(iris_srgb), _rgba(np.array(iris_srgb) * 0.5))
    colour = _mix(tree, iris.outputs["Value"], _rgba((0.92, 0.90, 0.86)), iris_colour)
    colour = _mix(tree, pupil.outputs["Value"], colour, _rgba((0.02, 0.02, 0.02)))
    bsdf = tree.add("ShaderNodeBsdfPrincipled")
    tree.link(colour, bsdf.inputs["Base Color"])
    bsdf.inputs["Roughness"].default_value = 0.2
    out = tree.add("ShaderNodeOutputMaterial")
    tree.link(bsdf.outputs["BSDF"], out.inputs["Surface"])
    return material


def eyeballs(anchors, unit_mm, name="FaceSynthDemoEye", material=None):
    """Two eyeball objects placed behind the lids: centre 11 mm behind the middle of each eye
    (the corners' midpoint), radius 12 mm (a human eyeball is about 24 mm across).
    Returns (objects, their arrays [(vertices, offsets, corners)])."""
    radius = 12.0 / unit_mm
    material = material or eye_material(radius)
    objects, arrays = [], []
    for key in ("eye_r", "eye_l"):
        centre = np.asarray(anchors[key], dtype=np.float64) + np.array([0.0, 11.0 / unit_mm, 0.0])
        verts, offsets, corners = demo_render.uv_sphere((0.0, 0.0, 0.0), radius)
        obj = demo_render.mesh_object(f"{name}_{key[-1]}", verts, offsets, corners)
        obj.location = centre
        obj.data.materials.append(material)
        for poly in obj.data.polygons:
            poly.use_smooth = True
        objects.append(obj)
        arrays.append((verts + centre, offsets, corners))
    return objects, arrays
