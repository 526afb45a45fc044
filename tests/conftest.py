"""Shared fixtures: the FMUs are built once per test session by the real toolchain."""

from pathlib import Path

import pytest

from plumecosim.toolchain.build import FMUS_DIR, build_all


@pytest.fixture(scope="session")
def fmus() -> Path:
    """Folder with every model's FMU, built (or found up to date) by ``plumecosim build``."""
    build_all()
    return FMUS_DIR
