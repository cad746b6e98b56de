# The README's two commands are `make demo` and `make test`; both run `make setup` first.
PY := .venv/bin/python
THREADS ?= 2

.PHONY: setup demo test lint format bench docs

setup:
	@bash .ci/setup-env

demo: setup
	$(PY) -m plugin.cli bake examples/drop_on_board/scene.toml --progress bar --threads $(THREADS) --overwrite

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
