"""FaceSynth benchmarks: each module measures FaceSynth and its named baseline in one run.

A benchmark module defines ``NAME``, ``TITLE`` and ``run(quick=False) -> str``, the Markdown
section (a table and what it shows) that ``python -m bench`` records in
``docs/benchmarks.md`` between ``<!-- bench:NAME -->`` markers, beside the machine it ran on.
Targets are stated and checked in the section; tests never time anything.
"""
import importlib

# Module names under bench/, in the order docs/benchmarks.md lists them.
BENCHMARKS = [
    "eigenfaces",
    "rbf",
    "fit",
    "warm_refit",
    "bind_click",
    "generic_head",
    "texture",
    "expression",
    "detect",
    "texture_select",
    "bake_speed",
    "leave_one_out",
    "refine",
    "leave_one_out_real",
    "leave_one_out_views",
]


def load(names=None):
    chosen = names or BENCHMARKS
    unknown = sorted(set(chosen) - set(BENCHMARKS))
    if unknown:
        raise SystemExit(f"unknown benchmark(s) {unknown}; known: {BENCHMARKS}")
    return [importlib.import_module(f".{name}", __name__) for name in chosen]
