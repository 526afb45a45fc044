"""The USV FMU (models/usv) against exact balances, invariants and its own casadi expressions."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import casadi as ca
import fmpy
import numpy as np
import pytest
from fmpy.fmi2 import FMU2Slave

from plumecosim.physics import usv
from plumecosim.toolchain.build import FMUS_DIR, build_model

MODEL_DIR = Path(__file__).resolve().parent.parent / "models" / "usv"
DEFAULTS = usv.default_parameters()
N_MAX = DEFAULTS["n_max"]
STATE_OUTPUTS = list(usv.STATE_NAMES)
SENSOR_OUTPUTS = [f"sensor_{axis}[{i}]" for axis in "xy" for i in range(1, 5)]


@pytest.fixture(scope="module")
def usv_fmu() -> dict:
    """The USV FMU built (or found up to date) by the real toolchain, extracted once.

    Builds this model only, so that another model's build error does not hide the USV's results.
    """
    path, _ = build_model(MODEL_DIR, FMUS_DIR)
    return {
        "path": path,
        "unzipdir": fmpy.extract(path),
        "description": fmpy.read_model_description(path),
    }


def run(
    usv_fmu: dict,
    inputs: np.ndarray,
    h: float,
    start_values: dict[str, float] | None = None,
    outputs: list[str] = STATE_OUTPUTS,
) -> np.ndarray:
    """Step the FMU with ``inputs`` (``(steps, 4)``, order ``usv.INPUT_NAMES``) held per step.

    Returns ``(steps + 1, len(outputs))`` output values at the communication points.
    """
    description = usv_fmu["description"]
    vr = {v.name: v.valueReference for v in description.modelVariables}
    fmu = FMU2Slave(
        guid=description.guid,
        unzipDirectory=usv_fmu["unzipdir"],
        modelIdentifier=description.coSimulation.modelIdentifier,
        instanceName="usv",
    )
    fmu.instantiate()
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        for name, value in (start_values or {}).items():
            fmu.setReal([vr[name]], [value])
        fmu.exitInitializationMode()
        input_refs = [vr[name] for name in usv.INPUT_NAMES]
        output_refs = [vr[name] for name in outputs]
        result = np.empty((len(inputs) + 1, len(outputs)))
        result[0] = fmu.getReal(output_refs)
        for k, values in enumerate(inputs):
            fmu.setReal(input_refs, list(values))
            fmu.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
            result[k + 1] = fmu.getReal(output_refs)
        fmu.terminate()
    finally:
        fmu.freeInstance()
    return result


def constant_inputs(steps: int, n_port: float, n_stbd: float, current=(0.0, 0.0)) -> np.ndarray:
    return np.tile([n_port, n_stbd, *current], (steps, 1))


def test_fmu_parameters_are_the_derived_parameters(fmus):
    """The FMU's parameter rows are generated from usv.py: defaults and sensor layout exactly."""
    variables = {v.name: v for v in fmpy.read_model_description(fmus / "USV.fmu").modelVariables}
    for name, value in DEFAULTS.items():
        assert float(variables[name].start) == value, name
        assert variables[name].unit == usv.PARAMETER_DOCS[name][0], name
    for i in range(4):
        assert float(variables[f"sensor_offset_x[{i + 1}]"].start) == usv.DEFAULT_SENSOR_OFFSET_X[i]
        assert float(variables[f"sensor_offset_y[{i + 1}]"].start) == usv.DEFAULT_SENSOR_OFFSET_Y[i]
    assert set(usv.PARAMETER_LIMITS) == set(usv.PARAMETER_NAMES) == set(usv.PARAMETER_DOCS)


def test_substep_count_is_robust_to_rounding():
    assert usv.substep_count(0.1, 0.01) == 10
    assert usv.substep_count(0.1, 0.03) == 4
    assert usv.substep_count(0.001, 0.01) == 1


@pytest.mark.parametrize(
    ("command", "start_values"),
    [
        (N_MAX, {}),
        (0.5 * N_MAX, {"mass_payload": 60.0, "damping_x_quadratic": 30.0}),
        (-N_MAX, {}),
        (2 * N_MAX, {"damping_x_linear": 40.0}),  # saturated to n_max
    ],
)
def test_equal_thrust_gives_the_analytic_surge_speed(usv_fmu, command, start_values):
    """Steady surge solves d_lin u + d_quad |u| u = 2 k n|n|; the default full thrust gives 2 m/s.

    Tolerance 1e-6 relative: after 60 s the slowest transient (propeller lag, 1 s) is e^-60.
    """
    params = {**DEFAULTS, **start_values}
    n = float(np.clip(command, -params["n_max"], params["n_max"]))
    k = params["thrust_coeff_forward"] if n > 0 else params["thrust_coeff_reverse"]
    thrust_total = 2 * k * n * abs(n)
    expected = math.copysign(usv.steady_surge_speed(abs(thrust_total), params), thrust_total)
    final = run(usv_fmu, constant_inputs(120, command, command), 0.5, start_values)[-1]
    state = dict(zip(STATE_OUTPUTS, final, strict=True))
    assert state["u"] == pytest.approx(expected, rel=1e-6)
    assert state["v"] == 0.0 and state["r"] == 0.0 and state["psi"] == 0.0
    if command == N_MAX:
        assert state["u"] == pytest.approx(usv.TOP_SPEED, rel=1e-6)


def steady_turn(n_port: float, n_stbd: float, params: dict[str, float]) -> np.ndarray:
    """Steady (u, v, r) with the propellers at (n_port, n_stbd), from the same casadi rhs."""
    w = ca.SX.sym("w", 3)
    state = ca.vertcat(0, 0, 0, w, n_port, n_stbd)
    residual = usv.usv_rhs()(state, ca.vertcat(n_port, n_stbd, 0, 0), usv.parameter_vector(params))[3:6]
    solver = ca.rootfinder("steady_turn", "newton", ca.Function("g", [w], [residual]))
    guess = [
        usv.steady_surge_speed(2 * params["thrust_coeff_forward"] * n_stbd**2, params),
        0.0,
        0.1,
    ]
    return np.asarray(solver(guess)).ravel()


def circle_fit_radius(x: np.ndarray, y: np.ndarray) -> float:
    """Least-squares (Kasa) circle through the points: x^2 + y^2 = 2 a x + 2 b y + c."""
    design = np.column_stack([2 * x, 2 * y, np.ones_like(x)])
    (a, b, c), *_ = np.linalg.lstsq(design, x**2 + y**2, rcond=None)
    return math.sqrt(c + a**2 + b**2)


def test_differential_thrust_turns_to_port_on_the_balanced_circle(usv_fmu):
    """More starboard thrust turns counter-clockwise (r > 0) at the steady turn of the equations.

    The FMU's final (u, v, r) match the rootfinder to 1e-8 relative (transients decay as e^-t for
    80 s); the radius of a circle fitted to the last 40 s of track matches sqrt(u^2+v^2)/r to 1e-6
    relative (RK4 at 0.01 s is far more accurate than that).
    """
    n_port, n_stbd = 0.4 * N_MAX, 0.9 * N_MAX
    steady = steady_turn(n_port, n_stbd, DEFAULTS)
    result = run(usv_fmu, constant_inputs(1200, n_port, n_stbd), 0.1)
    u, v, r = result[-1, 3:6]
    assert r > 0.1
    np.testing.assert_allclose([u, v, r], steady, rtol=1e-8, atol=1e-10)
    radius = math.hypot(u, v) / r
    tail = result[-400:]
    assert circle_fit_radius(tail[:, 0], tail[:, 1]) == pytest.approx(radius, rel=1e-6)
    # The turning centre lies to the left of the velocity over ground, at distance radius.
    x, y, psi = result[-1, :3]
    velocity = np.array([u * math.cos(psi) - v * math.sin(psi), u * math.sin(psi) + v * math.cos(psi)])
    centre = np.array([x, y]) + np.array([-velocity[1], velocity[0]]) / r
    distances = np.hypot(tail[:, 0] - centre[0], tail[:, 1] - centre[1])
    np.testing.assert_allclose(distances, radius, rtol=1e-3)


def test_drifts_with_the_current_without_thrust(usv_fmu):
    """No thrust in a uniform current: the velocity over ground converges to the current (1e-9 m/s
    after 60 s; the slowest decay, surge, has a time constant of about 1.1 s), with no yaw."""
    current = (0.3, -0.2)
    start = {"psi0": 0.7, "u0": 0.5}
    result = run(usv_fmu, constant_inputs(600, 0.0, 0.0, current), 0.1, start)
    x, y, psi, u, v, r = result[-1, :6]
    world_velocity = [u * math.cos(psi) - v * math.sin(psi), u * math.sin(psi) + v * math.cos(psi)]
    np.testing.assert_allclose(world_velocity, current, atol=1e-9)
    assert np.max(np.abs(result[:, 5])) < 1e-12
    assert psi == pytest.approx(0.7, abs=1e-12)
    np.testing.assert_allclose((result[-1, :2] - result[-11, :2]) / 1.0, current, atol=1e-8)


def turn_final_state(usv_fmu, max_substep: float) -> np.ndarray:
    inputs = constant_inputs(10, 0.4 * N_MAX, 0.9 * N_MAX, (0.2, 0.1))
    return run(usv_fmu, inputs, 1.0, {"max_substep": max_substep, "u0": 1.0})[-1]


def test_integrator_converges_at_fourth_order(usv_fmu):
    """The error of the state after a 10 s turn in a current falls as dt^4 (RK4).

    Reference: max_substep 1e-3 (4th order: its own error is far below the finest one's). The order measured
    between successive halvings of the sub-step must lie in [3.8, 4.2]. A manoeuvre in which a
    relative velocity or r crosses zero meets the kink of |v| v and shows a lower order; this one
    does not (u_r, v_r, r keep their sign).
    """
    reference = turn_final_state(usv_fmu, 1e-3)
    substeps = [0.2, 0.1, 0.05, 0.025]
    errors = [float(np.max(np.abs(turn_final_state(usv_fmu, dt) - reference))) for dt in substeps]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    print("usv RK4 errors", errors, "orders", orders)
    assert np.all((orders > 3.8) & (orders < 4.2)), orders


def test_fmu_matches_the_casadi_expressions(usv_fmu):
    """States and outputs of the FMU equal usv.simulate_reference / usv_outputs to 1e-10.

    Varying commands (crossing zero, so both thrust coefficients and the saturation act) and a
    current; 0.1 s steps of 4 sub-steps of 0.025 s (max_substep 0.03: not a divisor).
    """
    rng = np.random.default_rng(4)
    steps, h = 300, 0.1
    commands = np.repeat(rng.uniform(-1.2 * N_MAX, 1.2 * N_MAX, size=(steps // 10, 2)), 10, axis=0)
    inputs = np.column_stack([commands, np.full(steps, 0.15), np.full(steps, -0.1)])
    start = {"max_substep": 0.03, "x0": 3.0, "y0": -2.0, "psi0": 1.0, "u0": 0.4}
    names = STATE_OUTPUTS + SENSOR_OUTPUTS + ["thrust_port", "thrust_stbd", "speed_over_ground"]
    result = run(usv_fmu, inputs, h, start, names)
    initial = [3.0, -2.0, 1.0, 0.4, 0, 0, 0, 0]
    states = usv.simulate_reference(DEFAULTS, initial, inputs, h, 0.03)
    np.testing.assert_allclose(result[:, :8], states, rtol=1e-10, atol=1e-10)
    evaluate = usv.usv_outputs().map(steps + 1)
    p = usv.parameter_vector(DEFAULTS)
    sensor_x, sensor_y, thrust, speed = (
        np.asarray(out).T
        for out in evaluate(states.T, p, usv.DEFAULT_SENSOR_OFFSET_X, usv.DEFAULT_SENSOR_OFFSET_Y)
    )
    expected = np.column_stack([sensor_x, sensor_y, thrust, speed])
    np.testing.assert_allclose(result[:, 8:], expected, rtol=1e-10, atol=1e-10)
    assert np.ptp(result[:, 6]) > N_MAX  # both signs of shaft speed were exercised


def test_sensor_positions_follow_the_heading(usv_fmu):
    """Heading north (psi = pi/2): the bow sensor is 0.9 m north, the port sensor 0.6 m west."""
    result = run(usv_fmu, np.empty((0, 4)), 0.1, {"x0": 1.0, "y0": 2.0, "psi0": math.pi / 2}, SENSOR_OUTPUTS)
    sensor_x, sensor_y = result[0, :4], result[0, 4:]
    np.testing.assert_allclose(sensor_x, [1.0, 0.4, 1.0, 1.6], atol=1e-15)
    np.testing.assert_allclose(sensor_y, [2.9, 2.0, 1.1, 2.0], atol=1e-15)


def test_fmu_state_round_trip(usv_fmu):
    """fmi2Get/SetFMUstate: stepping again from a saved state repeats the same result exactly."""
    description = usv_fmu["description"]
    vr = {v.name: v.valueReference for v in description.modelVariables}
    fmu = FMU2Slave(
        guid=description.guid,
        unzipDirectory=usv_fmu["unzipdir"],
        modelIdentifier=description.coSimulation.modelIdentifier,
        instanceName="usv",
    )
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.setReal([vr["n_port_cmd"], vr["n_stbd_cmd"]], [5.0, 9.0])
    fmu.doStep(0.0, 1.0)
    saved = fmu.getFMUstate()
    refs = [vr[name] for name in STATE_OUTPUTS]
    fmu.doStep(1.0, 1.0)
    first = fmu.getReal(refs)
    fmu.setFMUstate(saved)
    fmu.doStep(1.0, 1.0)
    assert fmu.getReal(refs) == first
    fmu.freeFMUstate(saved)
    fmu.terminate()
    fmu.freeInstance()


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("mass_hull", -1.0),
        ("inertia_z", 0.0),
        ("propeller_time_constant", 0.0),
        ("max_substep", 0.0),
        ("damping_x_linear", -5.0),
        ("n_max", math.nan),
    ],
)
def test_bad_parameter_is_refused_with_a_message(usv_fmu, name, value):
    messages: list[str] = []

    def logger(component, instance, status, category, message):
        messages.append(message.decode())

    with pytest.raises(Exception, match="fmi2ExitInitializationMode"):
        fmpy.simulate_fmu(
            usv_fmu["unzipdir"],
            stop_time=1.0,
            start_values={name: value},
            logger=logger,
            validate=False,
        )
    assert any(message.startswith(f"parameter {name} = ") and "must be" in message for message in messages), (
        messages
    )


def test_fmu_reproduces_the_reference_result(usv_fmu):
    """models/usv/reference/turn_in_current_*.csv (written by make_reference.py from casadi) is
    reproduced by the FMU to 1e-10 relative (the CSV holds 17 significant digits)."""
    reference_dir = MODEL_DIR / "reference"
    inputs = np.genfromtxt(reference_dir / "turn_in_current_in.csv", delimiter=",", names=True)
    reference = np.genfromtxt(
        reference_dir / "turn_in_current_ref.csv", delimiter=",", names=True, deletechars=""
    )
    names = [name for name in reference.dtype.names if name != "time"]
    assert names == [n.replace('"', "") for n in names] and "sensor_x[1]" in names
    h = float(inputs["time"][1] - inputs["time"][0])
    values = np.column_stack([inputs[name] for name in usv.INPUT_NAMES])[:-1]
    start = {"x0": 1.0, "y0": -1.0, "psi0": 0.5, "u0": 0.5, "max_substep": 0.01}
    result = run(usv_fmu, values, h, start, names)
    expected = np.column_stack([reference[name] for name in names])
    np.testing.assert_allclose(result, expected, rtol=1e-10, atol=1e-10)


def test_reset_reinitializes(usv_fmu):
    """fmi2Reset, then a second initialisation, gives the same run as a fresh instance."""
    description = usv_fmu["description"]
    vr = {v.name: v.valueReference for v in description.modelVariables}
    fmu = FMU2Slave(
        guid=description.guid,
        unzipDirectory=usv_fmu["unzipdir"],
        modelIdentifier=description.coSimulation.modelIdentifier,
        instanceName="usv",
    )
    fmu.instantiate()
    refs = [vr[name] for name in STATE_OUTPUTS]
    finals = []
    for _ in range(2):
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.setReal([vr["n_port_cmd"], vr["n_stbd_cmd"]], [4.0, 11.0])
        for k in range(20):
            fmu.doStep(k * 0.5, 0.5)
        finals.append(fmu.getReal(refs))
        fmu.reset()
    fmu.freeInstance()
    assert finals[0] == finals[1]
    assert finals[0][5] > 0


LIBCOSIM_SCRIPT = """
import sys
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimManipulator import CosimManipulator
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave

log_output_level(CosimLogLevel.ERROR)
execution = CosimExecution.from_step_size(step_size=100_000_000)
index = execution.add_local_slave(CosimLocalSlave(fmu_path=sys.argv[1], instance_name="usv"))
refs = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
override = CosimManipulator.create_override()
execution.add_manipulator(override)
observer = CosimObserver.create_last_value()
execution.add_observer(observer)
n_max = float(sys.argv[2])
override.slave_real_values(index, [refs["n_port_cmd"], refs["n_stbd_cmd"]], [n_max, n_max])
execution.step(400)
print(observer.last_real_values(index, [refs["u"]])[0])
"""


def test_runs_in_libcosim(usv_fmu):
    """The FMU runs in an independent master (libcosim, in a subprocess as it can segfault) and
    reaches the same 2 m/s at full thrust (1e-6 relative after 40 s)."""
    pytest.importorskip("libcosimpy")
    done = subprocess.run(
        [sys.executable, "-c", LIBCOSIM_SCRIPT, str(usv_fmu["path"]), repr(N_MAX)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert float(done.stdout.split()[-1]) == pytest.approx(usv.TOP_SPEED, rel=1e-6)
