"""FaceSynth core: the Blender-independent engine.

Pighin, Hecker, Lischinski, Szeliski and Salesin, "Synthesizing Realistic Facial Expressions
from Photographs", SIGGRAPH 1998, and Turk and Pentland's Eigenfaces (1991).

Functions take and return numpy arrays. Nothing here imports ``bpy``, ``mathutils`` or
``bmesh``; imports are relative, so that the package works both as ``core`` (from the
repository root, ``python -m core ...``) and as ``bl_ext.<repo>.facesynth.core`` inside the
Blender extension. File formats (``../shared/FORMATS.md``) are read and written by the
modules named after them; image files (Pillow) are touched only by the command line.
"""
__version__ = "0.1.0"
