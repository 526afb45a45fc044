"""The level-curve controller, written once as casadi expressions.

The FMU (``models/controller/generate.py``), the analysis (:mod:`plumecosim.verify`) and the tests
all use the functions below. Equations, sign conventions and what differs from the paper
(Fahad et al., eqns 5-7 and the gradient estimation) are in ``models/controller/readme.md``.

Pieces
------
* :func:`estimator` -- ``c_hat``, ``grad``, ``lap`` at the sensor centroid ``x_r`` from the four
  readings and sensor world positions (variant 0: minimum-Hessian-norm quadratic fit; variant 1:
  the paper's ``gamma = B^+ y``).
* :func:`level_law` -- observer rate of the level-curve point ``xhat`` (eqn 6), tracking law
  ``u_r`` (eqn 7) and offset-point inversion to ``(nu, omega)``.
* :func:`observer_step` -- the exact step of the observer over one controller period with the
  measurements held (the observer is linear in ``xhat`` with a rank-one matrix).
* :func:`shape_command` -- ``|u_r|`` limited along its direction, offset-point inversion, ``nu`` and
  ``omega`` limits.
* :func:`inner_loop` -- surge/yaw PI with steady damping feed-forward, thrust allocation with
  priority to the yaw moment, per-channel anti-windup flags.
* :func:`shaft_lead` -- compensation of the propeller lag with a model of the shaft speeds.
* :func:`control_tick` -- one controller tick composed from the above with the guards
  (``mode`` 0 track, 1 search, 2 invalid input); this is what the FMU runs.

Frames: world ENU, heading ``psi`` counter-clockwise from +x, body y to port.

Examples
--------
>>> import numpy as np
>>> f = estimator()
>>> sx, sy = np.array([0.9, 0.0, -0.9, 0.0]), np.array([0.0, 0.6, 0.0, -0.6])
>>> c = 3.0 + 2.0 * sx - 1.0 * sy  # a linear field
>>> c_hat, grad, lap, centre, ok = f(c, sx, sy, 0)
>>> np.allclose(np.asarray(grad).ravel(), [2.0, -1.0]), round(float(c_hat), 12)
(True, 3.0)
"""

from __future__ import annotations

import math

import casadi as ca

from . import usv

#: The controller's model of the vessel defaults to the vessel's own nominal parameters (one source).
_VESSEL = usv.default_parameters()

#: Controller parameters: name -> (default, unit, description). The FMU's parameter vector is in
#: this order; ``models/controller/model.toml`` declares the same names and defaults (tested).
PARAMETERS: dict[str, tuple[float, str, str]] = {
    "c0": (50.0, "ppb", "tracked concentration level"),
    "k": (1.2, "m2/s", "diffusivity used by the feed-forward"),
    "k1": (5.0, "m2/(s.ppb2)", "observer gain (the gradient is in ppb/m)"),
    "k2": (11.0, "1/s", "tracking gain"),
    "v_d": (1.5, "m/s", "patrol speed along the level curve (positive: counter-clockwise seen from above)"),
    "l0": (1.5, "m", "offset of the tracked point z ahead of the vessel origin"),
    "law_variant": (
        0,
        "1",
        "0 = law as derived, 1 = law as printed in the paper, 2 = robust (vessel-aware, "
        "models/controller/readme.md), 3 = integrity (robust with sensor integrity and honest modes)",
    ),
    "control_period": (0.1, "s", "controller tick period"),
    "grad_min": (0.05, "ppb/m", "below this gradient norm the controller searches (mode 1)"),
    "nu_max": (2.0, "m/s", "limit on |nu_ref|"),
    "omega_max": (
        0.3,
        "rad/s",
        "limit on |omega_ref| (a steady turn at 0.3 rad/s leaves the default vessel 1.45 m/s of surge)",
    ),
    "n_max": (_VESSEL["n_max"], "rev/s", "propeller speed command limit"),
    "thrust_coeff": (
        _VESSEL["thrust_coeff_forward"],
        "N.s2",
        "forward thrust map T = thrust_coeff n|n| (N per (rev/s)^2)",
    ),
    "thrust_coeff_reverse": (
        _VESSEL["thrust_coeff_reverse"],
        "N.s2",
        "reverse thrust map coefficient (N per (rev/s)^2)",
    ),
    "hull_half_beam": (
        _VESSEL["hull_separation"] / 2,
        "m",
        "lateral distance of each propeller from the centreline",
    ),
    "damping_surge_linear": (_VESSEL["damping_x_linear"], "N.s/m", "steady surge damping, linear term"),
    "damping_surge_quadratic": (
        _VESSEL["damping_x_quadratic"],
        "N.s2/m2",
        "steady surge damping, quadratic term",
    ),
    "damping_yaw_linear": (_VESSEL["damping_z_linear"], "N.m.s", "steady yaw damping, linear term"),
    "damping_yaw_quadratic": (_VESSEL["damping_z_quadratic"], "N.m.s2", "steady yaw damping, quadratic term"),
    "kp_surge": (100.0, "N.s/m", "surge speed PI, proportional gain"),
    "ki_surge": (50.0, "N/m", "surge speed PI, integral gain"),
    "kp_yaw": (50.0, "N.m.s", "yaw rate PI, proportional gain"),
    "ki_yaw": (25.0, "N.m", "yaw rate PI, integral gain"),
    "search_speed": (0.5, "m/s", "surge speed of the search circle (mode 1)"),
    "search_radius": (5.0, "m", "radius of the search circle (mode 1)"),
    "ur_max": (
        1.55,
        "m/s",
        "limit on |u_r|, the speed asked of the offset point (direction kept); below the 2 m/s top speed "
        "to leave thrust for turning",
    ),
    "propeller_time_constant": (
        _VESSEL["propeller_time_constant"],
        "s",
        "first-order lag of the shaft speed behind its command (the vessel's)",
    ),
    "propeller_response_time": (
        0.3,
        "s",
        "shaft speed time constant given by the lag compensation (= propeller_time_constant: none)",
    ),
    "command_filter_time": (
        0.5,
        "s",
        "time constant of the first-order filter on the limited u_r before the inversion (0: none)",
    ),
    "k_tie": (
        0.0,
        "1/s",
        "derived law only, not in the paper: pulls the observer point along the curve towards the vessel's "
        "offset point (0 = the paper's free tangential motion)",
    ),
    # --- robust variant (law_variant = 2, plumecosim.physics.robust) ---
    "kf_noise": (0.5, "ppb", "robust: standard deviation of one reading's noise in the field filter"),
    "kf_walk_c": (0.2, "ppb", "robust: field filter, random walk of the local value over one second"),
    "kf_walk_grad": (0.1, "ppb/m", "robust: field filter, random walk of the gradient over one second"),
    "kf_walk_hessian": (0.2, "ppb/m2", "robust: field filter, random walk of the Hessian over one second"),
    "kf_hessian_time": (
        5.0,
        "s",
        "robust: field filter, the Hessian relaxes towards zero with this time constant where "
        "the readings do not hold it",
    ),
    "kf_walk_contrast": (
        0.05,
        "ppb",
        "robust: field filter, random walk of each calibration contrast between the sensors over one second",
    ),
    "kf_side_prior": (
        0.0,
        "ppb",
        "integrity: field filter, prior standard deviation of the port-starboard calibration contrast "
        "(half the offset of unit 2 against unit 4, the side pair of the default diamond); 0 (the "
        "default): not estimated (the robust variant never estimates it)",
    ),
    "kf_walk_side": (
        0.01,
        "ppb",
        "integrity: field filter, random walk of that contrast over one second (none while "
        "kf_side_prior is 0)",
    ),
    "kf_restart": (
        100.0,
        "1",
        "robust: the field filter restarts from its prior when the normalised innovation "
        "squared exceeds this",
    ),
    "k_course": (0.5, "1/s", "robust: gain of the course error in the wanted yaw rate"),
    "k_course_integral": (0.08, "1/s2", "robust: gain of the course error's integral in the wanted yaw rate"),
    "course_lead_time": (
        0.5,
        "s",
        "robust: the course error is taken this far ahead at the yaw rate the course does not yet "
        "follow (the damping of the course loop against the yaw rate's lag)",
    ),
    "course_integral_rate_max": (
        0.03,
        "rad/s",
        "robust: the most yaw rate the course error's integral adds",
    ),
    "lookahead": (4.0, "m", "robust: guidance turns towards the curve by atan(distance / lookahead)"),
    "guidance_gain": (
        1.0,
        "1",
        "robust: common factor on k_course, k_course_integral and 1/lookahead (the course and distance "
        "loops' bandwidths together: verify's gain scan and the gain study vary it)",
    ),
    "kf_advection": (
        0.0,
        "1",
        "robust: weight of the advection by the measured current in the field filter's "
        "process model (1: the PDE's)",
    ),
    "kf_diffusion": (
        0.0,
        "1",
        "robust: weight of the diffusion k lap in the field filter's process model (1: the "
        "PDE; 0: advection only)",
    ),
    "curve_motion_ff": (
        0.0,
        "1",
        "robust: weight of the curve's own normal velocity (v.grad - k lap)/|grad| in the guidance",
    ),
    "reference_filter_time": (
        0.3,
        "s",
        "robust: time constant of the filter on the virtual controls (its rate is their "
        "feed-forward; 0: none)",
    ),
    "surge_gain": (
        1.0,
        "1/s",
        "robust: decay rate of the surge speed error (the design model's inertia times it)",
    ),
    "surge_integral_gain": (0.2, "1/s2", "robust: integral gain of the surge speed error"),
    "yaw_rate_gain": (2.0, "1/s", "robust: decay rate of the yaw rate error"),
    "yaw_rate_integral_gain": (0.5, "1/s2", "robust: integral gain of the yaw rate error"),
    "turn_rate_max": (
        0.4,
        "rad/s",
        "robust: limit on the wanted yaw rate (the hull turns at up to 0.46 rad/s)",
    ),
    "speed_min": (0.5, "m/s", "robust: the guidance slows down in tight turns, not below this"),
    "curvature_filter_time": (
        5.0,
        "s",
        "robust: memory of the curve's curvature estimate and time constant of the low-pass on the "
        "flown curvature",
    ),
    "curvature_prior_weight": (
        0.05,
        "m2",
        "robust: weight of the Hessian's curvature in the curve's curvature estimate, as a squared "
        "distance moved along the curve",
    ),
    "thrust_margin": (
        0.23,
        "1",
        "robust: share of the outer propeller's thrust kept free in a steady turn (sets the "
        "speed in tight turns)",
    ),
    "shaft_forgetting": (
        0.99,
        "1",
        "robust: forgetting factor per tick of the shaft-lag identification (1: none)",
    ),
    "lag_schedule": (
        0.6,
        "1",
        "robust: k_course, k_course_integral and 1/lookahead scale as max(identified shaft lag / "
        "propeller_time_constant, 1)^-lag_schedule (k_course_integral squared; 0: no scheduling)",
    ),
    "grad_on": (0.5, "ppb/m", "robust: tracking starts at a gradient of at least this"),
    "grad_off": (0.25, "ppb/m", "robust: tracking is lost below this gradient"),
    "grad_rel_on": (
        0.35,
        "1",
        "robust: tracking starts when the gradient's standard deviation is at most this share of it",
    ),
    "grad_rel_off": (
        0.7,
        "1",
        "robust: tracking is lost when the gradient's standard deviation exceeds this share",
    ),
    "confirm_time": (1.0, "s", "robust: how long the gradient must be good before tracking starts"),
    "lost_time": (0.5, "s", "robust: how long the gradient must be bad before tracking is lost"),
    "hold_time": (10.0, "s", "robust: time on the last curve's arc before searching"),
    "search_spacing": (8.0, "m", "robust: the search spiral's radius grows by this per turn"),
    "search_radius_max": (40.0, "m", "robust: largest radius of the search spiral and of an arc"),
    "design_mass": (
        _VESSEL["mass_hull"] + _VESSEL["mass_payload"],
        "kg",
        "robust: the design model's mass (the vessel's hull and payload)",
    ),
    "design_added_mass_surge": (_VESSEL["added_mass_x"], "kg", "robust: the design model's surge added mass"),
    "design_added_mass_sway": (_VESSEL["added_mass_y"], "kg", "robust: the design model's sway added mass"),
    "design_inertia_yaw": (_VESSEL["inertia_z"], "kg.m2", "robust: the design model's yaw moment of inertia"),
    "design_added_inertia_yaw": (
        _VESSEL["added_inertia_z"],
        "kg.m2",
        "robust: the design model's yaw added inertia",
    ),
    "design_damping_sway_linear": (
        _VESSEL["damping_y_linear"],
        "N.s/m",
        "robust: the design model's linear sway damping",
    ),
    "design_damping_sway_quadratic": (
        _VESSEL["damping_y_quadratic"],
        "N.s2/m2",
        "robust: the design model's quadratic sway damping",
    ),
    # --- integrity variant (law_variant = 3, plumecosim.physics.robust.integrity_tick) ---
    "integrity_window": (
        1.0,
        "s",
        "integrity: time constant of the windowed (exponentially weighted) innovation statistics",
    ),
    "fault_threshold": (
        12.0,
        "1",
        "integrity: a reading is a fault candidate when its windowed squared residual against the "
        "filter blind to it, over its variance, exceeds this",
    ),
    "consistent_threshold": (
        3.0,
        "1",
        "integrity: a filter is consistent while its windowed normalised innovation squared per degree "
        "of freedom is at most this",
    ),
    "isolate_time": (0.3, "s", "integrity: how long a reading must stay the best fault candidate"),
    "isolation_ratio": (
        1.4,
        "1",
        "integrity: a reading is a fault candidate when every filter that fuses it disagrees with its "
        "readings this many times more than the filter blind to it (and more than 1.3)",
    ),
    "bank_time": (
        1.0,
        "s",
        "integrity: how long a reading must stay the best fault candidate on the bank's agreement alone "
        "(isolation_ratio; isolate_time on its residual or when flat)",
    ),
    "flat_ratio": (
        0.05,
        "1",
        "integrity: a reading is stuck when its windowed squared change per tick is below this share of "
        "the least of the other three's and of the change expected of it (the field's along its path and "
        "the noise's, each beyond noise_min)",
    ),
    "recover_threshold": (
        6.0,
        "1",
        "integrity: an isolated reading is taken back when its windowed residual stays below this ...",
    ),
    "recover_time": (3.0, "s", "integrity: ... for this long"),
    "noise_window": (
        10.0,
        "s",
        "integrity: the readings' noise is estimated from the main filter's innovations over this time "
        "(covariance matching; it starts at kf_noise; 0: kf_noise, fixed)",
    ),
    "noise_min": (0.05, "ppb", "integrity: the least noise estimate"),
    "noise_max": (
        4.0,
        "ppb",
        "integrity: the largest noise estimate (larger innovations are the field model's misfit: the "
        "filter is then inconsistent, not noisier)",
    ),
    "track_distance": (
        0.5,
        "m",
        "integrity: the mode says track only while the estimated distance to the curve is below this",
    ),
    "level_uncertainty": (
        0.05,
        "1",
        "integrity: the readings' common calibration error, as a share of c0, counted in the distance's "
        "bound",
    ),
    "claim_distance": (
        1.0,
        "m",
        "integrity: the mode says track only while the distance's bound (estimate, two standard "
        "deviations of the filter's value, level_uncertainty) is below this",
    ),
    "reading_distance": (
        0.75,
        "m",
        "integrity: ... and the median of the fused readings is within this many metres of c0 along "
        "the estimated gradient",
    ),
    "release_x": (
        0.0,
        "m",
        "integrity: where the dye is released (east): the search spiral's centre (the controller assumes "
        "a continuous release there, inside every level curve it tracks)",
    ),
    "release_y": (0.0, "m", "integrity: where the dye is released (north)"),
    "saturation_target": (
        0.03,
        "1",
        "integrity: the share of ticks with a propeller command at n_max that the headroom (thrust kept "
        "free beyond thrust_margin, which slows the patrol) holds the commands to",
    ),
    "headroom_rate": (
        0.25,
        "1/s",
        "integrity: how fast the headroom grows while a command is at n_max (it shrinks at this times "
        "saturation_target / (1 - saturation_target))",
    ),
    "spin_speed": (
        0.4,
        "m/s",
        "integrity: below this surge speed the hull's turn counts towards the turning-in-place trap",
    ),
    "spin_turn": (
        2 * math.pi,
        "rad",
        "integrity: the turning-in-place trap springs when the hull has turned this far (either way) "
        "while tracking below spin_speed, on spread headings: the gradient fixed to the hull it saw "
        "across the hull (the port-starboard calibration contrast) is taken off the estimate, and the "
        "guidance steers by the part fixed to the earth ...",
    ),
    "spin_hold": (10.0, "s", "integrity: ... for this long (the mode does not say track meanwhile)"),
    "calibration_turn": (
        0.0,
        "rad",
        "integrity: once, after the first lock, the hull turns this far on the spot (mode calibrate; "
        "2 pi: a full turn) and measures the calibration contrast of units 2 and 4 (port and starboard "
        "on the default diamond), which no patrol can tell from the gradient across the track; 0 (the "
        "default): never",
    ),
    "calibration_rate": (
        0.3,
        "rad/s",
        "integrity: ... at this yaw rate (below turn_rate_max: the propeller turning backwards, the weaker, "
        "must also hold the hull still), once it has slowed along the curve below spin_speed",
    ),
    "calibration_delay": (
        60.0,
        "s",
        "integrity: ... when the guidance has followed the curve, estimated within claim_distance, this "
        "long, where the current carries a hull turning on the spot less than track_distance across it",
    ),
    "calibration_max": (
        0.25,
        "1",
        "integrity: a measured relative contrast beyond this, or one whose gradient the pair of units 1 "
        "and 3 contradicts, is rejected (a failed unit) and the readings are left as they are",
    ),
}
PARAMETER_NAMES: tuple[str, ...] = tuple(PARAMETERS)
#: What each parameter must satisfy, checked by the FMU at initialization (the rows' ``limit``, C
#: generated by :mod:`plumecosim.toolchain.limits`): ``"positive"`` (> 0), ``"nonnegative"`` (>= 0)
#: or ``"finite"``, each also finite; or, for an integer, the tuple of its allowed values with their
#: meanings.
PARAMETER_LIMITS: dict[str, str | tuple[tuple[int, str], ...]] = {
    "c0": "finite",
    "k": "nonnegative",
    "k1": "positive",
    "k2": "nonnegative",
    "v_d": "finite",
    "l0": "positive",
    "law_variant": ((0, "derived"), (1, "as printed"), (2, "robust"), (3, "integrity")),
    "control_period": "positive",
    "grad_min": "positive",
    "nu_max": "positive",
    "omega_max": "positive",
    "n_max": "positive",
    "thrust_coeff": "positive",
    "thrust_coeff_reverse": "positive",
    "hull_half_beam": "positive",
    "damping_surge_linear": "finite",
    "damping_surge_quadratic": "finite",
    "damping_yaw_linear": "finite",
    "damping_yaw_quadratic": "finite",
    "kp_surge": "finite",
    "ki_surge": "finite",
    "kp_yaw": "finite",
    "ki_yaw": "finite",
    "search_speed": "finite",
    "search_radius": "positive",
    "ur_max": "positive",
    "propeller_time_constant": "positive",
    "propeller_response_time": "positive",
    "command_filter_time": "nonnegative",
    "k_tie": "finite",
    "kf_noise": "positive",
    "kf_walk_c": "positive",
    "kf_walk_grad": "positive",
    "kf_walk_hessian": "positive",
    "kf_walk_contrast": "positive",
    "kf_side_prior": "nonnegative",
    "kf_walk_side": "nonnegative",
    "kf_hessian_time": "positive",
    "kf_restart": "positive",
    "k_course": "nonnegative",
    "k_course_integral": "nonnegative",
    "lookahead": "positive",
    "course_lead_time": "nonnegative",
    "course_integral_rate_max": "nonnegative",
    "guidance_gain": "positive",
    "kf_advection": "finite",
    "kf_diffusion": "finite",
    "curve_motion_ff": "finite",
    "reference_filter_time": "nonnegative",
    "surge_gain": "nonnegative",
    "surge_integral_gain": "nonnegative",
    "yaw_rate_gain": "nonnegative",
    "yaw_rate_integral_gain": "nonnegative",
    "turn_rate_max": "positive",
    "speed_min": "nonnegative",
    "curvature_filter_time": "positive",
    "curvature_prior_weight": "positive",
    "thrust_margin": "nonnegative",
    "shaft_forgetting": "positive",
    "lag_schedule": "nonnegative",
    "grad_on": "positive",
    "grad_off": "positive",
    "grad_rel_on": "positive",
    "grad_rel_off": "positive",
    "confirm_time": "nonnegative",
    "lost_time": "nonnegative",
    "hold_time": "nonnegative",
    "search_spacing": "nonnegative",
    "search_radius_max": "positive",
    "design_mass": "positive",
    "design_added_mass_surge": "nonnegative",
    "design_added_mass_sway": "nonnegative",
    "design_inertia_yaw": "positive",
    "design_added_inertia_yaw": "nonnegative",
    "design_damping_sway_linear": "nonnegative",
    "design_damping_sway_quadratic": "nonnegative",
    "integrity_window": "positive",
    "fault_threshold": "positive",
    "consistent_threshold": "positive",
    "isolate_time": "nonnegative",
    "isolation_ratio": "positive",
    "bank_time": "nonnegative",
    "flat_ratio": "nonnegative",
    "recover_threshold": "positive",
    "recover_time": "nonnegative",
    "noise_window": "nonnegative",
    "noise_min": "positive",
    "noise_max": "positive",
    "track_distance": "positive",
    "reading_distance": "positive",
    "release_x": "finite",
    "release_y": "finite",
    "saturation_target": "positive",
    "headroom_rate": "nonnegative",
    "level_uncertainty": "nonnegative",
    "claim_distance": "positive",
    "spin_speed": "nonnegative",
    "spin_turn": "positive",
    "spin_hold": "nonnegative",
    "calibration_turn": "nonnegative",
    "calibration_rate": "positive",
    "calibration_delay": "nonnegative",
    "calibration_max": "positive",
}


def parameter_rows() -> list[dict]:
    """The FMU's parameter rows of ``models/controller/model.toml`` (``variables_from``), from
    :data:`PARAMETERS`: the one list of the controller's parameters."""
    return [
        {
            "name": name,
            "causality": "parameter",
            "type": "Integer" if name == "law_variant" else "Real",
            "start": value,
            "unit": None if name == "law_variant" else unit,
            "description": description,
            "limit": PARAMETER_LIMITS[name],
        }
        for name, (value, unit, description) in PARAMETERS.items()
    ]


MODE_TRACK, MODE_SEARCH, MODE_INVALID = 0, 1, 2


def is_printed(variant: ca.SX) -> ca.SX:
    """1 where ``law_variant`` is 1 (the paper's law as printed)."""
    return ca.fabs(variant - 1) < 0.5


_LAYOUT_TOL = 1e-6  # dimensionless determinant below which the sensor layout is degenerate
_FINITE = 1e300


def default_parameters() -> dict[str, float]:
    """Default controller parameters (name -> value, SI units, shaft speed in rev/s)."""
    return {name: value for name, (value, _, _) in PARAMETERS.items()}


def parameter_vector(params: dict[str, float] | None = None) -> list[float]:
    """Parameters in the order of :data:`PARAMETER_NAMES`; missing names take their default.

    Raises
    ------
    KeyError
        On a name that is not a controller parameter.
    """
    values = default_parameters()
    for name, value in (params or {}).items():
        if name not in values:
            raise KeyError(f"controller parameter '{name}' is unknown; known: {list(PARAMETER_NAMES)}")
        values[name] = float(value)
    return [values[name] for name in PARAMETER_NAMES]


def unpack(p: ca.SX) -> dict[str, ca.SX]:
    """The parameter vector ``p`` (:data:`PARAMETER_NAMES` order) as name -> element."""
    return dict(zip(PARAMETER_NAMES, ca.vertsplit(p), strict=True))


def _estimate_derived(c: ca.SX, dx: ca.SX, dy: ca.SX) -> tuple:
    """Minimum-Frobenius-norm Hessian quadratic fit; c and grad are exact on linear fields."""
    scale = ca.sqrt(ca.sum1(dx**2 + dy**2) / 4)
    ok_scale = scale > 1e-9
    scale = ca.if_else(ok_scale, scale, 1.0)
    m1 = ca.horzcat(ca.DM.ones(4, 1), dx / scale, dy / scale)
    m2 = 0.5 * ca.horzcat(dx**2, ca.sqrt(2) * dx * dy, dy**2) / scale**2
    gram = m1.T @ m1
    ok = ca.logic_and(ok_scale, ca.det(gram) > _LAYOUT_TOL)
    gram = ca.if_else(ok, gram, ca.DM.eye(3))
    gram_inv = ca.inv(gram)
    projector = ca.DM.eye(4) - m1 @ gram_inv @ m1.T  # rank one: the curvature-only reading combination
    seen = ca.trace(m2.T @ projector @ m2)
    visible = seen > 1e-12
    h_scaled = ca.if_else(visible, m2.T @ projector @ c / ca.if_else(visible, seen, 1.0), ca.DM.zeros(3, 1))
    theta = gram_inv @ m1.T @ (c - m2 @ h_scaled)
    grad = theta[1:3] / scale
    lap = (h_scaled[0] + h_scaled[2]) / scale**2
    return theta[0], grad, lap, ok


def _estimate_printed(c: ca.SX, dx: ca.SX, dy: ca.SX) -> tuple:
    """The paper's gamma = B^T (B B^T)^-1 y, y = c - mean(c), h = [H11, H12, H21, H22]."""
    b = ca.horzcat(dx, dy, 0.5 * dx**2, 0.5 * dx * dy, 0.5 * dx * dy, 0.5 * dy**2)
    bbt = b @ b.T
    size = ca.trace(bbt) / 4
    ok = ca.logic_and(size > 1e-18, ca.det(bbt) > _LAYOUT_TOL * ca.if_else(size > 1e-18, size, 1.0) ** 4)
    bbt = ca.if_else(ok, bbt, ca.DM.eye(4))
    c_hat = ca.sum1(c) / 4
    gamma = b.T @ ca.solve(bbt, c - c_hat)
    return c_hat, gamma[0:2], gamma[2] + gamma[5], ok


def estimator() -> ca.Function:
    """``(c[4], sensor_x[4], sensor_y[4], variant) -> (c_hat, grad[2], lap, centre[2], layout_ok)``.

    Everything is estimated at the sensor centroid ``centre`` (the paper's ``x_r``). Variant 0
    (derived): fit ``c_i = c_hat + d_i.grad + d_i^T H d_i / 2`` (``d_i`` = sensor minus centroid)
    exactly with the Hessian of least Frobenius norm; ``c_hat`` and ``grad`` are unbiased on
    linear fields. Variant 1 (printed): the paper's ``c_hat = mean(c)``, ``gamma = B^+ y``.
    ``layout_ok`` is 0 for a degenerate (e.g. collinear) layout; the estimates are then finite
    but meaningless.
    """
    c, sx, sy = ca.SX.sym("c", 4), ca.SX.sym("sensor_x", 4), ca.SX.sym("sensor_y", 4)
    variant = ca.SX.sym("variant")
    centre = ca.vertcat(ca.sum1(sx), ca.sum1(sy)) / 4
    dx, dy = sx - centre[0], sy - centre[1]
    derived, printed = _estimate_derived(c, dx, dy), _estimate_printed(c, dx, dy)
    use_printed = is_printed(variant)
    out = [ca.if_else(use_printed, p, d) for d, p in zip(derived, printed, strict=True)]
    return ca.Function(
        "estimator",
        [c, sx, sy, variant],
        [out[0], out[1], out[2], centre, out[3]],
        ["c", "sensor_x", "sensor_y", "variant"],
        ["c_hat", "grad", "lap", "centre", "layout_ok"],
    )


def _offset_inverse(u_r: ca.SX, psi: ca.SX, l0: ca.SX, printed: ca.SX) -> tuple[ca.SX, ca.SX]:
    """``(nu, omega)`` from ``u_r``: derived ``C^-1 u_r``, printed ``D u_r`` (see :func:`level_law`)."""
    cos, sin = ca.cos(psi), ca.sin(psi)
    nu = cos * u_r[0] + sin * u_r[1]
    omega = ca.if_else(printed, -sin * u_r[0] - cos * u_r[1], -sin * u_r[0] + cos * u_r[1]) / l0
    return nu, omega


def level_law() -> ca.Function:
    """Observer rate (eqn 6), tracking law (eqn 7) and offset-point inversion (eqn 5).

    ``(grad[2], lap, c_hat, centre[2], xhat[2], pose[3], current[2], p) ->
    (xhat_dot[2], u_r[2], nu, omega, feed_forward[2])`` with ``pose = [x, y, psi]`` of the vessel
    origin, ``p`` the parameter vector (:data:`PARAMETER_NAMES`) and ``feed_forward`` the
    level-set plus patrol terms. Valid for ``|grad| > 0``; :func:`control_tick` guards the rest.

    Variant 0 (derived): ``ff = (v.g - k lap) g/|g|^2 + v_d t - k_tie ((xhat - z).t) t`` with
    ``t = A^T g/|g|`` (the last term, ours, ties the observer to the vessel along the curve; A^T
    turns the gradient clockwise, so the patrol is counter-clockwise around a maximum), tracking
    error ``z - xhat``
    with ``z`` the offset point, inverse ``C^-1 = [[cos, sin], [-sin/l0, cos/l0]]``.
    Variant 1 (printed): ``ff = -(v.g + k lap) g/|g|^2 + v_d A g/|g|``, tracking error
    ``x_r - xhat``, the printed ``D = [[cos, sin], [-sin/l0, -cos/l0]]``.
    """
    grad, lap, c_hat = ca.SX.sym("grad", 2), ca.SX.sym("lap"), ca.SX.sym("c_hat")
    centre, xhat, pose = ca.SX.sym("centre", 2), ca.SX.sym("xhat", 2), ca.SX.sym("pose", 3)
    current, p = ca.SX.sym("current", 2), ca.SX.sym("p", len(PARAMETER_NAMES))
    par = unpack(p)
    printed = is_printed(par["law_variant"])
    g2 = ca.sumsqr(grad)
    gn = ca.sqrt(g2)
    vg = ca.dot(current, grad)
    rot_ccw = ca.vertcat(-grad[1], grad[0])  # A g, A = [[0, -1], [1, 0]]
    cos, sin, l0 = ca.cos(pose[2]), ca.sin(pose[2]), par["l0"]
    z = pose[0:2] + l0 * ca.vertcat(cos, sin)
    tangent = -rot_ccw / gn  # A^T g/|g|, the counter-clockwise tangent of the level curve
    tie = -par["k_tie"] * ca.dot(xhat - z, tangent) * tangent  # along the curve: leaves c(xhat) alone
    ff_derived = (vg - par["k"] * lap) * grad / g2 + par["v_d"] * tangent + tie
    ff_printed = -(vg + par["k"] * lap) * grad / g2 + par["v_d"] * rot_ccw / gn
    ff = ca.if_else(printed, ff_printed, ff_derived)
    level_error = ca.dot(grad, xhat - centre) + c_hat - par["c0"]
    xhat_dot = ff - par["k1"] * grad * level_error
    tracked = ca.if_else(printed, centre, z)
    u_r = xhat_dot - par["k2"] * (tracked - xhat)
    nu, omega = _offset_inverse(u_r, pose[2], l0, printed)
    return ca.Function(
        "level_law",
        [grad, lap, c_hat, centre, xhat, pose, current, p],
        [xhat_dot, u_r, nu, omega, ff],
        ["grad", "lap", "c_hat", "centre", "xhat", "pose", "current", "p"],
        ["xhat_dot", "u_r", "nu", "omega", "feed_forward"],
    )


def observer_step() -> ca.Function:
    """Exact step of ``xhat' = a - k1 g (g.(xhat - x_r) + c_hat - c0)`` over ``h`` with a, g held.

    ``(xhat[2], a[2], grad[2], c_hat, centre[2], h, k1, c0) -> xhat_next[2]``. With
    ``lam = k1 |g|^2`` and ``e = g/|g|``: ``delta(h) = delta + h b + e((e.b)(phi - h) - lam phi e.delta)``,
    ``b = a - k1 (c_hat - c0) g``, ``phi = (1 - exp(-lam h))/lam`` (``h`` for ``lam h`` -> 0).
    """
    xhat, a, grad = ca.SX.sym("xhat", 2), ca.SX.sym("a", 2), ca.SX.sym("grad", 2)
    c_hat, centre, h = ca.SX.sym("c_hat"), ca.SX.sym("centre", 2), ca.SX.sym("h")
    k1, c0 = ca.SX.sym("k1"), ca.SX.sym("c0")
    g2 = ca.sumsqr(grad)
    lam = k1 * g2
    small = lam * h < 1e-8
    lam_safe = ca.if_else(small, 1.0, lam)
    phi = ca.if_else(small, h * (1 - 0.5 * lam * h), -ca.expm1(-lam_safe * h) / lam_safe)
    gn = ca.sqrt(g2)
    e = ca.if_else(gn > 0, grad / ca.if_else(gn > 0, gn, 1.0), ca.DM.zeros(2, 1))
    delta = xhat - centre
    b = a - k1 * (c_hat - c0) * grad
    delta_next = delta + h * b + e * (ca.dot(e, b) * (phi - h) - lam * phi * ca.dot(e, delta))
    return ca.Function(
        "observer_step",
        [xhat, a, grad, c_hat, centre, h, k1, c0],
        [centre + delta_next],
        ["xhat", "a", "grad", "c_hat", "centre", "h", "k1", "c0"],
        ["xhat_next"],
    )


def clip(x: ca.SX, limit: ca.SX) -> ca.SX:
    """``x`` clipped to ``[-limit, limit]``."""
    return ca.fmin(ca.fmax(x, -limit), limit)


def limit_norm(v: ca.SX, limit: ca.SX) -> ca.SX:
    """``v`` scaled down to ``|v| <= limit``, direction kept."""
    norm = ca.norm_2(v)
    return v * ca.if_else(norm > limit, limit / ca.fmax(norm, limit), 1.0)


def shape_command() -> ca.Function:
    """``(u_r[2], psi, p) -> (nu, omega)``: the offset-point inversion of a feasible ``u_r``.

    ``u_r`` is limited to ``|u_r| <= ur_max`` keeping its direction (clipping its components, or
    ``nu`` alone, would turn it), then inverted, ``(nu, omega) = C^-1 u_r`` (derived) or ``D u_r``
    (printed, see :func:`level_law`), and ``nu``, ``omega`` are clipped to ``nu_max``,
    ``omega_max``. While ``|omega| < omega_max`` the offset point moves exactly along the limited
    ``u_r``; beyond it the vessel turns at its rate limit and keeps its surge speed.
    """
    u_r, psi, p = ca.SX.sym("u_r", 2), ca.SX.sym("psi"), ca.SX.sym("p", len(PARAMETER_NAMES))
    par = unpack(p)
    nu, omega = _offset_inverse(
        limit_norm(u_r, par["ur_max"]), psi, par["l0"], is_printed(par["law_variant"])
    )
    return ca.Function(
        "shape_command",
        [u_r, psi, p],
        [clip(nu, par["nu_max"]), clip(omega, par["omega_max"])],
        ["u_r", "psi", "p"],
        ["nu", "omega"],
    )


def allocate() -> ca.Function:
    """``(surge_force, yaw_moment, p) -> (n_port, n_stbd, excess[2])``: thrust allocation with priority
    to the yaw moment.

    Per side a common-mode thrust ``m = X/2`` and a differential ``d = N/(2b)``, ``T_stbd = m + d``,
    ``T_port = m - d`` (starboard ahead turns counter-clockwise). ``d`` is limited to what the two
    propellers can give (``(T_fwd + T_rev)/2``, ``T_fwd = k_fwd n_max^2``, ``T_rev = k_rev n_max^2``),
    then ``m`` to ``[-T_rev + |d|, T_fwd - |d|]`` so that neither propeller saturates: when one would,
    the common mode (surge) gives way, not the turn. ``n = sign(T) sqrt(|T|/k)`` with the forward or
    reverse coefficient. ``excess`` = wanted minus delivered ``(m, d)`` (N): zero where a channel was
    not limited.
    """
    surge, yaw, p = ca.SX.sym("surge_force"), ca.SX.sym("yaw_moment"), ca.SX.sym("p", len(PARAMETER_NAMES))
    par = unpack(p)
    thrust_fwd = par["thrust_coeff"] * par["n_max"] ** 2
    thrust_rev = par["thrust_coeff_reverse"] * par["n_max"] ** 2
    d_wanted = yaw / (2 * par["hull_half_beam"])
    d = clip(d_wanted, 0.5 * (thrust_fwd + thrust_rev))
    m_wanted = 0.5 * surge
    m = ca.fmin(ca.fmax(m_wanted, -thrust_rev + ca.fabs(d)), thrust_fwd - ca.fabs(d))

    def shaft_speed(thrust: ca.SX) -> ca.SX:
        # one square root of |T|, not one per direction: differentiable wherever T != 0 (verify)
        coeff = ca.if_else(thrust >= 0, par["thrust_coeff"], par["thrust_coeff_reverse"])
        speed = ca.sign(thrust) * ca.sqrt(ca.fabs(thrust) / coeff)
        return clip(speed, par["n_max"])  # rounding only: |m| + |d| is within the limits

    return ca.Function(
        "allocate",
        [surge, yaw, p],
        [shaft_speed(m - d), shaft_speed(m + d), ca.vertcat(m_wanted - m, d_wanted - d)],
        ["surge_force", "yaw_moment", "p"],
        ["n_port", "n_stbd", "excess"],
    )


def inner_loop() -> ca.Function:
    """``(nu_ref, omega_ref, u, r, integral[2], p) -> (n_port, n_stbd, hold[2])``.

    Surge force ``X = d_ul nu + d_uq nu|nu| + kp_u (nu - u) + ki_u I_u`` and yaw moment
    ``N = d_rl omega + d_rq omega|omega| + kp_r (omega - r) + ki_r I_r``, allocated by :func:`allocate`
    (priority to the yaw moment). ``hold`` (surge, yaw) is 1 where that channel was limited and its
    speed error would push further into the limit: the integrator of that channel is held
    (conditional-integration anti-windup).
    """
    nu, omega, u, r = ca.SX.sym("nu_ref"), ca.SX.sym("omega_ref"), ca.SX.sym("u"), ca.SX.sym("r")
    integral, p = ca.SX.sym("integral", 2), ca.SX.sym("p", len(PARAMETER_NAMES))
    par = unpack(p)
    surge = (
        par["damping_surge_linear"] * nu
        + par["damping_surge_quadratic"] * nu * ca.fabs(nu)
        + par["kp_surge"] * (nu - u)
        + par["ki_surge"] * integral[0]
    )
    yaw = (
        par["damping_yaw_linear"] * omega
        + par["damping_yaw_quadratic"] * omega * ca.fabs(omega)
        + par["kp_yaw"] * (omega - r)
        + par["ki_yaw"] * integral[1]
    )
    n_port, n_stbd, excess = allocate()(surge, yaw, p)
    error_u, error_r = nu - u, omega - r
    hold_surge = ca.logic_or(
        ca.logic_and(excess[0] > 0, error_u > 0), ca.logic_and(excess[0] < 0, error_u < 0)
    )
    hold_yaw = ca.logic_or(ca.logic_and(excess[1] > 0, error_r > 0), ca.logic_and(excess[1] < 0, error_r < 0))
    return ca.Function(
        "inner_loop",
        [nu, omega, u, r, integral, p],
        [n_port, n_stbd, ca.vertcat(hold_surge, hold_yaw)],
        ["nu_ref", "omega_ref", "u", "r", "integral", "p"],
        ["n_port", "n_stbd", "hold"],
    )


def shaft_lead() -> ca.Function:
    """``(n_wanted[2], n_model[2], p) -> (n_cmd[2], n_model_next[2])``: propeller-lag compensation.

    The shaft speed follows its command with a first-order lag ``tau_n`` (``propeller_time_constant``,
    1 s on the default vessel: too slow for the heading loop, see ``models/controller/readme.md``).
    The controller runs the same lag as a model driven by its own (held) commands, ``n_model``, and
    commands ``n_cmd = n_model + g (n_wanted - n_model)``, ``g = (1 - exp(-T/tau_c))/(1 - exp(-T/tau_n))``
    (``tau_c`` = ``propeller_response_time``), clipped to ``+-n_max``: over one period the modelled
    shaft speed moves towards ``n_wanted`` as a lag of ``tau_c`` would. ``n_model_next`` is the exact
    step of the model under ``n_cmd`` held for ``T``.
    """
    wanted, model, p = ca.SX.sym("n_wanted", 2), ca.SX.sym("n_model", 2), ca.SX.sym("p", len(PARAMETER_NAMES))
    par = unpack(p)
    period = par["control_period"]
    decay = ca.exp(-period / par["propeller_time_constant"])
    gain = -ca.expm1(-period / par["propeller_response_time"]) / -ca.expm1(
        -period / par["propeller_time_constant"]
    )
    command = clip(model + gain * (wanted - model), par["n_max"])
    return ca.Function(
        "shaft_lead",
        [wanted, model, p],
        [command, command + (model - command) * decay],
        ["n_wanted", "n_model", "p"],
        ["n_cmd", "n_model_next"],
    )


def is_finite(x: ca.SX) -> ca.SX:
    """1 where ``x`` is finite, 0 for NaN and +-Inf."""
    return ca.fabs(x) < _FINITE


def control_tick() -> ca.Function:
    """One controller tick, the function the FMU runs every ``control_period``.

    Inputs ``(c[4], sensor_x[4], sensor_y[4], pose[3], speed[2] = [u, r], current[2],
    xhat[2], integral[2], reset_xhat, p, shaping[4])``; outputs ``(n_port, n_stbd, nu_ref, omega_ref,
    xhat_used[2], xhat_next[2], integral_next[2], c_hat, grad[2], lap, mode, u_r[2],
    shaping_next[4])``. ``shaping`` is the inner loop's state: the modelled shaft speeds (port,
    starboard) of :func:`shaft_lead` and the filtered, limited ``u_r`` (``command_filter_time``);
    zeros at the start. ``u_r`` is the law's, before limiting and filtering.

    ``reset_xhat`` > 0.5 starts the observer at the offset point ``z``. Modes: 0 track;
    1 search (``|grad| < grad_min``): a counter-clockwise circle at ``search_speed`` of radius
    ``search_radius``, observer held at ``z`` so tracking resumes without a jump; 2 invalid (a
    NaN/Inf input or a degenerate sensor layout): zero propeller commands, observer and
    integrators held. Every output is finite whatever the inputs.
    """
    c, sx, sy = ca.SX.sym("c", 4), ca.SX.sym("sensor_x", 4), ca.SX.sym("sensor_y", 4)
    pose, speed, current = ca.SX.sym("pose", 3), ca.SX.sym("speed", 2), ca.SX.sym("current", 2)
    xhat_in, integral = ca.SX.sym("xhat", 2), ca.SX.sym("integral", 2)
    reset, p = ca.SX.sym("reset_xhat"), ca.SX.sym("p", len(PARAMETER_NAMES))
    shaping = ca.SX.sym("shaping", 4)
    par = unpack(p)
    inputs = ca.vertcat(c, sx, sy, pose, speed, current, xhat_in, integral, shaping)
    finite = ca.DM.ones(1)
    for i in range(inputs.numel()):
        finite = ca.logic_and(finite, is_finite(inputs[i]))
    symbols = [c, sx, sy, pose, speed, current, xhat_in, integral, reset, p, shaping]
    c, sx, sy, pose, speed, current, xhat_in, integral, shaping = (
        ca.if_else(is_finite(x), x, 0) for x in (c, sx, sy, pose, speed, current, xhat_in, integral, shaping)
    )
    c_hat, grad, lap, centre, layout_ok = estimator()(c, sx, sy, par["law_variant"])
    valid = ca.logic_and(finite, layout_ok)
    gn = ca.norm_2(grad)
    tracking = ca.logic_and(valid, gn >= par["grad_min"])
    searching = ca.logic_and(valid, gn < par["grad_min"])
    mode = ca.if_else(valid, ca.if_else(tracking, MODE_TRACK, MODE_SEARCH), MODE_INVALID)
    z = pose[0:2] + par["l0"] * ca.vertcat(ca.cos(pose[2]), ca.sin(pose[2]))
    xhat = ca.if_else(ca.logic_or(reset > 0.5, searching), z, xhat_in)
    grad_safe = ca.if_else(tracking, grad, ca.vertcat(1.0, 0.0))
    _, u_r, _, _, ff = level_law()(grad_safe, lap, c_hat, centre, xhat, pose, current, p)
    period, printed = par["control_period"], is_printed(par["law_variant"])
    stepped = observer_step()(xhat, ff, grad_safe, c_hat, centre, period, par["k1"], par["c0"])
    # Derived variant, sampled: the offset point follows the observer's mean velocity over the coming
    # period, so that z - xhat contracts by (1 - k2 T) per tick; the printed law holds xhat_dot(t_k).
    u_r = ca.if_else(printed, u_r, (stepped - xhat) / period - par["k2"] * (z - xhat))
    # Command shaping (ours): |u_r| limited, filtered with command_filter_time, inverted and clipped.
    filter_gain = -ca.expm1(-period / ca.fmax(par["command_filter_time"], 1e-12))
    u_limited = limit_norm(u_r, par["ur_max"])
    u_filtered = shaping[2:4] + filter_gain * (u_limited - shaping[2:4])
    nu, omega = shape_command()(u_filtered, pose[2], p)
    nu = ca.if_else(tracking, nu, ca.if_else(searching, par["search_speed"], 0))
    omega = ca.if_else(tracking, omega, ca.if_else(searching, par["search_speed"] / par["search_radius"], 0))
    u_r = ca.if_else(tracking, u_r, ca.DM.zeros(2, 1))
    nu, omega = clip(nu, par["nu_max"]), clip(omega, par["omega_max"])  # the search circle's
    n_port, n_stbd, hold = inner_loop()(nu, omega, speed[0], speed[1], integral, p)
    wanted = ca.if_else(valid, ca.vertcat(n_port, n_stbd), ca.DM.zeros(2, 1))
    command, shaft_next = shaft_lead()(wanted, shaping[0:2], p)
    n_port, n_stbd = ca.if_else(valid, command[0], 0), ca.if_else(valid, command[1], 0)
    shaft_next = ca.if_else(
        valid, shaft_next, shaping[0:2] * ca.exp(-period / par["propeller_time_constant"])
    )
    filter_next = ca.if_else(tracking, u_filtered, ca.if_else(valid, ca.DM.zeros(2, 1), shaping[2:4]))
    errors = ca.vertcat(nu - speed[0], omega - speed[1])
    integrate = ca.vertcat(
        ca.logic_and(valid, ca.logic_not(hold[0])), ca.logic_and(valid, ca.logic_not(hold[1]))
    )
    integral_next = integral + period * integrate * errors
    xhat_next = ca.if_else(tracking, stepped, xhat)
    return ca.Function(
        "control_tick",
        symbols,
        [
            n_port,
            n_stbd,
            nu,
            omega,
            xhat,
            xhat_next,
            integral_next,
            ca.if_else(valid, c_hat, 0),
            ca.if_else(valid, grad, ca.DM.zeros(2, 1)),
            ca.if_else(valid, lap, 0),
            mode,
            u_r,
            ca.vertcat(shaft_next, filter_next),
        ],
        [
            "c",
            "sensor_x",
            "sensor_y",
            "pose",
            "speed",
            "current",
            "xhat",
            "integral",
            "reset_xhat",
            "p",
            "shaft",
        ],
        [
            "n_port",
            "n_stbd",
            "nu_ref",
            "omega_ref",
            "xhat_used",
            "xhat_next",
            "integral_next",
            "c_hat",
            "grad",
            "lap",
            "mode",
            "u_r",
            "shaping_next",
        ],
    )
