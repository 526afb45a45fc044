"""Cost of the USV FMU's RK4 sub-step, against the same casadi step called from Python.

Run as ``python bench/bench_usv.py``. Prints times and ratios against the baseline (the casadi
``usv_step`` Function evaluated from Python, one call per sub-step), measured in the same run.
"""

from __future__ import annotations

import time

import fmpy
import numpy as np
from fmpy.fmi2 import FMU2Slave

from plumecosim.physics import usv
from plumecosim.toolchain.build import FMUS_DIR, MODELS_DIR, build_model


def casadi_substep_seconds(calls: int) -> float:
    step = usv.usv_step()
    p = usv.parameter_vector(usv.default_parameters())
    state = np.array([0, 0, 0, 1.0, 0, 0, 5.0, 8.0])
    inputs = np.array([6.0, 9.0, 0.1, 0.0])
    start = time.perf_counter()
    for _ in range(calls):
        state = np.asarray(step(state, inputs, p, 0.01)).ravel()
    return (time.perf_counter() - start) / calls


def fmu_seconds(path, h: float, steps: int) -> float:
    """Seconds per doStep of ``h`` (with one set of the two commands and one get of 8 outputs)."""
    description = fmpy.read_model_description(path)
    vr = {v.name: v.valueReference for v in description.modelVariables}
    fmu = FMU2Slave(
        guid=description.guid,
        unzipDirectory=fmpy.extract(path),
        modelIdentifier=description.coSimulation.modelIdentifier,
        instanceName="bench",
    )
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    inputs = [vr["n_port_cmd"], vr["n_stbd_cmd"]]
    outputs = [vr[name] for name in usv.STATE_NAMES]
    start = time.perf_counter()
    for k in range(steps):
        fmu.setReal(inputs, [6.0, 9.0])
        fmu.doStep(k * h, h)
        fmu.getReal(outputs)
    elapsed = (time.perf_counter() - start) / steps
    fmu.terminate()
    fmu.freeInstance()
    return elapsed


def main() -> None:
    path, _ = build_model(MODELS_DIR / "usv", FMUS_DIR)
    baseline = casadi_substep_seconds(20000)
    per_step = fmu_seconds(path, 0.1, 20000)  # 10 sub-steps of 0.01 s
    long_step = fmu_seconds(path, 100.0, 20)  # 10000 sub-steps: the C sub-step alone
    substep_c = long_step / 10000
    print(f"baseline: casadi usv_step from Python      {baseline * 1e6:9.2f} us per sub-step")
    print(f"FMU doStep h=0.1 s (10 sub-steps) + set/get {per_step * 1e6:9.2f} us per step")
    print(f"FMU C sub-step (h=100 s, 10000 sub-steps)   {substep_c * 1e9:9.1f} ns per sub-step")
    print(f"ratio casadi-Python / C sub-step: {baseline / substep_c:8.0f}")
    print(f"ratio FMU step (10 sub-steps) / one casadi-Python sub-step: {per_step / baseline:6.3f}")
    print(f"real-time factor at h=0.1 s: {0.1 / per_step:10.0f}")


if __name__ == "__main__":
    main()
