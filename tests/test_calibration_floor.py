"""The calibration floor (``plumecosim.mission.metrics.calibration_floor``): how far from the c0 curve
a tracker of its readings sits when the four units share a calibration error, which no filter can
see. Checked against the co-simulation itself, and carried by a search's evaluations."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from plumecosim.mission.scenario import run_for_spec
from plumecosim.mission.spec import load_spec
from plumecosim.paths import SCENARIOS_DIR
from plumecosim.schema import Override
from plumecosim.studies.search import Evaluation, _from_log
from plumecosim.studies.space import Point

ROOT = Path(__file__).resolve().parent.parent


#: Case 1's units with no offset error and the given scale errors (Case 1's own: 3, -2, 1, -4 % and
#: offsets 0.3, -0.2, 0.1, -0.3 ppb)
def _calibrated(*scales: float) -> tuple[str, ...]:
    return tuple(f"sensor.cal_scale_error[{i}]={s}" for i, s in enumerate(scales, start=1)) + tuple(
        f"sensor.cal_offset_error[{i}]=0" for i in range(1, 5)
    )


HIGH = _calibrated(0.04, 0.04, 0.04, 0.04)  # all four units read 4 % high
CONTRASTS_ONLY = _calibrated(0.04, -0.04, 0.04, -0.04)  # their mean error is zero


@pytest.mark.medium
@pytest.mark.parametrize("controller", ["integrity", "robust"])
def test_a_tracker_of_readings_four_percent_high_sits_its_floor_outside_the_curve(
    scenario_run, controller
) -> None:
    metrics, folder = scenario_run("paper_case1", f"controller={controller}", *HIGH)
    floor = metrics["calibration_floor_m"]
    # 50 - 50/1.04 = 1.92 ppb over Case 1's gradient at the curve: about half a metre
    assert 0.3 < floor < 0.8
    with xr.open_dataset(folder / "results.nc") as results:
        t = (results["time"].values - results["time"].values[0]) / np.timedelta64(1, "s")
        distance = results["plume_level_distance"].values[t >= metrics["transient_s"]]
    # the units read high, so the vessel holds a lower true level: outside (positive distance), by
    # the floor (measured: 0.47 m against a floor of 0.52 m; the floor takes the gradient at the
    # vessel, a little weaker outside the curve than on it)
    assert abs(float(np.median(distance)) - floor) < 0.1


@pytest.mark.medium
def test_no_common_error_no_floor_and_a_search_run_gives_the_runs_floor(scenario_run, tmp_path: Path) -> None:
    assert (
        scenario_run("paper_case1", "controller=integrity", *CONTRASTS_ONLY)[0]["calibration_floor_m"] == 0.0
    )
    metrics, _ = scenario_run("paper_case1", "controller=integrity", *HIGH)
    spec = load_spec(ROOT / "specs" / "wide_tracking.toml")
    lean = run_for_spec(
        SCENARIOS_DIR / "paper_case1.toml", tmp_path, ["controller=integrity", *HIGH], (), spec
    )
    assert lean["spec"] == metrics["spec"]
    assert lean["calibration_floor_m"] == pytest.approx(metrics["calibration_floor_m"], rel=1e-12)


def test_an_evaluations_floor_is_logged_and_read_back() -> None:
    point = Point((0.5,), {"controller.c0": 50.0}, (Override("controller.c0", 50.0, "test"),))
    evaluation = Evaluation(3, point, "done", -0.2, {"holds_after_lock": -0.2}, 1.5, calibration_floor=1.25)
    assert _from_log(evaluation.as_json(), point).calibration_floor == 1.25
    old = {k: v for k, v in evaluation.as_json().items() if k != "calibration_floor_m"}  # an older log
    assert math.isnan(_from_log(old, point).calibration_floor)
