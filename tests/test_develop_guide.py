"""docs/develop.md's how-to "add a model, end to end" works as written: its file blocks are built into
a real FMU and run by ``plumecosim run``, and the result is the integrator's exact solution."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from plumecosim.toolchain.build import build_model

GUIDE = Path(__file__).resolve().parent.parent / "docs" / "develop.md"
SECTION = "## How to: add a model, end to end"


def _file_blocks() -> dict[str, str]:
    """The section's fenced blocks whose first line names a file (``# path`` or ``/* path */``)."""
    text = GUIDE.read_text()
    section = text[text.index(SECTION) :]
    section = section[: section.index("\n## ", len(SECTION))]
    blocks = {}
    for body in re.findall(r"```\w*\n(.*?)```", section, flags=re.S):
        first = body.splitlines()[0]
        named = re.fullmatch(r"(?:#|/\*)\s*(\S+\.\w+)\s*(?:\*/)?", first.strip())
        if named:
            blocks[named.group(1)] = body
    return blocks


def test_the_guide_names_the_model_its_source_and_a_system() -> None:
    assert set(_file_blocks()) == {
        "models/integrator/model.toml",
        "models/integrator/integrator.c",
        "systems/integrate.toml",
    }


@pytest.mark.medium
def test_the_guides_model_builds_and_runs_its_exact_solution(tmp_path: Path) -> None:
    for name, body in _file_blocks().items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(body)
    fmu, rebuilt = build_model(tmp_path / "models" / "integrator", tmp_path / "fmus")
    assert rebuilt and fmu == tmp_path / "fmus" / "Integrator.fmu"
    out = tmp_path / "out"
    command = [sys.executable, "-m", "plumecosim"]
    system = str(tmp_path / "systems" / "integrate.toml")
    for arguments in (["validate", system], ["run", system, "--out", str(out)]):
        done = subprocess.run(command + arguments, capture_output=True, text=True, check=False)
        assert done.returncode == 0, done.stderr
    data = np.genfromtxt(out / "results.csv", delimiter=",", names=True, deletechars="")
    assert data.dtype.names == ("time", "a.x")
    np.testing.assert_allclose(data["a.x"], 1.0 + 0.5 * data["time"], rtol=0, atol=1e-12)
    assert data["time"][-1] == pytest.approx(2.0)


def test_every_check_is_run_and_says_what_its_model_includes() -> None:
    """The guide's steps for a verify check hold for every check: it is in run_verify's table in the
    order of CHECKS, and coverage.MODELS says what its model includes for each kind it judges (the
    paper's law, the robust and the integrity variants; the integrity variant's own check for it)."""
    import inspect

    from plumecosim.verify import coverage, run
    from plumecosim.verify.config import CHECKS, INTEGRITY_CHECKS, ROBUST_CHECKS

    table = re.findall(r'^\s+"(\w+)": lambda', inspect.getsource(run.run_verify), flags=re.M)
    assert tuple(table) == CHECKS
    for name in CHECKS:
        assert {(name, "law"), (name, "robust"), (name, "integrity")} <= set(coverage.MODELS), name
    for name in ROBUST_CHECKS:
        assert {(name, "robust"), (name, "integrity")} <= set(coverage.MODELS), name
    for name in INTEGRITY_CHECKS:
        assert (name, "integrity") in coverage.MODELS, name
    assert set(coverage.MODELS) <= {
        (name, kind) for name in CHECKS + ROBUST_CHECKS for kind in ("law", "robust", "integrity")
    } | {(name, "integrity") for name in INTEGRITY_CHECKS}
