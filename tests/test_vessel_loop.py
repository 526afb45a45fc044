"""verify's check 5: the sampled loop driving the USV's equations (plumecosim.verify.vessel_loop)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from plumecosim.physics import controller as law
from plumecosim.physics.plume_exact import plume_from_dict
from plumecosim.verify import vessel_loop
from plumecosim.verify.config import VerifyConfig, load_config
from plumecosim.verify.loops import FREE_MODE, named_modes

CASE1 = Path(__file__).resolve().parent.parent / "scenarios" / "paper_case1.toml"
U, R, INTEGRALS = 7, 9, slice(12, 14)


@pytest.fixture(scope="module")
def case1() -> tuple[VerifyConfig, object, np.ndarray]:
    """Case 1's loop on the steady plume of its source (the figures below are measured on it; verify
    itself takes the spun-up plume at mid-run)."""
    config = load_config(CASE1)
    kept = ("q", "k", "current", "x_s", "y_s")  # the continuous source's start and quadrature dropped
    steady = {k: v for k, v in config.plume.items() if k in kept} | {"type": "steady_source"}
    config = dataclasses.replace(config, plume=steady, time=0.0)
    plume = plume_from_dict(config.plume)
    return config, plume, plume.level_points(50.0, 8, 0.0)


def _loop(case1, **controller) -> vessel_loop.VesselLoop:
    config, plume, _ = case1
    trial = dataclasses.replace(config, controller={**config.controller, **controller})
    return vessel_loop.VesselLoop(trial, plume, 0)


def test_operating_point_is_the_steady_patrol(case1) -> None:
    """At the operating point the vessel runs straight at the commanded surge |f| with settled
    integrators, crabbing with the current (sway through the water zero): one period leaves every speed
    as it was and moves z by T R(psi) (u, v)."""
    loop = _loop(case1)
    s = loop.operating_point(case1[2][0], 0.0)
    assert loop.converged
    nxt = loop.step(s, 0.0)
    assert np.allclose(nxt[5:16], s[5:16], atol=1e-9)
    assert np.hypot(s[5], s[6]) == pytest.approx(s[U], rel=1e-9)  # surge = |f|
    psi, current = s[4], loop.current
    assert s[U + 1] == pytest.approx(-np.sin(psi) * current[0] + np.cos(psi) * current[1], abs=1e-6)
    rotation = np.array([[np.cos(psi), -np.sin(psi)], [np.sin(psi), np.cos(psi)]])
    assert abs(s[R]) < 1e-9
    assert np.allclose(nxt[0:2] - s[0:2], loop.period * rotation @ s[U : U + 2], rtol=1e-6, atol=1e-9)
    assert np.all(np.abs(loop.propeller_commands(s)) < law.PARAMETERS["n_max"][0])  # not saturated


def test_step_jacobian_matches_finite_differences(case1) -> None:
    """casadi's Jacobian with the field's chain rule against central differences (their error is O(h)
    here, not O(h^2): the damping r|r| and omega|omega| have a second-derivative jump at r = 0)."""
    loop = _loop(case1)
    s = loop.operating_point(case1[2][3], 0.0)
    jac = loop.step_jacobian(s, 0.0)
    h = 1e-7
    numeric = np.column_stack(
        [(loop.step(s + h * e, 0.0) - loop.step(s - h * e, 0.0)) / (2 * h) for e in np.eye(s.size)]
    )
    assert np.allclose(jac, numeric, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize(("k2", "grows"), [(0.5, False), (2.0, True)])
def test_nonlinear_loop_grows_as_the_linear_verdict_says(case1, k2: float, grows: bool) -> None:
    """Step the nonlinear period map from the patrol and from a 0.01 rad/s yaw-rate kick: over 20 s the
    difference grows by about |mu|^200 on the unstable side (1.038 at k2 = 2) and dies out below the edge."""
    loop = _loop(case1, k2=k2)
    s = loop.operating_point(case1[2][0], 0.0)
    grad = loop.plume.sample(*s[0:2], 0.0)[1]
    modes = named_modes(loop.step_jacobian(s, 0.0), grad, vessel_loop.VESSEL_MODE_NAMES)
    judged = [abs(value) for name, value in modes if name != FREE_MODE]
    radius = max(judged)
    assert (radius > 1) == grows
    kicked = s.copy()
    kicked[R] += 1e-2
    late = []
    for n in range(200):
        s, kicked = loop.step(s, 0.0), loop.step(kicked, 0.0)
        if n >= 150:
            late.append(abs(kicked[R] - s[R]))
    if grows:
        assert max(late) > 0.03  # 0.01 * 1.038^150 ~ 2.7 before saturation bounds it
    else:
        assert max(late) < 1e-3


def test_k2_edge_is_the_same_for_every_observer_gain(case1) -> None:
    """The observer is stepped exactly (its normal mode dead-beat): k1 does not move the edge."""
    config, plume, points = case1
    edges = []
    for k1 in (1.0, 12.0):
        trial = dataclasses.replace(config, controller={**config.controller, "k1": k1})
        edges.append(vessel_loop.k2_edge(trial, plume, 0, None, points))
    # equal to the 1 % bisection steps
    assert 0.6 < edges[0] < 0.9 and edges[1] == pytest.approx(edges[0], rel=0.03), edges


def test_a_faster_shaft_raises_the_edge(case1) -> None:
    """The edge comes from the vessel: with a 0.1 s shaft lag instead of the Otter's 1 s (and the
    controller's lag model told so) the paper's k2 = 11 still fails, but the edge moves up."""
    config, plume, points = case1
    base = vessel_loop.k2_edge(config, plume, 0, None, points)
    fast = dataclasses.replace(
        config,
        controller={**config.controller, "propeller_time_constant": 0.1, "propeller_response_time": 0.1},
    )
    assert vessel_loop.k2_edge(fast, plume, 0, {"propeller_time_constant": 0.1}, points) > 1.5 * base


def test_default_sensor_lag_is_the_sensor_fmus(fmus: Path) -> None:
    from plumecosim.runtime.components import fmu_variables

    assert VerifyConfig().sensor_response_time == fmu_variables(fmus / "Sensor.fmu")["response_time"].start
    assert load_config(CASE1).sensor_response_time == 0.1
