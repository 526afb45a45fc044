"""Ablations of a space: its first worlds run again with one part of each world changed, one variant
at a time, and the certificate of each variant (``scripts/calibration_ablation.py``,
``scripts/sensing_ablation.py``)."""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from collections.abc import Callable
from pathlib import Path

from plumecosim.physics import usv
from plumecosim.schema import ConfigError, Override
from plumecosim.studies.execution import dask_client
from plumecosim.studies.search import Evaluation, Evaluator, clopper_pearson, print_progress
from plumecosim.studies.space import Point, Space, load_space

#: the drawn values' names of the fluorometers' scale errors (a space's ``[calibration]`` table)
SCALE_KEYS = tuple(f"sensor.cal_scale_error[{i}]" for i in range(1, usv.N_SENSORS + 1))
#: the scenario's offset errors of the fluorometers (ppb)
OFFSET_KEYS = tuple(f"sensor.cal_offset_error[{i}]" for i in range(1, usv.N_SENSORS + 1))
#: the summary table's header: one row per variant (:func:`summary_rows`)
SUMMARY_HEADER = (
    "| worlds | hold | P(spec) lower bound at 0.95 | median robustness (m) | honest_track violated "
    "| never lock |",
    "|---|---|---|---|---|---|",
)


def folder_name(variant: str) -> str:
    """The variant's run folder: its name with spaces, hyphens and commas made underscores."""
    return variant.replace(", ", "_").replace(" ", "_").replace("-", "_")


def run_variants(
    space: Space, worlds: dict[str, list[Point]], out: Path, workers: int | None
) -> dict[str, list[Evaluation]]:
    """Each variant's worlds run on one local Dask cluster, into ``out/<folder_name(variant)>``
    (a folder that holds a variant's log resumes it)."""
    runs = max(len(points) for points in worlds.values())
    results = {}
    with dask_client(None, workers, runs, None, False, print_progress) as client:
        for name, points in worlds.items():
            folder = Path(out) / folder_name(name)
            folder.mkdir(parents=True, exist_ok=True)
            evaluator = Evaluator(space, folder.resolve(), client, "certify")
            results[name] = evaluator.evaluate(points, 0)
            holds = sum(e.robustness > 0 for e in results[name])
            print_progress(f"{name}: {holds} of {len(points)} hold")
    return results


def summary_rows(results: dict[str, list[Evaluation]]) -> list[str]:
    """One table row per variant: the worlds that hold, the Clopper-Pearson lower bound at 95 %, the
    median robustness, the worlds whose honest_track requirement failed and those that never locked."""
    lines = []
    for name, evaluations in results.items():
        robustness = sorted(e.robustness for e in evaluations)
        holds = sum(r > 0 for r in robustness)
        lower, _ = clopper_pearson(holds, len(robustness), 0.95)
        honest = sum(1 for e in evaluations if e.requirements.get("honest_track", math.inf) <= 0)
        never = sum(1 for r in robustness if r == -math.inf)
        median = robustness[len(robustness) // 2]
        lines.append(
            f"| {name} | {holds} of {len(robustness)} | {lower:.3f} | {median:.2f} | {honest} | {never} |"
        )
    return lines


def run_minutes(results: dict[str, list[Evaluation]]) -> float:
    """The runs' summed time on the workers, min (logged with each evaluation: a resumed page says
    the same)."""
    times = [e.runner_time for evaluations in results.values() for e in evaluations]
    return sum(t for t in times if math.isfinite(t)) / 60


def with_values(point: Point, values: dict[str, float], source: str) -> Point:
    """``point`` with the drawn ``values`` replaced: in its values, and as overrides after its own."""
    extra = tuple(Override(key, value, source) for key, value in values.items())
    return dataclasses.replace(point, values=dict(point.values) | values, overrides=point.overrides + extra)


def command(
    argv: list[str] | None,
    *,
    name: str,
    description: str,
    defaults: dict[str, Path],
    worlds: Callable[[list[Point]], dict[str, list[Point]]],
    page: Callable[[Space, list[str], int, dict[str, list[Evaluation]]], str],
) -> int:
    """An ablation script's command line (``--space``, ``--runs``, ``--set``, ``--out``, ``--page``,
    ``--workers``; ``defaults`` gives the paths of the first, the fourth and the fifth): the space's
    first ``--runs`` worlds, ``worlds`` of them run (:func:`run_variants`), ``page`` of the results
    written. A bad space file or override is one line on stderr and exit status 2."""
    parser = argparse.ArgumentParser(prog=name, description=description)
    parser.add_argument("--space", default=str(defaults["space"]))
    parser.add_argument("--runs", type=int, default=40)
    parser.add_argument("--set", dest="sets", action="append", default=None, metavar="KEY=VALUE")
    parser.add_argument("--out", default=str(defaults["out"]))
    parser.add_argument("--page", default=str(defaults["page"]))
    parser.add_argument("--workers", type=int, default=None)
    args = parser.parse_args(argv)
    sets = args.sets if args.sets is not None else ["controller=integrity"]
    try:
        space = load_space(args.space, sets)
    except ConfigError as error:
        print(f"{name}: error: {error}", file=sys.stderr)
        return 2
    points = [space.decode(u) for u in space.sample(args.runs)]
    results = run_variants(space, worlds(points), Path(args.out), args.workers)
    Path(args.page).write_text(page(space, sets, args.runs, results))
    print_progress(f"wrote {args.page}")
    return 0
