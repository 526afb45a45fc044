"""The master's base step in C (``stepper.c``) when every component is an FMU whose inputs are reals in order.

:class:`FixedStepMaster` calls :meth:`NativeStep.step` once a base step instead of a gather, an
``fmi2SetReal``, an ``fmi2DoStep`` and an ``fmi2GetReal`` per component from Python; observers are
called after each step as in the Python loop. The C code does the loop's operations in its order, so
a run gives the same bits either way (``tests/test_master_loop.py``). The library is compiled on first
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

import numpy as np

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
        ("decimation", _I64),
        ("every", _I64),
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


class _Failure(ctypes.Structure):
    _fields_ = [("unit", _I64), ("call", _I64), ("batch", _I64), ("status", _I64)]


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
        _I64,
        _P,
        _I64,
        ctypes.c_double,
        _I64,
        ctypes.POINTER(_Events),
        ctypes.POINTER(_Failure),
    ]
    function.restype = ctypes.c_int
    return function


class NativeStep:
    """The base step of a planned loop (``FixedStepMaster._plan``) in C; build with :meth:`for_plan`."""

    def __init__(
        self, function, units: ctypes.Array, keep: list, values: np.ndarray, jacobi: bool, plan, events=None
    ):
        self._function, self._units, self._keep = function, units, keep  # keep: arrays the units point into
        self._values, self._jacobi, self._plan = values.ctypes.data, int(jacobi), plan
        self._events = None if events is None else ctypes.pointer(events)
        self._failure = _Failure()
        self._failure_p = ctypes.pointer(self._failure)

    @classmethod
    def for_plan(cls, plan: list[tuple], values: np.ndarray, jacobi: bool, events=None) -> NativeStep | None:
        """The C step of ``plan`` over ``values`` (with ``events``, an
        :class:`~plumecosim.runtime.events.EventSchedule` on the same values, or None), or None if a
        component is not an FMU whose inputs are reals in order (or no compiler is at hand)."""
        from plumecosim.runtime.components import FMUComponent

        exchanges = [comp.native_exchange() if type(comp) is FMUComponent else None for _, comp, *_ in plan]
        if any(e is None for e in exchanges):
            return None
        function = _step_function()
        if function is None:
            return None
        units, keep = (_Unit * len(plan))(), []
        for unit, entry, exchange in zip(units, plan, exchanges, strict=True):
            _, _, d, hd, block, _, src, inputs, n_out, _, every = entry
            instance, set_real, do_step, input_refs, gets = exchange
            sources = np.ascontiguousarray(src, dtype=np.int64)
            keep += [sources, input_refs, gets]
            unit.instance, unit.set_real, unit.do_step = instance, set_real, do_step
            unit.input_refs, unit.sources, unit.inputs = (
                input_refs.ctypes.data,
                sources.ctypes.data,
                inputs.ctypes.data,
            )
            unit.outputs = block.ctypes.data
            for batch, (get, refs, positions, buffer) in zip(unit.gets, gets, strict=False):
                batch.get, batch.refs, batch.buffer, batch.n = (
                    get,
                    refs.ctypes.data,
                    buffer.ctypes.data,
                    len(refs),
                )
                batch.positions = None if positions is None else positions.ctypes.data
                batch.integer = int(buffer.dtype != np.float64)
            unit.n_gets, unit.n_inputs, unit.n_connected = len(gets), len(sources), n_out
            unit.decimation, unit.every, unit.h = d, int(every), hd
        table = None
        if events is not None:
            table, links = _Events(), []
            for unit, entry in zip(units, plan, strict=True):
                name = entry[0]
                for field, count, targets in (
                    ("in_targets", "n_in_targets", [(s, 0, c) for s, c in events.inputs.get(name, [])]),
                    ("out_targets", "n_out_targets", events.outputs.get(name, [])),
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
            table.rules, table.n_rules = ctypes.cast(rules, _P), len(events.rules)
            table.links = ctypes.cast(link_array, _P)
            table.held, table.has_held = events.held.ctypes.data, events.has_held.ctypes.data
            table.raw, table.flags = events.raw.ctypes.data, events.flags.ctypes.data
        return cls(function, units, keep, values, jacobi, plan, table)

    def step(self, k: int, t: float) -> tuple[int, str, int, int] | None:
        """Base step ``k`` at ``t``; None, or what failed: (the plan's index, the call, the FMI status,
        the batch of a get: 0 its reals, then its integers, then its booleans, those it has)."""
        if self._function(
            self._units, len(self._units), self._values, k, t, self._jacobi, self._events, self._failure_p
        ):
            f = self._failure
            return f.unit, CALLS[f.call], f.status, f.batch
        return None

    def set_times(self, t0: float, h: float, k: int, failure: tuple | None = None) -> None:
        """Give each component the time of its last step, as its own ``step`` would have (base steps
        ``0 .. k-1`` done, and of step ``k`` what came before ``failure``)."""
        for q, (_, comp, d, *_) in enumerate(self._plan):
            last = (k - 1) // d * d if k > 0 else None
            if failure is not None and not k % d and self._stepped(q, *failure[:2]):
                last = k
            if last is not None:
                comp.time = t0 + last * h

    def _stepped(self, q: int, at: int, call: str) -> bool:
        """Whether component ``q`` of the plan had its step called when ``at`` failed in ``call``."""
        if self._jacobi:  # every set, then every step, then every get
            return call != "set" and (call != "step" or q <= at)
        return q < at or (q == at and call != "set")
