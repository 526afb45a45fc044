"""Sensor FMU (four Cyclops-7 fluorometers and a current meter), driven through fmpy.

Every figure here comes from the real FMU (``fmus/Sensor.fmu``) except the tests of
``plumecosim.physics.instruments``, which check the same C equations through ctypes.
"""

from __future__ import annotations

import csv
import doctest
import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from plumecosim.physics import instruments
from plumecosim.toolchain.build import MODELS_DIR, build_model

SCALE = {1: 200.0, 10: 20.0, 100: 2.0}  # ppb/V: 1000 / 100 / 10 ppb full scale over 5 V
LSB_16 = 6.144 / 2**15  # V per code of the default ADC (ADS1115, +-6.144 V, 16 bits)
CHANNELS = range(1, 5)


@pytest.fixture(scope="module")
def sensor_fmu() -> Path:
    """The Sensor FMU, built (or found up to date) alone: another model's build cannot break it."""
    return build_model(MODELS_DIR / "sensor")[0]


@pytest.fixture(scope="module")
def sensor(sensor_fmu: Path) -> Path:
    """The Sensor FMU unzipped once for this module."""
    return Path(fmpy.extract(sensor_fmu))


@dataclass
class Run:
    """Outputs recorded at the start time and after every macro step."""

    time: np.ndarray
    c_meas: np.ndarray  # (n, 4) ppb
    voltage: np.ndarray  # (n, 4) V
    adc_code: np.ndarray  # (n, 4)
    saturated: np.ndarray  # (n, 4)
    current: np.ndarray  # (n, 2) m/s


def _instantiate(unzipped: Path) -> tuple[FMU2Slave, dict]:
    description = fmpy.read_model_description(unzipped)
    slave = FMU2Slave(
        guid=description.guid,
        unzipDirectory=str(unzipped),
        modelIdentifier=description.coSimulation.modelIdentifier,
        instanceName="sensor",
    )
    slave.instantiate()
    return slave, {v.name: (v.valueReference, v.type) for v in description.modelVariables}


def _set(slave: FMU2Slave, refs: dict, values: dict) -> None:
    for name, value in values.items():
        vr, type_ = refs[name]
        {"Real": slave.setReal, "Integer": slave.setInteger, "Boolean": slave.setBoolean}[type_](
            [vr], [value]
        )


def _vrs(refs: dict, base: str) -> list[int]:
    return [refs[f"{base}[{i}]"][0] for i in CHANNELS]


def run_sensor(
    unzipped: Path,
    parameters: dict | None = None,
    stop_time: float = 2.0,
    step: float = 0.1,
    c_initial: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0),
    c_true: tuple[float, ...] | None = None,
    current_true: tuple[float, float] = (0.0, 0.0),
) -> Run:
    """Run the Sensor from t = 0 with ``c_initial`` in initialization mode and ``c_true`` after it."""
    slave, refs = _instantiate(unzipped)
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    _set(slave, refs, dict(parameters or {}))
    _set(slave, refs, {f"c_true[{i}]": c for i, c in zip(CHANNELS, c_initial, strict=True)})
    _set(slave, refs, {"current_u_true": current_true[0], "current_v_true": current_true[1]})
    slave.exitInitializationMode()
    if c_true is not None:
        _set(slave, refs, {f"c_true[{i}]": c for i, c in zip(CHANNELS, c_true, strict=True)})
    real_vrs = (
        _vrs(refs, "c_meas") + _vrs(refs, "voltage") + [refs["current_u_meas"][0], refs["current_v_meas"][0]]
    )
    code_vrs, saturated_vrs = _vrs(refs, "adc_code"), _vrs(refs, "saturated")
    n_steps = round(stop_time / step)
    reals = np.empty((n_steps + 1, 10))
    codes = np.empty((n_steps + 1, 4), dtype=np.int64)
    saturated = np.empty((n_steps + 1, 4), dtype=bool)
    for k in range(n_steps + 1):
        if k > 0:
            slave.doStep(currentCommunicationPoint=(k - 1) * step, communicationStepSize=step)
        reals[k] = slave.getReal(real_vrs)
        codes[k] = slave.getInteger(code_vrs)
        saturated[k] = slave.getBoolean(saturated_vrs)
    slave.terminate()
    slave.freeInstance()
    return Run(np.arange(n_steps + 1) * step, reals[:, :4], reals[:, 4:8], codes, saturated, reals[:, 8:])


def _sample_index(time: np.ndarray, sample_period: float) -> np.ndarray:
    return np.floor(time / sample_period + 1e-9).astype(int)


# --------------------------------------------------------------------------------- the FMU itself


def test_fmu_validates_and_simulates(sensor_fmu: Path) -> None:
    """fmpy finds no problem and simulate_fmu reads a steady 50 ppb within noise and one LSB."""
    assert validate_fmu(str(sensor_fmu)) == []
    result = fmpy.simulate_fmu(
        str(sensor_fmu),
        stop_time=5.0,
        output_interval=0.1,
        start_values={"c_true[1]": 50.0, "noise_std": 0.0},
    )
    # tolerance: one ADC code at gain 10 is 20 ppb/V * 187.5 uV = 3.75e-3 ppb
    np.testing.assert_allclose(result["c_meas[1]"], 50.0, atol=SCALE[10] * LSB_16)


LIBCOSIM_SCRIPT = """
import json, sys
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave
log_output_level(CosimLogLevel.ERROR)
execution = CosimExecution.from_step_size(50_000_000)
index = execution.add_local_slave(CosimLocalSlave(fmu_path=sys.argv[1], instance_name="sensor"))
refs = {(v.name.decode() if isinstance(v.name, bytes) else v.name): v.reference
        for v in execution.slave_variables(index)}
observer = CosimObserver.create_last_value()
execution.add_observer(observer)
execution.real_initial_value(index, refs["c_true[1]"], 50.0)
execution.real_initial_value(index, refs["noise_std"], 0.5)
execution.integer_initial_value(index, refs["seed"], 3)
execution.simulate_until(2_000_000_000)
print(json.dumps(observer.last_real_values(index, [refs["c_meas[1]"]])))
"""


def test_runs_in_libcosim(sensor_fmu: Path, sensor: Path) -> None:
    """libcosim (in a subprocess: it can segfault) reads at 2 s exactly what fmpy reads."""
    pytest.importorskip("libcosimpy")
    result = subprocess.run(
        [sys.executable, "-c", LIBCOSIM_SCRIPT, str(sensor_fmu)], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
    expected = run_sensor(
        sensor, {"noise_std": 0.5, "seed": 3}, stop_time=2.0, step=0.05, c_initial=(50.0,) * 4
    )
    assert json.loads(result.stdout.strip().splitlines()[-1]) == [expected.c_meas[-1, 0]]


def test_same_seed_replays_bit_for_bit(sensor: Path) -> None:
    parameters = {
        "noise_std": 0.5,
        "drift_std": 1.0,
        "drift_time": 2.0,
        "seed": 42,
        "current_noise_std": 0.05,
    }
    kwargs = {
        "stop_time": 10.0,
        "step": 0.05,
        "c_initial": (30.0, 5.0, 60.0, 0.5),
        "current_true": (0.2, -0.1),
    }
    first = run_sensor(sensor, parameters, **kwargs)
    second = run_sensor(sensor, parameters, **kwargs)
    for name in ("c_meas", "voltage", "adc_code", "saturated", "current"):
        assert np.array_equal(getattr(first, name), getattr(second, name)), name


def test_different_seed_noise_statistics(sensor: Path) -> None:
    """Over 5000 samples the white noise has the configured mean (0) and std (0.5 ppb)."""
    noise_std, c_true, n = 0.5, 50.0, 5000
    runs = [
        run_sensor(
            sensor,
            {"noise_std": noise_std, "seed": seed, "current_noise_std": 0.02, "current_bias_u": 0.03},
            stop_time=n * 0.1,
            step=0.1,
            c_initial=(c_true,) * 4,
            current_true=(0.4, -0.2),
        )
        for seed in (1, 2)
    ]
    errors = [run.c_meas[1:] - c_true for run in runs]
    for error in errors:
        # mean: standard error 0.5/sqrt(5000) = 0.007 ppb, allow 4 standard errors;
        # std: relative standard error 1/sqrt(2n) = 1 %, allow 5 % (quantization adds 1e-3 ppb)
        np.testing.assert_allclose(error.mean(axis=0), 0.0, atol=4 * noise_std / np.sqrt(n))
        np.testing.assert_allclose(error.std(axis=0), noise_std, rtol=0.05)
    # the two seeds differ, and are uncorrelated within 4/sqrt(n)
    assert not np.array_equal(errors[0], errors[1])
    for i in range(4):
        assert abs(np.corrcoef(errors[0][:, i], errors[1][:, i])[0, 1]) < 4 / np.sqrt(n)
    # the four channels of one run are independent streams
    correlation = np.corrcoef(errors[0].T)
    assert np.all(np.abs(correlation[np.triu_indices(4, 1)]) < 4 / np.sqrt(n))
    current = runs[0].current[1:]
    np.testing.assert_allclose(current.mean(axis=0), [0.43, -0.2], atol=4 * 0.02 / np.sqrt(n))
    np.testing.assert_allclose(current.std(axis=0), 0.02, rtol=0.05)


def test_noise_is_the_documented_generator(sensor: Path) -> None:
    """Sample j of channel i is c_true + noise_std * normal(seed, 16 i, j), up to half an ADC code."""
    seed, noise_std = 7, 0.3
    run = run_sensor(sensor, {"noise_std": noise_std, "seed": seed}, stop_time=5.0, c_initial=(50.0,) * 4)
    for i in CHANNELS:
        expected = [50.0 + noise_std * instruments.normal(seed, 16 * i, j) for j in range(len(run.time))]
        np.testing.assert_allclose(run.c_meas[:, i - 1], expected, atol=SCALE[10] * LSB_16 / 2 * (1 + 1e-9))


def test_channel_settings_do_not_change_other_channels(sensor: Path) -> None:
    base = {"noise_std": 0.5, "drift_std": 0.5, "drift_time": 3.0, "seed": 3}
    changed = {
        **base,
        "gain[2]": 100,
        "blank_voltage[2]": 0.3,
        "cal_scale_error[2]": 0.05,
        "cal_offset_error[2]": -0.2,
    }
    kwargs = {"stop_time": 10.0, "c_initial": (40.0, 40.0, 40.0, 40.0)}
    first = run_sensor(sensor, base, **kwargs)
    second = run_sensor(sensor, changed, c_true=(40.0, 7.0, 40.0, 40.0), **kwargs)
    assert not np.array_equal(first.c_meas[:, 1], second.c_meas[:, 1])
    for column in (0, 2, 3):
        assert np.array_equal(first.c_meas[:, column], second.c_meas[:, column])
        assert np.array_equal(first.adc_code[:, column], second.adc_code[:, column])


def test_drift_is_ornstein_uhlenbeck(sensor: Path) -> None:
    """With white noise off, the reading's error has std drift_std and lag-1 correlation exp(-Ts/tau)."""
    drift_std, drift_time, n = 1.0, 1.0, 20000
    run = run_sensor(
        sensor,
        {"noise_std": 0.0, "drift_std": drift_std, "drift_time": drift_time, "seed": 5},
        stop_time=n * 0.1,
        step=0.1,
        c_initial=(50.0,) * 4,
    )
    error = run.c_meas[1:] - 50.0
    a = np.exp(-0.1 / drift_time)
    # effective samples n (1 - a) / (1 + a) = 950: std within 10 %, mean within 4/sqrt(950) = 0.13 ppb,
    # lag-1 correlation within 0.02 (its standard error is about (1 - a^2)/sqrt(n) = 1.3e-3)
    np.testing.assert_allclose(error.std(axis=0), drift_std, rtol=0.1)
    np.testing.assert_allclose(error.mean(axis=0), 0.0, atol=0.13)
    for i in range(4):
        np.testing.assert_allclose(np.corrcoef(error[:-1, i], error[1:, i])[0, 1], a, atol=0.02)


# ------------------------------------------------------------------------- lag, sample and hold


def test_step_response_follows_the_lag(sensor: Path) -> None:
    """A step 0 -> 50 ppb at t = 0 is read as 50 (1 - exp(-j Ts / tau)) at tick j, held between ticks."""
    tau, ts = 0.5, 0.1
    run = run_sensor(
        sensor, {"noise_std": 0.0, "response_time": tau}, stop_time=3.0, step=0.01, c_true=(50.0,) * 4
    )
    j = _sample_index(run.time, ts)
    expected = np.maximum(50.0 * (1 - np.exp(-j * ts / tau)), 0.01)  # tick 0 reads the detection limit
    # tolerance: half an ADC code at gain 10 (1.9e-3 ppb) plus float rounding
    np.testing.assert_allclose(run.c_meas[:, 0], expected, atol=SCALE[10] * LSB_16 / 2 + 1e-9)
    assert np.all(run.c_meas[:, 0] == run.c_meas[:, 3])


def test_samples_do_not_depend_on_the_macro_step(sensor: Path) -> None:
    """Sample j, from whichever step covers t0 + j Ts, is the same at macro steps 0.01 to 0.25 s."""
    parameters = {"noise_std": 0.4, "drift_std": 0.3, "drift_time": 1.0, "response_time": 0.3, "seed": 11}
    samples: dict[float, dict[int, tuple]] = {}
    for step in (0.01, 0.05, 0.1, 0.03, 0.07, 0.25):
        run = run_sensor(
            sensor,
            parameters,
            stop_time=2.1 if step == 0.03 else 2.8 if step == 0.07 else 3.0,
            step=step,
            c_true=(50.0, 20.0, 80.0, 5.0),
        )
        samples[step] = {
            j: (run.c_meas[k], run.voltage[k], run.adc_code[k])
            for k, j in enumerate(_sample_index(run.time, 0.1))
        }
    reference = samples[0.1]
    assert sorted(reference) == list(range(31))
    for step in (0.01, 0.05, 0.03, 0.07, 0.25):
        assert set(samples[step]) <= set(reference)
        for j, (c_meas, voltage, code) in samples[step].items():
            assert np.array_equal(code, reference[j][2]), (step, j)
            assert np.array_equal(c_meas, reference[j][0]), (step, j)
            # the lag state at the tick is reached through different exp products: equal to 1e-12
            np.testing.assert_allclose(voltage, reference[j][1], rtol=1e-12)
    assert set(samples[0.01]) == set(reference) and set(samples[0.05]) == set(reference)


def test_reference_result(sensor: Path) -> None:
    """models/sensor/reference_step.csv (steps to 50, 5, 500 ppb at gains 10, 10, 10, 100) replays."""
    with open(MODELS_DIR / "sensor" / "reference_step.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    run = run_sensor(
        sensor, {"response_time": 0.5, "gain[4]": 100}, stop_time=3.0, c_true=(50.0, 5.0, 500.0, 50.0)
    )
    assert len(rows) == len(run.time)
    for k, row in enumerate(rows):
        for i in CHANNELS:
            # the same machine replays exactly; another libm may move a code by one
            assert abs(int(row[f"adc_code[{i}]"]) - run.adc_code[k, i - 1]) <= 1
            assert bool(int(row[f"saturated[{i}]"])) == run.saturated[k, i - 1]
            gain = 100 if i == 4 else 10
            assert float(row[f"c_meas[{i}]"]) == pytest.approx(
                run.c_meas[k, i - 1], abs=SCALE[gain] * LSB_16 * 1.01
            )


def test_fmu_state_get_set_replays(sensor: Path) -> None:
    slave, refs = _instantiate(sensor)
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    _set(slave, refs, {"noise_std": 0.5, "drift_std": 0.5, "c_true[1]": 20.0})
    slave.exitInitializationMode()
    vrs = _vrs(refs, "c_meas")
    for k in range(20):
        slave.doStep(k * 0.05, 0.05)
    state = slave.getFMUstate()
    serialized = slave.serializeFMUstate(state)
    first = []
    for k in range(20, 40):
        slave.doStep(k * 0.05, 0.05)
        first.append(slave.getReal(vrs))
    for restored in (state, slave.deSerializeFMUstate(serialized)):
        slave.setFMUstate(restored)
        again = []
        for k in range(20, 40):
            slave.doStep(k * 0.05, 0.05)
            again.append(slave.getReal(vrs))
        assert np.array_equal(first, again)
    slave.freeFMUstate(state)
    slave.terminate()
    slave.freeInstance()


# ------------------------------------------------------------- gain, saturation, ADC, detection limit


@pytest.mark.parametrize("gain", [1, 10, 100])
def test_saturation_at_full_scale(sensor: Path, gain: int) -> None:
    """With blank 0.1 V, full scale is (5 - 0.1) V * scale(gain); above it the reading sticks there."""
    blank = 0.1
    full_scale = (5.0 - blank) * SCALE[gain]
    c = (0.99 * full_scale, 1.01 * full_scale, 10 * full_scale, 0.5 * full_scale)
    parameters = {
        "noise_std": 0.0,
        **{f"gain[{i}]": gain for i in CHANNELS},
        **{f"blank_voltage[{i}]": blank for i in CHANNELS},
    }
    run = run_sensor(sensor, parameters, stop_time=0.5, c_initial=c)
    last = -1
    assert run.saturated[last].tolist() == [False, True, True, False]
    np.testing.assert_array_equal(run.voltage[last, 1:3], 5.0)
    # tolerance: half an ADC code in ppb at this gain
    half_code = SCALE[gain] * LSB_16 / 2 * (1 + 1e-9)
    np.testing.assert_allclose(run.c_meas[last], [c[0], full_scale, full_scale, c[3]], atol=half_code)


def test_adc_clipping_flags_saturation(sensor: Path) -> None:
    """An ADC range of +-4.096 V clips a 4.5 V output at the top code 32767."""
    run = run_sensor(
        sensor, {"noise_std": 0.0, "adc_range": 4.096}, stop_time=0.2, c_initial=(90.0, 50.0, 0, 0)
    )
    assert run.adc_code[-1, 0] == 2**15 - 1 and run.saturated[-1, 0]
    assert not run.saturated[-1, 1] and run.voltage[-1, 0] == pytest.approx(4.5, abs=1e-12)


@pytest.mark.parametrize(("gain", "bits", "scale_error"), [(1, 16, 0.0), (10, 16, 0.1), (100, 12, -0.05)])
def test_quantization_step(sensor: Path, gain: int, bits: int, scale_error: float) -> None:
    """Distinct readings differ by multiples of scale(gain) (1 + scale_error) adc_range / 2^(bits-1)."""
    step_ppb = SCALE[gain] * (1 + scale_error) * 6.144 / 2 ** (bits - 1)
    parameters = {
        "gain[1]": gain,
        "adc_bits": bits,
        "cal_scale_error[1]": scale_error,
        "noise_std": 3 * step_ppb / (1 + scale_error),
    }
    run = run_sensor(sensor, parameters, stop_time=30.0, c_initial=(0.4 * 5 * SCALE[gain], 0, 0, 0))
    levels = np.unique(run.c_meas[:, 0])
    assert len(levels) > 8
    gaps = np.diff(levels) / step_ppb
    # multiples of one code, to float rounding of the subtraction (1e-9 relative)
    np.testing.assert_allclose(gaps, np.round(gaps), atol=1e-6)
    assert np.round(gaps).min() == 1


def test_detection_limit_clamps_low_readings(sensor: Path) -> None:
    """Readings below 0.01 ppb (true 0.004 ppb, or pulled negative by a -1 ppb offset) read 0.01 ppb."""
    parameters = {
        "noise_std": 0.0,
        "gain[1]": 100,
        "gain[2]": 100,
        "gain[3]": 100,
        "cal_offset_error[3]": -1.0,
    }
    run = run_sensor(sensor, parameters, stop_time=0.3, c_initial=(0.004, 0.02, 0.5, 0.0))
    assert run.c_meas[-1, 0] == 0.01
    assert run.c_meas[-1, 1] == pytest.approx(0.02, abs=SCALE[100] * LSB_16)
    assert run.c_meas[-1, 2] == 0.01
    assert run.c_meas[-1, 3] == 0.01  # gain 10, 0 ppb: 0 V


@pytest.mark.parametrize(
    ("name", "value", "message"),
    [
        ("sample_period", 0.0, "parameter sample_period = 0 must be finite and positive"),
        ("response_time", -1.0, "parameter response_time = -1 must be finite and positive"),
        ("gain[3]", 5, "parameter gain[3] = 5 must be one of 1, 10, 100"),
        ("adc_bits", 7, "parameter adc_bits = 7 must be in [8, 24]"),
        ("adc_bits", 25, "parameter adc_bits = 25 must be in [8, 24]"),
        ("blank_voltage[2]", 5.0, "parameter blank_voltage[2] = 5 must be finite and in [0, 5)"),
    ],
)
def test_bad_parameters_are_refused(
    sensor: Path, capsys: pytest.CaptureFixture, name: str, value: float, message: str
) -> None:
    slave, refs = _instantiate(sensor)
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    _set(slave, refs, {name: value})
    with pytest.raises(FMICallException):
        slave.exitInitializationMode()
    assert message in capsys.readouterr().out
    slave.freeInstance()


# ------------------------------------------------------------- the equations from Python (ctypes)


def test_instrument_equations_from_python() -> None:
    assert doctest.testmod(instruments).failed == 0
    for gain in (1, 10, 100):
        assert instruments.scale(gain) == SCALE[gain]
        assert instruments.concentration_to_voltage(0.5 * 5 * SCALE[gain], gain, 0.2) == pytest.approx(2.7)
        assert instruments.concentration_to_voltage(1e6, gain, 0.2) == instruments.V_MAX
        assert instruments.concentration_to_voltage(-5.0, gain, 0.0) == 0.0
        assert instruments.voltage_to_concentration(2.7, gain, 0.2, 0.1, 0.5) == pytest.approx(
            SCALE[gain] * 1.1 * 2.5 + 0.5
        )
    assert instruments.adc_lsb(16, 6.144) == LSB_16
    assert instruments.adc_code(2.5, 16, 6.144) == 13333  # 2.5 V / 187.5 uV = 13333.3
    assert instruments.adc_code(-10.0, 16, 6.144) == -(2**15)
    assert instruments.code_to_voltage(13333, 16, 6.144) == 13333 * LSB_16
    with pytest.raises(ValueError, match="gain = 3 must be one of"):
        instruments.concentration_to_voltage(1.0, 3, 0.0)
    with pytest.raises(ValueError, match="adc_bits = 30 must be an integer in 8..24"):
        instruments.adc_code(1.0, 30, 6.144)
    draws = np.array([instruments.normal(1, 16, j) for j in range(20000)])
    # standard normal: mean within 4/sqrt(n) = 0.028, std within 3 %
    assert abs(draws.mean()) < 4 / np.sqrt(draws.size) and draws.std() == pytest.approx(1.0, rel=0.03)
