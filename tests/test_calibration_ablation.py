"""``scripts/calibration_ablation.py`` (docs/calibration.md): its variants change only the scale
errors they say, and the world each run gets is the drawn one with those errors replaced."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from scripts_module import load_script

from plumecosim.runtime.system import apply_overrides, load_system
from plumecosim.studies.search import Evaluation
from plumecosim.studies.space import load_space

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def ablation():
    return load_script("calibration_ablation")


def test_the_side_contrast_goes_and_the_units_mean_error_stays(ablation) -> None:
    errors = [0.03, 0.08, -0.05, -0.02]
    side = ablation.without_side_contrast(errors)
    assert side[1] == side[3] == pytest.approx(0.03)
    assert (side[0], side[2]) == (0.03, -0.05)
    assert sum(side) == pytest.approx(sum(errors))
    assert ablation.without_calibration(errors) == [0.0] * 4


def test_the_common_error_goes_and_the_contrasts_stay(ablation) -> None:
    errors = [0.03, 0.08, -0.05, -0.02]
    common = ablation.without_common_error(errors)
    assert sum(common) == pytest.approx(0.0, abs=1e-15)
    differences = [a - b for a, b in zip(errors, errors[1:], strict=False)]
    assert [a - b for a, b in zip(common, common[1:], strict=False)] == pytest.approx(differences)


def test_the_page_gives_each_worlds_floor_and_the_worlds_beyond_the_bound(ablation) -> None:
    space = load_space(ROOT / "spaces" / "wide.toml", ["controller=integrity"])
    points = [space.decode(u) for u in space.sample(3)]
    floors = [0.4, 1.7, math.nan]
    results = {
        name: [
            Evaluation(i, p, "done", 0.1 - i, {"holds_after_lock": 0.1 - i}, 1.0, calibration_floor=f)
            for i, (p, f) in enumerate(zip(points, floors, strict=True))
        ]
        for name in ablation.VARIANTS
    }
    page = ablation._page(space, ["controller=integrity"], 3, results)
    assert "1 of the 3 worlds have a floor above the spec's 1 m (worlds 1)" in page
    assert "1 never came within 1 m of the curve" in page and "in 0 more it takes over half" in page
    assert f"its {3 * len(ablation.VARIANTS)} runs took 0 min on the workers" in page  # 1 s each
    rows = [line for line in page.splitlines() if line.startswith("| 1 |")]
    assert len(rows) == 1 and "| 1.70 |" in rows[0]
    assert "0.3, -0.2, 0.1 and -0.3 ppb" in page  # Case 1's own offset errors, read from its file


def test_a_changed_world_runs_with_the_new_errors_and_nothing_else_changed(ablation) -> None:
    space = load_space(ROOT / "spaces" / "wide.toml", ["controller=integrity"])
    point = space.decode(space.sample(2)[1])
    drawn = [point.values[f"sensor.cal_scale_error[{i}]"] for i in range(1, 5)]
    changed = ablation.changed(point, ablation.without_side_contrast)
    base = load_system(space.scenario)
    before = apply_overrides(base, list(point.overrides))
    after = apply_overrides(base, list(changed.overrides))
    errors = [after.parameter("sensor", f"cal_scale_error[{i}]") for i in range(1, 5)]
    assert errors == pytest.approx(ablation.without_side_contrast(drawn))
    assert [before.parameter("sensor", f"cal_scale_error[{i}]") for i in range(1, 5)] == pytest.approx(drawn)
    side = {f"sensor.cal_scale_error[{i}]" for i in (2, 4)}
    new = after.parameter_values()
    assert before.parameter_values() | {key: new[key] for key in side} == new
    assert ablation.changed(point, None) is point
