"""The master's call order as data: for a scheme and a set of components, the ordered table of
(component, operation) entries of initialization and of a base step.

:class:`~plumecosim.runtime.master.FixedStepMaster`'s Python loop and its C base step
(``stepper.c``, :mod:`plumecosim.runtime.stepper`) both walk :attr:`Schedule.step` as it is, entry
by entry, with no branch on the scheme: the scheme is only how :func:`build_schedule` lays the
table out. Gauss-Seidel, per component in the execution order: ``set_inputs``, ``do_step``,
``get_outputs``; Jacobi: every ``set_inputs``, then every ``do_step``, then every ``get_outputs``.
Each entry carries its decimation condition (:class:`When`) on the base-step index ``k``; a failure
in the C step is reported as the index of its entry in the table (:meth:`Schedule.entry`).

Examples
--------
>>> chain = [Member("a", has_inputs=False), Member("b"), Member("c", decimation=2)]
>>> build_schedule("jacobi", chain).table()  # doctest: +NORMALIZE_WHITESPACE
[('b', 'set_inputs'), ('c', 'set_inputs'), ('a', 'do_step'), ('b', 'do_step'), ('c', 'do_step'),
 ('a', 'get_outputs'), ('b', 'get_outputs'), ('c', 'get_outputs')]
>>> [e.when.label for e in build_schedule("gauss-seidel", chain).step if e.component == "c"]
['starts', 'starts', 'ends']
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import NamedTuple


class _Labelled(enum.IntEnum):
    @property
    def label(self) -> str:
        """The name as the docs write it: ``set_inputs``, ``do_step``, ``starts``, ..."""
        return self.name.lower()


class Operation(_Labelled):
    """What an entry does to its component (the base step's codes are ``stepper.c``'s OP_*)."""

    #: ``set_values`` of the component's inputs, gathered from the latest outputs (events applied)
    SET_INPUTS = 1
    #: ``step(t, decimation*h)``
    DO_STEP = 2
    #: ``get_values`` into the master's value array, the connected outputs checked to be finite (and
    #: the outputs events act on kept as their own values)
    GET_OUTPUTS = 3
    #: the events on the component's outputs, applied to the value array (at every base step: a
    #: decimated component's held output included)
    OVERRIDE_OUTPUTS = 4
    #: ``setup(t0, t_stop, parameters)``
    SETUP = 5
    #: ``enter_initialization()`` and ``configure_exchange`` (the variables read and written)
    ENTER_INITIALIZATION = 6
    #: ``exit_initialization()``
    EXIT_INITIALIZATION = 7


class When(_Labelled):
    """An entry's decimation condition on the base-step index ``k`` for a component of decimation ``d``."""

    #: every base step (``d = 1``, or a component exchanged at every base step, or an override)
    ALWAYS = 0
    #: ``k % d == 0``: a step of the component starts at tick ``k``
    STARTS = 1
    #: ``(k + 1) % d == 0``: a step of the component ends at tick ``k + 1`` (its outputs are read then
    #: and held in between)
    ENDS = 2


class Entry(NamedTuple):
    """One call of the table: ``operation`` on ``component``, done at base step ``k`` when
    ``(k + offset) % modulus == 0`` (:meth:`due`; ``offset``, ``modulus`` encode :attr:`when`)."""

    component: str
    operation: Operation
    when: When
    #: the component's position in the execution order (``Schedule.order``)
    unit: int
    offset: int
    modulus: int

    def due(self, k: int) -> bool:
        """Whether the entry is done in base step ``k``."""
        return not (k + self.offset) % self.modulus


def _entry(component: str, operation: Operation, when: When, unit: int, decimation: int) -> Entry:
    if when is When.ALWAYS or decimation == 1:
        return Entry(component, operation, When.ALWAYS, unit, 0, 1)
    return Entry(component, operation, when, unit, int(when is When.ENDS), decimation)


class Member(NamedTuple):
    """What the schedule needs to know of a component."""

    name: str
    decimation: int = 1
    #: multirate: inputs set and outputs read at every base step (``exchange_every_step``)
    exchange_every_step: bool = False
    #: it has inputs to set (connected, or held at their start value for an event)
    has_inputs: bool = True
    #: events act on some of its outputs
    output_events: bool = False


@dataclass(frozen=True)
class Schedule:
    """The call order of a run.

    Initialization is :attr:`initialization`, then :attr:`sweep` (the initial exchange, in
    Initialization Mode) repeated until a sweep changes no exchanged value or as many times as there
    are components, then :attr:`start`; each base step ``k`` is :attr:`step`, its entries done when
    :meth:`Entry.due`. The events' flags are set after :attr:`sweep` (tick 0) and after each
    :attr:`step` (tick ``k + 1``); those are no component's calls.
    """

    scheme: str
    #: the execution order (the Gauss-Seidel order, or the system's for Jacobi)
    order: tuple[str, ...]
    #: ``setup`` of every component, then ``enter_initialization`` of every one, then every
    #: ``get_outputs``
    initialization: tuple[Entry, ...]
    #: one sweep of the initial exchange: every ``set_inputs``, then every ``get_outputs``
    sweep: tuple[Entry, ...]
    #: ``exit_initialization`` of every component, then every ``get_outputs`` (before ``on_start``)
    start: tuple[Entry, ...]
    #: one base step
    step: tuple[Entry, ...]

    def entry(self, index: int) -> Entry:
        """The base step's entry ``index`` (what a failure of the C step names)."""
        return self.step[index]

    def index(self, component: str, operation: Operation) -> int:
        """The position in :attr:`step` of ``component``'s ``operation``."""
        return next(
            i for i, e in enumerate(self.step) if e.component == component and e.operation is operation
        )

    def stepped_before(self, index: int, k: int) -> bool:
        """Whether a ``do_step`` due in base step ``k`` comes before entry ``index``."""
        return any(e.operation is Operation.DO_STEP and e.due(k) for e in self.step[:index])

    def table(self, entries: tuple[Entry, ...] | None = None) -> list[tuple[str, str]]:
        """``(component, operation)`` of ``entries`` (default: the base step), as the docs write them."""
        return [(e.component, e.operation.label) for e in (self.step if entries is None else entries)]


def build_schedule(scheme: str, members: list[Member]) -> Schedule:
    """The schedule of ``members`` (in execution order) under ``scheme`` (``"gauss-seidel"`` or
    ``"jacobi"``; ``"gauss_seidel"`` is accepted too)."""
    scheme = scheme.replace("_", "-")
    if scheme not in ("gauss-seidel", "jacobi"):
        raise ValueError(f"scheme '{scheme}': expected 'gauss-seidel' or 'jacobi'")

    def setting(q: int, m: Member) -> list[Entry]:
        if not m.has_inputs:
            return []
        when = When.ALWAYS if m.exchange_every_step else When.STARTS
        return [_entry(m.name, Operation.SET_INPUTS, when, q, m.decimation)]

    def stepping(q: int, m: Member) -> list[Entry]:
        return [_entry(m.name, Operation.DO_STEP, When.STARTS, q, m.decimation)]

    def getting(q: int, m: Member, when: When | None = None) -> list[Entry]:
        if when is None:
            when = When.ALWAYS if m.exchange_every_step else When.ENDS
        entries = [_entry(m.name, Operation.GET_OUTPUTS, when, q, m.decimation)]
        if m.output_events:
            entries.append(_entry(m.name, Operation.OVERRIDE_OUTPUTS, When.ALWAYS, q, 1))
        return entries

    def every(operation: Operation) -> list[Entry]:
        return [_entry(m.name, operation, When.ALWAYS, q, 1) for q, m in enumerate(members)]

    def every_get() -> list[Entry]:
        return [e for q, m in enumerate(members) for e in getting(q, m, When.ALWAYS)]

    def every_set() -> list[Entry]:
        return [
            e._replace(when=When.ALWAYS, offset=0, modulus=1)
            for q, m in enumerate(members)
            for e in setting(q, m)
        ]

    members = list(members)
    if scheme == "jacobi":
        step = [
            *(e for q, m in enumerate(members) for e in setting(q, m)),
            *(e for q, m in enumerate(members) for e in stepping(q, m)),
            *(e for q, m in enumerate(members) for e in getting(q, m)),
        ]
    else:
        step = [e for q, m in enumerate(members) for e in (*setting(q, m), *stepping(q, m), *getting(q, m))]
    return Schedule(
        scheme=scheme,
        order=tuple(m.name for m in members),
        initialization=(*every(Operation.SETUP), *every(Operation.ENTER_INITIALIZATION), *every_get()),
        sweep=(*every_set(), *every_get()),
        start=(*every(Operation.EXIT_INITIALIZATION), *every_get()),
        step=tuple(step),
    )
