"""Multirate plume on Case 1: the plume stepping every d base steps, its field held in between.

Run as ``python bench/bench_multirate.py [d ...]`` (default 2 4 10 20). For each plume period
``d*h`` (h = 0.05 s) the scenario runs with ``decimation = d`` and ``exchange_every_step = true``
on the plume (the sensors sample the held field at the vessel's current positions), and once with
``decimation = d`` alone (libcosim's hold: the concentrations too are held for d steps). Baseline
in the same run: the default scenario (the plume at every base step), and as the metrics' noise the
same with two other seeds. Prints the stepping loop's wall time and the change of Case 1's metrics
against the baseline.

Whether a multirate plume pays depends on the plume's scheme: the explicit scheme's cost is set by
its stability sub-step, whatever the period; a scheme stepping at its period is cheaper with a
longer one.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from plumecosim.mission.scenario import run_scenario
from plumecosim.toolchain.build import build_all

REPO = Path(__file__).resolve().parent.parent
SCENARIO = REPO / "scenarios" / "paper_case1.toml"
METRICS = [
    "rms_mean_reading_error_ppb",
    "rms_true_centroid_error_ppb",
    "mean_speed_over_ground_m_s",
    "mean_distance_to_curve_m",
    "max_distance_to_curve_m",
    "laps",
    "gradient_direction_error_median_deg",
    "thruster_saturation_fraction",
]


def variant(folder: Path, decimation: int, every_step: bool) -> Path:
    """Case 1 with the plume stepping every ``decimation`` base steps."""
    text = SCENARIO.read_text().replace('"../fmus/', f'"{REPO / "fmus"}/')
    extra = f"decimation = {decimation}\n" + ("exchange_every_step = true\n" if every_step else "")
    text = text.replace(
        'fmu = "' + str(REPO / "fmus") + '/Plume.fmu"\n', f'fmu = "{REPO / "fmus"}/Plume.fmu"\n{extra}'
    )
    path = folder / f"case1_plume_{decimation}_{int(every_step)}.toml"
    path.write_text(text)
    return path


def main() -> None:
    periods = [int(a) for a in sys.argv[1:]] or [2, 4, 10, 20]
    build_all()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        base = run_scenario(variant(folder, 1, False), folder / "base")
        rows = [("every base step (baseline)", base)]
        for seed in (2, 3):  # the metrics' noise: other sensor noise, the same scheme
            rows.append(
                (
                    f"every base step, seed {seed}",
                    run_scenario(variant(folder, 1, False), folder / f"s{seed}", seed=seed),
                )
            )
        for d in periods:
            rows.append(
                (
                    f"period {d * 0.05:g} s, field held",
                    run_scenario(variant(folder, d, True), folder / f"e{d}"),
                )
            )
            rows.append(
                (
                    f"period {d * 0.05:g} s, all held",
                    run_scenario(variant(folder, d, False), folder / f"h{d}"),
                )
            )
    print("Case 1, plume multirate: loop wall time and metric changes against the baseline")
    print(f"  {'plume':32s} {'loop s':>7s} " + " ".join(f"{m[:14]:>14s}" for m in METRICS))
    for name, metrics in rows:
        loop = metrics["loop_wall_time_s"] / base["loop_wall_time_s"]
        cells = [
            f"{metrics[m]:14.4g}" if metrics is base else f"{metrics[m] - base[m]:+14.3g}" for m in METRICS
        ]
        print(f"  {name:32s} {loop:6.2f}x " + " ".join(cells))


if __name__ == "__main__":
    main()
