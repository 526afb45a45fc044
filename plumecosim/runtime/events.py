"""Time-triggered events: overrides of an input or an output from a given time (sensor faults).

The anchor is libcosim's scenario files and manipulators. A system file's ``[[events]]`` tables
(:mod:`plumecosim.runtime.system` documents the format) become :class:`Event` objects, checked by
:func:`check_events`; :class:`EventSchedule` is what :class:`~plumecosim.runtime.master.FixedStepMaster`
applies during a run.

Semantics, on the tick grid ``t_k = t0 + k*h`` (``k0`` the tick of ``time``, ``k1`` that of ``until``):

- an event is *in effect* at tick ``k`` when ``k0 <= k < k1`` (and, for ``intermittent``, in the
  first ``duty * period`` of each ``period`` counted from ``time``);
- on an **input**, it changes the value the component receives for its steps from ``t_k``, whatever
  is connected to the input (an unconnected input's base value is its start value); the master reads
  an input back after the step, so its recorded value at ``t`` is what it received for the step that
  ended at ``t``, and shows the override from ``time + step`` on;
- on an **output**, it changes the output's value at ``t_k`` everywhere it is seen: every connection
  it feeds and the recorder (the output's own value, read from the component, goes on unchanged
  underneath: an offset is not applied twice to a decimated component's held output);
- several events on one variable compose in file order, each transforming the value the previous
  ones gave: ``value`` replaces it, ``hold`` freezes the value it had when the event first acted,
  ``offset`` adds ``value + rate * (t - time)``, ``scale`` multiplies it by ``value``,
  ``intermittent`` replaces it by ``value`` in the first ``duty`` of each ``period``;
- a target that names an array (``sensor.c_meas`` for ``c_meas[1..4]``) is overridden element by
  element (a ``hold`` freezes each element's own value).

Each event is recorded as the signal ``events.active_<i>`` (1 while in effect, else 0).
"""

from __future__ import annotations

import difflib
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

#: what an event can do to its target, and the keys each action takes besides time, target, action, until
ACTIONS: dict[str, tuple[str, ...]] = {
    "value": ("value",),
    "hold": (),
    "offset": ("value", "rate"),
    "scale": ("value",),
    "intermittent": ("value", "period", "duty"),
}
#: the keys an action requires (offset needs at least one of value and rate)
_REQUIRED = {"value": ("value",), "scale": ("value",), "intermittent": ("value", "period", "duty")}
KEYS = ("time", "target", "action", "value", "rate", "period", "duty", "until")
#: the pseudo-component of the recorded event flags
FLAG_COMPONENT = "events"


@dataclass(frozen=True)
class Event:
    """One ``[[events]]`` table: from ``time`` (s) to ``until`` (s; None: the end of the run), apply
    ``action`` to ``target`` (``"component.variable"``, an input or an output).

    ``value`` is the constant (``value``, ``intermittent``), the bias (``offset``) or the factor
    (``scale``); ``rate`` the drift of an offset, 1/s in the target's unit; ``period`` (s) and
    ``duty`` (0 < duty <= 1) the cycle of ``intermittent``. Keys an action does not use are None.
    """

    time: float
    target: str
    action: str
    value: float | None = None
    rate: float | None = None
    period: float | None = None
    duty: float | None = None
    until: float | None = None

    def as_dict(self) -> dict[str, Any]:
        """The event as a system file's table (keys that are None left out)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}

    def describe(self) -> str:
        """One line: ``sensor.c_meas[2]: value 0 from 30 s to the end``."""
        value, rate = self.value or 0.0, self.rate or 0.0
        if self.action == "offset":
            what = f"offset {value:g} + {rate:g}/s * (t - {self.time:g} s)"
        elif self.action == "intermittent":
            what = f"intermittent: value {value:g} for the first {self.duty:g} of every {self.period:g} s"
        elif self.action == "hold":
            what = "hold"
        else:
            what = f"{self.action} {value:g}"
        end = "the end" if self.until is None else f"{self.until:g} s"
        return f"{self.target}: {what} from {self.time:g} s to {end}"


def to_toml(events: list[Event] | tuple[Event, ...]) -> str:
    """``[[events]]`` tables of ``events``, as a system file writes them."""
    lines = []
    for event in events:
        lines.append("[[events]]")
        for key, value in event.as_dict().items():
            lines.append(f"{key} = {json.dumps(value) if isinstance(value, str) else repr(value)}")
    return "\n".join(lines) + ("\n" if lines else "")


class EventCheckError(ValueError):
    """A bad event: ``key`` (``events[i].field``, i from 1) and what was wrong; the system file's
    loader turns it into its one-line ``SystemFileError``."""

    def __init__(self, key: str, message: str):
        super().__init__(f"{key}: {message}")
        self.key = key
        self.message = message


def _did_you_mean(name: str, choices) -> str:
    close = difflib.get_close_matches(name, list(choices), n=1)
    return f" (did you mean '{close[0]}'?)" if close else ""


def array_elements(variables: Mapping[str, Any], name: str) -> list[str]:
    """``[name]`` if ``name`` is a variable, else its elements ``name[1..n]`` (empty if none)."""
    if name in variables:
        return [name]
    n = 0
    while f"{name}[{n + 1}]" in variables:
        n += 1
    return [f"{name}[{i}]" for i in range(1, n + 1)]


def check_events(
    items: Any, variables: Mapping[str, Mapping[str, Any]], start: float, stop: float, step: float
) -> tuple[Event, ...]:
    """The :class:`Event` of each table of ``items`` (a list of dicts, as TOML gives ``[[events]]``).

    ``variables`` maps component to its variable declarations (``VariableInfo``); ``start``, ``stop``
    and ``step`` are the run's, s. Raises :class:`EventCheckError` on the first problem.
    """
    if not isinstance(items, list | tuple):
        raise EventCheckError("events", f"{items!r} is not a list of tables; expected [[events]] tables")
    return tuple(
        _check_one(f"events[{i}]", item, variables, start, stop, step) for i, item in enumerate(items, 1)
    )


def _check_one(key: str, item: Any, variables, start: float, stop: float, step: float) -> Event:
    if isinstance(item, Event):
        item = item.as_dict()
    if not isinstance(item, Mapping):
        raise EventCheckError(key, f"{item!r} is not a table; expected time, target and action")
    for k in item:
        if k not in KEYS:
            raise EventCheckError(
                f"{key}.{k}", f"unknown key{_did_you_mean(str(k), KEYS)}; expected one of {', '.join(KEYS)}"
            )
    for k in ("time", "target", "action"):
        if k not in item:
            raise EventCheckError(key, f"no {k}; expected time, target and action")
    action = item["action"]
    if action not in ACTIONS:
        raise EventCheckError(
            f"{key}.action",
            f"{action!r} is unknown{_did_you_mean(str(action), ACTIONS)}; expected one of {list(ACTIONS)}",
        )
    allowed = ("time", "target", "action", "until", *ACTIONS[action])
    for k in item:
        if k not in allowed:
            raise EventCheckError(
                f"{key}.{k}", f"is not used by action '{action}'; expected only {', '.join(allowed)}"
            )
    for k in _REQUIRED.get(action, ()):
        if k not in item:
            raise EventCheckError(key, f"action '{action}' needs {k}; expected {', '.join(allowed)}")
    if action == "offset" and "value" not in item and "rate" not in item:
        raise EventCheckError(key, "action 'offset' needs value (a bias) and/or rate (a drift, per s)")
    time = _on_grid(f"{key}.time", item["time"], start, stop, step)
    if time > stop + 1e-9 * max(1.0, abs(stop)):
        raise EventCheckError(
            f"{key}.time",
            f"{item['time']!r} is after stop = {stop}; expected a time within [{start}, {stop}]",
        )
    until = None
    if "until" in item:
        until = _on_grid(f"{key}.until", item["until"], start, math.inf, step)
        if not until > time:
            raise EventCheckError(
                f"{key}.until",
                f"{item['until']!r} is not after time = {item['time']!r}; expected until > time",
            )
    target = _check_target(f"{key}.target", item["target"], variables)
    comp, _, var = target.partition(".")
    declared = variables[comp][array_elements(variables[comp], var)[0]]
    if declared.type != "Real" and action not in DISCRETE_ACTIONS:
        raise EventCheckError(
            f"{key}.action",
            f"'{action}' needs a Real and '{target}' is a {declared.type}; "
            f"expected one of {list(DISCRETE_ACTIONS)}",
        )
    numbers = {k: _real(f"{key}.{k}", item[k]) for k in ("rate", "period", "duty") if k in item}
    if "value" in item:
        discrete = declared.type != "Real"
        numbers["value"] = (
            _discrete_value(f"{key}.value", item["value"], declared)
            if discrete
            else _real(f"{key}.value", item["value"])
        )
    if "period" in numbers:
        m = numbers["period"] / step
        if not numbers["period"] > 0 or abs(m - round(m)) > 1e-9 * max(1.0, m):
            raise EventCheckError(
                f"{key}.period",
                f"{item['period']!r} is not allowed; expected a positive multiple of step = {step}",
            )
    if "duty" in numbers and not 0 < numbers["duty"] <= 1:
        raise EventCheckError(f"{key}.duty", f"{item['duty']!r} is not allowed; expected 0 < duty <= 1")
    return Event(time, target, action, until=until, **numbers)


def _real(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise EventCheckError(key, f"{value!r} is not a finite number; expected a real number")
    return float(value)


def _on_grid(key: str, value: Any, start: float, stop: float, step: float) -> float:
    """``value`` (s), checked to be a tick ``start + k*step`` with ``k >= 0`` (within 1e-9)."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise EventCheckError(key, f"{value!r} is not a number; expected a time in seconds")
    n = (value - start) / step
    if abs(n - round(n)) > 1e-9 * max(1.0, abs(n)) or round(n) < 0:
        end = "" if math.isinf(stop) else f" within [{start}, {stop}]"
        raise EventCheckError(
            key,
            f"{value!r} is not on the macro-step grid; expected start + k*step "
            f"(start = {start}, step = {step}){end}",
        )
    return float(value)


def _check_target(key: str, target: Any, variables: Mapping[str, Mapping[str, Any]]) -> str:
    if not isinstance(target, str):
        raise EventCheckError(key, f'{target!r} is not a string; expected "component.variable"')
    comp, dot, var = target.partition(".")
    if not dot or not var:
        raise EventCheckError(key, f"'{target}' is malformed; expected \"component.variable\"")
    if comp not in variables:
        raise EventCheckError(
            key,
            f"'{target}': unknown component '{comp}'{_did_you_mean(comp, variables)}; "
            f"expected one of {sorted(variables)}",
        )
    declared = variables[comp]
    names = array_elements(declared, var)
    if not names:
        signals = [n for n, v in declared.items() if v.causality in ("input", "output")]
        bases = {n.partition("[")[0] for n in signals}
        raise EventCheckError(
            key,
            f"'{target}': component '{comp}' has no variable '{var}'"
            f"{_did_you_mean(var, [*signals, *bases])}; expected an input or an output of it",
        )
    for name in names:
        v = declared[name]
        if v.causality in ("parameter", "calculatedParameter", "structuralParameter"):
            raise EventCheckError(
                key,
                f"'{comp}.{name}' is a parameter; only inputs and outputs can be overridden "
                f"(set a parameter in [components.{comp}] parameters or with --set)",
            )
        if v.causality not in ("input", "output"):
            raise EventCheckError(
                key, f"'{comp}.{name}' has causality {v.causality}; only inputs and outputs can be overridden"
            )
        if v.type == "String":
            raise EventCheckError(key, f"'{comp}.{name}' is a String; expected a numeric input or output")
    return target


#: the actions a variable that is not a Real takes (offset and scale need a Real)
DISCRETE_ACTIONS = ("value", "hold", "intermittent")


def _discrete_value(key: str, value: Any, v: Any) -> float:
    """``value`` for the Integer, Boolean or Enumeration variable ``v``, as the master's float."""
    if v.type == "Boolean":
        if isinstance(value, bool) or (isinstance(value, int | float) and value in (0, 1)):
            return float(value)
        raise EventCheckError(
            key, f"{value!r} is not allowed for the Boolean {v.name}; expected true or false"
        )
    if v.type == "Enumeration":
        items = dict(v.items)
        if isinstance(value, str) and value in items:
            return float(items[value])
        if not isinstance(value, bool) and isinstance(value, int | float) and value in items.values():
            return float(value)
        raise EventCheckError(
            key,
            f"{value!r} is not an item of {v.name}{_did_you_mean(str(value), items)}; "
            f"expected one of {items}",
        )
    if not isinstance(value, bool) and isinstance(value, int | float) and float(value).is_integer():
        return float(value)
    raise EventCheckError(key, f"{value!r} is not an integer; expected an integer for the Integer {v.name}")


#: action codes of the master's C step (stepper.c's ACT_*)
ACTION_CODES = {"value": 0, "hold": 1, "offset": 2, "scale": 3, "intermittent": 4}
_NEVER = 2**62  # the end tick of an event without until


class Rule:
    """One event, on ticks: in effect for ``k0 <= k < k1`` (intermittent: in each cycle's first part)."""

    def __init__(self, event: Event, start: float, step: float):
        self.event = event
        self.h = step
        self.k0 = round((event.time - start) / step)
        self.k1 = _NEVER if event.until is None else round((event.until - start) / step)
        self.action = event.action
        self.value = 0.0 if event.value is None else event.value
        self.rate = 0.0 if event.rate is None else event.rate
        self.m = 0 if event.period is None else round(event.period / step)
        self.on = 0.0 if event.duty is None else event.duty * self.m

    def in_effect(self, k: int) -> bool:
        if not self.k0 <= k < self.k1:
            return False
        return self.action != "intermittent" or (k - self.k0) % self.m < self.on

    def transformed(self, k: int, x: float, held: float) -> float:
        """``x`` as this rule makes it at tick ``k``, where it is in effect; ``held``: the value a
        ``hold`` froze (the value when it first acted)."""
        if self.action == "value" or self.action == "intermittent":
            return self.value
        if self.action == "offset":
            return x + self.value + self.rate * ((k - self.k0) * self.h)
        if self.action == "scale":
            return x * self.value
        return held


class EventSchedule:
    """The events of a run, laid out on a master's value array; the master's C step
    (:mod:`plumecosim.runtime.stepper`) applies the same layout with the same arithmetic.

    Parameters
    ----------
    events : tuple of Event
        The system's events, checked.
    start, step : float
        The run's start time and base step, s.
    variables : dict
        The system's variable declarations by component.
    input_slot : callable
        ``(component, variable) -> slot`` of an input in the component's set list.
    output_position : callable
        ``(component, variable) -> position`` of an output in the value array.
    flags : list of int
        Where each event's flag lives in the value array.
    """

    def __init__(self, events, start: float, step: float, variables, input_slot, output_position, flags):
        self.events = tuple(events)
        self.rules = [Rule(e, start, step) for e in self.events]
        self.flags = np.asarray(flags, dtype=np.int64)
        #: component -> [(slot, chain)] of its targeted inputs, [(position, raw index, chain)] of its
        #: outputs; a chain: [(rule index, hold index)] in file order
        self.inputs: dict[str, list[tuple[int, list[tuple[int, int]]]]] = {}
        self.outputs: dict[str, list[tuple[int, int, list[tuple[int, int]]]]] = {}
        targets: dict[tuple[str, str], list[tuple[int, int]]] = {}
        n_held = 0
        for i, rule in enumerate(self.rules):
            comp, _, var = rule.event.target.partition(".")
            for name in array_elements(variables[comp], var):
                targets.setdefault((comp, name), []).append((i, n_held))
                n_held += 1
        #: the value each hold froze, per (event, element), and whether it has (shared with the C step)
        self.held = np.zeros(n_held)
        self.has_held = np.zeros(n_held, dtype=np.int64)
        n_raw = 0
        for (comp, name), chain in targets.items():
            if variables[comp][name].causality == "input":
                self.inputs.setdefault(comp, []).append((input_slot(comp, name), chain))
            else:
                self.outputs.setdefault(comp, []).append((output_position(comp, name), n_raw, chain))
                n_raw += 1
        #: each targeted output's own value, as last read from its component
        self.raw = np.zeros(n_raw)

    @staticmethod
    def targets_of(events, variables) -> list[tuple[str, str]]:
        """``(component, variable)`` of every element an event targets, each once, in file order."""
        out: dict[tuple[str, str], None] = {}
        for event in events:
            comp, _, var = event.target.partition(".")
            out.update(dict.fromkeys((comp, n) for n in array_elements(variables[comp], var)))
        return list(out)

    def _compose(self, chain, k: int, x: float) -> float:
        """``x`` transformed at tick ``k`` by the chain's rules in effect, in file order."""
        for i, slot in chain:
            rule = self.rules[i]
            if not rule.in_effect(k):
                continue
            if rule.action == "hold" and not self.has_held[slot]:
                self.held[slot], self.has_held[slot] = x, 1
            x = rule.transformed(k, x, float(self.held[slot]))
        return x

    def apply_inputs(self, component: str, u: np.ndarray, k: int) -> None:
        """Override ``component``'s inputs ``u`` (its set list, gathered) for its step from tick ``k``."""
        for slot, chain in self.inputs[component]:
            u[slot] = self._compose(chain, k, float(u[slot]))

    def read_outputs(self, component: str, values: np.ndarray) -> None:
        """Keep ``component``'s targeted outputs just read into ``values`` as their own (raw) values."""
        raw = self.raw
        for position, j, _ in self.outputs[component]:
            raw[j] = values[position]

    def apply_outputs(self, component: str, values: np.ndarray, k: int) -> None:
        """Write ``component``'s targeted outputs at tick ``k`` into ``values``, from their raw values."""
        raw = self.raw
        for position, j, chain in self.outputs[component]:
            values[position] = self._compose(chain, k, float(raw[j]))

    def set_flags(self, values: np.ndarray, k: int) -> None:
        """Each event's flag at tick ``k``: 1.0 in effect, else 0.0."""
        for position, rule in zip(self.flags.tolist(), self.rules, strict=True):
            values[position] = 1.0 if rule.in_effect(k) else 0.0

    def forget_holds(self) -> None:
        """Forget the frozen values (after the initial exchange: a hold from t0 freezes the value the
        initialization settled on, not that of its first sweep)."""
        self.has_held[:] = 0

    def rule_table(self) -> list[tuple[int, int, int, int, float, float, float, float]]:
        """Each rule as the C step's ``Rule``: k0, k1, action code, m, on, value, rate, h."""
        return [(r.k0, r.k1, ACTION_CODES[r.action], r.m, r.on, r.value, r.rate, r.h) for r in self.rules]
