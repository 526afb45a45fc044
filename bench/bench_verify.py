"""``plumecosim verify`` on the paper's two cases, with the paper's law and with the robust controller,
against a baseline measured in the same run: one co-simulation of the same scenario
(``plumecosim run SCENARIO --out DIR``, files and figures included).

Run as ``python bench/bench_verify.py [REPEATS]`` (default 1; best of REPEATS each). Each line gives
the wall and the CPU time (user + system, child processes included; steadier than the wall time on
a machine shared with other work) of ``plumecosim verify`` and its ratio to the run's. Aim: verify at
most 20 s a scenario. The first verify after a change to the equations compiles the loops' casadi
functions to C (``plumecosim.verify.compiled``, cached in ``paths.LIBRARY_DIR``) and the first run after a
change to a model's sources builds its FMU: the bench runs each command once before it times them.
"""

from __future__ import annotations

import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
PLUMECOSIM = [sys.executable, "-m", "plumecosim"]
CASES = [
    ("paper_case1", []),
    ("paper_case1", ["--set", "controller=robust"]),
    ("paper_case2", []),
    ("paper_case2", ["--set", "controller=robust"]),
]


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def command_seconds(command: list[str], repeats: int) -> tuple[float, float]:
    """Best wall time of a command and its CPU time (user + system, its children too), s."""
    best = (float("inf"), float("inf"))
    for _ in range(repeats):
        cpu, started = _children_cpu(), time.perf_counter()
        subprocess.run(command, capture_output=True)  # verify exits 1 on a failed check
        best = min(best, (time.perf_counter() - started, _children_cpu() - cpu))
    return best


def main(repeats: int = 1) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        for case, extra in CASES:
            scenario = str(REPO / "scenarios" / f"{case}.toml")
            verify = [*PLUMECOSIM, "verify", scenario, *extra, "--out", f"{tmp}/v-{case}", "-q"]
            subprocess.run(verify, capture_output=True)  # compiles, if the equations changed
            warm = [*PLUMECOSIM, "run", scenario, *extra, "--out", f"{tmp}/warm-{case}-{len(extra)}"]
            subprocess.run(warm, capture_output=True)  # builds an FMU whose sources changed
            runs = []
            for k in range(repeats):
                runs.append(
                    [*PLUMECOSIM, "run", scenario, *extra, "--out", f"{tmp}/r-{case}-{len(extra)}-{k}"]
                )
            run_wall, run_cpu = min(command_seconds(r, 1) for r in runs)
            wall, cpu = command_seconds(verify, repeats)
            label = f"{case} {'robust' if extra else 'paper law'}"
            ratio = f"verify / run: {wall / run_wall:5.1f}x wall, {cpu / run_cpu:5.1f}x CPU"
            print(
                f"{label:22s} verify {wall:6.1f} s wall, {cpu:6.1f} s CPU; one run {run_wall:5.2f} s wall, "
                f"{run_cpu:5.2f} s CPU; {ratio}",
                flush=True,
            )


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 1)
