"""The README's tables of measured figures (the paper's cases with the paper's law, the robust and the
integrity controller, the paper law's variants, the robust controller's harder cases, Case 1 with a
failed fluorometer) are what the code gives: ``scripts/readme_tables.py`` runs them and writes the
blocks, and the test below runs them again and compares. The runs are deterministic for the
scenarios' seeds, so the stated noise is the printed rounding: one unit of a figure's last digit."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_stale_figure_is_told_from_the_rounding() -> None:
    """The shared block code (``scripts/readme_block.py``, also the interop table's): a figure may move
    by one unit of its last printed digit; more, another count of figures, or other words fail; a
    README without the markers is an error, not an empty block (fast, no run)."""
    block = _script("readme_block")
    start, end = "<!-- x:start -->", "<!-- x:end -->"
    table = f"{start}\n| Case 1 | 2.24 ppb | 86.6 % | 0.114 / 0.365 m |\n{end}"
    assert block.committed(f"before\n{table}\nafter", start, end) == table
    assert block.replace("before\n", start, end, table) == f"before\n\n{table}\n"
    assert block.replace(f"a\n{table}\nb", start, end, table.replace("2.24", "2.30")).count("2.30") == 1
    assert block.last_digit("0.365") == pytest.approx(0.001) and block.last_digit("86.6") == pytest.approx(
        0.1
    )
    assert block.differences(table, table.replace("2.24", "2.25"), block.last_digit) == []
    assert block.differences(table, table.replace("86.6", "86.5"), block.last_digit) == []
    for stale in ("2.26", "2.0", "2.240 x"):
        assert len(block.differences(table, table.replace("2.24", stale), block.last_digit)) == 1
    assert len(block.differences(table, table.replace("Case 1", "Case 2"), block.last_digit)) == 1
    assert block.differences(table, f"{start}\n{end}", block.last_digit) == ["3 lines committed, 2 measured"]
    with pytest.raises(ValueError):
        block.committed("a README without the block", start, end)


@pytest.fixture(scope="module")
def measured():
    """The script and what its runs give (about 30 runs of Case 1 and Case 2, most of 60 s)."""
    script = _script("readme_tables")
    return script, script.measure()


@pytest.mark.medium
def test_the_readme_tables_are_what_the_runs_give(measured) -> None:
    script, figures = measured
    text = (ROOT / "README.md").read_text()
    stale = []
    for start, end, block in script.blocks(figures):
        stale += script.differences(script.readme_block.committed(text, start, end), block)
    assert not stale, "README's measured tables are stale; run scripts/readme_tables.py\n" + "\n".join(stale)


@pytest.mark.medium
def test_what_the_prose_around_the_tables_says(measured) -> None:
    """The README's words about the tables, which carry no figure, hold for the figures: with the
    paper's law a propeller is at its limit most of the time and the slower command cuts that; the
    robust columns meet issue 14's targets; the robust mode says track metres off the curve, the
    integrity mode never more than 1 m off; the integrity controller isolates each fault of the table
    for good and is nearer the curve than the robust one after it."""
    _, f = measured
    paper, slow = f["paper_case1/paper"], f["variant/slow_command"]
    assert paper["thruster_saturation_fraction"] > 0.5 > slow["thruster_saturation_fraction"]
    for case in ("paper_case1", "paper_case2"):
        robust, integrity = f[f"{case}/robust"], f[f"{case}/integrity"]
        assert robust["mean_distance_to_curve_m"] <= 0.2 and robust["max_distance_to_curve_m"] <= 0.5
        assert robust["rms_mean_reading_error_ppb"] <= 1.0
        assert abs(robust["mean_speed_over_ground_m_s"] - 1.5) <= 0.15
        assert robust["thruster_saturation_fraction"] <= 0.10 and robust["yaw_rate_oscillation_rad_s"] <= 0.05
        assert robust["track_off_m"] > 2.0 and integrity["track_off_m"] <= 1.0
    faults = [name.split("/")[1] for name in f if name.startswith("fault/") and name.endswith("/integrity")]
    assert len(faults) == 7
    for name in faults:
        robust, integrity = f[f"fault/{name}/robust"], f[f"fault/{name}/integrity"]
        assert integrity["isolated_to_the_end"] and integrity["track_off_m"] <= 1.0
        assert integrity["after_isolation_m"][0] <= robust["after_isolation_m"][0] + 0.05
