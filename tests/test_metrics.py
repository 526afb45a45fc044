"""Scenario metrics on signals with known answers."""

import contourpy
import numpy as np
import pytest

from plumecosim.mission.metrics import Field, compute_metrics
from plumecosim.physics.signals import yaw_rate_oscillation


def test_yaw_rate_oscillation_is_the_rms_of_the_wobble_about_the_steady_turn() -> None:
    t = np.arange(2000) * 0.05
    steady = 0.1 + 0.002 * t  # a slowly tightening turn: no oscillation
    assert yaw_rate_oscillation(t, steady, t > 20) < 1e-12
    wobble = 0.05 * np.sin(2 * np.pi * 0.4 * t)  # the 0.4 Hz mode of check 5 (1 % leaks into the mean)
    assert yaw_rate_oscillation(t, steady + wobble, t > 20) == pytest.approx(0.05 / np.sqrt(2), rel=0.02)


def test_yaw_rate_oscillation_of_a_run_shorter_than_the_window() -> None:
    t = np.arange(41) * 0.05
    assert np.isfinite(yaw_rate_oscillation(t, np.sin(t), t > 0.5))


def test_saturation_counts_only_the_time_after_the_transient() -> None:
    """Commands at the limit during the transient only: 0. (Before issue 14 the share was taken over
    the whole run: this gave 0.5.)"""
    t = np.linspace(0.0, 40.0, 401)
    at_limit = np.where(t < 20.0, 10.0, 5.0)
    signals = {"time": t, "usv.x": t, "usv.y": 0 * t, "controller.n_port_cmd": at_limit}
    signals |= {"controller.n_stbd_cmd": 0 * t}
    signals |= {f"sensor.c_meas[{i}]": 0 * t + 50 for i in range(1, 5)}
    signals |= {f"plume.c[{i}]": 0 * t + 50 for i in range(1, 5)}
    metrics = compute_metrics(signals, None, 50.0, 1.0, 10.0, 20.0, 1.0)
    assert metrics["thruster_saturation_fraction"] == 0.0


def test_curves_and_gradients_taken_near_the_points_equal_those_of_the_whole_frame():
    x = y = -20.0 + 0.25 * np.arange(161)
    X, Y = np.meshgrid(x, y)
    c = np.stack([60 * np.exp(-((X - 3 * k) ** 2 + (Y + 2) ** 2 / 2) / 40) for k in range(3)])
    field = Field(np.arange(3.0), x, y, c)
    px, py = np.array([-19.9, 0.3, 7.1, 20.0]), np.array([-20.0, 1.7, -4.4, 19.9])
    for frame in range(3):
        whole = [line for line in contourpy.contour_generator(x, y, c[frame]).lines(50.0) if len(line) > 1]
        near = field.level_curves(frame, 50.0)
        assert len(near) == len(whole) == 1 and all(
            np.array_equal(a, b) for a, b in zip(near, whole, strict=True)
        )
        dc_dy, dc_dx = np.gradient(c[frame], y, x)
        expected = (field._bilinear(dc_dx, px, py), field._bilinear(dc_dy, px, py))
        assert np.array_equal(field.gradient(frame, px, py), expected)
    assert field.level_curves(0, 100.0) == []  # no cell at the level


def test_the_step_rate_distance_signal_agrees_with_the_snapshots_distance(fmus, tmp_path) -> None:
    """Case 1 with the robust controller: the Plume FMU's ``level_distance`` (set to c0 by the scenario
    runner), at each 1 s snapshot, is the distance the metrics' snapshot function finds on that field;
    its gradient at the vessel is the snapshot's; and the metrics take the signal at every step."""
    from pathlib import Path

    from plumecosim.mission.metrics import distance_to_level_curve
    from plumecosim.mission.scenario import run_scenario
    from plumecosim.runtime.results import open_results, signals_from_netcdf

    scenario = Path(__file__).resolve().parent.parent / "scenarios" / "paper_case1.toml"
    exact = 'scenario.field_precision="exact"'  # the snapshots as the FMU wrote them: compared to 1e-9
    metrics = run_scenario(scenario, tmp_path, ["controller=robust", exact], keep=("field",))
    signals = signals_from_netcdf(tmp_path / "results.nc")
    with open_results(tmp_path / "plume_field.nc") as dataset:
        field = Field.from_dataset(dataset.load())
    t, x, y = signals["time"], signals["usv.x"], signals["usv.y"]
    times, distance = distance_to_level_curve(field, 50.0, t, x, y)
    at = np.searchsorted(t, times - 1e-9)
    assert np.array_equal(t[at], times) and len(times) == 61
    signal = signals["plume.level_distance"][at]
    np.testing.assert_allclose(np.abs(signal), distance, rtol=0, atol=1e-9)
    gradient = np.array([field.gradient(k, x[i], y[i]) for k, i in enumerate(at)])
    measured = np.column_stack([signals["plume.grad_x_vessel"][at], signals["plume.grad_y_vessel"][at]])
    np.testing.assert_allclose(measured, gradient, rtol=1e-9, atol=1e-9)
    late = (t >= 20.0) & signals["plume.level_found"].astype(bool)
    assert metrics["mean_distance_to_curve_m"] == pytest.approx(
        np.abs(signals["plume.level_distance"][late]).mean()
    )
    assert 0 < metrics["time_to_first_lock_s"] < 20.0
