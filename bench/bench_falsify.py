"""Falsification's efficiency: ``--budget`` evaluations of 60 s Case 1 missions on warm Dask workers.

The search is ``plumecosim falsify spaces/case1.toml`` (the paper's law; noise, seed, calibration,
current and start drawn, so every run spins its plume up) with a population of ``--population`` (one
generation is one batch for the workers). Baseline, measured in this process before and after the
search (the load of other processes drifts): lone runs of a world of the same space, the way a
worker runs it (``run_scenario`` with no optional files, the spec evaluated), their wall time each.
Printed: the search's wall time, efficiency = evaluations x lone run time / (wall time x workers),
and the runs' own time inside the workers over wall time x workers.

Usage: ``python bench/bench_falsify.py [--budget 1000] [--workers 2] [--population 16]``
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from plumecosim.mission.scenario import run_scenario
from plumecosim.mission.spec import load_spec
from plumecosim.studies.search import falsify
from plumecosim.studies.space import load_space

SPACE = Path(__file__).resolve().parent.parent / "spaces" / "case1.toml"


def _lone(space, folder: Path, count: int, first: int) -> list[float]:
    spec, times = load_spec(space.spec), []
    for i, u in enumerate(space.sample(count, seed=first)):
        point = space.decode(u)
        start = time.perf_counter()
        run_scenario(space.scenario, folder / f"lone{first}-{i}", list(point.overrides), keep=(), spec=spec)
        times.append(time.perf_counter() - start)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget", type=int, default=1000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--population", type=int, default=16)
    parser.add_argument("--lone", type=int, default=6)
    args = parser.parse_args()
    space = load_space(SPACE)
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        _lone(space, folder, 1, 99)  # warm the imports and the FMU cache
        lone = _lone(space, folder, args.lone // 2, 1)
        start = time.perf_counter()
        report = falsify(
            space, folder / "search", args.budget, population=args.population, workers=args.workers
        )
        wall = time.perf_counter() - start
        lone += _lone(space, folder, args.lone - args.lone // 2, 2)
    run = statistics.median(lone)
    print(
        f"lone run of a world of {SPACE.name}: median {run:.3f} s (min {min(lone):.3f}, max {max(lone):.3f})"
    )
    print(
        f"falsify, {report['evaluations']} evaluations on {args.workers} workers "
        f"(population {args.population}): {wall:.1f} s = {wall / 60:.2f} min; "
        f"efficiency {report['evaluations'] * run / (wall * args.workers):.2f} "
        f"(runs' own time in the workers over wall x workers: {report['efficiency']:.2f}); "
        f"first counterexample at evaluation {report['first_counterexample']}, least robustness "
        f"{report['best']['robustness']:.4g}"
    )


if __name__ == "__main__":
    main()
