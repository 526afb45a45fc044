"""plumecosim verify: report files, verdicts, eigenvalues against finite differences, config errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from plumecosim.cli import main as cli_main
from plumecosim.errors import PlumecosimError
from plumecosim.physics import controller as law
from plumecosim.physics.plume_exact import SteadySource, plume_from_dict
from plumecosim.verify.closed_loop import check_closed_loop, discrete_ok
from plumecosim.verify.config import CHECKS, VerifyConfig, load_config
from plumecosim.verify.level_set import check_level_set
from plumecosim.verify.loops import ClosedLoop

CONFIG = {"n_points": 12}


@pytest.fixture(scope="module")
def report(verify_report: tuple[dict, Path]) -> tuple[dict, Path]:
    """verify on :data:`CONFIG`, its report written: ``tests/conftest.py``'s session fixture (the
    controller readme's generated figures come from the same results)."""
    assert len(verify_report[0]["level_set"]["points"]) == CONFIG["n_points"]
    return verify_report


def test_report_files_and_json(report: tuple[dict, Path]) -> None:
    results, out = report
    for name in ("report.md", "verify.json", "closed_loop.png", "sampled_loop.png", "vessel_loop.png"):
        assert (out / name).stat().st_size > 0, name
    data = json.loads((out / "verify.json").read_text())
    assert set(data) >= {*CHECKS, "passed"}
    assert all(isinstance(data[n]["passed"], bool) for n in CHECKS)
    text = (out / "report.md").read_text()
    assert "## 3. Sampled loop" in text and "## 5. Sampled loop with the vessel's dynamics" in text


def test_derived_passes_printed_fails(report: tuple[dict, Path]) -> None:
    """The derived law passes checks 1-4; the printed one has the advection sign error (dc/dt = -2 v.grad c),
    an unstable closed loop (printed D is not C^-1, tracking x_r not z) and an unstable sampled loop.
    Neither survives the vessel's dynamics at the paper's k2 = 11 (check 5)."""
    results, _ = report
    assert all(results[n]["passed"] for n in CHECKS[:4])
    vessel = results["vessel_loop"]["variants"]["derived"]
    assert not results["passed"] and not vessel["passed"] and vessel["spectral_radius"] > 1.05
    assert 0.5 < vessel["k2_edge_per_s"] < 2.0
    printed = results["vessel_loop"]["variants"]["printed"]  # no settled point: no edges searched
    assert not printed["operating_points_converged"] and printed["k2_edge_per_s"] is None
    level = results["level_set"]["variants"]
    assert level["derived"]["symbolic_residual"] == "0"
    assert level["derived"]["max_abs_residual_on_curve_ppb_per_s"] < 1e-12
    assert level["printed"]["symbolic_residual"] == "-2 v.grad c"
    assert level["printed"]["max_abs_residual_on_curve_ppb_per_s"] > 0.1
    assert not results["closed_loop"]["variants"]["printed"]["passed"]
    assert not results["sampled_loop"]["variants"]["printed"]["passed"]
    sampled = results["sampled_loop"]["variants"]["derived"]
    assert sampled["max_stable_period_s"] > results["sampled_loop"]["control_period_s"]
    # with the command filter the loop outlasts the unfiltered hold's 2/k2 bound
    assert sampled["max_stable_period_s"] > results["sampled_loop"]["tracking_bound_2_over_k2_s"]


def test_derived_tracking_modes_are_minus_k2_without_the_command_filter() -> None:
    """Derived law, no command filter: d(z - xhat)/dt = -k2 (z - xhat) exactly, so both tracking-error
    modes are -k2 (to 1e-6 relative: only the numerical eigen-decomposition of a 7x7 matrix)."""
    config = {"n_points": 6, "variants": [0], "controller": {"command_filter_time": 0.0}}
    results = check_closed_loop(VerifyConfig.from_dict(config), plume_from_dict(VerifyConfig().plume))
    k2 = law.default_parameters()["k2"]
    for point in results["variants"]["derived"]["points"]:
        assert point["operating_point_converged"]
        tracking = [m for m in point["modes"] if m["mode"].startswith("tracking error")]
        assert len(tracking) == 2
        for mode in tracking:
            assert mode["re"] == pytest.approx(-k2, rel=1e-6) and abs(mode["im"]) < 1e-6


def test_command_filter_makes_the_tracking_error_a_damped_pair(report: tuple[dict, Path]) -> None:
    """With the 0.5 s command filter the tracking error and the filter form a damped pair per direction,
    near the roots of tau s^2 + s + k2 = 0 (-1 +- 4.58j 1/s; within 60 % on the real part, 5 % on the
    imaginary part: the observer's velocity, which the error equation no longer cancels, shifts them);
    the |u_r| limit is inactive at every operating point."""
    variant = report[0]["closed_loop"]["variants"]["derived"]
    assert not variant["ur_limited"] and variant["operating_points_converged"]
    tau, k2 = law.default_parameters()["command_filter_time"], law.default_parameters()["k2"]
    root = np.roots([tau, 1.0, k2])[0]
    for point in variant["points"]:
        pair = [m for m in point["modes"] if m["mode"].startswith(("tracking error", "command filter"))]
        assert len(pair) == 4
        for mode in pair:
            assert mode["re"] == pytest.approx(root.real, rel=0.6)
            assert abs(mode["im"]) == pytest.approx(abs(root.imag), rel=0.05)


def test_sampled_loop_with_the_filter_is_stable_far_beyond_2_over_k2() -> None:
    """The 0.1 s sampled loop with the filter stays stable at k2 = 40 1/s (2/k2 = 0.05 s < T); without
    the filter it is unstable there (a hold of -k2 T = -4 per tick), and the observer gain k1 = 40
    (k1 |grad|^2 T up to ~180) does not destabilise it."""
    base = {"n_points": 6, "variants": [0]}
    plume = plume_from_dict(VerifyConfig().plume)
    for controller, stable in (
        ({"k2": 40.0}, True),
        ({"k2": 40.0, "command_filter_time": 0.0}, False),
        ({"k1": 40.0}, True),
    ):
        config = VerifyConfig.from_dict({**base, "controller": controller})
        loop = ClosedLoop(config, plume, 0)
        points = plume.level_points(50.0, 6, 0.0)
        states = [loop.operating_point(p, 0.0) for p in points]
        grads = [plume.sample(p[0], p[1], 0.0)[1] for p in points]
        assert discrete_ok(loop, states, grads, 0.1, 0.0)[0] is stable, controller


@pytest.mark.parametrize("variant", ["derived", "printed"])
def test_eigenvalues_match_finite_differences(report: tuple[dict, Path], variant: str) -> None:
    """verify's eigenvalues (casadi Jacobian + field chain rule) equal those of a central finite-difference
    Jacobian of the closed-loop simulation's right-hand side and of its one-period step, to 1e-5 of the
    largest |lambda| (FD truncation ~ eps^2 = 1e-10, rounding ~ 1e-16/eps = 1e-10, times derivative size)."""
    results, _ = report
    config = VerifyConfig.from_dict(CONFIG)
    plume = plume_from_dict(config.plume)
    number = {"derived": 0, "printed": 1}[variant]
    loop = ClosedLoop(config, plume, number)
    eps = 1e-5
    for point in results["closed_loop"]["variants"][variant]["points"][::4]:
        s = np.array(point["state"])
        jac = np.column_stack(
            [(loop.rhs(s + eps * e, 0.0) - loop.rhs(s - eps * e, 0.0)) / (2 * eps) for e in np.eye(7)]
        )
        reported = np.sort_complex(np.array([m["re"] + 1j * m["im"] for m in point["modes"]]))
        fd = np.sort_complex(np.linalg.eigvals(jac))
        np.testing.assert_allclose(fd, reported, atol=1e-5 * np.abs(reported).max())

        def step(state: np.ndarray) -> np.ndarray:
            c, _ = loop.readings(state, 0.0)
            return np.asarray(loop.functions["step"](state, c, loop.current, loop.p)).ravel()

        fd_step = np.column_stack([(step(s + eps * e) - step(s - eps * e)) / (2 * eps) for e in np.eye(7)])
        exact = loop.step_jacobian(
            s, 0.0, config.parameters(number)[law.PARAMETER_NAMES.index("control_period")]
        )
        np.testing.assert_allclose(
            np.sort_complex(np.linalg.eigvals(fd_step)), np.sort_complex(np.linalg.eigvals(exact)), atol=1e-5
        )


def test_observability_of_the_diamond_layout(report: tuple[dict, Path]) -> None:
    """Four sensors, six unknowns: the gradient is determined, the Laplacian and c at the centroid are not;
    a centrally symmetric layout has no gradient bias on quadratic fields."""
    obs = report[0]["observability"]
    assert obs["rank"] == 4
    assert obs["observable"]["grad_x"] and obs["observable"]["grad_y"]
    assert not obs["observable"]["lap"] and not obs["observable"]["c"]
    for variant in ("derived", "printed"):
        bias = np.array(obs["variants"][variant]["quadratic_bias"]["matrix"])
        np.testing.assert_allclose(bias[1:3], 0, atol=1e-12)
        assert np.abs(bias[3]).max() > 0.1  # the Laplacian estimate is biased


def test_puff_level_set_and_pde_consistency() -> None:
    """Time-varying plume: the derived feed-forward is level-consistent with the puff's c_t too."""
    config = {
        "n_points": 6,
        "time": 30.0,
        "variants": [0],
        "plume": {"type": "puff", "mass": 5e4, "k": 1.2, "current": [0.1, 0.05]},
    }
    level = check_level_set(VerifyConfig.from_dict(config), plume_from_dict(config["plume"]))
    derived = level["variants"]["derived"]
    assert derived["passed"] and derived["max_abs_residual_on_curve_ppb_per_s"] < 1e-10
    assert derived["pde_consistency_ppb_per_s"] < 1e-10


def test_steady_source_solves_the_pde() -> None:
    """The steady source's analytic derivatives satisfy v.grad c = k lap c (to 1e-12 relative)."""
    plume = SteadySource(q=500.0, k=1.2, current=(0.1, 0.05))
    x, y = np.array([3.0, -10.0, 20.0]), np.array([4.0, 7.0, -15.0])
    c, grad, hess = plume.sample(x, y)
    residual = grad @ np.array(plume.current) - 1.2 * np.trace(hess, axis1=1, axis2=2)
    assert np.all(np.abs(residual) < 1e-12 * np.abs(grad @ np.array(plume.current)).max())
    eps = 1e-6
    fd = (plume.sample(x + eps, y)[0] - plume.sample(x - eps, y)[0]) / (2 * eps)
    np.testing.assert_allclose(grad[:, 0], fd, rtol=1e-7)


def test_config_errors_name_the_key() -> None:
    with pytest.raises(ValueError, match=r"verify.gain: unknown key; expected one of controller, "):
        VerifyConfig.from_dict({"gain": 1})
    with pytest.raises(ValueError, match="plume.type 'lake'"):
        VerifyConfig.from_dict({"plume": {"type": "lake"}})
    with pytest.raises(KeyError, match="controller parameter 'kk'"):
        VerifyConfig.from_dict({"controller": {"kk": 1}})
    with pytest.raises(ValueError, match="sensor_offset_x"):
        VerifyConfig.from_dict({"sensor_offset_x": [1, 2]})
    with pytest.raises(ValueError, match=r"verify.vessel: unknown USV parameter\(s\) \['mass'\]"):
        VerifyConfig.from_dict({"vessel": {"mass": 90.0}})
    # one vessel-aware variant at a time: the judged integrity variant replaces a listed robust one,
    # both listed are refused; an unknown variant names the known ones
    assert VerifyConfig.from_dict({"controller": {"law_variant": 3}, "variants": [0, 2]}).variants == (0, 3)
    with pytest.raises(ValueError, match=r"verify.variants = \[2, 3\]: expected at most one of 2 \(robust\)"):
        VerifyConfig.from_dict({"variants": [2, 3]})
    with pytest.raises(ValueError, match=r"law_variant = 7: expected one of 0 \(derived\).*3 \(integrity\)"):
        VerifyConfig.from_dict({"controller": {"law_variant": 7}})


@pytest.mark.medium
def test_main_strict_exit_status(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """verify exits 1 when the configured law (here the printed one) fails, with or without ``--strict``,
    0 for the derived one."""
    printed = tmp_path / "printed.toml"
    printed.write_text("[verify]\nn_points = 4\nvariants = [1]\n[verify.controller]\nlaw_variant = 1\n")
    assert cli_main(["verify", str(printed), "--strict", "--json", "--out", str(tmp_path / "p")]) == 1
    printed_out = capsys.readouterr()
    assert json.loads(printed_out.out)["passed"] is False
    # a progress line per check on stderr, and one with its verdict; none with -q
    lines = [line for line in printed_out.err.splitlines() if "verify: check" in line]
    assert lines[-2].endswith("5/5: vessel_loop ...") and lines[-1].endswith("5/5: vessel_loop: FAIL")
    assert cli_main(["verify", str(printed), "-q", "--out", str(tmp_path / "q")]) == 1
    assert "check" not in capsys.readouterr().err
    derived = tmp_path / "derived.json"  # k2 below check 5's edge: every check passes
    derived.write_text(json.dumps({"n_points": 4, "variants": [0], "controller": {"k2": 0.5}}))
    assert cli_main(["verify", str(derived), "--strict", "--out", str(tmp_path / "d")]) == 0


def test_main_file_that_is_neither_config_nor_scenario(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    scenario = tmp_path / "s.toml"
    scenario.write_text('connections = ["a.x -> b.y"]\n')
    assert cli_main(["verify", str(scenario)]) == 2
    assert "s.toml:1: connections: unknown key; expected one of controller, " in capsys.readouterr().err


def test_config_from_paper_scenario_takes_its_numbers(fmus: Path) -> None:
    scenarios = Path(__file__).resolve().parent.parent / "scenarios"
    config = load_config(scenarios / "paper_case2.toml")
    assert config.controller["c0"] == 40.0 and config.controller["k2"] == 11.0
    assert config.plume["current"] == (0.08, -0.06) and config.plume["q"] == 400.0
    assert config.sensor_offset_x == (0.9, 0.0, -0.9, 0.0)
    assert config.vessel == {}  # Case 2 sets no USV parameter: check 5 takes the model's defaults


def test_overrides_follow_the_run_rules(fmus: Path, tmp_path: Path) -> None:
    """A scenario is read and overridden as ``plumecosim run`` reads it; a plain config takes only
    controller and usv overrides, and says so for any other component."""
    scenarios = Path(__file__).resolve().parent.parent / "scenarios"
    overrides = ["controller.k2=0.5", "usv.mass_payload=30", "sensor.response_time=0.3"]
    config = load_config(scenarios / "paper_case1.toml", overrides)
    assert config.controller["k2"] == 0.5 and config.vessel["mass_payload"] == 30.0
    assert config.sensor_response_time == 0.3
    with pytest.raises(PlumecosimError, match=r"--set controller.k3=1: .*'k3'"):
        load_config(scenarios / "paper_case1.toml", ["controller.k3=1"])
    plain = tmp_path / "v.json"
    plain.write_text(json.dumps({"controller": {"k1": 3.0}}))
    assert load_config(plain, ["controller.k2=0.5", "usv.mass_payload=30"]).vessel == {"mass_payload": 30.0}
    no_sensor = r"--set sensor.noise_std=0: a verify config has no component 'sensor'"
    with pytest.raises(PlumecosimError, match=no_sensor):
        load_config(plain, ["sensor.noise_std=0"])
    with pytest.raises(PlumecosimError, match=r"--set usv.mass_payload=heavy: expected a number, got 'heav"):
        load_config(plain, ["usv.mass_payload=heavy"])
    with pytest.raises(PlumecosimError, match=r"--set k2: expected comp.param=value"):
        load_config(plain, ["k2"])


@pytest.mark.medium
def test_main_set_reaches_check_5(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """``--set controller.k2=0.5`` brings the default config below check 5's edge: verify passes."""
    config = tmp_path / "v.json"
    config.write_text(json.dumps({"n_points": 4, "variants": [0]}))
    args = [str(config), "--strict", "--json", "--out", str(tmp_path / "o")]
    assert cli_main(["verify", *args]) == 1
    capsys.readouterr()
    assert cli_main(["verify", *args, "--set", "controller.k2=0.5"]) == 0
    assert json.loads(capsys.readouterr().out)["vessel_loop"]["passed"] is True
    assert cli_main(["verify", *args, "--set", "controller.k3=1"]) == 2
    assert "unknown controller parameter 'k3'" in capsys.readouterr().err


def test_a_scenario_feature_no_model_has_is_not_covered(fmus: Path) -> None:
    """The fluorometers' drift is a feature of the scenario no check models: the robust variant's check
    5 models the stirring and the turning current but not the drift, checks 2-3 none of them; without
    the drift check 5 is covered, under Jacobi too, and not with the controller stepped first."""
    from plumecosim.verify.coverage import coverage

    scenarios = Path(__file__).resolve().parent.parent / "scenarios"
    overrides = ["controller=robust", "plume.current_turn_rate=0.01", "sensor.drift_std=0.2"]
    config = load_config(scenarios / "paper_case1.toml", overrides)
    assert config.features["turning_current"] == {"rate_rad_s": 0.01}
    assert config.features["sensor_drift"] == {"std_ppb": 0.2}
    assert config.features["sensor_noise"] == {"std_ppb": 0.5, "filter_told_ppb": 0.5}  # kf_noise
    assert config.noise_std == 0.5  # check 4 at the scenario's noise
    check5 = coverage("vessel_loop", "robust", config.features)
    assert not check5["covered"] and check5["missing"] == ["sensor_drift"]
    assert {"vessel_stirring", "turning_current"} <= set(check5["includes"])
    missing = set(coverage("closed_loop", "robust", config.features)["missing"])
    assert {"vessel_stirring", "turning_current", "sensor_drift"} <= missing
    plain = load_config(scenarios / "paper_case1.toml", ["controller=robust"])
    assert coverage("vessel_loop", "robust", plain.features)["covered"]
    jacobi = load_config(scenarios / "paper_case1.toml", ["controller=robust", "experiment.scheme=jacobi"])
    assert coverage("vessel_loop", "robust", jacobi.features)["covered"]
    reordered = load_config(
        scenarios / "paper_case1.toml",
        ["controller=robust", 'experiment.order=["controller", "usv", "plume", "sensor"]'],
    )
    assert coverage("vessel_loop", "robust", reordered.features)["missing"] == ["coupling_delay"]


@pytest.mark.slow
def test_not_covered_passes_but_strict_fails(
    fmus: Path, tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Case 1 with the paper's law below check 5's edge (k2 = 0.5): no check fails, but no check's model
    has the scenario's noise, calibration errors or stirring: every check is NOT COVERED, named on the
    console, with a coverage line per check in report.md and verify.json; exit 0, and 1 with --strict
    (on the same results: the second command's checks are the first's, not run again)."""
    import plumecosim.verify.run as verify_run

    real, first = verify_run.run_verify, []

    def once(config, out=None, progress=None):
        if not first:
            first.append(real(config, out, progress=progress))
        return first[0]

    monkeypatch.setattr(verify_run, "run_verify", once)
    scenario = Path(__file__).resolve().parent.parent / "scenarios" / "paper_case1.toml"
    args = ["verify", str(scenario), "--set", "controller.k2=0.5", "--out", str(tmp_path / "v")]
    assert cli_main(args) == 0
    out = capsys.readouterr()
    assert out.out.startswith("verify: NOT COVERED; not covered: level_set (omits sensor_noise")
    assert "check 5/5: vessel_loop: NOT COVERED (model omits: sensor_noise" in out.err
    data = json.loads((tmp_path / "v" / "verify.json").read_text())
    assert data["verdict"] == "NOT COVERED" and data["failed"] == [] and data["passed"] is True
    assert set(data["not_covered"]) == set(CHECKS)
    assert "vessel_stirring" in data["vessel_loop"]["coverage"]["missing"]
    report = (tmp_path / "v" / "report.md").read_text()
    assert "- vessel_loop: **NOT COVERED**; coverage: includes none of them; omits sensor_noise" in report
    assert cli_main([*args, "--strict", "-q"]) == 1


def test_continuous_source_in_a_turning_current_solves_the_pde() -> None:
    """The continuous source whose current turns (Case 2's 0.005 rad/s, from the run's start, spin-up
    included): c_t by central differences in time equals k lap c - v(t).grad c to 1e-6 relative at
    points about its 40 ppb curve, and with a vanishing turn it is the steady current's source (1e-9)."""
    from plumecosim.physics.plume_exact import ContinuousSource

    turning = ContinuousSource(q=400.0, k=1.2, current=(0.08, -0.06), t_on=-120.0, turn_rate=0.005)
    points = turning.level_points(40.0, 8, 30.0) * np.array([[1.05], [0.95]]).repeat(4, 0)
    x, y, dt = points[:, 0], points[:, 1], 1e-3
    c_t = (turning.concentration(x, y, 30.0 + dt) - turning.concentration(x, y, 30.0 - dt)) / (2 * dt)
    np.testing.assert_allclose(
        turning.time_derivative(x, y, 30.0), c_t, rtol=1e-6, atol=1e-6 * np.abs(c_t).max()
    )
    assert turning.current_at(0.0) == pytest.approx([0.08, -0.06])
    steady = ContinuousSource(q=400.0, k=1.2, current=(0.08, -0.06), t_on=-120.0)
    still = ContinuousSource(q=400.0, k=1.2, current=(0.08, -0.06), t_on=-120.0, turn_rate=1e-12)
    np.testing.assert_allclose(still.concentration(x, y, 30.0), steady.concentration(x, y, 30.0), rtol=1e-9)
