"""Run an OSP or SSP system structure in libcosim and print the recorded signals as JSON.

Run in a subprocess (libcosim segfaults on bad FMUs)::

    python run_libcosim.py osp|ssp PATH N_STEPS STEP_SECONDS [--pin] [--scenario FILE.json] comp.var ...

prints ``{"time": {"comp.var": [...]}, "signals": {"comp.var": [...]}, "wall_time": s}`` (a
decimated simulator is sampled at its own steps only); ``--pin`` pins the
process to one core first (libcosim's thread hand-off is slow otherwise) and records nothing;
``--scenario`` loads a libcosim scenario file (its scenario manager) before the run.
"""

import json
import os
import sys
import time


def main(argv: list[str]) -> None:
    kind, path, n_steps, step = argv[0], argv[1], int(argv[2]), float(argv[3])
    pin = "--pin" in argv
    rest = [a for a in argv[4:] if a != "--pin"]
    scenario = None
    if "--scenario" in rest:
        at = rest.index("--scenario")
        scenario = rest[at + 1]
        del rest[at : at + 2]
    signals = rest
    if pin:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    step_ns = round(step * 1e9)
    if kind == "osp":
        execution = CosimExecution.from_osp_config_file(path)
    else:
        execution = CosimExecution.from_ssp_file(path, step_ns)
    if scenario is not None:
        from libcosimpy.CosimManipulator import CosimManipulator

        manager = CosimManipulator.create_scenario_manager()
        execution.add_manipulator(manager)
        if not execution.load_scenario(manager, scenario):
            sys.exit(f"libcosim could not load the scenario {scenario}")
    observer = CosimObserver.create_time_series(buffer_size=n_steps + 10)
    execution.add_observer(observer)
    refs = {}
    for signal in signals:
        comp, var = signal.split(".", 1)
        index = execution.slave_index_from_instance_name(comp)
        ref = {v.name.decode(): v.reference for v in execution.slave_variables(index)}[var]
        refs[signal] = (index, ref)
        observer.start_time_series(index, ref, CosimVariableType.REAL)
    started = time.perf_counter()
    execution.step(n_steps)
    wall = time.perf_counter() - started
    out = {"time": {}, "signals": {}, "wall_time": wall}
    for signal, (index, ref) in refs.items():
        # libcosimpy trims its sample lists by counting zero step numbers, which drops a sample when
        # step 0 is included: read step 0 and steps 1..N separately.
        t0, _, v0 = observer.time_series_real_samples(index, ref, 0, 2)
        times, _, values = observer.time_series_real_samples(index, ref, 1, n_steps)
        out["time"][signal] = [t * 1e-9 for t in [*t0[:1], *times]]
        out["signals"][signal] = [*v0[:1], *values]
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1:])
