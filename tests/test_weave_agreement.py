"""verify's weave verdict against the runs' on ``studies/weave_agreement.toml``: the robust controller
on Case 1 over its guidance gain, noise off and at 0.5 ppb, the vessel's stirring off and on, three
seeds a point (120 runs). Slow."""

import importlib.util
from pathlib import Path

import pytest

from plumecosim.studies.agreement import edges, weave_agreement
from plumecosim.studies.execution import run_study
from plumecosim.studies.study_file import load_study

ROOT = Path(__file__).resolve().parent.parent
STUDY = ROOT / "studies" / "weave_agreement.toml"


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_verify_weave_verdict_agrees_with_the_runs(fmus: Path, tmp_path: Path) -> None:
    """At least 95 % of the 40 points agree, a point not covered by check 5's model counting as a
    disagreement; docs/verify_agreement.md (written by scripts/weave_agreement_table.py) is what this
    run gives, to one unit of each figure's last printed digit."""
    study = load_study(STUDY)
    outcome = run_study(study, tmp_path, progress=False)
    assert outcome.failed == 0 and outcome.timeout == 0, outcome
    result = weave_agreement(study, tmp_path)
    assert len(result["rows"]) == 40
    assert all(row["covered"] for row in result["rows"]), [r["missing"] for r in result["rows"]]
    assert result["agreement"] >= 0.95, [r for r in result["rows"] if not r["agree"]]
    assert len(edges(result)) == 4
    table, block = _script("weave_agreement_table"), _script("readme_block")
    stale = block.differences(table.DOCUMENT.read_text(), table.document(result), block.last_digit)
    assert not stale, "docs/verify_agreement.md is stale (scripts/weave_agreement_table.py): " + str(stale)
