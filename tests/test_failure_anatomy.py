"""``scripts/failure_anatomy.py``: its measures of a run, and its page of a real certificate's
failing worlds (run again from their reproducing scenario files)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scripts_module import load_script

from plumecosim.runtime.events import Event

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def anatomy_script():
    return load_script("failure_anatomy")


def test_the_measures_of_a_run(anatomy_script) -> None:
    t = np.arange(0.0, 100.0, 0.5)
    distance = np.where(t < 10, 5.0, 0.2)
    distance[(t >= 50) & (t < 55)] = -1.5  # the sign does not matter
    turning = t >= 90
    signals = {
        "time": t,
        "plume.level_distance": distance,
        "usv.r": np.where(turning, -0.39, 0.05),
        "usv.u": np.where(turning, 0.1, 1.0),
        "controller.isolated_sensor": np.where(t >= 60, 2.0, 0.0),
        "plume.grad_x_vessel": np.full(t.size, 3.0),
        "plume.grad_y_vessel": np.where(t < 49, 4.0, 0.0),
    }
    failed_at_70 = [Event(time=70.0, target="sensor.c_meas[2]", action="value", value=0.0)]
    measures = anatomy_script.anatomy(signals, failed_at_70, 0.4)
    assert (measures["lock_s"], measures["first_over_s"]) == (10.0, 40.0)
    assert measures["largest_after_approach_m"] == 1.5
    # the true gradient's median over the 5 s up to the first time over (50 s): 5 ppb/m to 49 s, 3 after
    assert measures["gradient_first_over"] == 5.0
    assert measures["turning_in_place"] == pytest.approx(0.1)
    assert measures["healthy_isolated"] == pytest.approx(0.1)  # unit 2 isolated from 60 s, failed at 70 s
    assert anatomy_script.anatomy(signals, [], 0.4)["healthy_isolated"] == pytest.approx(0.4)
    never = anatomy_script.anatomy(signals | {"plume.level_distance": distance + 10}, [], 0.4)
    assert math.isnan(never["lock_s"]) and math.isnan(never["first_over_s"])
    assert math.isnan(never["gradient_first_over"])


@pytest.mark.medium
def test_the_page_of_a_certificates_failing_worlds(
    anatomy_script, tmp_path: Path, fmus: Path, capsys
) -> None:
    from plumecosim.cli import main

    folder = tmp_path / "certificate"
    space = ROOT / "spaces" / "case1.toml"
    argv = [
        "certify",
        str(space),
        "--out",
        str(folder),
        "--runs",
        "2",
        "--batch",
        "2",
        "--no-early-stop",
        "-q",
    ]
    main(argv)
    failing = (folder / "failures.csv").read_text().splitlines()[1:]
    assert failing, "the paper law fails Case 1's spec: its worlds are failures"
    assert anatomy_script.main([str(folder), "--workers", "2"]) == 0
    page = (folder / "anatomy.md").read_text()
    assert capsys.readouterr().out.endswith(page)  # and printed
    assert page.startswith(
        f"# How the failing worlds of a certificate fail\n\n`plumecosim certify {space}`: the spec held in"
    )
    rows = [line for line in page.splitlines() if line.startswith("| ") and line[2].isdigit()]
    assert len(rows) == len(failing)
    assert (folder / "anatomy" / failing[0].split(",")[0] / "results.nc").is_file()
    assert anatomy_script.main([str(tmp_path / "nothing")]) == 2
    assert "no such file; expected a plumecosim certify folder" in capsys.readouterr().err


def test_its_docstring_example_holds(anatomy_script) -> None:
    import doctest

    result = doctest.testmod(anatomy_script)
    assert result.attempted and not result.failed
