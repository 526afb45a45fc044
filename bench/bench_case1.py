"""Wall time of the paper's Case 1 and the share spent in each FMU and in the master.

Runs Case 1 (60 s simulated) three times, timing every component's get/set/step calls with a thin
wrapper; the master's share is the rest of the stepping loop. Prints the real-time factor of the
stepping loop and of the whole run (with the plume's 120 s spin-up at initialization), and each
part as a share of the loop. Baseline in the same run: the bare FMU calls alone. The recorder's
part of the master's share is printed too: its calls in the loop (row copies, every
``flush_every`` records a block's hand-over to its writer thread; the longest call is the loop's
stall) and its wait at the end for the writer to finish the files. The wrapped components do not
take the master's C step (``plumecosim.runtime.stepper``): the shares are those of its Python loop,
and the last line gives the same run's loop with the C step, unwrapped.

    python bench/bench_case1.py
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from plumecosim.runtime import master as master_module
from plumecosim.runtime.master import FixedStepMaster
from plumecosim.runtime.results import Recorder
from plumecosim.runtime.system import apply_overrides, load_system
from plumecosim.toolchain.build import build_all

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "paper_case1.toml"


class Timed:
    """Wraps a component; adds the wall time of its exchange and step calls to ``seconds``."""

    def __init__(self, component):
        self._component, self.seconds = component, 0.0

    def __getattr__(self, name):
        return getattr(self._component, name)

    def _timed(self, method, *args):
        started = time.perf_counter()
        method(*args)
        self.seconds += time.perf_counter() - started

    def get_values(self, out):
        self._timed(self._component.get_values, out)

    def set_values(self, values):
        self._timed(self._component.set_values, values)

    def step(self, t, h):
        self._timed(self._component.step, t, h)


class TimedRecorder(Recorder):
    """The recorder, timing its calls: ``step_seconds`` (sum), ``step_max`` and ``end_seconds``."""

    step_seconds = step_max = end_seconds = 0.0

    def on_step(self, t, k, master):
        started = time.perf_counter()
        super().on_step(t, k, master)
        seconds = time.perf_counter() - started
        TimedRecorder.step_seconds += seconds
        TimedRecorder.step_max = max(TimedRecorder.step_max, seconds)

    def on_end(self, master):
        started = time.perf_counter()
        super().on_end(master)
        TimedRecorder.end_seconds += time.perf_counter() - started


class LoopClock:
    """The stepping loop's wall time; the components' times restart with it (the plume's spin-up is
    done in its first get, before the loop)."""

    def __init__(self, components: dict[str, Timed]):
        self.components = components

    def on_start(self, master):
        for component in self.components.values():
            component.seconds = 0.0
        self.started = time.perf_counter()

    def on_step(self, t, k, master):
        pass

    def on_end(self, master):
        self.seconds = time.perf_counter() - self.started


def run_once(out: Path) -> tuple[float, float, dict[str, float], float, tuple[float, float, float]]:
    TimedRecorder.step_seconds = TimedRecorder.step_max = TimedRecorder.end_seconds = 0.0
    system = apply_overrides(load_system(SCENARIO), [])
    components = {name: Timed(c) for name, c in system.make_components().items()}
    clock = LoopClock(components)
    started = time.perf_counter()
    result = FixedStepMaster(system, components=components, observers=[clock]).run(out)
    total = time.perf_counter() - started
    assert result.ok, result.error
    recorder = (TimedRecorder.step_seconds, TimedRecorder.step_max, TimedRecorder.end_seconds)
    parts = {n: c.seconds for n, c in components.items()}
    return total, clock.seconds, parts, system.stop - system.start, recorder


def native_loop_seconds(out: Path) -> float:
    """The stepping loop's wall time of the same run with the master's C step (components unwrapped)."""
    clock = LoopClock({})
    master = FixedStepMaster(apply_overrides(load_system(SCENARIO), []), observers=[clock])
    assert master.run(out).ok and master.stepped_natively
    return clock.seconds


def main() -> None:
    build_all()
    master_module.Recorder = TimedRecorder
    runs, native = [], []
    for _ in range(3):
        with tempfile.TemporaryDirectory() as tmp:
            runs.append(run_once(Path(tmp)))
            native.append(native_loop_seconds(Path(tmp) / "native"))
    total, loop, parts, simulated, (rec_steps, rec_max, rec_end) = min(runs, key=lambda r: r[1])
    fmu_time = sum(parts.values())
    print(f"Case 1, {simulated:.0f} s simulated, best of {len(runs)} runs")
    print(
        f"  whole run (incl. set-up and 120 s plume spin-up): {total:.3f} s, "
        f"real-time factor {simulated / total:.1f}"
    )
    print(f"  stepping loop: {loop:.3f} s, real-time factor {simulated / loop:.1f} (aim: 50)")
    for name, seconds in sorted(parts.items(), key=lambda item: -item[1]):
        print(f"  {name:<11s} {seconds:.3f} s  {100 * seconds / loop:5.1f} % of the loop")
    master = loop - fmu_time
    print(
        f"  master      {master:.3f} s  {100 * master / loop:5.1f} % of the loop"
        f"  (ratio master / FMU calls: {master / fmu_time:.3f})"
    )
    print(
        f"    of which recorder: {rec_steps:.4f} s in the loop (longest call {1e3 * rec_max:.2f} ms), "
        f"{rec_end:.4f} s waiting for its writer at the end"
    )
    print(
        f"  the same loop with the master's C step: {min(native):.3f} s, {min(native) / loop:.2f}x the above"
    )


if __name__ == "__main__":
    main()
