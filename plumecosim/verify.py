"""``plumecosim verify``: does the level-curve controller converge, before anyone tunes it on the water?

Five checks, each from the casadi expressions of :mod:`plumecosim.symbolic.controller` (the
same ones the Controller FMU is generated from) and an exact plume solution:

1. ``level_set`` -- d/dt c(xhat(t), t) along each law variant's feed-forward, symbolically (the
   PDE substituted for ``c_t``; identity tested at random points) and on the plume along the
   ``c0`` level curve, with the level offset it leaves against the observer gain.
2. ``closed_loop`` -- Jacobian of the kinematic closed loop (offset point ``z``, observer point
   ``xhat``, heading ``psi``, the controller's command filter state ``f``; unicycle vessel, estimator
   fed by the four true readings; the ``|u_r|`` limit and the ``nu``/``omega`` clips in the
   expressions, with whether they are active at the operating points) at points along the level
   curve; eigenvalues named (tracking error normal/tangential, observer normal/tangential, heading,
   command filter normal/tangential) and judged.
3. ``sampled_loop`` -- the same loop as the Controller FMU runs it, sampled at the controller
   period (``control_tick`` with its filter, commands held, observer and vessel stepped exactly):
   largest stable period versus the configured one.
4. ``observability`` -- which of c, grad c, the Hessian and the Laplacian the four readings
   determine, conditioning, bias on quadratic fields, noise gain to gradient and command.
5. ``vessel_loop`` -- the sampled loop of check 3 driving the USV's own equations instead of a
   unicycle (hull, shaft lag, the controller's PI and shaft lead) on readings through the
   fluorometers' lag (:mod:`plumecosim.vessel_loop`), judged at the configured gains, with its
   largest stable ``k2`` and controller period.

Public API: :class:`VerifyConfig`, :func:`run_verify`, :func:`add_arguments`, :func:`main`, and
the exact plumes :class:`SteadySource`, :class:`GaussianPuff` with :func:`plume_from_dict`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from scipy import optimize, special

from plumecosim.symbolic import controller as law
from plumecosim.symbolic import usv

MODE_NAMES = (
    "tracking error (normal)",
    "tracking error (tangential)",
    "observer (normal)",
    "observer (tangential)",
    "heading",
    "command filter (normal)",
    "command filter (tangential)",
)
VARIANT_NAMES = {0: "derived", 1: "printed"}
CHECKS = ("level_set", "closed_loop", "sampled_loop", "observability", "vessel_loop")
_NEUTRAL = 1e-9  # |Re lambda| (1/s) or ||mu| - 1| within which a mode counts as neutral
FREE_MODE = "observer (tangential)"  # the position along the curve: free by design, not judged
_IDENTITY_TOL = 1e-9  # relative size of a symbolic residual that counts as identically zero


# --------------------------------------------------------------------------------------- plumes
@dataclass(frozen=True)
class SteadySource:
    """Steady continuous point source in a uniform current, ``c = q/(2 pi k) exp(a.d) K0(|a| r)``.

    ``a = v/(2k)``, ``d = x - x_s``, ``r = |d|``; ``q`` in ppb.m2/s (depth-integrated rate per metre of
    depth), ``k`` in m2/s, ``current`` in m/s (ENU). Solves ``v.grad c = k lap c`` for ``r > 0``.
    """

    q: float
    k: float
    current: tuple[float, float]
    x_s: float = 0.0
    y_s: float = 0.0

    def sample(
        self, x: np.ndarray, y: np.ndarray, t: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(c, grad[..., 2], hessian[..., 2, 2])`` at points ``(x, y)``; ``t`` is ignored."""
        a = np.asarray(self.current, float) / (2 * self.k)
        kappa = float(np.hypot(*a))
        d = np.stack([np.asarray(x, float) - self.x_s, np.asarray(y, float) - self.y_s], axis=-1)
        r = np.linalg.norm(d, axis=-1)
        amp = self.q / (2 * math.pi * self.k) * np.exp(d @ a)
        if kappa == 0:
            raise ValueError("plume.current: a steady source needs a non-zero current (K0 of 0 diverges)")
        k0, k1 = special.k0(kappa * r), special.k1(kappa * r)
        f, f1 = k0, -kappa * k1
        f2 = kappa**2 * (k0 + k1 / (kappa * r))
        unit = d / r[..., None]
        grad_f = f1[..., None] * unit
        outer = unit[..., :, None] * unit[..., None, :]
        eye = np.eye(2)
        hess_f = f2[..., None, None] * outer + (f1 / r)[..., None, None] * (eye - outer)
        c = amp * f
        grad = amp[..., None] * (a * f[..., None] + grad_f)
        aa = np.outer(a, a)
        cross = a[:, None] * grad_f[..., None, :] + grad_f[..., :, None] * a[None, :]
        hess = amp[..., None, None] * (aa * f[..., None, None] + cross + hess_f)
        return c, grad, hess

    def time_derivative(self, x: np.ndarray, y: np.ndarray, t: float = 0.0) -> np.ndarray:
        """``c_t`` (zero: the field is steady)."""
        return np.zeros(np.shape(x))

    def level_points(self, c0: float, n: int, t: float = 0.0) -> np.ndarray:
        """``n`` points of the ``c0`` level curve, one per ray from the source, shape ``(n, 2)``."""
        points = []
        for theta in np.linspace(0, 2 * math.pi, n, endpoint=False):
            direction = np.array([math.cos(theta), math.sin(theta)])

            def excess(r: float, direction: np.ndarray = direction) -> float:
                p = np.array([self.x_s, self.y_s]) + r * direction
                return float(self.sample(p[0], p[1])[0]) - c0

            r_hi = 1.0
            while excess(r_hi) > 0:
                r_hi *= 2
                if r_hi > 1e6:
                    raise ValueError(f"plume: level c0 = {c0} ppb not reached within 1e6 m of the source")
            if excess(1e-6) < 0:
                raise ValueError(f"plume: level c0 = {c0} ppb is above the field next to the source")
            r0 = optimize.brentq(excess, 1e-6, r_hi, xtol=1e-13, rtol=1e-14)
            points.append(np.array([self.x_s, self.y_s]) + r0 * direction)
        return np.array(points)


@dataclass(frozen=True)
class GaussianPuff:
    """Instantaneous release of ``mass`` (ppb.m2) at ``t_release`` in a uniform current.

    ``c = M/(4 pi k tau) exp(-|d - v tau|^2 / (4 k tau))``, ``tau = t - t_release``.
    """

    mass: float
    k: float
    current: tuple[float, float]
    x_s: float = 0.0
    y_s: float = 0.0
    t_release: float = 0.0

    def _parts(self, x: np.ndarray, y: np.ndarray, t: float) -> tuple[float, np.ndarray]:
        tau = t - self.t_release
        if tau <= 0:
            raise ValueError(f"plume: puff evaluated at t = {t} s, before its release at {self.t_release} s")
        v = np.asarray(self.current, float)
        w = np.stack(
            [np.asarray(x, float) - self.x_s - v[0] * tau, np.asarray(y, float) - self.y_s - v[1] * tau],
            axis=-1,
        )
        return tau, w

    def sample(self, x: np.ndarray, y: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(c, grad[..., 2], hessian[..., 2, 2])`` at points ``(x, y)`` and time ``t``."""
        tau, w = self._parts(x, y, t)
        s = 2 * self.k * tau
        c = self.mass / (4 * math.pi * self.k * tau) * np.exp(-np.sum(w**2, axis=-1) / (2 * s))
        grad = -c[..., None] * w / s
        hess = c[..., None, None] * (w[..., :, None] * w[..., None, :] / s**2 - np.eye(2) / s)
        return c, grad, hess

    def time_derivative(self, x: np.ndarray, y: np.ndarray, t: float) -> np.ndarray:
        """``c_t = k lap c - v.grad c`` (the PDE, which the puff solves exactly)."""
        _, grad, hess = self.sample(x, y, t)
        return self.k * np.trace(hess, axis1=-2, axis2=-1) - grad @ np.asarray(self.current, float)

    def level_points(self, c0: float, n: int, t: float) -> np.ndarray:
        """``n`` points of the ``c0`` level circle at time ``t``, shape ``(n, 2)``."""
        tau = t - self.t_release
        peak = self.mass / (4 * math.pi * self.k * tau)
        if not 0 < c0 < peak:
            raise ValueError(
                f"plume: level c0 = {c0} ppb must be below the puff's peak {peak:.4g} ppb at t = {t} s"
            )
        radius = math.sqrt(4 * self.k * tau * math.log(peak / c0))
        centre = np.array([self.x_s, self.y_s]) + np.asarray(self.current, float) * tau
        theta = np.linspace(0, 2 * math.pi, n, endpoint=False)
        return centre + radius * np.stack([np.cos(theta), np.sin(theta)], axis=-1)


def plume_from_dict(data: dict[str, Any]) -> SteadySource | GaussianPuff:
    """Build an exact plume from ``{"type": "steady_source"|"puff", ...}`` (keys as the class fields).

    Raises
    ------
    ValueError
        On an unknown type or key, naming it.
    """
    kinds = {"steady_source": SteadySource, "puff": GaussianPuff}
    data = dict(data)
    kind = data.pop("type", None)
    if kind not in kinds:
        raise ValueError(f"plume.type '{kind}' is not one of {list(kinds)}")
    cls = kinds[kind]
    known = set(cls.__dataclass_fields__)
    unknown = set(data) - known
    if unknown:
        raise ValueError(f"plume: unknown key(s) {sorted(unknown)} for type '{kind}'; known: {sorted(known)}")
    if "current" in data:
        data["current"] = tuple(float(v) for v in data["current"])
    return cls(**data)


# --------------------------------------------------------------------------------------- config
@dataclass
class VerifyConfig:
    """What to verify: controller parameters, sensor layout, exact plume, sampling of the curve.

    ``controller`` holds controller parameters by name (:data:`plumecosim.symbolic.controller.PARAMETERS`;
    the missing ones take their defaults); ``sensor_offset_x``/``_y`` are body-frame offsets (m,
    x forward, y to port) from the vessel origin; ``time`` (s) is when a time-varying plume is
    analysed; ``noise_std`` (ppb) the per-sensor noise for the noise gains; ``variants`` the law
    variants to report (0 derived, 1 printed); each check's ``passed`` is that of the configured
    ``controller["law_variant"]`` (:attr:`judged_variant`); ``vessel`` holds USV parameters by name
    (:data:`plumecosim.symbolic.usv.PARAMETER_NAMES`; the missing ones take their defaults) and
    ``sensor_response_time`` (s) the fluorometers' first-order lag, for check 5.
    """

    controller: dict[str, float] = field(default_factory=dict)
    sensor_offset_x: tuple[float, ...] = usv.DEFAULT_SENSOR_OFFSET_X
    sensor_offset_y: tuple[float, ...] = usv.DEFAULT_SENSOR_OFFSET_Y
    plume: dict[str, Any] = field(
        default_factory=lambda: {"type": "steady_source", "q": 500.0, "k": 1.2, "current": (0.1, 0.05)}
    )
    n_points: int = 24
    time: float = 0.0
    noise_std: float = 0.1
    variants: tuple[int, ...] = (0, 1)
    vessel: dict[str, float] = field(default_factory=dict)
    sensor_response_time: float = 0.1  # s, the Sensor FMU's default (tests check they agree)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> VerifyConfig:
        """Build and check a config from a plain mapping (e.g. a scenario file's ``[verify]`` table).

        Raises
        ------
        ValueError
            On an unknown key or a bad value, naming the key and what was expected.
        """
        known = set(cls.__dataclass_fields__)
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"verify: unknown key(s) {sorted(unknown)}; known: {sorted(known)}")
        config = cls(**data)
        config.sensor_offset_x = tuple(float(v) for v in config.sensor_offset_x)
        config.sensor_offset_y = tuple(float(v) for v in config.sensor_offset_y)
        config.variants = tuple(int(v) for v in config.variants)
        if len(config.sensor_offset_x) != 4 or len(config.sensor_offset_y) != 4:
            raise ValueError("verify.sensor_offset_x / sensor_offset_y: expected 4 values each")
        if not isinstance(config.n_points, int) or config.n_points < 3:
            raise ValueError(f"verify.n_points = {config.n_points!r}: expected an integer >= 3")
        if any(v not in VARIANT_NAMES for v in config.variants):
            raise ValueError(f"verify.variants = {config.variants}: expected values in {list(VARIANT_NAMES)}")
        if not (isinstance(config.sensor_response_time, (int, float)) and config.sensor_response_time >= 0):
            raise ValueError(
                f"verify.sensor_response_time = {config.sensor_response_time!r}: expected a number >= 0 (s)"
            )
        if not config.noise_std >= 0:
            raise ValueError(f"verify.noise_std = {config.noise_std}: expected a non-negative number (ppb)")
        law.parameter_vector(config.controller)  # raises on an unknown controller parameter
        unknown_vessel = set(config.vessel) - set(usv.PARAMETER_NAMES)
        if unknown_vessel:
            raise ValueError(
                f"verify.vessel: unknown USV parameter(s) {sorted(unknown_vessel)}; "
                f"known: {list(usv.PARAMETER_NAMES)}"
            )
        if config.judged_variant not in VARIANT_NAMES:
            raise ValueError(f"verify.controller.law_variant = {config.judged_variant}: expected 0 or 1")
        if config.judged_variant not in config.variants:
            config.variants = (*config.variants, config.judged_variant)
        plume_from_dict(config.plume)
        return config

    @property
    def judged_variant(self) -> int:
        """The variant the configured controller runs (``controller["law_variant"]``, default 0): the
        verdicts are its; the other variant is reported for comparison."""
        return int(self.controller.get("law_variant", 0))

    def parameters(self, variant: int) -> np.ndarray:
        """Controller parameter vector with ``law_variant`` set to ``variant``."""
        return np.array(law.parameter_vector({**self.controller, "law_variant": variant}))


def _param(p: np.ndarray, name: str) -> float:
    return float(p[law.PARAMETER_NAMES.index(name)])


# ------------------------------------------------------------------------------ symbolic pieces
def level_set_residual(variant: int) -> ca.Function:
    """``(grad[2], lap, current[2], k, v_d) -> c_t + grad.ff`` with ``c_t = k lap - v.grad`` (the PDE).

    Zero for a law whose feed-forward ``ff`` keeps a point on its level curve.
    """
    grad, lap, current = ca.SX.sym("grad", 2), ca.SX.sym("lap"), ca.SX.sym("current", 2)
    k, v_d = ca.SX.sym("k"), ca.SX.sym("v_d")
    p = ca.SX(law.parameter_vector({"law_variant": variant}))
    p[law.PARAMETER_NAMES.index("k")] = k
    p[law.PARAMETER_NAMES.index("v_d")] = v_d
    zeros = ca.SX.zeros(2, 1)
    ff = law.level_law()(grad, lap, 0, zeros, zeros, ca.SX.zeros(3, 1), current, p)[4]
    residual = k * lap - ca.dot(current, grad) + ca.dot(grad, ff)
    return ca.Function(
        "level_set_residual",
        [grad, lap, current, k, v_d],
        [ca.simplify(residual)],
        ["grad", "lap", "current", "k", "v_d"],
        ["residual"],
    )


def closed_loop_functions(offset_x: tuple[float, ...], offset_y: tuple[float, ...]) -> dict[str, ca.Function]:
    """casadi functions of the kinematic closed loop, state ``s = [z_x, z_y, xhat_x, xhat_y, psi, f_x, f_y]``.

    ``f`` is the controller's command filter state (the filtered, ``|u_r|``-limited ``u_r``; it lives in
    the Controller FMU): ``f_dot = (lim(u_r) - f)/command_filter_time`` and the vessel is driven by
    ``(nu, omega) = C^-1 f``, so ``z_dot = f``. With ``command_filter_time`` = 0 (no filter) the vessel is
    driven by ``lim(u_r)`` and ``f`` is a passive copy relaxing at ``1/control_period``.

    ``rhs(s, c[4], current[2], p) -> (s_dot, s_dot_ideal, sensors[8], u_r[2], nu, omega)``:
    ``s_dot`` with a unicycle vessel, ``s_dot_ideal`` with ``z_dot = u_r`` (no limit, no filter);
    ``sensors`` = world x then y of the four sensors. ``jac`` gives the partial Jacobians of ``s_dot``
    in ``s`` and ``c`` and of ``sensors`` in ``s``. ``step(s, c, current, p)`` is one controller period
    (``p``'s ``control_period``) of ``control_tick`` -- limit, filter and ``nu``/``omega`` clips
    included -- with its ``(nu_ref, omega_ref)`` held and the vessel stepped exactly; ``step_jac`` its
    partial Jacobians; ``sampled_command(s, c, current, p)`` the tick's ``u_r`` and its limited value
    (the filter's fixed point).
    """
    s, c = ca.SX.sym("s", 7), ca.SX.sym("c", 4)
    current, p = ca.SX.sym("current", 2), ca.SX.sym("p", len(law.PARAMETER_NAMES))
    par = dict(zip(law.PARAMETER_NAMES, ca.vertsplit(p), strict=True))
    z, xhat, psi, filtered = s[0:2], s[2:4], s[4], s[5:7]
    cos, sin, l0 = ca.cos(psi), ca.sin(psi), par["l0"]
    origin = z - l0 * ca.vertcat(cos, sin)
    ox, oy = ca.DM(offset_x), ca.DM(offset_y)
    sx, sy = origin[0] + cos * ox - sin * oy, origin[1] + sin * ox + cos * oy
    c_hat, grad, lap, centre, _ = law.estimator()(c, sx, sy, par["law_variant"])
    pose = ca.vertcat(origin, psi)
    xhat_dot, u_r, _, omega_law, _ = law.level_law()(grad, lap, c_hat, centre, xhat, pose, current, p)
    u_limited = law.limit_norm(u_r, par["ur_max"])
    tau, period = par["command_filter_time"], par["control_period"]
    has_filter = tau > 0
    drive = ca.if_else(has_filter, filtered, u_limited)
    nu, omega = law.shape_command()(drive, psi, p)
    f_dot = (u_limited - filtered) / ca.if_else(has_filter, tau, period)
    z_dot = ca.vertcat(cos * nu - l0 * sin * omega, sin * nu + l0 * cos * omega)
    s_dot = ca.vertcat(z_dot, xhat_dot, omega, f_dot)
    s_dot_ideal = ca.vertcat(u_r, xhat_dot, omega_law, f_dot)
    sensors = ca.vertcat(sx, sy)
    zeros = ca.DM.zeros(2, 1)
    shaping = ca.vertcat(zeros, filtered)  # shaft models (do not enter nu_ref, omega_ref), filter state
    tick = law.control_tick()(c, sx, sy, pose, zeros, current, xhat, zeros, 0, p, shaping)
    nu_held, omega_held, xhat_next, filter_next = tick[2], tick[3], tick[5], tick[12][2:4]
    half = omega_held * period / 2
    small = ca.fabs(half) < 1e-6
    sinc = ca.if_else(small, 1 - half**2 / 6, ca.sin(half) / ca.if_else(small, 1, half))
    origin_next = origin + nu_held * period * sinc * ca.vertcat(ca.cos(psi + half), ca.sin(psi + half))
    psi_next = psi + omega_held * period
    z_next = origin_next + l0 * ca.vertcat(ca.cos(psi_next), ca.sin(psi_next))
    s_next = ca.vertcat(z_next, xhat_next, psi_next, filter_next)
    filter_gain = -ca.expm1(-period / ca.fmax(tau, 1e-12))
    args, names = [s, c, current, p], ["s", "c", "current", "p"]
    return {
        "rhs": ca.Function(
            "rhs",
            args,
            [s_dot, s_dot_ideal, sensors, u_r, nu, omega],
            names,
            ["s_dot", "s_dot_ideal", "sensors", "u_r", "nu", "omega"],
        ),
        "jac": ca.Function(
            "closed_loop_jac",
            args,
            [ca.jacobian(s_dot, s), ca.jacobian(s_dot, c), ca.jacobian(sensors, s)],
            names,
            ["ds", "dc", "dsensors"],
        ),
        "command_jac": ca.Function(
            "command_jac",
            args,
            [ca.jacobian(u_r, c), ca.jacobian(tick[11], c), filter_gain * ca.jacobian(tick[11], c)],
            names,
            ["continuous", "sampled", "filtered"],
        ),
        "sampled_command": ca.Function(
            "sampled_command",
            args,
            [tick[11], law.limit_norm(tick[11], par["ur_max"])],
            names,
            ["u_r", "u_limited"],
        ),
        "step": ca.Function("step", args, [s_next], names, ["s_next"]),
        "step_jac": ca.Function(
            "step_jac", args, [ca.jacobian(s_next, s), ca.jacobian(s_next, c)], names, ["ds", "dc"]
        ),
    }


class ClosedLoop:
    """The kinematic closed loop of one law variant on an exact plume (numeric helper).

    Parameters
    ----------
    config
        The verification config (sensor layout, controller parameters).
    plume
        An exact plume with ``sample(x, y, t)``.
    variant
        0 derived, 1 printed.
    """

    def __init__(self, config: VerifyConfig, plume: SteadySource | GaussianPuff, variant: int) -> None:
        self.plume, self.p = plume, config.parameters(variant)
        self.current = np.asarray(plume.current, float)
        self.functions = closed_loop_functions(config.sensor_offset_x, config.sensor_offset_y)
        self.converged = False  # whether the last :meth:`operating_point` converged
        self.estimator = law.estimator()

    def readings(self, s: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The four true readings and the field gradients at the sensors, shapes (4,), (4, 2)."""
        sensors = np.asarray(self.functions["rhs"](s, np.zeros(4), self.current, self.p)[2]).ravel()
        c, grad, _ = self.plume.sample(sensors[:4], sensors[4:], t)
        return c, grad

    def rhs(self, s: np.ndarray, t: float, ideal: bool = False) -> np.ndarray:
        """``s_dot`` (unicycle vessel) or, with ``ideal``, ``z_dot = u_r``."""
        c, _ = self.readings(s, t)
        out = self.functions["rhs"](s, c, self.current, self.p)
        return np.asarray(out[1] if ideal else out[0]).ravel()

    def jacobian(self, s: np.ndarray, t: float) -> np.ndarray:
        """Exact Jacobian of :meth:`rhs` (unicycle) in ``s``: casadi partials and the field's chain rule."""
        c, grad = self.readings(s, t)
        ds, dc, dsensors = (np.asarray(m) for m in self.functions["jac"](s, c, self.current, self.p))
        dreadings = grad[:, 0:1] * dsensors[:4] + grad[:, 1:2] * dsensors[4:]
        return ds + dc @ dreadings

    def step_jacobian(self, s: np.ndarray, t: float, period: float) -> np.ndarray:
        """Jacobian of one sampled controller period in ``s``."""
        c, grad = self.readings(s, t)
        p = self.p.copy()
        p[law.PARAMETER_NAMES.index("control_period")] = period
        dsensors = np.asarray(self.functions["jac"](s, c, self.current, p)[2])
        ds, dc = (np.asarray(m) for m in self.functions["step_jac"](s, c, self.current, p))
        return ds + dc @ (grad[:, 0:1] * dsensors[:4] + grad[:, 1:2] * dsensors[4:])

    def level_error(self, s: np.ndarray, t: float) -> float:
        """The observer's level error ``c_hat + grad.(xhat - x_r) - c0`` (ppb) in state ``s``."""
        c, _ = self.readings(s, t)
        sensors = np.asarray(self.functions["rhs"](s, c, self.current, self.p)[2]).ravel()
        c_hat, grad, _, centre, _ = self.estimator(c, sensors[:4], sensors[4:], _param(self.p, "law_variant"))
        centre, grad = np.asarray(centre).ravel(), np.asarray(grad).ravel()
        return float(c_hat) + float(grad @ (s[2:4] - centre)) - _param(self.p, "c0")

    def operating_point(
        self,
        point: np.ndarray,
        t: float,
        period: float | None = None,
        start: np.ndarray | None = None,
        iterations: int = 50,
    ) -> np.ndarray:
        """Where the loop settles near ``point``: ``z = xhat`` on the curve's normal through ``point``
        with zero observer level error, heading along the limited ``u_r`` (``omega = 0``) and the command
        filter at its fixed point ``lim(u_r)``; ``u_r`` of the continuous law, or with ``period`` of the
        sampled tick. ``start`` (a state) is a first guess; by default the curve's tangent at ``point``.

        The offset is solved first (Newton, heading held), then the heading set along the new
        ``lim(u_r)``: with the level error zeroed first, ``u_r`` is the feed-forward's, whose direction
        changes slowly with the heading (updating the heading from ``u_r`` at a non-zero level error
        instead, a step of gain ``k1 |grad|^2``, does not converge for large ``k1``).

        :attr:`converged` tells whether the point was found to 1e-9 ppb and 1e-10 rad in ``iterations``;
        if not (the printed law, whose vessel chases a point ``l0`` behind ``z``, has no settled point)
        the last iterate is returned.
        """
        _, grad, _ = self.plume.sample(point[0], point[1], t)
        normal = grad / np.linalg.norm(grad)
        sign = -1.0 if _param(self.p, "law_variant") < 0.5 else 1.0  # derived: A^T g, printed: A g
        s = np.array([*point, *point, math.atan2(sign * normal[0], -sign * normal[1]), 0.0, 0.0])
        if start is not None:
            s = np.array(start, float)
        shift = np.r_[normal, normal, 0.0, 0.0, 0.0] * 1e-6
        for _ in range(iterations):
            for _ in range(3):
                error = self.level_error(s, t)
                slope = (self.level_error(s + shift, t) - error) / 1e-6
                s[0:4] -= error / slope * np.r_[normal, normal]
            s[5:7] = self.limited_command(s, t, period)
            turn = math.remainder(math.atan2(s[6], s[5]) - s[4], 2 * math.pi)
            s[4] += turn
            self.converged = abs(turn) < 1e-10 and abs(self.level_error(s, t)) < 1e-9
            if self.converged:
                break
        s[5:7] = self.limited_command(s, t, period)
        return s

    def command(self, s: np.ndarray, t: float, period: float | None = None) -> np.ndarray:
        """The law's ``u_r`` in state ``s`` (continuous, or with ``period`` as the sampled tick makes it)."""
        c, _ = self.readings(s, t)
        if period is None:
            return np.asarray(self.functions["rhs"](s, c, self.current, self.p)[3]).ravel()
        p = self.p.copy()
        p[law.PARAMETER_NAMES.index("control_period")] = period
        return np.asarray(self.functions["sampled_command"](s, c, self.current, p)[0]).ravel()

    def limited_command(self, s: np.ndarray, t: float, period: float | None = None) -> np.ndarray:
        """:meth:`command` limited to ``|u_r| <= ur_max`` along its direction (the filter's input)."""
        u_r = self.command(s, t, period)
        norm, limit = float(np.linalg.norm(u_r)), _param(self.p, "ur_max")
        return u_r * min(1.0, limit / norm) if norm > 0 else u_r


def mode_basis(grad: np.ndarray) -> np.ndarray:
    """Rows map ``s`` to (tracking error n, t; observer n, t; heading; command filter n, t);
    ``n = grad/|grad|``, ``t = A^T n``."""
    n = grad / np.linalg.norm(grad)
    t = np.array([n[1], -n[0]])
    basis = np.zeros((7, 7))
    basis[0, 0:2], basis[0, 2:4] = n, -n
    basis[1, 0:2], basis[1, 2:4] = t, -t
    basis[2, 2:4], basis[3, 2:4], basis[4, 4] = n, t, 1.0
    basis[5, 5:7], basis[6, 5:7] = n, t
    return basis


def named_modes(
    matrix: np.ndarray, grad: np.ndarray, extra_names: tuple[str, ...] = ()
) -> list[tuple[str, complex]]:
    """Eigenvalues of ``matrix`` (in ``s`` coordinates), each named after the coordinate of :func:`mode_basis`
    that participates most in it (participation factors ``|v_ki w_ik|``, one name per mode). States after
    the first seven keep their own coordinates, named by ``extra_names``."""
    names_of_states = MODE_NAMES + tuple(extra_names)
    basis = np.eye(len(names_of_states))
    basis[:7, :7] = mode_basis(grad)
    values, right = np.linalg.eig(basis @ matrix @ np.linalg.inv(basis))
    participation = np.abs(right * np.linalg.inv(right).T)  # [state, mode], invariant to state scaling
    names, free = [""] * len(values), set(range(len(names_of_states)))
    for flat in np.argsort(-participation, axis=None):
        state, mode = np.unravel_index(flat, participation.shape)
        if not names[mode] and state in free:
            names[mode] = names_of_states[state]
            free.discard(state)
    return list(zip(names, values, strict=True))


# --------------------------------------------------------------------------------------- checks
def check_level_set(config: VerifyConfig, plume: SteadySource | GaussianPuff) -> dict[str, Any]:
    """Check 1: level-set consistency of each variant's feed-forward."""
    rng = np.random.default_rng(1)
    points = plume.level_points(law.parameter_vector(config.controller)[0], config.n_points, config.time)
    c, grad, hess = plume.sample(points[:, 0], points[:, 1], config.time)
    lap = np.trace(hess, axis1=1, axis2=2)
    current = np.asarray(plume.current, float)
    result: dict[str, Any] = {"name": "level_set", "variants": {}}
    for variant in config.variants:
        p = config.parameters(variant)
        residual = level_set_residual(variant)
        samples = rng.normal(size=(200, 7))
        values = np.array([float(residual(s[0:2], s[2], s[3:5], abs(s[5]), s[6])) for s in samples])
        scale = np.array([np.abs(s[3:5] @ s[0:2]) + abs(s[5] * s[2]) for s in samples])
        advection = np.einsum("ij,ij->i", samples[:, 3:5], samples[:, 0:2])
        identically_zero = bool(np.max(np.abs(values) / scale) < _IDENTITY_TOL)
        formula = (
            "0"
            if identically_zero
            else (
                "-2 v.grad c" if np.max(np.abs(values + 2 * advection) / scale) < _IDENTITY_TOL else "other"
            )
        )
        k, v_d, k1, c0 = (_param(p, n) for n in ("k", "v_d", "k1", "c0"))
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
    result["passed"] = result["variants"][VARIANT_NAMES[config.judged_variant]]["passed"]
    return result


def _judge(modes: list[tuple[str, complex]], verdict_of: Callable[[complex], str]) -> tuple[bool, list[dict]]:
    """Judge every mode but the tangential observer mode (the position along the curve is free by design)."""
    rows, ok = [], True
    for name, value in modes:
        verdict = "free (not judged)" if name == FREE_MODE else verdict_of(value)
        ok &= verdict in ("stable", "free (not judged)")
        rows.append(
            {
                "mode": name,
                "re": float(value.real),
                "im": float(value.imag),
                "abs": float(abs(value)),
                "verdict": verdict,
            }
        )
    return bool(ok), rows


def _continuous_verdict(value: complex) -> str:
    return "stable" if value.real < -_NEUTRAL else ("neutral" if value.real <= _NEUTRAL else "unstable")


def _discrete_verdict(value: complex) -> str:
    return (
        "stable" if abs(value) < 1 - _NEUTRAL else ("neutral" if abs(value) <= 1 + _NEUTRAL else "unstable")
    )


def check_closed_loop(config: VerifyConfig, plume: SteadySource | GaussianPuff) -> dict[str, Any]:
    """Check 2: named eigenvalues of the closed-loop Jacobian along the level curve."""
    c0 = law.parameter_vector(config.controller)[0]
    points = plume.level_points(c0, config.n_points, config.time)
    result: dict[str, Any] = {"name": "closed_loop", "variants": {}}
    for variant in config.variants:
        loop = ClosedLoop(config, plume, variant)
        per_point, all_ok, worst = [], True, -math.inf
        for point in points:
            s = loop.operating_point(point, config.time)
            converged = loop.converged
            _, grad, _ = plume.sample(point[0], point[1], config.time)
            modes = named_modes(loop.jacobian(s, config.time), grad)
            ok, rows = _judge(modes, _continuous_verdict)
            all_ok &= ok
            worst = max(worst, max(r["re"] for r in rows if r["mode"] != FREE_MODE))
            c, _ = loop.readings(s, config.time)
            nu = float(loop.functions["rhs"](s, c, loop.current, loop.p)[4])
            level_bias = float(plume.sample(s[2], s[3], config.time)[0]) - _param(loop.p, "c0")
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
            "nu_saturated": max(nus) > _param(loop.p, "nu_max"),
            "max_ur_m_per_s": max(q["ur"] for q in per_point),
            "ur_limited": max(q["ur"] for q in per_point) > _param(loop.p, "ur_max"),
            "operating_points_converged": all(q["operating_point_converged"] for q in per_point),
            "max_abs_level_bias_ppb": max(abs(q["level_bias_ppb"]) for q in per_point),
        }
    result["passed"] = result["variants"][VARIANT_NAMES[config.judged_variant]]["passed"]
    return result


def _discrete_ok(
    loop: ClosedLoop, states: list[np.ndarray], grads: list[np.ndarray], period: float, t: float
) -> tuple[bool, float]:
    """Whether one sampled period is stable at every state, and the largest judged ``|mu|``."""
    worst, ok = 0.0, True
    for s, grad in zip(states, grads, strict=True):
        s = loop.operating_point(s[0:2], t, period, start=s, iterations=10)  # the sampled law's heading
        point_ok, rows = _judge(named_modes(loop.step_jacobian(s, t, period), grad), _discrete_verdict)
        ok &= point_ok
        worst = max([worst] + [r["abs"] for r in rows if r["mode"] != FREE_MODE])
    return bool(ok), worst


def check_sampled_loop(config: VerifyConfig, plume: SteadySource | GaussianPuff) -> dict[str, Any]:
    """Check 3: largest stable controller period along the level curve versus the configured one."""
    p0 = config.parameters(0)
    period, k2 = _param(p0, "control_period"), _param(p0, "k2")
    points = plume.level_points(_param(p0, "c0"), config.n_points, config.time)
    result: dict[str, Any] = {
        "name": "sampled_loop",
        "control_period_s": period,
        "variants": {},
        "tracking_bound_2_over_k2_s": 2 / k2 if k2 > 0 else math.inf,
    }
    for variant in config.variants:
        loop = ClosedLoop(config, plume, variant)
        states = [loop.operating_point(pt, config.time) for pt in points]
        grads = [plume.sample(pt[0], pt[1], config.time)[1] for pt in points]
        ok_cfg, radius = _discrete_ok(loop, states, grads, period, config.time)
        low, high = 1e-4, 10.0
        if not _discrete_ok(loop, states, grads, low, config.time)[0]:
            t_max = 0.0
        elif _discrete_ok(loop, states, grads, high, config.time)[0]:
            t_max = high
        else:
            for _ in range(25):
                mid = math.sqrt(low * high)
                low, high = (
                    (mid, high) if _discrete_ok(loop, states, grads, mid, config.time)[0] else (low, mid)
                )
            t_max = low
        grid = np.geomspace(period / 20, min(10.0, 20 * period), 25)
        radii = [_discrete_ok(loop, states, grads, T, config.time)[1] for T in grid]
        result["variants"][VARIANT_NAMES[variant]] = {
            "stable_at_control_period": ok_cfg,
            "spectral_radius_at_control_period": radius,
            "max_stable_period_s": t_max,
            "margin": t_max / period,
            "passed": ok_cfg,
            "radius_curve": {"period_s": grid.tolist(), "spectral_radius": radii},
        }
    result["passed"] = result["variants"][VARIANT_NAMES[config.judged_variant]]["passed"]
    return result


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
    for variant in config.variants:
        gain = estimator_gain(config.sensor_offset_x, config.sensor_offset_y, variant)
        bias = quadratic_bias(config.sensor_offset_x, config.sensor_offset_y, variant)
        noise = config.noise_std * np.linalg.norm(gain, axis=1)
        loop = ClosedLoop(config, plume, variant)
        rhs = loop.functions["rhs"]
        command_gain, sampled_gain, filtered_gain, grad_error = 0.0, 0.0, 0.0, 0.0
        for point in points:
            s = loop.operating_point(point, config.time)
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


# --------------------------------------------------------------------------------------- report
def _plot(results: dict[str, Any], out_dir: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    points = np.array(results["level_set"]["points"])
    worst = {
        name: [max(r["re"] for r in p["modes"] if r["mode"] != FREE_MODE) for p in data["points"]]
        for name, data in results["closed_loop"]["variants"].items()
    }
    bound = max(abs(v) for values in worst.values() for v in values) or 1.0
    norm = matplotlib.colors.TwoSlopeNorm(vcenter=0.0, vmin=-bound, vmax=bound)  # blue stable, red unstable
    fig, axes = plt.subplots(1, len(worst), figsize=(5 * len(worst) + 1, 4.5), squeeze=False)
    for ax, (name, values) in zip(axes[0], worst.items(), strict=True):
        ax.plot(*np.vstack([points, points[:1]]).T, "k-", lw=1)
        sc = ax.scatter(points[:, 0], points[:, 1], c=values, cmap="coolwarm", norm=norm, s=40, zorder=3)
        ax.set_title(f"{name} law: slowest judged mode", fontsize=9)
        ax.set_xlabel("x east (m)")
        ax.set_ylabel("y north (m)")
        ax.set_aspect("equal")
    fig.colorbar(sc, ax=axes[0].tolist(), label="max Re(lambda) excl. tangential (1/s)")
    fig.savefig(out_dir / "closed_loop.png", dpi=110)
    plt.close(fig)
    files.append("closed_loop.png")
    fig, ax = plt.subplots(figsize=(5.5, 3.5))
    for name, data in results["sampled_loop"]["variants"].items():
        curve = data["radius_curve"]
        ax.semilogx(curve["period_s"], curve["spectral_radius"], label=name)
    ax.axhline(1, color="k", lw=0.8)
    ax.set_yscale("log")
    ax.axvline(results["sampled_loop"]["control_period_s"], color="g", ls="--", label="control_period")
    ax.set_xlabel("controller period (s)")
    ax.set_ylabel("spectral radius (excl. tangential)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / "sampled_loop.png", dpi=110)
    plt.close(fig)
    files.append("sampled_loop.png")
    curves = {
        n: v["radius_curve"]
        for n, v in results["vessel_loop"]["variants"].items()
        if v["radius_curve"]["k2_per_s"]
    }
    if curves:
        fig, ax = plt.subplots(figsize=(5.5, 3.5))
        for name, curve in curves.items():
            ax.semilogx(curve["k2_per_s"], curve["spectral_radius"], "o-", label=name)
            edge = results["vessel_loop"]["variants"][name]["k2_edge_per_s"]
            ax.axvline(edge, color="tab:red", lw=1, label=f"{name}: edge {edge:.3g} 1/s")
        ax.axhline(1, color="k", lw=0.8)
        ax.axvline(results["controller"]["k2"], color="g", ls="--", label="configured k2")
        ax.set_xlabel("k2 (1/s)")
        ax.set_ylabel("spectral radius with the vessel")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out_dir / "vessel_loop.png", dpi=110)
        plt.close(fig)
        files.append("vessel_loop.png")
    return files


def _markdown(results: dict[str, Any], files: list[str]) -> str:
    verdict = {True: "PASS", False: "FAIL"}
    lines = [
        "# plumecosim verify",
        "",
        f"Plume: `{results['plume']}`",
        "",
        f"Controller: `{results['controller']}`",
        "",
    ]
    level = results["level_set"]
    lines += [
        "## 1. Level-set consistency of the feed-forward",
        "",
        "| variant | dc/dt along ff (symbolic) | max on curve (ppb/s) | level offset (ppb) | verdict |",
        "|---|---|---|---|---|",
    ]
    for name, v in level["variants"].items():
        lines.append(
            f"| {name} | {v['symbolic_residual']} | {v['max_abs_residual_on_curve_ppb_per_s']:.3g} "
            f"| {v['max_level_offset_ppb']:.3g} | {verdict[v['passed']]} |"
        )
    lines += ["", "## 2. Closed-loop eigenvalues along the level curve", ""]
    for name, v in results["closed_loop"]["variants"].items():
        first = v["points"][0]["modes"]
        modes = ", ".join(f"{m['mode']} {m['re']:.3g}{m['im']:+.3g}j ({m['verdict']})" for m in first)
        lines += [
            f"- **{name}**: {verdict[v['passed']]}; worst Re(lambda) excl. tangential "
            f"{v['worst_real_part_per_s']:.3g} 1/s; surge speed at the operating points up to "
            f"{v['max_nu_m_per_s']:.3g} m/s (saturated: {v['nu_saturated']}), |u_r| up to "
            f"{v['max_ur_m_per_s']:.4g} m/s (limit active: {v['ur_limited']}; where active the "
            f"linearisation has zero gain along u_r); operating points converged: "
            f"{v['operating_points_converged']}; settled level bias up to "
            f"{v['max_abs_level_bias_ppb']:.3g} ppb; at the first point: {modes}"
        ]
    sampled = results["sampled_loop"]
    lines += [
        "",
        "## 3. Sampled loop",
        "",
        f"Configured period {sampled['control_period_s']} s; "
        f"ZOH tracking bound without the command filter 2/k2 = "
        f"{sampled['tracking_bound_2_over_k2_s']:.3g} s; the loop includes the FMU's command filter.",
        "",
    ]
    for name, v in sampled["variants"].items():
        lines.append(
            f"- **{name}**: spectral radius {v['spectral_radius_at_control_period']:.4f} at the configured "
            f"period, largest stable period {v['max_stable_period_s']:.3g} s "
            f"(margin x{v['margin']:.3g}): {verdict[v['passed']]}"
        )
    obs = results["observability"]
    lines += [
        "",
        "## 4. Estimator observability",
        "",
        f"Rank {obs['rank']} of {obs['unknowns']} unknowns [c, grad (2), H11, H12, H22]; "
        f"condition number of the affine fit {obs['condition_affine']:.3g}.",
        "",
        "Determined by the four readings: "
        + ", ".join(f"{k} {'yes' if v else 'NO'}" for k, v in obs["observable"].items()),
        "",
    ]
    for name, v in obs["variants"].items():
        bias = np.array(v["quadratic_bias"]["matrix"])
        lines += [
            f"- **{name}**: bias per unit [H11, H12, H22]: c_hat {np.round(bias[0], 4).tolist()}, "
            f"grad_x {np.round(bias[1], 4).tolist()}, grad_y {np.round(bias[2], 4).tolist()}, "
            f"lap {np.round(bias[3], 4).tolist()}; noise std: grad {v['noise_std']['grad_ppb_per_m']:.3g} "
            f"ppb/m, lap {v['noise_std']['lap_ppb_per_m2']:.3g} ppb/m2, command "
            f"{v['command_noise_m_per_s']:.3g} m/s continuous, "
            f"{v['command_noise_sampled_m_per_s']:.3g} m/s as sampled in the FMU, "
            f"{v['command_noise_filtered_m_per_s']:.3g} m/s of it through one tick of the command filter; "
            f"gradient error on the curve "
            f"{100 * v['max_relative_gradient_error_on_curve']:.3g} %"
        ]
    lines += [
        "",
        "## 5. Sampled loop with the vessel's dynamics",
        "",
        "The loop of check 3 driving the USV's equations (hull, shaft lag, the controller's PI and shaft "
        "lead) instead of a unicycle, on readings through the fluorometers' lag; one controller period "
        "linearised at the steady patrol.",
        "",
    ]
    for name, v in results["vessel_loop"]["variants"].items():
        growing = ", ".join(
            f"{m['mode']} |mu| {m['abs']:.4f}"
            for m in v["modes_at_worst_point"]
            if m["verdict"] == "unstable"
        )
        lines.append(
            f"- **{name}**: spectral radius {v['spectral_radius']:.4f} at the configured gains"
            + (f" (growing: {growing})" if growing else "")
            + (
                f"; stable for k2 up to {v['k2_edge_per_s']:.3g} 1/s at this period; "
                + (
                    f"for periods up to {v['max_stable_period_s']:.3g} s at this k2"
                    if v["max_stable_period_s"] > 0
                    else "unstable at every period down to 0.02 s at this k2"
                )
                if v["k2_edge_per_s"] is not None
                else "; edges searched for the judged variant only, where its operating points converge"
            )
            + "; operating points converged: "
            f"{v['operating_points_converged']}: {verdict[v['passed']]}"
        )
    lines += ["", "## Verdicts", ""] + [f"- {n}: {verdict[results[n]['passed']]}" for n in CHECKS]
    lines += [""] + [f"![{f}]({f})" for f in files] + [""]
    return "\n".join(lines)


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    return value


def run_verify(config: VerifyConfig | dict[str, Any], out_dir: str | Path | None = None) -> dict[str, Any]:
    """Run the five checks; write ``report.md``, ``verify.json`` and PNGs into ``out_dir`` if given.

    Returns
    -------
    dict
        One entry per check of :data:`CHECKS` with its figures and ``passed``; plus ``passed`` (all
        checks) and the inputs.
    """
    if not isinstance(config, VerifyConfig):
        config = VerifyConfig.from_dict(config)
    plume = plume_from_dict(config.plume)
    results: dict[str, Any] = {
        "plume": config.plume,
        "controller": law.default_parameters() | config.controller,
        "level_set": check_level_set(config, plume),
        "closed_loop": check_closed_loop(config, plume),
        "sampled_loop": check_sampled_loop(config, plume),
        "observability": check_observability(config, plume),
    }
    from .vessel_loop import check_vessel_loop  # it builds on this module's loop

    results["vessel_loop"] = check_vessel_loop(config, plume, config.vessel)
    results["passed"] = all(results[n]["passed"] for n in CHECKS)
    results = _jsonable(results)
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        files = _plot(results, out)
        (out / "report.md").write_text(_markdown(results, files))
        (out / "verify.json").write_text(json.dumps(results, indent=1))
    return results


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``plumecosim verify SCENARIO [--set comp.param=value ...] [--json] [--strict]
    [--out DIR]``."""
    parser.add_argument(
        "scenario", type=Path, help="TOML or JSON file; its [verify] table (or the whole file)"
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="COMP.PARAM=VALUE",
        help="override a controller.* or usv.* parameter (others do not enter verify's models)",
    )
    parser.add_argument("--json", action="store_true", help="print the results as JSON on stdout")
    parser.add_argument("--strict", action="store_true", help="exit with status 1 if any check fails")
    parser.add_argument(
        "--out", type=Path, default=Path("verify_out"), help="folder for report.md, JSON, PNGs"
    )


def apply_overrides(data: dict[str, Any], overrides: list[str] | tuple[str, ...]) -> dict[str, Any]:
    """A copy of a verify config mapping with ``controller.<param>=value`` and ``usv.<param>=value``
    overrides applied (the ``--set`` of ``plumecosim run``); overrides of other components are left
    out: nothing else enters verify's models.

    Raises
    ------
    ValueError
        On a malformed override or an unknown controller or USV parameter, naming it.
    """
    data = {**data, "controller": dict(data.get("controller", {})), "vessel": dict(data.get("vessel", {}))}
    known = {"controller": law.PARAMETER_NAMES, "usv": usv.PARAMETER_NAMES}
    for item in overrides:
        key, eq, raw = item.partition("=")
        component, dot, name = key.strip().partition(".")
        if not (eq and dot and name):
            raise ValueError(f"--set {item}: expected comp.param=value")
        if component not in known:
            continue
        if name not in known[component]:
            raise ValueError(
                f"--set {item}: unknown {component} parameter {name!r}; known: {list(known[component])}"
            )
        try:
            value = float(raw)
        except ValueError:
            raise ValueError(f"--set {item}: expected a number, got {raw.strip()!r}") from None
        data["controller" if component == "controller" else "vessel"][name] = value
    return data


def load_config(path: Path, overrides: list[str] | tuple[str, ...] = ()) -> VerifyConfig:
    """Read a verify config from a TOML or JSON file (its ``verify`` table, else the whole file), with
    ``overrides`` (:func:`apply_overrides`)."""
    try:
        text = Path(path).read_text()
        data = json.loads(text) if Path(path).suffix == ".json" else tomllib.loads(text)
    except (OSError, ValueError) as error:
        raise ValueError(f"{path}: cannot read verify config: {error}") from None
    if "verify" not in data and "components" in data:  # a scenario: numbers from its components
        data = scenario_config(Path(path))
    try:
        return VerifyConfig.from_dict(apply_overrides(data.get("verify", data), overrides))
    except (ValueError, KeyError, TypeError) as error:
        raise ValueError(f"{path}: {error}") from None


def scenario_config(path: Path) -> dict[str, Any]:
    """A verify config from a scenario: the controller's gains, the vessel's sensor layout and the
    exact steady-source plume with the scenario's release rate, diffusivity, current and source, the
    USV parameters the scenario sets and the fluorometers' response time."""
    from .components import fmu_variables
    from .system import _read_with_base

    _, data = _read_with_base(Path(path))
    components = data["components"]

    def parameters(name: str, keys: tuple[str, ...]) -> dict[str, Any]:
        table = components.get(name, {})
        given = table.get("parameters", {})
        defaults = fmu_variables(Path(path).parent / table["fmu"]) if "fmu" in table else {}
        return {k: given[k] if k in given else defaults[k].start for k in keys if k in given or k in defaults}

    controller = {
        k: v
        for k, v in components.get("controller", {}).get("parameters", {}).items()
        if k in law.PARAMETER_NAMES
    }
    offsets = parameters("usv", tuple(f"sensor_offset_{a}[{i}]" for a in "xy" for i in range(1, 5)))
    plume = parameters("plume", ("release_rate", "k", "current_u0", "current_v0", "source_x", "source_y"))
    response = parameters("sensor", ("response_time",))
    vessel = {
        k: float(v)
        for k, v in components.get("usv", {}).get("parameters", {}).items()
        if k in usv.PARAMETER_NAMES
    }
    config: dict[str, Any] = {"controller": controller, "vessel": vessel}
    if response:
        config["sensor_response_time"] = float(response["response_time"])
    if len(offsets) == 8:
        config["sensor_offset_x"] = [float(offsets[f"sensor_offset_x[{i}]"]) for i in range(1, 5)]
        config["sensor_offset_y"] = [float(offsets[f"sensor_offset_y[{i}]"]) for i in range(1, 5)]
    if len(plume) == 6:
        config["plume"] = {
            "type": "steady_source",
            "q": float(plume["release_rate"]),
            "k": float(plume["k"]),
            "current": (float(plume["current_u0"]), float(plume["current_v0"])),
            "x_s": float(plume["source_x"]),
            "y_s": float(plume["source_y"]),
        }
    return config


def main(args: argparse.Namespace) -> int:
    """Run verify for parsed ``args``; exit status 1 on a failed check with ``--strict``, 2 on a bad file."""
    try:
        config = load_config(args.scenario, args.set)
    except (ValueError, KeyError) as error:
        print(f"plumecosim verify: {error}", file=sys.stderr)
        return 2
    results = run_verify(config, args.out)
    if args.json:
        print(json.dumps(results, indent=1))
    else:
        print(f"verify: {'PASS' if results['passed'] else 'FAIL'}; report in {args.out / 'report.md'}")
    return 1 if args.strict and not results["passed"] else 0
