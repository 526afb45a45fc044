"""The 5 x 5 (k1, k2) study of the paper's Case 1 on a local Dask cluster, against verify's bound.

25 full 60 s co-simulations plus check 5's k2 edge.
"""

from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from plumecosim.studies.execution import run_study
from plumecosim.studies.study_file import load_study
from plumecosim.studies.summary import write_summary
from plumecosim.verify.bounds import k2_edge

STUDY = Path(__file__).resolve().parent.parent / "studies" / "case1_gains.toml"


@pytest.mark.medium
def test_case1_gain_study_diverges_where_verify_says(fmus: Path, tmp_path: Path) -> None:
    study = load_study(STUDY)
    outcome = run_study(study, tmp_path, progress=False)
    write_summary(study, tmp_path)
    summary = xr.open_dataset(tmp_path / "summary.nc").squeeze().transpose("controller.k1", "controller.k2")
    assert (summary["status"].values == "done").all(), outcome
    assert summary["yaw_rate_oscillation_rad_s"].shape == (5, 5)
    for name in study.metrics:
        assert (tmp_path / "plots" / f"{name}.png").stat().st_size > 10_000
    # verify's check 5 (the sampled loop driving the USV's equations, fluorometer lag included):
    # a k2 edge inside the grid's 0.6-0.9 1/s, the same for every k1 (``plumecosim verify`` prints it).
    region = k2_edge(study)
    edge = region[:, 1]
    assert np.array_equal(region[:, 0], summary["controller.k1"].values)
    assert np.all((edge > 0.6) & (edge < 0.9)), region
    # The co-simulation diverges from the steady patrol exactly above that edge, for every k1: the
    # yaw-rate oscillation (bounds: between the runs below and above the edge when they were set, git
    # log; the study's summary.nc holds the figures) grows with k2 above it; the thrusters saturate
    # more above it than below.
    k2 = summary["controller.k2"].values
    below, above = k2 < edge.min(), k2 > edge.max()
    oscillation = summary["yaw_rate_oscillation_rad_s"].values
    assert oscillation[:, below].max() < 0.005 < 0.01 < oscillation[:, above].min(), oscillation
    assert np.all(np.diff(oscillation[:, above], axis=1) > 0), oscillation
    saturation = summary["thruster_saturation_fraction"].values
    assert saturation[:, below].max() < saturation[:, above].min(), saturation
