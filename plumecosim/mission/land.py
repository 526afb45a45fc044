"""A shoreline: a land mask read, checked and handed to the Plume FMU; grounding is an event.

A scenario names its land in the ``[scenario]`` table (:data:`LAND_SETTING`):

- ``land = [[x, y], ...]``: one polygon (m, the local frame), or ``land = [[[x, y], ...], ...]``
  several; each a closed ring (its last vertex equal to its first), at least three distinct
  vertices, not self-intersecting;
- ``land = "coast.geojson"`` (or ``.json``): a GeoJSON ``Polygon``, ``MultiPolygon``, a
  ``Feature`` or a ``FeatureCollection`` of them, coordinates in m of the local frame (holes are
  water: a point is land when it is inside an odd number of a polygon's rings);
- ``land = "coast.csv"``: one ring, a row ``x, y`` per vertex (a header line ``x,y`` allowed);
- ``land = "mask.nc"``: a netCDF variable on ``(y, x)`` (by ``standard_name``
  ``land_binary_mask``, else named ``land`` or ``mask``), 1 (or any non-zero) land and 0 water,
  with coordinate variables ``x``, ``y`` in m; a plume cell takes the value of the mask's nearest
  node to its centre.

Files are relative to the scenario file. :func:`land_overrides` reads the land
(:func:`read_land`), rasterizes it on the plume's grid (a cell is land when its centre is), checks
that it covers neither the source (the four cells the source fills) nor the vessel's start (its
position and its four sensors), writes the Plume FMU's form of it into the cache
(:meth:`LandMask.fmu_file`) and sets ``plume.land_file``; the plume's ``on_land`` is recorded.
Every problem is one :class:`LandFileError` line naming the file or key and what was expected.

In the FMU the land cells are a closed boundary (no advective or diffusive flux through a face
with land on a side), the concentration reads 0 on land and ``on_land`` counts the sampled points
(sensors, vessel) on land (``models/plume/readme.md``, "Land"). Grounding: with ``land_stop``
(the default) the Plume FMU ends the run at the first step that starts with the vessel or a sensor
on land, the records up to then kept; :func:`report_grounding` then gives the run the status
``grounded`` with a one-line reason (time, position) and the metric ``grounding_time_s``.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from plumecosim import paths
from plumecosim.runtime.system import SystemFileError
from plumecosim.schema import Field, Override

#: the header of the Plume FMU's land file (models/plume/readme.md, "Land")
FMU_MAGIC = b"PLUMELM1"
#: ``[scenario] land``: a polygon, polygons or a file of them or of a mask
LAND_SETTING = Field(
    object,
    "land: a polygon [[x, y], ...], a list of them, or a GeoJSON, CSV or netCDF file",
    None,
)
#: the plume's flag of the sampled points on land
ON_LAND = "plume.on_land"
#: the status of a run whose vessel or sensors touched land (:func:`report_grounding`)
GROUNDED = "grounded"
_MASK_NAMES = ("land", "mask")


class LandFileError(SystemFileError):
    """Land that cannot be used: one line naming the file or key and what was expected."""


def _cross(o, a, b) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _segments_cross(p1, p2, q1, q2) -> bool:
    """Whether the closed segments p1p2 and q1q2 share a point."""
    d1, d2, d3, d4 = _cross(q1, q2, p1), _cross(q1, q2, p2), _cross(p1, p2, q1), _cross(p1, p2, q2)
    if ((d1 > 0 > d2) or (d1 < 0 < d2)) and ((d3 > 0 > d4) or (d3 < 0 < d4)):
        return True

    def on(a, b, c) -> bool:  # c on segment ab, given collinear
        return min(a[0], b[0]) <= c[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= c[1] <= max(a[1], b[1])

    return (
        (d1 == 0 and on(q1, q2, p1))
        or (d2 == 0 and on(q1, q2, p2))
        or (d3 == 0 and on(p1, p2, q1))
        or (d4 == 0 and on(p1, p2, q2))
    )


def check_ring(where: str, ring) -> np.ndarray:
    """A polygon's ring as an ``(n, 2)`` array (closed: the last vertex the first), checked.

    Raises
    ------
    LandFileError
        ``where`` named: not a list of [x, y] pairs of finite numbers, open, fewer than three
        distinct vertices, no area, or self-intersecting (the first two edges that cross).
    """
    try:
        points = np.array(ring, dtype=float)
    except (TypeError, ValueError):
        points = np.zeros((0, 3))
    if points.ndim != 2 or points.shape[1] != 2 or not np.all(np.isfinite(points)):
        raise LandFileError(f"{where}: {_short(ring)}; expected a polygon: a list of [x, y] vertices in m")
    if len(points) < 4 or not np.array_equal(points[0], points[-1]):
        raise LandFileError(
            f"{where}: the polygon is open ({len(points)} vertices, the last {points[-1].tolist()} is not "
            f"the first {points[0].tolist()}); expected a closed ring: at least 3 distinct vertices and "
            "the first repeated last"
        )
    n = len(points) - 1
    if len({tuple(v) for v in points[:-1]}) < 3:
        raise LandFileError(
            f"{where}: the polygon has fewer than 3 distinct vertices; expected a closed ring"
        )
    for a in range(n):
        for b in range(a + 1, n):
            if b == a + 1 or (a == 0 and b == n - 1):  # neighbours share a vertex
                continue
            if _segments_cross(points[a], points[a + 1], points[b], points[b + 1]):
                raise LandFileError(
                    f"{where}: the polygon intersects itself: edge {a + 1} ({points[a].tolist()} to "
                    f"{points[a + 1].tolist()}) crosses edge {b + 1} ({points[b].tolist()} to "
                    f"{points[b + 1].tolist()}); expected a simple polygon"
                )
    x, y = points[:-1, 0], points[:-1, 1]
    if 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) == 0:
        raise LandFileError(f"{where}: the polygon has no area; expected a closed ring enclosing land")
    return points


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _inside_ring(ring: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Even-odd test of the points (x, y) against one ring (vectorised over the points)."""
    inside = np.zeros(np.shape(x), bool)
    for (xa, ya), (xb, yb) in zip(ring[:-1], ring[1:], strict=True):
        if ya == yb:
            continue
        crosses = (ya > y) != (yb > y)
        x_cross = xa + (y - ya) * (xb - xa) / (yb - ya)
        inside ^= crosses & (x < x_cross)
    return inside


@dataclass(frozen=True)
class LandMask:
    """Land as polygons (``polygons``: each a list of closed rings, even-odd) or as a mask grid
    (``mask`` on ``(y, x)`` with axes ``x``, ``y``, True land), read from ``source``."""

    polygons: tuple = ()
    x: np.ndarray | None = None
    y: np.ndarray | None = None
    mask: np.ndarray | None = None
    source: str = ""
    rings: tuple = field(default=(), repr=False)

    def contains(self, x, y) -> np.ndarray:
        """Whether each point (m) is on land."""
        x, y = np.asarray(x, float), np.asarray(y, float)
        if self.mask is not None:
            i = np.abs(self.x[None, :] - x.reshape(-1, 1)).argmin(axis=1).reshape(x.shape)
            j = np.abs(self.y[None, :] - y.reshape(-1, 1)).argmin(axis=1).reshape(y.shape)
            return self.mask[j, i]
        land = np.zeros(x.shape, bool)
        for polygon in self.polygons:
            inside = np.zeros(x.shape, bool)
            for ring in polygon:
                inside ^= _inside_ring(ring, x, y)
            land |= inside
        return land

    def cells(self, x_min: float, y_min: float, dx: float, nx: int, ny: int) -> np.ndarray:
        """The land cells of the plume's grid, ``(ny, nx)`` booleans: a cell is land when its centre is."""
        xc = x_min + (np.arange(nx) + 0.5) * dx
        yc = y_min + (np.arange(ny) + 0.5) * dx
        gx, gy = np.meshgrid(xc, yc)
        return self.contains(gx, gy)

    def fmu_bytes(self, x_min: float, y_min: float, dx: float, nx: int, ny: int) -> bytes:
        """The Plume FMU's form (``models/plume/readme.md``, "Land"): ``PLUMELM1``, ``nx``, ``ny``
        (int32), ``x_min``, ``y_min``, ``dx`` (float64, little-endian), then a byte a cell, 1 land,
        row after row from the south-west."""
        cells = self.cells(x_min, y_min, dx, nx, ny).astype("u1")
        header = (
            FMU_MAGIC + np.array([nx, ny], "<i4").tobytes() + np.array([x_min, y_min, dx], "<f8").tobytes()
        )
        return header + np.ascontiguousarray(cells).tobytes()

    def fmu_file(
        self, x_min: float, y_min: float, dx: float, nx: int, ny: int, folder: Path | None = None
    ) -> Path:
        """:meth:`fmu_bytes` written once into ``folder`` under its digest
        (:func:`plumecosim.paths.content_file`)."""
        return paths.content_file(self.fmu_bytes(x_min, y_min, dx, nx, ny), "land", folder)

    def outline(self) -> list[np.ndarray]:
        """The polygons' rings (for the figures; a mask has none: draw :meth:`cells`)."""
        return [ring for polygon in self.polygons for ring in polygon]


def _polygons_of_list(where: str, value) -> LandMask:
    if not isinstance(value, list | tuple) or not value:
        raise LandFileError(f"{where}: {_short(value)}; expected a polygon [[x, y], ...] or a list of them")
    nested = isinstance(value[0], list | tuple) and value[0] and isinstance(value[0][0], list | tuple)
    rings = value if nested else [value]
    polygons = tuple(
        (check_ring(f"{where}[{n + 1}]" if nested else where, ring),) for n, ring in enumerate(rings)
    )
    return LandMask(polygons=polygons, source=where)


def _read_geojson(path: Path) -> LandMask:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise LandFileError(
            f"{path}: cannot be read as GeoJSON ({error}); expected a Polygon or MultiPolygon"
        ) from None
    geometries = []

    def collect(item) -> None:
        kind = item.get("type") if isinstance(item, dict) else None
        if kind == "FeatureCollection":
            for feature in item.get("features", []):
                collect(feature)
        elif kind == "Feature":
            collect(item.get("geometry"))
        elif kind in ("Polygon", "MultiPolygon"):
            geometries.append(item)
        else:
            raise LandFileError(
                f"{path}: a GeoJSON object of type {kind!r}; expected Polygon, MultiPolygon, Feature or "
                "FeatureCollection"
            )

    collect(data)
    polygons = []
    for g, geometry in enumerate(geometries):
        parts = [geometry["coordinates"]] if geometry["type"] == "Polygon" else geometry["coordinates"]
        for q, rings in enumerate(parts):
            polygons.append(
                tuple(
                    check_ring(f"{path}: polygon {g + 1}.{q + 1} ring {r + 1}", ring)
                    for r, ring in enumerate(rings)
                )
            )
    if not polygons:
        raise LandFileError(f"{path}: no polygon; expected a GeoJSON Polygon or MultiPolygon")
    return LandMask(polygons=tuple(polygons), source=str(path))


def _read_csv(path: Path) -> LandMask:
    try:
        rows = [r for r in csv.reader(path.read_text().splitlines()) if r and any(c.strip() for c in r)]
    except OSError as error:
        raise LandFileError(f"{path}: cannot be read ({error}); expected rows x, y") from None
    if rows and rows[0][0].strip().lower() == "x":
        rows = rows[1:]
    vertices = []
    for n, row in enumerate(rows):
        try:
            vertices.append([float(row[0]), float(row[1])])
        except (ValueError, IndexError):
            raise LandFileError(f"{path}: row {n + 1}: {row!r}; expected x, y in m") from None
    return LandMask(polygons=((check_ring(str(path), vertices),),), source=str(path))


def _read_netcdf(path: Path) -> LandMask:
    import netCDF4

    try:
        nc = netCDF4.Dataset(path)
    except OSError as error:
        raise LandFileError(
            f"{path}: cannot be opened as netCDF ({error}); expected a land mask on (y, x)"
        ) from None
    with nc:
        found = [v for v in nc.variables.values() if getattr(v, "standard_name", "") == "land_binary_mask"]
        found += [nc.variables[n] for n in _MASK_NAMES if n in nc.variables]
        if not found:
            raise LandFileError(
                f"{path}: no land mask; expected a variable with standard_name land_binary_mask, or named "
                "land or mask, on (y, x)"
            )
        variable = found[0]
        if tuple(variable.dimensions) != ("y", "x"):
            raise LandFileError(
                f"{path}: {variable.name}: dimensions {tuple(variable.dimensions)}; expected ('y', 'x')"
            )
        axes = {}
        for name in ("x", "y"):
            if name not in nc.variables:
                raise LandFileError(f"{path}: {name}: no coordinate variable; expected {name} in m")
            units = getattr(nc.variables[name], "units", "m")
            scale = {"m": 1.0, "km": 1000.0, "meter": 1.0, "meters": 1.0, "metre": 1.0, "metres": 1.0}.get(
                units
            )
            if scale is None:
                raise LandFileError(f"{path}: {name}: units {units!r}; expected m or km")
            axis = np.asarray(nc.variables[name][:], float) * scale
            if len(axis) < 2 or not np.all(np.isfinite(axis)) or not np.all(np.diff(axis) > 0):
                raise LandFileError(
                    f"{path}: {name}: not finite and strictly increasing; expected an axis in m"
                )
            axes[name] = axis
        values = np.ma.filled(np.ma.asarray(variable[:]).astype(float), np.nan)
        if not np.all(np.isfinite(values)):
            raise LandFileError(
                f"{path}: {variable.name}: a missing or non-finite value; expected 0 (water) or 1 (land)"
            )
    return LandMask(x=axes["x"], y=axes["y"], mask=values != 0, source=str(path))


def read_land(value, scenario: str | Path) -> LandMask:
    """The land of a ``[scenario] land`` value: polygons in the file, or a file relative to ``scenario``.

    Raises
    ------
    LandFileError
        Naming the key or the file and what was expected.
    """
    if isinstance(value, str):
        path = Path(value) if Path(value).is_absolute() else Path(scenario).parent / value
        if not path.is_file():
            raise LandFileError(
                f"{scenario}: scenario.land: {path} is no file; expected a GeoJSON, CSV or netCDF file"
            )
        suffix = path.suffix.lower()
        if suffix in (".geojson", ".json"):
            return _read_geojson(path)
        if suffix == ".csv":
            return _read_csv(path)
        if suffix in (".nc", ".nc4", ".cdf"):
            return _read_netcdf(path)
        raise LandFileError(
            f"{scenario}: scenario.land: {path.name}: unknown kind of file; expected .geojson, .csv or .nc"
        )
    return _polygons_of_list(f"{scenario}: scenario.land", value)


def land_overrides(system, scenario: str | Path) -> list[Override]:
    """The overrides ``plume.land_file`` (the land's FMU form in the cache) and the recording of
    :data:`ON_LAND` for a system whose ``[scenario] land`` is set; none without it.

    Raises
    ------
    LandFileError
        Land that cannot be used, or land on the source or on the vessel's start.
    """
    value = (system.scenario or {}).get("land")
    if value is None:
        return []
    if "land_file" not in system.variables.get("plume", {}):
        raise LandFileError(
            f"{scenario}: scenario.land: the plume component has no parameter land_file; expected the "
            "Plume FMU of this version (plumecosim build)"
        )
    land = read_land(value, scenario)

    def p(component: str, key: str) -> float:
        return float(system.parameter(component, key))

    x_min, x_max, y_min, y_max, dx = (p("plume", k) for k in ("x_min", "x_max", "y_min", "y_max", "dx"))
    nx, ny = round((x_max - x_min) / dx), round((y_max - y_min) / dx)
    cells = land.cells(x_min, y_min, dx, nx, ny)
    if p("plume", "release_rate") > 0:
        xs, ys = p("plume", "source_x"), p("plume", "source_y")
        fx, fy = (xs - x_min) / dx - 0.5, (ys - y_min) / dx - 0.5
        i, j = min(max(int(fx), 0), nx - 2), min(max(int(fy), 0), ny - 2)
        if cells[j : j + 2, i : i + 2].any():
            raise LandFileError(
                f"{land.source}: land covers the source at ({xs:g}, {ys:g}) m (a cell it fills is land); "
                "expected the source on water"
            )
    if "usv" in system.components:
        x0, y0 = p("usv", "x0"), p("usv", "y0")
        points = [(x0, y0), *_sensor_points(system, x0, y0)]
        hits = [q for q in points if _cell_is_land(cells, q, x_min, y_min, dx, nx, ny)]
        if hits:
            raise LandFileError(
                f"{land.source}: land covers the vessel's start at ({x0:g}, {y0:g}) m (its hull: "
                f"{len(hits)} of its position and sensors on land); expected the vessel to start on water"
            )
    path = land.fmu_file(x_min, y_min, dx, nx, ny)
    overrides = [Override("plume.land_file", str(path), f"scenario.land = {_short(value)}")]
    signals = list(system.record_signals)
    if signals and not {"plume.*", ON_LAND} & set(signals):
        overrides.append(Override("record.signals", [*signals, ON_LAND], "the plume's land flag is recorded"))
    return overrides


def _cell_is_land(cells, point, x_min, y_min, dx, nx, ny) -> bool:
    i, j = int(np.floor((point[0] - x_min) / dx)), int(np.floor((point[1] - y_min) / dx))
    return 0 <= i < nx and 0 <= j < ny and bool(cells[j, i])


def _sensor_points(system, x0: float, y0: float) -> list[tuple[float, float]]:
    """The vessel's four sensors at its start heading (its ``sensor_offset_x``, ``_y``; the defaults
    without them)."""
    from plumecosim.physics.usv import DEFAULT_SENSOR_OFFSET_X, DEFAULT_SENSOR_OFFSET_Y

    variables = system.variables.get("usv", {})

    def offset(name: str, n: int, default: float) -> float:
        key = f"{name}[{n + 1}]"
        return float(system.parameter("usv", key)) if key in variables else default

    psi = float(system.parameter("usv", "psi0")) if "psi0" in variables else 0.0
    c, s = np.cos(psi), np.sin(psi)
    points = []
    for n, (dx, dy) in enumerate(zip(DEFAULT_SENSOR_OFFSET_X, DEFAULT_SENSOR_OFFSET_Y, strict=True)):
        a, b = offset("sensor_offset_x", n, dx), offset("sensor_offset_y", n, dy)
        points.append((x0 + c * a - s * b, y0 + s * a + c * b))
    return points


def read_fmu_land(path: str | Path) -> tuple[np.ndarray, tuple[float, float, float]]:
    """The land cells ``(ny, nx)`` and ``(x_min, y_min, dx)`` of a file :meth:`LandMask.fmu_file` wrote."""
    data = Path(path).read_bytes()
    if data[:8] != FMU_MAGIC:
        raise LandFileError(f"{path}: not a land file; expected the header {FMU_MAGIC.decode()}")
    nx, ny = (int(n) for n in np.frombuffer(data, "<i4", 2, 8))
    grid = tuple(float(v) for v in np.frombuffer(data, "<f8", 3, 16))
    cells = np.frombuffer(data, "u1", nx * ny, 40).reshape(ny, nx) != 0
    return cells, grid


def grounding(t: np.ndarray, on_land: np.ndarray) -> dict[str, float | None]:
    """``grounding_time_s``: seconds from the run's start to the first record with a sampled point on
    land (None if never).

    >>> grounding(np.array([0.0, 1.0, 2.0]), np.array([0, 0, 2]))
    {'grounding_time_s': 2.0}
    """
    t, hit = np.asarray(t, float), np.asarray(on_land) > 0
    return {"grounding_time_s": float(t[np.argmax(hit)] - t[0]) if hit.any() else None}


def grounding_reason(time: float, position: tuple[float, float]) -> str:
    """The one line of a grounded run.

    >>> grounding_reason(12.5, (3.0, -4.25))
    'grounded at t = 12.5 s: the vessel or a sensor on land, the vessel at (3, -4.25) m; the run ended there'
    """
    return (
        f"grounded at t = {time:.6g} s: the vessel or a sensor on land, the vessel at ({position[0]:.4g}, "
        f"{position[1]:.4g}) m; the run ended there"
    )


def _points_on_land(signals: dict, land_file: str) -> np.ndarray:
    """Per record, how many of the vessel and its four sensors (as recorded) lie in a land cell of
    ``land_file``: the points the Plume FMU samples, so its ``on_land`` at the step it stopped."""
    cells, (x_min, y_min, dx) = read_fmu_land(land_file)
    ny, nx = cells.shape
    names = [("usv.x", "usv.y"), *((f"usv.sensor_x[{n}]", f"usv.sensor_y[{n}]") for n in range(1, 5))]
    count = np.zeros(len(np.asarray(signals["time"])), int)
    for xn, yn in names:
        if xn not in signals or yn not in signals:
            continue
        i = np.floor((np.asarray(signals[xn], float) - x_min) / dx)
        j = np.floor((np.asarray(signals[yn], float) - y_min) / dx)
        inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
        hit = np.zeros(len(count), bool)
        hit[inside] = cells[j[inside].astype(int), i[inside].astype(int)]
        count += hit
    return count


def report_grounding(metrics: dict, signals: dict, system, note: str | None = None) -> None:
    """``grounding_time_s`` in ``metrics`` for a run with land (the first record with
    :data:`ON_LAND` > 0 or with the recorded vessel or a sensor in a land cell), and the status
    ``grounded`` with :func:`grounding_reason` for a run that touched land and would otherwise end
    ``ok`` or ``terminated`` (the Plume FMU's ``land_stop`` ends it at the step that starts on land:
    its last record: the plume's ``note`` of the run names it)."""
    plume = system.variables.get("plume", {})
    land_file = str(system.parameter("plume", "land_file")) if "land_file" in plume else ""
    if not land_file:
        return
    t = np.asarray(signals["time"], float)
    hits = _points_on_land(signals, land_file)
    if ON_LAND in signals:
        hits = hits + (np.asarray(signals[ON_LAND]) > 0)
    stopped = metrics.get("status") == "terminated" and "plume" in (note or "")
    if stopped and not hits.any():  # land_stop: the step after the last record started on land
        hits[-1] = 1
    metrics.update(grounding(t, hits))
    if metrics["grounding_time_s"] is None or metrics.get("status") not in ("ok", "terminated"):
        return
    k = int(np.argmax(hits > 0))
    position = (float(np.asarray(signals["usv.x"])[k]), float(np.asarray(signals["usv.y"])[k]))
    metrics["status"] = GROUNDED
    metrics["error"] = grounding_reason(float(t[k]), position)
