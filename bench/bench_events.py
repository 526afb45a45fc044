"""The cost of ``[[events]]`` on Case 1: the master's stepping loop with and without events.

Run as ``python bench/bench_events.py [gauss-seidel|jacobi]`` (default both). A system with events runs
the master's Python loop (the C base step cannot apply them), so the baseline, measured in the same
run, is Case 1's 60 s without events in the C step; against it: the Python loop without events, and
with a dead fluorometer (one output element), a drifting sensor array (an offset on the four outputs)
and a stuck controller input array (a hold on its four ``c_meas`` inputs). Prints the stepping loop's
wall time (from ``on_start`` to ``on_end``: no set-up, spin-up or output files), the fastest of three
alternating runs, per base step and as a ratio to the baseline.
"""

from __future__ import annotations

import sys
import time

from plumecosim.paths import DEFAULT_SCENARIO
from plumecosim.runtime.events import Event
from plumecosim.runtime.master import FixedStepMaster
from plumecosim.runtime.system import apply_overrides, load_system, with_events
from plumecosim.toolchain.build import build_all


class LoopClock:
    """Observer: the wall time of the stepping loop."""

    def on_start(self, master) -> None:
        self.started = time.perf_counter()

    def on_step(self, t, k, master) -> None:
        """Nothing per step."""

    def on_end(self, master) -> None:
        self.seconds = time.perf_counter() - self.started


def bench(scheme: str) -> None:
    base = apply_overrides(load_system(DEFAULT_SCENARIO), [f'experiment.scheme="{scheme}"'])
    cases = {
        "no events, C step (baseline)": (base, True),
        "no events, Python loop": (base, False),
        "dead sensor.c_meas[2]": (
            with_events(base, [Event(30.0, "sensor.c_meas[2]", "value", value=0.0)]),
            True,
        ),
        "drifting sensor.c_meas": (
            with_events(base, [Event(30.0, "sensor.c_meas", "offset", value=1.0, rate=0.1)]),
            True,
        ),
        "stuck controller.c_meas": (with_events(base, [Event(30.0, "controller.c_meas", "hold")]), True),
    }
    best: dict[str, float] = {}
    for _ in range(3):
        for name, (system, native) in cases.items():
            clock = LoopClock()
            master = FixedStepMaster(system, observers=[clock])
            master.native = native
            result = master.run()
            assert result.ok, result.error
            best[name] = min(best.get(name, float("inf")), clock.seconds)
    n, baseline = base.n_steps, best["no events, C step (baseline)"]
    for name, seconds in best.items():
        print(
            f"{scheme:12s}  {name:30s}  {1e6 * seconds / n:6.1f} us/step  "
            f"{seconds / baseline:5.2f}x  ({1e6 * (seconds - baseline) / n:+5.1f} us/step)"
        )


def main() -> None:
    build_all()
    for scheme in sys.argv[1:] or ["gauss-seidel", "jacobi"]:
        bench(scheme)


if __name__ == "__main__":
    main()
