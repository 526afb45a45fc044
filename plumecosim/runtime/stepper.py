"""The master's base step in C (``stepper.c``) when every component is an FMU whose inputs are reals in order.

:class:`FixedStepMaster` calls :meth:`NativeStep.step` once a base step instead of a gather, an
``fmi2SetReal``, an ``fmi2DoStep`` and an ``fmi2GetReal`` per component from Python; observers are
called after each step as in the Python loop. The C code walks the run's schedule
(:attr:`plumecosim.runtime.schedule.Schedule.step`, handed to it as a table of entries) as the Python
loop walks it, with the same operations, so a run gives the same bits either way
(``tests/test_master_loop.py``); a failure names its entry of the table. The library is compiled on first
use (:func:`plumecosim.paths.compiled_library`, cached in :data:`plumecosim.paths.LIBRARY_DIR`)
with ``-ffp-contract=off`` (no fused multiply-add, so an event's offset has the Python loop's bits);
without a C compiler the master runs its Python loop. A system's events
(:class:`~plumecosim.runtime.events.EventSchedule`) are applied in the C step from the schedule's
layout, its frozen values and the outputs' own values shared with the Python side.
"""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path
from typing import NamedTuple

import numpy as np

from plumecosim.runtime.schedule import Operation

SOURCE = Path(__file__).with_name("stepper.c")
#: the call a failure came from (stepper.c's CALL_*)
CALLS = {1: "set", 2: "step", 3: "get", 4: "not finite"}

_I64 = ctypes.c_int64
_P = ctypes.c_void_p


class _Batch(ctypes.Structure):
    _fields_ = [
        ("get", _P),
        ("refs", _P),
        ("positions", _P),
        ("buffer", _P),
        ("n", _I64),
        ("integer", _I64),
    ]


class _Unit(ctypes.Structure):
    _fields_ = [
        ("instance", _P),
        ("set_real", _P),
        ("do_step", _P),
        ("input_refs", _P),
        ("sources", _P),
        ("inputs", _P),
        ("outputs", _P),
        ("gets", _Batch * 3),
        ("n_gets", _I64),
        ("n_inputs", _I64),
        ("n_connected", _I64),
        ("h", ctypes.c_double),
        ("in_targets", _P),
        ("out_targets", _P),
        ("n_in_targets", _I64),
        ("n_out_targets", _I64),
    ]


class _Target(ctypes.Structure):
    _fields_ = [("where", _I64), ("raw", _I64), ("first", _I64), ("n", _I64)]


class _Rule(ctypes.Structure):
    _fields_ = [
        ("k0", _I64),
        ("k1", _I64),
        ("action", _I64),
        ("m", _I64),
        ("on", ctypes.c_double),
        ("value", ctypes.c_double),
        ("rate", ctypes.c_double),
        ("h", ctypes.c_double),
    ]


class _Link(ctypes.Structure):
    _fields_ = [("rule", _I64), ("held", _I64)]


class _Events(ctypes.Structure):
    _fields_ = [
        ("rules", _P),
        ("n_rules", _I64),
        ("links", _P),
        ("held", _P),
        ("has_held", _P),
        ("raw", _P),
        ("flags", _P),
    ]


class _Entry(ctypes.Structure):
    _fields_ = [("unit", _I64), ("operation", _I64), ("offset", _I64), ("modulus", _I64)]


class _Failure(ctypes.Structure):
    _fields_ = [("entry", _I64), ("call", _I64), ("batch", _I64), ("status", _I64)]


class NativeFailure(NamedTuple):
    """What stopped a base step in C: the index of its entry in the schedule's table
    (:meth:`~plumecosim.runtime.schedule.Schedule.entry`: the component and the operation), the call
    (:data:`CALLS`), the FMI status, the batch of a get (0 its reals, then its integers, then its
    booleans, those it has)."""

    entry: int
    call: str
    status: int
    batch: int


@functools.cache
def _step_function():
    """``plumecosim_step`` from the library (compiled here if need be), or None without a compiler."""
    from plumecosim.paths import compiled_library

    try:
        library = compiled_library("stepper", [SOURCE], flags=["-ffp-contract=off"], error=RuntimeError)
    except RuntimeError:  # no compiler (or a cache it cannot write): the master runs its Python loop
        return None
    function = ctypes.CDLL(str(library)).plumecosim_step
    function.argtypes = [
        ctypes.POINTER(_Unit),
        ctypes.POINTER(_Entry),
        _I64,
        _P,
        _I64,
        ctypes.c_double,
        ctypes.POINTER(_Events),
        ctypes.POINTER(_Failure),
    ]
    function.restype = ctypes.c_int
    return function


class NativeStep:
    """The base step of a run's plan (``FixedStepMaster._plan``: its schedule and components) in C;
    build with :meth:`for_plan`."""

    def __init__(
        self, function, units: ctypes.Array, entries: ctypes.Array, keep: list, values, plan, events=None
    ):
        self._function, self._units, self._entries = function, units, entries
        self._keep = keep  # arrays the units point into
        self._values, self._plan = values.ctypes.data, plan
        self._events = None if events is None else ctypes.pointer(events)
        self._failure = _Failure()
        self._failure_p = ctypes.pointer(self._failure)

    @classmethod
    def for_plan(cls, plan, values: np.ndarray, events=None) -> NativeStep | None:
        """The C step of ``plan`` over ``values`` (with ``events``, an
        :class:`~plumecosim.runtime.events.EventSchedule` on the same values, or None), or None if a
        component is not an FMU whose inputs are reals in order (or no compiler is at hand)."""
        from plumecosim.runtime.components import FMUComponent

        exchanges = [
            unit.component.native_exchange() if type(unit.component) is FMUComponent else None
            for unit in plan.units
        ]
        if any(e is None for e in exchanges):
            return None
        function = _step_function()
        if function is None:
            return None
        units, keep = (_Unit * len(plan.units))(), []
        for unit, planned, exchange in zip(units, plan.units, exchanges, strict=True):
            instance, set_real, do_step, input_refs, gets = exchange
            sources = np.ascontiguousarray(planned.sources, dtype=np.int64)
            keep += [sources, input_refs, gets]
            unit.instance, unit.set_real, unit.do_step = instance, set_real, do_step
            unit.input_refs, unit.sources, unit.inputs = (
                input_refs.ctypes.data,
                sources.ctypes.data,
                planned.inputs.ctypes.data,
            )
            unit.outputs = planned.block.ctypes.data
            for batch, (get, refs, positions, buffer) in zip(unit.gets, gets, strict=False):
                batch.get, batch.refs, batch.buffer, batch.n = (
                    get,
                    refs.ctypes.data,
                    buffer.ctypes.data,
                    len(refs),
                )
                batch.positions = None if positions is None else positions.ctypes.data
                batch.integer = int(buffer.dtype != np.float64)
            unit.n_gets, unit.n_inputs, unit.n_connected = len(gets), len(sources), planned.n_connected
            unit.h = planned.step
        table = plan.schedule.step
        entries = (_Entry * len(table))(
            *(_Entry(e.unit, int(e.operation), e.offset, e.modulus) for e in table)
        )
        event_table = None
        if events is not None:
            event_table, links = _Events(), []
            for unit, planned in zip(units, plan.units, strict=True):
                for field, count, targets in (
                    (
                        "in_targets",
                        "n_in_targets",
                        [(s, 0, c) for s, c in events.inputs.get(planned.name, [])],
                    ),
                    ("out_targets", "n_out_targets", events.outputs.get(planned.name, [])),
                ):
                    array = (_Target * max(1, len(targets)))()
                    for target, (where, raw, chain) in zip(array, targets, strict=False):
                        target.where, target.raw, target.first, target.n = where, raw, len(links), len(chain)
                        links += chain
                    keep.append(array)
                    setattr(unit, field, ctypes.cast(array, _P))
                    setattr(unit, count, len(targets))
            rules = (_Rule * len(events.rules))(*(_Rule(*r) for r in events.rule_table()))
            link_array = (_Link * max(1, len(links)))(*(_Link(*x) for x in links))
            keep += [rules, link_array, events]
            event_table.rules, event_table.n_rules = ctypes.cast(rules, _P), len(events.rules)
            event_table.links = ctypes.cast(link_array, _P)
            event_table.held, event_table.has_held = events.held.ctypes.data, events.has_held.ctypes.data
            event_table.raw, event_table.flags = events.raw.ctypes.data, events.flags.ctypes.data
        return cls(function, units, entries, keep, values, plan, event_table)

    def step(self, k: int, t: float) -> NativeFailure | None:
        """Base step ``k`` at ``t``: the schedule's table walked in C; None, or what failed."""
        if self._function(
            self._units, self._entries, len(self._entries), self._values, k, t, self._events, self._failure_p
        ):
            f = self._failure
            return NativeFailure(f.entry, CALLS[f.call], f.status, f.batch)
        return None

    def set_times(self, t0: float, h: float, k: int, failure: NativeFailure | None = None) -> None:
        """Give each component the time of its last step, as its own ``step`` would have (base steps
        ``0 .. k-1`` done, and of step ``k`` the ``do_step`` entries up to the one that failed)."""
        schedule = self._plan.schedule
        for unit in self._plan.units:
            d = unit.decimation
            last = (k - 1) // d * d if k > 0 else None
            if (
                failure is not None
                and not k % d
                and schedule.index(unit.name, Operation.DO_STEP) <= failure.entry
            ):
                last = k
            if last is not None:
                unit.component.time = t0 + last * h
