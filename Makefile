# The README's two commands are `make demo` and `make test`; both run `make setup` first.
PY := .venv/bin/python
THREADS ?= 2

.PHONY: setup demo test lint format bench docs

setup:
	@bash .ci/setup-env

# The demo re-bakes from scratch: it frees its own earlier cache first.
DEMO_CACHE := examples/drop_on_board/cache
demo: setup
	@if [ -d $(DEMO_CACHE) ]; then $(PY) -m plugin.cli free $(DEMO_CACHE) --all; fi
	$(PY) -m plugin.cli bake examples/drop_on_board/scene.toml --progress bar
	$(PY) -m plugin.cli mesh $(DEMO_CACHE) --progress bar
	$(PY) -m plugin.cli info $(DEMO_CACHE)
	$(PY) -m plugin.cli preview $(DEMO_CACHE) --frame 48 -o $(DEMO_CACHE)/preview_0048.png

lint: setup
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

format: setup
	$(PY) -m ruff format .
	$(PY) -m ruff check --fix .

docs: setup
	$(PY) -m plugin.cli scene-docs > docs/scene.md

test: setup lint
	NUMBA_NUM_THREADS=$(THREADS) $(PY) -m pytest -q

bench: setup
	$(PY) bench/bake.py
	$(PY) bench/mesh.py
	$(PY) bench/memory.py
	$(PY) bench/cohesion_dt.py
