"""Benchmark of how fast Ctrl-C ends a run in a long FMU initialization (the plume's spin-up on a fine grid).

Run: ``python bench/bench_interrupt.py [--repeat 5]``. Starts ``plumecosim run --set plume.dx=0.05``
(a spin-up of many minutes, run in slices), sends SIGINT once the first ``plume: initializing [``
line is on stderr, and times the exit; as the baseline measured in the same run, the wall time of
``python -m plumecosim --version`` (the interpreter and the CLI's imports, which any exit pays). Prints
each exit time and the ratio of their median to the baseline's. ``tests/test_reliability_run.py`` asserts
the behaviour (the run stops in its spin-up with a record) with a functional bound, not this time.
"""

from __future__ import annotations

import argparse
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def exit_after_ctrl_c(out: Path) -> float:
    """Seconds from SIGINT, sent in the spin-up, to the run's exit."""
    log = out.with_suffix(".stderr")
    with open(log, "w") as stderr:
        process = subprocess.Popen(
            [sys.executable, "-m", "plumecosim", "run", "--out", str(out), "--set", "plume.dx=0.05"],
            stdout=subprocess.DEVNULL,
            stderr=stderr,
        )
        while "plume: initializing [" not in log.read_text():
            if process.poll() is not None:
                raise RuntimeError(f"the run ended before its spin-up: {log.read_text()}")
            time.sleep(0.02)
        sent = time.perf_counter()
        process.send_signal(signal.SIGINT)
        process.wait(timeout=120)
        return time.perf_counter() - sent


def start_up() -> float:
    started = time.perf_counter()
    subprocess.run([sys.executable, "-m", "plumecosim", "--version"], capture_output=True, check=True)
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        exits = [exit_after_ctrl_c(Path(folder) / f"run{i}") for i in range(args.repeat)]
    baseline = statistics.median(start_up() for _ in range(args.repeat))
    print("Ctrl-C in the spin-up to exit: " + ", ".join(f"{s:.2f} s" for s in exits))
    print(f"baseline, plumecosim --version: {baseline:.2f} s")
    print(f"ratio median exit / baseline: {statistics.median(exits) / baseline:.2f}")


if __name__ == "__main__":
    main()
