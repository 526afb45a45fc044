"""The Plume FMU's field snapshots: read them (numpy; an xarray Dataset on request), follow them as a
run writes them, and write them as ``plume_field.nc``.

The snapshot file (parameter ``snapshot_file`` of the Plume FMU) is little-endian binary:

* header, 40 bytes: magic ``b"PLUMESN1"`` (8 bytes), ``nx``, ``ny`` (int32), ``x0``, ``y0``, ``dx``
  (float64; ``x0``, ``y0`` are the centre of the south-west cell, all in m);
* then one frame per snapshot: the time (float64, s) followed by ``ny * nx`` float64 cell values
  (ppb), row by row from south to north, each row west to east (C order ``[y, x]``).

Frame times are the FMU's snapshot times rounded to the nanosecond: on the tick grid, so
``sel(time=12.0)`` works. A frame cut short by an interrupted run is left out.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from plumecosim.mission.metrics import Field
from plumecosim.runtime.results import TIME_ATTRIBUTES

SNAPSHOT_MAGIC = b"PLUMESN1"
# the local east-north plane of the scenario, in CF's terms
PLANE = {a: {"standard_name": f"projection_{a}_coordinate", "axis": a.upper()} for a in "xy"}
HEADER_DTYPE = np.dtype(
    [("magic", "S8"), ("nx", "<i4"), ("ny", "<i4"), ("x0", "<f8"), ("y0", "<f8"), ("dx", "<f8")]
)
C_ATTRIBUTES = {"units": "ppb", "long_name": "dye concentration"}
COORDINATE_ATTRIBUTES = {
    "y": {"units": "m", "long_name": "north of the origin (cell centre)", **PLANE["y"]},
    "x": {"units": "m", "long_name": "east of the origin (cell centre)", **PLANE["x"]},
}


#: a device with less free space than this is taken as full (a library that says only "HDF error")
FULL_BELOW = 1 << 20


def free_bytes(path: str | Path) -> int:
    """Bytes free to this user on the file system of ``path`` (``os.statvfs``)."""
    stat = os.statvfs(path)
    return stat.f_bavail * stat.f_frsize


class SnapshotFollower:
    """Reads a Plume snapshot file, which may still grow: :meth:`new_frames` returns the whole frames
    written since its last call. ``x``, ``y`` (cell centres, m) and ``dx`` are known once the header
    is there."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.x = self.y = None
        self.dx = float("nan")
        self._file = None
        self._frame: np.dtype | None = None
        self._offset = 0

    def new_frames(self, mapped: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """``(times, c[time, y, x])`` of the whole frames not returned before (none: empty arrays);
        ``mapped``: ``c`` maps the file (read-only, no copy) instead of being read into memory.

        Raises
        ------
        ValueError
            If the file is not a Plume snapshot file.
        """
        if self._file is None and not self._open():
            return np.zeros(0), np.zeros((0, 0, 0))
        n_frames = (os.fstat(self._file.fileno()).st_size - self._offset) // self._frame.itemsize
        if mapped and n_frames > 0:
            frames = np.memmap(self._file, self._frame, "r", self._offset, (n_frames,))
        else:
            frames = np.fromfile(self._file, self._frame, count=n_frames)
        self._offset += n_frames * self._frame.itemsize
        return np.round(frames["time"], 9), frames["c"]

    def _open(self) -> bool:
        """Open the file and read its header; False while it has no whole header yet."""
        try:
            file = open(self.path, "rb")  # noqa: SIM115 (kept open while the file grows; see close)
        except FileNotFoundError:
            return False
        header_bytes = file.read(HEADER_DTYPE.itemsize)
        if len(header_bytes) < HEADER_DTYPE.itemsize:
            file.close()
            return False
        header = np.frombuffer(header_bytes, HEADER_DTYPE, count=1)[0]
        if header["magic"] != SNAPSHOT_MAGIC:
            file.close()
            raise ValueError(
                f"{self.path}: magic {header['magic']!r} is not {SNAPSHOT_MAGIC!r}; not a Plume snapshot"
            )
        nx, ny, self.dx = int(header["nx"]), int(header["ny"]), float(header["dx"])
        self.x = float(header["x0"]) + self.dx * np.arange(nx)
        self.y = float(header["y0"]) + self.dx * np.arange(ny)
        self._frame = np.dtype([("time", "<f8"), ("c", "<f8", (ny, nx))])
        self._file, self._offset = file, HEADER_DTYPE.itemsize
        return True

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


def read_field(path: str | Path) -> tuple[Field, float]:
    """Read a Plume snapshot file: the :class:`~plumecosim.mission.metrics.Field` (its ``c`` maps the
    file, read-only) and the cell size ``dx`` (m).

    Raises
    ------
    ValueError
        If the file is not a Plume snapshot file (or is too short for its header).
    """
    follower = SnapshotFollower(path)
    try:
        time, c = follower.new_frames(mapped=True)
    finally:
        follower.close()
    if follower.x is None:
        size = Path(path).stat().st_size
        raise ValueError(f"{path}: {size} bytes is too short for a Plume snapshot header")
    return Field(time, follower.x, follower.y, c), follower.dx


def read_snapshots(path: str | Path):
    """Read a Plume snapshot file into an ``xarray.Dataset`` with variable ``c`` on ``(time, y, x)``.

    Parameters
    ----------
    path
        File written by the Plume FMU (its ``snapshot_file`` parameter).

    Returns
    -------
    xarray.Dataset
        ``c`` (ppb) with coordinates ``time`` (s), ``y`` and ``x`` (m, cell centres, ENU), as
        :func:`read_field` reads them.

    Raises
    ------
    ValueError
        If the file is not a Plume snapshot file.
    """
    import xarray as xr

    field, dx = read_field(path)
    return xr.Dataset(
        {"c": (("time", "y", "x"), field.c.copy(), dict(C_ATTRIBUTES))},
        coords={
            "time": ("time", field.time, {"units": "s", "long_name": "simulation time"}),
            "y": ("y", field.y, dict(COORDINATE_ATTRIBUTES["y"])),
            "x": ("x", field.x, dict(COORDINATE_ATTRIBUTES["x"])),
        },
        attrs={"dx": dx},
    )


FIELD_STEP = 2.0**-6
"""ppb: ``plume_field.nc``'s compact ``c`` holds multiples of it (:class:`FieldNetcdf`)."""
FIELD_PRECISIONS = ("compact", "exact")


def field_error_bound(c_max: float) -> float:
    """The largest |error| (ppb) of a compact ``c`` whose values are at most ``c_max`` (ppb): half a
    :data:`FIELD_STEP` (the rounding) plus float32's half unit in the last place at ``c_max``."""
    return FIELD_STEP / 2 + abs(c_max) * 2.0**-24


class FieldNetcdf:
    """``plume_field.nc`` written frame by frame: CF-1.8 netCDF-4, ``c`` one chunk per snapshot,
    coordinates without ``_FillValue``, ``time`` (unlimited) as in ``results.nc``
    (:data:`~plumecosim.runtime.results.TIME_ATTRIBUTES`).

    ``precision`` ``"compact"`` (the default): ``c`` rounded to multiples of :data:`FIELD_STEP` as
    float32, shuffled and zlib-compressed (level 1): Case 1's 60 s field is at most 5 MB instead of
    50 MB, each value within :func:`field_error_bound` of the Plume FMU's (the file's ``c`` says it
    in ``comment`` and ``error_bound_ppb``). ``"exact"``: float64 as the FMU wrote it, uncompressed."""

    def __init__(self, path: str | Path, x: np.ndarray, y: np.ndarray, dx: float, precision: str = "compact"):
        from datetime import UTC, datetime

        import netCDF4

        from plumecosim import __version__

        now = datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
        self.path = Path(path)
        self._nc = nc = netCDF4.Dataset(path, "w", format="NETCDF4")
        nc.setncatts(
            {
                "dx": dx,
                "Conventions": "CF-1.8",
                "title": "plumecosim run: dye concentration field of the Plume FMU",
                "source": f"plumecosim {__version__}: Plume FMU (models/plume), finite-volume "
                "advection-diffusion",
                "history": f"{now}: plumecosim {__version__} wrote the Plume FMU's snapshots",
            }
        )
        for name, size in (("time", None), ("y", len(y)), ("x", len(x))):
            nc.createDimension(name, size)
        if precision not in FIELD_PRECISIONS:
            raise ValueError(f"precision {precision!r}: expected one of {FIELD_PRECISIONS}")
        self.compact = precision == "compact"
        compression = {"zlib": True, "complevel": 1, "shuffle": True} if self.compact else {}
        self._c = nc.createVariable(
            "c", "f4" if self.compact else "f8", ("time", "y", "x"), chunksizes=(1, len(y), len(x)),
            fill_value=np.nan, **compression,
        )  # fmt: skip
        self._c.setncatts(C_ATTRIBUTES)
        self.c_max = 0.0
        self._time = nc.createVariable("time", "f8", ("time",), fill_value=False)
        self._time.setncatts(TIME_ATTRIBUTES)
        for name, values in (("y", y), ("x", x)):
            variable = nc.createVariable(name, "f8", (name,), fill_value=False)
            variable.setncatts(COORDINATE_ATTRIBUTES[name])
            variable[:] = values
        self.frames = 0

    def append(self, time: np.ndarray, c: np.ndarray) -> None:
        """Append frames: their ``time`` (s) and ``c[time, y, x]`` (ppb), written at once
        (not kept in the library's chunk cache until the file closes)."""
        a, b = self.frames, self.frames + len(time)
        if b > a:
            self._time[a:b] = time
            if self.compact:
                self.c_max = max(self.c_max, float(np.nanmax(np.abs(c), initial=0.0)))
                c = (np.round(np.asarray(c, dtype=np.float64) / FIELD_STEP) * FIELD_STEP).astype(np.float32)
            self._c[a:b] = c
            self._nc.sync()
            self.frames = b

    def close(self) -> None:
        """Close the file; a compact ``c`` gets its error bound first."""
        if self.compact and self._nc.isopen():
            bound = field_error_bound(self.c_max)
            self._c.setncatts(
                {
                    "comment": f"rounded to multiples of {FIELD_STEP:g} ppb and stored as float32: each "
                    f"value is within {bound:.3g} ppb of the Plume FMU's (plumecosim.mission.plume_field)",
                    "error_bound_ppb": bound,
                }
            )
        self._nc.close()


def write_field_netcdf(field: Field, dx: float, path: str | Path, precision: str = "compact") -> Path:
    """Write a field from :func:`read_field` as ``plume_field.nc`` (:class:`FieldNetcdf`)."""
    writer = FieldNetcdf(path, field.x, field.y, dx, precision)
    try:
        writer.append(field.time, field.c)
    finally:
        writer.close()
    return Path(path)
