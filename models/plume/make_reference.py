"""Write ``reference_puff.csv``: the Plume FMU's puff test (FMI Cross-Check style CSV).

Exact Gaussian puff (mass 1e4 ppb m^2, width 2 m at t0, k = 1.2 m^2/s, current (0.1, 0.05) m/s)
on a 120 m box at dx = 0.25 m, macro step 1 s, sampled at four fixed points every 5 s. The columns
``c_exact[i]`` hold the exact solution at the same points. Run ``python models/plume/make_reference.py``.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent / "tests"))

from test_plume import REFERENCE_POINTS, reference_puff_run  # noqa: E402

from plumecosim.toolchain.build import build_model  # noqa: E402


def main() -> None:
    fmu, _ = build_model(HERE)
    rows = reference_puff_run(fmu)
    names = ["time", *[f"c[{i}]" for i in range(1, 5)], "total_mass", "mass_out",
             *[f"c_exact[{i}]" for i in range(1, 5)]]  # fmt: skip
    assert len(REFERENCE_POINTS) == 4
    with open(HERE / "reference_puff.csv", "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(names)
        for row in rows:
            writer.writerow([f"{value:.12g}" for value in row])


if __name__ == "__main__":
    main()
