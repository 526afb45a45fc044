"""Recording: preallocated buffers written incrementally to CSV and netCDF, and the run's result.

The :class:`Recorder` is an observer of the master. Every ``decimation``-th step it copies the
recorded signals (one fancy-index gather from the master's value array) into a preallocated
buffer; every ``flush_every`` records it hands a copy of the new block to a background writer
thread, so the stepping loop never waits for the disk. The writer appends the blocks to
``results.csv`` (time first, exact FMI names ``comp.var`` as headers, as the FMI Cross-Check asks)
and to ``results.nc`` (netCDF, an unlimited ``time`` dimension, units from the model descriptions,
run metadata as attributes) and syncs both, so a run killed half-way leaves readable files. The
netCDF file uses the classic 64-bit-offset format, whose record count is rewritten at each sync:
a killed run's file opens with the records synced so far. The netCDF library is not thread-safe:
after :meth:`Recorder.on_start` only the writer thread touches the file."""

from __future__ import annotations

import math
import platform
import queue
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from plumecosim.runtime.observers import MasterView

CSV_NAME = "results.csv"
NETCDF_NAME = "results.nc"
CSV_CHUNK_ROWS = 32  # rows formatted per call while holding the GIL


@dataclass
class RunResult:
    """What a run returns.

    Attributes
    ----------
    status : str
        ``"ok"``, ``"terminated"`` (a component ended the run legally before the stop time) or
        ``"failed"``.
    error : str or None
        One-line message of the failure (component, variable, time), or None.
    time : numpy.ndarray
        Recorded communication points, s.
    signals : numpy.ndarray
        Structured array, one field per recorded signal (``"comp.var"``), one row per time.
    units : dict
        Unit of each recorded signal.
    csv_path, netcdf_path : Path or None
        The written files (None when the run had no output folder).
    extra_paths : list of Path
        Files of the components' extra datasets.
    wall_time : float
        Wall-clock duration of the run, s.
    steps : int
        Base macro steps completed.
    parameters : dict
        Value of every numeric parameter of the run (``"comp.param"``).
    note : str or None
        Which component ended a ``"terminated"`` run, and when.
    """

    status: str
    error: str | None
    time: np.ndarray
    signals: np.ndarray
    units: dict[str, str]
    csv_path: Path | None = None
    netcdf_path: Path | None = None
    extra_paths: list[Path] = field(default_factory=list)
    wall_time: float = 0.0
    steps: int = 0
    parameters: dict[str, float] = field(default_factory=dict)
    note: str | None = None

    @property
    def ok(self) -> bool:
        """True if the run reached its stop time or was ended legally by a component."""
        return self.status in ("ok", "terminated")

    def __getitem__(self, name: str) -> np.ndarray:
        """The recorded values of signal ``name`` (``"comp.var"``)."""
        return self.signals[name]

    def to_dataset(self):
        """The recorded signals as an ``xarray.Dataset`` with a ``time`` coordinate."""
        import xarray as xr

        data = {
            n: ("time", self.signals[n], {"units": self.units.get(n, "1")}) for n in self.signals.dtype.names
        }
        return xr.Dataset(
            data,
            coords={"time": ("time", self.time, {"units": "s"})},
            attrs={"status": self.status, "error": self.error or ""},
        )


class Recorder:
    """Observer that records signals into preallocated buffers; a background thread writes the files.

    The stepping loop only copies a row into the buffer (:meth:`on_step`) and, every
    ``flush_every`` records, hands a copy of the new block to a queue (:meth:`flush`). One writer
    thread, the only user of the files after :meth:`on_start`, appends each block to
    ``results.csv`` and ``results.nc`` and syncs both; :meth:`on_end` hands over the rest, has the
    writer write the run's status attributes and close the files, and waits for it. A write that
    fails stops the writing (the records stay in memory) and makes the run ``"failed"``, its error
    naming the file: see :meth:`result`.

    Parameters
    ----------
    names : list of str
        Signal names, ``"comp.var"``.
    units : list of str
        Their units.
    n_steps : int
        Base steps of the run (sizes the buffer).
    decimation : int
        Record every ``decimation``-th base step (and the start).
    out_dir : Path or None
        Folder for ``results.csv`` and ``results.nc``; None keeps the results in memory only.
    flush_every : int
        Records between hand-overs to the writer.
    metadata : dict
        Run metadata written as netCDF global attributes (strings or numbers).
    parameters : dict
        ``{"comp.param": (value, unit)}``, written once as scalar netCDF variables and returned in
        :attr:`RunResult.parameters`.
    """

    def __init__(
        self,
        names: list[str],
        units: list[str],
        n_steps: int,
        decimation: int = 1,
        out_dir: Path | None = None,
        flush_every: int = 1000,
        metadata: dict[str, Any] | None = None,
        parameters: dict[str, tuple[float, str]] | None = None,
    ):
        self.names = names
        self.parameters = dict(parameters or {})
        self.units = units
        self.decimation = decimation
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.flush_every = flush_every
        self.metadata = dict(metadata or {})
        n_records = n_steps // decimation + 1
        self.time = np.zeros(n_records)
        self.data = np.zeros((n_records, len(names)))
        self.count = 0
        self.queued = 0  # records handed to the writer
        self.write_error: str | None = None  # set by the writer thread when a write fails
        self.index: np.ndarray | None = None  # positions of the signals in the master's value array
        self._csv = None
        self._nc = None
        self._blocks: queue.SimpleQueue = queue.SimpleQueue()
        self._writer: threading.Thread | None = None

    @property
    def csv_path(self) -> Path | None:
        return self.out_dir / CSV_NAME if self.out_dir is not None else None

    @property
    def netcdf_path(self) -> Path | None:
        return self.out_dir / NETCDF_NAME if self.out_dir is not None else None

    def on_start(self, master: MasterView) -> None:
        """Open the files, write headers, start the writer and record the initial values."""
        self.index = master.signal_index(self.names)
        if self.out_dir is not None:
            import netCDF4

            self.out_dir.mkdir(parents=True, exist_ok=True)
            self._csv = open(self.csv_path, "w", newline="")  # noqa: SIM115 (closed by the writer)
            self._csv.write(",".join(["time", *(f'"{n}"' if "," in n else n for n in self.names)]) + "\n")
            self._csv.flush()
            nc = netCDF4.Dataset(self.netcdf_path, "w", format="NETCDF3_64BIT_OFFSET")
            nc.createDimension("time", None)
            t = nc.createVariable("time", "f8", ("time",))
            t.units = "s"
            for name, unit in zip(self.names, self.units, strict=True):
                v = nc.createVariable(name, "f8", ("time",))
                v.units = unit
            for name, (value, unit) in self.parameters.items():
                if name not in self.names:
                    p = nc.createVariable(name, "f8", ())
                    p.units = unit
                    p.assignValue(value)
            for key, value in self.metadata.items():
                setattr(nc, key, value)
            nc.sync()
            self._nc = nc
            self._writer = threading.Thread(
                target=self._write_blocks, name="plumecosim-recorder", daemon=True
            )
            self._writer.start()
        self.on_step(master.time, 0, master)

    def on_step(self, t: float, k: int, master: MasterView) -> None:
        """Record step ``k`` if it is due; hand a block to the writer every ``flush_every`` records."""
        if k % self.decimation:
            return
        i = self.count
        self.time[i] = t
        self.data[i] = master.values[self.index]
        self.count = i + 1
        if self.count - self.queued >= self.flush_every:
            self.flush()

    def flush(self) -> None:
        """Hand a copy of the records not yet handed over to the writer thread (returns at once)."""
        if self._writer is None or self.count == self.queued:
            return
        a, b = self.queued, self.count
        self._blocks.put((a, self.time[a:b].copy(), self.data[a:b].copy()))
        self.queued = b

    def on_end(self, master: MasterView) -> None:
        """Hand over the rest; wait for the writer to write it, the status attributes, and close (also
        called when the run failed)."""
        if self._writer is None:
            return
        self.flush()
        self._blocks.put(_Close(master.status, master.error, master.wall_time))
        self._writer.join()
        self._writer = None

    def result(self, status: str, error: str | None, wall_time: float, steps: int) -> RunResult:
        """The :class:`RunResult` of what was recorded; ``"failed"`` if a file could not be written."""
        status, error = _with_write_error(status, error, self.write_error)
        dtype = np.dtype([(n, "f8") for n in self.names])
        signals = np.zeros(self.count, dtype=dtype)
        for j, name in enumerate(self.names):
            signals[name] = self.data[: self.count, j]
        return RunResult(
            status,
            error,
            self.time[: self.count].copy(),
            signals,
            dict(zip(self.names, self.units, strict=True)),
            self.csv_path,
            self.netcdf_path,
            [],
            wall_time,
            steps,
            {name: value for name, (value, _) in self.parameters.items()},
        )

    def _write_blocks(self) -> None:
        """The writer thread: append every queued block to both files until the close request."""
        while True:
            item = self._blocks.get()
            if isinstance(item, _Close):
                self._close(item)
                return
            start, time, data = item
            if self.write_error is None:
                path = self.csv_path
                try:
                    self._write_csv(time, data)
                    path = self.netcdf_path
                    self._write_netcdf(start, time, data)
                except Exception as error:  # reported in the run's result, see result()
                    self.write_error = _describe(error, path, float(time[0]))

    def _write_csv(self, time: np.ndarray, data: np.ndarray) -> None:
        block = np.column_stack([time, data])
        row = ",".join(["%.17g"] * block.shape[1]) + "\n"
        for a in range(0, len(block), CSV_CHUNK_ROWS):  # the loop thread may take the GIL in between
            rows = block[a : a + CSV_CHUNK_ROWS]
            self._csv.write((row * len(rows)) % tuple(rows.ravel().tolist()))
        self._csv.flush()

    def _write_netcdf(self, start: int, time: np.ndarray, data: np.ndarray) -> None:
        end = start + len(time)
        self._nc["time"][start:end] = time
        columns = np.ascontiguousarray(data.T)  # one contiguous write per variable
        for name, column in zip(self.names, columns, strict=True):
            self._nc[name][start:end] = column
        self._nc.sync()

    def _close(self, close: _Close) -> None:
        """Write the run's status attributes and close both files (in the writer thread)."""
        status, error = _with_write_error(close.status, close.error, self.write_error)

        def close_netcdf() -> None:
            self._nc.status = status
            self._nc.error = error or ""
            self._nc.wall_time = close.wall_time
            self._nc.close()

        for path, finish in ((self.netcdf_path, close_netcdf), (self.csv_path, self._csv.close)):
            try:
                finish()
            except Exception as failure:  # reported in the run's result, see result()
                if self.write_error is None:
                    self.write_error = _describe(failure, path, math.nan)


@dataclass
class _Close:
    """The request to the writer thread to finish: the run's status attributes."""

    status: str
    error: str | None
    wall_time: float


def _describe(error: Exception, path: Path, t: float) -> str:
    """One-line message of a failed write of ``path`` (``t``: time of the first record of the block)."""
    at = f" (records from t = {t:.9g} s on)" if math.isfinite(t) else ""
    text = " ".join(str(error).split())
    return (
        f"recorder: writing {path} failed{at}: {type(error).__name__}: {text}; the records are kept in memory"
    )


def _with_write_error(status: str, error: str | None, write_error: str | None) -> tuple[str, str | None]:
    """The run's status and error, made ``"failed"`` by the writer's error if there was one."""
    if write_error is None:
        return status, error
    return "failed", write_error if error is None else f"{error}; {write_error}"


def run_metadata(
    system_text: str, parameters: dict[str, dict[str, Any]], seed: int | None = None
) -> dict[str, Any]:
    """Global attributes describing a run: system file text, parameters, versions, seed."""
    import fmpy
    import netCDF4

    from plumecosim import __version__

    return {
        "title": "plumecosim run",
        "system_file": system_text,
        "parameters": repr(parameters),
        "plumecosim_version": __version__,
        "fmpy_version": fmpy.__version__,
        "numpy_version": np.__version__,
        "netcdf4_version": netCDF4.__version__,
        "python_version": platform.python_version(),
        "seed": -1 if seed is None else seed,
    }
