"""The Blender session the add-on tests share: real ``bpy``, an isolated user directory.

``BLENDER_USER_RESOURCES`` is set before ``bpy`` is imported, so the user config and installed
extensions go to a temporary folder and the real user's Blender is never touched.
"""
import os
import pathlib
import tempfile

REPO = pathlib.Path(__file__).resolve().parents[2]
USER_RESOURCES = tempfile.mkdtemp(prefix="facesynth-blender-user-")
os.environ["BLENDER_USER_RESOURCES"] = USER_RESOURCES

import bpy  # noqa: E402,F401  (must follow BLENDER_USER_RESOURCES)

EXTENSION_MODULE = "bl_ext.user_default.facesynth"
