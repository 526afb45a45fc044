"""Study efficiency on Case 1: a Monte Carlo of the paper's Case 1 on a LocalCluster of warm workers.

Baseline, measured in the same process, half before and half after the study (the load of other
processes drifts): ``--lone`` lone runs of the same scenario, each a ``plumecosim run`` process (its
own simulation time: the master's wall time, spin-up included, and its end-to-end time). Then the
study: ``--runs`` replicates (sensor seeds) on ``--workers`` workers. Printed: efficiency = runs x
lone simulation time / (study wall time x workers), the same over the span from the first run's
start to the last run's end, the 1000-run wall time extrapolated from the span (plus the cluster
start), the disk per run, and how many runs restored the plume's spin-up. On a machine other
processes load, the wall-time efficiency is capped by the share of the cores the study gets; the
CPU-time efficiency does not depend on it: runs x the CPU time of a lone run's simulation (the
master's run, in this process) over the CPU time of the whole study (this process, with the
scheduler and the client, and every process it started: workers and their warm processes).

Usage: ``python bench/bench_study_case1.py [--runs 200] [--workers 2] [--lone 3]``
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from plumecosim.paths import DEFAULT_SCENARIO
from plumecosim.studies.execution import read_manifest, run_study
from plumecosim.studies.study_file import load_study

METRICS = ["mean_distance_to_curve_m", "rms_mean_reading_error_ppb", "mean_speed_over_ground_m_s"]


def _lone_runs(folder: Path, seeds: range) -> tuple[list[float], list[float]]:
    """Simulation times (the master's wall time) and end-to-end times of lone runs, s."""
    simulation, end_to_end = [], []
    for seed in seeds:
        out = folder / f"lone{seed}"
        start = time.perf_counter()
        command = [sys.executable, "-m", "plumecosim", "run", str(DEFAULT_SCENARIO), "--out", str(out)]
        subprocess.run(
            [*command, "--quiet", "--set", f"sensor.seed={seed + 1}"], check=True, stdout=subprocess.DEVNULL
        )
        end_to_end.append(time.perf_counter() - start)
        simulation.append(json.loads((out / "metrics.json").read_text())["wall_time_s"])
    return simulation, end_to_end


def _simulation_cpu(folder: Path, seed: int) -> float:
    """CPU time of one lone simulation of Case 1 (the master's run, spin-up included), s."""
    from plumecosim.mission.scenario import prepare_scenario
    from plumecosim.runtime.master import FixedStepMaster

    system = prepare_scenario(DEFAULT_SCENARIO, folder / f"cpu{seed}.bin", [f"sensor.seed={seed}"])
    start = time.process_time()
    assert FixedStepMaster(system).run(folder / f"cpu{seed}").ok
    return time.process_time() - start


def _cpu_seconds() -> float:
    """CPU time of this process and of its waited-for children (and theirs), s."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--lone", type=int, default=4, help="lone runs measured for the baseline")
    args = parser.parse_args()
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as temp:
        folder = Path(temp)
        lone = _lone_runs(folder, range(args.lone // 2))
        study_file = folder / "case1_monte_carlo.toml"
        study_file.write_text(
            f'[study]\nname = "case1_monte_carlo"\nscenario = "{DEFAULT_SCENARIO}"\nseed = 18\n'
            f"time_limit = 300\nmetrics = {METRICS}\n[parameters]\nseeds = {args.runs}\n"
        )
        study = load_study(study_file)
        lone_cpu = statistics.median(_simulation_cpu(folder, seed) for seed in range(1, 4))
        start, cpu_start = time.perf_counter(), _cpu_seconds()
        outcome = run_study(study, folder / "study", workers=args.workers, progress=False)
        wall, study_cpu = time.perf_counter() - start, _cpu_seconds() - cpu_start
        if outcome.done != args.runs:
            sys.exit(f"bench: {args.runs - outcome.done} runs did not finish")
        entries = list(read_manifest(folder / "study")["runs"].values())
        span = max(e["finished"] for e in entries) - min(e["started"] for e in entries)
        runs_dir = folder / "study" / "runs"
        disk = sum(p.stat().st_size for p in runs_dir.rglob("*") if p.is_file()) / args.runs
        restored = sum(
            json.loads(p.read_text()).get("restored_initializations", 0) > 0
            for p in runs_dir.glob("*/result.json")
        )
        worker_time = statistics.median(e["elapsed"] for e in entries)
        after = _lone_runs(folder, range(args.lone // 2, args.lone))
        lone_simulation = statistics.median(lone[0] + after[0])
        lone_end_to_end = statistics.median(lone[1] + after[1])
    load_after = os.getloadavg()
    simulation = args.runs * lone_simulation
    before, after = (", ".join(f"{x:.2f}" for x in load) for load in (load_before, load_after))
    print(
        f"cores: {os.cpu_count()}, load average (1, 5, 15 min) before: {before}, after: {after} "
        "(other processes skew the figures)"
    )
    print(
        f"lone run of Case 1 (median of {args.lone}): simulation {lone_simulation:.2f} s, "
        f"plumecosim run end to end {lone_end_to_end:.2f} s"
    )
    print(
        f"study: {args.runs} runs on {args.workers} workers in {wall:.1f} s ({span:.1f} s first start to "
        f"last finish); median run in a warm worker {worker_time:.2f} s = "
        f"{worker_time / lone_end_to_end:.2f} x a lone plumecosim run; {restored} runs restored the spin-up"
    )
    print(
        f"efficiency = runs x lone simulation / (wall x workers) = {simulation / (wall * args.workers):.2f}"
        f" (aim >= 0.75); over the span {simulation / (span * args.workers):.2f}"
    )
    print(
        f"CPU-time efficiency = runs x lone simulation CPU ({lone_cpu:.2f} s) / study CPU ({study_cpu:.0f} s)"
        f" = {args.runs * lone_cpu / study_cpu:.2f}"
    )
    extrapolated = (wall - span) + span * 1000 / args.runs
    print(f"1000 runs extrapolated: {extrapolated / 60:.1f} min (aim <= 10 min)")
    print(f"disk per run: {disk / 1e6:.2f} MB (aim <= 2 MB)")


if __name__ == "__main__":
    main()
