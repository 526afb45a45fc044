"""Multirate plume on Case 1: the plume's own transport period, and the master's decimation.

Run as ``python bench/bench_multirate.py [P ...]`` (default 0.1 0.2 0.25 0.5 1). The reference, measured
in the same run, is the converged run: macro step 0.0125 s with the plume's whole transport every step
(``transport_period = 0``), with three noise seeds (the metrics' noise). Against it, at the scenarios'
0.05 s step:

- ``transport_period = 0``: the whole plume every step (the scenarios' choice before the transport period);
- ``transport_period = P``: the plume's advection and uniform diffusion in periods of P, its prop-wash
  every step (models/plume/readme.md);
- the master's multirate (``decimation = d`` on the plume, P = 0): ``exchange_every_step`` (the sensors
  sample the held field at the vessel's current positions; the prop-wash too only every d steps) and
  without it (libcosim's hold: the concentrations too are held for d steps).

Prints each run's wall time (set-up, spin-up, stepping; no output files) as a ratio to the 0.05 s
run's and the changes of Case 1's metrics against the converged run of the same seed.
"""

from __future__ import annotations

import re
import sys
import tempfile
from pathlib import Path

from plumecosim.mission.scenario import run_scenario
from plumecosim.toolchain.build import build_all

REPO = Path(__file__).resolve().parent.parent
SCENARIO = REPO / "scenarios" / "paper_case1.toml"
METRICS = [
    "rms_mean_reading_error_ppb",
    "mean_speed_over_ground_m_s",
    "mean_distance_to_curve_m",
    "max_distance_to_curve_m",
    "laps",
    "gradient_direction_error_median_deg",
    "thruster_saturation_fraction",
]


def decimated(folder: Path, decimation: int, every_step: bool) -> Path:
    """Case 1 with the plume stepping every ``decimation`` base steps (its transport every step)."""
    text = SCENARIO.read_text().replace('"../fmus/', f'"{REPO / "fmus"}/')
    text = re.sub(r"transport_period = [0-9.]+", "transport_period = 0.0", text)
    extra = f"decimation = {decimation}\n" + ("exchange_every_step = true\n" if every_step else "")
    plume = f'fmu = "{REPO / "fmus"}/Plume.fmu"\n'
    path = folder / f"case1_plume_{decimation}_{int(every_step)}.toml"
    path.write_text(text.replace(plume, plume + extra))
    return path


def main() -> None:
    periods = [float(a) for a in sys.argv[1:]] or [0.1, 0.2, 0.25, 0.5, 1.0]
    build_all()
    converged = ["experiment.step=0.0125", "plume.transport_period=0"]
    runs = [(f"converged, seed {s}", SCENARIO, converged, s) for s in (None, 2, 3)]
    runs.append(("0.05 s, transport every step", SCENARIO, ["plume.transport_period=0"], None))
    runs += [
        (f"0.05 s, transport period {p:g} s", SCENARIO, [f"plume.transport_period={p}"], None)
        for p in periods
    ]
    for seed in (2, 3):
        runs.append((f"0.05 s, the scenario's period, seed {seed}", SCENARIO, [], seed))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for d in (5, 10):
            runs.append((f"master decimation {d}, field held", decimated(folder, d, True), [], None))
            runs.append((f"master decimation {d}, all held", decimated(folder, d, False), [], None))
        results = []
        for i, (name, path, overrides, seed) in enumerate(runs):
            results.append((name, seed, run_scenario(path, folder / str(i), overrides, seed=seed, keep=())))
    reference = {seed: metrics for name, seed, metrics in results if name.startswith("converged")}
    base_wall = next(m["wall_time_s"] for name, _, m in results if name.endswith("every step"))
    print("Case 1: changes of the metrics against the converged run (0.0125 s, transport every step)")
    print(f"  {'run':44s} {'wall':>6s} " + " ".join(f"{m[:14]:>14s}" for m in METRICS))
    for name, seed, metrics in results:
        ref = reference[seed]
        cells = [
            f"{metrics[m]:14.4g}" if metrics is ref else f"{metrics[m] - ref[m]:+14.3g}" for m in METRICS
        ]
        print(f"  {name:44s} {metrics['wall_time_s'] / base_wall:5.2f}x " + " ".join(cells))
    print(
        "  (wall: the master's run, set-up, spin-up and stepping, over the 0.05 s transport-every-step run's)"
    )


if __name__ == "__main__":
    main()
