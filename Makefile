# FaceSynth developer commands. Each target sets up what it needs the first time:
#   .venv-core     numpy 1.26 (Blender 5.0's), scipy, Pillow, pytest: the core and its tests
#   .venv-numpy2   the same under numpy 2: the core as users run it outside Blender
#   .venv-blender  bpy==5.0.1 and pytest only, like a stock Blender: the add-on tests
#   .venv-detect   the core with MediaPipe's face mesh (numpy 1.26): `python -m core detect` (make .venv-detect)
PYTHON ?= python3.11
CORE_PY    := .venv-core/bin/python
NUMPY2_PY  := .venv-numpy2/bin/python
BLENDER_PY := .venv-blender/bin/python
DETECT_PY  := .venv-detect/bin/python
BLENDER_EXT = $(BLENDER_PY) scripts/blender_ext.py
VERSION := $(shell sed -n 's/^version = "\(.*\)"/\1/p' blender_manifest.toml)
ZIP := dist/facesynth-$(VERSION).zip
DETECTOR_ZIP := dist/facesynth_detector-$(VERSION)-linux_x64.zip
SOURCES := $(shell find core facesynth_addon -name '*.py' -o -name '*.json' -o -name '*.obj') __init__.py blender_manifest.toml

.PHONY: demo test test-core test-numpy2 test-blender test-detect extension extension-split extension-detector extension-detector-all wheel bench bench-env score score-photos-given clean .venv-detect

demo: $(ZIP)
	$(BLENDER_PY) scripts/demo.py --zip $(ZIP) --out out $(if $(PHOTOS),--photos $(PHOTOS)) $(if $(POINTS),--points $(POINTS))

# The core's suite under numpy 1.26 and under numpy 2 side by side (one core each: each is mostly
# single-threaded; 5.5 min each when run one after the other here), each target's output printed
# whole when it ends; then the add-on's and the detector's.
test:
	$(MAKE) --no-print-directory -j2 --output-sync=target test-core test-numpy2
	$(MAKE) --no-print-directory test-blender test-detect

# (each its own --basetemp: two suites at once never share a temporary folder; pytest makes
# that folder but not its parent, which a fresh clone has not)
test-core: .venv-core/.done
	@mkdir -p build
	$(CORE_PY) -m pytest tests/core --basetemp=build/pytest-core

test-numpy2: .venv-numpy2/.done
	@mkdir -p build
	$(NUMPY2_PY) -m pytest tests/core --basetemp=build/pytest-numpy2

test-detect: .venv-detect/.done
	$(DETECT_PY) -m pytest tests/detect

# The Linux zip of `make extension-split` is installed and checked on its own first, then the
# whole add-on suite runs against the all-platform zip.
test-blender: $(ZIP) extension-split $(DETECTOR_ZIP)
	FACESYNTH_ZIP=dist/facesynth-$(VERSION)-linux_x64.zip $(BLENDER_PY) -m pytest tests/blender/test_extension.py
	FACESYNTH_ZIP=$(ZIP) FACESYNTH_DETECTOR_ZIP=$(DETECTOR_ZIP) $(BLENDER_PY) -m pytest tests/blender

extension: $(ZIP)

$(ZIP): .venv-blender/.done .venv-core/.done wheels/.done $(SOURCES)
	mkdir -p dist
	$(BLENDER_EXT) build --source-dir . --output-dir dist
	$(BLENDER_EXT) validate $(ZIP)

# One zip per platform, named as Blender's builder names them (facesynth-<version>-linux_x64.zip ...).
extension-split: .venv-blender/.done wheels/.done
	mkdir -p dist
	$(BLENDER_EXT) build --source-dir . --output-dir dist --split-platforms
	for z in dist/facesynth-$(VERSION)-*.zip; do $(BLENDER_EXT) validate $$z || exit 1; done

# The core as a Python distribution (pyproject.toml): dist/facesynth-<version>-py3-none-any.whl,
# the `facesynth` command (= python -m core) and the import package facesynth_core.
wheel: .venv-core/.done
	mkdir -p dist
	rm -rf build  # setuptools builds in the tree: no stale files from an older build
	$(CORE_PY) -m pip wheel -q --no-deps -w dist .

# The detector extension (detector_extension/, id facesynth_detector): MediaPipe's face mesh as
# wheels for FaceSynth's "Detect Features", one zip per platform (requirements/detector_wheels.txt).
# scripts/build_detector.py fetches the platforms' wheels, builds with Blender's builder
# (--split-platforms) and checks that each zip validates and holds exactly its platform's wheels.
# `make extension-detector`: Linux x64 only (what `make test` and CI build);
# `make extension-detector-all`: Linux x64, Windows x64 and macOS arm64 (about 350 MB of downloads).
DETECTOR_SOURCES := detector_extension/__init__.py detector_extension/blender_manifest.toml requirements/detector_wheels.txt scripts/build_detector.py

extension-detector: $(DETECTOR_ZIP)

$(DETECTOR_ZIP): .venv-blender/.done $(DETECTOR_SOURCES)
	$(BLENDER_PY) scripts/build_detector.py --platforms linux-x64 --out dist

extension-detector-all: .venv-blender/.done $(DETECTOR_SOURCES)
	$(BLENDER_PY) scripts/build_detector.py --out dist

wheels/.done: requirements/wheels.txt .venv-core/.done
	$(CORE_PY) scripts/fetch_wheels.py requirements/wheels.txt wheels
	touch $@

bench: bench-env .venv-blender/.done $(ZIP)
	$(CORE_PY) -m bench

# The benchmarks' baselines and BLAS pinning (requirements/bench.txt), added to .venv-core.
bench-env: .venv-core/.bench-done

.venv-core/.bench-done: requirements/bench.txt .venv-core/.done
	.venv-core/bin/pip install -q -r requirements/bench.txt
	touch $@

# The held-back check on a folder of photos (bench/README.md): each photo left out in turn.
#   make score PHOTOS=DIR [POINTS=points.json] [PICTURE=P.png]
# Without POINTS the points are detected, so the detector's environment is set up too.
score-photos-given:
	@test -n "$(PHOTOS)" || { echo "make score: give PHOTOS=DIR (a folder of photos of one person)" >&2; exit 2; }

score: score-photos-given bench-env $(if $(POINTS),,.venv-detect/.done)
	$(CORE_PY) -m bench leave_one_out_real --photos $(PHOTOS) $(if $(POINTS),--points $(POINTS)) $(if $(PICTURE),--picture $(PICTURE))

.venv-%/.done: requirements/%.txt
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info[:2] == (3, 11) else "$(PYTHON) is Python %d.%d: bpy==5.0.1 needs CPython 3.11 (make PYTHON=/path/to/python3.11 ...)" % sys.version_info[:2])'
	rm -rf .venv-$*
	$(PYTHON) -m venv .venv-$*
	.venv-$*/bin/python -m pip install -q --upgrade pip
	.venv-$*/bin/python -m pip install -q -r requirements/$*.txt
	touch $@

# The detector's environment: requirements/detect.txt is its whole set, installed with --no-deps
# (mediapipe declares jax, sounddevice ... that its face mesh never imports).
.venv-detect: .venv-detect/.done

.venv-detect/.done: requirements/detect.txt
	rm -rf .venv-detect
	$(PYTHON) -m venv .venv-detect
	.venv-detect/bin/python -m pip install -q --upgrade pip
	.venv-detect/bin/python -m pip install -q --no-deps -r requirements/detect.txt
	touch $@

clean:
	rm -rf dist wheels out out.previous build .venv-core .venv-numpy2 .venv-blender .venv-detect detector_extension/wheels
