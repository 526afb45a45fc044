"""The integrity filter's port-starboard contrast (``controller.kf_side_prior`` > 0): half the offset of
fluorometer 2 against fluorometer 4, the filter's last unknown (``robust.CONTRASTS``' third column).
A hull that turns against the gradient tells it from the gradient across the track; one that keeps
its heading cannot; with the default prior 0 it is not estimated at all."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from plumecosim.physics import controller as law
from plumecosim.physics import robust

GRADIENT = np.array([3.0, 1.0])  # ppb/m, a linear field 50 + GRADIENT . x
CONTRAST = 1.5  # ppb: unit 2 reads this much high, unit 4 this much low
OFFSETS = (np.array([0.9, 0.0, -0.9, 0.0]), np.array([0.0, 0.6, 0.0, -0.6]))  # the diamond, body frame


def _filter(turning: bool, side_prior: float, ticks: int = 600) -> tuple[np.ndarray, np.ndarray]:
    """The field filter over ``ticks`` noise-free ticks of 0.1 s: the hull going round a circle of 5 m
    radius at 1 m/s (``turning``, its heading following the tangent) or east along a straight line;
    the filter's last theta and covariance."""
    p = law.parameter_vector({"law_variant": 3, "kf_side_prior": side_prior})
    period = law.PARAMETERS["control_period"][0]
    step = robust.field_filter()
    theta, covariance = np.zeros(robust.N_THETA), np.zeros(robust.N_THETA * (robust.N_THETA + 1) // 2)
    centroid = np.zeros(2)
    for k in range(ticks):
        t = k * period
        if turning:
            angle = t / 5.0
            centre, psi = 5.0 * np.array([math.cos(angle), math.sin(angle)]), angle + math.pi / 2
        else:
            centre, psi = np.array([t, 0.0]), 0.0
        cos, sin = math.cos(psi), math.sin(psi)
        sx = centre[0] + cos * OFFSETS[0] - sin * OFFSETS[1]
        sy = centre[1] + sin * OFFSETS[0] + cos * OFFSETS[1]
        c = 50.0 + GRADIENT[0] * sx + GRADIENT[1] * sy + CONTRAST * np.array([0.0, 1.0, 0.0, -1.0])
        out = step(theta, covariance, centroid, c, sx, sy, [0.0, 0.0], p, float(k == 0))
        theta, covariance = np.asarray(out[0]).ravel(), np.asarray(out[1]).ravel()
        centroid = np.asarray(out[2]).ravel()
    return theta, robust.covariance_matrix(covariance)


def test_a_turning_hull_tells_the_contrast_from_the_gradient() -> None:
    """Going round the circle for 60 s (a turn of 2 pi takes 31 s) the contrast comes within 0.1 ppb
    and the gradient within 0.1 ppb/m (measured: 0.035 ppb, 0.048 ppb/m), the contrast's standard
    deviation below 0.5 ppb (measured 0.33; the prior's 3); the filter without it, on the same
    path, has the gradient more than 1 ppb/m off (measured 2.4)."""
    theta, covariance = _filter(turning=True, side_prior=3.0)
    assert theta[-1] == pytest.approx(CONTRAST, abs=0.1)
    assert np.abs(theta[1:3] - GRADIENT).max() <= 0.1
    assert math.sqrt(covariance[-1, -1]) < 0.5
    without, _ = _filter(turning=True, side_prior=0.0)
    assert np.abs(without[1:3] - GRADIENT).max() > 1.0


def test_a_steady_heading_cannot_tell_it() -> None:
    """Along the straight line the contrast and the gradient across the track trade against each
    other: the contrast's standard deviation stays above 1 ppb (measured 2.1, of the prior's 3), and
    the gradient across the track (y) is more than 0.5 ppb/m off (measured 2.5: the contrast's 1.5 ppb
    over the side pair's 0.6 m)."""
    theta, covariance = _filter(turning=False, side_prior=3.0)
    assert math.sqrt(covariance[-1, -1]) > 1.0
    assert abs(theta[2] - GRADIENT[1]) > 0.5


@pytest.mark.parametrize("turning", [True, False])
def test_with_the_default_prior_the_contrast_is_not_estimated(turning: bool) -> None:
    """``kf_side_prior`` 0 (the default): the contrast, its variance and covariances stay exactly 0, so
    the filter is the one without that column; the contrast then reads as gradient across the hull."""
    theta, covariance = _filter(turning=turning, side_prior=0.0)
    assert theta[-1] == 0.0
    assert not covariance[-1].any()


def test_the_robust_tick_never_estimates_it() -> None:
    """``robust.robust_filter``: the robust variant's filter parameters have the contrast's prior and
    walk 0 whatever the controller's parameters say."""
    import casadi as ca

    p = law.parameter_vector({"law_variant": 2, "kf_side_prior": 3.0, "kf_walk_side": 0.1})
    robust_p = np.asarray(robust.robust_filter(ca.DM(p))).ravel()
    for name in ("kf_side_prior", "kf_walk_side"):
        assert robust_p[law.PARAMETER_NAMES.index(name)] == 0.0


@pytest.mark.medium
@pytest.mark.parametrize("prior", [0.0, 3.0])
def test_verify_counts_the_contrast_where_it_is_estimated_and_its_patrol_closes_only_with_it(
    prior: float,
) -> None:
    """Check 4's unknowns are the filter's: 8 with the default prior (the report as before), 9 with a
    prior, the contrast then one of the entries judged determined or not on Case 1's patrol.

    Without the contrast the noise-free patrol does not close: the filters blind to a side unit (2
    or 4) drift from its readings (their windowed residuals pass fault_threshold), and a side unit is
    falsely isolated (measured: 2 in 362 of 368 ticks, the lap's ends 0.37 apart; 2 and 4 in turn, 224
    and 123 of 414 ticks, 2.7 apart, before a new candidate by its residual had to have the bank's
    most consistent blind filter), so check 5 says the lap does not repeat. With the contrast it
    closes and isolates nothing; check 5 holds the contrast's own entries
    (``robust.side_contrast_labels``: not judged), and its largest judged multiplier is the bank's
    neutral 1.000 per lap (to 1e-9: check 5 reports it so, and fails on it). Before the flat test
    compared a reading with the change expected of it too, a false isolation of fluorometer 4 in 39
    of 373 ticks made it 1.093, the course integral's. (On a lap that does not close the many neutral
    multipliers share their eigenvectors and what names each is arbitrary: not asserted there.)"""
    from plumecosim.physics.plume_exact import plume_from_dict
    from plumecosim.verify import robust_checks
    from plumecosim.verify.config import load_config

    scenario = Path(__file__).resolve().parents[1] / "scenarios" / "paper_case1.toml"
    config = load_config(scenario, ["controller=integrity", f"controller.kf_side_prior={prior}"])
    plume = plume_from_dict(config.plume)
    vessel = robust_checks.vessel_loop(config, plume, config.vessel)
    result = robust_checks.observability(config, vessel["_loop"], vessel["_patrol"], config.noise_std)
    assert result["unknowns"] == (9 if prior else 8)
    assert ("contrast port-starboard" in result["observable"]) == bool(prior)
    assert result["observable"]["grad_x"] and result["observable"]["grad_y"]
    assert vessel["patrol_closes"] == bool(prior)
    side_units = [j + 1 for j in robust.SIDE_UNITS]
    if prior:
        assert vessel["patrol_isolated"] == []
    else:
        assert vessel["patrol_isolated"] and set(vessel["patrol_isolated"]) <= set(side_units)
    if prior:
        side = robust.side_contrast_labels()
        assert all(m["verdict"] == "held (not judged)" for m in vessel["modes"] if m["mode"] in side)
        judged = [m for m in vessel["modes"] if m["verdict"] in ("stable", "neutral", "unstable")]
        largest = max(judged, key=lambda m: m["abs"])
        assert largest["verdict"] == "neutral", largest
    else:
        assert not vessel["passed"]


def _symbolic(function, *sizes: int):
    """``function`` of SX arguments of ``sizes`` as a numeric function (its outputs as arrays)."""
    import casadi as ca

    symbols = [ca.SX.sym(f"a{i}", n) for i, n in enumerate(sizes)]
    wrapped = ca.Function("f", symbols, list(function(*symbols)))
    return lambda *values: [np.asarray(v).ravel() for v in wrapped(*values)]


def _covariance(seed: int) -> np.ndarray:
    """A random positive definite covariance of the filter's size."""
    a = np.random.default_rng(seed).normal(size=(robust.N_THETA, robust.N_THETA))
    return a @ a.T + 0.1 * np.eye(robust.N_THETA)


def _packed(matrix: np.ndarray) -> np.ndarray:
    return np.array([matrix[i, j] for i in range(robust.N_THETA) for j in range(i, robust.N_THETA)])


def test_the_modes_gradient_uncertainty_is_conditional_on_the_contrast() -> None:
    """``_reliability(given_side=True)``: the largest standard deviation of the gradient's estimate
    given the contrast, the square root of the largest eigenvalue of the Schur complement
    ``P_gg - P_gs P_ss^-1 P_sg``; without it, of ``P_gg``."""
    cov = _covariance(1)
    grad = np.array([3.0, -1.0])
    side = robust.N_THETA - 1
    g = slice(1, 3)
    schur = cov[g, g] - np.outer(cov[g, side], cov[side, g]) / cov[side, side]
    for given, block in ((True, schur), (False, cov[g, g])):
        norm, sigma = _symbolic(
            lambda f, x, given=given: robust._reliability(f, x, given), len(_packed(cov)), 2
        )(_packed(cov), grad)
        assert norm[0] == pytest.approx(math.hypot(*grad))
        assert sigma[0] == pytest.approx(math.sqrt(np.linalg.eigvalsh(block).max()), rel=1e-12)


def test_a_filter_blind_to_a_side_unit_takes_the_main_filters_contrast() -> None:
    """``_seeded_side``: the contrast and its variance the main filter's, uncorrelated with the bank
    filter's other entries, which stay as they were."""
    bank, main = _covariance(2), _covariance(3)
    theta, main_theta = np.arange(robust.N_THETA, dtype=float), -np.arange(robust.N_THETA, dtype=float) - 1
    n = len(_packed(bank))
    seeded_theta, flat = _symbolic(robust._seeded_side, robust.N_THETA, n, robust.N_THETA, n)(
        theta, _packed(bank), main_theta, _packed(main)
    )
    seeded = robust.covariance_matrix(flat)
    side = robust.N_THETA - 1
    assert seeded_theta[side] == main_theta[side] and (seeded_theta[:side] == theta[:side]).all()
    assert seeded[side, side] == pytest.approx(main[side, side])
    assert not seeded[side, :side].any()
    assert seeded[:side, :side] == pytest.approx(bank[:side, :side])


@pytest.mark.medium
def test_with_the_contrast_untold_noise_still_lets_it_lock_and_track(tmp_path: Path) -> None:
    """Case 1 with 3 ppb of noise the filter is not told and ``kf_side_prior`` 3: the vessel takes up
    the curve and tracks it, mean distance <= 0.8 m (the default's bound in
    tests/test_integrity_controller.py) and a propeller at its limit <= 10 % (measured 0.43 m and
    6.4 %; 1.58 m and 43 % while the modes' test counted the contrast's share of the gradient's
    uncertainty, which kept the vessel searching for 35 s)."""
    from plumecosim.mission.scenario import run_scenario

    root = Path(__file__).resolve().parents[1]
    metrics = run_scenario(
        root / "scenarios" / "paper_case1.toml",
        tmp_path,
        ["controller=integrity", "sensor.noise_std=3.0", "controller.kf_side_prior=3"],
        keep=(),
    )
    assert metrics["status"] == "ok", metrics
    assert metrics["mean_distance_to_curve_m"] <= 0.8
    assert metrics["thruster_saturation_fraction"] <= 0.10


def test_in_the_tick_the_filters_blind_to_a_side_unit_take_the_main_filters_contrast() -> None:
    """One integrity tick tracking on a linear field whose readings carry a contrast of 1.2 ppb, the
    main filter's estimate (variance 0.25), the bank's filters' 0 (variance 0): the filters blind to
    fluorometer 2 or 4 end the tick with the main filter's contrast and about its variance; those
    blind to 1 or 3 keep their own (moved only by the contrast's walk over the tick)."""
    c0, g, z, contrast = 50.0, np.array([4.0, 0.0]), np.array([10.0, 0.0]), 1.2
    side, n = robust.N_THETA - 1, robust.N_THETA
    small = np.diag([0.01] * side + [0.0])
    main = small.copy()
    main[side, side] = 0.25
    theta = np.array([c0, *g] + [0.0] * (n - 3))
    state = np.zeros(robust.STATE_SIZE)
    state[robust.STATE["started"]], state[robust.STATE["mode"]] = 1, robust.MODE_TRACK
    state[robust.STATE["theta"]] = np.r_[theta[:side], contrast]
    state[robust.STATE["covariance"]] = _packed(main)
    state[robust.STATE["centroid"]] = z
    integrity = np.zeros(robust.INTEGRITY_SIZE)
    integrity[robust.INTEGRITY["noise"]] = 0.5
    integrity[robust.INTEGRITY["bank_theta"]] = np.tile(theta, 4)
    integrity[robust.INTEGRITY["bank_covariance"]] = np.tile(_packed(small), 4)
    integrity[robust.INTEGRITY["own"]] = 1.0
    integrity[robust.INTEGRITY["consistency"]] = 1.0
    sx, sy = z[0] + np.array([0.9, 0.0, -0.9, 0.0]), z[1] + np.array([0.0, 0.6, 0.0, -0.6])
    c = c0 + g[0] * (sx - z[0]) + contrast * np.array([0.0, 1.0, 0.0, -1.0])
    p = law.parameter_vector({"law_variant": 3, "kf_side_prior": 3.0})
    tick = robust.integrity_tick()
    out = tick(c, sx, sy, [z[0], z[1], 0.0], [1.0, 0.0, 0.0], [10, 10], [0, 0], state, integrity, p)
    following = np.asarray(out[tick.name_out().index("integrity_next")]).ravel()
    bank_theta = following[robust.INTEGRITY["bank_theta"]].reshape(4, n)
    bank_flat = following[robust.INTEGRITY["bank_covariance"]].reshape(4, -1)
    for j in range(4):
        variance = robust.covariance_matrix(bank_flat[j])[side, side]
        if j in (1, 3):
            assert bank_theta[j, side] == pytest.approx(contrast, abs=0.05)
            assert 0.1 < variance <= 0.25 + 1e-3
        else:
            # (only the contrast's walk over the tick, kf_walk_side^2 * 0.1 s = 1e-5 ppb^2, lets it move)
            assert bank_theta[j, side] == pytest.approx(0.0, abs=1e-3) and variance <= 2e-5
