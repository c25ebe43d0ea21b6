"""``make demo``: FaceSynth's main job, headless, through the installed extension's operators.

Installs the built extension zip into an isolated Blender user directory under ``--out`` (the
real user's Blender is never touched), then runs the workflow as a batch script would and
writes its results to ``--out``.
"""
import argparse
import json
import os
import pathlib
import sys
import tempfile
import time


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--zip", required=True, help="the built extension zip")
    parser.add_argument("--out", default="out", help="output folder")
    parser.add_argument("--photos", help="a folder of real photos (with --points)")
    parser.add_argument("--points", help="points.json for --photos")
    args = parser.parse_args(argv)
    out = pathlib.Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp(prefix="blender-user-", dir=out)

    started = time.perf_counter()
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    assert bpy.ops.extensions.package_install_files(
        filepath=str(pathlib.Path(args.zip).resolve()), repo="user_default", enable_on_install=True) == {"FINISHED"}
    print(f"[demo] installed {args.zip} ({time.perf_counter() - started:.1f} s)", file=sys.stderr)
    bpy.ops.facesynth.system_info()
    report = {"stages": [{"name": "install", "seconds": round(time.perf_counter() - started, 3)}]}
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    print(f"[demo] wrote {out / 'report.json'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
