"""Reliability of runs (issue 16): a run owns its output folder, and no FMU can crash plumecosim.

The runs use the two coupled lags of ``tests/systems/coupled_lags.toml`` (fast) through the command
line in child processes, so that a crash of the old code shows as a signal instead of killing pytest.
"""

from __future__ import annotations

import json
import os
import random
import re
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import netCDF4
import pytest

from plumecosim.paths import FMUS_DIR
from plumecosim.runtime.outdir import STATE_FILE, OutDirError, claim, folder_state

LAGS = Path(__file__).parent / "systems" / "coupled_lags.toml"
LAG_FMU = FMUS_DIR / "Lag.fmu"


def _processes_mentioning(text: str) -> list[str]:
    """Command lines of live processes that contain ``text``."""
    found = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            line = cmdline.read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if text in line:
            found.append(line)
    return found


def _plumecosim(*args: str, **kwargs) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "plumecosim", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kwargs,
    )


def _run(*args: str) -> tuple[int, str]:
    process = _plumecosim(*args)
    out, err = process.communicate(timeout=300)
    return process.returncode, out + err


# -- the output folder ------------------------------------------------------------------------------


def test_claim_refuses_a_folder_a_live_run_holds_naming_its_pid(tmp_path):
    with claim(tmp_path / "out"):
        assert folder_state(tmp_path / "out") == "running"
        with pytest.raises(OutDirError, match=f"in use by another plumecosim run \\(PID {os.getpid()}\\)"):
            with claim(tmp_path / "out"):
                pass
    assert folder_state(tmp_path / "out") == "complete"


def test_claim_removes_the_previous_runs_files_and_keeps_the_users(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    with claim(out):
        (out / "results.csv").write_text("run 1")
        (out / "figure.png").write_text("run 1")
    with claim(out):
        assert sorted(p.name for p in out.iterdir() if p.name != STATE_FILE) == ["notes.txt"]


@pytest.mark.parametrize("name", ["results.csv", "metrics.json", "trajectory.png", "plume_field.nc"])
def test_a_run_refuses_to_overwrite_a_users_file_naming_it(tmp_path, name):
    """Failed on the old code: a user's own results.csv in --out was overwritten without a word."""
    out = tmp_path / "out"
    out.mkdir()
    (out / name).write_text("mine")
    code, text = _run("run", str(LAGS), "--quiet", "--out", str(out))
    assert code == 2 and "Traceback" not in text
    assert text.strip().splitlines() == [text.strip()]
    assert text.startswith(f"plumecosim: error: {out / name}: a file this run would overwrite")
    assert (out / name).read_text() == "mine"


def test_a_second_run_replaces_the_first_runs_files_it_wrote_itself(tmp_path):
    out = tmp_path / "out"
    assert _run("run", str(LAGS), "--quiet", "--out", str(out))[0] == 0
    first = (out / "results.csv").stat().st_mtime_ns
    assert _run("run", str(LAGS), "--quiet", "--out", str(out))[0] == 0
    assert (out / "results.csv").stat().st_mtime_ns != first


def test_an_exception_inside_the_claim_leaves_the_folder_marked_incomplete(tmp_path):
    with pytest.raises(KeyError), claim(tmp_path):
        raise KeyError("boom")
    assert folder_state(tmp_path) == "incomplete"


@pytest.mark.parametrize("case", ["file", "under a file", "cannot create"])
def test_an_unusable_out_is_one_line(tmp_path, case):
    """Failed on the old code: each ended in a traceback (FileExistsError, NotADirectoryError, ...)."""
    (tmp_path / "f").write_text("x")
    out = {
        "file": tmp_path / "f",
        "under a file": tmp_path / "f" / "out",
        "cannot create": "/proc/plumecosim",
    }
    code, text = _run("run", str(LAGS), "--quiet", "--out", str(out[case]))
    assert code == 2 and "Traceback" not in text
    assert text.strip().splitlines() == [text.strip()] and "output folder" in text


def test_two_concurrent_runs_into_one_folder_one_is_refused_or_both_are_correct(tmp_path):
    """Failed on the old code: both exited 0 and results.nc mixed both runs (non-monotonic time)."""
    out = tmp_path / "out"
    runs = [
        _plumecosim(
            "run",
            str(LAGS),
            "--quiet",
            "--out",
            str(out),
            "--set",
            f"a.x0={x0}",
            "--set",
            "experiment.stop=200",
        )
        for x0 in (1.0, 2.0)
    ]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in runs]
    codes = sorted(code for code, _ in results)
    if codes == [0, 2]:
        refused = next(err for code, err in results if code == 2)
        assert "in use by another plumecosim run (PID" in refused
    else:
        assert codes == [0, 0]  # did not overlap: the second run replaced the first
    with netCDF4.Dataset(out / "results.nc") as nc:
        time_ = nc["time"][:]
        assert nc.status == "ok" and len(time_) == 20001 and (time_[1:] > time_[:-1]).all()
    assert folder_state(out) == "complete"


def _wait_for_claim(out: Path, started: float, process, timeout: float = 60.0) -> None:
    """Until the run started at ``started`` has claimed ``out`` (or has ended)."""
    deadline = time.time() + timeout
    while time.time() < deadline and process.poll() is None:
        try:
            if float(json.loads((out / STATE_FILE).read_text())["started"]) >= started - 0.05:
                return
        except (OSError, ValueError, KeyError):
            pass
        time.sleep(0.01)


@pytest.mark.slow
def test_kill_9_at_random_moments_leaves_the_folder_complete_or_marked_incomplete(tmp_path):
    """20 runs into one folder, each killed (SIGKILL) at a random moment: the folder is always
    either complete (state complete, results.nc status ok with every step) or marked incomplete,
    and never holds a file older than the run that owns it."""
    out = tmp_path / "out"
    rng = random.Random(16)
    seen = set()
    for _ in range(20):
        started = time.time()
        process = _plumecosim("run", str(LAGS), "--quiet", "--out", str(out), "--set", "experiment.stop=60")
        _wait_for_claim(out, started, process)  # start-up time varies with the machine's load
        time.sleep(rng.uniform(0.0, 2.0))
        process.send_signal(signal.SIGKILL)
        process.communicate()
        state = folder_state(out)
        seen.add(state)
        assert state in ("none", "complete", "incomplete")
        if state == "complete":
            with netCDF4.Dataset(out / "results.nc") as nc:
                assert nc.status == "ok" and len(nc["time"]) == 6001
        if state != "none" and process.returncode == -signal.SIGKILL:
            owner_started = float(json.loads((out / STATE_FILE).read_text())["started"])
            if owner_started >= started - 0.05:  # this run had claimed the folder
                old = [p.name for p in out.iterdir() if p.stat().st_mtime < owner_started - 0.05]
                assert old in ([], [STATE_FILE])
    assert "incomplete" in seen  # the random moments did catch runs in progress


# -- FMUs that would crash the process ----------------------------------------------------------


def _damaged_copy(tmp_path: Path, kind: str) -> Path:
    """A copy of Lag.fmu with its library truncated, moved to win64, or replaced by junk."""
    fmu = tmp_path / f"{kind}.fmu"
    with zipfile.ZipFile(LAG_FMU) as src, zipfile.ZipFile(fmu, "w") as dst:
        for info in src.infolist():
            name, data = info.filename, src.read(info)
            if name.endswith(".so"):
                if kind == "truncated":
                    data = data[: len(data) // 2]
                elif kind == "win64":
                    name = name.replace("linux64", "win64").replace(".so", ".dll")
                else:
                    data = b"\x7fELF" + bytes(200)
            dst.writestr(name, data)
    system = tmp_path / f"{kind}.toml"
    system.write_text(LAGS.read_text().replace("../../fmus/Lag.fmu", fmu.name))
    return system


@pytest.mark.parametrize(
    "kind, message",
    [
        ("truncated", "ends at byte .* but the file has .* bytes \\(truncated or damaged\\)"),
        ("win64", "no binaries/linux64/Lag.so: it has binaries for win64 only"),
        ("junk", "ELF class 0"),
    ],
)
def test_a_damaged_fmu_library_is_one_line_for_run_and_validate(tmp_path, kind, message):
    """Failed on the old code: a truncated library killed the process with SIGBUS (no message) and
    validate said "no problems found"; win64-only and junk libraries ended in a traceback."""

    system = _damaged_copy(tmp_path, kind)
    code, text = _run("run", str(system), "--quiet", "--out", str(tmp_path / "out"))
    assert code == 2 and "Traceback" not in text and re.search(message, text), text
    assert len(text.strip().splitlines()) == 1
    code, text = _run("validate", str(system))
    assert code == 2 and "Traceback" not in text and re.search(message, text), text


# -- Ctrl-C ---------------------------------------------------------------------------------------------


def _interrupt_scenario(out: Path, extra: list[str], ready) -> tuple[subprocess.Popen, str, float]:
    """Run Case 1 into ``out``, send SIGINT once ``ready()`` holds; the process, its stderr and the
    seconds from the signal to its exit."""
    process = _plumecosim("run", "--quiet", "--out", str(out), *extra)
    end = time.monotonic() + 240
    while not ready() and process.poll() is None and time.monotonic() < end:
        time.sleep(0.05)
    assert process.poll() is None, process.communicate()
    sent = time.monotonic()
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=60)  # the old code ignored it for over a minute
    return process, err, time.monotonic() - sent


def test_ctrl_c_in_a_fine_grid_spin_up_stops_the_run_with_a_record(tmp_path):
    """Failed on the old code: the plume's spin-up at dx = 0.05 m (about 20 min here) ran inside one C
    call, showed no progress and Ctrl-C was ignored for over a minute; then it was abandoned in a
    thread (2.8 s to exit, the instance never freed). Now it runs in slices of about 0.1 s, with
    progress lines, and stops between two slices."""
    out, log = tmp_path / "out", tmp_path / "stderr.txt"
    with open(log, "w") as stderr:
        process = subprocess.Popen(
            [sys.executable, "-m", "plumecosim", "run", "--out", str(out), "--set", "plume.dx=0.05"],
            stdout=subprocess.DEVNULL,
            stderr=stderr,
            text=True,
        )
        end = time.monotonic() + 240
        while "plume: initializing [" not in log.read_text() and time.monotonic() < end:
            assert process.poll() is None, log.read_text()
            time.sleep(0.05)
        sent = time.monotonic()
        process.send_signal(signal.SIGINT)
        process.wait(timeout=60)
        seconds = time.monotonic() - sent
    err = log.read_text()
    print(f"Ctrl-C to exit: {seconds:.2f} s")
    assert seconds < 20  # a functional bound: the spin-up has about 20 min to go (the exit takes < 1 s)
    assert process.returncode == 1 and "Traceback" not in err
    assert re.search(r"plume: initializing \[#*\s*\] +\d+\.\d %", err), err
    assert "interrupted (Ctrl-C) while the components initialized" in err and str(out) in err
    assert json.loads((out / "metrics.json").read_text())["status"] == "interrupted"
    assert folder_state(out) == "complete"


_SPIN_UP = {
    "dx": 0.5,
    "min_feature_size": 1.0,
    "spinup_time": 30.0,
    "source_x": -2.0,
}  # the plume reaches the query point (0, 0)


def _plume_in_slices(on_slice, spin_up: dict = _SPIN_UP) -> tuple[list[float], object]:
    """Initialize the Plume FMU through FMUComponent with slices of 1000 to 2000 cell updates; the
    values of c[1] and total_mass after initialization and the component (not freed)."""
    import numpy as np

    from plumecosim.runtime.components import FMUComponent

    plume = FMUComponent("plume", FMUS_DIR / "Plume.fmu")
    plume.SLICE_SECONDS = 1e-9  # never grow the first budget
    plume._slice_budget = 2000.0
    plume.initialization_progress = on_slice
    plume.setup(0.0, 1.0, spin_up)
    plume.enter_initialization()
    plume.configure_exchange(["c[1]", "total_mass"], [])
    values = np.zeros(2)
    plume.get_values(values)
    plume.exit_initialization()
    return values.tolist(), plume


@pytest.mark.parametrize(("scheme", "slices"), [(0, 50), (1, 20)], ids=["explicit", "adi"])
def test_the_plume_spin_up_in_slices_is_bit_identical_to_fmpys_one_call(scheme: int, slices: int):
    """The spin-up run in many slices from plumecosim gives the same bits as fmpy's simulate_fmu,
    which knows nothing of the slices (the whole spin-up in its first get). The adi scheme's slices
    are its steps (8 intervals of 3.75 s, some redone in 2, 4, ... steps to stay positive)."""
    from fmpy import simulate_fmu

    fractions: list[float] = []
    spin_up = {**_SPIN_UP, "scheme": scheme}
    values, plume = _plume_in_slices(lambda name, fraction: fractions.append(fraction), spin_up)
    plume.free()
    reference = simulate_fmu(
        str(FMUS_DIR / "Plume.fmu"),
        stop_time=1.0,
        step_size=1.0,
        output_interval=1.0,
        start_values=spin_up,
        output=["c[1]", "total_mass"],
    )
    assert len(fractions) > slices and fractions == sorted(fractions)
    assert 0 <= fractions[0] < fractions[-1] < 1
    assert values[0] > 1.0  # the plume has reached the query point
    assert values == [reference["c[1]"][0], reference["total_mass"][0]]  # exact: same operations, same order


def test_ctrl_c_between_spin_up_slices_leaves_the_instance_freeable():
    """Failed on the old code, which abandoned the call in a thread and never freed the instance: an
    interrupt between two slices leaves no call running, and free() releases the instance and its files."""
    calls: list[float] = []

    def interrupt(name: str, fraction: float) -> None:
        calls.append(fraction)
        if len(calls) == 3:
            raise KeyboardInterrupt

    from plumecosim.runtime.components import FMUComponent

    plume = FMUComponent("plume", FMUS_DIR / "Plume.fmu")
    plume.SLICE_SECONDS, plume._slice_budget = 1e-9, 2000.0
    plume.initialization_progress = interrupt
    plume.setup(0.0, 1.0, _SPIN_UP)
    plume.enter_initialization()
    plume.configure_exchange(["c[1]"], [])
    import numpy as np

    with pytest.raises(KeyboardInterrupt):
        plume.get_values(np.zeros(1))
    folder = Path(plume._unzip_dir)
    plume.free()
    assert len(calls) == 3 and not folder.exists() and plume._slave is None
    values, again = _plume_in_slices(None)  # the process goes on: a new instance initializes fully
    again.free()
    assert values[0] > 1.0


def test_ctrl_c_in_the_loop_leaves_results_metrics_figures_and_the_field(tmp_path):
    """Failed on the old code: results.nc kept status "running", no metrics.json nor figures were
    written and the plume field stayed a raw plume_field.bin."""
    out = tmp_path / "out"

    def stepping() -> bool:
        csv = out / "results.csv"
        return csv.exists() and csv.stat().st_size > 20_000

    # blocks of 20 records: the CSV grows from the loop's start; 600 s so that the signal comes in
    # the loop (Case 1's 60 s take well under a second, and the CSV's writer lags the loop)
    extra = ["--set", "record.flush_every=20", "--set", "experiment.stop=600"]
    process, err, _ = _interrupt_scenario(out, extra, stepping)
    assert process.returncode == 1 and "Traceback" not in err and "interrupted (Ctrl-C) at t = " in err
    with netCDF4.Dataset(out / "results.nc") as nc:
        assert nc.status == "interrupted" and 2 < len(nc["time"]) < 12001
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "interrupted" and metrics["simulated_time_s"] > 0
    assert (out / "sensors.png").exists() and (out / "plume_field.nc").exists()
    assert not (out / "plume_field.bin").exists()


def test_ctrl_c_after_the_loop_says_what_was_written(tmp_path, monkeypatch, capsys):
    """Failed on the old code: Ctrl-C while the metrics were taken printed only "plumecosim: error:
    interrupted" (CI sent the loop's signal that late once); then (issue 31, item 1) it left no
    metrics.json: now the files are finished quickly, the metrics saying what is there."""
    import plumecosim.mission.scenario as scenario
    from plumecosim.cli import main

    compute_metrics = scenario.compute_metrics

    def interrupt(signals, field, *args):  # Ctrl-C in the metrics of the field; the quick ones go on
        if field is not None:
            raise KeyboardInterrupt
        return compute_metrics(signals, field, *args)

    monkeypatch.setattr(scenario, "compute_metrics", interrupt)
    out = tmp_path / "out"
    assert main(["run", "--quiet", "--out", str(out), "--set", "experiment.stop=2"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith(
        "plumecosim: error: interrupted (Ctrl-C) while the field, figures and metrics were written, after "
        f"the run (ok at t = 2 s): the results are in {out}, metrics.json says what is there (the metrics "
        "of the recorded signals)"
    )
    with netCDF4.Dataset(out / "results.nc") as nc:
        assert nc.status == "ok" and len(nc["time"]) == 41
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "interrupted" and "the run itself: ok at t = 2 s" in metrics["error"]
    assert metrics["simulated_time_s"] == 2.0 and "mean_distance_to_curve_m" in metrics
    assert folder_state(out) == "complete"


def test_a_library_the_loader_refuses_is_one_line_for_run_and_validate(tmp_path):
    """Failed on the old code: fmpy's "Failed to load shared library" escaped as a traceback, and
    validate said "no problems found"."""
    (tmp_path / "empty.c").write_text("int plumecosim_nothing(void) { return 0; }\n")
    missing = tmp_path / "libplumecosim_missing.so"
    subprocess.run(["cc", "-shared", "-fPIC", "-o", str(missing), str(tmp_path / "empty.c")], check=True)
    library = tmp_path / "Lag.so"  # a whole ELF library that needs a library nobody has
    link = ["cc", "-shared", "-fPIC", "-o", str(library), str(tmp_path / "empty.c")]
    subprocess.run([*link, "-Wl,--no-as-needed", f"-L{tmp_path}", "-lplumecosim_missing"], check=True)
    missing.unlink()
    fmu = tmp_path / "unloadable.fmu"
    with zipfile.ZipFile(LAG_FMU) as src, zipfile.ZipFile(fmu, "w") as dst:
        for info in src.infolist():
            data = library.read_bytes() if info.filename.endswith(".so") else src.read(info)
            dst.writestr(info.filename, data)
    system = tmp_path / "unloadable.toml"
    system.write_text(LAGS.read_text().replace("../../fmus/Lag.fmu", fmu.name))
    for argv in (["run", str(system), "--quiet", "--out", str(tmp_path / "out")], ["validate", str(system)]):
        code, text = _run(*argv)
        assert code == 2 and "Traceback" not in text and "libplumecosim_missing.so" in text, text


@pytest.mark.medium
def test_ctrl_c_in_a_sweep_on_a_local_cluster_prints_no_worker_traceback(tmp_path):
    """Failed on the old code: Ctrl-C (SIGINT to the whole process group, as a terminal sends it)
    printed a KeyboardInterrupt traceback from every Dask worker process."""
    tests = Path(__file__).parent
    study = tmp_path / "slow.toml"
    text = (tests / "studies" / "grid.toml").read_text().replace("osc.sleep=0.05", "osc.sleep=2.0")
    text = text.replace("../study_runners.py", str(tests / "study_runners.py"))
    study.write_text(
        text.replace('"oscillator_scenario.toml"', f'"{tests / "studies" / "oscillator_scenario.toml"}"')
    )
    out, log = tmp_path / "out", tmp_path / "stderr.txt"
    with open(log, "w") as stderr:
        command = [
            sys.executable,
            "-m",
            "plumecosim",
            "sweep",
            str(study),
            "--out",
            str(out),
            "--workers",
            "2",
        ]
        process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=stderr, start_new_session=True)
        end = time.monotonic() + 120
        while ": 2 done" not in log.read_text() and time.monotonic() < end:
            assert process.poll() is None, log.read_text()
            time.sleep(0.1)
        os.killpg(process.pid, signal.SIGINT)
        process.wait(timeout=60)
    err = log.read_text()
    assert process.returncode == 1 and "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert re.search(r"interrupted \(Ctrl-C\): \d+ of 25 runs done in .*; the same command resumes", err), err
    time.sleep(1.0)
    assert _processes_mentioning(str(out)) == []  # no run is left behind


# -- a full disk ------------------------------------------------------------------------------------


def _run_with_file_size_limit(limit: int, *args: str) -> tuple[int, str]:
    """``plumecosim *args`` with every file it writes limited to ``limit`` bytes (RLIMIT_FSIZE, SIGXFSZ
    ignored): a write past the limit fails with EFBIG as one on a full disk fails with ENOSPC."""
    import resource

    def limit_files() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)

    process = _plumecosim(*args, preexec_fn=limit_files)
    out, err = process.communicate(timeout=300)
    return process.returncode, err


def test_a_full_disk_while_recording_is_one_line_and_keeps_the_results_so_far(tmp_path):
    """The recorder's write fails part-way: one line naming the file and the OS error, exit 1, and
    results.nc keeps the records written before, with status failed and the reason."""
    out = tmp_path / "out"
    code, err = _run_with_file_size_limit(
        200_000, "run", str(LAGS), "--quiet", "--out", str(out), "--set", "experiment.stop=400"
    )
    assert code == 1 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert f"writing {out / 'results.csv'} failed" in err and "File too large" in err
    with netCDF4.Dataset(out / "results.nc") as nc:
        assert nc.status == "failed" and "File too large" in nc.error
        assert 100 < len(nc["time"]) < 40_000 and float(nc["time"][-1]) > 1.0
    assert folder_state(out) == "complete"


def test_a_full_disk_when_unpacking_an_fmu_is_one_line(tmp_path):
    """Failed on the old code: fmpy's extraction of the FMU into the temporary folder raised OSError,
    an internal error."""
    code, err = _run_with_file_size_limit(30_000, "run", str(LAGS), "--quiet", "--out", str(tmp_path / "out"))
    assert code == 1 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "component 'a': setup failed" in err and "cannot unpack" in err and "File too large" in err


@pytest.mark.medium
def test_a_full_disk_under_the_plume_field_is_the_plumes_one_line_error(tmp_path):
    """The plume's snapshot write fails (Case 1): its own message with the OS error, not a traceback
    that hides it; the metrics, figures and results of what ran are written."""
    out = tmp_path / "out"
    code, err = _run_with_file_size_limit(5_000_000, "run", "--quiet", "--out", str(out))
    assert code == 1 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert re.search(r"plume_field.bin': write failed at t = [\d.]+ s \(File too large\)", err), err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "failed" and metrics["simulated_time_s"] > 1.0
    assert (out / "trajectory.png").exists() and (out / "results.nc").exists()


# -- a full disk, on a real (small) file system -----------------------------------------------------
# Case 1 (60 s, 1201 records) writes results.nc 4.59 MB, results.csv 3.26 MB, five figures 0.96 MB,
# metrics.json 1.2 KB, and 0.82 MB a field frame twice while it runs (plume_field.bin, plume_field.nc;
# 61 frames, 50 MB each). The sizes below are tmpfs sizes (MiB) chosen from these.


def _run_on_a_small_disk(tmp_path: Path, size: str, *args: str) -> tuple[int, str, Path]:
    """``plumecosim run --out DISK/out *args`` on a tmpfs of ``size`` (a user and mount namespace:
    ``unshare -rm``); the exit code, stderr and a copy of the output folder made before the tmpfs goes."""
    disk, copy = tmp_path / "disk", tmp_path / "copy"
    disk.mkdir()
    mount = f"mount -t tmpfs -o size={size} tmpfs {disk}"
    try:
        probe = subprocess.run(
            ["unshare", "-rm", "sh", "-c", mount], capture_output=True, text=True, timeout=60
        )
    except FileNotFoundError as error:
        pytest.skip(f"cannot mount a tmpfs here: {error}")
    if probe.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {probe.stderr.strip() or probe.returncode}")
    command = " ".join(
        [
            sys.executable,
            "-m",
            "plumecosim",
            "run",
            "--quiet",
            "--out",
            str(disk / "out"),
            *args,
            "2>",
            str(tmp_path / "err"),
        ]
    )
    script = f"{mount} && {{ {command}; code=$?; cp -a {disk / 'out'} {copy}; exit $code; }}"
    process = subprocess.run(
        ["unshare", "-rm", "sh", "-c", script], capture_output=True, text=True, timeout=300
    )
    return process.returncode, (tmp_path / "err").read_text(), copy


def _whole_pngs(out: Path) -> bool:
    return all(p.read_bytes().endswith(b"IEND\xaeB`\x82") for p in out.glob("*.png"))


@pytest.mark.medium
def test_a_40_mb_disk_stops_the_field_and_keeps_every_result(tmp_path):
    """Issue 31: Case 1 on a 40 MB file system. Failed on the old code: plume_field.bin filled it,
    results.nc ended with 0 records, results.csv was cut mid-number and the message was an internal
    error (BrokenPipeError: the field's worker had died on the full disk; exit 0 with --quiet). Now
    the field stops when what is left is what the results, metrics and figures need (a note says
    when), and the run is complete."""
    code, err, out = _run_on_a_small_disk(tmp_path, "40m")
    assert code == 0 and "Traceback" not in err, err
    assert re.fullmatch(
        r"plumecosim: note: the plume field stops at t = [\d.]+ s: .* MB are left .*\n", err
    ), err
    with netCDF4.Dataset(out / "results.nc") as nc:
        assert nc.status == "ok" and len(nc["time"]) == 1201
    lines = (out / "results.csv").read_text().splitlines()
    assert len(lines) == 1202 and len({line.count(",") for line in lines}) == 1
    with netCDF4.Dataset(out / "plume_field.nc") as nc:
        assert 5 < len(nc["time"]) < 61  # stopped part-way, every frame whole
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "ok" and "the plume field stops at t = " in metrics["notes"][-1]
    assert len(list(out.glob("*.png"))) == 5 and _whole_pngs(out)
    assert not (out / "plume_field.bin").exists() and folder_state(out) == "complete"


def test_a_full_disk_under_results_csv_keeps_results_nc_whole_and_the_csv_to_a_whole_row(tmp_path):
    """A 6 MiB disk: results.nc (4.6 MB) is written first and whole; results.csv meets the full disk
    (it never takes the room the rest of results.nc needs) and is cut back to its last whole row.
    Failed on the old code: results.csv was written first, cut mid-number, and results.nc was left
    with the records before."""
    code, err, out = _run_on_a_small_disk(tmp_path, "6m")
    last = err.strip().splitlines()[-1]
    assert code == 1 and "Traceback" not in err, err
    assert last.startswith(
        f"plumecosim: error: run failed: no space left on device ({tmp_path}/disk/out/results.csv): "
    )
    assert "results.csv keeps its " in last and "results.nc goes on" in last
    with netCDF4.Dataset(out / "results.nc") as nc:
        assert nc.status == "failed" and len(nc["time"]) == 1201 and "results.csv" in nc.error
    text = (out / "results.csv").read_text()
    lines = text.splitlines()
    assert text.endswith("\n") and 2 < len(lines) < 1202 and len({line.count(",") for line in lines}) == 1
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "failed" and metrics["error"].startswith("no space left on device (")
    assert _whole_pngs(out) and folder_state(out) == "complete"


def test_a_full_disk_under_the_figures_keeps_the_results_and_writes_the_metrics(tmp_path):
    """A 9.2 MiB disk: the results (7.9 MB) and the field's first frame fit, the figures (0.96 MB) do
    not (measured: this happens from 8.75 MiB, the CSV cut at 8.5 MiB, all fits at 9.75 MiB: the disk
    sits in the middle). One line, exit 1; the figures cut short are removed,
    metrics.json (for which room was kept from the start) says failed and why. Failed on the old
    code: an internal error (WorkerError)."""
    code, err, out = _run_on_a_small_disk(tmp_path, "9200k")
    last = err.strip().splitlines()[-1]
    assert code == 1 and "Traceback" not in err, err
    assert re.match(
        r"plumecosim: error: run failed: no space left on device \(.*\): the figures are not all drawn", last
    )
    with netCDF4.Dataset(out / "results.nc") as nc:
        assert nc.status == "ok" and len(nc["time"]) == 1201
    assert len((out / "results.csv").read_text().splitlines()) == 1202
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "failed" and "the figures are not all drawn" in metrics["error"]
    assert metrics["simulated_time_s"] > 59 and len(list(out.glob("*.png"))) < 5 and _whole_pngs(out)
    assert not (out / ".metrics.json.room").exists() and folder_state(out) == "complete"


def test_metrics_json_on_a_full_disk_is_one_line_with_exit_1(tmp_path, monkeypatch):
    """The last output of a run meeting a full disk: one line naming the file and what came before;
    the exception leaves the run's claim, so the folder is marked incomplete."""
    import errno

    from plumecosim.errors import PlumecosimError
    from plumecosim.mission import scenario

    def full(self, *args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(self))

    monkeypatch.setattr(Path, "write_text", full)
    metrics = {"status": "ok", "error": ""}
    figures = f"no space left on device ({tmp_path}): the figures are not all drawn"
    with pytest.raises(PlumecosimError) as failure, claim(tmp_path / "out") as out:
        scenario._write_metrics(out, metrics, [figures])
    monkeypatch.undo()
    assert failure.value.exit_code == 1 and "\n" not in str(failure.value)
    assert str(failure.value) == (
        f"no space left on device ({tmp_path / 'out' / 'metrics.json'}): metrics.json is not written "
        f"(the run was failed); before it: {figures}"
    )
    assert folder_state(tmp_path / "out") == "incomplete"
