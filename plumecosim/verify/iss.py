"""The robust controller's closed-loop certificate: an input-to-state-stability (ISS) bound on the
distance to the tracked curve (the derivation: ``models/controller/readme.md``, section "ISS bound").

Let ``e`` be the signed distance of the vessel to the true ``c0`` curve (positive outside, the Plume
FMU's ``level_distance``). The robust guidance (:func:`plumecosim.physics.robust.level_guidance`) turns
the curve's tangent towards the curve by ``atan(e/lookahead)``: relative to the curve it commands the
normal velocity ``-V e/sqrt(e^2 + lookahead^2)``. Everything else is a disturbance ``eta``:

    de/dt = -f(e) + eta,   f(e) = V e / sqrt(e^2 + D^2)   (D the lookahead)

If ``|eta| <= eta_bar < V`` from a time ``t_a`` on, then (comparison lemma; ``f`` odd, increasing and
concave for ``e > 0``) ``|e|`` is ultimately bounded by ``e* = D eta_bar / sqrt(V^2 - eta_bar^2)``:
``|e(t)| <= e* + (|e(t_a)| - e*)+ exp(-kappa (t - t_a))`` with
``kappa = (f(|e(t_a)|) - eta_bar) / (|e(t_a)| - e*)`` (the chord of ``f``), which tends to the
linearised rate ``(V^2 - eta_bar^2)^(3/2) / (V^2 D)`` as ``|e(t_a)|`` comes down to ``e*``.

* :func:`certificate` -- the bound for a verify config: ``V``, ``D`` and an a-priori ``eta_bar`` from
  the config's own figures (the patrol through the vessel's equations, the filter's noise gain, the
  exact plume's curve speed), the bound it gives and the largest ``eta_bar`` whose bound is the lock
  distance. It is verify's check "convergence" of the robust variant (passed: the bound within the
  lookahead).
* :func:`evaluate_run` -- the assumptions and the bound on a recorded run's signals: ``eta`` measured
  (its terms: the hull loop's velocity-tracking error along the normal, and the guidance's error from
  its estimates with the curve's own normal speed), whether the assumptions held from some time on,
  the bound they give and the measured ``sup |e|`` after that time.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from plumecosim.physics import controller as law
from plumecosim.physics import robust
from plumecosim.verify.config import VerifyConfig, parameter

ROBUST = 2
#: m: the distance within which the vessel counts as locked on the curve (the metrics' lock distance)
LOCK_DISTANCE = 0.5
#: the assumptions the bound rests on, as the check states them
ASSUMPTIONS = (
    "A1 the controller tracks (mode 0) from t_a on",
    "A2 the true curve exists (level_found) from t_a on, and the vessel's nearest point on it moves "
    "continuously (|e| below the curve's radius of curvature)",
    "A3 the disturbance of the normal motion is bounded, sup |eta| = eta_bar < V from t_a on (eta taken over "
    "windows of the plume's transport period: the field, hence the curve, moves in its steps)",
    "A4 the guidance's lookahead is at most D (the design's lookahead / guidance_gain, scheduled up by "
    "the identified shaft lag: D is the largest value it took)",
)


@dataclass(frozen=True)
class Gains:
    """The comparison system ``de/dt = -f(e) + eta`` of speed ``V`` (m/s) and lookahead ``D`` (m)."""

    speed: float
    lookahead: float

    def f(self, e):
        """``V e / sqrt(e^2 + D^2)``: the commanded normal speed towards the curve at distance ``e``."""
        return self.speed * np.asarray(e) / np.sqrt(np.asarray(e) ** 2 + self.lookahead**2)

    def ultimate_bound(self, eta_bar: float) -> float:
        """``e* = D eta_bar / sqrt(V^2 - eta_bar^2)`` (m); infinite when ``eta_bar >= V``.

        Examples
        --------
        >>> round(Gains(1.0, 4.0).ultimate_bound(0.6), 6)
        3.0
        """
        if not eta_bar < self.speed:
            return math.inf
        return self.lookahead * eta_bar / math.sqrt(self.speed**2 - eta_bar**2)

    def linear_rate(self, eta_bar: float) -> float:
        """``f'(e*) = (V^2 - eta_bar^2)^(3/2) / (V^2 D)`` (1/s): the rate of the approach to ``e*``."""
        if not eta_bar < self.speed:
            return 0.0
        return (self.speed**2 - eta_bar**2) ** 1.5 / (self.speed**2 * self.lookahead)

    def rate_from(self, e0: float, eta_bar: float) -> float:
        """``kappa`` (1/s) of the exponential envelope from ``|e| = e0`` down to ``e*``: the chord of ``f``
        between ``e*`` and ``e0`` (below ``f`` there, ``f`` being concave), the linear rate at ``e*``."""
        bound = self.ultimate_bound(eta_bar)
        if not math.isfinite(bound):
            return 0.0
        if e0 <= bound * (1 + 1e-9) + 1e-12:
            return self.linear_rate(eta_bar)
        return float((self.f(e0) - eta_bar) / (e0 - bound))

    def envelope(self, t: np.ndarray, e0: float, eta_bar: float, window: float = 0.0) -> np.ndarray:
        """``e* + (e0 - e*)+ exp(-kappa t)``: the bound on ``|e|`` at times ``t`` after ``|e| = e0``; with
        ``window`` > 0 the bound on the window ends of the sampled system (windows of that length),
        ``e* + (e0 - e*)+ (1 + kappa window)^(-t/window)`` (implicit Euler of the same inequality: its
        decay is a little slower, and tends to the exponential as the window shrinks)."""
        bound = self.ultimate_bound(eta_bar)
        excess = max(e0 - bound, 0.0)
        kappa, t = self.rate_from(e0, eta_bar), np.asarray(t)
        if window > 0:
            return bound + excess * (1 + kappa * window) ** (-t / window)
        return bound + excess * np.exp(-kappa * t)

    def tolerable(self, distance: float) -> float:
        """The largest ``eta_bar`` whose ultimate bound is ``distance``: ``f(distance)``."""
        return float(self.f(distance))


def design_gains(config: VerifyConfig, plume=None) -> Gains:
    """``V`` and ``D`` of the config: ``D`` = lookahead / guidance_gain (the shaft lag the design's);
    ``V`` = ``|v_d|``, or with the exact ``plume`` the speed the guidance slows to on the c0 curve's
    tightest bend (:func:`plumecosim.physics.robust.feasible_speed`, at least ``speed_min``)."""
    p = config.parameters(config.vessel_variant or ROBUST)
    speed = abs(parameter(p, "v_d"))
    if plume is not None:
        points = plume.level_points(parameter(p, "c0"), 16, config.time)
        _, grad, hess = plume.sample(points[:, 0], points[:, 1], config.time)
        n = grad / np.linalg.norm(grad, axis=1)[:, None]
        tangent = np.column_stack([n[:, 1], -n[:, 0]])
        curvature = np.abs(np.einsum("ni,nij,nj->n", tangent, hess, tangent)) / np.linalg.norm(grad, axis=1)
        feasible = float(robust.feasible_speed(float(curvature.max()), 0.0, p))
        speed = min(speed, max(feasible, parameter(p, "speed_min")))
    return Gains(speed, parameter(p, "lookahead") / parameter(p, "guidance_gain"))


def certificate(
    config: VerifyConfig,
    plume=None,
    patrol_distance: float = 0.0,
    direction_std: float = 0.0,
    sigmas: float = 3.0,
) -> dict[str, Any]:
    """The ISS bound of a config (verify's check "convergence" of the robust variant).

    The a-priori ``eta_bar`` is the sum of three terms from the config's own figures:
    the hull loop's, ``f(patrol_distance)`` (the disturbance that holds the patrol through the vessel's
    equations, check 5, ``patrol_distance`` from the curve); the gradient estimate's direction error,
    ``V sin(sigmas * direction_std)`` (check 4's noise gain, rad); and the curve's own normal speed,
    ``(1 - curve_motion_ff) max |c_t|/|grad c|`` on the exact plume's c0 curve. Passed when that
    ``eta_bar`` is below ``V / sqrt(2)``, i.e. the bound is within the lookahead (``e* <= D``: the loop
    stays where the guidance turns towards the curve by at most 45 degrees, its near-proportional
    range); ``within_lock`` says whether the bound is within :data:`LOCK_DISTANCE` as well.
    """
    p = config.parameters(config.vessel_variant or ROBUST)
    gains = design_gains(config, plume)
    curve_speed = 0.0
    if plume is not None:
        points = plume.level_points(parameter(p, "c0"), 16, config.time)
        _, grad, _ = plume.sample(points[:, 0], points[:, 1], config.time)
        c_t = plume.time_derivative(points[:, 0], points[:, 1], config.time)
        curve_speed = float(np.max(np.abs(c_t) / np.linalg.norm(grad, axis=1)))
    terms = {
        "hull_loop_m_s": gains.tolerable(patrol_distance),
        "gradient_direction_m_s": gains.speed * math.sin(min(sigmas * direction_std, math.pi / 2)),
        "curve_normal_speed_m_s": (1 - parameter(p, "curve_motion_ff")) * curve_speed,
    }
    eta_bar = sum(terms.values())
    bound = gains.ultimate_bound(eta_bar)
    return {
        "inequality": "d|e|/dt <= -V |e|/sqrt(e^2 + D^2) + eta_bar",
        "speed_V_m_s": gains.speed,
        "lookahead_D_m": gains.lookahead,
        "eta_bar_terms": terms,
        "eta_bar_m_s": eta_bar,
        "ultimate_bound_m": bound,
        "rate_per_s": gains.linear_rate(eta_bar),
        "rate_near_curve_per_s": gains.linear_rate(0.0),
        "eta_bar_for_lock_m_s": gains.tolerable(LOCK_DISTANCE),
        "lock_distance_m": LOCK_DISTANCE,
        "assumptions": list(ASSUMPTIONS),
        "within_lock": bool(bound <= LOCK_DISTANCE),
        "passed": bool(eta_bar < gains.speed / math.sqrt(2)),
    }


def _lookahead(signals: Mapping[str, np.ndarray], p: np.ndarray) -> np.ndarray:
    """The guidance's lookahead at each sample: the design's, scheduled on the identified shaft lag
    (``robust_state``'s ``shaft_gain``, as :func:`plumecosim.physics.robust.robust_tick` does)."""
    base = parameter(p, "lookahead") / parameter(p, "guidance_gain")
    name = f"controller.robust_state[{robust.STATE['shaft_gain'].start + 1}]"
    if name not in signals:
        return np.full(len(signals["time"]), base)
    gain = np.clip(np.asarray(signals[name], float), 1e-9, 1 - 1e-9)
    tau = -parameter(p, "control_period") / np.log1p(-gain)
    rho = np.maximum(tau / parameter(p, "propeller_time_constant"), 1.0) ** parameter(p, "lag_schedule")
    started = np.asarray(signals[name], float) > 0
    return np.where(started, base * rho, base)


def evaluate_run(
    signals: Mapping[str, np.ndarray],
    controller: Mapping[str, float],
    window: float = 0.2,
    after: float = 0.0,
) -> dict[str, Any]:
    """The certificate on a recorded run of the robust controller.

    ``signals``: the recorded signals (``time``, ``plume.level_distance``, ``plume.level_found``,
    ``plume.grad_x/y_vessel``, ``usv.u``, ``usv.v``, ``usv.psi``, ``controller.ur_x/y`` (the commanded
    velocity over ground), ``controller.grad_x/y``, ``controller.mode``, ``controller.robust_state[..]``);
    ``controller`` the controller's parameters (the missing ones take their defaults); ``window`` (s) the
    plume's transport period (the curve moves in its steps); ``after`` (s): ``t_a`` is sought from then on
    (0: from the start; the metrics' transient: the certificate of the patrol).

    With ``n`` the true gradient's direction at the vessel (into the curve), ``g`` the velocity over
    ground, ``g_c`` the commanded one, over each window ``[t_k, t_k + tau]``: ``eta`` is the sampled
    system's disturbance, ``e(t_k + tau) + tau f(e(t_k + tau)) = e(t_k) + tau eta`` (the implicit Euler
    step of ``de/dt = -f(e) + eta``, so the bound holds exactly on the window ends; within ``O(tau V/D)``
    of the window's mean); ``eta = eta_hull + eta_guidance`` with ``eta_hull = -n.(g - g_c)`` (window
    mean: the hull loop's velocity tracking along the normal) and ``eta_guidance`` the rest, of which
    ``sigma = -de/dt - n.g`` is the curve's outward normal speed at the vessel. ``V`` is the smallest
    commanded speed ``|g_c|`` from ``t_a`` on, ``D`` the largest lookahead (:data:`ASSUMPTIONS`).
    ``t_a`` is the first window start at or after ``after`` from which A1, A2 hold and
    ``eta_bar < V``. Also the sups of the terms (``eta_hull``, ``eta_guidance``, ``sigma``, the hull's
    speed error and ``V sin`` of its course error, ``V sin`` of the gradient estimate's direction
    error), and whether the envelope (:meth:`Gains.envelope` with the window) from every window
    start from ``t_a`` on held at every later window end (``violations``, beyond ``tolerance_m`` =
    1e-6 m of round-off).
    """
    p = np.array(law.parameter_vector({**controller, "law_variant": ROBUST}))
    t = np.asarray(signals["time"], float)
    e = np.asarray(signals["plume.level_distance"], float)
    found = np.asarray(signals["plume.level_found"], bool)
    mode = np.asarray(signals["controller.mode"], float)
    grad = np.column_stack([signals["plume.grad_x_vessel"], signals["plume.grad_y_vessel"]]).astype(float)
    n = grad / np.maximum(np.linalg.norm(grad, axis=1), 1e-12)[:, None]
    psi, u, v = (np.asarray(signals[k], float) for k in ("usv.psi", "usv.u", "usv.v"))
    g = np.column_stack([u * np.cos(psi) - v * np.sin(psi), u * np.sin(psi) + v * np.cos(psi)])
    g_c = np.column_stack([signals["controller.ur_x"], signals["controller.ur_y"]]).astype(float)
    estimate = np.column_stack([signals["controller.grad_x"], signals["controller.grad_y"]]).astype(float)
    step = float(np.median(np.diff(t)))
    m = max(1, int(round(window / step)))
    starts = np.arange(0, len(t) - m, m)
    ends = starts + m
    tau = t[ends] - t[starts]
    ok = (mode == law.MODE_TRACK) & found & np.isfinite(e)
    # the first sample from which A1 and A2 hold to the end
    bad = np.flatnonzero(~ok | (t < after))
    first_ok = int(bad[-1] + 1) if bad.size else 0
    result: dict[str, Any] = {
        "assumptions": list(ASSUMPTIONS),
        "window_s": float(tau.mean()) if tau.size else 0,
    }
    candidates = starts[starts >= first_ok]
    if candidates.size < 2:
        return {
            **result,
            "assumptions_held": False,
            "reason": "A1/A2: the controller never tracks to the end",
        }
    lookahead = float(np.max(_lookahead(signals, p)[first_ok:]))
    speed = float(np.min(np.linalg.norm(g_c[first_ok:], axis=1)))
    gains = Gains(speed, lookahead)

    def mean(values: np.ndarray) -> np.ndarray:  # trapezoid mean over each window
        cum = np.concatenate([[0.0], np.cumsum(0.5 * (values[1:] + values[:-1]) * np.diff(t))])
        return (cum[ends] - cum[starts]) / tau

    rate = (e[ends] - e[starts]) / tau
    n_g, n_gc = np.sum(n * g, axis=1), np.sum(n * g_c, axis=1)
    # the sampled system's disturbance: e_end + tau f(e_end) = e_start + tau eta (implicit Euler of the
    # inequality, so that the bound holds exactly on the window ends; within O(tau f') of the mean)
    eta = rate + gains.f(e[ends])
    eta_hull = -mean(n_g - n_gc)
    sigma = -rate - mean(n_g)
    eta_guidance = eta - eta_hull
    cross = estimate[:, 0] * grad[:, 1] - estimate[:, 1] * grad[:, 0]
    direction = np.abs(np.arctan2(cross, np.sum(estimate * grad, axis=1)))
    speed_error = np.abs(np.linalg.norm(g, axis=1) - np.linalg.norm(g_c, axis=1))
    course = np.abs(np.angle((g[:, 0] + 1j * g[:, 1]) * np.conj(g_c[:, 0] + 1j * g_c[:, 1])))
    # eta_bar from each window start on (a suffix maximum), and the first start where it is below V
    tail = np.maximum.accumulate(np.abs(eta)[::-1])[::-1]
    valid = (starts >= first_ok) & (tail < speed)
    if not valid.any():
        return {
            **result,
            "assumptions_held": False,
            "reason": f"A3: sup|eta| = {float(tail[starts >= first_ok].min()):.3g} m/s >= V = {speed:.3g}",
            "speed_V_m_s": speed,
            "lookahead_D_m": lookahead,
        }
    a = int(np.argmax(valid))
    t_a, eta_bar = float(t[starts[a]]), float(tail[a])
    bound = gains.ultimate_bound(eta_bar)
    after = t >= t_a
    # the envelope from every later window start, checked at every later window end
    tolerance, violations, worst = 1e-6, 0, -math.inf
    for j in range(a, len(starts)):
        later = np.arange(j, len(starts))
        e0 = abs(e[starts[j]])
        allowed = gains.envelope(t[ends[later]] - t[starts[j]], e0, float(tail[j]), float(tau.mean()))
        excess = np.abs(e[ends[later]]) - allowed
        violations += int(np.sum(excess > tolerance))

        worst = max(worst, float(excess.max()))
    sl = slice(first_ok, None)
    return {
        **result,
        "assumptions_held": True,
        "t_assumptions_s": t_a,
        "speed_V_m_s": speed,
        "lookahead_D_m": lookahead,
        "eta_bar_m_s": eta_bar,
        "eta_bar_terms": {
            "hull_loop_m_s": float(np.max(np.abs(eta_hull[a:]))),
            "guidance_m_s": float(np.max(np.abs(eta_guidance[a:]))),
            "of_which_curve_normal_speed_m_s": float(np.max(np.abs(sigma[a:]))),
            "hull_speed_error_m_s": float(np.max(speed_error[sl][t[sl] >= t_a])),
            "hull_course_error_V_sin_m_s": float(
                speed * np.max(np.sin(np.minimum(course[sl][t[sl] >= t_a], math.pi / 2)))
            ),
            "gradient_direction_V_sin_m_s": float(
                speed * np.max(np.sin(np.minimum(direction[sl][t[sl] >= t_a], math.pi / 2)))
            ),
        },
        "ultimate_bound_m": bound,
        "rate_per_s": gains.linear_rate(eta_bar),
        "distance_at_t_assumptions_m": float(abs(e[starts[a]])),
        "predicted_sup_m": max(bound, float(abs(e[starts[a]]))),
        "measured_sup_m": float(np.max(np.abs(e[after]))),
        "measured_sup_window_ends_m": float(np.max(np.abs(e[ends[a:]]))),
        "measured_final_sup_m": float(np.max(np.abs(e[t >= t[-1] - 0.25 * (t[-1] - t_a)]))),
        "violations": violations,
        "worst_excess_m": worst,
        "tolerance_m": tolerance,
        "bound_held": violations == 0,
    }
