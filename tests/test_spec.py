"""Spec files: STL requirements over recorded signals (plumecosim.mission.spec), checked by rtamt."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from plumecosim.mission.spec import evaluate_spec, load_spec
from plumecosim.schema import ConfigError

ROOT = Path(__file__).resolve().parent.parent
REQUIREMENT = (
    '[signals]\nd = "plume.level_distance"\n[[requirement]]\nname = "a"\nformula = "always (d <= 1)"\n'
)
TIME = np.arange(0.0, 60.0 + 1e-9, 0.05)


def _spec(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "s.toml"
    path.write_text('[spec]\nname = "s"\n' + body)
    return path


def test_shipped_specs_load() -> None:
    for path in sorted((ROOT / "specs").glob("*.toml")):
        spec = load_spec(path)
        assert spec.requirements, path


def test_robustness_is_the_margin_of_the_worst_sample_in_the_window(tmp_path: Path) -> None:
    d = np.where(TIME < 20.0, 5.0, 0.2 + 0.1 * np.sin(TIME))  # far until 20 s, then within 0.3 m
    path = _spec(
        tmp_path,
        '[signals]\nd = "plume.level_distance"\n'
        '[[requirement]]\nname = "after"\nformula = "always (abs(d) <= 0.5)"\nfrom = "transient"\n'
        '[[requirement]]\nname = "all"\nformula = "always (abs(d) <= 0.5)"\n'
        '[[requirement]]\nname = "soon"\nformula = "eventually[0:25] (abs(d) <= 0.5)"\n'
        '[[requirement]]\nname = "late"\nformula = "eventually[0:10] (abs(d) <= 0.5)"\n',
    )
    result = evaluate_spec(load_spec(path), TIME, {"plume.level_distance": d}, {}, transient=20.0)
    r = {name: entry["robustness"] for name, entry in result["requirements"].items()}
    late = TIME >= 20.0
    assert r["after"] == pytest.approx(0.5 - np.abs(d[late]).max(), abs=1e-12)
    assert r["all"] == pytest.approx(-4.5)
    assert r["soon"] == pytest.approx(0.5 - np.abs(d[late & (TIME <= 25.0)]).min(), abs=1e-12)
    assert r["late"] == pytest.approx(-4.5)
    assert result["robustness"] == pytest.approx(-4.5) and not result["holds"]
    assert result["lock_s"] == pytest.approx(20.0)


def test_a_run_that_never_locks_violates_a_requirement_from_lock(tmp_path: Path) -> None:
    path = _spec(
        tmp_path,
        '[signals]\nd = "plume.level_distance"\n'
        '[[requirement]]\nname = "after_lock"\nformula = "always (abs(d) <= 1)"\nfrom = "lock"\n',
    )
    far = {"plume.level_distance": np.full(TIME.size, 30.0)}
    result = evaluate_spec(load_spec(path), TIME, far, {})
    assert result["lock_s"] is None and result["robustness"] == -math.inf and not result["holds"]


def test_expressions_reduce_sensor_families_and_read_parameters(tmp_path: Path) -> None:
    path = _spec(
        tmp_path,
        '[signals]\nerr = "mean(sensor.c_meas) - controller.c0"\ngap = "abs(err) * (controller.mode == 0)"\n'
        'share = "moving_mean(gap > 1, 10)"\n'
        '[[requirement]]\nname = "e"\nformula = "always (abs(err) <= 3)"\n'
        '[[requirement]]\nname = "g"\nformula = "always (share <= 0.5)"\n',
    )
    signals = {f"sensor.c_meas[{i}]": np.full(TIME.size, 50.0 + i) for i in range(1, 5)}  # mean 52.5
    signals["controller.mode"] = np.where(TIME < 30, 1.0, 0.0)  # track only after 30 s
    result = evaluate_spec(load_spec(path), TIME, signals, {"controller.c0": 50.0})
    assert result["requirements"]["e"]["robustness"] == pytest.approx(0.5)
    assert result["requirements"]["g"]["robustness"] == pytest.approx(-0.5)  # the last 10 s all above 1


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ('[signals]\nd = "x"\n', "'x' is not defined above"),
        (
            '[signals]\ndist = "plume.level_distance"\n'
            '[[requirement]]\nname = "a"\nformula = "always (dst <= 1)"\n',
            "'dst' is no signal of [signals]; did you mean 'dist'?",
        ),
        (
            '[signals]\nd = "plume.level_distance"\n[[requirement]]\nname = "a"\nformula = "always (d <= "\n',
            "is not STL",
        ),
        (
            REQUIREMENT + 'frm = "lock"\n',
            "requirement[0].frm: unknown key; did you mean 'from'?",
        ),
        ('[signals]\nd = "__import__(1)"\n', "__import__ is no function"),
        (
            REQUIREMENT + 'from = "later"\n',
            'expected "start", "transient", "lock" or a number of seconds',
        ),
        ("", "requirement: missing"),
    ],
)
def test_bad_spec_files_get_one_line_naming_the_key(tmp_path: Path, body: str, message: str) -> None:
    with pytest.raises(ConfigError, match=None) as error:
        load_spec(_spec(tmp_path, body))
    assert message in str(error.value) and "\n" not in str(error.value)
    assert str(error.value).startswith(str(tmp_path / "s.toml"))


def test_an_unknown_key_names_its_line(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text('[spec]\nname = "s"\nlok = "1"\n')
    with pytest.raises(ConfigError, match=r"s.toml:3: spec.lok: unknown key; did you mean 'lock'\?"):
        load_spec(path)


def test_a_signal_the_run_does_not_record_is_named(tmp_path: Path) -> None:
    path = _spec(
        tmp_path,
        '[signals]\nd = "plume.level_distanc"\n[[requirement]]\nname = "a"\nformula = "always (d <= 1)"\n',
    )
    with pytest.raises(
        ConfigError,
        match="'plume.level_distanc' is not recorded in this run; did you mean 'plume.level_distance'",
    ):
        evaluate_spec(load_spec(path), TIME, {"plume.level_distance": TIME}, {})


def test_check_prints_each_requirements_robustness_of_a_run_folder(
    tmp_path: Path, fmus: Path, capsys: pytest.CaptureFixture
) -> None:
    from plumecosim.cli import main
    from plumecosim.mission.scenario import run_scenario

    run = tmp_path / "run"
    metrics = run_scenario(
        ROOT / "scenarios" / "paper_case1.toml", run, ["controller=robust"], keep=(),
        spec=load_spec(ROOT / "specs" / "paper_tracking.toml"),
    )  # fmt: skip
    code = main(["check", str(run), "--spec", str(ROOT / "specs" / "paper_tracking.toml")])
    printed = capsys.readouterr().out
    evaluation = metrics["spec"]
    assert code == (0 if evaluation["holds"] else 1)
    for name, entry in evaluation["requirements"].items():
        assert name in printed and f"{entry['robustness']:.4g}" in printed
    # the distance requirement reads the step-rate signal: its robustness is 0.5 m minus the largest
    # distance after the transient
    from plumecosim.runtime.results import signals_from_netcdf

    signals = signals_from_netcdf(run / "results.nc")
    late = signals["time"] >= 20.0
    expected = 0.5 - np.abs(signals["plume.level_distance"][late]).max()
    assert evaluation["requirements"]["on_curve"]["robustness"] == pytest.approx(expected, abs=1e-9)
    assert (
        main(["check", str(tmp_path / "nowhere"), "--spec", str(ROOT / "specs" / "paper_tracking.toml")]) == 2
    )
    assert "no results.nc" in capsys.readouterr().err


@pytest.mark.parametrize(
    "formula",
    [
        "always (abs(d) <= 0.5)",
        "eventually[0:2.5] (d > 1) and not (m == 0)",
        "always[1:3] ((m > 0.2) -> (d - 2 * m >= -1))",
        "eventually (always[0:1] (d < m / 2 + 0.1)) or (d !== m)",
        "always ((d >= 0.3) implies eventually[0.5:1.5] (m <= d))",
    ],
)
def test_the_vectorised_robustness_equals_rtamts_own_evaluation(formula: str) -> None:
    from plumecosim.mission.spec import _parse_stl, _robustness_signal

    rng = np.random.default_rng(11)
    period, n = 0.05, 400
    traces = {"d": rng.normal(0.5, 1.0, n), "m": np.round(rng.random(n), 1)}
    stl, words = _parse_stl("test", formula, {"d", "m"}, period)
    expected = stl.evaluate(
        {"time": (np.arange(n) * period).tolist()} | {w: traces[w].tolist() for w in words}
    )
    ours = _robustness_signal(stl.ast.specs[0], traces, period)
    assert np.array_equal(ours, np.array([v for _, v in expected]))
