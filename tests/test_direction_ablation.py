"""``scripts/direction_ablation.py`` (docs/patrol_direction.md): the other way round is the drawn
world with ``-v_d`` and nothing else changed, the contrast's sign says which way round it adds, and
the page's figures are those of the runs it is given."""

from __future__ import annotations

from pathlib import Path

import pytest
from scripts_module import load_script

from plumecosim.runtime.system import apply_overrides, load_system
from plumecosim.studies.ablation import side_contrast
from plumecosim.studies.search import Evaluation
from plumecosim.studies.space import load_space

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def ablation():
    return load_script("direction_ablation")


@pytest.fixture(scope="module")
def space():
    return load_space(ROOT / "spaces" / "wide.toml", ["controller=integrity"])


def test_a_contrast_to_port_adds_counter_clockwise_and_takes_clockwise(ablation) -> None:
    assert ablation.adding(0.8, 1.5) and not ablation.adding(0.8, -1.5)
    assert ablation.adding(-0.8, -1.5) and not ablation.adding(-0.8, 1.5)


def test_the_contrast_is_the_side_units_half_difference_at_c0(space) -> None:
    point = space.decode(space.sample(1)[0])
    errors = [point.values[f"sensor.cal_scale_error[{i}]"] for i in (2, 4)]
    assert side_contrast(point) == pytest.approx((errors[0] - errors[1]) / 2 * point.values["controller.c0"])


def test_the_other_way_round_changes_v_d_and_nothing_else(ablation, space) -> None:
    assert ablation.scenario_speed(space) == 1.5  # Case 1's file
    point = space.decode(space.sample(2)[1])
    other = ablation.reversed_patrol(point, 1.5)
    base = load_system(space.scenario)
    before = apply_overrides(base, list(point.overrides))
    after = apply_overrides(base, list(other.overrides))
    assert after.parameter("controller", "v_d") == -1.5 and before.parameter("controller", "v_d") == 1.5
    new = after.parameter_values()
    assert before.parameter_values() | {"controller.v_d": new["controller.v_d"]} == new


def test_the_page_splits_the_worlds_by_the_way_their_contrast_adds(ablation, space) -> None:
    points = [space.decode(u) for u in space.sample(4)]
    contrasts = [side_contrast(p) for p in points]
    # each world: 0.5 m the way its contrast adds, -2 m the way it takes (world 3: -inf that way)
    drawn, other = [], []
    for i, (p, c) in enumerate(zip(points, contrasts, strict=True)):
        take = float("-inf") if i == 3 else -2.0
        a, b = (0.5, take) if c > 0 else (take, 0.5)
        drawn.append(Evaluation(i, p, "done", a, {"holds_after_lock": a}, 1.0))
        other.append(Evaluation(i, p, "done", b, {"holds_after_lock": b}, 1.0))
    page = ablation._page(
        space, ["controller=integrity"], 4, {ablation.DRAWN: drawn, ablation.REVERSED: other}
    )
    assert (
        "the way its contrast adds, a world's median robustness is 0.50 m; the way it takes, -2.00 m" in page
    )
    assert "4 of the 4 worlds do better the way it adds" in page
    assert "| the way the contrast adds (per world, of the two above) | 4 of 4 |" in page
    takes_as_drawn = sum(c < 0 for c in contrasts)
    assert f"Of the 4 worst worlds as drawn, {takes_as_drawn} patrol the way their contrast takes" in page
    assert "its 8 runs took 0 min on the workers" in page
    rows = [line for line in page.splitlines() if line.startswith("| 3 |")]
    assert len(rows) == 1 and "-inf" in rows[0]
