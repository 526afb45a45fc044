"""Studies: study files, sampling, Dask execution (local and external cluster), resume, failures, summary."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from study_runners import k2_lower_bound, k2_upper_bound, spectral_radius

from plumecosim.cli import main as cli_main
from plumecosim.studies.command import main
from plumecosim.studies.execution import read_manifest, run_study
from plumecosim.studies.study_file import StudyFileError, load_study
from plumecosim.studies.summary import summary_dataset, write_summary

STUDIES = Path(__file__).parent / "studies"
GRID = STUDIES / "grid.toml"
PYTHON = sys.executable


def _args(study: Path, out: Path, **options) -> argparse.Namespace:
    defaults = {"scheduler": None, "scheduler_file": None, "dashboard": False, "workers": 2}
    defaults |= {"retry_failed": False, "max_runs": None}
    return argparse.Namespace(study=study, out=out, **(defaults | options))


@pytest.fixture(scope="module")
def grid_run(tmp_path_factory) -> tuple[Path, xr.Dataset]:
    """The 5 x 5 grid study, uninterrupted, on a real LocalCluster of 2 worker processes."""
    out = tmp_path_factory.mktemp("grid")
    assert main(_args(GRID, out)) == 0
    return out, xr.load_dataset(out / "summary.nc")


# --------------------------------------------------------------------------- study files


BASE = "[study]\nname = 's'\nscenario = 'oscillator_scenario.toml'\n"
HEAD = BASE + "metrics = ['rho']\n"
VARY = "[parameters]\nk = [1]\n"
BAD_FILES = [
    (
        "[study]\nscenario = 'oscillator_scenario.toml'\nmetrics = ['rho']\n",
        ":1: study.name: missing; expected a string",
    ),
    (
        "[study]\nname = 's'\nscenario = 'nowhere.toml'\nmetrics = ['rho']\n",
        ":3: study.scenario: no such file",
    ),
    (
        BASE + "metrics = []\n" + VARY,
        ":4: study.metrics: [] is not allowed; expected a list of strings (not empty)",
    ),
    (HEAD + "colour = 1\n", ":5: study.colour: unknown key; expected one of name, scenario"),
    (HEAD + "[parameters]\nosc.k1 = 2\n", ":6: parameters.osc.k1: expected a non-empty list"),
    (HEAD + "[parameters]\nseeds = 0\n", ":6: parameters.seeds: 0 is not allowed; expected an integer >= 1"),
    (
        HEAD + "[sample]\nn = 4\nbounds = {k1 = [5, 1]}\n",
        ":7: sample.bounds.k1: [5, 1]; expected [low, high]",
    ),
    (
        HEAD + "[sample]\nmethod = 'sobol'\nn = 4\nbounds = {k1 = [1, 5]}\n",
        "sample.method: 'sobol' is not allowed; expected one of 'lhs', 'random'",
    ),
    (HEAD + "runner = 'nomodule'\n" + VARY, ":5: study.runner: expected 'module:function'"),
    (
        HEAD + "time_limit = 'long'\n" + VARY,
        ":5: study.time_limit: 'long' is not allowed; expected a finite number",
    ),
    (HEAD + "overrides = ['osc.k1=1']\n[parameters]\nosc.k1 = [1, 2]\n", "osc.k1: also set"),
    (BASE + "metrics = ['status']\n" + VARY, ":4: study.metrics: 'status' clashes"),
    (HEAD + VARY + "[plot]\nx = 'k9'\n", ":8: plot.x: 'k9'; expected one of the varied"),
    ("[study\n", "not valid TOML"),
]


@pytest.mark.parametrize(("text", "message"), BAD_FILES)
def test_bad_study_file_names_file_and_key(tmp_path: Path, text: str, message: str) -> None:
    shutil.copy(STUDIES / "oscillator_scenario.toml", tmp_path)
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(StudyFileError) as error:
        load_study(path)
    assert str(path) in str(error.value)
    assert message in str(error.value)
    assert "\n" not in str(error.value)


def test_bad_study_file_is_exit_code_2(tmp_path: Path, capsys) -> None:
    assert cli_main(["sweep", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "out")]) == 2
    assert "no such file, nor a bundled study of that name" in capsys.readouterr().err


def test_a_misspelled_parameter_fails_before_any_run_is_dispatched(tmp_path: Path, fmus, capsys) -> None:
    """Before: every run failed on the workers, the console said "0 done, 2 failed" and the reason was
    only in the manifest."""
    scenario = Path(__file__).resolve().parent.parent / "scenarios" / "paper_case1.toml"
    study = tmp_path / "typo.toml"
    study.write_text(
        f'[study]\nname = "t"\nscenario = "{scenario}"\nmetrics = ["mean_abs_distance_m"]\n'
        '[parameters]\n"controller.kk1" = [1.0, 2.0]\n'
    )
    assert cli_main(["sweep", str(study), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"plumecosim: error: {study}: its first run: ") and "did you mean 'k1'?" in err
    assert err.count("\n") == 1 and not (tmp_path / "out").exists()


def test_grid_expansion_keys_and_seeds() -> None:
    study = load_study(GRID)
    assert study.layout == "grid" and len(study.runs) == 25
    # C order: last parameter fastest
    assert [run.parameters["osc.k2"] for run in study.runs[:5]] == [1.0, 2.0, 3.0, 4.0, 5.5]
    assert len({run.key for run in study.runs}) == 25
    again = load_study(GRID)
    assert [(r.key, r.seed) for r in again.runs] == [(r.key, r.seed) for r in study.runs]
    assert study.runs[0].texts[-1] == f"osc.seed={study.runs[0].seed}"


def test_latin_hypercube_is_stratified_and_replicated() -> None:
    study = load_study(STUDIES / "monte_carlo.toml")
    assert study.layout == "sample" and study.replicates == 3 and len(study.runs) == 12
    points = np.array([[run.parameters["osc.k1"], run.parameters["osc.k2"]] for run in study.runs[::3]])
    for column, (low, high) in zip(points.T, ([1.0, 9.0], [0.5, 6.0]), strict=True):
        strata = np.floor((column - low) / (high - low) * 4).astype(int)
        assert sorted(strata) == [0, 1, 2, 3]  # exactly one sample per stratum: the LHS property
    replicates = study.runs[:3]
    assert {run.replicate for run in replicates} == {0, 1, 2}
    assert len({run.seed for run in replicates}) == 3
    assert all(run.parameters == replicates[0].parameters for run in replicates)


# --------------------------------------------------------------------------- execution and summary


def test_grid_on_local_cluster(grid_run) -> None:
    out, dataset = grid_run
    study = load_study(GRID)
    assert dataset["decay"].dims == ("osc.k1", "osc.k2") and dataset["decay"].shape == (5, 5)
    assert (dataset["status"].values == "done").all()
    k1, k2 = np.meshgrid(dataset["osc.k1"].values, dataset["osc.k2"].values, indexing="ij")
    exact_rho = np.vectorize(spectral_radius)(k1, k2)
    # rho is computed by the runner with numpy's eigvals: equal up to round-off
    np.testing.assert_allclose(dataset["rho"].values, exact_rho, rtol=1e-12)
    # the simulated growth rate over n = 200 steps approaches log(rho); the transient (initial
    # condition in both eigenvectors) costs about log(cond(V))/n ~ 0.01, and at (k1, k2) = (9, 6)
    # the eigenvalue -0.5 is repeated (Jordan block), which adds log(n)/n = 0.026
    np.testing.assert_allclose(dataset["decay"].values, np.log(exact_rho), atol=0.05)
    # physical invariant: divergence exactly outside Jury's region k1 h < k2 < 2/h + k1 h/2
    stable = (k2 > k2_lower_bound(k1)) & (k2 < k2_upper_bound(k1))
    np.testing.assert_array_equal(dataset["diverged"].values, (~stable).astype(float))
    np.testing.assert_array_equal(dataset["verdict"].values == "stable", stable)
    assert 0 < stable.sum() < 25
    assert (out / "plots" / "decay.png").stat().st_size > 10_000
    assert sorted(p.name for p in (out / "plots").iterdir()) == ["decay.png", "diverged.png", "rho.png"]
    lines = (out / "summary.csv").read_text().splitlines()
    assert len(lines) == 26 and lines[0].startswith("key,osc.k1,osc.k2,replicate,seed,status")
    manifest = read_manifest(out)
    assert len(manifest["runs"]) == 25
    assert {entry["status"] for entry in manifest["runs"].values()} == {"done"}
    assert all((out / "runs" / run.key / "metrics.json").is_file() for run in study.runs)
    assert not [p for p in (out / "runs").iterdir() if p.name.startswith(".")]


def test_manifest_command_reproduces_one_run(grid_run, tmp_path: Path) -> None:
    out, dataset = grid_run
    study = load_study(GRID)
    run = study.runs[7]
    command = read_manifest(out)["runs"][run.key]["command"].split()
    assert command[:4] == ["python", "-m", "plumecosim.studies.execution", "_run"]
    command[0], command[6] = PYTHON, str(tmp_path)
    subprocess.run(command, check=True, timeout=60)
    alone = json.loads((tmp_path / "metrics.json").read_text())
    assert alone == json.loads((out / "runs" / run.key / "metrics.json").read_text())
    assert alone["rng_seed"] == run.seed


def _processes_mentioning(text: str) -> list[int]:
    found = []
    for proc in Path("/proc").iterdir():
        try:
            if proc.name.isdigit() and text in (proc / "cmdline").read_bytes().decode(errors="replace"):
                found.append(int(proc.name))
        except OSError:
            continue
    return found


@pytest.mark.medium
def test_killed_study_resumes_only_missing_runs(grid_run, tmp_path: Path) -> None:
    _, uninterrupted = grid_run
    out = tmp_path / "out"
    process = subprocess.Popen(
        [PYTHON, "-m", "plumecosim", "sweep", str(GRID), "--out", str(out), "--workers", "2"],
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and process.poll() is None:
            runs = read_manifest(out)["runs"] if (out / "manifest.json").is_file() else {}
            if sum(entry["status"] == "done" for entry in runs.values()) >= 6:
                break
            time.sleep(0.05)
    finally:
        os.killpg(process.pid, signal.SIGKILL)  # the study and its cluster: one process group
        process.wait()
    # the runs in flight die with their worker (they run in process groups of their own)
    deadline = time.monotonic() + 20
    while _processes_mentioning(str(out)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _processes_mentioning(str(out)) == []
    before = read_manifest(out)["runs"]
    finished = {key: entry["started"] for key, entry in before.items() if entry["status"] == "done"}
    assert 6 <= len(finished) < 25
    study = load_study(GRID)
    outcome = run_study(study, out, workers=2, progress=False)
    assert outcome.done == 25 and outcome.pending == 0
    # the runs done before the kill were not executed again (at most the ones whose result was
    # written but not yet in the manifest are recovered from their folders, not re-run)
    assert not set(outcome.executed) & set(finished)
    assert len(outcome.executed) <= 25 - len(finished)
    after = read_manifest(out)["runs"]
    assert all(after[key]["started"] == started for key, started in finished.items())
    assert [entry["attempts"] for entry in after.values()] == [1] * 25  # every run executed once
    resumed = summary_dataset(study, out)
    for name in study.metrics + ["status", "key", "seed"]:
        np.testing.assert_array_equal(resumed[name].values, uninterrupted[name].values)
    assert not [p for p in (out / "runs").iterdir() if p.name.startswith(".")]


def test_runs_are_recovered_from_their_folders(grid_run, tmp_path: Path) -> None:
    out, uninterrupted = grid_run
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    (copy / "manifest.json").unlink()  # as if every run ended after its rename, before the manifest
    study = load_study(GRID)
    outcome = run_study(study, copy, max_runs=0, progress=False)
    assert outcome.executed == [] and outcome.done == 25
    for name in study.metrics:
        np.testing.assert_array_equal(summary_dataset(study, copy)[name].values, uninterrupted[name].values)
    # the same runs (same keys) asking for a metric the runner does not return: failed, named
    shutil.copy(STUDIES / "oscillator_scenario.toml", tmp_path)
    text = GRID.read_text().replace('"verdict"]', '"verdict", "absent"]')
    text = text.replace("../study_runners.py", str(STUDIES.parent / "study_runners.py"))
    (tmp_path / "grid.toml").write_text(text)
    (copy / "manifest.json").unlink()
    strict = load_study(tmp_path / "grid.toml")
    assert [run.key for run in strict.runs] == [run.key for run in study.runs]
    outcome = run_study(strict, copy, max_runs=0, progress=False)
    assert outcome.failed == 25
    assert {e["error"] for e in read_manifest(copy)["runs"].values()} == {"runner returned no metric absent"}


@pytest.mark.medium
def test_failures_and_timeouts_are_recorded_and_retried_on_request(tmp_path: Path, capsys) -> None:
    study = load_study(STUDIES / "failures.toml")
    first = run_study(study, tmp_path, workers=1, max_runs=1, progress=False)
    assert first.executed == [study.runs[0].key] and (first.done, first.pending) == (1, 3)
    assert main(_args(STUDIES / "failures.toml", tmp_path)) == 1  # runs the other two, then stops
    said = [line for line in capsys.readouterr().err.splitlines() if "failed or timed out" in line]
    assert len(said) == 1 and said[0].startswith("plumecosim: 3 run(s) failed or timed out; the first (")
    assert any(reason in said[0] for reason in ("chosen failure at k1 = 3", "time limit of 3 s", "k1 = 7"))
    runs = read_manifest(tmp_path)["runs"]
    by_k1 = {entry["parameters"]["osc.k1"]: entry for entry in runs.values()}
    assert by_k1[1.0]["status"] == "done" and by_k1[1.0]["error"] == ""
    assert by_k1[3.0]["status"] == "failed"
    assert by_k1[3.0]["error"] == "RuntimeError: chosen failure at k1 = 3"
    assert by_k1[5.0]["status"] == "timeout" and "time limit of 3 s" in by_k1[5.0]["error"]
    assert by_k1[5.0]["elapsed"] >= 3.0
    assert by_k1[7.0]["status"] == "failed" and by_k1[7.0]["error"] == "chosen reported failure at k1 = 7"
    assert _processes_mentioning(str(tmp_path)) == []  # the hung run was killed, not left behind
    dataset = summary_dataset(study, tmp_path)
    assert list(dataset["status"].values.ravel()) == ["done", "failed", "timeout", "failed"]
    assert np.isnan(dataset["rho"].values.ravel()[1:]).all()
    assert "chosen failure" in (tmp_path / "summary.csv").read_text()
    # resume without --retry-failed: nothing to execute
    again = run_study(study, tmp_path, workers=2, progress=False)
    assert again.executed == [] and (again.done, again.failed, again.timeout) == (1, 2, 1)
    # with --retry-failed: exactly the failed and the timed-out runs again
    retried = run_study(study, tmp_path, workers=2, retry_failed=True, progress=False)
    failed_keys = {key for key, entry in runs.items() if entry["status"] != "done"}
    assert set(retried.executed) == failed_keys
    runs = read_manifest(tmp_path)["runs"]
    assert [runs[key]["attempts"] for key in sorted(failed_keys)] == [2, 2, 2]
    assert all(runs[key]["attempts"] == 1 for key in runs if key not in failed_keys)


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.mark.medium
def test_monte_carlo_on_external_scheduler_and_worker(tmp_path: Path) -> None:
    dask = str(Path(PYTHON).parent / "dask")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    log = open(tmp_path / "dask.log", "wb")
    scheduler = subprocess.Popen(
        [dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"], stderr=log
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
    )
    try:
        from distributed import Client

        with Client(address, timeout=60) as client:
            client.wait_for_workers(1, timeout=60)
        study_file = STUDIES / "monte_carlo.toml"
        assert main(_args(study_file, tmp_path / "out", scheduler=address, workers=None)) == 0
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
    study = load_study(study_file)
    dataset = xr.load_dataset(tmp_path / "out" / "summary.nc")
    assert dataset["decay"].dims == ("run",) and dataset.sizes["run"] == 12
    assert list(dataset["replicate"].values) == [0, 1, 2] * 4
    np.testing.assert_array_equal(dataset["seed"].values, [run.seed for run in study.runs])
    np.testing.assert_array_equal(dataset["rng_seed"].values, dataset["seed"].values)  # the run got its seed
    rho = np.array(
        [spectral_radius(run.parameters["osc.k1"], run.parameters["osc.k2"]) for run in study.runs]
    )
    np.testing.assert_allclose(dataset["rho"].values, rho, rtol=1e-12)
    # replicates differ only in the initial condition: same rho, growth rate within the transient
    decay = dataset["decay"].values.reshape(4, 3)
    assert np.ptp(decay, axis=1).max() < 0.03
    assert (tmp_path / "out" / "plots" / "decay.png").is_file()
    hosts = {entry["host"] for entry in read_manifest(tmp_path / "out")["runs"].values()}
    assert hosts == {os.uname().nodename}


def test_summary_plots_with_bound_points(grid_run, tmp_path: Path) -> None:
    out, _ = grid_run
    study = load_study(GRID)
    shutil.copytree(out, tmp_path / "copy")
    points = [[k1, k2_lower_bound(k1)] for k1 in (0.0, 10.0)]
    written = write_summary(study, tmp_path / "copy", bound=points)
    assert [p.name for p in written[:2]] == ["summary.nc", "summary.csv"]
    assert all(p.stat().st_size > 0 for p in written)


@pytest.mark.medium
def test_tiny_study_through_run_scenario(tmp_path: Path) -> None:
    scenarios = sorted((Path(__file__).parents[1] / "scenarios").glob("*.toml"))
    if not scenarios:
        pytest.skip("no scenario file in scenarios/")
    study_file = tmp_path / "tiny.toml"
    study_file.write_text(
        f"[study]\nname = 'tiny'\nscenario = '{scenarios[0]}'\nseed = 1\ntime_limit = 300\n"
        "metrics = ['simulated_time_s', 'rms_mean_reading_error_ppb']\noverrides = ['experiment.stop=2']\n"
        "[parameters]\nseeds = 2\n"
    )
    study = load_study(study_file)
    outcome = run_study(study, tmp_path / "out", workers=2, progress=False)
    runs = read_manifest(tmp_path / "out")["runs"]
    assert outcome.done == 2, [entry["error"] for entry in runs.values()]
    assert all(entry["command"].startswith("plumecosim run ") for entry in runs.values())
    # the manifest's command reproduces a run alone: same metrics but the wall-clock ones
    key, entry = next(iter(runs.items()))
    command = entry["command"].split()
    command[0] = str(Path(PYTHON).parent / "plumecosim")
    subprocess.run([*command, "--quiet"], check=True, timeout=300, stdout=subprocess.DEVNULL)
    alone = json.loads((tmp_path / "out" / "reproduce" / key / "metrics.json").read_text())
    in_study = json.loads((tmp_path / "out" / "runs" / key / "metrics.json").read_text())
    same = sorted(name for name in in_study if "wall" not in name and "real_time" not in name)
    np.testing.assert_equal([alone[name] for name in same], [in_study[name] for name in same])
    dataset = summary_dataset(study, tmp_path / "out")
    # experiment.stop = 2 s reached by a fixed-step master: within one macro step (assumed <= 0.1 s)
    np.testing.assert_allclose(dataset["simulated_time_s"].values, 2.0, atol=0.1)


def test_plot_command_redraws_a_study_folder(grid_run, tmp_path: Path) -> None:
    out, _ = grid_run
    shutil.copytree(out, tmp_path / "copy")
    shutil.rmtree(tmp_path / "copy" / "plots")
    assert cli_main(["plot", str(tmp_path / "copy")]) == 0
    assert sorted(p.name for p in (tmp_path / "copy" / "plots").iterdir()) == [
        "decay.png",
        "diverged.png",
        "rho.png",
    ]
