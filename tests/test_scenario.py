"""The paper's two cases end to end: `plumecosim run`, figures, metrics, and what they must show."""

import json
from pathlib import Path

import numpy as np
import pytest

from plumecosim.cli import main
from plumecosim.hil.emulator import toolchain_missing
from plumecosim.mission.scenario import run_scenario
from plumecosim.runtime.results import open_results

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
FIGURES = ("trajectory.png", "sensors.png", "actuation.png", "tracking.png", "gradient.png")


@pytest.fixture(scope="module")
def case_metrics(fmus, tmp_path_factory) -> dict[str, tuple[dict, Path]]:
    runs = {}
    for case in ("paper_case1", "paper_case2"):
        out = tmp_path_factory.mktemp(case)
        runs[case] = (run_scenario(SCENARIOS / f"{case}.toml", out), out)
    return runs


@pytest.mark.medium
@pytest.mark.parametrize("case", ["paper_case1", "paper_case2"])
def test_case_reaches_and_patrols_its_curve(case_metrics, case) -> None:
    metrics, out = case_metrics[case]
    assert metrics["status"] == "ok"
    # after the 20 s transient: the mean reading within a few ppb of c0, the vessel within a few
    # metres of the true curve, going round it counter-clockwise (the paper's patrol direction)
    assert metrics["rms_mean_reading_error_ppb"] < 4.0
    assert abs(metrics["mean_reading_ppb"] - metrics["c0_ppb"]) < 2.0
    assert metrics["mean_distance_to_curve_m"] < 2.0 and metrics["max_distance_to_curve_m"] < 4.0
    assert metrics["patrol_direction"] == "counter-clockwise" and metrics["laps"] > 0.3
    # the estimated gradient points within a few tens of degrees of the true one, about the right size
    assert (
        metrics["gradient_direction_error_median_deg"] < 15.0
        and metrics["gradient_direction_error_max_deg"] < 45
    )
    assert 0.7 < metrics["gradient_magnitude_ratio_median"] < 1.6
    assert json.loads((out / "metrics.json").read_text()) == pytest.approx(metrics, nan_ok=True)
    for figure in FIGURES:
        assert (out / figure).stat().st_size > 20_000
    assert (out / "plume_field.nc").exists() and (out / "results.nc").exists()


@pytest.mark.medium
def test_case1s_field_file_is_compact_within_its_stated_error(case_metrics, tmp_path) -> None:
    """Issue 30, item 3: Case 1's 60 s plume_field.nc was 50 MB (float64, uncompressed); the compact
    one is at most 5 MB, each value within the error its c variable states of the exact field
    (``scenario.field_precision = "exact"``: the Plume FMU's float64 values, as before)."""
    import netCDF4
    import numpy as np

    from plumecosim.mission.plume_field import FIELD_STEP

    _, out = case_metrics["paper_case1"]
    assert (out / "plume_field.nc").stat().st_size <= 5_000_000
    run_scenario(
        SCENARIOS / "paper_case1.toml", tmp_path, ['scenario.field_precision="exact"'], keep=("field",)
    )
    with (
        netCDF4.Dataset(out / "plume_field.nc") as compact,
        netCDF4.Dataset(tmp_path / "plume_field.nc") as exact,
    ):
        assert compact["c"].dtype == np.float32 and compact["c"].filters()["zlib"]
        assert exact["c"].dtype == np.float64 and not exact["c"].filters()["zlib"]
        bound = float(compact["c"].error_bound_ppb)
        assert FIELD_STEP / 2 < bound < FIELD_STEP and f"within {bound:.3g} ppb" in compact["c"].comment
        assert np.array_equal(compact["time"][:], exact["time"][:])
        error = np.abs(compact["c"][:].astype(np.float64) - exact["c"][:])
        assert 0 < error.max() <= bound


@pytest.mark.medium
def test_case1_metrics_with_the_explicit_plume_scheme_differ_by_less_than_the_noise(case_metrics, tmp_path):
    """The scenarios' plume scheme (adi) against the explicit one. Bounds: below what a change of the
    sensor noise seed (1 to 2, 1 to 3, explicit) moved each metric when they were set (git log), but
    for the saturation fraction, which the scheme moved more than the seed did; the assertion's
    message gives the differences."""
    adi, _ = case_metrics["paper_case1"]
    explicit = run_scenario(SCENARIOS / "paper_case1.toml", tmp_path, ["plume.scheme=0"])
    bounds = {
        "rms_mean_reading_error_ppb": 0.1, "mean_reading_ppb": 0.1, "mean_distance_to_curve_m": 0.03,
        "max_distance_to_curve_m": 0.25, "mean_speed_over_ground_m_s": 0.03, "laps": 0.03,
        "gradient_direction_error_median_deg": 1.0, "gradient_magnitude_ratio_median": 0.03,
        "thruster_saturation_fraction": 0.04,
    }  # fmt: skip
    differences = {name: abs(adi[name] - explicit[name]) for name in bounds}
    assert all(differences[name] < bound for name, bound in bounds.items()), differences


def test_the_plumes_transport_period_moves_the_metrics_less_than_the_noise(fmus, tmp_path):
    """The scenarios' transport period (0.2 s) against the plume's whole transport every step, on the
    robust controller's Case 1 (bench/bench_multirate.py measures both against the converged run at
    0.0125 s steps). The bounds are the spread of four noise seeds when they were set (git log); the
    assertion's message gives the differences."""
    case1 = SCENARIOS / "paper_case1.toml"
    every_step, periodic = (
        run_scenario(case1, tmp_path / str(i), ["controller=robust", *overrides], keep=())
        for i, overrides in enumerate((["plume.transport_period=0"], []))
    )
    bounds = {
        "mean_distance_to_curve_m": 0.015, "max_distance_to_curve_m": 0.05,
        "rms_mean_reading_error_ppb": 0.024, "mean_speed_over_ground_m_s": 0.005,
        "thruster_saturation_fraction": 0.028, "yaw_rate_oscillation_rad_s": 0.013,
    }  # fmt: skip
    differences = {name: abs(periodic[name] - every_step[name]) for name in bounds}
    assert all(differences[name] < bound for name, bound in bounds.items()), differences


def test_run_without_argument_runs_case1_into_a_fresh_folder(fmus, tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["run", "--quiet", "--set", "experiment.stop=2.0"]) == 0
    printed = capsys.readouterr().out
    (folder,) = (tmp_path / "runs").iterdir()
    assert folder.name.startswith("paper_case1-") and f"runs/{folder.name}" in printed
    assert "rms_mean_reading_error_ppb" in printed
    assert (folder / "metrics.json").exists()


def test_bad_override_is_one_line(fmus, tmp_path, capsys) -> None:
    code = main(["run", str(SCENARIOS / "paper_case1.toml"), "--out", str(tmp_path), "--set", "usv.mass=3"])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("plumecosim: error: ") and "no variable 'mass'" in err and "\n" not in err


@pytest.mark.slow
@pytest.mark.hil
@pytest.mark.skipif(bool(toolchain_missing()), reason="AVR toolchain missing: bash scripts/setup_hil.sh")
def test_case1_in_real_time_on_the_emulated_board_through_line_faults(fmus, tmp_path) -> None:
    faults = '"corrupt:0:60:0.01;silence:20:2;drop:40:0.5"'  # 1 % bad frames, 2 s silence, a drop
    metrics = run_scenario(
        SCENARIOS / "paper_case1.toml", tmp_path, ["sensor=hil", f"sensor.faults={faults}"]
    )
    assert metrics["status"] == "ok", metrics["error"]
    assert metrics["realtime"]["steps"] == 1200
    # it still tracks the curve (the software sensor's bound, test_case_reaches_and_patrols_its_curve)
    assert metrics["mean_distance_to_curve_m"] < 2.0
    # the board is read on the wall clock, so how the loop does (the level error's absolute figure)
    # follows the host's load: bench/bench_hil_faults.py measures it. The load does not move that
    # the board reads the level its fluorometers see: the readings' RMS level error over the metrics
    # window is the true centroid concentration's of the same run, within the 10-bit quantization
    # and the silence's held value (the bound: the measured spread, issue 29 / git log)
    ratio = metrics["rms_mean_reading_error_ppb"] / metrics["rms_true_centroid_error_ppb"]
    assert 0.95 < ratio < 1.10, ratio
    with open_results(tmp_path / "results.nc") as results:
        assert results.sizes["time"] == 1201  # no record lost
        assert results["sensor_checksum_errors"].values[-1] > 0  # corrupted frames counted
        assert results["sensor_connects"].values[-1] >= 2  # the drop and the reconnect
        assert set(np.unique(results["sensor_link_state"].values)) == {0, 1, 2}  # fresh, held, lost
        assert np.isfinite(results["controller_c_meas"].values).all()  # what the controller received
    assert (tmp_path / "sensor_raw_log.nc").exists() or (tmp_path / "sensor_raw_log.jsonl").exists()


@pytest.mark.medium
def test_animation_on_request(fmus, tmp_path) -> None:
    metrics = run_scenario(
        SCENARIOS / "paper_case1.toml", tmp_path, ["experiment.stop=4.0", "scenario.animate=true"]
    )
    assert metrics["status"] == "ok"
    gif = tmp_path / "trajectory.gif"
    assert gif.read_bytes()[:6] in (b"GIF87a", b"GIF89a") and gif.stat().st_size > 10_000


@pytest.mark.parametrize(
    ("case", "overrides", "level"),
    [
        ("paper_case1", [], 50.0),
        ("paper_case2", ["controller=robust"], 40.0),
        ("paper_case1", ["controller=robust", "controller.c0=72.5"], 72.5),
        ("paper_case1", ["plume.level=0"], 0.0),  # an override of the plume's level wins
    ],
)
def test_the_plume_level_is_the_controllers_c0(fmus, tmp_path, case, overrides, level) -> None:
    from plumecosim.mission.scenario import prepare_scenario

    system = prepare_scenario(SCENARIOS / f"{case}.toml", tmp_path / "f.bin", overrides)
    assert float(system.parameter("plume", "level")) == level


def test_a_file_that_adds_events_to_a_scenario_runs_as_that_scenario(fmus, tmp_path) -> None:
    """A file of ``base = "paper_case1.toml"`` and ``[[events]]`` alone is a scenario (its base's
    ``[scenario]``): ``plumecosim run`` gives its metrics and the plume's distance to the 50 ppb
    curve, as for ``scenarios/sensor_faults_case1.toml``; a file whose chain of bases holds no
    ``[scenario]`` (or loops) is not one."""
    from plumecosim.mission.scenario_file import is_scenario

    derived = tmp_path / "drift.toml"
    derived.write_text(
        f'base = "{SCENARIOS / "paper_case1.toml"}"\n[experiment]\nstop = 5.0\n'
        '[[events]]\ntime = 2.0\ntarget = "sensor.c_meas[3]"\naction = "offset"\nrate = 0.5\n'
    )
    assert is_scenario(derived)
    assert main(["run", str(derived), "--out", str(tmp_path / "run"), "-q"]) == 0
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["status"] == "ok"
    with open_results(tmp_path / "run" / "results.nc") as results:
        assert float(results["plume_level"]) == 50.0
        assert np.abs(results["plume_level_distance"].values).max() > 1.0
    plain, loop = tmp_path / "plain.toml", tmp_path / "loop.toml"
    plain.write_text("[experiment]\nstart = 0.0\nstop = 1.0\nstep = 0.1\n")
    loop.write_text('base = "loop.toml"\n')
    assert not is_scenario(plain) and not is_scenario(loop)
