"""``facesynth.add_generic_head``: add FaceSynth's default generic head to the scene.

The head comes from the core (``core/data/generic_head.obj``, built by
``scripts/build_generic_head.py``): a whole head with neck, ears, eye and mouth openings and
one UV map. The operator makes it a mesh object in the active collection, stores the default
features' vertex bindings (``landmarks.json``) in the head's state (``head.facesynth.bindings``) (and, so that
they travel with the object, as the object's custom property ``facesynth_landmarks``), fills
the feature list the placement tool steps through, and makes it the active head (it adopts
the photos imported while no head was active, ``services.state.bind_head``).
"""
import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty

from .. import strings
from ..services import points as point_service, state as state_service

# The core's head is in centimetres; Blender scenes are in metres by default.
_UNIT_SCALE = {"METRES": 0.01, "CENTIMETRES": 1.0}


def build_mesh(name, vertices, face_offsets, face_vertices, uvs=None, face_uvs=None):
    """A ``bpy.types.Mesh`` from flat arrays (OBJ-like), filled with ``foreach_set``."""
    mesh = bpy.data.meshes.new(name)
    n_faces = len(face_offsets) - 1
    mesh.vertices.add(len(vertices))
    mesh.vertices.foreach_set("co", np.ascontiguousarray(vertices, dtype=np.float32).reshape(-1))
    mesh.loops.add(len(face_vertices))
    mesh.loops.foreach_set("vertex_index", np.ascontiguousarray(face_vertices, dtype=np.int32))
    mesh.polygons.add(n_faces)
    mesh.polygons.foreach_set("loop_start", np.ascontiguousarray(face_offsets[:-1], dtype=np.int32))
    mesh.polygons.foreach_set("use_smooth", np.ones(n_faces, dtype=bool))
    if uvs is not None and face_uvs is not None:
        layer = mesh.uv_layers.new(name="UVMap")
        layer.data.foreach_set("uv", np.ascontiguousarray(uvs[face_uvs], dtype=np.float32).reshape(-1))
    mesh.update(calc_edges=True)
    mesh.validate(verbose=False)
    return mesh


class FACESYNTH_OT_add_generic_head(bpy.types.Operator):
    bl_idname = "facesynth.add_generic_head"
    bl_label = strings.ADD_HEAD_LABEL
    bl_description = strings.ADD_HEAD_TIP
    bl_options = {"REGISTER", "UNDO"}

    unit: EnumProperty(name=strings.ADD_HEAD_UNIT, description=strings.ADD_HEAD_UNIT_TIP, items=[
        ("METRES", strings.ADD_HEAD_METRES, strings.ADD_HEAD_METRES_TIP),
        ("CENTIMETRES", strings.ADD_HEAD_CENTIMETRES, strings.ADD_HEAD_CENTIMETRES_TIP)],
        default="METRES")
    replace_features: BoolProperty(name=strings.ADD_HEAD_REPLACE, default=True,
                                   description=strings.ADD_HEAD_REPLACE_TIP)

    def execute(self, context):
        from ...core import generic_head
        from ...core.errors import InputError

        try:
            mesh_data, landmarks = generic_head.load_generic_head()
            features = generic_head.default_features()
        except InputError as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        scale = _UNIT_SCALE[self.unit]
        mesh = build_mesh(strings.ADD_HEAD_NAME, mesh_data.vertices * scale, mesh_data.face_offsets,
                          mesh_data.face_vertices, mesh_data.uvs, mesh_data.face_uvs)
        obj = bpy.data.objects.new(strings.ADD_HEAD_NAME, mesh)
        obj["facesynth_landmarks"] = {name: int(v) for name, v in landmarks.items()}
        context.collection.objects.link(obj)
        obj.location = context.scene.cursor.location
        for other in context.view_layer.objects:
            other.select_set(False)
        obj.select_set(True)
        context.view_layer.objects.active = obj

        pending = context.scene.facesynth.pending
        if self.replace_features:  # the new head does not adopt a pending feature list
            pending.features.clear()
        settings = state_service.Workspace(state_service.bind_head(context.scene, obj))
        point_service.set_features(settings, features)
        point_service.set_bindings(settings, landmarks, replace=True)
        self.report({"INFO"}, strings.ADD_HEAD_DONE.format(
            vertices=len(mesh.vertices), features=len(landmarks), unit=self.unit.lower()))
        return {"FINISHED"}


CLASSES = [FACESYNTH_OT_add_generic_head]
