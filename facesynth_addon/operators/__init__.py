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
    "align",
    "refine",
    "eigenfaces",
    "detector_points",
    "animation",
    "export",
    "expressions",
    "detect_features",
]

CLASSES = [cls for name in _MODULES for cls in importlib.import_module(f".{name}", __name__).CLASSES]


def own_copies_first(cls):
    """Wrap an undoable operator's ``invoke`` and ``execute`` so that, before it runs, every head
    sharing generated objects with another (a Shift+D copy) gets its own copies
    (``services.own_copies``), in the operator's undo step: the one place of that rule, for every
    operator that writes (the ones with UNDO; the others only read)."""
    from .. import strings
    from ..services import own_copies

    def separate(operator):
        for head, owner in own_copies.separate_shared():
            operator.report({"INFO"}, strings.OWN_COPIES_MADE.format(head=head.name, owner=owner.name))

    # Blender counts a registered function's arguments (defaults included): closures, not defaults
    execute, invoke = getattr(cls, "execute", None), getattr(cls, "invoke", None)
    if execute is not None:
        def wrapped_execute(self, context):
            separate(self)
            return execute(self, context)
        wrapped_execute.__doc__ = execute.__doc__
        cls.execute = wrapped_execute
    if invoke is not None:
        def wrapped_invoke(self, context, event):
            separate(self)
            return invoke(self, context, event)
        wrapped_invoke.__doc__ = invoke.__doc__
        cls.invoke = wrapped_invoke
    return cls


for _cls in CLASSES:
    if "UNDO" in getattr(_cls, "bl_options", ()):
        own_copies_first(_cls)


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
