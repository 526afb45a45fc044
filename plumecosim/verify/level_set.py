"""Check 1, ``level_set``: does each law variant's feed-forward keep the observer point on its level curve?"""

from __future__ import annotations

from typing import Any

import numpy as np

from plumecosim.physics import controller as law
from plumecosim.physics.plume_exact import GaussianPuff, SteadySource
from plumecosim.verify.config import VARIANT_NAMES, VerifyConfig, parameter
from plumecosim.verify.loops import level_set_residual

IDENTITY_TOL = 1e-9  # relative size of a symbolic residual that counts as identically zero


def check_level_set(config: VerifyConfig, plume: SteadySource | GaussianPuff) -> dict[str, Any]:
    """Check 1: level-set consistency of each variant's feed-forward."""
    rng = np.random.default_rng(1)
    points = plume.level_points(law.parameter_vector(config.controller)[0], config.n_points, config.time)
    c, grad, hess = plume.sample(points[:, 0], points[:, 1], config.time)
    lap = np.trace(hess, axis1=1, axis2=2)
    current = np.asarray(plume.current, float)
    result: dict[str, Any] = {"name": "level_set", "variants": {}}
    for variant in config.law_variants:
        p = config.parameters(variant)
        residual = level_set_residual(variant)
        samples = rng.normal(size=(200, 7))
        values = np.array([float(residual(s[0:2], s[2], s[3:5], abs(s[5]), s[6])) for s in samples])
        scale = np.array([np.abs(s[3:5] @ s[0:2]) + abs(s[5] * s[2]) for s in samples])
        advection = np.einsum("ij,ij->i", samples[:, 3:5], samples[:, 0:2])
        identically_zero = bool(np.max(np.abs(values) / scale) < IDENTITY_TOL)
        formula = (
            "0"
            if identically_zero
            else ("-2 v.grad c" if np.max(np.abs(values + 2 * advection) / scale) < IDENTITY_TOL else "other")
        )
        k, v_d, k1, c0 = (parameter(p, n) for n in ("k", "v_d", "k1", "c0"))
        on_curve = np.array(
            [float(residual(g, lp, current, k, v_d)) for g, lp in zip(grad, lap, strict=True)]
        )
        check = c + (
            plume.time_derivative(points[:, 0], points[:, 1], config.time) - (k * lap - grad @ current)
        )
        offset = on_curve / (k1 * np.sum(grad**2, axis=1))
        result["variants"][VARIANT_NAMES[variant]] = {
            "symbolic_residual": formula,
            "max_abs_residual_on_curve_ppb_per_s": float(np.max(np.abs(on_curve))),
            "max_level_offset_ppb": float(np.max(np.abs(offset))),
            "max_level_offset_relative": float(np.max(np.abs(offset)) / c0),
            "pde_consistency_ppb_per_s": float(np.max(np.abs(check - c))),
            "passed": identically_zero,
        }
    result["points"] = points.tolist()
    result["passed"] = result["variants"].get(VARIANT_NAMES[config.judged_variant], {}).get("passed")
    return result
