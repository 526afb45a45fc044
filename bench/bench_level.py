"""The cost of the Plume FMU's level curve (``level_distance``, models/plume/readme.md) in Case 1.

Run as ``python bench/bench_level.py [repeats]`` (default 5). Case 1 with the robust controller, no
output files: the stepping loop's wall time with the plume's ``level`` set to c0 (what the scenario
runner does) against ``plume.level=0`` (off), the two alternating, in the same run. Prints each pair's
ratio (on / off) and the fastest of each against each other: the baseline is the off run measured
alongside, never a stored figure. Also the plume's case with the transport every step
(``transport_period = 0``: the contour traced on the whole grid every step).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from plumecosim.mission.scenario import run_scenario
from plumecosim.toolchain.build import build_all

REPO = Path(__file__).resolve().parent.parent
SCENARIO = REPO / "scenarios" / "paper_case1.toml"


def loop_time(folder: Path, overrides: list[str]) -> float:
    """The stepping loop's wall time (s) of one run (the plume's spin-up excluded)."""
    metrics = run_scenario(SCENARIO, folder, overrides, keep=())
    assert metrics["status"] == "ok", metrics
    return float(metrics["loop_wall_time_s"])


def main() -> None:
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    build_all()
    base = ["controller=robust"]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        loop_time(folder / "warm", base)  # imports and the FMUs' first load outside the figures
        for label, extra in (
            ("transport period 0.2 s", []),
            ("transport every step", ["plume.transport_period=0"]),
        ):
            on, off = [], []
            for k in range(repeats):
                off.append(loop_time(folder / f"off{k}{len(extra)}", [*base, *extra, "plume.level=0"]))
                on.append(loop_time(folder / f"on{k}{len(extra)}", [*base, *extra]))
            ratios = sorted(a / b for a, b in zip(on, off, strict=True))
            print(
                f"Case 1, robust, {label}: loop on {min(on):.3f} s, off {min(off):.3f} s (best of {repeats})"
            )
            print(
                f"  level on / off: fastest {min(on) / min(off):.3f}, pairs {ratios[0]:.3f}-{ratios[-1]:.3f} "
                f"(median {ratios[len(ratios) // 2]:.3f})"
            )


if __name__ == "__main__":
    main()
