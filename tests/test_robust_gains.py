"""The robust controller's gain study (``studies/robust_gains.toml``) on a local Dask cluster, against
verify's bound: eleven full 60 s co-simulations plus check 5's gain-factor scan."""

from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from plumecosim.physics.signals import weaves
from plumecosim.studies.execution import run_study
from plumecosim.studies.study_file import load_study
from plumecosim.studies.summary import write_summary
from plumecosim.verify.bounds import guidance_gain_edge

STUDY = Path(__file__).resolve().parent.parent / "studies" / "robust_gains.toml"


@pytest.mark.medium
def test_robust_gain_study_changes_where_verify_says(fmus: Path, tmp_path: Path) -> None:
    study = load_study(STUDY)
    outcome = run_study(study, tmp_path, progress=False)
    write_summary(study, tmp_path)
    summary = xr.open_dataset(tmp_path / "summary.nc").squeeze()
    assert (summary["status"].values == "done").all(), outcome
    for name in study.metrics:
        assert (tmp_path / "plots" / f"{name}.png").stat().st_size > 10_000
    # verify's check 5 under the study's conditions (noise-free, no stirring; the scenario loop of
    # plumecosim.verify.scenario_loop): an edge between the grid's 2.5 and 2.75, where the runs turn to
    # a weave (the study's summary.nc holds the figures)
    edge = guidance_gain_edge(study)[0, 0]
    assert 2.5 < edge < 2.75, edge
    gain = summary["controller.guidance_gain"].values
    below, above = gain < edge, gain > edge
    saturation = summary["thruster_saturation_fraction"].values
    oscillation = summary["yaw_rate_oscillation_rad_s"].values
    # the one weave verdict (physics.signals.weaves, tolerance 0.05 rad/s) flips exactly at verify's edge
    assert [weaves(o) for o in oscillation] == list(above), oscillation
    # below it a propeller at its limit within issue 14's 10 %, above it beyond; the speed over ground
    # below it above 1.3 m/s (issue 14's target less a margin)
    assert saturation[below].max() < 0.10 < saturation[above].min(), saturation
    assert np.all(summary["mean_speed_over_ground_m_s"].values[below] > 1.3)
