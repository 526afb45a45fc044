"""Run folders: one live run per folder, and a folder that says whether its run completed.

:func:`claim` checks an output folder (a folder, or a path where one can be made, writable), takes
an exclusive lock on it (the file ``.plumecosim-run`` in it, which holds the PID and the run's state)
and first removes the files the previous run into that folder created, so that a folder never mixes
two runs. A run never overwrites a file it did not write: a file the run would write
(:data:`RUN_FILES`) that is in the folder and no earlier run made is refused, by name. A second run
into a folder a live run holds is refused with that run's PID. The state is
``running`` while the run is live, ``complete`` once it has written everything (whatever its status),
and stays ``running`` with a dead PID if the process was killed: :func:`folder_state` then says
``incomplete``.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import time
from collections.abc import Iterator
from pathlib import Path

from plumecosim.errors import PlumecosimError

STATE_FILE = ".plumecosim-run"
RUN_FILES = (
    "results.nc",
    "results.csv",
    "metrics.json",
    "plume_field.bin",
    "plume_field.nc",
    "*.png",
    "trajectory.gif",
    "*_raw_log.jsonl",
)
"""The names (glob patterns) of the files a run may write into its folder."""


class OutDirError(PlumecosimError):
    """An output folder that cannot be used: a file, under a file, not writable, or held by a live run."""


def check_out_dir(path: str | Path) -> Path:
    """Create the output folder ``path`` if needed and check that it is a writable folder.

    Raises
    ------
    OutDirError
        If ``path`` or one of its parents is a file, or the folder cannot be created or written.
    """
    path = Path(path)
    for part in (path, *path.parents):
        if part.is_symlink() and not part.exists():
            where = "" if part == path else f" ({part})"
            raise OutDirError(
                f"{path}: output folder is a symbolic link{where} that leads nowhere (a loop or a "
                "missing target); expected a folder or a path to create one"
            )
        if part.exists() and not part.is_dir():
            what = "is a file" if part == path else f"is under {part}, which is a file"
            raise OutDirError(f"{path}: output folder {what}; expected a folder or a path to create one")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise OutDirError(
            f"{path}: cannot create the output folder ({error.strerror}); expected a writable location"
        ) from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise OutDirError(f"{path}: output folder is not writable; expected a folder you may write to")
    return path


def check_out_file(path: str | Path) -> Path:
    """Check that ``path`` can be written as a file: not a folder, in a folder that can be made and
    written (:func:`check_out_dir`, which creates it).

    Raises
    ------
    OutDirError
        If it cannot.
    """
    path = Path(path)
    if path.is_dir():
        raise OutDirError(f"{path}: is a folder; expected the path of a file to write")
    try:
        check_out_dir(path.parent)
    except OutDirError as error:
        raise OutDirError(f"{path}: cannot be written: {error}") from None
    return path


def _read_state(fd: int) -> dict:
    try:
        state = json.loads(os.pread(fd, 1 << 20, 0).decode() or "{}")
    except (ValueError, UnicodeDecodeError):
        return {}
    return state if isinstance(state, dict) else {}


def _write_state(fd: int, state: dict) -> None:
    data = (json.dumps(state) + "\n").encode()
    os.ftruncate(fd, 0)
    os.pwrite(fd, data, 0)


def _remove_previous(path: Path, previous: dict) -> None:
    """Remove the files the previous run created (those not in the folder when it started)."""
    before = previous.get("before")
    if not isinstance(before, list):
        return
    for entry in path.iterdir():
        if entry.name != STATE_FILE and entry.name not in before and entry.is_file():
            entry.unlink()


def _refuse_foreign(path: Path, names: tuple[str, ...]) -> None:
    """Refuse a file a run would write that is in the folder although no earlier run made it."""
    for pattern in names:
        for entry in sorted(path.glob(pattern)):
            raise OutDirError(
                f"{entry}: a file this run would overwrite, which no plumecosim run wrote; "
                "expected a folder without it (move it, or choose another --out)"
            )


def _files(path: Path) -> list[str]:
    return sorted(entry.name for entry in path.iterdir() if entry.name != STATE_FILE)


@contextlib.contextmanager
def claim(path: str | Path, clean: bool = True, writes: tuple[str, ...] = RUN_FILES) -> Iterator[Path]:
    """Hold the output folder ``path`` for one run (a context manager yielding the folder).

    With ``clean`` False the previous run's files stay (a study folder, which a session resumes).
    With ``clean``, the folder may not hold a file matching ``writes`` that no earlier run made.

    Raises
    ------
    OutDirError
        If the folder is unusable (:func:`check_out_dir`), a live run holds it, or it holds a file
        of the user's that the run would overwrite.
    """
    path = check_out_dir(path)
    try:
        fd = os.open(path / STATE_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as error:
        raise OutDirError(f"{path}: cannot write {STATE_FILE} ({error.strerror})") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = _read_state(fd).get("pid", "unknown")
            raise OutDirError(
                f"{path}: output folder is in use by another plumecosim run (PID {pid}); "
                "expected a folder no live run writes to (choose another --out)"
            ) from None
        state = {"pid": os.getpid(), "state": "running", "started": time.time()}
        if clean:
            _remove_previous(path, _read_state(fd))
            _refuse_foreign(path, writes)
            state["before"] = _files(path)
        _write_state(fd, state)
        yield path
        _write_state(fd, {**state, "state": "complete", "finished": time.time()})
    finally:
        os.close(fd)  # releases the lock


def folder_state(path: str | Path) -> str:
    """``"none"`` (no run), ``"running"`` (a live run holds it), ``"complete"`` or ``"incomplete"``."""
    try:
        fd = os.open(Path(path) / STATE_FILE, os.O_RDWR)
    except FileNotFoundError:
        return "none"
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return "running"
        state = _read_state(fd).get("state")
        return "complete" if state == "complete" else "incomplete"
    finally:
        os.close(fd)
