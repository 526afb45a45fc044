"""System files: which components, their parameters, the connections, what to record.

A system file is TOML, written by hand::

    [experiment]
    start = 0.0
    stop = 10.0
    step = 0.01
    scheme = "gauss-seidel"          # or "jacobi"
    # order = ["a", "b"]             # Gauss-Seidel order; default: derived from the connections

    [components.a]
    fmu = "../fmus/Lag.fmu"          # relative to this file
    parameters = { T = 1.0, x0 = 1.0 }

    [components.b]
    fmu = "../fmus/Lag.fmu"
    parameters = { T = 0.5, gain = -1.0 }
    decimation = 2                   # steps every 2 base steps with step 2*h
    # exchange_every_step = true     # but its inputs set and outputs read every base step
    required_inputs = true           # every input must be connected

    [components.src]
    python = "plumecosim.runtime.components:StepSource"

    connections = ["a.y -> b.u", "b.y -> a.u"]   # at top level, before the tables
    # "a.x -> b.u", x[1..n] and u[1..n] arrays of equal size: connects x[i] -> u[i] for every i

    [record]
    signals = ["a.*", "b.y"]
    decimation = 1                   # or interval = 0.1 (a multiple of step)
    flush_every = 1000

    [scenario]                       # optional: mission settings read by plumecosim.mission.scenario
    transient = 20.0

    [variants.b.slow]                # optional: `--set b=slow` replaces [components.b] by this table
    fmu = "../fmus/Lag.fmu"
    parameters = { T = 5.0 }

    [[events]]                       # optional, any number: time-triggered overrides (sensor faults)
    time = 2.0                       # s, on the macro-step grid start + k*step, within [start, stop]
    target = "a.y"                   # comp.variable: an input or an output; an array name (b.x for
                                     # x[1..n]) overrides each element; an Integer, Boolean or
                                     # Enumeration takes value (an item name too), hold, intermittent
    action = "offset"                # value | hold | offset | scale | intermittent
    value = 0.5                      # value: the constant; offset: the bias; scale: the factor;
                                     # intermittent: what the variable reads in the on-part
    rate = 0.1                       # offset only: a drift, adds rate*(t - time)
    # period = 1.0, duty = 0.2       # intermittent only: the first duty*period of every period
    until = 3.0                      # optional, s on the grid, > time: the override ends (default:
                                     # at the end of the run)

An event on an **input** changes the value the component receives for its steps from ``time`` on,
whatever is connected to it (an unconnected input's base value is its start value); the master reads
an input back after the step, so the recorded input shows it from ``time + step``. An event on an
**output** changes the output's value from ``time`` on everywhere it is seen: every connection it
feeds and the recorder. Several events on one variable compose in file order; ``hold`` freezes the
value the variable had when the event first acted. Each event is recorded as ``events.active_<i>``
(1 while in effect, i from 1 in file order; the name ``events`` is then not a component name) and
described in ``results.nc`` (the global attribute ``events``, JSON; ``event_*`` attributes on the
flag). A ``base`` file's ``[[events]]`` are replaced by the including file's, as every list is.
Semantics in :mod:`plumecosim.runtime.events`; from Python, :func:`with_events` adds
:class:`~plumecosim.runtime.events.Event` objects (or tables, :func:`parse_events`) to a system.

Everything is checked against the components' variable declarations before anything runs; each
problem raises a :class:`SystemFileError` with one line ``file: key: what was wrong; expected ...``.
"""

from __future__ import annotations

import copy
import difflib
import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from plumecosim.errors import PlumecosimError
from plumecosim.paths import FMUS_DIR, fmu_file
from plumecosim.runtime.components import (
    Component,
    FMUComponent,
    RunReuse,
    VariableInfo,
    fmu_variables,
    load_python_class,
)
from plumecosim.runtime.events import FLAG_COMPONENT, Event, EventCheckError, check_events, to_toml
from plumecosim.schema import ConfigError, Field, Override, as_overrides, check_table, did_you_mean

SCHEMES = ("gauss-seidel", "jacobi")
SETTABLE_CAUSALITIES = ("parameter", "input")

#: The system file's top level (the tables' contents are checked by their own schemas)
TOP_SCHEMA = {
    "experiment": Field(dict, "the run's times and scheme", default=None),
    "components": Field(dict, "[components.<name>] tables", default=None),
    "connections": Field(list, '"a.y -> b.u" strings', default=[]),
    "record": Field(dict, "what to record", default={}),
    "scenario": Field(dict, "mission settings (plumecosim.mission.scenario)", default={}),
    "variants": Field(dict, "[variants.<component>.<name>] tables", default={}),
    "events": Field(object, "[[events]] tables (plumecosim.runtime.events checks them)", default=None),
}
_TOP_KEYS = set(TOP_SCHEMA)
#: ``[experiment]``
EXPERIMENT_SCHEMA = {
    "start": Field(float, "start time", default=0.0, unit="seconds"),
    "stop": Field(float, "the stop time, e.g. stop = 10.0", unit="seconds"),
    "step": Field(float, "the base macro step, e.g. step = 0.01", unit="seconds"),
    "scheme": Field(str, "co-simulation scheme", default="gauss-seidel", choices=SCHEMES),
    "order": Field(list, "Gauss-Seidel order of the components", default=None, items=str),
}


def _nonblank(value: str) -> bool:
    return bool(value.strip())


#: ``[components.<name>]``, its keys other than the model's parameters (checked against the model)
COMPONENT_SCHEMA = {
    "fmu": Field(
        str,
        "the FMU, relative to this file",
        default=None,
        check=(_nonblank, "a path"),
        example='"../fmus/Plume.fmu"',
    ),
    "python": Field(
        str, "a Python component", default=None, check=(_nonblank, "module:Class"), example='"module:Class"'
    ),
    "parameters": Field(dict, "start values by name", default={}, example="{ T = 1.0 }"),
    "decimation": Field(int, "base steps per step of the component", default=1, low=1),
    "exchange_every_step": Field(bool, "inputs set, outputs read every base step", default=False),
    "required_inputs": Field(bool, "every input must be connected", default=False),
}
#: ``[record]``
RECORD_SCHEMA = {
    "signals": Field(list, "the recorded signals", default=None, items=str, example='["a.*", "b.y"]'),
    "decimation": Field(int, "base steps per record", default=1, low=1),
    "interval": Field(float, "time between records", default=None, unit="seconds"),
    "flush_every": Field(int, "records per write", default=1000, low=1),
}


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``base`` with the tables of ``over`` merged in, key by key (lists and values replaced)."""
    merged = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = _merge(merged[key], value)
        else:
            merged[key] = value
    return merged


MAX_BASE_DEPTH = 100
"""The most files a chain of ``base`` files may hold."""


def _read_with_base(path: Path, seen: tuple[Path, ...] = ()) -> tuple[str, dict[str, Any]]:
    """Text and data of a system file; ``base = "other.toml"`` merges this file over another one.

    The base's relative ``fmu`` paths are relative to the base file's own folder.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise SystemFileError(f"{path}: cannot read: {error.strerror}") from None
    except UnicodeDecodeError as error:
        raise SystemFileError(
            f"{path}: byte {error.object[error.start]:#04x} at offset {error.start} is not UTF-8; "
            "expected a UTF-8 TOML file"
        ) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise SystemFileError(f"{path}: not valid TOML: {error}") from None
    if "base" not in data:
        return text, data
    base = path.parent / str(data.pop("base"))
    if base.resolve() in seen:
        raise _fail(path, "base", f"{base} includes itself; expected a chain of distinct files")
    if len(seen) + 1 >= MAX_BASE_DEPTH:
        raise _fail(
            path,
            "base",
            f"the chain of base files from {seen[0]} is deeper than {MAX_BASE_DEPTH} files; "
            f"expected at most {MAX_BASE_DEPTH}",
        )
    if not base.is_file():
        raise _fail(path, "base", f"file {base} does not exist; expected a system file to build on")
    base_text, base_data = _read_with_base(base, (*seen, path.resolve()))
    merged = _merge(_rebased(base_data, base.parent), data)
    return f"# base: {base}\n{base_text}\n# {path}\n{text}", merged


def _rebased(data: dict[str, Any], folder: Path) -> dict[str, Any]:
    """``data`` with its relative ``fmu`` paths (components and variants) made absolute from ``folder``
    (a bare name of a package FMU: that FMU, :func:`~plumecosim.paths.fmu_file`)."""
    tables = [*data.get("components", {}).values()]
    tables += [t for options in data.get("variants", {}).values() for t in options.values()]
    for table in tables:
        if isinstance(table, dict) and isinstance(table.get("fmu"), str):
            table["fmu"] = str(fmu_file(folder, table["fmu"]))
    return data


COMPONENT_KEYS = tuple(COMPONENT_SCHEMA)


class SystemFileError(PlumecosimError, ValueError):
    """A system file (or override) that cannot be used: ``file: key: what was wrong; expected ...``."""


@dataclass
class ComponentSpec:
    """One ``[components.<name>]`` table."""

    name: str
    fmu: Path | None = None
    python: str | None = None
    parameters: dict[str, Any] = field(default_factory=dict)
    decimation: int = 1
    required_inputs: bool = False
    #: inputs set and outputs read at every base step, though the component steps every ``decimation``
    exchange_every_step: bool = False


@dataclass(frozen=True)
class Connection:
    """``source.output -> target.input``."""

    source: str
    output: str
    target: str
    input: str
    scale: float = 1.0  # input = scale * output + shift: the units' BaseUnit factors and offsets
    shift: float = 0.0

    def __str__(self) -> str:
        return f"{self.source}.{self.output} -> {self.target}.{self.input}"


@dataclass
class System:
    """A parsed and checked system file."""

    path: Path
    text: str
    start: float
    stop: float
    step: float
    scheme: str
    order: list[str] | None
    components: dict[str, ComponentSpec]
    connections: list[Connection]
    record_signals: list[str]
    record_decimation: int = 1
    flush_every: int = 1000
    variables: dict[str, dict[str, VariableInfo]] = field(default_factory=dict, repr=False)
    scenario: dict[str, Any] = field(default_factory=dict)
    variants: dict[str, dict[str, dict[str, Any]]] = field(default_factory=dict)
    data: dict[str, Any] = field(default_factory=dict, repr=False)  # the parsed file, bases merged
    notes: list[str] = field(default_factory=list)  # what overrides made unused, for validate_system
    #: the ``[[events]]``, checked, in file order (:mod:`plumecosim.runtime.events`)
    events: tuple[Event, ...] = ()
    #: what the FMU components :meth:`make_components` makes reuse from the runs before (None: nothing;
    #: a study's warm worker sets its process's); the copies :func:`apply_overrides` and
    #: :func:`with_events` make keep it
    reuse: RunReuse | None = field(default=None, repr=False, compare=False)

    def file_text(self) -> str:
        """The system file's own text, without its bases' (:attr:`text` holds them all): where the
        lines an error names are."""
        return _own_text(self.path, self.text)

    @property
    def n_steps(self) -> int:
        """Number of base macro steps from start to stop."""
        return round((self.stop - self.start) / self.step)

    def recorded(self) -> list[tuple[str, str]]:
        """``(component, variable)`` of every recorded signal, wildcards expanded, in file order.

        ``comp.*`` stands for the component's numeric inputs, outputs and locals that are not
        constants; its parameters do not change during a run and are kept once, in the run's
        metadata; the independent variable is the time axis.
        """
        out: dict[tuple[str, str], None] = {}
        for signal in self.record_signals:
            comp, _, var = signal.partition(".")
            if var == "*":
                names = [
                    n
                    for n, v in self.variables[comp].items()
                    if v.type != "String"
                    and v.causality in ("input", "output", "local")
                    and v.variability != "constant"
                ]
            else:
                names = [var]
            out.update(dict.fromkeys((comp, n) for n in names))
        return list(out)

    def parameter(self, component: str, name: str) -> Any:
        """A parameter's value as the run uses it: the system file's value, else the component's
        start value (``None`` if it declares none)."""
        given = self.components[component].parameters
        return given[name] if name in given else self.variables[component][name].start

    def parameter_values(self) -> dict[str, tuple[float, str]]:
        """``{"comp.param": (value, unit)}`` of every numeric parameter as the run uses it
        (:meth:`parameter`)."""
        values = {}
        for comp, variables in self.variables.items():
            for name, v in variables.items():
                if v.causality == "parameter" and v.type != "String":
                    value = self.parameter(comp, name)
                    if value is not None:
                        values[f"{comp}.{name}"] = (float(value), v.unit or "1")
        return values

    def unconnected_inputs(self) -> list[str]:
        """``comp.var`` of every input that no connection drives (it keeps its start value)."""
        driven = {(c.target, c.input) for c in self.connections}
        return [
            f"{comp}.{n}"
            for comp, vs in self.variables.items()
            for n, v in vs.items()
            if v.causality == "input" and (comp, n) not in driven
        ]

    def make_components(self) -> dict[str, Component]:
        """Instantiate the Python objects of every component (FMUs are loaded, not yet set up; they
        share :attr:`reuse` if it is set)."""
        made: dict[str, Component] = {}
        for name, spec in self.components.items():
            if spec.fmu is not None:
                made[name] = FMUComponent(name, spec.fmu, reuse=self.reuse)
            else:
                made[name] = load_python_class(spec.python, self.path.parent)(name)
        return made


MAX_STEPS = 10**8  # more base steps than this would not fit the recorder's memory nor finish in a day


def _fail(path: Path | str, key: str, message: str) -> SystemFileError:
    return SystemFileError(f"{path}: {key}: {message}")


def _checked(path: Path | str, section: str, table: Any, schema: dict[str, Field], lines: str | None):
    """``table`` checked against ``schema`` (:func:`plumecosim.schema.check_table`), as a SystemFileError."""
    try:
        return check_table(path, section, table, schema, lines)
    except ConfigError as error:
        raise SystemFileError(str(error)) from None


def _own_text(path: Path, text: str) -> str:
    """The part of a system's text that is the file's own (after its bases'): where its lines are."""
    return text.rpartition(f"\n# {path}\n")[2] if text.startswith("# base: ") else text


def read_system_data(path: str | Path) -> dict[str, Any]:
    """The data of a system file with its chain of ``base`` files merged in, unchecked.

    Raises
    ------
    SystemFileError
        If a file of the chain cannot be read or the chain is wrong.
    """
    return _read_with_base(Path(path))[1]


def load_system(path: str | Path) -> System:
    """Read and check a system file.

    Parameters
    ----------
    path : str or Path
        The TOML system file.

    Returns
    -------
    System
        The checked system.

    Raises
    ------
    SystemFileError
        On the first problem found, as one line naming the file and the key.
    """
    path = Path(path)
    text, data = _read_with_base(path)
    return _build(path, text, data)


def _build(path: Path, text: str, data: dict[str, Any], lines: str | None = "") -> System:
    """The checked system of a file's data; ``lines`` is the text whose lines errors name (default:
    the file's own part of ``text``; None: no lines, as after overrides)."""
    lines = _own_text(path, text) if lines == "" else lines
    top = _checked(path, "", data, TOP_SCHEMA, lines)
    if top["experiment"] is None:
        raise _fail(path, "experiment", "missing table; expected [experiment] with start, stop, step")
    exp = _checked(path, "experiment", data["experiment"], EXPERIMENT_SCHEMA, lines)
    start, stop, step, scheme, order = (exp[k] for k in ("start", "stop", "step", "scheme", "order"))
    comps_data = data.get("components")
    if not isinstance(comps_data, dict) or not comps_data:
        raise _fail(path, "components", "no components; expected at least one [components.<name>] table")
    components: dict[str, ComponentSpec] = {}
    variables: dict[str, dict[str, VariableInfo]] = {}
    for name, table in comps_data.items():
        key = f"components.{name}"
        if not name.isidentifier():
            raise _fail(path, key, "component name must be an identifier; expected letters, digits, _")
        if not isinstance(table, dict):
            raise _fail(path, key, "expected a table with fmu or python")
        values = _checked(path, key, table, COMPONENT_SCHEMA, lines)
        if (values["fmu"] is None) == (values["python"] is None):
            raise _fail(path, key, 'expected exactly one of fmu = "path.fmu" or python = "module:Class"')
        spec = ComponentSpec(
            name,
            decimation=values["decimation"],
            required_inputs=values["required_inputs"],
            exchange_every_step=values["exchange_every_step"],
        )
        if values["fmu"] is not None:
            spec.fmu = fmu_file(path.parent, table["fmu"])
            if not spec.fmu.is_file() and spec.fmu.parent == FMUS_DIR:
                from plumecosim.toolchain.build import build_on_first_use

                build_on_first_use()
            if not spec.fmu.is_file():
                raise _fail(
                    path,
                    f"{key}.fmu",
                    f"file {spec.fmu} does not exist; expected a built .fmu (run `plumecosim build`)",
                )
            try:
                variables[name] = fmu_variables(spec.fmu)
            except Exception as error:
                raise _fail(path, f"{key}.fmu", f"cannot read the model description: {error}") from None
        else:
            spec.python = table["python"]
            try:
                cls = load_python_class(spec.python, path.parent)
            except ValueError as error:
                raise _fail(path, f"{key}.python", str(error)) from None
            variables[name] = cls.declarations()  # no instance: a HIL class may open a port
        for pname, value in values["parameters"].items():
            spec.parameters[pname] = _check_value(
                path, f"{key}.parameters.{pname}", variables[name], pname, value
            )
        components[name] = spec

    if order is not None:
        if not isinstance(order, list) or sorted(order) != sorted(components):
            raise _fail(
                path,
                "experiment.order",
                f"{order!r} is not a permutation of the components; "
                f"expected each of {sorted(components)} once",
            )
    if scheme == "jacobi" and order is not None:
        raise _fail(
            path, "experiment.order", "an order is meaningless for the Jacobi scheme; expected no order"
        )

    notes: list[str] = []
    connections = _connections(path, top["connections"], variables, notes)
    for name, spec in components.items():
        if spec.required_inputs:
            driven = {c.input for c in connections if c.target == name}
            open_inputs = [
                n for n, v in variables[name].items() if v.causality == "input" and n not in driven
            ]
            if open_inputs:
                raise _fail(
                    path,
                    f"components.{name}.required_inputs",
                    f"inputs {open_inputs} are not connected; expected a connection to each input",
                )

    record = data.get("record", {})
    if not isinstance(record, dict):
        raise _fail(path, "record", "expected a table [record]")
    recorded = _checked(path, "record", record, RECORD_SCHEMA, lines)
    signals = recorded["signals"] if recorded["signals"] is not None else [f"{c}.*" for c in components]
    for signal in signals:
        comp, dot, var = signal.partition(".")
        if not dot or comp not in variables:
            raise _fail(
                path,
                "record.signals",
                f"'{signal}' names no component; expected one of {sorted(variables)} as comp.var or comp.*",
            )
        if var != "*" and var not in variables[comp]:
            raise _fail(path, "record.signals", f"'{signal}': component '{comp}' has no variable '{var}'")
        if var != "*" and variables[comp][var].type == "String":
            raise _fail(path, "record.signals", f"'{signal}' is a String; expected a numeric variable")
    if "decimation" in record and "interval" in record:
        raise _fail(path, "record", "both decimation and interval given; expected one of them")
    record_decimation, flush_every = recorded["decimation"], recorded["flush_every"]
    scenario, variants = top["scenario"], top["variants"]
    for comp, options in variants.items():
        if comp not in components or not isinstance(options, dict):
            raise _fail(
                path,
                f"variants.{comp}",
                f"expected [variants.<component>.<name>] with <component> one of {sorted(components)}",
            )
    system = System(
        path,
        text,
        start,
        stop,
        step,
        scheme,
        order,
        components,
        connections,
        signals,
        record_decimation,
        flush_every,
        variables,
        scenario,
        variants,
    )
    system.data = copy.deepcopy(data)
    system.notes = notes
    _check_timing(system, recorded["interval"])
    if "events" in data:
        system.events = _events(path, data["events"], system)
    return system


def _events(where: Path | str, items: Any, system: System) -> tuple[Event, ...]:
    """``items`` (the ``[[events]]`` tables) checked against ``system``; errors name ``where``."""
    if items and FLAG_COMPONENT in system.components:
        raise _fail(
            where,
            f"components.{FLAG_COMPONENT}",
            f"the name '{FLAG_COMPONENT}' is taken by the recorded event flags of [[events]]; "
            "expected another component name",
        )
    try:
        return check_events(items, system.variables, system.start, system.stop, system.step)
    except EventCheckError as error:
        raise _fail(where, error.key, error.message) from None


def parse_events(system: System, items: list[dict[str, Any]], source: str | None = None) -> tuple[Event, ...]:
    """Events from tables as a system file's ``[[events]]`` gives them (a list of dicts), checked
    against ``system`` with the file's checks and messages; ``source`` names them in errors
    (default: the system file)."""
    return _events(source or system.path, items, system)


def with_events(system: System, events: list[Event | dict[str, Any]], source: str | None = None) -> System:
    """A copy of ``system`` with ``events`` (:class:`Event` objects or tables) after its own.

    Pure: ``system`` is unchanged. The events are checked as a file's are (errors name ``source``,
    default the system file), kept in the copy's data (so :func:`apply_overrides` keeps them) and
    appended to its text as ``[[events]]`` tables (so a run's ``system_file`` shows them).
    """
    added = parse_events(system, [e.as_dict() if isinstance(e, Event) else e for e in events], source)
    new = copy.copy(system)  # the variable declarations are shared (read only); the rest is copied
    new.components = copy.deepcopy(system.components)
    new.connections, new.record_signals = list(system.connections), list(system.record_signals)
    new.scenario, new.variants = copy.deepcopy(system.scenario), copy.deepcopy(system.variants)
    new.data = copy.deepcopy(system.data)
    new.data["events"] = [*new.data.get("events", []), *(e.as_dict() for e in added)]
    new.events = (*system.events, *added)
    new.notes = list(system.notes)
    new.text = system.text + "\n# events added by with_events\n" + to_toml(list(added))
    return new


def system_from_data(path: str | Path, text: str, data: dict[str, Any]) -> System:
    """Check and build a system from the parsed tables of a system file (``data``, as TOML gives
    them); ``path`` names the source in every error and relative paths resolve from its folder."""
    return _build(Path(path), text, data)


def _check_value(path, key: str, variables: dict[str, VariableInfo], name: str, value: Any) -> Any:
    v = variables.get(name)
    if v is None:
        settable = sorted(n for n, x in variables.items() if x.causality in SETTABLE_CAUSALITIES)
        nearest = difflib.get_close_matches(name, settable, n=3, cutoff=0.0)
        raise _fail(
            path,
            key,
            f"no variable '{name}' in this component; {did_you_mean(name, settable)}the nearest of its "
            f"{len(settable)} settable ones: {', '.join(nearest)} (all: `plumecosim info FMU`)",
        )
    settable = v.causality in SETTABLE_CAUSALITIES or v.initial in ("exact", "approx")
    if not settable or v.variability == "constant":
        raise _fail(
            path,
            key,
            f"'{name}' has causality {v.causality}; expected a parameter, an input or a variable with "
            'initial="exact" or "approx"',
        )
    if v.type == "Enumeration":
        items = dict(v.items)
        if isinstance(value, str) and value in items:
            return items[value]
        if not (isinstance(value, int) and not isinstance(value, bool) and value in items.values()):
            raise _fail(
                path, key, f"{value!r} is not an item of {name}; expected one of {items} (name or value)"
            )
        return value
    expected = {
        "Real": "a real number",
        "Integer": "an integer",
        "Boolean": "true or false",
        "String": "a string",
    }
    ok = {
        "Real": isinstance(value, int | float) and not isinstance(value, bool),
        "Integer": isinstance(value, int) and not isinstance(value, bool),
        "Boolean": isinstance(value, bool),
        "String": isinstance(value, str),
    }[v.type]
    if not ok:
        raise _fail(path, key, f"{value!r} has the wrong type; expected {expected[v.type]} ({v.type})")
    return float(value) if v.type == "Real" else value


def _connections(
    path, items: Any, variables: dict[str, dict[str, VariableInfo]], notes: list[str]
) -> list[Connection]:
    if not isinstance(items, list):
        raise _fail(path, "connections", 'expected a list of "a.y -> b.u" strings')
    connections: list[Connection] = []
    driven: dict[tuple[str, str], str] = {}
    for item in _array_elements(path, items, variables):
        key = "connections"
        parts = item.split("->")
        ends = []
        for part, causality in zip(parts, ("output", "input"), strict=True):
            comp, dot, var = part.strip().partition(".")
            if not dot or not var:
                raise _fail(path, key, f"'{item}': '{part.strip()}' is malformed; expected comp.variable")
            if comp not in variables:
                raise _fail(
                    path,
                    key,
                    f"'{item}': unknown component '{comp}'; {did_you_mean(comp, variables)}"
                    f"expected one of {sorted(variables)}",
                )
            if var not in variables[comp]:
                raise _fail(path, key, f"'{item}': component '{comp}' has no variable '{var}'")
            v = variables[comp][var]
            if v.causality != causality:
                raise _fail(
                    path,
                    key,
                    f"'{item}': {comp}.{var} has causality {v.causality}; expected "
                    f"an {causality} on the {'left' if causality == 'output' else 'right'}",
                )
            ends.append((comp, var, v))
        (sc, so, sv), (tc, ti, tv) = ends
        integers = {"Integer", "Enumeration"}
        if (sv.type != tv.type and {sv.type, tv.type} != integers) or sv.type == "String":
            raise _fail(
                path, key, f"'{item}': types {sv.type} -> {tv.type} differ; expected equal numeric types"
            )
        scale, shift = _unit_conversion(path, key, item, sv, tv, notes)
        if (tc, ti) in driven:
            raise _fail(
                path,
                key,
                f"'{item}': input {tc}.{ti} is already driven by {driven[(tc, ti)]}; "
                "expected one connection per input",
            )
        driven[(tc, ti)] = f"{sc}.{so}"
        connections.append(Connection(sc, so, tc, ti, scale, shift))
    return connections


def _array_elements(path, items: list, variables: dict[str, dict[str, VariableInfo]]) -> list[str]:
    """The connection list with every array connection ``a.x -> b.y`` (``x[1..n]``, ``y[1..n]``)
    expanded to its element connections ``a.x[i] -> b.y[i]``."""
    out = []
    for item in items:
        parts = item.split("->") if isinstance(item, str) else []
        if len(parts) != 2:
            raise _fail(path, "connections", f'{item!r} is malformed; expected "comp.output -> comp.input"')
        sizes = []
        for part in parts:
            comp, _, var = part.strip().partition(".")
            names = variables.get(comp, {})
            n = 0
            while var and var not in names and f"{var}[{n + 1}]" in names:
                n += 1
            sizes.append(n)
        if sizes == [0, 0]:
            out.append(item)
            continue
        (source, target), (m, n) = (p.strip() for p in parts), sizes
        if m != n:
            raise _fail(
                path,
                "connections",
                f"'{item}': {source} has {m or 'no'} elements and {target} has {n or 'no'}; "
                "expected arrays of equal size",
            )
        out += [f"{source}[{i}] -> {target}[{i}]" for i in range(1, n + 1)]
    return out


def _unit_conversion(path, key: str, item: str, sv: VariableInfo, tv: VariableInfo, notes: list[str]):
    """``(scale, shift)`` from the output's unit to the input's, or an error if they are not alike.

    Units are alike when both declare the same name, or both have a ``<BaseUnit>`` with the same
    SI exponents (the value is then converted by the factors and offsets). A unit on one side
    only is a note (a warning), not an error.
    """
    if sv.unit == tv.unit:
        return 1.0, 0.0
    if sv.unit is None or tv.unit is None:
        notes.append(f"connection '{item}': unit '{sv.unit or '-'}' -> '{tv.unit or '-'}' on one side only")
        return 1.0, 0.0
    if sv.base_unit is None or tv.base_unit is None or sv.base_unit[:8] != tv.base_unit[:8]:
        raise _fail(
            path,
            key,
            f"'{item}': unit '{sv.unit}' -> '{tv.unit}' differ in their BaseUnit; expected equal units "
            "or units of the same base unit",
        )
    (fs, os_), (ft, ot) = sv.base_unit[8:], tv.base_unit[8:]
    return fs / ft, (os_ - ot) / ft


def _check_timing(system: System, interval: Any) -> None:
    path = system.path
    if not (system.step > 0 and math.isfinite(system.step)):
        raise _fail(
            path, "experiment.step", f"{system.step} is not allowed; expected a positive step in seconds"
        )
    if not system.stop > system.start:
        raise _fail(
            path,
            "experiment.stop",
            f"{system.stop} is not after start = {system.start}; expected stop > start",
        )
    n = (system.stop - system.start) / system.step
    if n > MAX_STEPS:
        raise _fail(
            path,
            "experiment.stop",
            f"(stop - start) / step = {n:.3g} steps; expected at most {MAX_STEPS:.0e}",
        )
    if abs(n - round(n)) > 1e-9 * max(1.0, abs(n)):
        raise _fail(
            path,
            "experiment.stop",
            f"stop - start = {system.stop - system.start} is not a multiple of "
            f"step = {system.step} within 1e-9; expected an integer number of steps",
        )
    for name, spec in system.components.items():
        if round(n) % spec.decimation:
            raise _fail(
                path,
                f"components.{name}.decimation",
                f"{spec.decimation} does not divide the {round(n)} steps; expected a divisor of that count",
            )
    if interval is not None:
        m = interval / system.step
        if interval <= 0 or abs(m - round(m)) > 1e-9 * max(1.0, m):
            raise _fail(
                path,
                "record.interval",
                f"{interval} is not allowed; expected a positive multiple of step = {system.step}",
            )
        system.record_decimation = round(m)


def apply_overrides(system: System, overrides: Sequence[Override | str]) -> System:
    """A copy of ``system`` with overrides applied and re-checked.

    Parameters
    ----------
    system : System
        A loaded system.
    overrides : list of Override or str
        :class:`~plumecosim.schema.Override` objects (typed values: what code builds, what the
        command line's ``--set`` becomes), or ``"comp.parameter=value"`` / ``"experiment.key=value"``
        strings read as ``--set`` reads them (:meth:`Override.parse`: TOML values, bare words as
        strings). A value :data:`~plumecosim.schema.REMOVE` (``"experiment.order="``) removes the
        key; a component's name with one of its ``[variants]`` swaps it;
        ``experiment.scheme=jacobi`` drops the file's ``order`` (unused by Jacobi) and says so in
        :func:`validate_system`.
    """
    for item in overrides:
        if isinstance(item, str) and "=" not in item:
            raise SystemFileError(
                f"{system.path}: --set {item}: malformed; expected comp.variable=value or "
                "experiment.key=value"
            )
    overrides = as_overrides(overrides)
    swaps = [o for o in overrides if "." not in o.key and o.key in system.variants]
    if swaps and len(swaps) < len(overrides):  # swap components first: later keys name the new ones
        return apply_overrides(apply_overrides(system, swaps), [o for o in overrides if o not in swaps])
    data = copy.deepcopy(system.data)
    for item in overrides:
        key, where = item.key, item.where
        if "." not in key and key in data.get("variants", {}):
            options = data["variants"][key]
            choice = item.value if isinstance(item.value, str) else ""
            if choice not in options:
                raise SystemFileError(
                    f"{system.path}: {where}: unknown variant '{choice}' of component '{key}'; "
                    f"{did_you_mean(choice, options)}expected one of {sorted(options)}"
                )
            data["components"][key] = dict(options[choice])
            continue
        if "." not in key:
            raise SystemFileError(
                f"{system.path}: {where}: malformed; expected comp.variable=value or experiment.key=value"
            )
        head, _, tail = key.partition(".")
        if item.removes:  # "key=": remove the key (back to its default)
            table = data.get("components", {}).get(head, {}).get("parameters", {})
            table = data.get(head, {}) if head in ("experiment", "record", "scenario") else table
            if tail not in table:
                raise SystemFileError(f"{system.path}: {where}: there is no {key} to remove")
            del table[tail]
            continue
        value = copy.deepcopy(item.value)
        if head in ("experiment", "record", "scenario"):
            data.setdefault(head, {})[tail] = value
        elif head in data.get("components", {}):
            variables = system.variables[head]
            _check_value(system.path, where, variables, tail, value)
            driven = [c for c in system.connections if (c.target, c.input) == (head, tail)]
            if driven and variables[tail].causality == "input":
                raise SystemFileError(
                    f"{system.path}: {where}: an input driven by {driven[0]}, which sets it at every "
                    "step; expected a parameter or an unconnected input"
                )
            data["components"][head].setdefault("parameters", {})[tail] = value
        else:
            raise SystemFileError(
                f"{system.path}: {where}: unknown component '{head}'; "
                f"{did_you_mean(head, [*system.components, 'experiment'])}expected experiment or "
                f"one of {sorted(system.components)}"
            )
    notes = list(system.notes)
    experiment = data.get("experiment", {})
    if experiment.get("scheme") == "jacobi" and "order" in experiment:
        notes.append(f"experiment.order = {experiment.pop('order')!r} is unused by the Jacobi scheme")
    written = " ".join(o.text for o in overrides)
    try:
        new = _build(system.path, system.text, data, lines=None)  # the file's lines hold no override
    except SystemFileError as error:
        culprit = next((o for o in overrides if f": {o.key}:" in str(error)), None)
        if culprit is not None:  # the value an override gave: say which
            raise SystemFileError(f"{error} (from {culprit.where})") from None
        if f"{system.path}: events" not in str(error):
            raise
        # an event the overrides made invalid (a shorter run, another step): never dropped, refused
        raise SystemFileError(f"{error} (after --set {written})") from None
    new.text = system.text + "\n# command-line overrides: " + written + "\n"
    new.notes += [n for n in notes if n not in new.notes]
    new.reuse = system.reuse
    return new


def validate_system(system: System) -> list[str]:
    """Notes about a checked system that are allowed but worth knowing (unconnected inputs, events)."""
    return [
        *system.notes,
        *(f"input {name} is not connected; it keeps its start value" for name in system.unconnected_inputs()),
        *(f"event {i}: {event.describe()}" for i, event in enumerate(system.events, 1)),
    ]
