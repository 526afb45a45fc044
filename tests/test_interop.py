"""Case 1's export in libcosim and in fmpy against our runs: the README's generated block
(``scripts/interop_table.py``) and export's notes quote what these runs give."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from plumecosim.cli import main
from plumecosim.paths import SCENARIOS_DIR
from plumecosim.runtime.master import FixedStepMaster
from plumecosim.runtime.ssp import CASE1_FMPY_VS_JACOBI_M, CASE1_GAUSS_SEIDEL_VS_JACOBI_M
from plumecosim.runtime.system import apply_overrides, load_system

pytest.importorskip("libcosimpy")
ROOT = Path(__file__).resolve().parent.parent


def _script():
    spec = importlib.util.spec_from_file_location("interop_table", ROOT / "scripts" / "interop_table.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def measured():
    script = _script()
    return script, script.measure()


def test_a_stale_figure_is_told_from_the_rounding():
    """The check reads the figures of each line: a move within NOISE_M passes, beyond it or in the text
    fails (fast, no run)."""
    script = _script()
    figures = {run: {ref: (1.234, 2.5) for ref in script.REFERENCES} for run in script.RUNS}
    block = script.block(figures)
    assert script.committed(f"before\n{block}\nafter") == block
    assert script.differences(block, block) == []
    near = block.replace("1.23 m / 2.50 m", "1.234 m / 2.504 m", 1)
    assert script.differences(block, near) == []
    moved = block.replace("1.23 m / 2.50 m", "1.24 m / 2.50 m", 1)
    assert len(script.differences(block, moved)) == 1
    assert len(script.differences(block, block.replace("fmpy's own master", "fmpy's master"))) == 1
    with pytest.raises(ValueError):
        script.committed("a README without the block")


# ~6 s of runs (ours twice, libcosim, fmpy twice), more under load
@pytest.mark.medium
def test_the_readme_block_is_what_the_runs_give(measured):
    script, figures = measured
    committed = script.committed((ROOT / "README.md").read_text())
    differences = script.differences(committed, script.block(figures))
    assert not differences, "README's interop block is stale; run scripts/interop_table.py\n" + "\n".join(
        differences
    )


@pytest.mark.medium
def test_the_figures_export_quotes_and_the_bounds(measured):
    _, figures = measured
    # export's notes quote these to 0.1 m
    assert round(figures["ours_gs"]["ours_jacobi"][0], 1) == CASE1_GAUSS_SEIDEL_VS_JACOBI_M
    assert round(figures["fmpy"]["ours_jacobi"][0], 1) == CASE1_FMPY_VS_JACOBI_M
    # libcosim ignores our scheme annotation and runs Jacobi: our Jacobi run to its clock's rounding
    assert figures["libcosim"]["ours_jacobi"][1] < 1e-9
    assert figures["libcosim"]["ours_gs"][0] > 1.0
    # fmpy given the parameters is nearer our runs than fmpy without them (which runs the defaults)
    assert figures["fmpy"]["libcosim"][1] < 0.5 * figures["fmpy_defaults"]["libcosim"][1]


@pytest.mark.medium
def test_fmpy_runs_a_false_boolean_parameter_as_true_and_export_says_so(tmp_path, capsys):
    """fmpy's set_value compares a Boolean's text with 0.0, so ``false`` is set true: the export of
    ``vessel_mixing = false`` runs in fmpy as the export of ``true`` does, and export notes it."""
    rows = {}
    for value in ("true", "false"):
        ssp = tmp_path / f"{value}.ssp"
        assert (
            main(["export", "paper_case1", "--set", f"plume.vessel_mixing={value}", "--ssp", str(ssp)]) == 0
        )
        captured = capsys.readouterr()
        note = (
            "plumecosim: note: fmpy sets a Boolean parameter of a parameter set to true whatever its value "
            "(it compares the text with 0.0): plume.vessel_mixing = false runs as true in fmpy"
        )
        assert (note in captured.err.splitlines()) == (value == "false")
        scope: dict = {}
        exec(captured.out.splitlines()[1].partition(": ")[2], scope)
        rows[value] = scope["rows"]
    for name in ("usv.x", "usv.y"):
        np.testing.assert_array_equal(rows["false"][name], rows["true"][name], err_msg=name)
    # while the parameter matters: our runs of the two differ
    system = load_system(SCENARIOS_DIR / "paper_case1.toml")
    ours = {
        value: FixedStepMaster(apply_overrides(system, [f"plume.vessel_mixing={value}"])).run()
        for value in ("true", "false")
    }
    assert abs(ours["true"]["usv.x"][-1] - ours["false"]["usv.x"][-1]) > 0.01
