"""The Plume FMU's field snapshots: read them into an xarray Dataset.

The snapshot file (parameter ``snapshot_file`` of the Plume FMU) is little-endian binary:

* header, 40 bytes: magic ``b"PLUMESN1"`` (8 bytes), ``nx``, ``ny`` (int32), ``x0``, ``y0``, ``dx``
  (float64; ``x0``, ``y0`` are the centre of the south-west cell, all in m);
* then one frame per snapshot: the time (float64, s) followed by ``ny * nx`` float64 cell values
  (ppb), row by row from south to north, each row west to east (C order ``[y, x]``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import xarray as xr

from plumecosim.runtime.results import TIME_ATTRIBUTES

SNAPSHOT_MAGIC = b"PLUMESN1"
# the local east-north plane of the scenario, in CF's terms
PLANE = {a: {"standard_name": f"projection_{a}_coordinate", "axis": a.upper()} for a in "xy"}
HEADER_DTYPE = np.dtype(
    [("magic", "S8"), ("nx", "<i4"), ("ny", "<i4"), ("x0", "<f8"), ("y0", "<f8"), ("dx", "<f8")]
)


def read_snapshots(path: str | Path) -> xr.Dataset:
    """Read a Plume snapshot file into a Dataset with variable ``c`` on ``(time, y, x)``.

    Parameters
    ----------
    path
        File written by the Plume FMU (its ``snapshot_file`` parameter).

    Returns
    -------
    xarray.Dataset
        ``c`` (ppb) with coordinates ``time`` (s), ``y`` and ``x`` (m, cell centres, ENU).
        A frame cut short by an interrupted run is dropped.

    Raises
    ------
    ValueError
        If the file is not a Plume snapshot file.
    """
    path = Path(path)
    raw = path.read_bytes()
    if len(raw) < HEADER_DTYPE.itemsize:
        raise ValueError(f"{path}: {len(raw)} bytes is too short for a Plume snapshot header")
    header = np.frombuffer(raw, HEADER_DTYPE, count=1)[0]
    if header["magic"] != SNAPSHOT_MAGIC:
        raise ValueError(f"{path}: magic {header['magic']!r} is not {SNAPSHOT_MAGIC!r}; not a Plume snapshot")
    nx, ny, dx = int(header["nx"]), int(header["ny"]), float(header["dx"])
    frame_dtype = np.dtype([("time", "<f8"), ("c", "<f8", (ny, nx))])
    n_frames = (len(raw) - HEADER_DTYPE.itemsize) // frame_dtype.itemsize
    frames = np.frombuffer(raw, frame_dtype, count=n_frames, offset=HEADER_DTYPE.itemsize)
    x = float(header["x0"]) + dx * np.arange(nx)
    y = float(header["y0"]) + dx * np.arange(ny)
    return xr.Dataset(
        {"c": (("time", "y", "x"), frames["c"].copy(), {"units": "ppb", "long_name": "dye concentration"})},
        coords={
            # the FMU's snapshot times, rounded to the nanosecond: on the tick grid, so sel(time=12.0) works
            "time": ("time", np.round(frames["time"], 9), {"units": "s", "long_name": "simulation time"}),
            "y": ("y", y, {"units": "m", "long_name": "north of the origin (cell centre)", **PLANE["y"]}),
            "x": ("x", x, {"units": "m", "long_name": "east of the origin (cell centre)", **PLANE["x"]}),
        },
        attrs={"dx": dx},
    )


def write_field_netcdf(dataset: xr.Dataset, path: str | Path) -> Path:
    """Write a field from :func:`read_snapshots` as CF-1.8 netCDF-4, ``c`` zlib-compressed (level 4,
    one chunk per snapshot), coordinates without ``_FillValue``, ``time`` as in ``results.nc``
    (:data:`~plumecosim.runtime.results.TIME_ATTRIBUTES`)."""
    from datetime import UTC, datetime

    from plumecosim import __version__

    now = datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    dataset = dataset.assign_attrs(
        Conventions="CF-1.8",
        title="plumecosim run: dye concentration field of the Plume FMU",
        source=f"plumecosim {__version__}: Plume FMU (models/plume), finite-volume advection-diffusion",
        history=f"{now}: plumecosim {__version__} wrote the Plume FMU's snapshots",
    )
    dataset["time"].attrs = dict(TIME_ATTRIBUTES)
    ny, nx = dataset.sizes["y"], dataset.sizes["x"]
    encoding = {
        "c": {"zlib": True, "complevel": 4, "chunksizes": (1, ny, nx)},
        **{name: {"_FillValue": None} for name in ("time", "x", "y")},
    }
    dataset.to_netcdf(path, format="NETCDF4", encoding=encoding)
    return Path(path)
