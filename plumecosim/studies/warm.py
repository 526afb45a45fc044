"""Warm workers: the runs of a study executed one after another in a long-lived process.

Each Dask worker keeps a *warm process* (``python -m plumecosim.studies.warm``, started on its first
run): the package is imported once, each FMU unpacked and loaded once and a long initialization (the
plume's spin-up) restored from its serialized FMU state in later runs with the same set-up: the
process keeps one :class:`~plumecosim.runtime.components.RunReuse` and hands it to each run of the
default runner (``run_scenario(..., reuse=)``, ``run_for_spec``); a runner of one's own is called
as ``runner(scenario, out_dir, overrides)`` and shares nothing between runs. A run that hangs past
the time limit or crashes the process is recorded (``timeout``, ``failed``) and the process is killed
and started again for the next run; a runner exception fails that run only.

The worker needs no file system shared with the study: the study ships a *bundle* (the scenario, the
FMUs and Python files it names, a runner file; :func:`study_bundle`) and gets each run's files back as
bytes (:func:`run_in_warm_process`), to write them itself.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from plumecosim.paths import fmu_file
from plumecosim.runtime.components import RunReuse
from plumecosim.runtime.system import MAX_BASE_DEPTH
from plumecosim.schema import Override
from plumecosim.studies.study_file import DEFAULT_RUNNER, resolve_callable


def study_bundle(scenario: str | Path, runner: str) -> dict[str, Any]:
    """The files a run needs, as bytes: the scenario, its base files, the FMUs and Python component
    modules it (and its variants) names, and the runner's file (for ``file.py:function``).

    Returns
    -------
    dict
        ``files`` (path relative to the common folder -> bytes), ``scenario`` and ``runner`` (relative),
        ``key`` (SHA-256 of the files).
    """
    scenario = Path(scenario).resolve()
    paths = [scenario, *_scenario_files(scenario)]
    module, _, function = runner.rpartition(":")
    if module.endswith(".py"):
        paths.append(Path(module).resolve())
    root = Path(os.path.commonpath([p.parent for p in paths]))
    files = {str(p.relative_to(root)): fmu_file(p.parent, p.name).read_bytes() for p in dict.fromkeys(paths)}
    digest = hashlib.sha256()
    for name in sorted(files):
        digest.update(name.encode() + b"\0" + hashlib.sha256(files[name]).digest())
    local_runner = (
        f"{Path(module).resolve().relative_to(root)}:{function}" if module.endswith(".py") else runner
    )
    return {
        "files": files,
        "scenario": str(scenario.relative_to(root)),
        "runner": local_runner,
        "key": digest.hexdigest()[:16],
    }


def _scenario_files(scenario: Path) -> list[Path]:
    """Files a system file names (base files, FMUs, Python component modules next to it); none for a
    scenario that is not a system file (a custom runner reads it its own way). An FMU is named by the
    path the file gives (where the bundle puts it), though an installed package's own FMUs and those
    named by a bare name are read from the user cache (:func:`~plumecosim.paths.fmu_file`)."""
    import tomllib

    found: list[Path] = []
    path = scenario
    try:
        for _ in range(MAX_BASE_DEPTH):  # a loop of base files is the loader's error to report
            data = tomllib.loads(path.read_text())
            tables = [*data.get("components", {}).values()]
            tables += [t for options in data.get("variants", {}).values() for t in options.values()]
            for table in tables:
                if isinstance(table.get("fmu"), str) and fmu_file(path.parent, table["fmu"]).is_file():
                    found.append((path.parent / table["fmu"]).resolve())  # where the bundle puts it
                if isinstance(table.get("python"), str):
                    module_file = path.parent / (table["python"].partition(":")[0].replace(".", "/") + ".py")
                    if module_file.is_file():
                        found.append(module_file.resolve())
            if not isinstance(data.get("base"), str):
                return found
            path = (path.parent / data["base"]).resolve()
            found.append(path)
        return found
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, AttributeError):
        return found  # the runner or the loader reports what is wrong with the file


def die_with_parent(parent: int) -> None:
    """Have the kernel kill this run when the worker that started it dies (Linux ``prctl``)."""
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # 1 = PR_SET_PDEATHSIG
    if os.getppid() != parent:  # the worker died before prctl took effect
        sys.exit(1)


def _warm_environment(tmp: Path) -> dict[str, str]:
    """The warm process's environment: the worker's, its temporary files in ``tmp`` (removed by
    :meth:`WarmProcess.close`), and glibc's default heap trimming: a Dask nanny sets
    ``MALLOC_TRIM_THRESHOLD_=65536`` for its worker, which returns the FMUs' and the recorder's
    freed memory to the kernel and faults it in again at every run."""
    environment = {**os.environ, "TMPDIR": str(tmp)}
    environment.pop("MALLOC_TRIM_THRESHOLD_", None)
    return environment


#: Time a warm process may take to import the package before it reports ready, s
STARTUP_SECONDS = 300.0


class WarmProcess:
    """The Dask worker's handle on its warm process: start, send a run, wait, kill."""

    def __init__(self):
        self.process: subprocess.Popen | None = None
        self.connection: Connection | None = None
        self.bundles: set[str] = set()  # bundle keys the process has
        self.folder = Path(tempfile.mkdtemp(prefix="plumecosim-warm-"))
        self.run_dir = self.folder / "run"  # the same for every run: the FMUs' set-up repeats exactly

    def _start(self) -> None:
        ours, theirs = socket.socketpair()
        (self.folder / "tmp").mkdir(exist_ok=True)
        with open(self.folder / "process.log", "ab") as log:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "plumecosim.studies.warm", str(theirs.fileno()), str(os.getpid())],
                pass_fds=[theirs.fileno()],
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=log,
                cwd=self.folder,
                env=_warm_environment(self.folder / "tmp"),
                start_new_session=True,  # its own process group: a timeout kills what the run started
            )
        theirs.close()
        self.connection = Connection(ours.detach())
        self.bundles = set()
        # its imports are not part of the first run's time limit
        if not self.connection.poll(STARTUP_SECONDS) or self.connection.recv() != "ready":
            raise EOFError("no ready message")

    def kill(self) -> None:
        """Kill the process and its group (a hung or crashed run); the next run starts a new one."""
        if self.process is not None:
            try:
                os.killpg(self.process.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            self.process.wait()
            self.connection.close()
        self.process = self.connection = None

    def close(self, timeout: float = 30.0) -> None:
        """End the process (killed after ``timeout`` s) and remove its files (the bundles, the unpacked
        FMUs and the run folder, also those of the processes before it)."""
        if self.process is not None:
            self.connection.close()
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                pass
        self.kill()
        shutil.rmtree(self.folder, ignore_errors=True)

    def run(self, request: dict[str, Any], bundle: dict[str, Any], time_limit: float) -> dict[str, Any]:
        """Execute one run; returns ``status``, ``error``, ``metrics``, ``runner_time``."""
        shutil.rmtree(self.run_dir, ignore_errors=True)
        self.run_dir.mkdir(parents=True)
        try:
            if self.process is None or self.process.poll() is not None:
                self.kill()
                self._start()
            if bundle["key"] not in self.bundles:
                request = {**request, "bundle": bundle}
            self.connection.send(request)
            if self.connection.poll(time_limit):
                reply = self.connection.recv()
                self.bundles.add(bundle["key"])
                return reply
        except (EOFError, OSError):
            process = self.process
            self.kill()
            code = process.returncode if process is not None else None
            lines = _last_lines(self.run_dir / "stderr.txt") or _last_lines(self.folder / "process.log")
            how = f"killed by signal {-code}" if code is not None and code < 0 else f"exit code {code}"
            return {"status": "failed", "error": lines or f"the run's warm process died ({how})"}
        self.kill()
        return {
            "status": "timeout",
            "error": f"run exceeded the time limit of {time_limit:g} s and was killed",
        }


def _last_lines(path: Path) -> str:
    try:
        lines = path.read_text(errors="replace").strip().splitlines()
    except OSError:
        return ""
    return lines[-1] if lines else ""


_PROCESSES: dict[int, WarmProcess] = {}  # one per worker thread


def close_warm_processes() -> None:
    """Close this worker's warm processes (each removes its files); the study calls it on every
    worker at its end."""
    while _PROCESSES:
        _PROCESSES.popitem()[1].close()


def run_in_warm_process(
    bundle: dict[str, Any],
    overrides: list[Override | str],
    keep: list[str],
    time_limit: float,
    scenario: str,
    events: list[dict[str, Any]] = (),
    spec: tuple[str, str] | None = None,
    files: bool = True,
) -> dict[str, Any]:
    """The Dask task of one run: execute it in this worker's warm process; return the run's result.

    ``events`` are added to the scenario's (:func:`~plumecosim.runtime.system.with_events`); ``spec``
    (its path and text) is evaluated on the run, its robustness in the metrics' ``spec``; ``files``
    False sends back no files but ``stderr.txt``, and with a spec the run is one for its robustness
    alone (:func:`~plumecosim.mission.scenario.run_for_spec`: what a search needs).

    Returns
    -------
    dict
        ``status`` (done/failed/timeout), ``error``, ``metrics``, ``runner_time`` (s, inside the warm
        process), ``elapsed`` (s), ``started``/``finished`` (Unix time), ``host``, ``files`` (name
        -> bytes: what the run wrote, ``stderr.txt`` included) and, when done,
        ``restored_initializations`` (components whose initialization was restored, not run).
    """
    warm = _PROCESSES.get(threading.get_ident())
    if warm is None:
        warm = _PROCESSES[threading.get_ident()] = WarmProcess()
    request = {
        "key": bundle["key"],
        "overrides": list(overrides),
        "keep": list(keep),
        "out_dir": str(warm.run_dir),
        "scenario": scenario,
        "events": list(events),
        "spec": spec,
        "spec_only": spec is not None and not files,
    }
    started = time.time()
    result = {"metrics": {}, "runner_time": float("nan"), "error": ""}
    result.update(warm.run(request, bundle, time_limit))
    finished = time.time()
    files = {
        str(p.relative_to(warm.run_dir)): p.read_bytes()
        for p in sorted(warm.run_dir.rglob("*"))
        if p.is_file() and (files or p.name == "stderr.txt")
    }
    result.update(elapsed=finished - started, started=started, finished=finished, host=os.uname().nodename)
    result["files"] = files
    return result


# ------------------------------------------------------------------------------ the warm process


def _materialize(bundle: dict[str, Any]) -> Path:
    root = Path(tempfile.mkdtemp(prefix=f"plumecosim-bundle-{bundle['key']}-"))
    for name, data in bundle["files"].items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_bytes(data)
    return root


def _execute(request: dict[str, Any], bundle: dict[str, Any], root: Path, reuse: RunReuse) -> dict[str, Any]:
    """One run in the warm process (its stderr goes to ``stderr.txt`` in the run's folder); the
    default runner's FMU components share ``reuse`` with the process's other runs."""
    from plumecosim.mission.scenario import run_for_spec, run_scenario

    out_dir, scenario = Path(request["out_dir"]), str(root / bundle["scenario"])
    module, _, function = bundle["runner"].rpartition(":")
    runner_text = f"{root / module}:{function}" if module.endswith(".py") else bundle["runner"]
    restored = reuse.restored
    try:
        start = time.perf_counter()
        if runner_text == DEFAULT_RUNNER:
            spec = None
            if request.get("spec"):
                from plumecosim.mission.spec import load_spec

                spec = load_spec(*request["spec"])
            events = tuple(request.get("events", ()))
            if request.get("spec_only"):
                metrics = run_for_spec(scenario, out_dir, request["overrides"], events, spec, reuse=reuse)
            else:
                metrics = run_scenario(
                    scenario,
                    out_dir,
                    request["overrides"],
                    keep=request["keep"],
                    events=events,
                    spec=spec,
                    reuse=reuse,
                )
            metrics["scenario"] = request["scenario"]  # the study's scenario, not this process's copy
        else:
            metrics = resolve_callable(runner_text)(scenario, str(out_dir), list(request["overrides"]))
        runner_time = time.perf_counter() - start
        if not isinstance(metrics, dict):
            raise TypeError(
                f"runner {bundle['runner']} returned {type(metrics).__name__}, expected a dict of metrics"
            )
    except Exception as error:  # noqa: BLE001 - every runner error is recorded as the run's failure
        traceback.print_exc()
        message = " ".join(str(error).split()) or "no message"
        return {"status": "failed", "error": f"{type(error).__name__}: {message}"}
    result = {"status": "done", "error": "", "metrics": metrics, "runner_time": runner_time}
    result["restored_initializations"] = reuse.restored - restored
    reported = metrics.get("status")  # a runner may report a failed run instead of raising
    if isinstance(reported, str) and reported not in ("ok", "done"):
        result.update(status="failed", error=str(metrics.get("error") or f"runner reported {reported!r}"))
    return result


def _serve(fd: int, parent: int) -> int:
    """The warm process: runs requests from the connection until it closes."""
    import plumecosim.mission.scenario  # noqa: F401 - imported once, before the first run's clock starts

    die_with_parent(parent)
    reuse = RunReuse()  # this process's: every run of the default runner shares it
    connection = Connection(fd)
    connection.send("ready")
    roots: dict[str, tuple[dict, Path]] = {}
    while True:
        try:
            request = connection.recv()
        except EOFError:
            return 0
        if "bundle" in request:
            roots[request["key"]] = (request["bundle"], _materialize(request["bundle"]))
        bundle, root = roots[request["key"]]
        sys.stdout.flush()
        sys.stderr.flush()
        saved = os.dup(1), os.dup(2)
        with open(Path(request["out_dir"]) / "stderr.txt", "wb") as stderr:
            os.dup2(stderr.fileno(), 1)
            os.dup2(stderr.fileno(), 2)
            try:
                reply = _execute(request, bundle, root, reuse)
            finally:
                sys.stdout.flush()
                sys.stderr.flush()
                os.dup2(saved[0], 1)
                os.dup2(saved[1], 2)
                os.close(saved[0])
                os.close(saved[1])
        connection.send(reply)


if __name__ == "__main__":
    sys.exit(_serve(int(sys.argv[1]), int(sys.argv[2])))
