"""Benchmark of Case 1's level tracking with the board in the loop through line faults, on the wall clock.

Run: ``python bench/bench_hil_faults.py [--repeat 3]`` (needs scripts/setup_hil.sh). Runs the paper's
Case 1 (60 s) as ``tests/test_scenario.py``'s HIL fault run does (``--set sensor=hil``, 1 % corrupted
frames, a 2 s silence at 20 s, a drop at 40 s; paced to the wall clock) ``--repeat`` times, and, as
the baseline measured in the same run, once with the Sensor FMU (not paced). Prints for each run the
RMS level error of the mean reading and of the true centroid concentration (ppb), the mean distance
to the c0 curve (m), the pacer's lateness (max) and overruns, and the host's load average; then the
ratios HIL / Sensor FMU, and each HIL run's reading / true ratio.

The board is read on the wall clock (a step drives and reads it at the wall time of its start), so
a loaded host, which delays the steps, changes what the controller reads and where the vessel goes:
the absolute level error is this bench's figure. The test asserts what the load does not move: the
readings' level error against the true centroid's in the same run.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from plumecosim.hil.emulator import build
from plumecosim.mission.scenario import run_scenario
from plumecosim.toolchain.build import build_all

CASE1 = Path(__file__).resolve().parent.parent / "scenarios" / "paper_case1.toml"
FAULTS = '"corrupt:0:60:0.01;silence:20:2;drop:40:0.5"'  # the test's
FIGURES = ("rms_mean_reading_error_ppb", "rms_true_centroid_error_ppb", "mean_distance_to_curve_m")


def one_run(overrides: list[str], out: Path) -> dict:
    """One Case 1 run: its metrics, with the load average before it and its wall time."""
    load = os.getloadavg()[0]
    started = time.perf_counter()
    metrics = run_scenario(CASE1, out, overrides)
    if metrics["status"] != "ok":
        raise RuntimeError(f"run failed: {metrics.get('error')}")
    return metrics | {"load_average": load, "bench_wall_s": time.perf_counter() - started}


def _line(name: str, m: dict) -> str:
    rt = m.get("realtime") or {}
    pacing = (
        f", lateness max {rt['lateness_max_s'] * 1e3:.1f} ms, {rt['overruns']} overruns"
        if rt
        else ", unpaced"
    )
    return (
        f"{name}: level RMS {m['rms_mean_reading_error_ppb']:.3f} ppb (true centroid "
        f"{m['rms_true_centroid_error_ppb']:.3f}), distance {m['mean_distance_to_curve_m']:.3f} m"
        f"{pacing}; load average {m['load_average']:.2f}, {m['bench_wall_s']:.0f} s"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="HIL runs (default 3)")
    args = parser.parse_args()
    build_all()
    build()
    with tempfile.TemporaryDirectory() as tmp:
        base = one_run([], Path(tmp) / "fmu")
        print(_line("Sensor FMU (baseline)", base))
        hil = [
            one_run(["sensor=hil", f"sensor.faults={FAULTS}"], Path(tmp) / f"hil{i}")
            for i in range(args.repeat)
        ]
    for i, m in enumerate(hil):
        print(_line(f"HIL run {i + 1}", m))
    for key in FIGURES:
        ratios = ", ".join(f"{m[key] / base[key]:.3f}" for m in hil)
        print(f"{key} HIL / Sensor FMU: {ratios}")
    within = ", ".join(f"{m[FIGURES[0]] / m[FIGURES[1]]:.4f}" for m in hil)
    print(f"HIL reading / true centroid level RMS, each run (the test's figure): {within}")


if __name__ == "__main__":
    main()
