"""Helpers for the Plume FMU: read its field snapshots, and the exact solutions it is checked against.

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
from scipy.special import k0e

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


def gaussian_puff(
    x: np.ndarray,
    y: np.ndarray,
    age: float,
    mass: float,
    k: float,
    x_s: float,
    y_s: float,
    u: float,
    v: float,
) -> np.ndarray:
    """Exact instantaneous point release in a uniform current (ppb).

    ``c = M/(4 pi k t) exp(-|x - x_s - v t|^2 / (4 k t))`` at ``age`` t (s) after the release of
    ``mass`` M (ppb m^2) at (``x_s``, ``y_s``), diffusivity ``k`` (m^2/s), current (``u``, ``v``) (m/s).
    """
    if not age > 0:
        raise ValueError(f"age = {age} must be positive")
    r2 = (x - x_s - u * age) ** 2 + (y - y_s - v * age) ** 2
    return mass / (4 * np.pi * k * age) * np.exp(-r2 / (4 * k * age))


def steady_point_source(
    x: np.ndarray, y: np.ndarray, rate: float, k: float, x_s: float, y_s: float, u: float, v: float
) -> np.ndarray:
    """Exact steady continuous point source in a uniform current (ppb).

    ``c = q/(2 pi k) exp(Pe (x' - x_s')) K0(Pe r)``, ``Pe = |v|/(2k)``, with x' along the current,
    for release ``rate`` q (ppb m^2/s) at (``x_s``, ``y_s``); singular at the source.
    """
    speed = np.hypot(u, v)
    if not speed > 0:
        raise ValueError("the steady point source needs a non-zero current (u, v)")
    pe = speed / (2 * k)
    along = ((x - x_s) * u + (y - y_s) * v) / speed
    r = np.hypot(x - x_s, y - y_s)
    return rate / (2 * np.pi * k) * np.exp(pe * (along - r)) * k0e(pe * r)
