"""The sampled-loop stability bound on the gains, from :mod:`plumecosim.verify`, for study plots.

``k2_bound(scenario, k1)`` is the largest tracking gain ``k2`` for which the controller's sampled
loop (at the scenario's controller period, along its c0 curve of the exact plume, command filter
included: :func:`plumecosim.verify.closed_loop_functions`) stays stable,
for each observer gain ``k1``; ``k1_bound(scenario, k2)`` the largest observer gain.
:func:`case1_stable_region` outlines the stable region of the paper's Case 1 for ``[plot] bound``
in a study file.
"""

from __future__ import annotations

import dataclasses
from functools import lru_cache
from pathlib import Path

import numpy as np

from . import verify

CASE1 = Path(__file__).resolve().parent.parent / "scenarios" / "paper_case1.toml"


def _stable(config: verify.VerifyConfig, k1: float, k2: float) -> bool:
    trial = dataclasses.replace(config, controller={**config.controller, "k1": k1, "k2": k2})
    plume = verify.plume_from_dict(trial.plume)
    variant = trial.judged_variant
    loop = verify.ClosedLoop(trial, plume, variant)
    p = trial.parameters(variant)
    period = verify._param(p, "control_period")
    points = plume.level_points(verify._param(p, "c0"), trial.n_points, trial.time)
    states = [loop.operating_point(pt, trial.time) for pt in points]
    grads = [plume.sample(pt[0], pt[1], trial.time)[1] for pt in points]
    return verify._discrete_ok(loop, states, grads, period, trial.time)[0]


def k2_bound(
    scenario: str | Path, k1_values, grid=(1.0, 2.0, 4.0, 8.0, 12.0, 16.0, 24.0, 40.0), iterations: int = 7
) -> np.ndarray:
    """Largest stable ``k2`` for each ``k1``: the upper edge of the first stable range of ``grid``,
    refined by bisection (NaN if no grid value is stable, the last grid value if all above are)."""
    config = verify.load_config(Path(scenario))
    config = dataclasses.replace(config, n_points=8)
    bounds = []
    for k1 in np.atleast_1d(np.asarray(k1_values, dtype=float)):
        stable = [_stable(config, k1, k2) for k2 in grid]
        if not any(stable):
            bounds.append(np.nan)
            continue
        first = stable.index(True)
        after = [i for i in range(first, len(grid)) if not stable[i]]
        if not after:
            bounds.append(grid[-1])
            continue
        low, high = grid[after[0] - 1], grid[after[0]]
        for _ in range(iterations):
            mid = 0.5 * (low + high)
            low, high = (mid, high) if _stable(config, k1, mid) else (low, mid)
        bounds.append(low)
    return np.array(bounds)


def k1_bound(
    scenario: str | Path, k2: float, low: float = 0.5, high: float = 40.0, iterations: int = 7
) -> float:
    """Largest stable ``k1`` at a given ``k2`` (bisection; NaN if ``low`` is unstable)."""
    config = dataclasses.replace(verify.load_config(Path(scenario)), n_points=8)
    if not _stable(config, low, k2):
        return float("nan")
    if _stable(config, high, k2):
        return high
    for _ in range(iterations):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if _stable(config, mid, k2) else (low, mid)
    return low


@lru_cache(maxsize=1)
def case1_stable_region() -> np.ndarray:
    """Outline of Case 1's sampled-loop stable region in the (k1, k2) plane, as (k1, k2) points.

    The loop is the one the Controller FMU runs: with its command filter (0.5 s), the |u_r| limit
    and the nu/omega clips (inactive at the operating points). The region is a corner: k2 below the
    tracking-mode bound (about 190 1/s: the filter's pole pair, not the 2/T = 20 1/s of an unfiltered
    hold), k1 below the observer bound, measured at the paper's k2 = 11 up to 40 (the observer is
    stepped exactly: no k1 edge was found below that).
    """
    k1_edge = k1_bound(CASE1, 11.0)
    k1 = np.array([0.0, 0.5 * k1_edge, 0.95 * k1_edge])
    k2 = k2_bound(CASE1, np.maximum(k1, 0.5), grid=(1.0, 4.0, 16.0, 64.0, 256.0), iterations=5)
    return np.array([*zip(k1, k2, strict=True), (k1_edge, k2[-1]), (k1_edge, 0.0)])
