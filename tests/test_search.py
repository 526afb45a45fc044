"""Scenario spaces, falsification and statistical certificates (plumecosim.studies.space, .search)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import binom

from plumecosim.mission.scenario import run_for_spec, run_scenario
from plumecosim.mission.spec import load_spec
from plumecosim.runtime.system import apply_overrides, load_system, with_events
from plumecosim.schema import ConfigError
from plumecosim.studies.search import certify, clopper_pearson, falsify
from plumecosim.studies.space import load_space

ROOT = Path(__file__).resolve().parent.parent
HEAD = '[space]\nname = "x"\nscenario = "{s}"\nspec = "{p}"\n'
WIDE, CASE1 = ROOT / "spaces" / "wide.toml", ROOT / "spaces" / "case1.toml"


def test_shipped_spaces_load_and_decode_inside_their_ranges(fmus: Path) -> None:
    for path in sorted((ROOT / "spaces").glob("*.toml")):
        space = load_space(path)
        for u in space.sample(50):
            point = space.decode(u)
            for name, spec in space.parameters.items():
                if isinstance(spec, list):
                    assert spec[0] <= point.values[name] <= spec[1] + space.base["experiment.step"], name
            stop = space.stop_of(point.values)
            for event in point.events:
                assert space.base["experiment.start"] <= event["time"] < stop
            system = apply_overrides(load_system(space.scenario), list(point.overrides))
            assert len(with_events(system, list(point.events)).events) == len(point.events)  # it runs
        assert space.decode(space.sample(1)[0]) == space.decode(space.sample(1)[0])  # seeded


def test_the_wide_space_faults_a_share_of_the_worlds_as_its_file_says(fmus: Path) -> None:
    space = load_space(WIDE)
    points = [space.decode(u) for u in space.sample(2000, seed=7)]
    faulted = sum(bool(p.events) for p in points)
    p = space.tables["fault"]["probability"]
    low, high = binom.ppf([0.0005, 0.9995], 2000, p)  # a 99.9 % band of the count
    assert low <= faulted <= high
    kinds = {p.fault_class() for p in points}
    assert kinds == {"no fault", "dead", "stuck", "drift", "intermittent"}
    starts = [math.hypot(p.values["usv.x0"], p.values["usv.y0"]) for p in points]
    assert max(starts) <= 50.0 + 1e-9 and max(starts) > 45.0


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[spcae]\n", "spcae: unknown table; did you mean 'space'?"),
        (
            '[space]\nname = "x"\nscenario = "{s}"\nspec = "s.toml"\n',
            "space.spec: ",
        ),
        (
            HEAD + "[current]\nspeed = [0.3, 0.1]\n",
            "current.speed: [0.3, 0.1] is not allowed; expected a list of numbers in [0, 5]",
        ),
        (
            HEAD + '[parameters]\n"controller.c00" = [1.0, 2.0]\n',
            "controller.c00",
        ),
        (
            HEAD + '[fault]\nprobability = 0.3\nkinds = ["dead", "melted"]\n',
            "fault.kinds",
        ),
        (
            HEAD + '[fault]\nprobability = 0.3\ntarget = "sensor.c_mea[{{i}}]"\n',
            "a world of this space cannot run",
        ),
    ],
)
def test_bad_space_files_get_one_line_naming_the_key(
    tmp_path: Path, fmus: Path, text: str, message: str
) -> None:
    path = tmp_path / "space.toml"
    path.write_text(
        text.format(s=ROOT / "scenarios" / "paper_case1.toml", p=ROOT / "specs" / "wide_tracking.toml")
    )
    with pytest.raises(ConfigError) as error:
        load_space(path)
    assert message in str(error.value) and "\n" not in str(error.value) and str(path) in str(error.value)


def test_clopper_pearson_bounds_hold_their_coverage() -> None:
    """The one-sided lower bound at 95 % is below the true p in at least 95 % of binomial draws."""
    rng = np.random.default_rng(3)
    for p in (0.5, 0.9, 0.97):
        covered = 0
        for _ in range(2000):
            k = int(rng.binomial(40, p))
            covered += clopper_pearson(k, 40, 0.95)[0] <= p
        assert covered / 2000 >= 0.95 - 3 * math.sqrt(0.05 * 0.95 / 2000)
    assert clopper_pearson(0, 10, 0.95)[0] == 0.0 and clopper_pearson(10, 10, 0.95)[1] == 1.0


def test_a_run_for_the_spec_alone_has_the_full_runs_robustness(tmp_path: Path, fmus: Path) -> None:
    """A search's evaluation (no snapshots, no files, no metrics) is the same run: events included."""
    scenario, spec = (
        ROOT / "scenarios" / "sensor_faults_case1.toml",
        load_spec(ROOT / "specs" / "paper_tracking.toml"),
    )
    assert load_system(scenario).events  # the scenario's own faults, mid-run
    extra = [{"time": 20.0, "target": "sensor.c_meas[1]", "action": "hold", "until": 25.0}]
    full = run_scenario(scenario, tmp_path / "full", keep=(), events=extra, spec=spec)
    lean = run_for_spec(scenario, tmp_path / "lean", [], tuple(extra), spec)
    assert lean["spec"] == full["spec"] and lean["status"] == full["status"] == "ok"
    assert [p.name for p in (tmp_path / "lean").glob("[!.]*")] == ["metrics.json"]  # and the claim


@pytest.mark.medium
def test_falsify_finds_the_paper_law_off_its_spec_and_the_counterexample_reproduces(
    tmp_path: Path, fmus: Path
) -> None:
    space = load_space(CASE1)
    report = falsify(space, tmp_path / "f", budget=12, population=6, workers=2)
    assert report["evaluations"] == 12
    assert report["first_counterexample"] is not None and report["first_counterexample"] <= 12
    row = report["counterexamples"][0]
    path = Path(row["command"].split()[2])
    assert path.is_file() and (tmp_path / "f" / "robustness.png").is_file()
    written = list((tmp_path / "f" / "counterexamples").glob("world_*.toml"))
    assert len(written) == report["counterexamples_found"] == len(report["counterexamples"])
    logged = {
        json.loads(line)["index"]: json.loads(line) for line in (tmp_path / "f" / "evaluations.jsonl").open()
    }
    metrics = run_scenario(path, tmp_path / "again", keep=(), spec=load_spec(space.spec))
    assert metrics["spec"]["robustness"] == logged[row["index"]]["robustness"]  # the same bits
    # the same folder resumes: a larger budget runs only the new evaluations
    again = falsify(space, tmp_path / "f", budget=18, population=6, workers=2)
    lines = (tmp_path / "f" / "evaluations.jsonl").read_text().splitlines()
    assert again["evaluations"] == 18 and len(lines) == 18


@pytest.mark.medium
def test_certify_states_the_bound_and_stops_once_decided(tmp_path: Path, fmus: Path) -> None:
    space = load_space(CASE1)
    report = certify(space, tmp_path / "c", runs=64, batch=8, workers=2)
    assert report["decision"] == "refuted" and report["runs"] == 8  # the paper law fails at once
    assert report["upper_bound"] < report["target"] and report["looks"] == 8
    assert len(list((tmp_path / "c" / "failures").glob("*.toml"))) == report["runs"] - report["holds"]
    lower, upper = clopper_pearson(report["holds"], report["runs"], 1 - 0.05 / 8)
    assert (report["lower_bound"], report["upper_bound"]) == (lower, upper)


def test_a_folder_holds_one_search(tmp_path: Path, fmus: Path) -> None:
    from plumecosim.studies.search import claim_search

    case1 = load_space(CASE1)
    claim_search(case1, tmp_path, "certify", "a")
    claim_search(case1, tmp_path, "certify", "a")  # the same search resumes
    with pytest.raises(ConfigError, match="its scenario's files or FMUs have changed since"):
        claim_search(case1, tmp_path, "certify", "b")
    for space, kind in (
        (case1, "falsify"),
        (load_space(CASE1, ["controller=robust"]), "certify"),
        (load_space(WIDE), "certify"),
    ):
        with pytest.raises(ConfigError, match="holds the evaluations of another search"):
            claim_search(space, tmp_path, kind, "a")


def test_the_verification_pages_first_counterexample_reproduces_from_a_clone(
    tmp_path: Path, fmus: Path
) -> None:
    """docs/verification.md's Case 1 table: its first row's command (a file in docs/counterexamples/)
    gives the robustness the row prints."""
    rows = [
        line
        for line in (ROOT / "docs" / "verification.md").read_text().splitlines()
        if "`plumecosim run" in line
    ]
    row = next(r for r in rows if "falsify_case1_paper" in r)
    printed, command = row.split(" | ")[1], row.split("`")[-2].split()
    assert command[0:2] == ["plumecosim", "run"] and (ROOT / command[2]).is_file()
    spec = load_spec(ROOT / command[command.index("--spec") + 1])
    metrics = run_scenario(ROOT / command[2], tmp_path / "run", keep=(), spec=spec)
    assert f"{metrics['spec']['robustness']:.3g}" == printed
