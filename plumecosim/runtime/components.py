"""Co-simulation components the master drives: FMUs (through fmpy) and in-process Python components.

Every component has the same life cycle, driven by :class:`plumecosim.runtime.master.FixedStepMaster`
in the order written once, on :class:`Component`.

Values are exchanged as one batched float64 array per direction: one ``fmi2SetReal`` and one
``fmi2GetReal`` call per component and step for the reals (integers and booleans only if some are
exchanged).
"""

from __future__ import annotations

import ctypes
import dataclasses
import functools
import importlib
import itertools
import math
import shutil
import tempfile
import time as wall_clock
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from plumecosim.errors import EXIT_RUN_FAILED, PlumecosimError

FMI_STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")


class FMIError(PlumecosimError, RuntimeError):
    """An FMI call (or a Python component's step) that failed.

    Attributes
    ----------
    component : str
        Instance name of the component.
    function : str
        The FMI function (e.g. ``fmi2DoStep``) or component method that failed.
    time : float
        Simulation time of the call, s.
    log : list of str
        The component's log messages collected up to the failure.
    """

    exit_code = EXIT_RUN_FAILED

    def __init__(self, component: str, function: str, time: float, reason: str, log: list[str] | None = None):
        self.component = component
        self.function = function
        self.time = time
        self.log = list(log or [])
        detail = f"; log: {' | '.join(self.log[-5:])}" if self.log else ""
        super().__init__(f"component '{component}': {function} failed at t = {time:.9g} s: {reason}{detail}")


class Terminated(Exception):
    """A component ended the simulation legally: ``fmi2DoStep`` returned ``fmi2Discard`` with
    ``fmi2Terminated = true``; ``time`` is its ``fmi2LastSuccessfulTime``, s. Not an error."""

    def __init__(self, component: str, time: float):
        self.component = component
        self.time = time
        super().__init__(
            f"component '{component}' ended the run at t = {time:.9g} s (fmi2Discard with fmi2Terminated)"
        )


@dataclass(frozen=True)
class VariableInfo:
    """Declaration of one scalar variable of a component (a subset of an FMI ScalarVariable)."""

    name: str
    type: str = "Real"  # Real | Integer | Boolean | String | Enumeration
    causality: str = "local"  # parameter | calculatedParameter | input | output | local | independent
    variability: str = "continuous"
    unit: str | None = None
    start: float | int | bool | str | None = None
    value_reference: int = 0
    description: str = ""
    initial: str | None = None  # exact | approx | calculated; None: the FMI default
    items: tuple[tuple[str, int], ...] = ()  # an Enumeration's (item name, value) pairs
    #: The unit's <BaseUnit>: SI exponents (kg, m, s, A, K, mol, cd, rad), factor, offset; None if undefined
    base_unit: tuple[float, ...] | None = None


_BASE_EXPONENTS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


def fmu_variables(fmu_path: str | Path) -> dict[str, VariableInfo]:
    """The variable declarations of an FMU, read from its ``modelDescription.xml`` once per file
    version in this process (as :func:`model_description`); a new dict each call."""
    stat = Path(fmu_path).stat()
    return dict(_variables_of(str(Path(fmu_path).resolve()), stat.st_mtime_ns, stat.st_size))


def model_description(fmu_path: str | Path):
    """fmpy's ``ModelDescription`` of an FMU, parsed once per file version in this process."""
    stat = Path(fmu_path).stat()
    return _parsed_description(str(Path(fmu_path).resolve()), stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=64)
def _parsed_description(path: str, mtime_ns: int, size: int):
    from fmpy import read_model_description

    return read_model_description(path)


@functools.lru_cache(maxsize=64)
def _variables_of(path: str, mtime_ns: int, size: int) -> dict[str, VariableInfo]:
    description = _parsed_description(path, mtime_ns, size)
    bases = {
        u.name: (*(getattr(u.baseUnit, k) for k in _BASE_EXPONENTS), u.baseUnit.factor, u.baseUnit.offset)
        for u in description.unitDefinitions
        if u.baseUnit is not None
    }
    variables = {}
    for v in description.modelVariables:
        unit = v.unit if v.unit is not None else (v.declaredType.unit if v.declaredType is not None else None)
        variables[v.name] = VariableInfo(
            v.name,
            v.type,
            v.causality,
            v.variability,
            unit,
            _parse_start(v.type, v.start),
            v.valueReference,
            v.description or "",
            v.initial,
            tuple((i.name, int(i.value)) for i in v.declaredType.items) if v.type == "Enumeration" else (),
            bases.get(unit),
        )
    return variables


def _parse_start(type_: str, start: Any) -> float | int | bool | str | None:
    if start is None or type_ == "String":
        return start
    if type_ == "Real":
        return float(start)
    if type_ in ("Integer", "Enumeration"):
        return int(start)
    return start in (True, "true", "1", 1)


class Component(ABC):
    """Interface of a co-simulation component, and the master's call order.

    Call-order contract of :class:`~plumecosim.runtime.master.FixedStepMaster` (every component
    sees exactly this sequence; observers and manipulators are called where it says). The
    components' calls of steps 1-5 are data: the tables of a
    :class:`~plumecosim.runtime.schedule.Schedule` (:func:`~plumecosim.runtime.schedule.build_schedule`
    from the scheme and the components), which the master's Python loop and its C step both walk as
    they are; the entries' operations are named below in brackets.

    1. ``setup(t0, t_stop, parameters)`` for every component, in execution order [setup].
    2. ``enter_initialization()`` for every component; ``configure_exchange`` fixes, per component,
       the variables read (connected outputs first, then recorded ones) and the inputs written
       [enter_initialization].
    3. Initial exchange, in Initialization Mode (FMI 2.0 section 4.2.4: inputs may be set and the
       InitialUnknowns read between ``fmi2EnterInitializationMode`` and
       ``fmi2ExitInitializationMode``): every component's ``get_values`` [get_outputs; steps 1-3:
       ``Schedule.initialization``]; then Jacobi sweeps (``Schedule.sweep``), each ``set_values``
       of every component's connected inputs [set_inputs] and then ``get_values`` of every
       component, until a sweep changes no exchanged value or after as many sweeps as there are
       components. Without an algebraic loop that is the fixed point (a chain of direct
       feedthrough through n components settles in at most n sweeps); libcosim iterates the same
       exchange as many times as there are components, so both start from the same values.
       :attr:`~plumecosim.runtime.master.FixedStepMaster.initialization_sweeps` says how many ran.
    4. ``exit_initialization()`` for every component (models validate parameters at the latest
       here) [exit_initialization]; every component's ``get_values`` (``Schedule.start``).
       Observers' ``on_start`` (the recorder records ``t0``).
    5. For k = 0 .. N-1, at ``t = t0 + k*h`` (``h`` the base step): manipulators' ``before_step``;
       then the entries of ``Schedule.step`` in order, each when it is due at ``k``; for a
       component of decimation ``d`` (step ``d*h``) that is when one of its steps starts,
       ``k % d == 0``, for [set_inputs] and [do_step] ``step(t, d*h)``:

       - Gauss-Seidel (execution order = ``order``, else
         :func:`~plumecosim.runtime.master.gauss_seidel_order`): per component,
         ``set_values(inputs from the latest outputs)``, ``step(t, d*h)``, ``get_values``;
       - Jacobi: first ``set_values`` of every due component from the outputs at ``t``, then
         ``step`` of each, then ``get_values`` of each.

       A decimated component's outputs are read [get_outputs] (made visible to the others and the
       recorder) at the end of its step, ``(k + 1) % d == 0``, and held in between, as libcosim
       does; one with ``exchange_every_step`` (multirate: the plume's field held between its
       steps) has its inputs set and its outputs read at every base step, so outputs that depend
       directly on the inputs (the concentration at the query points) follow them. Every
       output that feeds a connection is checked for NaN/Inf right after it is read. Then the
       observers' ``on_step(t_{k+1}, k+1)``.
       The system's ``[[events]]`` (:mod:`plumecosim.runtime.events`) call nothing more: an event on an
       input changes the values ``set_values`` passes for the step from ``t_k``; one on an output
       changes the value read, right after the check (for a decimated component's held output, at
       every base step, from its own value) [override_outputs, the entry after the component's
       get_outputs], before anyone else sees it; the events' flags are
       set before the observers' ``on_step``. In Initialization Mode (step 3) those in effect at
       ``t0`` act the same way; a ``hold`` from ``t0`` freezes the value of its first use after
       them (an output's as step 4 reads it, an input's as its step from ``t0`` receives it).
       A ``step`` that raises :class:`Terminated` (an FMU's ``fmi2DoStep`` returned ``fmi2Discard``
       with ``fmi2Terminated``; a Python component may raise it too) ends the loop there, after
       one last row whose values are all of one communication point, with the relations of the
       scheme's other rows (``FixedStepMaster._end_early``): if its last successful time ``t_L``
       is ``t + h``, the base step is completed for the others as above (the entries after its
       do_step: Gauss-Seidel: those after it ``set_values``, ``step``, ``get_values``; Jacobi:
       those after it ``step``, then every ``get_values``) and the observers' ``on_step(t + h,
       k + 1)``; if ``t < t_L < t + h`` and no other component has stepped yet in this base step,
       the same with steps of ``t_L - t`` and ``on_step(t_L, k + 1)``; otherwise no more calls
       (the last row is that at ``t``). The run's status is ``"terminated"``.
    6. ``terminate()`` of every component (only if the run succeeded), observers' ``on_end``, then
       ``free()`` of every component — also after a failure, so the recorder flushes what it has.

    Parameters
    ----------
    name : str
        Instance name, unique in a system.
    """

    def __init__(self, name: str):
        self.name = name

    @property
    @abstractmethod
    def variables(self) -> dict[str, VariableInfo]:
        """Variable declarations by name."""

    @abstractmethod
    def setup(self, start_time: float, stop_time: float, start_values: dict[str, Any]) -> None:
        """Instantiate, set up the experiment and apply start values / parameters."""

    @abstractmethod
    def enter_initialization(self) -> None:
        """Enter initialization mode."""

    @abstractmethod
    def exit_initialization(self) -> None:
        """Exit initialization mode (the model validates its parameters here at the latest)."""

    @abstractmethod
    def configure_exchange(self, get_names: list[str], set_names: list[str]) -> None:
        """Fix the variables read by :meth:`get_values` and written by :meth:`set_values`, in order."""

    @abstractmethod
    def get_values(self, out: np.ndarray) -> None:
        """Write the configured variables' values into ``out`` (float64, length of ``get_names``)."""

    @abstractmethod
    def set_values(self, values: np.ndarray) -> None:
        """Set the configured input variables from ``values`` (float64, length of ``set_names``). The
        master refills the same array for every call: a component copies what it keeps."""

    @abstractmethod
    def step(self, t: float, h: float) -> None:
        """Advance from communication point ``t`` by ``h`` seconds."""

    def extra_datasets(self) -> dict[str, Any]:
        """Extra result datasets (``name -> xarray.Dataset``) written next to the run's results."""
        return {}

    @abstractmethod
    def terminate(self) -> None:
        """End the simulation of this component."""

    @abstractmethod
    def free(self) -> None:
        """Release every resource; safe to call more than once and after a failure."""


_DOUBLE_P = ctypes.POINTER(ctypes.c_double)
_INT_P = ctypes.POINTER(ctypes.c_int)
_UINT_P = ctypes.POINTER(ctypes.c_uint)


_COMPONENT, _VR_ARRAY, _SIZE = ctypes.c_void_p, _UINT_P, ctypes.c_size_t
#: The FMI 2.0 functions a component calls directly (the batched get/set of the stepping loop and
#: the life cycle), with their C argument types; each returns an ``fmi2Status`` (int).
FMI2_FUNCTIONS: dict[str, list] = {
    "fmi2SetupExperiment": [
        _COMPONENT,
        ctypes.c_int,
        ctypes.c_double,
        ctypes.c_double,
        ctypes.c_int,
        ctypes.c_double,
    ],
    "fmi2EnterInitializationMode": [_COMPONENT],
    "fmi2ExitInitializationMode": [_COMPONENT],
    "fmi2DoStep": [_COMPONENT, ctypes.c_double, ctypes.c_double, ctypes.c_int],
    "fmi2GetReal": [_COMPONENT, _VR_ARRAY, _SIZE, ctypes.c_void_p],
    "fmi2SetReal": [_COMPONENT, _VR_ARRAY, _SIZE, ctypes.c_void_p],
    "fmi2GetInteger": [_COMPONENT, _VR_ARRAY, _SIZE, ctypes.c_void_p],
    "fmi2SetInteger": [_COMPONENT, _VR_ARRAY, _SIZE, ctypes.c_void_p],
    "fmi2GetBoolean": [_COMPONENT, _VR_ARRAY, _SIZE, ctypes.c_void_p],
    "fmi2SetBoolean": [_COMPONENT, _VR_ARRAY, _SIZE, ctypes.c_void_p],
    "fmi2SetString": [_COMPONENT, _VR_ARRAY, _SIZE, ctypes.POINTER(ctypes.c_char_p)],
    "fmi2Terminate": [_COMPONENT],
    "fmi2GetBooleanStatus": [_COMPONENT, ctypes.c_int, ctypes.POINTER(ctypes.c_int)],
    "fmi2GetRealStatus": [_COMPONENT, ctypes.c_int, ctypes.POINTER(ctypes.c_double)],
}
_FMI2_TERMINATED, _FMI2_LAST_SUCCESSFUL_TIME = 3, 2  # fmi2StatusKind


#: plumecosim's glue extensions (not FMI functions; an FMU without them runs the same, in one call)
EXTENSION_FUNCTIONS: dict[str, list] = {
    "plumecosimInitializeSlice": [_COMPONENT, ctypes.c_double, ctypes.POINTER(ctypes.c_double)],
}


def _unpack(fmu_path: Path, folder: str) -> None:
    """Extract what an instance of the FMU uses into ``folder``: its model description, binaries and
    resources (not its sources or documentation)."""
    from fmpy import extract

    extract(
        str(fmu_path),
        folder,
        include=lambda name: name == "modelDescription.xml" or name.startswith(("binaries/", "resources/")),
    )


def _bind_fmi_functions(dll: ctypes.CDLL) -> dict[str, Any]:
    """The functions of :data:`FMI2_FUNCTIONS` (and those of :data:`EXTENSION_FUNCTIONS` the library
    has) from an FMU's library, declared once from the tables."""
    bound = {}
    for name, argtypes in (*FMI2_FUNCTIONS.items(), *EXTENSION_FUNCTIONS.items()):
        if name in EXTENSION_FUNCTIONS and not hasattr(dll, name):
            continue
        function = getattr(dll, name)
        function.argtypes = argtypes
        function.restype = ctypes.c_int
        bound[name] = function
    return bound


_STATE_P = ctypes.POINTER(ctypes.c_void_p)
#: The FMI 2.0 state functions a warm worker uses to restore a finished initialization
STATE_FUNCTIONS: dict[str, list] = {
    "fmi2GetFMUstate": [_COMPONENT, _STATE_P],
    "fmi2SetFMUstate": [_COMPONENT, ctypes.c_void_p],
    "fmi2FreeFMUstate": [_COMPONENT, _STATE_P],
    "fmi2SerializedFMUstateSize": [_COMPONENT, ctypes.c_void_p, ctypes.POINTER(ctypes.c_size_t)],
    "fmi2SerializeFMUstate": [_COMPONENT, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_size_t],
    "fmi2DeSerializeFMUstate": [_COMPONENT, ctypes.c_char_p, ctypes.c_size_t, _STATE_P],
}


@dataclass
class _Unpacked:
    """An FMU file unpacked once: folder, description, variables, a handle keeping its library loaded."""

    folder: str
    description: Any
    variables: dict[str, VariableInfo]
    library: Any = None


class RunReuse:
    """What FMU components reuse from one run to the next: only the components given this object
    (``FMUComponent(..., reuse=r)``, ``System.make_components(r)``; a study's warm worker keeps one for
    its process and passes it to each run); a component without one shares nothing.

    Each FMU file (by content) is unpacked and its description read once, and its library stays
    loaded (one extra handle); each run instantiates it again. An FMU with the glue's
    ``plumecosimInitializeSlice`` (every plumecosim FMU; the long
    initialization is the plume's spin-up) serializes its state when its first initialization ends
    (``fmi2SerializeFMUstate``), keyed by the FMU's content, its start and stop times and its start
    values; a later instance with the same key, whose inputs were not set yet, restores it
    (``fmi2SetFMUstate``) instead of initializing again. The :attr:`MAX_STATES` last used keys are kept.
    """

    #: Serialized initial states kept (the least recently used is dropped first)
    MAX_STATES = 8

    def __init__(self):
        self.unpacked: dict[str, _Unpacked] = {}
        self.states: dict[tuple, bytes] = {}
        self.restored = 0  # initializations restored instead of run


class _Batch:
    """Value references of one FMI type and their positions in the exchanged float64 array."""

    def __init__(self, type_: str, refs: list[int], positions: list[int], ctype: type):
        self.type = type_
        self.n = len(refs)
        self.refs = np.array(refs, dtype=np.uint32)
        self.positions = np.array(positions, dtype=np.intp)
        self.buffer = np.zeros(self.n, dtype=np.float64 if ctype is ctypes.c_double else np.int32)
        self.refs_p = self.refs.ctypes.data_as(_UINT_P)
        self.buffer_p = self.buffer.ctypes.data_as(_DOUBLE_P if ctype is ctypes.c_double else _INT_P)
        self.contiguous = positions == list(range(len(positions)))


_LOG_SINKS: dict[int, Any] = {}  # componentEnvironment key -> the FMUComponent's logger
_LOG_KEYS = itertools.count(1)
_DISPATCHER: list[Any] = []


def _log_dispatcher():
    """The one logger function every FMU instance of this process reports to.

    fmpy's C logger proxy keeps a single global Python callback (the last one registered), so a
    per-component callback would dangle once its component is gone and crash whatever FMU logs
    next. This dispatcher is created once and never freed; messages of FMUs that are not ours
    (componentEnvironment unknown) go to fmpy's default printer.
    """
    if not _DISPATCHER:
        from fmpy.fmi2 import fmi2CallbackLoggerTYPE, printLogMessage

        def dispatch(env, instance_name, status, category, message) -> None:
            sink = _LOG_SINKS.get(env or 0)
            if sink is None:
                printLogMessage(env, instance_name, status, category, message)
            else:
                sink(env, instance_name, status, category, message)

        _DISPATCHER.append(fmi2CallbackLoggerTYPE(dispatch))
    return _DISPATCHER[0]


class FMUComponent(Component):
    """An FMI 2.0 Co-Simulation FMU driven through fmpy's ``FMU2Slave``.

    The hot calls (``fmi2SetReal``, ``fmi2DoStep``, ``fmi2GetReal``) go straight to the shared
    library with preallocated arrays; every FMI status is checked in :meth:`_check`, which raises an
    :class:`FMIError` that includes the FMU's log messages.

    Parameters
    ----------
    name : str
        Instance name.
    fmu_path : str or Path
        Path of the ``.fmu`` file.
    logging_on : bool
        Ask the FMU to log its debug categories too.
    reuse : RunReuse, optional
        What it may take from and leave to the runs before and after it (:class:`RunReuse`); None
        (the default): it unpacks, loads and initializes the FMU itself and shares nothing.
    """

    #: Wall-clock length aimed at for one slice of a long initialization, s
    SLICE_SECONDS = 0.1

    def __init__(
        self, name: str, fmu_path: str | Path, logging_on: bool = False, reuse: RunReuse | None = None
    ):
        super().__init__(name)
        self.fmu_path = Path(fmu_path)
        self._reuse = reuse
        self._unpacked: _Unpacked | None = None
        self._state_key: tuple | None = None
        self._inputs_set = False
        if reuse is not None:
            self._unpacked = self._unpack_once(reuse)
            self._description, self._variables = self._unpacked.description, self._unpacked.variables
        else:
            self._description = model_description(self.fmu_path)
            self._variables = fmu_variables(self.fmu_path)
        self._logging_on = logging_on
        self.log: list[str] = []
        self.time = 0.0
        self._slave = None
        #: Called ``(name, fraction)`` between the slices of a long initialization (the master sets it)
        self.initialization_progress: Callable[[str, float], None] | None = None
        self._slice_budget = 1.0e6  # model work units per slice, adapted to SLICE_SECONDS
        self._unzip_dir: str | None = None
        self._get: list[_Batch] = []
        self._set: list[_Batch] = []
        self._mode = ""  # named in the errors of get/set calls made in Initialization Mode

    @property
    def variables(self) -> dict[str, VariableInfo]:
        return self._variables

    def _logger(self, env, instance_name, status, category, message) -> None:
        label = FMI_STATUS[status] if 0 <= status < len(FMI_STATUS) else str(status)
        self.log.append(f"[{label}] {message.decode('utf-8', 'replace')}")

    def _check(self, status: int, function: str) -> None:
        """Turn an FMI status into an exception: the one place where FMI errors are raised."""
        if status > 1:
            label = FMI_STATUS[status] if 0 <= status < len(FMI_STATUS) else "illegal status"
            reason = f"status {status} ({label})"
            if label == "pending":
                reason += "; asynchronous steps are not supported, expected the step to complete"
            elif label == "discard" and function == "fmi2DoStep":
                reason += " without fmi2Terminated; expected fmi2OK or fmi2Discard with fmi2Terminated"
            raise FMIError(self.name, function, self.time, reason, self.log)

    def _raise_if_terminated(self) -> None:
        """After a Discarded step: raise :class:`Terminated` if the FMU says ``fmi2Terminated``."""
        flag, last = ctypes.c_int(0), ctypes.c_double(self.time)
        status = self._fn["fmi2GetBooleanStatus"](self._c, _FMI2_TERMINATED, ctypes.byref(flag))
        if status != 0 or not flag.value:
            return
        status = self._fn["fmi2GetRealStatus"](self._c, _FMI2_LAST_SUCCESSFUL_TIME, ctypes.byref(last))
        self._check(status, "fmi2GetRealStatus(fmi2LastSuccessfulTime)")
        raise Terminated(self.name, last.value)

    def setup(self, start_time: float, stop_time: float, start_values: dict[str, Any]) -> None:
        from fmpy.fmi2 import (
            FMU2Slave,
            defaultCallbacks,
            fmi2CallbackFunctions,
        )
        from fmpy.logging import addLoggerProxy

        from plumecosim.runtime.fmu_vetting import FMUVetError, vet_fmu

        self.time = start_time
        try:
            if self._unpacked is None:
                self._unzip_dir = tempfile.mkdtemp(prefix=f"plumecosim-{self.name}-")
                _unpack(self.fmu_path, self._unzip_dir)
        except OSError as error:  # a full disk or a file size limit
            raise FMIError(
                self.name,
                "setup",
                start_time,
                f"cannot unpack {self.fmu_path} into {tempfile.gettempdir()}: {error}",
            ) from None
        unzip_dir = self._unzip_dir if self._unpacked is None else self._unpacked.folder
        cs = self._description.coSimulation
        if cs is None:
            raise FMIError(self.name, "setup", start_time, f"{self.fmu_path} is not a Co-Simulation FMU")
        vet_fmu(self.fmu_path, cs.modelIdentifier)  # a damaged library must not crash the process
        try:
            self._slave = FMU2Slave(
                guid=self._description.guid,
                unzipDirectory=unzip_dir,
                modelIdentifier=cs.modelIdentifier,
                instanceName=self.name,
            )
        except Exception as error:  # fmpy raises a bare Exception for a library it cannot load
            raise FMUVetError(f"{self.fmu_path}: its library cannot be loaded: {error}") from None
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = _log_dispatcher()
        callbacks.allocateMemory = defaultCallbacks.allocateMemory
        callbacks.freeMemory = defaultCallbacks.freeMemory
        self._log_key = next(_LOG_KEYS)
        callbacks.componentEnvironment = self._log_key
        _LOG_SINKS[self._log_key] = self._logger
        # fmpy's proxy formats the variadic message, then calls ONE process-wide function: ours,
        # which lives as long as the process and routes each message by componentEnvironment
        addLoggerProxy(ctypes.byref(callbacks))
        self._callbacks = callbacks  # keep alive while the FMU lives
        dll = self._slave.dll
        try:
            self._slave.instantiate(callbacks=callbacks, loggingOn=self._logging_on)
        except Exception as error:
            raise FMIError(self.name, "fmi2Instantiate", start_time, str(error), self.log) from None
        self._c = self._slave.component
        self._fn = _bind_fmi_functions(dll)
        self._do_step = self._fn["fmi2DoStep"]
        setup = self._fn["fmi2SetupExperiment"]
        self._check(setup(self._c, 0, 0.0, start_time, 1, stop_time), "fmi2SetupExperiment")
        self._apply(start_values)
        if self._unpacked is not None:
            if self._unpacked.library is None:  # one more handle: the library stays loaded between runs
                self._unpacked.library = ctypes.CDLL(dll._name)
            values = tuple(sorted((n, repr(v)) for n, v in start_values.items()))
            self._state_key = (self._unpacked.folder, start_time, stop_time, values)

    def _apply(self, values: dict[str, Any]) -> None:
        for name, value in values.items():
            v = self._variables[name]
            ref = (ctypes.c_uint * 1)(v.value_reference)
            if v.type == "Real":
                status = self._fn["fmi2SetReal"](self._c, ref, 1, ctypes.byref(ctypes.c_double(float(value))))
            elif v.type in ("Integer", "Enumeration"):
                status = self._fn["fmi2SetInteger"](self._c, ref, 1, ctypes.byref(ctypes.c_int(int(value))))
            elif v.type == "Boolean":
                status = self._fn["fmi2SetBoolean"](
                    self._c, ref, 1, ctypes.byref(ctypes.c_int(int(bool(value))))
                )
            else:
                status = self._fn["fmi2SetString"](
                    self._c, ref, 1, (ctypes.c_char_p * 1)(str(value).encode())
                )
            self._check(status, f"fmi2Set{v.type}({name})")

    def enter_initialization(self) -> None:
        self._check(self._fn["fmi2EnterInitializationMode"](self._c), "fmi2EnterInitializationMode")
        self._mode = " in Initialization Mode"

    def exit_initialization(self) -> None:
        self._initialize_in_slices("fmi2ExitInitializationMode")  # named in its errors
        self._check(self._fn["fmi2ExitInitializationMode"](self._c), "fmi2ExitInitializationMode")
        self._mode = ""

    def initialize_partly(self, seconds: float = 0.5) -> tuple[float, float]:
        """In Initialization Mode: start the initialization (the model checks its parameters and
        allocates its state) and run it for about ``seconds``; return the fraction done and the
        whole initialization's wall time, s (estimated from the part run when the fraction is < 1).
        The initialization is finished (``fmi2ExitInitializationMode``) only if that took no longer.
        """
        started = wall_clock.perf_counter()
        initialize_slice = self._fn.get("plumecosimInitializeSlice")
        fraction, budget = ctypes.c_double(0.0), 1000.0
        while initialize_slice is not None:
            status = initialize_slice(self._c, budget, ctypes.byref(fraction))
            if status:
                self._check(status, "fmi2ExitInitializationMode")
            elapsed = wall_clock.perf_counter() - started
            if fraction.value >= 1.0:
                break
            if elapsed > seconds:
                return fraction.value, elapsed / max(fraction.value, 1e-12)
            budget *= 4.0
        self.exit_initialization()
        return 1.0, wall_clock.perf_counter() - started

    def _initialize_in_slices(self, function: str) -> None:
        """Do the model's long initialization (the plume's spin-up), which ``function`` (the call named
        in its errors) would otherwise
        run in one C call, in slices of about :attr:`SLICE_SECONDS` through the glue's
        ``plumecosimInitializeSlice``: Ctrl-C is seen between slices (the instance stays freeable) and
        :attr:`initialization_progress` hears the fraction done. Nothing to do for an FMU without it."""
        initialize_slice = self._fn.get("plumecosimInitializeSlice")
        if initialize_slice is None:
            return
        reuse, key = self._reuse, self._state_key
        if reuse is not None and key is not None and not self._inputs_set:
            self._state_key = None  # one attempt per instance, before its first initialization
            if key in reuse.states:
                reuse.states[key] = reuse.states.pop(key)  # the last used is dropped last
                self._restore_state(reuse.states[key], function)
                reuse.restored += 1
            else:
                self._initialize_in_slices(function)
                reuse.states[key] = self._serialized_state(function)
                while len(reuse.states) > reuse.MAX_STATES:
                    reuse.states.pop(next(iter(reuse.states)))
                return
        fraction, budget = ctypes.c_double(0.0), self._slice_budget
        while True:
            started = wall_clock.perf_counter()
            status = initialize_slice(self._c, budget, ctypes.byref(fraction))
            if status:
                self._check(status, function)
            if fraction.value >= 1.0:
                break
            elapsed = wall_clock.perf_counter() - started
            budget = max(1000.0, budget * min(4.0, max(0.25, self.SLICE_SECONDS / max(elapsed, 1e-6))))
            if self.initialization_progress is not None:
                self.initialization_progress(self.name, fraction.value)
        self._slice_budget = budget

    def _unpack_once(self, reuse: RunReuse) -> _Unpacked:
        import hashlib

        digest = hashlib.sha256(self.fmu_path.read_bytes()).hexdigest()
        if digest not in reuse.unpacked:
            folder = tempfile.mkdtemp(prefix=f"plumecosim-{self.fmu_path.stem}-")
            _unpack(self.fmu_path, folder)
            description = model_description(self.fmu_path)
            reuse.unpacked[digest] = _Unpacked(folder, description, fmu_variables(self.fmu_path))
        return reuse.unpacked[digest]

    def _state_functions(self) -> dict[str, Any]:
        dll, bound = self._slave.dll, {}
        for name, argtypes in STATE_FUNCTIONS.items():
            function = getattr(dll, name)
            function.argtypes, function.restype = argtypes, ctypes.c_int
            bound[name] = function
        return bound

    def _serialized_state(self, function: str) -> bytes:
        """The instance's FMU state, serialized (``fmi2GetFMUstate``, ``fmi2SerializeFMUstate``)."""
        fn, state, size = self._state_functions(), ctypes.c_void_p(), ctypes.c_size_t()
        self._check(fn["fmi2GetFMUstate"](self._c, ctypes.byref(state)), f"fmi2GetFMUstate ({function})")
        try:
            self._check(
                fn["fmi2SerializedFMUstateSize"](self._c, state, ctypes.byref(size)),
                "fmi2SerializedFMUstateSize",
            )
            buffer = ctypes.create_string_buffer(size.value)
            self._check(fn["fmi2SerializeFMUstate"](self._c, state, buffer, size), "fmi2SerializeFMUstate")
        finally:
            fn["fmi2FreeFMUstate"](self._c, ctypes.byref(state))
        return buffer.raw

    def _restore_state(self, data: bytes, function: str) -> None:
        """Start the initialization (the model allocates its state) and restore a serialized one over it."""
        fn, state, fraction = self._state_functions(), ctypes.c_void_p(), ctypes.c_double(0.0)
        status = self._fn["plumecosimInitializeSlice"](self._c, 1.0, ctypes.byref(fraction))
        self._check(status, function)
        self._check(
            fn["fmi2DeSerializeFMUstate"](self._c, data, len(data), ctypes.byref(state)),
            "fmi2DeSerializeFMUstate",
        )
        try:
            self._check(fn["fmi2SetFMUstate"](self._c, state), "fmi2SetFMUstate")
        finally:
            fn["fmi2FreeFMUstate"](self._c, ctypes.byref(state))

    def _batches(self, names: list[str]) -> list[_Batch]:
        batches = []
        for type_, ctype in (("Real", ctypes.c_double), ("Integer", ctypes.c_int), ("Boolean", ctypes.c_int)):
            pairs = [
                (self._variables[n].value_reference, i)
                for i, n in enumerate(names)
                if self._variables[n].type.replace("Enumeration", "Integer") == type_
            ]
            if pairs:
                batches.append(_Batch(type_, [r for r, _ in pairs], [i for _, i in pairs], ctype))
        return batches

    def configure_exchange(self, get_names: list[str], set_names: list[str]) -> None:
        for n in (*get_names, *set_names):
            if self._variables[n].type == "String":
                raise FMIError(
                    self.name, "configure_exchange", self.time, f"String variable '{n}' cannot be exchanged"
                )
        self._get = self._batches(get_names)
        self._set = self._batches(set_names)
        self._get_fn = {b.type: self._fn[f"fmi2Get{b.type}"] for b in self._get}
        self._set_fn = {b.type: self._fn[f"fmi2Set{b.type}"] for b in self._set}
        whole = len(self._get) == 1 and self._get[0].type == "Real" and self._get[0].contiguous
        self._get_whole = self._get[0] if whole else None  # reals only, in order: read into out itself
        self._out: np.ndarray | None = None  # the last out array read straight into, and its address
        self._out_address = 0
        whole = len(self._set) == 1 and self._set[0].type == "Real" and self._set[0].contiguous
        self._set_whole = self._set[0] if whole else None  # reals only, in order: set from values itself
        self._in: np.ndarray | None = None  # the values array set straight from, and its address
        self._in_address = 0

    def get_values(self, out: np.ndarray) -> None:
        b = self._get_whole
        if b is not None and not self._mode:
            if (
                out is not self._out
                and out.shape == (b.n,)
                and out.flags.c_contiguous
                and out.dtype == np.float64
            ):
                self._out, self._out_address = out, out.ctypes.data  # the master passes the same view
            if out is self._out:
                status = self._get_fn["Real"](self._c, b.refs_p, b.n, self._out_address)
                if status:
                    self._check(status, "fmi2GetReal")
                return
        for b in self._get:
            if self._mode:  # Initialization Mode: this get would initialize the model
                self._initialize_in_slices(f"fmi2Get{b.type}{self._mode}")
            status = self._get_fn[b.type](self._c, b.refs_p, b.n, b.buffer_p)
            if status:
                self._check(status, f"fmi2Get{b.type}{self._mode}")
            if b.contiguous and b.n == out.shape[0]:
                out[:] = b.buffer
            else:
                out[b.positions] = b.buffer

    def set_values(self, values: np.ndarray) -> None:
        self._inputs_set = True
        b = self._set_whole
        if b is not None:
            if (
                self._in is None
                and values.shape == (b.n,)
                and values.flags.c_contiguous
                and values.dtype == np.float64
            ):  # the first array; the master passes it at every call (others are copied)
                self._in, self._in_address = values, values.ctypes.data
            if values is self._in:
                status = self._set_fn["Real"](self._c, b.refs_p, b.n, self._in_address)
                if status:
                    self._check(status, f"fmi2SetReal{self._mode}")
                return
        for b in self._set:
            if b.contiguous and b.n == values.shape[0]:
                b.buffer[:] = values
            else:
                b.buffer[:] = values[b.positions]
            status = self._set_fn[b.type](self._c, b.refs_p, b.n, b.buffer_p)
            if status:
                self._check(status, f"fmi2Set{b.type}{self._mode}")

    def native_exchange(self) -> tuple | None:
        """What the master's C step (:mod:`plumecosim.runtime.stepper`) calls: the instance, the
        addresses of ``fmi2SetReal`` and ``fmi2DoStep``, the inputs' value references (a uint32 array),
        and per batch of outputs of one type its ``fmi2Get*`` address, value references, positions
        (None: reals read in order into the block) and buffer; None unless the inputs are reals in order."""
        if self._set and self._set_whole is None:
            return None
        address = ctypes.cast  # a function's address
        gets = [
            (
                address(self._get_fn[b.type], ctypes.c_void_p).value,
                b.refs,
                None if b.type == "Real" and b.contiguous else b.positions.astype(np.int64),
                b.buffer,
            )
            for b in self._get
        ]
        return (
            self._c,
            address(self._fn["fmi2SetReal"], ctypes.c_void_p).value,
            address(self._do_step, ctypes.c_void_p).value,
            self._set_whole.refs if self._set else np.zeros(0, dtype=np.uint32),
            gets,
        )

    def native_failed(self, call: str, status: int, t: float, batch: int = 0) -> None:
        """Raise what :meth:`set_values`, :meth:`step` or :meth:`get_values` (``call``: "set",
        "step", "get", with the index of its batch of outputs) raises for the FMI ``status`` the C step
        had at time ``t``."""
        if call == "step":
            self.time = t
            if status == 2:
                self._raise_if_terminated()
        function = {"set": "fmi2SetReal", "step": "fmi2DoStep"}.get(call) or f"fmi2Get{self._get[batch].type}"
        self._check(status, function)

    def step(self, t: float, h: float) -> None:
        self.time = t
        status = self._do_step(self._c, t, h, 1)
        if status:
            if status == 2:
                self._raise_if_terminated()
            self._check(status, "fmi2DoStep")

    def terminate(self) -> None:
        if self._slave is not None:
            self._check(self._fn["fmi2Terminate"](self._c), "fmi2Terminate")

    def free(self) -> None:
        if self._slave is not None:
            try:
                self._slave.freeInstance()
            finally:
                self._slave = None
        if self._unzip_dir is not None:
            shutil.rmtree(self._unzip_dir, ignore_errors=True)
            self._unzip_dir = None
        _LOG_SINKS.pop(getattr(self, "_log_key", None), None)


class PythonComponent(Component):
    """An in-process component with the same interface as an FMU.

    Subclasses declare their variables in the class attribute ``declared_variables`` (a list of
    :class:`VariableInfo`; value references are assigned in order) and implement
    :meth:`do_step`, reading and writing ``self.values[name]``; outputs that depend on the state
    only are set in :meth:`initialize` and :meth:`do_step`. Raise an exception to fail the run; it
    is turned into an :class:`FMIError`.

    Examples
    --------
    >>> src = StepSource("src")
    >>> src.setup(0.0, 1.0, {"step_time": 0.5, "final": 2.0})
    >>> src.enter_initialization(); src.exit_initialization()
    >>> src.configure_exchange(["y"], [])
    >>> y = np.zeros(1); src.step(0.0, 0.5); src.get_values(y); float(y[0])
    2.0
    """

    declared_variables: list[VariableInfo] = []

    def __init__(self, name: str):
        super().__init__(name)
        self._variables = self.declarations()
        self.values: dict[str, Any] = {n: v.start for n, v in self._variables.items()}
        self.time = 0.0
        self._get_names: list[str] = []
        self._set_names: list[str] = []

    @classmethod
    def declarations(cls) -> dict[str, VariableInfo]:
        """The declared variables by name, value references assigned in order (no instance needed)."""
        return {
            v.name: dataclasses.replace(v, value_reference=i) for i, v in enumerate(cls.declared_variables)
        }

    @property
    def variables(self) -> dict[str, VariableInfo]:
        return self._variables

    def initialize(self) -> None:
        """Validate parameters and set the initial outputs (called at :meth:`enter_initialization`)."""

    @abstractmethod
    def do_step(self, t: float, h: float) -> None:
        """Advance from ``t`` by ``h``, updating ``self.values``."""

    def _guard(self, function: str, call, *args) -> None:
        try:
            call(*args)
        except (FMIError, Terminated):  # Terminated: the component ends the run legally
            raise
        except Exception as error:
            raise FMIError(self.name, function, self.time, f"{type(error).__name__}: {error}") from error
        except SystemExit as error:  # a component must not end the process (and its records)
            raise FMIError(self.name, function, self.time, f"called sys.exit({error.code!r})") from None

    def setup(self, start_time: float, stop_time: float, start_values: dict[str, Any]) -> None:
        self.time = start_time
        self.values.update(start_values)

    def enter_initialization(self) -> None:
        self._guard("initialize", self.initialize)

    def exit_initialization(self) -> None:
        """Nothing to do for a Python component: :meth:`initialize` ran on entering."""

    def configure_exchange(self, get_names: list[str], set_names: list[str]) -> None:
        self._get_names = list(get_names)
        self._set_names = list(set_names)

    def get_values(self, out: np.ndarray) -> None:
        values = self.values
        for i, name in enumerate(self._get_names):
            try:
                out[i] = values[name]
            except (TypeError, ValueError):
                raise FMIError(
                    self.name, "get", self.time, f"output {name} = {values[name]!r}; expected a number"
                ) from None

    def set_values(self, values: np.ndarray) -> None:
        for name, value in zip(self._set_names, values.tolist(), strict=True):
            self.values[name] = value

    def step(self, t: float, h: float) -> None:
        self.time = t
        self._guard("do_step", self.do_step, t, h)

    def terminate(self) -> None:
        """Nothing to do for a Python component."""

    def free(self) -> None:
        """Nothing to release for a Python component."""


class StepSource(PythonComponent):
    """A scenario signal: ``y = initial`` before ``step_time``, ``final`` from then on (ZOH output).

    The output after the step from ``t`` to ``t + h`` is the value at ``t + h``.
    """

    declared_variables = [
        VariableInfo("initial", "Real", "parameter", "fixed", "1", 0.0, description="value before step_time"),
        VariableInfo("final", "Real", "parameter", "fixed", "1", 1.0, description="value from step_time on"),
        VariableInfo("step_time", "Real", "parameter", "fixed", "s", 0.0, description="time of the step"),
        VariableInfo("y", "Real", "output", "discrete", "1", 0.0, description="the signal"),
    ]

    def _value(self, t: float) -> float:
        return self.values["final"] if t >= self.values["step_time"] - 1e-12 else self.values["initial"]

    def initialize(self) -> None:
        if not math.isfinite(self.values["step_time"]):
            raise ValueError(f"parameter step_time = {self.values['step_time']} must be finite")
        self.values["y"] = self._value(self.time)

    def do_step(self, t: float, h: float) -> None:
        self.values["y"] = self._value(t + h)


def load_python_class(spec: str, search_dir: Path | None = None) -> type[PythonComponent]:
    """Import ``"module:Class"`` (``search_dir`` is tried first for the module) and check its type."""
    import sys

    module_name, _, class_name = spec.partition(":")
    if not module_name or not class_name:
        raise ValueError(f"python = '{spec}' must be 'module:Class'")
    added = search_dir is not None and str(search_dir) not in sys.path
    if added:
        sys.path.insert(0, str(search_dir))
    try:
        module = importlib.import_module(module_name)
    except (Exception, SystemExit) as error:  # ImportError, and whatever the module raises as it runs
        raise ValueError(
            f"python = '{spec}': cannot import module '{module_name}': {type(error).__name__}: {error}"
        ) from None
    finally:
        if added:
            sys.path.remove(str(search_dir))
    cls = getattr(module, class_name, None)
    if not (isinstance(cls, type) and issubclass(cls, PythonComponent)):
        raise ValueError(
            f"python = '{spec}': '{class_name}' is not a PythonComponent subclass in '{module_name}'"
        )
    return cls
