"""The fixed-step co-simulation master."""

from __future__ import annotations

import json
import math
import time as wall_clock
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from plumecosim.errors import EXIT_RUN_FAILED, PlumecosimError, interruption
from plumecosim.runtime.components import Component, FMIError, Terminated
from plumecosim.runtime.events import FLAG_COMPONENT, EventSchedule
from plumecosim.runtime.observers import Manipulator, Observer
from plumecosim.runtime.results import Recorder, RunResult, run_metadata
from plumecosim.runtime.schedule import Member, Operation, Schedule, build_schedule
from plumecosim.runtime.system import System


class MasterError(PlumecosimError, RuntimeError):
    """A run stopped by the master itself (a NaN/Inf on a connection); names component, variable, time."""

    exit_code = EXIT_RUN_FAILED


def gauss_seidel_order(names: list[str], edges: list[tuple[str, str]]) -> list[str]:
    """A topological order of ``names`` under ``edges`` (source, target); cycles are broken.

    When every remaining component has an unscheduled predecessor (a cycle), the one with the
    fewest such predecessors is scheduled next (ties: first in ``names``).

    Examples
    --------
    >>> gauss_seidel_order(["c", "b", "a"], [("a", "b"), ("b", "c")])
    ['a', 'b', 'c']
    >>> gauss_seidel_order(["a", "b"], [("a", "b"), ("b", "a")])
    ['a', 'b']
    """
    remaining = list(names)
    order: list[str] = []
    while remaining:
        waiting = {n: sum(1 for s, t in edges if t == n and s in remaining and s != n) for n in remaining}
        ready = [n for n in remaining if waiting[n] == 0]
        pick = ready[0] if ready else min(remaining, key=lambda n: (waiting[n], remaining.index(n)))
        order.append(pick)
        remaining.remove(pick)
    return order


class FixedStepMaster:
    """Fixed-step master: Gauss-Seidel or Jacobi on integer ticks ``t_k = t0 + k*h``.

    Every component, observer and manipulator is called in the order of the contract written on
    :class:`~plumecosim.runtime.components.Component`; the components' calls are the run's schedule
    (:mod:`plumecosim.runtime.schedule`, made by :meth:`_plan`), whose tables the Python loop and the
    C base step both walk as they are.

    A system's ``[[events]]`` (:mod:`plumecosim.runtime.events`) are applied by both loops, the Python
    one and the C base step, with the same bits (``tests/test_events.py``): an input target is
    overridden in the values set for the component's steps, an output target in the master's value
    array right after the output is read (so every connection and the recorder see it); each event's
    flag is recorded as ``events.active_<i>``.

    A component that ends the run legally (``fmi2Discard`` with ``fmi2Terminated``, or
    :class:`~plumecosim.runtime.components.Terminated` from a Python component) in the base step
    from ``t`` at its ``fmi2LastSuccessfulTime`` ``t_L`` gets, in both schemes and in both loops
    (the C step hands that end to the same Python code), one last row whose every value is of one
    communication point: at ``t + h`` when ``t_L = t + h``, the base step completed for the other
    components (Gauss-Seidel: the inputs of those after the one that ended are its outputs at
    ``t_L``); at ``t_L`` when ``t < t_L < t + h`` and it was the first component to step in that
    base step (the others after it step by ``t_L - t``); else no row after ``t`` (see
    :meth:`_end_early`). So each component's outputs, its inputs read back and the outputs that feed
    them are in the last row as in every other row of the scheme.

    Parameters
    ----------
    system : System
        A checked system (:func:`plumecosim.runtime.system.load_system`).
    components : dict of str to Component, optional
        The component objects; default ``system.make_components()`` (a system file line may be
        replaced by a hardware-in-the-loop component here).
    observers : list of Observer
        Extra observers (progress, pacing), called after the recorder.
    manipulators : list of Manipulator
        Scenario events and overrides.
    csv : bool
        Write ``results.csv`` (the FMI Cross-Check CSV) beside ``results.nc`` when the run records
        into a folder.
    """

    def __init__(
        self,
        system: System,
        components: dict[str, Component] | None = None,
        observers: list[Observer] | None = None,
        manipulators: list[Manipulator] | None = None,
        csv: bool = False,
    ):
        self.system = system
        self.csv = csv
        self.components = components if components is not None else system.make_components()
        self.observers: list[Observer] = list(observers or [])
        self.manipulators: list[Manipulator] = list(manipulators or [])
        #: take the stepping loop's base step in C when the components allow (see _run_natively)
        self.native = True
        #: whether the last run did (else its loop was Python's)
        self.stepped_natively = False
        names = list(system.components)
        edges = [(c.source, c.target) for c in system.connections]
        if system.scheme == "jacobi":
            self.order = names
        else:
            self.order = list(system.order) if system.order else gauss_seidel_order(names, edges)
        self.status = "not started"
        self.error: str | None = None
        self.note: str | None = None
        self.initialization_sweeps = 0
        self.initialization_settled = False
        self.wall_time = 0.0
        self.time = system.start
        self.step_index = 0
        self._build_maps()

    def _build_maps(self) -> None:
        """Precompute the value array layout and the per-component gather indices."""
        system = self.system
        recorded = system.recorded()
        self.get_names: dict[str, list[str]] = {}
        self.n_connected: dict[str, int] = {}
        position: dict[tuple[str, str], int] = {}
        n = 0
        targets = EventSchedule.targets_of(system.events, system.variables)
        out_targets = [(c, v) for c, v in targets if system.variables[c][v].causality == "output"]
        for name in self.order:
            outs = list(dict.fromkeys(c.output for c in system.connections if c.source == name))
            extra = [v for comp, v in recorded if comp == name and v not in outs]
            extra += [v for comp, v in out_targets if comp == name and v not in outs and v not in extra]
            self.get_names[name] = outs + extra
            self.n_connected[name] = len(outs)
            for v in self.get_names[name]:
                position[(name, v)] = n
                n += 1
        # an input an event targets but no connection drives: set from a slot holding its start value
        unconnected = [
            (c, v)
            for c, v in targets
            if system.variables[c][v].causality == "input"
            and not any(x.target == c and x.input == v for x in system.connections)
        ]
        constants = {}
        for c, v in unconnected:
            constants[(c, v)] = n
            n += 1
        flags = []
        for i in range(1, len(system.events) + 1):
            position[(FLAG_COMPONENT, f"active_{i}")] = n
            flags.append(n)
            n += 1
        self.position = position
        self.values = np.zeros(n)
        for (c, v), at in constants.items():
            start = system.parameter(c, v)
            self.values[at] = 0.0 if start is None else float(start)
        self.slices = {}
        for name in self.order:
            a = position[(name, self.get_names[name][0])] if self.get_names[name] else 0
            self.slices[name] = slice(a, a + len(self.get_names[name]))
        self.set_names = {
            name: [c.input for c in system.connections if c.target == name]
            + [v for c, v in unconnected if c == name]
            for name in self.order
        }
        self.sources = {
            name: np.array(
                [position[(c.source, c.output)] for c in system.connections if c.target == name]
                + [at for (c, _), at in constants.items() if c == name],
                dtype=np.intp,
            )
            for name in self.order
        }
        #: each component's inputs, gathered into the same array at every set (see FMUComponent.set_values)
        self._input_buffers = {name: np.zeros(len(self.sources[name])) for name in self.order}
        self._overrides: dict[str, dict[int, float]] = {name: {} for name in self.order}
        self._converted: dict[str, tuple[np.ndarray, np.ndarray] | None] = {}
        for name in self.order:
            into = [c for c in system.connections if c.target == name]
            scale = np.array([c.scale for c in into] + [1.0] * (len(self.sources[name]) - len(into)))
            shift = np.array([c.shift for c in into] + [0.0] * (len(self.sources[name]) - len(into)))
            identity = bool(np.all(scale == 1.0) and np.all(shift == 0.0))
            self._converted[name] = None if identity else (scale, shift)
        #: the events of the run being made (None: the system has none); see _new_schedule
        self._events: EventSchedule | None = None
        self._event_inputs = {name: False for name in self.order}
        self._event_outputs = {name: False for name in self.order}
        self._flags = flags

    def _new_schedule(self) -> EventSchedule | None:
        """The events of a run, laid out on :attr:`values` (fresh: a hold freezes anew every run)."""
        system = self.system
        if not system.events:
            return None
        schedule = EventSchedule(
            system.events,
            system.start,
            system.step,
            system.variables,
            lambda c, v: self.set_names[c].index(v),
            lambda c, v: self.position[(c, v)],
            self._flags,
        )
        self._event_inputs = {name: name in schedule.inputs for name in self.order}
        self._event_outputs = {name: name in schedule.outputs for name in self.order}
        return schedule

    def signal_index(self, signals: list[str]) -> np.ndarray:
        """Positions of ``"comp.var"`` signals in :attr:`values` (each must be exchanged or recorded)."""
        return np.array([self.position[tuple(s.split(".", 1))] for s in signals], dtype=np.intp)

    def override_input(self, signal: str, value: float | None) -> None:
        """Hold input ``"comp.var"`` at ``value`` instead of its connection (None: back to the connection)."""
        comp, _, var = signal.partition(".")
        if comp not in self.set_names or var not in self.set_names[comp]:
            raise KeyError(
                f"override_input: '{signal}' is not a connected input; expected one of "
                f"{[f'{c}.{v}' for c, vs in self.set_names.items() for v in vs]}"
            )
        slot = self.set_names[comp].index(var)
        if value is None:
            self._overrides[comp].pop(slot, None)
        else:
            self._overrides[comp][slot] = float(value)

    def _inputs(self, name: str, k: int = 0) -> np.ndarray:
        """``name``'s inputs for its step from tick ``k``: gathered, converted, overridden."""
        u = self.values.take(self.sources[name], out=self._input_buffers[name], mode="clip")
        if self._converted[name] is not None:  # between units of one base unit
            scale, shift = self._converted[name]
            u *= scale
            u += shift
        for slot, value in self._overrides[name].items():
            u[slot] = value
        if self._event_inputs[name]:
            self._events.apply_inputs(name, u, k)
        return u

    def _get(self, name: str, component: Component, t: float) -> None:
        """Read ``name``'s outputs at ``t`` and check the connected ones; keep the own values of those
        events act on (applied by the schedule's ``override_outputs``)."""
        block = self.values[self.slices[name]]
        component.get_values(block)
        n = self.n_connected[name]
        if n and not math.isfinite(sum(block[:n].tolist())):  # a sum that overflows is checked below
            bad = [
                (v, x)
                for v, x in zip(self.get_names[name][:n], block[:n].tolist(), strict=True)
                if not math.isfinite(x)
            ]
            if bad:
                raise MasterError(
                    f"component '{name}': output {name}.{bad[0][0]} = {bad[0][1]} at t = {t:.9g} s "
                    "is not finite; the run stops"
                )
        if self._event_outputs[name]:  # the outputs' own values are checked, then overridden
            self._events.read_outputs(name, self.values)

    def run(self, out_dir: str | Path | None = None, seed: int | None = None) -> RunResult:
        """Run the system from start to stop; results are recorded to ``out_dir`` (if given).

        Returns
        -------
        RunResult
            Status ``"ok"``, ``"failed"`` (with the one-line error), ``"interrupted"`` (Ctrl-C) or
            ``"terminated"`` (a component ended the run legally; its last row: the class docstring
            and :meth:`_end_early`); what was recorded is kept and written in every case.
        """
        system = self.system
        t0, h, n_steps = system.start, system.step, system.n_steps
        recorded = [f"{c}.{v}" for c, v in system.recorded()]
        units = [system.variables[c][v].unit or "1" for c, v in system.recorded()]
        types = [system.variables[c][v].type for c, v in system.recorded()]
        parameters = {n: s.parameters for n, s in system.components.items()}
        metadata = run_metadata(system.text, parameters, seed, system.path)
        descriptions = {
            f"{c}.{n}": v.description for c, vs in system.variables.items() for n, v in vs.items()
        }
        attributes = {}
        self._events = self._new_schedule()
        if self._events is not None:
            metadata["events"] = json.dumps([e.as_dict() for e in system.events])
            for i, event in enumerate(system.events, 1):
                flag = f"{FLAG_COMPONENT}.active_{i}"
                recorded.append(flag)
                units.append("1")
                types.append("Boolean")
                descriptions[flag] = f"1 while event {i} is in effect, else 0: {event.describe()}"
                attributes[flag] = {f"event_{k}": v for k, v in event.as_dict().items()}
        recorder = Recorder(
            recorded,
            units,
            n_steps,
            system.record_decimation,
            Path(out_dir) if out_dir is not None else None,
            system.flush_every,
            metadata,
            system.parameter_values(),
            descriptions,
            t0,
            h,
            self.csv,
            attributes,
            types,
        )
        observers: list[Observer] = [recorder, *self.observers]
        plan = self._plan()
        started = wall_clock.perf_counter()
        self.status, self.error, self.time, self.step_index = "running", None, t0, 0
        self.stepped_natively = False
        observers_started: list[Observer] = []
        self._report_initialization(plan, observers)
        try:
            try:
                self._initialize(plan, t0)
                for observer in observers:
                    observer.on_start(self)
                    observers_started.append(observer)
                self._loop(plan, t0, h, n_steps, observers)
            except Terminated as end:
                self._end_early(plan, end, observers_started)
            for unit in plan.units:
                unit.component.terminate()
            self.status = "terminated" if self.note else "ok"
        except (FMIError, MasterError) as error:
            self.status, self.error = "failed", str(error)
        except KeyboardInterrupt as stop:  # what ran is recorded and written, with this status
            when = "" if observers_started else " while the components initialized"
            self.status = "interrupted"
            self.error = f"interrupted ({interruption(stop)}){when} at t = {self.time:.9g} s"
        finally:
            self.wall_time = wall_clock.perf_counter() - started
            try:
                for observer in observers_started:
                    observer.on_end(self)
            finally:
                for unit in plan.units:
                    unit.component.free()
        result = recorder.result(self.status, self.error, self.wall_time, self.step_index)
        result.note = self.note
        if result.ok and out_dir is not None:
            result.extra_paths = self._write_extra(Path(out_dir))
        return result

    def _report_initialization(self, plan: Plan, observers: list[Observer]) -> None:
        """Hand the observers that have ``on_initialization`` the progress of long initializations."""
        listeners = [o for o in observers if hasattr(o, "on_initialization")]
        if not listeners:
            return

        def report(name: str, fraction: float) -> None:
            for listener in listeners:
                listener.on_initialization(name, fraction, self)

        for unit in plan.units:
            if hasattr(unit.component, "initialization_progress"):
                unit.component.initialization_progress = report

    def _end_early(self, plan: Plan, end: Terminated, observers: list[Observer]) -> None:
        """A component ended the run legally in base step ``k`` from :attr:`time` ``t``, its
        ``fmi2LastSuccessfulTime`` being ``t_L``: record one last row whose every value is of one
        communication point, with the relations of every other row of the scheme; :attr:`note`
        says who ended the run and when.

        - ``t_L = t + h`` (to 1e-9 relative; the usual case: the end falls on the grid): the row at
          ``t + h``, the base step completed for every other component as the loop would have
          (Gauss-Seidel: those after the one that ended get their inputs from the latest outputs,
          its own at ``t_L`` included, step and are read; Jacobi: those after it step, then every
          component is read), so it holds what a row of a run that went on would hold.
        - ``t < t_L < t + h``, no other component stepped yet in this base step (the one that ended
          is the first due in the order): the row at ``t_L``, the base step completed as above by a
          step of ``t_L - t`` (instead of ``d*h``) for every other due component; components
          inside a decimated step hold their outputs, as on every row.
        - otherwise (no progress, ``t_L <= t``, or another component already at ``t + h``): no row
          after that at ``t``, the last time every component reached; the note says so.

        The one that ended is read at ``t_L`` in every case with a row; the events' outputs and
        flags are those of tick ``k + 1``. A component that ends in the completion short of the
        row's time leaves the row out (the last row is that at ``t``)."""
        system = self.system
        t, k, h = self.time, self.step_index, system.step
        t_next = system.start + (k + 1) * h
        tolerance = 1e-9 * max(1.0, abs(t_next))
        self.note = str(end)
        last_row = f"; the last row is at t = {t:.9g} s, the last time every component reached"
        if end.time <= t + tolerance:
            return
        schedule = plan.schedule
        at = schedule.index(end.component, Operation.DO_STEP)
        complete = end.time >= t_next - tolerance
        if not complete and schedule.stepped_before(at, k):
            self.note += last_row
            return
        until = t_next if complete else end.time
        events = self._events
        for entry in schedule.step[at + 1 :]:  # the rest of the base step, as the loop walks it
            unit = plan.units[entry.unit]
            name, comp, operation = unit.name, unit.component, entry.operation
            if operation is Operation.SET_INPUTS:
                if entry.due(k):
                    comp.set_values(self._inputs(name, k))
            elif operation is Operation.DO_STEP:
                if entry.due(k):
                    try:
                        comp.step(t, unit.step if complete else until - t)
                    except Terminated as other:
                        if other.time < until - tolerance:  # it ended short of the row's time
                            self.note += last_row
                            return
            elif operation is Operation.GET_OUTPUTS:
                # complete: read as the loop reads; short of t + h: those that stepped to t_L
                read = entry.due(k) if complete else unit.every or not k % unit.decimation
                if read or name == end.component:
                    self._get(name, comp, until)
            else:
                events.apply_outputs(name, self.values, k + 1)
        if events is not None:
            events.set_flags(self.values, k + 1)
        self.time, self.step_index = until, k + 1
        for observer in observers:
            observer.on_step(until, k + 1, self)

    def _initialize(self, plan: Plan, t0: float) -> None:
        """The schedule's initialization: setup, Initialization Mode, the initial exchange (its sweep
        repeated until the exchanged values settle, at most once per component; sets
        :attr:`initialization_sweeps` and :attr:`initialization_settled`), the events' flags at
        ``t0``, then Initialization Mode's end and the first read."""
        schedule = plan.schedule
        self._walk(plan, schedule.initialization, t0)
        self.initialization_settled = False
        for sweep in range(1, len(plan.units) + 1):
            before = self.values.copy()
            self._walk(plan, schedule.sweep, t0)
            self.initialization_sweeps = sweep
            if np.array_equal(before, self.values, equal_nan=True):
                self.initialization_settled = True
                break
        if self._events is not None:
            self._events.forget_holds()
            self._events.set_flags(self.values, 0)
        self._walk(plan, schedule.start, t0)

    def _walk(self, plan: Plan, entries, t0: float) -> None:
        """Do every one of ``entries`` (initialization's, at ``t0``: tick 0)."""
        system = self.system
        for entry in entries:
            unit = plan.units[entry.unit]
            name, comp, operation = unit.name, unit.component, entry.operation
            if operation is Operation.SETUP:
                comp.setup(t0, system.stop, system.components[name].parameters)
            elif operation is Operation.ENTER_INITIALIZATION:
                comp.enter_initialization()
                comp.configure_exchange(self.get_names[name], self.set_names[name])
            elif operation is Operation.EXIT_INITIALIZATION:
                comp.exit_initialization()
            elif operation is Operation.SET_INPUTS:
                comp.set_values(self._inputs(name, 0))
            elif operation is Operation.GET_OUTPUTS:
                self._get(name, comp, t0)
            else:
                self._events.apply_outputs(name, self.values, 0)

    def _plan(self) -> Plan:
        """The run's :class:`Plan`: its schedule and, per component in the execution order, what its
        entries use (:class:`ComponentPlan`)."""
        system, h = self.system, self.system.step
        units = []
        for name in self.order:
            block, n_out = self.values[self.slices[name]], self.n_connected[name]
            d = system.components[name].decimation
            units.append(
                ComponentPlan(
                    name=name,
                    component=self.components[name],
                    decimation=d,
                    step=d * h,
                    block=block,
                    connected_sum=_summer(block[:n_out]),
                    sources=self.sources[name],
                    inputs=self._input_buffers[name],
                    n_connected=n_out,
                    every=d > 1 and system.components[name].exchange_every_step,
                    output_events=self._event_outputs[name],
                )
            )
        members = [
            Member(u.name, u.decimation, u.every, bool(self.set_names[u.name]), u.output_events)
            for u in units
        ]
        return Plan(build_schedule(system.scheme, members), tuple(units))

    def _loop(self, plan: Plan, t0: float, h: float, n_steps: int, observers: list[Observer]) -> None:
        """Base steps 0 .. n_steps-1: each walks the schedule's :attr:`~Schedule.step` table, in C
        when :meth:`_run_natively` can, else here; the scheme is only the table's order.

        A :class:`~plumecosim.runtime.components.Terminated` from a step propagates to :meth:`run`,
        whose :meth:`_end_early` records the last row, every value of it of one communication point:
        ``t + h`` (the base step completed), ``t_L`` (the others stepped by ``t_L - t``) or none
        after ``t``."""
        if self._run_natively(plan, t0, h, n_steps, observers):
            return
        values, overrides, converted, manipulators = (
            self.values,
            self._overrides,
            self._converted,
            self.manipulators,
        )
        events, event_inputs = self._events, self._event_inputs
        set_inputs, do_step, get_outputs = Operation.SET_INPUTS, Operation.DO_STEP, Operation.GET_OUTPUTS
        # the table's entries with the component plans they act on, their fields made local once
        walk = [(e.offset, e.modulus, e.operation, plan.units[e.unit]) for e in plan.schedule.step]
        for k in range(n_steps):
            t = t0 + k * h
            self.time, self.step_index = t, k
            for manipulator in manipulators:
                manipulator.before_step(t, k, self)
            t_next = t0 + (k + 1) * h
            for offset, modulus, operation, unit in walk:
                if (k + offset) % modulus:
                    continue
                if operation is set_inputs:
                    name = unit.name
                    if overrides[name] or converted[name] or event_inputs[name]:
                        unit.component.set_values(self._inputs(name, k))
                    else:
                        unit.component.set_values(values.take(unit.sources, out=unit.inputs, mode="clip"))
                elif operation is do_step:
                    unit.component.step(t, unit.step)
                elif operation is get_outputs:
                    unit.component.get_values(unit.block)
                    if unit.output_events:
                        events.read_outputs(unit.name, values)  # the outputs' own values
                    if unit.n_connected and not math.isfinite(unit.connected_sum()):
                        self._get(unit.name, unit.component, t_next)  # raises, naming the output
                else:  # override_outputs
                    events.apply_outputs(unit.name, values, k + 1)
            self.time, self.step_index = t_next, k + 1
            if events is not None:
                events.set_flags(values, k + 1)
            for observer in observers:
                observer.on_step(t_next, k + 1, self)

    def _run_natively(self, plan: Plan, t0: float, h: float, n_steps: int, observers: list[Observer]) -> bool:
        """Run the stepping loop with its base step in C (:mod:`plumecosim.runtime.stepper`) and return
        True, or return False at once if it cannot: a component is not an FMU whose inputs are reals
        in order, a connection converts units, a manipulator may change the inputs or an input is held.
        The system's events are applied in the C step too."""
        if (
            not self.native
            or self.manipulators
            or any(self._overrides.values())
            or any(self._converted.values())
        ):
            return False
        from plumecosim.runtime.stepper import NativeStep

        native = NativeStep.for_plan(plan, self.values, self._events)
        if native is None:
            return False
        self.stepped_natively = True
        failure = None
        try:
            for k in range(n_steps):
                t = t0 + k * h
                self.time, self.step_index = t, k
                failure = native.step(k, t)
                if failure is not None:
                    break
                t_next = t0 + (k + 1) * h
                self.time, self.step_index = t_next, k + 1
                for observer in observers:
                    observer.on_step(t_next, k + 1, self)
        finally:
            native.set_times(t0, h, self.step_index, failure)
        if failure is not None:  # entry failure.entry of the base step's table, in base step k from t
            unit = plan.units[plan.schedule.entry(failure.entry).unit]
            if failure.call == "not finite":
                t_next = t0 + (self.step_index + 1) * h
                self._get(unit.name, unit.component, t_next)  # raises, naming the output
                raise MasterError(f"component '{unit.name}': an output is not finite at t = {t_next:.9g} s")
            unit.component.native_failed(failure.call, failure.status, self.time, failure.batch)
        return True

    def _write_extra(self, out_dir: Path) -> list[Path]:
        paths = []
        for name in self.order:
            for key, dataset in self.components[name].extra_datasets().items():
                path = out_dir / f"{name}_{key}.nc"
                dataset.to_netcdf(path)
                paths.append(path)
        return paths


@dataclass(slots=True, eq=False)
class ComponentPlan:
    """What the schedule's entries of one component use, made once a run."""

    name: str
    component: Component
    decimation: int
    #: its step, ``decimation`` base steps
    step: float
    #: its block of the master's values (a view made once, so that a component may keep a pointer to it)
    block: np.ndarray
    #: the sum of its connected outputs, as they are then (not finite if one is not)
    connected_sum: Callable[[], float]
    #: each input's position in the master's values
    sources: np.ndarray
    #: the array its inputs are gathered into (the same at every set)
    inputs: np.ndarray
    #: how many of its outputs feed a connection (the first of its block)
    n_connected: int
    #: exchanged at every base step (``exchange_every_step`` with ``decimation > 1``)
    every: bool
    #: events act on some of its outputs
    output_events: bool


@dataclass(frozen=True)
class Plan:
    """A run's schedule and its components' plans, ``units[entry.unit]`` for each entry."""

    schedule: Schedule
    units: tuple[ComponentPlan, ...]


def _summer(outputs: np.ndarray):
    """A function of no arguments that sums ``outputs`` (a view) as it is then: a Python sum for up
    to 32 values (numpy's reduction has a fixed cost of about 1 us a call), numpy's for more."""
    if len(outputs) > 32:

        def total() -> float:
            with np.errstate(over="ignore", invalid="ignore"):  # finite values whose sum overflows
                return np.add.reduce(outputs)

        return total
    values = outputs.tolist
    return lambda: sum(values())


class ProgressBar:
    """Observer that writes a few progress lines to a stream (stderr) on runs longer than a second."""

    def __init__(self, stream, lines: int = 5, min_seconds: float = 1.0):
        self.stream = stream
        self.lines = lines
        self.min_seconds = min_seconds
        self._initializing: dict[str, list[float]] = {}  # name -> [started, last line]

    def on_initialization(self, name: str, fraction: float, master: FixedStepMaster) -> None:
        """A line every ``min_seconds`` while component ``name`` initializes (e.g. the plume's spin-up)."""
        now = wall_clock.perf_counter()
        started, last = self._initializing.setdefault(name, [now, now])
        if now - last < self.min_seconds:
            return
        self._initializing[name][1] = now
        elapsed = now - started
        eta = f", eta {elapsed / fraction - elapsed:.0f} s" if fraction > 0 else ""
        self.stream.write(
            f"plumecosim: {name}: initializing [{'#' * round(20 * fraction):<20}] {100 * fraction:5.1f} %  "
            f"wall {elapsed:.1f} s{eta}\n"
        )
        self.stream.flush()

    def on_start(self, master: FixedStepMaster) -> None:
        self._started = wall_clock.perf_counter()
        self._n = max(1, master.system.n_steps)
        self._next = 1

    def on_step(self, t: float, k: int, master: FixedStepMaster) -> None:
        if k * self.lines < self._next * self._n:
            return
        self._next += 1
        elapsed = wall_clock.perf_counter() - self._started
        if elapsed >= self.min_seconds:
            fraction = k / self._n
            bar = "#" * round(20 * fraction)
            self.stream.write(
                f"plumecosim: [{bar:<20}] {100 * fraction:5.1f} %  t = {t:.6g} s  "
                f"wall {elapsed:.1f} s, eta {elapsed / fraction - elapsed:.1f} s\n"
            )
            self.stream.flush()

    def on_end(self, master: FixedStepMaster) -> None:
        """Nothing to close."""
