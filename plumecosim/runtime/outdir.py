"""Run folders: one live run per folder, and a folder that says whether its run completed.

:func:`claim` checks an output folder (a folder, or a path where one can be made, writable), takes
an exclusive lock on it (the file ``.plumecosim-run`` in it, which holds the PID and the run's state)
and first removes the files the previous run into that folder created, so that a folder never mixes
two runs. A second run into a folder a live run holds is refused with that run's PID. The state is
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


def _files(path: Path) -> list[str]:
    return sorted(entry.name for entry in path.iterdir() if entry.name != STATE_FILE)


@contextlib.contextmanager
def claim(path: str | Path, clean: bool = True) -> Iterator[Path]:
    """Hold the output folder ``path`` for one run (a context manager yielding the folder).

    With ``clean`` False the previous run's files stay (a study folder, which a session resumes).

    Raises
    ------
    OutDirError
        If the folder is unusable (:func:`check_out_dir`) or a live run holds it.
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
