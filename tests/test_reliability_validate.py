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
    # measured: 39.8 MB explicit, 59.5 MB adi on one thread, 67.5 MB on two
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
