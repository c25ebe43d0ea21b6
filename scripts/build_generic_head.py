"""Write the default generic head and feature set into core/data/ from core/generic_head.py.

    .venv-core/bin/python scripts/build_generic_head.py          # (re)write the files
    .venv-core/bin/python scripts/build_generic_head.py --check  # exit 1 if they are stale

"Stale" is decided on the numbers, not the bytes (``core.generic_head.stale_files``): another
processor may print a rounded coordinate one unit off in its last digit.

Writes generic_head.obj (the mesh, cm, Blender axes), generic_head_landmarks.json (every
default feature bound to a vertex), generic_head_ibug68.json (the 300-W 68 points, for tests
and importers) and features.json (the default feature set, FORMATS.md format).
"""
import argparse
import pathlib
import sys

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from core import generic_head  # noqa: E402
from core.outputs import StagedOutputs  # noqa: E402


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only check that the files are current")
    args = parser.parse_args(argv)
    files = generic_head.generated_files()
    if args.check:
        stale = generic_head.stale_files(files)
        for name, why in stale.items():
            print(f"stale: core/data/{name}: {why}", file=sys.stderr)
        return 1 if stale else 0
    with StagedOutputs() as out:
        for name, text in files.items():
            out.write_text(generic_head.DATA_DIR / name, text)
    for name in files:
        (generic_head.DATA_DIR / name).chmod(0o644)
        print(f"wrote core/data/{name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
