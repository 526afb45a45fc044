"""The cost of a current from a file (``[scenario] currents``, models/plume/readme.md, "Currents from a
file") in Case 1.

Run as ``python bench/bench_currents.py [repeats]`` (default 5). Case 1 with the paper's law, no output
files: the stepping loop's wall time per base step with the plume's built-in uniform current, with the
same current from a file (the same bits: a Courant number per face instead of one per sweep) and with
the tidal example (``scenarios/tidal_case1.toml``: the faces' velocities blended in time every
interval), the three alternating, in the same run; at the scenarios' 0.2 s transport period and with
the transport every step. Prints each variant's fastest loop and its ratio to the built-in current
measured alongside, never a stored figure.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np
from scenario_loop import loop_time

from plumecosim.mission.currents import write_current_netcdf
from plumecosim.toolchain.build import build_all

REPO = Path(__file__).resolve().parent.parent
SCENARIOS = REPO / "scenarios"


def main() -> None:
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    build_all()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        side, times = np.array([-50.0, 50.0]), np.array([-200.0, 100.0])  # Case 1's box and run, covered
        uniform = write_current_netcdf(
            folder / "uniform.nc", side, side, times, np.full((2, 2, 2), -0.06), np.full((2, 2, 2), 0.08)
        )
        variants = {
            "built-in current": (SCENARIOS / "paper_case1.toml", []),
            "uniform from a file": (SCENARIOS / "paper_case1.toml", [f"scenario.currents={uniform}"]),
            "tidal from a file": (SCENARIOS / "tidal_case1.toml", []),
        }
        loop_time(SCENARIOS / "tidal_case1.toml", folder / "warm", [])  # imports, first loads
        for label, extra in (
            ("transport period 0.2 s", []),
            ("transport every step", ["plume.transport_period=0"]),
        ):
            times: dict[str, list[float]] = {name: [] for name in variants}
            for k in range(repeats):
                for n, (name, (scenario, overrides)) in enumerate(variants.items()):
                    seconds, steps = loop_time(scenario, folder / f"{label[:3]}{k}{n}", [*overrides, *extra])
                    times[name].append(seconds / steps)
            base = min(times["built-in current"])
            print(f"Case 1, paper law, {label} (best of {repeats}, per base step of the whole loop):")
            for name, values in times.items():
                print(f"  {name:22s} {1e6 * min(values):8.1f} us  ({min(values) / base:.3f} of the built-in)")


if __name__ == "__main__":
    main()
