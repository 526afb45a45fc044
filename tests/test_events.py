"""Time-triggered events (``[[events]]``, :mod:`plumecosim.runtime.events`): each action on two Lag
FMUs whose values are known, input against output targets, ``until``, composition, Case 1's dead and
stuck fluorometers, the Python API, the file's errors, ``--set``, ``validate`` and the OSP export."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import netCDF4
import numpy as np
import pytest
from numpy.testing import assert_allclose

from plumecosim.paths import DEFAULT_SCENARIO
from plumecosim.runtime.events import Event
from plumecosim.runtime.master import FixedStepMaster
from plumecosim.runtime.ssp import scenario_json, write_osp, write_ssp
from plumecosim.runtime.system import (
    SystemFileError,
    apply_overrides,
    load_system,
    parse_events,
    validate_system,
    with_events,
)
from plumecosim.toolchain.build import FMUS_DIR, MODELS_DIR, build_model

H = 0.1


@pytest.fixture(scope="module")
def lag() -> Path:
    """Only the Lag FMU is needed for the small systems."""
    build_model(MODELS_DIR / "lag")
    return FMUS_DIR / "Lag.fmu"


def lags(tmp_path: Path, lag: Path, events: str, scheme: str = "gauss-seidel", name: str = "lags") -> Path:
    """``a`` (a lag from x0 = 1 with its input unconnected, so a.y = a.x = exp(-t) unless an event
    acts) feeding ``b``; ``events``: the file's [[events]] tables."""
    path = tmp_path / f"{name}.toml"
    path.write_text(f"""
connections = ["a.y -> b.u"]
[experiment]
stop = 1.0
step = {H}
scheme = "{scheme}"
[components.a]
fmu = "{lag}"
parameters = {{ T = 1.0, x0 = 1.0 }}
[components.b]
fmu = "{lag}"
parameters = {{ T = 0.5 }}
[record]
signals = ["a.*", "b.*"]
{events}
""")
    return path


def run(path: Path | object, out: Path | None = None):
    """The run in the master's C step, checked to equal its Python loop's bit for bit."""
    system = load_system(path) if isinstance(path, Path) else path
    result, python = FixedStepMaster(system), FixedStepMaster(system)
    python.native = False
    ours, theirs = result.run(out), python.run()
    assert ours.ok and theirs.ok, (ours.error, theirs.error)
    assert result.stepped_natively and not python.stepped_natively
    assert_same_bits(ours, theirs)
    return ours


def assert_same_bits(result, other) -> None:
    assert result.signals.dtype.names == other.signals.dtype.names
    np.testing.assert_array_equal(result.time, other.time)
    for name in result.signals.dtype.names:
        assert result[name].tobytes() == other[name].tobytes(), name


def event(time: float, target: str, action: str, **keys) -> str:
    items = [f"time = {time!r}", f'target = "{target}"', f'action = "{action}"']
    items += [f"{k} = {str(v).lower() if isinstance(v, bool) else repr(v)}" for k, v in keys.items()]
    return "[[events]]\n" + "\n".join(items) + "\n"


TICKS = np.arange(11)


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize(
    "action, keys, expected",
    [
        # f(k, x): the output a.y at tick k from its own value x = a.x (the event from tick 3)
        ("value", {"value": 5.0, "until": 0.6}, lambda k, x, x3: np.where((k >= 3) & (k < 6), 5.0, x)),
        ("hold", {}, lambda k, x, x3: np.where(k >= 3, x3, x)),
        (
            "offset",
            {"value": 0.5, "rate": 2.0},
            lambda k, x, x3: np.where(k >= 3, x + 0.5 + 2.0 * (k - 3) * H, x),
        ),
        ("scale", {"value": 3.0}, lambda k, x, x3: np.where(k >= 3, 3.0 * x, x)),
        # on for the first 0.2 s of every 0.4 s from 0.3 s: ticks 3, 4, 7, 8
        (
            "intermittent",
            {"value": -1.0, "period": 0.4, "duty": 0.5},
            lambda k, x, x3: np.where(np.isin(k, [3, 4, 7, 8]), -1.0, x),
        ),
    ],
)
def test_each_action_overrides_an_output_everywhere_it_is_seen(tmp_path, lag, scheme, action, keys, expected):
    result = run(lags(tmp_path, lag, event(0.3, "a.y", action, **keys), scheme))
    x = result["a.x"]  # a's own state: an output override does not reach into the FMU
    assert_allclose(x, np.exp(-result.time), rtol=1e-12)  # the lag's exact zero-order-hold step
    want = expected(TICKS, x, x[3])
    # the recorder sees the override (bits: the same arithmetic on the same values)
    np.testing.assert_array_equal(result["a.y"], want)
    # and so does the connection a.y -> b.u: b's input recorded after its step from t_k is a.y at
    # t_{k+1} under Gauss-Seidel (a steps first), at t_k under Jacobi (the one-step delay)
    received = result["b.u"][1:]
    np.testing.assert_array_equal(received, want[1:] if scheme == "gauss-seidel" else want[:-1])
    in_effect = want != x if action != "scale" else TICKS >= 3
    if action == "value":
        in_effect = (TICKS >= 3) & (TICKS < 6)
    if action in ("hold", "offset"):
        in_effect = TICKS >= 3
    np.testing.assert_array_equal(result["events.active_1"], in_effect.astype(float))


def test_an_input_target_changes_what_the_component_receives_from_that_time(tmp_path, lag):
    # a.u is unconnected (its start value 0): from 0.3 s a's steps receive 2.0, until 0.7 s
    result = run(lags(tmp_path, lag, event(0.3, "a.u", "value", value=2.0, until=0.7)))
    # recorded after the step: the step from 0.3 s shows at 0.4 s, the step from 0.6 s (the last) at 0.7 s
    np.testing.assert_array_equal(result["a.u"], np.where((TICKS >= 4) & (TICKS <= 7), 2.0, 0.0))
    x, t = result["a.x"], result.time
    exact = np.where(t <= 0.3, np.exp(-t), 2 + (np.exp(-0.3) - 2) * np.exp(-(t - 0.3)))
    exact = np.where(t > 0.7, exact[7] * np.exp(-(t - 0.7)), exact)
    assert_allclose(x, exact, rtol=1e-12)  # the lag's exact ZOH answer to the overridden input
    np.testing.assert_array_equal(result["events.active_1"], ((TICKS >= 3) & (TICKS < 7)).astype(float))


def test_an_input_target_does_not_change_the_output_that_feeds_it(tmp_path, lag):
    """Dead input b.u = 0 from 0.3 s: b no longer sees a, but a.y itself (recorded) is untouched;
    the output target a.y = 0 changes both."""
    on_input = run(lags(tmp_path, lag, event(0.3, "b.u", "value", value=0.0), name="input"))
    on_output = run(lags(tmp_path, lag, event(0.3, "a.y", "value", value=0.0), name="output"))
    assert_allclose(on_input["a.y"], np.exp(-on_input.time), rtol=1e-12)
    np.testing.assert_array_equal(on_input["b.u"][4:], 0.0)  # the steps from 0.3 s on
    np.testing.assert_array_equal(on_input["b.u"][:4], on_input["a.y"][:4])  # Gauss-Seidel: a first
    np.testing.assert_array_equal(on_output["a.y"][3:], 0.0)
    np.testing.assert_array_equal(on_output["b.u"][3:], 0.0)  # b's step from 0.2 s already sees a.y(0.3)


def test_events_on_one_target_compose_in_file_order(tmp_path, lag):
    first = run(
        lags(tmp_path, lag, event(0.3, "a.y", "scale", value=2.0) + event(0.5, "a.y", "offset", value=1.0))
    )
    second = run(
        lags(
            tmp_path,
            lag,
            event(0.5, "a.y", "offset", value=1.0) + event(0.3, "a.y", "scale", value=2.0),
            name="b",
        )
    )
    x = first["a.x"]
    np.testing.assert_array_equal(
        first["a.y"], np.where(TICKS >= 5, 2 * x + 1, np.where(TICKS >= 3, 2 * x, x))
    )
    np.testing.assert_array_equal(
        second["a.y"], np.where(TICKS >= 5, 2 * (x + 1), np.where(TICKS >= 3, 2 * x, x))
    )


def test_a_hold_after_an_offset_freezes_the_offset_value(tmp_path, lag):
    result = run(lags(tmp_path, lag, event(0.2, "a.y", "offset", value=1.0) + event(0.4, "a.y", "hold")))
    x = result["a.x"]
    np.testing.assert_array_equal(
        result["a.y"], np.where(TICKS >= 4, x[4] + 1, np.where(TICKS >= 2, x + 1, x))
    )


def test_an_event_at_the_start_acts_in_the_initial_exchange(tmp_path, lag):
    result = run(lags(tmp_path, lag, event(0.0, "a.y", "value", value=4.0)))
    np.testing.assert_array_equal(result["a.y"], 4.0)
    np.testing.assert_array_equal(result["b.u"], 4.0)  # set in Initialization Mode too


def test_results_say_when_each_event_was_in_effect(tmp_path, lag):
    path = lags(tmp_path, lag, event(0.3, "a.y", "value", value=5.0, until=0.6) + event(0.5, "b.u", "hold"))
    result = run(path, tmp_path / "out")
    with netCDF4.Dataset(result.netcdf_path) as nc:
        assert json.loads(nc.events) == [
            {"time": 0.3, "target": "a.y", "action": "value", "value": 5.0, "until": 0.6},
            {"time": 0.5, "target": "b.u", "action": "hold"},
        ]
        flag = nc["events_active_1"]
        assert (flag.event_time, flag.event_until, flag.event_target, flag.event_action) == (
            0.3,
            0.6,
            "a.y",
            "value",
        )
        assert "a.y: value 5 from 0.3 s to 0.6 s" in flag.long_name
        np.testing.assert_array_equal(flag[:], ((TICKS >= 3) & (TICKS < 6)).astype(float))
        np.testing.assert_array_equal(nc["events_active_2"][:], (TICKS >= 5).astype(float))
        assert "[[events]]" in nc.system_file


def test_a_system_without_events_records_no_flags(tmp_path, lag):
    path = lags(tmp_path, lag, "")
    master = FixedStepMaster(load_system(path))
    result = master.run(tmp_path / "out")
    assert master.stepped_natively and not any(n.startswith("events.") for n in result.signals.dtype.names)
    with netCDF4.Dataset(result.netcdf_path) as nc:
        assert "events" not in nc.ncattrs()


# --- Case 1: fluorometer faults -----------------------------------------------------------------------


def case1(tmp_path: Path, scheme: str, stop: float = 32.0):
    text = DEFAULT_SCENARIO.read_text().replace('"../fmus/', f'"{DEFAULT_SCENARIO.parent.parent / "fmus"}/')
    path = tmp_path / "case1.toml"
    path.write_text(text)
    return apply_overrides(load_system(path), [f"experiment.stop={stop}", f'experiment.scheme="{scheme}"'])


@pytest.fixture(scope="module")
def case1_runs(fmus, tmp_path_factory):
    """Case 1 to 32 s under both schemes: event-free (the C step), a dead fluorometer 2 and a stuck 3
    on the sensor's outputs from 30 s, and the same on the controller's inputs."""
    tmp = tmp_path_factory.mktemp("case1")
    faults = [
        {"time": 30.0, "target": "sensor.c_meas[2]", "action": "value", "value": 0.0},
        {"time": 30.0, "target": "sensor.c_meas[3]", "action": "hold"},
    ]
    runs = {}
    for scheme in ("gauss-seidel", "jacobi"):
        system = case1(tmp, scheme)
        master = FixedStepMaster(system)
        runs[scheme, "none"] = master.run()
        assert master.stepped_natively
        on_inputs = [dict(f, target=f["target"].replace("sensor", "controller")) for f in faults]
        for kind, events in (("output", faults), ("input", on_inputs)):
            faulty = with_events(system, events)
            native, python = FixedStepMaster(faulty), FixedStepMaster(faulty)
            python.native = False
            runs[scheme, kind], runs[scheme, kind, "python"] = native.run(), python.run()
            assert native.stepped_natively and not python.stepped_natively
    assert all(r.ok for r in runs.values()), [r.error for r in runs.values()]
    return runs


@pytest.mark.parametrize("kind", ["output", "input"])
@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_case1_faults_in_the_c_step_equal_the_python_loop_bit_for_bit(case1_runs, scheme, kind):
    assert_same_bits(case1_runs[scheme, kind], case1_runs[scheme, kind, "python"])


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_case1_dead_and_stuck_sensor_outputs_from_30_s(case1_runs, scheme):
    clean, faulty = case1_runs[scheme, "none"], case1_runs[scheme, "output"]
    t = faulty.time
    before, after = t < 30 - 1e-9, t > 30 - 1e-9
    for name in clean.signals.dtype.names:  # nothing changes before 30 s
        np.testing.assert_array_equal(faulty[name][before], clean[name][before], err_msg=name)
    dead, stuck = faulty["sensor.c_meas[2]"], faulty["sensor.c_meas[3]"]
    np.testing.assert_array_equal(dead[after], 0.0)
    assert np.all(clean["sensor.c_meas[2]"][after] > 10)  # it would have read the plume
    np.testing.assert_array_equal(stuck[after], clean["sensor.c_meas[3]"][t == 30.0][0])  # frozen at 30 s
    assert np.ptp(clean["sensor.c_meas[3]"][after]) > 1  # which the clean run does not
    # the controller receives it: under Gauss-Seidel (sensor before controller) its input recorded at
    # 30 s (the step from 29.95 s, which reads the sensor's value at 30 s); under Jacobi one step later
    first = 30.0 if scheme == "gauss-seidel" else 30.05
    received = faulty["controller.c_meas[2]"]
    np.testing.assert_array_equal(received[t > first - 1e-9], 0.0)
    assert np.all(received[t < first - 1e-9] != 0.0)
    np.testing.assert_array_equal(faulty["controller.c_meas[3]"][t > first - 1e-9], stuck[after][0])
    for flag in ("events.active_1", "events.active_2"):
        np.testing.assert_array_equal(faulty[flag], after.astype(float))
    assert not np.array_equal(faulty["usv.x"][-1], clean["usv.x"][-1])  # and steers differently


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_case1_dead_and_stuck_controller_inputs_from_30_s(case1_runs, scheme):
    clean, faulty = case1_runs[scheme, "none"], case1_runs[scheme, "input"]
    t = faulty.time
    before = t < 30 + 1e-9  # the controller's steps before 30 s, recorded up to 30 s, are clean
    for name in clean.signals.dtype.names:
        np.testing.assert_array_equal(faulty[name][before], clean[name][before], err_msg=name)
    from_30 = t > 30.05 - 1e-9  # its step from 30 s, recorded at 30.05 s, on
    np.testing.assert_array_equal(faulty["controller.c_meas[2]"][from_30], 0.0)
    held = faulty["controller.c_meas[3]"][from_30]
    np.testing.assert_array_equal(held, held[0])
    # the sensor itself is untouched until the vessel moves differently
    np.testing.assert_array_equal(
        faulty["sensor.c_meas[2]"][t <= 30.05], clean["sensor.c_meas[2]"][t <= 30.05]
    )


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_case1_with_an_identity_event_equals_the_c_step_bit_for_bit(fmus, tmp_path, case1_runs, scheme):
    """Events that change nothing give the event-free run's bits, in the C step and the Python loop
    (a scale by 1 on every fluorometer reading, and a value at the stop time on the controller's
    input, which no step reads)."""
    system = with_events(
        case1(tmp_path, scheme),
        [
            Event(0.0, "sensor.c_meas", "scale", value=1.0),
            Event(32.0, "controller.c_meas[1]", "value", value=-7.0),
        ],
    )
    result = FixedStepMaster(system).run()
    python = FixedStepMaster(system)
    python.native = False
    assert_same_bits(result, python.run())
    clean = case1_runs[scheme, "none"]
    for name in clean.signals.dtype.names:
        assert result[name].tobytes() == clean[name].tobytes(), name
    np.testing.assert_array_equal(result["events.active_1"], 1.0)
    np.testing.assert_array_equal(result["events.active_2"][-1], 1.0)


# --- the Python API ----------------------------------------------------------------------------------


def test_with_events_is_pure_and_survives_overrides(tmp_path, lag):
    system = load_system(lags(tmp_path, lag, ""))
    faulty = with_events(
        system, [Event(0.3, "a.y", "value", value=5.0), {"time": 0.5, "target": "b.u", "action": "hold"}]
    )
    assert system.events == () and "events" not in system.data
    faulty.components["a"].parameters["T"] = 9.0  # the copy's own tables
    assert system.components["a"].parameters["T"] == 1.0
    assert faulty.events == (Event(0.3, "a.y", "value", value=5.0), Event(0.5, "b.u", "hold"))
    assert "[[events]]" in faulty.text and "[[events]]" not in system.text
    added = faulty.text.split("# events added by with_events\n")[1]
    assert tomllib.loads(added)["events"] == [e.as_dict() for e in faulty.events]  # a file's tables
    for overrides in (["experiment.scheme=jacobi"], ["a.T=2.0"], ["experiment.stop=0.8"]):
        assert apply_overrides(faulty, overrides).events == faulty.events
    more = with_events(faulty, [Event(0.1, "a.u", "offset", rate=1.0)])
    assert [e.time for e in more.events] == [0.3, 0.5, 0.1]
    assert "event 1: a.y: value 5 from 0.3 s to the end" in validate_system(faulty)


def test_an_override_that_would_drop_an_event_is_an_error(tmp_path, lag):
    system = load_system(lags(tmp_path, lag, event(0.9, "a.y", "value", value=5.0)))
    with pytest.raises(SystemFileError) as error:
        apply_overrides(system, ["experiment.stop=0.5"])
    assert str(error.value) == (
        f"{system.path}: events[1].time: 0.9 is after stop = 0.5; expected a time within [0.0, 0.5] "
        "(after --set experiment.stop=0.5)"
    )
    with pytest.raises(SystemFileError, match=r"events\[1\]\.time: 0\.9 is not on the macro-step grid"):
        apply_overrides(system, ["experiment.step=0.2"])
    with pytest.raises(SystemFileError, match="unknown component 'events'"):
        apply_overrides(system, ["events.time=0.1"])


def test_parse_events_gives_the_file_s_messages(tmp_path, lag):
    path = lags(tmp_path, lag, event(0.3, "a.yy", "value", value=5.0))
    with pytest.raises(SystemFileError) as from_file:
        load_system(path)
    system = load_system(lags(tmp_path, lag, "", name="clean"))
    with pytest.raises(SystemFileError) as from_dicts:
        parse_events(
            system, [{"time": 0.3, "target": "a.yy", "action": "value", "value": 5.0}], source="sampler"
        )
    assert str(from_file.value) == f"{path}: events[1].target: " + str(from_dicts.value).split(": ", 2)[2]
    assert str(from_dicts.value).startswith("sampler: events[1].target: 'a.yy'")
    assert parse_events(system, [{"time": 0.3, "target": "a.y", "action": "hold"}]) == (
        Event(0.3, "a.y", "hold"),
    )


@pytest.mark.parametrize(
    "table, message",
    [
        (event(0.3, "a.yy", "value", value=1.0), "component 'a' has no variable 'yy' (did you mean 'y'?)"),
        (event(0.3, "aa.y", "value", value=1.0), "unknown component 'aa' (did you mean 'a'?)"),
        (
            event(0.3, "a.T", "value", value=1.0),
            "'a.T' is a parameter; only inputs and outputs can be overridden",
        ),
        (event(0.3, "a.x", "value", value=1.0), "'a.x' has causality local; only inputs and outputs"),
        (event(0.3, "ay", "value", value=1.0), "'ay' is malformed; expected \"component.variable\""),
        (event(0.33, "a.y", "value", value=1.0), "events[1].time: 0.33 is not on the macro-step grid"),
        (event(1.1, "a.y", "value", value=1.0), "events[1].time: 1.1 is after stop = 1.0"),
        (event(-0.1, "a.y", "value", value=1.0), "events[1].time: -0.1 is not on the macro-step grid"),
        (event(0.3, "a.y", "value", value=1.0, until=0.3), "events[1].until: 0.3 is not after time = 0.3"),
        (event(0.3, "a.y", "hld"), "events[1].action: 'hld' is unknown (did you mean 'hold'?)"),
        (
            event(0.3, "a.y", "value", value=1.0, untill=0.5),
            "events[1].untill: unknown key (did you mean 'until'?)",
        ),
        (event(0.3, "a.y", "value", value=1.0, rate=1.0), "events[1].rate: is not used by action 'value'"),
        (event(0.3, "a.y", "scale"), "events[1]: action 'scale' needs value"),
        (event(0.3, "a.y", "offset"), "action 'offset' needs value (a bias) and/or rate"),
        (event(0.3, "a.y", "value", value=True), "events[1].value: True is not a finite number"),
        (
            event(0.3, "a.y", "intermittent", value=0.0, period=0.25, duty=0.5),
            "events[1].period: 0.25 is not allowed",
        ),
        (
            event(0.3, "a.y", "intermittent", value=0.0, period=0.4, duty=1.5),
            "events[1].duty: 1.5 is not allowed",
        ),
        ("[[events]]\ntime = 0.3\n", "events[1]: no target; expected time, target and action"),
        ("events = 3\n", "events: 3 is not a list of tables"),
    ],
)
def test_bad_events_in_a_file_are_one_line_errors(tmp_path, lag, table, message):
    if table.startswith("events = "):  # a top-level key: before the tables
        path = lags(tmp_path, lag, "")
        path.write_text(table + path.read_text())
    else:
        path = lags(tmp_path, lag, table)
    with pytest.raises(SystemFileError) as error:
        load_system(path)
    text = str(error.value)
    assert "\n" not in text and text.startswith(f"{path}: events") and message in text, text


def test_a_component_named_events_is_refused_with_events(tmp_path, lag):
    path = lags(tmp_path, lag, event(0.3, "a.y", "hold"))
    path.write_text(
        path.read_text()
        .replace("[components.b]", "[components.events]")
        .replace("b.u", "events.u")
        .replace('"b.*"', '"events.*"')
    )
    with pytest.raises(SystemFileError, match=r"components\.events: the name 'events' is taken"):
        load_system(path)


def test_validate_checks_events(tmp_path, lag):
    path = lags(tmp_path, lag, event(0.3, "a.yy", "value", value=1.0))
    done = subprocess.run(
        [sys.executable, "-m", "plumecosim", "validate", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        f"plumecosim: error: {path}: events[1].target: 'a.yy': component 'a' has no variable 'yy' "
        "(did you mean 'y'?); expected an input or an output of it"
    ]
    path = lags(tmp_path, lag, event(0.3, "a.T", "value", value=1.0))
    done = subprocess.run(
        [sys.executable, "-m", "plumecosim", "validate", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2 and "only inputs and outputs can be overridden" in done.stderr


# --- export --------------------------------------------------------------------------------------------


def test_the_osp_export_writes_the_events_as_a_libcosim_scenario(tmp_path, lag):
    path = lags(
        tmp_path,
        lag,
        event(0.3, "a.y", "value", value=5.0, until=0.6)
        + event(0.2, "b.u", "offset", value=0.5)
        + event(0.1, "a.u", "intermittent", value=1.0, period=0.4, duty=0.5, until=0.9),
    )
    write_osp(load_system(path), tmp_path / "osp")
    scenario = json.loads((tmp_path / "osp" / "scenario.json").read_text())
    assert scenario["end"] == 1.0
    # inputs at their times; the output a.y one step earlier (libcosim shows it after the step)
    assert scenario["events"] == [
        {"time": 0.1, "model": "a", "variable": "u", "action": "override", "value": 1.0},
        {"time": 0.2, "model": "a", "variable": "y", "action": "override", "value": 5.0},
        {"time": 0.2, "model": "b", "variable": "u", "action": "bias", "value": 0.5},
        {"time": 0.3, "model": "a", "variable": "u", "action": "reset"},
        {"time": 0.5, "model": "a", "variable": "y", "action": "reset"},
        {"time": 0.5, "model": "a", "variable": "u", "action": "override", "value": 1.0},
        {"time": 0.7, "model": "a", "variable": "u", "action": "reset"},
        {"time": 0.9, "model": "a", "variable": "u", "action": "reset"},
    ]
    assert scenario_json(load_system(lags(tmp_path, lag, "", name="clean"))) is None


@pytest.mark.parametrize(
    "table, message",
    [
        (event(0.3, "a.y", "hold"), "is a hold"),
        (event(0.3, "a.y", "scale", value=2.0), "is a scale"),
        (event(0.3, "a.y", "offset", value=1.0, rate=0.1), "is an offset with a rate"),
        (
            event(0.3, "a.y", "value", value=1.0) + event(0.5, "a.y", "offset", value=1.0),
            "a.y has another event",
        ),
        (event(0.0, "a.y", "value", value=1.0), "overrides an output at the start"),
    ],
)
def test_the_export_refuses_events_libcosim_cannot_express(tmp_path, lag, table, message):
    path = lags(tmp_path, lag, table)
    with pytest.raises(SystemFileError, match=message):
        write_osp(load_system(path), tmp_path / "osp")
    assert not (tmp_path / "osp").exists()
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "plumecosim",
            "export",
            str(path),
            "--osp",
            str(tmp_path / "o"),
            "--ssp",
            str(tmp_path / "x.ssp"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2 and message in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.ssp").exists()  # refused before anything is written


def test_the_ssp_export_says_it_leaves_the_events_out(tmp_path, lag):
    path = lags(tmp_path, lag, event(0.3, "a.y", "value", value=5.0))
    with pytest.raises(SystemFileError, match=r"events: SSP 1\.0 cannot hold the 1 \[\[events\]\]"):
        write_ssp(load_system(path), tmp_path / "x.ssp")
    done = subprocess.run(
        [sys.executable, "-m", "plumecosim", "export", str(path), "--ssp", str(tmp_path / "x.ssp")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert "the SSP archive leaves out the 1 [[events]]" in done.stderr and (tmp_path / "x.ssp").is_file()


def test_a_base_file_s_events_are_replaced_by_the_including_file_s(tmp_path, lag):
    base = lags(tmp_path, lag, event(0.3, "a.y", "hold"), name="base")
    (tmp_path / "keeps.toml").write_text('base = "base.toml"\n[experiment]\nstop = 0.8\n')
    (tmp_path / "replaces.toml").write_text(f'base = "base.toml"\n{event(0.5, "b.u", "value", value=1.0)}')
    assert load_system(tmp_path / "keeps.toml").events == load_system(base).events
    assert load_system(tmp_path / "replaces.toml").events == (Event(0.5, "b.u", "value", value=1.0),)


def test_an_array_target_holds_each_element_at_its_own_value(fmus, tmp_path, case1_runs):
    result = FixedStepMaster(
        with_events(case1(tmp_path, "gauss-seidel"), [Event(30.0, "sensor.c_meas", "hold")])
    ).run()
    assert result.ok, result.error
    after = result.time > 30 - 1e-9
    clean = case1_runs["gauss-seidel", "none"]
    at_30 = [clean[f"sensor.c_meas[{i}]"][clean.time == 30.0][0] for i in range(1, 5)]
    assert len(set(at_30)) == 4  # four different readings
    for i, value in enumerate(at_30, 1):
        np.testing.assert_array_equal(result[f"sensor.c_meas[{i}]"][after], value)


@pytest.mark.parametrize("native", [True, False], ids=["C step", "Python loop"])
def test_a_run_ended_early_keeps_its_overridden_records(tmp_path, counter_system, native):
    """The Counter ends the run at 0.55 s (fmi2Terminated): every row so far is kept, the output
    override in it to the last, and results.nc has the flag's rows too."""
    path = counter_system()
    path.write_text(path.read_text() + event(0.2, "c.elapsed", "offset", value=100.0))
    master = FixedStepMaster(load_system(path))
    master.native = native
    result = master.run(tmp_path / "out")
    assert result.status == "terminated" and master.stepped_natively == native
    assert_allclose(result.time, [0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.55], atol=1e-12)
    assert_allclose(result["c.elapsed"], [0, 0.1, 100.2, 100.3, 100.4, 100.5, 100.55], atol=1e-9)
    np.testing.assert_array_equal(result["events.active_1"], [0, 0, 1, 1, 1, 1, 1])
    with netCDF4.Dataset(result.netcdf_path) as nc:
        np.testing.assert_array_equal(nc["events_active_1"][:], [0, 0, 1, 1, 1, 1, 1])
        assert_allclose(nc["c_elapsed"][:], result["c.elapsed"], atol=0)


def test_the_documented_misspelled_target_error(fmus, tmp_path):
    system = case1(tmp_path, "gauss-seidel")
    with pytest.raises(SystemFileError) as error:
        with_events(system, [{"time": 30.0, "target": "sensor.c_mes[2]", "action": "value", "value": 0.0}])
    assert str(error.value) == (
        f"{system.path}: events[1].target: 'sensor.c_mes[2]': component 'sensor' has no variable "
        "'c_mes[2]' (did you mean 'c_meas[2]'?); expected an input or an output of it"
    )


RUNNER = Path(__file__).parent / "systems" / "run_libcosim.py"


def libcosim(osp: Path, system, signals: list[str]) -> dict:
    """``signals`` of the exported ``osp`` structure run in libcosim with its scenario (a subprocess:
    libcosim can segfault)."""
    pytest.importorskip("libcosimpy")
    command = [sys.executable, str(RUNNER), "osp", str(osp), str(system.n_steps), repr(system.step)]
    command += ["--scenario", str(osp.parent / "scenario.json"), *signals]
    done = subprocess.run(command, capture_output=True, text=True, timeout=300, cwd=osp.parent)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout)["signals"]


def test_libcosim_runs_the_exported_scenario_as_plumecosim_jacobi(tmp_path, lag):
    """Output and input overrides, a bias and an intermittent input, with until: libcosim's run of the
    exported OSP structure and scenario equals our Jacobi run (1e-12: the same FMU and values; only
    libcosim's nanosecond clock differs)."""
    path = lags(
        tmp_path,
        lag,
        event(0.3, "a.y", "value", value=5.0, until=0.6)
        + event(0.2, "b.y", "offset", value=0.5)
        + event(0.1, "b.u", "intermittent", value=1.0, period=0.4, duty=0.5)
        + event(0.4, "a.u", "value", value=-2.0, until=0.8),
        scheme="jacobi",
    )
    path.write_text(path.read_text().replace('"a.y -> b.u"]', '"a.y -> b.u", "b.y -> a.u"]'))
    system = load_system(path)
    ours = run(system)
    signals = ["a.y", "a.u", "a.x", "b.u", "b.y", "b.x"]
    theirs = libcosim(write_osp(system, tmp_path / "osp"), system, signals)
    for signal in signals:
        assert_allclose(theirs[signal], ours[signal], rtol=0, atol=1e-12, err_msg=signal)
    assert not np.allclose(ours["a.x"], np.exp(-ours.time))  # the events did change the run


def test_libcosim_runs_case1_with_a_dead_and_a_biased_fluorometer_as_plumecosim(fmus, tmp_path):
    """Case 1 to 32 s, Jacobi, fluorometer 2 dead from 30 s (the sensor's output) and the controller
    reading fluorometer 3 with a 5 ppb bias from 30 s: libcosim's path equals ours to 1e-9 m."""
    system = with_events(
        case1(tmp_path, "jacobi"),
        [
            Event(30.0, "sensor.c_meas[2]", "value", value=0.0),
            Event(30.0, "controller.c_meas[3]", "offset", value=5.0),
        ],
    )
    ours = run(system)
    signals = ["usv.x", "usv.y", "controller.c_meas[2]", "controller.c_meas[3]"]
    theirs = libcosim(write_osp(system, tmp_path / "osp"), system, signals)
    for signal in signals:
        assert_allclose(theirs[signal], ours[signal], rtol=0, atol=1e-9, err_msg=signal)
    np.testing.assert_array_equal(ours["controller.c_meas[2]"][ours.time > 30.05 - 1e-9], 0.0)


def test_the_shipped_sensor_faults_scenario(fmus):
    """scenarios/sensor_faults_case1.toml: Case 1 with a dead (30 s), a drifting (40 s) and an
    intermittent (45-55 s) fluorometer, as its comment says."""
    from plumecosim.paths import SCENARIOS_DIR

    system = load_system(SCENARIOS_DIR / "sensor_faults_case1.toml")
    assert [(e.time, e.target, e.action) for e in system.events] == [
        (30.0, "sensor.c_meas[2]", "value"),
        (40.0, "sensor.c_meas[3]", "offset"),
        (45.0, "sensor.c_meas[4]", "intermittent"),
    ]
    result = run(system)
    t, c = result.time, {i: result[f"sensor.c_meas[{i}]"] for i in (2, 3, 4)}
    np.testing.assert_array_equal(c[2][t > 30 - 1e-9], 0.0)
    dropped = (t > 45 - 1e-9) & (t < 55 - 1e-9) & (np.round(t / 0.05) % 20 < 4)
    np.testing.assert_array_equal(c[4][dropped], 0.0)
    assert np.all(c[4][(t > 45) & ~dropped] > 10)
    np.testing.assert_array_equal(result["events.active_3"], dropped.astype(float))
    assert result["events.active_2"][t > 40 - 1e-9].min() == 1.0


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_a_decimated_component_s_held_output_drifts_once(tmp_path, lag, scheme):
    """b steps every 2 base steps (its output held in between); an offset with a rate on b.y moves at
    every base step from b's own held value, never adding itself twice."""
    path = lags(tmp_path, lag, event(0.2, "b.y", "offset", value=1.0, rate=5.0), scheme)
    path.write_text(
        path.read_text().replace("parameters = { T = 0.5 }", "parameters = { T = 0.5 }\ndecimation = 2")
    )
    result = run(path)  # the C step and the Python loop alike
    own = result["b.x"]  # gain 1: b.y's own value, read at b's steps and held
    k = TICKS
    np.testing.assert_array_equal(result["b.y"], np.where(k >= 2, own + 1.0 + 5.0 * (k - 2) * H, own))
    assert np.array_equal(own[3], own[2]) and np.array_equal(own[5], own[4])  # held between b's steps
    assert result["b.y"][3] > result["b.y"][2]  # but the drift goes on


def test_events_on_a_python_component_s_output(tmp_path, lag):
    """A Python component (StepSource) has no C step: the Python loop applies the event."""
    path = tmp_path / "src.toml"
    path.write_text(f"""
connections = ["src.y -> lag.u"]
[experiment]
stop = 1.0
step = {H}
[components.src]
python = "plumecosim.runtime.components:StepSource"
parameters = {{ initial = 0.0, final = 2.0, step_time = 0.0 }}
[components.lag]
fmu = "{lag}"
parameters = {{ T = 0.4 }}
{event(0.5, "src.y", "scale", value=0.5)}
""")
    master = FixedStepMaster(load_system(path))
    result = master.run()
    assert result.ok and not master.stepped_natively
    np.testing.assert_array_equal(result["src.y"], np.where(TICKS >= 5, 1.0, 2.0))
    np.testing.assert_array_equal(result["lag.u"][1:], np.where(TICKS >= 5, 1.0, 2.0)[1:])


def test_an_unconnected_input_s_base_value_is_its_start_value(tmp_path, lag):
    path = lags(tmp_path, lag, event(0.3, "a.u", "offset", value=1.0))
    path.write_text(path.read_text().replace("{ T = 1.0, x0 = 1.0 }", "{ T = 1.0, x0 = 1.0, u = 0.5 }"))
    result = run(path)
    np.testing.assert_array_equal(result["a.u"], np.where(TICKS >= 4, 1.5, 0.5))  # the start value 0.5, + 1


def test_a_hold_from_the_start_freezes_the_first_value_after_the_initialization(tmp_path, lag):
    output = run(lags(tmp_path, lag, event(0.0, "a.y", "hold"), name="output"))
    np.testing.assert_array_equal(output["a.y"], 1.0)  # x0 = 1, as step 4 reads it
    inputs = run(lags(tmp_path, lag, event(0.0, "b.u", "hold"), name="input"))
    # Gauss-Seidel, a before b: b's step from t0 receives a.y(0.1), and keeps it
    np.testing.assert_array_equal(inputs["b.u"][1:], inputs["a.y"][1])
    assert inputs["a.y"][1] == output["a.x"][1] != 1.0


def counter_events(counter_system, events: str, scheme: str = "gauss-seidel") -> Path:
    path = counter_system(scheme, '"c.*"')
    path.write_text(path.read_text() + events)
    return path


def test_integer_and_enumeration_targets(counter_system):
    """The Counter's Integer output steps held from 0.2 s, its Enumeration input level_in set to "high"
    (by name) from 0.3 s: level_seen, its direct copy, reads 3 after the step from 0.3 s."""
    path = counter_events(
        counter_system, event(0.2, "c.steps", "hold") + event(0.3, "c.level_in", "value", value="high")
    )
    master = FixedStepMaster(load_system(path))
    result = master.run()
    assert result.status == "terminated" and not master.stepped_natively  # an Enumeration input: Python
    np.testing.assert_array_equal(result["c.steps"], [0, 1, 2, 2, 2, 2, 2])
    np.testing.assert_array_equal(result["c.level_seen"], [1, 1, 1, 1, 3, 3, 3])  # low = 1, high = 3
    assert load_system(path).events[1].value == 3.0  # the item's value


@pytest.mark.parametrize(
    "table, message",
    [
        (event(0.2, "c.steps", "offset", value=1.0), "'offset' needs a Real and 'c.steps' is a Integer"),
        (event(0.2, "c.steps", "value", value=1.5), "1.5 is not an integer"),
        (
            event(0.2, "c.level_in", "value", value="hihg"),
            "'hihg' is not an item of level_in (did you mean 'high'?)",
        ),
    ],
)
def test_bad_discrete_events(counter_system, table, message):
    with pytest.raises(SystemFileError, match=re.escape(message)):
        load_system(counter_events(counter_system, table))


def test_the_osp_export_types_discrete_values(counter_system, tmp_path):
    system = load_system(counter_events(counter_system, event(0.2, "c.level_in", "value", value="medium")))
    assert scenario_json(system)["events"] == [
        {"time": 0.2, "model": "c", "variable": "level_in", "action": "override", "value": 2}
    ]


def test_boolean_targets(fmus, tmp_path):
    system = case1(tmp_path, "gauss-seidel")
    stuck = {"time": 1.0, "target": "sensor.saturated[1]", "action": "value", "value": True}
    assert parse_events(system, [stuck])[0].value == 1.0
    with pytest.raises(SystemFileError, match="2 is not allowed for the Boolean saturated"):
        parse_events(system, [dict(stuck, value=2)])
    result = run(with_events(system, [stuck]))  # the C step, and the same bits in the Python loop
    assert np.array_equal(result["sensor.saturated[1]"], (result.time > 1 - 1e-9).astype(float))
