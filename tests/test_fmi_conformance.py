"""FMI 2.0 conformance of our FMUs, checked from outside through fmpy's FMU2Slave."""

from __future__ import annotations

import shutil
from pathlib import Path

import fmpy
import pytest
from fmpy.fmi2 import FMU2Slave

from plumecosim.paths import SCENARIOS_DIR
from plumecosim.runtime.system import load_system

FMUS = {
    "usv": "USV",
    "plume": "Plume",
    "sensor": "Sensor",
    "controller": "Controller",
    "lag": "Lag",
    "counter": "Counter",
}


def _instance(fmu: Path, name: str, parameters: dict) -> tuple[FMU2Slave, list, str]:
    """An instance in Initialization Mode with ``parameters`` and every Real input set."""
    description = fmpy.read_model_description(str(fmu))
    unzipped = fmpy.extract(str(fmu))
    slave = FMU2Slave(
        guid=description.guid,
        unzipDirectory=unzipped,
        modelIdentifier=description.coSimulation.modelIdentifier,
        instanceName=name,
    )
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    by_name = {v.name: v for v in description.modelVariables}
    for key, value in parameters.items():
        v = by_name[key]
        if v.type == "Real":
            slave.setReal([v.valueReference], [float(value)])
        elif v.type in ("Integer", "Enumeration"):
            slave.setInteger([v.valueReference], [int(value)])
        elif v.type == "Boolean":
            slave.setBoolean([v.valueReference], [bool(value)])
    slave.enterInitializationMode()
    # Inputs away from their start values (a vessel pose near the plume's source, concentrations
    # of a few ppb, a small current), so that direct feedthrough is exercised in every model.
    inputs = [v for v in description.modelVariables if v.causality == "input" and v.type == "Real"]
    slave.setReal([v.valueReference for v in inputs], [0.3 + 0.7 * k for k in range(len(inputs))])
    return slave, description.modelVariables, unzipped


def _all_values(slave: FMU2Slave, variables: list) -> dict:
    values = {}
    for v in variables:
        vr = [v.valueReference]
        if v.type == "Real":
            values[v.name] = slave.getReal(vr)[0]
        elif v.type in ("Integer", "Enumeration"):
            values[v.name] = slave.getInteger(vr)[0]
        elif v.type == "Boolean":
            values[v.name] = slave.getBoolean(vr)[0]
        else:
            values[v.name] = slave.getString(vr)[0]
    return values


@pytest.mark.parametrize("component", list(FMUS))
def test_initialization_mode_values_equal_those_after_exit(fmus, component):
    """Every variable read in Initialization Mode equals its value right after ExitInitializationMode.

    Two instances get the same parameters and inputs: one is read in Initialization Mode, the other
    only after ``fmi2ExitInitializationMode``. Same C code and inputs, so they must be equal exactly.
    """
    fmu = fmus / f"{FMUS[component]}.fmu"
    case1 = load_system(SCENARIOS_DIR / "paper_case1.toml")
    parameters = case1.components[component].parameters if component in case1.components else {}
    parameters = {"lag": {"x0": 0.5}, "counter": {"level": 2}}.get(component, parameters)
    early, variables, dir_early = _instance(fmu, "early", parameters)
    late, _, dir_late = _instance(fmu, "late", parameters)
    try:
        in_init = _all_values(early, variables)
        late.exitInitializationMode()
        after_exit = _all_values(late, variables)
        early.exitInitializationMode()
        assert _all_values(early, variables) == after_exit
    finally:
        for slave, unzipped in ((early, dir_early), (late, dir_late)):
            slave.terminate()
            slave.freeInstance()
            shutil.rmtree(unzipped, ignore_errors=True)
    differ = {k: (in_init[k], after_exit[k]) for k in in_init if in_init[k] != after_exit[k]}
    assert not differ, f"{component}: Initialization-Mode values differ from those after exit: {differ}"
    outputs = [v.name for v in variables if v.causality == "output"]
    assert any(after_exit[name] != 0 for name in outputs), "every output is 0: nothing was computed"
