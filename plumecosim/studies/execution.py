"""Executing a study: runs as Dask tasks in warm worker processes, resumable through a manifest.

``python -m plumecosim.studies.execution _run RUNNER SCENARIO OUT_DIR [--set ...]`` runs one run.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import shlex
import shutil
import signal
import sys
import threading
import time
import traceback
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from plumecosim.errors import CommandError
from plumecosim.runtime import json_output
from plumecosim.schema import Override
from plumecosim.studies.study_file import DEFAULT_RUNNER, STATUSES, Run, Study, resolve_callable
from plumecosim.studies.warm import close_warm_processes, run_in_warm_process, study_bundle


def reproduce_command(study: Study, run: Run, out_dir: str | Path) -> str:
    """Shell command that reproduces one run alone, outside the study, writing into ``out_dir``."""
    sets = [part for text in run.texts for part in ("--set", text)]
    if study.runner == DEFAULT_RUNNER:
        return shlex.join(["plumecosim", "run", str(study.scenario), "--out", str(out_dir), *sets])
    return shlex.join(
        [
            "python",
            "-m",
            "plumecosim.studies.execution",
            "_run",
            study.runner,
            str(study.scenario),
            str(out_dir),
            *sets,
        ]
    )


def _write_json_atomic(path: Path, data: Any) -> None:
    temp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    temp.write_text(json_output.dumps(data, indent=1, sort_keys=True, default=str))
    os.replace(temp, path)


def write_run_folder(run_dir: str | Path, result: dict[str, Any]) -> dict[str, Any]:
    """Write a run's folder from its result (:func:`~plumecosim.studies.warm.run_in_warm_process`): its
    files, ``metrics.json`` (when done) and ``result.json``, in a temporary folder next to ``run_dir``
    renamed to ``run_dir`` at the end, so ``run_dir`` is never half written. Returns the result
    without the files."""
    final = Path(run_dir)
    temp = final.with_name(f".tmp-{final.name}-{uuid.uuid4().hex[:8]}")
    temp.mkdir(parents=True)
    result = dict(result)
    for name, data in result.pop("files", {}).items():
        (temp / name).parent.mkdir(parents=True, exist_ok=True)
        (temp / name).write_bytes(data)
    if result["status"] == "done" or result["metrics"]:
        _write_json_atomic(temp / "metrics.json", result["metrics"])
    _write_json_atomic(temp / "result.json", result)
    if final.exists():
        trash = final.with_name(f".old-{final.name}-{uuid.uuid4().hex[:8]}")
        os.replace(final, trash)
        shutil.rmtree(trash, ignore_errors=True)
    os.replace(temp, final)
    return result


def runner_overrides(runner: str, overrides: Sequence[Override | str]) -> list[Override | str]:
    """The overrides as the runner takes them: the default runner
    (:func:`~plumecosim.mission.scenario.run_scenario`) the typed :class:`~plumecosim.schema.Override`
    objects (pickled to the worker and its warm process, their values keep their types), any other
    runner ``KEY=VALUE`` texts (the runner contract, :mod:`plumecosim.studies`)."""
    if runner == DEFAULT_RUNNER:
        return list(overrides)
    return [o.text if isinstance(o, Override) else o for o in overrides]


def execute_run(
    runner: str,
    scenario: str,
    overrides: Sequence[Override | str],
    run_dir: str,
    time_limit: float,
    keep: Sequence[str] = (),
) -> dict[str, Any]:
    """Execute one run as a study does, without Dask: in this process's warm process, killed at
    ``time_limit`` seconds; write its folder (:func:`write_run_folder`).

    A runner that returns a metric ``status`` other than "ok" or "done" (as ``run_scenario`` does
    when the master stops part-way) makes the run ``failed`` with its ``error`` metric.

    Returns
    -------
    dict
        ``status`` (done/failed/timeout), ``error`` (one line, empty when done), ``metrics``,
        ``elapsed`` (s, wall time of the run's request), ``runner_time`` (s, inside the warm process),
        ``started``/``finished`` (Unix time) and ``host``.
    """
    bundle = study_bundle(scenario, runner)
    sent = runner_overrides(runner, overrides)
    return write_run_folder(run_dir, run_in_warm_process(bundle, sent, keep, time_limit, str(scenario)))


def _child_main(argv: Sequence[str]) -> int:
    """``python -m plumecosim.studies.execution _run RUNNER SCENARIO OUT_DIR [--set a.b=v ...]``: one run
    alone (the manifest's ``command`` of a run of a runner other than the default)."""
    parser = argparse.ArgumentParser(prog="python -m plumecosim.studies.execution _run")
    parser.add_argument("runner")
    parser.add_argument("scenario")
    parser.add_argument("out_dir")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    args = parser.parse_args(argv)
    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    try:
        metrics = resolve_callable(args.runner)(args.scenario, str(out_dir), list(args.overrides))
        if not isinstance(metrics, dict):
            raise TypeError(
                f"runner {args.runner} returned {type(metrics).__name__}, expected a dict of metrics"
            )
        _write_json_atomic(out_dir / "metrics.json", metrics)
    except Exception as error:  # noqa: BLE001 - every runner error is one line on stderr
        traceback.print_exc()
        message = " ".join(str(error).split()) or "no message"
        print(f"{type(error).__name__}: {message}", file=sys.stderr)
        return 1
    return 0


def _manifest_path(out_dir: Path) -> Path:
    return out_dir / "manifest.json"


def read_manifest(out_dir: str | Path) -> dict[str, Any]:
    """The manifest of an output folder (``{"study": {...}, "runs": {key: {...}}}``)."""
    path = _manifest_path(Path(out_dir))
    if not path.is_file():
        return {"study": {}, "runs": {}}
    return json_output.loads(path.read_text())


def _initial_manifest(study: Study, out_dir: Path) -> dict[str, Any]:
    manifest = read_manifest(out_dir)
    manifest["study"] = {
        "name": study.name,
        "file": str(study.path),
        "scenario": str(study.scenario),
        "runner": study.runner,
        "seed": study.seed,
        "time_limit": study.time_limit,
        "layout": study.layout,
        "keep": list(study.keep),
        "n_runs": len(study.runs),
    }
    runs = manifest["runs"]
    for run in study.runs:
        entry = runs.setdefault(run.key, {"status": "pending", "error": "", "attempts": 0, "metrics": {}})
        entry.update(
            parameters=run.parameters,
            replicate=run.replicate,
            seed=run.seed,
            overrides=list(run.texts),
            command=reproduce_command(study, run, out_dir / "reproduce" / run.key),
        )
        result_file = out_dir / "runs" / run.key / "result.json"
        if entry["status"] == "done" and not result_file.is_file():
            entry["status"] = "pending"  # the manifest says done but the run's folder is gone
        elif entry["status"] == "pending" and result_file.is_file():
            # the run finished but the study was stopped before the manifest was updated
            entry.update(_entry_from_result(study, json_output.loads(result_file.read_text())))
            entry["attempts"] += 1
    return manifest


def _entry_from_result(study: Study, result: dict[str, Any]) -> dict[str, Any]:
    metrics = result.get("metrics", {})
    missing = [name for name in study.metrics if name not in metrics] if result["status"] == "done" else []
    entry = {
        key: result[key]
        for key in ("status", "error", "elapsed", "runner_time", "started", "finished", "host")
    }
    entry["metrics"] = {name: metrics.get(name) for name in study.metrics}
    if missing:
        entry.update(status="failed", error=f"runner returned no metric {', '.join(missing)}")
    return entry


@dataclass(frozen=True)
class StudyOutcome:
    """What :func:`run_study` did: run counts after this session and the keys it executed."""

    done: int
    failed: int
    timeout: int
    pending: int
    executed: list[str]


@contextlib.contextmanager
def _workers_ignore_ctrl_c() -> Iterator[None]:
    """Ignore SIGINT while the local cluster starts its worker processes, which inherit that (Python
    and asyncio leave an inherited SIG_IGN alone): Ctrl-C, which the terminal sends to the whole
    process group, then reaches only this process, which closes the cluster, and no worker prints
    a traceback of its own KeyboardInterrupt."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


#: A local cluster's settings: its workers share the cores with the runs, so the worker's statistical
#: profiler (a thread sampling every 10 ms, for a dashboard a local study does not open) is off and the
#: event-loop tick and system monitor run every 1 s and 2 s instead of 20 ms and 0.5 s (the CPU an
#: idle cluster takes, with and without them: bench/bench_falsify.py).
LOCAL_CLUSTER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
}


SCHEDULER_TIMEOUT = "10s"
"""How long a study waits for the scheduler to answer (or for its scheduler file to appear) before it
says so."""


def check_cluster_arguments(
    scheduler: str | None, scheduler_file: Path | None, dashboard: bool, workers: int | None = None
) -> None:
    """The cluster options of ``sweep``, ``falsify`` and ``certify`` checked before anything runs:
    ``--scheduler`` and ``--scheduler-file`` exclude each other, and ``--workers`` (the local
    cluster's) either; ``--dashboard`` on the local cluster needs bokeh.

    Raises
    ------
    CommandError
        One line naming the options and what was expected.
    """
    if scheduler is not None and scheduler_file is not None:
        raise CommandError(
            f"--scheduler {scheduler} and --scheduler-file {scheduler_file}: both given; "
            "expected one of them (the scheduler's address, or the file it wrote)"
        )
    external = scheduler if scheduler is not None else scheduler_file
    if workers is not None and external is not None:
        option = "--scheduler" if scheduler is not None else "--scheduler-file"
        raise CommandError(
            f"--workers {workers} and {option} {external}: an external cluster has its own workers; "
            "expected --workers only for the local cluster"
        )
    if dashboard and scheduler is None and scheduler_file is None and (problem := _bokeh_problem()):
        raise CommandError(
            f'--dashboard: {problem}; expected it installed (pip install "{_bokeh_requirement()}") '
            "or no --dashboard"
        )


def _bokeh_requirement() -> str:
    from distributed.versions import BOKEH_REQUIREMENT

    return str(BOKEH_REQUIREMENT)


def _bokeh_problem() -> str:
    """Why the local cluster cannot show its dashboard ("" if it can): Dask's dashboard needs bokeh."""
    from importlib.metadata import PackageNotFoundError, version

    from distributed.versions import BOKEH_REQUIREMENT

    try:
        found = version("bokeh")
    except PackageNotFoundError:
        return "the dashboard needs bokeh, which is not installed"
    if not BOKEH_REQUIREMENT.specifier.contains(found, prereleases=True):
        return f"the dashboard needs {BOKEH_REQUIREMENT}, not bokeh {found}"
    return ""


def scheduler_address(scheduler_file: str | Path) -> str:
    """The address in a scheduler file (the JSON a scheduler writes with ``--scheduler-file``, as
    dask-jobqueue and dask-mpi start them), waiting up to :data:`SCHEDULER_TIMEOUT` for it to appear
    (a batch job's scheduler writes it as it starts); ``distributed.Client(scheduler_file=...)``
    would wait for ever for a missing file and fail on a cut one with an internal error.

    Raises
    ------
    CommandError
        One line: no such file (or folder), unreadable, or not a scheduler file.
    """
    import json

    from dask.utils import parse_timedelta

    path = Path(scheduler_file)
    name = f"--scheduler-file {scheduler_file}"
    if not path.parent.is_dir():
        raise CommandError(
            f"{name}: no such folder {path.parent}; expected the file a running scheduler wrote"
        )
    patience = parse_timedelta(SCHEDULER_TIMEOUT)
    deadline = time.monotonic() + patience
    while not path.exists():
        if time.monotonic() > deadline:
            raise CommandError(
                f"{name}: no such file (waited {patience:g} s for a scheduler to write it); expected the "
                "file a running scheduler wrote (dask scheduler --scheduler-file FILE)"
            )
        time.sleep(0.1)
    problem = ""
    for _ in range(5):  # a file being written: read it again a moment later, as Dask does
        try:
            with open(path, "rb") as file:
                found = json.loads(file.read(1 << 20))  # a scheduler file is < 1 kB
        except FileNotFoundError:
            problem = "it went away as it was read"
        except OSError as error:  # a folder, no permission
            raise CommandError(f"{name}: cannot be read ({error}); expected a scheduler file") from None
        except ValueError as error:  # not JSON, not UTF-8, or cut
            problem = f"not JSON: {error}"
        else:
            address = found.get("address") if isinstance(found, dict) else None
            if isinstance(address, str) and address:
                return address
            problem = 'no "address" in it'
        time.sleep(0.1)
    raise CommandError(
        f"{name}: not a Dask scheduler file ({problem}); expected the JSON a scheduler writes with "
        '--scheduler-file, with its "address"'
    )


def _dashboard_link(client: Any, cluster: Any, dashboard: bool) -> str:
    """The link to the cluster's dashboard, "" if it has none. The local cluster has one when it was
    started with ``dashboard``. A scheduler's HTTP server always runs (for /health), so an external
    scheduler's page is asked for: it has a dashboard unless the page is missing (``--no-dashboard``)
    or is Dask's 'needs bokeh' notice; a page not reachable from here is given as the scheduler
    states it."""
    import urllib.error
    import urllib.request

    if cluster is not None:
        return cluster.dashboard_link if dashboard else ""
    if not client.scheduler_info()["services"].get("dashboard"):
        return ""
    link = client.dashboard_link
    direct = urllib.request.build_opener(urllib.request.ProxyHandler({}))
    try:
        with direct.open(link, timeout=2) as page:
            if b"needs bokeh" in page.read(200):
                return ""
    except urllib.error.HTTPError:  # 404: the HTTP server runs without the dashboard
        return ""
    except (OSError, ValueError):  # not reachable from here: the scheduler's word
        pass
    return link


@contextlib.contextmanager
def dask_client(
    scheduler: str | None,
    workers: int | None,
    tasks: int,
    scheduler_file: str | Path | None = None,
    dashboard: bool = False,
    say: Callable[[str], None] | None = None,
) -> Iterator[Any]:
    """A Dask client on ``scheduler``, on the scheduler of ``scheduler_file`` or, by default, on a
    ``LocalCluster`` of ``workers`` single-threaded processes (default: the number of cores, at most
    ``tasks``) with :data:`LOCAL_CLUSTER_CONFIG`, and its dashboard (on a free port) if ``dashboard``;
    the warm processes of the workers are closed and the cluster shut down on exit.

    ``say`` is given one line with the dashboard's link as the client starts, when the cluster has a
    dashboard (an external scheduler's, or the local one's with ``dashboard``).

    Raises
    ------
    CommandError
        If the scheduler does not answer within :data:`SCHEDULER_TIMEOUT`, or its file is missing or
        not a scheduler file (:func:`scheduler_address`).
    """
    import dask
    from distributed import Client, LocalCluster

    cluster = None
    if scheduler_file is not None:
        named = f"--scheduler-file {scheduler_file}"
        scheduler = scheduler_address(scheduler_file)
        named_at = f"{named}: the scheduler it names, at {scheduler}, does not answer"
        expected = "expected the file of a running scheduler"
    else:
        named_at = f"--scheduler {scheduler}: no Dask scheduler answers there"
        expected = "expected the address of a running scheduler, e.g. tcp://10.0.0.1:8786"
    if scheduler is None:
        n_workers = max(1, min(workers or os.cpu_count() or 1, tasks))
        with _workers_ignore_ctrl_c(), dask.config.set(LOCAL_CLUSTER_CONFIG):
            cluster = LocalCluster(
                n_workers=n_workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=":0" if dashboard else None,
                # without a dashboard the scheduler's HTTP server (/health) still runs: on a free port
                # of this host, not on 8787 (a warning when another cluster holds it)
                scheduler_kwargs=None if dashboard else {"dashboard_address": "127.0.0.1:0"},
            )
    try:
        client = Client(scheduler if cluster is None else cluster, timeout=SCHEDULER_TIMEOUT)
    except (OSError, ValueError) as error:  # nothing listens, or not an address
        _forget_failed_client()
        raise CommandError(f"{named_at} ({error}); {expected}") from None
    try:
        if say is not None:
            link = _dashboard_link(client, cluster, dashboard)
            if link:
                say(f"dask dashboard: {link}")
            elif dashboard and cluster is None:
                say(f"dask dashboard: the scheduler at {scheduler} has none")
        yield client
        client.run(close_warm_processes)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _forget_failed_client() -> None:
    """Close the client that failed to connect: it stays this process's default client otherwise, and
    xarray's next netCDF write in the process asks its dead address for a lock."""
    from distributed import default_client

    try:
        client = default_client()
    except ValueError:  # no default client: nothing to forget
        return
    if client.status != "running":  # not a client of the caller's own that works
        client.close()


class Eta:
    """The time a session's remaining runs will take, from the runs it has finished: their mean wall
    time per run over the parallelism actually observed (the sum of their wall times over the wall
    time since the first of them started). Runs finished by an earlier session and results without
    a wall time (a task that failed on its worker) are not counted."""

    def __init__(self, clock: Callable[[], float] = time.monotonic):
        self.clock = clock
        self.first_start = math.inf  # on ``clock``
        self.busy = 0.0  # s, the finished runs' wall times
        self.count = 0

    def finished(self, elapsed: float | None, now: float | None = None) -> None:
        """A run ended ``now`` (default: the clock) after ``elapsed`` seconds of wall time."""
        if elapsed is None or not math.isfinite(elapsed) or elapsed < 0:
            return
        now = self.clock() if now is None else now
        self.first_start = min(self.first_start, now - elapsed)
        self.busy += elapsed
        self.count += 1

    def seconds(self, remaining: int, now: float | None = None) -> float | None:
        """Seconds until ``remaining`` more runs are done; None before the first finished run or
        when none remains."""
        if self.count == 0 or remaining <= 0:
            return None
        span = (self.clock() if now is None else now) - self.first_start
        if self.busy <= 0 or span <= 0:
            return 0.0
        per_run = self.busy / self.count
        parallelism = self.busy / span
        return remaining * per_run / parallelism

    def text(self, remaining: int, now: float | None = None, prefix: str = ", eta ") -> str:
        """``", eta 40 s"`` (:func:`format_duration`), or "" when there is no estimate."""
        seconds = self.seconds(remaining, now)
        return "" if seconds is None else prefix + format_duration(seconds)


def format_duration(seconds: float) -> str:
    """A duration for a progress line: "< 1 s", "40 s", "12 min", "2.5 h"."""
    if seconds < 1:
        return "< 1 s"
    if seconds < 99.5:
        return f"{seconds:.0f} s"
    if seconds < 99.5 * 60:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def run_study(
    study: Study,
    out_dir: str | Path,
    scheduler: str | None = None,
    workers: int | None = None,
    retry_failed: bool = False,
    max_runs: int | None = None,
    progress: bool = True,
    scheduler_file: str | Path | None = None,
    dashboard: bool = False,
) -> StudyOutcome:
    """Execute the study's unfinished runs on Dask and update the manifest as results come back.

    Parameters
    ----------
    study : Study
        From :func:`load_study`.
    out_dir : str or Path
        Output folder; a previous session's results there are reused (resume).
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:port``); by default a
        ``LocalCluster`` of ``workers`` single-threaded worker processes is started.
    scheduler_file : str or Path, optional
        The file an existing scheduler wrote (``--scheduler-file``), instead of ``scheduler``.
    workers : int, optional
        Worker processes of the local cluster (default: the number of cores).
    retry_failed : bool
        Run again the runs recorded as failed or timed out.
    max_runs : int, optional
        Execute at most this many runs in this session (the rest stays pending).
    progress : bool
        Print a progress line on stderr after each result, with the time left (:class:`Eta`) once a
        run of this session has finished, and the dashboard's link first if the cluster has one.
    dashboard : bool
        Start the local cluster's dashboard (its link is printed even without ``progress``).

    Returns
    -------
    StudyOutcome
    """
    from distributed import as_completed

    out_dir = Path(out_dir).resolve()
    (out_dir / "runs").mkdir(parents=True, exist_ok=True)
    for leftover in (out_dir / "runs").glob(".*-*"):  # folders of runs killed with a previous session
        shutil.rmtree(leftover, ignore_errors=True)
    manifest = _initial_manifest(study, out_dir)
    _write_json_atomic(_manifest_path(out_dir), manifest)
    runs_entries = manifest["runs"]
    wanted = ("pending", "failed", "timeout") if retry_failed else ("pending",)
    todo = [run for run in study.runs if runs_entries[run.key]["status"] in wanted]
    if max_runs is not None:
        todo = todo[:max_runs]
    executed: list[str] = []
    remaining = {run.key for run in todo} | {
        run.key for run in study.runs if runs_entries[run.key]["status"] == "pending"
    }
    shown = {"done": 0, "failed": 0}  # progress counts of the runs not remaining
    for run in study.runs:
        status = runs_entries[run.key]["status"]
        if run.key not in remaining:
            shown["done" if status == "done" else "failed"] += 1

    eta = Eta()

    def report() -> None:
        if progress:
            say(
                f"study {study.name}: {shown['done']} done, {shown['failed']} failed, "
                f"{len(remaining)} remaining (of {len(study.runs)} runs)"
                + eta.text(len(todo) - len(executed))
            )

    with contextlib.ExitStack() as stack:
        client = None
        if todo:
            client = stack.enter_context(
                dask_client(
                    scheduler,
                    workers,
                    len(todo),
                    scheduler_file=scheduler_file,
                    dashboard=dashboard,
                    say=say if progress or dashboard else None,
                )
            )
        report()  # after the scheduler answered: a wrong address is the first line
        if client is not None:
            # the workers get the scenario and its files once each, and send each run's files back
            bundle = client.scatter(study_bundle(study.scenario, study.runner))
            futures = {}
            for run in todo:
                future = client.submit(
                    run_in_warm_process,
                    bundle,
                    runner_overrides(study.runner, run.overrides),
                    list(study.keep),
                    study.time_limit,
                    str(study.scenario),
                    key=f"run-{run.key}-{uuid.uuid4().hex[:8]}",
                    pure=False,
                )
                futures[future] = run
            for future in as_completed(futures):
                run = futures.pop(future)
                entry = runs_entries[run.key]
                entry["attempts"] = entry.get("attempts", 0) + 1
                if future.status == "finished":
                    result = future.result()
                    eta.finished(result.get("elapsed"))  # as it came back, before its files are written
                    result = write_run_folder(out_dir / "runs" / run.key, result)
                    future.release()
                    entry.update(_entry_from_result(study, result))
                else:
                    error = future.exception()
                    entry.update(status="failed", error=f"task failed: {type(error).__name__}: {error}")
                executed.append(run.key)
                remaining.discard(run.key)
                shown["done" if entry["status"] == "done" else "failed"] += 1
                _write_json_atomic(_manifest_path(out_dir), manifest)
                report()
    tally = dict.fromkeys(STATUSES, 0)
    for run in study.runs:
        tally[runs_entries[run.key]["status"]] += 1
    return StudyOutcome(tally["done"], tally["failed"], tally["timeout"], tally["pending"], executed)


def say(line: str) -> None:
    """A line for the console (progress, the dashboard's link): on stderr, flushed."""
    print(line, file=sys.stderr, flush=True)


if __name__ == "__main__":
    sys.exit(_child_main(sys.argv[2:] if sys.argv[1:2] == ["_run"] else sys.argv[1:]))
