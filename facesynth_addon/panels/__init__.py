"""The sidebar tab View3D > Sidebar > FaceSynth: one module per panel, listed in workflow order."""
import importlib

_MODULES = [
    "main",
    "workflow",
    "expressions",
    "eigenfaces",
]

CLASSES = [cls for name in _MODULES for cls in importlib.import_module(f".{name}", __name__).CLASSES]
