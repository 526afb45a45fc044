"""The sampled closed loop *with the vessel's dynamics*: check 5 of ``plumecosim verify``.

Checks 2 and 3 of :mod:`plumecosim.verify` drive an ideal unicycle (``z_dot`` = the commanded
offset-point velocity). The co-simulation drives the USV FMU: hull inertia and damping, the shaft
lag, the controller's surge/yaw PI and its shaft lead. This module builds one controller period of
that loop from the same casadi expressions the FMUs are generated from
(:func:`plumecosim.symbolic.controller.control_tick` and :func:`plumecosim.symbolic.usv.usv_step`),
linearises it at the steady patrol along the level curve and judges its modes.

State ``s`` (16): ``[z_x, z_y, xhat_x, xhat_y, psi, f_x, f_y]`` as in
:func:`plumecosim.verify.closed_loop_functions`, then the vessel's ``[u, v, r, n_port, n_stbd]``
and the controller's ``[integral_surge, integral_yaw, shaft_model_port, shaft_model_stbd]``.
"""

from __future__ import annotations

import math
from functools import lru_cache

import casadi as ca
import numpy as np

from . import verify
from .symbolic import controller as law
from .symbolic import usv

VESSEL_MODE_NAMES = (
    "surge speed",
    "sway speed",
    "yaw rate",
    "shaft port",
    "shaft starboard",
    "surge integral",
    "yaw integral",
    "shaft model port",
    "shaft model starboard",
)
N_STATES = len(verify.MODE_NAMES) + len(VESSEL_MODE_NAMES)
_SLOW = slice(5, N_STATES)  # the states that settle with the positions frozen: filter, vessel, controller


@lru_cache(maxsize=8)
def vessel_loop_functions(
    offset_x: tuple[float, ...], offset_y: tuple[float, ...], substeps: int
) -> dict[str, ca.Function]:
    """casadi functions of one controller period of the loop with the vessel's dynamics.

    ``step(s, c[4], current[2], p, q) -> s_next``: the Controller FMU's tick on the readings ``c``
    (``p`` its parameter vector), its propeller commands held while the vessel (``q`` the USV's
    parameter vector) takes ``substeps`` RK4 steps of the USV FMU's equations.
    ``step_jac`` its partial Jacobians in ``s`` and ``c``; ``sensors(s, p, q)`` the sensors' world x then y
    and their Jacobian in ``s``.
    """
    s, c = ca.SX.sym("s", N_STATES), ca.SX.sym("c", 4)
    current, p = ca.SX.sym("current", 2), ca.SX.sym("p", len(law.PARAMETER_NAMES))
    q = ca.SX.sym("q", len(usv.PARAMETER_NAMES))
    par = dict(zip(law.PARAMETER_NAMES, ca.vertsplit(p), strict=True))
    z, xhat, psi, filtered = s[0:2], s[2:4], s[4], s[5:7]
    speeds, integral, shaft_model = s[7:12], s[12:14], s[14:16]
    l0, period = par["l0"], par["control_period"]
    origin = z - l0 * ca.vertcat(ca.cos(psi), ca.sin(psi))
    state = ca.vertcat(origin, psi, speeds)
    sx, sy, _, _ = usv.usv_outputs()(state, q, ca.DM(offset_x), ca.DM(offset_y))
    pose, measured_speed = ca.vertcat(origin, psi), ca.vertcat(speeds[0], speeds[2])
    tick = law.control_tick()(
        c, sx, sy, pose, measured_speed, current, xhat, integral, 0, p, ca.vertcat(shaft_model, filtered)
    )
    inputs, h, stepper = ca.vertcat(tick[0], tick[1], current), period / substeps, usv.usv_step()
    for _ in range(substeps):
        state = stepper(state, inputs, q, h)
    z_next = state[0:2] + l0 * ca.vertcat(ca.cos(state[2]), ca.sin(state[2]))
    shaping_next = tick[12]
    s_next = ca.vertcat(z_next, tick[5], state[2], shaping_next[2:4], state[3:8], tick[6], shaping_next[0:2])
    args, names = [s, c, current, p, q], ["s", "c", "current", "p", "q"]
    sensors = ca.vertcat(sx, sy)
    return {
        "step": ca.Function(
            "vessel_step", args, [s_next, tick[0], tick[1]], names, ["s_next", "n_port", "n_stbd"]
        ),
        "step_jac": ca.Function(
            "vessel_step_jac", args, [ca.jacobian(s_next, s), ca.jacobian(s_next, c)], names, ["ds", "dc"]
        ),
        "sensors": ca.Function(
            "vessel_sensors", [s, p, q], [sensors, ca.jacobian(sensors, s)], ["s", "p", "q"], ["xy", "dxy"]
        ),
    }


class VesselLoop:
    """The sampled loop with the vessel's dynamics of one law variant on an exact plume.

    ``vessel`` holds USV parameters by name (the missing ones take :func:`usv.default_parameters`);
    ``max_substep`` (s) is the USV FMU's sub-step bound.
    """

    def __init__(
        self,
        config: verify.VerifyConfig,
        plume,
        variant: int,
        vessel: dict[str, float] | None = None,
        max_substep: float = 0.01,
    ) -> None:
        self.kinematic = verify.ClosedLoop(config, plume, variant)
        self.plume, self.p, self.current = plume, self.kinematic.p, self.kinematic.current
        self.vessel = usv.default_parameters() | dict(vessel or {})
        self.q = usv.parameter_vector(self.vessel)
        self.period = verify._param(self.p, "control_period")
        substeps = usv.substep_count(self.period, max_substep)
        self.functions = vessel_loop_functions(config.sensor_offset_x, config.sensor_offset_y, substeps)
        self.converged = False  # whether the last :meth:`operating_point` converged

    def readings(self, s: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The four true readings, the field gradients at the sensors (4, 2) and the sensors' Jacobian."""
        xy, dxy = (np.asarray(m) for m in self.functions["sensors"](s, self.p, self.q))
        c, grad, _ = self.plume.sample(xy[:4, 0], xy[4:, 0], t)
        return c, grad, dxy

    def step(self, s: np.ndarray, t: float) -> np.ndarray:
        """One controller period from state ``s``."""
        c, _, _ = self.readings(s, t)
        return np.asarray(self.functions["step"](s, c, self.current, self.p, self.q)[0]).ravel()

    def propeller_commands(self, s: np.ndarray, t: float) -> np.ndarray:
        """The tick's two shaft speed commands (rev/s) in state ``s``."""
        c, _, _ = self.readings(s, t)
        out = self.functions["step"](s, c, self.current, self.p, self.q)
        return np.array([float(out[1]), float(out[2])])

    def step_jacobian(self, s: np.ndarray, t: float) -> np.ndarray:
        """Exact Jacobian of :meth:`step` in ``s``: casadi partials and the field's chain rule."""
        c, grad, dxy = self.readings(s, t)
        ds, dc = (np.asarray(m) for m in self.functions["step_jac"](s, c, self.current, self.p, self.q))
        return ds + dc @ (grad[:, 0:1] * dxy[:4] + grad[:, 1:2] * dxy[4:])

    def operating_point(self, point: np.ndarray, t: float, iterations: int = 30) -> np.ndarray:
        """The steady patrol near ``point``: positions, heading and filter from the kinematic loop's
        sampled operating point, then the vessel's speeds, shaft speeds and the controller's
        integrators and shaft models where one period leaves them unchanged with the positions
        frozen (Newton on :meth:`step`). :attr:`converged` tells whether the kinematic point converged and
        this residual fell below 1e-10."""
        kinematic = self.kinematic.operating_point(point, t, self.period)
        kinematic_converged = self.kinematic.converged
        surge = float(np.hypot(kinematic[5], kinematic[6]))
        v = self.vessel
        thrust = (v["damping_x_linear"] + v["damping_x_quadratic"] * surge) * surge
        shaft = math.sqrt(max(thrust, 0.0) / (2 * v["thrust_coeff_forward"]))
        s = np.r_[kinematic, surge, 0.0, 0.0, shaft, shaft, 0.0, 0.0, shaft, shaft]
        frozen = s.copy()
        self.converged = False
        for _ in range(iterations):
            residual = self.step(s, t)[_SLOW] - s[_SLOW]
            if np.max(np.abs(residual)) < 1e-10:
                self.converged = kinematic_converged
                break
            jac = self.step_jacobian(s, t)[_SLOW, _SLOW] - np.eye(N_STATES - 5)
            s[_SLOW] -= np.linalg.lstsq(jac, residual, rcond=None)[0]
            s[:5] = frozen[:5]
        return s


def _stable_everywhere(
    loop: VesselLoop, points: np.ndarray, t: float
) -> tuple[bool, float, list[tuple[str, complex]], bool]:
    """Whether every judged mode is inside the unit circle at every point; the largest judged
    ``|mu|``, the modes at the worst point and whether every operating point converged."""
    ok, worst, worst_modes, converged = True, 0.0, [], True
    for point in points:
        s = loop.operating_point(point, t)
        converged &= loop.converged
        grad = loop.plume.sample(point[0], point[1], t)[1]
        modes = verify.named_modes(loop.step_jacobian(s, t), grad, VESSEL_MODE_NAMES)
        point_ok, rows = verify._judge(modes, verify._discrete_verdict)
        radius = max(r["abs"] for r in rows if r["mode"] != verify.FREE_MODE)
        ok &= point_ok
        if radius >= worst:
            worst, worst_modes = radius, rows
    return bool(ok), worst, worst_modes, bool(converged)


def k2_edge(
    config: verify.VerifyConfig,
    plume,
    variant: int,
    vessel: dict | None,
    points: np.ndarray,
    high: float = 64.0,
) -> float:
    """The largest tracking gain ``k2`` (1/s) up to ``high`` for which the loop stays stable from
    ``k2`` = 0.1 up (bisection, 1 % relative); 0 if 0.1 is already unstable."""
    import dataclasses

    def stable(k2: float) -> bool:
        trial = dataclasses.replace(config, controller={**config.controller, "k2": k2})
        return _stable_everywhere(VesselLoop(trial, plume, variant, vessel), points, config.time)[0]

    low = 0.1
    if not stable(low):
        return 0.0
    if stable(high):
        return high
    while high / low > 1.01:
        mid = math.sqrt(low * high)
        low, high = (mid, high) if stable(mid) else (low, mid)
    return low


def check_vessel_loop(config: verify.VerifyConfig, plume, vessel: dict | None = None) -> dict:
    """Check 5: the sampled loop with the vessel's dynamics, at the configured gains, and its ``k2`` edge."""
    p0 = config.parameters(0)
    points = plume.level_points(verify._param(p0, "c0"), min(config.n_points, 8), config.time)
    result: dict = {"name": "vessel_loop", "variants": {}}
    for variant in config.variants:
        loop = VesselLoop(config, plume, variant, vessel)
        ok, radius, modes, converged = _stable_everywhere(loop, points, config.time)
        result["variants"][verify.VARIANT_NAMES[variant]] = {
            "stable": ok,
            "spectral_radius": radius,
            "modes_at_worst_point": modes,
            "operating_points_converged": converged,
            "k2_edge_per_s": k2_edge(config, plume, variant, vessel, points),
            "passed": ok,
        }
    result["passed"] = result["variants"][verify.VARIANT_NAMES[config.judged_variant]]["passed"]
    return result
