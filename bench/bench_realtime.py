"""Benchmark of real-time pacing: Case 1 with the HIL sensor on the emulated board, at the paper's rates.

Run: ``python bench/bench_realtime.py [--stop 60] [--baseline-stop 20]`` (needs scripts/setup_hil.sh).
Runs the paper's Case 1 (macro step 0.05 s, controller 10 Hz, board 10 Hz) paced to the wall clock
(real-time factor 1) with ``--set sensor=hil`` for ``--stop`` seconds, and, as the baseline measured
in the same run, the same scenario with the Sensor FMU for ``--baseline-stop`` seconds, both with the
result files written after the loop; then the HIL run again with the recorder's default
``flush_every`` (blocks handed to the recorder's background writer during the loop). Prints, for
each, the start lateness of the steps against their absolute deadlines (p50 / p99 / max), the
overrun count, the computation per step (wall time per step less the margin left), the longest
in-loop call of the recorder (its stall of the loop: a row copy, or a block's hand-over), the CPU
used by this process, and the ratio HIL / FMU.
"""

from __future__ import annotations

import argparse
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from plumecosim.hil.emulator import build
from plumecosim.runtime.master import FixedStepMaster
from plumecosim.runtime.realtime import RealtimeWarning, realtime_observer
from plumecosim.runtime.results import Recorder
from plumecosim.runtime.system import apply_overrides, load_system
from plumecosim.toolchain.build import build_all

CASE1 = Path(__file__).resolve().parent.parent / "scenarios" / "paper_case1.toml"
RECORDER_CALLS: list[float] = []  # wall time of each Recorder.on_step call of the current run, s
_recorder_on_step = Recorder.on_step


def _timed_recorder_on_step(self, t, k, master) -> None:
    started = time.perf_counter()
    _recorder_on_step(self, t, k, master)
    RECORDER_CALLS.append(time.perf_counter() - started)


def paced_run(stop: float, overrides: list[str], out_dir: Path) -> dict[str, float]:
    """One real-time run of Case 1; its pacing figures (s) and the process CPU fraction."""
    system = apply_overrides(load_system(CASE1), [f"experiment.stop={stop}", *overrides])
    pacer = realtime_observer(1.0, "warn", out_dir=out_dir)
    RECORDER_CALLS.clear()
    cpu0, wall0 = time.process_time(), time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RealtimeWarning)  # overruns are counted and printed
        result = FixedStepMaster(system, observers=[pacer]).run(out_dir)
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    if not result.ok:
        raise RuntimeError(f"run failed: {result.error}")
    budget = system.step / pacer.factor
    figures = dict(pacer.summary())
    figures["compute_mean_s"] = float(np.mean(budget - pacer.margin))
    figures["compute_max_s"] = float(np.max(budget - pacer.margin))
    figures["recorder_max_s"] = max(RECORDER_CALLS)
    figures["cpu_fraction"] = cpu / wall
    figures["records"] = len(result.time)
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop", type=float, default=60.0, help="seconds of the HIL runs (default 60)")
    parser.add_argument("--baseline-stop", type=float, default=20.0, help="seconds of the FMU run")
    args = parser.parse_args()
    build_all()
    build()
    Recorder.on_step = _timed_recorder_on_step
    at_end = f"record.flush_every={10**9}"  # the recorder writes its files after the loop
    runs = [
        ("Sensor FMU", args.baseline_stop, [at_end]),
        ("HIL board", args.stop, ["sensor=hil", at_end]),
        ("HIL, flush 1000", args.stop, ["sensor=hil"]),
    ]
    figures = []
    with tempfile.TemporaryDirectory(prefix="bench-realtime-") as tmp:
        for i, (_, stop, overrides) in enumerate(runs):
            figures.append(paced_run(stop, overrides, Path(tmp) / str(i)))
    fmu = figures[0]
    print(
        f"Case 1 paced at real-time factor 1, step 0.05 s; FMU {args.baseline_stop:g} s, HIL {args.stop:g} s"
    )
    print("(HIL, flush 1000: the recorder's default flush_every, its writer thread writes during the loop)")
    header = "".join(f"{name:>17s}" for name, _, _ in runs)
    print(f"{'figure':<22s}{header}{'HIL / FMU':>11s}")
    rows = [
        ("lateness p50 (ms)", "lateness_p50_s", 1e3),
        ("lateness p99 (ms)", "lateness_p99_s", 1e3),
        ("lateness max (ms)", "lateness_max_s", 1e3),
        ("compute mean (ms)", "compute_mean_s", 1e3),
        ("compute max (ms)", "compute_max_s", 1e3),
        ("margin min (ms)", "margin_min_s", 1e3),
        ("recorder stall (ms)", "recorder_max_s", 1e3),
        ("CPU (core fraction)", "cpu_fraction", 1.0),
        ("overruns", "overruns", 1.0),
        ("steps", "steps", 1.0),
    ]
    for label, key, unit in rows:
        values = "".join(f"{f[key] * unit:17.4g}" for f in figures)
        a, b = figures[1][key], fmu[key]
        ratio = f"{a / b:11.2f}" if b else f"{'-':>11s}"
        print(f"{label:<22s}{values}{ratio}")


if __name__ == "__main__":
    main()
