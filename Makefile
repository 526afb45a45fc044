# Front door: `make run` (the paper's Case 1) and `make test` (the test suite).
# Each target does its own set-up on a fresh machine: virtual environment, install, FMU build.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# The wheels of the package's dependencies as pip resolves pyproject.toml's (network here, once):
# tests/test_wheel.py installs the wheel from them offline into a fresh environment.
WHEELHOUSE := wheelhouse
WHEELHOUSE_STAMP := $(WHEELHOUSE)/.complete

.PHONY: setup fmus run test test-fast lint bench clean wheelhouse

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

$(WHEELHOUSE_STAMP): pyproject.toml $(STAMP)
	rm -rf $(WHEELHOUSE)
	$(BIN)/pip wheel --quiet --no-build-isolation --wheel-dir $(WHEELHOUSE) .
	rm -f $(WHEELHOUSE)/plumecosim-*.whl
	touch $@

wheelhouse: $(WHEELHOUSE_STAMP)

fmus: $(STAMP)
	$(BIN)/plumecosim build

run: fmus
	$(BIN)/plumecosim run $(ARGS)

lint: $(STAMP)
	$(BIN)/ruff check plumecosim tests bench models
	$(BIN)/ruff format --check plumecosim tests bench models

test: fmus lint $(WHEELHOUSE_STAMP)
	-bash scripts/setup_hil.sh
	$(BIN)/python -m pytest $(PYTEST_ARGS)

# The tier to run after every change (docs/develop.md, Tiers): every test but the slow and the medium ones.
test-fast: fmus lint
	$(BIN)/python -m pytest -m "not slow and not medium" $(PYTEST_ARGS)

bench: fmus
	$(BIN)/pip install --quiet -e '.[bench]'
	for b in bench/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf fmus build out
