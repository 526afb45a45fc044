"""The cost of the propellers' wash (``wash``, models/plume/readme.md, "The propellers' wash") in Case 1.

Run as ``python bench/bench_wash.py [repeats]`` (default 5). Case 1 with the paper's law, no output
files: the stepping loop's wall time per base step with the windowed prop-wash diffusivity (Case 1 as
it is), with no effect of the vessel on the plume, and with the jets (``scenarios/wash_case1.toml``),
the three alternating, in the same run; for Case 1's 60 s and for a 10 min mission (the parcels of a
longer patrol alive together). Prints each variant's fastest loop and its ratio to Case 1 measured
alongside, never a stored figure.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from scenario_loop import loop_time

from plumecosim.toolchain.build import build_all

REPO = Path(__file__).resolve().parent.parent
SCENARIOS = REPO / "scenarios"
VARIANTS = {
    "Case 1 (windowed prop-wash)": (SCENARIOS / "paper_case1.toml", []),
    "no vessel effect": (SCENARIOS / "paper_case1.toml", ["plume.vessel_mixing=false"]),
    "the propellers' jets": (SCENARIOS / "wash_case1.toml", []),
}


def main() -> None:
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    build_all()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        loop_time(SCENARIOS / "wash_case1.toml", folder / "warm", [])  # imports, first loads
        for label, extra in (("60 s", []), ("10 min", ["experiment.stop=600"])):
            times: dict[str, list[float]] = {name: [] for name in VARIANTS}
            for k in range(repeats if label == "60 s" else max(1, repeats // 2)):
                for n, (name, (scenario, overrides)) in enumerate(VARIANTS.items()):
                    seconds, steps = loop_time(scenario, folder / f"{label[:2]}{k}{n}", [*overrides, *extra])
                    times[name].append(seconds / steps)
            base, best_of = min(times["Case 1 (windowed prop-wash)"]), len(times[name])
            print(f"Case 1, paper law, {label} (best of {best_of}, per base step of the whole loop):")
            for name, values in times.items():
                print(f"  {name:28s} {1e6 * min(values):8.1f} us  ({min(values) / base:.3f} of Case 1)")


if __name__ == "__main__":
    main()
