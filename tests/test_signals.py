"""SIGTERM and SIGHUP end a command as Ctrl-C does (plumecosim.cli, plumecosim.errors.Stopped): a batch
scheduler's time limit, a Dask nanny or a closed ssh connection stops the run where it is, and what ran
is written and marked, with one line naming the signal."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import netCDF4
import pytest

from plumecosim.cli import TERMINATION_SIGNALS, main
from plumecosim.errors import Stopped
from plumecosim.runtime.outdir import folder_state


def _signalled_run(out: Path, number: int, extra: list[str], ready) -> tuple[int, str]:
    """``plumecosim run`` of Case 1 into ``out``, sent signal ``number`` once ``ready()`` holds; its
    exit code and stderr."""
    log = out.parent / f"{out.name}.stderr"
    with open(log, "w") as stderr:
        process = subprocess.Popen(
            [sys.executable, "-m", "plumecosim", "run", "--out", str(out), *extra],
            stdout=subprocess.DEVNULL,
            stderr=stderr,
        )
        end = time.monotonic() + 240
        while not ready(log) and time.monotonic() < end:
            assert process.poll() is None, log.read_text()
            time.sleep(0.05)
        process.send_signal(number)
        process.wait(timeout=60)
    return process.returncode, log.read_text()


@pytest.mark.parametrize("number", TERMINATION_SIGNALS, ids=lambda n: signal.Signals(n).name)
def test_a_signal_in_the_loop_leaves_results_metrics_figures_and_the_field(tmp_path, number):
    """Before: the run died at once, results.nc unmarked, the folder "running", plume_field.bin left."""
    out = tmp_path / "out"

    def stepping(log: Path) -> bool:  # blocks of 20 records: the CSV grows from the loop's start
        csv = out / "results.csv"
        return csv.exists() and csv.stat().st_size > 20_000

    extra = ["--quiet", "--set", "record.flush_every=20", "--set", "experiment.stop=600"]
    code, err = _signalled_run(out, number, extra, stepping)
    name = signal.Signals(number).name
    assert code == 1 and "Traceback" not in err and f"interrupted ({name}) at t = " in err, err
    assert len(err.strip().splitlines()) == 1
    with netCDF4.Dataset(out / "results.nc") as nc:
        assert nc.status == "interrupted" and 2 < len(nc["time"]) < 12001
    assert json.loads((out / "metrics.json").read_text())["status"] == "interrupted"
    assert (out / "sensors.png").exists() and (out / "plume_field.nc").exists()
    assert not (out / "plume_field.bin").exists() and folder_state(out) == "complete"


def _twice_signalled_run(out: Path, signals: list[tuple[int, object]], extra: list[str]) -> tuple[int, str]:
    """``plumecosim run`` of Case 1 into ``out``, sent each ``(signal, ready)`` in turn once its
    ``ready()`` holds; its exit code and stderr."""
    log = out.parent / f"{out.name}.stderr"
    with open(log, "w") as stderr:
        process = subprocess.Popen(
            [sys.executable, "-m", "plumecosim", "run", "--out", str(out), *extra],
            stdout=subprocess.DEVNULL,
            stderr=stderr,
        )
        for number, ready in signals:
            end = time.monotonic() + 240
            while not ready() and time.monotonic() < end:
                assert process.poll() is None, log.read_text()
                time.sleep(0.02)
            process.send_signal(number)
        process.wait(timeout=60)
    return process.returncode, log.read_text()


def _assert_finished_quickly(out: Path, code: int, err: str, name: str) -> None:
    """A run stopped while its field, figures and metrics were written: one line, results whole,
    metrics.json interrupted, no figure cut short, the field converted or in its raw file."""
    from plumecosim.mission.disk import remove_cut_figures

    assert code == 1 and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1, err
    assert f"interrupted ({name}) while the field, figures and metrics were written, after the run (" in err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "interrupted" and "while the field, figures and metrics" in metrics["error"]
    assert "mean_distance_to_curve_m" in metrics  # the metrics of the recorded signals
    with netCDF4.Dataset(out / "results.nc") as nc:
        length = len(nc["time"])
    assert length > 2
    assert remove_cut_figures(out) == []  # every PNG left is whole
    assert (out / "plume_field.nc").exists() != (out / "plume_field.bin").exists()
    assert ((out / "plume_field.bin").exists()) == ("plume_field.bin" in metrics["error"])
    assert folder_state(out) == "complete"


@pytest.mark.medium
@pytest.mark.parametrize("number", TERMINATION_SIGNALS, ids=lambda n: signal.Signals(n).name)
def test_a_signal_while_the_files_are_written_finishes_them_quickly(tmp_path, number):
    """Before: metrics.json was not written and the raw field was removed (or left beside a cut
    plume_field.nc). The animation makes the writing last ~15 s; the signal comes with the first PNG."""
    out = tmp_path / "out"
    started = time.monotonic()
    extra = ["--quiet", "--set", "scenario.animate=true"]
    code, err = _twice_signalled_run(out, [(number, lambda: any(out.glob("*.png")))], extra)
    _assert_finished_quickly(out, code, err, signal.Signals(number).name)
    assert not (out / "trajectory.gif").exists()
    with netCDF4.Dataset(out / "results.nc") as nc:
        assert nc.status == "ok" and len(nc["time"]) == 1201
    print(f"stopped in {time.monotonic() - started:.1f} s (a full run with the animation: ~18 s)")


@pytest.mark.medium
def test_a_second_ctrl_c_finishes_the_files_quickly(tmp_path):
    """Ctrl-C in the loop, then again while the figures are drawn: the files are finished, not
    abandoned (before: metrics.json was not written)."""
    out = tmp_path / "out"

    def stepping() -> bool:
        csv = out / "results.csv"
        return csv.exists() and csv.stat().st_size > 20_000

    extra = [
        "--quiet",
        "--set",
        "record.flush_every=20",
        "--set",
        "experiment.stop=600",
        "--set",
        "scenario.animate=true",
    ]
    signals = [(signal.SIGINT, stepping), (signal.SIGINT, lambda: any(out.glob("*.png")))]
    code, err = _twice_signalled_run(out, signals, extra)
    _assert_finished_quickly(out, code, err, "Ctrl-C")
    assert "the run itself: interrupted at t = " in json.loads((out / "metrics.json").read_text())["error"]
    with netCDF4.Dataset(out / "results.nc") as nc:
        assert nc.status == "interrupted"


def test_a_signal_at_start_up_is_one_line_and_marks_the_folder(tmp_path):
    """A signal as soon as the run holds its folder (the components loading and initializing)."""
    out = tmp_path / "out"
    code, err = _twice_signalled_run(
        out, [(signal.SIGTERM, lambda: (out / ".plumecosim-run").exists())], ["--quiet"]
    )
    assert code == 1 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "interrupted (SIGTERM)" in err
    assert json.loads((out / "metrics.json").read_text())["status"] == "interrupted"
    assert folder_state(out) == "complete"


@pytest.mark.parametrize("number", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_while_the_run_claims_its_folder_waits_for_the_runs_handling(tmp_path, number):
    """The signal comes inside the folder's claim, before the run holds it (sent by the claim's own
    first state write). Before: it cut the claim, and the folder was left with no metrics.json (the
    start-up test above failed so in one of this session's three CI runs)."""
    out = tmp_path / "out"
    script = (
        "import os, sys\n"
        "import plumecosim.runtime.outdir as outdir\n"
        "from plumecosim.cli import main\n"
        "write = outdir._write_state\n"
        "def signalled(fd, state):\n"
        "    write(fd, state)\n"
        f"    if state.get('state') == 'running': os.kill(os.getpid(), {int(number)})\n"
        "outdir._write_state = signalled\n"
        f"sys.exit(main(['run', '--out', {str(out)!r}, '--quiet']))\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=240)
    assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and "while the run started" in done.stderr
    assert json.loads((out / "metrics.json").read_text())["status"] == "interrupted"
    assert folder_state(out) == "complete"


def test_a_signal_in_the_spin_up_stops_between_its_slices(tmp_path):
    """A hang-up while the plume spins up on a fine grid (minutes of it): the run ends within
    seconds, recorded as interrupted while the components initialized."""
    out = tmp_path / "out"
    code, err = _signalled_run(
        out, signal.SIGHUP, ["--set", "plume.dx=0.05"], lambda log: "plume: initializing [" in log.read_text()
    )
    assert code == 1 and "Traceback" not in err
    assert "interrupted (SIGHUP) while the components initialized" in err, err
    assert json.loads((out / "metrics.json").read_text())["status"] == "interrupted"
    assert folder_state(out) == "complete"


def test_a_command_puts_the_signal_handlers_back(capsys):
    """main() in a process of one's own (a test, a notebook) leaves its SIGTERM/SIGHUP handling as it was."""
    before = [signal.getsignal(n) for n in TERMINATION_SIGNALS]
    assert main(["list", "specs"]) == 0
    assert [signal.getsignal(n) for n in TERMINATION_SIGNALS] == before
    capsys.readouterr()


@pytest.mark.parametrize("stop", [KeyboardInterrupt(), Stopped("SIGTERM")], ids=["ctrl-c", "sigterm"])
def test_an_interruption_without_a_message_is_one_named_line(monkeypatch, capsys, stop):
    """Before: Ctrl-C in validate or verify printed an empty ``plumecosim: error: ``."""
    import plumecosim.cli as cli

    def interrupted(args):
        raise stop

    monkeypatch.setattr(dict(cli.COMMANDS)["validate"], "main", interrupted)
    assert main(["validate"]) == 1
    name = "SIGTERM" if isinstance(stop, Stopped) else "Ctrl-C"
    assert capsys.readouterr().err == f"plumecosim: error: validate: interrupted ({name})\n"


def test_a_command_in_another_thread_leaves_the_signals_alone(capsys):
    """Python lets only the main thread set handlers: main() in a worker thread runs without them."""
    import threading

    codes: list[int] = []
    thread = threading.Thread(target=lambda: codes.append(main(["list", "specs"])))
    thread.start()
    thread.join()
    assert codes == [0] and "specs:" in capsys.readouterr().out


@pytest.mark.parametrize("stop", [KeyboardInterrupt(), Stopped("SIGTERM")], ids=["ctrl-c", "sigterm"])
def test_verify_interrupted_in_a_check_names_the_check(monkeypatch, capsys, tmp_path, stop):
    """Before: ``verify: interrupted (...)`` whatever it was doing."""
    import plumecosim.verify.run as run

    def interrupted(*args):
        raise stop

    monkeypatch.setattr(run, "check_sampled_loop", interrupted)
    monkeypatch.setattr(run, "check_level_set", lambda *args: {"passed": True})
    monkeypatch.setattr(run, "check_closed_loop", lambda *args: {"passed": True})
    monkeypatch.setattr(run.coverage, "judged", lambda name, result, config: result)
    monkeypatch.setattr(run.coverage, "verdict_line", lambda name, result: f"{name}: PASS")
    from plumecosim.paths import DEFAULT_SCENARIO

    assert main(["verify", str(DEFAULT_SCENARIO), "--quiet", "--out", str(tmp_path / "v")]) == 1
    name = "SIGTERM" if isinstance(stop, Stopped) else "Ctrl-C"
    assert capsys.readouterr().err == (
        f"plumecosim: error: verify: interrupted ({name}) in check 3/5: sampled_loop; verify.json is not "
        "written (a new verify runs every check again)\n"
    )
    assert not (tmp_path / "v" / "verify.json").exists()


def test_a_sweep_interrupted_while_it_writes_its_summary_says_so_and_leaves_no_partial_file(
    monkeypatch, capsys, tmp_path
):
    """Before: an empty ``plumecosim: error: ``, and summary.csv was left cut after its header."""
    import plumecosim.studies.execution as execution
    import plumecosim.studies.summary as summary
    from plumecosim.paths import DEFAULT_SCENARIO

    study = tmp_path / "study.toml"
    study.write_text(
        f'[study]\nname = "s"\nscenario = "{DEFAULT_SCENARIO}"\nmetrics = ["mean_distance_to_curve_m"]\n'
        '[parameters]\n"controller.k1" = [1.0]\n'
    )
    monkeypatch.setattr(execution, "run_study", lambda *a, **k: execution.StudyOutcome(1, 0, 0, 0, []))
    import csv

    real_writer = csv.writer

    def writer_interrupted_after_the_header(stream):
        rows = real_writer(stream)

        class Writer:
            def writerow(self, row):
                if row[0] != "key":
                    raise KeyboardInterrupt
                rows.writerow(row)

        return Writer()

    monkeypatch.setattr(summary, "summary_dataset", lambda *a: FakeDataset())
    monkeypatch.setattr(csv, "writer", writer_interrupted_after_the_header)
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "summary.csv").write_text("the previous summary\n")
    assert main(["sweep", str(study), "--quiet", "--out", str(tmp_path / "o")]) == 1
    assert capsys.readouterr().err == (
        f"plumecosim: error: interrupted (Ctrl-C) while the summary was written: the runs are in "
        f"{tmp_path / 'o'}; the same command writes the summary again\n"
    )
    assert (tmp_path / "o" / "summary.csv").read_text() == "the previous summary\n"


class FakeDataset:
    """A summary dataset that writes an empty file."""

    def to_netcdf(self, path):
        Path(path).write_bytes(b"")
