"""Controller: FMU equals its casadi expressions, estimator exactness and bias, level keeping, guards."""

from __future__ import annotations

import math
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from plumecosim.physics import controller as law
from plumecosim.physics.plume_exact import GaussianPuff, SteadySource
from plumecosim.verify.loops import level_set_residual
from plumecosim.verify.observability import quadratic_bias

MODEL_DIR = Path(__file__).resolve().parent.parent / "models" / "controller"
OFFSET_X, OFFSET_Y = (0.9, 0.0, -0.9, 0.0), (0.0, 0.6, 0.0, -0.6)
OUTPUTS = [
    "n_port_cmd",
    "n_stbd_cmd",
    "nu_ref",
    "omega_ref",
    "xhat_x",
    "xhat_y",
    "c_hat",
    "grad_x",
    "grad_y",
    "lap",
    "ur_x",
    "ur_y",
]


class ControllerFmu:
    """The Controller FMU driven through fmpy's FMU2Slave."""

    def __init__(self, fmus: Path, tmp: Path, parameters: dict[str, float]) -> None:
        path = fmus / "Controller.fmu"
        self.description = fmpy.read_model_description(path)
        self.vr = {v.name: v.valueReference for v in self.description.modelVariables}
        unzipped = fmpy.extract(path, unzipdir=tmp / "controller")
        self.fmu = FMU2Slave(
            guid=self.description.guid,
            unzipDirectory=unzipped,
            modelIdentifier=self.description.coSimulation.modelIdentifier,
            instanceName="ctrl",
        )
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for name, value in parameters.items():
            if name == "law_variant":
                self.fmu.setInteger([self.vr[name]], [int(value)])
            else:
                self.fmu.setReal([self.vr[name]], [float(value)])
        self.fmu.exitInitializationMode()

    def set_inputs(self, c, sx, sy, pose, speed, current) -> None:
        names = [f"c_meas[{i}]" for i in range(1, 5)] + [f"sensor_x[{i}]" for i in range(1, 5)]
        names += [f"sensor_y[{i}]" for i in range(1, 5)] + [
            "x",
            "y",
            "psi",
            "u",
            "r",
            "current_u_meas",
            "current_v_meas",
        ]
        values = [*c, *sx, *sy, *pose, *speed, *current]
        self.fmu.setReal([self.vr[n] for n in names], [float(v) for v in values])

    def outputs(self) -> tuple[np.ndarray, int]:
        return (
            np.array(self.fmu.getReal([self.vr[n] for n in OUTPUTS])),
            self.fmu.getInteger([self.vr["mode"]])[0],
        )

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


def _sensors(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    cos, sin = math.cos(pose[2]), math.sin(pose[2])
    ox, oy = np.array(OFFSET_X), np.array(OFFSET_Y)
    return pose[0] + cos * ox - sin * oy, pose[1] + sin * ox + cos * oy


def _random_inputs(rng: np.random.Generator, kind: str) -> tuple:
    pose = np.array([rng.uniform(-30, 30), rng.uniform(-30, 30), rng.uniform(-math.pi, math.pi)])
    sx, sy = _sensors(pose)
    grad = rng.normal(size=2) * (0.01 if kind == "flat" else 3.0)
    c = 50 + grad[0] * (sx - pose[0]) + grad[1] * (sy - pose[1]) + rng.normal(size=4) * (kind != "flat") * 0.3
    if kind == "nan":
        c[rng.integers(4)] = math.nan
    return c, sx, sy, pose, rng.normal(size=2), rng.normal(size=2) * 0.1


@pytest.mark.parametrize("variant", [0, 1])
def test_fmu_equals_casadi_over_random_inputs(fmus: Path, tmp_path: Path, variant: int) -> None:
    """Every output of the FMU equals control_tick evaluated in Python, to 1e-12 (same generated
    expression graph; only the C compiler's rounding can differ)."""
    parameters = {"law_variant": variant, "control_period": 0.1}
    fmu = ControllerFmu(fmus, tmp_path, parameters)
    tick, p = law.control_tick(), law.parameter_vector(parameters)
    rng = np.random.default_rng(variant)
    xhat, integral, shaping = np.zeros(2), np.zeros(2), np.zeros(4)
    modes = set()
    try:
        for k in range(60):
            kind = ("track", "flat", "nan")[k % 3] if k > 0 else "track"
            c, sx, sy, pose, speed, current = _random_inputs(rng, kind)
            fmu.set_inputs(c, sx, sy, pose, speed, current)
            got, mode = fmu.outputs()
            out = [
                np.asarray(o).ravel()
                for o in tick(
                    c, sx, sy, pose, speed, current, xhat, integral, 1.0 if k == 0 else 0.0, p, shaping
                )
            ]
            expected = np.concatenate(
                [out[0], out[1], out[2], out[3], out[4], out[7], out[8], out[9], out[11]]
            )
            np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
            assert mode == int(out[10][0])
            modes.add(mode)
            assert np.all(np.isfinite(got))
            fmu.fmu.doStep(currentCommunicationPoint=k * 0.1, communicationStepSize=0.1)
            xhat, integral, shaping = out[5], out[6], out[12]
    finally:
        fmu.close()
    assert modes == {law.MODE_TRACK, law.MODE_SEARCH, law.MODE_INVALID}


def test_fmu_holds_commands_between_ticks(fmus: Path, tmp_path: Path) -> None:
    """With macro steps of a quarter period the commands change only at the ticks (zero-order hold)."""
    fmu = ControllerFmu(fmus, tmp_path, {"control_period": 0.2})
    rng = np.random.default_rng(5)
    try:
        history = []
        for k in range(12):
            fmu.set_inputs(*_random_inputs(rng, "track"))
            history.append(fmu.outputs()[0])
            fmu.fmu.doStep(currentCommunicationPoint=k * 0.05, communicationStepSize=0.05)
    finally:
        fmu.close()
    for k in range(12):
        if k % 4:
            np.testing.assert_array_equal(history[k], history[k - 1])
        elif k:
            assert not np.array_equal(history[k], history[k - 1])


BAD_PARAMETERS = [
    ({"control_period": -0.1}, "parameter control_period = -0.1 must be finite and positive"),
    ({"law_variant": 4}, "parameter law_variant = 4 must be one of 0 (derived), 1 (as printed)"),
    ({"c0": float("nan")}, "parameter c0 = nan must be finite"),
    ({"k2": float("inf")}, "parameter k2 = inf must be finite and non-negative"),
    ({"k_tie": float("-inf")}, "parameter k_tie = -inf must be finite"),
]


def test_fmu_validates(fmus: Path) -> None:
    assert validate_fmu(str(fmus / "Controller.fmu")) == []


@pytest.mark.parametrize(("parameters", "message"), BAD_PARAMETERS)
def test_fmu_rejects_parameters_outside_their_generated_limits(
    fmus: Path, tmp_path: Path, capsys, parameters: dict, message: str
) -> None:
    """The limits are declared once (controller.PARAMETER_LIMITS); the FMU's checks are generated."""
    with pytest.raises(Exception, match="ExitInitializationMode"):
        ControllerFmu(fmus, tmp_path, parameters)
    assert message in capsys.readouterr().out


def test_every_parameter_has_a_limit() -> None:
    assert set(law.PARAMETER_LIMITS) == set(law.PARAMETER_NAMES)


def test_fmu_declares_every_casadi_parameter_with_its_default_and_unit(fmus: Path) -> None:
    """The FMU's parameters are generated from controller.PARAMETERS (model.toml variables_from)."""
    variables = {v.name: v for v in fmpy.read_model_description(fmus / "Controller.fmu").modelVariables}
    for name, (default, unit, _) in law.PARAMETERS.items():
        assert variables[name].causality == "parameter", name
        assert float(variables[name].start) == pytest.approx(default, rel=1e-15), name
        if name != "law_variant":
            assert variables[name].unit == unit, name


@pytest.mark.parametrize("seed", range(5))
def test_estimator_exact_on_linear_fields(seed: int) -> None:
    """Derived estimator: c and grad of a linear field exact (to 1e-9 relative: rounding times the condition
    number of a random layout, up to ~1e3) for any
    non-collinear layout; the printed one only for centrally symmetric layouts."""
    rng = np.random.default_rng(seed)
    sx, sy = rng.uniform(-1, 1, 4) + 10, rng.uniform(-1, 1, 4) - 5
    grad, c_r = rng.normal(size=2) * 5, 40.0
    centre = np.array([sx.mean(), sy.mean()])
    c = c_r + grad[0] * (sx - centre[0]) + grad[1] * (sy - centre[1])
    c_hat, g, lap, _, ok = law.estimator()(c, sx, sy, 0)
    assert float(ok) == 1
    np.testing.assert_allclose(np.asarray(g).ravel(), grad, rtol=1e-9, atol=1e-9 * np.abs(grad).max())
    assert float(c_hat) == pytest.approx(c_r, rel=1e-9)
    assert abs(float(lap)) < 1e-8
    printed_g = np.asarray(law.estimator()(c, sx, sy, 1)[1]).ravel()
    assert np.linalg.norm(printed_g - grad) > 1e-4 * np.linalg.norm(grad)  # B^+ leaks gradient into h
    psi = rng.uniform(-math.pi, math.pi)
    sx, sy = _sensors(np.array([3.0, 4.0, psi]))
    c = c_r + grad[0] * (sx - 3.0) + grad[1] * (sy - 4.0)
    printed_g = np.asarray(law.estimator()(c, sx, sy, 1)[1]).ravel()
    np.testing.assert_allclose(printed_g, grad, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("variant", [0, 1])
def test_estimator_bias_on_quadratic_fields_matches_verify(variant: int) -> None:
    """On c = c_r + g.d + d^T H d/2 the error equals verify's bias matrix times [H11, H12, H22]
    (to 1e-10: the estimator is linear in the readings)."""
    rng = np.random.default_rng(10 + variant)
    bias = quadratic_bias(OFFSET_X, OFFSET_Y, variant)
    sx, sy = np.array(OFFSET_X) + 7.0, np.array(OFFSET_Y) - 2.0
    dx, dy = sx - sx.mean(), sy - sy.mean()
    for _ in range(5):
        h11, h12, h22 = rng.normal(size=3)
        grad = rng.normal(size=2)
        c = 30 + grad[0] * dx + grad[1] * dy + 0.5 * (h11 * dx**2 + 2 * h12 * dx * dy + h22 * dy**2)
        c_hat, g, lap, _, _ = law.estimator()(c, sx, sy, variant)
        error = np.array([float(c_hat) - 30, *(np.asarray(g).ravel() - grad), float(lap) - (h11 + h22)])
        np.testing.assert_allclose(error, bias @ [h11, h12, h22], atol=1e-10)


def _simulate_true_field(plume, variant: int, t0: float, t1: float, dt: float) -> dict[str, np.ndarray]:
    """Ideal kinematics z' = u_r with the true c, grad, lap at the estimation point x_r = z (RK4)."""
    fn, p = law.level_law(), np.array(law.parameter_vector({"law_variant": variant}))
    c0 = p[0]
    start = plume.level_points(c0, 8, t0)[0]

    def rhs(t: float, state: np.ndarray) -> np.ndarray:
        z, xhat = state[:2], state[2:]
        c, g, h = plume.sample(z[0], z[1], t)
        pose = [z[0] - p[law.PARAMETER_NAMES.index("l0")], z[1], 0.0]
        xhat_dot, u_r, _, _, _ = fn(g, np.trace(h), c, z, xhat, pose, plume.current, p)
        return np.concatenate([np.asarray(u_r).ravel(), np.asarray(xhat_dot).ravel()])

    state, t, times, states = np.array([*start, *start]), t0, [], []
    for k in range(round((t1 - t0) / dt)):
        t = t0 + k * dt
        times.append(t)
        states.append(state.copy())
        k1 = rhs(t, state)
        k2 = rhs(t + dt / 2, state + dt / 2 * k1)
        k3 = rhs(t + dt / 2, state + dt / 2 * k2)
        k4 = rhs(t + dt, state + dt * k3)
        state = state + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    states = np.array(states)
    times = np.array(times)
    level = (
        np.array([float(plume.sample(s[2], s[3], tt)[0]) for s, tt in zip(states, times, strict=True)]) - c0
    )
    return {"t": times, "state": states, "level_error": level, "p": p}


PLUMES = {
    "steady_source": (SteadySource(q=500.0, k=1.2, current=(0.1, 0.05)), 0.0, 20.0, 0.01),
    "puff": (GaussianPuff(mass=5e4, k=1.2, current=(0.1, 0.05)), 30.0, 45.0, 0.005),
}


@pytest.mark.medium
@pytest.mark.parametrize("name", list(PLUMES))
def test_derived_law_keeps_point_on_level_curve(name: str) -> None:
    """Derived law, true field, z' = u_r: c(xhat(t), t) = c0 to RK4 accuracy (dt with k1|g|^2 dt < 1.5;
    1e-5 ppb is 2e-7 of c0; on the steady source the error shrinks like dt^4) and the patrol is
    counter-clockwise."""
    plume, t0, t1, dt = PLUMES[name]
    run = _simulate_true_field(plume, 0, t0, t1, dt)
    error = np.max(np.abs(run["level_error"]))
    assert error < 1e-5
    if name == "steady_source":
        coarse = np.max(np.abs(_simulate_true_field(plume, 0, t0, t1, 2 * dt)["level_error"]))
        assert coarse / error > 8  # fourth order: 16 in the limit
    xhat = run["state"][:, 2:]
    centre = np.array([plume.x_s, plume.y_s]) + (
        np.asarray(plume.current) * (run["t"] - plume.t_release)[:, None] if name == "puff" else 0.0
    )
    arm, velocity = xhat[:-1] - centre[:-1], np.diff(xhat, axis=0)
    assert np.all(arm[:, 0] * velocity[:, 1] - arm[:, 1] * velocity[:, 0] > 0)
    travelled = np.sum(np.linalg.norm(velocity, axis=1))
    assert travelled == pytest.approx(1.5 * (t1 - t0), rel=0.05)  # patrol speed v_d (plus drift)


@pytest.mark.medium
def test_printed_law_level_error_is_what_verify_predicts() -> None:
    """Printed law on the steady source: dc/dt = -2 v.grad c (verify's residual), so after the transient
    c(xhat) - c0 = residual / (k1 |grad|^2); quasi-steady to 2 % (relaxation 1/(k1|g|^2) < 0.2 s)."""
    plume, t0, t1, dt = PLUMES["steady_source"]
    run = _simulate_true_field(plume, 1, t0, t1, dt)
    residual = level_set_residual(1)
    p = run["p"]
    k, v_d, k1 = (p[law.PARAMETER_NAMES.index(n)] for n in ("k", "v_d", "k1"))
    late = run["t"] > t0 + 3
    predicted = []
    for s in run["state"][late]:
        _, g, h = plume.sample(s[2], s[3])
        predicted.append(float(residual(g, np.trace(h), plume.current, k, v_d)) / (k1 * g @ g))
    predicted = np.array(predicted)
    np.testing.assert_allclose(
        run["level_error"][late], predicted, rtol=0.02, atol=0.02 * np.abs(predicted).max()
    )
    assert np.abs(predicted).max() > 1e-3  # the printed error is visible, not rounding


@pytest.mark.parametrize("variant", [0, 1])
def test_nan_and_zero_gradient_give_finite_commands(variant: int) -> None:
    tick, p = law.control_tick(), law.parameter_vector({"law_variant": variant})
    pose = np.array([1.0, 2.0, 0.3])
    sx, sy = _sensors(pose)
    cases = {
        "uniform field": (np.full(4, 50.0), law.MODE_SEARCH),
        "zero field": (np.zeros(4), law.MODE_SEARCH),
        "nan reading": (np.array([50.0, math.nan, 50.0, 51.0]), law.MODE_INVALID),
        "inf reading": (np.array([50.0, math.inf, 50.0, 51.0]), law.MODE_INVALID),
    }
    for name, (c, mode) in cases.items():
        out = [
            np.asarray(o).ravel()
            for o in tick(
                c, sx, sy, pose, [1.0, 0.1], [0.1, 0.0], [0.0, 0.0], [0.0, 0.0], 0.0, p, np.zeros(4)
            )
        ]
        assert all(np.all(np.isfinite(o)) for o in out), name
        assert int(out[10][0]) == mode, name
    out = [
        np.asarray(o).ravel()
        for o in tick(
            np.full(4, 50.0),
            sx * math.nan,
            sy,
            pose,
            [0, 0],
            [0, 0],
            [0.0, 0.0],
            [0.0, 0.0],
            0.0,
            p,
            np.zeros(4),
        )
    ]
    assert int(out[10][0]) == law.MODE_INVALID and out[0][0] == 0 and out[1][0] == 0
    collinear = tick(
        np.array([50.0, 51, 52, 53]),
        np.arange(4.0),
        np.zeros(4),
        pose,
        [0, 0],
        [0, 0],
        [0, 0],
        [0, 0],
        0.0,
        p,
        np.zeros(4),
    )
    assert int(collinear[10]) == law.MODE_INVALID


def test_fmu_state_round_trip(fmus: Path, tmp_path: Path) -> None:
    """fmi2Get/SetFMUstate restores the observer, integrators and tick count: replayed steps are identical."""
    fmu = ControllerFmu(fmus, tmp_path, {})
    rng = np.random.default_rng(3)
    inputs = [_random_inputs(rng, "track") for _ in range(6)]
    try:
        for k in range(3):
            fmu.set_inputs(*inputs[k])
            fmu.fmu.doStep(currentCommunicationPoint=k * 0.1, communicationStepSize=0.1)
        state = fmu.fmu.getFMUstate()
        runs = []
        for _ in range(2):
            fmu.fmu.setFMUstate(state)
            history = []
            for k in range(3, 6):
                fmu.set_inputs(*inputs[k])
                history.append(fmu.outputs()[0])
                fmu.fmu.doStep(currentCommunicationPoint=k * 0.1, communicationStepSize=0.1)
            runs.append(np.array(history))
        fmu.fmu.freeFMUstate(state)
    finally:
        fmu.close()
    np.testing.assert_array_equal(runs[0], runs[1])


def _p(**overrides: float) -> np.ndarray:
    return np.array(law.parameter_vector(overrides))


def test_command_limit_keeps_direction_of_u_r() -> None:
    """A u_r far beyond ur_max is scaled to ur_max along its own direction: with the heading close to it
    (omega within its limit) the offset point moves with z' = C [nu, omega] = ur_max u_r/|u_r| (to 1e-12,
    rounding); clipping the components separately would turn it."""
    shape, p = law.shape_command(), _p()
    ur_max, l0 = p[law.PARAMETER_NAMES.index("ur_max")], p[law.PARAMETER_NAMES.index("l0")]
    rng = np.random.default_rng(7)
    for _ in range(20):
        direction = rng.uniform(-math.pi, math.pi)
        u_r = rng.uniform(5, 100) * np.array([math.cos(direction), math.sin(direction)])
        psi = direction + rng.uniform(-0.2, 0.2)
        nu, omega = (float(v) for v in shape(u_r, psi, p))
        assert abs(omega) < p[law.PARAMETER_NAMES.index("omega_max")]
        z_dot = np.array(
            [math.cos(psi) * nu - l0 * math.sin(psi) * omega, math.sin(psi) * nu + l0 * math.cos(psi) * omega]
        )
        np.testing.assert_allclose(z_dot, ur_max * u_r / np.linalg.norm(u_r), rtol=0, atol=1e-12)
    small = np.array([0.3, -0.4])  # inside the limit: unchanged, z' = u_r exactly
    nu, omega = (float(v) for v in shape(small, 0.1, p))
    np.testing.assert_allclose(
        [math.cos(0.1) * nu - l0 * math.sin(0.1) * omega, math.sin(0.1) * nu + l0 * math.cos(0.1) * omega],
        small,
        atol=1e-15,
    )


def _thrust(n: float, p: np.ndarray) -> float:
    k_fwd, k_rev = (p[law.PARAMETER_NAMES.index(k)] for k in ("thrust_coeff", "thrust_coeff_reverse"))
    return k_fwd * n * n if n >= 0 else -k_rev * n * n


def _demanded(nu: float, omega: float, u: float, r: float, integral: np.ndarray, p: np.ndarray):
    par = dict(zip(law.PARAMETER_NAMES, p, strict=True))
    surge = (
        par["damping_surge_linear"] * nu
        + par["damping_surge_quadratic"] * nu * abs(nu)
        + par["kp_surge"] * (nu - u)
        + par["ki_surge"] * integral[0]
    )
    yaw = (
        par["damping_yaw_linear"] * omega
        + par["damping_yaw_quadratic"] * omega * abs(omega)
        + par["kp_yaw"] * (omega - r)
        + par["ki_yaw"] * integral[1]
    )
    return surge, yaw


@pytest.mark.parametrize("omega", [0.25, -0.25, 0.1])
def test_allocation_delivers_yaw_moment_when_a_propeller_saturates(omega: float) -> None:
    """Full-speed surge demand plus a turn: one propeller at +n_max, the yaw moment exactly as demanded
    (to 1e-9 N.m: square root and square round-trip), the surge force reduced instead; the surge
    integrator is held (it would wind up), the yaw integrator is not."""
    p, loop = _p(), law.inner_loop()
    half_beam, n_max = (p[law.PARAMETER_NAMES.index(k)] for k in ("hull_half_beam", "n_max"))
    integral = np.array([0.2, 0.0])
    n_port, n_stbd, hold = (np.asarray(v).ravel() for v in loop(2.0, omega, 1.5, 0.0, integral, p))
    n_port, n_stbd = float(n_port[0]), float(n_stbd[0])
    surge, yaw = _demanded(2.0, omega, 1.5, 0.0, integral, p)
    t_port, t_stbd = _thrust(n_port, p), _thrust(n_stbd, p)
    assert max(n_port, n_stbd) == pytest.approx(n_max, rel=1e-12)
    assert (t_stbd - t_port) * half_beam == pytest.approx(yaw, abs=1e-9)
    assert t_port + t_stbd < surge - 1.0
    assert hold.tolist() == [1.0, 0.0]


def test_allocation_unsaturated_is_exact_and_yaw_is_limited_to_the_vessel() -> None:
    """Within the limits both the surge force and the yaw moment are delivered (1e-9); a yaw demand beyond
    full differential thrust gives full forward on one side, full reverse on the other, and holds
    the yaw integrator."""
    p, loop = _p(), law.inner_loop()
    half_beam, n_max = (p[law.PARAMETER_NAMES.index(k)] for k in ("hull_half_beam", "n_max"))
    n_port, n_stbd, hold = (float(np.asarray(v).ravel()[0]) for v in loop(1.0, 0.1, 1.0, 0.1, [0, 0], p))
    surge, yaw = _demanded(1.0, 0.1, 1.0, 0.1, [0, 0], p)
    t_port, t_stbd = _thrust(n_port, p), _thrust(n_stbd, p)
    assert t_port + t_stbd == pytest.approx(surge, abs=1e-9)
    assert (t_stbd - t_port) * half_beam == pytest.approx(yaw, abs=1e-9)
    n_port, n_stbd, hold = (np.asarray(v).ravel() for v in loop(0.5, 3.0, 0.5, 0.0, [0, 0], p))
    assert float(n_port[0]) == pytest.approx(-n_max) and float(n_stbd[0]) == pytest.approx(n_max)
    assert hold.tolist() == [0.0, 1.0]


def test_lag_compensation_matches_the_vessel_shaft_and_speeds_it_up() -> None:
    """The controller's shaft model is the USV's first-order lag stepped exactly (1e-12 against the USV's
    own n' = (n_cmd - n)/tau_n, RK4 with 1 ms steps); unclipped, one period takes the shaft to
    n0 + (n_w - n0)(1 - exp(-T/tau_c)) (exact algebra, 1e-12)."""
    from plumecosim.physics import usv

    lead, p = law.shaft_lead(), _p()
    period, tau_c = (p[law.PARAMETER_NAMES.index(k)] for k in ("control_period", "propeller_response_time"))
    n0, wanted = np.array([5.0, 8.0]), np.array([6.0, 7.5])
    command, model_next = (np.asarray(v).ravel() for v in lead(wanted, n0, p))
    np.testing.assert_allclose(model_next, n0 + (wanted - n0) * (1 - math.exp(-period / tau_c)), atol=1e-12)
    rhs, pu = usv.usv_rhs(), usv.parameter_vector(usv.default_parameters())
    state, h = np.array([0, 0, 0, 1.0, 0, 0, *n0]), 1e-3
    for _ in range(round(period / h)):
        f = lambda s: np.asarray(rhs(s, [*command, 0, 0], pu)).ravel()  # noqa: E731
        k1 = f(state)
        k2 = f(state + h / 2 * k1)
        k3 = f(state + h / 2 * k2)
        state = state + h / 6 * (k1 + 2 * k2 + 2 * k3 + f(state + h * k3))
    np.testing.assert_allclose(state[6:8], model_next, atol=1e-12)


def _usv_rate(rhs, state: np.ndarray, inputs: list[float], pu: np.ndarray) -> np.ndarray:
    return np.asarray(rhs(state, inputs, pu)).ravel()


def test_vessel_patrols_at_v_d_when_the_tracking_gain_is_realisable() -> None:
    """USV model (casadi, RK4 20 ms) + control_tick on a Gaussian hill (50 ppb circle of radius 7.9 m),
    noise-free, k2 = 1 1/s (the vessel's yaw bandwidth; the paper's 11 is not), no command filter,
    k_tie = 1: after 20 s a steady circle (radius std < 1 cm) at v_d within 3 % (z runs at v_d on
    the curve, the origin slightly off it), no propeller at its limit, mean reading within 3.5 ppb
    of c0 (the origin sits l0^2/(2R) = 0.14 m inside the curve and the estimate is biased on a
    curved field)."""
    from plumecosim.physics import usv

    rhs, pu = usv.usv_rhs(), usv.parameter_vector(usv.default_parameters())
    tick, p = law.control_tick(), _p(k2=1.0, command_filter_time=0.0, k_tie=1.0)
    n_max = p[law.PARAMETER_NAMES.index("n_max")]

    def field(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return 120.0 * np.exp(-(x**2 + y**2) / (2 * 6.0**2))

    state = np.array([0.0, -12.0, math.pi / 2, 1.0, 0, 0, 0, 0])
    xhat, integral, shaping, h = np.zeros(2), np.zeros(2), np.zeros(4), 0.02
    speeds, radii, readings, commands = [], [], [], []
    for k in range(400):
        sx, sy = _sensors(state[:3])
        c = field(sx, sy)
        out = [
            np.asarray(o).ravel()
            for o in tick(c, sx, sy, state[:3], state[[3, 5]], [0, 0], xhat, integral, k == 0, p, shaping)
        ]
        xhat, integral, shaping = out[5], out[6], out[12]
        if k >= 200:
            speeds.append(state[3])
            radii.append(math.hypot(state[0], state[1]))
            readings.append(c.mean())
            commands.append(max(out[0][0], out[1][0]))
        inputs = [out[0][0], out[1][0], 0, 0]
        for _ in range(5):
            k1 = _usv_rate(rhs, state, inputs, pu)
            k2 = _usv_rate(rhs, state + h / 2 * k1, inputs, pu)
            k3 = _usv_rate(rhs, state + h / 2 * k2, inputs, pu)
            state = state + h / 6 * (k1 + 2 * k2 + 2 * k3 + _usv_rate(rhs, state + h * k3, inputs, pu))
    assert np.mean(speeds) == pytest.approx(1.5, rel=0.03)
    assert np.std(radii) < 0.01
    assert max(commands) < n_max * 0.99
    assert abs(np.mean(readings) - 50.0) < 3.5


def _small_covariance() -> list[float]:
    """The field filter's covariance 0.01 I, packed as in ``robust.STATE``."""
    from plumecosim.physics import robust

    n = robust.N_THETA
    return [0.01 * (i == j) for i in range(n) for j in range(i, n)]


@pytest.mark.parametrize(("variant", "radius_after"), [(2, 40.0), (3, 5.0)])
def test_the_integrity_search_spiral_starts_again_at_its_largest_radius(variant: int, radius_after) -> None:
    """One search tick on the spiral's circle about the raft just below ``search_radius_max`` (40 m):
    the integrity tick (law_variant 3) starts the spiral again from ``search_radius`` (5 m), so that
    the transit inwards crosses every curve about the release once more; the robust tick (2) keeps
    circling at 40 m. No dye (the readings 0): no lock, the mode stays search (1)."""
    from plumecosim.physics import robust

    layout = robust.STATE
    state = np.zeros(robust.STATE_SIZE)
    state[layout["started"]], state[layout["mode"]] = 1, robust.MODE_SEARCH
    state[layout["circle"]] = [0.0, 0.0, 39.999]
    sx, sy = 39.999 + np.array([0.0, -0.45, 0.0, 0.45]), np.array([0.9, 0.0, -0.9, 0.0])
    args = [np.zeros(4), sx, sy, [39.999, 0.0, math.pi / 2], [1.5, 0.0, 0.0375], [10, 10], [0, 0], state]
    p = law.parameter_vector({"law_variant": variant})
    if variant == 3:
        tick = robust.integrity_tick()
        out = tick(*args, np.zeros(robust.INTEGRITY_SIZE), p)
    else:
        tick = robust.robust_tick()
        out = tick(*args, p)
    assert int(out[tick.name_out().index("mode")]) == robust.MODE_SEARCH
    after = np.asarray(out[tick.name_out().index("state_next")]).ravel()[layout["circle"]]
    assert after.tolist() == [0.0, 0.0, radius_after]


def _spin_tick(**entries: float | list[float]) -> dict[str, np.ndarray]:
    """One integrity tick tracking, on the curve of a linear field of gradient (4, 0) ppb/m, heading
    east at surge 0.1 m/s and yaw rate 0.4 rad/s, honest for 5 s, with the spin trap's ``entries``."""
    from plumecosim.physics import robust

    c0, g, z = law.PARAMETERS["c0"][0], np.array([4.0, 0.0]), np.array([10.0, 0.0])
    layout, layout_integrity = robust.STATE, robust.INTEGRITY
    state = np.zeros(robust.STATE_SIZE)
    state[layout["started"]], state[layout["mode"]] = 1, robust.MODE_TRACK
    state[layout["theta"]] = [c0, *g] + [0] * (robust.N_THETA - 3)
    state[layout["covariance"]] = _small_covariance()
    state[layout["centroid"]] = z
    sx, sy = z[0] + np.array([0.9, 0.0, -0.9, 0.0]), z[1] + np.array([0.0, 0.6, 0.0, -0.6])
    integrity = np.zeros(robust.INTEGRITY_SIZE)
    integrity[layout_integrity["noise"]], integrity[layout_integrity["honest_time"]] = 0.5, 5.0
    for name, value in entries.items():
        integrity[layout_integrity[name]] = value
    tick = robust.integrity_tick()
    pose = [z[0], z[1], 0.0]  # on the curve (the sensors about it)
    c = c0 + g[0] * (sx - z[0]) + g[1] * (sy - z[1])
    p = law.parameter_vector({"law_variant": 3})
    out = tick(c, sx, sy, pose, [0.1, 0.0, 0.4], [10, 10], [0, 0], state, integrity, p)
    values = {name: np.asarray(out[k]).ravel() for k, name in enumerate(tick.name_out())}
    following = values["integrity_next"]
    values.update(
        {name: following[s] for name, s in layout_integrity.items() if name.startswith(("spin", "escape"))}
    )
    return values


def test_the_spin_trap_measures_the_hull_fixed_gradient_of_a_slow_turn() -> None:
    """Slow and tracking, the hull's turn adds up (0.4 rad/s for one 0.1 s tick). After a full turn
    (the headings' sum 0) whose estimates were the earth's (4, 0) ppb/m plus 1 ppb/m to port of the
    hull, the trap springs at spin_turn (2 pi): the port part (1 ppb/m, to 2 %: the one tick more is
    seen at one heading) is taken off the estimate from then on, spin_hold (10 s) of escape steer by
    the earth part, and the sums start again. Turning on one heading (its headings do not spread)
    does not spring it."""
    counting = _spin_tick(spin_turn=1.0)
    assert counting["spin_turn"][0] == pytest.approx(1.04) and counting["escape_time"][0] == 0
    turn_time = 2 * math.pi / 0.4
    sprung = _spin_tick(
        spin_turn=2 * math.pi - 0.01,
        spin_time=turn_time,
        spin_gradient=[4.0 * turn_time, 0.0],
        spin_body=[0.0, 1.0 * turn_time],
    )
    assert sprung["escape_time"][0] == pytest.approx(law.PARAMETERS["spin_hold"][0])
    assert sprung["spin_contrast"][0] == pytest.approx(1.0, rel=0.02)
    assert sprung["escape_gradient"] == pytest.approx([4.0, 0.0], abs=0.05)
    assert sprung["spin_turn"][0] == 0 and sprung["spin_time"][0] == 0
    one_way = _spin_tick(spin_turn=2 * math.pi - 0.01, spin_time=turn_time, spin_heading=[turn_time, 0.0])
    assert one_way["escape_time"][0] == 0 and one_way["spin_contrast"][0] == 0


def _search_speed(distance: float, mode: int) -> float:
    """The wanted speed over ground of one integrity tick in ``mode`` (search or reacquire), on a wide
    circle (radius 30 m) ``distance`` m outside the c0 curve of a linear field of 4 ppb/m, heading
    north, the filter's estimate that field."""
    from plumecosim.physics import robust

    c0, g = law.PARAMETERS["c0"][0], 4.0
    z = np.array([-distance, 0.0])  # the curve is x = 0
    layout = robust.STATE
    state = np.zeros(robust.STATE_SIZE)
    state[layout["started"]], state[layout["mode"]] = 1, mode
    state[layout["theta"]] = [c0 - g * distance, g] + [0] * (robust.N_THETA - 2)
    state[layout["covariance"]] = _small_covariance()
    state[layout["centroid"]] = z
    state[layout["circle"]] = [z[0] - 30.0, z[1], 30.0]
    period, lag = law.PARAMETERS["control_period"][0], law.PARAMETERS["propeller_time_constant"][0]
    state[layout["shaft_gain"]] = -math.expm1(-period / lag)  # the design's shafts
    sx, sy = z[0] + np.array([0.0, -0.6, 0.0, 0.6]), z[1] + np.array([0.9, 0.0, -0.9, 0.0])
    integrity = np.zeros(robust.INTEGRITY_SIZE)
    integrity[robust.INTEGRITY["noise"]] = 0.5
    tick = robust.integrity_tick()
    c = c0 + g * sx
    p = law.parameter_vector({"law_variant": 3})
    out = tick(c, sx, sy, [z[0], z[1], math.pi / 2], [1.0, 0.0, 0.2], [10, 10], [0, 0], state, integrity, p)
    velocity = np.asarray(out[tick.name_out().index("velocity")]).ravel()
    return float(np.hypot(*velocity))


@pytest.mark.parametrize("mode", ["search", "reacquire"])
def test_off_the_curve_the_integrity_tick_slows_as_the_readings_near_c0(mode) -> None:
    """Searching or re-acquiring, the wanted speed is the patrol's (v_d, 1.5 m/s) while the readings
    put the curve beyond a lookahead (4 m), v_d times distance over lookahead within it, and speed_min
    (0.5 m/s) where they put the vessel on it: the crossing tracking takes over at is slow (before,
    the vessel crossed at 1.1 m/s and ran 2.1 m past the curve while it turned)."""
    from plumecosim.physics import robust

    number = {"search": robust.MODE_SEARCH, "reacquire": robust.MODE_REACQUIRE}[mode]
    v_d, lookahead = law.PARAMETERS["v_d"][0], law.PARAMETERS["lookahead"][0]
    assert _search_speed(20.0, number) == pytest.approx(v_d, rel=0.01)
    assert _search_speed(3.0, number) == pytest.approx(v_d * 3.0 / lookahead, rel=0.01)
    assert _search_speed(0.1, number) == pytest.approx(law.PARAMETERS["speed_min"][0], rel=0.01)


def test_the_measured_hull_fixed_gradient_is_taken_off_the_estimate() -> None:
    """A port contrast of 4 ppb/m measured by an earlier trap, heading east: the estimate (4, 0) less
    (0, 4) steers as a gradient to the south-east would, not east's (the wanted velocity turns)."""
    free, corrected = _spin_tick(), _spin_tick(spin_contrast=4.0)
    assert free["velocity"][1] < -1.0 and abs(free["velocity"][0]) < 0.5
    assert corrected["velocity"][0] < -0.5


def test_an_escape_steers_along_the_held_gradients_curve_and_does_not_say_track() -> None:
    """With the held gradient (0, 4) in place of the estimate (4, 0), the wanted velocity runs along
    the held curve's tangent (east at v_d) instead of the estimate's (south); the escape counts down
    one tick, and the mode is not track meanwhile (it is without the escape)."""
    from plumecosim.physics import robust

    free = _spin_tick()
    escaping = _spin_tick(escape_time=5.0, escape_gradient=[0.0, 4.0])
    assert free["mode"][0] == robust.MODE_TRACK
    assert escaping["velocity"] == pytest.approx([law.PARAMETERS["v_d"][0], 0.0], abs=1e-6)
    assert escaping["escape_time"][0] == pytest.approx(4.9)
    assert escaping["mode"][0] != robust.MODE_TRACK


def _calibration_turn(
    scale: tuple[float, ...], stuck: float | None = None, current=(0.0, 0.0), phase: int = 1, ticks: int = 260
) -> dict[str, np.ndarray]:
    """The integrity tick with a calibration turn of 2 pi run ``ticks`` times on the spot at (10, 0),
    tracking, the hull turning at calibration_rate (0.3 rad/s), in the linear field 50 + (3, 1) .
    (x - 10, y) read by units of scale errors ``scale`` (unit 2 stuck at ``stuck`` if given), the
    calibration turn in ``phase`` (1: turning, 0: waiting, its wait already calibration_delay), until
    the turn ends. Returns the last tick's outputs, its integrity entries by name and the modes of all
    ticks (``modes``)."""
    from plumecosim.physics import robust

    c0, g, z = 50.0, np.array([3.0, 1.0]), np.array([10.0, 0.0])
    state = np.zeros(robust.STATE_SIZE)
    state[robust.STATE["started"]], state[robust.STATE["mode"]] = 1, robust.MODE_TRACK
    state[robust.STATE["theta"]] = [c0, *g] + [0] * (robust.N_THETA - 3)
    state[robust.STATE["covariance"]] = _small_covariance()
    state[robust.STATE["centroid"]] = z
    integrity = np.zeros(robust.INTEGRITY_SIZE)
    integrity[robust.INTEGRITY["noise"]] = 0.5
    integrity[robust.INTEGRITY["calibration_phase"]] = phase
    if phase == 0:
        integrity[robust.INTEGRITY["calibration_time"]] = law.PARAMETERS["calibration_delay"][0]
    integrity[robust.INTEGRITY["current_filtered"]] = current
    tick = robust.integrity_tick()
    p = law.parameter_vector({"law_variant": 3, "c0": c0, "calibration_turn": 2 * math.pi})
    rate, period = law.PARAMETERS["calibration_rate"][0], law.PARAMETERS["control_period"][0]
    body_x, body_y = np.array([0.9, 0.0, -0.9, 0.0]), np.array([0.0, 0.6, 0.0, -0.6])
    modes = []
    for k in range(ticks):
        psi = rate * period * k
        sx = z[0] + math.cos(psi) * body_x - math.sin(psi) * body_y
        sy = z[1] + math.sin(psi) * body_x + math.cos(psi) * body_y
        c = (c0 + g[0] * (sx - z[0]) + g[1] * (sy - z[1])) * (1 + np.asarray(scale))
        if stuck is not None:
            c[1] = stuck
        out = tick(c, sx, sy, [*z, psi], [0.0, 0.0, rate], [0, 0], current, state, integrity, p)
        values = {name: np.asarray(out[i]).ravel() for i, name in enumerate(tick.name_out())}
        state, integrity = values["state_next"], values["integrity_next"]
        modes.append(int(values["mode"][0]))
        if integrity[robust.INTEGRITY["calibration_phase"]][0] == 2:
            break
    values.update({name: integrity[s] for name, s in robust.INTEGRITY.items()})
    values["theta"], values["modes"] = state[robust.STATE["theta"]], np.array(modes)
    return values


def test_the_calibration_turn_measures_the_contrast_of_units_2_and_4() -> None:
    """A full turn on the spot (2 pi at 0.3 rad/s, 21 s) in a linear field of
    (3, 1) ppb/m, units 2 and 4 reading 6 % high and 4 % low: the turn ends (phase 2), the contrast it
    takes off the readings is (s2 - s4) / (1 + (s2 + s4)/2) (the scale that makes the two read alike),
    the filters' gradient becomes the turn's (the true one times the units' mean scale), and the mode
    is calibrate (6) throughout the turn, never track."""
    from plumecosim.physics import robust

    scale = (0.02, 0.06, -0.01, -0.04)
    turned = _calibration_turn(scale)
    assert turned["calibration_phase"][0] == 2
    assert turned["calibration_contrast"][0] == pytest.approx(0.10 / 1.01, abs=1e-4)
    assert turned["theta"][1:3] == pytest.approx([3.0, 1.0], rel=0.03)
    assert np.all(turned["modes"] == robust.MODE_CALIBRATE)
    assert len(turned["modes"]) * 0.1 == pytest.approx(2 * math.pi / 0.3, abs=0.15)


def test_a_calibration_turn_on_a_stuck_unit_takes_no_contrast() -> None:
    """Unit 2 stuck at 52 ppb through the turn: its pair's fit finds a gradient half the other pair's
    (the stuck unit follows none of it), the turn ends and takes nothing off the readings."""
    turned = _calibration_turn((0.0, 0.0, 0.0, 0.0), stuck=52.0)
    assert turned["calibration_phase"][0] == 2 and turned["calibration_contrast"][0] == 0


@pytest.mark.parametrize(("current", "starts"), [((0.0, 0.0), True), ((0.1, 0.0), True), ((0.0, 0.1), False)])
def test_the_calibration_turn_starts_only_where_the_current_carries_the_hull_along_the_curve(
    current, starts
) -> None:
    """Waiting, on the curve for calibration_delay, heading east (the curve's tangent is taken to be
    the hull's heading, the curve straight: the flown curvature 0): still water or 0.1 m/s of current
    along it (east) lets the turn start; 0.1 m/s across it (north: 2.6 m over the turn's 26 s) keeps
    it waiting."""
    from plumecosim.physics import robust

    waited = _calibration_turn((0.0, 0.0, 0.0, 0.0), current=current, phase=0, ticks=1)
    assert (waited["calibration_phase"][0] == 1) == starts
    assert (waited["modes"][0] == robust.MODE_CALIBRATE) == starts
