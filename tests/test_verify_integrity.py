"""verify of the integrity controller (law_variant 3): its loops run its own tick, the scenario loop
takes the scenario's fluorometer faults as the co-simulation does, and check 8's findings (what it
passes and what it fails) are the co-simulation's own."""

import math
from pathlib import Path

import numpy as np
import pytest

from plumecosim.mission.scenario import run_scenario
from plumecosim.physics import robust
from plumecosim.runtime.events import Event
from plumecosim.runtime.results import open_results
from plumecosim.verify import integrity_check, robust_checks
from plumecosim.verify.config import CHECKS, INTEGRITY_CHECKS, ROBUST_CHECKS, load_config
from plumecosim.verify.coverage import coverage
from plumecosim.verify.scenario_loop import RunConditions, ScenarioLoop

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


def _isolations(time: np.ndarray, isolated: np.ndarray) -> list[tuple[float, int]]:
    """``(t, sensor)`` each time the isolated sensor changes (0: none)."""
    changes, previous = [], 0
    for t, j in zip(time, np.round(isolated).astype(int), strict=True):
        if j != previous:
            changes.append((float(t), int(j)))
            previous = j
    return changes


def test_faults_compose_as_the_masters_events() -> None:
    """The scenario loop's faults on a reading follow the events' rules (``plumecosim.runtime.events``):
    a hold freezes the value it first acted on, an offset after it adds its drift, an intermittent
    replaces the value in the first part of each cycle, each from its tick on; the other readings are
    untouched."""
    config = load_config(SCENARIOS / "sensor_faults_case1.toml", ["controller=integrity"])
    run = RunConditions.from_dict({**config.run, "faults": ()})
    sim = ScenarioLoop(config, robust_checks.scenario_loop(config, None).plume, None, run)
    faults = [
        [Event(1.0, "sensor.c_meas[2]", "hold"), Event(1.0, "sensor.c_meas[2]", "offset", rate=2.0)],
        [Event(0.5, "sensor.c_meas[4]", "intermittent", value=-1.0, period=1.0, duty=0.5)],
    ]
    shown = sim._faults(2, faults)
    h = run.step
    values = {k: shown(np.full((2, 4), 10.0 + k), k) for k in (0, 19, 20, 40, 30, 45)}
    assert values[19][0].tolist() == [29.0] * 4  # before 1 s: untouched
    assert values[20][0, 1] == 30.0 and values[40][0, 1] == pytest.approx(30.0 + 2.0 * 20 * h)
    assert values[40][0, [0, 2, 3]].tolist() == [50.0] * 3
    assert values[30][1, 3] == -1.0 and values[45][1, 3] == 55.0  # on for 0.5 s of each 1 s cycle
    assert values[0][1].tolist() == [10.0] * 4


def test_check_8_judges_a_copy_from_its_lock_whatever_its_mode_says() -> None:
    """Check 8 judges a copy's distance from its lock (its first sample within 0.5 m of the curve, the
    spec's) and a faulted one from 5 s after the fault on, whether or not its mode ever says track: a
    copy that never claims track and keeps within 0.4 m passes (its farthest 0.4 m, not inf), one that
    claims track 1.2 m off fails as dishonest, and one that never comes within 0.5 m is judged nowhere
    (inf, failing)."""
    t = np.arange(0.0, 50.0, 0.25)
    approach = np.where(t < 10.0, 3.0 - 0.3 * t, 0.2 + 0.2 * np.sin(t))
    approach = np.maximum(approach, 0.0)
    never_track = np.full(t.size, float(robust.MODE_APPROACH))
    none = np.zeros(t.size)
    row = integrity_check.judge("drift", 4, 1, t, approach, never_track, none + 4 * (t >= 25.0), 20.0)
    assert row["passed"] and row["distance_max_m"] == pytest.approx(approach[t >= 25.0].max())
    assert approach[t >= 25.0].max() <= 0.4
    claims = np.where(t > 30.0, float(robust.MODE_TRACK), robust.MODE_APPROACH)
    far = np.where(t > 30.0, 1.2, approach)
    dishonest = integrity_check.judge(None, 0, 1, t, far, claims, none, 20.0)
    assert dishonest["dishonest_track_samples"] == np.sum(t > 30.0) and not dishonest["passed"]
    lost = integrity_check.judge(None, 0, 1, t, np.full(t.size, 2.0), never_track, none, 20.0)
    assert lost["distance_max_m"] == math.inf and not lost["passed"]


@pytest.mark.medium
def test_the_scenario_loop_fails_the_fluorometers_as_the_cosimulation(fmus: Path, scenario_run) -> None:
    """``scenarios/sensor_faults_case1.toml`` (fluorometer 2 dead from 30 s, 3 drifting from 40 s, 4
    intermittent from 45 to 55 s) with the integrity controller: verify reads its ``[[events]]`` as
    the feature ``sensor_faults`` (no other events) and the scenario loop's own faults, which its
    checks 5, 7 and 8 then include; the loop isolates the same sensor at the same time as the
    co-simulation of the five FMUs (30.2 s both) and its path stays within 0.3 m of the run's
    (measured 0.23 m: the exact field against the PDE's cells)."""
    config = load_config(SCENARIOS / "sensor_faults_case1.toml", ["controller=integrity"])
    assert config.features["sensor_faults"]["count"] == 3 and "events" not in config.features
    assert [f["target"] for f in config.run["faults"]] == [f"sensor.c_meas[{j}]" for j in (2, 3, 4)]
    for check in ("vessel_loop", "region_of_attraction", "integrity"):
        assert coverage(check, "integrity", config.features)["covered"], check
    assert "sensor_faults" in coverage("closed_loop", "integrity", config.features)["missing"]
    sim = robust_checks.scenario_loop(config, config.vessel)
    trace = sim.simulate(np.array([sim.p]), np.array([sim.run.seed]))
    _, folder = scenario_run("sensor_faults_case1", "controller=integrity")
    with open_results(folder / "results.nc") as results:
        time = np.asarray(results["time"].values)
        isolated = np.asarray(results["controller_isolated_sensor"].values)
        path = np.column_stack([results["usv_x"].values, results["usv_y"].values])
    run_changes, loop_changes = _isolations(time, isolated), _isolations(trace.t, trace.isolated[:, 0])
    assert [j for _, j in loop_changes] == [j for _, j in run_changes] and run_changes
    assert np.allclose([t for t, _ in loop_changes], [t for t, _ in run_changes], atol=0.1)
    n = min(len(time), len(trace.t))
    assert np.allclose(time[:n], trace.t[:n])
    assert np.max(np.hypot(*(path[:n] - trace.vessel[:n, 0, 0:2]).T)) <= 0.3


@pytest.mark.slow
def test_verify_of_the_integrity_variant_and_its_findings_in_the_cosimulation(
    fmus: Path, verify_scenario, tmp_path: Path
) -> None:
    """``plumecosim verify scenarios/paper_case1.toml --set controller=integrity`` runs checks 1-7 on
    the integrity variant's own tick and check 8, its sensor integrity, covered on Case 1 (the
    scenario loop holds every feature of the case). Check 8 isolates each fluorometer's dead reading
    within 5 s and isolates nothing without a fault. Each copy it fails, the co-simulation of the
    FMUs with the same fault fails too, for the same reason (a wrong sensor isolated, the vessel
    farther than 1 m from the curve after the fault), and isolates the failed one as late (within
    0.5 s) or not at all; a copy it passes (fluorometer 3 dead) passes there too."""
    results = verify_scenario("paper_case1", "controller=integrity")
    assert results["checks"] == list(CHECKS + ROBUST_CHECKS + INTEGRITY_CHECKS)
    assert "integrity" in results["vessel_loop"]["variants"]
    check = results["integrity"]
    assert check["coverage"]["covered"] and check["verdict"] == ("PASS" if check["passed"] else "FAIL")
    dead = [r for r in check["rows"] if r["fault"] == "dead"]
    assert sorted(r["channel"] for r in dead) == [1, 2, 3, 4]
    assert all(r["isolated_after_s"] is not None and r["isolated_after_s"] <= 5.0 for r in dead)
    assert check["false_isolations"] == 0
    start = check["fault_time_s"]
    passing = next(r for r in dead if r["channel"] == 3 and r["passed"])
    for row in [*check["failures"], passing]:
        event = integrity_check.fault_event(row["fault"], row["channel"], start, 50.0)
        folder = tmp_path / f"{row['fault']}_{row['channel']}"
        stop = check["start_s"] + check["seconds"]
        metrics = run_scenario(
            SCENARIOS / "paper_case1.toml",
            folder,
            ["controller=integrity", f"experiment.stop={stop}"],
            keep=(),
            events=(event,),
        )
        assert metrics["status"] == "ok", metrics
        with open_results(folder / "results.nc") as res:
            time = np.asarray(res["time"].values)
            isolated = np.round(np.asarray(res["controller_isolated_sensor"].values)).astype(int)
            distance = np.abs(np.asarray(res["plume_level_distance"].values))
        after = time >= start
        wrong = bool(np.any(after & (isolated != 0) & (isolated != row["channel"])))
        far = float(distance[time >= start + integrity_check.ISOLATE_WITHIN].max())
        assert wrong == row["wrong_isolation"], (row, _isolations(time, isolated))
        assert (far > integrity_check.DISTANCE) == (row["distance_max_m"] > integrity_check.DISTANCE), (
            row,
            far,
        )
        right = time[after & (isolated == row["channel"])]
        delay = float(right[0] - start) if len(right) else None
        if row["isolated_after_s"] is None:
            assert delay is None, (row, delay)
        else:
            assert delay is not None and math.isclose(delay, row["isolated_after_s"], abs_tol=0.5), (
                row,
                delay,
            )


def test_verify_says_no_model_covers_the_calibration_turn():
    """The calibration turn is a coverage feature of an integrity scenario that enables it and outlasts
    its delay (the paper's minute does not); no check's model includes it: verify's loops run the
    patrol without it (the parameter vector its checks use has it 0)."""
    from plumecosim.physics import controller as law
    from plumecosim.runtime.system import apply_overrides, load_system
    from plumecosim.verify.config import load_config
    from plumecosim.verify.coverage import MODELS, scenario_features

    case1 = load_system(SCENARIOS / "paper_case1.toml")
    turning = ["controller=integrity", f"controller.calibration_turn={2 * math.pi}"]
    long = scenario_features(apply_overrides(case1, [*turning, "experiment.stop=600"]))
    assert long["calibration_turn"] == {"turn_rad": 2 * math.pi, "after_s": 60.0}
    assert "calibration_turn" not in scenario_features(apply_overrides(case1, turning))
    assert "calibration_turn" not in scenario_features(apply_overrides(case1, ["controller=integrity"]))
    assert not any("calibration_turn" in included for included in MODELS.values())
    config = load_config(SCENARIOS / "paper_case1.toml", [*turning, "experiment.stop=600"])
    p = config.parameters(3)
    assert p[list(law.PARAMETER_NAMES).index("calibration_turn")] == 0
