"""The stability bound on the gains from ``plumecosim verify``, for study plots.

The bound is check 5's: the controller's sampled loop driving the USV's own equations
(:mod:`plumecosim.vessel_loop`), where the co-simulation's runs start to oscillate. (Check 3's loop,
an ideal unicycle, is stable up to k2 ~ 184 1/s on Case 1: far outside any useful grid.)
:func:`case1_stable_region` outlines the stable region of the paper's Case 1 for ``[plot] bound``
in a study file.
"""

from __future__ import annotations

import dataclasses
from functools import lru_cache
from pathlib import Path

import numpy as np

from . import verify, vessel_loop

CASE1 = Path(__file__).resolve().parent.parent / "scenarios" / "paper_case1.toml"


def k2_edges(scenario: str | Path, k1_values) -> np.ndarray:
    """The largest stable tracking gain ``k2`` (1/s) of check 5 for each observer gain ``k1``."""
    config = verify.load_config(Path(scenario))
    plume = verify.plume_from_dict(config.plume)
    c0 = verify._param(config.parameters(0), "c0")
    points = plume.level_points(c0, 8, config.time)
    edges = []
    for k1 in np.atleast_1d(np.asarray(k1_values, dtype=float)):
        trial = dataclasses.replace(config, controller={**config.controller, "k1": float(k1)})
        edges.append(vessel_loop.k2_edge(trial, plume, trial.judged_variant, trial.vessel, points))
    return np.array(edges)


@lru_cache(maxsize=1)
def case1_stable_region() -> np.ndarray:
    """Outline of Case 1's stable region in the (k1, k2) plane, as (k1, k2) points: below the ``k2``
    edge of the loop with the vessel's dynamics, at k1 = 0.5 to 12 (0.91 1/s, the same for every
    k1: the observer is stepped exactly, its normal mode dead-beat)."""
    k1 = np.array([0.5, 3.0, 6.0, 12.0])
    return np.column_stack([k1, k2_edges(CASE1, k1)])
