"""Writes docs/sensing.md: how much of a space's certificate each imperfection of the sensing costs,
and what is left with none. The space's first ``--runs`` worlds (the first points of
``Space.sample``) run five times: as drawn; without the readings' noise; without the drawn sensor
fault; without the scale errors; and with ideal sensing (no noise, no fault, no scale error and no
offset error). What stays in every variant: the fluorometers' lag and quantisation, the current,
the start, the mission, the vessel and its stirring of the plume.

    python scripts/sensing_ablation.py [--runs 40] [--set controller=integrity]

The page says how long its runs took on the workers. The run folders stay in ``runs/sensing_ablation/``.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Callable
from pathlib import Path

from plumecosim.studies.ablation import (
    OFFSET_KEYS,
    SCALE_KEYS,
    SUMMARY_HEADER,
    command,
    generated_line,
    summary_rows,
    with_values,
)
from plumecosim.studies.space import Point

ROOT = Path(__file__).resolve().parent.parent
SOURCE = "scripts/sensing_ablation.py"
NOISE_KEY = "sensor.noise_std"


def without_noise(point: Point) -> Point:
    """The readings' noise zero."""
    return with_values(point, {NOISE_KEY: 0.0}, SOURCE)


def without_fault(point: Point) -> Point:
    """The drawn fault's events gone (a world without one is unchanged)."""
    return dataclasses.replace(point, events=())


def without_scale_error(point: Point) -> Point:
    """Every scale error zero."""
    return with_values(point, dict.fromkeys(SCALE_KEYS, 0.0), SOURCE)


def ideal(point: Point) -> Point:
    """No noise, no fault, no scale error and no offset error."""
    point = without_fault(without_scale_error(without_noise(point)))
    return with_values(point, dict.fromkeys(OFFSET_KEYS, 0.0), SOURCE)


#: variant -> what it does to a world (None: as drawn)
VARIANTS: dict[str, Callable[[Point], Point] | None] = {
    "as drawn": None,
    "no noise": without_noise,
    "no fault": without_fault,
    "no scale error": without_scale_error,
    "ideal sensing": ideal,
}


def _cell(value: float, digits: int = 2) -> str:
    return f"{value:.{digits}f}" if math.isfinite(value) else str(value)


#: what the sentence on the worlds ideal sensing does not save counts: a strong current, a high level
STRONG_CURRENT_M_S = 0.15
HIGH_LEVEL_PPB = 80.0


def _share(failing: list, drawn: list) -> str:
    """How many of ``failing`` (and of all ``drawn``) had a strong current and how many a high level."""

    def count(evaluations: list, key: str, bound: float) -> int:
        return sum(1 for e in evaluations if float(e.point.values.get(key, math.nan)) >= bound)

    if not failing:
        return ""
    return (
        f"Of those, {count(failing, 'current_speed_m_s', STRONG_CURRENT_M_S)} had a current of at least "
        f"{STRONG_CURRENT_M_S} m/s ({count(drawn, 'current_speed_m_s', STRONG_CURRENT_M_S)} of all "
        f"{len(drawn)} worlds) and {count(failing, 'controller.c0', HIGH_LEVEL_PPB)} a level of at least "
        f"{HIGH_LEVEL_PPB:g} ppb ({count(drawn, 'controller.c0', HIGH_LEVEL_PPB)} of all {len(drawn)})."
    )


def _page(space, sets: list[str], runs: int, results: dict[str, list]) -> str:
    names = list(results)
    drawn, best = results[names[0]], results[names[-1]]
    failing = [e for e in best if e.robustness <= 0]
    lines = [
        "# Sensing and the certificate",
        "",
        generated_line(SOURCE, sets, runs, results),
        "",
        f"Space `{space.path.relative_to(ROOT)}`, spec `{space.spec.relative_to(ROOT)}`, its first {runs} "
        f"worlds, each run {len(names)} times: as drawn; without the readings' noise; without the drawn "
        "sensor fault; without the scale errors; and with ideal sensing (no noise, no fault, no scale "
        "error and no offset error). What stays in every variant: the fluorometers' lag and quantisation, "
        "the current, the start, the mission, the vessel and its stirring of the plume.",
        "",
        *SUMMARY_HEADER,
        *summary_rows(results),
        "",
        f"With ideal sensing {len(failing)} of the {len(best)} worlds still fail"
        f"{' (worlds ' + ', '.join(str(e.index) for e in failing) + ')' if failing else ''}: there the "
        "readings' noise, faults and calibration are not what breaks the spec (their lag and "
        f"quantisation stay). {_share(failing, drawn)}",
        "",
        "Each world: its class, level, noise, mission, start distance from the raft, current, and the "
        "spec's robustness in each variant (m; -inf: never locks).",
        "",
        "| world | class | c0 (ppb) | noise (ppb) | mission (s) | start (m) | current (m/s) | "
        + " | ".join(names)
        + " |",
        "|---|---|---|---|---|---|---|" + "---|" * len(names),
    ]
    for i, evaluation in enumerate(drawn):
        values = evaluation.point.values
        cells = [_cell(results[n][i].robustness) for n in names]
        lines.append(
            f"| {evaluation.index} | {evaluation.point.fault_class()} | "
            f"{_cell(float(values.get('controller.c0', math.nan)), 1)} | "
            f"{_cell(float(values.get(NOISE_KEY, math.nan)))} | "
            f"{_cell(float(values.get('experiment.stop', math.nan)), 0)} | "
            f"{_cell(float(values.get('start_distance_m', math.nan)), 1)} | "
            f"{_cell(float(values.get('current_speed_m_s', math.nan)))} | " + " | ".join(cells) + " |"
        )
    return "\n".join(lines) + "\n"


def _worlds(_space, points: list[Point]) -> dict[str, list[Point]]:
    return {name: [change(p) if change else p for p in points] for name, change in VARIANTS.items()}


def main(argv: list[str] | None = None) -> int:
    return command(
        argv,
        name="sensing_ablation",
        description=__doc__.splitlines()[0],
        root=ROOT,
        page_name="sensing.md",
        worlds=_worlds,
        page=_page,
    )


if __name__ == "__main__":
    sys.exit(main())
