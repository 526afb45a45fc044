"""Write docs/verify_agreement.md: verify's weave verdict against the runs' on
studies/weave_agreement.toml (runs the study into OUT, or reuses a finished one there).

    .venv/bin/python scripts/weave_agreement_table.py [OUT]

``tests/test_weave_agreement.py`` runs the same study and compares its :func:`document` with the
committed file (``readme_block.differences``: one unit of each figure's last printed digit).
"""

import sys
from pathlib import Path
from typing import Any

from plumecosim.studies.agreement import edges, markdown_table, weave_agreement
from plumecosim.studies.execution import run_study
from plumecosim.studies.study_file import load_study

ROOT = Path(__file__).resolve().parent.parent
DOCUMENT = ROOT / "docs" / "verify_agreement.md"


def document(result: dict[str, Any]) -> str:
    """docs/verify_agreement.md's text for a study's :func:`weave_agreement` result."""
    text = [
        "# verify's weave verdict against the runs",
        "",
        "Written by `scripts/weave_agreement_table.py` from `studies/weave_agreement.toml` (the robust "
        "controller on Case 1, three seeds a point; a point weaves when the mean over its seeds of the "
        f"yaw-rate oscillation after 20 s is beyond {result['weave_tolerance_rad_s']} rad/s, on both sides).",
        "",
        markdown_table(result),
        "Edges on the grid (the largest gain that does not weave, and the first that does):",
        "",
    ]
    for entry in edges(result):
        conditions = ", ".join(f"{k} = {v}" for k, v in entry.items() if k not in ("runs", "verify"))
        text.append(f"- {conditions}: runs {entry['runs']}, verify {entry['verify']}")
    return "\n".join(text) + "\n"


def main() -> None:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "runs" / "weave_agreement"
    study = load_study(ROOT / "studies" / "weave_agreement.toml")
    run_study(study, out, progress=True)
    result = weave_agreement(study, out)
    DOCUMENT.write_text(document(result))
    print(f"{DOCUMENT}: agreement {100 * result['agreement']:.1f} %")


if __name__ == "__main__":
    main()
