"""Executing a study: runs as Dask tasks in warm worker processes, resumable through a manifest.

``python -m plumecosim.studies.execution _run RUNNER SCENARIO OUT_DIR [--set ...]`` runs one run.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shlex
import shutil
import signal
import sys
import threading
import traceback
import uuid
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from plumecosim.errors import CommandError
from plumecosim.runtime import json_output
from plumecosim.studies.study_file import DEFAULT_RUNNER, STATUSES, Run, Study, resolve_callable
from plumecosim.studies.warm import close_warm_processes, run_in_warm_process, study_bundle


def reproduce_command(study: Study, run: Run, out_dir: str | Path) -> str:
    """Shell command that reproduces one run alone, outside the study, writing into ``out_dir``."""
    sets = [part for text in run.overrides for part in ("--set", text)]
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


def execute_run(
    runner: str,
    scenario: str,
    overrides: Sequence[str],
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
    return write_run_folder(run_dir, run_in_warm_process(bundle, overrides, keep, time_limit, str(scenario)))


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
            overrides=list(run.overrides),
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
"""How long a study waits for the scheduler to answer before it says so."""


@contextlib.contextmanager
def dask_client(scheduler: str | None, workers: int | None, tasks: int) -> Iterator[Any]:
    """A Dask client on ``scheduler`` or, by default, on a ``LocalCluster`` of ``workers``
    single-threaded processes (default: the number of cores, at most ``tasks``) with
    :data:`LOCAL_CLUSTER_CONFIG`; the warm processes of the workers are closed and the cluster shut
    down on exit."""
    import dask
    from distributed import Client, LocalCluster

    cluster = None
    if scheduler is None:
        n_workers = max(1, min(workers or os.cpu_count() or 1, tasks))
        with _workers_ignore_ctrl_c(), dask.config.set(LOCAL_CLUSTER_CONFIG):
            cluster = LocalCluster(
                n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None
            )
    try:
        client = Client(scheduler if cluster is None else cluster, timeout=SCHEDULER_TIMEOUT)
    except (OSError, ValueError) as error:  # nothing listens, or not an address
        raise CommandError(
            f"--scheduler {scheduler}: no Dask scheduler answers there ({error}); "
            "expected the address of a running scheduler, e.g. tcp://10.0.0.1:8786"
        ) from None
    try:
        yield client
        client.run(close_warm_processes)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_study(
    study: Study,
    out_dir: str | Path,
    scheduler: str | None = None,
    workers: int | None = None,
    retry_failed: bool = False,
    max_runs: int | None = None,
    progress: bool = True,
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
    workers : int, optional
        Worker processes of the local cluster (default: the number of cores).
    retry_failed : bool
        Run again the runs recorded as failed or timed out.
    max_runs : int, optional
        Execute at most this many runs in this session (the rest stays pending).
    progress : bool
        Print a progress line on stderr after each result.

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

    def report() -> None:
        if progress:
            print(
                f"study {study.name}: {shown['done']} done, {shown['failed']} failed, "
                f"{len(remaining)} remaining (of {len(study.runs)} runs)",
                file=sys.stderr,
                flush=True,
            )

    with contextlib.ExitStack() as stack:
        client = stack.enter_context(dask_client(scheduler, workers, len(todo))) if todo else None
        report()  # after the scheduler answered: a wrong address is the first line
        if client is not None:
            # the workers get the scenario and its files once each, and send each run's files back
            bundle = client.scatter(study_bundle(study.scenario, study.runner))
            futures = {}
            for run in todo:
                future = client.submit(
                    run_in_warm_process,
                    bundle,
                    list(run.overrides),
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
                    result = write_run_folder(out_dir / "runs" / run.key, future.result())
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


if __name__ == "__main__":
    sys.exit(_child_main(sys.argv[2:] if sys.argv[1:2] == ["_run"] else sys.argv[1:]))
