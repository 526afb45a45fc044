"""Writes docs/patrol_direction.md: how a space's certificate depends on the way round the curve the
vessel patrols, and on the sign of each world's port-starboard calibration contrast. The space's
first ``--runs`` worlds (the first points of ``Space.sample``) run twice: as drawn (the scenario's
``v_d``, counter-clockwise for v_d > 0) and the other way round (``-v_d``). On a patrol round a
maximum the gradient points to port counter-clockwise and to starboard clockwise; a contrast that
reads as a gradient to port (fluorometer 2 reading high) adds to the gradient across the track one
way round and takes from it the other.

    python scripts/direction_ablation.py [--runs 40] [--set controller=integrity]

The page says how long its runs took on the workers. The run folders stay in ``runs/direction_ablation/``.
"""

from __future__ import annotations

import math
import statistics
import sys
from pathlib import Path

from plumecosim.physics import controller
from plumecosim.runtime.system import load_system
from plumecosim.studies.ablation import (
    SUMMARY_HEADER,
    command,
    generated_line,
    side_contrast,
    summary_rows,
    with_values,
)
from plumecosim.studies.search import Evaluation
from plumecosim.studies.space import Point

ROOT = Path(__file__).resolve().parent.parent
SOURCE = "scripts/direction_ablation.py"
DRAWN, REVERSED = "as drawn", "the other way round"


def scenario_speed(space) -> float:
    """The scenario's ``controller.v_d`` (m/s; the controller's default where the file sets none)."""
    value = load_system(space.scenario).parameter("controller", "v_d")
    return float(controller.PARAMETERS["v_d"][0] if value is None else value)


def reversed_patrol(point: Point, v_d: float) -> Point:
    """``point`` patrolled the other way round: ``controller.v_d = -v_d``."""
    return with_values(point, {"controller.v_d": -v_d}, SOURCE)


def adding(contrast: float, v_d: float) -> bool:
    """Whether a patrol at ``v_d`` has the contrast (ppb, to port positive) add to the gradient across
    the track: to port counter-clockwise (v_d > 0), to starboard clockwise."""
    return contrast * v_d > 0


def _median(values: list[float]) -> str:
    return f"{statistics.median(values):.2f}" if values else "-"


def _page(space, sets: list[str], runs: int, results: dict[str, list[Evaluation]]) -> str:
    v_d = scenario_speed(space)
    drawn, other = results[DRAWN], results[REVERSED]
    contrasts = [side_contrast(e.point) for e in drawn]
    # the robustness of each world patrolled the way its contrast adds, and the way it takes
    add = [
        d.robustness if adding(c, v_d) else o.robustness
        for c, d, o in zip(contrasts, drawn, other, strict=True)
    ]
    take = [
        o.robustness if adding(c, v_d) else d.robustness
        for c, d, o in zip(contrasts, drawn, other, strict=True)
    ]
    chosen = {
        "the way the contrast adds (per world, of the two above)": [
            e if adding(c, v_d) else o for c, e, o in zip(contrasts, drawn, other, strict=True)
        ]
    }
    bad = sorted(range(len(drawn)), key=lambda i: drawn[i].robustness)[:8]
    bad_taking = sum(1 for i in bad if not adding(contrasts[i], v_d))
    better_adding = sum(1 for a, t in zip(add, take, strict=True) if a > t)
    direction = "counter-clockwise" if v_d > 0 else "clockwise"
    lines = [
        "# The patrol's direction and the port-starboard contrast",
        "",
        generated_line(SOURCE, sets, runs, results),
        "",
        f"Space `{space.path.relative_to(ROOT)}`, spec `{space.spec.relative_to(ROOT)}`, its first {runs} "
        f"worlds, each run twice: as drawn (v_d = {v_d:g} m/s, {direction}) and the other way round "
        f"(v_d = {-v_d:g} m/s). The contrast of a world is its port-starboard contrast at c0, "
        "(s2 - s4)/2 c0 (fluorometer 2 is port): it reads as a gradient to port fixed to the hull. On a "
        "patrol round a maximum the gradient points to port counter-clockwise, to starboard clockwise, "
        "so one way round the contrast adds to the gradient across the track and the other way takes "
        "from it.",
        "",
        *SUMMARY_HEADER,
        *summary_rows(results | chosen),
        "",
        f"Patrolled the way its contrast adds, a world's median robustness is {_median(add)} m; the way "
        f"it takes, {_median(take)} m; {better_adding} of the {len(drawn)} worlds do better the way it "
        f"adds. Of the {len(bad)} worst worlds as drawn, {bad_taking} patrol the way their contrast "
        "takes.",
        "",
        "Each world: its class, level, noise, contrast (ppb), whether it adds as drawn, and the spec's "
        "robustness each way round (m; -inf: never locks).",
        "",
        "| world | class | c0 (ppb) | noise (ppb) | contrast (ppb) | adds as drawn | as drawn "
        "| the other way round |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for contrast, d, o in zip(contrasts, drawn, other, strict=True):
        point = d.point
        c0 = float(point.values.get("controller.c0", math.nan))
        lines.append(
            f"| {d.index} | {point.fault_class()} | {c0:.1f} | "
            f"{float(point.values.get('sensor.noise_std', math.nan)):.2f} | {contrast:+.2f} | "
            f"{'yes' if adding(contrast, v_d) else 'no'} | {d.robustness:.2f} | {o.robustness:.2f} |"
        )
    return "\n".join(lines) + "\n"


def _worlds(space, points: list[Point]) -> dict[str, list[Point]]:
    v_d = scenario_speed(space)
    return {DRAWN: points, REVERSED: [reversed_patrol(p, v_d) for p in points]}


def main(argv: list[str] | None = None) -> int:
    return command(
        argv,
        name="direction_ablation",
        description=__doc__.splitlines()[0],
        root=ROOT,
        page_name="patrol_direction.md",
        worlds=_worlds,
        page=_page,
    )


if __name__ == "__main__":
    sys.exit(main())
