"""The front door and Case 1's whole run, against baselines measured in the same run.

Run as ``python bench/bench_front.py [REPEATS]`` (default 3; best of REPEATS each). Measured:

- start-up: ``python -c pass`` (baseline) and ``plumecosim --help`` (aim: <= 0.3 s);
- ``plumecosim run`` of Case 1 end to end, files and figures included (aim: <= 2.5 s), against the
  lone simulation (Case 1 run by the master in this process, no output folder);
- Case 1's whole run (spin-up, stepping, recording into a folder) as a real-time factor (aim: >= 200);
- the same system exported as SSP, run by plumecosim and by libcosim (``tests/systems/run_libcosim.py``,
  which times libcosim's initialization and stepping; once with its threads, once pinned to one
  core): plumecosim's wall time over libcosim's (aim: <= 0.5).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from plumecosim.runtime.master import FixedStepMaster
from plumecosim.runtime.ssp import write_ssp
from plumecosim.runtime.trial import load_with_overrides
from plumecosim.toolchain.build import build_all

REPO = Path(__file__).resolve().parent.parent
SCENARIO = REPO / "scenarios" / "paper_case1.toml"
RUNNER = REPO / "tests" / "systems" / "run_libcosim.py"
PLUMECOSIM = [sys.executable, "-m", "plumecosim"]


def command_seconds(command: list[str], repeats: int, cwd: Path | None = None) -> float:
    """Best wall time of a command, s."""
    best = float("inf")
    for _ in range(repeats):
        started = time.perf_counter()
        subprocess.run(command, check=True, capture_output=True, cwd=cwd)
        best = min(best, time.perf_counter() - started)
    return best


def master_seconds(path: Path, repeats: int, out: Path | None) -> float:
    """Best wall time of ``FixedStepMaster(system).run(out)`` (set-up, spin-up, stepping, recording)."""
    best = float("inf")
    for _ in range(repeats):
        system = load_with_overrides(path)
        started = time.perf_counter()
        result = FixedStepMaster(system).run(out)
        best = min(best, time.perf_counter() - started)
        assert result.ok, result.error
    return best


def libcosim_seconds(ssp: Path, n_steps: int, step: float, repeats: int, pin: bool) -> float:
    best = float("inf")
    for _ in range(repeats):
        command = [sys.executable, str(RUNNER), "ssp", str(ssp), str(n_steps), repr(step), "usv.x"]
        done = subprocess.run(
            command + (["--pin"] if pin else []), check=True, capture_output=True, text=True, cwd=ssp.parent
        )
        best = min(best, json.loads(done.stdout)["wall_time"])
    return best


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
        ssp = write_ssp(system, folder / "case1.ssp")
        ours_ssp = master_seconds(ssp, repeats, folder / "ssp_run")
        theirs = libcosim_seconds(ssp, system.n_steps, system.step, repeats, pin=False)
        pinned = libcosim_seconds(ssp, system.n_steps, system.step, repeats, pin=True)
    rows = [
        ("python -c pass (baseline)", python, ""),
        ("plumecosim --help", help_, f"{help_ / python:.2f}x python start-up (aim <= 0.3 s)"),
        ("plumecosim run, Case 1, figures", run, f"{run / lone:.2f}x the lone simulation (aim <= 2.5 s)"),
        ("lone simulation (master, no files)", lone, f"real-time factor {simulated / lone:.1f}"),
        (
            "whole run, recording into a folder",
            recorded,
            f"real-time factor {simulated / recorded:.1f} (aim >= 200)",
        ),
        ("SSP export, plumecosim (Jacobi)", ours_ssp, ""),
        ("SSP export, libcosim", theirs, f"plumecosim / libcosim {ours_ssp / theirs:.2f} (aim <= 0.5)"),
        ("SSP export, libcosim pinned to a core", pinned, f"plumecosim / libcosim {ours_ssp / pinned:.2f}"),
    ]
    print(f"Front door and Case 1 ({simulated:g} s simulated), best of {repeats}")
    for name, seconds, note in rows:
        print(f"  {name:38s} {seconds:7.3f} s  {note}")


if __name__ == "__main__":
    main()
