"""Write the README's interop block: Case 1's export run by libcosim and by fmpy against our runs.

    .venv/bin/python scripts/interop_table.py          # measure, rewrite the block in README.md
    .venv/bin/python scripts/interop_table.py --check  # measure, exit 1 if the block differs

Case 1 (``scenarios/paper_case1.toml``, Gauss-Seidel as ``plumecosim run`` runs it) is exported as
``plumecosim export --ssp`` writes it; the archive is run by libcosim (``tests/systems/run_libcosim.py``)
and by fmpy's ``simulate_ssp`` (with the parameter set, as export prints, and without it), and
Case 1 by our master in both schemes. Each figure is the vessel's distance between two runs (from
``usv.x``, ``usv.y``), at 60 s and the largest over the run, in m. The block lies between
:data:`START` and :data:`END`; ``tests/test_interop.py`` measures again and fails when the committed
block differs by more than :data:`NOISE_M` (the runs are deterministic: the noise is the rounding
of the table's figures).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import readme_block  # noqa: E402  (scripts/ is no package: the shared block code is found beside this file)

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
RUNNER = ROOT / "tests" / "systems" / "run_libcosim.py"
START = "<!-- interop:start (written by scripts/interop_table.py; do not edit) -->"
END = "<!-- interop:end -->"
#: what a committed figure may differ from a new measurement, m: half the 0.01 m of the table's rounding
NOISE_M = 0.005


def _version(package: str) -> str:
    from importlib.metadata import version

    return version(package)


#: the runs compared, in table order, and what each is
RUNS = {
    "ours_gs": "`plumecosim run` (Gauss-Seidel, the scenario's scheme)",
    "ours_jacobi": "`plumecosim run --set experiment.scheme=jacobi`",
    "libcosim": f"libcosim (libcosimpy {_version('libcosimpy')}) on the SSP archive",
    "fmpy": f"fmpy {_version('fmpy')}'s `simulate_ssp` with the `parameter_set` export prints",
    "fmpy_defaults": "fmpy's `simulate_ssp` with stop and step but no `parameter_set`",
}
REFERENCES = ("ours_gs", "ours_jacobi", "libcosim")


def _paths() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``run -> (usv.x, usv.y)`` on the grid t_k = k*h, k = 0..N (fmpy's row i holds t_(i+1))."""
    from fmpy.ssp.simulation import simulate_ssp

    from plumecosim.paths import SCENARIOS_DIR
    from plumecosim.runtime.master import FixedStepMaster
    from plumecosim.runtime.ssp import fmpy_command, write_ssp
    from plumecosim.runtime.system import apply_overrides, load_system
    from plumecosim.toolchain.build import build_all

    build_all()
    system = load_system(SCENARIOS_DIR / "paper_case1.toml")
    out = {}
    for name, sys_ in (
        ("ours_gs", system),
        ("ours_jacobi", apply_overrides(system, ["experiment.scheme=jacobi"])),
    ):
        result = FixedStepMaster(sys_).run()
        assert result.ok, result.error
        out[name] = (np.asarray(result["usv.x"]), np.asarray(result["usv.y"]))
    n = system.n_steps
    with tempfile.TemporaryDirectory() as tmp:
        ssp = write_ssp(system, Path(tmp) / "case1.ssp")
        done = subprocess.run(
            [sys.executable, str(RUNNER), "ssp", str(ssp), str(n), repr(system.step), "usv.x", "usv.y"],
            capture_output=True,
            text=True,
            timeout=600,
            cwd=tmp,
            check=True,
        )
        theirs = json.loads(done.stdout)["signals"]
        out["libcosim"] = (np.asarray(theirs["usv.x"]), np.asarray(theirs["usv.y"]))
        scope: dict = {}
        exec(fmpy_command(system, ssp), scope)  # the line export prints
        rows = scope["rows"]
        defaults = simulate_ssp(
            str(ssp), start_time=system.start, stop_time=system.stop, step_size=system.step
        )
    for name, r in (("fmpy", rows), ("fmpy_defaults", defaults)):
        # fmpy's loop adds the step to a float time and here steps once past the stop: keep N rows
        out[name] = tuple(
            np.concatenate([ours[:1], r[v][:n]])
            for ours, v in zip(out["ours_jacobi"], ("usv.x", "usv.y"), strict=True)
        )
    return out


def measure() -> dict[str, dict[str, tuple[float, float]]]:
    """``run -> reference -> (distance at the end, largest distance)`` of the vessel, m. fmpy's first
    point is ours (its rows start after the first step)."""
    paths = _paths()
    figures: dict[str, dict[str, tuple[float, float]]] = {}
    for run in RUNS:
        figures[run] = {}
        for ref in REFERENCES:
            d = np.hypot(paths[run][0] - paths[ref][0], paths[run][1] - paths[ref][1])
            figures[run][ref] = (float(d[-1]), float(d.max()))
    return figures


def _cell(end_max: tuple[float, float]) -> str:
    end, largest = end_max
    if largest < 1e-9:
        return "0" if largest == 0 else "< 1e-9 m"
    return f"{end:.2f} m / {largest:.2f} m"


def block(figures: dict[str, dict[str, tuple[float, float]]]) -> str:
    """The README block (markers included) of ``figures``."""
    from plumecosim.runtime.ssp import CASE1_FMPY_VS_JACOBI_M, CASE1_GAUSS_SEIDEL_VS_JACOBI_M

    lines = [
        START,
        "## Other masters on the export",
        "",
        "Case 1 (60 s, step 0.05 s) exported by `plumecosim export paper_case1 --ssp case1.ssp` and run by",
        "each master; each cell is the vessel's distance to the column's run at 60 s / the largest over the",
        "run.",
        "",
        "| run | vs `plumecosim run` (Gauss-Seidel) | vs ours, Jacobi | vs libcosim |",
        "|---|---|---|---|",
    ]
    for run, what in RUNS.items():
        lines.append(f"| {what} | " + " | ".join(_cell(figures[run][ref]) for ref in REFERENCES) + " |")
    lines += [
        "",
        "- libcosim's fixed-step algorithm is Jacobi, and it exchanges the values in Initialization Mode as",
        "  ours does: it equals our Jacobi run to the rounding of its nanosecond clock. The scenario's",
        "  Gauss-Seidel order is in no OSP structure and in the SSP archive only as a plumecosim annotation",
        "  (SSP 1.0 has no master algorithm): export says so in a note "
        f"({CASE1_GAUSS_SEIDEL_VS_JACOBI_M:g} m, the first column).",
        "- fmpy's `simulate_ssp` applies no parameter binding of an archive (SSP's way to set parameters)",
        "  nor its DefaultExperiment: without `parameter_set` it runs the FMUs' defaults (the last row; and",
        "  1 s with no stop given). Export prints the call that gives it the parameters, start, stop and",
        "  step. fmpy's own master then differs from ours: it starts every connection at 0 (it exchanges",
        "  nothing before the first step) and runs Jacobi; export's note quotes "
        f"{CASE1_FMPY_VS_JACOBI_M:g} m (the second column).",
        "- Export also notes two things fmpy gets wrong when a system has them: a false Boolean parameter",
        "  (fmpy sets it true) and a component name that begins another's (fmpy gives both components its",
        "  parameters and fails).",
        "",
        "Written by `scripts/interop_table.py`; `tests/test_interop.py` fails when a figure here is more",
        f"than {NOISE_M} m from a new run.",
        END,
    ]
    return "\n".join(lines)


def committed(text: str) -> str:
    """The block in ``text`` (README), markers included; raises ValueError without one."""
    return readme_block.committed(text, START, END)


def differences(old: str, new: str) -> list[str]:
    """The lines of two blocks whose figures differ by more than :data:`NOISE_M` or whose text differs."""
    return readme_block.differences(old, new, NOISE_M)


def main(argv: list[str]) -> int:
    new = block(measure())
    status = readme_block.write_or_check(README, [(START, END, new)], NOISE_M, "--check" in argv)
    if "--check" not in argv:
        print(new)
    return status


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
