"""The cost of the plume's turbulence (``turbulence``, models/plume/readme.md, "Turbulent patchiness").

Run as ``python bench/bench_turbulence.py [repeats]`` (default 3). The Plume FMU alone through fmpy, at
the scenarios' 0.05 s base step and 0.2 s transport period with the adi scheme and the vessel's
prop-wash (a vessel circling at 1 m/s, 100 N): its initialization (the 120 s spin-up) and its step,
with turbulence off and on (the patchy cases' modes: 64, rms 0.05 m/s, 30 m to 2 m, slices every 1 s),
the two alternating, in the same run,

- at paper scale: Case 1's plume (80 m x 80 m at dx 0.25 m, 320 x 320 cells, k = 1.2 m2/s), 20 s;
- at 2.56 M cells: 400 m x 400 m at dx 0.25 m (1600 x 1600), two threads, no spin-up, 4 s;

then Case 1's whole stepping loop (``scenarios/paper_case1.toml``) against the patchy Case 1's
(``scenarios/patchy_case1.toml``: also its sub-grid k = 0.15 m2/s). Prints each variant's fastest time
and its ratio to the smooth plume measured alongside, never a stored figure. The target (issue 28):
the patchy plume's step at paper scale at most 1.5 times today's.
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from plumecosim.mission.scenario import run_scenario
from plumecosim.paths import FMUS_DIR
from plumecosim.toolchain.build import build_all

REPO = Path(__file__).resolve().parent.parent
SCENARIOS = REPO / "scenarios"
CASE1 = {
    "source_x": 0.0, "source_y": 0.0, "release_rate": 400.0, "spinup_time": 120.0, "k": 1.2,
    "current_u0": -0.06, "current_v0": 0.08, "vessel_mixing": True, "vessel_mixing_thrust": 200.0,
    "scheme": 1, "transport_period": 0.2,
}  # fmt: skip
EDDIES = {
    "turbulence": True, "turbulence_rms": 0.05, "turbulence_outer_scale": 30.0, "turbulence_inner_scale": 2.0,
    "turbulence_modes": 64, "turbulence_drift_u": -0.06, "turbulence_drift_v": 0.08,
}  # fmt: skip
LARGE = {"x_min": -200.0, "x_max": 200.0, "y_min": -200.0, "y_max": 200.0, "spinup_time": 0.0, "threads": 2}


def plume_times(parameters: dict, stop: float, step: float = 0.05) -> tuple[float, float]:
    """(initialization, mean step) wall times (s) of the Plume FMU with ``parameters``."""
    fmu = FMUS_DIR / "Plume.fmu"
    description = read_model_description(fmu)
    variables = {v.name: v for v in description.modelVariables}
    slave = FMU2Slave(
        guid=description.guid,
        unzipDirectory=extract(fmu),
        modelIdentifier=description.coSimulation.modelIdentifier,
        instanceName="plume",
    )
    slave.instantiate()
    setters = {"Real": slave.setReal, "Integer": slave.setInteger, "Boolean": slave.setBoolean}
    start = time.perf_counter()
    slave.setupExperiment(startTime=0.0, stopTime=stop)
    slave.enterInitializationMode()
    for name, value in parameters.items():
        v = variables[name]
        setters[v.type]([v.valueReference], [value])
    slave.exitInitializationMode()
    initialization = time.perf_counter() - start
    inputs = [variables[n].valueReference for n in ("usv_x", "usv_y", "usv_thrust")]
    steps = round(stop / step)
    start = time.perf_counter()
    for k in range(steps):
        angle = 0.1 * k * step  # a 10 m circle at 1 m/s
        slave.setReal(inputs, [10 * math.cos(angle), 10 * math.sin(angle), 100.0])
        slave.doStep(k * step, step)
    stepping = (time.perf_counter() - start) / steps
    slave.terminate()
    slave.freeInstance()
    return initialization, stepping


def loop_time(scenario: Path, folder: Path) -> float:
    """The stepping loop's wall time (s) per base step of one run (the spin-up excluded)."""
    metrics = run_scenario(scenario, folder, [], keep=())
    assert metrics["status"] == "ok", metrics
    return float(metrics["loop_wall_time_s"]) / round(metrics["simulated_time_s"] / 0.05)


def report(title: str, times: dict[str, list[tuple[float, float]]]) -> None:
    base_init = min(t[0] for t in times["smooth"])
    base_step = min(t[1] for t in times["smooth"])
    print(f"{title}:")
    for name, values in times.items():
        init, step = min(v[0] for v in values), min(v[1] for v in values)
        print(
            f"  {name:9s} initialization {init:8.3f} s ({init / base_init:.2f} of the smooth), "
            f"step {1e3 * step:8.3f} ms ({step / base_step:.2f} of the smooth)"
        )


def main() -> None:
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    build_all()
    for title, parameters, stop, rounds in (
        ("Plume FMU at paper scale, 320 x 320 cells, 20 s", CASE1, 20.0, repeats),
        ("Plume FMU at 2.56 M cells, 1600 x 1600, two threads, 4 s", {**CASE1, **LARGE}, 4.0, 1),
    ):
        times: dict[str, list[tuple[float, float]]] = {"smooth": [], "patchy": []}
        for _ in range(rounds):
            times["smooth"].append(plume_times(parameters, stop))
            times["patchy"].append(plume_times({**parameters, **EDDIES}, stop))
        report(title, times)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        loops: dict[str, list[float]] = {"paper_case1": [], "patchy_case1": []}
        loop_time(SCENARIOS / "paper_case1.toml", folder / "warm")
        for k in range(repeats):
            for name in loops:
                loops[name].append(loop_time(SCENARIOS / f"{name}.toml", folder / f"{name}{k}"))
        base = min(loops["paper_case1"])
        print(f"Case 1's stepping loop, paper law (best of {repeats}, per base step):")
        for name, values in loops.items():
            print(f"  {name:13s} {1e6 * min(values):8.1f} us  ({min(values) / base:.2f} of Case 1)")


if __name__ == "__main__":
    main()
