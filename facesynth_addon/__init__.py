"""The Blender side of FaceSynth: properties, operators, panels and the data bridge.

Every module listed in ``_MODULES`` has ``CLASSES`` (registered in order, unregistered in
reverse) and optional ``register_extra()`` / ``unregister_extra()`` for what is not a class
(properties on ``bpy.types``, handlers). Unregistering removes all of it, so that register,
unregister, register again leaves nothing behind.
"""
import importlib

_MODULES = [
    "properties",
    "operators",
    "panels",
]


def _modules():
    return [importlib.import_module(f".{name}", __name__) for name in _MODULES]


def register():
    import bpy

    for module in _modules():
        for cls in module.CLASSES:
            bpy.utils.register_class(cls)
        if hasattr(module, "register_extra"):
            module.register_extra()


def unregister():
    import bpy

    for module in reversed(_modules()):
        if hasattr(module, "unregister_extra"):
            module.unregister_extra()
        for cls in reversed(module.CLASSES):
            bpy.utils.unregister_class(cls)
