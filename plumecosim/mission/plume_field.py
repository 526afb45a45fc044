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

SNAPSHOT_MAGIC = b"PLUMESN1"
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
            "time": ("time", frames["time"].copy(), {"units": "s"}),
            "y": ("y", y, {"units": "m", "long_name": "north"}),
            "x": ("x", x, {"units": "m", "long_name": "east"}),
        },
        attrs={"dx": dx, "source": str(path)},
    )
