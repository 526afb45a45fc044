"""The Plume FMU driven directly through fmpy for the plume's tests (``test_plume``,
``test_current_file``, ``test_shoreline``, ``test_turbulence``, ``test_wash``,
``test_turbulence_fluctuations``): one run on a fixed step, its outputs over time and its log; an
instance left open for tests that drive it step by step; the logging callbacks and the value setter
they share."""

from __future__ import annotations

import ctypes
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    printLogMessage,
)
from fmpy.logging import addLoggerProxy

LIBC = ctypes.CDLL(None)
LIBC.calloc.restype = ctypes.c_void_p
LIBC.calloc.argtypes = [ctypes.c_size_t, ctypes.c_size_t]
LIBC.free.argtypes = [ctypes.c_void_p]
_FMPY_PRINT = fmi2CallbackLoggerTYPE(printLogMessage)  # alive as long as the module

#: the Real outputs a run records unless told others
OUTPUTS = (
    "c[1]",
    "c[2]",
    "c[3]",
    "c[4]",
    "current_u",
    "current_v",
    "total_mass",
    "mass_out",
    "mass_released",
)


@dataclass
class PlumeRun:
    """What one run of the Plume FMU gave: outputs over time and the log; ``run[name]`` is an
    output as an array, ``run["error"]`` and ``run["messages"]`` the error and the log."""

    time: list[float] = field(default_factory=list)
    outputs: dict[str, list[float]] = field(default_factory=dict)
    messages: list[str] = field(default_factory=list)
    error: str | None = None

    def last(self, name: str) -> float:
        return self.outputs[name][-1]

    def __getitem__(self, name: str):
        if name in ("error", "messages"):
            return getattr(self, name)
        return np.asarray(self.outputs[name])


_UNZIPPED: dict[Path, str] = {}


def unzipped(fmu: Path) -> str:
    """The FMU extracted once per test process."""
    if fmu not in _UNZIPPED:
        _UNZIPPED[fmu] = extract(fmu)
    return _UNZIPPED[fmu]


def set_value(slave: FMU2Slave, variable, value) -> None:
    """Set one variable by its FMI type."""
    vr = [variable.valueReference]
    if variable.type == "Real":
        slave.setReal(vr, [float(value)])
    elif variable.type == "Integer":
        slave.setInteger(vr, [int(value)])
    elif variable.type == "Boolean":
        slave.setBoolean(vr, [bool(value)])
    else:
        slave.setString(vr, [str(value)])


def logging_callbacks(messages: list[str]) -> fmi2CallbackFunctions:
    """FMI callbacks that append the FMU's log to ``messages`` (keep them alive while the instance
    is; :func:`restore_fmpy_logger` after freeing it)."""
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(
        lambda env, name, status, category, text: messages.append(text.decode())
    )
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(LIBC.calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(LIBC.free)
    addLoggerProxy(ctypes.byref(callbacks))
    return callbacks


def restore_fmpy_logger() -> None:
    """fmpy's proxy calls the last logger handed to it, from any FMU: give it back fmpy's own printer,
    which outlives a run (the logger of :func:`logging_callbacks` does not)."""
    restore = fmi2CallbackFunctions()  # a fresh one: the proxy rewrites the one it is given
    restore.logger = _FMPY_PRINT
    addLoggerProxy(ctypes.byref(restore))


def run_plume(
    fmu: Path,
    parameters: dict[str, float | int | bool | str],
    stop_time: float,
    step: float,
    inputs: dict[str, float] | None = None,
    start_time: float = 0.0,
    reals: tuple[str, ...] = OUTPUTS,
    integers: tuple[str, ...] = (),
    final_integers: tuple[str, ...] = (),
) -> PlumeRun:
    """Run the Plume FMU from ``start_time`` to ``stop_time`` on a fixed step: ``reals`` and
    ``integers`` recorded at every communication point, ``final_integers`` once after the last
    step; an FMI error ends the run and is kept in ``error``, the log in ``messages``."""
    description = read_model_description(fmu)
    variables = {v.name: v for v in description.modelVariables}
    run = PlumeRun(outputs={name: [] for name in (*reals, *integers, *final_integers)})
    callbacks = logging_callbacks(run.messages)
    slave = FMU2Slave(
        guid=description.guid,
        unzipDirectory=unzipped(fmu),
        modelIdentifier=description.coSimulation.modelIdentifier,
        instanceName="plume",
    )
    slave.instantiate(callbacks=callbacks)
    try:
        slave.setupExperiment(startTime=start_time, stopTime=stop_time)
        slave.enterInitializationMode()
        for name, value in {**parameters, **(inputs or {})}.items():
            set_value(slave, variables[name], value)
        slave.exitInitializationMode()
        real_refs = [variables[name].valueReference for name in reals]
        integer_refs = [variables[name].valueReference for name in integers]
        n_steps = round((stop_time - start_time) / step)
        for n in range(n_steps + 1):
            t = start_time + n * step
            for name, value in zip(reals, slave.getReal(real_refs), strict=True):
                run.outputs[name].append(value)
            if integers:
                for name, value in zip(integers, slave.getInteger(integer_refs), strict=True):
                    run.outputs[name].append(value)
            run.time.append(t)
            if n < n_steps:
                slave.doStep(t, step)
        for name in final_integers:
            run.outputs[name] = slave.getInteger([variables[name].valueReference])
        slave.terminate()
    except Exception as error:  # fmpy raises a bare Exception carrying the FMI status
        run.error = str(error)
    finally:
        slave.freeInstance()
        restore_fmpy_logger()
    return run


def instantiate(fmu: Path, parameters: dict, stop_time: float) -> tuple[FMU2Slave, dict]:
    """An instance initialized with ``parameters`` and the value references by name."""
    description = read_model_description(fmu)
    variables = {v.name: v for v in description.modelVariables}
    slave = FMU2Slave(
        guid=description.guid,
        unzipDirectory=unzipped(fmu),
        modelIdentifier=description.coSimulation.modelIdentifier,
        instanceName="plume",
    )
    slave.instantiate()
    slave.setupExperiment(startTime=0.0, stopTime=stop_time)
    slave.enterInitializationMode()
    for name, value in parameters.items():
        set_value(slave, variables[name], value)
    slave.exitInitializationMode()
    return slave, {name: v.valueReference for name, v in variables.items()}
