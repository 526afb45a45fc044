"""The concentration fluctuations the Plume FMU's eddies make (models/plume/readme.md, "Turbulent
patchiness"), against linear-response theory: on a smooth mean field c̄, at times short enough that
a parcel's displacement is a fraction of the smallest eddy, the fluctuation is the mean gradient
across the displacement, ``c' = -grad(c̄) . integral of u dt``, with ``u`` the modes' velocity where the
fluctuation is (``plumecosim.physics.turbulence.KinematicField``, the FMU's own modes)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from plume_driver import run_plume

from plumecosim.mission.plume_field import read_field
from plumecosim.physics.turbulence import KinematicField

RMS = 0.01  # m/s: 5 s moves a parcel 0.05 m, 1/40 of the 2 m inner scale (linear response)
WIDTH = 60.0  # m: the mean field, a puff whose centre is far outside the region looked at
BOX = {
    "x_min": -60.0, "x_max": 60.0, "y_min": -60.0, "y_max": 60.0, "dx": 0.25, "k": 0.001, "boundary": 0,
    "spinup_time": 0.0, "release_rate": 0.0, "puff_mass": 100.0 * 2 * math.pi * WIDTH**2,
    "puff_width": WIDTH, "puff_x": -55.0, "puff_y": -55.0, "current_u0": 0.0, "current_v0": 0.0,
    "scheme": 1, "snapshot_interval": 5.0,
}  # fmt: skip
EDDIES = {
    "turbulence": True, "turbulence_rms": RMS, "turbulence_outer_scale": 30.0, "turbulence_inner_scale": 2.0,
    "turbulence_modes": 64, "turbulence_drift_u": 0.0, "turbulence_drift_v": 0.0, "turbulence_update": 0.25,
}  # fmt: skip
MIDDLE = slice(160, 320)  # the cells of [-20, 20] m: no ridge of the puff, 40 m from every edge


@pytest.fixture(scope="module")
def plume_fmu(fmus: Path) -> Path:
    return fmus / "Plume.fmu"


def frames(fmu: Path, path: Path, parameters: dict) -> tuple[np.ndarray, np.ndarray]:
    run = run_plume(fmu, {**BOX, **parameters, "snapshot_file": str(path)}, 20.0, 0.5)
    assert run.error is None, run.error
    field, _ = read_field(path)
    return np.array(field.time), np.array(field.c)


@pytest.mark.medium
def test_the_eddies_fluctuations_on_a_mean_gradient_are_the_linear_response(plume_fmu: Path, tmp_path: Path):
    times, smooth = frames(plume_fmu, tmp_path / "smooth.bin", {})
    centres = -60.0 + 0.125 + 0.25 * np.arange(480)[MIDDLE]
    x, y = np.meshgrid(centres, centres)
    for seed in (1, 2, 3):
        _, patchy = frames(plume_fmu, tmp_path / f"eddies{seed}.bin", {**EDDIES, "turbulence_seed": seed})
        modes = KinematicField.from_parameters(
            rms=RMS, outer_scale=30.0, inner_scale=2.0, modes=64, seed=seed
        )
        for k in range(1, len(times)):
            t = times[k]
            nodes = np.linspace(0.0, t, 9)  # Simpson's rule for the displacement, to 1e-6 of it
            weights = np.array([1, 4, 2, 4, 2, 4, 2, 4, 1]) * t / 24
            shift = sum(w * np.array(modes.velocity(x, y, s)) for w, s in zip(weights, nodes, strict=True))
            gradients = [np.gradient(smooth[n], 0.25) for n in (0, k)]  # (d/dy, d/dx), at 0 and t
            grad_y, grad_x = (0.5 * (a + b)[MIDDLE, MIDDLE] for a, b in zip(*gradients, strict=True))
            predicted = -(grad_x * shift[0] + grad_y * shift[1])
            measured = (patchy[k] - smooth[k])[MIDDLE, MIDDLE]
            # seeds 1-3 at 5-20 s measured 0.985-1.000 and 0.9885-0.9957; bounds with 1.5 % and 0.0085
            # of margin. The rest is the slices' linear blend in time and the faces' differences of psi.
            ratio = math.sqrt(float((measured**2).mean() / (predicted**2).mean()))
            assert 0.97 <= ratio <= 1.03, (seed, t, ratio)
            assert np.corrcoef(measured.ravel(), predicted.ravel())[0, 1] >= 0.98, (seed, t)
