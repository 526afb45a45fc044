"""Recording: preallocated buffers written incrementally to CSV and netCDF, and the run's result.

The :class:`Recorder` is an observer of the master. Every ``decimation``-th step it copies the
recorded signals (one fancy-index gather from the master's value array) into a preallocated
buffer; every ``flush_every`` records it hands a copy of the new block to a background writer
thread, so the stepping loop never waits for the disk. The writer appends the blocks to
``results.nc`` (and to ``results.csv`` when asked) and flushes, so a run killed half-way leaves
readable files.

``results.csv`` follows the CSV rules of the FMI Cross-Check (appendix B): comma separated, time in
the first column, the header's names quoted with double quotes, numbers as C floating-point
literals (17 significant digits), no units line. Its names are the FMI names with the component
in front (``"usv.x"``, ``"plume.c[1]"``), so it is not a Cross-Check file of one FMU, and it may
be larger than the 1 MB the Cross-Check allows.

``results.nc`` follows CF-1.8 (``Conventions``, ``title``, ``history``, ``source``): a ``time``
coordinate (:data:`TIME_ATTRIBUTES`) whose values are the exact tick times ``t0 + k*h`` in
seconds, computed from the integer tick ``k``. CF wants a reference date in a time unit; a
co-simulation has none, so the date is a nominal one (:data:`NOMINAL_EPOCH`). xarray turns
such a coordinate into dates: open with ``decode_times=False`` (as :func:`open_results` does)
to get seconds, and ``ds.sel(time=12.3)`` finds the record at 12.3 s;
one variable per signal, named by :func:`cf_name` (``usv.x`` -> ``usv_x``) with the FMI name in its
``fmi_name`` attribute, the model description as ``long_name`` and the unit in UDUNITS spelling
(:func:`udunits`); an FMI array ``comp.var[1..4]`` (one value per fluorometer) is one variable
over a ``sensor`` dimension, any other array ``comp.var[1..n]`` one over its own dimension
``comp_var_index``. Integer and Boolean signals are integers (``int``): a Boolean's
``flag_values`` are 0 1 (``false true``), an Integer described as codes (``"0 track, 1 search,
..."``) gets them from its description (:func:`flags_of`). The numeric parameters are scalar (or
array) variables, the run metadata global attributes (the parameters also as JSON). The file uses
the classic 64-bit-offset format, written by :mod:`plumecosim.runtime.classic_records`: each block
in one write, then the record count, so a killed run's file opens with the blocks written so far;
the status attributes come at the end."""

from __future__ import annotations

import errno
import math
import os
import platform
import queue
import re
import threading
from dataclasses import dataclass, field
from datetime import UTC, datetime
from fractions import Fraction
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from plumecosim.runtime import json_output
from plumecosim.runtime.classic_records import ClassicFile, Variable

if TYPE_CHECKING:
    from plumecosim.runtime.observers import MasterView

CSV_NAME = "results.csv"
NETCDF_NAME = "results.nc"
CSV_CHUNK_ROWS = 32  # rows formatted per call while holding the GIL
RETRY_PARTS = 16  # a block a full disk refused is tried again in this many parts (see _in_parts)
NOMINAL_EPOCH = "2000-01-01 00:00:00"
#: the time coordinate's attributes in every netCDF file plumecosim writes
TIME_ATTRIBUTES = {
    "standard_name": "time",
    "long_name": f"simulation time (seconds of the co-simulation; the date {NOMINAL_EPOCH} is nominal)",
    "units": f"seconds since {NOMINAL_EPOCH}",
    "calendar": "standard",
    "axis": "T",
}
SENSOR_DIMENSION = "sensor"  # an FMI array [1..4]: one value per fluorometer of the vessel
N_SENSORS = 4
#: FMI units that UDUNITS does not know: the UDUNITS unit and what the long name adds
UDUNITS_OF = {"rev/s": ("s-1", "revolutions per second")}
_ELEMENT = re.compile(r"^(.*)\[(\d+)\]$")


def cf_name(fmi_name: str) -> str:
    """The netCDF (CF) name of a signal: letters, digits and underscores only.

    Examples
    --------
    >>> cf_name("usv.x"), cf_name("controller.c_meas")
    ('usv_x', 'controller_c_meas')
    """
    return re.sub(r"[^A-Za-z0-9_]", "_", fmi_name)


def udunits(unit: str) -> tuple[str, str]:
    """``(UDUNITS unit, note for the long name)`` of an FMI unit (the note is "" when unchanged).

    Examples
    --------
    >>> udunits("rev/s"), udunits("m/s")
    (('s-1', 'revolutions per second'), ('m/s', ''))
    """
    return UDUNITS_OF.get(unit, (unit, ""))


@dataclass(frozen=True)
class NetcdfVariable:
    """One variable of ``results.nc``: its CF name, the FMI name, and the signal columns it holds
    (over its ``dimension`` for an FMI array: four over ``sensor`` for ``[1..4]``; else one)."""

    name: str
    fmi_name: str
    columns: tuple[int, ...]
    dimension: str | None = None

    @property
    def dimensions(self) -> tuple[str, ...]:
        return (self.dimension,) if self.dimension else ()


def flags_of(kind: str, description: str) -> dict[str, Any]:
    """CF flag attributes of a signal: a Boolean's (0 false, 1 true), or an Integer's whose
    description lists its codes from 0 (``"0 track, 1 search (...), 2 invalid input"``: track,
    search, invalid); else none.

    Examples
    --------
    >>> flags_of("Integer", "0 fresh, 1 held (stale), 2 lost")
    {'flag_values': [0, 1, 2], 'flag_meanings': 'fresh held lost'}
    >>> flags_of("Integer", "ticks done")
    {}
    """
    if kind == "Boolean":
        return {"flag_values": [0, 1], "flag_meanings": "false true"}
    if kind not in ("Integer", "Enumeration"):
        return {}
    codes = re.findall(r"(?:^|, )(\d+) ([A-Za-z][\w-]*)", description)
    values = [int(code) for code, _ in codes]
    if len(values) < 2 or values != list(range(len(values))):
        return {}
    return {"flag_values": values, "flag_meanings": " ".join(word for _, word in codes)}


def netcdf_layout(names: list[str]) -> list[NetcdfVariable]:
    """The netCDF variables of the signals ``names``: each complete array ``comp.var[1..n]`` (n >= 2)
    becomes one variable, over ``sensor`` for n = 4, else over ``comp_var_index``; any other name
    one scalar variable.

    Examples
    --------
    >>> layout = netcdf_layout(["a.x", "a.c[1]", "a.c[2]", "a.c[3]", "a.c[4]"])
    >>> [(v.name, v.columns, v.dimension) for v in layout]
    [('a_x', (0,), None), ('a_c', (1, 2, 3, 4), 'sensor')]
    >>> [(v.name, v.dimension) for v in netcdf_layout(["a.s[1]", "a.s[2]"])]
    [('a_s', 'a_s_index')]
    >>> [v.name for v in netcdf_layout(["a.c[1]", "a.c[3]"])]  # not 1..n
    ['a_c_1_', 'a_c_3_']
    """
    elements: dict[str, dict[int, int]] = {}
    for j, name in enumerate(names):
        match = _ELEMENT.match(name)
        if match:
            elements.setdefault(match[1], {})[int(match[2])] = j
    arrays = {
        base
        for base, found in elements.items()
        if len(found) >= 2 and sorted(found) == list(range(1, len(found) + 1))
    }
    layout, done = [], set()
    for j, name in enumerate(names):
        match = _ELEMENT.match(name)
        if match and match[1] in arrays:
            if match[1] not in done:
                done.add(match[1])
                n = len(elements[match[1]])
                columns = tuple(elements[match[1]][i] for i in range(1, n + 1))
                dimension = SENSOR_DIMENSION if n == N_SENSORS else f"{cf_name(match[1])}_index"
                layout.append(NetcdfVariable(cf_name(match[1]), match[1], columns, dimension))
        else:
            layout.append(NetcdfVariable(cf_name(name), name, (j,)))
    seen: dict[str, str] = {}
    for v in layout:
        if seen.setdefault(v.name, v.fmi_name) != v.fmi_name:
            raise ValueError(f"signals {seen[v.name]} and {v.fmi_name} have the same netCDF name {v.name}")
    return layout


def csv_rows(rows: np.ndarray) -> str:
    """The CSV lines of ``rows``, each number as ``%.17g``; a column whose bits are the same in every
    row (a parameter, a held input: about half of Case 1's) is formatted once."""
    bits = rows.view(np.uint64)
    same = (bits == bits[:1]).all(axis=0)
    cells = [f"{x:.17g}" if constant else "%.17g" for x, constant in zip(rows[0].tolist(), same, strict=True)]
    return (",".join(cells) + "\n") * len(rows) % tuple(rows[:, ~same].ravel().tolist())


def open_results(path: str | Path):
    """``results.nc`` (or ``plume_field.nc``) as an ``xarray.Dataset`` with ``time`` in seconds."""
    import xarray as xr

    return xr.open_dataset(path, decode_times=False)


def signals_from_netcdf(path: str | Path, names: set[str] | None = None) -> dict[str, np.ndarray]:
    """Every recorded signal of ``results.nc`` by its FMI name (``"plume.c[1]"``), plus ``"time"``;
    with ``names``, only the signals named there (an array by its name, ``"sensor.c_meas"``, or by
    an element)."""
    import netCDF4

    signals = {}
    wanted = None if names is None else {n.partition("[")[0] for n in names}
    with netCDF4.Dataset(path) as nc:
        signals["time"] = np.asarray(nc["time"][:])
        for variable in nc.variables.values():
            if "time" not in variable.dimensions or variable.name == "time":
                continue
            if wanted is not None and variable.fmi_name not in wanted:
                continue
            values = np.ma.filled(variable[:].astype("f8"), np.nan)
            if len(variable.dimensions) == 2:  # an array over its dimension
                for i in range(values.shape[1]):
                    signals[f"{variable.fmi_name}[{i + 1}]"] = values[:, i]
            else:
                signals[variable.fmi_name] = values
    return signals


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
    thread, the only user of the files after :meth:`on_start`, creates ``results.nc``, appends each
    block to ``results.nc``, then to ``results.csv`` (the most valuable first); :meth:`on_end` hands over
    the rest, has the writer write the run's status attributes and close the files, and waits for it.
    A write that fails makes the run ``"failed"``, its error naming the file and what it keeps (on a
    full disk: ``no space left on device (PATH): ...``; see :meth:`result`): a failed ``results.nc``
    stops the writing and keeps the records counted before, a failed ``results.csv`` is cut back to
    its last whole row and stops while ``results.nc`` goes on (it never takes the room the rest of
    ``results.nc`` needs). A block a full disk refused is tried again in :data:`RETRY_PARTS` parts,
    so that a file keeps what fits. Every record stays in the returned
    :class:`RunResult`.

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
    descriptions : dict
        ``{"comp.var": description}``: the netCDF ``long_name`` of signals and parameters.
    start, step : float or None
        The run's start time and base step, s: record ``k`` is stamped with the exact tick time
        ``start + k*step`` computed in rational arithmetic from the decimal values (correctly
        rounded); None stamps the time the master passes.
    csv : bool
        Write ``results.csv`` too (else ``results.nc`` only).
    attributes : dict, optional
        ``{"comp.var": {name: value}}``: extra netCDF attributes of a signal's variable (an event
        flag's ``event_time``, ``event_target``, ...).
    types : list of str, optional
        The signals' FMI types (``"Real"``, ``"Integer"``, ``"Boolean"``, ``"Enumeration"``):
        integers in ``results.nc`` but Real, with :func:`flags_of`; None: all Real.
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
        descriptions: dict[str, str] | None = None,
        start: float | None = None,
        step: float | None = None,
        csv: bool = False,
        attributes: dict[str, dict[str, Any]] | None = None,
        types: list[str] | None = None,
    ):
        self.csv = csv
        self.types = list(types) if types is not None else ["Real"] * len(names)
        self.attributes = dict(attributes or {})
        self.names = names
        self.descriptions = dict(descriptions or {})
        self._ticks = None if start is None or step is None else _tick_clock(start, step)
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
        self.write_error: str | None = None  # set by the writer thread when results.nc cannot be written
        self.csv_error: str | None = None  # set by the writer thread when results.csv cannot be written
        self._csv_rows = 0  # whole rows in results.csv
        self.index: np.ndarray | None = None  # positions of the signals in the master's value array
        self._csv: _CsvFile | None = None
        self._nc: ClassicFile | None = None
        self._blocks: queue.SimpleQueue = queue.SimpleQueue()
        self._writer: threading.Thread | None = None

    @property
    def csv_path(self) -> Path | None:
        return self.out_dir / CSV_NAME if self.out_dir is not None and self.csv else None

    @property
    def netcdf_path(self) -> Path | None:
        return self.out_dir / NETCDF_NAME if self.out_dir is not None else None

    def on_start(self, master: MasterView) -> None:
        """Open the files, write headers, start the writer and record the initial values."""
        self.index = master.signal_index(self.names)
        if self.out_dir is not None:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            if self.csv:
                try:
                    self._csv = _CsvFile(self.csv_path)
                    self._csv.append(",".join(f'"{n}"' for n in ["time", *self.names]) + "\n")
                except OSError as error:  # reported in the run's result, see result()
                    self.csv_error = _describe(error, self.csv_path, math.nan, f"{CSV_NAME} has no header")
                    if self._csv is not None:
                        self._csv.cut_to_mark()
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
        tick = t if self._ticks is None else self._ticks(k)
        # the exact decimal tick; a run ended early (fmi2Terminated) records its own last time
        self.time[i] = tick if abs(tick - t) <= 1e-9 * max(1.0, abs(t)) else t
        master.values.take(self.index, out=self.data[i])  # one copy, no temporary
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
        status, error = _with_write_error(status, error, self._write_errors())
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
        """The writer thread: create ``results.nc``, then append every queued block to both files until
        the close request."""
        try:
            self._nc = self._create_netcdf()
        except Exception as error:  # reported in the run's result, see result()
            self.write_error = _describe(error, self.netcdf_path, math.nan, f"{NETCDF_NAME} is not created")
        while True:
            item = self._blocks.get()
            if isinstance(item, _Close):
                self._close(item)
                return
            start, time, data = item
            # the most valuable first: results.nc, then results.csv (a failed CSV leaves results.nc going)
            if self._nc is not None and self.write_error is None:
                try:
                    _in_parts(partial(self._write_netcdf_part, start, time, data), len(time))
                except Exception as error:  # reported in the run's result, see result()
                    t = float(self.time[self._nc.count]) if self._nc.count < self.count else float(time[0])
                    self.write_error = _describe(error, self.netcdf_path, t, self._nc_kept())
            if self._csv is not None and self.csv_error is None and self.write_error is None:
                try:
                    _in_parts(partial(self._write_csv_part, time, data), len(time))
                except Exception as error:  # reported in the run's result, see result()
                    t = float(self.time[self._csv_rows]) if self._csv_rows < self.count else float(time[0])
                    self.csv_error = _describe(error, self.csv_path, t, self._csv_kept())

    def _write_netcdf_part(self, start: int, time: np.ndarray, data: np.ndarray, a: int, b: int) -> None:
        self._write_netcdf(start + a, time[a:b], data[a:b])

    def _write_csv_part(self, time: np.ndarray, data: np.ndarray, a: int, b: int) -> None:
        self._write_csv(time[a:b], data[a:b])

    def _write_csv(self, time: np.ndarray, data: np.ndarray) -> None:
        """Append a block of rows; a failed write cuts the file back to its last whole row. The rows
        never take the room the rest of ``results.nc`` needs: the CSV meets a full disk first."""
        block = np.column_stack([time, data])
        self._csv.mark()
        try:
            for a in range(0, len(block), CSV_CHUNK_ROWS):  # the loop thread may take the GIL in between
                text = csv_rows(block[a : a + CSV_CHUNK_ROWS])
                if self._nc is not None and _free_bytes(self.csv_path) - len(text) < self._netcdf_to_come():
                    raise OSError(errno.ENOSPC, f"{os.strerror(errno.ENOSPC)} (kept for {NETCDF_NAME})")
                self._csv.append(text)
        except OSError:
            self._csv.cut_to_mark()
            raise
        self._csv_rows += len(block)

    def _netcdf_to_come(self) -> int:
        """Bytes the records not yet in ``results.nc`` will take (every record of the run)."""
        return (len(self.time) - self._nc.count) * self._nc.record_size

    def _nc_kept(self) -> str:
        """What ``results.nc`` keeps after a failed write."""
        count = self._nc.count if self._nc is not None else 0
        if count == 0:
            return f"{NETCDF_NAME} holds no record"
        return f"{NETCDF_NAME} keeps its {count} records to t = {self.time[count - 1]:.9g} s"

    def _csv_kept(self) -> str:
        """What ``results.csv`` keeps after a failed write."""
        if self._csv_rows == 0:
            kept = f"{CSV_NAME} holds its header only"
        else:
            last = self.time[self._csv_rows - 1]
            kept = f"{CSV_NAME} keeps its {self._csv_rows} whole rows to t = {last:.9g} s"
        return f"{kept}; {NETCDF_NAME} goes on"

    def _create_netcdf(self) -> ClassicFile:
        """Create ``results.nc`` (netCDF-3, no records yet)."""
        return ClassicFile(self.netcdf_path, *self._netcdf_content())

    def _netcdf_content(self) -> tuple[dict[str, int | None], dict[str, Any], list[Variable]]:
        """The dimensions, global attributes and variables of ``results.nc`` (CF-1.8): the time, the
        signals over it, the numeric parameters with their values."""
        units = dict(zip(self.names, self.units, strict=True))
        parameters = {n: value for n, value in self.parameters.items() if n not in units}
        self._layout = netcdf_layout(self.names)
        names = list(parameters)
        parameter_layout = netcdf_layout(names)
        dimensions: dict[str, int | None] = {"time": None}
        variables = [Variable("time", ("time",), "f8", TIME_ATTRIBUTES)]
        for v in [*self._layout, *parameter_layout]:
            if v.dimension and v.dimension not in dimensions:  # each array's index, a coordinate
                dimensions[v.dimension] = len(v.columns)
                what = "fluorometer number" if v.dimension == SENSOR_DIMENSION else f"element of {v.fmi_name}"
                coordinate = {"long_name": f"{what} (the index of the FMI array)"}
                index = np.arange(1, len(v.columns) + 1)
                variables.append(Variable(v.dimension, (v.dimension,), "i4", coordinate, index))
        for variable in self._layout:
            unit = units[self.names[variable.columns[0]]]
            kind = self.types[variable.columns[0]]
            variables.append(self._variable(variable, ("time", *variable.dimensions), unit, None, kind))
        for variable in parameter_layout:
            unit = parameters[names[variable.columns[0]]][1]
            values = np.array([float(parameters[names[j]][0]) for j in variable.columns])
            variables.append(
                self._variable(
                    variable, variable.dimensions, unit, values if variable.dimensions else values[0]
                )
            )
        return dimensions, {"Conventions": "CF-1.8", **self.metadata}, variables

    def _variable(
        self,
        variable: NetcdfVariable,
        dimensions: tuple[str, ...],
        unit: str,
        values: np.ndarray | None,
        kind: str = "Real",
    ) -> Variable:
        element = variable.fmi_name + ("[1]" if variable.dimensions else "")
        unit, note = udunits(unit)
        description = self.descriptions.get(element) or ""
        long_name = description or variable.fmi_name
        flags = flags_of(kind, description)
        attributes = {
            "long_name": f"{long_name} ({note})" if note else long_name,
            **({} if flags else {"units": unit}),  # CF: flags have no units
            **flags,
            "fmi_name": variable.fmi_name,
            **({"fmi_type": kind} if kind != "Real" else {}),
            **self.attributes.get(variable.fmi_name, {}),
        }
        stored = "f8" if kind == "Real" or values is not None else "i4"
        return Variable(variable.name, dimensions, stored, attributes, values)

    def _write_netcdf(self, start: int, time: np.ndarray, data: np.ndarray) -> None:
        columns = {"time": time}
        for variable in self._layout:
            columns[variable.name] = (
                data[:, variable.columns] if variable.dimensions else data[:, variable.columns[0]]
            )
        self._nc.append(start, columns)

    def _close(self, close: _Close) -> None:
        """Write the run's status attributes and close both files (in the writer thread)."""
        status, error = _with_write_error(close.status, close.error, self._write_errors())

        def close_netcdf() -> None:
            if self._nc is None:  # its creation failed: write_error says so
                return
            self._nc.finish({"status": status, "error": error or "", "wall_time": close.wall_time})

        try:
            close_netcdf()
        except Exception as failure:  # reported in the run's result, see result()
            if self.write_error is None:
                self.write_error = _describe(failure, self.netcdf_path, math.nan, "its status is not written")
        if self._csv is not None:
            self._csv.close()

    def _write_errors(self) -> str | None:
        """The writer's errors, results.nc's first; None if every write succeeded."""
        errors = [e for e in (self.write_error, self.csv_error) if e is not None]
        return "; ".join(errors) if errors else None


class _CsvFile:
    """``results.csv`` written through its file descriptor, without a buffer, so that a failed write
    (a full disk) can be cut back to the end of the last whole row (:meth:`cut_to_mark`)."""

    def __init__(self, path: Path):
        self.path = path
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self.size = 0
        self._mark = 0

    def append(self, text: str) -> None:
        data = memoryview(text.encode())
        while data:
            written = os.write(self._fd, data)
            self.size += written
            data = data[written:]

    def mark(self) -> None:
        self._mark = self.size

    def cut_to_mark(self) -> None:
        """Cut the file back to the size at :meth:`mark` (frees what the failed block took)."""
        try:
            os.ftruncate(self._fd, self._mark)
            os.lseek(self._fd, self._mark, os.SEEK_SET)
            self.size = self._mark
        except OSError:
            pass

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def _free_bytes(path: Path) -> int:
    """Bytes free on the file system of ``path`` (very many where it cannot be known)."""
    try:
        stat = os.statvfs(path)
    except OSError:
        return 1 << 62
    return stat.f_bavail * stat.f_frsize


def _in_parts(write, n: int) -> None:
    """``write(a, b)`` for rows ``[0, n)``: at once, and if that fails with a full disk (the
    write gave back what it took) in :data:`RETRY_PARTS` parts, so that a file keeps what fits."""
    try:
        write(0, n)
    except OSError as error:
        if error.errno not in (errno.ENOSPC, errno.EFBIG) or n < 2:
            raise
        part = -(-n // RETRY_PARTS)
        for a in range(0, n, part):
            write(a, min(n, a + part))


@dataclass
class _Close:
    """The request to the writer thread to finish: the run's status attributes."""

    status: str
    error: str | None
    wall_time: float


def _describe(error: Exception, path: Path, t: float, kept: str) -> str:
    """One-line message of a failed write of ``path`` (``t``: time of the first record of the block;
    ``kept``: what the files keep). A full disk reads ``no space left on device (PATH): ...``."""
    at = f" from t = {t:.9g} s on" if math.isfinite(t) else ""
    if isinstance(error, OSError) and error.errno == errno.ENOSPC:
        return f"no space left on device ({path}): recorder: the records{at} are not written; {kept}"
    text = " ".join(str(error).split())
    at = f" (records{at})" if at else ""
    return f"recorder: writing {path} failed{at}: {type(error).__name__}: {text}; {kept}"


def _with_write_error(status: str, error: str | None, write_error: str | None) -> tuple[str, str | None]:
    """The run's status and error, made ``"failed"`` by the writer's error if there was one."""
    if write_error is None:
        return status, error
    return "failed", write_error if error is None else f"{error}; {write_error}"


def _tick_clock(start: float, step: float):
    """``k -> start + k*step`` exactly: rational arithmetic on the decimal values, rounded once."""
    t0, h = Fraction(repr(start)), Fraction(repr(step))
    q = math.lcm(t0.denominator, h.denominator)
    a, b = int(t0 * q), int(h * q)
    return lambda k: (a + k * b) / q  # int / int: correctly rounded


def run_metadata(
    system_text: str,
    parameters: dict[str, dict[str, Any]],
    seed: int | None = None,
    system_path: Path | None = None,
) -> dict[str, Any]:
    """Global attributes describing a run (CF ``title``, ``history``, ``source``): system file
    text, parameters, versions, seed."""
    import fmpy

    from plumecosim import __version__

    now = datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    return {
        "title": "plumecosim run",
        "history": f"{now}: plumecosim {__version__} run {system_path or '(system in memory)'}",
        "source": f"plumecosim {__version__}: fixed-step co-simulation of FMI 2.0 Co-Simulation FMUs",
        "system_file": system_text,
        "parameters": json_output.dumps(parameters),
        "plumecosim_version": __version__,
        "fmpy_version": fmpy.__version__,
        "numpy_version": np.__version__,
        "python_version": platform.python_version(),
        "seed": -1 if seed is None else seed,
    }
