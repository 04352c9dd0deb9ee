# b14d — every target creates the virtual environment itself, so a fresh clone needs nothing else.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test bench lint typecheck clean venv

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	touch $(STAMP)

venv: $(STAMP)

## The main job: the daemon on the simulated robot — collect, learn, map, stream.
run: $(STAMP)
	$(BIN)/b14d demo

## The whole test suite, with lint and type checks.
test: $(STAMP)
	$(BIN)/ruff check b14d drivers behaviors mapping tests benchmarks
	$(BIN)/mypy
	$(BIN)/python -m pytest -q

## Benchmarks: print figures (speed and memory targets are checked here, not in tests).
bench: $(STAMP)
	$(BIN)/python -m benchmarks

lint: $(STAMP)
	$(BIN)/ruff check b14d drivers behaviors mapping tests benchmarks

typecheck: $(STAMP)
	$(BIN)/mypy

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache
