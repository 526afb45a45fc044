"""The symbolic loops verify analyses: the level-set residual, the kinematic closed loop and its
named modes."""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import lru_cache

import casadi as ca
import numpy as np

from plumecosim.physics import controller as law
from plumecosim.physics.plume_exact import GaussianPuff, SteadySource
from plumecosim.verify.compiled import compiled
from plumecosim.verify.config import VerifyConfig, parameter

MODE_NAMES = (
    "tracking error (normal)",
    "tracking error (tangential)",
    "observer (normal)",
    "observer (tangential)",
    "heading",
    "command filter (normal)",
    "command filter (tangential)",
)
NEUTRAL = 1e-9  # |Re lambda| (1/s) or ||mu| - 1| within which a mode counts as neutral
FREE_MODE = "observer (tangential)"  # the position along the curve: free by design, not judged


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


@lru_cache(maxsize=8)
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
    functions = {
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
    return {name: compiled(f) for name, f in functions.items()}


@lru_cache(maxsize=1)
def estimator() -> ca.Function:
    """:func:`plumecosim.physics.controller.estimator`, compiled
    (:func:`plumecosim.verify.compiled.compiled`)."""
    return compiled(law.estimator())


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
        self.estimator = estimator()
        self.offsets = (np.asarray(config.sensor_offset_x, float), np.asarray(config.sensor_offset_y, float))

    def sensors(self, s: np.ndarray) -> np.ndarray:
        """The sensors' world x then y (8,) in state ``s``: the ``sensors`` output of :meth:`rhs`'s
        casadi function, in numpy (the vessel origin ``l0`` behind ``z``, the body offsets rotated)."""
        cos, sin, l0 = math.cos(s[4]), math.sin(s[4]), parameter(self.p, "l0")
        x, y = s[0] - l0 * cos, s[1] - l0 * sin
        ox, oy = self.offsets
        return np.r_[x + cos * ox - sin * oy, y + sin * ox + cos * oy]

    def readings(self, s: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The four true readings and the field gradients at the sensors, shapes (4,), (4, 2)."""
        sensors = self.sensors(s)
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
        sensors = self.sensors(s)
        c, _, _ = self.plume.sample(sensors[:4], sensors[4:], t)
        c_hat, grad, _, centre, _ = self.estimator(
            c, sensors[:4], sensors[4:], parameter(self.p, "law_variant")
        )
        centre, grad = np.asarray(centre).ravel(), np.asarray(grad).ravel()
        return float(c_hat) + float(grad @ (s[2:4] - centre)) - parameter(self.p, "c0")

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
        states, converged = self.operating_points(
            np.asarray(point, float)[None],
            t,
            period,
            None if start is None else np.asarray(start)[None],
            iterations,
        )
        self.converged = bool(converged[0])
        return states[0]

    def level_errors(self, states: np.ndarray, t: float) -> np.ndarray:
        """:meth:`level_error` of each of ``states`` (n, 7): one sample of the plume and one mapped call of
        the estimator for all of them."""
        n = len(states)
        cos, sin, l0 = np.cos(states[:, 4:5]), np.sin(states[:, 4:5]), parameter(self.p, "l0")
        ox, oy = self.offsets
        x = states[:, 0:1] - l0 * cos + cos * ox - sin * oy
        y = states[:, 1:2] - l0 * sin + sin * ox + cos * oy
        c, _, _ = self.plume.sample(x, y, t)
        c_hat, grad, _, centre, _ = self.estimator.map(n)(c.T, x.T, y.T, parameter(self.p, "law_variant"))
        c_hat, grad, centre = np.asarray(c_hat).ravel(), np.asarray(grad), np.asarray(centre)
        return c_hat + np.sum(grad * (states[:, 2:4].T - centre), axis=0) - parameter(self.p, "c0")

    def limited_commands(self, states: np.ndarray, t: float, period: float | None = None) -> np.ndarray:
        """:meth:`limited_command` of each of ``states`` (n, 7), in one mapped call."""
        n = len(states)
        sensors = np.array([self.sensors(s) for s in states])
        c, _, _ = self.plume.sample(sensors[:, :4], sensors[:, 4:], t)
        if period is None:
            u_r = np.asarray(self.functions["rhs"].map(n)(states.T, c.T, self.current, self.p)[3]).T
        else:
            p = self.p.copy()
            p[law.PARAMETER_NAMES.index("control_period")] = period
            u_r = np.asarray(self.functions["sampled_command"].map(n)(states.T, c.T, self.current, p)[0]).T
        norm, limit = np.linalg.norm(u_r, axis=1), parameter(self.p, "ur_max")
        scale = np.where(norm > 0, np.minimum(1.0, limit / np.where(norm > 0, norm, 1.0)), 1.0)
        return u_r * scale[:, None]

    def operating_points(
        self,
        points: np.ndarray,
        t: float,
        period: float | None = None,
        starts: np.ndarray | None = None,
        iterations: int = 50,
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`operating_point` at each of ``points`` (n, 2), solved side by side (each point takes
        the same iterations as alone and stops when it has converged): the states (n, 7) and whether
        each converged."""
        points = np.asarray(points, float)
        _, grad, _ = self.plume.sample(points[:, 0], points[:, 1], t)
        normal = grad / np.linalg.norm(grad, axis=1, keepdims=True)
        sign = -1.0 if parameter(self.p, "law_variant") < 0.5 else 1.0  # derived: A^T g, printed: A g
        if starts is None:
            heading = np.arctan2(sign * normal[:, 0], -sign * normal[:, 1])
            s = np.column_stack([points, points, heading, np.zeros(len(points)), np.zeros(len(points))])
        else:
            s = np.array(starts, float)
        direction = np.hstack([normal, normal])
        shift = np.hstack([direction, np.zeros((len(points), 3))]) * 1e-6
        active, converged = np.ones(len(points), bool), np.zeros(len(points), bool)
        for _ in range(iterations):
            idx = np.flatnonzero(active)
            for _ in range(3):
                both = self.level_errors(np.vstack([s[idx], s[idx] + shift[idx]]), t)
                error, shifted = both[: len(idx)], both[len(idx) :]
                slope = (shifted - error) / 1e-6
                s[idx, 0:4] -= (error / slope)[:, None] * direction[idx]
            s[idx, 5:7] = self.limited_commands(s[idx], t, period)
            turn = np.remainder(np.arctan2(s[idx, 6], s[idx, 5]) - s[idx, 4] + math.pi, 2 * math.pi) - math.pi
            s[idx, 4] += turn
            done = (np.abs(turn) < 1e-10) & (np.abs(self.level_errors(s[idx], t)) < 1e-9)
            converged[idx] = done
            active[idx[done]] = False
            if not active.any():
                break
        s[:, 5:7] = self.limited_commands(s, t, period)
        return s, converged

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
        norm, limit = float(np.linalg.norm(u_r)), parameter(self.p, "ur_max")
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
    the first seven keep their own coordinates, named by ``extra_names``. The two modes of a complex pair
    have equal factors: ties go to the first state, then the first mode (a stable sort; the default one
    orders equal factors differently from one numpy build to the next)."""
    names_of_states = MODE_NAMES + tuple(extra_names)
    basis = np.eye(len(names_of_states))
    basis[:7, :7] = mode_basis(grad)
    values, right = np.linalg.eig(basis @ matrix @ np.linalg.inv(basis))
    participation = np.abs(right * np.linalg.inv(right).T)  # [state, mode], invariant to state scaling
    names, free = [""] * len(values), set(range(len(names_of_states)))
    for flat in np.argsort(-participation, axis=None, kind="stable"):
        state, mode = np.unravel_index(flat, participation.shape)
        if not names[mode] and state in free:
            names[mode] = names_of_states[state]
            free.discard(state)
    return list(zip(names, values, strict=True))


def judge(modes: list[tuple[str, complex]], verdict_of: Callable[[complex], str]) -> tuple[bool, list[dict]]:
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


def continuous_verdict(value: complex) -> str:
    return "stable" if value.real < -NEUTRAL else ("neutral" if value.real <= NEUTRAL else "unstable")


def discrete_verdict(value: complex) -> str:
    return "stable" if abs(value) < 1 - NEUTRAL else ("neutral" if abs(value) <= 1 + NEUTRAL else "unstable")
