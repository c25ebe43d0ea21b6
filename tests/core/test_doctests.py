"""The examples in core's docstrings run and print what they say (numpydoc "Examples", as
scikit-image's): an example that went stale fails here, under numpy 1.26 and numpy 2.

The modules are imported as the other tests import them (``core.*``), so that an example's
expected ``core.errors.InputError: ...`` line matches. (``pytest --doctest-modules core``, run
from the repository, imports them as ``<folder>.core.*``, because the repository is itself a
package, the extension's entry point, and fails on those lines for that reason alone.)
"""
import doctest
import importlib
import pathlib
import pkgutil

import pytest

import core

CORE = pathlib.Path(core.__file__).parent


def _source(name):
    path = CORE.parent / (name.replace(".", "/") + ".py")
    return path if path.is_file() else CORE.parent / name.replace(".", "/") / "__init__.py"


MODULES = sorted(name for name in ["core"] + [i.name for i in pkgutil.walk_packages([str(CORE)], prefix="core.")]
                 if not name.endswith("__main__") and ">>> " in _source(name).read_text(encoding="utf-8"))


def test_the_examples_are_found():
    # (were the discovery above broken, the test below would pass on nothing)
    assert len(MODULES) >= 20, MODULES


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name):
    module = importlib.import_module(name)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    report, examples = [], 0
    for test in doctest.DocTestFinder(exclude_empty=True).find(module, name):
        examples += len(test.examples)
        runner.run(test, out=report.append)
    assert examples > 0, f"{name}: '>>> ' in the source but no docstring example found"
    assert runner.failures == 0, "".join(report)
