"""Stability bounds from ``plumecosim verify`` for a study's heat maps (``[plot] bound``).

The bounds are check 5's: the controller's sampled loop driving the USV's own equations
(:mod:`plumecosim.verify.vessel_loop`), where the co-simulation's runs start to oscillate. (Check 3's
loop, an ideal unicycle, is stable up to k2 ~ 184 1/s on Case 1: far outside any useful grid.) Each
takes the study (:class:`plumecosim.studies.study_file.Study`; only its ``scenario``, ``overrides``,
``axes`` and ``plot`` are read) and analyses its scenario with its fixed overrides, read as
``plumecosim verify --set`` reads them; the result is an outline of (x, y) points on the plot's axes.

* :func:`k2_edge` -- over (``controller.k1``, ``controller.k2``): the largest stable k2 at each k1.
* :func:`period_edge` -- over (anything, ``controller.control_period``): the largest stable period,
  a horizontal line (it depends on no parameter outside verify's models, e.g. the sensor noise).
* :func:`guidance_gain_edge` -- over ``controller.guidance_gain`` (the robust variant): the largest
  stable gain, check 5's gain-factor edge on the robust loop, as a vertical line.
"""

from __future__ import annotations

import dataclasses
import math
from functools import lru_cache
from pathlib import Path

import numpy as np

from plumecosim.physics.plume_exact import plume_from_dict
from plumecosim.verify import robust_checks, vessel_loop
from plumecosim.verify.config import load_config, parameter


def _setting(scenario: Path, overrides: tuple[str, ...]):
    config = load_config(scenario, overrides)
    plume = plume_from_dict(config.plume)
    points = plume.level_points(parameter(config.parameters(0), "c0"), 8, config.time)
    return config, plume, points


@lru_cache(maxsize=16)
def _k2_edges(scenario: Path, overrides: tuple[str, ...], k1_values: tuple[float, ...]) -> np.ndarray:
    config, plume, points = _setting(scenario, overrides)
    edges = []
    for k1 in k1_values:
        trial = dataclasses.replace(config, controller={**config.controller, "k1": k1})
        edges.append(vessel_loop.k2_edge(trial, plume, trial.judged_variant, trial.vessel, points))
    return np.column_stack([k1_values, edges])


@lru_cache(maxsize=16)
def _period_edge(scenario: Path, overrides: tuple[str, ...]) -> float:
    config, plume, points = _setting(scenario, overrides)
    return vessel_loop.period_edge(config, plume, config.judged_variant, config.vessel, points)


def _axis_values(study, name: str) -> tuple[float, ...]:
    values = study.axes.get(name)
    if not values:
        raise ValueError(f"{study.path}: [plot] bound needs '{name}' among the varied parameters")
    return tuple(sorted(float(v) for v in values))


def k2_edge(study) -> np.ndarray:
    """(k1, largest stable k2) at every ``controller.k1`` of the study (the plot's x axis)."""
    return _k2_edges(study.scenario, tuple(study.overrides), _axis_values(study, "controller.k1"))


def period_edge(study) -> np.ndarray:
    """A horizontal line at the largest stable ``control_period``, across the plot's x axis (drawn a
    span beyond the grid on each side: the plot clips it at its edges)."""
    x = _axis_values(study, study.plot["x"])
    span = (x[-1] - x[0]) or 1.0
    edge = _period_edge(study.scenario, tuple(study.overrides))
    return np.array([[x[0] - span, edge], [x[-1] + span, edge]])


@lru_cache(maxsize=16)
def _guidance_gain_edge(scenario: Path, overrides: tuple[str, ...]) -> float:
    config = load_config(scenario, overrides)
    plume = plume_from_dict(config.plume)
    factor = robust_checks.vessel_loop(config, plume, config.vessel)["gain_factor_edge"]
    gain = parameter(config.parameters(robust_checks.own_variant(config)), "guidance_gain")
    return math.nan if factor is None else factor * gain


def guidance_gain_edge(study) -> np.ndarray:
    """A vertical line at the largest stable ``controller.guidance_gain`` of the robust variant (check
    5's gain-factor edge, :func:`plumecosim.verify.robust_checks.vessel_loop`: inf when every factor it
    tries is stable, nan when none is)."""
    _axis_values(study, "controller.guidance_gain")
    edge = _guidance_gain_edge(study.scenario, tuple(study.overrides))
    return np.array([[edge, 0.0], [edge, 1.0]])
