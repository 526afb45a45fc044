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
    # plumecosim.verify.scenario_loop): measured edge x2.62; the runs turn to a weave between 2.5 and
    # 2.75 (yaw-rate oscillation 0.034 / 0.074 rad/s, a propeller at its limit 4.5 % / 19 %)
    edge = guidance_gain_edge(study)[0, 0]
    assert 2.5 < edge < 2.75, edge
    gain = summary["controller.guidance_gain"].values
    below, above = gain < edge, gain > edge
    saturation = summary["thruster_saturation_fraction"].values
    oscillation = summary["yaw_rate_oscillation_rad_s"].values
    # the one weave verdict (physics.signals.weaves) flips exactly at verify's edge: measured up to
    # 0.034 rad/s below it, from 0.074 above (tolerance 0.05: margins 0.016 and 0.024)
    assert [weaves(o) for o in oscillation] == list(above), oscillation
    # below it at most 4.5 % of the time at a propeller limit (bound 10 %, issue 14's target), above it
    # from 19 % (bound 10 %); the speed over ground below it from 1.375 m/s (bound 1.3)
    assert saturation[below].max() < 0.10 < saturation[above].min(), saturation
    assert np.all(summary["mean_speed_over_ground_m_s"].values[below] > 1.3)
