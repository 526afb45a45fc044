"""Scenario spaces: what the world may do, as ranges over a scenario's parameters and events.

A space file (TOML, checked by :mod:`plumecosim.schema`)::

    [space]
    name = "wide"
    scenario = "../scenarios/paper_case1.toml"   # relative to this file
    spec = "../specs/wide_tracking.toml"
    overrides = ["controller=robust"]            # fixed, applied before the drawn values
    seed = 2026

    [parameters]                                 # drawn per run, uniformly in [low, high]
    "controller.c0" = [25.0, 90.0]               # or { choice = [...] }, or a fixed value
    "experiment.stop" = [60.0, 1200.0]           # rounded to the step

    [current]                                    # speed (m/s) and direction (deg, from +x, CCW)
    speed = [0.0, 0.3]
    direction_deg = [0.0, 360.0]
    [start]                                      # distance (m) and bearing from the plume source,
    distance = [0.0, 50.0]                       # heading (deg) and speed (m/s) of the vessel
    [calibration]                                # each sensor's scale error, drawn independently
    scale = [-0.1, 0.1]
    [vessel]
    mass_scale = [0.7, 1.3]                      # hull, payload and yaw inertia scaled together
    [fault]                                      # one sensor fault in `probability` of the runs
    probability = 0.3
    kinds = ["dead", "stuck", "drift", "intermittent"]

Every draw is a point ``u`` of the unit cube, one coordinate per drawn quantity, decoded by
:meth:`Space.decode` into overrides and events (:class:`Point`): the overrides are typed
:class:`~plumecosim.schema.Override` objects (a drawn float stays that float, bit for bit, an int an
int, a string a string: none is formatted as ``KEY=VALUE`` and parsed again; the file's
``overrides`` and the command's ``--set`` are parsed once, when the space is loaded). Sampling the
cube uniformly gives the space's distribution (a statistical certificate draws there), and a search
over the cube (falsification) explores the same set. A fault is a time-triggered event of the master
(:mod:`plumecosim.runtime.events`) on the sensor's reading ``sensor.c_meas[i]``: ``dead`` reads 0,
``stuck`` holds a drawn value, ``drift`` adds a drawn rate, ``intermittent`` reads 0 in a drawn
share of each drawn period; it starts at a drawn time of the mission.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from plumecosim.schema import (
    REQUIRED,
    ConfigError,
    Field,
    Override,
    as_overrides,
    check_table,
    check_value,
    did_you_mean,
    read_toml,
)

WHAT = (
    "a space file ([space], [parameters], and optional [current], [start], [calibration], [vessel], [fault])"
)
FAULT_KINDS = ("dead", "stuck", "drift", "intermittent")


def _range(low: float, high: float, doc: str, default: Any = REQUIRED) -> Field:
    return Field(
        list,
        doc,
        default=default,
        items=float,
        low=low,
        high=high,
        check=(lambda v: len(v) == 2 and v[0] <= v[1], "[low, high] with low <= high"),
    )


SPACE_SCHEMA = {
    "name": Field(str, "the space's name"),
    "scenario": Field(str, "the scenario file, relative to the space file"),
    "spec": Field(str, "the spec file, relative to the space file"),
    "overrides": Field(list, "fixed overrides applied before the drawn values", default=[], items=str),
    "seed": Field(int, "seed of the draws", default=0, low=0),
    "time_limit": Field(float, "wall-clock limit of one run, s", default=300.0, low=1.0),
    "description": Field(str, "what the space is", default=""),
}
CURRENT_SCHEMA = {
    "speed": _range(0.0, 5.0, "current speed, m/s"),
    "direction_deg": _range(-360.0, 720.0, "current direction, deg from +x counter-clockwise", [0.0, 360.0]),
    "turn_rate": _range(-1.0, 1.0, "rate at which the current turns, rad/s", None),
}
START_SCHEMA = {
    "distance": _range(0.0, 1000.0, "start distance from the plume source, m"),
    "bearing_deg": _range(-360.0, 720.0, "bearing of the start from the source, deg", [0.0, 360.0]),
    "heading_deg": _range(-360.0, 720.0, "vessel heading at the start, deg", [0.0, 360.0]),
    "speed": _range(0.0, 3.0, "vessel surge speed at the start, m/s", None),
}
CALIBRATION_SCHEMA = {
    "scale": _range(-0.99, 10.0, "each sensor's calibration scale error (1 = +100 %)", None),
    "offset": _range(-100.0, 100.0, "each sensor's calibration offset error, ppb", None),
}
VESSEL_SCHEMA = {"mass_scale": _range(0.1, 10.0, "factor on the hull mass, payload and yaw inertia")}
FAULT_SCHEMA = {
    "probability": Field(float, "share of the runs with one sensor fault", low=0.0, high=1.0),
    "kinds": Field(list, "fault kinds drawn among", default=list(FAULT_KINDS), items=str,
                   check=(lambda v: bool(v) and set(v) <= set(FAULT_KINDS), f"some of {FAULT_KINDS}")),
    "channels": Field(list, "the sensors that may fail", default=[1, 2, 3, 4], items=int, low=1, high=4),
    "start": _range(0.0, 1.0, "when it starts, as a share of the mission", [0.0, 1.0]),
    "stuck_value": _range(0.0, 1e4, "value a stuck sensor reads, ppb", [0.0, 100.0]),
    "drift_rate": _range(-100.0, 100.0, "drift of a drifting sensor, ppb/s", [-1.0, 1.0]),
    "period": _range(0.05, 1e3, "cycle of an intermittent sensor, s", [1.0, 10.0]),
    "duty": _range(0.0, 1.0, "share of each cycle an intermittent sensor reads 0", [0.2, 0.8]),
    "target": Field(str, "the reading overridden, with {i} for the channel", default="sensor.c_meas[{i}]"),
}  # fmt: skip
TABLES = {
    "space": SPACE_SCHEMA,
    "current": CURRENT_SCHEMA,
    "start": START_SCHEMA,
    "calibration": CALIBRATION_SCHEMA,
    "vessel": VESSEL_SCHEMA,
    "fault": FAULT_SCHEMA,
}


@dataclass(frozen=True)
class Point:
    """One world of a space: the cube point, what was drawn (in words and numbers), and the run's
    overrides (the space's fixed ones, then the drawn values, typed) and events."""

    u: tuple[float, ...]
    values: dict[str, Any]
    overrides: tuple[Override, ...]
    events: tuple[dict[str, Any], ...] = ()

    def fault_class(self) -> str:
        """The point's class for tables: its fault kind, or "no fault"."""
        return str(self.values.get("fault", "no fault"))


@dataclass(frozen=True)
class Space:
    """A loaded space file: the scenario, the spec, the fixed overrides (the file's, then the
    command's, typed) and the drawn quantities."""

    path: Path
    name: str
    scenario: Path
    spec: Path
    overrides: tuple[Override, ...]
    seed: int
    time_limit: float
    description: str
    parameters: dict[str, Any]  # override target -> [low, high], {"choice": [...]} or a fixed value
    tables: dict[str, dict[str, Any]] = field(default_factory=dict)  # current, start, ... (checked)
    base: dict[str, float] = field(default_factory=dict)  # the scenario's values the decoder scales

    @property
    def dimensions(self) -> list[str]:
        """The names of the cube's coordinates, in order."""
        names = [n for n, v in self.parameters.items() if isinstance(v, list) or isinstance(v, dict)]
        for table, schema in (
            ("current", CURRENT_SCHEMA),
            ("start", START_SCHEMA),
            ("vessel", VESSEL_SCHEMA),
        ):
            names += [f"{table}.{k}" for k in schema if self.tables.get(table, {}).get(k) is not None]
        for key in ("scale", "offset"):
            if self.tables.get("calibration", {}).get(key) is not None:
                names += [f"calibration.{key}[{i}]" for i in range(1, 5)]
        if "fault" in self.tables:
            names += [f"fault.{k}" for k in ("occurs", "kind", "channel", "start", "size")]
        return names

    def decode(self, u: np.ndarray | list[float]) -> Point:
        """The world at cube point ``u`` (each coordinate in [0, 1])."""
        u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        if u.shape != (len(self.dimensions),):
            raise ValueError(
                f"{self.path}: a point of this space has {len(self.dimensions)} coordinates, got {u.shape}"
            )
        coordinate = dict(zip(self.dimensions, u.tolist(), strict=True))
        values: dict[str, Any] = {}
        overrides = list(self.overrides)

        def draw(name: str, spec: list[float]) -> float:
            return spec[0] + coordinate[name] * (spec[1] - spec[0])

        source = f"{self.path}: drawn"

        def put(target: str, value: Any) -> None:
            value = value.item() if isinstance(value, np.generic) else value  # a Python number
            values[target] = value
            overrides.append(Override(target, value, source))

        step = self.base["experiment.step"]
        for name, spec in self.parameters.items():
            if isinstance(spec, dict):
                choices = spec["choice"]
                value = choices[min(int(coordinate[name] * len(choices)), len(choices) - 1)]
            elif isinstance(spec, list):
                value = draw(name, spec)
                if name in ("experiment.stop", "experiment.start"):
                    value = round(value / step) * step
                elif all(isinstance(v, int) and not isinstance(v, bool) for v in spec):
                    value = round(value)
            else:
                value = spec
            put(name, value)
        current = self.tables.get("current")
        if current:
            speed, direction = (
                draw("current.speed", current["speed"]),
                math.radians(draw("current.direction_deg", current["direction_deg"])),
            )
            values["current_speed_m_s"], values["current_direction_deg"] = speed, math.degrees(direction)
            put("plume.current_u0", speed * math.cos(direction))
            put("plume.current_v0", speed * math.sin(direction))
            if current.get("turn_rate") is not None:
                put("plume.current_turn_rate", draw("current.turn_rate", current["turn_rate"]))
        start = self.tables.get("start")
        if start:
            distance = draw("start.distance", start["distance"])
            bearing = math.radians(draw("start.bearing_deg", start["bearing_deg"]))
            values["start_distance_m"] = distance
            put("usv.x0", self.base["plume.source_x"] + distance * math.cos(bearing))
            put("usv.y0", self.base["plume.source_y"] + distance * math.sin(bearing))
            put("usv.psi0", math.radians(draw("start.heading_deg", start["heading_deg"])))
            if start.get("speed") is not None:
                put("usv.u0", draw("start.speed", start["speed"]))
        vessel = self.tables.get("vessel")
        if vessel:
            scale = draw("vessel.mass_scale", vessel["mass_scale"])
            values["mass_scale"] = scale
            for name in ("mass_hull", "mass_payload", "inertia_z"):
                put(f"usv.{name}", scale * self.base[f"usv.{name}"])
        calibration = self.tables.get("calibration", {})
        for key in ("scale", "offset"):
            if calibration.get(key) is not None:
                for i in range(1, 5):
                    put(f"sensor.cal_{key}_error[{i}]", draw(f"calibration.{key}[{i}]", calibration[key]))
        events = []
        fault = self.tables.get("fault")
        if fault and coordinate["fault.occurs"] < fault["probability"]:
            kinds, channels = fault["kinds"], fault["channels"]
            kind = kinds[min(int(coordinate["fault.kind"] * len(kinds)), len(kinds) - 1)]
            channel = channels[min(int(coordinate["fault.channel"] * len(channels)), len(channels) - 1)]
            stop, begin = self.stop_of(values), self.base["experiment.start"]
            time = begin + round(draw("fault.start", fault["start"]) * (stop - begin) / step) * step
            time = min(time, stop - step)
            event: dict[str, Any] = {"time": time, "target": fault["target"].format(i=channel)}
            if kind == "dead":
                event |= {"action": "value", "value": 0.0}
            elif kind == "stuck":
                event |= {"action": "value", "value": draw("fault.size", fault["stuck_value"])}
            elif kind == "drift":
                event |= {"action": "offset", "value": 0.0, "rate": draw("fault.size", fault["drift_rate"])}
            else:
                period = max(step, round(draw("fault.size", fault["period"]) / step) * step)
                duty = fault["duty"][0] + coordinate["fault.start"] * (fault["duty"][1] - fault["duty"][0])
                event |= {"action": "intermittent", "value": 0.0, "period": period, "duty": duty}
            events.append(event)
            values |= {"fault": kind, "fault_channel": channel, "fault_start_s": time}
        return Point(tuple(u.tolist()), values, tuple(overrides), tuple(events))

    def stop_of(self, values: dict[str, Any]) -> float:
        """The mission's end for drawn ``values``."""
        return float(values.get("experiment.stop", self.base["experiment.stop"]))

    def sample(self, count: int, seed: int | None = None) -> np.ndarray:
        """``count`` independent uniform points of the cube (seeded by the space's seed by default)."""
        rng = np.random.default_rng(self.seed if seed is None else seed)
        return rng.random((count, len(self.dimensions)))


def load_space(path: str | Path, overrides: Sequence[Override | str] = ()) -> Space:
    """A space file, checked; ``overrides`` (the command's ``--set``: :class:`~plumecosim.schema.Override`
    objects, or ``KEY=VALUE`` texts parsed as ``--set`` parses them) come after its own.

    Raises
    ------
    ConfigError
        One line naming the file, the line, the key and what was expected; also for a drawn
        parameter the scenario does not have.
    """
    from plumecosim.runtime.system import SystemFileError, apply_overrides, load_system

    path = Path(path)
    text, data = read_toml(path, WHAT)
    for key in data:
        if key not in TABLES and key != "parameters":
            raise ConfigError(
                f"{path}: {key}: unknown table; {did_you_mean(key, [*TABLES, 'parameters'])}"
                f"expected [space], [parameters], {', '.join(f'[{t}]' for t in TABLES if t != 'space')}"
            )
    head = check_table(path, "space", data.get("space", {}), SPACE_SCHEMA, text)
    tables = {
        name: check_table(path, name, data[name], TABLES[name], text)
        for name in TABLES
        if name in data and name != "space"
    }
    parameters = data.get("parameters", {})
    if not isinstance(parameters, dict):
        raise ConfigError(f'{path}: parameters: expected a table of "comp.param" = [low, high]')
    parameters = _flatten(parameters)
    for name, spec in parameters.items():
        where = f"{path}: parameters.{name}"
        if isinstance(spec, list):
            check_value(
                where,
                _range(-math.inf, math.inf, name),
                [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in spec],
            )
        elif isinstance(spec, dict):
            if set(spec) != {"choice"} or not isinstance(spec["choice"], list) or not spec["choice"]:
                raise ConfigError(
                    f"{where}: {spec!r} is not allowed; expected [low, high], {{ choice = [...] }} or a value"
                )
    scenario = (path.parent / head["scenario"]).resolve()
    spec_path = (path.parent / head["spec"]).resolve()
    for target, what in ((scenario, "scenario"), (spec_path, "spec")):
        if not target.is_file():
            raise ConfigError(f"{path}: space.{what}: {target} does not exist; expected a {what} file")
    fixed = [*as_overrides(head["overrides"], f"{path}: [space] overrides"), *as_overrides(overrides)]
    try:
        system = load_system(scenario)
        system = apply_overrides(system, fixed) if fixed else system
        # every drawn target checked against the scenario, with a middle value
        probe = [Override(n, _middle(s), f"{path}: [parameters]") for n, s in parameters.items()]
        apply_overrides(system, probe)
    except SystemFileError as error:
        raise ConfigError(f"{path}: {error}") from None
    base = {
        "experiment.step": system.step,
        "experiment.start": system.start,
        "experiment.stop": system.stop,
    }
    for name in ("plume.source_x", "plume.source_y", "usv.mass_hull", "usv.mass_payload", "usv.inertia_z"):
        component, _, variable = name.partition(".")
        try:
            base[name] = float(system.parameter(component, variable))
        except (KeyError, TypeError, ValueError):
            base[name] = 0.0
    from plumecosim.mission.spec import load_spec

    load_spec(spec_path)  # its errors now, not in every run
    space = Space(
        path, head["name"], scenario, spec_path, tuple(fixed), head["seed"], head["time_limit"],
        head["description"], parameters, tables, base,
    )  # fmt: skip
    _check_worlds(space, system)
    return space


def _check_worlds(space: Space, system) -> None:
    """Decode the cube's corners and centre (every fault kind at each) and check their overrides and
    events against the scenario, so that a space whose worlds cannot run fails here, not in every run.

    Raises
    ------
    ConfigError
        Naming the space file and what its world got wrong.
    """
    from plumecosim.runtime.system import SystemFileError, apply_overrides, with_events

    names = space.dimensions
    corners = [np.zeros(len(names)), np.full(len(names), 0.5), np.ones(len(names)) - 1e-12]
    points = []
    for corner in corners:
        if "fault.occurs" in names:
            for k in range(len(space.tables["fault"]["kinds"])):
                u = corner.copy()
                u[names.index("fault.occurs")] = 0.0
                u[names.index("fault.kind")] = (k + 0.5) / len(space.tables["fault"]["kinds"])
                points.append(u)
        points.append(corner)
    for u in points:
        point = space.decode(u)
        try:
            with_events(
                apply_overrides(system, list(point.overrides[len(space.overrides) :])),  # the drawn ones
                list(point.events),
            )
        except SystemFileError as error:
            raise ConfigError(f"{space.path}: a world of this space cannot run: {error}") from None


def _middle(spec: Any) -> Any:
    if isinstance(spec, dict):
        return spec["choice"][0]
    if isinstance(spec, list):
        middle = (spec[0] + spec[1]) / 2
        return round(middle) if all(isinstance(v, int) and not isinstance(v, bool) for v in spec) else middle
    return spec


def _flatten(table: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in table.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and "choice" not in value:
            flat |= _flatten(value, name + ".")
        else:
            flat[name] = value
    return flat


def write_scenario(system, destination: Path, header: str) -> Path:
    """A scenario file at ``destination`` that runs ``system`` (its overrides and events included)
    with ``plumecosim run`` alone: the system's tables, FMU paths relative to the new file."""
    from plumecosim.schema import dump_toml

    data = {k: v for k, v in system.data.items() if k != "variants"}
    folder = destination.parent.resolve()
    source = Path(system.path).resolve().parent
    for table in data.get("components", {}).values():
        if isinstance(table.get("fmu"), str):
            table["fmu"] = os.path.relpath((source / table["fmu"]).resolve(), folder)
    destination.write_text("".join(f"# {line}\n" for line in header.splitlines()) + dump_toml(data))
    return destination
