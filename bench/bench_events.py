"""The cost of ``[[events]]`` on Case 1: the master's stepping loop with and without events.

Run as ``python bench/bench_events.py [gauss-seidel|jacobi]`` (default both). The baseline, measured in
the same run, is Case 1's 60 s without events in the master's C base step; against it, in the C step
and in the Python loop (``master.native = False``): no events, a dead fluorometer (``value`` on one
output element), a drifting sensor array (``offset`` with a rate on the four outputs) and a stuck
controller input array (``hold`` on its four ``c_meas`` inputs), all from 30 s. Prints the stepping
loop's wall time (``on_start`` to ``on_end``: no set-up, spin-up or output files), the fastest of
three alternating runs, per base step and as a ratio to the baseline. Case 1's plume dominates and
the machine's load moves its time by tens of us a step; the same comparison on two Lag FMUs (``lags``:
100 000 steps, each FMU step tens of ns) shows the master's own cost of the events.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from plumecosim.paths import DEFAULT_SCENARIO
from plumecosim.runtime.events import Event
from plumecosim.runtime.master import FixedStepMaster
from plumecosim.runtime.system import apply_overrides, load_system, with_events
from plumecosim.toolchain.build import FMUS_DIR, build_all


class LoopClock:
    """Observer: the wall time of the stepping loop."""

    def on_start(self, master) -> None:
        self.started = time.perf_counter()

    def on_step(self, t, k, master) -> None:
        """Nothing per step."""

    def on_end(self, master) -> None:
        self.seconds = time.perf_counter() - self.started


LAGS = """
connections = ["a.y -> b.u", "b.y -> a.u"]
[experiment]
stop = 1000.0
step = 0.01
scheme = "gauss-seidel"
[components.a]
fmu = "{fmu}"
parameters = {{ T = 1.0, x0 = 1.0 }}
[components.b]
fmu = "{fmu}"
parameters = {{ T = 0.5, gain = -1.0 }}
[record]
signals = ["a.y"]
decimation = 100
"""


def bench(scheme: str, system_name: str = "case1") -> None:
    if system_name == "lags":
        folder = Path(tempfile.mkdtemp())
        (folder / "lags.toml").write_text(LAGS.format(fmu=FMUS_DIR / "Lag.fmu"))
        base = apply_overrides(load_system(folder / "lags.toml"), [f'experiment.scheme="{scheme}"'])
        faults = {
            "no events": base,
            "a.y value": with_events(base, [Event(500.0, "a.y", "value", value=0.0)]),
            "a.y offset + b.u hold": with_events(
                base, [Event(500.0, "a.y", "offset", value=1.0, rate=0.1), Event(500.0, "b.u", "hold")]
            ),
        }
        return _compare(scheme, base, faults)
    base = apply_overrides(load_system(DEFAULT_SCENARIO), [f'experiment.scheme="{scheme}"'])
    faults = {
        "no events": base,
        "dead sensor.c_meas[2]": with_events(base, [Event(30.0, "sensor.c_meas[2]", "value", value=0.0)]),
        "drifting sensor.c_meas": with_events(
            base, [Event(30.0, "sensor.c_meas", "offset", value=1.0, rate=0.1)]
        ),
        "stuck controller.c_meas": with_events(base, [Event(30.0, "controller.c_meas", "hold")]),
    }
    _compare(scheme, base, faults)


def _compare(scheme: str, base, faults: dict) -> None:
    cases = {
        f"{name}, {'C step' if native else 'Python loop'}": (system, native)
        for native in (True, False)
        for name, system in faults.items()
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
    n, baseline = base.n_steps, best["no events, C step"]
    for name, seconds in best.items():
        print(
            f"{base.path.stem:11s} {scheme:12s}  {name:36s}  {1e6 * seconds / n:6.1f} us/step  "
            f"{seconds / baseline:5.2f}x  ({1e6 * (seconds - baseline) / n:+5.1f} us/step)"
        )


def main() -> None:
    build_all()
    for scheme in sys.argv[1:] or ["gauss-seidel", "jacobi"]:
        bench(scheme, "lags")
        bench(scheme)


if __name__ == "__main__":
    main()
