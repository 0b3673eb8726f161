# The two README commands: `make run` (set up, build the FMU, run the tilt scenarios) and
# `make test` (set up, lint, run the tests). Both create the virtual environment when needed.
# Ecos (ecospy) needs Debian's libtbb12, installed here when missing, and its bundled runner
# binaries may come without the execute bit. The native FMU's tests cross-compile a win64 DLL
# (gcc-mingw-w64) and run it under Wine, and run valgrind: installed when missing.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test fmu native bench soak sweep bench-sweep lint clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	$(BIN)/python -c 'import ctypes.util, sys; sys.exit(ctypes.util.find_library("tbb") is None)' \
	    || { apt-get update -qq && apt-get install -y -qq libtbb12; }
	ECOS_BIN=$$($(BIN)/python -c 'import importlib.util, pathlib; print(pathlib.Path(importlib.util.find_spec("ecospy").origin).parent / "binaries")') \
	    && chmod +x "$$ECOS_BIN/ecos" "$$ECOS_BIN/proxyfmu"
	command -v x86_64-w64-mingw32-gcc >/dev/null && command -v wine64 >/dev/null \
	    && command -v valgrind >/dev/null \
	    || { apt-get update -qq && apt-get install -y -qq gcc-mingw-w64-x86-64 wine64 valgrind; }
	touch $(STAMP)

fmu: $(STAMP)
	$(BIN)/python build_fmu.py
	$(BIN)/twip-fmu build-controller -o dist/TWIP_LQR.fmu
	$(BIN)/python -m twip_fmu.ssp --controller dist/TWIP_LQR.fmu

native: $(STAMP)
	$(BIN)/python build_fmu.py --native

run: fmu
	$(BIN)/twip-fmu run-all --out out
	$(BIN)/twip-fmu closed-loop scenarios/closed_loop --out out/closed_loop

lint: $(STAMP)
	$(BIN)/ruff check .

test: lint
	$(BIN)/python -m pytest

bench: fmu
	$(BIN)/python benchmarks/bench_fmpy.py --callgrind
	$(BIN)/python benchmarks/bench_importers.py
	$(BIN)/python benchmarks/bench_native.py --callgrind

sweep: fmu
	$(BIN)/twip-fmu sweep scenarios/sweeps/fall_time_grid.toml --out out/sweeps
	$(BIN)/twip-fmu sweep scenarios/sweeps/tilt_monte_carlo.toml --out out/sweeps
	$(BIN)/twip-fmu sweep scenarios/sweeps/recovery_monte_carlo.toml --out out/sweeps
	$(BIN)/twip-fmu sweep scenarios/sweeps/recovery_torque_grid.toml --out out/sweeps

bench-sweep: fmu
	$(BIN)/python benchmarks/bench_sweep.py

soak: fmu
	$(BIN)/python -m twip_fmu.soak --steps 1000000 --cycles 1000

clean:
	rm -rf dist out build .pytest_cache
