"""The 5 x 5 (k1, k2) study of the paper's Case 1 on a local Dask cluster, against verify's bound.

Slow (about 2.5 minutes on 2 cores): 25 full 60 s co-simulations plus the sampled-loop bound.
"""

from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from plumecosim.stability_bound import case1_stable_region
from plumecosim.study import load_study, run_study, write_summary

STUDY = Path(__file__).resolve().parent.parent / "studies" / "case1_gains.toml"


@pytest.mark.slow
def test_case1_gain_study_agrees_with_the_sampled_loop_bound(fmus: Path, tmp_path: Path) -> None:
    study = load_study(STUDY)
    outcome = run_study(study, tmp_path, progress=False)
    write_summary(study, tmp_path)
    summary = xr.open_dataset(tmp_path / "summary.nc").squeeze()
    assert (summary["status"].values == "done").all(), outcome
    assert summary["command_chatter_m_s"].shape == (5, 5)
    for name in study.metrics:
        assert (tmp_path / "plots" / f"{name}.png").stat().st_size > 10_000
    # verify's sampled loop as the FMU runs it (command filter included): k2 up to about 190 1/s (the
    # filter's pole pair; without the filter 2/T ~ 19), no k1 edge up to the searched 40. The whole
    # study grid (k1 <= 12, k2 <= 24) is predicted stable.
    region = case1_stable_region()
    k2_max, k1_max = region[0, 1], region[-1, 0]
    assert 100 < k2_max < 256 and k1_max >= 12, region
    # The co-simulation agrees: nowhere in the grid does the loop diverge. The vessel stays within
    # 1 m of the curve (0.3-0.5 m measured) and the mean reading within 3 ppb RMS of c0 (1.8-2.4).
    assert (summary["mean_distance_to_curve_m"].values < 1.0).all(), summary["mean_distance_to_curve_m"]
    assert (summary["rms_mean_reading_error_ppb"].values < 3.0).all(), summary["rms_mean_reading_error_ppb"]
    # What grows with k2 is the sensor noise carried by the tracking term k2 (z - xhat): the RMS
    # tracking command is proportional to k2 (0.67-0.88 m/s per 1/s measured; bounds a factor 1.3
    # around that), rising with k2 for every k1, not a bounded limit cycle beyond an edge.
    k2 = summary["controller.k2"].values
    per_gain = summary["rms_tracking_command_m_s"].values / k2[None, :]
    assert np.all((per_gain > 0.5) & (per_gain < 1.15)), per_gain
    assert np.all(np.diff(summary["rms_tracking_command_m_s"].values, axis=1) > 0)
