# The two README commands: `make run` (set up, build the FMU, run the tilt scenarios) and
# `make test` (set up, lint, run the tests). Both create the virtual environment when needed.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test fmu bench lint clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

fmu: $(STAMP)
	$(BIN)/python build_fmu.py

run: fmu
	$(BIN)/twip-fmu run-all --out out

lint: $(STAMP)
	$(BIN)/ruff check .

test: lint
	$(BIN)/python -m pytest

bench: fmu
	$(BIN)/python benchmarks/bench_fmpy.py --callgrind

clean:
	rm -rf dist out build .pytest_cache
