"""Writes docs/calibration.md: how much of a space's certificate its calibration errors cost. The
space's first ``--runs`` worlds (the first points of ``Space.sample``) run four times: as drawn;
with the port-starboard contrast taken out (fluorometers 2 and 4 both given the mean of their two
scale errors, so the four units' mean error is unchanged); with the units' common error taken out
(each given its scale error minus the four's mean: the contrasts stay); and with every scale error
zero (the variants change the scale errors only). Each world's calibration floor
(``plumecosim.mission.metrics.calibration_floor``, of the run as drawn) says how far from the curve
a tracker of its readings would sit.

    python scripts/calibration_ablation.py [--runs 40] [--set controller=integrity]

The page says how long its runs took on the workers. The run folders stay in ``runs/calibration_ablation/``.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from pathlib import Path

from plumecosim.physics import usv
from plumecosim.runtime.system import load_system
from plumecosim.studies.ablation import (
    SCALE_KEYS,
    SUMMARY_HEADER,
    command,
    generated_line,
    side_contrast,
    summary_rows,
    with_values,
)
from plumecosim.studies.space import Point

ROOT = Path(__file__).resolve().parent.parent
#: m between the port and starboard fluorometers (2 and 4)
_SIDE_BASELINE_M = usv.DEFAULT_SENSOR_OFFSET_Y[1] - usv.DEFAULT_SENSOR_OFFSET_Y[3]
SOURCE = "scripts/calibration_ablation.py"


def _scale_errors(point: Point) -> list[float]:
    return [float(point.values.get(key, 0.0)) for key in SCALE_KEYS]


def without_side_contrast(errors: list[float]) -> list[float]:
    """Fluorometers 2 and 4 (port and starboard) both given the mean of their scale errors."""
    side = (errors[1] + errors[3]) / 2
    return [errors[0], side, errors[2], side]


def without_common_error(errors: list[float]) -> list[float]:
    """Each scale error minus the four's mean: the contrasts between the units stay, their mean goes."""
    mean = sum(errors) / len(errors)
    return [e - mean for e in errors]


def without_calibration(errors: list[float]) -> list[float]:
    """Every scale error zero."""
    return [0.0] * len(errors)


#: variant -> what it does to the four scale errors (None: as drawn)
VARIANTS: dict[str, Callable[[list[float]], list[float]] | None] = {
    "as drawn": None,
    "port-starboard contrast removed": without_side_contrast,
    "common error removed": without_common_error,
    "no scale error": without_calibration,
}


def changed(point: Point, change: Callable[[list[float]], list[float]] | None) -> Point:
    """``point`` with its scale errors replaced by ``change`` of them (its overrides and values)."""
    if change is None:
        return point
    return with_values(point, dict(zip(SCALE_KEYS, change(_scale_errors(point)), strict=True)), SOURCE)


def _offsets(space) -> str:
    """The scenario's offset errors of the four units, ppb, as a list in words."""
    system = load_system(space.scenario)
    values = [
        float(system.parameter("sensor", f"cal_offset_error[{i}]") or 0.0)
        for i in range(1, usv.N_SENSORS + 1)
    ]
    return ", ".join(f"{v:g}" for v in values[:-1]) + f" and {values[-1]:g}"


def _floor_cell(floor: float) -> str:
    return f"{floor:.2f}" if math.isfinite(floor) else "-"


def _page(space, sets: list[str], runs: int, results: dict[str, list]) -> str:
    names = list(results)
    drawn = results[names[0]]
    floors = [e.calibration_floor for e in drawn]
    beyond = [e.index for e in drawn if e.calibration_floor > 1.0]
    half = sum(1 for e in drawn if 0.5 < e.calibration_floor <= 1.0)
    lines = [
        "# Calibration errors and the certificate",
        "",
        generated_line(SOURCE, sets, runs, results),
        "",
        f"Space `{space.path.relative_to(ROOT)}`, spec `{space.spec.relative_to(ROOT)}`, "
        f"its first {runs} worlds, each run {len(names)} times: as drawn; with the port-starboard contrast "
        "taken out (fluorometers 2 and 4 both given the mean of their two scale errors, so the units' mean "
        "error is unchanged); with the units' common error taken out (each given its scale error minus "
        "the four's mean: the contrasts between them stay); and with every scale error zero (the "
        f"scenario's own offset errors, {_offsets(space)} ppb, stay in every variant).",
        "",
        *SUMMARY_HEADER,
        *summary_rows(results),
    ]
    known = [f for f in floors if math.isfinite(f)]
    lines += [
        "",
        "The calibration floor of a world (`calibration_floor_m` in a run's metrics and a search's "
        "evaluations): how far from the c0 curve a controller that holds the curve its readings show "
        "would sit, where the four units' common error puts c0 (no filter can see that error: it moves "
        "every reading alike); the median, over the run as drawn, of that level shift over the true "
        f"gradient where the vessel was within 1 m of the curve. {len(beyond)} of the {len(drawn)} worlds "
        f"have a floor above the spec's 1 m (worlds {', '.join(map(str, beyond)) or 'none'}): there a "
        "controller that held the curve its readings show would sit more than 1 m from the c0 curve; in "
        f"{half} more it takes over half of that bound. {len(drawn) - len(known)} never came within 1 m "
        "of the curve (no floor).",
        "",
        "Each world: its class, level, noise, the four scale errors, the port-starboard contrast at c0 "
        f"((s2 - s4)/2 c0: the two readings differ by twice it on the {_SIDE_BASELINE_M:.1f} m between "
        "them, as a gradient across the track would), its calibration floor (m), and the spec's robustness "
        "in each variant (m; -inf: never locks).",
        "",
        "| world | class | c0 (ppb) | noise (ppb) | scale errors (%) | port-starboard contrast (ppb) | "
        "floor (m) | " + " | ".join(names) + " |",
        "|---|---|---|---|---|---|---|" + "---|" * len(names),
    ]
    for i, evaluation in enumerate(drawn):
        point = evaluation.point
        errors = _scale_errors(point)
        c0 = float(point.values.get("controller.c0", math.nan))
        cells = [f"{results[n][i].robustness:.2f}" for n in names]
        lines.append(
            f"| {evaluation.index} | {point.fault_class()} | {c0:.1f} | "
            f"{float(point.values.get('sensor.noise_std', math.nan)):.2f} | "
            + ", ".join(f"{100 * e:+.1f}" for e in errors)
            + f" | {side_contrast(point):+.2f} | {_floor_cell(evaluation.calibration_floor)} | "
            + " | ".join(cells)
            + " |"
        )
    return "\n".join(lines) + "\n"


def _worlds(_space, points: list[Point]) -> dict[str, list[Point]]:
    return {name: [changed(p, change) for p in points] for name, change in VARIANTS.items()}


def main(argv: list[str] | None = None) -> int:
    return command(
        argv,
        name="calibration_ablation",
        description=__doc__.splitlines()[0],
        root=ROOT,
        page_name="calibration.md",
        worlds=_worlds,
        page=_page,
    )


if __name__ == "__main__":
    sys.exit(main())
