"""Work of a scenario run done in forked child processes, on the second core, while the run goes on.

A :class:`Worker` is a child forked at the start of the run (POSIX; where the platform cannot fork,
:meth:`Worker.start` returns None and the run does the work itself). It runs a ``serve(inbox)``
function that may work while it waits (:meth:`Inbox.wait` with a timeout), takes one job from the
parent (:meth:`Worker.send`, pickled through a pipe; the parent goes on at once) and returns its
answer, which :meth:`Worker.result` waits for. A failure in the child is raised in the parent by
:meth:`Worker.result` as a :class:`WorkerError` with the child's one-line reason;
:meth:`Worker.close` ends a worker whose answer was not taken, and the workers that worker started
before it (none outlives the one that started it: a map still drawn after the run was stopped would
cut its file after the run removed the cut ones). Workers ignore Ctrl-C: the parent decides what an
interrupted run still writes.

Two workers serve a scenario run: :func:`draw_figures_when_asked` imports matplotlib while the run
simulates (``plumecosim run`` forks it before its own imports, :func:`start_early`), then reads the
plume field from the snapshot file and forks once more, so that the map and the other figures
(:data:`~plumecosim.mission.plots.PARTS`) are drawn side by side by two processes that share that
one import and that one field; :func:`convert_field_as_it_grows` writes ``plume_field.nc`` from the
Plume FMU's snapshot file frame by frame as the run writes it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import os
import pickle
import select
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any


class WorkerError(RuntimeError):
    """A worker's job failed in its child process (the reason is the child's exception); ``errno``
    and ``filename`` are those of the child's OSError (a full disk: ``errno.ENOSPC``), else None."""

    def __init__(self, message: str, errno: int | None = None, filename: str | None = None):
        super().__init__(message)
        self.errno, self.filename = errno, filename


class _NoJob(Exception):
    """The parent closed the job pipe without sending a job."""


class Inbox:
    """The child's end of the job pipe."""

    def __init__(self, fd: int):
        self._fd = fd

    def wait(self, timeout: float | None) -> bool:
        """True once the job (or the end of the pipe) is there; False after ``timeout`` s without."""
        return bool(select.select([self._fd], [], [], timeout)[0])

    def receive(self) -> tuple:
        """The job's arguments (waits for them).

        Raises
        ------
        _NoJob
            If the parent closed the pipe without a job.
        """
        with os.fdopen(self._fd, "rb") as jobs:
            try:
                return pickle.load(jobs)
            except EOFError:
                raise _NoJob from None


class Worker:
    """A child process serving one job (see the module docstring)."""

    def __init__(self, name: str, pid: int, jobs: int, answers: int):
        self.name, self.pid, self._jobs, self._answers = name, pid, jobs, answers

    @classmethod
    def start(cls, name: str, serve: Callable[[Inbox], Any]) -> Worker | None:
        """Fork a child running ``serve(inbox)``; None where the platform cannot fork."""
        if not hasattr(os, "fork"):
            return None
        job_read, job_write = os.pipe()
        answer_read, answer_write = os.pipe()
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:  # the child: never returns
            os.close(job_write)
            os.close(answer_read)
            _STARTED.clear()  # the parent's workers are not this child's to end
            _serve(serve, job_read, answer_write)
        os.close(job_read)
        os.close(answer_write)
        worker = cls(name, pid, job_write, answer_read)
        _STARTED.append(worker)
        return worker

    def send(self, *args) -> None:
        """Hand the worker its job; returns once the arguments are in the pipe. A worker that has
        already ended (its own work failed, e.g. on a full disk) takes none: :meth:`result` says why."""
        jobs = os.fdopen(self._jobs, "wb")
        self._jobs = None
        try:
            pickle.dump(args, jobs, protocol=pickle.HIGHEST_PROTOCOL)
            jobs.close()
        except BrokenPipeError:  # the child has gone; its answer is in the answer pipe
            with contextlib.suppress(OSError):
                jobs.close()

    def result(self) -> Any:
        """Wait for the worker's answer.

        Raises
        ------
        WorkerError
            If the job failed (or the child died) in the worker.
        """
        with os.fdopen(self._answers, "rb") as answers:
            self._answers = None
            try:
                ok, value = pickle.load(answers)
            except EOFError:
                ok, value = False, ("the process ended without an answer", None, None)
        self._reap()
        if not ok:
            text, number, filename = value
            raise WorkerError(f"{self.name}: {text}", number, filename)
        return value

    def close(self) -> None:
        """End the worker: after its answer nothing is left to do; before it (the run failed, or was
        interrupted while the worker worked) the child is terminated. Safe to call twice."""
        for end in ("_jobs", "_answers"):
            if getattr(self, end) is not None:
                os.close(getattr(self, end))
                setattr(self, end, None)
        if self.pid:
            os.kill(self.pid, signal.SIGTERM)
        self._reap()

    def _reap(self) -> None:
        if self.pid:
            os.waitpid(self.pid, 0)
            self.pid = 0
        if self in _STARTED:
            _STARTED.remove(self)


_STARTED: list[Worker] = []
"""The workers this process started and has not reaped."""


def _end_with_my_workers(number: int, frame) -> None:
    """A worker's SIGTERM/SIGHUP: end the workers it started, then itself."""
    for worker in list(_STARTED):
        worker.close()
    os._exit(128 + number)


_EARLY: dict[str, Worker] = {}


def start_early(name: str, serve: Callable[[Inbox], Any]) -> None:
    """Fork worker ``name`` now, before the caller's own imports (which its imports then overlap);
    :func:`take_early` hands it to the run, :func:`close_early` ends it if no run took it."""
    worker = Worker.start(name, serve)
    if worker is not None:
        _EARLY[name] = worker


def take_early(name: str) -> Worker | None:
    """The worker ``name`` forked by :func:`start_early` and not taken yet, else None."""
    return _EARLY.pop(name, None)


def close_early() -> None:
    """End every worker forked by :func:`start_early` that no run took."""
    while _EARLY:
        _EARLY.popitem()[1].close()


def _serve(serve: Callable[[Inbox], Any], job_read: int, answer_write: int) -> None:
    """The child: serve, answer, exit (never returns)."""
    code = 0
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        for number in (signal.SIGTERM, signal.SIGHUP):  # the parent's Stopped is not the child's
            signal.signal(number, _end_with_my_workers)
        with os.fdopen(answer_write, "wb") as answers:
            try:
                answer = (True, serve(Inbox(job_read)))
            except _NoJob:
                return
            except BaseException as error:  # noqa: BLE001 (every failure goes back to the parent)
                number, filename = getattr(error, "errno", None), getattr(error, "filename", None)
                text = f"{type(error).__name__}: {error}"
                answer, code = (False, (text, number, None if filename is None else str(filename))), 1
            pickle.dump(answer, answers)
    finally:
        os._exit(code)


def draw_figures_when_asked(inbox: Inbox) -> list[Path]:
    """Import the plotting code, then draw the figures of the job: the arguments of
    :func:`~plumecosim.mission.plots.draw_figures` but for the field, given as the path of the
    Plume's snapshot file (or None) and the contour lines already traced on it
    (:attr:`~plumecosim.mission.metrics.Field.curves`). The map is drawn in a forked child, the
    others here; each loads its fonts after the fork (a font file open before it would be read
    through one shared file offset by both)."""
    from plumecosim.mission.plots import draw_figures  # matplotlib's import, no font file opened
    from plumecosim.mission.plume_field import read_field

    out_dir, signals, field_file, curves, *rest = inbox.receive()
    field = dataclasses.replace(read_field(field_file)[0], curves=curves) if field_file is not None else None
    job = (out_dir, signals, field, *rest)
    map_worker = Worker.start("map", lambda _: draw_figures(*job, part="map"))
    if map_worker is None:
        return draw_figures(*job)
    try:
        others = draw_figures(*job, part="others")
        return map_worker.result() + others
    finally:
        map_worker.close()


def convert_field_as_it_grows(
    snapshots: Path, netcdf: Path, poll: float = 0.05, precision: str = "compact"
) -> Callable[[Inbox], Path]:
    """A worker's ``serve``: append the whole frames of the snapshot file ``snapshots`` to ``netcdf``
    (:class:`~plumecosim.mission.plume_field.FieldNetcdf` of that ``precision``) as the run writes
    them; the job (no arguments: the run has ended) makes it append the rest, close the file and
    answer its path."""

    def serve(inbox: Inbox) -> Path:
        from plumecosim.mission.plume_field import FULL_BELOW, FieldNetcdf, SnapshotFollower, free_bytes

        follower, writer = SnapshotFollower(snapshots), None
        try:
            while True:
                done = inbox.wait(poll)
                if done:
                    inbox.receive()
                time, c = follower.new_frames()
                if writer is None and len(time):
                    writer = FieldNetcdf(netcdf, follower.x, follower.y, follower.dx, precision)
                if len(time):
                    writer.append(time, c)
                if done:
                    break
            if writer is None:
                raise ValueError(f"{snapshots}: no whole snapshot frame")
            writer.close()
        except (OSError, RuntimeError) as error:  # a full disk: a cut netCDF-4 file is unreadable
            with contextlib.suppress(OSError, RuntimeError):
                if writer is not None:
                    writer.close()
            netcdf.unlink(missing_ok=True)  # and the room it took is needed for the rest
            if isinstance(error, OSError) or free_bytes(netcdf.parent) < FULL_BELOW:
                # the netCDF library says "HDF error" where the disk is full
                number = error.errno if isinstance(error, OSError) else errno.ENOSPC
                raise OSError(number, os.strerror(number), str(netcdf)) from error
            raise
        finally:
            follower.close()
        return netcdf

    return serve
