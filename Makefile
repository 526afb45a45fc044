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
# The hardware-in-the-loop tests are part of `make test`: it fails when scripts/setup_hil.sh cannot
# install the AVR tools or plumecosim does not find them (what the hil tests' fixtures ask).
# `make test HIL=off` is the one way to run without them: it deselects them (-m "not hil") and says so.
# pytest-xdist: one test process per core, each test file in one process (its module fixtures made
# once); `make test WORKERS=0` runs in one process (docs/develop.md, Tiers)
WORKERS ?= auto
PARALLEL := $(if $(filter 0,$(WORKERS)),,-n $(WORKERS) --dist loadfile)
HIL ?= on
ifeq ($(HIL),off)
HIL_SELECT := -m "not hil"
else ifneq ($(HIL),on)
$(error HIL=$(HIL): expected HIL=on (the default) or HIL=off)
endif
HIL_CHECK := import sys; from plumecosim.hil.emulator import toolchain_missing as missing; \
	sys.exit(missing() and f"make test: the HIL tests cannot run: {missing()}; make test HIL=off runs the others")

.PHONY: setup fmus run test test-fast lint bench clean wheelhouse hil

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

# The AVR toolchain and simavr, installed and found, or an error naming what is missing.
hil: $(STAMP)
	bash scripts/setup_hil.sh
	$(BIN)/python -c '$(HIL_CHECK)'

test: fmus lint $(WHEELHOUSE_STAMP) $(if $(HIL_SELECT),,hil)
	@$(if $(HIL_SELECT),echo 'make test HIL=off: the hil tests are deselected ($(HIL_SELECT)); the AVR tools are neither installed nor checked')
	$(BIN)/python -m pytest $(PARALLEL) $(HIL_SELECT) $(PYTEST_ARGS)

# The tier to run after every change (docs/develop.md, Tiers): every test but the slow and the medium ones.
test-fast: fmus lint
	$(BIN)/python -m pytest $(PARALLEL) -m "not slow and not medium" $(PYTEST_ARGS)

bench: fmus
	$(BIN)/pip install --quiet -e '.[bench]'
	for b in bench/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

# The measured and derived figures of README.md and the models' readmes, written by the commands that
# measure them (docs/develop.md, Measured figures); each script's --check only compares.
.PHONY: tables
tables: fmus
	$(BIN)/python scripts/readme_tables.py
	$(BIN)/python scripts/verify_tables.py
	$(BIN)/python scripts/model_figures.py
	$(BIN)/python scripts/interop_table.py
	$(BIN)/python scripts/readme_figures.py
	$(BIN)/python scripts/turbulence_figures.py
	$(BIN)/python scripts/wash_figures.py

clean:
	rm -rf fmus build out
