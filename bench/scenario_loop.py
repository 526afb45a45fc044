"""The benches' measure of a scenario's stepping loop (imported by ``bench_*.py`` run from this folder)."""

from __future__ import annotations

from pathlib import Path

from plumecosim.mission.scenario import run_scenario


def loop_time(scenario: Path, folder: Path, overrides: list[str]) -> tuple[float, int]:
    """The stepping loop's wall time (s) of one run (the plume's spin-up excluded) and its base steps
    (0.05 s), with no output file."""
    metrics = run_scenario(scenario, folder, overrides, keep=())
    assert metrics["status"] == "ok", metrics
    return float(metrics["loop_wall_time_s"]), round(metrics["simulated_time_s"] / 0.05)
