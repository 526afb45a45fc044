"""A scenario run on a disk that may fill: its outputs are kept in the order of their value.

``results.nc`` first (the recorder writes it before ``results.csv``, see
:class:`~plumecosim.runtime.results.Recorder`), then ``results.csv``, ``metrics.json`` and the
figures, and the plume's field last: :class:`FieldGuard`, an observer of the run, checks the free
space (``os.statvfs``) before each step that may write a frame and, once less is left than the
results, the metrics and the figures still need plus the field's next frame, stops the Plume FMU's
snapshot file (``plume_field.bin``) where it is, with a note; the run goes on and its field ends
there. An output that still meets a full disk makes the run ``failed`` with
``no space left on device (PATH): ...`` (:func:`no_space`).

Case 1 (60 s, 1201 records) writes ``results.nc`` 3.9 MB, ``results.csv`` 3.0 MB, five figures
0.96 MB, ``metrics.json`` 1.2 KB, and 0.82 MB a field frame twice while it runs (``plume_field.bin``
and ``plume_field.nc``, 61 frames: 50 MB each).
"""

from __future__ import annotations

import errno
import math
import os
from pathlib import Path

import numpy as np

from plumecosim.mission.plume_field import HEADER_DTYPE, SNAPSHOT_MAGIC, free_bytes
from plumecosim.runtime.results import CSV_NAME, NETCDF_NAME, csv_rows

FIELD_NETCDF = "plume_field.nc"  # as plumecosim.mission.scenario.FIELD_NETCDF
#: room kept for what a scenario run writes after its loop besides the results: the figures (Case 1:
#: 0.96 MB), metrics.json (1.2 KB), and the animation's frames when asked for (:data:`GIF_FRAME`)
END_RESERVE = 2_000_000
GIF_FRAME = 200_000
#: the recorder's estimate is the size of a row of the values of the moment, with this margin
ROW_MARGIN = 1.25
#: checks of the free space between two new estimates of a row
ESTIMATE_EVERY = 8
#: bytes held for metrics.json (Case 1's: 1.2 KB) from the start of a run (:class:`Room`)
ROOM = 65536
_PNG_END = b"IEND\xaeB`\x82"


def is_no_space(error: BaseException) -> bool:
    """True for an error of a full disk (``errno.ENOSPC``; an OSError or a worker's error)."""
    return getattr(error, "errno", None) == errno.ENOSPC


def no_space(path: str | Path, what: str) -> str:
    """The one-line message of an output that met a full disk: ``no space left on device (PATH): what``."""
    return f"no space left on device ({path}): {what}"


def remove_cut_figures(out_dir: Path) -> list[str]:
    """Remove the PNG files of ``out_dir`` that a full disk cut short (no PNG end chunk); their names."""
    cut = []
    for png in sorted(out_dir.glob("*.png")):
        try:
            with open(png, "rb") as file:
                file.seek(max(0, png.stat().st_size - len(_PNG_END)))
                whole = file.read() == _PNG_END
        except OSError:
            whole = False
        if not whole:
            png.unlink(missing_ok=True)
            cut.append(png.name)
    return cut


class FieldGuard:
    """Observer that stops the Plume FMU's snapshot file when the disk runs low (module docstring).

    Parameters
    ----------
    field_file : Path
        The snapshot file the Plume FMU writes (opened by it in this process).
    system : System
        The run's system: its recorded signals, steps and record decimation.
    copies : int
        Copies of each frame on the disk while the run goes on (2: ``plume_field.nc`` is written
        beside ``plume_field.bin``).
    reserve : int
        Bytes kept for what is written after the loop (:data:`END_RESERVE`).
    """

    def __init__(self, field_file: Path, system, copies: int = 2, reserve: int = END_RESERVE):
        self.field_file, self.copies, self.reserve = Path(field_file), copies, reserve
        self.names = [f"{c}.{v}" for c, v in system.recorded()]
        self.n_steps, self.decimation = system.n_steps, system.record_decimation
        self.start, self.interval = system.start, float(system.scenario.get("snapshot_interval", 1.0))
        #: the longest step a component takes at once: a frame written within it is checked before
        self.ahead = system.step * max((spec.decimation for spec in system.components.values()), default=1)
        self.frame_bytes = 0
        self.row_bytes = 0.0  # the largest estimate of a record's bytes in results.nc and results.csv
        self.note: str | None = None
        self.stopped_at: float | None = None
        self._index: np.ndarray | None = None
        self._checks = 0
        folder = self.field_file.parent
        self._folder, self._raw, self._netcdf = str(folder), str(self.field_file), str(folder / FIELD_NETCDF)
        self._results = (str(folder / NETCDF_NAME), str(folder / CSV_NAME))

    def on_start(self, master) -> None:
        self.frame_bytes = _frame_bytes(self.field_file)
        if self.frame_bytes:
            self._index = master.signal_index(self.names)
            self.on_step(master.time, 0, master)

    def on_step(self, t: float, k: int, master) -> None:
        if self._index is None or self.stopped_at is not None:
            return
        if k and math.floor((t + self.ahead - self.start) / self.interval + 1e-9) == math.floor(
            (t - self.start) / self.interval + 1e-9
        ):
            return  # no frame is due before the next check
        if self._checks % ESTIMATE_EVERY == 0:  # formatting a row of Case 1 takes about 0.4 ms
            row = master.values[self._index][np.newaxis]
            csv = len(csv_rows(np.column_stack([[t], row]))) if len(self._index) else 0
            self.row_bytes = max(self.row_bytes, ROW_MARGIN * (csv + 8 * (len(self._index) + 1)))
        self._checks += 1
        on_disk = _size(self._results[0]) + _size(self._results[1])
        results = max(0.0, (self.n_steps // self.decimation + 1) * self.row_bytes - on_disk)  # to come
        need = results + self.reserve + self.copies * self.frame_bytes
        if self.copies > 1:  # the frames plume_field.nc has yet to take (its writer follows the run)
            need += max(0, _size(self._raw) - _size(self._netcdf))
        free = free_bytes(self._folder)
        if free < need:
            self._stop(t, free, results)

    def on_end(self, master) -> None:
        pass

    def _stop(self, t: float, free: int, results: float) -> None:
        self.stopped_at = t
        where = self.field_file.parent
        if not _silence(self.field_file):
            self.note = None  # the FMU's file cannot be reached: its own write error will tell
            return
        self.note = (
            f"the plume field stops at t = {t:.6g} s: {free / 1e6:.3g} MB are left on the disk of {where}, "
            f"kept for the results ({results / 1e6:.3g} MB to come), the metrics and the figures"
        )


def _size(path: str) -> int:
    try:
        return os.stat(path).st_size
    except OSError:
        return 0


class Room:
    """A file that holds room on the disk for a small output written last (``metrics.json``):
    :meth:`take` creates it (``size`` bytes, nothing if the disk is full already), :meth:`release`
    removes it just before that output is written. A killed run's room is a file of the run, removed
    by the next run into the folder (:func:`~plumecosim.runtime.outdir.claim`)."""

    def __init__(self, path: Path, size: int = ROOM):
        self.path, self.size = Path(path), size

    def take(self) -> None:
        try:
            with open(self.path, "wb") as file:
                file.write(bytes(self.size))
        except OSError:
            self.release()

    def release(self) -> None:
        try:
            self.path.unlink(missing_ok=True)
        except OSError:
            pass


def _frame_bytes(field_file: Path) -> int:
    """Bytes of one frame of the snapshot file (0 if it has no whole header)."""
    try:
        with open(field_file, "rb") as file:
            header = np.frombuffer(file.read(HEADER_DTYPE.itemsize), HEADER_DTYPE)
    except (OSError, ValueError):
        return 0
    if len(header) != 1 or header[0]["magic"] != SNAPSHOT_MAGIC:
        return 0
    return 8 * (1 + int(header[0]["nx"]) * int(header[0]["ny"]))


def _silence(path: Path) -> bool:
    """Send the writes of this process to ``path`` to ``/dev/null`` from now on (the FMU keeps its
    file open and writes on; the file keeps the frames written before); False if no descriptor of
    this process writes to it (not Linux, or the file is written elsewhere)."""
    target, found = os.path.realpath(path), False
    try:
        descriptors = os.listdir("/proc/self/fd")
    except OSError:
        return False
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        for name in descriptors:
            fd = int(name)
            try:
                if os.readlink(f"/proc/self/fd/{fd}") != target:
                    continue
                flags = int(Path(f"/proc/self/fdinfo/{fd}").read_text().split("flags:")[1].split()[0], 8)
            except (OSError, IndexError, ValueError):
                continue
            if flags & os.O_ACCMODE != os.O_RDONLY:
                os.dup2(null, fd)
                found = True
    finally:
        os.close(null)
    return found
