"""Master overhead per component step, against the bare FMU calls and against libcosim, in one run.

Run as ``python bench/bench_master.py [N_STEPS]``. The system is a ring of four Lag FMUs
(``l0.y -> l1.u -> ... -> l3.y -> l0.u``). Measured, each on one pinned core:

- bare: the same ``fmi2SetReal``/``fmi2DoStep``/``fmi2GetReal`` calls per component and step,
  straight through ctypes with preallocated arrays, values passed by hand (the floor of any
  master making its FMI calls from Python);
- plumecosim ``FixedStepMaster`` (Jacobi and Gauss-Seidel), recording one signal and all signals,
  with its C step (``plumecosim.runtime.stepper``, the FMI calls made from C) and with its Python
  loop (``master.native = False``);
- libcosim from the exported OSP structure, in a subprocess pinned to one core.

Prints microseconds per component step and the ratios to the bare calls and to libcosim.
"""

from __future__ import annotations

import ctypes
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from plumecosim.runtime.master import FixedStepMaster  # noqa: E402
from plumecosim.runtime.ssp import write_osp  # noqa: E402
from plumecosim.runtime.system import apply_overrides, load_system  # noqa: E402
from plumecosim.toolchain.build import FMUS_DIR, MODELS_DIR, build_model  # noqa: E402

N_COMPONENTS = 4
STEP = 0.001
REPEATS = 5


def ring_system(folder: Path, n_steps: int, scheme: str, record: str) -> Path:
    names = [f"l{i}" for i in range(N_COMPONENTS)]
    connections = [f'"{a}.y -> {b}.u"' for a, b in zip(names, names[1:] + names[:1], strict=True)]
    lines = [
        f"connections = [{', '.join(connections)}]",
        "[experiment]",
        f"stop = {n_steps * STEP!r}",
        f"step = {STEP}",
        f'scheme = "{scheme}"',
    ]
    for i, name in enumerate(names):
        lines += [
            f"[components.{name}]",
            f'fmu = "{FMUS_DIR / "Lag.fmu"}"',
            f"parameters = {{ T = {0.5 + 0.1 * i}, gain = {-1.0 if i == 0 else 1.0}, x0 = {float(i == 0)} }}",
        ]
    lines += ["[record]", f"signals = [{record}]", "flush_every = 100000"]
    path = folder / f"ring_{scheme}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def bare_loop(n_steps: int) -> float:
    """Seconds for the same FMU calls with no master around them."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    fmu = FMUS_DIR / "Lag.fmu"
    description = read_model_description(str(fmu))
    refs = {v.name: v.valueReference for v in description.modelVariables}
    unzip = extract(str(fmu))
    slaves = []
    for i in range(N_COMPONENTS):
        slave = FMU2Slave(
            guid=description.guid, unzipDirectory=unzip, modelIdentifier="Lag", instanceName=f"l{i}"
        )
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.setReal([refs["T"], refs["x0"]], [0.5 + 0.1 * i, float(i == 0)])
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        slaves.append(slave)
    dll = slaves[0].dll
    do_step, set_real, get_real = dll.fmi2DoStep, dll.fmi2SetReal, dll.fmi2GetReal
    do_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
    u_ref, y_ref = (ctypes.c_uint * 1)(refs["u"]), (ctypes.c_uint * 1)(refs["y"])
    u = [(ctypes.c_double * 1)() for _ in slaves]
    y = [(ctypes.c_double * 1)() for _ in slaves]
    handles = [s.component for s in slaves]
    ring = list(zip(handles, u, y, [y[-1], *y[:-1]], strict=True))
    started = time.perf_counter()
    for k in range(n_steps):
        t = k * STEP
        for c, ui, yi, source in ring:
            ui[0] = source[0]
            set_real(c, u_ref, 1, ui)
            do_step(c, t, STEP, 1)
            get_real(c, y_ref, 1, yi)
    elapsed = time.perf_counter() - started
    for slave in slaves:
        slave.terminate()
        slave.freeInstance()
    return elapsed


class LoopClock:
    """Observer timing the stepping loop only (from the recorded start to the end)."""

    def on_start(self, master) -> None:
        self.started = time.perf_counter()

    def on_step(self, t, k, master) -> None:
        """Nothing per step: only the loop's ends are timed."""

    def on_end(self, master) -> None:
        self.seconds = time.perf_counter() - self.started


def master_run(folder: Path, n_steps: int, scheme: str, record: str, native: bool) -> float:
    clock = LoopClock()
    master = FixedStepMaster(load_system(ring_system(folder, n_steps, scheme, record)), observers=[clock])
    master.native = native
    result = master.run()
    assert result.ok, result.error
    assert master.stepped_natively == native
    return clock.seconds


def libcosim_run(folder: Path, n_steps: int) -> float:
    system = load_system(ring_system(folder, n_steps, "jacobi", '"l0.y"'))
    osp = write_osp(apply_overrides(system, []), folder / "osp")
    runner = REPO / "tests" / "systems" / "run_libcosim.py"
    done = subprocess.run(
        [sys.executable, str(runner), "osp", str(osp), str(n_steps), repr(STEP), "--pin"],
        capture_output=True,
        text=True,
        cwd=folder,
        check=True,
    )
    return json.loads(done.stdout)["wall_time"]


def main() -> None:
    n_steps = int(sys.argv[1]) if len(sys.argv) > 1 else 20000
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    build_model(MODELS_DIR / "lag")
    per = n_steps * N_COMPONENTS
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        bare_loop(1000)  # warm-up
        bare = min(bare_loop(n_steps) for _ in range(3)) / per * 1e6
        all_signals = ", ".join(f'"l{i}.*"' for i in range(N_COMPONENTS))
        cases = {
            "jacobi, 1 signal": ("jacobi", '"l0.y"'),
            "gauss-seidel, 1 signal": ("gauss-seidel", '"l0.y"'),
            "jacobi, all 24 signals": ("jacobi", all_signals),
        }
        rows = {
            f"master {loop}, {case}": min(master_run(folder, n_steps, *args, native) for _ in range(3))
            for loop, native in (("C step", True), ("Python loop", False))
            for case, args in cases.items()
        }
        libcosim = min(libcosim_run(folder, n_steps) for _ in range(3)) / per * 1e6
    print(f"{N_COMPONENTS} Lag FMUs in a ring, {n_steps} steps, one core; us per component step")
    print(f"  {'bare FMU calls from Python (baseline)':44s} {bare:7.2f} us   1.00x")
    for name, seconds in rows.items():
        us = seconds / per * 1e6
        print(f"  {name:44s} {us:7.2f} us  {us / bare:5.2f}x   {us / libcosim:5.2f}x libcosim")
    print(f"  {'libcosim (OSP, pinned)':44s} {libcosim:7.2f} us  {libcosim / bare:5.2f}x")


if __name__ == "__main__":
    main()
