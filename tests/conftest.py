"""Shared fixtures: the FMUs are built once per test session by the real toolchain."""

import signal
from pathlib import Path

import pytest

from plumecosim.toolchain.build import FMUS_DIR, MODELS_DIR, build_all, build_model

# The Ctrl-C tests signal the plumecosim processes they start. A process inherits an ignored SIGINT
# (this run started as a background job of a non-interactive shell, or under nohup), but not a handled
# one: handling it here gives every child the default, as a terminal's would have.
signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(scope="session")
def fmus() -> Path:
    """Folder with every model's FMU, built (or found up to date) by ``plumecosim build``."""
    build_all()
    return FMUS_DIR


@pytest.fixture(scope="session")
def counter() -> Path:
    """The Counter FMU: it ends the run at ``stop_at`` (fmi2Discard with fmi2Terminated)."""
    fmu, _ = build_model(MODELS_DIR / "counter")
    return fmu


@pytest.fixture
def counter_system(tmp_path: Path, counter: Path, fmus: Path):
    """Writes the Counter (ends at 0.55 s) next to a Lag as a system file: a run stops at 0.55 s, not 1."""

    def write(scheme: str = "gauss-seidel", signals: str = '"c.*"') -> Path:
        path = tmp_path / "counter.toml"
        path.write_text(f"""
[experiment]
stop = 1.0
step = 0.1
scheme = "{scheme}"
[components.c]
fmu = "{counter}"
parameters = {{ stop_at = 0.55 }}
[components.lag]
fmu = "{fmus / "Lag.fmu"}"
[record]
signals = [{signals}]
""")
        return path

    return write
