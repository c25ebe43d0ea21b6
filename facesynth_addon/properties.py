"""FaceSynth's data stored in the .blend: ``Scene.facesynth`` (settings and workflow state).

Data kept here survives save and reload and takes part in undo, unlike Python globals.
"""
import bpy


class FaceSynthSettings(bpy.types.PropertyGroup):
    """Per-scene settings of the FaceSynth workflow."""


CLASSES = [FaceSynthSettings]


def register_extra():
    bpy.types.Scene.facesynth = bpy.props.PointerProperty(type=FaceSynthSettings)


def unregister_extra():
    del bpy.types.Scene.facesynth
