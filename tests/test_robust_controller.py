"""The robust controller (``--set controller=robust``, law_variant 2) in the co-simulation: the paper's
Case 1 and Case 2 (0.5 ppb noise, calibration errors, metrics after 20 s) and the robustness cases of
issue 14, each a real run of the five FMUs. What the runs give: the README's tables written by
``scripts/readme_tables.py`` (the paper's cases and the harder cases below, checked by
``tests/test_readme_tables.py``); the docstrings say where each bound comes from."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr

from plumecosim.mission.metrics import Field, distance_to_path
from plumecosim.mission.scenario import run_scenario
from plumecosim.verify.config import CHECKS, ROBUST_CHECKS, load_config

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


def _run(shared, tmp_path: Path, case: str, *overrides: str, seed: int | None = None) -> dict:
    """The run's metrics, its files in ``tmp_path``; with the scenario's own seeds the session's run
    (``shared``: ``tests/conftest.py``'s ``scenario_run``, the same run the README's tables read), its
    files linked into ``tmp_path``."""
    if seed is None:
        metrics, folder = shared(case, "controller=robust", *overrides, keep=("csv", "field"))
        tmp_path.mkdir(parents=True, exist_ok=True)
        for name in ("results.csv", "results.nc", "plume_field.nc", "metrics.json"):  # what the tests read
            (tmp_path / name).symlink_to(folder / name)
    else:
        metrics = run_scenario(
            SCENARIOS / f"{case}.toml", tmp_path, ["controller=robust", *overrides], seed=seed
        )
    assert metrics["status"] == "ok", metrics
    return metrics


@pytest.mark.medium
@pytest.mark.parametrize("seed", [None, 11, 12, 13])
@pytest.mark.parametrize("case", ["paper_case1", "paper_case2"])
def test_robust_tracks_the_paper_cases(
    tmp_path: Path, fmus: Path, scenario_run, case: str, seed: int | None
) -> None:
    """Issue 14's targets after 20 s (the bounds are the issue's, not measured), with the scenario's
    seeds (their figures: the README's controllers table) and three others."""
    m = _run(scenario_run, tmp_path, case, seed=seed)
    assert m["mean_distance_to_curve_m"] <= 0.2
    assert m["max_distance_to_curve_m"] <= 0.5
    assert m["rms_mean_reading_error_ppb"] <= 1.0
    assert abs(m["mean_speed_over_ground_m_s"] - 1.5) <= 0.15
    assert m["thruster_saturation_fraction"] <= 0.10
    assert m["yaw_rate_oscillation_rad_s"] <= 0.05
    mode = pd.read_csv(tmp_path / "results.csv")["controller.mode"]
    assert mode.iloc[-400:].eq(0).all()  # tracking through the last 20 s


@pytest.mark.medium
def test_robust_finds_the_plume_from_30_m_out(tmp_path: Path, fmus: Path, scenario_run) -> None:
    """Start 30 m south of the source, where the field is 0.72 ppb: the search spiral finds the plume
    and the vessel tracks the 50 ppb curve from 120 s on (bound: issue 14's 0.2 m target widened to
    0.5 m for a start this far out; the figures: the README's robust-cases table)."""
    m = _run(
        scenario_run,
        tmp_path,
        "paper_case1",
        "usv.y0=-30.0",
        "experiment.stop=150.0",
        "scenario.transient=120.0",
    )
    field = Field.from_dataset(xr.open_dataset(tmp_path / "plume_field.nc", decode_times=False))
    assert field.sample(0, np.array([0.0]), np.array([-30.0]))[0] < 1.0
    modes = pd.read_csv(tmp_path / "results.csv")["controller.mode"]
    assert modes.iloc[0] == 1 and (modes == 0).any()  # searched, then tracked
    assert m["mean_distance_to_curve_m"] <= 0.5


@pytest.mark.medium
def test_robust_tracks_with_four_times_the_noise(tmp_path: Path, fmus: Path, scenario_run) -> None:
    """2 ppb per reading (4x Case 1), the field filter told so (``kf_noise``): bound: issue 14's
    0.2 m mean-distance target widened for the noise (the figures: the README's robust-cases table)."""
    m = _run(scenario_run, tmp_path, "paper_case1", "sensor.noise_std=2.0", "controller.kf_noise=2.0")
    assert m["mean_distance_to_curve_m"] <= 0.5


def test_robust_tracks_a_heavier_vessel_with_slower_shafts_than_its_design_model(
    tmp_path: Path, fmus: Path, scenario_run
) -> None:
    """Mass +30 % (payload 20 -> 46.4 kg) and a 2 s shaft lag, the design model unchanged (88 kg, 1 s):
    the controller identifies the lag from the measured shaft speeds and slows its guidance to it
    (the figures: the README's robust-cases table). Both bounds come from this run's distribution over
    seeds (git log): the distance's is about a fifth above the largest of twelve seeds; the saturation's
    lies between this run's seeds and those of ``lag_schedule = 0`` (the lag identified and led, the
    gains not scheduled), which have a propeller at its limit several times as often."""
    m = _run(
        scenario_run, tmp_path, "paper_case1", "usv.mass_payload=46.4", "usv.propeller_time_constant=2.0"
    )
    assert m["mean_distance_to_curve_m"] <= 0.25
    assert m["thruster_saturation_fraction"] <= 0.2


@pytest.mark.medium
def test_verify_states_the_heavier_vessels_margin(fmus: Path, verify_scenario) -> None:
    """verify on the heavier vessel with the slower shafts (as above), under Case 1's conditions (noise,
    calibration errors, stirring; the scenario loop): check 5 passes and covers the scenario, its
    scheduled gains can grow by more than for the design vessel before the loop weaves (bounds about
    what verify printed when they were set, git log; ``plumecosim verify`` prints the figures);
    check 7 fails: not every one of the 80 starts settles (starts 6 m outside the curve at rest)."""
    results = verify_scenario(  # verify on the config plumecosim verify builds, once a session (conftest)
        "paper_case1", "controller=robust", "usv.mass_payload=46.4", "usv.propeller_time_constant=2.0"
    )
    vessel = results["vessel_loop"]
    assert vessel["verdict"] == "PASS" and vessel["coverage"]["covered"]
    assert 1.3 < vessel["variants"]["robust"]["gain_factor_edge"] < 1.8
    roa = results["region_of_attraction"]
    assert roa["coverage"]["covered"] and 70 <= roa["converged"] < roa["starts"] == 80


def test_robust_tracks_in_three_times_the_current(tmp_path: Path, fmus: Path, scenario_run) -> None:
    """0.3 m/s (3x Case 1): the 50 ppb curve then passes 3 m upstream of the source. The course is
    steered through the water (the crab angle from the measured current). Bound: the mean-distance
    target widened for the current (the figures: the README's robust-cases table)."""
    m = _run(scenario_run, tmp_path, "paper_case1", "plume.current_u0=-0.18", "plume.current_v0=0.24")
    assert m["mean_distance_to_curve_m"] <= 0.5


@pytest.mark.medium
def test_robust_path_is_a_property_of_the_system_not_of_the_master(
    tmp_path: Path, fmus: Path, scenario_run
) -> None:
    """Case 1 under Gauss-Seidel and under Jacobi: after the 20 s transient every point of one path is
    within 0.3 m of the other path, compared as curves (the figures: below the README's robust-cases
    table); along the curve the phase is free (the runs end apart by a fraction of a second of
    patrol)."""
    paths = {}
    for scheme in ("gauss-seidel", "jacobi"):
        _run(scenario_run, tmp_path / scheme, "paper_case1", f"experiment.scheme={scheme}")
        data = pd.read_csv(tmp_path / scheme / "results.csv")
        paths[scheme] = (data["time"].to_numpy(), data[["usv.x", "usv.y"]].to_numpy())

    def arc(scheme: str, t0: float, t1: float) -> np.ndarray:
        t, xy = paths[scheme]
        return xy[(t >= t0) & (t <= t1)]

    # each path from 20 s to 2 s before the end, against the other's whole patrol from 15 s on
    assert distance_to_path(arc("gauss-seidel", 20, 58), arc("jacobi", 15, 60)).max() < 0.3
    assert distance_to_path(arc("jacobi", 20, 58), arc("gauss-seidel", 15, 60)).max() < 0.3


@pytest.mark.medium
@pytest.mark.parametrize(("case", "edge", "settled"), [("paper_case1", 1.31, 79), ("paper_case2", 1.09, 80)])
def test_verify_of_the_robust_controller_under_the_cases_conditions(
    fmus: Path, verify_scenario, case: str, edge: float, settled: int
) -> None:
    """verify on each case with ``controller=robust`` (its own checks, ``variants = (2,)``): check 5's
    and check 7's loop covers the scenario (noise and its seeds, calibration, sample-and-hold, the
    master's exchange, the growing plume, the stirring, Case 2's turning current); check 5 passes,
    with the largest gain factor that does not weave (the parametrized ``edge``: what verify gives,
    to 0.1; on Case 1 the runs weave between 1.25 and 1.5, studies/weave_agreement.toml); check 7
    settles the parametrized count of the 80 starts (on Case 1 one start 6 m outside, heading away
    at rest, still weaves after 20 s: the run from it too, test below). Checks 1-4 and 6 pass on
    their idealised models, NOT COVERED."""
    config = load_config(SCENARIOS / f"{case}.toml", ["controller=robust"])
    assert config.variants == (2,)
    results = verify_scenario(case, "controller=robust")  # verify on that config, once a session
    assert {name: results[name]["passed"] for name in results["checks"]} == {
        **dict.fromkeys((*CHECKS, *ROBUST_CHECKS), True),
        "region_of_attraction": settled == 80,
    }
    for name in ("vessel_loop", "region_of_attraction"):
        assert results[name]["coverage"]["covered"], results[name]["coverage"]
    assert results["vessel_loop"]["variants"]["robust"]["gain_factor_edge"] == pytest.approx(edge, abs=0.1)
    assert results["region_of_attraction"]["converged"] == settled


@pytest.mark.medium
def test_check_7s_failing_start_weaves_in_the_run_too(tmp_path: Path, fmus: Path, scenario_run) -> None:
    """Case 1's start that check 7 finds not settling (6 m outside the curve, heading 270 degrees from
    its tangent, at rest): the co-simulation from it weaves too after 20 s (beyond the weave
    tolerance, 0.05 rad/s), by as much as verify's loop from the same start (within 10 %)."""
    import math

    from plumecosim.verify import robust_checks

    config = load_config(SCENARIOS / "paper_case1.toml", ["controller=robust"])
    sim = robust_checks.scenario_loop(config, config.vessel)
    points = sim.plume.level_points(50.0, 8, sim.run.start)[::4]
    states, _ = robust_checks.start_states(sim, points[1:], (-6.0,), (1.5 * math.pi,), (0.0,))
    x, y, psi, u = states[0][:4]
    m = _run(
        scenario_run, tmp_path, "paper_case1", f"usv.x0={x}", f"usv.y0={y}", f"usv.psi0={psi}", f"usv.u0={u}"
    )
    assert m["yaw_rate_oscillation_rad_s"] > 0.05
    trace = sim.simulate(np.array([sim.p]), np.array([sim.run.seed]), states, 60.0)
    assert trace.yaw_rate_oscillation(20.0)[0] == pytest.approx(m["yaw_rate_oscillation_rad_s"], rel=0.1)
