"""Studies in warm worker processes: restored spin-ups, kept files, crashes, workers without the files."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import threading
from pathlib import Path

import netCDF4
import numpy as np
import pytest
import xarray as xr

from plumecosim.paths import DEFAULT_SCENARIO
from plumecosim.studies import execution, warm
from plumecosim.studies.execution import execute_run, read_manifest, run_study
from plumecosim.studies.study_file import DEFAULT_RUNNER, StudyFileError, load_study

TESTS = Path(__file__).parent
PYTHON = sys.executable


def _metrics_without_wall_time(metrics: dict) -> str:
    """The metrics but the wall-clock ones, as JSON text (a NaN, e.g. a lock never reached, equals
    itself there)."""
    import json

    return json.dumps(
        {k: v for k, v in metrics.items() if "wall" not in k and "real_time" not in k}, sort_keys=True
    )


def test_a_run_restored_from_the_spin_up_state_equals_a_fresh_one_bit_for_bit(fmus: Path, tmp_path: Path):
    # a release rate of this test only: the warm process has no state of this set-up yet
    overrides = ["experiment.stop=3", "plume.release_rate=401", "sensor.seed=5"]
    fresh = execute_run(DEFAULT_RUNNER, str(DEFAULT_SCENARIO), overrides, str(tmp_path / "fresh"), 300)
    restored = execute_run(DEFAULT_RUNNER, str(DEFAULT_SCENARIO), overrides, str(tmp_path / "restored"), 300)
    assert fresh["status"] == restored["status"] == "done", (fresh["error"], restored["error"])
    assert fresh["restored_initializations"] == 0 and restored["restored_initializations"] >= 1
    a = xr.load_dataset(tmp_path / "fresh" / "results.nc")
    b = xr.load_dataset(tmp_path / "restored" / "results.nc")
    assert list(a.data_vars) == list(b.data_vars) and a.sizes["time"] == 61
    for name in a.data_vars:
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)  # bit for bit
    assert _metrics_without_wall_time(fresh["metrics"]) == _metrics_without_wall_time(restored["metrics"])
    # another sensor seed keeps the plume's set-up: restored too, and the same plume at the start
    other = execute_run(
        DEFAULT_RUNNER, str(DEFAULT_SCENARIO), [*overrides[:2], "sensor.seed=6"], str(tmp_path / "other"), 300
    )
    assert other["restored_initializations"] >= 1
    c = xr.load_dataset(tmp_path / "other" / "results.nc")
    assert float(c["plume_total_mass"][0]) == float(a["plume_total_mass"][0])
    assert not np.array_equal(c["sensor_c_meas"].values, a["sensor_c_meas"].values)


def test_a_study_run_keeps_results_nc_and_its_metrics_by_default(fmus: Path, tmp_path: Path):
    result = execute_run(
        DEFAULT_RUNNER, str(DEFAULT_SCENARIO), ["experiment.stop=2"], str(tmp_path / "run"), 300
    )
    assert result["status"] == "done", result["error"]
    names = sorted(p.name for p in (tmp_path / "run").iterdir())
    assert names == [".plumecosim-run", "metrics.json", "result.json", "results.nc", "stderr.txt"]
    with netCDF4.Dataset(tmp_path / "run" / "results.nc") as dataset:
        assert dataset.data_model == "NETCDF3_64BIT_OFFSET" and dataset.status == "ok"
    assert json.loads((tmp_path / "run" / "metrics.json").read_text())["scenario"] == str(DEFAULT_SCENARIO)
    assert "mean_distance_to_curve_m" in result["metrics"]  # the field is read for the metrics, not kept
    # the study's run sets the plume's level to the controller's c0: the distance to the 50 ppb curve
    with netCDF4.Dataset(tmp_path / "run" / "results.nc") as dataset:
        distance = dataset["plume_level_distance"][:]
    assert "time_to_first_lock_s" in result["metrics"] and 3.0 < distance[0] < 8.0


@pytest.mark.parametrize(
    ("line", "message"),
    [
        (
            "keep = ['movie']",
            "s.toml:5: study.keep: 'movie' is not allowed; expected a list of strings, each one of 'csv', "
            "'field', 'figures'",
        ),
        (
            "keep = ['csv']\nrunner = '../study_runners.py:oscillator'",
            "study.keep: only for the default runner",
        ),
    ],
)
def test_keep_entries_are_checked(tmp_path: Path, line: str, message: str) -> None:
    shutil.copy(TESTS / "studies" / "oscillator_scenario.toml", tmp_path)
    shutil.copy(TESTS / "study_runners.py", tmp_path.parent)
    path = tmp_path / "s.toml"
    path.write_text(
        f"[study]\nname = 's'\nscenario = 'oscillator_scenario.toml'\nmetrics = ['rho']\n{line}\n"
        "[parameters]\nk = [1]\n"
    )
    with pytest.raises(StudyFileError) as error:
        load_study(path)
    assert message in str(error.value) and str(path) in str(error.value)


def test_a_run_that_crashes_its_warm_process_fails_alone(tmp_path: Path, monkeypatch) -> None:
    shutil.copy(TESTS / "studies" / "oscillator_scenario.toml", tmp_path)
    path = tmp_path / "crash.toml"
    path.write_text(
        "[study]\nname = 'crash'\nscenario = 'oscillator_scenario.toml'\n"
        f"runner = '{TESTS / 'study_runners.py'}:oscillator'\nmetrics = ['rho']\n"
        "seed_parameter = ''\noverrides = ['osc.crash_k1=2', 'osc.fail_k1=3']\n"
        "[parameters]\nosc.k1 = [1.0, 2.0, 3.0, 4.0]\n"
    )
    study = load_study(path)
    (tmp_path / "tmp").mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))  # the workers' temporary folder
    outcome = run_study(study, tmp_path / "out", workers=1, progress=False)  # every run on one worker
    assert list((tmp_path / "tmp").glob("plumecosim-*")) == []  # the workers' files are gone
    runs = {
        entry["parameters"]["osc.k1"]: entry for entry in read_manifest(tmp_path / "out")["runs"].values()
    }
    assert (outcome.done, outcome.failed) == (2, 2)
    assert runs[2.0]["error"] == "the run's warm process died (killed by signal 11)"
    assert runs[3.0]["error"] == "RuntimeError: chosen failure at k1 = 3"
    assert runs[1.0]["status"] == runs[4.0]["status"] == "done"


@pytest.mark.medium
def test_a_runner_exception_keeps_the_warm_process_and_a_crash_or_timeout_replaces_it(tmp_path: Path) -> None:
    runner = f"{TESTS / 'study_runners.py'}:oscillator"
    scenario = str(TESTS / "studies" / "oscillator_scenario.toml")

    def run(*overrides: str, time_limit: float = 60) -> dict:
        return execute_run(
            runner, scenario, ["osc.report_pid=1", *overrides], str(tmp_path / "run"), time_limit
        )

    first = run()
    assert run("osc.fail_k1=1")["status"] == "failed"
    after_exception = run()
    assert run("osc.crash_k1=1")["error"] == "the run's warm process died (killed by signal 11)"
    after_crash = run()
    assert run("osc.hang_k1=1", time_limit=2)["status"] == "timeout"
    after_timeout = run()
    pids = [r["metrics"]["pid"] for r in (first, after_exception, after_crash, after_timeout)]
    assert pids[0] == pids[1] and len(set(pids[1:])) == 3


REUSE_CHILD = """
import json, sys
from pathlib import Path
from plumecosim.runtime.components import RunReuse
from plumecosim.runtime.master import FixedStepMaster
from plumecosim.runtime.system import apply_overrides, load_system
reuse = RunReuse()
system = apply_overrides(load_system(sys.argv[1]), ["experiment.stop=1"])
system.reuse = reuse  # the copies apply_overrides makes below keep it
libraries = []
for _ in range(2):
    assert FixedStepMaster(system).run(None).ok
    maps = Path("/proc/self/maps").read_text()
    libraries.append(sorted({line.split()[-1] for line in maps.splitlines() if "plumecosim-" in line}))
twice = reuse.restored
for seed in range(12):  # a new sensor set-up every run: more set-ups than are kept; the others stay
    assert FixedStepMaster(apply_overrides(system, [f"sensor.seed={seed + 10}"])).run(None).ok
report = {"unpacked": len(reuse.unpacked), "restored": twice, "libraries": libraries}
print(json.dumps({**report, "restored_later": reuse.restored - twice}))
"""


def test_reused_fmus_are_unpacked_and_loaded_once_per_process(fmus: Path) -> None:
    child = subprocess.run(
        [PYTHON, "-c", REUSE_CHILD, str(DEFAULT_SCENARIO)], capture_output=True, text=True, check=True
    )
    report = json.loads(child.stdout.splitlines()[-1])
    assert report["unpacked"] == 4 and report["restored"] == 4  # each FMU's initialization, once
    assert report["restored_later"] == 3 * 12  # the vessel's, the plume's and the controller's
    first, second = report["libraries"]
    assert len(first) == 4 and first == second  # the same four libraries stay mapped between runs


def test_a_warm_process_removes_its_files_when_closed() -> None:
    bundle = warm.study_bundle(
        TESTS / "studies" / "oscillator_scenario.toml", f"{TESTS / 'study_runners.py'}:oscillator"
    )
    warm._PROCESSES.pop(threading.get_ident(), None)  # a new warm process for this test
    assert warm.run_in_warm_process(bundle, [], [], 60, "s.toml")["status"] == "done"
    process = warm._PROCESSES.pop(threading.get_ident())
    assert list(process.folder.glob(f"tmp/plumecosim-bundle-{bundle['key']}-*"))  # its copy of the files
    process.close()
    assert not process.folder.exists()


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.mark.medium
def test_a_worker_in_another_folder_runs_a_study_whose_files_it_cannot_see(
    fmus: Path, tmp_path: Path, monkeypatch
) -> None:
    """The study folder (scenario, FMUs) is moved away once the study has packed its files, before any
    run: the worker, started in a folder of its own, runs from what the study shipped, and the study
    writes the run folders from what the worker sent back."""
    study_dir, home = tmp_path / "study", tmp_path / "worker_home"
    (study_dir / "scenarios").mkdir(parents=True)
    home.mkdir()
    shutil.copy(DEFAULT_SCENARIO, study_dir / "scenarios")
    shutil.copytree(fmus, study_dir / "fmus", ignore=shutil.ignore_patterns("*.tmp*"))
    (study_dir / "s.toml").write_text(
        "[study]\nname = 'remote'\nscenario = 'scenarios/paper_case1.toml'\nseed = 4\n"
        "metrics = ['simulated_time_s', 'mean_distance_to_curve_m']\n"
        "overrides = ['experiment.stop=2']\nkeep = ['figures', 'csv', 'field']\n[parameters]\nseeds = 2\n"
    )
    study = load_study(study_dir / "s.toml")
    real_bundle = warm.study_bundle

    def bundle_then_hide(scenario, runner):
        bundle = real_bundle(scenario, runner)
        study_dir.rename(tmp_path / "gone")  # no process can see the study's files from here on
        return bundle

    monkeypatch.setattr(execution, "study_bundle", bundle_then_hide)
    dask = str(Path(PYTHON).parent / "dask")
    address = f"tcp://127.0.0.1:{_free_port()}"
    log = open(tmp_path / "dask.log", "wb")
    scheduler = subprocess.Popen(
        [dask, "scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1], "--no-dashboard"],
        stderr=log,
        cwd=home,
    )
    worker = subprocess.Popen(
        [
            dask,
            "worker",
            address,
            "--nworkers",
            "1",
            "--nthreads",
            "1",
            "--no-dashboard",
            "--host",
            "127.0.0.1",
        ],
        stderr=log,
        cwd=home,
        env={**os.environ, "TMPDIR": str(home)},
    )
    try:
        from distributed import Client

        with Client(address, timeout=60) as client:
            client.wait_for_workers(1, timeout=60)
        outcome = run_study(study, tmp_path / "out", scheduler=address, progress=False)
    finally:
        for process in (worker, scheduler):
            process.terminate()
        for process in (worker, scheduler):
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        log.close()
    runs = read_manifest(tmp_path / "out")["runs"]
    assert outcome.done == 2, [entry["error"] for entry in runs.values()]
    assert not study_dir.exists()
    for key in runs:
        folder = tmp_path / "out" / "runs" / key
        names = sorted(p.name for p in folder.iterdir())
        assert names == sorted(
            [
                ".plumecosim-run",
                "actuation.png",
                "gradient.png",
                "metrics.json",
                "result.json",
                "results.nc",
                "sensors.png",
            ]
            + ["plume_field.nc", "results.csv", "stderr.txt", "tracking.png", "trajectory.png"]
        )
        metrics = json.loads((folder / "metrics.json").read_text())
        assert metrics["scenario"] == str(study.scenario)
        np.testing.assert_allclose(metrics["simulated_time_s"], 2.0, atol=0.1)


def test_the_warm_process_keeps_glibcs_heap_trimming(monkeypatch, tmp_path: Path) -> None:
    """A Dask nanny's MALLOC_TRIM_THRESHOLD_ is not passed on to the warm process."""
    from plumecosim.studies.warm import _warm_environment

    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "65536")
    environment = _warm_environment(tmp_path)
    assert "MALLOC_TRIM_THRESHOLD_" not in environment and environment["TMPDIR"] == str(tmp_path)
