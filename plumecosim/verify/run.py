"""Run the five checks of verify on a config."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from plumecosim.physics import controller as law
from plumecosim.physics.plume_exact import plume_from_dict
from plumecosim.runtime import json_output
from plumecosim.verify.closed_loop import check_closed_loop, check_sampled_loop
from plumecosim.verify.config import CHECKS, VerifyConfig
from plumecosim.verify.level_set import check_level_set
from plumecosim.verify.observability import check_observability
from plumecosim.verify.report import jsonable, markdown_report, plot_report
from plumecosim.verify.vessel_loop import check_vessel_loop


def run_verify(
    config: VerifyConfig | dict[str, Any],
    out_dir: str | Path | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run the five checks; write ``report.md``, ``verify.json`` and PNGs into ``out_dir`` if given.

    ``progress(line)`` is called before each check (``"check 2/5: closed_loop"``).

    Returns
    -------
    dict
        One entry per check of :data:`CHECKS` with its figures and ``passed``; plus ``passed`` (all
        checks) and the inputs.
    """
    if not isinstance(config, VerifyConfig):
        config = VerifyConfig.from_dict(config)
    plume = plume_from_dict(config.plume)
    results: dict[str, Any] = {
        "plume": config.plume,
        "controller": law.default_parameters() | config.controller,
    }
    checks = {
        "level_set": lambda: check_level_set(config, plume),
        "closed_loop": lambda: check_closed_loop(config, plume),
        "sampled_loop": lambda: check_sampled_loop(config, plume),
        "observability": lambda: check_observability(config, plume),
        "vessel_loop": lambda: check_vessel_loop(config, plume, config.vessel),
    }
    for number, (name, check) in enumerate(checks.items(), start=1):
        if progress is not None:
            progress(f"check {number}/{len(checks)}: {name}")
        results[name] = check()
    results["passed"] = all(results[n]["passed"] for n in CHECKS)
    results = jsonable(results)
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        files = plot_report(results, out)
        (out / "report.md").write_text(markdown_report(results, files))
        (out / "verify.json").write_text(json_output.dumps(results, indent=1))
    return results
