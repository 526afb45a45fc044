"""Where plumecosim finds its files: the models, the built FMUs, the scenarios and the hardware.

Every other module takes these paths from here.
"""

from __future__ import annotations

from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
REPO_ROOT = PACKAGE_DIR.parent
MODELS_DIR = REPO_ROOT / "models"
FMUS_DIR = REPO_ROOT / "fmus"
SCENARIOS_DIR = REPO_ROOT / "scenarios"
HARDWARE_DIR = REPO_ROOT / "hardware"
GLUE_DIR = PACKAGE_DIR / "toolchain" / "fmi_c"
DEFAULT_SCENARIO = SCENARIOS_DIR / "paper_case1.toml"
