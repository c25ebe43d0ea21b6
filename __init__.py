"""FaceSynth as a Blender extension: the zip's entry point.

Everything that touches ``bpy`` lives in ``facesynth_addon/``; the Blender-independent engine
in ``core/`` is bundled beside it and imported as ``<this package>.core``.
"""
from .facesynth_addon import register, unregister  # noqa: F401
