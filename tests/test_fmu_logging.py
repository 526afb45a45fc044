"""FMU log messages reach the right place, and never a freed callback.

fmpy's C logger proxy keeps one global Python callback; a component that registered its own and
was then garbage-collected used to crash (segfault) the next FMU that logged. Run in a subprocess
so that a crash is a failed test, not a dead test session.
"""

import subprocess
import sys
import textwrap
from pathlib import Path

SCRIPT = textwrap.dedent(
    """
    import gc, sys
    import fmpy
    from fmpy.fmi2 import FMU2Slave
    from plumecosim.runtime.components import FMUComponent

    lag = sys.argv[1]
    for _ in range(3):
        component = FMUComponent("a", lag)
        component.setup(0.0, 1.0, {"T": 1.0})
        component.free()
        del component
        gc.collect()
    description = fmpy.read_model_description(lag)
    slave = FMU2Slave(guid=description.guid, unzipDirectory=fmpy.extract(lag),
                      modelIdentifier="Lag", instanceName="plain")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.setReal([0], [-1.0])  # T = -1 is refused with a logged message
    try:
        slave.exitInitializationMode()
    except Exception:
        print("refused")
    """
)


def test_log_after_a_component_is_gone_does_not_crash(fmus: Path) -> None:
    run = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(fmus / "Lag.fmu")], capture_output=True, text=True, timeout=120
    )
    assert run.returncode == 0, run.stderr[-2000:]
    assert "parameter T = -1 must be positive" in run.stdout
    assert "refused" in run.stdout


def test_component_keeps_its_own_fmu_messages(fmus: Path) -> None:
    from plumecosim.runtime.components import FMIError, FMUComponent

    component = FMUComponent("lag", fmus / "Lag.fmu")
    try:
        component.setup(0.0, 1.0, {"T": -2.0})
        component.enter_initialization()
        try:
            component.exit_initialization()
        except FMIError as error:
            assert "parameter T = -2 must be positive" in str(error)
        else:
            raise AssertionError("a negative T must be refused")
    finally:
        component.free()
