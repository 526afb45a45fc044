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
6. convergence -- the ISS bound on the distance to the curve (:mod:`plumecosim.verify.iss`: the
   guidance's normal velocity against every disturbance of it, the comparison lemma's ultimate bound).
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
from plumecosim.physics import robust
from plumecosim.physics.plume_exact import plume_from_dict
from plumecosim.physics.signals import WEAVE_TOL, weaves
from plumecosim.verify.config import VerifyConfig, parameter
from plumecosim.verify.level_set import IDENTITY_TOL
from plumecosim.verify.robust_loop import INTEGRITY, READINGS, RobustLoop
from plumecosim.verify.scenario_loop import RunConditions, ScenarioLoop

MODE_INDEX = READINGS.stop + robust.STATE["mode"].start

ROBUST = 2
NAME = "robust"
#: m: how far behind its moving curve check 1 lets the guidance follow a growing plume (issue 14's
#: mean distance to the curve)
CURVE_LAG_TOL = 0.2
#: Gauss-Legendre nodes of the continuous source in the scenario loop (relative error against 400
#: nodes within 2 m of Case 1's curve at mid-run: c 7e-10, its gradient 5e-9, its Hessian 1e-6)
FIELD_NODES = 64


def own_variant(config: VerifyConfig) -> int:
    """The vessel-aware variant these checks analyse: the config's (2 robust, 3 integrity), else 2."""
    return config.vessel_variant or ROBUST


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
    p = config.parameters(own_variant(config))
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
    p, function = config.parameters(own_variant(config)), guidance_function()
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
    p, function = config.parameters(own_variant(config)), guidance_function()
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


#: The names of the field filter's calibration contrasts (``robust.CONTRASTS``' columns) in check 4.
CONTRAST_NAMES = ("contrast 1-3", "contrast pairs", "contrast port-starboard")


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
    p = loop.p if loop.layout.integrity else np.asarray(robust.robust_filter(ca.DM(loop.p))).ravel()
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
    n = robust.N_THETA
    blocks, product = [], np.eye(n)
    for k in range(n_window):
        rows, centre = rows_at(states[k])
        blocks.append(rows @ product)
        _, centre_next = rows_at(states[k + 1])
        product = (
            np.asarray(transition(centre_next - centre - par["kf_advection"] * current * period)) @ product
        )
    # the unknowns are those the filter estimates: the port-starboard contrast only with a prior
    unknowns = n if parameter(p, "kf_side_prior") > 0 else n - 1
    observability_matrix = np.vstack(blocks)[:, :unknowns]
    _, sing, vt = np.linalg.svd(observability_matrix)
    rank = int(np.sum(sing > 1e-9 * sing[0]))
    null = vt[rank:].T
    unit = np.eye(unknowns)
    functionals = {
        **{name: unit[i] for i, name in enumerate(("c", "grad_x", "grad_y", "H11", "H12", "H22"))},
        "lap": unit[3] + unit[5],
        **{name: unit[6 + i] for i, name in enumerate(CONTRAST_NAMES[: unknowns - 6])},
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
    spread = np.zeros((n, n))
    for _ in range(2):
        for k in range(len(states) - 1):
            _, centre = rows_all[k]
            rows_next, centre_next = rows_all[k + 1]
            f = np.asarray(transition(centre_next - centre - par["kf_advection"] * current * period))
            predicted = f @ robust.covariance_matrix(states[k][cov_slice]) @ f.T + process
            gain = np.linalg.solve(rows_next @ predicted @ rows_next.T + noise, rows_next @ predicted).T
            reduce = np.eye(n) - gain @ rows_next
            spread = reduce @ f @ spread @ f.T @ reduce.T + gain @ actual @ gain.T
    std = np.sqrt(np.maximum(np.diag(spread), 0))
    lap_std = math.sqrt(max(spread[3, 3] + spread[5, 5] + 2 * spread[3, 5], 0))
    grad_norm = float(np.mean([np.linalg.norm(loop.plume.sample(s[0], s[1], loop.time)[1]) for s in states]))
    return {
        "window_s": window_s,
        "rank": rank,
        "unknowns": unknowns,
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
    gain = parameter(config.parameters(own_variant(config)), "guidance_gain") * factor
    return dataclasses.replace(config, controller={**config.controller, "guidance_gain": gain})


#: Gain factors check 5 scans for the weave (each run under the scenario's conditions); the edge is then
#: refined between the last factor that does not weave and the first that does, :data:`REFINE_ROUNDS`
#: times by :data:`REFINE` factors spaced evenly on a log scale (from a bracket of 1.5: to 4.6 %).
SCAN_FACTORS = (0.5, 1.0, 1.5, 2.0, 3.0, 4.0)
REFINE, REFINE_ROUNDS = 2, 2
#: Noise seeds per setting when the loop is seeded (the scenario's seed and the next ones): the weave
#: verdict is on their mean (:func:`plumecosim.physics.signals.weaves`).
NOISE_SEEDS = 3


def scenario_loop(config: VerifyConfig, vessel: dict | None) -> ScenarioLoop:
    """The robust loop under the scenario's conditions (:mod:`plumecosim.verify.scenario_loop`) on
    its exact plume (evaluated at the run's own time)."""
    exact = config.plume
    if exact.get("type") == "continuous_source":
        exact = {**exact, "nodes": FIELD_NODES}
    plume = plume_from_dict(exact)
    return ScenarioLoop(config, plume, vessel, RunConditions.from_dict(config.run))


def seeded(run: RunConditions | dict) -> bool:
    """Whether the scenario's seed changes its loop: noise on the readings or on the measured current."""
    run = RunConditions.from_dict(run) if isinstance(run, dict) else run
    return run.noise_std > 0 or run.current_noise_std > 0


def noise_seeds(run: RunConditions, count: int = NOISE_SEEDS) -> list[int]:
    """The seeds a setting is run with: the scenario's, and the next ones when its loop is seeded
    (:func:`seeded`)."""
    return [run.seed + k for k in range(count if seeded(run) else 1)]


def weave_scan(
    config: VerifyConfig, vessel: dict | None, factors, seeds: list[int] | None = None
) -> dict[str, Any]:
    """The loop under the scenario's conditions from the scenario's start for its duration, at each
    gain factor of ``factors`` (:func:`gain_scaled`) and each of ``seeds``: per factor the yaw-rate
    oscillation after the scenario's transient (as the runs' metric) for each seed, the share of the
    time a propeller is at its limit, and whether it weaves (:func:`plumecosim.physics.signals.weaves`,
    on the seeds' mean)."""
    loop = scenario_loop(config, vessel)
    seeds = noise_seeds(loop.run) if seeds is None else list(seeds)
    base = parameter(config.parameters(own_variant(config)), "guidance_gain")
    rows = [(f, s) for f in factors for s in seeds]
    P = np.array(
        [
            law.parameter_vector(
                {**config.controller, "law_variant": own_variant(config), "guidance_gain": base * f}
            )
            for f, _ in rows
        ]
    )
    trace = loop.simulate(P, np.array([s for _, s in rows]))
    yaw = trace.yaw_rate_oscillation(loop.run.transient).reshape(len(factors), len(seeds))
    saturation = trace.saturation_fraction(loop.run.transient).reshape(len(factors), len(seeds))
    return {
        "gain_factor": [float(f) for f in factors],
        "seeds": seeds,
        "yaw_rate_oscillation_rad_s": yaw.tolist(),
        "mean_yaw_rate_oscillation_rad_s": yaw.mean(axis=1).tolist(),
        "thruster_saturation_fraction": saturation.mean(axis=1).tolist(),
        "weaves": [weaves(row) for row in yaw],
    }


def _merge_scans(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    order = np.argsort(a["gain_factor"] + b["gain_factor"])
    return {key: ([(a[key] + b[key])[k] for k in order] if key != "seeds" else a[key]) for key in a}


def vessel_loop(config: VerifyConfig, plume, vessel: dict | None) -> dict[str, Any]:
    """Check 5: the noise-free patrol with the vessel's equations (:class:`RobustLoop`) and its Floquet
    multipliers at the configured gains, and the loop under the scenario's own conditions
    (:func:`weave_scan`: noise of the scenario's level and seeds, sample-and-hold, calibration errors,
    the master's coupling delay, the growing plume, the vessel's stirring) at gain factors
    :data:`SCAN_FACTORS`, refined between the last factor that does not weave and the first that does
    (:data:`REFINE_ROUNDS` rounds of :data:`REFINE`): ``gain_factor_edge`` is the largest factor found
    not to weave (None when the configured gains weave, inf when none of the scanned factors does).
    Passed when the patrol closes (``patrol_closes``: its last two laps end within the patrol's
    tolerance or a tick's travel of each other, so that its Floquet multipliers are those of a periodic
    lap), its multipliers are inside the unit circle, the configured gains do not weave and (the
    integrity variant) the noise-free patrol isolates no fluorometer (``patrol_isolated``)."""
    loop = RobustLoop(config, plume, vessel)
    patrol = loop.patrol()
    modes = loop.floquet(patrol)
    distance = loop.distance_to_curve(patrol.states[:, 0:2])
    isolated = _isolated(patrol.states) if loop.layout.integrity else []
    speed = float(np.mean(np.hypot(patrol.states[:, 3], patrol.states[:, 4])))
    # a lap is cut on the tick grid: two laps of one periodic patrol may end a tick's travel apart
    closes = bool(patrol.converged or patrol.lap_change <= speed * loop.period)
    scan = weave_scan(config, vessel, SCAN_FACTORS)
    at_one = scan["weaves"][scan["gain_factor"].index(1.0)]
    for _ in range(REFINE_ROUNDS):
        factors, weaving = scan["gain_factor"], scan["weaves"]
        beyond = [k for k, f in enumerate(factors) if f > 1.0 and weaving[k]]
        if at_one or not beyond or weaving[beyond[0] - 1]:
            break
        low, high = factors[beyond[0] - 1], factors[beyond[0]]
        between = [low * (high / low) ** ((k + 1) / (REFINE + 1)) for k in range(REFINE)]
        scan = _merge_scans(scan, weave_scan(config, vessel, between, scan["seeds"]))
    factors, weaving = scan["gain_factor"], scan["weaves"]
    edge = None
    if not at_one:
        edge = math.inf
        first = [k for k, f in enumerate(factors) if f > 1.0 and weaving[k]]
        if first:
            edge = factors[first[0] - 1]
    return {
        "lap_s": patrol.lap_time,
        "patrol_converged": patrol.converged,
        "patrol_lap_change": patrol.lap_change,
        "patrol_closes": closes,
        "spectral_radius_per_lap": modes.radius,
        "slowest_rate_per_s": modes.rate,
        "modes": modes.rows(10),
        "patrol_distance_mean_m": float(distance.mean()),
        "patrol_distance_max_m": float(distance.max()),
        "patrol_speed_m_s": speed,
        "weave_scan": scan,
        "weave_tolerance_rad_s": WEAVE_TOL,
        "weaves_at_configured_gains": bool(at_one),
        "gain_factor_edge": edge,
        "passed": bool(closes and modes.radius < 1 and not at_one and not isolated),
        **({"patrol_isolated": isolated} if loop.layout.integrity else {}),
        "_patrol": patrol,
        "_loop": loop,
    }


def _isolated(states: np.ndarray) -> list[int]:
    """The fluorometers (1-4) the integrity variant isolates anywhere in the noise-free patrol's lap
    ``states``: false isolations, as no reading is faulty there."""
    isolated = np.round(states[:, INTEGRITY.start + robust.INTEGRITY["isolated"].start]).astype(int)
    return sorted(int(j) for j in set(isolated.tolist()) - {0})


def start_states(
    loop: ScenarioLoop, points: np.ndarray, distances, headings, speeds
) -> tuple[np.ndarray, list]:
    """Vessel states ``distance`` off the curve (at the run's start) at each of ``points`` along its
    normal (negative: outside), heading ``heading`` from the curve's tangent in the patrol's direction,
    at surge ``speed``, shafts at rest; and the rows describing them."""
    t0 = loop.run.start
    states, rows = [], []
    for point in points:
        _, grad, _ = loop.plume.sample(point[0], point[1], t0)
        n = grad / np.linalg.norm(grad)
        tangent = math.atan2(-n[0], n[1]) if parameter(loop.p, "v_d") > 0 else math.atan2(n[0], -n[1])
        for d in distances:
            for h in headings:
                for u in speeds:
                    x, y = point + d * n
                    states.append([x, y, tangent + h, u, 0.0, 0.0, 0.0, 0.0])
                    rows.append({"distance_m": d, "heading_rad": h, "speed_m_s": u})
    return np.array(states), rows


def region_of_attraction(
    config: VerifyConfig,
    vessel: dict | None = None,
    points: np.ndarray | None = None,
    distances=(-6.0, -3.0, -1.0, 1.0, 3.0),
    headings=(0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi),
    speeds=(0.0, 2.0),
    seconds: float = 60.0,
    tolerance: float = 0.5,
) -> dict[str, Any]:
    """Check 7: the loop under the scenario's conditions (:func:`scenario_loop`, the scenario's seed;
    every start: the filter and modes from scratch) from each of two points of the curve at the run's
    start (or ``points``) moved ``distances`` along the curve's normal (negative: outside), with the
    heading ``headings`` relative to the curve's tangent and surge ``speeds``; "inside" is every such
    start (within ``max(|distances|)`` of the curve, any heading, 0-2 m/s): passed when every one, over
    the last tenth of ``seconds``, is within ``tolerance`` of the curve (``|c - c0|/|grad c|`` of the
    exact plume) and tracking, and does not weave after the first third
    (:func:`plumecosim.physics.signals.weaves`)."""
    sim = scenario_loop(config, vessel)
    c0 = parameter(sim.p, "c0")
    if points is None:
        points = sim.plume.level_points(c0, 8, sim.run.start)[::4]
    states, rows = start_states(sim, points, distances, headings, speeds)
    P = np.tile(sim.p, (len(states), 1))
    trace = sim.simulate(P, np.full(len(states), sim.run.seed), states, seconds)
    tail = trace.t >= trace.t[-1] - seconds / 10
    weave = trace.yaw_rate_oscillation(seconds / 3)
    for b, row in enumerate(rows):
        xy = trace.vessel[tail, b, 0:2]
        finite = bool(np.all(np.isfinite(xy)))
        if finite:
            c, grad, _ = sim.plume.sample(xy[:, 0], xy[:, 1], float(trace.t[-1]))
            dist = float(np.max(np.abs(c - c0) / np.linalg.norm(grad, axis=-1)))
        else:
            dist = math.inf
        tracking = int(round(float(trace.modes[-1, b]))) == robust.MODE_TRACK
        row.update(
            final_distance_m=dist,
            yaw_rate_oscillation_rad_s=float(weave[b]),
            converged=bool(finite and dist < tolerance and tracking and not weaves(weave[b])),
        )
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
        "seed": sim.run.seed,
        "rows": rows,
        "failures": [r for r in rows if not r["converged"]],
        "worst_final_distance_m": max(r["final_distance_m"] for r in rows),
        "passed": converged == len(rows),
    }
