"""Run `plumecosim verify` on the paper's two cases, with the paper's law, the robust and the integrity
controllers, into docs/verify/<case>-<law>/ (report.md, verify.json, figures), and write
docs/verify_reports.md: each run's verdict per check with what its model omits, and its time.

    .venv/bin/python scripts/verify_reports.py
"""

import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RUNS = [
    ("paper_case1", "paper", []),
    ("paper_case1", "robust", ["--set", "controller=robust"]),
    ("paper_case2", "paper", []),
    ("paper_case2", "robust", ["--set", "controller=robust"]),
    ("paper_case1", "integrity", ["--set", "controller=integrity"]),
    ("paper_case2", "integrity", ["--set", "controller=integrity"]),
]


def main() -> None:
    lines = [
        "# verify on the paper's cases",
        "",
        "Written by `scripts/verify_reports.py` (each report in `docs/verify/<case>-<law>/report.md`).",
        "",
    ]
    for case, law, extra in RUNS:
        out = ROOT / "docs" / "verify" / f"{case}-{law}"
        command = [
            sys.executable,
            "-m",
            "plumecosim",
            "verify",
            str(ROOT / "scenarios" / f"{case}.toml"),
            *extra,
        ]
        command += ["--out", str(out), "-q"]
        start = time.perf_counter()
        done = subprocess.run(command, capture_output=True, text=True)
        elapsed = time.perf_counter() - start
        results = json.loads((out / "verify.json").read_text())
        lines += [
            f"## {case}, {law} law (`plumecosim verify scenarios/{case}.toml {' '.join(extra)}`)",
            "",
            f"Overall **{results['verdict']}** (exit status {done.returncode}; {elapsed:.1f} s wall on this "
            "machine, shared, the first run after a change to the equations compiles them first).",
            "",
        ]
        for name in results["checks"]:
            entry = results[name]
            omits = ", ".join(entry["coverage"]["missing"]) or "nothing"
            lines.append(f"- {name}: **{entry['verdict']}**; its model omits {omits}")
        variants = results["vessel_loop"]["variants"]
        vessel = variants.get("robust") or variants.get("integrity")
        if vessel:
            scan = vessel["weave_scan"]
            lines += [
                "",
                f"Check 5 under the scenario's conditions ({len(scan['seeds'])} seeds): largest gain factor "
                f"that does not weave x{vessel['gain_factor_edge']:.3g}; yaw-rate oscillation by factor: "
                + ", ".join(
                    f"x{f:.3g} {m:.3f}"
                    for f, m in zip(scan["gain_factor"], scan["mean_yaw_rate_oscillation_rad_s"], strict=True)
                )
                + " rad/s.",
            ]
            roa = results["region_of_attraction"]
            lines.append(f"Check 7: {roa['converged']} of {roa['starts']} starts settle.")
        check = results.get("integrity")
        if check:
            lines.append(
                f"Check 8: {len(check['rows'])} copies, {len(check['failures'])} fail: "
                + (
                    "; ".join(
                        f"{r['fault']} on fluorometer {r['channel']} ("
                        + (
                            "never isolated"
                            if r["isolated_after_s"] is None
                            else f"isolated after {r['isolated_after_s']} s"
                        )
                        + ", "
                        f"a wrong one isolated: {'yes' if r['wrong_isolation'] else 'no'}, "
                        f"{r['distance_max_m']:.2f} m at most)"
                        for r in check["failures"]
                    )
                    or "none"
                )
                + "."
            )
        lines.append("")
    (ROOT / "docs" / "verify_reports.md").write_text("\n".join(lines))
    print(ROOT / "docs" / "verify_reports.md")


if __name__ == "__main__":
    main()
