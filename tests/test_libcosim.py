"""The same system in an independent master: libcosim (libcosimpy), from our SSP and OSP exports.

libcosim runs in a subprocess (it segfaults on a bad FMU) through ``tests/systems/run_libcosim.py``.
libcosim's fixed-step algorithm is a Jacobi scheme (all simulators step, then all outputs are
transferred), so its results must equal plumecosim's Jacobi results up to rounding.
"""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from plumecosim.paths import SCENARIOS_DIR
from plumecosim.runtime.master import FixedStepMaster
from plumecosim.runtime.ssp import write_osp, write_ssp
from plumecosim.runtime.system import apply_overrides, load_system
from plumecosim.toolchain.build import FMUS_DIR, MODELS_DIR, build_all, build_model

pytest.importorskip("libcosimpy")
RUNNER = Path(__file__).parent / "systems" / "run_libcosim.py"
SIGNALS = ["a.y", "b.y", "c.y"]


@pytest.fixture(scope="module")
def fmus() -> Path:
    """Only the Lag FMU is needed: build just it, so a broken model elsewhere cannot fail these tests."""
    build_model(MODELS_DIR / "lag")
    return FMUS_DIR


def run_libcosim(kind: str, path: Path, n_steps: int, step: float, signals: list[str] = SIGNALS) -> dict:
    done = subprocess.run(
        [sys.executable, str(RUNNER), kind, str(path), str(n_steps), repr(step), *signals],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=path.parent,
    )
    assert done.returncode == 0, f"libcosim failed ({done.returncode}): {done.stderr[-2000:]}"
    return json.loads(done.stdout)


def three_lags(tmp_path: Path, fmus: Path, decimation: int) -> Path:
    """a <-> b in a loop and b -> c, b stepping every ``decimation`` base steps (its outputs held)."""
    path = tmp_path / f"three_{decimation}.toml"
    path.write_text(f"""
connections = ["a.y -> b.u", "b.y -> a.u", "b.y -> c.u"]
[experiment]
stop = 3.0
step = 0.01
scheme = "jacobi"
[components.a]
fmu = "{fmus / "Lag.fmu"}"
parameters = {{ T = 1.0, gain = 1.0, x0 = 1.0 }}
[components.b]
fmu = "{fmus / "Lag.fmu"}"
parameters = {{ T = 0.5, gain = -1.0, x0 = 0.25 }}
decimation = {decimation}
[components.c]
fmu = "{fmus / "Lag.fmu"}"
parameters = {{ T = 0.2, gain = 2.0, x0 = -0.5 }}
""")
    return path


@pytest.mark.parametrize(("kind", "decimation"), [("ssp", 1), ("osp", 1), ("osp", 4)])
def test_libcosim_matches_plumecosim_jacobi(tmp_path, fmus, kind, decimation):
    system = load_system(three_lags(tmp_path, fmus, decimation))
    ours = FixedStepMaster(system).run()
    assert ours.ok, ours.error
    if kind == "ssp":
        exported = write_ssp(system, tmp_path / "system.ssp")
    else:
        exported = write_osp(system, tmp_path / "osp")
    theirs = run_libcosim(kind, exported, system.n_steps, system.step)
    for signal in SIGNALS:
        t = np.array(theirs["time"][signal])
        k = np.round(t / system.step).astype(int)
        assert len(t) >= system.n_steps // decimation, signal  # b is sampled at its own steps only
        assert_allclose(t, ours.time[k], rtol=0, atol=1e-12)
        # Same FMU, same inputs at the same times: equal up to rounding of libcosim's nanosecond
        # clock in the step sizes passed to fmi2DoStep; 1e-9 as required.
        assert_allclose(
            np.array(theirs["signals"][signal]), ours[signal][k], rtol=0, atol=1e-9, err_msg=signal
        )


@pytest.mark.parametrize("kind", ["ssp", "osp"])
def test_libcosim_runs_case1_as_plumecosim_jacobi(tmp_path, kind):
    """Case 1's 60 s in libcosim equal plumecosim's Jacobi run to 1e-9 m on the vessel's path.

    Both masters exchange the values in Initialization Mode before the first step (plumecosim to
    the fixed point, libcosim one sweep per simulator), so they start from the same values; the
    stepping is the same Jacobi scheme. 1e-9 m: only libcosim's nanosecond clock differs.
    """
    build_all()
    system = load_system(SCENARIOS_DIR / "paper_case1.toml")
    system = apply_overrides(system, ["experiment.scheme=jacobi"])
    ours = FixedStepMaster(system).run()
    assert ours.ok, ours.error
    exported = (
        write_ssp(system, tmp_path / "case1.ssp") if kind == "ssp" else write_osp(system, tmp_path / "osp")
    )
    signals = ["usv.x", "usv.y"]
    theirs = run_libcosim(kind, exported, system.n_steps, system.step, signals)
    for signal in signals:
        t = np.array(theirs["time"][signal])
        assert len(t) == system.n_steps + 1, signal
        assert_allclose(t, ours.time, rtol=0, atol=1e-9)
        assert_allclose(np.array(theirs["signals"][signal]), ours[signal], rtol=0, atol=1e-9, err_msg=signal)


def test_libcosim_runs_a_gauss_seidel_export_as_jacobi(tmp_path, fmus):
    """Our SSP archive of a Gauss-Seidel system carries the scheme in a plumecosim annotation
    (``ssp.SCHEME_ANNOTATION``): libcosim reads the archive, ignores it and runs Jacobi (export's
    note says so), equal to our Jacobi run to 1e-9 and not to our Gauss-Seidel run."""
    jacobi = load_system(three_lags(tmp_path, fmus, 1))
    gauss_seidel = apply_overrides(jacobi, ["experiment.scheme=gauss-seidel"])
    ours = {"jacobi": FixedStepMaster(jacobi).run(), "gauss-seidel": FixedStepMaster(gauss_seidel).run()}
    exported = write_ssp(gauss_seidel, tmp_path / "gs.ssp")
    assert b"org.plumecosim.scheme" in zipfile.ZipFile(exported).read("SystemStructure.ssd")
    theirs = run_libcosim("ssp", exported, jacobi.n_steps, jacobi.step)
    for signal in SIGNALS:
        values = np.array(theirs["signals"][signal])
        assert_allclose(values, ours["jacobi"][signal], rtol=0, atol=1e-9, err_msg=signal)
        assert np.abs(values - ours["gauss-seidel"][signal]).max() > 1e-3, signal
