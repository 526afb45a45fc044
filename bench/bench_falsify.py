"""Falsification's efficiency: ``--budget`` evaluations of 60 s Case 1 missions on warm Dask workers.

The search is ``plumecosim falsify spaces/case1.toml`` (the paper's law; noise, seed, calibration,
current and start drawn, so every run spins its plume up) with a population of ``--population`` (one
generation is one batch for the workers). Baselines, measured in this process before and after the
search (the load of other processes drifts): lone runs of worlds of the same space, (a) the way a
worker runs them (``run_for_spec``: the spec's robustness alone) and (b) as a full run
(``run_scenario`` with its metrics, no optional files, the spec evaluated on ``results.nc``: what an
evaluation was before ``run_for_spec``). Printed: the search's wall time; its efficiency =
evaluations x lone run time / (wall time x workers) against (a), the same work, and against (b);
and the runs' own time inside the workers over wall time x workers.

Usage: ``python bench/bench_falsify.py [--budget 1000] [--workers 2] [--population 16]``
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from plumecosim.mission.scenario import run_for_spec, run_scenario
from plumecosim.mission.spec import load_spec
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
    run_scenario(space.scenario, folder, list(point.overrides), keep=(), events=tuple(point.events), spec=spec)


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
        lean, full = _lone(space, folder, args.lone // 2, 1)
        start = time.perf_counter()
        report = falsify(
            space, folder / "search", args.budget, population=args.population, workers=args.workers
        )
        wall = time.perf_counter() - start
        more = _lone(space, folder, args.lone - args.lone // 2, 2)
    lean, full = lean + more[0], full + more[1]
    evaluations = report["evaluations"]
    for name, times in (("for the spec alone (a worker's run)", lean), ("full", full)):
        print(
            f"lone run of a world of {SPACE.name}, {name}: median {statistics.median(times):.3f} s "
            f"(min {min(times):.3f}, max {max(times):.3f})"
        )
    print(
        f"falsify, {evaluations} evaluations on {args.workers} workers (population {args.population}): "
        f"{wall:.1f} s = {wall / 60:.2f} min; efficiency "
        f"{evaluations * statistics.median(lean) / (wall * args.workers):.2f} against the lone runs "
        f"for the spec, {evaluations * statistics.median(full) / (wall * args.workers):.2f} against "
        f"the full ones (runs' own time in the workers over wall x workers: {report['efficiency']:.2f}); "
        f"first counterexample at evaluation {report['first_counterexample']}, least robustness "
        f"{report['best']['robustness']:.4g}"
    )

if __name__ == "__main__":
    main()
