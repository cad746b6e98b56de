# The README's commands are `make demo`, `make check` and `make test`; each runs `make setup` first.
PY := .venv/bin/python
THREADS ?= 2

.PHONY: setup demo check test lint format bench docs blender-venvs blender-extension _blender-ext-build test-blender

# setup also compiles the Numba kernels once (seconds when they are cached already).
setup:
	@bash .ci/setup-env
	@$(PY) -m baker.warmup

# The demo re-bakes from scratch: it frees its own earlier cache first (the preview it wrote
# into the cache included: preview records it there). tests/test_commands_attacks.py runs these
# lines twice on a small copy of the scene, through the variables.
DEMO_SCENE := examples/drop_on_board/scene.toml
DEMO_CACHE := examples/drop_on_board/cache
DEMO_FRAME := 48
DEMO_PICTURE := $(DEMO_CACHE)/preview_0048.png
demo: setup
	@if [ -d $(DEMO_CACHE) ]; then $(PY) -m plugin.cli free $(DEMO_CACHE) --all; fi
	$(PY) -m plugin.cli bake $(DEMO_SCENE) --progress bar
	$(PY) -m plugin.cli mesh $(DEMO_CACHE) --progress bar
	$(PY) -m plugin.cli info $(DEMO_CACHE)
	$(PY) -m plugin.cli preview $(DEMO_CACHE) --frame $(DEMO_FRAME) -o $(DEMO_PICTURE)

lint: setup
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

format: setup
	$(PY) -m ruff format .
	$(PY) -m ruff check --fix .

docs: setup
	$(PY) -m plugin.cli scene-docs > docs/scene.md

# The edit loop: lint and the fast tier (every test not marked slow), under 2 minutes of CPU.
check: setup lint
	NUMBA_NUM_THREADS=$(THREADS) $(PY) -m pytest -q -m "not slow"

# The library's tests (two pytest workers) and the headless-Blender tests run side by side on one
# Numba thread each: most tests wait on child processes and files, so CI's two cores keep three
# busy. The Blender half's log is printed after.
test: setup lint blender-venvs
	@mkdir -p build; \
	( $(MAKE) --no-print-directory test-blender THREADS=1 > build/test-blender.log 2>&1; \
	  echo $$? > build/test-blender.rc ) & \
	NUMBA_NUM_THREADS=1 $(PY) -m pytest -q -n 2; pytest_rc=$$?; \
	wait; cat build/test-blender.log; blender_rc=$$(cat build/test-blender.rc); \
	echo "make test: pytest exit $$pytest_rc, tests/blender exit $$blender_rc"; \
	[ $$pytest_rc -eq 0 ] && [ $$blender_rc -eq 0 ]

# The Blender extension (plugin/blender/), built with Blender's own extension tool from the bpy
# wheel, and its tests in a real headless Blender: one venv per release (bpy 4.5 LTS and 5.0).
BPY_BUILD := .venv-bpy50
BPY_BUILD_VERSION := 5.0.1
BPY_VENVS := .venv-bpy45:4.5.17 $(BPY_BUILD):$(BPY_BUILD_VERSION)
EXT_VERSION := $(shell sed -n 's/^version = "\(.*\)"/\1/p' plugin/blender/blender_manifest.toml)
EXT_ZIP := dist/capilla-$(EXT_VERSION)-linux_x64.zip
EXT_STAGE := build/blender-extension
BLENDER_EXT = $(BPY_BUILD)/bin/python $(wildcard $(BPY_BUILD)/lib/python3.11/site-packages/bpy/*/scripts/addons_core/bl_pkg/cli/blender_ext.py)

blender-venvs:
	@for pair in $(BPY_VENVS); do tests/blender/setup-env $${pair%%:*} $${pair##*:} || exit 1; done

# The scene schema and the cache layout go into the extension at build time: Blender never
# imports capilla. .ci/blender_extension.py then carries capilla's packages and each platform's
# wheels (downloaded once into build/wheels/) and builds dist/capilla-VERSION-PLATFORM.zip for
# linux_x64, windows_x64, macos_arm64 and macos_x64.
blender-extension: setup
	@tests/blender/setup-env $(BPY_BUILD) $(BPY_BUILD_VERSION)
	@rm -rf $(EXT_STAGE) && mkdir -p $(EXT_STAGE) dist
	@cp plugin/blender/*.py plugin/blender/blender_manifest.toml $(EXT_STAGE)/
	$(PY) -m plugin.cli scene-schema > $(EXT_STAGE)/scene_schema.json
	$(PY) -c 'import json; from baker.cache import layout; print(json.dumps(layout(), indent=1))' > $(EXT_STAGE)/cache_layout.json
	$(MAKE) --no-print-directory -s _blender-ext-build

_blender-ext-build:
	$(PY) .ci/blender_extension.py $(EXT_STAGE) dist $(BLENDER_EXT)

test-blender: blender-venvs blender-extension
	@for pair in $(BPY_VENVS); do \
	  echo "tests/blender on bpy $${pair##*:}"; \
	  CAPILLA_EXTENSION_ZIP=$(CURDIR)/$(EXT_ZIP) CAPILLA=$(CURDIR)/.venv/bin/capilla \
	  NUMBA_NUM_THREADS=$(THREADS) $${pair%%:*}/bin/python -m pytest -q -c tests/blender/pytest.ini tests/blender \
	  || exit 1; done

bench: setup
	$(PY) bench/bake.py
	$(PY) bench/mesh.py
	$(PY) bench/memory.py
	$(PY) bench/cohesion_dt.py
