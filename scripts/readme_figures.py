"""The README's figures of the integrity controller's harder classes (issue 27) and of the 900 s,
40 ppb mission in a box sized for it (issue 28): each is a
``plumecosim run`` of a bundled scenario with overrides, whose ``trajectory.png`` and
``tracking.png`` are copied into ``docs/img/`` as ``<name>_trajectory.png`` and
``<name>_tracking.png``. Run from the checkout: ``.venv/bin/python scripts/readme_figures.py``."""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
IMG = ROOT / "docs" / "img"
#: name -> (scenario, overrides)
FIGURES = {
    "integrity_sensor_faults": ("sensor_faults_case1", ("controller=integrity",)),
    "integrity_acquisition_50m": (
        "paper_case1",
        (
            "controller=integrity",
            "scenario.domain=auto",
            "experiment.stop=120",
            "usv.x0=0.0",
            "usv.y0=-57.0",
            "usv.psi0=-1.5707963267948966",
        ),
    ),
    "long_mission_40ppb": (
        "paper_case1",
        ("controller.c0=40", "experiment.stop=900", "scenario.domain=auto", "scenario.snapshot_interval=10"),
    ),
    "integrity_20_minutes": (
        "paper_case1",
        (
            "controller=integrity",
            "scenario.domain=auto",
            "experiment.stop=1200",
            "scenario.snapshot_interval=10",
        ),
    ),
}


def main() -> int:
    IMG.mkdir(parents=True, exist_ok=True)
    for name, (scenario, overrides) in FIGURES.items():
        with tempfile.TemporaryDirectory() as folder:
            command = [sys.executable, "-m", "plumecosim", "run", scenario, "--out", folder, "-q"]
            command += [part for value in overrides for part in ("--set", value)]
            subprocess.run(command, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
            for figure in ("trajectory", "tracking"):
                shutil.copyfile(Path(folder) / f"{figure}.png", IMG / f"{name}_{figure}.png")
        print(f"docs/img/{name}_trajectory.png, docs/img/{name}_tracking.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
