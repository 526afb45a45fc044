"""The fixed-step master on coupled Lag FMUs, whose answer is known in closed form."""

from __future__ import annotations

import io
import math
import subprocess
import sys
import time
from pathlib import Path

import netCDF4
import numpy as np
import pytest
import scipy.linalg
import xarray as xr
from numpy.testing import assert_allclose

from plumecosim.runtime.components import FMIError, StepSource
from plumecosim.runtime.master import FixedStepMaster, ProgressBar, gauss_seidel_order
from plumecosim.runtime.results import open_results
from plumecosim.runtime.system import load_system
from plumecosim.toolchain.build import FMUS_DIR, MODELS_DIR, build_model

TA, TB, GA, GB, XA0, XB0 = 1.0, 0.5, 1.0, -1.0, 1.0, 0.0


@pytest.fixture(scope="module")
def fmus() -> Path:
    """Only the Lag FMU is needed: build just it, so a broken model elsewhere cannot fail these tests."""
    build_model(MODELS_DIR / "lag")
    return FMUS_DIR


def coupled_lags(
    tmp_path: Path, fmus: Path, step: float, scheme: str, stop: float = 4.0, extra: str = ""
) -> Path:
    """A system file of two lags in a loop, a.y -> b.u and b.y -> a.u."""
    path = tmp_path / f"lags_{scheme}_{step}.toml"
    path.write_text(f"""
connections = ["a.y -> b.u", "b.y -> a.u"]
[experiment]
stop = {stop}
step = {step}
scheme = "{scheme}"
[components.a]
fmu = "{fmus / "Lag.fmu"}"
parameters = {{ T = {TA}, gain = {GA}, x0 = {XA0} }}
[components.b]
fmu = "{fmus / "Lag.fmu"}"
parameters = {{ T = {TB}, gain = {GB}, x0 = {XB0} }}
{extra}
""")
    return path


def exact_states(t: np.ndarray) -> np.ndarray:
    """x(t) = expm(M t) x0 of the continuous loop (no co-simulation delay)."""
    m = np.array([[-1 / TA, GB / TA], [GA / TB, -1 / TB]])
    return np.array([scipy.linalg.expm(m * ti) @ [XA0, XB0] for ti in t])


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_coupled_lags_converge_to_exact_solution_with_order_one(tmp_path, fmus, scheme):
    steps = [0.04, 0.02, 0.01, 0.005]
    errors = []
    for h in steps:
        result = FixedStepMaster(load_system(coupled_lags(tmp_path, fmus, h, scheme))).run()
        assert result.ok, result.error
        exact = exact_states(result.time[:: round(0.04 / h)])
        got = np.column_stack([result["a.y"], result["b.y"] / GB])[:: round(0.04 / h)]
        errors.append(np.abs(got - exact).max())
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    # ZOH coupling delays each signal by up to one step: first order. Jacobi is still pre-asymptotic at
    # 40 ms; the 0.1 tolerance leaves room for that (the orders measured when it was set: git log).
    assert_allclose(orders, 1.0, atol=0.1)
    # The error constant is about one step's worth of the loop's dynamics: at h = 5 ms < 1e-2.
    assert errors[-1] < 1e-2


def test_gauss_seidel_beats_jacobi_on_the_loop(tmp_path, fmus):
    errs = {}
    for scheme in ("gauss-seidel", "jacobi"):
        result = FixedStepMaster(load_system(coupled_lags(tmp_path, fmus, 0.01, scheme))).run()
        errs[scheme] = np.abs(result["a.y"] - exact_states(result.time)[:, 0]).max()
    # Gauss-Seidel uses a's new output within the step, so only one of the two signals lags.
    assert errs["gauss-seidel"] < errs["jacobi"]


def test_time_is_an_integer_tick_and_observers_see_every_step(tmp_path, fmus):
    seen: list[tuple[float, int]] = []

    class Watch:
        def on_start(self, master):
            seen.append((master.time, 0))

        def on_step(self, t, k, master):
            seen.append((t, k))

        def on_end(self, master):
            seen.append((-1.0, -1))

    system = load_system(coupled_lags(tmp_path, fmus, 0.1, "jacobi", stop=3.0))
    result = FixedStepMaster(system, observers=[Watch()]).run()
    assert result.ok and result.steps == 30
    ticks = [t for t, k in seen[:-1]]
    assert ticks == [0.0 + k * 0.1 for k in range(31)]  # exactly t0 + k*h, no accumulated sum
    assert seen[-1] == (-1.0, -1)
    # the recorded stamps are the decimal ticks k/10 (correctly rounded), not the float product k*0.1
    assert result.time.tolist() == [k / 10 for k in range(31)]


def test_gauss_seidel_order_from_the_graph_and_explicit_order():
    assert gauss_seidel_order(
        ["plant", "sensor", "ctrl"], [("plant", "sensor"), ("sensor", "ctrl"), ("ctrl", "plant")]
    ) == ["plant", "sensor", "ctrl"]
    assert gauss_seidel_order(["c", "a", "b"], [("a", "b"), ("b", "c")]) == ["a", "b", "c"]


def test_explicit_order_is_used(tmp_path, fmus):
    text = coupled_lags(tmp_path, fmus, 0.01, "gauss-seidel").read_text()
    path = tmp_path / "ordered.toml"
    path.write_text(text.replace('scheme = "gauss-seidel"', 'scheme = "gauss-seidel"\norder = ["b", "a"]'))
    master = FixedStepMaster(load_system(path))
    assert master.order == ["b", "a"]
    ba = master.run()
    ab = FixedStepMaster(load_system(coupled_lags(tmp_path, fmus, 0.01, "gauss-seidel"))).run()
    assert not np.allclose(ba["a.y"], ab["a.y"], rtol=0, atol=1e-9)  # the order matters in a loop


def test_decimation_holds_outputs_and_steps_with_n_h(tmp_path, fmus):
    # a (u = 1, no connection) drives b, which steps every 3 base steps. Jacobi: b's input over
    # [t_k, t_k + 3h] is a.y(t_k); its state follows the exact ZOH recursion of the lag.
    path = tmp_path / "decimated.toml"
    h, ta, tb = 0.01, 0.3, 0.2
    path.write_text(f"""
connections = ["a.y -> b.u"]
[experiment]
stop = 0.6
step = {h}
scheme = "jacobi"
[components.a]
fmu = "{fmus / "Lag.fmu"}"
parameters = {{ T = {ta}, u = 1.0 }}
[components.b]
fmu = "{fmus / "Lag.fmu"}"
parameters = {{ T = {tb} }}
decimation = 3
""")
    result = FixedStepMaster(load_system(path)).run()
    assert result.ok, result.error
    t = result.time
    assert_allclose(result["a.y"], 1 - np.exp(-t / ta), atol=1e-12)  # exact ZOH step of a constant input
    xb = 0.0
    for k in range(0, 60, 3):
        assert_allclose(result["b.y"][k : k + 3], xb, atol=1e-14)  # held between b's steps
        u = 1 - math.exp(-t[k] / ta)
        xb = u + (xb - u) * math.exp(-3 * h / tb)
    assert_allclose(result["b.y"][60], xb, atol=1e-12)


def test_python_component_drives_an_fmu_exactly(tmp_path, fmus):
    path = tmp_path / "step.toml"
    path.write_text(f"""
connections = ["src.y -> lag.u"]
[experiment]
stop = 2.0
step = 0.05
[components.src]
python = "plumecosim.runtime.components:StepSource"
parameters = {{ initial = 0.0, final = 2.0, step_time = 0.0 }}
[components.lag]
fmu = "{fmus / "Lag.fmu"}"
parameters = {{ T = 0.4 }}
""")
    result = FixedStepMaster(load_system(path)).run()
    # Gauss-Seidel order src -> lag: the lag sees the step from t0 on; ZOH-exact to rounding.
    assert_allclose(result["lag.y"], 2 * (1 - np.exp(-result.time / 0.4)), atol=1e-12)


def test_manipulator_overrides_an_input(tmp_path, fmus):
    class Kick:
        def before_step(self, t, k, master):
            master.override_input("a.u", 5.0 if k >= 10 else None)

    path = coupled_lags(tmp_path, fmus, 0.1, "jacobi", stop=2.0)
    result = FixedStepMaster(load_system(path), manipulators=[Kick()]).run()
    # Jacobi: the input a.u read back at t_k was set from b.y(t_{k-1}) (the one-step delay).
    assert_allclose(result["a.u"][1:11], result["b.y"][0:10], atol=0)
    assert_allclose(result["a.u"][11:], 5.0, atol=0)  # held by the override from step 10 on
    with pytest.raises(KeyError, match="a.y"):
        FixedStepMaster(load_system(path)).override_input("a.y", 1.0)


def test_nan_on_a_connection_stops_the_run_and_keeps_the_results(tmp_path, fmus):
    path = tmp_path / "nan.toml"
    path.write_text(f"""
connections = ["src.y -> lag.u"]
[experiment]
stop = 1.0
step = 0.01
[components.src]
python = "plumecosim.runtime.components:StepSource"
parameters = {{ initial = 1.0, final = nan, step_time = 0.5 }}
[components.lag]
fmu = "{fmus / "Lag.fmu"}"
[record]
signals = ["lag.y", "src.y"]
flush_every = 7
""")
    out = tmp_path / "out"
    result = FixedStepMaster(load_system(path), csv=True).run(out)
    assert result.status == "failed"
    assert "src.y" in result.error and "t = 0.5 s" in result.error and "\n" not in result.error
    assert result.time[-1] == pytest.approx(0.49, abs=1e-12)
    csv = np.genfromtxt(out / "results.csv", delimiter=",", names=True)
    assert len(csv) == 50 and csv["time"][-1] == pytest.approx(0.49)
    with open_results(out / "results.nc") as ds:
        assert ds.sizes["time"] == 50 and ds.attrs["status"] == "failed"
        assert_allclose(ds["lag_y"].values, result["lag.y"], atol=0)


def test_fmu_error_names_component_function_time_and_log(tmp_path, fmus):
    path = coupled_lags(tmp_path, fmus, 0.1, "jacobi").read_text().replace("T = 0.5", "T = -1.0")
    (tmp_path / "bad.toml").write_text(path)
    result = FixedStepMaster(load_system(tmp_path / "bad.toml")).run()
    assert result.status == "failed"
    # b's outputs are read in Initialization Mode, where the glue initializes the model first
    assert "component 'b'" in result.error and "fmi2GetReal in Initialization Mode" in result.error
    assert "t = 0 s" in result.error and "parameter T = -1 must be positive" in result.error


def test_fmi_error_raised_for_a_failing_python_component():
    class Broken(StepSource):
        def do_step(self, t, h):
            raise ZeroDivisionError("bad")

    comp = Broken("broken")
    comp.setup(0.0, 1.0, {})
    comp.exit_initialization()
    with pytest.raises(
        FMIError, match=r"component 'broken': do_step failed at t = 0.25 s: ZeroDivisionError"
    ):
        comp.step(0.25, 0.1)


def test_results_files_units_metadata_and_extra_datasets(tmp_path, fmus):
    class WithField(StepSource):
        def extra_datasets(self):
            return {"field": xr.Dataset({"c": (("x",), np.arange(3.0))})}

    path = tmp_path / "extra.toml"
    path.write_text(f"""
connections = ["src.y -> lag.u"]
[experiment]
stop = 1.0
step = 0.1
[components.src]
python = "plumecosim.runtime.components:StepSource"
[components.lag]
fmu = "{fmus / "Lag.fmu"}"
[record]
signals = ["lag.*"]
interval = 0.2
""")
    system = load_system(path)
    components = system.make_components()
    components["src"] = WithField("src")
    result = FixedStepMaster(system, components=components, csv=True).run(tmp_path / "out", seed=7)
    assert result.ok
    assert_allclose(result.time, [0, 0.2, 0.4, 0.6, 0.8, 1.0], atol=1e-12)
    header = (tmp_path / "out" / "results.csv").read_text().splitlines()[0]
    assert header == '"time","lag.u","lag.y","lag.x"'  # lag.* leaves the parameters to the metadata
    with netCDF4.Dataset(tmp_path / "out" / "results.nc") as nc:
        assert nc["lag_T"].units == "s" and nc["time"].units == "seconds since 2000-01-01 00:00:00"
        assert nc["lag_T"].shape == () and float(nc["lag_T"][...]) == result.parameters["lag.T"]
        assert nc["lag_T"].fmi_name == "lag.T" and nc["lag_y"].long_name == "gain * x"
        assert nc.seed == 7 and "[components.lag]" in nc.system_file and nc.status == "ok"
    assert result.extra_paths == [tmp_path / "out" / "src_field.nc"]
    with xr.open_dataset(result.extra_paths[0]) as ds:
        assert_allclose(ds["c"].values, [0, 1, 2])
    ds = result.to_dataset()
    assert ds["lag.y"].attrs["units"] == "1" and ds.sizes["time"] == 6


def test_a_run_writes_results_csv_only_when_asked(tmp_path, fmus):
    path = coupled_lags(tmp_path, fmus, 0.01, "gauss-seidel")
    plain = FixedStepMaster(load_system(path)).run(tmp_path / "plain")
    asked = FixedStepMaster(load_system(path), csv=True).run(tmp_path / "asked")
    assert (
        plain.ok
        and asked.ok
        and plain.csv_path is None
        and asked.csv_path == tmp_path / "asked" / "results.csv"
    )
    assert sorted(p.name for p in (tmp_path / "plain").iterdir()) == ["results.nc"]
    csv = np.genfromtxt(asked.csv_path, delimiter=",", names=True)
    assert np.array_equal(csv["time"], asked.time) and np.array_equal(asked.time, plain.time)


def test_progress_bar_writes_a_few_lines(tmp_path, fmus):
    stream = io.StringIO()
    system = load_system(coupled_lags(tmp_path, fmus, 0.01, "jacobi", stop=1.0))
    FixedStepMaster(system, observers=[ProgressBar(stream, lines=4, min_seconds=0.0)]).run()
    lines = stream.getvalue().splitlines()
    assert len(lines) == 4 and lines[-1].startswith("plumecosim: [####################] 100.0 %")


def test_a_killed_run_leaves_readable_files(tmp_path, fmus):
    system = coupled_lags(tmp_path, fmus, 0.001, "jacobi", stop=500.0, extra="[record]\nflush_every = 500")
    out = tmp_path / "out"
    run = subprocess.Popen(
        [sys.executable, "-m", "plumecosim.cli", "run", str(system), "--out", str(out), "--quiet"]
    )
    try:
        for _ in range(600):  # until a few flushes happened (at most 60 s)
            time.sleep(0.1)
            if (out / "results.csv").exists() and (out / "results.csv").stat().st_size > 200_000:
                break
        run.kill()
        run.wait(10)
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == -9  # killed, not finished
    csv = np.genfromtxt(out / "results.csv", delimiter=",", names=True, invalid_raise=False)
    with netCDF4.Dataset(out / "results.nc") as nc:
        n = len(nc["time"])
        assert n >= 500 and n % 500 == 0  # whole flushes only
        assert_allclose(nc["time"][:], np.arange(n) * 0.001, atol=1e-9)
        # results.nc is written before results.csv (the most valuable first): the CSV's whole rows
        # are the netCDF's records up to the block the kill came in
        m = min(n, len(csv))
        assert m >= 500 and len(csv) <= n + 500
        assert_allclose(nc["a_y"][:m], csv["ay"][:m], atol=0)  # genfromtxt drops the dot from names


def test_integers_and_booleans_are_exchanged_in_batches_by_type():
    from plumecosim.runtime.components import FMUComponent
    from plumecosim.toolchain.build import BuildError

    try:
        fmu, _ = build_model(MODELS_DIR / "sensor")
    except (BuildError, FileNotFoundError) as error:
        pytest.skip(f"Sensor FMU not buildable here: {error}")
    comp = FMUComponent("sensor", fmu)
    names = ["voltage[1]", "gain[2]", "saturated[1]", "adc_bits", "gain[1]"]
    comp.setup(0.0, 1.0, {"gain[1]": 100, "gain[2]": 1, "adc_bits": 12})
    try:
        comp.enter_initialization()
        comp.configure_exchange(names, [])
        comp.exit_initialization()
        out = np.full(len(names), np.nan)
        comp.get_values(out)
    finally:
        comp.free()
    # Integers and the boolean land at their own positions among the reals (float64 array).
    assert out[[1, 3, 4]].tolist() == [1.0, 12.0, 100.0]
    assert out[2] in (0.0, 1.0) and np.isfinite(out[0])


FEEDTHROUGH = '''
from plumecosim.runtime.components import PythonComponent, VariableInfo


class Affine(PythonComponent):
    """y = k*u + 1, direct feedthrough: y follows every set of u, in Initialization Mode too."""

    declared_variables = [
        VariableInfo("k", "Real", "parameter", "fixed", "1", 0.5),
        VariableInfo("u", "Real", "input", "continuous", "1", 0.0),
        VariableInfo("y", "Real", "output", "continuous", "1", 0.0),
    ]

    def initialize(self):
        self.values["y"] = self.values["k"] * self.values["u"] + 1

    def set_values(self, values):
        super().set_values(values)
        self.initialize()

    def do_step(self, t, h):
        pass
'''


@pytest.mark.parametrize(
    ("connections", "sweeps", "settled"),
    [
        ('["a.y -> b.u", "b.y -> c.u"]', 3, True),  # a chain of direct feedthrough through 3 components
        ('["a.y -> b.u", "b.y -> a.u", "b.y -> c.u"]', 3, False),  # an algebraic loop: 3 sweeps, as libcosim
        ("[]", 1, True),
    ],
)
def test_initial_exchange_sweeps_to_the_fixed_point(tmp_path, connections, sweeps, settled):
    (tmp_path / "feedthrough.py").write_text(FEEDTHROUGH)
    path = tmp_path / "affine.toml"
    path.write_text(
        f'connections = {connections}\n[experiment]\nstop = 0.1\nstep = 0.1\nscheme = "jacobi"\n'
        + "".join(f'[components.{n}]\npython = "feedthrough:Affine"\n' for n in "abc")
        + '[record]\nsignals = ["a.y", "b.y", "c.y"]\n'
    )
    master = FixedStepMaster(load_system(path))
    result = master.run()
    assert result.ok, result.error
    assert (master.initialization_sweeps, master.initialization_settled) == (sweeps, settled)
    if connections.count("->") == 2:  # the chain's fixed point: 1, 1.5, 1.75
        assert [result[s][0] for s in ("a.y", "b.y", "c.y")] == [1.0, 1.5, 1.75]


_MANY_OUTPUTS = '''
import math
from plumecosim.runtime.components import PythonComponent, VariableInfo

N = {n}


class Outputs(PythonComponent):
    """N outputs of 1e308 (their sum overflows); output yN is `last` from t = 0.3 s on."""

    declared_variables = [
        VariableInfo("last", "Real", "parameter", "fixed", "1", 1e308),
        *(VariableInfo(f"y{{j}}", "Real", "output", "discrete", "1", 1e308) for j in range(1, N + 1)),
    ]

    def initialize(self):
        pass

    def do_step(self, t, h):
        if t + h >= 0.3 - 1e-12:
            self.values[f"y{{N}}"] = self.values["last"]


class Sink(PythonComponent):
    declared_variables = [
        VariableInfo(f"u{{j}}", "Real", "input", "continuous", "1", 0.0) for j in range(1, N + 1)
    ]

    def initialize(self):
        pass

    def do_step(self, t, h):
        pass
'''


@pytest.mark.filterwarnings("error::RuntimeWarning")  # the old code let numpy warn of the overflow
@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("n", [2, 40])  # summed in Python, and by numpy (more than 32 outputs)
@pytest.mark.parametrize("last", ["1e308", "nan", "-inf"])
def test_a_connected_output_that_is_not_finite_stops_the_run_naming_it(tmp_path, scheme, n, last):
    """Every connected output is checked after each get: n outputs of 1e308 sum to inf but are
    finite, and the run goes on; a NaN or an infinity stops it, naming the output and the time."""
    (tmp_path / f"many_outputs_{n}.py").write_text(_MANY_OUTPUTS.format(n=n))
    connections = ", ".join(f'"src.y{j} -> sink.u{j}"' for j in range(1, n + 1))
    (tmp_path / "system.toml").write_text(f"""
connections = [{connections}]
[experiment]
stop = 0.5
step = 0.1
scheme = "{scheme}"
[components.src]
python = "many_outputs_{n}:Outputs"
parameters = {{ last = {last} }}
[components.sink]
python = "many_outputs_{n}:Sink"
""")
    result = FixedStepMaster(load_system(tmp_path / "system.toml")).run()
    if last == "1e308":
        assert result.ok, result.error
        return
    assert result.status == "failed"
    assert result.error == (
        f"component 'src': output src.y{n} = {float(last)} at t = 0.3 s is not finite; the run stops"
    )
