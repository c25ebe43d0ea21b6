"""Build the FaceSynth Detector extension (``detector_extension/``) one zip per platform, and check
each zip: Blender's ``validate`` passes and it holds exactly its platform's wheels.

``python scripts/build_detector.py [--platforms linux-x64,windows-x64,macos-arm64] [--out dist]``
(default: every platform of the manifest; ``make extension-detector`` passes ``linux-x64``, what CI
builds, ``make extension-detector-all`` none). Run with the Python of ``.venv-blender`` (its pip
downloads the wheels, its ``bpy`` carries Blender's extension builder).

1. The wheels of the chosen platforms are fetched (``scripts/fetch_wheels.py``, from
   ``requirements/detector_wheels.txt``; those already in ``detector_extension/wheels`` are kept).
2. The manifest's ``wheels`` must be the requirements list, one file per line (name, version and
   platform tag), so that the two cannot drift apart.
3. Blender's builder builds with ``--split-platforms`` from a staged copy of the extension whose
   manifest lists the chosen platforms and their wheels only: the builder needs every wheel it
   lists on disk, and a Linux-only build must not download the others.
4. Each zip: ``validate``; its ``[build.generated]`` platform is its own; the ``.whl`` files in it
   are exactly the wheels the requirements list gives that platform (the truth here is the list's
   platform tags, read by ``platforms_of_tag`` below, not the builder's own filter); each is the
   downloaded file, byte for byte in size. Prints each zip's size (the README states them).
"""
import argparse
import os
import pathlib
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile

REPO = pathlib.Path(__file__).resolve().parents[1]
SOURCE = REPO / "detector_extension"
LISTING = REPO / "requirements" / "detector_wheels.txt"
WHEELS = SOURCE / "wheels"

sys.path.insert(0, str(REPO / "scripts"))
import fetch_wheels  # noqa: E402


def platforms_of_tag(tag, every):
    """The Blender platforms a wheel's platform tag serves, among those the manifest declares.

    "any" (pure Python) serves all; a macOS universal2 wheel serves arm64 (and x64, which the
    extension does not declare).
    """
    if tag == "any":
        return set(every)
    if "linux" in tag and tag.endswith("x86_64"):
        found = {"linux-x64"}
    elif tag == "win_amd64":
        found = {"windows-x64"}
    elif tag.startswith("macosx_") and tag.endswith(("_arm64", "_universal2")):
        found = {"macos-arm64"}
    else:
        sys.exit(f"{LISTING}: no Blender platform for the wheel tag {tag!r}")
    return found & set(every)


def listed():
    """(name, version, tag) per line of requirements/detector_wheels.txt."""
    rows = []
    for line in LISTING.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            requirement, tag = line.split()
            name, version = requirement.split("==")
            rows.append((name, version, tag))
    return rows


def wheel_of(row, names):
    """The one wheel file name among ``names`` that a requirements row stands for."""
    name, version, tag = row
    found = [n for n in names if n.startswith(f"{name}-{version}-") and tag in n.removesuffix(".whl").split("-")[-1]]
    if len(found) != 1:
        sys.exit(f"{LISTING}: {name}=={version} {tag} matches {len(found)} wheels {found} "
                 f"(detector_extension/blender_manifest.toml or {WHEELS})")
    return found[0]


def staged_manifest(text, platforms, wheels):
    """The manifest's text with ``platforms`` and ``wheels`` replaced (everything else kept)."""
    text, n_platforms = re.subn(r"^platforms = \[.*?\]$",
                                "platforms = [" + ", ".join(f'"{p}"' for p in platforms) + "]",
                                text, flags=re.M)
    text, n_wheels = re.subn(r"^wheels = \[\n.*?^\]$",
                             "wheels = [\n" + "".join(f'  "./wheels/{w}",\n' for w in wheels) + "]",
                             text, flags=re.M | re.S)
    if (n_platforms, n_wheels) != (1, 1):
        sys.exit(f"{SOURCE / 'blender_manifest.toml'}: expected one `platforms = [...]` line and one "
                 "`wheels = [` ... `]` block")
    return text


def builder(*args):
    return subprocess.run([sys.executable, str(REPO / "scripts" / "blender_ext.py"), *map(str, args)],
                          capture_output=True, text=True)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--platforms", help="comma-separated Blender platforms (default: the manifest's)")
    parser.add_argument("--out", default=str(REPO / "dist"))
    args = parser.parse_args(argv)
    manifest_text = (SOURCE / "blender_manifest.toml").read_text()
    manifest = tomllib.loads(manifest_text)
    every = manifest["platforms"]
    chosen = args.platforms.split(",") if args.platforms else list(every)
    unknown = sorted(set(chosen) - set(every))
    if unknown:
        sys.exit(f"{unknown} not among the manifest's platforms {every}")
    rows = listed()

    # 2. The manifest lists exactly the requirements' wheels (checked before any download).
    manifest_wheels = [w.removeprefix("./wheels/") for w in manifest["wheels"]]
    by_row = {row: wheel_of(row, manifest_wheels) for row in rows}
    if sorted(by_row.values()) != sorted(manifest_wheels):
        extra = sorted(set(manifest_wheels) - set(by_row.values()))
        sys.exit(f"detector_extension/blender_manifest.toml lists wheels not in {LISTING.name}: {extra}")
    expected = {p: sorted(w for row, w in by_row.items() if p in platforms_of_tag(row[2], every)) for p in chosen}

    # 1. Fetch the chosen platforms' wheels only.
    wanted = [row for row in rows if platforms_of_tag(row[2], every) & set(chosen)]
    filtered = REPO / "build" / "detector_wheels.txt"
    filtered.parent.mkdir(parents=True, exist_ok=True)
    filtered.write_text("".join(f"{n}=={v} {t}\n" for n, v, t in wanted))
    fetch_wheels.main(filtered, WHEELS)

    # 3. Stage and build.
    stage = REPO / "build" / "detector_extension"
    shutil.rmtree(stage, ignore_errors=True)
    shutil.copytree(SOURCE, stage, ignore=shutil.ignore_patterns("wheels", "__pycache__"))
    (stage / "wheels").mkdir()
    staged = [w for w in manifest_wheels if any(w in expected[p] for p in chosen)]   # manifest order
    for wheel in staged:
        try:
            os.link(WHEELS / wheel, stage / "wheels" / wheel)
        except OSError:
            shutil.copy2(WHEELS / wheel, stage / "wheels" / wheel)
    (stage / "blender_manifest.toml").write_text(staged_manifest(manifest_text, chosen, staged))
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result = builder("build", "--source-dir", stage, "--output-dir", out, "--split-platforms")
    if result.returncode != 0:
        sys.exit("Blender's builder failed:\n" + result.stdout + result.stderr)

    # 4. Check each zip.
    failures = []
    for platform in chosen:
        before = len(failures)
        path = out / f"{manifest['id']}-{manifest['version']}-{platform.replace('-', '_')}.zip"
        if not path.is_file():
            failures.append(f"{path}: not built")
            continue
        result = builder("validate", path)
        if result.returncode != 0:
            failures.append(f"{path}: Blender's validate failed: {(result.stdout + result.stderr).strip()}")
        with zipfile.ZipFile(path) as archive:
            generated = tomllib.loads(archive.read("blender_manifest.toml").decode()).get("build", {}).get("generated", {})
            inside = {pathlib.PurePosixPath(i.filename).name: i.file_size for i in archive.infolist()
                      if i.filename.endswith(".whl")}
        if generated.get("platforms") != [platform]:
            failures.append(f"{path}: its manifest is for {generated.get('platforms')}, not [{platform!r}]")
        extra, missing = sorted(set(inside) - set(expected[platform])), sorted(set(expected[platform]) - set(inside))
        if extra:
            failures.append(f"{path}: wheels not for {platform}: {extra}")
        if missing:
            failures.append(f"{path}: {platform}'s wheels missing: {missing}")
        wrong = [w for w, size in inside.items() if (WHEELS / w).is_file() and (WHEELS / w).stat().st_size != size]
        if wrong:
            failures.append(f"{path}: wheels differ from the downloaded files: {wrong}")
        print(f"{path.relative_to(REPO) if path.is_relative_to(REPO) else path}: {len(inside)} wheels, "
              f"{path.stat().st_size / 1e6:.0f} MB ({path.stat().st_size} bytes), "
              f"{'valid, exactly its wheels' if len(failures) == before else 'FAILED'}")
    shutil.rmtree(stage, ignore_errors=True)
    if failures:
        sys.exit("\n".join(failures))


if __name__ == "__main__":
    main()
