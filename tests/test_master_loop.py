"""The master's stepping loop, its base step in C and in Python, against the schedule's table walked
plainly (:mod:`plumecosim.runtime.schedule`; the contract on
:class:`~plumecosim.runtime.components.Component`, step 5): Case 1's results are equal bit for bit; the
C step and the Python loop write the same bytes (a Lag ring with decimation, multirate and events, Case
2); and what the C step does when an FMU fails (named by its entry of the table)."""

from __future__ import annotations

from pathlib import Path

import netCDF4
import numpy as np
import pytest

from plumecosim.paths import DEFAULT_SCENARIO, compiler, library_key
from plumecosim.runtime.master import FixedStepMaster
from plumecosim.runtime.schedule import Operation
from plumecosim.runtime.system import apply_overrides, load_system


class PlainMaster(FixedStepMaster):
    """The schedule's base step without the master's plan: each due entry of the table done as plainly
    as it can be, with a fresh input array at every ``set_values`` and a fresh, strided output array at
    every ``get_values`` (so the FMUs' values go through their own buffers, not straight into the
    master's array). No events (Case 1 has none)."""

    def _loop(self, plan, t0, h, n_steps, observers):
        for k in range(n_steps):
            t = t0 + k * h
            self.time, self.step_index = t, k
            for entry in plan.schedule.step:
                if entry.due(k):
                    self._do(entry.operation, entry.component, t, h)
            self.time, self.step_index = t0 + (k + 1) * h, k + 1
            for observer in observers:
                observer.on_step(self.time, k + 1, self)

    def _do(self, operation, name, t, h):
        comp = self.components[name]
        if operation is Operation.SET_INPUTS:
            comp.set_values(np.array(self._inputs(name)))
        elif operation is Operation.DO_STEP:
            comp.step(t, self.system.components[name].decimation * h)
        else:
            assert operation is Operation.GET_OUTPUTS
            out = np.zeros(2 * len(self.get_names[name]))[::2]
            comp.get_values(out)
            self.values[self.slices[name]] = out


def case1(tmp_path: Path, scheme: str, plume: str) -> Path:
    """Case 1 for 5 s, with the plume's ``plume`` lines (multirate) in its component table."""
    text = DEFAULT_SCENARIO.read_text().replace('"../fmus/', f'"{DEFAULT_SCENARIO.parent.parent / "fmus"}/')
    text = text.replace("[components.plume]\n", f"[components.plume]\n{plume}")
    path = tmp_path / "case1.toml"
    path.write_text(text)
    return apply_overrides(load_system(path), ["experiment.stop=5", f'experiment.scheme="{scheme}"'])


@pytest.mark.parametrize("native", [True, False], ids=["C step", "Python loop"])
@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("plume", ["", "decimation = 4\n", "decimation = 4\nexchange_every_step = true\n"])
def test_case1_results_equal_those_of_the_plain_loop_bit_for_bit(fmus, tmp_path, scheme, plume, native):
    system = case1(tmp_path, scheme, plume)
    master = FixedStepMaster(system)
    master.native = native
    ours, plain = master.run(), PlainMaster(system).run()
    assert (
        master.stepped_natively == native
    )  # Case 1's FMUs take the C step, the sensor's integer outputs too
    assert ours.ok and plain.ok, (ours.error, plain.error)
    assert len(ours.time) == 101 and np.array_equal(ours.time, plain.time)
    for name in ours.signals.dtype.names:
        assert np.array_equal(ours[name], plain[name], equal_nan=True), name
    assert np.ptp(ours["usv.y"]) > 3.0 and np.ptp(ours["plume.c[1]"]) > 1.0  # it compares a moving run


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_the_master_refills_one_input_array_per_component(fmus, tmp_path, scheme, monkeypatch):
    """What Component.set_values says: the same array at every call (so an FMU sets its inputs
    straight from it), refilled with the new inputs."""
    from plumecosim.runtime.components import FMUComponent

    passed: dict[str, list[np.ndarray]] = {}  # the arrays themselves: their ids are not reused
    firsts: dict[str, list[float]] = {}
    original = FMUComponent.set_values

    def spy(self, values):
        passed.setdefault(self.name, []).append(values)
        firsts.setdefault(self.name, []).append(float(values[0]))
        original(self, values)

    monkeypatch.setattr(FMUComponent, "set_values", spy)
    master = FixedStepMaster(case1(tmp_path, scheme, ""))
    master.native = False  # the Python loop's calls (the C step sets from the same arrays)
    assert master.run().ok
    assert sorted(passed) == ["controller", "plume", "sensor", "usv"]
    assert all(all(a is arrays[0] for a in arrays) and len(arrays) > 100 for arrays in passed.values())
    assert len(set(firsts["controller"])) > 10  # refilled: its first input (a reading) changes


def run_both_ways(system):
    """The run with its base step in C and in Python; asserts that the first took the C step."""
    results = []
    for native in (True, False):
        master = FixedStepMaster(system)
        master.native = native
        results.append(master.run())
        assert master.stepped_natively == native
    return results


def assert_same_outcome(a, b):
    assert (a.status, a.error, a.note, a.steps) == (b.status, b.error, b.note, b.steps)
    assert np.array_equal(a.time, b.time)
    for name in a.signals.dtype.names:
        assert np.array_equal(a[name], b[name], equal_nan=True), name


def spy_failures(monkeypatch) -> list:
    """(schedule, failure) of every base step the C step failed, as ``NativeStep.step`` returns them."""
    from plumecosim.runtime.stepper import NativeStep

    failures = []
    original = NativeStep.step

    def step(self, k, t):
        failure = original(self, k, t)
        if failure is not None:
            failures.append((self._plan.schedule, failure))
        return failure

    monkeypatch.setattr(NativeStep, "step", step)
    return failures


def system_file(tmp_path: Path, text: str):
    path = tmp_path / "system.toml"
    path.write_text(text)
    return load_system(path)


LAG_RING = """
connections = ["a.y -> b.u", "b.y -> c.u", "c.y -> a.u"]
[experiment]
stop = 3.0
step = 0.05
scheme = "{scheme}"
[components.a]
fmu = "{lag}"
parameters = {{ T = 0.4, gain = 1.0, x0 = 1.0 }}
[components.b]
fmu = "{lag}"
parameters = {{ T = 0.3, gain = -0.8 }}
decimation = 2
[components.c]
fmu = "{lag}"
parameters = {{ T = 0.2, gain = 1.3 }}
decimation = 3
exchange_every_step = true
[[events]]
time = 0.5
target = "b.u"
action = "offset"
value = 0.1
rate = 0.3
until = 2.0
[[events]]
time = 1.0
target = "c.y"
action = "hold"
until = 1.6
[[events]]
time = 0.3
target = "a.y"
action = "intermittent"
value = 0.0
period = 0.4
duty = 0.5
"""


def lag_ring(tmp_path: Path, fmus: Path, scheme: str):
    """Three Lag FMUs in a loop: b decimated, c decimated and exchanged at every step, an event on an
    input, a held output of the multirate one and an intermittent output."""
    return system_file(tmp_path, LAG_RING.format(scheme=scheme, lag=fmus / "Lag.fmu"))


def case2(tmp_path: Path, fmus: Path, scheme: str):
    """Case 2 (paper_case2.toml) for 5 s."""
    return apply_overrides(
        load_system(DEFAULT_SCENARIO.with_name("paper_case2.toml")),
        ["experiment.stop=5", f'experiment.scheme="{scheme}"'],
    )


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("make", [lag_ring, case2], ids=["Lag ring", "Case 2"])
def test_the_c_step_and_the_python_loop_write_the_same_bytes(fmus, tmp_path, scheme, make):
    """Both walk one table: results.csv equal byte for byte, results.nc's variables bit for bit."""
    system = make(tmp_path, fmus, scheme)
    outs = []
    for native in (True, False):
        out = tmp_path / ("native" if native else "python")
        master = FixedStepMaster(system, csv=True)
        master.native = native
        result = master.run(out)
        assert result.ok and master.stepped_natively == native, result.error
        outs.append(out)
    assert (outs[0] / "results.csv").read_bytes() == (outs[1] / "results.csv").read_bytes()
    with netCDF4.Dataset(outs[0] / "results.nc") as a, netCDF4.Dataset(outs[1] / "results.nc") as b:
        assert set(a.variables) == set(b.variables) and "time" in a.variables
        for name in a.variables:
            assert a[name][...].tobytes() == b[name][...].tobytes(), name
        assert len(a["time"]) == round(system.n_steps / system.record_decimation) + 1
    if make is lag_ring:  # it compares a run in which every event acted
        with netCDF4.Dataset(outs[0] / "results.nc") as a:
            assert all(a[f"events_active_{i}"][...].max() == 1 for i in (1, 2, 3))


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_the_c_step_stops_at_an_output_that_is_not_finite_as_the_python_loop(
    fmus, tmp_path, scheme, monkeypatch
):
    system = system_file(
        tmp_path,
        f"""
connections = ["a.y -> b.u", "b.y -> a.u"]
[experiment]
stop = 5.0
step = 0.1
scheme = "{scheme}"
[components.a]
fmu = "{fmus / "Lag.fmu"}"
parameters = {{ T = 0.2, gain = 1e30, x0 = 1.0 }}
[components.b]
fmu = "{fmus / "Lag.fmu"}"
parameters = {{ T = 0.2, gain = 1e30 }}
""",
    )
    failures = spy_failures(monkeypatch)
    native, python = run_both_ways(system)
    assert native.status == "failed" and "is not finite; the run stops" in native.error
    assert 1 < native.steps < 50  # it grew for some steps first
    assert_same_outcome(native, python)
    # the failure is an entry of the table: a get whose component the message names
    ((schedule, failure),) = failures
    entry = schedule.entry(failure.entry)
    assert failure.call == "not finite" and entry.operation is Operation.GET_OUTPUTS
    assert native.error.startswith(f"component '{entry.component}': output {entry.component}.y = ")


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_the_c_step_ends_a_run_an_fmu_terminates_as_the_python_loop(counter_system, scheme):
    system = load_system(counter_system(scheme, signals='"c.*", "lag.y"'))
    native, python = run_both_ways(system)
    assert native.status == "terminated" and "ended the run at t = 0.55 s" in native.note
    assert native.time[-1] == pytest.approx(0.55) and native["c.steps"][-2] == 5  # integers read back
    assert_same_outcome(native, python)


@pytest.mark.parametrize("decimation", [1, 4])
def test_the_c_step_fails_a_run_at_an_fmu_error_as_the_python_loop(fmus, tmp_path, decimation, monkeypatch):
    system = system_file(
        tmp_path,
        f"""
[experiment]
stop = 1.0
step = 0.05
[components.plume]
fmu = "{fmus / "Plume.fmu"}"
decimation = {decimation}
[components.plume.parameters]
x_min = -5.0
x_max = 5.0
y_min = -5.0
y_max = 5.0
source_x = 0.0
transport_period = 1e-5
""",
    )
    failures = spy_failures(monkeypatch)
    native, python = run_both_ways(system)
    assert native.status == "failed" and "fmi2DoStep" in native.error and "transport_period" in native.error
    assert_same_outcome(native, python)
    ((schedule, failure),) = failures
    assert failure.call == "step" and schedule.table()[failure.entry] == ("plume", "do_step")


def test_the_c_step_is_compiled_on_first_use_and_without_a_compiler_the_loop_is_python(
    fmus, tmp_path, monkeypatch
):
    from plumecosim.runtime import stepper

    system = case1(tmp_path, "gauss-seidel", "")
    cache = tmp_path / "cache"
    monkeypatch.setattr("plumecosim.paths.LIBRARY_DIR", cache)
    monkeypatch.setenv("CC", "no-such-compiler")
    stepper._step_function.cache_clear()
    try:
        python = FixedStepMaster(system)
        first = python.run()
        assert first.ok and not python.stepped_natively
        assert not cache.exists() or list(cache.iterdir()) == []  # no partial library left
        monkeypatch.delenv("CC")
        stepper._step_function.cache_clear()
        native = FixedStepMaster(system)
        assert_same_outcome(native.run(), first)
        key = library_key(compiler(), [stepper.SOURCE], flags=["-ffp-contract=off"])
        assert native.stepped_natively and [p.name for p in cache.iterdir()] == [f"stepper-{key}.so"]
    finally:
        stepper._step_function.cache_clear()  # the next test finds the library in the cache again
