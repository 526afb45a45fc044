"""Hardware in the loop in a run: the HIL sensor component, real-time pacing, Case 1 on the emulated board.

The tests marked ``hil`` run the real firmware on simavr (install it with scripts/setup_hil.sh) in
10 s real-time runs of the paper's Case 1 with ``--set sensor=hil``; the others use a fake clock
or a tiny system and take well under a second.
"""

from __future__ import annotations

import doctest
import warnings
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import xarray as xr

from plumecosim.hil import component
from plumecosim.hil.component import HILSensor, parse_faults, reading_outputs, replay_outputs
from plumecosim.hil.emulator import EmulatedBoard, build, toolchain_missing
from plumecosim.hil.link import Sample
from plumecosim.hil.protocol import Measurement, status_saturated
from plumecosim.physics.instruments import concentration_to_voltage
from plumecosim.runtime import realtime
from plumecosim.runtime.components import FMIError, StepSource
from plumecosim.runtime.master import FixedStepMaster, MasterError
from plumecosim.runtime.realtime import (
    RealtimeOverrunError,
    RealtimePacer,
    RealtimeWarning,
    realtime_observer,
)
from plumecosim.runtime.system import apply_overrides, load_system

REPO = Path(__file__).resolve().parent.parent
CASE1 = REPO / "scenarios" / "paper_case1.toml"
STEP = 0.05  # Case 1's macro step, s
STOP = 10.0  # s of real time per HIL run
FAULTS = "corrupt:0:30:0.01;silence:3:2;drop:6.5:0.5"
FAULT_SEED = 123  # its 1 % draws corrupt the 14th and 18th lines: inside the run, before the silence


# -- parts that need no hardware -------------------------------------------------------------------


def test_fault_schedule_parses_and_rejects_bad_entries():
    schedule = parse_faults(FAULTS)
    assert [(f.kind, f.start, f.duration, f.fraction) for f in schedule] == [
        ("corrupt", 0.0, 30.0, 0.01),
        ("silence", 3.0, 2.0, 1.0),
        ("drop", 6.5, 0.5, 1.0),
    ]
    assert parse_faults("") == [] and parse_faults(" ; ") == []
    for bad in ("jam:0:1", "corrupt:0", "silence:a:1", "drop:1:0"):
        with pytest.raises(ValueError, match="[Ff]ault"):
            parse_faults(bad)


def test_docstring_examples_run():
    assert doctest.testmod(component).failed == 0 and doctest.testmod(realtime).failed == 0


def _sample(conc, gains=(10, 10, 10, 10), status=0, board_time=100.0) -> Sample:
    return Sample(
        Measurement(7, 700, tuple(conc), tuple(gains), status), board_time + 0.01, board_time, False
    )


def test_hold_logic_flags_stale_values_and_never_drops_them():
    sample = _sample([50.0, 12.5, 0.0, 99.9], gains=(10, 10, 100, 1), status=status_saturated(3))
    blank = [0.1, 0.0, 0.0, 0.0]
    states = []
    for age in (0.0, 0.3, 0.3001, 2.0, 2.0001, 1e6):
        out = reading_outputs(sample, 100.0 + age, 0.3, 2.0, blank)
        states.append(out["link_state"])
        assert out["stale"] == (out["link_state"] != 0)
        assert out["sample_age"] == pytest.approx(age, abs=1e-9)
        # the value is the last good one in every state, never NaN
        assert [out[f"c_meas[{i}]"] for i in range(1, 5)] == [50.0, 12.5, 0.0, 99.9]
    assert states == [0, 0, 1, 1, 2, 2]  # FRESH up to stale_after, HELD up to hold_for, then LOST
    # the voltage the board read: the inverse of its calibration c = 200 ppb/V * (V - blank) / gain
    assert out["voltage[1]"] == pytest.approx(0.1 + 50.0 * 10 / 200, abs=1e-12)
    assert out["voltage[4]"] == pytest.approx(99.9 / 200, abs=1e-12)
    assert [out[f"saturated[{i}]"] for i in range(1, 5)] == [False, False, False, True]
    assert [out[f"board_gain[{i}]"] for i in range(1, 5)] == [10, 10, 100, 1]


@pytest.mark.parametrize(
    "parameters, match",
    [
        ({"stale_after": 3.0}, "stale_after"),
        ({"gain[1]": 10}, "gain"),
        ({"blank_voltage[2]": 6.0}, r"blank_voltage\[2\]"),
        ({"faults": "corrupt:0"}, "faults"),
        ({"max_lead": 0.0}, "max_lead"),
    ],
)
def test_bad_parameters_fail_at_initialization_with_the_name(parameters, match):
    sensor = HILSensor("sensor")
    sensor.setup(0.0, 1.0, parameters)
    with pytest.raises(FMIError, match=match):
        sensor.enter_initialization()  # a Python component initializes on entering
    sensor.free()


class FakeClock:
    """A clock that advances only when the 'computation' or a sleep says so."""

    def __init__(self) -> None:
        self.now = 1000.0
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.now += seconds


def _fake_master(n_steps: int, step: float) -> SimpleNamespace:
    return SimpleNamespace(system=SimpleNamespace(n_steps=n_steps, step=step, start=5.0))


def test_pacer_keeps_absolute_deadlines_and_catches_up_after_an_overrun(tmp_path):
    clock = FakeClock()
    h, factor = 0.1, 2.0  # 0.05 s of wall time per step
    pacer = RealtimePacer(factor, "warn", out_dir=tmp_path, clock=clock, sleep=clock.sleep)
    master = _fake_master(6, h)
    compute = [0.01, 0.01, 0.12, 0.01, 0.01, 0.01]  # step 2 takes 2.4 steps' worth of wall time
    pacer.on_start(master)
    with pytest.warns(RealtimeWarning) as caught:
        for k, c in enumerate(compute):
            clock.now += c
            pacer.on_step(5.0 + (k + 1) * h, k + 1, master)
        pacer.on_end(master)
    w = 1000.0 + 0.05 * np.arange(7)  # absolute deadlines, exact: the fake clock has no jitter
    assert clock.now == pytest.approx(w[6], abs=1e-12)  # back on schedule: the run ends at its deadline
    np.testing.assert_allclose(pacer.margin, [0.04, 0.04, -0.07, -0.03, 0.01, 0.04], atol=1e-12)
    # step 3 started 0.07 s late, step 4 0.03 s late (no sleep in between), then on time again
    np.testing.assert_allclose(pacer.lateness, [0.0, 0.0, 0.0, 0.07, 0.03, 0.0], atol=1e-12)
    assert pacer.overruns == 2 and len(caught) == 2  # the first overrun, and the count at the end
    summary = pacer.summary()
    assert summary["overruns"] == 2 and summary["lateness_max_s"] == pytest.approx(0.07, abs=1e-12)
    table = np.loadtxt(tmp_path / "realtime.csv", delimiter=",", skiprows=1)
    assert table.shape == (6, 6) and list(table[:, 5]) == [0, 0, 1, 1, 0, 0]
    np.testing.assert_allclose(table[:, 1], 5.0 + h * np.arange(6), atol=1e-12)


def test_pacer_rejects_bad_settings():
    with pytest.raises(ValueError, match="factor"):
        realtime_observer(factor=0.0)
    with pytest.raises(ValueError, match="on_overrun"):
        realtime_observer(on_overrun="ignore")


class SlowStep(StepSource):
    """A StepSource whose third step takes 30 ms of wall time."""

    def do_step(self, t: float, h: float) -> None:
        if round(t / h) == 2:
            import time

            time.sleep(0.03)
        super().do_step(t, h)


def _tiny_system(tmp_path: Path):
    path = tmp_path / "tiny.toml"
    path.write_text(
        "[experiment]\nstop = 0.08\nstep = 0.01\n"
        '[components.src]\npython = "plumecosim.runtime.components:StepSource"\n'
    )
    return load_system(path)


def test_abort_on_overrun_stops_the_run_with_a_message_and_keeps_the_records(tmp_path):
    system = _tiny_system(tmp_path)
    pacer = realtime_observer(1.0, "abort", out_dir=tmp_path)
    result = FixedStepMaster(system, {"src": SlowStep("src")}, observers=[pacer]).run(tmp_path)
    assert result.status == "failed" and "overrun" in result.error and "step 2" in result.error
    assert len(result.time) == 4  # t0 and the three steps done; the recorder flushed them
    assert issubclass(RealtimeOverrunError, MasterError)  # what the master turns into a failed run
    assert (tmp_path / "realtime.csv").read_text().count("\n") == 1 + 3


def test_warn_on_overrun_finishes_the_run_paced(tmp_path):
    system = _tiny_system(tmp_path)
    pacer = realtime_observer(1.0, "warn")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = FixedStepMaster(system, {"src": SlowStep("src")}, observers=[pacer]).run()
    assert result.ok and len(result.time) == 9 and pacer.overruns >= 1
    assert any(issubclass(w.category, RealtimeWarning) for w in caught)
    # pacing: no step started before its deadline (sleep never returns early)
    assert pacer.lateness.min() >= -1e-6


# -- Case 1 with the HIL sensor on the emulated board, in real time ---------------------------------

hil = pytest.mark.hil


@pytest.fixture(scope="module")
def emulator_built() -> None:
    reason = toolchain_missing()
    if reason:
        pytest.skip(f"HIL toolchain missing ({reason}); run scripts/setup_hil.sh")
    build()


def _hil_run(out_dir: Path, extra: list[str]):
    system = apply_overrides(load_system(CASE1), ["sensor=hil", f"experiment.stop={STOP}"])
    system = apply_overrides(system, [f'sensor.log_file="{out_dir / "raw.jsonl"}"', *extra])
    pacer = realtime_observer(1.0, "warn", out_dir=out_dir)
    components = system.make_components()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RealtimeWarning)  # a loaded machine may overrun: recorded, not tested
        result = FixedStepMaster(system, components, observers=[pacer]).run(out_dir)
    return SimpleNamespace(result=result, pacer=pacer, sensor=components["sensor"], out=out_dir)


@pytest.fixture(scope="module")
def clean_run(fmus, emulator_built, tmp_path_factory):
    return _hil_run(tmp_path_factory.mktemp("hil_clean"), [])


@pytest.fixture(scope="module")
def fault_run(fmus, emulator_built, tmp_path_factory):
    return _hil_run(
        tmp_path_factory.mktemp("hil_faults"),
        [f'sensor.faults="{FAULTS}"', f"sensor.fault_seed={FAULT_SEED}"],
    )


@hil
def test_an_unpaced_run_with_the_board_fails_with_a_message(emulator_built, tmp_path):
    path = tmp_path / "board.toml"
    path.write_text(
        "[experiment]\nstop = 5.0\nstep = 0.05\n"
        '[components.sensor]\npython = "plumecosim.hil.component:HILSensor"\n'
    )
    result = FixedStepMaster(load_system(path)).run()  # no pacing: 5 s would take milliseconds
    assert result.status == "failed"
    assert "ahead of the wall clock" in result.error and "realtime_observer" in result.error
    assert result.time[-1] >= 0.5  # the lead cannot exceed max_lead = 0.5 s before 0.5 s of simulated time


@hil
def test_a_board_on_a_port_is_configured_and_read(emulator_built, tmp_path):
    """The real-board path (``port`` set): the emulator's pty stands in for /dev/ttyUSB0 here.

    The component sends the fixed gains and the blanks; this test drives the analog inputs as the
    water would. The reading is within 2.5 ADC steps (reading and blank each quantized, as in
    test_hil_link) plus 0.2 % (simavr's 1023/1024 scale) of the truth.
    """
    truth, blank = [25.0, 50.0, 75.0, 5.0], 0.1
    with EmulatedBoard() as board:
        board.set_voltages([concentration_to_voltage(c, 10, blank) for c in truth])
        path = tmp_path / "port.toml"
        parameters = ", ".join(
            [f'port = "{board.pty_path}"', "hold_for = 0.5"]
            + [f'"gain[{i}]" = 10, "blank_voltage[{i}]" = {blank}' for i in range(1, 5)]
        )
        path.write_text(
            "[experiment]\nstop = 1.0\nstep = 0.05\n"
            '[components.sensor]\npython = "plumecosim.hil.component:HILSensor"\n'
            f"parameters = {{ {parameters} }}\n"
        )
        assert HILSensor.needs_realtime
        result = FixedStepMaster(load_system(path), observers=[realtime_observer()]).run()
    assert result.ok, result.error
    meas, gains = _channels(result, "sensor.c_meas"), _channels(result, "sensor.board_gain")
    assert (gains == 10).all() and (_channels(result, "sensor.drive_voltage") == 0).all()
    for ch, c in enumerate(truth):
        np.testing.assert_allclose(meas[ch], c, atol=2.5 * 200 * 5 / 1024 / 10 + 0.002 * c)
    np.testing.assert_allclose(
        _channels(result, "sensor.voltage")[0], concentration_to_voltage(truth[0], 10, blank), atol=0.01
    )
    assert (result["sensor.link_state"] == 0).all()


def _channels(result, name: str) -> np.ndarray:
    return np.array([result[f"{name}[{i}]"] for i in range(1, 5)])


def _check_complete_and_finite(run) -> None:
    r = run.result
    n = round(STOP / STEP)
    assert r.status == "ok", r.error
    # one record per macro step, none lost, on the integer tick grid
    assert len(r.time) == n + 1 and r.steps == n
    np.testing.assert_allclose(r.time, STEP * np.arange(n + 1), rtol=0, atol=1e-9)
    c_meas = _channels(r, "sensor.c_meas")
    assert np.isfinite(c_meas).all()
    # what the controller received (its inputs are these connections) and what it made of them
    for name in ("controller.n_port_cmd", "controller.n_stbd_cmd", "controller.c_hat", "controller.grad_x"):
        assert np.isfinite(r[name]).all(), name
    # pacing: every step started no earlier than its wall-clock deadline, so 10 s took >= 10 s
    assert len(run.pacer.lateness) == n and run.pacer.lateness.min() >= -1e-6
    assert (run.out / "realtime.csv").read_text().count("\n") == n + 1


def _replay_matches(run) -> None:
    """The raw log in the results alone reproduces every board-derived output, exactly."""
    r = run.result
    dataset = xr.open_dataset(run.out / "sensor_raw_log.nc")
    log = run.out / "replayed.jsonl"
    log.write_text("".join(f"{entry}\n" for entry in dataset["entry"].values.tolist()))
    assert log.read_text() == (run.out / "raw.jsonl").read_text()
    blank = [r.parameters[f"sensor.blank_voltage[{i}]"] for i in range(1, 5)]
    replayed = replay_outputs(log, r["sensor.samples_received"], r["sensor.host_time"], 0.3, 2.0, blank)
    assert len(replayed) == 4 * 4 + 3
    for name, values in replayed.items():
        np.testing.assert_array_equal(values, r[f"sensor.{name}"], err_msg=name)


@pytest.mark.medium
@hil
def test_case1_runs_in_real_time_with_the_board_in_the_loop(clean_run):
    _check_complete_and_finite(clean_run)
    r = clean_run.result
    state = r["sensor.link_state"]
    assert (state == 0).all() and not r["sensor.stale"].any()  # a clean line: always fresh
    assert r["sensor.checksum_errors"][-1] == 0 and r["sensor.sequence_gaps"][-1] == 0
    assert r["sensor.samples_received"][-1] >= 10 * STOP - 2  # the board's 10 Hz
    # the board reads what the plume gives: each reading lies within the truth of the last 0.6 s
    # (query at the step's start, sample age <= 0.3 s, 100 ms conversion, one step of drive)
    # widened by 1.5 ADC steps (200 ppb/V * 5 V / 1024 / gain) and 0.2 % (simavr's 1023/1024 scale)
    truth, meas, gains = (
        _channels(r, "plume.c"),
        _channels(r, "sensor.c_meas"),
        _channels(r, "sensor.board_gain"),
    )
    lag = round(0.6 / STEP)
    checked = 0
    for k in range(len(r.time)):
        window = truth[:, max(0, k - lag) : k + 1]
        recent_gains = gains[:, max(0, k - lag) : k + 1]
        for ch in range(4):
            if (recent_gains[ch] != gains[ch, k]).any():
                continue  # a gain switch holds the value from before it (settling): not checked
            margin = 1.5 * 200 * 5 / 1024 / gains[ch, k] + 0.002 * window[ch].max()
            assert window[ch].min() - margin <= meas[ch, k] <= window[ch].max() + margin, (k, ch)
            checked += 1
    assert checked >= 0.9 * 4 * len(r.time)
    np.testing.assert_array_equal(r["sensor.current_u_meas"], r["plume.current_u"])  # no current meter
    _replay_matches(clean_run)


@pytest.mark.medium
@hil
def test_case1_with_line_faults_completes_flags_every_fault_and_replays(fault_run):
    _check_complete_and_finite(fault_run)
    r, injected = fault_run.result, fault_run.sensor.injected
    state, age, active = r["sensor.link_state"], r["sensor.sample_age"], r["sensor.faults_active"].astype(int)
    # corrupted frames: every one rejected and counted (none leaked into c_meas: replay below)
    checksum_errors = r["sensor.checksum_errors"][-1]
    assert 2 <= checksum_errors <= injected["corrupt"]
    assert r["sensor.sequence_gaps"][-1] >= checksum_errors  # each rejected line leaves a gap
    # the 2 s silence: flagged stale (held value, then lost) while it lasts, fresh again after
    silence = (active & 2) > 0
    assert injected["silence"] >= 15 and silence.sum() >= 35
    assert (state[silence] >= 1).sum() >= 25 and age[silence].max() >= 1.5
    held = silence & (state >= 1)
    c_meas = _channels(r, "sensor.c_meas")
    first = np.argmax(held)
    assert (c_meas[:, held] == c_meas[:, [first]]).all()  # the last good value, held, not NaN
    after = np.flatnonzero(silence)[-1] + round(0.5 / STEP)
    assert state[after] == 0
    # the disconnect: the line is lost, the link reconnects by itself, the results show both
    drop = (active & 4) > 0
    assert injected["drop"] == 1 and drop.any()
    assert r["sensor.connects"][0] == 1 and r["sensor.connects"][-1] == 2
    assert r["sensor.connection_errors"][-1] >= 1
    assert (state[np.flatnonzero(drop)[0] :][: round(1.0 / STEP)] >= 1).any()
    # every record that is not fresh says so
    assert (r["sensor.stale"] == (state != 0)).all()
    _replay_matches(fault_run)
