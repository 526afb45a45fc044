"""Benchmark of the emulated PCFLU board and its serial link.

Run: ``python bench/bench_hil.py`` (needs scripts/setup_hil.sh). Prints, measured in this run:
the sentence period against the nominal 100 ms, the emulated time against the wall clock, the
latency from a voltage step on the analog inputs to the first sentence carrying it (against the
sample period), and the CPU used by the emulator and by this process (fraction of one core).
"""

from __future__ import annotations

import os
import statistics
import threading
import time

from plumecosim.hil import protocol
from plumecosim.hil.emulator import EmulatedBoard, build
from plumecosim.hil.link import Sample, SerialLink

PERIOD = 0.1  # nominal sample period, s
STEPS = 20


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process, s."""
    with open(f"/proc/{pid}/stat") as stat:
        fields = stat.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> None:
    build()
    samples: list[Sample] = []
    arrived = threading.Condition()

    def on_sample(sample: Sample) -> None:
        with arrived:
            samples.append(sample)
            arrived.notify_all()

    with EmulatedBoard() as board, SerialLink(board.pty_path, on_sample=on_sample) as link:
        link.wait_connected(2.0)
        link.send_command(protocol.command_gain_fixed([1, 1, 1, 1]))
        board.set_voltages([1.0] * 4)
        time.sleep(0.5)
        wall0, cpu_emu0, cpu_self0 = time.monotonic(), cpu_seconds(board.pid), time.process_time()
        first = len(samples)
        latencies = []
        for k in range(STEPS):
            volts = 2.0 if k % 2 == 0 else 1.0
            expected = 200.0 * volts  # ppb at gain x1; within 2 ppb = 1 ADC step + simavr's 0.1 % scale
            time.sleep(0.137 + 0.011 * k)  # step at varying phases of the sample clock
            step_time = time.time()
            board.set_voltages([volts] * 4)
            with arrived:
                arrived.wait_for(
                    lambda e=expected: abs(samples[-1].measurement.conc[0] - e) < 2.0, timeout=2.0
                )
                latencies.append(samples[-1].host_time - step_time)
        wall = time.monotonic() - wall0
        cpu_emu = cpu_seconds(board.pid) - cpu_emu0
        cpu_self = time.process_time() - cpu_self0
        run = samples[first:]
    periods = [b.host_time - a.host_time for a, b in zip(run, run[1:], strict=False)]
    board_s = (run[-1].measurement.board_ms - run[0].measurement.board_ms) / 1000
    host_s = run[-1].host_time - run[0].host_time
    print(f"sentences: {len(run)} over {host_s:.2f} s of wall time")
    mean, sd = statistics.mean(periods), statistics.stdev(periods)
    worst = max(abs(p - PERIOD) for p in periods)
    print(
        f"sentence period: mean {mean * 1e3:.2f} ms, sd {sd * 1e3:.2f} ms, max |dev| {worst * 1e3:.2f} ms; "
        f"mean/nominal = {mean / PERIOD:.4f}"
    )
    print(f"emulated time / wall time: {board_s / host_s:.4f}")
    median = statistics.median(latencies)
    print(
        f"step latency (voltage set -> first sentence with it): median {median * 1e3:.1f} ms, "
        f"max {max(latencies) * 1e3:.1f} ms; median/period = {median / PERIOD:.2f}"
    )
    print(f"CPU: emulator {cpu_emu / wall:.3f} of a core, this process (link + driver) {cpu_self / wall:.3f}")


if __name__ == "__main__":
    main()
