"""The USV's equations, written once as casadi expressions.

A 3-DOF (surge, sway, yaw) maneuvering model of the paper's 2 m twin-hull catamaran, after
Fossen (2021), *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed.: the 3-DOF
maneuvering model of ch. 6 with the relative-velocity formulation of ch. 10 (uniform, slowly
varying current, so that Property 10.1 holds), twin propellers with ``k n|n|`` thrust and a
first-order lag on the shaft speed as in Fossen's Otter (Python Vehicle Simulator, ``otter.py``).
Every default and its source is in ``models/usv/readme.md``.

Frames: world ENU (x east, y north), body x forward, y to port, heading ``psi`` counter-clockwise
from +x, yaw rate ``r`` positive counter-clockwise. ``u``, ``v`` are body-frame velocities *over
ground*; the hydrodynamic forces act on the velocity relative to the water.

The state is ``[x, y, psi, u, v, r, n_port, n_stbd]`` (:data:`STATE_NAMES`), the inputs
``[n_port_cmd, n_stbd_cmd, current_u, current_v]`` (:data:`INPUT_NAMES`, current in the world
frame), the parameters a vector in the order of :data:`PARAMETER_NAMES`. The FMU's C code
(``models/usv/generate.py``) is generated from the functions below.

Examples
--------
>>> import numpy as np
>>> p = parameter_vector(default_parameters())
>>> n_max = default_parameters()["n_max"]
>>> state = np.array([0, 0, 0, 2.0, 0, 0, n_max, n_max])
>>> state_dot = usv_rhs()(state, [n_max, n_max, 0, 0], p)
>>> bool(np.allclose(np.asarray(state_dot).ravel()[3:], 0, atol=1e-9))
True
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import casadi as ca
import numpy as np

STATE_NAMES: tuple[str, ...] = ("x", "y", "psi", "u", "v", "r", "n_port", "n_stbd")
INPUT_NAMES: tuple[str, ...] = ("n_port_cmd", "n_stbd_cmd", "current_u", "current_v")
PARAMETER_NAMES: tuple[str, ...] = (
    "mass_hull",
    "mass_payload",
    "inertia_z",
    "added_mass_x",
    "added_mass_y",
    "added_inertia_z",
    "damping_x_linear",
    "damping_x_quadratic",
    "damping_y_linear",
    "damping_y_quadratic",
    "damping_z_linear",
    "damping_z_quadratic",
    "thrust_coeff_forward",
    "thrust_coeff_reverse",
    "propeller_time_constant",
    "n_max",
    "hull_separation",
)
#: What each parameter must satisfy: ``"positive"`` (> 0) or ``"nonnegative"`` (>= 0), finite (the
#: rows' ``limit``; the FMU's check is generated from it by :mod:`plumecosim.toolchain.limits`).
PARAMETER_LIMITS: dict[str, str] = {
    "mass_hull": "positive",
    "mass_payload": "nonnegative",
    "inertia_z": "positive",
    "added_mass_x": "nonnegative",
    "added_mass_y": "nonnegative",
    "added_inertia_z": "nonnegative",
    "damping_x_linear": "nonnegative",
    "damping_x_quadratic": "nonnegative",
    "damping_y_linear": "nonnegative",
    "damping_y_quadratic": "nonnegative",
    "damping_z_linear": "nonnegative",
    "damping_z_quadratic": "nonnegative",
    "thrust_coeff_forward": "nonnegative",
    "thrust_coeff_reverse": "nonnegative",
    "propeller_time_constant": "positive",
    "n_max": "positive",
    "hull_separation": "nonnegative",
}
#: Unit and meaning of each parameter (the FMU"s parameter rows are generated from these and
#: :func:`default_parameters`; derivations in ``models/usv/readme.md``).
PARAMETER_DOCS: dict[str, tuple[str, str]] = {
    "mass_hull": ("kg", "vessel mass without payload (paper: about 150 lb)"),
    "mass_payload": (
        "kg",
        "payload mass: sensors, current meter, battery (our choice; paper allows up to 82 kg)",
    ),
    "inertia_z": (
        "kg.m2",
        "rigid-body yaw moment of inertia about the centre (hull mass x (L/4)^2, payload at the centre)",
    ),
    "added_mass_x": ("kg", "surge added mass -X_udot (Otter: 0.1 x hull mass)"),
    "added_mass_y": ("kg", "sway added mass -Y_vdot (Otter: 1.5 x hull mass)"),
    "added_inertia_z": ("kg.m2", "yaw added inertia -N_rdot (Otter: 1.7 x inertia_z)"),
    "damping_x_linear": ("N.s/m", "linear surge damping -X_u (Otter's, scaled by mass)"),
    "damping_x_quadratic": ("N.s2/m2", "quadratic surge damping -X_|u|u (full thrust gives exactly 2 m/s)"),
    "damping_y_linear": ("N.s/m", "linear sway damping -Y_v (sway decay time 1 s)"),
    "damping_y_quadratic": (
        "N.s2/m2",
        "quadratic sway damping -Y_|v|v (cross-flow drag of two pontoons, Cd = 1)",
    ),
    "damping_z_linear": ("N.m.s", "linear yaw damping -N_r (Otter: yaw time constant 1 s)"),
    "damping_z_quadratic": ("N.m.s2", "quadratic yaw damping -N_|r|r (Otter: 10 x linear)"),
    "thrust_coeff_forward": (
        "N.s2",
        "propeller thrust coefficient for n > 0, T = k n|n| (Otter k_pos, per rev/s)",
    ),
    "thrust_coeff_reverse": ("N.s2", "propeller thrust coefficient for n < 0 (Otter k_neg, per rev/s)"),
    "propeller_time_constant": ("s", "first-order lag of the shaft speed toward the command (Otter T_n)"),
    "n_max": (
        "rev/s",
        "shaft speed limit, commands are saturated to +-n_max (Otter: 0.5 x 24.4 kgf bollard pull)",
    ),
    "hull_separation": (
        "m",
        "lateral distance between the two propellers (beam 1.5 m minus pontoon beam 0.25 m)",
    ),
}
N_SENSORS = 4

# --- reference data (sources in models/usv/readme.md) ---------------------------------------
GRAVITY = 9.81  # m/s2, as in otter.py
RHO_WATER = 1025.0  # kg/m3, sea water, as in otter.py
LENGTH = 2.0  # m, paper sec. IV-A
BEAM = 1.5  # m, paper sec. IV-A
MASS_HULL = 68.0  # kg, paper sec. IV-A: "approximately 150 lbs"
MASS_PAYLOAD = 20.0  # kg, our choice: four Cyclops-7, current meter, battery (paper allows 82 kg)
TOP_SPEED = 2.0  # m/s, paper sec. IV-A
OTTER_MASS_TOTAL = 55.0 + 25.0  # kg, otter.py m + mp
OTTER_TOP_SPEED = 6 * 0.5144  # m/s, otter.py Umax
OTTER_BOLLARD_KGF = 24.4  # kgf, two propellers, otter.py (Xu and n_max)
OTTER_K_POS_RAD = 0.02216 / 2  # N/(rad/s)^2 one propeller, otter.py
OTTER_K_NEG_RAD = 0.01289 / 2  # N/(rad/s)^2 one propeller, otter.py
PONTOON_BEAM = 0.25  # m, otter.py B_pont
PONTOON_BLOCK_COEFF = 0.4  # otter.py Cb_pont
CROSS_FLOW_DRAG_COEFF = 1.0  # 2-D cross-flow drag coefficient of one pontoon (Hoerner, B/2T ~ 0.6)


def default_parameters() -> dict[str, float]:
    """The default parameters of the paper's vessel, each derived in ``models/usv/readme.md``.

    Returns
    -------
    dict
        Parameter name (as in :data:`PARAMETER_NAMES`) to value in SI units (shaft speed in rev/s).
    """
    rev = 2 * math.pi  # rad per revolution
    k_forward = OTTER_K_POS_RAD * rev**2  # N/(rev/s)^2
    k_reverse = OTTER_K_NEG_RAD * rev**2
    thrust_max = 0.5 * OTTER_BOLLARD_KGF * GRAVITY  # N, one propeller at n_max (Otter)
    n_max = math.sqrt(thrust_max / k_forward)  # rev/s
    mass = MASS_HULL + MASS_PAYLOAD
    inertia_z = MASS_HULL * (0.25 * LENGTH) ** 2  # radius of gyration L/4 (Otter R66), payload at CO
    # Otter's linear surge damping, scaled by mass (same surge decay per kg).
    damping_x_linear = OTTER_BOLLARD_KGF * GRAVITY / OTTER_TOP_SPEED * mass / OTTER_MASS_TOTAL
    # Quadratic surge damping from the force balance: full thrust gives exactly TOP_SPEED.
    damping_x_quadratic = (2 * thrust_max - damping_x_linear * TOP_SPEED) / TOP_SPEED**2
    added_mass_y = 1.5 * MASS_HULL
    added_inertia_z = 1.7 * inertia_z
    draft = mass / RHO_WATER / (2 * PONTOON_BLOCK_COEFF * PONTOON_BEAM * LENGTH)
    return {
        "mass_hull": MASS_HULL,
        "mass_payload": MASS_PAYLOAD,
        "inertia_z": inertia_z,
        "added_mass_x": 0.1 * MASS_HULL,
        "added_mass_y": added_mass_y,
        "added_inertia_z": added_inertia_z,
        "damping_x_linear": damping_x_linear,
        "damping_x_quadratic": damping_x_quadratic,
        "damping_y_linear": (mass + added_mass_y) / 1.0,  # sway decay time 1 s (like Otter's T_yaw)
        "damping_y_quadratic": RHO_WATER * draft * LENGTH * CROSS_FLOW_DRAG_COEFF,  # 2 hulls x 0.5 rho
        "damping_z_linear": (inertia_z + added_inertia_z) / 1.0,  # Otter: Nr = -M66 / T_yaw, T_yaw 1 s
        "damping_z_quadratic": 10 * (inertia_z + added_inertia_z) / 1.0,  # Otter: 10 |Nr| |r| r
        "thrust_coeff_forward": k_forward,
        "thrust_coeff_reverse": k_reverse,
        "propeller_time_constant": 1.0,  # otter.py T_n
        "n_max": n_max,
        "hull_separation": BEAM - PONTOON_BEAM,  # propeller on each pontoon centreline
    }


#: Default body-frame sensor offsets (m): a diamond, S1 bow, S2 port, S3 stern, S4 starboard.
DEFAULT_SENSOR_OFFSET_X: tuple[float, ...] = (0.9, 0.0, -0.9, 0.0)
DEFAULT_SENSOR_OFFSET_Y: tuple[float, ...] = (0.0, 0.6, 0.0, -0.6)


def parameter_vector(params: Mapping[str, float]) -> np.ndarray:
    """Pack a parameter mapping into the vector order of :data:`PARAMETER_NAMES`.

    Raises
    ------
    KeyError
        Naming the missing parameter.
    """
    missing = [name for name in PARAMETER_NAMES if name not in params]
    if missing:
        raise KeyError(f"USV parameter '{missing[0]}' is missing; expected all of {PARAMETER_NAMES}")
    return np.array([float(params[name]) for name in PARAMETER_NAMES])


def _unpack(p: ca.SX) -> dict[str, ca.SX]:
    return {name: p[k] for k, name in enumerate(PARAMETER_NAMES)}


def propeller_thrust(n: ca.SX, par: Mapping[str, ca.SX]) -> ca.SX:
    """Thrust (N) of one propeller at shaft speed ``n`` (rev/s): ``k n|n|``, k forward or reverse."""
    k = ca.if_else(n > 0, par["thrust_coeff_forward"], par["thrust_coeff_reverse"])
    return k * n * ca.fabs(n)


def thrust_map() -> ca.Function:
    """``usv_thrust(n[2], p) -> (thrust[2], tau[2])``: propeller thrusts and body forces.

    ``n = [n_port, n_stbd]`` (rev/s), ``thrust = [T_port, T_stbd]`` (N) and
    ``tau = [X, N] = [T_port + T_stbd, (T_stbd - T_port) b/2]`` (N, N.m): more starboard thrust
    gives a positive (counter-clockwise, to port) yaw moment.
    """
    n = ca.SX.sym("n", 2)
    p = ca.SX.sym("p", len(PARAMETER_NAMES))
    par = _unpack(p)
    thrust = ca.vertcat(propeller_thrust(n[0], par), propeller_thrust(n[1], par))
    tau = ca.vertcat(thrust[0] + thrust[1], (thrust[1] - thrust[0]) * par["hull_separation"] / 2)
    return ca.Function("usv_thrust", [n, p], [thrust, tau], ["n", "p"], ["thrust", "tau"])


def hull_inertia(par: Mapping[str, ca.SX]) -> tuple[ca.SX, ca.SX, ca.SX]:
    """``(m11, m22, m33)``: rigid body plus added mass in surge and sway, and yaw inertia (kg, kg.m2)."""
    mass = par["mass_hull"] + par["mass_payload"]
    return mass + par["added_mass_x"], mass + par["added_mass_y"], par["inertia_z"] + par["added_inertia_z"]


def hull_forces(u_r: ca.SX, v_r: ca.SX, r: ca.SX, par: Mapping[str, ca.SX]) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Coriolis-centripetal plus damping forces ``(f_x, f_y, f_z)`` (N, N, N.m) at the velocity relative
    to the water ``(u_r, v_r)`` and yaw rate ``r``: the hull's equations are
    ``m11 du_r/dt = X - f_x``, ``m22 dv_r/dt = -f_y``, ``m33 dr/dt = N - f_z`` (``models/usv/readme.md``).

    ``C_RB(nu_r) nu_r + C_A(nu_r) nu_r`` (Fossen 2021 ch. 6, 3-DOF, ``x_g = 0``; the Munk moment
    ``(X_udot - Y_vdot) u_r v_r`` is left out as in otter.py) and linear plus quadratic damping.
    """
    mass = par["mass_hull"] + par["mass_payload"]
    coriolis_x = -mass * r * v_r - par["added_mass_y"] * v_r * r
    coriolis_y = mass * r * u_r + par["added_mass_x"] * u_r * r
    damping_x = (par["damping_x_linear"] + par["damping_x_quadratic"] * ca.fabs(u_r)) * u_r
    damping_y = (par["damping_y_linear"] + par["damping_y_quadratic"] * ca.fabs(v_r)) * v_r
    damping_z = (par["damping_z_linear"] + par["damping_z_quadratic"] * ca.fabs(r)) * r
    return coriolis_x + damping_x, coriolis_y + damping_y, damping_z


def _rhs_expression(state: ca.SX, inputs: ca.SX, p: ca.SX) -> ca.SX:
    par = _unpack(p)
    psi, u, v, r = state[2], state[3], state[4], state[5]
    n = state[6:8]
    current_x, current_y = inputs[2], inputs[3]
    c, s = ca.cos(psi), ca.sin(psi)
    # Current in the body frame, nu_c = R(psi)^T V_c, and the velocity relative to the water.
    u_c = c * current_x + s * current_y
    v_c = -s * current_x + c * current_y
    u_r, v_r = u - u_c, v - v_c
    m11, m22, m33 = hull_inertia(par)
    _, tau = thrust_map()(n, p)
    f_x, f_y, f_z = hull_forces(u_r, v_r, r, par)
    u_r_dot = (tau[0] - f_x) / m11
    v_r_dot = -f_y / m22
    r_dot = (tau[1] - f_z) / m33
    # nu = nu_r + nu_c with a constant world current: d(nu_c)/dt = [r v_c, -r u_c].
    u_dot = u_r_dot + r * v_c
    v_dot = v_r_dot - r * u_c
    n_cmd = ca.fmin(ca.fmax(inputs[0:2], -par["n_max"]), par["n_max"])
    n_dot = (n_cmd - n) / par["propeller_time_constant"]
    return ca.vertcat(c * u - s * v, s * u + c * v, r, u_dot, v_dot, r_dot, n_dot)


def usv_rhs() -> ca.Function:
    """``usv_rhs(state[8], inputs[4], p) -> state_dot[8]``, the vessel's ODE right-hand side."""
    state = ca.SX.sym("state", len(STATE_NAMES))
    inputs = ca.SX.sym("inputs", len(INPUT_NAMES))
    p = ca.SX.sym("p", len(PARAMETER_NAMES))
    return ca.Function(
        "usv_rhs",
        [state, inputs, p],
        [_rhs_expression(state, inputs, p)],
        ["state", "inputs", "p"],
        ["state_dot"],
    )


def usv_step() -> ca.Function:
    """``usv_step(state, inputs, p, dt) -> state_next``: one classical RK4 step, inputs held."""
    state = ca.SX.sym("state", len(STATE_NAMES))
    inputs = ca.SX.sym("inputs", len(INPUT_NAMES))
    p = ca.SX.sym("p", len(PARAMETER_NAMES))
    dt = ca.SX.sym("dt")
    k1 = _rhs_expression(state, inputs, p)
    k2 = _rhs_expression(state + dt / 2 * k1, inputs, p)
    k3 = _rhs_expression(state + dt / 2 * k2, inputs, p)
    k4 = _rhs_expression(state + dt * k3, inputs, p)
    state_next = state + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function(
        "usv_step", [state, inputs, p, dt], [state_next], ["state", "inputs", "p", "dt"], ["state_next"]
    )


def usv_outputs() -> ca.Function:
    """``usv_outputs(state, p, offset_x[4], offset_y[4]) -> (sensor_x, sensor_y, thrust, speed)``.

    Sensor world positions from body-frame offsets, the two propeller thrusts (N) and the speed
    over ground (m/s).
    """
    state = ca.SX.sym("state", len(STATE_NAMES))
    p = ca.SX.sym("p", len(PARAMETER_NAMES))
    offset_x = ca.SX.sym("offset_x", N_SENSORS)
    offset_y = ca.SX.sym("offset_y", N_SENSORS)
    c, s = ca.cos(state[2]), ca.sin(state[2])
    sensor_x = state[0] + c * offset_x - s * offset_y
    sensor_y = state[1] + s * offset_x + c * offset_y
    thrust, _ = thrust_map()(state[6:8], p)
    speed = ca.sqrt(state[3] ** 2 + state[4] ** 2)
    return ca.Function(
        "usv_outputs",
        [state, p, offset_x, offset_y],
        [sensor_x, sensor_y, thrust, speed],
        ["state", "p", "offset_x", "offset_y"],
        ["sensor_x", "sensor_y", "thrust", "speed_over_ground"],
    )


def substep_count(h: float, max_substep: float) -> int:
    """Number of RK4 sub-steps the FMU takes in a communication step ``h``.

    ``ceil(h / max_substep - 1e-9)``, at least 1, exactly as in ``models/usv/usv.c``; the
    ``1e-9`` keeps ``h = 10 * max_substep`` at 10 sub-steps despite rounding.
    """
    return max(1, math.ceil(h / max_substep - 1e-9))


def steady_surge_speed(thrust_total: float, params: Mapping[str, float]) -> float:
    """Steady surge speed through the water (m/s) for a total forward thrust (N) in a straight line.

    The positive root of ``d_lin u + d_quad u^2 = thrust_total``.
    """
    d_lin, d_quad = params["damping_x_linear"], params["damping_x_quadratic"]
    if d_quad == 0:
        return thrust_total / d_lin
    return (-d_lin + math.sqrt(d_lin**2 + 4 * d_quad * thrust_total)) / (2 * d_quad)


def simulate_reference(
    params: Mapping[str, float],
    initial_state: Sequence[float],
    inputs: np.ndarray,
    h: float,
    max_substep: float,
) -> np.ndarray:
    """Step the casadi :func:`usv_step` exactly as the FMU does; the reference for the FMU.

    Parameters
    ----------
    params
        Parameters by name.
    initial_state
        State at t0, order :data:`STATE_NAMES`.
    inputs
        ``(steps, 4)`` inputs held over each communication step, order :data:`INPUT_NAMES`.
    h
        Communication step (s).
    max_substep
        Largest RK4 sub-step (s).

    Returns
    -------
    numpy.ndarray
        ``(steps + 1, 8)`` states at the communication points.
    """
    step = usv_step()
    p = parameter_vector(params)
    count = substep_count(h, max_substep)
    dt = h / count
    states = np.empty((len(inputs) + 1, len(STATE_NAMES)))
    states[0] = initial_state
    state = np.asarray(initial_state, dtype=float)
    for k, u in enumerate(np.asarray(inputs, dtype=float)):
        for _ in range(count):
            state = np.asarray(step(state, u, p, dt)).ravel()
        states[k + 1] = state
    return states


def parameter_rows() -> list[dict]:
    """The FMU's physical parameter rows of ``models/usv/model.toml`` (``variables_from``): names,
    defaults, units and meanings from :data:`PARAMETER_NAMES`, :func:`default_parameters` and
    :data:`PARAMETER_DOCS`, the one place they are written."""
    defaults = default_parameters()
    return [
        {
            "name": name,
            "causality": "parameter",
            "start": defaults[name],
            "unit": PARAMETER_DOCS[name][0],
            "description": PARAMETER_DOCS[name][1],
            "limit": PARAMETER_LIMITS[name],
        }
        for name in PARAMETER_NAMES
    ] + [
        {
            "name": "sensor_offset_x",
            "causality": "parameter",
            "size": N_SENSORS,
            "unit": "m",
            "start": list(DEFAULT_SENSOR_OFFSET_X),
            "description": "body-frame x (forward) offset of sensor i: diamond, S1 bow, S2 port, S3 stern, "
            "S4 starboard",
        },
        {
            "name": "sensor_offset_y",
            "causality": "parameter",
            "size": N_SENSORS,
            "unit": "m",
            "start": list(DEFAULT_SENSOR_OFFSET_Y),
            "description": "body-frame y (to port) offset of sensor i",
        },
    ]
