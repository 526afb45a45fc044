"""The Monte Carlo study of sensor noise against controller period on Case 1, against verify's bound.

30 co-simulations (15 points x 2 seeds) plus check 5's period edge.
"""

from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from plumecosim.studies.execution import run_study
from plumecosim.studies.study_file import load_study
from plumecosim.studies.summary import write_summary
from plumecosim.verify.bounds import period_edge

STUDY = Path(__file__).resolve().parent.parent / "studies" / "case1_noise_period.toml"


@pytest.mark.medium
def test_noise_free_runs_oscillate_beyond_the_period_edge_and_noise_shakes_every_period(
    fmus: Path, tmp_path: Path
) -> None:
    study = load_study(STUDY)
    outcome = run_study(study, tmp_path, progress=False)
    write_summary(study, tmp_path)
    summary = xr.open_dataset(tmp_path / "summary.nc")
    assert (summary["status"].values == "done").all(), outcome
    for name in study.metrics:
        assert (tmp_path / "plots" / f"{name}.png").stat().st_size > 10_000
    # check 5 at k2 = 0.5: stable up to a period between 0.3 and 0.4 s, the same line at every noise
    line = period_edge(study)
    edge = line[0, 1]
    assert 0.3 < edge < 0.4 and line[1, 1] == edge
    oscillation = summary["yaw_rate_oscillation_rad_s"]
    period = summary["controller.control_period"].values
    # noise-free fluorometers: the seeds differ only through the current meter's 0.01 m/s noise
    quiet = oscillation.sel({"sensor.noise_std": 0.0})
    assert np.allclose(quiet.isel(replicate=0), quiet.isel(replicate=1), rtol=0.2)
    quiet = quiet.mean("replicate").values
    # one threshold between the stable and the unstable runs' distributions over seeds (git log; the
    # study's summary.nc holds this run's figures): at 0.4 s the loop grows slowly from the start, so
    # the gap is narrow, a few seed standard deviations on each side
    assert quiet[period < edge].max() < 0.0045 < quiet[period > edge].min(), quiet
    # noise moves the heading at every period, stable or not (means over the seeds), well above the
    # noise-free stable runs
    noisy = oscillation.sel({"sensor.noise_std": 0.5}).mean("replicate").values
    assert noisy.min() > 10 * quiet[period < edge].max(), noisy
    # the seeds differ where there is noise (each run's seed derives from the study seed and its point)
    seeds = summary["seed"].sel({"sensor.noise_std": 0.5}).values
    assert len(np.unique(seeds)) == seeds.size
