"""Shared fixtures: the FMUs are built once per test session by the real toolchain."""

import signal
from pathlib import Path

import pytest

from plumecosim.toolchain.build import FMUS_DIR, build_all

# The Ctrl-C tests signal the plumecosim processes they start. A process inherits an ignored SIGINT
# (this run started as a background job of a non-interactive shell, or under nohup), but not a handled
# one: handling it here gives every child the default, as a terminal's would have.
signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(scope="session")
def fmus() -> Path:
    """Folder with every model's FMU, built (or found up to date) by ``plumecosim build``."""
    build_all()
    return FMUS_DIR
