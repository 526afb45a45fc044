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
    # verify's check 5 on the spun-up plume: edge at a guidance gain of 1.61 (measured)
    edge = guidance_gain_edge(study)[0, 0]
    assert 1.5 < edge < 1.75, edge
    # the runs (measured): below it a propeller at its limit 0-17 % of the time, yaw-rate oscillation
    # 0.008-0.07 rad/s; above it 96-100 % and 0.17-0.19 rad/s
    gain = summary["controller.guidance_gain"].values
    below, above = gain < edge, gain > edge
    saturation = summary["thruster_saturation_fraction"].values
    oscillation = summary["yaw_rate_oscillation_rad_s"].values
    assert saturation[below].max() < 0.3 < 0.9 < saturation[above].min(), saturation
    assert oscillation[below].max() < 0.1 < 0.15 < oscillation[above].min(), oscillation
    assert np.all(summary["mean_speed_over_ground_m_s"].values[below] > 1.3)
