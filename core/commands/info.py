"""``python -m core info``: versions of the core and of what it runs on, as JSON."""
import json
import sys

NAME = "info"
HELP = "print the core's version and its numpy/scipy versions as JSON"


def add_arguments(parser):
    pass


def run(args):
    import numpy

    from .. import __version__

    try:
        import scipy

        scipy_version, scipy_path = scipy.__version__, scipy.__file__
    except ImportError:
        scipy_version = scipy_path = None
    print(json.dumps({
        "facesynth_core": __version__,
        "python": sys.version.split()[0],
        "numpy": numpy.__version__,
        "scipy": scipy_version,
        "scipy_path": scipy_path,
    }))
    return 0
