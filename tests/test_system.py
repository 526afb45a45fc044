"""System files: each kind of mistake gives its one-line error; overrides; SSP export; every FMU is valid."""

from __future__ import annotations

import re
import shutil
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fmpy
import pytest
from fmpy.validation import validate_fmu

from plumecosim.runtime.ssp import write_ssp
from plumecosim.runtime.system import SystemFileError, apply_overrides, load_system, validate_system
from plumecosim.toolchain.build import FMUS_DIR, MODELS_DIR, build_model, model_dirs
from plumecosim.toolchain.model_table import load_model_table

SYSTEMS = Path(__file__).parent / "systems"
MODEL_DIRS = {load_model_table(d / "model.toml").name: d for d in model_dirs()}


@pytest.fixture(scope="module")
def fmus() -> Path:
    """Only the Lag FMU is needed: build just it, so a broken model elsewhere cannot fail these tests."""
    build_model(MODELS_DIR / "lag")
    return FMUS_DIR


@pytest.mark.parametrize("name", sorted(MODEL_DIRS))
def test_every_fmu_validates_and_simulates(name):
    fmu, _ = build_model(MODEL_DIRS[name])  # one model at a time: a broken model fails only its case
    assert validate_fmu(str(fmu)) == []
    result = fmpy.simulate_fmu(str(fmu), stop_time=0.2, step_size=0.05, output_interval=0.05)
    assert len(result) >= 4 and result["time"][-1] == pytest.approx(0.2)


def write(tmp_path: Path, fmus: Path, body: str, connections: str = '["a.y -> b.u"]') -> Path:
    path = tmp_path / "system.toml"
    path.write_text(f"""connections = {connections}
[experiment]
stop = 1.0
step = 0.1
[components.a]
fmu = "{fmus / "Lag.fmu"}"
[components.b]
fmu = "{fmus / "Lag.fmu"}"
{body}
""")
    return path


BAD = {
    "unknown component": (
        "",
        '["a.y -> z.u"]',
        r"connections: 'a.y -> z.u': unknown component 'z'; expected one of",
    ),
    "unknown variable": (
        "",
        '["a.q -> b.u"]',
        r"connections: 'a.q -> b.u': component 'a' has no variable 'q'",
    ),
    "input as source": ("", '["a.u -> b.u"]', r"a.u has causality input; expected an output on the left"),
    "output as target": ("", '["a.y -> b.y"]', r"b.y has causality output; expected an input on the right"),
    "parameter as target": (
        "",
        '["a.y -> b.T"]',
        r"b.T has causality parameter; expected an input on the right",
    ),
    "input connected twice": (
        "",
        '["a.y -> b.u", "b.y -> b.u"]',
        r"input b.u is already driven by a.y; expected one",
    ),
    "unit mismatch": (
        '[components.m]\npython = "meter_source:MeterSource"',
        '["m.x -> b.u"]',
        r"'m.x -> b.u': unit 'm' -> '1' differ in their BaseUnit; expected equal units",
    ),
    "required input open": (
        "required_inputs = true",
        "[]",
        r"components.b.required_inputs: inputs \['u'\] are not",
    ),
    "output set as parameter": (
        "parameters = { y = 1.0 }",
        "[]",
        r"components.b.parameters.y: 'y' has causality output",
    ),
    "unknown parameter": (
        "parameters = { tau = 1.0 }",
        "[]",
        r"components.b.parameters.tau: no variable 'tau'",
    ),
    "parameter type": (
        "parameters = { T = true }",
        "[]",
        r"parameters.T: True has the wrong type; expected a real",
    ),
    "decimation zero": (
        "decimation = 0",
        "[]",
        r"components.b.decimation: 0 is not allowed; expected an integer >= 1",
    ),
    "decimation real": (
        "decimation = 1.5",
        "[]",
        r"components.b.decimation: 1.5 is not allowed; expected an integer",
    ),
    "decimation not dividing": (
        "decimation = 3",
        "[]",
        r"components.b.decimation: 3 does not divide the 10 steps",
    ),
    "unknown key": (
        "gian = 2",
        "[]",
        r"system.toml:9: components.b.gian: unknown key; expected one of fmu, python",
    ),
    "missing fmu": (
        '[components.c]\nfmu = "nope.fmu"',
        "[]",
        r"components.c.fmu: file .*nope.fmu does not exist",
    ),
    "bad python": (
        '[components.c]\npython = "nosuchmodule:X"',
        "[]",
        r"components.c.python: .*cannot import module",
    ),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_system_file_gives_one_line_error(tmp_path, fmus, case):
    body, connections, message = BAD[case]
    path = write(tmp_path, fmus, body, connections)
    # meter_source lives next to the test systems; the file's own folder is searched for modules
    (tmp_path / "meter_source.py").write_text((SYSTEMS / "meter_source.py").read_text())
    with pytest.raises(SystemFileError, match=message) as info:
        load_system(path)
    text = str(info.value)
    assert "\n" not in text and re.match(rf"{re.escape(str(path))}(:\d+)?: ", text)


@pytest.mark.parametrize(
    ("experiment", "message"),
    [
        ("stop = 1.0\nstep = 0.0", r"experiment.step: 0.0 is not allowed; expected a positive step"),
        ("stop = 1.0\nstep = -0.1", r"experiment.step: -0.1 is not allowed"),
        (
            "stop = 1.05\nstep = 0.1",
            r"experiment.stop: stop - start = 1.05 is not a multiple of step = 0.1 within 1e-9",
        ),
        ("stop = 0.0\nstep = 0.1", r"experiment.stop: 0.0 is not after start = 0.0"),
        (
            'stop = 1.0\nstep = "fast"',
            r"system.toml:3: experiment.step: 'fast' is not allowed; expected a finite number in seconds",
        ),
        (
            'stop = 1.0\nstep = 0.1\nscheme = "newton"',
            r"system.toml:4: experiment.scheme: 'newton' is not allowed; expected one of 'gauss-seidel'",
        ),
        (
            'stop = 1.0\nstep = 0.1\norder = ["a", "a"]',
            r"experiment.order: \['a', 'a'\] is not a permutation",
        ),
        (
            "step = 0.1",
            r"system.toml:1: experiment.stop: missing; expected a finite number in seconds "
            r"\(the stop time, e.g. stop = 10.0\)",
        ),
    ],
)
def test_bad_experiment_gives_one_line_error(tmp_path, fmus, experiment, message):
    path = tmp_path / "system.toml"
    path.write_text(f'[experiment]\n{experiment}\n[components.a]\nfmu = "{fmus / "Lag.fmu"}"\n')
    with pytest.raises(SystemFileError, match=message) as info:
        load_system(path)
    assert "\n" not in str(info.value)


def test_stop_a_multiple_of_step_within_rounding_is_accepted(tmp_path, fmus):
    path = tmp_path / "system.toml"
    path.write_text(f'[experiment]\nstop = 0.3\nstep = 0.1\n[components.a]\nfmu = "{fmus / "Lag.fmu"}"\n')
    assert load_system(path).n_steps == 3  # 0.3/0.1 = 2.9999999999999996


def test_bad_record_section(tmp_path, fmus):
    path = write(tmp_path, fmus, '[record]\nsignals = ["b.nope"]')
    with pytest.raises(
        SystemFileError, match=r"record.signals: 'b.nope': component 'b' has no variable 'nope'"
    ):
        load_system(path)
    path = write(tmp_path, fmus, "[record]\ninterval = 0.15")
    with pytest.raises(
        SystemFileError, match=r"record.interval: 0.15 is not allowed; expected a positive multiple"
    ):
        load_system(path)


def test_not_toml_and_missing_file(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("[experiment\n")
    with pytest.raises(SystemFileError, match=r"broken.toml: not valid TOML"):
        load_system(path)
    with pytest.raises(SystemFileError, match=r"missing.toml: cannot read"):
        load_system(tmp_path / "missing.toml")


def test_overrides_are_type_checked_and_applied(fmus):
    system = load_system(SYSTEMS / "coupled_lags.toml")
    changed = apply_overrides(system, ["a.T=0.5", "experiment.stop=2.0", 'experiment.scheme="jacobi"'])
    assert (
        changed.components["a"].parameters["T"] == 0.5 and changed.stop == 2.0 and changed.scheme == "jacobi"
    )
    assert system.components["a"].parameters["T"] == 1.0  # the original is untouched
    assert "command-line overrides: a.T=0.5" in changed.text
    with pytest.raises(
        SystemFileError, match=r"--set a.T=fast: 'fast' has the wrong type; expected a real number"
    ):
        apply_overrides(system, ["a.T=fast"])
    with pytest.raises(SystemFileError, match=r"--set a.y=1: 'y' has causality output"):
        apply_overrides(system, ["a.y=1"])
    with pytest.raises(SystemFileError, match=r"--set q.T=1: unknown component 'q'"):
        apply_overrides(system, ["q.T=1"])
    with pytest.raises(SystemFileError, match=r"--set T: malformed"):
        apply_overrides(system, ["T"])
    with pytest.raises(SystemFileError, match=r"experiment.step: -1.0 is not allowed"):
        apply_overrides(system, ["experiment.step=-1.0"])


def test_jacobi_override_drops_the_order_and_says_so_and_an_override_removes_a_key(tmp_path, fmus):
    path = write(tmp_path, fmus, "", '["a.y -> b.u", "b.y -> a.u"]')
    path.write_text(path.read_text().replace("step = 0.1", 'step = 0.1\norder = ["b", "a"]'))
    system = load_system(path)
    jacobi = apply_overrides(system, ["experiment.scheme=jacobi"])
    assert jacobi.scheme == "jacobi" and jacobi.order is None
    assert validate_system(jacobi) == ["experiment.order = ['b', 'a'] is unused by the Jacobi scheme"]
    assert apply_overrides(system, ["experiment.order="]).order is None
    assert apply_overrides(system, ["a.T=3.0", "a.T="]).components["a"].parameters == {}
    with pytest.raises(SystemFileError, match=r"--set b.T=: there is no b.T to remove"):
        apply_overrides(system, ["b.T="])


def test_unconnected_inputs_are_listed(tmp_path, fmus):
    system = load_system(write(tmp_path, fmus, ""))
    assert system.unconnected_inputs() == ["a.u"]
    assert validate_system(system) == ["input a.u is not connected; it keeps its start value"]


def test_ssp_export_is_well_formed(tmp_path, fmus):
    system = load_system(SYSTEMS / "coupled_lags.toml")
    path = write_ssp(system, tmp_path / "lags.ssp")
    with zipfile.ZipFile(path) as archive:
        assert sorted(archive.namelist()) == [
            "SystemStructure.ssd",
            "resources/Lag.fmu",
            "resources/parameters.ssv",
        ]
        root = ET.fromstring(archive.read("SystemStructure.ssd"))
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription"}
    assert [c.get("name") for c in root.iterfind(".//ssd:Component", ns)] == ["a", "b"]
    connections = [
        (c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
        for c in root.iterfind(".//ssd:Connection", ns)
    ]
    assert connections == [("a", "y", "b", "u"), ("b", "y", "a", "u")]


def test_ssp_export_refuses_what_it_cannot_express(tmp_path, fmus):
    path = write(tmp_path, fmus, "decimation = 2")
    with pytest.raises(SystemFileError, match=r"components.b.decimation: 2 cannot be written to SSP 1.0"):
        write_ssp(load_system(path), tmp_path / "x.ssp")
    path = write(tmp_path, fmus, '[components.s]\npython = "plumecosim.runtime.components:StepSource"')
    with pytest.raises(SystemFileError, match=r"components.s: a Python component cannot be exported"):
        write_ssp(load_system(path), tmp_path / "x.ssp")


def test_variant_swap_and_its_parameters_in_one_call(tmp_path, fmus):
    text = (SYSTEMS / "coupled_lags.toml").read_text().replace('"../../fmus/', f'"{fmus}/')
    text += '\n[variants.b.slow]\nfmu = "' + str(fmus / "Lag.fmu") + '"\nparameters = { T = 5.0 }\n'
    path = tmp_path / "variants.toml"
    path.write_text(text)
    system = apply_overrides(load_system(path), ["b=slow", "b.x0=0.25"])
    assert system.components["b"].parameters == {"T": 5.0, "x0": 0.25}
    with pytest.raises(SystemFileError, match="unknown variant 'fast' of component 'b'"):
        apply_overrides(load_system(path), ["b=fast"])


UNIT_COMPONENTS = """
from plumecosim.runtime.components import PythonComponent, VariableInfo

CENTIMETRE = (0, 1, 0, 0, 0, 0, 0, 0, 0.01, 0.0)
METRE = (0, 1, 0, 0, 0, 0, 0, 0, 1.0, 0.0)
CELSIUS = (0, 0, 0, 0, 1, 0, 0, 0, 1.0, 273.15)
KELVIN = (0, 0, 0, 0, 1, 0, 0, 0, 1.0, 0.0)


class Source(PythonComponent):
    declared_variables = [
        VariableInfo("length", "Real", "output", "discrete", "cm", 0.0, base_unit=CENTIMETRE),
        VariableInfo("temperature", "Real", "output", "discrete", "degC", 0.0, base_unit=CELSIUS),
        VariableInfo("plain", "Real", "output", "discrete", None, 0.0),
    ]

    def initialize(self):
        self.values.update(length=250.0, temperature=20.0, plain=1.0)

    def do_step(self, t, h):
        pass


class Sink(PythonComponent):
    declared_variables = [
        VariableInfo("length", "Real", "input", "discrete", "m", 0.0, base_unit=METRE),
        VariableInfo("temperature", "Real", "input", "discrete", "K", 0.0, base_unit=KELVIN),
        VariableInfo("duration", "Real", "input", "discrete", "s", 0.0),
        VariableInfo("plain", "Real", "input", "discrete", "m", 0.0, base_unit=METRE),
    ]

    def do_step(self, t, h):
        pass
"""


def unit_system(tmp_path: Path, connections: str) -> Path:
    (tmp_path / "unit_components.py").write_text(UNIT_COMPONENTS)
    path = tmp_path / "units.toml"
    path.write_text(f"""connections = {connections}
[experiment]
stop = 0.2
step = 0.1
[components.src]
python = "unit_components:Source"
[components.sink]
python = "unit_components:Sink"
[record]
signals = ["sink.length", "sink.temperature", "sink.plain"]
""")
    return path


def test_units_of_one_base_unit_are_converted_and_one_sided_units_are_a_note(tmp_path):
    from plumecosim.runtime.master import FixedStepMaster

    path = unit_system(
        tmp_path,
        '["src.length -> sink.length", "src.temperature -> sink.temperature", "src.plain -> sink.plain"]',
    )
    system = load_system(path)
    assert (
        validate_system(system)[0] == "connection 'src.plain -> sink.plain': unit '-' -> 'm' on one side only"
    )
    result = FixedStepMaster(system).run()
    assert result.ok, result.error
    # 250 cm = 2.5 m and 20 degC = 293.15 K, by the BaseUnit factors and offsets (exact in binary up to 1 ulp)
    assert result["sink.length"][0] == pytest.approx(2.5, rel=1e-15)
    assert result["sink.temperature"][0] == pytest.approx(293.15, rel=1e-15)
    assert result["sink.plain"][0] == 1.0
    with pytest.raises(
        SystemFileError, match=r"'src.length -> sink.duration': unit 'cm' -> 's' differ in their BaseUnit"
    ):
        load_system(unit_system(tmp_path, '["src.length -> sink.duration"]'))


def test_fmu_units_carry_their_base_unit(fmus):
    from plumecosim.runtime.components import fmu_variables

    build_model(MODELS_DIR / "controller")
    n_cmd = fmu_variables(FMUS_DIR / "Controller.fmu")["n_port_cmd"]
    assert n_cmd.unit == "rev/s" and n_cmd.base_unit == (0, 0, -1, 0, 0, 0, 0, 0, 6.283185307179586, 0.0)


def test_array_connections_connect_every_element_and_sizes_must_match(tmp_path, fmus):
    build_model(MODELS_DIR / "usv")
    build_model(MODELS_DIR / "plume")
    path = tmp_path / "arrays.toml"
    body = f"""[experiment]
stop = 0.1
step = 0.05
[components.usv]
fmu = "{FMUS_DIR / "USV.fmu"}"
[components.plume]
fmu = "{FMUS_DIR / "Plume.fmu"}"
"""
    path.write_text('connections = ["usv.sensor_x -> plume.query_x", "usv.x -> plume.usv_x"]\n' + body)
    system = load_system(path)
    assert [str(c) for c in system.connections] == [
        *(f"usv.sensor_x[{i}] -> plume.query_x[{i}]" for i in range(1, 5)),
        "usv.x -> plume.usv_x",
    ]
    path.write_text('connections = ["usv.sensor_x -> plume.usv_x"]\n' + body)
    with pytest.raises(
        SystemFileError,
        match=r"'usv.sensor_x -> plume.usv_x': usv.sensor_x has 4 elements and plume.usv_x has no; "
        "expected arrays of equal size",
    ):
        load_system(path)


def test_a_base_files_fmu_paths_are_relative_to_the_base(tmp_path, fmus):
    (tmp_path / "base").mkdir()
    (tmp_path / "base" / "fmus").mkdir()
    shutil.copy(FMUS_DIR / "Lag.fmu", tmp_path / "base" / "fmus" / "Lag.fmu")
    (tmp_path / "base" / "system.toml").write_text(
        '[experiment]\nstop = 1.0\nstep = 0.1\n[components.a]\nfmu = "fmus/Lag.fmu"\n'
        '[variants.a.other]\nfmu = "fmus/Lag.fmu"\n'
    )
    (tmp_path / "derived").mkdir()
    (tmp_path / "derived" / "run.toml").write_text('base = "../base/system.toml"\n[experiment]\nstop = 2.0\n')
    system = apply_overrides(load_system(tmp_path / "derived" / "run.toml"), ["a=other"])
    assert system.components["a"].fmu == (tmp_path / "base" / "fmus" / "Lag.fmu").resolve()
    assert system.stop == 2.0
