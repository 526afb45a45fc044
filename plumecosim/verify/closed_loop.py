"""Checks 2 and 3, ``closed_loop`` and ``sampled_loop``: the kinematic loop's eigenvalues and its
largest stable period."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from plumecosim.physics import controller as law
from plumecosim.physics.plume_exact import GaussianPuff, SteadySource
from plumecosim.verify.config import VARIANT_NAMES, VerifyConfig, parameter
from plumecosim.verify.loops import (
    FREE_MODE,
    ClosedLoop,
    continuous_verdict,
    discrete_verdict,
    judge,
    named_modes,
)


def check_closed_loop(config: VerifyConfig, plume: SteadySource | GaussianPuff) -> dict[str, Any]:
    """Check 2: named eigenvalues of the closed-loop Jacobian along the level curve."""
    c0 = law.parameter_vector(config.controller)[0]
    points = plume.level_points(c0, config.n_points, config.time)
    result: dict[str, Any] = {"name": "closed_loop", "variants": {}}
    for variant in config.law_variants:
        loop = ClosedLoop(config, plume, variant)
        per_point, all_ok, worst = [], True, -math.inf
        states, converged_at = loop.operating_points(points, config.time)
        for point, s, converged in zip(points, states, converged_at, strict=True):
            converged = bool(converged)
            _, grad, _ = plume.sample(point[0], point[1], config.time)
            modes = named_modes(loop.jacobian(s, config.time), grad)
            ok, rows = judge(modes, continuous_verdict)
            all_ok &= ok
            worst = max(worst, max(r["re"] for r in rows if r["mode"] != FREE_MODE))
            c, _ = loop.readings(s, config.time)
            nu = float(loop.functions["rhs"](s, c, loop.current, loop.p)[4])
            level_bias = float(plume.sample(s[2], s[3], config.time)[0]) - parameter(loop.p, "c0")
            per_point.append(
                {
                    "point": point.tolist(),
                    "state": s.tolist(),
                    "modes": rows,
                    "passed": ok,
                    "nu": nu,
                    "ur": float(np.linalg.norm(loop.command(s, config.time))),
                    "operating_point_converged": converged,
                    "level_bias_ppb": level_bias,
                }
            )
        nus = [abs(q["nu"]) for q in per_point]
        result["variants"][VARIANT_NAMES[variant]] = {
            "points": per_point,
            "worst_real_part_per_s": worst,
            "passed": bool(all_ok),
            "max_nu_m_per_s": max(nus),
            "nu_saturated": max(nus) > parameter(loop.p, "nu_max"),
            "max_ur_m_per_s": max(q["ur"] for q in per_point),
            "ur_limited": max(q["ur"] for q in per_point) > parameter(loop.p, "ur_max"),
            "operating_points_converged": all(q["operating_point_converged"] for q in per_point),
            "max_abs_level_bias_ppb": max(abs(q["level_bias_ppb"]) for q in per_point),
        }
    result["passed"] = result["variants"].get(VARIANT_NAMES[config.judged_variant], {}).get("passed")
    return result


#: The largest stable period is searched on every ``EDGE_STRIDE``-th point of the curve, by bisection
#: to ``EDGE_TOL`` relative (the verdict at the configured period takes every point).
EDGE_STRIDE, EDGE_TOL = 3, 0.01


def discrete_ok(
    loop: ClosedLoop, states: list[np.ndarray], grads: list[np.ndarray], period: float, t: float
) -> tuple[bool, float]:
    """Whether one sampled period is stable at every state, and the largest judged ``|mu|``."""
    worst, ok = 0.0, True
    starts = np.asarray(states, float)
    solved, _ = loop.operating_points(starts[:, 0:2], t, period, starts, iterations=10)  # the sampled heading
    for s, grad in zip(solved, grads, strict=True):
        point_ok, rows = judge(named_modes(loop.step_jacobian(s, t, period), grad), discrete_verdict)
        ok &= point_ok
        worst = max([worst] + [r["abs"] for r in rows if r["mode"] != FREE_MODE])
    return bool(ok), worst


def check_sampled_loop(config: VerifyConfig, plume: SteadySource | GaussianPuff) -> dict[str, Any]:
    """Check 3: largest stable controller period along the level curve versus the configured one."""
    p0 = config.parameters(0)
    period, k2 = parameter(p0, "control_period"), parameter(p0, "k2")
    points = plume.level_points(parameter(p0, "c0"), config.n_points, config.time)
    result: dict[str, Any] = {
        "name": "sampled_loop",
        "control_period_s": period,
        "variants": {},
        "tracking_bound_2_over_k2_s": 2 / k2 if k2 > 0 else math.inf,
    }
    for variant in config.law_variants:
        loop = ClosedLoop(config, plume, variant)
        states = list(loop.operating_points(points, config.time)[0])
        grads = [plume.sample(pt[0], pt[1], config.time)[1] for pt in points]
        ok_cfg, radius = discrete_ok(loop, states, grads, period, config.time)
        # the edge and the curve on every third point of the verdict's (8 of 24 by default)
        states, grads = states[::EDGE_STRIDE], grads[::EDGE_STRIDE]
        low, high = 1e-4, 10.0
        if not discrete_ok(loop, states, grads, low, config.time)[0]:
            t_max = 0.0
        elif discrete_ok(loop, states, grads, high, config.time)[0]:
            t_max = high
        else:
            while high / low > 1 + EDGE_TOL:
                mid = math.sqrt(low * high)
                low, high = (
                    (mid, high) if discrete_ok(loop, states, grads, mid, config.time)[0] else (low, mid)
                )
            t_max = low
        grid = np.geomspace(period / 20, min(10.0, 20 * period), 13)
        radii = [discrete_ok(loop, states, grads, T, config.time)[1] for T in grid]
        result["variants"][VARIANT_NAMES[variant]] = {
            "stable_at_control_period": ok_cfg,
            "spectral_radius_at_control_period": radius,
            "max_stable_period_s": t_max,
            "margin": t_max / period,
            "passed": ok_cfg,
            "radius_curve": {"period_s": grid.tolist(), "spectral_radius": radii},
        }
    result["passed"] = result["variants"].get(VARIANT_NAMES[config.judged_variant], {}).get("passed")
    return result
