"""Download the wheels the extension bundles (``requirements/wheels.txt``) into a folder.

Each line is ``name==version platform-tag``; wheels already there are kept. Blender's Python
is CPython 3.11 for Blender 4.2 to 5.0, so every wheel is for cp311.
"""
import pathlib
import subprocess
import sys


def main(listing, folder):
    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for line in pathlib.Path(listing).read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        requirement, platform = line.split()
        name, version = requirement.split("==")
        if any(folder.glob(f"{name}-{version}-*{platform}*.whl")):
            continue
        print(f"fetching {requirement} for {platform}", file=sys.stderr)
        subprocess.check_call([
            sys.executable, "-m", "pip", "download", "-q", "--no-deps", "--only-binary=:all:",
            "--python-version", "3.11", "--implementation", "cp", "--platform", platform,
            "-d", str(folder), requirement,
        ])


if __name__ == "__main__":
    main(*sys.argv[1:])
