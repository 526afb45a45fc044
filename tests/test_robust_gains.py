"""The robust controller's gain study (``studies/robust_gains.toml``) on a local Dask cluster, against
verify's bound. Slow: six full 60 s co-simulations plus check 5's gain-factor scan."""

from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from plumecosim.studies.execution import run_study
from plumecosim.studies.study_file import load_study
from plumecosim.studies.summary import write_summary
from plumecosim.verify.bounds import guidance_gain_edge

STUDY = Path(__file__).resolve().parent.parent / "studies" / "robust_gains.toml"


@pytest.mark.slow
def test_robust_gain_study_changes_where_verify_says(fmus: Path, tmp_path: Path) -> None:
    study = load_study(STUDY)
    outcome = run_study(study, tmp_path, progress=False)
    write_summary(study, tmp_path)
    summary = xr.open_dataset(tmp_path / "summary.nc").squeeze()
    assert (summary["status"].values == "done").all(), outcome
    for name in study.metrics:
        assert (tmp_path / "plots" / f"{name}.png").stat().st_size > 10_000
    # verify's check 5 on the spun-up plume: edge at a guidance gain of 2.38 (measured); the runs
    # change between 2.5 and 2.75 (measured: 0.7 % / 19 % saturated, 0.024 / 0.075 rad/s)
    edge = guidance_gain_edge(study)[0, 0]
    assert 2.2 < edge < 2.75, edge
    # the runs (measured): below it no propeller at its limit, yaw-rate oscillation 0.003-0.008
    # rad/s; above it 99.9-100 % and 0.19-0.22 rad/s
    gain = summary["controller.guidance_gain"].values
    below, above = gain < edge, gain > edge
    saturation = summary["thruster_saturation_fraction"].values
    oscillation = summary["yaw_rate_oscillation_rad_s"].values
    assert saturation[below].max() < 0.05 < 0.9 < saturation[above].min(), saturation
    assert oscillation[below].max() < 0.05 < 0.15 < oscillation[above].min(), oscillation
    assert np.all(summary["mean_speed_over_ground_m_s"].values[below] > 1.3)
