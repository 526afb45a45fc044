"""The paper's two cases end to end: `plumecosim run`, figures, metrics, and what they must show."""

import json
import shutil
from pathlib import Path

import pytest

from plumecosim.cli import main
from plumecosim.hil.emulator import toolchain_missing
from plumecosim.scenario import run_scenario

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
FIGURES = ("trajectory.png", "sensors.png", "actuation.png")


@pytest.fixture(scope="module")
def case_metrics(fmus, tmp_path_factory) -> dict[str, tuple[dict, Path]]:
    runs = {}
    for case in ("paper_case1", "paper_case2"):
        out = tmp_path_factory.mktemp(case)
        runs[case] = (run_scenario(SCENARIOS / f"{case}.toml", out), out)
    return runs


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
    assert json.loads((out / "metrics.json").read_text()) == pytest.approx(metrics, nan_ok=True)
    for figure in FIGURES:
        assert (out / figure).stat().st_size > 20_000
    assert (out / "plume_field.nc").exists() and (out / "results.nc").exists()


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


@pytest.mark.skipif(bool(toolchain_missing()), reason="AVR toolchain missing: bash scripts/setup_hil.sh")
def test_case1_with_the_emulated_board_in_real_time(fmus, tmp_path) -> None:
    metrics = run_scenario(SCENARIOS / "paper_case1.toml", tmp_path, ["sensor=hil", "experiment.stop=6.0"])
    assert metrics["status"] == "ok", metrics["error"]
    assert metrics["realtime"]["steps"] == 120
    assert (tmp_path / "sensor_raw_log.nc").exists() or (tmp_path / "sensor_raw_log.jsonl").exists()
    shutil.rmtree(tmp_path, ignore_errors=True)
