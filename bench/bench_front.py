"""The front door and Case 1's whole run, against baselines measured in the same run.

Run as ``python bench/bench_front.py [REPEATS]`` (default 3; best of REPEATS each). Measured:

- start-up: ``python -c pass`` (baseline) and ``plumecosim --help`` (aim: <= 0.3 s);
- ``plumecosim run`` of Case 1 end to end, files and figures included (aim: <= 2.5 s), against the
  lone simulation (Case 1 run by the master in this process, no output folder);
- Case 1's whole run (spin-up, stepping, recording ``results.nc`` into a folder) as a real-time factor
  (aim: >= 200), and the same writing ``results.csv`` too (``FixedStepMaster(..., csv=True)``, as
  ``plumecosim run`` does);
- the same system exported as SSP, run by plumecosim and by libcosim (``tests/systems/run_libcosim.py``,
  which times libcosim's initialization and stepping; once with its threads, once pinned to one
  core): plumecosim's wall time over libcosim's (aim: <= 0.5); and the wall time of the FMU calls
  alone (spin-up included), which any master running these FMUs spends too, timed call by call in a
  run of plumecosim's Python loop (wrapped components do not take the C step).

Each line also gives the CPU time (user + system, child processes included; not measured for
libcosim), steadier than the wall time on a machine shared with other work.
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_case1 import Timed

from plumecosim.runtime.master import FixedStepMaster
from plumecosim.runtime.ssp import write_ssp
from plumecosim.runtime.system import apply_overrides
from plumecosim.runtime.trial import load_with_overrides
from plumecosim.toolchain.build import build_all

REPO = Path(__file__).resolve().parent.parent
SCENARIO = REPO / "scenarios" / "paper_case1.toml"
RUNNER = REPO / "tests" / "systems" / "run_libcosim.py"
PLUMECOSIM = [sys.executable, "-m", "plumecosim"]


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def command_seconds(command: list[str], repeats: int) -> tuple[float, float]:
    """Best wall time of a command and its CPU time (user + system, its child processes too), s."""
    best = (float("inf"), float("inf"))
    for _ in range(repeats):
        cpu, started = _children_cpu(), time.perf_counter()
        subprocess.run(command, check=True, capture_output=True)
        best = min(best, (time.perf_counter() - started, _children_cpu() - cpu))
    return best


def master_seconds(path: Path, repeats: int, out: Path | None, csv: bool = False) -> tuple[float, float]:
    """Best wall time of ``FixedStepMaster(system, csv=csv).run(out)`` (set-up, spin-up, stepping,
    recording) and its CPU time (every thread of this process), s."""
    best = (float("inf"), float("inf"))
    for _ in range(repeats):
        system = load_with_overrides(path)
        cpu, started = time.process_time(), time.perf_counter()
        result = FixedStepMaster(system, csv=csv).run(out)
        best = min(best, (time.perf_counter() - started, time.process_time() - cpu))
        assert result.ok, result.error
    return best


def fmu_call_seconds(path: Path, repeats: int) -> tuple[float, float]:
    """Best wall time of the FMU calls alone (exchanges and steps, the first get's spin-up too) in
    ``FixedStepMaster(system).run()``, s (no CPU time)."""
    best = float("inf")
    for _ in range(repeats):
        system = load_with_overrides(path)
        components = {name: Timed(c) for name, c in system.make_components().items()}
        assert FixedStepMaster(system, components=components).run(None).ok
        best = min(best, sum(c.seconds for c in components.values()))
    return best, float("nan")


def libcosim_seconds(ssp: Path, n_steps: int, step: float, repeats: int, pin: bool) -> float:
    best = float("inf")
    for _ in range(repeats):
        command = [sys.executable, str(RUNNER), "ssp", str(ssp), str(n_steps), repr(step), "usv.x"]
        done = subprocess.run(
            command + (["--pin"] if pin else []), check=True, capture_output=True, text=True, cwd=ssp.parent
        )
        best = min(best, json.loads(done.stdout)["wall_time"])
    return best, float("nan")


def main() -> None:
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    build_all()
    system = load_with_overrides(SCENARIO)
    simulated = system.stop - system.start
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        python = command_seconds([sys.executable, "-c", "pass"], 5)
        help_ = command_seconds([*PLUMECOSIM, "--help"], 5)
        run = command_seconds(
            [*PLUMECOSIM, "run", str(SCENARIO), "--out", str(folder / "run"), "-q"], repeats
        )
        lone = master_seconds(SCENARIO, repeats, None)
        recorded = master_seconds(SCENARIO, repeats, folder / "recorded")
        with_csv = master_seconds(SCENARIO, repeats, folder / "with_csv", csv=True)
        # the archive carries the scheme (an annotation since e79a893): Jacobi, as libcosim runs it
        ssp = write_ssp(apply_overrides(system, ["experiment.scheme=jacobi"]), folder / "case1.ssp")
        ours_ssp = master_seconds(ssp, repeats, None)  # records in memory, as libcosim's observer
        fmu_calls = fmu_call_seconds(ssp, repeats)
        theirs = libcosim_seconds(ssp, system.n_steps, system.step, repeats, pin=False)
        pinned = libcosim_seconds(ssp, system.n_steps, system.step, repeats, pin=True)
    rows = [
        ("python -c pass (baseline)", python, ""),
        ("plumecosim --help", help_, f"{help_[0] / python[0]:.2f}x python start-up (aim <= 0.3 s)"),
        (
            "plumecosim run, Case 1, figures",
            run,
            f"{run[0] / lone[0]:.2f}x the lone simulation (aim <= 2.5 s)",
        ),
        ("lone simulation (master, no files)", lone, f"real-time factor {simulated / lone[0]:.1f}"),
        (
            "whole run, recording results.nc",
            recorded,
            f"real-time factor {simulated / recorded[0]:.1f} (aim >= 200)",
        ),
        ("the same, results.csv too", with_csv, f"real-time factor {simulated / with_csv[0]:.1f}"),
        ("SSP export, plumecosim (Jacobi, no files)", ours_ssp, ""),
        ("SSP export, libcosim", theirs, f"plumecosim / libcosim {ours_ssp[0] / theirs[0]:.2f} (aim <= 0.5)"),
        (
            "SSP export, libcosim pinned to a core",
            pinned,
            f"plumecosim / libcosim {ours_ssp[0] / pinned[0]:.2f}",
        ),
        (
            "SSP export, the FMU calls alone",
            fmu_calls,
            f"{fmu_calls[0] / theirs[0]:.2f}x libcosim's wall time (pinned: {fmu_calls[0] / pinned[0]:.2f}x)",
        ),
    ]
    print(
        f"Front door and Case 1 ({simulated:g} s simulated), best of {repeats}: wall s, CPU s, ratio of walls"
    )
    for name, (seconds, cpu), note in rows:
        print(f"  {name:42s} {seconds:7.3f} s  cpu {cpu:7.3f} s  {note}")


if __name__ == "__main__":
    main()
