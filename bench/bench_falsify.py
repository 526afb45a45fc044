"""Falsification's efficiency: ``--budget`` evaluations of 60 s Case 1 missions on warm Dask workers.

The search is ``plumecosim falsify spaces/case1.toml`` (the paper's law; noise, seed, calibration,
current and start drawn, so every run spins its plume up) with a population of ``--population`` (one
generation is one batch for the workers). This machine's speed drifts by a third within minutes (a
shared host), so the search is made in ``--chunks`` parts of one search (each resumes the last from
its folder, on a new cluster: its start-up and the warm processes' counted) with lone runs between
them while the cores are free: worlds of the same space, (a) the way a worker runs them
(``run_for_spec``: the spec's robustness alone) and (b) as a full run (``run_scenario`` with its
metrics, no optional files, the spec evaluated on ``results.nc``: an evaluation before
``run_for_spec``). A part's lone time is the median of the lone runs before and after it.

Printed: the CPU an idle local cluster of ``--workers`` takes, with the settings of
``execution.LOCAL_CLUSTER_CONFIG`` and with Dask's defaults; the search's wall time; its efficiency
= evaluations x lone run time / (wall time x workers), summed over the parts, against (a), the same
work, and against (b); the least and the greatest part's; and the runs' own time inside the
workers over wall time x workers.

Usage: ``python bench/bench_falsify.py [--budget 1000] [--workers 2] [--population 16] [--chunks 5]``
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from plumecosim.mission.scenario import run_for_spec, run_scenario
from plumecosim.mission.spec import load_spec
from plumecosim.studies.execution import LOCAL_CLUSTER_CONFIG
from plumecosim.studies.search import falsify
from plumecosim.studies.space import load_space

SPACE = Path(__file__).resolve().parent.parent / "spaces" / "case1.toml"


def _lone(space, folder: Path, count: int, first: int) -> tuple[list[float], list[float]]:
    """Wall times of lone runs of ``count`` worlds: for the spec alone, and full."""
    spec, lean, full = load_spec(space.spec), [], []
    for i, u in enumerate(space.sample(count, seed=first)):
        point = space.decode(u)
        for runner, times in ((_for_spec, lean), (_full, full)):
            start = time.perf_counter()
            runner(space, folder / f"lone{first}-{i}-{len(times)}", point, spec)
            times.append(time.perf_counter() - start)
    return lean, full


def _for_spec(space, folder: Path, point, spec) -> None:
    run_for_spec(space.scenario, folder, list(point.overrides), tuple(point.events), spec)


def _full(space, folder: Path, point, spec) -> None:
    run_scenario(
        space.scenario, folder, list(point.overrides), keep=(), events=tuple(point.events), spec=spec
    )


def _idle_cluster_cpu(workers: int, config: dict, seconds: float = 8.0) -> float:
    """Percent of a core that a local cluster (scheduler and client in this process) takes idle."""
    import dask
    import psutil
    from distributed import Client, LocalCluster

    with dask.config.set(config):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, dashboard_address=None)
        with cluster, Client(cluster):
            time.sleep(2.0)
            processes = [psutil.Process(), *psutil.Process().children(recursive=True)]
            before = sum(sum(p.cpu_times()[:2]) for p in processes)
            time.sleep(seconds)
            return 100 * (sum(sum(p.cpu_times()[:2]) for p in processes) - before) / seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget", type=int, default=1000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--population", type=int, default=16)
    parser.add_argument("--chunks", type=int, default=5)
    parser.add_argument("--lone", type=int, default=3, help="lone runs of each kind between parts")
    args = parser.parse_args()
    space = load_space(SPACE)
    ours, defaults = (_idle_cluster_cpu(args.workers, c) for c in (LOCAL_CLUSTER_CONFIG, {}))
    print(
        f"an idle local cluster of {args.workers} workers: {ours:.1f} % of a core "
        f"(with Dask's default settings {defaults:.1f} %)"
    )
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        _lone(space, folder, 1, 99)  # warm the imports and the FMU cache
        blocks = [_lone(space, folder, args.lone, 1)]
        parts, inner = [], []
        for chunk in range(1, args.chunks + 1):
            budget = round(args.budget * chunk / args.chunks)
            start = time.perf_counter()
            report = falsify(
                space, folder / "search", budget, population=args.population, workers=args.workers
            )
            parts.append((budget - sum(p[0] for p in parts), time.perf_counter() - start))
            inner.append(report["efficiency"])
            blocks.append(_lone(space, folder, args.lone, 1 + chunk))
    lone = [
        [
            statistics.median(before[kind] + after[kind])
            for before, after in zip(blocks, blocks[1:], strict=False)
        ]
        for kind in (0, 1)
    ]
    wall, evaluations = sum(w for _, w in parts), sum(n for n, _ in parts)
    for name, kind in (("for the spec alone (a worker's run)", 0), ("full", 1)):
        times = [t for block in blocks for t in block[kind]]
        print(
            f"lone run of a world of {SPACE.name}, {name}: median {statistics.median(times):.3f} s "
            f"(min {min(times):.3f}, max {max(times):.3f}, {len(times)} runs in {len(blocks)} blocks)"
        )
    efficiency = [
        sum(n * t for (n, _), t in zip(parts, lone[kind], strict=True)) / (wall * args.workers)
        for kind in (0, 1)
    ]
    per_part = [n * t / (w * args.workers) for (n, w), t in zip(parts, lone[0], strict=True)]
    print(
        f"falsify, {evaluations} evaluations on {args.workers} workers (population {args.population}, "
        f"{len(parts)} parts): {wall:.1f} s = {wall / 60:.2f} min; efficiency {efficiency[0]:.2f} against "
        f"the lone runs for the spec (parts {min(per_part):.2f}-{max(per_part):.2f}), {efficiency[1]:.2f} "
        f"against the full ones; runs' own time in the workers over wall x workers "
        f"{min(inner):.2f}-{max(inner):.2f}; least robustness {report['best']['robustness']:.4g}, first "
        f"counterexample at evaluation {report['first_counterexample']}"
    )


if __name__ == "__main__":
    main()
