"""The two kinds of failure the core reports.

``InputError`` is bad input: the message names the file (and, for JSON, the path of the
offending value) and what was expected, e.g. ``points.json: photos[2].points.nose_tip: expected
[x, y] of two finite numbers, got [12.0]``. The command line turns it into exit 2 with that one
line; the add-on into ``self.report({'ERROR'}, ...)``.

``Cancelled`` is raised when a progress callback asks a long computation to stop.
"""


class InputError(ValueError):
    """Bad input; ``str(error)`` is the one line to show the user."""

    def __init__(self, message, source=None):
        self.source = source
        super().__init__(f"{source}: {message}" if source else message)


class Cancelled(RuntimeError):
    """The caller's progress callback asked to stop."""


def report_progress(progress, fraction, message=""):
    """Call ``progress(fraction, message)`` if given; raise ``Cancelled`` if it returns False.

    The contract for every long-running core function: ``progress`` is an optional callable
    taking a fraction in [0, 1] and a short status text. Returning ``False`` (not ``None``)
    asks the computation to stop, which it does by raising ``Cancelled``.
    """
    if progress is not None and progress(float(fraction), message) is False:
        raise Cancelled(message or "cancelled")
