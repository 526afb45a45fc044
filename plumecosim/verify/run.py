"""Run the checks of verify on a config: the five of the paper's law variants, and for a vessel-aware
variant (robust or integrity) the same five from its own loops plus convergence and the region of
attraction, and for the integrity variant its sensor integrity."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from plumecosim.physics import controller as law
from plumecosim.physics.plume_exact import plume_from_dict
from plumecosim.runtime import json_output
from plumecosim.verify import coverage, integrity_check, iss, robust_checks
from plumecosim.verify.closed_loop import check_closed_loop, check_sampled_loop
from plumecosim.verify.config import CHECKS, INTEGRITY_CHECKS, ROBUST_CHECKS, VARIANT_NAMES, VerifyConfig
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

    ``progress(line)`` is called before each check (``"check 2/5: closed_loop ..."``) and with each
    check's verdict and what its model omits (:func:`plumecosim.verify.coverage.verdict_line`).

    Returns
    -------
    dict
        One entry per check of :data:`CHECKS` with its figures, ``passed``, its ``coverage`` and
        ``verdict`` (PASS, FAIL, NOT COVERED); plus ``passed`` (all checks), the overall ``verdict``,
        the ``failed`` and ``not_covered`` checks, the scenario's ``features`` and the inputs
        (:func:`plumecosim.verify.coverage.judge`).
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
    robust = config.vessel_variant is not None
    own = ROBUST_CHECKS + (INTEGRITY_CHECKS if config.vessel_variant == 3 else ())
    total = len(checks) + (len(own) if robust else 0)
    for number, (name, check) in enumerate(checks.items(), start=1):
        if progress is not None:
            progress(f"check {number}/{total}: {name} ...")
        results[name] = check()
        if progress is not None and not robust:
            progress(
                f"check {number}/{total}: "
                + coverage.verdict_line(name, coverage.judged(name, results[name], config))
            )
    names = CHECKS
    if robust:
        if progress is not None:
            progress(
                f"checks {len(checks) + 1}-{total}/{total}: the {VARIANT_NAMES[config.vessel_variant]} "
                "variant's loops, " + ", ".join(own) + " ..."
            )
        _add_robust(config, plume, results)
        names = CHECKS + own
    results["checks"] = list(names)
    results["passed"] = all(results[n]["passed"] for n in names)
    coverage.judge(results, config)
    if progress is not None and robust:
        for number, name in enumerate(names, start=1):
            progress(f"check {number}/{total}: " + coverage.verdict_line(name, results[name]))
    results = jsonable(results)
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        files = plot_report(results, out)
        (out / "report.md").write_text(markdown_report(results, files))
        (out / "verify.json").write_text(json_output.dumps(results, indent=1))
    return results


def _add_robust(config: VerifyConfig, plume, results: dict[str, Any]) -> None:
    """The vessel-aware variant's entries of the five checks, and its own checks."""
    variant = config.vessel_variant
    c0 = law.parameter_vector({**config.controller, "law_variant": variant})[law.PARAMETER_NAMES.index("c0")]
    points = plume.level_points(c0, min(config.n_points, 8), config.time)
    name = VARIANT_NAMES[variant]
    results["level_set"]["variants"][name] = robust_checks.level_set(config, plume, points)
    results["closed_loop"]["variants"][name] = robust_checks.closed_loop(config, plume, points)
    results["sampled_loop"]["variants"][name] = robust_checks.sampled_loop(config, plume, points)
    vessel = robust_checks.vessel_loop(config, plume, config.vessel)
    loop, patrol = vessel.pop("_loop"), vessel.pop("_patrol")
    results["vessel_loop"]["variants"][name] = vessel
    results["observability"]["variants"][name] = robust_checks.observability(
        config, loop, patrol, config.noise_std
    )
    results["convergence"] = iss.certificate(
        config,
        plume,
        patrol_distance=float(vessel.get("patrol_distance_max_m", 0.0)),
        direction_std=float(results["observability"]["variants"][name]["estimate_std"]["direction_rad"]),
    )
    results["region_of_attraction"] = robust_checks.region_of_attraction(config, config.vessel)
    if variant == 3:
        results["integrity"] = integrity_check.check(config, config.vessel)
    judged = VARIANT_NAMES[config.judged_variant]
    for check in CHECKS:
        entry = results[check]["variants"].get(judged)
        if entry is not None and "passed" in entry and check != "observability":
            results[check]["passed"] = entry["passed"]
    if config.judged_variant == variant:
        results["observability"]["passed"] = results["observability"]["variants"][name]["passed"]
