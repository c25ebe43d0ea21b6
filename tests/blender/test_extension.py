"""The extension is real: built by Blender's builder, validated, installed from the zip into a
stock Blender (this environment has no scipy of its own), enabled, used, disabled, removed."""
import importlib
import os
import pathlib
import re
import subprocess
import sys
import tomllib
import zipfile

import bpy
import addon_utils

from blender_session import EXTENSION_MODULE, REPO, USER_RESOURCES


def test_environment_is_a_stock_blender_without_scipy():
    # The test environment itself has bpy and pytest only; scipy must come from the zip.
    assert importlib.util.find_spec("scipy") is None or "extensions" in importlib.util.find_spec("scipy").origin


def test_zip_passes_blenders_validate(extension_zip):
    result = subprocess.run([sys.executable, str(REPO / "scripts" / "blender_ext.py"), "validate", str(extension_zip)],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def test_zip_holds_the_addon_core_and_wheels_but_no_dev_files(extension_zip):
    """Also for one of ``make extension-split``'s zips: the builder then writes the zip's own
    platform and wheels under ``[build.generated]`` in the zip's manifest."""
    archive = zipfile.ZipFile(extension_zip)
    names = archive.namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names
    assert "core/__init__.py" in names and "facesynth_addon/__init__.py" in names
    manifest = tomllib.loads((REPO / "blender_manifest.toml").read_text())
    generated = tomllib.loads(archive.read("blender_manifest.toml").decode()).get("build", {}).get("generated", {})
    platforms = generated.get("platforms", manifest["platforms"])
    wheels = generated.get("wheels", manifest["wheels"])
    assert set(wheels) <= set(manifest["wheels"]) and set(platforms) <= set(manifest["platforms"])
    tags = {"linux-x64": "manylinux", "windows-x64": "win_amd64", "macos-arm64": "macosx"}
    for platform in platforms:   # every platform the zip is for carries its scipy
        assert any(tags[platform] in wheel and "/scipy-" in wheel for wheel in wheels), (platform, wheels)
    for wheel in wheels:
        assert wheel.removeprefix("./") in names, f"{wheel} missing from {extension_zip.name}"
    assert sorted(n for n in names if n.endswith(".whl")) == sorted(w.removeprefix("./") for w in wheels)
    leaked = [n for n in names if re.match(r"(tests|bench|docs|scripts|\.venv[^/]*|dist|out)/", n) or "__pycache__" in n]
    assert not leaked, leaked


def test_manifest_wheels_match_the_wheel_list_make_downloads():
    manifest = tomllib.loads((REPO / "blender_manifest.toml").read_text())
    listed = [line.split() for line in (REPO / "requirements" / "wheels.txt").read_text().splitlines()
              if line.strip() and not line.startswith("#")]
    assert len(listed) == len(manifest["wheels"])
    for (requirement, platform), wheel in zip(listed, manifest["wheels"]):
        name, version = requirement.split("==")
        assert wheel.startswith(f"./wheels/{name}-{version}-cp311-") and platform in wheel


def test_installed_into_isolated_user_directory_and_scipy_comes_from_its_wheels(installed):
    assert pathlib.Path(installed.__file__).resolve().is_relative_to(pathlib.Path(USER_RESOURCES).resolve())
    import scipy
    import scipy.linalg  # a compiled submodule, so the wheel really works

    assert pathlib.Path(scipy.__file__).resolve().is_relative_to(pathlib.Path(USER_RESOURCES).resolve()), scipy.__file__
    assert scipy.linalg.det([[2.0, 0.0], [0.0, 3.0]]) == 6.0


def test_bundled_core_is_a_subpackage_of_the_extension(installed):
    core = sys.modules[EXTENSION_MODULE + ".core"] if EXTENSION_MODULE + ".core" in sys.modules else \
        importlib.import_module(EXTENSION_MODULE + ".core")
    assert core.__name__ == "bl_ext.user_default.facesynth.core"
    assert pathlib.Path(core.__file__).resolve().is_relative_to(pathlib.Path(USER_RESOURCES).resolve())


def test_operator_runs_in_background_mode(empty_scene):
    assert bpy.ops.facesynth.system_info.poll()
    assert bpy.ops.facesynth.system_info() == {"FINISHED"}


def _facesynth_classes():
    return sorted(name for name in dir(bpy.types) if name.startswith("FACESYNTH_"))


def _facesynth_properties():
    """Our properties on the ID types an add-on hangs them on (Scene.facesynth, ...)."""
    found = {}
    for type_name in ("Scene", "Object", "Mesh", "Image", "Material", "Camera", "Collection", "WindowManager"):
        names = sorted(p for p in dir(getattr(bpy.types, type_name)) if p.lower().startswith("facesynth"))
        if names:
            found[type_name] = names
    return found


def _facesynth_tools():
    """The FaceSynth tools in the 3D View's toolbar and their keymaps (``bpy.utils.register_tool``)."""
    from bl_ui.space_toolsystem_common import ToolSelectPanelHelper

    cls = ToolSelectPanelHelper._tool_class_from_space_type("VIEW_3D")
    ids = []
    for item in cls._tools["OBJECT"]:
        for tool in (item if type(item) is tuple else (item,)):  # a ToolDef is a namedtuple itself
            if tool is not None and str(getattr(tool, "idname", "")).startswith("facesynth."):
                ids.append(tool.idname)
    keyconfigs = bpy.context.window_manager.keyconfigs
    keymaps = [km.name for kc in (keyconfigs.default, keyconfigs.addon) if kc is not None
               for km in kc.keymaps if "facesynth" in km.name.lower()]
    return sorted(ids), sorted(keymaps)


def test_register_unregister_register_leaves_nothing_behind(installed, capfd):
    capfd.readouterr()
    classes = _facesynth_classes()
    assert classes, "no FACESYNTH_ class registered"
    properties = _facesynth_properties()
    assert {"facesynth", "facesynth_eigenfaces"} <= set(properties.get("Scene", ()))
    handlers_before = {name: len(getattr(bpy.app.handlers, name)) for name in dir(bpy.app.handlers)
                       if isinstance(getattr(bpy.app.handlers, name), list)}
    tools = _facesynth_tools()
    assert tools[0] == ["facesynth.bind_tool", "facesynth.place_tool"] and len(tools[1]) == 4, tools  # default and add-on keyconfigs
    addon_utils.disable(EXTENSION_MODULE, default_set=True)
    assert _facesynth_classes() == []
    assert _facesynth_properties() == {}, "properties left on Blender types after disabling"
    assert _facesynth_tools() == ([], []), "tools or their keymaps left in the toolbar after disabling"
    handlers_off = {name: len(getattr(bpy.app.handlers, name)) for name in handlers_before}
    assert all(handlers_off[n] <= handlers_before[n] for n in handlers_before)
    addon_utils.enable(EXTENSION_MODULE, default_set=True)
    assert _facesynth_classes() == classes
    addon_utils.disable(EXTENSION_MODULE, default_set=True)
    addon_utils.enable(EXTENSION_MODULE, default_set=True)
    assert _facesynth_classes() == classes
    assert _facesynth_properties() == properties
    assert _facesynth_tools() == tools
    handlers_after = {name: len(getattr(bpy.app.handlers, name)) for name in handlers_before}
    assert handlers_after == handlers_before
    out, err = capfd.readouterr()
    assert "Error" not in out + err and "Traceback" not in out + err, out + err


def test_zz_disable_and_uninstall(installed):
    # Runs last in this module (pytest keeps file order): the artist's disable and remove.
    addon_utils.disable(EXTENSION_MODULE, default_set=True)
    assert not hasattr(bpy.ops.facesynth, "system_info") or _facesynth_classes() == []
    assert bpy.ops.extensions.package_uninstall(repo_index=_user_repo_index(), pkg_id="facesynth") == {"FINISHED"}
    assert EXTENSION_MODULE not in {m.__name__ for m in addon_utils.modules()}
    assert not (pathlib.Path(USER_RESOURCES) / "extensions" / "user_default" / "facesynth").exists()
    # Leave the session as it found it for test files that follow.
    assert bpy.ops.extensions.package_install_files(
        filepath=os.environ.get("FACESYNTH_ZIP") or str(sorted((REPO / "dist").glob("facesynth-*.zip"))[-1]),
        repo="user_default", enable_on_install=True) == {"FINISHED"}


def _user_repo_index():
    for index, repo in enumerate(bpy.context.preferences.extensions.repos):
        if repo.module == "user_default":
            return index
    raise AssertionError("no user_default repository")
