"""Cost of the Plume FMU on a paper-scale run, against two baselines measured in the same run.

Problem: an 80 m x 80 m box at dx = 0.25 m (320 x 320 cells), k = 1.2 m^2/s, current (0.1, 0.05)
m/s, an exact Gaussian puff (width 2 m) advected and diffused for 60 s; open boundaries.

* Plume FMU through fmpy, ``scheme = explicit`` at macro steps of 0.1 s and 1 s: wall time, ns per
  cell update (wall / (cells * diffusion sub-steps)), error against the exact puff; ``scheme = adi``
  at 1 s (one Peaceman-Rachford step a second) on one and two threads, as a ratio of the explicit
  scheme's and of the bare stencil's wall time.
* The adi scheme on a 400 m x 400 m domain at dx = 0.25 m (1600 x 1600 = 2.56 M cells), the same
  puff, 60 s at 1 s steps, on one and on two threads, in LARGE_ROUNDS alternating pairs (the second
  core is shared with the host's other load): the fastest run of each thread count, their ratio (the
  2-thread speed-up) and the range of the pairs' ratios.
* Bare C: an explicit 5-point diffusion stencil loop (no advection, no limiter, no bookkeeping)
  compiled here with the same gcc and flags as the FMU, on the same grid with the same diffusion
  number: the practical floor per cell update.
* py-pde (optional, ``pip install py-pde``): the same advection-diffusion problem with its explicit
  Euler solver at a step giving the same accuracy (the stable step dx^2/(4k) scaled by 0.98).
* Paper Case 1's plume (``scenarios/paper_case1.toml``: source 400 ppb m^2/s, 120 s spin-up, current
  (-0.06, 0.08) m/s, prop-wash mixing at 2 m^2/s per 200 N) for 60 s at the 0.05 s macro step, the
  vessel driven on a 7 m circle at 1.5 m/s pushing 150-200 N: the spin-up (initialization) and the
  stepping loop, against the bare stencil for the same number of sub-steps, and the sub-steps a
  global treatment of the prop-wash (the whole grid's step set by k + k_e) would have needed; the
  same with ``scheme = adi``, and the largest difference at the four sensors between the two.

Run ``python bench/bench_plume.py``; it prints the figures and the ratios.
"""

from __future__ import annotations

import math
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from plumecosim.mission.plume_field import read_snapshots
from plumecosim.physics.plume_exact import GaussianPuff
from plumecosim.toolchain.build import CFLAGS, build_model

REPO = Path(__file__).resolve().parent.parent
SIDE, DX, K, U, V, WIDTH, MASS, DURATION = 80.0, 0.25, 1.2, 0.1, 0.05, 2.0, 1.0e4, 60.0
LARGE_SIDE = 400.0
LARGE_ROUNDS = 3
SCHEMES = {"explicit": 0, "adi": 1}  # the values of the Plume's parameter `scheme`
N = round(SIDE / DX)
AGE0 = WIDTH**2 / (2 * K)

BARE_STENCIL = r"""
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
int main(int argc, char **argv) {
    int n = atoi(argv[1]), steps = atoi(argv[2]);
    double r = atof(argv[3]);
    int s = n + 2;
    double *c = calloc((size_t)s * s, sizeof(double)), *w = calloc((size_t)s * s, sizeof(double));
    for (int j = 1; j <= n; j++)
        for (int i = 1; i <= n; i++) c[j * s + i] = abs(i - n / 2) + abs(j - n / 2) < 8;
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (int k = 0; k < steps; k++) {
        for (int j = 1; j <= n; j++)
            for (int i = 1; i <= n; i++) {
                int q = j * s + i;
                w[q] = c[q] + r * (c[q - 1] + c[q + 1] + c[q - s] + c[q + s] - 4 * c[q]);
            }
        double *t = c; c = w; w = t;
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    double sum = 0;
    for (int q = 0; q < s * s; q++) sum += c[q];
    printf("%.9f %.6g\n", (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec), sum);
    return 0;
}
"""


def exact_field(x: np.ndarray, y: np.ndarray, t: float = DURATION) -> np.ndarray:
    """The exact puff, centred on the origin at t0 = 0, at time ``t``."""
    return GaussianPuff(MASS, K, (U, V), -U * AGE0, -V * AGE0, t_release=-AGE0).concentration(x, y, t)


def errors(c: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Relative L2 error against the exact puff over the box and within 20 m of the puff centre.

    Over the whole 80 m box the error is dominated by the mass the edges let out (the exact puff
    is the one of an infinite domain); the inner disc measures the discretization.
    """
    exact = exact_field(x, y)
    inner = np.hypot(x - U * DURATION, y - V * DURATION) < 20.0
    return relative_l2(c - exact, exact), relative_l2((c - exact)[inner], exact[inner])


def relative_l2(error: np.ndarray, reference: np.ndarray) -> float:
    """||error|| / ||reference|| by np.sum: np.linalg.norm calls BLAS, whose threads then spin on the
    second core into the next timed run."""
    return math.sqrt(float(np.sum(error**2)) / float(np.sum(reference**2)))


def run_fmu(
    step: float, snapshot: Path, scheme: str = "explicit", threads: int = 1, side: float = SIDE
) -> tuple[float, int, tuple[float, float]]:
    """(wall s, diffusion sub-steps, errors) of one FMU run with macro step ``step`` in a box of ``side``."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    fmu, _ = build_model(REPO / "models" / "plume")
    description = read_model_description(fmu)
    vr = {v.name: v.valueReference for v in description.modelVariables}
    identifier = description.coSimulation.modelIdentifier
    slave = FMU2Slave(guid=description.guid, unzipDirectory=extract(fmu), modelIdentifier=identifier)
    slave.instantiate()
    slave.setupExperiment(startTime=0.0, stopTime=DURATION)
    slave.enterInitializationMode()
    reals = {"x_min": -side / 2, "x_max": side / 2, "y_min": -side / 2, "y_max": side / 2, "dx": DX, "k": K,
             "release_rate": 0.0, "spinup_time": 0.0, "puff_mass": MASS, "puff_width": WIDTH,
             "current_u0": U, "current_v0": V, "snapshot_interval": DURATION}  # fmt: skip
    slave.setReal([vr[n] for n in reals], list(reals.values()))
    slave.setString([vr["snapshot_file"]], [str(snapshot)])
    slave.setInteger([vr["scheme"], vr["threads"]], [SCHEMES[scheme], threads])
    slave.exitInitializationMode()
    refs = [vr["c[1]"], vr["total_mass"]]
    n_steps = round(DURATION / step)
    start = time.perf_counter()
    for n in range(n_steps):
        slave.doStep(n * step, step)
        slave.getReal(refs)
    wall = time.perf_counter() - start
    substeps = slave.getInteger([vr["substeps"]])[0]
    slave.terminate()
    slave.freeInstance()
    field = read_snapshots(snapshot)
    x, y = np.meshgrid(field.x.values, field.y.values)
    return wall, substeps, errors(field.c.values[-1], x, y)


CASE1 = {"source_x": 0.0, "source_y": 0.0, "release_rate": 400.0, "spinup_time": 120.0, "k": K,
         "current_u0": -0.06, "current_v0": 0.08, "vessel_mixing_thrust": 200.0,
         "vessel_mixing_k": 2.0}  # fmt: skip
CASE1_STEP, CASE1_STEPS = 0.05, 1200


def case1_vessel(t: float) -> tuple[float, float, float]:
    """Vessel position (m) and total thrust (N) at time ``t``: a 7 m circle at 1.5 m/s, 150-200 N."""
    angle = 1.5 * t / 7.0
    return 7.0 * math.cos(angle), 7.0 * math.sin(angle), 175.0 + 25.0 * math.sin(t)


def run_case1_plume(scheme: str) -> tuple[float, float, int, int, np.ndarray]:
    """(spin-up wall s, loop wall s, sub-steps, sub-steps of a global prop-wash treatment, sensor readings
    per step) of Case 1's plume with ``scheme``."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    fmu, _ = build_model(REPO / "models" / "plume")
    description = read_model_description(fmu)
    vr = {v.name: v.valueReference for v in description.modelVariables}
    identifier = description.coSimulation.modelIdentifier
    slave = FMU2Slave(guid=description.guid, unzipDirectory=extract(fmu), modelIdentifier=identifier)
    slave.instantiate()
    slave.setupExperiment(startTime=0.0, stopTime=CASE1_STEP * CASE1_STEPS)
    slave.enterInitializationMode()
    slave.setReal([vr[n] for n in CASE1], list(CASE1.values()))
    slave.setBoolean([vr["vessel_mixing"]], [True])
    slave.setInteger([vr["scheme"], vr["threads"]], [SCHEMES[scheme], 1])
    start = time.perf_counter()
    slave.exitInitializationMode()
    spinup = time.perf_counter() - start
    inputs = [vr["usv_x"], vr["usv_y"], vr["usv_thrust"]]
    outputs = [vr[f"c[{i}]"] for i in range(1, 5)] + [vr["total_mass"]]
    global_substeps, diffusion_limit, readings = 0, 0.245 * DX**2, []
    start = time.perf_counter()
    for n in range(CASE1_STEPS):
        x, y, thrust = case1_vessel(n * CASE1_STEP)
        slave.setReal(inputs, [x, y, thrust])
        slave.doStep(n * CASE1_STEP, CASE1_STEP)
        readings.append(slave.getReal(outputs)[:4])
        k_e = CASE1["vessel_mixing_k"] * thrust / CASE1["vessel_mixing_thrust"]
        global_substeps += math.ceil(CASE1_STEP * (K + k_e) / diffusion_limit)
    loop = time.perf_counter() - start
    substeps = slave.getInteger([vr["substeps"]])[0]
    slave.terminate()
    slave.freeInstance()
    return spinup, loop, substeps, global_substeps, np.array(readings)


def run_bare_stencil(work: Path, steps: int, r: float, optimization: str) -> float:
    """Wall time (s) of ``steps`` bare 5-point sweeps on the N x N grid, compiled with ``optimization``.

    The FMU is compiled with the toolchain's flags (-O2), its model file asks for -O3 and its hot
    loops have AVX2 clones, so the bare loop is measured at -O2, -O3 and -O3 -mavx2.
    """
    source = work / "stencil.c"
    source.write_text(BARE_STENCIL)
    binary = work / f"stencil{optimization.replace(' ', '')}"
    flags = [f for f in CFLAGS if f not in ("-shared", "-fPIC", "-O2")] + optimization.split()
    subprocess.run(["gcc", *flags, str(source), "-o", str(binary)], check=True)
    out = subprocess.run(
        [str(binary), str(N), str(steps), repr(r)], check=True, capture_output=True, text=True
    )
    return float(out.stdout.split()[0])


def run_py_pde() -> tuple[float, tuple[float, float]] | None:
    """(wall s, errors) of py-pde's explicit solver on the same problem, None if it is absent."""
    try:
        import pde
    except ImportError:
        return None
    grid = pde.CartesianGrid([[-SIDE / 2, SIDE / 2], [-SIDE / 2, SIDE / 2]], [N, N])
    x, y = grid.cell_coords[..., 0], grid.cell_coords[..., 1]
    state = pde.ScalarField(grid, exact_field(x, y, 0.0))
    equation = pde.PDE({"c": f"{K} * laplace(c) - {U} * d_dx(c) - {V} * d_dy(c)"}, bc={"value": 0})
    dt = 0.98 * DX**2 / (4 * K)
    equation.solve(state.copy(), t_range=DX, dt=dt, tracker=None)  # compile (numba) outside the timing
    start = time.perf_counter()
    result = equation.solve(state, t_range=DURATION, dt=dt, tracker=None)
    wall = time.perf_counter() - start
    return wall, errors(result.data, x, y)


def main() -> None:
    cells = N * N
    with tempfile.TemporaryDirectory(prefix="bench-plume-") as tmp:
        work = Path(tmp)
        runs = [("explicit", 0.1, 1), ("explicit", 1.0, 1), ("adi", 1.0, 1), ("adi", 1.0, 2)]
        results = {run: run_fmu(run[1], work / f"snap_{n}.bin", run[0], run[2]) for n, run in enumerate(runs)}
        substeps = results[("explicit", 1.0, 1)][1]
        r = K * (DURATION / substeps) / DX**2
        bare = {opt: run_bare_stencil(work, substeps, r, opt) for opt in ("-O2", "-O3", "-O3 -mavx2")}
        pairs = [
            {t: run_fmu(1.0, work / f"large_{t}.bin", "adi", t, LARGE_SIDE) for t in (1, 2)}
            for _ in range(LARGE_ROUNDS)
        ]
        large = {t: min((pair[t] for pair in pairs), key=lambda run: run[0]) for t in (1, 2)}
        case1 = {scheme: run_case1_plume(scheme) for scheme in SCHEMES}
    print(f"grid {N} x {N} (dx = {DX} m), k = {K} m2/s, current ({U}, {V}) m/s, {DURATION:g} s")
    bare_ns = {opt: wall / (cells * substeps) * 1e9 for opt, wall in bare.items()}
    for opt, wall in bare.items():
        print(f"bare C 5-point stencil {opt:<10s}: {wall:7.3f} s {bare_ns[opt]:6.2f} ns/cell-update")
    floor = min(bare_ns.values())
    bare_wall = min(bare.values())
    explicit_wall = results[("explicit", 1.0, 1)][0]
    for (scheme, step, threads), (wall, n, (whole, inner)) in results.items():
        ns = wall / (cells * n) * 1e9
        print(f"Plume FMU {scheme:>8s}, step {step:>4} s, {threads} thread(s): {wall:7.3f} s "
              f"{ns:6.2f} ns/cell-update ({n} sub-steps), L2 error {whole:.2e} (inner {inner:.2e}); "
              f"{wall / explicit_wall:.3f}x explicit at 1 s, {wall / bare_wall:.3f}x bare")  # fmt: skip
    side_cells = round(LARGE_SIDE / DX)
    for threads, (wall, _, (whole, inner)) in large.items():
        print(f"adi, {LARGE_SIDE:g} m x {LARGE_SIDE:g} m ({side_cells} x {side_cells} cells), 60 s at 1 s, "
              f"{threads} thread(s): {wall:7.3f} s, L2 error {whole:.2e} (inner {inner:.2e})")  # fmt: skip
    ratios = [pair[1][0] / pair[2][0] for pair in pairs]
    print(f"adi 2-thread speed-up on {side_cells} x {side_cells} cells: {large[1][0] / large[2][0]:.2f}x "
          f"(fastest runs of {LARGE_ROUNDS}; the pairs: {min(ratios):.2f}-{max(ratios):.2f}x)")  # fmt: skip
    simulated = CASE1_STEP * CASE1_STEPS
    for scheme, (spinup, loop, case1_substeps, global_substeps, _) in case1.items():
        bare_case1 = floor * 1e-9 * cells * case1_substeps
        print(f"Case 1 plume, {scheme}, {simulated:g} s at {CASE1_STEP} s steps, prop-wash on: spin-up "
              f"{spinup:.3f} s; loop {loop:.3f} s (real-time factor {simulated / loop:.0f}), "
              f"{case1_substeps} sub-steps ({global_substeps} with the prop-wash on the whole grid); "
              f"loop / bare stencil for those sub-steps {loop / bare_case1:.2f}x")  # fmt: skip
    (spinup_e, loop_e, *_, readings_e), (spinup_a, loop_a, *_, readings_a) = case1["explicit"], case1["adi"]
    print(f"Case 1 plume, adi / explicit: spin-up {spinup_a / spinup_e:.3f}x, loop {loop_a / loop_e:.3f}x; "
          f"largest difference at the sensors {np.abs(readings_a - readings_e).max():.3g} ppb "
          f"(peak reading {readings_e.max():.3g} ppb)")  # fmt: skip
    pypde = run_py_pde()
    if pypde is None:
        print("py-pde not installed: skipping that comparison (pip install py-pde)")
        return
    wall, (whole, inner) = pypde
    print(f"py-pde explicit Euler  : {wall:7.3f} s, L2 error {whole:.2e} (inner {inner:.2e})")
    for run, (fmu_wall, _, _) in results.items():
        print(f"py-pde / Plume FMU {run}: {wall / fmu_wall:.1f}x wall time")


if __name__ == "__main__":
    main()
