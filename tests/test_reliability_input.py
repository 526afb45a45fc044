"""Bad input found before the run and reported as one line (issue 16).

Each case goes through ``plumecosim.cli.main`` in-process: an uncaught exception (the old code's
traceback) fails the test; a one-line ``plumecosim: error: ...`` with exit code 2 passes it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from plumecosim.cli import main
from plumecosim.mission.scenario import prepare_scenario
from plumecosim.paths import DEFAULT_SCENARIO, FMUS_DIR
from plumecosim.runtime.json_output import dumps, loads

LAGS = Path(__file__).parent / "systems" / "coupled_lags.toml"


def _one_line_error(capsys, argv: list[str], code: int = 2) -> str:
    assert main(argv) == code
    err = capsys.readouterr().err.strip()
    assert err.startswith("plumecosim: error: ") and "\n" not in err, err
    return err


@pytest.mark.parametrize(
    "override, blamed, expected",
    [
        ("experiment.stop=inf", "experiment.stop", "finite"),
        ("experiment.stop=1e12", "experiment.stop", "expected at most 1e+08"),
        ("experiment.step=1e-300", "experiment.stop", "expected at most 1e+08"),
        ("experiment.start=nan", "experiment.start", "finite"),
    ],
)
def test_run_lengths_that_cannot_run_are_one_line_naming_the_key(
    capsys, tmp_path, override, blamed, expected
):
    """Failed on the old code: inf raised OverflowError, 1e12 and 1e-300 a numpy memory/dimension
    error (tracebacks), and start = nan was blamed on experiment.stop."""
    err = _one_line_error(capsys, ["run", str(LAGS), "--quiet", "--out", str(tmp_path), "--set", override])
    assert f"{blamed}:" in err and expected in err


def _python_system(tmp_path: Path, module: str, source: str) -> Path:
    (tmp_path / f"{module}.py").write_text(source)
    system = tmp_path / "system.toml"
    system.write_text(f'[experiment]\nstop = 1.0\nstep = 0.1\n\n[components.a]\npython = "{module}:C"\n')
    return system


COMPONENT = """import sys
from plumecosim.runtime.components import PythonComponent, VariableInfo
class C(PythonComponent):
    declared_variables = [VariableInfo("x", "Real", "output", "discrete", "1", 0.0)]
    def do_step(self, t, h):
        {body}
"""


@pytest.mark.parametrize(
    "source, code, expected",
    [
        ("def f(:\n", 2, "SyntaxError"),
        ("import no_such_module_for_plumecosim\n", 2, "ModuleNotFoundError"),
        ("1 / 0\n", 2, "ZeroDivisionError"),
        (COMPONENT.format(body='self.values["x"] = "abc"'), 1, "output x = 'abc'; expected a number"),
        (COMPONENT.format(body="sys.exit(3)"), 1, "called sys.exit(3)"),
    ],
    ids=["syntax", "import", "raises-at-import", "returns-str", "sys-exit"],
)
def test_python_components_that_fail_are_one_line(capsys, tmp_path, source, code, expected):
    """Failed on the old code: SyntaxError and errors at import were tracebacks, a string output a
    numpy ValueError traceback, and sys.exit ended the run silently with no record."""
    system = _python_system(tmp_path, "comp_under_test_" + str(abs(hash(source)) % 10**8), source)
    err = _one_line_error(capsys, ["run", str(system), "--quiet", "--out", str(tmp_path / "out")], code)
    assert expected in err


def test_a_non_utf8_system_file_is_one_line(capsys, tmp_path):
    """Failed on the old code: UnicodeDecodeError traceback (run and validate)."""
    system = tmp_path / "latin1.toml"
    system.write_bytes(b"# caf\xe9\n" + LAGS.read_bytes().replace(b"../../fmus", str(FMUS_DIR).encode()))
    err = _one_line_error(capsys, ["run", str(system), "--quiet", "--out", str(tmp_path / "out")])
    assert "byte 0xe9 at offset 5 is not UTF-8" in err
    assert "is not UTF-8" in _one_line_error(capsys, ["validate", str(system)])


def test_required_inputs_must_be_a_boolean(capsys, tmp_path):
    """Failed on the old code: required_inputs = "no" was taken as true."""
    system = tmp_path / "system.toml"
    text = LAGS.read_text().replace("../../fmus", str(FMUS_DIR))
    system.write_text(text.replace("[components.b]\n", '[components.b]\nrequired_inputs = "no"\n'))
    err = _one_line_error(capsys, ["run", str(system), "--quiet", "--out", str(tmp_path / "out")])
    assert "system.toml:16: components.b.required_inputs: 'no' is not allowed; expected true or false" in err


@pytest.mark.parametrize(
    "override, expected",
    [
        (
            "scenario.transient=abc",
            "scenario.transient: 'abc' is not allowed; expected a finite number >= 0 in seconds",
        ),
        ('scenario.animate="yes"', "scenario.animate: 'yes' is not allowed; expected true or false"),
        ("scenario.snapshot_interval=-1", "scenario.snapshot_interval: -1 is not allowed"),
        ("scenario.figure_times=[0, nan]", "scenario.figure_times"),
    ],
)
def test_bad_scenario_settings_are_found_before_the_run(capsys, tmp_path, override, expected):
    """Failed on the old code: transient = abc raised a traceback after the whole run (no metrics),
    animate = "yes" was taken as true."""
    out = tmp_path / "out"
    err = _one_line_error(
        capsys, ["run", str(DEFAULT_SCENARIO), "--quiet", "--out", str(out), "--set", override]
    )
    assert expected in err
    assert not out.exists()  # nothing ran


def test_snapshot_interval_override_reaches_the_plume(tmp_path):
    """Failed on the old code: --set scenario.snapshot_interval=... was ignored (the plume kept 1 s)."""
    system = prepare_scenario(DEFAULT_SCENARIO, tmp_path / "f.bin", ["scenario.snapshot_interval=2.5"], None)
    assert system.parameter("plume", "snapshot_interval") == 2.5


def test_verify_on_a_system_without_a_controller_is_one_line(capsys):
    """Failed on the old code: it checked built-in defaults, printed FAIL and exited 0."""
    assert "no component 'controller'" in _one_line_error(capsys, ["verify", str(LAGS)])


@pytest.mark.parametrize("override", ["controller.k1=nan", "controller.k1=-1", "controller.v_d=inf"])
def test_verify_applies_the_controllers_limits(capsys, override):
    """Failed on the old code: k1 = nan ended in a numpy LinAlgError traceback."""
    err = _one_line_error(capsys, ["verify", str(DEFAULT_SCENARIO), "--set", override])
    assert f"{override.split('=')[0]} = " in err and "expected finite" in err


def _strict_loads(text: str):
    def refuse(constant: str):
        raise ValueError(f"{constant} is not JSON")

    return json.loads(text, parse_constant=refuse)


@pytest.mark.parametrize(
    "override, message",
    [
        ("plume.k=nan", "parameter k = nan must be finite and positive"),
        ("plume.boundary=5", "parameter boundary = 5 must be one of 0 (open), 1 (closed), 2 (periodic)"),
        ("usv.mass_hull=-1", "parameter mass_hull = -1 must be finite and positive"),
        ("usv.x0=inf", "parameter x0 = inf must be finite"),
        ("sensor.blank_voltage[2]=7", "parameter blank_voltage[2] = 7 must be finite and in [0, 5)"),
        ("sensor.adc_bits=30", "parameter adc_bits = 30 must be in [8, 24]"),
        ("controller.k1=inf", "parameter k1 = inf must be finite and positive"),
    ],
)
def test_every_model_refuses_a_parameter_outside_its_declared_limit(tmp_path, capsys, override, message):
    """Each model's one table (model.toml, or the rows physics/ generates for the USV and the
    Controller) declares every parameter's limit and the glue's check is generated from it. The old
    code refused most of these too, with hand-written C checks in each model's own words (the
    plume said "must be positive" without "finite", the sensor "must be in 8..24")."""
    err = _one_line_error(
        capsys, ["run", "--quiet", "--out", str(tmp_path / "out"), "--set", override], code=1
    )
    assert message in err and "Initialization Mode" in err


def test_every_parameter_of_every_model_has_a_declared_limit_in_the_generated_check():
    from plumecosim.paths import MODELS_DIR
    from plumecosim.toolchain.build import model_dirs
    from plumecosim.toolchain.model_table import load_model_table, variables_source

    for folder in model_dirs(MODELS_DIR):
        table = load_model_table(folder / "model.toml")
        generated = variables_source(table)
        for v in table.variables:
            if v.causality == "parameter" and v.type == "Real":
                assert v.limit is not None, (table.name, v.name)
            if v.limit is not None:
                assert f'"parameter {v.name} = ' in generated, (table.name, v.name)


def test_verify_applies_the_vessels_limits(capsys):
    """The vessel's table (physics/usv.py PARAMETER_LIMITS), read as the USV FMU's build reads it."""
    err = _one_line_error(capsys, ["verify", str(DEFAULT_SCENARIO), "--set", "usv.mass_hull=-1"])
    assert "vessel.mass_hull = -1.0: expected finite and positive" in err


def test_json_output_writes_non_finite_numbers_as_flagged_nulls():
    """Failed on the old code (json.dumps): NaN and Infinity, which strict JSON parsers refuse."""
    data = {"a": math.nan, "nested": {"b": [1.0, -math.inf]}, "ok": 2.0}
    parsed = _strict_loads(dumps(data))
    assert parsed == {
        "a": None,
        "nested": {"b": [1.0, None]},
        "ok": 2.0,
        "non_finite": {"a": "nan", "nested.b[1]": "-inf"},
    }


def test_json_output_loads_restores_what_dumps_flagged():
    data = {"a": math.nan, "nested": {"b": [1.0, -math.inf]}, "ok": 2.0}
    back = loads(dumps(data))
    assert math.isnan(back["a"]) and back["nested"]["b"] == [1.0, -math.inf] and back["ok"] == 2.0
    assert loads(dumps([math.inf, 1])) == [math.inf, 1] and loads(dumps({"value": 1})) == {"value": 1}


def test_a_study_runs_json_files_are_strict_json_with_nan_metrics_and_runner_time(tmp_path):
    """Failed on the old code: a study's result.json, metrics.json and manifest held NaN (the
    runner's NaN metric, and runner_time = NaN of a run that raised), which strict parsers refuse."""
    from plumecosim.studies.execution import execute_run

    runner = f"{Path(__file__).parent / 'study_runners.py'}:oscillator"
    scenario = str(Path(__file__).parent / "studies" / "oscillator_scenario.toml")
    nan_metric = execute_run(runner, scenario, ["osc.steps=0"], str(tmp_path / "nan"), 120)
    raised = execute_run(runner, scenario, ["osc.fail_k1=1"], str(tmp_path / "raised"), 120)
    assert math.isnan(nan_metric["metrics"]["decay"]) and nan_metric["status"] == "done"
    assert raised["status"] == "failed" and math.isnan(raised["runner_time"])
    files = sorted(tmp_path.rglob("*.json"))
    assert {f.name for f in files} >= {"result.json", "metrics.json"}
    for path in files:
        _strict_loads(path.read_text())
    assert (
        loads((tmp_path / "nan" / "result.json").read_text())["metrics"]["rho"]
        == nan_metric["metrics"]["rho"]
    )


def _study(tmp_path: Path, body: str) -> Path:
    study = tmp_path / "study.toml"
    head = f'[study]\nname = "s"\nscenario = "{DEFAULT_SCENARIO}"\nmetrics = ["mean_distance_to_curve_m"]\n'
    study.write_text(head + body)
    return study


@pytest.mark.parametrize(
    "body, expected",
    [
        (
            '[sample]\nn = 10000000\nbounds = { "controller.k1" = [1.0, 2.0] }\n',
            "sample.n: 10000000 is not allowed; expected an integer in [1, 100000]",
        ),
        (
            '[parameters]\n"controller.k1" = [1.0, 2.0]\n[plot]\nbound = "no_such_mod:f"\n',
            "plot.bound: cannot load 'no_such_mod:f': ModuleNotFoundError",
        ),
    ],
    ids=["huge-n", "bad-bound"],
)
def test_bad_study_files_are_found_before_any_run(capsys, tmp_path, body, expected):
    """Failed on the old code: a huge n tried to sample and allocate every run; a bad [plot] bound
    raised a traceback after all the runs."""
    out = tmp_path / "out"
    assert expected in _one_line_error(capsys, ["sweep", str(_study(tmp_path, body)), "--out", str(out)])
    assert not out.exists()


def test_sweep_on_a_folder_and_negative_max_runs_are_one_line(capsys, tmp_path):
    """Failed on the old code: a folder raised IsADirectoryError (traceback); --max-runs -3 was taken."""
    assert "not a file; expected a study file" in _one_line_error(
        capsys, ["sweep", str(tmp_path), "--out", str(tmp_path / "o")]
    )
    study = _study(tmp_path, '[parameters]\n"controller.k1" = [1.0, 2.0]\n')
    err = _one_line_error(capsys, ["sweep", str(study), "--out", str(tmp_path / "o"), "--max-runs", "-3"])
    assert "--max-runs: expected a positive integer" in err


def test_debug_prints_the_traceback_of_an_error(capsys, tmp_path):
    """Failed on the old code: there was no --debug option (argparse exit 2, no traceback)."""
    argv = ["run", str(LAGS), "--quiet", "--out", str(tmp_path), "--set", "experiment.stop=inf"]
    assert main(["--debug", *argv]) == 2
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err
    assert err.strip().endswith("in seconds (from --set experiment.stop=inf)")


def test_an_unexpected_exception_is_one_line(capsys, monkeypatch):
    """Failed on the old code: any exception that is not a PlumecosimError escaped as a traceback."""
    import plumecosim.runtime.system as system

    def broken(path):
        raise RuntimeError("a bug")

    monkeypatch.setattr(system, "load_system", broken)
    assert main(["run", str(LAGS), "--quiet"]) == 1
    err = capsys.readouterr().err.strip()
    assert err == "plumecosim: internal error: RuntimeError: a bug (--debug shows the traceback)"


def test_a_study_folder_is_resumed_only_by_the_study_file_that_made_it(capsys, tmp_path):
    """Failed on the old code: a second study file run into the folder of a first was accepted, and
    the manifest held the runs of both studies under the second one's header."""
    study = _study(tmp_path, '[parameters]\n"controller.k1" = [1.0, 2.0]\n')
    out = tmp_path / "study_out"
    out.mkdir()
    manifest = '{"study": {"name": "other", "file": "/elsewhere/other.toml"}, "runs": {}}'
    (out / "manifest.json").write_text(manifest)
    err = _one_line_error(capsys, ["sweep", str(study), "--out", str(out)])
    assert err == (
        f"plumecosim: error: {out}: the study folder of /elsewhere/other.toml, not of {study}; "
        "expected that study file (to resume it) or another --out"
    )
    assert (out / "manifest.json").read_text() == manifest
    (out / "manifest.json").write_text("{")
    err = _one_line_error(capsys, ["sweep", str(study), "--out", str(out)])
    assert err.startswith(f"plumecosim: error: {out / 'manifest.json'}: cannot be read (")


@pytest.mark.medium
@pytest.mark.parametrize("address", ["tcp://127.0.0.1:9", "garbage"])
def test_a_sweep_on_a_scheduler_that_does_not_answer_is_one_line_before_any_progress(
    capsys, tmp_path, address
):
    """Failed on the old code: a progress line, 30 s, then an internal OSError (ValueError for a
    malformed address)."""
    study = _study(tmp_path, '[parameters]\n"controller.k1" = [1.0]\n')
    err = _one_line_error(capsys, ["sweep", str(study), "--out", str(tmp_path / "o"), "--scheduler", address])
    assert err.startswith(f"plumecosim: error: --scheduler {address}: no Dask scheduler answers there (")
    # nothing of the failed client is left as this process's default (xarray's next write asked it for
    # a lock, and test_master failed in the same pytest-xdist worker)
    import dask
    from distributed.client import _get_global_client

    assert _get_global_client() is None and dask.config.get("scheduler", None) is None


@pytest.mark.parametrize("value", ["inf", "nan", "-1"])
def test_a_study_time_limit_must_be_finite_and_positive(capsys, tmp_path, value):
    """Failed on the old code with inf: each run failed with a Dask traceback (OverflowError)."""
    study = tmp_path / "study.toml"
    study.write_text(
        f'[study]\nname = "s"\nscenario = "{DEFAULT_SCENARIO}"\nmetrics = ["mean_distance_to_curve_m"]\n'
        f'time_limit = {value}\n[parameters]\n"controller.k1" = [1.0]\n'
    )
    err = _one_line_error(capsys, ["sweep", str(study), "--out", str(tmp_path / "o")])
    shown = value if value == "-1" else float(value)
    assert err.endswith(
        f"study.time_limit: {shown} is not allowed; expected a finite number in seconds (positive)"
    )


def test_a_chain_of_base_files_deeper_than_the_limit_is_one_line(capsys, tmp_path):
    """Failed on the old code: a chain 1500 deep ended in an internal RecursionError."""
    from plumecosim.runtime.system import MAX_BASE_DEPTH

    (tmp_path / "f0.toml").write_text(Path(DEFAULT_SCENARIO).read_text())
    for i in range(1, 1500):
        (tmp_path / f"f{i}.toml").write_text(f'base = "f{i - 1}.toml"\n')
    err = _one_line_error(capsys, ["validate", str(tmp_path / "f1499.toml")])
    assert err.endswith(f"is deeper than {MAX_BASE_DEPTH} files; expected at most {MAX_BASE_DEPTH}")


def test_a_sweep_into_a_study_folder_another_session_holds_is_refused(capsys, tmp_path):
    """Failed on the old code: two sweeps into one folder both ran and rewrote one manifest."""
    from plumecosim.runtime.outdir import claim

    study = _study(tmp_path, '[parameters]\n"controller.k1" = [1.0, 2.0]\n')
    out = tmp_path / "study_out"
    with claim(out, clean=False):
        (out / "manifest.json").write_text("{}")
        err = _one_line_error(capsys, ["sweep", str(study), "--out", str(out)])
    assert "in use by another plumecosim run" in err
    with claim(out, clean=False):
        assert (out / "manifest.json").exists()  # a study folder keeps the last session's files


# -- outputs checked before the work -----------------------------------------------------------------


@pytest.mark.parametrize(
    "option, where, expected",
    [
        ("--ssp", "a_folder", "a_folder: is a folder; expected the path of a file to write"),
        ("--ssp", "a_file/x.ssp", "a_file/x.ssp: cannot be written: a_file: output folder is a file; "),
        ("--osp", "a_file", "a_file: output folder is a file; expected a folder or a path to create one"),
    ],
)
def test_export_checks_where_it_writes_before_it_writes(
    capsys, tmp_path, monkeypatch, option, where, expected
):
    """Failed on the old code: each was an internal error (IsADirectoryError, NotADirectoryError,
    FileExistsError) after the system was loaded."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a_folder").mkdir()
    (tmp_path / "a_file").write_text("mine")
    err = _one_line_error(capsys, ["export", str(LAGS), option, where])
    assert err.startswith(f"plumecosim: error: {expected}")
    assert (tmp_path / "a_file").read_text() == "mine"


def test_export_makes_the_missing_folder_of_an_ssp_archive(capsys, tmp_path):
    """Failed on the old code: FileNotFoundError, an internal error."""
    assert main(["export", str(LAGS), "--ssp", str(tmp_path / "new" / "deep" / "lags.ssp")]) == 0
    assert (tmp_path / "new" / "deep" / "lags.ssp").is_file()


def test_verify_checks_its_out_before_the_checks(capsys, tmp_path):
    """Failed on the old code: an internal FileExistsError after all the checks had run (133 s). The
    error is the only line on stderr: no check ran."""
    (tmp_path / "a_file").write_text("mine")
    err = _one_line_error(capsys, ["verify", str(DEFAULT_SCENARIO), "--out", str(tmp_path / "a_file")])
    expected = "output folder is a file; expected a folder or a path to create one"
    assert err == f"plumecosim: error: {tmp_path / 'a_file'}: {expected}"


@pytest.mark.parametrize("system", [LAGS, DEFAULT_SCENARIO], ids=["system", "scenario"])
def test_a_symlink_loop_as_out_is_one_line(capsys, tmp_path, system):
    """Failed on the old code: an internal RuntimeError (Symlink loop) for a scenario."""
    (tmp_path / "loop1").symlink_to(tmp_path / "loop2")
    (tmp_path / "loop2").symlink_to(tmp_path / "loop1")
    for out in (tmp_path / "loop1", tmp_path / "loop1" / "run"):
        err = _one_line_error(capsys, ["run", str(system), "--quiet", "--out", str(out)])
        assert err.startswith(f"plumecosim: error: {out}: output folder is a symbolic link")
        assert "leads nowhere (a loop or a missing target)" in err
