"""The HIL firmware and emulator are built by one ``make`` at a time (``emulator.one_at_a_time``): two
runs, or two test processes, that start together never run make in the same folder at once."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HOLD = """
import sys, time
from pathlib import Path
from plumecosim.hil.emulator import one_at_a_time
with one_at_a_time(Path(sys.argv[1])):
    start = time.monotonic()
    time.sleep(0.3)
    print(start, time.monotonic())
"""


def test_two_processes_hold_the_build_lock_one_after_the_other(tmp_path: Path) -> None:
    lock = tmp_path / "build" / ".build.lock"
    children = [
        subprocess.Popen([sys.executable, "-c", HOLD, str(lock)], stdout=subprocess.PIPE, text=True)
        for _ in range(2)
    ]
    spans = sorted(tuple(map(float, child.communicate(timeout=60)[0].split())) for child in children)
    assert all(child.returncode == 0 for child in children)
    (first_start, first_end), (second_start, second_end) = spans
    assert first_end <= second_start, spans  # not overlapping: the second waited for the first
