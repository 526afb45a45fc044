"""Check 4, ``observability``: what the four readings determine, conditioning, biases and noise gains."""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np

from plumecosim.physics import controller as law
from plumecosim.physics.plume_exact import GaussianPuff, SteadySource
from plumecosim.verify.config import VARIANT_NAMES, VerifyConfig
from plumecosim.verify.loops import ClosedLoop


def estimator_gain(offset_x: tuple[float, ...], offset_y: tuple[float, ...], variant: int) -> np.ndarray:
    """The estimator's linear map from the readings to ``[c_hat, grad_x, grad_y, lap]`` (4 x 4), heading 0."""
    c = ca.SX.sym("c", 4)
    c_hat, grad, lap, _, _ = law.estimator()(c, ca.DM(offset_x), ca.DM(offset_y), variant)
    out = ca.vertcat(c_hat, grad, lap)
    return np.asarray(ca.Function("gain", [c], [ca.jacobian(out, c)])(np.zeros(4)))


def quadratic_bias(offset_x: tuple[float, ...], offset_y: tuple[float, ...], variant: int) -> np.ndarray:
    """Estimator error ``[c_hat, grad_x, grad_y, lap]`` per unit ``[H11, H12, H22]`` of a quadratic field.

    The field is ``c = c_r + g.d + d^T H d / 2`` about the sensor centroid (heading 0); the error is
    linear in ``H`` and independent of ``c_r`` and ``g`` (the estimator is exact on linear fields).
    """
    ox, oy = np.asarray(offset_x), np.asarray(offset_y)
    dx, dy = ox - ox.mean(), oy - oy.mean()
    readings = 0.5 * np.stack([dx**2, 2 * dx * dy, dy**2], axis=1)  # column j: field of unit H_j
    bias = estimator_gain(offset_x, offset_y, variant) @ readings
    bias[3] -= np.array([1.0, 0.0, 1.0])
    return bias


def check_observability(config: VerifyConfig, plume: SteadySource | GaussianPuff) -> dict[str, Any]:
    """Check 4: what the four readings determine, conditioning, biases and noise gains."""
    ox, oy = np.asarray(config.sensor_offset_x), np.asarray(config.sensor_offset_y)
    dx, dy = ox - ox.mean(), oy - oy.mean()
    scale = math.sqrt(np.mean(dx**2 + dy**2))
    design = np.stack(
        [
            np.ones(4),
            dx / scale,
            dy / scale,
            0.5 * dx**2 / scale**2,
            dx * dy / scale**2,
            0.5 * dy**2 / scale**2,
        ],
        axis=1,
    )
    _, sing, vt = np.linalg.svd(design)
    rank = int(np.sum(sing > 1e-10 * sing[0]))
    null = vt[rank:].T
    functionals = {
        "c": [1, 0, 0, 0, 0, 0],
        "grad_x": [0, 1, 0, 0, 0, 0],
        "grad_y": [0, 0, 1, 0, 0, 0],
        "H11": [0, 0, 0, 1, 0, 0],
        "H12": [0, 0, 0, 0, 1, 0],
        "H22": [0, 0, 0, 0, 0, 1],
        "lap": [0, 0, 0, 1, 0, 1],
    }
    observable = {
        name: bool(np.linalg.norm(null.T @ np.asarray(f, float)) < 1e-9) for name, f in functionals.items()
    }
    affine = design[:, :3]
    result: dict[str, Any] = {
        "name": "observability",
        "rank": rank,
        "unknowns": 6,
        "observable": observable,
        "condition_affine": float(np.linalg.cond(affine)),
        "layout_scale_m": scale,
        "variants": {},
    }
    c0 = law.parameter_vector(config.controller)[0]
    points = plume.level_points(c0, config.n_points, config.time)
    for variant in config.law_variants:
        gain = estimator_gain(config.sensor_offset_x, config.sensor_offset_y, variant)
        bias = quadratic_bias(config.sensor_offset_x, config.sensor_offset_y, variant)
        noise = config.noise_std * np.linalg.norm(gain, axis=1)
        loop = ClosedLoop(config, plume, variant)
        rhs = loop.functions["rhs"]
        command_gain, sampled_gain, filtered_gain, grad_error = 0.0, 0.0, 0.0, 0.0
        for s in loop.operating_points(points, config.time)[0]:
            c, _ = loop.readings(s, config.time)
            continuous, sampled, filtered = loop.functions["command_jac"](s, c, loop.current, loop.p)
            command_gain = max(command_gain, float(np.linalg.norm(np.asarray(continuous), 2)))
            sampled_gain = max(sampled_gain, float(np.linalg.norm(np.asarray(sampled), 2)))
            filtered_gain = max(filtered_gain, float(np.linalg.norm(np.asarray(filtered), 2)))
            sensors = np.asarray(rhs(s, c, loop.current, loop.p)[2]).ravel()
            centre = np.array([sensors[:4].mean(), sensors[4:].mean()])
            _, g_true, _ = plume.sample(centre[0], centre[1], config.time)
            est = law.estimator()(c, sensors[:4], sensors[4:], variant)
            grad_error = max(
                grad_error,
                float(np.linalg.norm(np.asarray(est[1]).ravel() - g_true) / np.linalg.norm(g_true)),
            )
        result["variants"][VARIANT_NAMES[variant]] = {
            "gain": gain.tolist(),
            "quadratic_bias": {
                "rows": ["c_hat", "grad_x", "grad_y", "lap"],
                "columns": ["H11", "H12", "H22"],
                "matrix": bias.tolist(),
            },
            "noise_std": {
                "c_hat_ppb": noise[0],
                "grad_ppb_per_m": float(np.hypot(noise[1], noise[2])),
                "lap_ppb_per_m2": noise[3],
            },
            "command_noise_m_per_s": command_gain * config.noise_std,
            "command_noise_sampled_m_per_s": sampled_gain * config.noise_std,
            "command_noise_filtered_m_per_s": filtered_gain * config.noise_std,
            "max_relative_gradient_error_on_curve": grad_error,
        }
    result["passed"] = bool(observable["grad_x"] and observable["grad_y"])
    return result
