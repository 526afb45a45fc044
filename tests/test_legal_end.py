"""Legal ends of a run: fmi2Discard with fmi2Terminated ends it normally; other statuses are named errors."""

from __future__ import annotations

import fmpy
import numpy as np
import pytest
from numpy.testing import assert_allclose

from plumecosim.cli import main
from plumecosim.runtime.components import FMIError, FMUComponent
from plumecosim.runtime.master import FixedStepMaster
from plumecosim.runtime.system import load_system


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
