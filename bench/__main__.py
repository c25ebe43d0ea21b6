"""``python -m bench [NAME ...] [--quick] [--photos DIR [--points points.json]] [--no-align]``: run
benchmarks, record them in docs/benchmarks.md.

``--photos`` (and ``--points``) score a benchmark that accepts them (``leave_one_out_real``) on
another folder of photos, e.g. photos held back from the repository; such runs are printed,
not recorded (the recorded section is the repository's own data set). ``--no-align`` scores
``leave_one_out_real`` with the fit's cameras (without ``python -m core align``); not recorded either.
"""
import argparse
import datetime
import inspect
import os
import pathlib
import platform
import re
import sys

from core.errors import InputError

from . import BENCHMARKS, load

# The modules of requirements/bench.txt: scikit-learn (a baseline) and threadpoolctl (BLAS pinned).
BENCH_REQUIREMENTS = ("sklearn", "threadpoolctl")

DOC = pathlib.Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"


def machine():
    cpu = platform.processor() or platform.machine()
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    memory = ""
    try:
        pages = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        memory = f", {pages / 2**30:.0f} GiB"
    except (ValueError, OSError):
        pass
    import numpy

    return (f"{cpu}, {os.cpu_count()} cores{memory}; {platform.system()} {platform.release()}; "
            f"Python {platform.python_version()}, numpy {numpy.__version__}")


def record(name, title, body):
    text = DOC.read_text() if DOC.exists() else "# Benchmarks\n\nRecorded by `make bench` (`python -m bench`).\n"
    stamp = datetime.datetime.now().strftime("%Y-%m-%d %H:%M")
    section = f"<!-- bench:{name} -->\n## {title}\n\nMachine: {machine()}. Run {stamp}.\n\n{body.strip()}\n<!-- /bench:{name} -->"
    pattern = re.compile(rf"<!-- bench:{re.escape(name)} -->.*?<!-- /bench:{re.escape(name)} -->", re.S)
    text = pattern.sub(lambda _: section, text) if pattern.search(text) else text.rstrip() + "\n\n" + section + "\n"
    DOC.write_text(text)


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__)
    parser.add_argument("names", nargs="*", help=f"benchmarks to run (default all: {BENCHMARKS})")
    parser.add_argument("--quick", action="store_true", help="fewer scenes/repeats, for trying it out")
    parser.add_argument("--photos", metavar="DIR", help="score this folder of photos of one person instead of "
                        "the benchmark's own data (benchmarks that take photos: leave_one_out_real); not recorded")
    parser.add_argument("--points", metavar="points.json", help="with --photos: their feature points (detected or "
                        "clicked; default: detect them with .venv-detect)")
    parser.add_argument("--picture", metavar="PNG", help="with --photos: where to write the side-by-side picture")
    parser.add_argument("--no-align", action="store_true", help="leave_one_out_real: score the fit's cameras "
                        "without python -m core align (the photometric alignment after the fit); not recorded")
    args = parser.parse_args(argv)
    if (args.points or args.picture) and not args.photos:
        parser.error("--points and --picture go with --photos")
    options = {key: getattr(args, key) for key in ("photos", "points", "picture", "no_align") if getattr(args, key)}
    for module in load(args.names):
        takes = inspect.signature(module.run).parameters
        if options and not all(key in takes for key in options):
            parser.error(f"benchmark {module.NAME} does not take --photos/--points/--no-align")
        print(f"[bench] {module.NAME} ...", file=sys.stderr)
        try:
            body = module.run(quick=args.quick, **options)
        except InputError as error:  # bad --photos/--points: one line, as the core's commands do
            print(f"python -m bench {module.NAME}: {error}", file=sys.stderr)
            return 2
        except ModuleNotFoundError as error:
            if error.name not in BENCH_REQUIREMENTS:
                raise
            # requirements/bench.txt is not in .venv-core until `make bench` or `make bench-env`.
            print(f"python -m bench {module.NAME}: needs {error.name}, which {sys.executable} does not have "
                  "(make bench-env adds requirements/bench.txt to .venv-core)", file=sys.stderr)
            return 2
        print(body)
        if not args.quick and not options:
            record(module.NAME, module.TITLE, body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
