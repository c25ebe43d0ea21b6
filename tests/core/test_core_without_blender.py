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


WORK = r'''
import numpy as np
from core import eigenfaces as ef
from core.camera import Camera, look_at
from core.rbf import deform

rng = np.random.default_rng(0)
spec = ef.Preprocessing(size=(8, 10))
bases = rng.random((3, 10, 8))
faces = [bases[i // 3] + 0.05 * rng.random((10, 8)) for i in range(9)]
X = ef.preprocess_many(faces, spec)
model = ef.train(X, [f"p{i // 3}" for i in range(9)], spec, components=4)
assert [r.nearest for r in ef.recognise(model, X)] == [f"p{i // 3}" for i in range(9)]

centres = rng.random((6, 3))
moved = deform(centres, centres, centres + 0.1)
assert np.allclose(moved, centres + 0.1, atol=1e-6)

R, t = look_at([0.0, -5.0, 0.0], [0.0, 0.0, 0.0])
camera = Camera(R, t, 100.0, (50.0, 50.0), 100, 100)
assert np.allclose(camera.project(np.zeros((1, 3))), [[50.0, 50.0]])
print("worked")
'''


def test_core_computes_with_blender_modules_blocked():
    """Not only imports: training and recognition, an RBF warp and a projection run."""
    result = subprocess.run([sys.executable, "-c", BLOCKER + WORK], cwd=REPO, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines()[-1] == "worked"
