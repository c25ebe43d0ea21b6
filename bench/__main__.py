"""``python -m bench [NAME ...] [--quick]``: run benchmarks, record them in docs/benchmarks.md."""
import argparse
import datetime
import os
import pathlib
import platform
import re
import sys

from . import BENCHMARKS, load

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
    args = parser.parse_args(argv)
    for module in load(args.names):
        print(f"[bench] {module.NAME} ...", file=sys.stderr)
        body = module.run(quick=args.quick)
        print(body)
        if not args.quick:
            record(module.NAME, module.TITLE, body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
