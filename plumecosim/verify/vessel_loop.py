"""The sampled closed loop *with the vessel's dynamics*: check 5 of ``plumecosim verify``.

Checks 2 and 3 of :mod:`plumecosim.verify` drive an ideal unicycle (``z_dot`` = the commanded
offset-point velocity). The co-simulation drives the USV FMU: hull inertia and damping, the shaft
lag, the controller's surge/yaw PI and its shaft lead. This module builds one controller period of
that loop from the same casadi expressions the FMUs are generated from
(:func:`plumecosim.physics.controller.control_tick` and :func:`plumecosim.physics.usv.usv_step`),
linearises it at the steady patrol along the level curve and judges its modes.

State ``s`` (20): ``[z_x, z_y, xhat_x, xhat_y, psi, f_x, f_y]`` as in
:func:`plumecosim.closed_loop_functions`, then the vessel's ``[u, v, r, n_port, n_stbd]``,
the controller's ``[integral_surge, integral_yaw, shaft_model_port, shaft_model_stbd]`` and the four
fluorometer readings (the Sensor FMU's first-order response lag, sampled at the tick).
"""

from __future__ import annotations

import dataclasses
import math
from functools import lru_cache

import casadi as ca
import numpy as np

from plumecosim.physics import controller as law
from plumecosim.physics import usv
from plumecosim.verify.compiled import compiled
from plumecosim.verify.config import VARIANT_NAMES, VerifyConfig, parameter
from plumecosim.verify.loops import FREE_MODE, MODE_NAMES, ClosedLoop, discrete_verdict, judge, named_modes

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
    "reading 1",
    "reading 2",
    "reading 3",
    "reading 4",
)
N_STATES = len(MODE_NAMES) + len(VESSEL_MODE_NAMES)
COMPILED_SUBSTEPS = 10  # a 0.1 s controller period at the USV FMU's 0.01 s sub-step
_CORE = slice(0, N_STATES - 4)  # what casadi steps; the readings follow the field (numerically)
_READINGS = slice(N_STATES - 4, N_STATES)
_SLOW = slice(5, N_STATES - 4)  # what settles with the positions frozen: filter, vessel, controller


@lru_cache(maxsize=8)
def vessel_loop_functions(
    offset_x: tuple[float, ...], offset_y: tuple[float, ...], substeps: int, compile: bool = True
) -> dict[str, ca.Function]:
    """casadi functions of one controller period of the loop with the vessel's dynamics.

    ``step(s, current[2], p, q) -> (core_next[16], n_port, n_stbd)``: the Controller FMU's tick on the
    readings held in ``s`` (``p`` its parameter vector), its propeller commands held while the vessel
    (``q`` the USV's parameter vector) takes ``substeps`` RK4 steps of the USV FMU's equations; every
    state but the readings, which follow the field (:meth:`VesselLoop.step`). ``step_jac`` the
    Jacobian of ``core_next`` in ``s``; ``sensors(s, p, q)`` the sensors' world x then y and their
    Jacobian in ``s``.
    """
    s = ca.SX.sym("s", N_STATES)
    current, p = ca.SX.sym("current", 2), ca.SX.sym("p", len(law.PARAMETER_NAMES))
    q = ca.SX.sym("q", len(usv.PARAMETER_NAMES))
    par = dict(zip(law.PARAMETER_NAMES, ca.vertsplit(p), strict=True))
    z, xhat, psi, filtered = s[0:2], s[2:4], s[4], s[5:7]
    speeds, integral, shaft_model, readings = s[7:12], s[12:14], s[14:16], s[_READINGS]
    l0, period = par["l0"], par["control_period"]
    origin = z - l0 * ca.vertcat(ca.cos(psi), ca.sin(psi))
    state = ca.vertcat(origin, psi, speeds)
    sx, sy, _, _ = usv.usv_outputs()(state, q, ca.DM(offset_x), ca.DM(offset_y))
    pose, measured_speed = ca.vertcat(origin, psi), ca.vertcat(speeds[0], speeds[2])
    shaping = ca.vertcat(shaft_model, filtered)
    tick = law.control_tick()(readings, sx, sy, pose, measured_speed, current, xhat, integral, 0, p, shaping)
    inputs, h, stepper = ca.vertcat(tick[0], tick[1], current), period / substeps, usv.usv_step()
    for _ in range(substeps):
        state = stepper(state, inputs, q, h)
    z_next = state[0:2] + l0 * ca.vertcat(ca.cos(state[2]), ca.sin(state[2]))
    shaping_next = tick[12]
    core = ca.vertcat(z_next, tick[5], state[2], shaping_next[2:4], state[3:8], tick[6], shaping_next[0:2])
    args, names = [s, current, p, q], ["s", "current", "p", "q"]
    sensors = ca.vertcat(sx, sy)
    functions = {
        "step": ca.Function(
            "vessel_step", args, [core, tick[0], tick[1]], names, ["core_next", "n_port", "n_stbd"]
        ),
        "step_jac": ca.Function("vessel_step_jac", args, [ca.jacobian(core, s)], names, ["ds"]),
        "sensors": ca.Function(
            "vessel_sensors", [s, p, q], [sensors, ca.jacobian(sensors, s)], ["s", "p", "q"], ["xy", "dxy"]
        ),
    }
    return {name: compiled(f) if compile else f for name, f in functions.items()}


class VesselLoop:
    """The sampled loop with the vessel's dynamics of one law variant on an exact plume.

    ``vessel`` holds USV parameters by name (the missing ones take :func:`usv.default_parameters`);
    ``max_substep`` (s) is the USV FMU's sub-step bound. The readings lag the field by the
    config's ``sensor_response_time``, advanced exactly over the period with the concentration at
    the period's end held (as the Sensor FMU does over each macro step, after the vessel has moved).
    """

    def __init__(
        self,
        config: VerifyConfig,
        plume,
        variant: int,
        vessel: dict[str, float] | None = None,
        max_substep: float = 0.01,
    ) -> None:
        self.kinematic = ClosedLoop(config, plume, variant)
        self.plume, self.p, self.current = plume, self.kinematic.p, self.kinematic.current
        self.vessel = usv.default_parameters() | dict(vessel or {})
        self.q = usv.parameter_vector(self.vessel)
        self.period = parameter(self.p, "control_period")
        self.decay = (
            math.exp(-self.period / config.sensor_response_time) if config.sensor_response_time > 0 else 0.0
        )
        substeps = usv.substep_count(self.period, max_substep)
        # compiled at the usual sub-step count (a 0.1 s period); other periods (check 5's period edge)
        # in casadi's virtual machine rather than a compilation each
        self.functions = vessel_loop_functions(
            config.sensor_offset_x, config.sensor_offset_y, substeps, substeps == COMPILED_SUBSTEPS
        )
        self.converged = False  # whether the last :meth:`operating_point` converged

    def field(self, s: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The true concentrations at the sensors in state ``s`` (4,) and their Jacobian in ``s`` (4, 20)."""
        xy, dxy = (np.asarray(m) for m in self.functions["sensors"](s, self.p, self.q))
        c, grad, _ = self.plume.sample(xy[:4, 0], xy[4:, 0], t)
        return c, grad[:, 0:1] * dxy[:4] + grad[:, 1:2] * dxy[4:]

    def _core(self, s: np.ndarray) -> np.ndarray:
        out = self.functions["step"](s, self.current, self.p, self.q)
        return np.r_[np.asarray(out[0]).ravel(), s[_READINGS]]

    def step(self, s: np.ndarray, t: float) -> np.ndarray:
        """One controller period from state ``s``."""
        nxt = self._core(s)
        c, _ = self.field(nxt, t)
        nxt[_READINGS] = c + (s[_READINGS] - c) * self.decay
        return nxt

    def propeller_commands(self, s: np.ndarray) -> np.ndarray:
        """The tick's two shaft speed commands (rev/s) in state ``s``."""
        out = self.functions["step"](s, self.current, self.p, self.q)
        return np.array([float(out[1]), float(out[2])])

    def step_jacobian(self, s: np.ndarray, t: float) -> np.ndarray:
        """Exact Jacobian of :meth:`step` in ``s``: casadi's, and the field's chain rule for the readings."""
        jac = np.zeros((N_STATES, N_STATES))
        jac[_CORE] = np.asarray(self.functions["step_jac"](s, self.current, self.p, self.q))
        _, dfield = self.field(self._core(s), t)
        jac[_READINGS] = (1 - self.decay) * dfield @ jac
        jac[_READINGS, _READINGS] += self.decay * np.eye(4)
        return jac

    def operating_point(
        self, point: np.ndarray, t: float, iterations: int = 30, kinematic: tuple | None = None
    ) -> np.ndarray:
        """The steady patrol near ``point``: positions, heading and filter from the kinematic loop's
        sampled operating point (or ``kinematic``, its state and whether it converged, solved before),
        the readings at the field's values there, then the vessel's speeds, shaft speeds and the
        controller's integrators and shaft models where one period leaves them unchanged with the
        positions frozen (Newton on :meth:`step`). :attr:`converged` tells whether the kinematic point
        converged and this residual fell below 1e-10."""
        if kinematic is None:
            kinematic = (self.kinematic.operating_point(point, t, self.period), self.kinematic.converged)
        kinematic, kinematic_converged = kinematic
        surge = float(np.hypot(kinematic[5], kinematic[6]))
        v = self.vessel
        thrust = (v["damping_x_linear"] + v["damping_x_quadratic"] * surge) * surge
        shaft = math.sqrt(max(thrust, 0.0) / (2 * v["thrust_coeff_forward"]))
        s = np.r_[kinematic, surge, 0.0, 0.0, shaft, shaft, 0.0, 0.0, shaft, shaft, np.zeros(4)]
        s[_READINGS] = self.field(s, t)[0]
        self.converged = False
        for _ in range(iterations):
            residual = self._core(s)[_SLOW] - s[_SLOW]
            if np.max(np.abs(residual)) < 1e-10:
                self.converged = kinematic_converged
                break
            jac = self.step_jacobian(s, t)[_SLOW, _SLOW] - np.eye(_SLOW.stop - _SLOW.start)
            s[_SLOW] -= np.linalg.lstsq(jac, residual, rcond=None)[0]
        return s


def _stable_everywhere(
    loop: VesselLoop, points: np.ndarray, t: float
) -> tuple[bool, float, list[tuple[str, complex]], bool]:
    """Whether every judged mode is inside the unit circle at every point; the largest judged
    ``|mu|``, the modes at the worst point and whether every operating point converged."""
    ok, worst, worst_modes, converged = True, 0.0, [], True
    kinematic, kinematic_converged = loop.kinematic.operating_points(points, t, loop.period)
    for point, start, start_converged in zip(points, kinematic, kinematic_converged, strict=True):
        s = loop.operating_point(point, t, kinematic=(start, bool(start_converged)))
        converged &= loop.converged
        grad = loop.plume.sample(point[0], point[1], t)[1]
        modes = named_modes(loop.step_jacobian(s, t), grad, VESSEL_MODE_NAMES)
        point_ok, rows = judge(modes, discrete_verdict)
        radius = max(r["abs"] for r in rows if r["mode"] != FREE_MODE)
        ok &= point_ok
        if radius >= worst:
            worst, worst_modes = radius, rows
    return bool(ok), worst, worst_modes, bool(converged)


def radius_curve(
    config: VerifyConfig, plume, variant: int, vessel: dict | None, points: np.ndarray, k2_values
) -> list[float]:
    """The largest judged ``|mu|`` along the curve for each tracking gain of ``k2_values``."""
    radii = []
    for k2 in k2_values:
        trial = dataclasses.replace(config, controller={**config.controller, "k2": float(k2)})
        radii.append(_stable_everywhere(VesselLoop(trial, plume, variant, vessel), points, config.time)[1])
    return radii


def parameter_edge(
    config: VerifyConfig,
    plume,
    variant: int,
    vessel: dict | None,
    points: np.ndarray,
    name: str,
    low: float,
    high: float,
) -> float:
    """The largest value of controller parameter ``name`` up to ``high`` for which the loop stays stable
    from ``low`` up (bisection, 1 % relative); 0 if ``low`` is already unstable."""

    def stable(value: float) -> bool:
        trial = dataclasses.replace(config, controller={**config.controller, name: value})
        return _stable_everywhere(VesselLoop(trial, plume, variant, vessel), points, config.time)[0]

    if not stable(low):
        return 0.0
    if stable(high):
        return high
    while high / low > 1.01:
        mid = math.sqrt(low * high)
        low, high = (mid, high) if stable(mid) else (low, mid)
    return low


def k2_edge(
    config: VerifyConfig,
    plume,
    variant: int,
    vessel: dict | None,
    points: np.ndarray,
    high: float = 64.0,
) -> float:
    """The largest stable tracking gain ``k2`` (1/s), searched from 0.1 to ``high``."""
    return parameter_edge(config, plume, variant, vessel, points, "k2", 0.1, high)


def period_edge(
    config: VerifyConfig,
    plume,
    variant: int,
    vessel: dict | None,
    points: np.ndarray,
    high: float = 1.5,
) -> float:
    """The largest stable controller period (s), searched from 0.02 s to ``high``."""
    return parameter_edge(config, plume, variant, vessel, points, "control_period", 0.02, high)


def check_vessel_loop(config: VerifyConfig, plume, vessel: dict | None = None) -> dict:
    """Check 5: the sampled loop with the vessel's dynamics at the configured gains, its ``k2`` edge at
    the configured period and its period edge at the configured gains (both ``None`` where the
    operating points did not converge: the printed law has no settled point to linearise at)."""
    p0 = config.parameters(0)
    points = plume.level_points(parameter(p0, "c0"), min(config.n_points, 8), config.time)
    result: dict = {"name": "vessel_loop", "variants": {}}
    for variant in config.law_variants:
        loop = VesselLoop(config, plume, variant, vessel)
        ok, radius, modes, converged = _stable_everywhere(loop, points, config.time)
        edges = converged and variant == config.judged_variant
        k2 = parameter(config.parameters(variant), "k2")
        k2_grid = np.geomspace(0.1, max(4.0 * k2, 2.0), 13) if edges else np.array([])
        result["variants"][VARIANT_NAMES[variant]] = {
            "stable": ok,
            "spectral_radius": radius,
            "modes_at_worst_point": modes,
            "operating_points_converged": converged,
            "k2_edge_per_s": k2_edge(config, plume, variant, vessel, points) if edges else None,
            "max_stable_period_s": period_edge(config, plume, variant, vessel, points) if edges else None,
            "radius_curve": {
                "k2_per_s": k2_grid.tolist(),
                "spectral_radius": radius_curve(config, plume, variant, vessel, points, k2_grid),
            },
            "passed": ok,
        }
    result["passed"] = result["variants"].get(VARIANT_NAMES[config.judged_variant], {}).get("passed")
    return result
