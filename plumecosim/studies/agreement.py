"""Does verify's weave verdict agree with the runs'? (``studies/weave_agreement.toml``)

:func:`weave_agreement` takes a finished study over ``controller.guidance_gain`` of the robust
controller (with any of ``sensor.noise_std`` and ``plume.vessel_mixing`` varied, and ``sensor.seed``
as the replicates) and compares, at every point, the runs' weave verdict with verify's: both are
:func:`plumecosim.physics.signals.weaves` of the mean over the point's seeds of the yaw-rate
oscillation after the scenario's transient, the runs' metric on one side, check 5's loop under the
point's conditions (:func:`plumecosim.verify.robust_checks.weave_scan`, the same seeds) on the other.
A point whose conditions check 5's model does not cover (:mod:`plumecosim.verify.coverage`) counts as
a disagreement. :func:`markdown_table` writes the comparison as a table
(``scripts/weave_agreement_table.py``).
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from plumecosim.physics.signals import WEAVE_TOL, weaves
from plumecosim.schema import Override, as_overrides
from plumecosim.studies.execution import read_manifest
from plumecosim.verify import robust_checks
from plumecosim.verify.config import load_config, parameter
from plumecosim.verify.coverage import coverage

GAIN, SEED = "controller.guidance_gain", "sensor.seed"


def _text(value: Any) -> str:
    return str(value).lower() if isinstance(value, bool) else str(value)


def weave_agreement(study, out_dir: str | Path) -> dict[str, Any]:
    """Per point of ``study`` (run into ``out_dir``): its conditions, the runs' mean yaw-rate oscillation
    and verdict, verify's, whether check 5's model covers the conditions, and whether they agree; with
    the share of points that agree."""
    runs = [r for r in read_manifest(out_dir)["runs"].values() if r.get("status") == "done"]
    groups: dict[tuple, dict[str, Any]] = defaultdict(lambda: {"seeds": [], "yaw": []})
    for run in runs:
        conditions = tuple(sorted((k, v) for k, v in run["parameters"].items() if k not in (GAIN, SEED)))
        group = groups[(conditions, float(run["parameters"][GAIN]))]
        group["seeds"].append(int(run["parameters"].get(SEED, 1)))
        group["yaw"].append(float(run["metrics"]["yaw_rate_oscillation_rad_s"]))
    rows = []
    for conditions in sorted({c for c, _ in groups}):
        overrides = [
            *as_overrides(study.overrides, f"{study.path}: [study] overrides"),
            *(Override(k, v, f"{out_dir}: the point's conditions") for k, v in conditions),
        ]
        config = load_config(study.scenario, overrides)
        cover = coverage("vessel_loop", "robust", config.features)
        gains = sorted(g for c, g in groups if c == conditions)
        seeds = sorted(groups[(conditions, gains[0])]["seeds"])
        seeds = seeds if robust_checks.seeded(config.run) else seeds[:1]  # else the seed changes nothing
        base = parameter(config.parameters(robust_checks.ROBUST), "guidance_gain")
        scan = robust_checks.weave_scan(config, config.vessel, [g / base for g in gains], seeds)
        for k, gain in enumerate(gains):
            runs_yaw = float(np.mean(groups[(conditions, gain)]["yaw"]))
            runs_weave = weaves(groups[(conditions, gain)]["yaw"])
            verify_yaw = scan["mean_yaw_rate_oscillation_rad_s"][k]
            verify_weave = scan["weaves"][k]
            rows.append(
                {
                    **dict(conditions),
                    GAIN: gain,
                    "seeds": seeds,
                    "runs_yaw_rate_oscillation_rad_s": runs_yaw,
                    "runs_weave": runs_weave,
                    "verify_yaw_rate_oscillation_rad_s": verify_yaw,
                    "verify_weave": verify_weave,
                    "covered": cover["covered"],
                    "missing": cover["missing"],
                    "agree": bool(cover["covered"] and runs_weave == verify_weave),
                }
            )
    agreement = float(np.mean([r["agree"] for r in rows])) if rows else 0.0
    return {"rows": rows, "agreement": agreement, "weave_tolerance_rad_s": WEAVE_TOL}


def edges(result: dict[str, Any]) -> list[dict[str, Any]]:
    """Per set of conditions, the runs' and verify's edge on the grid: the largest gain below the first
    that weaves (None when the smallest weaves)."""
    out = []
    keys = sorted(
        {tuple((k, r[k]) for k in r if k.startswith(("sensor.", "plume."))) for r in result["rows"]}
    )
    for key in keys:
        rows = sorted((r for r in result["rows"] if all(r[k] == v for k, v in key)), key=lambda r: r[GAIN])
        entry = dict(key)
        for side in ("runs", "verify"):
            first = next((i for i, r in enumerate(rows) if r[f"{side}_weave"]), None)
            entry[side] = (
                None
                if first == 0
                else (rows[-1][GAIN] if first is None else (rows[first - 1][GAIN], rows[first][GAIN]))
            )
        out.append(entry)
    return out


def markdown_table(result: dict[str, Any]) -> str:
    """The comparison as a markdown table, one row per point, and the agreement."""
    rows = result["rows"]
    conditions = [k for k in rows[0] if k.startswith(("sensor.", "plume."))] if rows else []
    head = [
        *conditions,
        "guidance_gain",
        "runs: yaw osc. (rad/s)",
        "verify",
        "runs weave",
        "verify weaves",
        "agree",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [_text(r[k]) for k in conditions] + [
            f"{r[GAIN]:g}",
            f"{r['runs_yaw_rate_oscillation_rad_s']:.4f}",
            f"{r['verify_yaw_rate_oscillation_rad_s']:.4f}",
            "yes" if r["runs_weave"] else "no",
            "yes" if r["verify_weave"] else "no",
            "yes" if r["agree"] else ("NOT COVERED" if not r["covered"] else "**no**"),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    agree = sum(r["agree"] for r in rows)
    lines += ["", f"Agreement: {agree} of {len(rows)} points ({100 * result['agreement']:.1f} %)."]
    return "\n".join(lines) + "\n"
