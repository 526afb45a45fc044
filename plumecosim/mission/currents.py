"""Currents from files: a CF netCDF of ``u``, ``v`` read, checked and handed to the Plume FMU.

A scenario names the file in its ``[scenario]`` table (``currents = "tidal_m2.nc"``, relative to the
scenario file; :data:`CURRENTS_SETTING`); :func:`current_file_overrides` reads it
(:func:`read_current_file`), checks it against the run (:meth:`CurrentField.check_run`: the
plume's box inside the file's grid, the run's times, spin-up included, inside the file's times),
writes the Plume FMU's binary form of it into the cache (:meth:`CurrentField.fmu_file`) and sets
``plume.current_file`` to that file. The FMU advects the plume with the field (bilinear in space,
linear in time) and outputs ``current_u``, ``current_v`` at the vessel from the same field, so the
hull and the current meter feel the water the plume moves in (``models/plume/readme.md``,
"Currents from a file").

The file (CF-1.8):

- ``u`` and ``v`` (by ``standard_name`` ``eastward_sea_water_velocity`` /
  ``northward_sea_water_velocity``, or ``x_sea_water_velocity`` / ``y_sea_water_velocity``, else
  by the names ``u`` and ``v``) on the dimensions ``(time, y, x)`` of a local metric frame (x east,
  y north, in ``m`` or ``km``), or ``(time, lat, lon)`` (``degrees_north``, ``degrees_east``) with
  the scenario's ``currents_origin = [lat, lon]``: the equirectangular projection about that
  origin, ``x = R cos(lat0) (lon - lon0)``, ``y = R (lat - lat0)`` (radians, ``R`` =
  :data:`EARTH_RADIUS`), which is the local frame to well under a per mille within a few km;
- units ``m/s`` (``m s-1``, ...) or ``cm/s`` (converted);
- every dimension a coordinate variable, strictly monotonic (decreasing axes are flipped), at
  least two points in ``x`` and ``y`` (one time: a steady field);
- ``time`` in seconds, minutes, hours or days (``... since <date>`` too): the run's time ``t`` is the
  file's time ``t`` in seconds (``since``: from that date);
- no NaN or fill value (mask land with a value, e.g. 0).

Every problem is one :class:`CurrentFileError` line naming the file, the variable and what was
expected (``tests/test_current_file.py`` checks each).

:func:`tidal_current` makes the project's example: an M2 tidal oscillation (sped up), a mean
current and a shear, divergence-free (``scripts/make_tidal_current.py`` writes
``scenarios/tidal_m2.nc``, which ``scenarios/tidal_case1.toml`` runs).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from plumecosim import paths
from plumecosim.runtime.system import SystemFileError
from plumecosim.schema import Field, Override

#: m, the sphere of the equirectangular projection of a (time, lat, lon) file
EARTH_RADIUS = 6_371_000.0
#: the header of the Plume FMU's current file (models/plume/readme.md, "Currents from a file")
FMU_MAGIC = b"PLUMECU1"
#: ``[scenario] currents``: the CF netCDF of the current, relative to the scenario file
CURRENTS_SETTING = Field(
    str, "a CF netCDF of u, v on (time, y, x) or (time, lat, lon), relative to the scenario file", None
)
#: ``[scenario] currents_origin``: ``[lat, lon]`` (degrees) of the local frame's origin for a
#: (time, lat, lon) file
CURRENTS_ORIGIN_SETTING = Field(
    list,
    "the local frame's origin [lat, lon] of a (time, lat, lon) current file",
    None,
    items=float,
    unit="degrees",
)

_U_NAMES = ("eastward_sea_water_velocity", "x_sea_water_velocity")
_V_NAMES = ("northward_sea_water_velocity", "y_sea_water_velocity")
_SPEED_UNITS = {"m/s": 1.0, "m s-1": 1.0, "m s^-1": 1.0, "m.s-1": 1.0, "m s**-1": 1.0, "m/sec": 1.0}
_SPEED_UNITS |= {"meter/second": 1.0, "meters/second": 1.0, "metre/second": 1.0, "metres/second": 1.0}
_SPEED_UNITS |= {"cm/s": 0.01, "cm s-1": 0.01, "cm s^-1": 0.01, "cm.s-1": 0.01, "cm s**-1": 0.01}
_LENGTH_UNITS = {"m": 1.0, "meter": 1.0, "meters": 1.0, "metre": 1.0, "metres": 1.0, "km": 1000.0}
_TIME_UNITS = {"s": 1.0, "sec": 1.0, "second": 1.0, "seconds": 1.0, "min": 60.0, "minute": 60.0}
_TIME_UNITS |= {
    "minutes": 60.0,
    "h": 3600.0,
    "hour": 3600.0,
    "hours": 3600.0,
    "day": 86400.0,
    "days": 86400.0,
}
_NORTH = ("degrees_north", "degree_north", "degree_n", "degrees_n", "degreen", "degreesn")
_EAST = ("degrees_east", "degree_east", "degree_e", "degrees_e", "degreee", "degreese")


class CurrentFileError(SystemFileError):
    """A current file that cannot be used: one line naming the file, the variable and what was
    expected."""


@dataclass(frozen=True)
class CurrentField:
    """A current field as the Plume FMU takes it: ``u``, ``v`` (m/s, shape ``(time, y, x)``) on
    increasing axes ``x``, ``y`` (m, the local frame: east, north) and ``time`` (s, the run's
    time), read from ``source``."""

    x: np.ndarray
    y: np.ndarray
    time: np.ndarray
    u: np.ndarray
    v: np.ndarray
    source: str = ""

    def at(self, x: float, y: float, t: float) -> tuple[float, float]:
        """``(u, v)`` at a point and time as the FMU computes them: bilinear in space, linear in
        time, held beyond the grid's edges and its first and last times."""

        def cell(axis: np.ndarray, q: float) -> tuple[int, float]:
            if len(axis) < 2 or not q > axis[0]:
                return 0, 0.0
            if q >= axis[-1]:
                return len(axis) - 2, 1.0
            i = int(np.searchsorted(axis, q, side="right")) - 1
            return i, (q - axis[i]) / (axis[i + 1] - axis[i])

        i, wx = cell(self.x, x)
        j, wy = cell(self.y, y)
        k, a = cell(self.time, t)
        k1 = min(k + 1, len(self.time) - 1)

        def value(g: np.ndarray) -> float:
            low = g[j, i] + wx * (g[j, i + 1] - g[j, i])
            high = g[j + 1, i] + wx * (g[j + 1, i + 1] - g[j + 1, i])
            return float(low + wy * (high - low))

        out = []
        for g in (self.u, self.v):
            g0, g1 = value(g[k]), value(g[k1])
            out.append(g0 + a * (g1 - g0))
        return out[0], out[1]

    def check_run(self, box: tuple[float, float, float, float], first: float, last: float) -> None:
        """That the plume's ``box`` ``(x_min, x_max, y_min, y_max)`` lies in the grid and the run's
        times ``[first, last]`` (the spin-up's start to the stop) in the file's times (any time for a
        steady, one-time file).

        Raises
        ------
        CurrentFileError
            Naming the file, the axis and the range expected.
        """
        x_min, x_max, y_min, y_max = box
        for name, axis, low, high in (("x", self.x, x_min, x_max), ("y", self.y, y_min, y_max)):
            if axis[0] > low or axis[-1] < high:
                raise CurrentFileError(
                    f"{self.source}: {name}: the file covers [{axis[0]:g}, {axis[-1]:g}] m; expected it to "
                    f"cover the plume's domain [{low:g}, {high:g}] m"
                )
        if len(self.time) > 1 and (first < self.time[0] or last > self.time[-1]):
            raise CurrentFileError(
                f"{self.source}: time: the file's times [{self.time[0]:g}, {self.time[-1]:g}] s do not cover "
                f"the run's [{first:g}, {last:g}] s (from the plume's spin-up to the stop time); expected a "
                "file whose times cover the run"
            )

    def fmu_bytes(self) -> bytes:
        """The Plume FMU's form of the field (``models/plume/readme.md``): ``PLUMECU1``, ``nx``,
        ``ny``, ``nt`` (int32), then float64 ``x``, ``y``, ``time``, ``u``, ``v`` (little-endian)."""
        sizes = np.array([len(self.x), len(self.y), len(self.time)], "<i4")
        parts = [self.x, self.y, self.time, self.u, self.v]
        return FMU_MAGIC + sizes.tobytes() + b"".join(np.ascontiguousarray(a, "<f8").tobytes() for a in parts)

    def fmu_file(self, folder: Path | None = None) -> Path:
        """:meth:`fmu_bytes` written once into ``folder`` under its digest
        (:func:`plumecosim.paths.content_file`)."""
        return paths.content_file(self.fmu_bytes(), "currents", folder)


def _units(variable) -> str:
    return " ".join(str(getattr(variable, "units", "")).strip().split())


def _values(variable) -> np.ndarray:
    """A variable's values as floats, its fill values (masked) NaN."""
    return np.ma.filled(np.ma.asarray(variable[:], dtype=float), np.nan)


def _axis(path: str, nc, dimension: str, what: str, allow_single: bool) -> tuple[np.ndarray, str]:
    """The coordinate variable of ``dimension``, increasing (a decreasing one is reversed: the
    second value says so, "flip"), finite and strictly monotonic."""
    if dimension not in nc.variables:
        raise CurrentFileError(
            f"{path}: {dimension}: dimension {dimension!r} of u has no coordinate variable; expected "
            f"{dimension}({dimension}) with the {what}"
        )
    values = _values(nc.variables[dimension]).ravel()
    if len(values) < (1 if allow_single else 2):
        raise CurrentFileError(
            f"{path}: {dimension}: {len(values)} value(s); expected at least 2 (the {what}, for the "
            "interpolation)"
        )
    if not np.all(np.isfinite(values)):
        raise CurrentFileError(f"{path}: {dimension}: a value is not finite; expected finite {what}")
    steps = np.diff(values)
    if np.all(steps > 0):
        return values, ""
    if np.all(steps < 0):
        return values[::-1], "flip"
    k = int(np.argmax(steps <= 0)) if steps[0] > 0 else int(np.argmax(steps >= 0))
    raise CurrentFileError(
        f"{path}: {dimension}: not monotonic ({dimension}[{k + 1}] = {values[k + 1]:g} after "
        f"{dimension}[{k}] = {values[k]:g}); expected strictly increasing or decreasing {what}"
    )


def _find_velocity(path: str, nc, names: tuple[str, ...], fallback: str):
    for name, variable in nc.variables.items():
        if getattr(variable, "standard_name", None) in names:
            return name, variable
    if fallback in nc.variables:
        return fallback, nc.variables[fallback]
    raise CurrentFileError(
        f"{path}: {fallback}: no such variable; expected {fallback} (or a variable with standard_name "
        f"{' or '.join(names)}) in m/s"
    )


def _time_seconds(path: str, nc, dimension: str) -> tuple[np.ndarray, str]:
    values, flip = _axis(path, nc, dimension, "times", allow_single=True)
    units = _units(nc.variables[dimension])
    unit = re.split(r"\s+since\s+", units.lower(), maxsplit=1)[0].strip()
    if unit not in _TIME_UNITS:
        raise CurrentFileError(
            f"{path}: {dimension}: units {units!r}; expected seconds, minutes, hours or days (optionally "
            "'... since <date>')"
        )
    return values * _TIME_UNITS[unit], flip


def _space(path: str, nc, dimension: str, north: bool) -> tuple[np.ndarray, str, str]:
    """A horizontal axis in metres of the local frame: ``(values, flip, "metric" | "degrees")``."""
    values, flip = _axis(path, nc, dimension, "positions", allow_single=False)
    variable = nc.variables[dimension]
    units = _units(variable)
    if units.lower() in _LENGTH_UNITS:
        return values * _LENGTH_UNITS[units.lower()], flip, "metric"
    if units.lower().replace(" ", "") in (_NORTH if north else _EAST):
        return values, flip, "degrees"
    expected = (
        "m or km (y, north), or degrees_north (lat)" if north else "m or km (x, east), or degrees_east (lon)"
    )
    raise CurrentFileError(f"{path}: {dimension}: units {units!r}; expected {expected}")


def read_current_file(path: str | Path, origin: tuple[float, float] | None = None) -> CurrentField:
    """The current of a CF netCDF file (the module's docstring says which), in the local frame:
    ``origin`` ``(lat, lon)`` (degrees) for a (time, lat, lon) file.

    Raises
    ------
    CurrentFileError
        One line naming the file, the variable and what was expected.
    """
    import netCDF4

    path = str(path)
    if not Path(path).is_file():
        raise CurrentFileError(f"{path}: no such file; expected a CF netCDF of the current (u, v)")
    try:
        nc = netCDF4.Dataset(path)
    except OSError as error:
        raise CurrentFileError(
            f"{path}: cannot be read as netCDF ({error}); expected a CF netCDF of u, v"
        ) from None
    with nc:
        nc.set_auto_mask(True)
        (u_name, u_var), (v_name, v_var) = (
            _find_velocity(path, nc, _U_NAMES, "u"),
            _find_velocity(path, nc, _V_NAMES, "v"),
        )
        dims = tuple(u_var.dimensions)
        if len(dims) != 3:
            raise CurrentFileError(
                f"{path}: {u_name}: dimensions ({', '.join(dims)}); expected (time, y, x) or (time, lat, lon)"
            )
        if tuple(v_var.dimensions) != dims:
            raise CurrentFileError(
                f"{path}: {v_name}: dimensions ({', '.join(v_var.dimensions)}); expected {u_name}'s "
                f"({', '.join(dims)})"
            )
        time, flip_t = _time_seconds(path, nc, dims[0])
        y, flip_y, kind_y = _space(path, nc, dims[1], True)
        x, flip_x, kind_x = _space(path, nc, dims[2], False)
        if kind_x != kind_y:
            raise CurrentFileError(
                f"{path}: {dims[2]}, {dims[1]}: one in metres and one in degrees; expected (time, y, x) in m "
                "or (time, lat, lon) in degrees"
            )
        if kind_x == "degrees":
            if origin is None:
                raise CurrentFileError(
                    f"{path}: {dims[1]}, {dims[2]}: a (time, lat, lon) file needs the local frame's origin; "
                    "expected [scenario] currents_origin = [lat, lon] (degrees)"
                )
            lat0, lon0 = (math.radians(float(a)) for a in origin)
            y = EARTH_RADIUS * (np.radians(y) - lat0)
            x = EARTH_RADIUS * math.cos(lat0) * (np.radians(x) - lon0)
        velocities = []
        for name, variable in ((u_name, u_var), (v_name, v_var)):
            units = _units(variable)
            key = units.lower()
            if key not in _SPEED_UNITS:
                raise CurrentFileError(f"{path}: {name}: units {units!r}; expected m/s or cm/s (CF: 'm s-1')")
            values = _values(variable) * _SPEED_UNITS[key]
            bad = ~np.isfinite(values)
            if bad.any():
                k, j, i = (int(q) for q in np.argwhere(bad)[0])
                raise CurrentFileError(
                    f"{path}: {name}: {int(bad.sum())} value(s) NaN or fill, the first at {dims[0]}[{k}], "
                    f"{dims[1]}[{j}], {dims[2]}[{i}]; expected finite values everywhere (give land cells a "
                    "value)"
                )
            for axis, flip in ((0, flip_t), (1, flip_y), (2, flip_x)):
                if flip:
                    values = np.flip(values, axis)
            velocities.append(np.ascontiguousarray(values))
    return CurrentField(x, y, time, velocities[0], velocities[1], path)


def write_current_netcdf(
    path: str | Path,
    x: np.ndarray,
    y: np.ndarray,
    time: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    title: str = "",
    dtype: str = "f8",
) -> Path:
    """Write ``u``, ``v`` (m/s, ``(time, y, x)``) on ``x``, ``y`` (m, local frame) and ``time`` (s)
    as the CF-1.8 netCDF :func:`read_current_file` reads."""
    import netCDF4

    path = Path(path)
    with netCDF4.Dataset(path, "w", format="NETCDF3_64BIT_OFFSET") as nc:
        nc.Conventions = "CF-1.8"
        nc.title = title or "current field"
        nc.institution = "plumecosim"
        nc.source = "plumecosim.mission.currents"
        for name, values, attributes in (
            ("time", time, {"units": "s", "standard_name": "time", "axis": "T"}),
            ("y", y, {"units": "m", "standard_name": "projection_y_coordinate", "axis": "Y"}),
            ("x", x, {"units": "m", "standard_name": "projection_x_coordinate", "axis": "X"}),
        ):
            nc.createDimension(name, len(values))
            variable = nc.createVariable(name, "f8", (name,))
            variable.setncatts({"long_name": f"{name} (local frame: x east, y north)", **attributes})
            variable[:] = values
        for name, values, standard in (
            ("u", u, "eastward_sea_water_velocity"),
            ("v", v, "northward_sea_water_velocity"),
        ):
            variable = nc.createVariable(name, dtype, ("time", "y", "x"))
            variable.setncatts({"units": "m s-1", "standard_name": standard})
            variable[:] = values
    return path


@dataclass(frozen=True)
class TidalCurrent:
    """The project's tidal example, divergence-free (``u`` depends on ``y`` and ``t`` only, ``v`` on
    ``t`` only):

        u(y, t) = u_mean + u_tide cos(w t) + shear y,   v(t) = v_mean + v_tide sin(w t),

    ``w = 2 pi / period``: an M2 tide (12.42 h) sped up ``12.42 h / period`` times, so that a one
    minute mission sees its current turn; its ellipse (``u_tide``, ``v_tide``) around the mean
    current, and a shear across it (the along-shore current growing to the north)."""

    u_mean: float = -0.06
    v_mean: float = 0.08
    u_tide: float = 0.05
    v_tide: float = 0.03
    shear: float = 0.001
    period: float = 240.0
    x: tuple[float, float, float] = (-60.0, 60.0, 20.0)  # first, last, spacing (m); bilinear is exact
    y: tuple[float, float, float] = (-60.0, 60.0, 20.0)
    time: tuple[float, float, float] = (-150.0, 600.0, 10.0)  # s: the spin-up and a 10 min mission

    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The file's ``x``, ``y``, ``time``."""

        def axis(first: float, last: float, spacing: float) -> np.ndarray:
            return first + spacing * np.arange(round((last - first) / spacing) + 1)

        return axis(*self.x), axis(*self.y), axis(*self.time)

    def velocity(self, y: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(u, v)`` of the formula at ``y`` and ``t`` (broadcast)."""
        w = 2 * math.pi / self.period
        u = self.u_mean + self.u_tide * np.cos(w * t) + self.shear * y
        v = self.v_mean + self.v_tide * np.sin(w * t) + 0.0 * y
        return u, v

    def write(self, path: str | Path) -> Path:
        """The CF netCDF of the field on its grid (float32, a small file)."""
        x, y, time = self.axes()
        u, v = self.velocity(y[None, :, None], time[:, None, None])
        shape = (len(time), len(y), len(x))
        title = (
            f"tidal current: M2 sped up to a {self.period:g} s period, u = {self.u_mean:g} + "
            f"{self.u_tide:g} cos(wt) + {self.shear:g} y, v = {self.v_mean:g} + {self.v_tide:g} sin(wt) m/s"
        )
        return write_current_netcdf(
            path, x, y, time, np.broadcast_to(u, shape), np.broadcast_to(v, shape), title, dtype="f4"
        )


def current_file_overrides(system, scenario: str | Path) -> list[Override]:
    """The override ``plume.current_file`` for a system whose ``[scenario] currents`` names a file
    (relative to ``scenario``'s folder): the file read and checked against the run, its FMU form
    written into the cache. None without the key.

    Raises
    ------
    CurrentFileError
        A file that cannot be used, or one that does not cover the plume's box or the run's times.
    """
    settings = system.scenario or {}
    name = settings.get("currents")
    if not name:
        return []
    if "current_file" not in system.variables.get("plume", {}):
        raise CurrentFileError(
            f"{scenario}: scenario.currents: the plume component has no parameter current_file; expected "
            "the Plume FMU of this version (plumecosim build)"
        )
    path = Path(name) if Path(name).is_absolute() else Path(scenario).parent / name
    origin = settings.get("currents_origin")
    if origin is not None and len(origin) != 2:
        raise CurrentFileError(
            f"{scenario}: scenario.currents_origin: {origin!r}; expected [lat, lon] in degrees"
        )
    field = read_current_file(path, tuple(origin) if origin is not None else None)

    def parameter(key: str) -> float:
        return float(system.parameter("plume", key))

    box = tuple(parameter(k) for k in ("x_min", "x_max", "y_min", "y_max"))
    field.check_run(box, float(system.start) - parameter("spinup_time"), float(system.stop))
    return [Override("plume.current_file", str(field.fmu_file()), f"scenario.currents = {name}")]
