"""A domain that keeps the mission: leaving the plume's modelled water is an event, never a silent 0.

The Plume FMU's ``outside_domain`` output and its warning; a run that leaves the box ends
``left_domain`` with the exit time and share in its metrics and the flag in ``results.nc``; the
estimate ``plumecosim validate`` makes of whether a scenario's box holds its tracked curve
(:mod:`plumecosim.mission.domain`). The paper cases' metrics are unchanged: tests/test_readme_tables.py.
"""

from __future__ import annotations

import json
from pathlib import Path

import fmpy
import numpy as np
import pytest
import xarray as xr

from plumecosim.cli import main
from plumecosim.mission.domain import (
    LEFT_DOMAIN,
    OpenWaterPlume,
    box_of,
    domain_record_overrides,
    estimate_domain,
)
from plumecosim.mission.metrics import OUTSIDE_DOMAIN, domain_exit
from plumecosim.mission.scenario import prepare_scenario
from plumecosim.paths import SCENARIOS_DIR
from plumecosim.physics.plume_exact import ContinuousSource

CASE1 = SCENARIOS_DIR / "paper_case1.toml"
CASE2 = SCENARIOS_DIR / "paper_case2.toml"
#: the 900 s mission at 40 ppb whose curve grows out of Case 1's 80 m box (issue 28)
LONG_40_PPB = ["controller.c0=40", "experiment.stop=900"]


@pytest.fixture(scope="module")
def plume_fmu(fmus: Path) -> Path:
    return fmus / "Plume.fmu"


def test_the_plume_counts_the_points_outside_its_domain_and_warns_once(plume_fmu: Path):
    messages = []
    ramp = np.array([(0.0, 0.0), (2.0, 20.0)], dtype=[("time", float), ("usv_x", float)])
    result = fmpy.simulate_fmu(
        str(plume_fmu),
        validate=False,
        start_time=0.0,
        stop_time=2.0,
        step_size=0.1,
        output_interval=0.1,
        start_values={
            "x_min": -10.0, "x_max": 10.0, "y_min": -10.0, "y_max": 10.0, "dx": 0.5,
            "min_feature_size": 1.0, "spinup_time": 0.0, "release_rate": 0.0, "query_x[2]": 15.0,
        },
        input=ramp,  # the vessel crosses the east edge (x = 10 m) at t = 1 s
        output=["outside_domain", "c[2]"],
        logger=lambda *entry: messages.append(entry[-1].decode()),
    )  # fmt: skip
    t, outside = result["time"], result["outside_domain"]
    assert outside[0] == 1 and set(outside) == {1, 2} and np.all(np.diff(outside) >= 0)  # query point 2
    # and the vessel once past the edge (fmpy sets an input at a communication point after the get)
    assert 1.0 <= t[np.argmax(outside == 2)] <= 1.2 + 1e-9
    assert np.all(result["c[2]"] == 0)
    warnings = [m for m in messages if "outside the domain" in m]
    assert len(warnings) == 1 and "query point 2 at (15, 0) m" in warnings[0] and "t = 0 s" in warnings[0]


def test_domain_exit_is_the_first_record_outside_and_the_share_of_the_window():
    t = np.arange(0.0, 10.0, 0.5)
    outside = (t >= 6.0).astype(int)
    exit_ = domain_exit(t, outside, t >= 4.0)
    assert exit_["domain_exit_time_s"] == 6.0
    assert exit_["outside_domain_fraction"] == pytest.approx(8 / 12)
    never = domain_exit(t, np.zeros_like(t), t >= 4.0)
    assert never["domain_exit_time_s"] is None and never["outside_domain_fraction"] == 0.0


def test_a_scenario_records_the_domain_flag_whatever_its_record_list():
    system = prepare_scenario(CASE1, "")
    assert OUTSIDE_DOMAIN in system.record_signals
    assert ("plume", "outside_domain") in system.recorded()
    assert domain_record_overrides(system) == []  # already there: not twice


@pytest.mark.medium
def test_a_vessel_driven_out_of_the_box_ends_left_domain_with_the_exit_in_its_metrics(
    fmus: Path, tmp_path: Path, capsys
):
    """Case 1 with its box's south edge 1 m behind the vessel, which starts heading south in a
    current of 1.2 m/s to the south."""
    out = tmp_path / "run"
    sets = [
        "usv.psi0=-1.5707963267948966", "plume.x_min=-20", "plume.x_max=20", "plume.y_min=-13",
        "plume.y_max=20", "plume.spinup_time=30", "plume.current_u0=0", "plume.current_v0=-1.2",
        "experiment.stop=6",
    ]  # fmt: skip
    code = main(["run", str(CASE1), "--out", str(out), "-q", *[a for s in sets for a in ("--set", s)]])
    assert code == 1  # as for degraded: it ran to its end, but is not ok
    message = capsys.readouterr().err
    assert "run left the modelled water at t = " in message and "[-20, 20] x [-13, 20] m" in message
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == LEFT_DOMAIN
    assert metrics["simulated_time_s"] == pytest.approx(6.0)  # the run went on to its stop time
    # the bow sensor is 0.9 m ahead of the vessel: it leaves within the first seconds at 1 m/s
    assert 0 < metrics["domain_exit_time_s"] < 3.0
    assert f"t = {metrics['domain_exit_time_s']:.6g} s" in metrics["error"]
    assert metrics["outside_domain_fraction"] > 0.5  # the metrics window is the run's second half
    with xr.open_dataset(out / "results.nc", decode_times=False) as results:
        flag = results["plume_outside_domain"].values
        t = results["time"].values
        assert flag[0] == 0 and flag.max() >= 1
        assert t[np.argmax(flag > 0)] == pytest.approx(metrics["domain_exit_time_s"])
        assert "outside the domain" in results["plume_outside_domain"].attrs["long_name"]
    assert (out / "trajectory.png").is_file()  # the map, its window around the path outside the box


def test_the_open_water_plume_is_the_exact_continuous_source():
    """Without drift, schedule or puff the estimate's plume is plume_exact's spun-up source (its
    fewer nodes: within 1e-3)."""
    system = prepare_scenario(CASE1, "")
    plume = OpenWaterPlume.of(system)
    x, y = np.array([0.0, 5.0, -12.0, 3.0]), np.array([-6.0, 8.0, 14.0, -2.0])
    for turn in (0.0, 0.002):
        ours = OpenWaterPlume(**{**plume.__dict__, "turn_rate": turn})
        exact = ContinuousSource(
            q=plume.q, k=plume.k, current=plume.current, t_on=-plume.spinup, turn_rate=turn, t_turn=0.0
        )
        for t in (0.0, 60.0, 300.0):
            assert ours.concentration(x, y, t) == pytest.approx(exact.concentration(x, y, t), rel=1e-3)


@pytest.mark.medium
def test_validate_notes_when_the_40_ppb_curve_grows_out_of_case1s_box_in_900_s():
    estimate = estimate_domain(prepare_scenario(CASE1, "", LONG_40_PPB))
    assert estimate.error is None
    assert estimate.edge_time is not None and 60.0 < estimate.edge_time < 900.0
    note = estimate.note
    assert f"at about t = {estimate.edge_time:.0f} s of a run to 900 s" in note
    assert "40 ppb curve reaches the north edge" in note  # the current flows north-north-west
    x_min, x_max, y_min, y_max = estimate.needed
    assert x_min <= -40 and x_max >= 40 and y_min <= -40 and y_max > 40  # larger, to the north
    assert f"y_max = {y_max:g}" in note and "holds it to the stop time" in note
    # the larger box holds it: no note
    edges = zip(("x_min", "x_max", "y_min", "y_max"), estimate.needed, strict=True)
    bigger = [*LONG_40_PPB, *(f"plume.{key}={value:g}" for key, value in edges)]
    assert estimate_domain(prepare_scenario(CASE1, "", bigger)).note is None


@pytest.mark.slow
def test_the_900_s_40_ppb_mission_leaves_case1s_box_and_stays_in_the_auto_box(scenario_run):
    """The issue's mission (the README's figure, scripts/readme_figures.py): in the 80 m box the
    vessel follows the growing curve out of the modelled water and the run says so; with
    ``scenario.domain = auto`` it stays in the water the whole mission and tracks the curve."""
    fixed = scenario_run("paper_case1", *LONG_40_PPB)[0]
    assert fixed["status"] == LEFT_DOMAIN and 60.0 < fixed["domain_exit_time_s"] < 900.0
    grown, folder = scenario_run("paper_case1", *LONG_40_PPB, "scenario.domain=auto")
    assert grown["status"] == "ok" and grown["domain_exit_time_s"] is None
    assert grown["outside_domain_fraction"] == 0
    assert grown["mean_distance_to_curve_m"] < 1.0  # 0.43 m measured: the paper's law on the curve
    with xr.open_dataset(folder / "results.nc", decode_times=False) as results:
        assert results["plume_outside_domain"].values.max() == 0
        assert results["time"].values[-1] == pytest.approx(900.0)


@pytest.mark.parametrize("scenario", [CASE1, CASE2], ids=["case1", "case2"])
def test_validate_says_nothing_of_the_paper_cases_boxes(scenario: Path):
    estimate = estimate_domain(prepare_scenario(scenario, ""))
    assert estimate is not None and estimate.note is None and estimate.error is None
    assert estimate.needed == estimate.box


def test_validate_refuses_a_mission_that_starts_outside_or_whose_curve_the_box_cuts_from_the_start():
    outside = estimate_domain(prepare_scenario(CASE1, "", ["usv.y0=-45"]))
    assert outside.error.startswith("the vessel starts at (0, -45) m, outside the plume's domain")
    cut = estimate_domain(prepare_scenario(CASE1, "", ["controller.c0=8"]))
    assert "before the metrics window starts at 20 s" in cut.error and cut.note is None


@pytest.mark.medium
def test_plumecosim_validate_prints_the_note(fmus: Path, capsys):
    code = main(["validate", str(CASE1), *[a for s in LONG_40_PPB for a in ("--set", s)]])
    out = capsys.readouterr().out
    assert code == 0
    assert "note: the c0 = 40 ppb curve reaches the north edge" in out


@pytest.mark.medium
def test_an_auto_domain_grows_the_box_to_the_one_the_estimate_proposes_and_leaves_case1s_as_it_is():
    proposed = estimate_domain(prepare_scenario(CASE1, "", LONG_40_PPB)).needed
    sized = prepare_scenario(CASE1, "", [*LONG_40_PPB, "scenario.domain=auto"])
    assert box_of(sized) == proposed
    assert any(
        n.startswith("scenario.domain = auto: the plume's box [-40, 40] x [-40, 40] m is grown")
        for n in sized.notes
    )
    assert float(sized.parameter("plume", "dx")) == 0.25  # the same cells, more of them
    assert estimate_domain(sized).note is None
    case1 = prepare_scenario(CASE1, "", ["scenario.domain=auto"])
    assert box_of(case1) == (-40.0, 40.0, -40.0, 40.0) and not any("domain" in n for n in case1.notes)


@pytest.mark.medium
def test_an_auto_box_in_a_current_too_weak_to_balance_diffusion_stays_within_the_grids_limits():
    """A current of 0.2 mm/s (the wide space drew one: its world failed to start with a box of
    114244 x 114244 cells, k/|v| = 7 km of outflow-edge margin): the margin is at most the
    diffusion length of the plume's age, and the box the estimate proposes is a few hundred
    metres across, far inside the Plume FMU's 4e7 cells (measured 169 m x 171 m)."""
    weak = ["plume.current_u0=0.0001", "plume.current_v0=0.0001", "experiment.stop=725", "controller.c0=39.5"]
    x_min, x_max, y_min, y_max = estimate_domain(prepare_scenario(CASE1, "", weak)).needed
    assert (x_max - x_min) <= 300.0 and (y_max - y_min) <= 300.0
    assert (x_max - x_min) * (y_max - y_min) / 0.25**2 < 4e7
