"""Thin command-line wrappers over the core's functions, one module per command.

Each module defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``
and is listed in ``COMMANDS``. A command reads its inputs (raising ``InputError`` for bad
ones), calls the functions that do the work, and writes its outputs with
``core.outputs.StagedOutputs``.
"""
import importlib

# Module names under core/commands, in the order ``--help`` lists them.
COMMANDS = [
    "info",
    "features",
    "fit",
    "expression",
    "deform",
    "eigenfaces",
    "bake",
    "refine",
    "align",
    "import_points",
    "morph",
    "detect",
    "propose",
]


def load_commands(only=None):
    """The command modules, in ``COMMANDS`` order; with ``only`` (a command's name as typed,
    e.g. "import-points"), just that one when there is such a command (a command line names one
    command: importing the other eleven, most of the cost of starting, is not needed)."""
    if only is not None:
        name = only.replace("-", "_")
        if name in COMMANDS:
            module = importlib.import_module(f".{name}", __name__)
            if module.NAME == only:
                return [module]
    return [importlib.import_module(f".{name}", __name__) for name in COMMANDS]
