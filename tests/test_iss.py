"""The robust controller's ISS certificate (plumecosim/verify/iss.py): the comparison lemma on the scalar
system, the guidance's normal velocity, and the bound on co-simulation runs of the robust controller."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from plumecosim.physics import controller as law
from plumecosim.verify import iss
from plumecosim.verify.robust_checks import guidance_function

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "paper_case1.toml"


def test_the_ultimate_bound_is_where_the_commanded_normal_speed_equals_the_disturbance() -> None:
    gains = iss.Gains(1.3, 4.0)
    for eta in (0.0, 0.1, 0.5, 1.2):
        bound = gains.ultimate_bound(eta)
        assert gains.f(bound) == pytest.approx(eta, abs=1e-12)
        assert gains.tolerable(bound) == pytest.approx(eta, abs=1e-12)
    assert gains.ultimate_bound(1.3) == math.inf
    assert gains.linear_rate(0.0) == pytest.approx(1.3 / 4.0)  # |v_d|/lookahead near the curve


def test_the_envelope_bounds_the_scalar_system_under_any_bounded_disturbance() -> None:
    """de/dt = -f(e) + eta(t), |eta| <= eta_bar, for 100 random (V, D, eta_bar, e0): |e| stays under
    e* + (|e0| - e*)+ exp(-kappa t) (RK4 at 2 ms for 40 s), with eta a random piecewise-constant
    signal and with the worst case (pushing outwards all the time), which never goes below e* from
    above and climbs towards it from below."""
    rng = np.random.default_rng(7)
    n = 100
    speed, lookahead = rng.uniform(0.8, 1.6, n), rng.uniform(1.0, 6.0, n)
    eta_bar = rng.uniform(0.05, 0.9, n) * speed
    bound = lookahead * eta_bar / np.sqrt(speed**2 - eta_bar**2)
    e0 = np.where(np.arange(n) % 3 == 0, 0.3 * bound, rng.uniform(-15.0, 15.0, n))
    systems = [iss.Gains(float(a), float(b)) for a, b in zip(speed, lookahead, strict=True)]
    h, steps = 2e-3, 20000
    times = h * np.arange(1, steps + 1)
    envelopes = np.array(
        [g.envelope(times, abs(x), float(q)) for g, x, q in zip(systems, e0, eta_bar, strict=True)]
    )
    assert np.allclose(bound, [g.ultimate_bound(float(q)) for g, q in zip(systems, eta_bar, strict=True)])
    pieces = rng.uniform(-1, 1, size=(steps // 250 + 1, n)) * eta_bar
    for worst in (False, True):
        e, excess, lowest = e0.copy(), -np.inf * np.ones(n), np.abs(e0)
        for k in range(steps):
            eta = eta_bar * np.where(e >= 0, 1.0, -1.0) if worst else pieces[k // 250]

            def rhs(x: np.ndarray, eta: np.ndarray = eta) -> np.ndarray:
                return -speed * x / np.sqrt(x**2 + lookahead**2) + eta

            a = rhs(e)
            b = rhs(e + 0.5 * h * a)
            c = rhs(e + 0.5 * h * b)
            d = rhs(e + h * c)
            e = e + h / 6 * (a + 2 * b + 2 * c + d)
            excess = np.maximum(excess, np.abs(e) - envelopes[:, k])
            lowest = np.minimum(lowest, np.abs(e))
        assert excess.max() <= 1e-9
        if worst:
            above = np.abs(e0) > bound
            assert np.all(lowest[above] >= bound[above] * (1 - 1e-9))
            assert np.all(np.abs(e[~above]) > np.abs(e0[~above]))  # climbing towards e*


def test_the_guidance_commands_the_normal_velocity_of_the_bound() -> None:
    """At a point whose estimated distance to the curve is e (positive outside), the robust guidance's
    velocity along the gradient's direction is V e/sqrt(e^2 + D^2) - curve_motion_ff sigma, sigma =
    c_t/|grad c| the curve's outward normal speed (the PDE's c_t = k lap - v.grad c)."""
    function = guidance_function()
    rng = np.random.default_rng(3)
    for _ in range(50):
        ff, v_d, lookahead = rng.choice([0.0, 1.0]), rng.uniform(0.5, 2.0), rng.uniform(1.0, 6.0)
        p = np.array(
            law.parameter_vector(
                {"law_variant": 2, "curve_motion_ff": ff, "v_d": v_d, "lookahead": lookahead}
            )
        )
        grad, lap, current = rng.normal(size=2) * 3, rng.normal(), rng.normal(size=2) * 0.2
        e = rng.normal() * 5
        level_error = -e * np.linalg.norm(grad)  # c - c0 < 0 outside
        velocity = np.asarray(function(level_error, grad, lap, current, p)).ravel()
        n = grad / np.linalg.norm(grad)
        sigma = (1.2 * lap - current @ grad) / np.linalg.norm(grad)  # k = 1.2, the default
        assert velocity @ n == pytest.approx(v_d * e / math.hypot(e, lookahead) - ff * sigma, abs=1e-9)


#: The conditions of the co-simulation runs: Case 1's plume and vessel with the robust controller,
#: c0 25-90 ppb, noise 0-3 ppb (its seed), a current of up to 0.15 m/s in any direction, a start 12-18 m
#: from the source with any heading
RUNS = 20


def _conditions(k: int, rng: np.random.Generator) -> tuple[float, list[str]]:
    c0, noise, seed = rng.uniform(25, 90), rng.uniform(0, 3), int(rng.integers(1, 1000))
    speed, towards = rng.uniform(0.0, 0.15), rng.uniform(0, 2 * math.pi)
    at, radius, heading = rng.uniform(0, 2 * math.pi), rng.uniform(12, 18), rng.uniform(0, 2 * math.pi)
    return c0, [
        "controller=robust",
        f"controller.c0={c0:.3f}",
        f"sensor.noise_std={noise:.3f}",
        f"sensor.seed={seed}",
        f"plume.current_u0={speed * math.cos(towards):.4f}",
        f"plume.current_v0={speed * math.sin(towards):.4f}",
        f"usv.x0={radius * math.cos(at):.3f}",
        f"usv.y0={radius * math.sin(at):.3f}",
        f"usv.psi0={heading:.4f}",
    ]


@pytest.fixture(scope="module")
def certificates(fmus, tmp_path_factory) -> list[tuple[dict, dict]]:
    """Each run's certificate from its start and after the scenario's 20 s transient."""
    from plumecosim.mission.scenario import run_scenario
    from plumecosim.runtime.results import signals_from_netcdf

    rng = np.random.default_rng(2026)
    out = []
    for k in range(RUNS):
        c0, overrides = _conditions(k, rng)
        folder = tmp_path_factory.mktemp(f"iss{k}")
        metrics = run_scenario(SCENARIO, folder, overrides, keep=())
        assert metrics["status"] == "ok"
        signals = signals_from_netcdf(folder / "results.nc")
        controller = {"c0": c0, "k": 1.2, "v_d": 1.5}
        out.append((iss.evaluate_run(signals, controller), iss.evaluate_run(signals, controller, after=20.0)))
    return out


@pytest.mark.medium
def test_every_run_whose_assumptions_hold_keeps_to_the_bound(certificates) -> None:
    met = 0
    for whole, patrol in certificates:
        for result in (whole, patrol):
            if not result["assumptions_held"]:
                continue
            assert result["bound_held"], result
            assert result["measured_sup_window_ends_m"] <= result["predicted_sup_m"] + result["tolerance_m"]
            assert result["eta_bar_m_s"] < result["speed_V_m_s"]
        met += patrol["assumptions_held"]
    assert met >= 15  # from 20 s on: of the runs measured, every one tracked to the end but for a few


def test_the_bound_is_within_a_few_times_the_measured_distance_on_case1(fmus, tmp_path) -> None:
    """Case 1 as the scenario is: from the transient on, the bound from the measured disturbance is
    above the measured largest distance and within four times it; the config's certificate is the
    bound of the sum of its terms, passed when that is within the lookahead."""
    from plumecosim.mission.scenario import run_scenario
    from plumecosim.physics.plume_exact import plume_from_dict
    from plumecosim.runtime.results import signals_from_netcdf
    from plumecosim.verify.config import load_config

    run_scenario(SCENARIO, tmp_path, ["controller=robust"], keep=())
    signals = signals_from_netcdf(tmp_path / "results.nc")
    result = iss.evaluate_run(signals, {"c0": 50.0, "k": 1.2, "v_d": 1.5}, after=20.0)
    assert result["assumptions_held"] and result["bound_held"]
    assert result["measured_sup_m"] < result["ultimate_bound_m"] < 4 * result["measured_sup_m"]
    config = load_config(SCENARIO, ["controller=robust"])
    for patrol, direction in ((0.05, 0.01), (1.0, 0.2)):
        prior = iss.certificate(config, plume_from_dict(config.plume), patrol, direction)
        gains = iss.Gains(prior["speed_V_m_s"], prior["lookahead_D_m"])
        assert prior["eta_bar_m_s"] == pytest.approx(sum(prior["eta_bar_terms"].values()))
        assert prior["ultimate_bound_m"] == pytest.approx(gains.ultimate_bound(prior["eta_bar_m_s"]))
        assert prior["passed"] == (prior["ultimate_bound_m"] <= prior["lookahead_D_m"])
        assert prior["within_lock"] == (prior["ultimate_bound_m"] <= iss.LOCK_DISTANCE)
    assert prior["lookahead_D_m"] == 4.0 and not prior["passed"]  # 1 m off the patrol, 11 degrees of noise
