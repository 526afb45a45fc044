"""All FMI 2.0 variable types through the master: Enumerations, settable starts of state outputs."""

from __future__ import annotations

from pathlib import Path

import fmpy
import numpy as np
import pytest

from plumecosim.runtime.components import VariableInfo
from plumecosim.runtime.master import FixedStepMaster
from plumecosim.runtime.system import System, SystemFileError, apply_overrides, load_system


def two_counters(tmp_path: Path, counter: Path, parameters: str) -> Path:
    path = tmp_path / "counters.toml"
    path.write_text(f"""
connections = ["a.level_out -> b.level_in", "a.level_out -> c.level_in", "a.steps -> d.level_in"]
[experiment]
stop = 0.3
step = 0.1
[components.a]
fmu = "{counter}"
parameters = {{ {parameters} }}
[components.b]
fmu = "{counter}"
[components.c]
fmu = "{counter}"
[components.d]
fmu = "{counter}"
[record]
signals = ["a.*", "b.level_seen", "c.level_in", "d.level_seen"]
""")
    return path


def test_enumeration_start_connection_and_record_equal_fmpy(tmp_path, counter):
    system = load_system(two_counters(tmp_path, counter, 'level = "high", steps = 10'))
    assert system.components["a"].parameters == {"level": 3, "steps": 10}  # item name -> its value
    result = FixedStepMaster(system).run()
    assert result.ok, result.error
    # Enumeration -> Enumeration and Enumeration/Integer connections transfer the integer values
    assert list(result["a.level_out"]) == [3] * 4 and list(result["b.level_seen"]) == [3] * 4
    assert list(result["c.level_in"]) == [3] * 4
    assert list(result["d.level_seen"]) == [10, 11, 12, 13]  # Integer output -> Enumeration input
    theirs = fmpy.simulate_fmu(
        str(counter),
        stop_time=0.3,
        step_size=0.1,
        output_interval=0.1,
        start_values={"level": 3, "steps": 10},
    )
    for name in ("level_out", "steps", "elapsed"):
        assert np.array_equal(theirs[name], result[f"a.{name}"]), name
    assert set(n for c, n in system.recorded() if c == "a") == {
        "steps",
        "elapsed",
        "level_out",
        "level_in",
        "level_seen",
    }


def test_enumeration_start_from_set_and_bad_items(tmp_path, counter):
    system = load_system(two_counters(tmp_path, counter, ""))
    assert apply_overrides(system, ["a.level=medium"]).components["a"].parameters["level"] == 2
    assert apply_overrides(system, ["a.level=2"]).components["a"].parameters["level"] == 2
    with pytest.raises(
        SystemFileError, match=r"--set a.level=loud: 'loud' is not an item of level; expected"
    ):
        apply_overrides(system, ["a.level=loud"])
    with pytest.raises(SystemFileError, match=r"--set a.level=7: 7 is not an item of level"):
        apply_overrides(system, ["a.level=7"])
    with pytest.raises(SystemFileError, match=r"--set a.elapsed=1.0: 'elapsed' has causality output"):
        apply_overrides(system, ["a.elapsed=1.0"])  # calculated output: its start is not settable


def test_record_star_leaves_out_the_independent_variable_and_constants():
    system = System(Path("x.toml"), "", 0.0, 1.0, 0.1, "jacobi", None, {}, [], ["m.*"])
    system.variables = {
        "m": {
            n: VariableInfo(n, "Real", causality, variability)
            for n, causality, variability in [
                ("time", "independent", "continuous"),
                ("g", "local", "constant"),
                ("p", "parameter", "fixed"),
                ("u", "input", "continuous"),
                ("y", "output", "continuous"),
                ("x", "local", "continuous"),
            ]
        }
    }
    assert system.recorded() == [("m", "u"), ("m", "y"), ("m", "x")]
