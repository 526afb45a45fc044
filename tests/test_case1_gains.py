"""The 5 x 5 (k1, k2) study of the paper's Case 1 on a local Dask cluster, against verify's bound.

Slow (about 4 minutes on 2 cores): 25 full 60 s co-simulations plus the sampled-loop bound.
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
    # verify's sampled-loop region: k2 below the tracking bound (about 19 1/s at the 0.1 s period),
    # k1 below the observer bound (about 8.5)
    region = case1_stable_region()
    k2_max, k1_max = region[0, 1], region[-1, 0]
    assert 16 < k2_max < 24 and 5 < k1_max < 12, region
    # Beyond the k2 bound the co-simulation's tracking command chatters (the |u_r| limit turns the
    # divergence into a bounded limit cycle): for every k1, clearly more at k2 = 24 than at 16.
    chatter = summary["command_chatter_m_s"].sel({"controller.k2": [16.0, 24.0]}).values
    assert np.all(chatter[:, 1] > 1.2 * chatter[:, 0]), chatter
