"""``scripts/calibration_ablation.py`` (docs/calibration.md): its variants change only the scale
errors they say, and the world each run gets is the drawn one with those errors replaced."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from plumecosim.runtime.system import apply_overrides, load_system
from plumecosim.studies.space import load_space

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def ablation():
    path = ROOT / "scripts" / "calibration_ablation.py"
    spec = importlib.util.spec_from_file_location("calibration_ablation", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_side_contrast_goes_and_the_units_mean_error_stays(ablation) -> None:
    errors = [0.03, 0.08, -0.05, -0.02]
    side = ablation.without_side_contrast(errors)
    assert side[1] == side[3] == pytest.approx(0.03)
    assert (side[0], side[2]) == (0.03, -0.05)
    assert sum(side) == pytest.approx(sum(errors))
    assert ablation.without_calibration(errors) == [0.0] * 4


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
