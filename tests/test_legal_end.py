"""Legal ends of a run: fmi2Discard with fmi2Terminated ends it normally; other statuses are named errors."""

from __future__ import annotations

import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from numpy.testing import assert_allclose

from plumecosim.cli import main
from plumecosim.paths import compiled_library
from plumecosim.runtime.components import FMIError, FMUComponent
from plumecosim.runtime.master import FixedStepMaster
from plumecosim.runtime.system import load_system
from plumecosim.toolchain.build import BuildError


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_discard_with_terminated_ends_the_run_at_the_last_successful_time(
    tmp_path, counter, counter_system, scheme
):
    system = load_system(counter_system(scheme))
    result = FixedStepMaster(system, csv=True).run(tmp_path / "out")
    assert result.ok and result.status == "terminated" and result.error is None
    assert result.note == "component 'c' ended the run at t = 0.55 s (fmi2Discard with fmi2Terminated)"
    assert_allclose(result.time, [0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.55], atol=1e-12)
    # fmpy's own simulation loop on the same FMU gives the same rows (times, steps, elapsed)
    theirs = fmpy.simulate_fmu(
        str(counter), stop_time=1.0, step_size=0.1, output_interval=0.1, start_values={"stop_at": 0.55}
    )
    assert_allclose(theirs["time"], result.time, rtol=0, atol=1e-12)
    assert_allclose(theirs["elapsed"], result["c.elapsed"], rtol=0, atol=1e-12)
    assert np.array_equal(theirs["steps"], result["c.steps"])
    csv = np.genfromtxt(tmp_path / "out" / "results.csv", delimiter=",", names=True)
    assert_allclose(csv["time"], result.time, atol=1e-12)


def test_terminated_run_exits_0_and_says_who_ended_it(tmp_path, counter_system, capsys):
    code = main(["run", str(counter_system()), "--out", str(tmp_path / "o"), "--quiet"])
    out = capsys.readouterr().out
    assert code == 0
    assert out.startswith("terminated: 6 steps to t = 0.55 s") and "component 'c' ended the run" in out


def test_discard_without_terminated_and_pending_are_named_errors(counter):
    component = FMUComponent("x", counter)
    with pytest.raises(FMIError, match=r"fmi2DoStep failed .*status 2 \(discard\) without fmi2Terminated"):
        component._check(2, "fmi2DoStep")
    with pytest.raises(FMIError, match=r"status 5 \(pending\); asynchronous steps are not supported"):
        component._check(5, "fmi2DoStep")


# The last row of a run a component ended (issue 31, item 7): every value of it from one communication
# point, with the relations of the scheme's other rows. Checked against fmpy on a real third-party FMU,
# the Reference-FMUs' Stair (tests/reference_fmus/README.md): counter = 1, 2, ... from t = 0, 1, ...;
# at t = 9 it reaches 10 and its step ends with fmi2Discard, fmi2Terminated (last successful time 9).

REFERENCE = Path(__file__).with_name("reference_fmus")


@pytest.fixture(scope="module")
def stair(tmp_path_factory) -> Path:
    """Stair.fmu, built with gcc from tests/reference_fmus as the repository builds its own models."""
    folder = tmp_path_factory.mktemp("stair")
    sources = [REFERENCE / "src" / "fmi2Functions.c", REFERENCE / "src" / "cosimulation.c"]
    binary = compiled_library(
        "Stair",
        [*sources, REFERENCE / "Stair" / "model.c"],
        [REFERENCE / "include", REFERENCE / "Stair"],
        ["-DFMI_VERSION=2", "-DDISABLE_PREFIX"],
        error=BuildError,
    )
    fmu = folder / "Stair.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.write(REFERENCE / "Stair" / "FMI2.xml", "modelDescription.xml")
        archive.write(binary, "binaries/linux64/Stair.so")
    return fmu


FOLLOWER = '''
from plumecosim.runtime.components import PythonComponent, Terminated, VariableInfo


class Follower(PythonComponent):
    """y = u (direct feedthrough); elapsed: its time; ends the run at stop_at (a full step, Terminated)."""

    declared_variables = [
        VariableInfo("stop_at", "Real", "parameter", "fixed", "s", 100.0),
        VariableInfo("u", "Integer", "input", "discrete", None, 0),
        VariableInfo("y", "Integer", "output", "discrete", None, 0),
        VariableInfo("elapsed", "Real", "output", "continuous", "s", 0.0),
    ]

    def initialize(self):
        self.values["y"] = self.values["u"]

    def do_step(self, t, h):
        self.values["y"] = self.values["u"]
        self.values["elapsed"] = t + h
        if t + h >= self.values["stop_at"] - 1e-9:
            raise Terminated(self.name, t + h)
'''


def _stair_system(tmp_path, stair, scheme, step, downstream, order="") -> Path:
    """Stair feeding ``downstream`` (a system file table for component ``c``: the Counter or the
    Follower, whose input is ``c.level_in`` or ``c.u``), stop 10 s (Stair ends at 9 s)."""
    (tmp_path / "follower.py").write_text(FOLLOWER)
    target = "c.level_in" if "Counter" in downstream else "c.u"
    path = tmp_path / f"stair_{scheme}.toml"
    path.write_text(f"""
connections = ["stair.counter -> {target}"]
[experiment]
stop = 10.0
step = {step}
scheme = "{scheme}"
{order}
[components.stair]
fmu = "{stair}"
[components.c]
{downstream}
[record]
signals = ["stair.counter", "c.*"]
""")
    return path


def _assert_consistent(result, scheme, inputs, fed=None):
    """Every row, the last included: ``inputs`` (the downstream's recorded input) is the upstream's
    counter of the same row (Gauss-Seidel) or of the row before (Jacobi; the first row: the initial
    exchange's), and ``c.elapsed`` (the downstream's own time) is the row's time."""
    counter = result["stair.counter"] if fed is None else fed
    expected = counter if scheme == "gauss-seidel" else np.concatenate([counter[:1], counter[:-1]])
    assert np.array_equal(result[inputs], expected)
    assert_allclose(result["c.elapsed"], result.time, rtol=0, atol=1e-12)


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("step", [0.5, 0.4])
def test_stair_ending_the_run_leaves_a_last_row_of_one_time_equal_to_fmpy(
    tmp_path, stair, counter, scheme, step
):
    # h = 0.5: Stair ends on the grid (t_L = 9 = t + h), the Counter downstream completes the step;
    # h = 0.4: Stair ends inside the step from 8.8 (t_L = 9), the Counter steps by 0.2 to meet it
    downstream = f'fmu = "{counter}"\nparameters = {{ stop_at = 100.0 }}'
    system = load_system(_stair_system(tmp_path, stair, scheme, step, downstream))
    result = FixedStepMaster(system).run()
    assert result.status == "terminated"
    assert result.note == "component 'stair' ended the run at t = 9 s (fmi2Discard with fmi2Terminated)"
    theirs = fmpy.simulate_fmu(str(stair), stop_time=10.0, step_size=step, output_interval=step)
    assert_allclose(result.time, theirs["time"], rtol=0, atol=1e-12)  # the last row at 9 s, as fmpy's
    assert np.array_equal(result["stair.counter"], theirs["counter"]) and theirs["counter"][-1] == 10
    # the downstream's last row: its input is Stair's output at 9 s (Jacobi: at the time before), its
    # outputs are at 9 s, its steps the full ones and the one to 9 s
    _assert_consistent(result, scheme, "c.level_in", theirs["counter"])
    assert np.array_equal(result["c.level_seen"], result["c.level_in"])
    assert result["c.level_in"][-1] == (10 if scheme == "gauss-seidel" else 9)
    assert result["c.steps"][-1] == len(result.time) - 1


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_downstream_ending_on_the_grid_completes_the_row_with_stair_at_the_same_time(tmp_path, stair, scheme):
    # a Python component downstream of Stair ends the run at 5 s, at the end of its step
    downstream = 'python = "follower:Follower"\nparameters = { stop_at = 5.0 }'
    system = load_system(_stair_system(tmp_path, stair, scheme, 0.5, downstream))
    result = FixedStepMaster(system).run()
    assert result.status == "terminated" and "component 'c' ended the run at t = 5 s" in result.note
    theirs = fmpy.simulate_fmu(str(stair), stop_time=10.0, step_size=0.5, output_interval=0.5)
    n = len(result.time)
    assert_allclose(result.time, theirs["time"][:n], rtol=0, atol=1e-12) and n == 11
    assert np.array_equal(result["stair.counter"], theirs["counter"][:n])
    _assert_consistent(result, scheme, "c.u")
    assert np.array_equal(result["c.y"][1:], result["c.u"][1:])  # set in its steps (initialize: before u)
    assert result["c.u"][-1] == (6 if scheme == "gauss-seidel" else 5)  # Stair's counter at 5 s / 4.5 s


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_downstream_ending_inside_a_step_stair_has_made_records_no_partial_row(
    tmp_path, stair, counter, scheme
):
    # the Counter ends at 4.25 s inside the step from 4 s, after Stair has stepped to 4.5 s: no time
    # holds both, so the last row is that at 4 s
    downstream = f'fmu = "{counter}"\nparameters = {{ stop_at = 4.25 }}'
    system = load_system(_stair_system(tmp_path, stair, scheme, 0.5, downstream))
    result = FixedStepMaster(system).run()
    assert result.status == "terminated"
    assert result.note == (
        "component 'c' ended the run at t = 4.25 s (fmi2Discard with fmi2Terminated); "
        "the last row is at t = 4 s, the last time every component reached"
    )
    theirs = fmpy.simulate_fmu(str(stair), stop_time=10.0, step_size=0.5, output_interval=0.5)
    assert_allclose(result.time, theirs["time"][:9], rtol=0, atol=1e-12)
    assert np.array_equal(result["stair.counter"], theirs["counter"][:9])
    _assert_consistent(result, scheme, "c.level_in")


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("ender", ["stair", "c"])
def test_native_step_and_python_loop_record_the_same_last_row(tmp_path, stair, counter, fmus, scheme, ender):
    # every component an FMU exchanging reals: the C base step runs and hands the end to the same
    # Python code. stair: it ends at 9 s on the grid (h = 0.5), between the two lags in Gauss-Seidel
    # order; c: the Counter, first in the order, ends at 0.55 s inside a step and the lags step 0.05 s
    if ender == "stair":
        order, stop_at, end, step = ["a", "stair", "c", "b"], 100.0, 9.0, 0.5
    else:
        order, stop_at, end, step = ["c", "stair", "a", "b"], 0.55, 0.55, 0.1
    tables = {
        "stair": f'fmu = "{stair}"',
        "c": f'fmu = "{counter}"\nparameters = {{ stop_at = {stop_at} }}',
        "a": f'fmu = "{fmus / "Lag.fmu"}"\nparameters = {{ x0 = 1.0 }}',
        "b": f'fmu = "{fmus / "Lag.fmu"}"',
    }
    components = "".join(f"[components.{name}]\n{tables[name]}\n" for name in order)  # Jacobi's order
    path = tmp_path / "lags.toml"
    path.write_text(f"""
connections = ["a.y -> b.u"]
[experiment]
stop = 10.0
step = {step}
scheme = "{scheme}"
{f"order = {order}" if scheme == "gauss-seidel" else ""}
{components}
[record]
signals = ["a.*", "b.*", "c.elapsed", "stair.counter"]
""")
    system = load_system(path)
    native = FixedStepMaster(system)
    ours = native.run()
    assert native.stepped_natively
    python = FixedStepMaster(system)
    python.native = False
    reference = python.run()
    assert not python.stepped_natively
    assert ours.status == reference.status == "terminated" and ours.note == reference.note
    assert np.array_equal(ours.time, reference.time) and np.array_equal(ours.signals, reference.signals)
    assert_allclose(ours.time[-1], end, rtol=0, atol=1e-12)
    # every component at the last row's time: the lag a's exact ZOH solution exp(-t) (T = 1, u = 0), the
    # Counter's own clock; b's input is a's output of the same row (Gauss-Seidel) or of the row before
    assert_allclose(ours["a.y"], np.exp(-ours.time), rtol=1e-12)
    assert_allclose(ours["c.elapsed"], ours.time, rtol=0, atol=1e-12)
    a_y = ours["a.y"]
    assert np.array_equal(
        ours["b.u"], a_y if scheme == "gauss-seidel" else np.concatenate([a_y[:1], a_y[:-1]])
    )


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("step", [0.5, 0.4])
def test_a_decimated_component_is_at_the_last_rows_time_too(tmp_path, stair, fmus, scheme, step):
    # b steps every 2 base steps: h = 0.5, its step from 8 s ends at 9 s, where Stair ends (read in the
    # last row as on any row); h = 0.4 (stop 9.6 s: 2 divides the 24 steps), its step from 8.8 s is cut
    # to 0.2 s to meet Stair's end at 9 s
    path = tmp_path / "decimated.toml"
    path.write_text(f"""
[experiment]
stop = {10.0 if step == 0.5 else 9.6}
step = {step}
scheme = "{scheme}"
[components.stair]
fmu = "{stair}"
[components.b]
fmu = "{fmus / "Lag.fmu"}"
parameters = {{ x0 = 1.0 }}
decimation = 2
[record]
signals = ["b.y", "stair.counter"]
""")
    system = load_system(path)
    runs = []
    for native in (True, False):
        master = FixedStepMaster(system)
        master.native = native
        runs.append(master.run())
        assert master.stepped_natively == native
    ours, reference = runs
    assert ours.status == "terminated" and np.array_equal(ours.signals, reference.signals)
    assert_allclose(ours.time[-1], 9.0, rtol=0, atol=1e-12) and ours["stair.counter"][-1] == 10
    assert_allclose(ours["b.y"][-1], np.exp(-9.0), rtol=1e-12)  # the exact ZOH solution (T = 1, u = 0)
