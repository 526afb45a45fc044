"""Studies as clusters expect (issue 30, item 7): ``--scheduler-file``, the dashboard's link, an ETA.

The one-line errors go through ``plumecosim.cli.main`` in-process; the external scheduler is a real
``distributed.LocalCluster`` started here, named to ``sweep`` by the scheduler file it wrote.
"""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

from plumecosim.cli import main
from plumecosim.studies import execution
from plumecosim.studies.execution import Eta, format_duration, read_manifest

ROOT = Path(__file__).resolve().parent.parent
CASE1 = ROOT / "scenarios" / "paper_case1.toml"
SPACE = ROOT / "spaces" / "case1.toml"
HAS_BOKEH = importlib.util.find_spec("bokeh") is not None


def _study(tmp_path: Path, k1: str = "[1.0, 1.2]") -> Path:
    study = tmp_path / "tiny.toml"
    study.write_text(
        f'[study]\nname = "tiny"\nscenario = "{CASE1}"\nmetrics = ["simulated_time_s"]\n'
        f'overrides = ["experiment.stop=2"]\ntime_limit = 300\n[parameters]\n"controller.k1" = {k1}\n'
    )
    return study


def _one_line_error(capsys, argv: list[str]) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("plumecosim: error: ") and "\n" not in err, err
    return err


# ------------------------------------------------------------------------------------ the ETA


def test_no_eta_before_the_first_run_of_the_session_nor_when_none_remains() -> None:
    eta = Eta(clock=lambda: 100.0)
    assert eta.seconds(25) is None and eta.text(25) == ""
    eta.finished(None)  # a task that failed on its worker: no wall time, not counted
    eta.finished(float("nan"))
    assert eta.seconds(25) is None
    eta.finished(10.0)
    assert eta.seconds(0) is None and eta.text(0) == ""


def test_eta_is_the_mean_wall_time_over_the_parallelism_observed() -> None:
    """Two workers, runs of 10 s started together at t = 0 and at every 10 s after."""
    eta = Eta()
    eta.finished(10.0, now=10.0)  # one run seen: a parallelism of 1 so far
    assert eta.seconds(3, now=10.0) == pytest.approx(30.0)
    eta.finished(10.0, now=10.0)  # its twin: 20 s of runs in 10 s
    assert eta.seconds(2, now=10.0) == pytest.approx(10.0)
    eta.finished(10.0, now=20.0)
    eta.finished(10.0, now=20.0)
    assert eta.seconds(20, now=20.0) == pytest.approx(100.0)
    assert eta.seconds(20, now=25.0) == pytest.approx(125.0)  # no result for 5 s: slower than it was
    # a cluster that runs 4 at once but each run twice as long: the same throughput
    wide = Eta()
    for now in (20.0, 20.0, 20.0, 20.0):
        wide.finished(20.0, now=now)
    assert wide.seconds(20, now=20.0) == pytest.approx(100.0)
    # the time before the first run started (the cluster starting) is not counted
    late = Eta()
    late.finished(10.0, now=70.0)
    assert late.seconds(6, now=70.0) == pytest.approx(60.0)


@pytest.mark.parametrize(
    ("seconds", "text"),
    [
        (0.2, "< 1 s"),
        (1.4, "1 s"),
        (40.2, "40 s"),
        (99.4, "99 s"),
        (130, "2 min"),
        (5940, "99 min"),
        (9000, "2.5 h"),
    ],
)
def test_durations_read_as_seconds_minutes_or_hours(seconds: float, text: str) -> None:
    assert format_duration(seconds) == text
    assert Eta().text(1) == ""


# ------------------------------------------------------------------------- one-line errors


@pytest.mark.parametrize("command", ["sweep", "falsify", "certify"])
def test_scheduler_and_scheduler_file_together_are_one_line(capsys, tmp_path, command) -> None:
    target = _study(tmp_path) if command == "sweep" else SPACE
    argv = [command, str(target), "--out", str(tmp_path / "o"), "--scheduler", "tcp://127.0.0.1:9"]
    err = _one_line_error(capsys, [*argv, "--scheduler-file", str(tmp_path / "s.json")])
    assert err == (
        f"plumecosim: error: --scheduler tcp://127.0.0.1:9 and --scheduler-file {tmp_path / 's.json'}: "
        "both given; expected one of them (the scheduler's address, or the file it wrote)"
    )
    assert not (tmp_path / "o").exists()  # refused before anything ran


@pytest.mark.parametrize("command", ["sweep", "falsify", "certify"])
def test_workers_with_an_external_scheduler_is_one_line(capsys, tmp_path, command) -> None:
    """Before: --workers was ignored without a word when the cluster was an external one."""
    target = _study(tmp_path) if command == "sweep" else SPACE
    argv = [command, str(target), "--out", str(tmp_path / "o"), "--scheduler", "tcp://127.0.0.1:9"]
    err = _one_line_error(capsys, [*argv, "--workers", "3"])
    assert err == (
        "plumecosim: error: --workers 3 and --scheduler tcp://127.0.0.1:9: an external cluster has its "
        "own workers; expected --workers only for the local cluster"
    )
    assert not (tmp_path / "o").exists()


def test_a_missing_scheduler_file_is_one_line_after_waiting_for_it(capsys, tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(execution, "SCHEDULER_TIMEOUT", "0.3s")
    argv = ["sweep", str(_study(tmp_path)), "--out", str(tmp_path / "o"), "--scheduler-file"]
    err = _one_line_error(capsys, [*argv, str(tmp_path / "s.json")])
    assert err == (
        f"plumecosim: error: --scheduler-file {tmp_path / 's.json'}: no such file (waited 0.3 s for a "
        "scheduler to write it); expected the file a running scheduler wrote (dask scheduler "
        "--scheduler-file FILE)"
    )
    err = _one_line_error(capsys, [*argv, str(tmp_path / "nowhere" / "s.json")])
    assert err.startswith(
        f"plumecosim: error: --scheduler-file {tmp_path / 'nowhere' / 's.json'}: no such folder"
    )


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("", "not a Dask scheduler file (not JSON: "),
        ('{"addr": 1}', 'not a Dask scheduler file (no "address" in it)'),
        ("[1, 2]", 'not a Dask scheduler file (no "address" in it)'),
        (None, "cannot be read ("),  # a folder
    ],
)
def test_a_scheduler_file_that_is_not_one_is_one_line(capsys, tmp_path, text, problem) -> None:
    path = tmp_path / "s.json"
    path.mkdir() if text is None else path.write_text(text)
    argv = ["certify", str(SPACE), "--out", str(tmp_path / "o"), "--scheduler-file", str(path)]
    assert _one_line_error(capsys, argv).startswith(f"plumecosim: error: --scheduler-file {path}: {problem}")


def test_a_scheduler_file_whose_scheduler_does_not_answer_is_one_line_before_any_progress(
    capsys, tmp_path, monkeypatch
) -> None:
    monkeypatch.setattr(execution, "SCHEDULER_TIMEOUT", "1s")
    path = tmp_path / "s.json"
    path.write_text('{"type": "Scheduler", "address": "tcp://127.0.0.1:9"}')
    argv = ["sweep", str(_study(tmp_path)), "--out", str(tmp_path / "o"), "--scheduler-file", str(path)]
    assert _one_line_error(capsys, argv).startswith(
        f"plumecosim: error: --scheduler-file {path}: the scheduler it names, at tcp://127.0.0.1:9, "
        "does not answer ("
    )


@pytest.mark.skipif(HAS_BOKEH, reason="bokeh is installed: the dashboard can start")
def test_dashboard_without_bokeh_is_one_line(capsys, tmp_path) -> None:
    argv = ["sweep", str(_study(tmp_path)), "--out", str(tmp_path / "o"), "--dashboard"]
    assert _one_line_error(capsys, argv) == (
        "plumecosim: error: --dashboard: the dashboard needs bokeh, which is not installed; expected it "
        'installed (pip install "bokeh>=3.1.0") or no --dashboard'
    )


# ------------------------------------------------------------------- a real external scheduler


@pytest.mark.medium
def test_sweep_on_the_scheduler_of_a_scheduler_file(capsys, tmp_path, fmus) -> None:
    """The cluster's scheduler has an HTTP server but no dashboard: no link is printed; the progress
    lines have an ETA from the first result on."""
    from distributed import Client, LocalCluster

    with (
        LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster,
        Client(cluster) as client,
    ):
        client.write_scheduler_file(str(tmp_path / "scheduler.json"))
        argv = ["sweep", str(_study(tmp_path)), "--out", str(tmp_path / "out")]
        assert main([*argv, "--scheduler-file", str(tmp_path / "scheduler.json")]) == 0
    lines = capsys.readouterr().err.splitlines()
    assert lines[0] == "study tiny: 0 done, 0 failed, 2 remaining (of 2 runs)"
    assert re.fullmatch(r"study tiny: 1 done, 0 failed, 1 remaining \(of 2 runs\), eta (< 1|\d+) s", lines[1])
    assert lines[2:] == ["study tiny: 2 done, 0 failed, 0 remaining (of 2 runs)"]
    runs = read_manifest(tmp_path / "out")["runs"].values()
    assert [entry["status"] for entry in runs] == ["done", "done"]


@pytest.mark.medium
@pytest.mark.skipif(not HAS_BOKEH, reason="the dashboard needs bokeh, not installed")
def test_dashboard_starts_the_local_clusters_and_prints_its_link(capsys, tmp_path, fmus, monkeypatch) -> None:
    import urllib.request

    seen = []
    say = execution.say

    def say_and_open(line: str) -> None:  # the page is asked for while the cluster runs
        if line.startswith("dask dashboard: "):
            with urllib.request.build_opener(urllib.request.ProxyHandler({})).open(line.split()[-1]) as page:
                seen.append(page.status)
        say(line)

    monkeypatch.setattr(execution, "say", say_and_open)
    argv = ["sweep", str(_study(tmp_path, "[1.0]")), "--out", str(tmp_path / "out"), "--dashboard"]
    assert main(argv) == 0
    first = capsys.readouterr().err.splitlines()[0]
    assert re.fullmatch(r"dask dashboard: http://127\.0\.0\.1:\d+/status", first) and seen == [200]
