"""Operators, one module per workflow step; each defines ``CLASSES``.

Names follow Blender's convention: class ``FACESYNTH_OT_<name>``, ``bl_idname =
"facesynth.<name>"``. Operators are thin: they read properties, move data through
``..bridge`` and ``..services``, call the core, and report errors with ``self.report``.
"""
import importlib

_MODULES = [
    "system_info",
    "photos",
    "masks",
    "points",
    "generic_head",
    "placement",
    "tool",
    "fit",
    "capture",
    "bake",
    "refine",
    "eigenfaces",
    "detector_points",
    "animation",
    "export",
    "expressions",
    "detect_features",
]

CLASSES = [cls for name in _MODULES for cls in importlib.import_module(f".{name}", __name__).CLASSES]


def register_extra():
    """What the operator modules add besides classes (the placement tools in the toolbar)."""
    for name in _MODULES:
        module = importlib.import_module(f".{name}", __name__)
        if hasattr(module, "register_extra"):
            module.register_extra()


def unregister_extra():
    """What the operator modules add besides classes (the placement tool's draw handler)."""
    for name in _MODULES:
        module = importlib.import_module(f".{name}", __name__)
        if hasattr(module, "unregister_extra"):
            module.unregister_extra()
