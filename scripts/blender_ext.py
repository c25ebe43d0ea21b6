"""Run Blender's own extension tool (``build``, ``validate``) with this Python.

Uses a ``blender`` binary on PATH when there is one (``blender --command extension ...``);
otherwise the ``blender_ext.py`` that ships inside the pinned ``bpy`` package.
"""
import os
import shutil
import subprocess
import sys


def builder_command():
    blender = shutil.which("blender")
    if blender and not os.environ.get("FACESYNTH_USE_BPY_BUILDER"):
        return [blender, "--factory-startup", "--command", "extension"]
    import importlib.util

    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        sys.exit("scripts/blender_ext.py: neither a `blender` binary nor the bpy module was found")
    bpy_dir = list(spec.submodule_search_locations)[0]
    for version in sorted(os.listdir(bpy_dir), reverse=True):
        tool = os.path.join(bpy_dir, version, "scripts", "addons_core", "bl_pkg", "cli", "blender_ext.py")
        if os.path.isfile(tool):
            return [sys.executable, tool]
    sys.exit(f"scripts/blender_ext.py: no blender_ext.py inside {bpy_dir}")


if __name__ == "__main__":
    sys.exit(subprocess.call(builder_command() + sys.argv[1:]))
