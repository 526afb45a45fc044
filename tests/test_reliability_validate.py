"""``plumecosim validate`` finds what ``run`` would hit (issue 16, Build item 7): every component set
up and initialized with the file's parameters in a child process, every variant loaded, the step
count, and the memory measured against what the machine has."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from plumecosim.cli import main
from plumecosim.paths import DEFAULT_SCENARIO, FMUS_DIR
from plumecosim.runtime.system import load_system
from plumecosim.runtime.trial import memory_problem, record_bytes, trial_initialize

LAGS = Path(__file__).parent / "systems" / "coupled_lags.toml"


@pytest.mark.medium
@pytest.mark.parametrize(
    "override, message",
    [
        ("controller.k1=nan", "parameter k1 = nan must be finite and positive"),
        ("plume.source_x=1000", "the source must lie inside the domain"),
        ("plume.dx=0.3", "must divide the domain"),
    ],
)
def test_validate_initializes_every_component_with_the_files_parameters(capsys, override, message):
    """Failed on the old code: validate said "system file is valid" and run then failed in the
    model's own parameter check at initialization."""
    assert main(["validate", str(DEFAULT_SCENARIO), "--set", override]) == 2
    captured = capsys.readouterr()
    assert message in captured.out and "system file is valid" not in captured.out
    assert "problem(s) found" in captured.err


@pytest.mark.medium
@pytest.mark.parametrize(
    ("overrides", "fields", "threads"),
    # the explicit scheme keeps 2 fields, adi 3 (validate prints the megabytes)
    [(["plume.scheme=0"], 2, 1), (["plume.threads=1"], 3, 1), (["plume.threads=2"], 3, 2)],
)
def test_validate_measures_a_fine_plume_and_estimates_its_spin_up_without_running_it(
    capsys, overrides, fields, threads
):
    """dx = 0.05 m: the plume maps its padded fields, (1600 + 4)^2 cells x 8 bytes each (two for the
    explicit scheme, three for adi; the library and bookkeeping add < 5 %, and each OpenMP thread
    beyond the first its 8 MiB stack), and its spin-up is timed on a fraction of it."""
    sets = [x for o in ["plume.dx=0.05", *overrides] for x in ("--set", o)]
    assert main(["validate", str(DEFAULT_SCENARIO), *sets]) == 0
    out = capsys.readouterr().out
    found = re.search(
        r"component plume: initializes: ([\d.]+) MB, ([\d.e+]+) s \(estimated from ([\d.e-]+) %", out
    )
    assert found, out
    expected = fields * 1604**2 * 8 / 2**20 + 8 * (threads - 1)
    assert expected <= float(found[1]) <= 1.05 * expected
    assert float(found[3]) < 10 and float(found[2]) > 10  # only a small part of a long spin-up ran
    assert "1200 steps of 0.05 s" in out and "system file is valid" in out


def test_validate_loads_every_variant(tmp_path, capsys):
    """Failed on the old code: a [variants.*] option that cannot load was found only by a run with
    --set comp=option."""
    system = tmp_path / "variants.toml"
    system.write_text(
        LAGS.read_text().replace("../../fmus/Lag.fmu", str(FMUS_DIR / "Lag.fmu"))
        + '\n[variants.b.broken]\npython = "no_such_module:Nothing"\n'
        + f'\n[variants.b.fine]\nfmu = "{FMUS_DIR / "Lag.fmu"}"\nparameters = {{ T = 2.0 }}\n'
    )
    assert main(["validate", str(system)]) == 2
    out = capsys.readouterr().out
    assert "variant b=broken:" in out and "No module named 'no_such_module'" in out
    assert "variant b=fine" not in out


def test_trial_reports_a_child_that_dies_instead_of_dying(tmp_path):
    """A component whose initialization kills the process (here: os._exit in a Python component)
    is reported as a failed trial, and validate's own process goes on."""
    (tmp_path / "dies.py").write_text(
        "import os\nfrom plumecosim.runtime.components import PythonComponent, VariableInfo\n"
        "class Dies(PythonComponent):\n"
        "    declared_variables = [VariableInfo('y', 'Real', 'output', start=0.0)]\n"
        "    def initialize(self):\n        os.kill(os.getpid(), 9)\n"
        "    def do_step(self, t, h):\n        pass\n"
    )
    system = tmp_path / "dies.toml"
    system.write_text(
        '[experiment]\nstart = 0.0\nstop = 1.0\nstep = 0.1\n[components.d]\npython = "dies:Dies"\n'
    )
    trials = trial_initialize(system)
    assert "killed by signal 9" in trials[-1].error


def test_memory_beyond_what_is_available_is_a_problem():
    system = load_system(DEFAULT_SCENARIO)
    rows, signals = 1200 + 1, len(system.recorded()) + 1  # every step recorded, and the time
    assert record_bytes(system) == rows * signals * 8
    assert "needs about 10 MB" in memory_problem(10 * 2**20, 12 * 2**20)  # more than 80 % of it
    assert memory_problem(9 * 2**20, 12 * 2**20) == ""
    assert memory_problem(10 * 2**20, None) == ""  # no /proc/meminfo: nothing to compare


# -- validate = what run will hit (issue 31, item 6) -------------------------------------------------


def test_validate_refuses_a_scenario_run_cannot_start(tmp_path, capsys):
    """Failed on the old code: validate said "system file is valid" for a [scenario] file without a
    plume, and run then blamed a --set plume.snapshot_file the user never typed."""
    scenario = tmp_path / "no_plume.toml"
    scenario.write_text(
        f'[scenario]\ntitle = "t"\n[experiment]\nstop = 2.0\nstep = 0.05\n'
        f'[components.usv]\nfmu = "{FMUS_DIR / "USV.fmu"}"\n'
    )
    expected = (
        f"plumecosim: error: {scenario}: [scenario]: a mission needs the components usv, plume, sensor, "
        "controller; missing plume, sensor, controller (found usv); expected them, or a system file "
        "without [scenario] (run as a plain system)"
    )
    for command in (["validate", str(scenario)], ["run", str(scenario), "--out", str(tmp_path / "o")]):
        assert main(command) == 2
        assert capsys.readouterr().err.strip() == expected


def _aliased_lag(tmp_path: Path, output_reference: str) -> Path:
    """Lag.fmu with its output ``y`` given the value reference ``output_reference``."""
    import zipfile

    fmu = tmp_path / "LagAlias.fmu"
    with zipfile.ZipFile(FMUS_DIR / "Lag.fmu") as source, zipfile.ZipFile(fmu, "w") as target:
        for item in source.infolist():
            data = source.read(item)
            if item.filename == "modelDescription.xml":
                old = b'name="y" valueReference="4"'
                assert old in data
                data = data.replace(old, f'name="y" valueReference="{output_reference}"'.encode())
            target.writestr(item, data)
    system = tmp_path / "lags.toml"
    system.write_text(LAGS.read_text().replace("../../fmus/Lag.fmu", str(fmu)))
    return system


def test_validate_and_run_refuse_an_output_aliased_with_a_parameter(tmp_path, capsys):
    """Failed on the old code: an output sharing a parameter's value reference passed validate, and
    the run reported the parameter's value as the output, status ok."""
    system = _aliased_lag(tmp_path, "0")
    problem = (
        "Real value reference 0 is shared by T (parameter), y (output); expected a parameter or input "
        "to have a value reference of its own"
    )
    assert main(["validate", str(system)]) == 2
    assert f"LagAlias.fmu: {problem}" in capsys.readouterr().out
    assert main(["run", str(system), "--quiet", "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.strip() == f"plumecosim: error: {tmp_path / 'LagAlias.fmu'}: {problem}"


def test_only_alias_sets_with_a_parameter_or_input_and_another_variable_are_problems():
    from types import SimpleNamespace as V

    from plumecosim.runtime.fmu_vetting import alias_problems

    def description(*variables):
        return V(
            modelVariables=[V(name=n, type=t, valueReference=r, causality=c) for n, t, r, c in variables]
        )

    assert alias_problems(description(("a", "Real", 1, "output"), ("b", "Real", 1, "output"))) == []
    assert alias_problems(description(("a", "Real", 1, "input"), ("b", "Integer", 1, "output"))) == []
    assert alias_problems(description(("a", "Real", 1, "input"), ("b", "Real", 1, "input")))
    assert alias_problems(description(("a", "Real", 1, "local"), ("b", "Real", 1, "output"))) == []
    assert alias_problems(description(("a", "Real", 1, "parameter"), ("b", "Real", 1, "local")))


@pytest.mark.parametrize("control", ["\n", "\x1b", "\x00", "\t", "\x7f"])
def test_a_set_with_a_control_character_is_refused(capsys, control):
    """Failed on the old code: a newline in a --set value kept the first line and dropped the rest."""
    item = f"controller.k2=0.5{control}3"
    assert main(["validate", str(DEFAULT_SCENARIO), "--set", item]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        f"plumecosim: error: --set {item!r}: control character U+{ord(control):04X} at position 17; "
        "expected KEY=VALUE on one line of printable characters"
    )


@pytest.mark.parametrize("command", ["validate", "run", "verify"])
def test_a_fifo_as_the_system_is_one_line_and_does_not_block(tmp_path, command):
    """The issue's case: validate blocked forever reading a FIFO. Run in a child with a timeout, so
    that a block fails the test instead of hanging it."""
    import os
    import subprocess
    import sys

    fifo = tmp_path / "system.toml"
    os.mkfifo(fifo)
    done = subprocess.run(
        [sys.executable, "-m", "plumecosim", command, str(fifo)], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        f"plumecosim: error: {fifo}: not a file; expected a scenario file (TOML)"
    ]
