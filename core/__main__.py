"""``python -m core COMMAND ...``: see ``core.cli``."""
from .cli import run

run()
