"""The core never needs Blender: it imports and works with bpy, mathutils and bmesh unimportable."""
import pathlib
import re
import subprocess
import sys

REPO = pathlib.Path(__file__).resolve().parents[2]

BLOCKER = r'''
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("bpy", "mathutils", "bmesh"):
            raise ImportError(f"{name} is blocked by the test")
sys.meta_path.insert(0, Block())
for name in ("bpy", "mathutils", "bmesh"):
    try:
        __import__(name)
    except ImportError:
        pass
    else:
        raise SystemExit(f"{name} was importable")
import pkgutil, importlib, core
names = [i.name for i in pkgutil.walk_packages(core.__path__, "core.") if not i.name.endswith("__main__")]
for name in names:
    importlib.import_module(name)
print("imported", len(names))
'''


def test_every_core_module_imports_with_blender_modules_blocked():
    result = subprocess.run([sys.executable, "-c", BLOCKER], cwd=REPO, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("imported ")


def test_core_command_line_runs_with_blender_modules_blocked():
    code = BLOCKER + "\nfrom core.cli import main\nraise SystemExit(main(['info']))\n"
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert '"facesynth_core"' in result.stdout


def test_no_core_source_imports_blender_or_uses_absolute_self_imports():
    offenders = []
    for path in (REPO / "core").rglob("*.py"):
        for number, line in enumerate(path.read_text().splitlines(), 1):
            if re.match(r"\s*(import|from)\s+(bpy|mathutils|bmesh)\b", line) or re.match(
                    r"\s*(import|from)\s+core\b", line):
                offenders.append(f"{path.relative_to(REPO)}:{number}: {line.strip()}")
    assert not offenders, "core must import no Blender module and only itself relatively:\n" + "\n".join(offenders)
