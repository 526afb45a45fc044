"""The vessel-aware controller (``law_variant`` 2, "robust"), written once as casadi expressions.

The Controller FMU (``models/controller/generate.py``), :mod:`plumecosim.verify` and the tests use
the functions below; the design and its argument are in ``models/controller/readme.md`` (section
"Robust variant"). Pieces, in the order one tick runs them:

* :func:`field_filter` -- a Kalman filter on the local quadratic model of the field at the sensor
  centroid, ``theta = [c, grad_x, grad_y, H_xx, H_xy, H_yy]``, fusing the four readings of every tick
  at their world positions; its process model is the plume's advection-diffusion: the quadratic is
  carried by the measured current, its value changes by ``k lap`` per second, and it is re-expanded
  about the next centroid as the vessel moves. Covariance ``P`` (6 x 6) in the state.
* :func:`level_guidance` -- the guidance field at the offset point ``z``: the level curve's tangent at
  the patrol speed, turned towards the curve by ``atan(e / lookahead)`` (``e`` the estimated distance
  to the curve), plus the curve's own normal motion; :func:`circle_guidance` the same for a circle
  (search spiral, re-acquisition arc).
* :func:`vessel_command` -- dynamic inversion of the offset point through the hull model of
  :mod:`plumecosim.physics.usv` (imported: surge force and yaw moment from the wanted acceleration of
  ``z``), then the controller's thrust allocation and shaft-lag lead
  (:func:`plumecosim.physics.controller.allocate`, :func:`~plumecosim.physics.controller.shaft_lead`).
* :func:`robust_tick` -- one tick: filter, mode logic with hysteresis (track / search / re-acquire),
  guidance, vessel command. Its whole memory is one state vector (:data:`STATE`).

Frames: world ENU, heading ``psi`` counter-clockwise from +x, body y to port.

Examples
--------
>>> import numpy as np
>>> from plumecosim.physics import controller as law
>>> p = law.parameter_vector({"law_variant": 2})
>>> state = np.zeros(STATE_SIZE)
>>> sx, sy = np.array([0.9, 0.0, -0.9, 0.0]), np.array([-12.0, -11.4, -12.0, -12.6])
>>> out = robust_tick()(30 + 2 * (sy + 12), sx, sy, [0, -12, 0], [1, 0, 0], [0, 0], [0, 0], state, p)
>>> int(out[9]), bool(np.all(np.isfinite(np.asarray(out[11]))))  # the first tick searches
(1, True)
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from plumecosim.physics import controller as law
from plumecosim.physics import usv

MODE_TRACK, MODE_SEARCH, MODE_INVALID, MODE_REACQUIRE = law.MODE_TRACK, law.MODE_SEARCH, law.MODE_INVALID, 3

#: The robust tick's state vector: name -> slice. ``started`` is 0 before the first tick.
_LAYOUT = (
    ("started", 1),
    ("theta", 9),  # c, grad_x, grad_y, H_xx, H_xy, H_yy at the previous centroid; 3 sensor contrasts
    ("covariance", 45),  # P, upper triangle row by row
    ("centroid", 2),  # sensor centroid of the previous tick
    ("mode", 1),
    ("timer", 1),  # s: how long the condition that would change the mode has held
    ("arc_time", 1),  # s: time on the re-acquisition arc
    ("circle", 3),  # centre x, y and radius of the search / re-acquisition circle
    ("integral", 2),  # integrals of the surge speed and yaw rate errors (m, rad)
    ("turn_moments", 2),  # discounted sums of the normal's turn times the distance along the curve, and
    # of that distance squared: the curve's curvature (1/m) is their ratio
    ("reference", 2),  # the filtered virtual controls nu_ref (m/s), omega_ref (rad/s)
    ("course_integral", 1),  # integral of the course error (rad.s)
    ("flown_curvature", 1),  # yaw rate over surge speed, low-passed (1/m)
    ("shaft_previous", 2),  # measured shaft speeds of the previous tick (rev/s)
    ("command_previous", 2),  # shaft commands of the previous tick (rev/s)
    ("shaft_gain", 1),  # identified 1 - exp(-T/tau) of the shafts' lag
    ("shaft_information", 1),  # its recursive least squares' covariance ((rev/s)^-2)
)
STATE: dict[str, slice] = {}
_at = 0
for _name, _size in _LAYOUT:
    STATE[_name] = slice(_at, _at + _size)
    _at += _size
STATE_SIZE = _at
#: The integrity tick's own state vector (``law_variant`` 3, :func:`integrity_tick`): name -> slice.
_INTEGRITY_LAYOUT = (
    ("bank_theta", 4 * 9),  # the four filters blind to one reading each: theta of filter j at 9 j
    ("bank_covariance", 4 * 45),  # their covariances, packed as in STATE, filter j at 45 j
    ("blind", 4),  # windowed squared residual of reading j against filter j, over its variance
    ("own", 4),  # windowed NIS per degree of freedom of filter j (its three readings)
    ("consistency", 1),  # windowed NIS per degree of freedom of the main filter
    ("isolated", 1),  # 0, or the reading 1-4 the main filter leaves out
    ("candidate", 1),  # the best fault candidate of the last tick (0: none)
    ("candidate_time", 1),  # s it has been the best
    ("recover_time", 1),  # s the isolated reading has agreed with its blind filter
    ("honest_time", 1),  # s the conditions of the reported track have held
    ("noise", 1),  # ppb: the readings' noise the filters use (0 before the first tick)
    ("noise_weight", 1),  # the information its estimate has summed: readings, each weighted by
    # (noise^2 / (noise^2 + h P h^T))^2, the share of its innovation's variance the noise is
    ("previous", 4),  # the readings of the previous tick (ppb)
    ("flat", 4),  # windowed squared change of each reading from one tick to the next (ppb^2)
    ("flat_expected", 4),  # windowed squared change expected of it: the field's along its path and
    # the noise's, each less noise_min^2 (ppb^2)
    ("headroom", 1),  # share of the outer propeller's thrust kept free beyond thrust_margin
    ("spin_turn", 1),  # rad the hull has turned (either way) since its surge fell below spin_speed
    ("spin_gradient", 2),  # the (corrected) gradient estimate summed over that time (ppb/m.s) ...
    ("spin_body", 2),  # ... and in the hull's frame (forward, to port)
    ("spin_heading", 2),  # the sums of cos(psi), sin(psi) over that time (s)
    ("spin_time", 1),  # s of those sums
    ("spin_contrast", 1),  # ppb/m: the hull-fixed gradient to port the traps have measured
    ("escape_time", 1),  # s the guidance still steers by the gradient held at the last trap
    ("escape_gradient", 2),  # that gradient: the sum's mean over the full turn (ppb/m)
    ("calibration_phase", 1),  # 0 waiting for the first lock, 1 turning on the spot, 2 done
    ("calibration_time", 1),  # s the lock has held (waiting) or the turn has lasted (turning)
    ("calibration_turned", 1),  # rad the hull has turned in the calibration turn
    ("calibration_sums", 2 * 9),  # its least squares, pairs (2, 4) then (1, 3): A's upper triangle, b
    ("calibration_contrast", 1),  # the relative contrast of unit 2 over unit 4 taken off the readings
    ("current_filtered", 2),  # the measured current low-passed over CURRENT_MEMORY (m/s)
    ("current_turn", 1),  # its turn rate, low-passed likewise (rad/s)
)
INTEGRITY: dict[str, slice] = {}
_at = 0
for _name, _size in _INTEGRITY_LAYOUT:
    INTEGRITY[_name] = slice(_at, _at + _size)
    _at += _size
INTEGRITY_SIZE = _at
MODE_APPROACH, MODE_DEGRADED, MODE_CALIBRATE = 4, 5, 6
#: How many readings' worth of information the told noise (kf_noise) starts the noise estimate with.
NOISE_PRIOR_READINGS = 8.0
#: The most one tick's normalised statistic counts in the integrity tick's windows.
WINDOW_CLIP = 100.0
#: An isolated reading whose windowed residual against the filter blind to it is at least this is
#: grossly wrong: no other candidate replaces it while it is still one (the filters that fuse it fit
#: their three readings and look consistent, so the bank's agreement cannot tell against it).
GROSS_RESIDUAL = 0.5 * WINDOW_CLIP
#: The prior standard deviations of the field filter at its first tick (c, gradient, Hessian,
#: sensor contrasts).
PRIOR_STD = (5.0, 5.0, 2.0, 1.0)  # ppb, ppb/m, ppb/m2, ppb
#: The calibration contrasts the filter estimates, one column each: half the offset of unit 1 against
#: unit 3 (for the default diamond the bow against the stern, which the vessel's forward motion makes
#: observable: both pass the same water); the fore-aft pair against the side pair; and half the offset
#: of unit 2 against unit 4 (port against starboard: only with ``kf_side_prior`` > 0, the integrity
#: variant's): on a steady heading it trades against the gradient across the track
#: (``tests/test_side_contrast.py``); the mean offset cannot be told from the field at all
#: (``models/controller/readme.md``).
CONTRASTS = ((1.0, 1.0, 0.0), (0.0, -1.0, 1.0), (-1.0, 1.0, 0.0), (0.0, -1.0, -1.0))
#: The spin trap's hull-fixed gradient is solved for only when the headings it was seen at spread:
#: the length of their mean unit vector at most this (a uniform half turn gives 2/pi, a full one 0).
SPIN_SPREAD = 0.7
#: The prior (and largest) covariance of the identified shaft gain 1 - exp(-T/tau), (rev/s)^-2.
SHAFT_PRIOR = 1e-3
#: The state's entries that are discrete (mode, timers): verify holds them when it linearises.
DISCRETE = ("started", "mode", "timer", "arc_time")

#: The field filter's unknowns: the local quadratic (6) and the calibration contrasts.
N_THETA = 6 + len(CONTRASTS[0])
#: The port-starboard contrast's entry in theta (the last column of :data:`CONTRASTS`), and the
#: fluorometers (0-based) it offsets.
SIDE = N_THETA - 1
SIDE_UNITS = tuple(i for i, row in enumerate(CONTRASTS) if row[-1])
_TRIANGLE = [(i, j) for i in range(N_THETA) for j in range(i, N_THETA)]


def _unpack_covariance(flat: ca.SX) -> ca.SX:
    matrix = ca.SX.zeros(N_THETA, N_THETA)
    for k, (i, j) in enumerate(_TRIANGLE):
        matrix[i, j] = flat[k]
        matrix[j, i] = flat[k]
    return matrix


def covariance_matrix(flat) -> np.ndarray:
    """The field filter's covariance (``N x N``) from its packed upper triangle (as in :data:`STATE`)."""
    matrix = np.zeros((N_THETA, N_THETA))
    for k, (i, j) in enumerate(_TRIANGLE):
        matrix[i, j] = matrix[j, i] = flat[k]
    return matrix


def _pack_covariance(matrix: ca.SX) -> ca.SX:
    return ca.vertcat(*[0.5 * (matrix[i, j] + matrix[j, i]) for i, j in _TRIANGLE])


def design_vessel(p: ca.SX) -> dict[str, ca.SX]:
    """The hull model the robust variant is designed on, as :mod:`plumecosim.physics.usv` parameters,
    from the controller's parameter vector ``p`` (defaults: the vessel's own, one source)."""
    par = law.unpack(p)
    return {
        "mass_hull": par["design_mass"],
        "mass_payload": 0 * par["design_mass"],
        "inertia_z": par["design_inertia_yaw"],
        "added_mass_x": par["design_added_mass_surge"],
        "added_mass_y": par["design_added_mass_sway"],
        "added_inertia_z": par["design_added_inertia_yaw"],
        "damping_x_linear": par["damping_surge_linear"],
        "damping_x_quadratic": par["damping_surge_quadratic"],
        "damping_y_linear": par["design_damping_sway_linear"],
        "damping_y_quadratic": par["design_damping_sway_quadratic"],
        "damping_z_linear": par["damping_yaw_linear"],
        "damping_z_quadratic": par["damping_yaw_quadratic"],
    }


def quadratic_rows(dx: ca.SX, dy: ca.SX) -> ca.SX:
    """Rows ``[1, dx, dy, dx^2/2, dx dy, dy^2/2]``: the local quadratic model's value at offsets (dx, dy)."""
    ones = ca.DM.ones(dx.numel(), 1)
    return ca.horzcat(ones, dx, dy, 0.5 * dx**2, dx * dy, 0.5 * dy**2)


def transition(delta: ca.SX, period: ca.SX, diffusivity: ca.SX, hessian_time: ca.SX) -> ca.SX:
    """The field filter's process model ``theta_next = F theta`` (7 x 7).

    ``delta`` = the new expansion point minus the old one minus ``current * period``: the quadratic
    is carried by the current (advection is a translation), re-expanded about the new point, and its
    value grows by ``diffusivity * lap * period`` (diffusion of a quadratic changes only its value).
    The sensor contrast is constant.
    """
    dx, dy = delta[0], delta[1]
    kt = diffusivity * period
    a = ca.exp(-period / hessian_time)
    field = ca.vertcat(
        ca.horzcat(1, dx, dy, 0.5 * dx**2 + kt, dx * dy, 0.5 * dy**2 + kt),
        ca.horzcat(0, 1, 0, dx, dy, 0),
        ca.horzcat(0, 0, 1, 0, dx, dy),
        ca.horzcat(0, 0, 0, a, 0, 0),
        ca.horzcat(0, 0, 0, 0, a, 0),
        ca.horzcat(0, 0, 0, 0, 0, a),
    )
    return ca.diagcat(field, ca.DM.eye(N_THETA - 6))


def process_noise(period: ca.SX, p: ca.SX) -> ca.SX:
    """``Q``: random walks of the quadratic's value, gradient and Hessian over one period."""
    par = law.unpack(p)
    walk = ca.vertcat(
        par["kf_walk_c"],
        par["kf_walk_grad"],
        par["kf_walk_grad"],
        *([par["kf_walk_hessian"]] * 3),
        par["kf_walk_contrast"],
        par["kf_walk_contrast"],
        ca.if_else(par["kf_side_prior"] > 0, par["kf_walk_side"], 0),
    )
    return ca.diag(walk**2 * period)


def field_filter(masked: bool = False) -> ca.Function:
    """One tick of the Kalman filter on the local quadratic field model.

    ``(theta[N_THETA], covariance[N_THETA (N_THETA + 1) / 2], centroid_old[2], c[4], sensor_x[4], sensor_y[4],
    current[2], p, first) -> (theta_next, covariance_next, centroid[2], restarted)``: predict from the old
    centroid to the new one over ``control_period`` (:func:`transition`, :func:`process_noise`), then update
    with the four readings at their positions (noise ``kf_noise`` each; Joseph form, so ``P`` stays symmetric
    positive definite). The filter restarts from its prior (``restarted`` = 1) when ``first`` > 0.5 or the
    normalised innovation squared of the prediction (chi-squared with 4 degrees of freedom when the model
    holds) exceeds ``kf_restart``: a prediction the readings contradict that much (the sensors' start
    transient, a fault, a jump of the plume) is dropped rather than averaged in; the prior is ``c`` the mean
    reading, the gradient of the plane through the four readings, Hessian and contrasts zero, standard
    deviations :data:`PRIOR_STD` (the port-starboard contrast's ``kf_side_prior``).

    ``masked`` (the integrity variant, ``law_variant`` 3): two more inputs, ``use[4]`` (1: the reading
    is fused, 0: its row is dropped from the update, the restart's plane and mean) and ``noise`` (the
    readings' standard deviation, in place of ``kf_noise``), and three more outputs: ``nis``, the
    normalised innovation squared of the used readings against the prediction (chi-squared with
    ``sum(use)`` degrees of freedom when the model holds; before a restart), ``residual[4]``, each
    reading's own squared prediction residual over its variance ``(c_i - h_i theta)^2 / (h_i P h_i^T +
    noise^2)`` (also for a reading not used: what the filter predicts for it), and ``innovation[4]``,
    the readings minus their prediction.
    """
    theta, flat = ca.SX.sym("theta", N_THETA), ca.SX.sym("covariance", len(_TRIANGLE))
    centroid_old, c = ca.SX.sym("centroid_old", 2), ca.SX.sym("c", 4)
    sx, sy, current = ca.SX.sym("sensor_x", 4), ca.SX.sym("sensor_y", 4), ca.SX.sym("current", 2)
    p, first = ca.SX.sym("p", len(law.PARAMETER_NAMES)), ca.SX.sym("first")
    use, noise_std = ca.SX.sym("use", 4), ca.SX.sym("noise")
    par = law.unpack(p)
    period = par["control_period"]
    centroid = ca.vertcat(ca.sum1(sx), ca.sum1(sy)) / 4
    transition_matrix = transition(
        centroid - centroid_old - par["kf_advection"] * current * period,
        period,
        par["kf_diffusion"] * par["k"],
        par["kf_hessian_time"],
    )
    rows = ca.horzcat(quadratic_rows(sx - centroid[0], sy - centroid[1]), ca.DM(CONTRASTS))
    noise = par["kf_noise"] ** 2 * ca.DM.eye(4)
    predicted = transition_matrix @ theta
    covariance = transition_matrix @ _unpack_covariance(flat) @ transition_matrix.T + process_noise(period, p)
    if masked:
        # a dropped reading's row and innovation are zero and its noise 1: S is block-diagonal, the
        # reading gets no gain, and the update is exactly that of the used readings alone
        all_rows, all_noise = rows, noise_std**2
        rows = ca.diag(use) @ rows
        noise = ca.diag(use * noise_std**2 + (1 - use))
        raw = c - all_rows @ predicted
        spread = ca.vertcat(*[all_rows[i, :] @ covariance @ all_rows[i, :].T for i in range(4)])
        residual = raw**2 / (spread + all_noise)
    innovation = c - rows @ predicted
    if masked:
        innovation = use * innovation
    consistency = ca.dot(innovation, ca.solve(rows @ covariance @ rows.T + noise, innovation))
    prior = ca.vertcat(
        PRIOR_STD[0],
        PRIOR_STD[1],
        PRIOR_STD[1],
        *([PRIOR_STD[2]] * 3),
        PRIOR_STD[3],
        PRIOR_STD[3],
        par["kf_side_prior"],
    )
    plane = rows[:, 0:3]
    start = ca.vertcat(ca.solve(plane.T @ plane, plane.T @ c), ca.DM.zeros(N_THETA - 3, 1))
    restart = ca.logic_or(first > 0.5, consistency > par["kf_restart"])
    predicted = ca.if_else(restart, start, predicted)
    covariance = ca.if_else(restart, ca.diag(prior**2), covariance)
    innovation = c - rows @ predicted
    if masked:
        innovation = use * innovation
    gain = ca.solve(rows @ covariance @ rows.T + noise, rows @ covariance).T
    theta_next = predicted + gain @ innovation
    reduce = ca.DM.eye(N_THETA) - gain @ rows
    covariance_next = reduce @ covariance @ reduce.T + gain @ noise @ gain.T
    names_in = ["theta", "covariance", "centroid_old", "c", "sensor_x", "sensor_y", "current", "p", "first"]
    names_out = ["theta_next", "covariance_next", "centroid", "restarted"]
    if masked:
        return ca.Function(
            "masked_field_filter",
            [theta, flat, centroid_old, c, sx, sy, current, p, first, use, noise_std],
            [
                theta_next,
                _pack_covariance(covariance_next),
                centroid,
                restart,
                consistency,
                residual,
                raw,
                spread,
            ],
            [*names_in, "use", "noise"],
            [*names_out, "nis", "residual", "innovation", "spread"],
        )
    return ca.Function(
        "field_filter",
        [theta, flat, centroid_old, c, sx, sy, current, p, first],
        [theta_next, _pack_covariance(covariance_next), centroid, restart],
        names_in,
        names_out,
    )


def local_field(theta: ca.SX, centroid: ca.SX, point: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """``(c, grad, hessian)`` of the local quadratic ``theta`` (about ``centroid``) at ``point``."""
    hessian = ca.vertcat(ca.horzcat(theta[3], theta[4]), ca.horzcat(theta[4], theta[5]))
    d = point - centroid
    grad = theta[1:3] + hessian @ d
    return theta[0] + ca.dot(theta[1:3], d) + 0.5 * ca.dot(d, hessian @ d), grad, hessian


def footprint_mean(hessian: ca.SX, sx: ca.SX, sy: ca.SX) -> ca.SX:
    """The mean of ``d_i^T H d_i / 2`` over the four sensors at world positions ``(sx, sy)``, ``d_i``
    from their centroid: what the mean reading exceeds the value at the centroid by on a quadratic
    field (the same wherever the layout is moved without turning it)."""
    dx, dy = sx - ca.sum1(sx) / 4, sy - ca.sum1(sy) / 4
    return ca.sum1(0.5 * (hessian[0, 0] * dx**2 + 2 * hessian[0, 1] * dx * dy + hessian[1, 1] * dy**2)) / 4


def curve_distance(point: ca.SX, centroid: ca.SX, distance: ca.SX, normal: ca.SX, curvature: ca.SX) -> ca.SX:
    """The signed distance (positive on the side of ``normal``) of ``point`` from the local curve model:
    the circle of ``curvature`` (1/m, positive when it bends towards ``normal``) that passes ``distance``
    from ``centroid`` along ``-normal``, tangent there to ``normal`` turned clockwise.

    With ``s``, ``h`` the coordinates of ``point`` along the tangent and the normal from the curve's
    point nearest the centroid, ``e = (2 h - k (s^2 + h^2)) / (1 + sqrt(k^2 s^2 + (1 - k h)^2))``
    (the distance to the circle, written so that it stays exact and smooth as ``k`` -> 0: ``e = h``)."""
    w = point - centroid
    tangent = ca.vertcat(normal[1], -normal[0])
    s, h = ca.dot(tangent, w), ca.dot(normal, w) + distance
    k = curvature
    return (2 * h - k * (s**2 + h**2)) / (1 + ca.sqrt(k**2 * s**2 + (1 - k * h) ** 2))


def level_guidance(
    level_error: ca.SX, grad: ca.SX, lap: ca.SX, current: ca.SX, par: dict[str, ca.SX]
) -> tuple[ca.SX, ca.SX]:
    """``(velocity, distance)``: the wanted velocity over ground of a point where the field exceeds the
    tracked level by ``level_error`` (ppb) with gradient ``grad`` and Laplacian ``lap``.

    ``n = grad/|grad|`` (towards higher concentration), ``t = sign(v_d) A^T n`` (counter-clockwise
    around a maximum for ``v_d`` > 0), ``e = level_error/|grad|`` the distance to the curve along the
    normal, ``alpha = atan(e/lookahead)``:
    ``velocity = |v_d| (cos(alpha) t - sin(alpha) n) + w n``, ``w = curve_motion_ff (v.grad - k lap)/|grad|``
    the curve's own normal velocity (the PDE's: a point moving with it keeps its level). Along it
    ``d/dt (c - c0) = -|v_d| |grad| sin(alpha)`` (verify shows it symbolically).
    """
    gn = ca.fmax(ca.norm_2(grad), par["grad_off"])
    normal = grad / gn
    tangent = ca.sign(par["v_d"]) * ca.vertcat(normal[1], -normal[0])
    distance = level_error / gn
    hyp = ca.sqrt(distance**2 + par["lookahead"] ** 2)
    cos_a, sin_a = par["lookahead"] / hyp, distance / hyp
    drift = par["curve_motion_ff"] * (ca.dot(current, grad) - par["k"] * lap) / gn
    velocity = ca.fabs(par["v_d"]) * (cos_a * tangent - sin_a * normal) + drift * normal
    return velocity, distance


def circle_guidance(point: ca.SX, circle: ca.SX, speed: ca.SX, par: dict[str, ca.SX]) -> ca.SX:
    """The wanted velocity at ``point`` to go round ``circle = [x, y, radius]`` counter-clockwise (for
    ``v_d`` > 0) at ``speed``, turned towards the circle by ``atan((rho - radius)/lookahead)``."""
    rel = point - circle[0:2]
    rho = ca.fmax(ca.norm_2(rel), 1e-6)
    radial = rel / rho
    tangent = ca.sign(par["v_d"]) * ca.vertcat(-radial[1], radial[0])
    error = rho - circle[2]
    hyp = ca.sqrt(error**2 + par["lookahead"] ** 2)
    return speed * (par["lookahead"] / hyp * tangent - error / hyp * radial)


def feasible_speed(curvature: ca.SX, current_speed: ca.SX, p: ca.SX, iterations: int = 14) -> ca.SX:
    """The highest speed (m/s, at most 2.5) at which the design model turns steadily on a path of
    ``curvature`` (1/m) with the outer propeller at ``1 - thrust_margin`` of its thrust, into a
    current of ``current_speed`` (m/s; negative: with the current).

    The steady turn at speed ``U`` through the water ``U + current_speed`` and ``r = curvature U``:
    the sway through the water where the hull's sway equation balances (``m22 dv_r/dt = 0``,
    :func:`plumecosim.physics.usv.hull_forces`), the surge force and yaw moment that hold it, and the
    outer propeller's thrust ``X/2 + N/(2 b)`` (as :func:`plumecosim.physics.controller.allocate`
    splits them). The thrust grows with ``U``; bisection, a fixed number of steps (``iterations``).
    """
    par = law.unpack(p)
    hull = design_vessel(p)
    kappa = ca.fabs(curvature)
    limit = (1 - par["thrust_margin"]) * par["thrust_coeff"] * par["n_max"] ** 2

    def outer_thrust(speed: ca.SX) -> ca.SX:
        u_r, r = speed + current_speed, kappa * speed
        # sway balance: (m + a_x) u_r r + d_v1 v + d_v2 |v| v = 0, v = -sign(u_r r) * the positive root
        push = (hull["mass_hull"] + hull["mass_payload"] + hull["added_mass_x"]) * u_r * r
        d1, d2 = hull["damping_y_linear"], hull["damping_y_quadratic"]
        v_r = -2 * push / (d1 + ca.sqrt(d1**2 + 4 * d2 * ca.fabs(push)))
        f_x, _, f_z = usv.hull_forces(u_r, v_r, r, hull)
        return 0.5 * f_x + f_z / (2 * par["hull_half_beam"])

    low, high = ca.DM(0.0), ca.DM(2.5)
    for _ in range(iterations):
        mid = 0.5 * (low + high)
        below = outer_thrust(mid) <= limit
        low, high = ca.if_else(below, mid, low), ca.if_else(below, high, mid)
    return low


def vessel_command() -> ca.Function:
    """Command-filtered backstepping of the course through the hull model: virtual controls, their
    filter, forces, allocation and shaft lead.

    ``(pose[3], speed[2] = [u, r], sway, current[2], velocity[2], course_rate, reference[2],
    integral[3], shaft[2], p) -> (n_cmd[2], surge_force, yaw_moment, reference_next[2],
    integral_next[3], excess[2])``; ``integral`` = the surge speed error's, the yaw rate error's and the
    course error's; ``shaft`` the measured shaft speeds. ``velocity`` is the guidance field's value at
    the vessel (its wanted velocity over ground), ``course_rate`` the rate of the direction of
    ``velocity - current`` along the vessel's motion, ``sway`` the vessel's sway over ground.

    1. The course through the water ``chi = psi + atan2(v - v_c, u - u_c)`` (``u_c``, ``v_c`` the
       measured current in the body frame; the hull's sideslip in a turn is measured, not modelled)
       should be the direction ``chi_d`` of the wanted velocity through the water, ``velocity -
       current`` (the crab angle that holds the course over ground): the virtual controls are
       ``omega = course_rate + k_course (e - course_lead_time (r - course_rate)) + k_course_integral
       I_chi``, ``e = wrap(chi_d - chi)`` (limited to ``+-turn_rate_max``). The lead makes ``e`` the course
       error predicted ``course_lead_time`` ahead at the present yaw rate: the yaw rate follows
       ``omega`` only after its own lag and the shafts', and a turn held at ``turn_rate_max`` would
       otherwise overshoot the course. The
       integral takes up what the curvature feed-forward misses (limited by the caller)
       and the surge over ground ``nu = u_c + |velocity - current| max(cos e, 0)`` (the part through
       the water limited to ``nu_max``: a vessel facing away from the wanted course stops and turns
       rather than backs up). The course over ground would not do: a vessel stopped in a current
       drifts with it whatever its heading, and turning would not reduce the error.
    2. They pass a first-order filter (``reference_filter_time``; its state ``reference = [nu_ref,
       omega_ref]``), whose rate ``(virtual - reference)/reference_filter_time`` is the feed-forward
       (command-filtered backstepping: the estimate's noise in the virtual controls is not
       differentiated). With the errors ``e = reference - [u, r]`` and their integrals ``I`` the
       wanted accelerations are the filter's rates plus ``surge_gain e_u + surge_integral_gain I_u``
       and ``yaw_rate_gain e_r + yaw_rate_integral_gain I_r``.
    3. The surge force and yaw moment are the hull model's for those accelerations: its inertia and
       its Coriolis and damping forces at the references (:func:`plumecosim.physics.usv.hull_forces`,
       :func:`~plumecosim.physics.usv.hull_inertia`, parameters :func:`design_vessel`), so that a
       deviation keeps the hull's own damping; allocated with priority to the yaw moment
       (:func:`plumecosim.physics.controller.allocate`), the shaft lag led from the measured shaft
       speeds (:func:`plumecosim.physics.controller.shaft_lead` with the measurement as its model: a
       vessel whose shafts are slower than the design's is then led less, never wrongly). An integral
       is held while its virtual control is at its limit, or its channel is limited and its error
       pushes further into it.
    """
    pose, speed, sway = ca.SX.sym("pose", 3), ca.SX.sym("speed", 2), ca.SX.sym("sway")
    current, velocity = ca.SX.sym("current", 2), ca.SX.sym("velocity", 2)
    course_rate = ca.SX.sym("course_rate")
    reference, integral = ca.SX.sym("reference", 2), ca.SX.sym("integral", 3)
    shaft, p = ca.SX.sym("shaft", 2), ca.SX.sym("p", len(law.PARAMETER_NAMES))
    par = law.unpack(p)
    hull = design_vessel(p)
    u, r, v = speed[0], speed[1], sway
    m11, _, m33 = usv.hull_inertia(hull)
    cos, sin = ca.cos(pose[2]), ca.sin(pose[2])
    u_c, v_c = cos * current[0] + sin * current[1], -sin * current[0] + cos * current[1]
    u_r, v_r = u - u_c, v - v_c
    moving = u_r**2 + v_r**2 > 0.01
    course = pose[2] + ca.if_else(moving, ca.atan2(v_r, ca.if_else(moving, u_r, 1.0)), 0)
    water = velocity - current
    turn = ca.atan2(water[1], water[0]) - course
    error_course = ca.atan2(ca.sin(turn), ca.cos(turn))
    lead = par["course_lead_time"] * (r - course_rate)
    omega_free = (
        course_rate + par["k_course"] * (error_course - lead) + par["k_course_integral"] * integral[2]
    )
    nu_free = ca.norm_2(water) * ca.fmax(ca.cos(error_course), 0)
    nu_water = ca.fmin(nu_free, par["nu_max"])
    virtual = ca.vertcat(nu_water + u_c, law.clip(omega_free, par["turn_rate_max"]))
    limited = ca.vertcat(nu_water != nu_free, virtual[1] != omega_free)
    tau, period = par["reference_filter_time"], par["control_period"]
    filtered = tau > 0
    rate = ca.if_else(filtered, (virtual - reference) / ca.fmax(tau, 1e-9), ca.DM.zeros(2, 1))
    wanted = ca.if_else(filtered, reference, virtual)
    reference_next = ca.if_else(
        filtered, reference - ca.expm1(-period / ca.fmax(tau, 1e-9)) * (virtual - reference), virtual
    )
    error = wanted - ca.vertcat(u, r)
    # the hull's forces at the references (feed-forward; the damping of a deviation is left to act)
    f_x, _, f_z = usv.hull_forces(wanted[0] - u_c, v - v_c, wanted[1], hull)
    accel_u = (
        rate[0] - wanted[1] * v_c + par["surge_gain"] * error[0] + par["surge_integral_gain"] * integral[0]
    )
    accel_r = rate[1] + par["yaw_rate_gain"] * error[1] + par["yaw_rate_integral_gain"] * integral[1]
    surge = m11 * accel_u + f_x
    yaw = m33 * accel_r + f_z
    n_port, n_stbd, excess = law.allocate()(surge, yaw, p)
    command, _ = law.shaft_lead()(ca.vertcat(n_port, n_stbd), shaft, p)
    hold = ca.logic_or(ca.vertcat(excess[0] * error[0] > 0, excess[1] * error[1] > 0), limited)
    integral_next = integral + period * ca.vertcat((1 - hold) * error, (1 - limited[1]) * error_course)
    names = ["pose", "speed", "sway", "current", "velocity", "course_rate", "reference", "integral"]
    return ca.Function(
        "vessel_command",
        [pose, speed, sway, current, velocity, course_rate, reference, integral, shaft, p],
        [command, surge, yaw, reference_next, integral_next, excess],
        [*names, "shaft", "p"],
        ["n_cmd", "surge_force", "yaw_moment", "reference_next", "integral_next", "excess"],
    )


def _reliability(flat: ca.SX, grad: ca.SX, given_side: bool = False) -> tuple[ca.SX, ca.SX]:
    """``(|grad|, sigma)``: the gradient's norm and the largest standard deviation of its estimate
    (``given_side``: conditional on the port-starboard contrast, as if it were known)."""
    cov = _unpack_covariance(flat)
    if given_side:
        cross = cov[1:3, SIDE]
        cov[1:3, 1:3] = cov[1:3, 1:3] - cross @ cross.T / ca.fmax(cov[SIDE, SIDE], 1e-12)
    a, b, d = cov[1, 1], cov[1, 2], cov[2, 2]
    largest = 0.5 * (a + d) + ca.sqrt(0.25 * (a - d) ** 2 + b**2)
    return ca.norm_2(grad), ca.sqrt(ca.fmax(largest, 0))


def fused_median(c: ca.SX, use: ca.SX) -> ca.SX:
    """The median of the readings ``c[4]`` with ``use`` 1 (all four, or the three with ``use`` 1 when one
    is 0): the mean of the middle two of four, the middle one of three."""

    def middle(values: list) -> ca.SX:
        low, high = values[0], values[0]
        for v in values[1:]:
            low, high = ca.fmin(low, v), ca.fmax(high, v)
        return (sum(values) - low - high) / (len(values) - 2)

    out = middle([c[j] for j in range(4)])
    for j in range(4):
        out = ca.if_else(use[j] < 0.5, middle([c[k] for k in range(4) if k != j]), out)
    return out


def _spin_trap(
    istate: ca.SX, gradient: ca.SX, pose: ca.SX, speed: ca.SX, tracking: ca.SX, par: dict, first: ca.SX
) -> dict:
    """The integrity tick's escape from turning in place. The port-starboard calibration contrast is
    not in the filter (:data:`CONTRASTS`): it reads as a gradient fixed to the hull, across it; larger
    than the true one, and slow, it turns the wanted course with the hull, which then turns on the
    spot. Seen at headings that spread, the estimates split into a gradient fixed to the earth and
    one fixed to the hull (least squares): once the hull has turned ``spin_turn`` (either way) while
    slow and tracking, the hull part's across-hull component is taken off the estimate from then on
    (``gradient``; each later trap corrects what is left), and the guidance steers for ``spin_hold``
    by the earth part (``escaping``, ``held``; ``next``: the integrity state's entries)."""
    period, psi = par["control_period"], pose[2]
    cos, sin = ca.cos(psi), ca.sin(psi)

    def held(name: str) -> ca.SX:
        size = INTEGRITY[name].stop - INTEGRITY[name].start
        return ca.if_else(first, ca.DM.zeros(size, 1), istate[INTEGRITY[name]])

    across = held("spin_contrast")
    corrected = gradient - across * ca.vertcat(-sin, cos)
    escape_old = held("escape_time")
    counting = ca.logic_and(ca.logic_and(tracking, ca.fabs(speed[0]) < par["spin_speed"]), escape_old <= 0)

    def summed(name: str, value: ca.SX) -> ca.SX:
        return ca.if_else(counting, held(name) + period * value, ca.DM.zeros(value.numel(), 1))

    turned = summed("spin_turn", ca.fabs(speed[2]))
    total = summed("spin_gradient", corrected)
    body = summed(
        "spin_body",
        ca.vertcat(cos * corrected[0] + sin * corrected[1], -sin * corrected[0] + cos * corrected[1]),
    )
    headings = summed("spin_heading", ca.vertcat(cos, sin))
    time = ca.fmax(summed("spin_time", ca.DM.ones(1)), 1e-9)
    # least squares of the estimates g = m + R(psi) f on an earth-fixed m and a hull-fixed f: with
    # S = sum of R(psi) dt (a rotation times |sum of the headings|, rho), f = (sum R^T g - S^T sum g / T)
    # / (T - rho^2 / T), m = (sum g - S f) / T; the headings must spread (rho / T at most SPIN_SPREAD)
    rho2 = headings[0] ** 2 + headings[1] ** 2
    spread = rho2 <= (SPIN_SPREAD * time) ** 2
    c_sum, s_sum = headings[0], headings[1]
    hull = (
        body - ca.vertcat(c_sum * total[0] + s_sum * total[1], -s_sum * total[0] + c_sum * total[1]) / time
    ) / (time - rho2 / time)
    mean = (total - ca.vertcat(c_sum * hull[0] - s_sum * hull[1], s_sum * hull[0] + c_sum * hull[1])) / time
    trapped = ca.logic_and(turned >= par["spin_turn"], spread)
    escape_gradient = ca.if_else(trapped, mean, held("escape_gradient"))
    escape_time = ca.if_else(trapped, par["spin_hold"], ca.fmax(escape_old - period, 0))
    restart = {
        name: ca.if_else(trapped, 0 * value, value)
        for name, value in (
            ("spin_turn", turned),
            ("spin_gradient", total),
            ("spin_body", body),
            ("spin_heading", headings),
            ("spin_time", time),
        )
    }
    return {
        "escaping": escape_time > 0,
        "held": escape_gradient,
        "gradient": corrected,
        "next": {
            **restart,
            "spin_contrast": across + ca.if_else(trapped, hull[1], 0),
            "escape_time": escape_time,
            "escape_gradient": escape_gradient,
        },
    }


#: s: the memory of the calibration turn's low-passed current and of its turn rate.
CURRENT_MEMORY = 5.0
#: Steps of the calibration turn's prediction of its drift with the (turning) current.
DRIFT_STEPS = 8
#: The sensor pairs of the calibration turn (0-based): the contrast of the first is measured and
#: taken off the readings, the second's gradient checks the first's (a failed unit fits another one).
CALIBRATION_PAIRS = ((1, 3), (0, 2))


def calibrated(c: ca.SX, contrast: ca.SX) -> ca.SX:
    """The readings with the relative contrast ``contrast`` of the first pair of
    :data:`CALIBRATION_PAIRS` (unit 2 over unit 4) taken off: the first unit's scaled by
    ``1 - contrast/2``, the second's by ``1 + contrast/2`` (a scale error's, so the same at any level;
    their mean is kept to first order)."""
    a, b = CALIBRATION_PAIRS[0]
    scale = [1] * 4
    scale[a], scale[b] = 1 - contrast / 2, 1 + contrast / 2
    return c * ca.vertcat(*scale)


def _pair_fit(sums: ca.SX) -> tuple[ca.SX, ca.SX]:
    """``(solution[3], inverse[3 x 3])`` of the normal equations ``A x = b``, ``sums`` = A's upper
    triangle (6, row by row) then b (3)."""
    a = ca.vertcat(
        ca.horzcat(sums[0], sums[1], sums[2]),
        ca.horzcat(sums[1], sums[3], sums[4]),
        ca.horzcat(sums[2], sums[4], sums[5]),
    )
    a = a + 1e-9 * ca.DM.eye(3)
    inverse = ca.solve(a, ca.DM.eye(3))
    return inverse @ sums[6:9], inverse


def _calibration_turn(
    istate: ca.SX,
    heading: ca.SX,
    curvature: ca.SX,
    current: ca.SX,
    c: ca.SX,
    sx: ca.SX,
    sy: ca.SX,
    speed: ca.SX,
    tracking: ca.SX,
    on_curve: ca.SX,
    noise,
    par: dict,
    first,
) -> dict:
    """The integrity tick's calibration turn. The port-starboard contrast of the readings reads as a
    gradient fixed to the hull across it, which no patrol can tell from the true one (the curve's gradient
    turns with the hull as it goes round). Once, after the guidance has followed the curve, estimated within
    ``claim_distance``, for ``calibration_delay``, where the water would carry a hull turning on the spot
    less than ``track_distance`` off the curve (across it, and along it as the curve bends away at the
    curvature the hull flies), the hull slows along the curve and turns ``calibration_turn`` on the spot at
    ``calibration_rate`` (``turning``; ``spinning`` once slowed). Each tick, for the pairs of
    :data:`CALIBRATION_PAIRS`, the difference of the two readings ``d = c_a - c_b`` is regressed on
    ``[p_a - p_b, (c_a + c_b)/2]`` (``p`` the units' world positions): ``d = grad . (p_a - p_b) + contrast
    (c_a + c_b)/2`` for scale errors, and the turn spreads ``p_a - p_b`` over every direction. At its end
    the first pair's contrast is taken off the readings from then on (:func:`calibrated`) unless it exceeds
    ``calibration_max``, the turn fell short (``2 calibration_turn / calibration_rate`` at most), the
    readings' level was below a quarter of c0, or the two pairs' gradients differ by more than 30 % of the
    second's plus three of their standard deviations (a dead or stuck unit fits a contrast of its own).
    ``next``: the integrity state's entries; ``done``: this tick ends the turn; ``accepted``: its
    contrast is taken, and ``gradient`` (the mean of the two pairs', ppb/m, world frame: unbiased by
    the contrast, which the turn told apart) replaces the filters' estimates (which took the
    contrast for a gradient fixed to the hull, and, as it turned with the hull, in part only)."""
    period = par["control_period"]

    def held(name: str) -> ca.SX:
        size = INTEGRITY[name].stop - INTEGRITY[name].start
        return ca.if_else(first, ca.DM.zeros(size, 1), istate[INTEGRITY[name]])

    phase, time, turned, sums = (
        held(n) for n in ("calibration_phase", "calibration_time", "calibration_turned", "calibration_sums")
    )
    contrast = held("calibration_contrast")
    enabled = par["calibration_turn"] > 0
    waiting = ca.logic_and(phase < 0.5, enabled)
    # (a plume from a steady release in a steady current is steady over ground, and a hull turning on
    # the spot drifts with the water: the turn starts where that drift, over the turn and a quarter
    # more to slow down, leaves the curve by less than track_distance: across it, and along it as the
    # curve bends away at the curvature the hull flies; the curve's direction is the hull's heading,
    # which the contrast does not bias as it does the gradient's, and the current turns meanwhile as
    # it has been turning: its measurement low-passed over CURRENT_MEMORY, and that one's turn rate)
    smooth = -ca.expm1(-period / CURRENT_MEMORY)
    filtered_old = ca.if_else(first, current, held("current_filtered"))
    filtered = filtered_old + smooth * (current - filtered_old)
    turn_now = (filtered_old[0] * filtered[1] - filtered_old[1] * filtered[0]) / ca.fmax(
        ca.dot(filtered, filtered), 1e-6
    )
    current_turn = held("current_turn") + smooth * (turn_now / period - held("current_turn"))
    tangent = ca.vertcat(ca.cos(heading), ca.sin(heading))
    duration = 1.25 * par["calibration_turn"] / ca.fmax(par["calibration_rate"], 1e-9)
    across, along_curve = ca.DM(0), ca.DM(0)
    for k in range(DRIFT_STEPS):
        angle = current_turn * duration * (k + 0.5) / DRIFT_STEPS
        cos, sin = ca.cos(angle), ca.sin(angle)
        water = ca.vertcat(cos * filtered[0] - sin * filtered[1], sin * filtered[0] + cos * filtered[1])
        across += ca.dot(water, ca.vertcat(-tangent[1], tangent[0])) * duration / DRIFT_STEPS
        along_curve += ca.dot(water, tangent) * duration / DRIFT_STEPS
    along = ca.fabs(across) + 0.5 * ca.fabs(curvature) * along_curve**2 <= par["track_distance"]
    # (not whether unit 2 or 4 is isolated: the contrast itself gets a healthy one isolated, and the
    # check against the other pair rejects a failed one's fit)
    following = ca.logic_and(tracking, on_curve)
    wait_time = ca.if_else(ca.logic_and(waiting, following), time + period, 0)
    start = ca.logic_and(ca.logic_and(waiting, wait_time >= par["calibration_delay"] - 1e-9), along)
    turning = ca.logic_or(start, ca.logic_and(phase > 0.5, phase < 1.5))
    turn_time = ca.if_else(start, period, time + period)
    turned = ca.if_else(start, 0, turned)
    # it slows along the curve first, then turns
    spinning = ca.logic_and(turning, ca.logic_or(turned > 0, ca.fabs(speed[0]) < par["spin_speed"]))
    turned_next = turned + ca.if_else(spinning, period * ca.fmax(ca.fabs(speed[2]), 1e-6), 0)
    rows = []
    for j, (a, b) in enumerate(CALIBRATION_PAIRS):
        phi = ca.vertcat(sx[a] - sx[b], sy[a] - sy[b], 0.5 * (c[a] + c[b]))
        d = c[a] - c[b]
        upper = ca.vertcat(*[phi[i] * phi[k] for i in range(3) for k in range(i, 3)])
        old = ca.if_else(start, ca.DM.zeros(9, 1), sums[9 * j : 9 * (j + 1)])
        rows.append(old + ca.vertcat(upper, phi * d))
    sums_next = ca.if_else(turning, ca.vertcat(*rows), sums)
    timeout = 2 * par["calibration_turn"] / ca.fmax(par["calibration_rate"], 1e-9)
    done = ca.logic_and(
        turning, ca.logic_or(turned_next >= par["calibration_turn"] - 1e-9, turn_time >= timeout - 1e-9)
    )
    (first_fit, first_inverse), (second_fit, second_inverse) = (
        _pair_fit(sums_next[9 * j : 9 * (j + 1)]) for j in range(2)
    )
    ticks = ca.fmax(turn_time / period, 1)
    level = ca.sqrt(ca.fmax(sums_next[5], 0) / ticks)
    # the gradients' standard deviation: two readings' noise in each difference
    deviation = ca.sqrt(
        2
        * noise**2
        * (first_inverse[0, 0] + first_inverse[1, 1] + second_inverse[0, 0] + second_inverse[1, 1])
    )
    agree = ca.norm_2(first_fit[0:2] - second_fit[0:2]) <= 0.3 * ca.norm_2(second_fit[0:2]) + 3 * deviation
    accept = ca.logic_and(
        ca.logic_and(done, turned_next >= par["calibration_turn"] - 1e-9),
        ca.logic_and(
            ca.logic_and(ca.fabs(first_fit[2]) <= par["calibration_max"], level >= 0.25 * ca.fabs(par["c0"])),
            agree,
        ),
    )
    taken = ca.if_else(accept, first_fit[2], 0)
    phase_next = ca.if_else(done, 2, ca.if_else(turning, 1, phase))
    return {
        "turning": turning,
        "spinning": spinning,
        "done": done,
        "accepted": accept,
        "gradient": 0.5 * (first_fit[0:2] + second_fit[0:2]),
        "next": {
            "calibration_phase": phase_next,
            "calibration_time": ca.if_else(turning, ca.if_else(done, 0, turn_time), wait_time),
            "calibration_turned": ca.if_else(turning, ca.if_else(done, 0, turned_next), 0),
            "calibration_sums": ca.if_else(done, ca.DM.zeros(18, 1), sums_next),
            "calibration_contrast": contrast + taken,
            "current_filtered": filtered,
            "current_turn": current_turn,
        },
    }


def _replaced(p: ca.SX, values: dict[str, ca.SX]) -> ca.SX:
    """The parameter vector ``p`` with the parameters named in ``values`` replaced."""
    return ca.vertcat(*[values.get(name, p[i]) for i, name in enumerate(law.PARAMETER_NAMES)])


def robust_filter(p: ca.SX) -> ca.SX:
    """The parameters of the robust tick's field filter: ``p`` with the port-starboard contrast's prior
    and walk 0 (the robust variant does not estimate it; the integrity variant does)."""
    return _replaced(p, {"kf_side_prior": 0, "kf_walk_side": 0})


def side_contrast_labels() -> frozenset[str]:
    """The entries of :data:`STATE` and :data:`INTEGRITY` (``name[i]``) that hold the port-starboard
    contrast and its covariances, in the main filter and the bank."""
    entries = [k for k, (i, j) in enumerate(_TRIANGLE) if SIDE in (i, j)]
    return frozenset(
        [f"theta[{SIDE}]", *(f"covariance[{k}]" for k in entries)]
        + [f"bank_theta[{N_THETA * j + SIDE}]" for j in range(4)]
        + [f"bank_covariance[{len(_TRIANGLE) * j + k}]" for j in range(4) for k in entries]
    )


def _seeded_side(theta: ca.SX, flat: ca.SX, main_theta: ca.SX, main_flat: ca.SX) -> tuple[ca.SX, ca.SX]:
    """``(theta, flat)`` with the port-starboard contrast and its variance those of the main filter
    (``main_theta``, ``main_flat``), uncorrelated with the rest."""
    cov = _unpack_covariance(flat)
    for k in range(N_THETA):
        cov[SIDE, k] = cov[k, SIDE] = 0
    cov[SIDE, SIDE] = _unpack_covariance(main_flat)[SIDE, SIDE]
    return ca.vertcat(theta[:SIDE], main_theta[SIDE]), _pack_covariance(cov)


def _select(onehot: ca.SX, values: list[ca.SX]) -> ca.SX:
    """``values[j]`` where ``onehot[j]`` is 1 (zero where it is all 0)."""
    return sum(onehot[j] * values[j] for j in range(len(values)))


def _integrity_filters(
    istate: ca.SX, old: dict, c, sx, sy, current, pose, speed, p: ca.SX, first: ca.SX
) -> dict:
    """The integrity tick's filters (:func:`integrity_tick`): the bank blind to one reading each, the
    isolation logic and the main filter with the isolated reading's row dropped."""
    par = law.unpack(p)
    io = {name: istate[s] for name, s in INTEGRITY.items()}
    period = par["control_period"]
    smooth = -ca.expm1(-period / ca.fmax(par["integrity_window"], 1e-9))
    noise = ca.if_else(ca.logic_or(first, io["noise"] <= 0), par["kf_noise"], io["noise"])
    # the Hessian forgets (decays towards 0 over kf_hessian_time) more slowly as the readings are
    # noisier than kf_noise, as a steady filter's memory grows with the noise over the walk: with a
    # fixed time 3 ppb of noise shrank the curvature, the course's feed-forward fell short and the
    # patrol kept 0.4 m outside the curve (tests/test_integrity_controller.py)
    memory = par["kf_hessian_time"] * ca.fmax(1, noise / ca.fmax(par["kf_noise"], 1e-9))
    p = _replaced(p, {"kf_hessian_time": memory})
    masked = field_filter(masked=True)
    nt, nc = N_THETA, len(_TRIANGLE)
    bank_old, bank_theta, bank_cov, blind, own = [], [], [], [], []
    for j in range(4):
        use = ca.DM.ones(4, 1)
        use[j] = 0
        theta_j, cov_j = io["bank_theta"][j * nt : (j + 1) * nt], io["bank_covariance"][j * nc : (j + 1) * nc]
        bank_old.append((theta_j, cov_j))
        if j in SIDE_UNITS:
            # blind to one of the side pair, a filter cannot tell the contrast from the other's offset:
            # it takes the main filter's, with its variance
            theta_j, cov_j = _seeded_side(theta_j, cov_j, old["theta"], old["covariance"])
        theta_j, cov_j, _, _, nis_j, residual_j, _, _ = masked(
            theta_j, cov_j, old["centroid"], c, sx, sy, current, p, first, use, noise
        )
        bank_theta.append(theta_j)
        bank_cov.append(cov_j)
        blind.append(residual_j[j])
        own.append(nis_j / 3)
    # each tick's statistic counts at most WINDOW_CLIP: a gross fault shows at once (0.1 of it is past
    # every threshold) and is forgotten a few windows after it ends
    blind, own = ca.fmin(ca.vertcat(*blind), WINDOW_CLIP), ca.fmin(ca.vertcat(*own), WINDOW_CLIP)
    blind_w = ca.if_else(first, ca.DM.zeros(4, 1), io["blind"] + smooth * (blind - io["blind"]))
    own_w = ca.if_else(first, ca.DM.ones(4, 1), io["own"] + smooth * (own - io["own"]))
    # a reading that does not change while the others do and the field is predicted to change along
    # its path is stuck (flat: its windowed squared change from tick to tick below flat_ratio times the
    # least of the others', and times the change expected of it, windowed: the main filter's gradient at
    # the sensor along the sensor's motion through the water over the tick, squared, plus twice the
    # noise's variance, each beyond noise_min^2). Against the others alone, a noise-free reading riding
    # the level curve was stuck: once a lap on Case 1 without noise, calibration errors or stirring
    # (24 % of 600 s). Without the noise's share a frozen reading was isolated in 9.75 s, not 3.75 s (check 8)
    change = ca.if_else(first, ca.DM.zeros(4, 1), (c - io["previous"]) ** 2)
    flat_w = ca.if_else(first, ca.DM.zeros(4, 1), io["flat"] + smooth * (change - io["flat"]))
    heading = ca.vertcat(ca.cos(pose[2]), ca.sin(pose[2]))
    ground = speed[0] * heading + speed[1] * ca.vertcat(-heading[1], heading[0])
    floor = par["noise_min"] ** 2
    evidence = []
    for j in range(4):
        at = ca.vertcat(sx[j], sy[j])
        offset = at - pose[0:2]
        moving = ground + speed[2] * ca.vertcat(-offset[1], offset[0]) - par["kf_advection"] * current
        _, gradient_at, _ = local_field(old["theta"], old["centroid"], at)
        field_change = period * ca.dot(gradient_at, moving)
        evidence.append(ca.fmax(field_change**2 - floor, 0) + 2 * ca.fmax(noise**2 - floor, 0))
    evidence = ca.vertcat(*evidence)
    expected_w = ca.if_else(
        first, ca.DM.zeros(4, 1), io["flat_expected"] + smooth * (evidence - io["flat_expected"])
    )
    flat = []
    for j in range(4):
        others = [flat_w[k] for k in range(4) if k != j]
        least = ca.fmin(ca.fmin(others[0], others[1]), others[2])
        below = ca.logic_and(flat_w[j] < par["flat_ratio"] * least, least > 0)
        flat.append(ca.logic_and(below, flat_w[j] < par["flat_ratio"] * expected_w[j]))
    flat = ca.vertcat(*flat)
    # fault candidates: the other three agree with each other and not with reading j (its residual
    # against the filter blind to it); or every filter that fuses reading j disagrees with the
    # readings isolation_ratio times more than the one blind to it; or reading j is flat
    own_others = []
    for j in range(4):
        others = [own_w[k] for k in range(4) if k != j]
        own_others.append(ca.fmin(ca.fmin(others[0], others[1]), others[2]))
    own_others = ca.vertcat(*own_others)
    agree = own_w <= par["consistent_threshold"]
    residual_test = ca.logic_and(blind_w > par["fault_threshold"], agree)
    bank_test = ca.logic_and(
        ca.logic_and(agree, own_others > par["isolation_ratio"] * own_w), own_others > 1.3
    )
    candidate = ca.logic_or(ca.logic_or(residual_test, bank_test), flat)
    # a new candidate by its residual only where its blind filter agrees best with its readings: the
    # filters that fuse a drifting reading tilt their fields by it and mispredict their own reading, at
    # times worse than the filter blind to the drifting one mispredicts it (0.5 ppb/s on fluorometer 1
    # or 3, the paper cases on six noise seeds: another isolated first in 18 of 24 runs, now none); the
    # isolated reading stays one on its residual alone (the filters that fuse a dead reading fit it in
    # time, and their own consistency passes its blind filter's)
    fresh_residual = ca.logic_and(residual_test, own_w <= ca.mmin(own_w))
    fresh = ca.logic_or(ca.logic_or(fresh_residual, bank_test), flat)
    # the best: a flat one first, then the one whose blind filter agrees best with its readings
    rank = own_w - 1e6 * flat
    best, best_rank = ca.DM(0), ca.DM(ca.inf)
    for j in range(4):
        better = ca.logic_and(fresh[j], rank[j] < best_rank)
        best, best_rank = ca.if_else(better, j + 1, best), ca.if_else(better, rank[j], best_rank)
    isolated = ca.if_else(first, 0, io["isolated"])
    onehot = ca.vertcat(*[isolated == j + 1 for j in range(4)])
    isolated_agrees = ca.dot(onehot, candidate)
    held = ca.logic_and(best > 0.5, best == io["candidate"])
    candidate_time = ca.if_else(best > 0.5, ca.if_else(held, io["candidate_time"] + period, period), 0)
    # the bank's agreement alone is weaker evidence than a residual or a flat reading: held longer
    chosen_strong = ca.dot(ca.vertcat(*[best == j + 1 for j in range(4)]), ca.logic_or(fresh_residual, flat))
    needed = ca.if_else(chosen_strong, par["isolate_time"], par["bank_time"])
    # another reading replaces the isolated one only when the isolated one is no longer a candidate
    # and the filter blind to the other agrees better with its readings
    # (or, still a candidate, when the filter blind to the other agrees isolation_ratio times better:
    # a drift the filters that fuse it have taken in makes the others' residuals large too)
    own_isolated = ca.dot(onehot, own_w)
    gross = ca.dot(onehot, blind_w) >= GROSS_RESIDUAL
    better_than_isolated = ca.logic_or(
        ca.logic_or(
            isolated < 0.5,
            ca.logic_and(ca.logic_not(gross), par["isolation_ratio"] * best_rank < own_isolated),
        ),
        ca.logic_and(ca.logic_not(isolated_agrees), best_rank < own_isolated),
    )
    switch = ca.logic_and(
        ca.logic_and(best > 0.5, best != isolated),
        ca.logic_and(better_than_isolated, candidate_time >= needed - 1e-9),
    )
    agrees = ca.logic_and(
        ca.logic_and(isolated > 0.5, ca.dot(onehot, blind_w) < par["recover_threshold"]),
        ca.dot(onehot, flat) < 0.5,
    )
    recover_time = ca.if_else(agrees, io["recover_time"] + period, 0)
    release = ca.logic_and(ca.logic_not(switch), recover_time >= par["recover_time"] - 1e-9)
    isolated_next = ca.if_else(switch, best, ca.if_else(release, 0, isolated))
    recover_time = ca.if_else(ca.logic_or(switch, release), 0, recover_time)
    onehot_next = ca.vertcat(*[isolated_next == j + 1 for j in range(4)])
    use = 1 - onehot_next
    # a newly isolated reading: the main filter goes on from the filter that never saw it
    chosen = ca.vertcat(*[best == j + 1 for j in range(4)])
    theta_old = ca.if_else(switch, _select(chosen, [b[0] for b in bank_old]), old["theta"])
    cov_old = ca.if_else(switch, _select(chosen, [b[1] for b in bank_old]), old["covariance"])
    theta, flat, centroid, restarted, nis, _, raw, spread = masked(
        theta_old, cov_old, old["centroid"], c, sx, sy, current, p, first, use, noise
    )
    dof = ca.sum1(use)
    # the readings' noise, by covariance matching: E[innovation_i^2] = h_i P h_i^T + noise^2 for a
    # fused reading; each tick's excess clipped at 9 (noise^2 + h_i P h_i^T) (a fault not yet
    # isolated moves it little), averaged over noise_window, at least noise_min
    clipped = ca.fmin(raw**2 - spread, 9 * (noise**2 + spread))
    excess = ca.dot(use, clipped) / ca.fmax(dof, 1)
    # until noise_window's worth of readings has come in, the running mean of the excess so far, each
    # reading weighted by the share of its innovation's variance the noise is, squared (a reading the
    # prior's spread swamps says little about the noise), after NOISE_PRIOR_READINGS readings' worth at
    # kf_noise: with the exponential window alone, 3 ppb of noise the filters were told was 0.5 took
    # 20 s to be estimated (2.7 ppb) and the vessel went 4.6 m off in Case 1's first 20 s
    # (none from the first tick, whose filter starts on its readings)
    weight = ca.if_else(first, 0, ca.sum1(use * (noise**2 / (noise**2 + spread)) ** 2))
    information = ca.if_else(first, 0, io["noise_weight"]) + weight
    window = -ca.expm1(-period / ca.fmax(par["noise_window"], 1e-9))
    running = weight / (NOISE_PRIOR_READINGS + information)
    adapt = ca.if_else(par["noise_window"] > 0, ca.fmax(window, running), 0)
    # (at most noise_max: beyond it the innovations are the field model's misfit, which a larger
    # noise would only hide from the consistency test)
    noise_next = ca.sqrt(
        ca.fmin(ca.fmax(noise**2 + adapt * (excess - noise**2), par["noise_min"] ** 2), par["noise_max"] ** 2)
    )
    noise_next = ca.if_else(par["noise_window"] > 0, noise_next, par["kf_noise"])
    consistency = ca.if_else(
        first,
        1,
        ca.if_else(switch, ca.dot(chosen, own_w), io["consistency"]) * (1 - smooth)
        + smooth * ca.fmin(nis / dof, WINDOW_CLIP),
    )
    return {
        "theta": theta,
        "flat": flat,
        "centroid": centroid,
        # a switch restarts the curvature's moments: the old gradient they turn from was the other filter's
        "restarted": ca.logic_or(restarted, switch),
        "use": use,
        "isolated": isolated_next,
        "consistency": consistency,
        "noise": noise_next,
        "next": {
            "bank_theta": ca.vertcat(*bank_theta),
            "bank_covariance": ca.vertcat(*bank_cov),
            "blind": blind_w,
            "own": own_w,
            "consistency": consistency,
            "isolated": isolated_next,
            "candidate": best,
            "candidate_time": candidate_time,
            "recover_time": recover_time,
            "noise": noise_next,
            "noise_weight": information,
            "previous": c,
            "flat": flat_w,
            "flat_expected": expected_w,
        },
    }


def robust_tick() -> ca.Function:
    """One tick of the robust controller, the function the FMU runs every ``control_period`` with
    ``law_variant`` = 2 (:func:`integrity_tick` for 3).

    Inputs ``(c[4], sensor_x[4], sensor_y[4], pose[3], speed[3] = [u, v, r], shaft[2], current[2], state, p)``
    (``shaft`` the measured shaft speeds, port and starboard);
    outputs ``(n_port, n_stbd, nu_ref, omega_ref, reference[2], c_hat, grad[2], lap, velocity[2],
    mode, distance, state_next)``: ``reference`` is the point of the estimated level curve nearest the
    offset point (``z - distance n``), ``velocity`` the guidance field's value at ``z`` (the offset
    point's wanted velocity), ``distance`` the estimated distance of ``z`` to the curve (m, positive
    inside). ``state`` is :data:`STATE`, zeros before the first tick.

    Modes (``models/controller/readme.md``): the filter runs in every mode; 0 track (the gradient is
    reliable: ``|grad| >= grad_on`` and its standard deviation at most ``grad_rel_on |grad|``, for
    ``confirm_time``); 3 re-acquire (tracking lost: ``|grad| < grad_off`` or the deviation above
    ``grad_rel_off |grad|`` for ``lost_time``): go on along the arc of the last estimated curvature for
    ``hold_time``; 1 search: an outward spiral (``search_spacing`` per turn, from ``search_radius``)
    about the last arc's centre, or about a point on the left at the first tick; 2 invalid (a
    NaN/Inf input or a degenerate layout): zero commands, the state held. The thresholds' gaps and
    the confirmation times are the hysteresis that keeps the modes from chattering.
    """
    return _tick(integrity=False)


def integrity_tick() -> ca.Function:
    """One tick of the integrity controller (``law_variant`` = 3), the robust tick's successor: the
    same filter, guidance and vessel command, with sensor integrity and honest modes
    (``models/controller/readme.md``, "Integrity variant").

    Inputs those of :func:`robust_tick` with ``integrity`` (:data:`INTEGRITY`, zeros before the first
    tick) after ``state``; outputs those of :func:`robust_tick`, then ``integrity_next``,
    ``sensor_ok[4]`` (1: the reading is fused), ``isolated`` (0, or the sensor 1-4 left out),
    ``consistency`` (the windowed normalised innovation squared of the fused readings, per degree
    of freedom: about 1 when the filter's model holds) and ``noise`` (the readings' noise the filter
    uses, ppb).

    * A bank of four more field filters (:func:`field_filter` with ``masked``), filter ``j`` blind to
      reading ``j`` from the start: ``blind_j``, the windowed (``integrity_window``) squared residual
      of reading ``j`` against filter ``j``'s prediction over its variance, and ``own_j``, filter
      ``j``'s windowed normalised innovation squared per degree of freedom (its three readings).
      Reading ``j`` is a fault candidate when ``blind_j > fault_threshold`` and ``own_j <=
      consistent_threshold``: the other three agree with each other and not with it (a new one only
      while filter ``j`` is the bank's most consistent, the least ``own_j``). The candidate
      whose blind filter agrees best with its readings (the least ``own_j``; a flat reading first)
      that stays the best for ``isolate_time`` is isolated: the main filter takes filter ``j``'s
      state (which never saw it) and drops its row; it is taken back when ``blind_j <
      recover_threshold`` for ``recover_time``; a better candidate replaces it when the isolated one
      is no longer a candidate, or when its blind filter agrees ``isolation_ratio`` times worse and
      its residual is not gross (below :data:`GROSS_RESIDUAL`).
    * Modes: the guidance's state machine is the robust tick's; the reported mode is 0 track only
      while it follows the curve, the main filter is consistent (windowed NIS per degree of freedom at
      most ``consistent_threshold``) and the estimated distance is below ``track_distance``, all for
      ``confirm_time``; else 4 approach (following the curve, estimated farther than
      ``track_distance``) or 5 degraded (following the curve, the filter inconsistent), and, as in
      the robust tick, 3 re-acquire (lost), 1 search, 2 invalid.
    """
    return _tick(integrity=True)


def _tick(integrity: bool) -> ca.Function:
    c, sx, sy = ca.SX.sym("c", 4), ca.SX.sym("sensor_x", 4), ca.SX.sym("sensor_y", 4)
    pose, speed, current = ca.SX.sym("pose", 3), ca.SX.sym("speed", 3), ca.SX.sym("current", 2)
    shaft = ca.SX.sym("shaft", 2)
    state, p = ca.SX.sym("state", STATE_SIZE), ca.SX.sym("p", len(law.PARAMETER_NAMES))
    symbols = [c, sx, sy, pose, speed, shaft, current, state, p]
    par = law.unpack(p)
    inputs = ca.vertcat(c, sx, sy, pose, speed, shaft, current, state)
    if integrity:
        istate = ca.SX.sym("integrity", INTEGRITY_SIZE)
        symbols = [c, sx, sy, pose, speed, shaft, current, state, istate, p]
        inputs = ca.vertcat(inputs, istate)
    finite = ca.DM.ones(1)
    for i in range(inputs.numel()):
        finite = ca.logic_and(finite, law.is_finite(inputs[i]))
    c, sx, sy, pose, speed, shaft, current, state = (
        ca.if_else(law.is_finite(x), x, 0) for x in (c, sx, sy, pose, speed, shaft, current, state)
    )
    old = {name: state[s] for name, s in STATE.items()}
    period = par["control_period"]
    first = old["started"] < 0.5
    _, _, _, _, layout_ok = law.estimator()(c, sx, sy, 0)
    valid = ca.logic_and(finite, layout_ok)

    # 0. the shafts' lag, identified from their measured speeds: scalar recursive least squares on
    # n_next - n = b (n_cmd - n), b = 1 - exp(-T/tau) (exact for a first-order lag under a held
    # command), both shafts, with forgetting; the guidance and course gains are scheduled on
    # rho = tau/propeller_time_constant: a slower shaft gets a slower outer loop (a faster one keeps
    # the design's); guidance_gain scales the same three gains
    b_design = -ca.expm1(-period / par["propeller_time_constant"])
    phi = old["command_previous"] - old["shaft_previous"]
    info = ca.if_else(first, SHAFT_PRIOR, old["shaft_information"])
    b_old = ca.if_else(first, b_design, old["shaft_gain"])
    lam = par["shaft_forgetting"]
    denom = lam + info * ca.dot(phi, phi)
    b_new = b_old + info * ca.dot(phi, shaft - old["shaft_previous"] - b_old * phi) / denom
    b_low, b_high = (
        -ca.expm1(-period / (4 * par["propeller_time_constant"])),
        -ca.expm1(-2 * period / par["propeller_time_constant"]),
    )
    shaft_gain = ca.if_else(first, b_design, ca.fmin(ca.fmax(b_new, b_low), b_high))
    shaft_information = ca.if_else(
        first, SHAFT_PRIOR, ca.fmin((info - info**2 * ca.dot(phi, phi) / denom) / lam, SHAFT_PRIOR)
    )
    tau_shaft = -period / ca.log1p(-shaft_gain)
    rho = ca.fmax(tau_shaft / par["propeller_time_constant"], 1) ** par["lag_schedule"]
    gain = par["guidance_gain"]
    scheduled = {
        "k_course": gain * par["k_course"] / rho,
        "k_course_integral": gain * par["k_course_integral"] / rho**2,
        "lookahead": par["lookahead"] * rho / gain,
        "propeller_time_constant": tau_shaft,
    }
    p = _replaced(p, scheduled)
    par = law.unpack(p)

    # 1. the field filter
    if integrity:
        istate = ca.if_else(law.is_finite(istate), istate, 0)
        # the readings without the contrast the calibration turn measured (none before it)
        c = calibrated(c, ca.if_else(first, 0, istate[INTEGRITY["calibration_contrast"]]))
        check = _integrity_filters(istate, old, c, sx, sy, current, pose, speed, p, first)
        theta, flat, centroid, restarted = (
            check["theta"],
            check["flat"],
            check["centroid"],
            check["restarted"],
        )
    else:
        theta, flat, centroid, restarted = field_filter()(
            old["theta"], old["covariance"], old["centroid"], c, sx, sy, current, robust_filter(p), first
        )
    # 2. the estimated curve: the level error at the centroid (of the mean reading, which the
    # footprint term makes of the centroid's value), the gradient there, its reliability, and the
    # curve's curvature (it sets the speed, the arcs and the course's feed-forward)
    psi, l0 = pose[2], par["l0"]
    heading = ca.vertcat(ca.cos(psi), ca.sin(psi))
    z = pose[0:2] + l0 * heading
    hessian = ca.vertcat(ca.horzcat(theta[3], theta[4]), ca.horzcat(theta[4], theta[5]))
    gn, sigma = _reliability(flat, theta[1:3])
    level_error = theta[0] + footprint_mean(hessian, sx, sy) - par["c0"]
    steer_gradient = theta[1:3]
    if integrity:
        calibration = _calibration_turn(
            istate,
            pose[2],
            old["flown_curvature"],
            current,
            c,
            sx,
            sy,
            speed,
            ca.logic_and(ca.logic_not(first), old["mode"] == MODE_TRACK),
            ca.fabs(level_error) / ca.fmax(gn, par["grad_off"]) < par["claim_distance"],
            check["noise"],
            par,
            first,
        )
        turning = calibration["turning"]
        spin = _spin_trap(
            istate,
            theta[1:3],
            pose,
            speed,
            ca.logic_and(old["mode"] == MODE_TRACK, ca.logic_not(turning)),
            par,
            first,
        )
        steer_gradient = ca.if_else(spin["escaping"], spin["held"], spin["gradient"])
    gsafe = ca.fmax(ca.norm_2(steer_gradient), par["grad_off"])
    normal0 = steer_gradient / gsafe
    tangent0 = ca.vertcat(normal0[1], -normal0[0])
    centroid_distance = level_error / gsafe
    bend_limit = 1 / par["search_radius"]
    if integrity:
        # (the integrity tick follows curves as tight as the hull turns at its least speed: the
        # robust tick's limit, the search circle's curvature, bends a 90 ppb curve of 3.4 m radius
        # as one of 5 m, and the course loop alone leaves the vessel outside it)
        bend_limit = par["turn_rate_max"] / par["speed_min"]
    # The curvature is how fast the gradient's direction turns per metre moved along the curve:
    # discounted least squares of the turn of each tick on the distance along the tangent, with the
    # Hessian's -t.H.t/|grad| as a weak prior. The Hessian alone would not do: the filter relaxes it
    # towards zero (kf_hessian_time), which left the curvature 25-30 % low and the course integral
    # to make up the difference (winding up in every approach); the gradient's direction is well
    # observed.
    hessian_curvature = law.clip(-ca.dot(tangent0, hessian @ tangent0) / gsafe, bend_limit)
    smoothing = -ca.expm1(-period / ca.fmax(par["curvature_filter_time"], 1e-9))
    g_old = old["theta"][1:3]
    turn = ca.atan2(g_old[0] * theta[2] - g_old[1] * theta[1], ca.dot(g_old, theta[1:3]))
    moved = ca.dot(tangent0, centroid - old["centroid"])
    moments = ca.if_else(
        restarted > 0.5,
        ca.DM.zeros(2, 1),
        (1 - smoothing) * old["turn_moments"] + ca.vertcat(turn * moved, moved**2),
    )
    weight = par["curvature_prior_weight"]
    local_curvature = (moments[0] + weight * hessian_curvature) / (moments[1] + weight)
    # that is the level curve's through the centroid; the tracked curve, centroid_distance along
    # -normal, is its parallel curve: curvature k / (1 + k distance)
    curvature = law.clip(local_curvature / ca.fmax(1 + local_curvature * centroid_distance, 0.2), bend_limit)
    # (the modes' test takes the port-starboard contrast as known: on a steady heading it trades with
    # the gradient across the track, and with a wide prior the curve would never be taken up; the
    # reported mode's bound below counts its share)
    _, sigma_given = _reliability(flat, theta[1:3], given_side=True)
    good = ca.logic_and(gn >= par["grad_on"], sigma_given <= par["grad_rel_on"] * gn)
    bad = ca.logic_or(gn < par["grad_off"], sigma_given > par["grad_rel_off"] * gn)
    # 3. modes with hysteresis: the condition that would change the mode must hold for a while
    mode = ca.if_else(first, MODE_SEARCH, old["mode"])
    tracking = mode == MODE_TRACK
    pending = ca.if_else(tracking, bad, good)
    timer = ca.if_else(ca.logic_and(ca.logic_not(first), pending), old["timer"] + period, 0)
    arc_time = ca.if_else(mode == MODE_REACQUIRE, old["arc_time"] + period, 0)
    lose = ca.logic_and(tracking, timer >= par["lost_time"] - 1e-9)
    if integrity:
        # (the turn on the spot turns the contrast it measures with the hull: the filter's gradient
        # wanders meanwhile, and the guidance is not following it)
        lose = ca.logic_and(lose, ca.logic_not(turning))
    lock = ca.logic_and(ca.logic_not(tracking), timer >= par["confirm_time"] - 1e-9)
    give_up = ca.logic_and(mode == MODE_REACQUIRE, arc_time >= par["hold_time"] - 1e-9)
    new_mode = ca.if_else(
        lock, MODE_TRACK, ca.if_else(lose, MODE_REACQUIRE, ca.if_else(give_up, MODE_SEARCH, mode))
    )
    changed = new_mode != mode
    timer = ca.if_else(changed, 0, timer)
    arc_time = ca.if_else(changed, 0, arc_time)
    # the re-acquisition arc: the last estimated curve's osculating circle (radius between
    # search_radius and search_radius_max), round its centre
    radius = ca.fmin(1 / ca.fmax(curvature, 1 / par["search_radius_max"]), par["search_radius_max"])
    foot = centroid - centroid_distance * normal0
    arc = ca.vertcat(foot + radius * normal0, radius)
    left = ca.sign(par["v_d"]) * ca.vertcat(-heading[1], heading[0])
    searching = new_mode == MODE_SEARCH
    if integrity:
        # the integrity tick searches about where the dye is released (release_x, release_y): a
        # continuous source lies inside every level curve of its plume, so a spiral out from it
        # crosses the tracked one wherever the current has carried it; from afar the circle's
        # guidance is a transit towards it, and the spiral grows only while the vessel is on it
        release = ca.vertcat(ca.vertcat(par["release_x"], par["release_y"]), par["search_radius"])
        circle = ca.if_else(ca.logic_or(first, give_up), release, old["circle"])
        circle = ca.if_else(lose, arc, circle)
        on_circle = ca.fabs(ca.norm_2(pose[0:2] - circle[0:2]) - circle[2]) < par["lookahead"]
        growing = ca.logic_and(searching, on_circle)
    else:
        circle = ca.if_else(
            first, ca.vertcat(z + par["search_radius"] * left, par["search_radius"]), old["circle"]
        )
        circle = ca.if_else(lose, arc, circle)
        growing = searching
    grown = circle[2] + period * ca.fabs(par["v_d"]) * par["search_spacing"] / (2 * math.pi * circle[2])
    if integrity:
        # a spiral that has grown to search_radius_max starts again from search_radius about the
        # release: a transit inwards crosses every curve about it once more
        grown = ca.if_else(
            ca.logic_and(searching, grown >= par["search_radius_max"]), par["search_radius"], grown
        )
    circle_next = ca.vertcat(
        circle[0:2], ca.if_else(growing, ca.fmin(grown, par["search_radius_max"]), circle[2])
    )
    # 4. guidance at the vessel from the local curve model (value, gradient, curvature: not the
    # Hessian across the track, which the calibration makes unreliable); its Jacobian in the position
    # gives the wanted course's rate along the motion (the Lie derivative). Far from the curve its
    # curvature is limited to 0.8/distance: the circle's centre then stays beyond the vessel (a
    # curve bending away, estimated from afar, would otherwise put the vessel past the centre and
    # send it to the circle's far side)
    xs = ca.SX.sym("x", 2)
    model_curvature = law.clip(curvature, 0.8 / ca.fmax(ca.fabs(centroid_distance), 1e-6))
    distance_s = curve_distance(xs, centroid, centroid_distance, normal0, model_curvature)
    normal_s = ca.jacobian(distance_s, xs).T
    normal_s = normal_s / ca.fmax(ca.norm_2(normal_s), 1e-9)
    track_velocity, _ = level_guidance(
        gsafe * distance_s, gsafe * normal_s, theta[3] + theta[5], current, par
    )
    circle_speed = ca.fabs(par["v_d"])
    if integrity:
        # off the curve (searching, re-acquiring) the vessel slows as the median reading nears c0:
        # the distance it suggests, over the larger of the filter's gradient and the readings' own
        # spread across the layout (a filter that has lost its gradient would put the curve far
        # away), within a lookahead brings the speed down towards speed_min, so that the crossing
        # the tracking mode takes over at is one the hull can turn onto
        fused = fused_median(c, check["use"])
        held = [ca.if_else(check["use"][j] > 0.5, c[j], fused) for j in range(4)]
        width = ca.DM(0.0)
        for i in range(4):
            for j in range(i + 1, 4):
                width = ca.fmax(width, ca.hypot(sx[i] - sx[j], sy[i] - sy[j]))
        spread_gradient = (ca.mmax(ca.vertcat(*held)) - ca.mmin(ca.vertcat(*held))) / ca.fmax(width, 0.1)
        near_level = ca.fabs(fused - par["c0"]) / ca.fmax(ca.fmax(gn, spread_gradient), par["grad_off"])
        floor = ca.fmin(par["speed_min"] / ca.fmax(circle_speed, 1e-9), 1)
        circle_speed = circle_speed * ca.fmin(ca.fmax(near_level / par["lookahead"], floor), 1)
    circle_velocity = circle_guidance(xs, circle, circle_speed, par)
    field_velocity = ca.if_else(new_mode == MODE_TRACK, track_velocity, circle_velocity)
    velocity, jacobian, distance, normal = ca.substitute(
        [field_velocity, ca.jacobian(field_velocity, xs), distance_s, normal_s], [xs], [pose[0:2]]
    )
    # slow down where the path turns more tightly than the hull can at full speed: the curvature the
    # vessel flies (its yaw rate over its speed, low-passed like the curve's) or the circle's
    flown = old["flown_curvature"] + smoothing * (
        speed[2] / ca.fmax(ca.fabs(speed[0]), 0.3) - old["flown_curvature"]
    )
    flown = ca.if_else(first, 0, flown)
    # (the flown curvature only within a lookahead of the curve: a vessel turning towards it from
    # afar flies a tight curve because it is slow, and would be kept slow by it)
    near = ca.logic_and(new_mode == MODE_TRACK, ca.fabs(distance) < par["lookahead"])
    # (an integrity search that is still on its way to the circle transits at speed)
    circle_curvature = 1 / circle_next[2]
    if integrity:
        circle_curvature = ca.if_else(on_circle, circle_curvature, 1 / par["search_radius_max"])
    curve_curvature = ca.fabs(curvature)
    if integrity:
        # (and on its way to the curve from afar, at atan(distance / lookahead) off the tangent, the
        # path bends as the curve does times the cosine of that angle)
        curve_curvature = curve_curvature * par["lookahead"] / ca.sqrt(distance**2 + par["lookahead"] ** 2)
    path_curvature = ca.if_else(
        new_mode == MODE_TRACK,
        ca.fmax(curve_curvature, ca.if_else(near, ca.fabs(flown), 0)),
        circle_curvature,
    )
    if integrity:
        # the calibration turn, once slowed along the curve (below): all but still in the water (5
        # cm/s ahead, whichever way the hull points) turning at calibration_rate (the course rate's
        # feed-forward)
        velocity = ca.if_else(calibration["spinning"], current + 0.05 * heading, velocity)
    wanted = ca.fmax(ca.norm_2(velocity), 1e-9)
    speed_p = p
    if integrity:
        # the outer propeller keeps free, beyond thrust_margin, the headroom that holds the share of
        # ticks with a command at n_max near saturation_target: the noise the estimate passes on to
        # the commands needs room that a steady turn does not (the patrol slows as it needs)
        margin = par["thrust_margin"] + istate[INTEGRITY["headroom"]]
        speed_p = _replaced(p, {"thrust_margin": margin})
    feasible = feasible_speed(path_curvature, -ca.dot(current, velocity) / wanted, speed_p)
    scale = ca.fmin(1, ca.fmax(feasible, par["speed_min"]) / wanted)
    if integrity:
        # (slowing for the calibration turn: along the guidance at 5 cm/s over ground)
        scale = ca.if_else(
            turning, ca.if_else(calibration["spinning"], 1, ca.fmin(scale, 0.05 / wanted)), scale
        )
    velocity = scale * velocity
    # 5. the vessel: its velocity over ground (measured surge and sway) and the wanted course's rate
    # along it
    sway = speed[1]
    ground = speed[0] * heading + sway * ca.vertcat(-heading[1], heading[0])
    # d(field velocity)/dt along the motion; the current is constant, so it is also the rate of the
    # wanted velocity through the water, whose direction the course follows
    along = scale * (jacobian @ ground)
    water = velocity - current
    course_rate = (water[0] * along[1] - water[1] * along[0]) / ca.fmax(ca.dot(water, water), 1e-6)
    if integrity:
        course_rate = ca.if_else(
            calibration["spinning"], ca.sign(par["v_d"]) * par["calibration_rate"], course_rate
        )
    command, _, _, reference_next, integral_next, _ = vessel_command()(
        pose,
        ca.vertcat(speed[0], speed[2]),
        sway,
        current,
        velocity,
        course_rate,
        old["reference"],
        ca.vertcat(old["integral"], old["course_integral"]),
        shaft,
        p,
    )
    nu_ref, omega_ref = reference_next[0], reference_next[1]
    # the course error's integral takes up a steady bias of the curvature feed-forward: it runs only
    # while tracking within a lookahead of the curve (an approach's large course errors would wind it
    # up), adds at most course_integral_rate_max to the yaw rate, and is zero in the other modes
    integrate = near
    if integrity:
        integrate = ca.logic_and(near, ca.logic_not(turning))
    course_integral = ca.if_else(
        new_mode == MODE_TRACK,
        law.clip(
            ca.if_else(integrate, integral_next[2], old["course_integral"]),
            par["course_integral_rate_max"] / ca.fmax(par["k_course_integral"], 1e-9),
        ),
        0,
    )
    if integrity:
        # a turn whose contrast is taken gives the filters its gradient (theirs took the contrast in)
        def measured(theta_j: ca.SX) -> ca.SX:
            gradient = ca.if_else(calibration["accepted"], calibration["gradient"], theta_j[1:3])
            return ca.vertcat(theta_j[0], gradient, theta_j[3:])

        theta = measured(theta)
    next_state = ca.vertcat(
        1,
        theta,
        flat,
        centroid,
        new_mode,
        timer,
        arc_time,
        circle_next,
        integral_next[0:2],
        moments,
        reference_next,
        course_integral,
        flown,
        shaft,
        command,
        shaft_gain,
        shaft_information,
    )
    next_state = ca.if_else(valid, next_state, state)
    out_mode = ca.if_else(valid, new_mode, MODE_INVALID)
    reference = pose[0:2] - distance * normal
    zero2 = ca.DM.zeros(2, 1)
    extra, extra_names = [], []
    if integrity:
        # the reported mode: track only while following the curve, consistent and on it
        following = new_mode == MODE_TRACK
        consistent = check["consistency"] <= par["consistent_threshold"]
        on_curve = ca.fabs(distance) < par["track_distance"]
        # and the fused readings themselves: their median's level error over the estimated gradient
        # (a bias the filter has taken into its field, a drift not yet isolated, moves the estimate
        # with it; the median of three or four readings is moved by no single one)
        agree = ca.fabs(fused - par["c0"]) / gsafe < par["reading_distance"]
        # and the distance's bound below claim_distance: the estimated level error E, two standard
        # deviations of the filter's value and the readings' common calibration error
        # (level_uncertainty c0, which no filter can see) over the gradient g, and E's share of two of
        # the gradient's standard deviations, 2 sigma_g |E| / g^2 (the first order of E/g in g)
        cov = _unpack_covariance(flat)
        level = ca.fabs(distance) * gsafe
        spread = 2 * ca.sqrt(ca.fmax(cov[0, 0], 0)) + par["level_uncertainty"] * ca.fabs(par["c0"])
        bound = (level + spread) / gsafe + 2 * sigma * level / gsafe**2
        bounded = bound < par["claim_distance"]
        honest = ca.logic_and(
            ca.logic_and(
                ca.logic_and(following, agree), ca.logic_not(ca.logic_or(spin["escaping"], turning))
            ),
            ca.logic_and(ca.logic_and(consistent, on_curve), bounded),
        )
        honest_time = ca.if_else(honest, ca.if_else(first, 0, istate[INTEGRITY["honest_time"]]) + period, 0)
        claim = ca.logic_and(honest, honest_time >= par["confirm_time"] - 1e-9)
        reported = ca.if_else(
            following,
            ca.if_else(claim, MODE_TRACK, ca.if_else(consistent, MODE_APPROACH, MODE_DEGRADED)),
            new_mode,
        )
        reported = ca.if_else(turning, MODE_CALIBRATE, reported)
        out_mode = ca.if_else(valid, reported, MODE_INVALID)
        # the headroom grows by headroom_rate per second with a command at n_max and shrinks by
        # headroom_rate target / (1 - target) per second without: it settles where that share of
        # the ticks is saturation_target (or at 0, or at its largest, 0.6 - thrust_margin: a larger
        # one kept 3 ppb of untold noise's patrol at speed_min for a minute). It counts only while
        # following the curve within a lookahead of it (an approach's turns saturate whatever the
        # patrol's speed); elsewhere it is held
        patrol = ca.logic_and(near, ca.logic_not(turning))
        at_limit = ca.logic_and(patrol, ca.fmax(command[0], command[1]) >= par["n_max"] * (1 - 1e-6))
        target = par["saturation_target"]
        shrink = ca.if_else(patrol, -target / (1 - target), 0)
        step = period * par["headroom_rate"] * ca.if_else(at_limit, 1, shrink)
        headroom = ca.if_else(first, 0, istate[INTEGRITY["headroom"]]) + step
        headroom = ca.fmin(ca.fmax(headroom, 0), ca.fmax(0.6 - par["thrust_margin"], 0))
        bank = check["next"]["bank_theta"]
        bank = ca.vertcat(*[measured(bank[j * N_THETA : (j + 1) * N_THETA]) for j in range(4)])
        values = {
            **check["next"],
            "bank_theta": bank,
            **spin["next"],
            **calibration["next"],
            "honest_time": honest_time,
            "headroom": headroom,
        }
        istate_next = ca.vertcat(*[values[name] for name, _ in _INTEGRITY_LAYOUT])
        istate_next = ca.if_else(valid, istate_next, istate)
        extra = [
            istate_next,
            ca.if_else(valid, check["use"], ca.DM.zeros(4, 1)),
            ca.if_else(valid, check["isolated"], 0),
            ca.if_else(valid, check["consistency"], 0),
            ca.if_else(valid, check["noise"], 0),
        ]
        extra_names = ["integrity_next", "sensor_ok", "isolated", "consistency", "noise"]
    return ca.Function(
        "integrity_tick" if integrity else "robust_tick",
        symbols,
        [
            ca.if_else(valid, command[0], 0),
            ca.if_else(valid, command[1], 0),
            ca.if_else(valid, nu_ref, 0),
            ca.if_else(valid, omega_ref, 0),
            ca.if_else(valid, reference, zero2),
            ca.if_else(valid, theta[0], 0),
            ca.if_else(valid, theta[1:3], zero2),
            ca.if_else(valid, theta[3] + theta[5], 0),
            ca.if_else(valid, velocity, zero2),
            out_mode,
            ca.if_else(valid, distance, 0),
            next_state,
            *extra,
        ],
        ["c", "sensor_x", "sensor_y", "pose", "speed", "shaft", "current", "state"]
        + (["integrity"] if integrity else [])
        + ["p"],
        [
            "n_port",
            "n_stbd",
            "nu_ref",
            "omega_ref",
            "reference",
            "c_hat",
            "grad",
            "lap",
            "velocity",
            "mode",
            "distance",
            "state_next",
            *extra_names,
        ],
    )


def variable_rows() -> list[dict]:
    """The Controller FMU's rows for the robust and integrity variants (``models/controller/model.toml``,
    ``variables_from``): the state vectors (:data:`STATE`, :data:`INTEGRITY`), the estimated distance
    to the curve and the integrity outputs."""
    layout = ", ".join(f"{name} {s.start + 1}-{s.stop}" for name, s in STATE.items())
    return [
        {
            "name": "robust_state",
            "causality": "local",
            "size": STATE_SIZE,
            "description": f"robust variant's state (plumecosim.physics.robust.STATE): {layout}",
        },
        {
            "name": "curve_distance",
            "causality": "output",
            "unit": "m",
            "description": "robust variant: estimated distance of the offset point to the level curve "
            "(positive inside; 0 for the other variants)",
        },
        {
            "name": "integrity_state",
            "causality": "local",
            "size": INTEGRITY_SIZE,
            "description": "integrity variant's own state (plumecosim.physics.robust.INTEGRITY): "
            + ", ".join(f"{name} {s.start + 1}-{s.stop}" for name, s in INTEGRITY.items()),
        },
        {
            "name": "sensor_ok",
            "causality": "output",
            "type": "Boolean",
            "size": 4,
            "description": "integrity variant: true while reading i is fused (false: isolated as failed; "
            "true for the other variants)",
        },
        {
            "name": "isolated_sensor",
            "causality": "output",
            "type": "Integer",
            "description": "integrity variant: the fluorometer 1-4 isolated as failed, 0 none",
        },
        {
            "name": "consistency",
            "causality": "output",
            "unit": "1",
            "description": "integrity variant: windowed normalised innovation squared of the fused readings "
            "per degree of freedom (about 1 while the filter's model holds)",
        },
        {
            "name": "noise_estimate",
            "causality": "output",
            "unit": "ppb",
            "description": "integrity variant: the readings' noise standard deviation the filter uses",
        },
    ]
