"""The command line: help everywhere, meaningful exit codes, one-line errors, no tracebacks."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from plumecosim.cli import COMMANDS, main
from plumecosim.schema import ConfigError
from plumecosim.toolchain.build import FMUS_DIR, MODELS_DIR, build_model

SYSTEMS = Path(__file__).parent / "systems"


@pytest.fixture(scope="module")
def fmus() -> Path:
    """Only the Lag FMU is needed: build just it, so a broken model elsewhere cannot fail these tests."""
    build_model(MODELS_DIR / "lag")
    return FMUS_DIR


@pytest.mark.parametrize("command", [[], *[[name] for name, _ in COMMANDS]])
def test_help_on_every_command(command, capsys):
    with pytest.raises(SystemExit) as info:
        main([*command, "--help"])
    assert info.value.code == 0
    assert "usage: plumecosim" in capsys.readouterr().out


def test_usage_error_exits_2(capsys):
    with pytest.raises(SystemExit) as info:
        main(["run", "--no-such-option"])
    assert info.value.code == 2
    assert "unrecognized arguments" in capsys.readouterr().err


def test_missing_file_is_one_line_error(capsys):
    assert main(["run", "no/such/file.toml"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        "plumecosim: error: no/such/file.toml: no such file, nor a bundled scenario of that name; expected "
        "a scenario file (TOML) or one of paper_case1, paper_case2, patchy_case1, patchy_case2, "
        "sensor_faults_case1, tidal_case1, tidal_shore_case1, wash_case1 (`plumecosim list`)"
    )


@pytest.mark.medium
def test_bundled_files_by_name_from_any_folder(tmp_path, monkeypatch, capsys):
    """``plumecosim run paper_case2`` and the like: a name (or scenarios/NAME.toml) that is no file in
    the working folder is the bundled file; a near miss gets the nearest name."""
    from plumecosim.paths import DATA_DIR
    from plumecosim.schema import BUNDLED_FOLDERS, bundled, file_or_bundled

    monkeypatch.chdir(tmp_path)
    for kind, folder in BUNDLED_FOLDERS.items():
        files = sorted((DATA_DIR / folder).glob("*.toml"))
        assert files and bundled(kind) == {p.stem: p for p in files}
        for path in files:
            for given in (path.stem, path.name, f"{folder}/{path.name}"):
                assert file_or_bundled(given, kind) == path
    (tmp_path / "paper_case2").mkdir()  # a run folder named like it: no file, the name still counts
    assert file_or_bundled("paper_case2", "scenario") == bundled("scenario")["paper_case2"]
    (tmp_path / "mine.toml").mkdir()
    with pytest.raises(ConfigError, match="mine.toml: not a file; expected a scenario file"):
        file_or_bundled("mine.toml", "scenario")
    assert main(["validate", "paper_case1"]) == 0
    assert "system file is valid" in capsys.readouterr().out
    assert main(["falsify", "case11", "--out", "f"]) == 2
    assert "did you mean 'case1'?" in capsys.readouterr().err
    assert main(["list", "specs"]) == 0
    listed = capsys.readouterr().out.splitlines()
    assert listed[0] == "specs:" and [line.split()[0] for line in listed[1:]] == list(bundled("spec"))
    assert main(["list", "spec", "scenarios"]) == 0 and main(["list", "specz"]) == 2
    assert "did you mean 'spec" in capsys.readouterr().err


def test_run_writes_results_and_exits_0(tmp_path, fmus, capsys):
    out = tmp_path / "out"
    code = main(
        ["run", str(SYSTEMS / "coupled_lags.toml"), "--out", str(out), "--set", "experiment.stop=1.0"]
    )
    assert code == 0
    assert "ok: 100 steps to t = 1 s" in capsys.readouterr().out
    data = np.genfromtxt(out / "results.csv", delimiter=",", names=True)
    assert data["time"][-1] == pytest.approx(1.0) and len(data) == 101


def test_bad_system_file_exits_2_with_one_line(tmp_path, fmus, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text((SYSTEMS / "coupled_lags.toml").read_text().replace("b.y -> a.u", "b.y -> a.T"))
    bad.write_text(bad.read_text().replace("../../fmus", str(fmus)))
    code = main(["run", str(bad), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2
    assert (
        err.startswith("plumecosim: error: ")
        and err.count("\n") == 1
        and "a.T has causality parameter" in err
    )


def test_failed_run_exits_1(tmp_path, fmus, capsys):
    code = main(
        ["run", str(SYSTEMS / "coupled_lags.toml"), "--out", str(tmp_path / "o"), "--set", "a.T=-2.0"]
    )
    err = capsys.readouterr().err
    assert code == 1
    assert (
        "run failed: component 'a': fmi2GetReal in Initialization Mode failed at t = 0 s" in err
        and err.count("\n") == 1
    )


def test_validate_system_and_fmus(fmus, capsys):
    assert main(["validate", str(SYSTEMS / "coupled_lags.toml")]) == 0
    out = capsys.readouterr().out
    assert "Lag.fmu: no problems found" in out and "system file is valid" in out


def test_build_named_model_and_unknown_name(fmus, capsys):
    assert main(["build", "Lag"]) == 0
    assert "Lag.fmu" in capsys.readouterr().out
    assert main(["build", "NoSuchModel"]) == 2


def test_entry_point_no_traceback(tmp_path):
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "plumecosim.cli",
            "run",
            str(tmp_path / "missing.toml"),
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 2
    assert "Traceback" not in done.stderr and done.stderr.startswith("plumecosim: error: ")


def test_a_module_registers_as_a_subcommand(monkeypatch, capsys):
    import types

    from plumecosim import cli

    module = types.ModuleType("hello", "Say hello.\n\nLonger text.")
    module.add_arguments = lambda parser: parser.add_argument("--who", default="world")
    module.main = lambda args: print(f"hello {args.who}") or 0
    monkeypatch.setattr(cli, "COMMANDS", [*cli.COMMANDS, ("hello", module)])
    assert main(["hello", "--who", "lead"]) == 0
    assert capsys.readouterr().out == "hello lead\n"
    assert "Say hello." in cli.make_parser().format_help()


HEAVY = ("casadi", "matplotlib", "xarray", "dask", "netCDF4", "fmpy", "scipy")


@pytest.mark.parametrize("argv", [["--help"], ["build"], ["verify", "--help"], ["sweep", "--help"], ["list"]])
def test_light_commands_import_nothing_heavy(fmus: Path, argv: list[str]) -> None:
    """``--help`` and an up-to-date ``build`` load none of the heavy packages (start-up cost)."""
    result = subprocess.run(
        [sys.executable, "-X", "importtime", "-m", "plumecosim", *argv], capture_output=True, text=True
    )
    assert result.returncode == 0, result.stderr[-2000:]
    imported = {line.rsplit("|", 1)[-1].strip().split(".")[0] for line in result.stderr.splitlines()}
    assert imported & set(HEAVY) == set()
    assert "plumecosim" in imported


def test_a_new_project_loads_runs_and_ships_its_fmus_wherever_it_is_moved(tmp_path, capsys):
    """``plumecosim new DIR --from paper_case2``: the scenario and its base, a study, a spec and a
    space naming each other; the package's FMUs by bare name; moved elsewhere, it still loads, its
    worlds run and a study's bundle carries the FMUs."""
    import shutil

    from plumecosim.mission.scenario import run_for_spec
    from plumecosim.mission.spec import load_spec
    from plumecosim.paths import FMUS_DIR
    from plumecosim.runtime.system import load_system
    from plumecosim.studies.space import load_space
    from plumecosim.studies.study_file import load_study
    from plumecosim.studies.warm import study_bundle

    assert main(["new", str(tmp_path / "mine"), "--from", "paper_case2"]) == 0
    assert "next: plumecosim run" in capsys.readouterr().out
    shutil.move(tmp_path / "mine", tmp_path / "moved")
    project = tmp_path / "moved"
    assert sorted(p.name for p in project.iterdir()) == [
        "paper_case1.toml",
        "paper_case2.toml",
        "space.toml",
        "spec.toml",
        "study.toml",
    ]
    system = load_system(project / "paper_case2.toml")
    assert {spec.fmu.parent for spec in system.components.values()} == {FMUS_DIR}
    assert load_study(project / "study.toml").scenario == project / "paper_case2.toml"
    space = load_space(project / "space.toml")
    assert (space.scenario, space.spec) == (project / "paper_case2.toml", project / "spec.toml")
    point = space.decode(space.sample(1)[0])
    metrics = run_for_spec(space.scenario, tmp_path / "run", list(point.overrides), (), load_spec(space.spec))
    assert metrics["status"] == "ok" and metrics["spec"]["requirements"]
    bundle = study_bundle(project / "paper_case2.toml", "plumecosim.mission.scenario:run_scenario")
    assert bundle["files"]["USV.fmu"] == (FMUS_DIR / "USV.fmu").read_bytes()
    assert main(["new", str(project)]) == 2  # not onto a project
    assert "exists and is not an empty folder" in capsys.readouterr().err


def test_overrides_that_cannot_mean_what_they_say_are_one_line_errors(tmp_path, capsys):
    """Before: ``--set controller.k2 0.5`` said "0.5: no such file"; ``--set controller.x=3`` (an input
    the vessel drives every step) ran, exit 0; a typo listed ~100 names with no suggestion."""
    out = str(tmp_path / "out")
    cases = {
        ("--set", "controller.k2", "0.5"): "--set controller.k2: no '=' in it; expected KEY=VALUE, e.g. "
        "--set controller.k2=0.5 (a value after a space is read as the next argument)",
        ("--set", "controller.x=3"): "--set controller.x=3: an input driven by usv.x -> controller.x, which "
        "sets it at every step; expected a parameter or an unconnected input",
        ("--set", "controller.k3=3"): "--set controller.k3=3: no variable 'k3' in this component; did you "
        "mean 'k'? the nearest of its",
    }
    for argv, message in cases.items():
        assert main(["run", "--out", out, "-q", *argv]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1 and len(err) < 300, err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("argv", [["--print-completion", "bash"], ["list"]])
def test_a_closed_pipe_ends_quietly(argv):
    """``plumecosim ... | head -1``: before, a BrokenPipeError traceback or an internal error. The
    reader here (``true``) has gone before Python has even started."""
    command = f"{sys.executable} -m plumecosim {' '.join(argv)} | true"
    done = subprocess.run(["bash", "-c", f"set -o pipefail; {command}"], capture_output=True, text=True)
    assert done.returncode == 0 and done.stderr == "", done


def test_a_broken_pipe_that_is_not_stdout_is_an_internal_error(monkeypatch, capsys):
    """Before: any BrokenPipeError (a dead worker's pipe in a run) was taken for the reader of stdout
    leaving: exit 0, no message, the run's folder never marked."""
    import plumecosim.cli as cli

    def broken(args):
        raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr(dict(cli.COMMANDS)["validate"], "main", broken)
    assert main(["validate"]) == 1
    assert capsys.readouterr().err == (
        "plumecosim: internal error: BrokenPipeError: [Errno 32] Broken pipe (--debug shows the traceback)\n"
    )


def test_a_transient_longer_than_half_the_run_is_a_note(tmp_path, capsys):
    """Before: a stop shorter than the transient shortened it silently."""
    assert main(["run", "--out", str(tmp_path / "run"), "-q", "--set", "experiment.stop=10"]) == 0
    err = capsys.readouterr().err
    note = "scenario.transient = 20 s is more than half the 10 s run: the metrics skip its first 5 s instead"
    assert f"plumecosim: note: {note}" in err
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["notes"] == [note] and metrics["transient_s"] == 5.0
    assert main(["run", "--out", str(tmp_path / "full"), "-q", "--set", "experiment.stop=40"]) == 0
    assert "note:" not in capsys.readouterr().err
    assert "notes" not in json.loads((tmp_path / "full" / "metrics.json").read_text())


@pytest.mark.parametrize(
    "override, suggestion",
    [
        ("controllr.k2=1", "unknown component 'controllr'; did you mean 'controller'? expected experiment"),
        ("controller=robst", "unknown variant 'robst' of component 'controller'; did you mean 'robust'?"),
        (
            "experiment.stpo=3",
            "experiment.stpo: unknown key; did you mean 'stop'? expected one of start, stop",
        ),
        ("scenario.transint=3", "scenario.transint: unknown key; did you mean 'transient'? expected one of"),
    ],
)
def test_a_misspelt_component_variant_or_key_gets_the_nearest_name(capsys, override, suggestion):
    """Issue 30, item 5: "did you mean" on every name; these listed the names without one."""
    assert main(["validate", "paper_case1", "--set", override]) == 2
    err = capsys.readouterr().err.strip()
    assert suggestion in err and len(err.splitlines()) == 1


def test_a_misspelt_table_of_a_system_file_gets_the_nearest_name(tmp_path, capsys):
    (tmp_path / "bad.toml").write_text("[experimnt]\nstop = 1\n")
    assert main(["validate", str(tmp_path / "bad.toml")]) == 2
    assert "experimnt: unknown key; did you mean 'experiment'? expected one of" in capsys.readouterr().err
