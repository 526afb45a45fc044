"""Study throughput on a LocalCluster: runs/s with 1 and 2 workers, and the overhead per run.

Each run is the test runner of ``tests/study_runners.py`` doing ``--cpu`` seconds of busy CPU
work. Baseline, measured in the same process: the runner called directly (no Dask, no
subprocess). Printed: throughput with 1 and 2 workers and their ratio, and the per-run overhead
split into the run's subprocess (Python start-up, imports, result files) and Dask (scheduling,
result transfer), as fractions of the run's own time.

Usage: ``python bench/bench_study.py [--runs 8] [--cpu 1.0] [--repeat 2]``
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from plumecosim.studies.execution import read_manifest, run_study
from plumecosim.studies.study_file import load_study, resolve_callable

RUNNER = Path(__file__).resolve().parents[1] / "tests" / "study_runners.py"


def _study_file(folder: Path, runs: int, cpu: float) -> Path:
    (folder / "scenario.toml").write_text("[experiment]\nstop = 1.0\n")
    path = folder / "bench.toml"
    path.write_text(
        f"""[study]
name = "bench"
scenario = "scenario.toml"
runner = "{RUNNER}:oscillator"
time_limit = {10 * cpu + 30}
metrics = ["rho"]
seed_parameter = "osc.seed"
overrides = ["osc.cpu={cpu}"]

[parameters]
osc.k1 = {[float(k) for k in range(1, runs + 1)]}
"""
    )
    return path


def _measure(study_file: Path, workers: int, folder: Path) -> dict[str, float]:
    study = load_study(study_file)
    start = time.perf_counter()
    outcome = run_study(study, folder, workers=workers, progress=False)
    wall = time.perf_counter() - start
    if outcome.done != len(study.runs):
        sys.exit(f"bench: {len(study.runs) - outcome.done} runs did not finish")
    entries = list(read_manifest(folder)["runs"].values())
    span = max(e["finished"] for e in entries) - min(e["started"] for e in entries)
    elapsed = statistics.mean(e["elapsed"] for e in entries)
    runner_time = statistics.mean(e["runner_time"] for e in entries)
    # Dask's share: worker-time not spent inside a run's subprocess, per run
    dask_per_run = (span * workers - sum(e["elapsed"] for e in entries)) / len(entries)
    return {
        "wall": wall,
        "span": span,
        "throughput": len(entries) / wall,
        "steady_throughput": len(entries) / span,
        "elapsed": elapsed,
        "runner_time": runner_time,
        "dask_per_run": dask_per_run,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=8)
    parser.add_argument("--cpu", type=float, default=1.0, help="CPU seconds of work per run")
    parser.add_argument("--repeat", type=int, default=2, help="measurements per worker count (best kept)")
    args = parser.parse_args()
    runner = resolve_callable(f"{RUNNER}:oscillator")
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as temp:
        folder = Path(temp)
        start = time.perf_counter()
        for k1 in (1.0, 2.0):
            runner(str(folder), str(folder), [f"osc.k1={k1}", f"osc.cpu={args.cpu}"])
        direct = (time.perf_counter() - start) / 2
        study_file = _study_file(folder, args.runs, args.cpu)
        # best of --repeat, alternating 1 and 2 workers, so load from other processes hurts less
        trials = [
            (_measure(study_file, 1, folder / f"one{i}"), _measure(study_file, 2, folder / f"two{i}"))
            for i in range(args.repeat)
        ]
        one = min((trial[0] for trial in trials), key=lambda m: m["span"])
        two = min((trial[1] for trial in trials), key=lambda m: m["span"])
    print(f"cores: {os.cpu_count()}, load average before: {load:.2f} (other processes skew the ratios)")
    print(
        f"runs: {args.runs} x {args.cpu:g} s CPU; baseline (runner called directly): {direct:.3f} s per run"
    )
    for name, m in (("1 worker ", one), ("2 workers", two)):
        print(
            f"{name}: {m['throughput']:.3f} runs/s including cluster start ({m['wall']:.2f} s), "
            f"{m['steady_throughput']:.3f} runs/s first start to last finish"
        )
    print(
        f"ratio 2 / 1 workers: {two['throughput'] / one['throughput']:.2f} x including cluster start, "
        f"{two['steady_throughput'] / one['steady_throughput']:.2f} x steady"
    )
    for name, m in (("1 worker ", one), ("2 workers", two)):
        subprocess_share = (m["elapsed"] - m["runner_time"]) / direct
        print(
            f"{name}: overhead per run / run time: subprocess {subprocess_share:.3f} "
            f"({m['elapsed'] - m['runner_time']:.3f} s), Dask {m['dask_per_run'] / direct:.3f} "
            f"({m['dask_per_run'] * 1e3:.1f} ms)"
        )


if __name__ == "__main__":
    main()
