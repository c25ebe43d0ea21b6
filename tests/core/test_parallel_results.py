"""``core.texture._parallel``, the bake's photo loop: results in order, and each released once the
caller has moved on (the futures would otherwise hold every photo's arrays to the end)."""
import gc
import os
import weakref

import pytest

from core import texture


class _Result:
    def __init__(self, item):
        self.item = item


@pytest.mark.parametrize("cores", [1, 2, 4])
def test_results_come_in_order_and_are_released_after_use(monkeypatch, cores):
    monkeypatch.setattr(os, "cpu_count", lambda: cores)  # (_parallel reads it per call)
    refs = []
    seen = []
    for result in texture._parallel(_Result, range(6), None, 0.0, 1.0, "item"):
        seen.append(result.item)
        gc.collect()
        # every earlier result is gone: neither the futures nor the generator hold it
        assert [r() is None for r in refs] == [True] * len(refs)
        refs.append(weakref.ref(result))
        del result
    assert seen == list(range(6))
