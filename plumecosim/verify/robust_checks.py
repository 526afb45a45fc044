"""verify's checks of the robust variant (``law_variant`` 2): the same five questions as for the paper's
law, asked of its own pieces, and two more.

1. :func:`level_set` -- does the guidance field keep a point on its level curve? symbolically (the PDE
   substituted for ``c_t``) and on the plume along the ``c0`` curve.
2. :func:`closed_loop` -- the ideal loop (a point moving with the guidance field, ``x_dot = V(x)``, on
   the true field) linearised along the curve: the normal mode's rate (``-|v_d|/lookahead``) and the
   free tangential one.
3. :func:`sampled_loop` -- the same sampled at the controller period (``x += T V(x)``): its multiplier
   and the largest stable period.
4. :func:`observability` -- the field filter along the steady patrol: the rank of its observability
   matrix over a window, what is determined (c, gradient, Hessian, Laplacian, the calibration
   contrasts), and the estimates' noise from the sensors' noise.
5. :func:`vessel_loop` -- the patrol with the vessel's equations (:mod:`plumecosim.verify.robust_loop`):
   Floquet multipliers of one lap, and the gains' stable region (the spectral radius against a common
   factor on the guidance gains).
6. :func:`convergence` -- a Lyapunov function of the level error on the ideal loop whose decrease casadi
   shows symbolically, with the rate it gives.
7. :func:`region_of_attraction` -- the nonlinear loop with the vessel from many starts (distance to the
   curve, heading, speed): which converge to the curve.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import casadi as ca
import numpy as np

from plumecosim.physics import controller as law
from plumecosim.physics import robust, usv
from plumecosim.physics.signals import yaw_rate_oscillation
from plumecosim.verify.config import VerifyConfig, parameter
from plumecosim.verify.level_set import IDENTITY_TOL
from plumecosim.verify.robust_loop import READINGS, RobustLoop

MODE_INDEX = READINGS.stop + robust.STATE["mode"].start

ROBUST = 2
NAME = "robust"
#: m: how far behind its moving curve check 1 lets the guidance follow a growing plume (issue 14's
#: mean distance to the curve)
CURVE_LAG_TOL = 0.2


def _par(p: np.ndarray | ca.SX) -> dict[str, Any]:
    return law.unpack(ca.SX(ca.DM(p)) if isinstance(p, np.ndarray) else p)


def guidance_function() -> ca.Function:
    """``(level_error, grad[2], lap, current[2], p) -> velocity[2]``: the robust variant's guidance field
    (:func:`plumecosim.physics.robust.level_guidance`) where the field exceeds ``c0`` by
    ``level_error`` with gradient ``grad`` and Laplacian ``lap``."""
    error, grad, lap = ca.SX.sym("level_error"), ca.SX.sym("grad", 2), ca.SX.sym("lap")
    current, p = ca.SX.sym("current", 2), ca.SX.sym("p", len(law.PARAMETER_NAMES))
    velocity, _ = robust.level_guidance(error, grad, lap, current, law.unpack(p))
    return ca.Function(
        "robust_guidance",
        [error, grad, lap, current, p],
        [velocity],
        ["level_error", "grad", "lap", "current", "p"],
        ["velocity"],
    )


def level_error_rate() -> ca.Function:
    """``(level_error, grad[2], lap, current[2], p) -> dE/dt``: the rate of ``E = c(x) - c0`` along the
    guidance field, ``c_t + grad.V`` with the PDE's ``c_t = k lap - v.grad``."""
    error, grad, lap = ca.SX.sym("level_error"), ca.SX.sym("grad", 2), ca.SX.sym("lap")
    current, p = ca.SX.sym("current", 2), ca.SX.sym("p", len(law.PARAMETER_NAMES))
    par = law.unpack(p)
    velocity, _ = robust.level_guidance(error, grad, lap, current, par)
    rate = par["k"] * lap - ca.dot(current, grad) + ca.dot(grad, velocity)
    return ca.Function(
        "level_error_rate",
        [error, grad, lap, current, p],
        [rate],
        ["level_error", "grad", "lap", "current", "p"],
        ["rate"],
    )


def _samples(rng: np.random.Generator, p: np.ndarray, count: int = 200) -> list[tuple]:
    """Random points of (level error, gradient, Laplacian, current, p) with random positive gains."""
    out = []
    for _ in range(count):
        q = p.copy()
        for name, low, high in (("k", 0.1, 3.0), ("v_d", -2.0, 2.0), ("lookahead", 0.5, 8.0)):
            q[law.PARAMETER_NAMES.index(name)] = rng.uniform(low, high)
        out.append((rng.normal() * 5, rng.normal(size=2) * 3, rng.normal(), rng.normal(size=2) * 0.3, q))
    return out


def level_set(config: VerifyConfig, plume, points: np.ndarray) -> dict[str, Any]:
    """Check 1: ``dE/dt`` along the guidance on the curve (``E = 0``): symbolically ``(1 - w) c_t`` with
    ``w = curve_motion_ff`` (zero for every field when ``w = 1``, on a steady plume for any ``w``), and
    its value on the plume's ``c0`` curve with the steady distance it leaves (``|c_t| lookahead /
    (|v_d| |grad|)``: a growing plume's curve moves, and the guidance follows it that far behind).
    Passed when the residual is that formula and the distance is at most :data:`CURVE_LAG_TOL`."""
    p = config.parameters(ROBUST)
    rate = level_error_rate()
    rng = np.random.default_rng(1)
    identical, matches = True, True
    for _, grad, lap, current, q in _samples(rng, p):
        value = float(rate(0.0, grad, lap, current, q))
        w = parameter(q, "curve_motion_ff")
        c_t = parameter(q, "k") * lap - float(np.dot(current, grad))
        scale = abs(c_t) + abs(parameter(q, "k") * lap) + 1e-12
        identical &= abs(value) < IDENTITY_TOL * scale
        matches &= abs(value - (1 - w) * c_t) < IDENTITY_TOL * scale
    _, grad, hess = plume.sample(points[:, 0], points[:, 1], config.time)
    lap = np.trace(hess, axis1=1, axis2=2)
    current = np.asarray(plume.current, float)
    on_curve = np.array([float(rate(0.0, g, lp, current, p)) for g, lp in zip(grad, lap, strict=True)])
    offset = (
        np.abs(on_curve)
        * parameter(p, "lookahead")
        / (abs(parameter(p, "v_d")) * np.linalg.norm(grad, axis=1))
    )
    return {
        "symbolic_residual": "0" if identical else ("(1 - curve_motion_ff) c_t" if matches else "other"),
        "max_abs_residual_on_curve_ppb_per_s": float(np.max(np.abs(on_curve))),
        "max_steady_distance_m": float(np.max(offset)),
        "passed": bool(matches and np.max(offset) <= CURVE_LAG_TOL),
    }


def _velocity_at(plume, p: np.ndarray, x: np.ndarray, t: float, function: ca.Function) -> np.ndarray:
    c, grad, hess = plume.sample(np.array([x[0]]), np.array([x[1]]), t)
    error = float(c[0]) - parameter(p, "c0")
    return np.asarray(
        function(error, grad[0], np.trace(hess[0]), np.asarray(plume.current, float), p)
    ).ravel()


def _ideal_jacobian(plume, p: np.ndarray, x: np.ndarray, t: float, function: ca.Function) -> np.ndarray:
    """``dV/dx`` of the ideal loop at ``x`` (central differences of the exact field, 1e-5 m)."""
    h = 1e-5
    columns = [
        (_velocity_at(plume, p, x + h * e, t, function) - _velocity_at(plume, p, x - h * e, t, function))
        / (2 * h)
        for e in np.eye(2)
    ]
    return np.column_stack(columns)


def closed_loop(config: VerifyConfig, plume, points: np.ndarray) -> dict[str, Any]:
    """Check 2: the ideal loop ``x_dot = V(x)`` linearised at points of the curve: the normal mode (the
    eigenvalue whose eigenvector is nearest the gradient) must decay; the tangential one is the free
    position along the curve. Predicted normal rate ``-|v_d|/lookahead``."""
    p, function = config.parameters(ROBUST), guidance_function()
    rows, worst = [], -math.inf
    for x in points:
        jac = _ideal_jacobian(plume, p, x, config.time, function)
        values, vectors = np.linalg.eig(jac)
        _, grad, _ = plume.sample(x[0], x[1], config.time)
        n = grad / np.linalg.norm(grad)
        normal = int(np.argmax(np.abs(n @ vectors)))
        worst = max(worst, float(values[normal].real))
        rows.append(
            {
                "point": x.tolist(),
                "normal_re": float(values[normal].real),
                "tangential_re": float(values[1 - normal].real),
            }
        )
    predicted = -abs(parameter(p, "v_d")) / parameter(p, "lookahead")
    return {
        "points": rows,
        "worst_normal_rate_per_s": worst,
        "predicted_rate_per_s": predicted,
        "passed": worst < 0,
    }


def sampled_loop(config: VerifyConfig, plume, points: np.ndarray) -> dict[str, Any]:
    """Check 3: the ideal loop sampled at the controller period, ``x += T V(x)``: the normal multiplier
    ``1 + T lambda_n`` must be inside the unit circle; the largest stable period is ``2/|lambda_n|``
    (at the worst point)."""
    p, function = config.parameters(ROBUST), guidance_function()
    period = parameter(p, "control_period")
    rates = []
    for x in points:
        jac = _ideal_jacobian(plume, p, x, config.time, function)
        values, vectors = np.linalg.eig(jac)
        _, grad, _ = plume.sample(x[0], x[1], config.time)
        normal = int(np.argmax(np.abs((grad / np.linalg.norm(grad)) @ vectors)))
        rates.append(values[normal])
    radius = max(abs(1 + period * r) for r in rates)
    fastest = max(abs(r) for r in rates)
    return {
        "control_period_s": period,
        "spectral_radius_at_control_period": float(radius),
        "max_stable_period_s": float(2 / fastest),
        "margin": float(2 / fastest / period),
        "passed": bool(radius < 1),
    }


def convergence(config: VerifyConfig) -> dict[str, Any]:
    """Check 6: ``V = E^2/2`` with ``E = c(x) - c0`` on the ideal loop. casadi's expression of ``V_dot``
    is shown equal, at random points, to ``-|v_d| E^2 / sqrt(E^2/|grad|^2 + lookahead^2) + (1 - w) c_t E``
    (``w = curve_motion_ff``): for ``w = 1`` or a steady plume ``V_dot <= -2 |v_d|/sqrt(e_max^2 +
    lookahead^2) V`` while the distance ``|e| <= e_max``: exponential at ``|v_d|/lookahead`` near the curve,
    and from any distance the distance shrinks at ``|v_d| |e|/sqrt(e^2 + lookahead^2)``, at most
    ``|v_d|``. Otherwise ``E`` converges to ``|E| <= |c_t| sqrt(e^2 + lookahead^2)/|v_d|``."""
    p = config.parameters(ROBUST)
    rate = level_error_rate()
    rng = np.random.default_rng(2)
    worst = 0.0
    for error, grad, lap, current, q in _samples(rng, p):
        g = float(np.linalg.norm(grad))
        v_d, la, w = abs(parameter(q, "v_d")), parameter(q, "lookahead"), parameter(q, "curve_motion_ff")
        c_t = parameter(q, "k") * lap - float(np.dot(current, grad))
        v_dot = error * float(rate(error, grad, lap, current, q))
        claimed = -v_d * error**2 / math.sqrt((error / g) ** 2 + la**2) + (1 - w) * c_t * error
        worst = max(worst, abs(v_dot - claimed) / (abs(claimed) + abs(error * c_t) + 1e-12))
    v_d, la = abs(parameter(p, "v_d")), parameter(p, "lookahead")
    return {
        "lyapunov": "V = E^2/2",
        "v_dot": "-|v_d| E^2 / sqrt(E^2/|grad|^2 + lookahead^2) + (1 - curve_motion_ff) c_t E",
        "identity_relative_error": worst,
        "rate_near_curve_per_s": v_d / la,
        "rate_at_1m_per_s": v_d / math.sqrt(1 + la**2),
        "passed": bool(worst < IDENTITY_TOL),
    }


def observability(
    config: VerifyConfig, loop: RobustLoop, patrol, noise_std: float, window_s: float = 3.0
) -> dict[str, Any]:
    """Check 4: the field filter on the steady patrol. Over a window of ``window_s`` the observability
    matrix ``[H_0; H_1 F_0; ...]`` of its linear model (the rows of the four readings at their positions,
    the transitions between the ticks' centroids) has a rank and a null space: each of c, the gradient,
    the Hessian's entries, the Laplacian and the calibration contrasts is determined if it is orthogonal
    to the null space. Noise gains: the estimates' standard deviation from ``noise_std`` per reading,
    propagated along the lap through the filter's own gains (the error recursion
    ``S <- (I - K H) F S F^T (I - K H)^T + K R K^T``, started at zero, after two laps)."""
    p = loop.p
    par = {
        n: parameter(p, n)
        for n in ("control_period", "kf_advection", "kf_diffusion", "k", "kf_hessian_time", "kf_noise")
    }
    period = par["control_period"]
    states = patrol.states
    offsets = (np.asarray(loop.config.sensor_offset_x), np.asarray(loop.config.sensor_offset_y))
    sym_delta = ca.SX.sym("d", 2)
    transition = ca.Function(
        "F",
        [sym_delta],
        [robust.transition(sym_delta, period, par["kf_diffusion"] * par["k"], par["kf_hessian_time"])],
    )

    def rows_at(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c, si = math.cos(s[2]), math.sin(s[2])
        dx, dy = c * offsets[0] - si * offsets[1], si * offsets[0] + c * offsets[1]
        dx, dy = dx - dx.mean(), dy - dy.mean()
        quad = np.column_stack([np.ones(4), dx, dy, 0.5 * dx**2, dx * dy, 0.5 * dy**2])
        return np.hstack([quad, np.asarray(robust.CONTRASTS)]), np.array([s[0] + dx.mean(), s[1] + dy.mean()])

    current = np.asarray(loop.plume.current, float)
    n_window = max(2, int(round(window_s / period)))
    blocks, product = [], np.eye(8)
    for k in range(n_window):
        rows, centre = rows_at(states[k])
        blocks.append(rows @ product)
        _, centre_next = rows_at(states[k + 1])
        product = (
            np.asarray(transition(centre_next - centre - par["kf_advection"] * current * period)) @ product
        )
    observability_matrix = np.vstack(blocks)
    _, sing, vt = np.linalg.svd(observability_matrix)
    rank = int(np.sum(sing > 1e-9 * sing[0]))
    null = vt[rank:].T
    functionals = {
        "c": [1, 0, 0, 0, 0, 0, 0, 0],
        "grad_x": [0, 1, 0, 0, 0, 0, 0, 0],
        "grad_y": [0, 0, 1, 0, 0, 0, 0, 0],
        "H11": [0, 0, 0, 1, 0, 0, 0, 0],
        "H12": [0, 0, 0, 0, 1, 0, 0, 0],
        "H22": [0, 0, 0, 0, 0, 1, 0, 0],
        "lap": [0, 0, 0, 1, 0, 1, 0, 0],
        "contrast 1-3": [0, 0, 0, 0, 0, 0, 1, 0],
        "contrast pairs": [0, 0, 0, 0, 0, 0, 0, 1],
    }
    determined = {
        n: bool(null.shape[1] == 0 or np.linalg.norm(null.T @ np.asarray(f, float)) < 1e-6)
        for n, f in functionals.items()
    }
    rows_all = [rows_at(s) for s in states]
    # noise: the error recursion through the filter's own gains along two laps
    cov_slice = slice(
        READINGS.stop + robust.STATE["covariance"].start, READINGS.stop + robust.STATE["covariance"].stop
    )
    noise, actual = par["kf_noise"] ** 2 * np.eye(4), noise_std**2 * np.eye(4)
    process = np.asarray(robust.process_noise(ca.DM(period), ca.DM(p)))
    spread = np.zeros((8, 8))
    for _ in range(2):
        for k in range(len(states) - 1):
            _, centre = rows_all[k]
            rows_next, centre_next = rows_all[k + 1]
            f = np.asarray(transition(centre_next - centre - par["kf_advection"] * current * period))
            predicted = f @ robust.covariance_matrix(states[k][cov_slice]) @ f.T + process
            gain = np.linalg.solve(rows_next @ predicted @ rows_next.T + noise, rows_next @ predicted).T
            reduce = np.eye(8) - gain @ rows_next
            spread = reduce @ f @ spread @ f.T @ reduce.T + gain @ actual @ gain.T
    std = np.sqrt(np.maximum(np.diag(spread), 0))
    lap_std = math.sqrt(max(spread[3, 3] + spread[5, 5] + 2 * spread[3, 5], 0))
    grad_norm = float(np.mean([np.linalg.norm(loop.plume.sample(s[0], s[1], loop.time)[1]) for s in states]))
    return {
        "window_s": window_s,
        "rank": rank,
        "unknowns": 8,
        "observable": determined,
        "noise_std_ppb": noise_std,
        "estimate_std": {
            "c_ppb": float(std[0]),
            "grad_ppb_per_m": float(math.hypot(std[1], std[2])),
            "lap_ppb_per_m2": lap_std,
            "direction_rad": float(math.hypot(std[1], std[2]) / grad_norm),
        },
        "course_noise_rad_per_s": float(parameter(p, "k_course") * math.hypot(std[1], std[2]) / grad_norm),
        "passed": bool(determined["c"] and determined["grad_x"] and determined["grad_y"]),
    }


def gain_scaled(config: VerifyConfig, factor: float) -> VerifyConfig:
    """The config with ``guidance_gain`` multiplied by ``factor``: ``k_course``, ``k_course_integral``
    and ``1/lookahead`` together (the course loop's and the distance loop's bandwidths)."""
    gain = parameter(config.parameters(ROBUST), "guidance_gain") * factor
    return dataclasses.replace(config, controller={**config.controller, "guidance_gain": gain})


def vessel_loop(
    config: VerifyConfig, plume, vessel: dict | None, factors=(0.5, 1.0, 2.0, 4.0)
) -> dict[str, Any]:
    """Check 5: the patrol with the vessel's equations, its Floquet multipliers at the configured gains,
    and the spectral radius per lap against a common factor on the guidance gains (:func:`gain_scaled`)
    with the largest stable factor above the configured gains (bisection between the grid's last
    stable factor and its first unstable one above 1, 5 %; None when the configured gains are not
    stable). A factor counts as stable when its patrol's multipliers are inside the unit circle
    and the loop settles into the patrol from each of :data:`SCAN_STARTS` (judged as check 7 judges a
    start): the multipliers see only the patrol's neighbourhood, and at high gains the loop from an
    approach can end in a weave with the propellers at their limits while the patrol itself stays
    stable. ``radius_curve`` reports infinity for a factor that does not settle."""
    loop = RobustLoop(config, plume, vessel)
    patrol = loop.patrol()
    modes = loop.floquet(patrol)
    distance = loop.distance_to_curve(patrol.states[:, 0:2])
    c0 = parameter(config.parameters(ROBUST), "c0")

    def radius(factor: float) -> float:
        trial = RobustLoop(gain_scaled(config, factor), plume, vessel) if factor != 1.0 else loop
        pat = trial.patrol(laps=4) if factor != 1.0 else patrol
        if not np.all(np.isfinite(pat.states)) or np.any(pat.states[:, MODE_INDEX] != robust.MODE_TRACK):
            return math.inf  # no patrol to linearise about: the loop left the curve
        point = plume.level_points(c0, 8, trial.time)[0]
        for d, h in SCAN_STARTS:
            if not _settles(trial, _start(trial, point, d, h, 0.0), 60.0, 0.5)["converged"]:
                return math.inf  # the loop from an approach does not settle into the patrol
        return trial.floquet(pat).radius if factor != 1.0 else modes.radius

    radii = [radius(f) for f in factors]
    stable = [r < 1 for r in radii]
    edge = None  # the configured gains are not stable
    if (radii[factors.index(1.0)] if 1.0 in factors else radius(1.0)) < 1:
        beyond = [k for k, f in enumerate(factors) if f > 1.0 and not stable[k]]
        edge = math.inf
        if beyond:
            low, high = max(1.0, factors[beyond[0] - 1]), factors[beyond[0]]
            while high / low > 1.05:
                mid = math.sqrt(low * high)
                low, high = (mid, high) if radius(mid) < 1 else (low, mid)
            edge = low
    return {
        "lap_s": patrol.lap_time,
        "patrol_converged": patrol.converged,
        "spectral_radius_per_lap": modes.radius,
        "slowest_rate_per_s": modes.rate,
        "modes": modes.rows(10),
        "patrol_distance_mean_m": float(distance.mean()),
        "patrol_distance_max_m": float(distance.max()),
        "patrol_speed_m_s": float(np.mean(np.hypot(patrol.states[:, 3], patrol.states[:, 4]))),
        "gain_factor_edge": edge,
        "radius_curve": {"gain_factor": list(factors), "spectral_radius": radii},
        "passed": bool(modes.radius < 1),
        "_patrol": patrol,
        "_loop": loop,
    }


#: Yaw-rate oscillation (rad/s, :func:`plumecosim.physics.signals.yaw_rate_oscillation`) above which a
#: settled loop weaves rather than patrols (issue 14's target for the runs).
WEAVE_TOL = 0.05
#: The starts of check 5's gain scan beyond the patrol: off the curve by these distances (m,
#: negative outside), heading along the curve and against it, at rest.
SCAN_STARTS = ((-6.0, 0.0), (-6.0, math.pi), (3.0, 0.0), (3.0, math.pi))


def _settles(loop: RobustLoop, start: np.ndarray, seconds: float, tolerance: float) -> dict[str, Any]:
    """Run the loop ``seconds`` from ``start``: the largest distance to the curve over the last tenth,
    and the yaw-rate oscillation after the first third (as the runs' metrics after their transient);
    ``converged`` when the distance is within ``tolerance``, the loop tracks at the end and does not
    weave (:data:`WEAVE_TOL`)."""
    states, modes = loop.run(start, seconds)
    tail = states[-max(1, len(states) // 10) :]
    finite = bool(np.all(np.isfinite(tail)))
    dist = loop.distance_to_curve(tail[:, 0:2]) if finite else np.array([math.inf])
    t = loop.period * np.arange(len(states))
    yaw_rate = states[:, usv.STATE_NAMES.index("r")]
    weave = yaw_rate_oscillation(t, yaw_rate, t >= seconds / 3) if finite else math.inf
    tracking = modes[-1] == robust.MODE_TRACK
    return {
        "final_distance_m": float(dist.max()),
        "yaw_rate_oscillation_rad_s": float(weave),
        "converged": bool(finite and dist.max() < tolerance and tracking and weave < WEAVE_TOL),
    }


def _start(loop: RobustLoop, point: np.ndarray, distance: float, heading: float, speed: float) -> np.ndarray:
    """The loop's state ``distance`` off the curve at ``point`` along its normal (negative: outside),
    heading ``heading`` from the curve's tangent in the patrol's direction, at surge ``speed``."""
    _, grad, _ = loop.plume.sample(point[0], point[1], loop.time)
    n = grad / np.linalg.norm(grad)
    tangent = math.atan2(-n[0], n[1]) if parameter(loop.p, "v_d") > 0 else math.atan2(n[0], -n[1])
    start = point + distance * n
    return loop.initial_state(start[0], start[1], tangent + heading, speed)


def region_of_attraction(
    config: VerifyConfig,
    loop: RobustLoop,
    points: np.ndarray,
    distances=(-6.0, -3.0, -1.0, 1.0, 3.0),
    headings=(0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi),
    speeds=(0.0, 2.0),
    seconds: float = 60.0,
    tolerance: float = 0.5,
) -> dict[str, Any]:
    """Check 7: start the loop with the vessel (every start: the filter and modes from scratch) at each
    of ``points`` moved ``distances`` along the curve's normal (negative: outside), with the heading
    ``headings`` relative to the curve's tangent and surge ``speeds``; "inside" is every such start
    (within ``max(|distances|)`` of the curve, any heading, 0-2 m/s): passed when every one, over the
    last tenth of ``seconds``, is within ``tolerance`` of the curve and tracking, and does not weave
    (yaw-rate oscillation after the first third below :data:`WEAVE_TOL`)."""
    rows = []
    for point in points:
        for d in distances:
            for h in headings:
                for u in speeds:
                    outcome = _settles(loop, _start(loop, point, d, h, u), seconds, tolerance)
                    rows.append({"distance_m": d, "heading_rad": h, "speed_m_s": u, **outcome})
    converged = sum(r["converged"] for r in rows)
    return {
        "starts": len(rows),
        "converged": converged,
        "inside": {
            "distance_m": [min(distances), max(distances)],
            "heading": "any",
            "speed_m_s": [min(speeds), max(speeds)],
        },
        "seconds": seconds,
        "tolerance_m": tolerance,
        "rows": rows,
        "failures": [r for r in rows if not r["converged"]],
        "worst_final_distance_m": max(r["final_distance_m"] for r in rows),
        "passed": converged == len(rows),
    }
