"""Scenario metrics on signals with known answers."""

import numpy as np
import pytest

from plumecosim.mission.metrics import yaw_rate_oscillation


def test_yaw_rate_oscillation_is_the_rms_of_the_wobble_about_the_steady_turn() -> None:
    t = np.arange(2000) * 0.05
    steady = 0.1 + 0.002 * t  # a slowly tightening turn: no oscillation
    assert yaw_rate_oscillation(t, steady, t > 20) < 1e-12
    wobble = 0.05 * np.sin(2 * np.pi * 0.4 * t)  # the 0.4 Hz mode of check 5 (1 % leaks into the mean)
    assert yaw_rate_oscillation(t, steady + wobble, t > 20) == pytest.approx(0.05 / np.sqrt(2), rel=0.02)


def test_yaw_rate_oscillation_of_a_run_shorter_than_the_window() -> None:
    t = np.arange(41) * 0.05
    assert np.isfinite(yaw_rate_oscillation(t, np.sin(t), t > 0.5))
