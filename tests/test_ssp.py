"""SSP 1.0 both ways: our export run by fmpy's SSP runner, and an archive made elsewhere run by us."""

from __future__ import annotations

import dataclasses
import tempfile
import zipfile
from pathlib import Path

import pytest
from fmpy.ssp.simulation import simulate_ssp
from fmpy.ssp.ssd import read_ssv
from numpy.testing import assert_allclose

from plumecosim.cli import main
from plumecosim.runtime.master import FixedStepMaster
from plumecosim.runtime.ssp import (
    CASE1_FMPY_VS_JACOBI_M,
    CASE1_GAUSS_SEIDEL_VS_JACOBI_M,
    PARAMETERS_SSV,
    load_ssp,
    write_ssp,
)
from plumecosim.runtime.system import SystemFileError, apply_overrides, load_system
from plumecosim.toolchain.build import FMUS_DIR, MODELS_DIR, build_model

SIGNALS = ["a.y", "b.y"]  # the outputs (fmpy records an input after the transfer that follows a step)


@pytest.fixture(scope="module")
def lag() -> Path:
    fmu, _ = build_model(MODELS_DIR / "lag")
    return fmu


def chain(tmp_path: Path, lag: Path, scheme: str = 'scheme = "jacobi"') -> Path:
    """a -> b -> c, every state starting at 0 (fmpy's SSP runner starts its connectors at 0)."""
    path = tmp_path / "chain.toml"
    path.write_text(
        f"""
connections = ["a.y -> b.u", "b.y -> c.u"]
[experiment]
stop = 1.0
step = 0.125
{scheme}
[components.a]
fmu = "{lag}"
parameters = {{ u = 1.0, T = 0.5 }}
[components.b]
fmu = "{lag}"
parameters = {{ T = 0.25, gain = 2.0 }}
[components.c]
fmu = "{lag}"
[record]
signals = {SIGNALS}
""".replace("'", '"')
    )
    return path


def fmpy_rows(ssp: Path, resource: str) -> dict:
    """fmpy's SSP run: its row at t holds the values after the step from t (so: at t + h)."""
    rows = simulate_ssp(str(ssp), stop_time=1.0, step_size=0.125, parameter_set=read_ssv(str(ssp), resource))
    return {name: rows[name] for name in SIGNALS}


def test_our_ssp_export_run_by_fmpy_equals_plumecosim_with_the_parameters_applied(tmp_path, lag):
    system = load_system(chain(tmp_path, lag))
    ours = FixedStepMaster(system).run()
    assert ours.ok, ours.error
    ssp = write_ssp(system, tmp_path / "chain.ssp")
    theirs = fmpy_rows(ssp, PARAMETERS_SSV)
    assert ours["b.y"][4] > 0.3  # the parameters matter: with fmpy's defaults b.y would stay 0
    for name in SIGNALS:
        # same FMU, same Jacobi exchange, same step: equal up to rounding
        assert_allclose(theirs[name], ours[name][1:], rtol=0, atol=1e-12, err_msg=name)
    # and our own reading of our archive runs the same system
    again = FixedStepMaster(load_ssp(ssp)).run()
    for name in SIGNALS:
        assert_allclose(again[name], ours[name], rtol=0, atol=0, err_msg=name)


HAND_WRITTEN = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0" name="Chain">
  <ssd:System name="Chain">
    <ssd:ParameterBindings>
      <ssd:ParameterBinding source="resources/values.ssv"/>
    </ssd:ParameterBindings>
    <ssd:Elements>
      <ssd:Component name="a" source="resources/Lag.fmu" type="application/x-fmu-sharedlibrary">
        <ssd:Connectors>
          <ssd:Connector name="y" kind="output"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
      <ssd:Component name="b" source="resources/Lag.fmu">
        <ssd:Connectors>
          <ssd:Connector name="u" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="y" kind="output"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
      <ssd:Component name="c" source="resources/Lag.fmu">
        <ssd:Connectors>
          <ssd:Connector name="u" kind="input"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="a" startConnector="y" endElement="b" endConnector="u"/>
      <ssd:Connection startElement="b" startConnector="y" endElement="c" endConnector="u"/>
    </ssd:Connections>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0.0" stopTime="1.0"/>
</ssd:SystemStructureDescription>
"""

VALUES = """<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0"
    name="values">
  <ssv:Parameters>
    <ssv:Parameter name="a.u"><ssv:Real value="1.0"/></ssv:Parameter>
    <ssv:Parameter name="a.T"><ssv:Real value="0.5"/></ssv:Parameter>
    <ssv:Parameter name="b.T"><ssv:Real value="0.25"/></ssv:Parameter>
    <ssv:Parameter name="b.gain"><ssv:Real value="2.0"/></ssv:Parameter>
  </ssv:Parameters>
</ssv:ParameterSet>
"""


def hand_written(tmp_path: Path, lag: Path, values: str = VALUES) -> Path:
    ssp = tmp_path / "hand.ssp"
    with zipfile.ZipFile(ssp, "w") as archive:
        archive.writestr("SystemStructure.ssd", HAND_WRITTEN)
        archive.writestr("resources/values.ssv", values)
        archive.write(lag, "resources/Lag.fmu")
    return ssp


def test_an_ssp_written_elsewhere_runs_in_plumecosim_and_equals_fmpy(tmp_path, lag):
    ssp = hand_written(tmp_path, lag)
    system = load_ssp(ssp)
    # step: a hundredth of the DefaultExperiment, as fmpy's simulate_ssp takes by default
    assert (system.start, system.stop, system.step, system.scheme) == (0.0, 1.0, 0.01, "jacobi")
    assert system.components["b"].parameters == {"T": 0.25, "gain": 2.0}
    system.step = 0.125
    system.record_signals = SIGNALS
    ours = FixedStepMaster(system).run()
    assert ours.ok, ours.error
    theirs = fmpy_rows(ssp, "resources/values.ssv")
    for name in SIGNALS:
        assert_allclose(theirs[name], ours[name][1:], rtol=0, atol=1e-12, err_msg=name)


def test_an_ssp_gets_the_checks_of_a_system_file(tmp_path, lag):
    bad = VALUES.replace('name="b.gain"', 'name="b.gian"')
    with pytest.raises(SystemFileError, match=r"hand.ssp: components.b.parameters.gian: no variable 'gian'"):
        load_ssp(hand_written(tmp_path, lag, bad))
    (tmp_path / "empty.ssp").write_bytes(b"")
    with pytest.raises(SystemFileError, match=r"empty.ssp: cannot read the SSP archive"):
        load_ssp(tmp_path / "empty.ssp")


def test_export_run_and_info_commands(tmp_path, lag, capsys):
    toml = chain(tmp_path, lag)
    assert main(["export", str(toml), "--ssp", str(tmp_path / "x.ssp"), "--osp", str(tmp_path / "osp")]) == 0
    assert (tmp_path / "osp" / "OspSystemStructure.xml").is_file()
    assert main(["run", str(tmp_path / "x.ssp"), "--out", str(tmp_path / "out"), "--quiet"]) == 0
    assert capsys.readouterr().out.splitlines()[-1].startswith("ok: 8 steps to t = 1 s")
    assert main(["export", str(toml)]) == 2
    assert "nothing to write; expected --ssp" in capsys.readouterr().err
    assert main(["info", str(FMUS_DIR / "Lag.fmu")]) == 0
    out = capsys.readouterr().out
    assert "Co-Simulation (Lag): canHandleVariableCommunicationStepSize" in out
    assert any(
        line.split()[:6] == ["T", "parameter", "fixed", "Real", "s", "1.0"] for line in out.splitlines()
    )


def test_a_unit_converting_connection_is_not_exported(tmp_path, lag):
    system = load_system(chain(tmp_path, lag))
    system.connections[0] = dataclasses.replace(system.connections[0], scale=0.01)
    with pytest.raises(SystemFileError, match=r"'a.y -> b.u' converts between units \(x 0.01 \+ 0\)"):
        write_ssp(system, tmp_path / "x.ssp")


GAUSS_SEIDEL = 'scheme = "gauss-seidel"\norder = ["a", "b", "c"]'
SCHEME_NOTE_OSP = (
    "plumecosim: note: libcosim runs the components in parallel (Jacobi); this system's gauss-seidel order "
    "is not in the export: against `plumecosim run` the paths differ (Case 1: "
    f"{CASE1_GAUSS_SEIDEL_VS_JACOBI_M:g} m at the end; `--set experiment.scheme=jacobi` runs ours as "
    "libcosim does)"
)


def export(capsys, *args: str) -> tuple[list[str], list[str]]:
    """``plumecosim export ARGS``: its stdout and stderr lines."""
    assert main(["export", *args]) == 0
    captured = capsys.readouterr()
    return captured.out.splitlines(), captured.err.splitlines()


def test_export_says_in_one_note_what_it_drops_of_the_scheme(tmp_path, lag, capsys):
    gauss_seidel = str(chain(tmp_path, lag, GAUSS_SEIDEL))
    _, err = export(capsys, gauss_seidel, "--osp", str(tmp_path / "osp"))
    assert err == [SCHEME_NOTE_OSP]
    _, err = export(capsys, gauss_seidel, "--ssp", str(tmp_path / "gs.ssp"), "--osp", str(tmp_path / "osp2"))
    scheme = [line for line in err if "gauss-seidel" in line]
    assert scheme == [
        "plumecosim: note: libcosim and fmpy run the components in parallel (Jacobi); this system's "
        "gauss-seidel order is in the SSP archive only as a plumecosim annotation (SSP 1.0 has no master "
        "algorithm; `plumecosim run` of the archive follows it), not in the OSP structure: against "
        f"`plumecosim run` the paths differ (Case 1: {CASE1_GAUSS_SEIDEL_VS_JACOBI_M:g} m at the end; "
        "`--set experiment.scheme=jacobi` runs ours as libcosim does)"
    ]
    # a Jacobi system loses nothing of its scheme: no scheme note
    jacobi = str(chain(tmp_path, lag))
    _, err = export(capsys, jacobi, "--osp", str(tmp_path / "osp3"))
    assert err == []
    _, err = export(
        capsys, jacobi, "--set", "experiment.scheme=gauss-seidel", "--osp", str(tmp_path / "osp4")
    )
    assert err == [SCHEME_NOTE_OSP]


def test_the_ssp_archive_keeps_the_scheme_for_plumecosim(tmp_path, lag):
    """Our annotation carries scheme and order; ``plumecosim run x.ssp`` runs as ``run x.toml``."""
    system = load_system(chain(tmp_path, lag, GAUSS_SEIDEL))
    ours = FixedStepMaster(system).run()
    again = load_ssp(write_ssp(system, tmp_path / "gs.ssp"))
    assert (again.scheme, again.order) == ("gauss-seidel", ["a", "b", "c"])
    result = FixedStepMaster(again).run()
    for name in SIGNALS:
        assert_allclose(result[name], ours[name], rtol=0, atol=0, err_msg=name)
    # Gauss-Seidel differs from Jacobi here (b sees a's new output within the step)
    jacobi = FixedStepMaster(load_system(chain(tmp_path, lag))).run()
    assert abs(jacobi["b.y"][-1] - ours["b.y"][-1]) > 1e-3


def test_fmpy_applies_the_parameters_with_the_line_export_prints(tmp_path, lag, capsys):
    """fmpy's simulate_ssp applies no ParameterBinding of an archive (fmpy 0.3.32 and its main branch:
    only a ``parameter_set`` argument); the line export prints gives it the system's parameters, start,
    stop and step, and a parameter changed for the export changes fmpy's result, equal to ours."""
    toml = str(chain(tmp_path, lag))
    results = {}
    for gain in (2.0, 3.0):
        ssp = tmp_path / f"gain{gain:g}.ssp"
        out, err = export(capsys, toml, "--set", f"b.gain={gain}", "--ssp", str(ssp))
        assert out[0] == f"SSP archive: {ssp}"
        label, _, code = out[1].partition(": ")
        assert label == "fmpy (it applies no SSP parameter binding itself)"
        scope: dict = {}
        exec(code, scope)
        results[gain] = scope["rows"]
        assert len(results[gain]) == 8  # stop and step from the system, not fmpy's 1 s / 100
        ours = FixedStepMaster(apply_overrides(load_system(toml), [f"b.gain={gain}"])).run()
        for name in SIGNALS:
            assert_allclose(results[gain][name], ours[name][1:], rtol=0, atol=1e-12, err_msg=name)
        assert err == [
            "plumecosim: note: fmpy's simulate_ssp starts every connection at 0 (it exchanges nothing before "
            f"the first step) and runs Jacobi: against our Jacobi run its path differs (Case 1: "
            f'{CASE1_FMPY_VS_JACOBI_M:g} m at the end; README, "Other masters on the export")'
        ]
    assert results[3.0]["b.y"][-1] == pytest.approx(1.5 * results[2.0]["b.y"][-1], rel=1e-12)


def test_export_notes_a_component_name_fmpy_cannot_tell_from_another(tmp_path, lag, capsys, monkeypatch):
    """fmpy's set_parameters takes every parameter whose name starts with the component's name: with
    components 'a' and 'ab', 'ab.T' goes to 'a' as '.T' and fmpy fails; export says so beforehand."""
    path = tmp_path / "prefix.toml"
    path.write_text(
        f"""
connections = ["a.y -> ab.u"]
[experiment]
stop = 1.0
step = 0.125
scheme = "jacobi"
[components.a]
fmu = "{lag}"
[components.ab]
fmu = "{lag}"
parameters = {{ T = 0.25 }}
"""
    )
    out, err = export(capsys, str(path), "--ssp", str(tmp_path / "prefix.ssp"))
    assert err[-1] == (
        "plumecosim: note: fmpy matches parameters to components by name prefix: it gives ab.T to 'a' too "
        "(as '.T') and fails with a KeyError; expected no component name that begins another's ('a', 'ab')"
    )
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # fmpy leaves its unzipped FMUs when it fails
    with pytest.raises(KeyError, match=r"'\.T'"):
        exec(out[1].partition(": ")[2], {})
