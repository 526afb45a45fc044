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


def test_a_drawn_value_keeps_its_type_and_bits_from_the_cube_to_the_run(tmp_path: Path, fmus: Path) -> None:
    """decode -> Override -> apply_overrides -> the reproducing scenario file: a float keeps its bits,
    an int stays an int, a string with '=', quotes and a space stays that string (none of them is
    written as KEY=VALUE and parsed again)."""
    import pickle

    from plumecosim.runtime import json_output
    from plumecosim.schema import Override
    from plumecosim.studies.space import write_scenario

    x = 0.1 + 2**-40
    odd = 'x="y" =z.bin'
    path = tmp_path / "space.toml"
    path.write_text(
        HEAD.format(s=ROOT / "scenarios" / "paper_case1.toml", p=ROOT / "specs" / "paper_tracking.toml")
        + "overrides = ['controller.c0 = 50']\n"
        + f'[parameters]\n"sensor.noise_std" = [{x!r}, {x!r}]\n"sensor.seed" = [3, 9]\n'
        + f'"plume.snapshot_file" = {{ choice = [{json_output.dumps(odd)}] }}\n'
    )
    space = load_space(path, [Override.parse("sensor.response_time=0.25")])
    assert [(o.key, o.value) for o in space.overrides] == [
        ("controller.c0", 50),
        ("sensor.response_time", 0.25),
    ]
    point = space.decode(space.sample(1)[0])
    drawn = {o.key: o.value for o in point.overrides[len(space.overrides) :]}
    assert drawn["sensor.noise_std"].hex() == x.hex() and type(drawn["sensor.noise_std"]) is float
    assert type(drawn["sensor.seed"]) is int and 3 <= drawn["sensor.seed"] <= 9
    assert drawn["plume.snapshot_file"] == odd
    assert point.values["sensor.noise_std"] == x and point.values["plume.snapshot_file"] == odd
    # across a process boundary (pickled to a warm worker, or as JSON) and as its text
    for o in point.overrides:
        assert pickle.loads(pickle.dumps(o)) == o
        again = Override.from_json(json_output.loads(json_output.dumps(o.to_json())))
        assert (again.key, again.value, type(again.value)) == (o.key, o.value, type(o.value))
        assert Override.parse(o.text).value == o.value
    system = apply_overrides(load_system(space.scenario), list(point.overrides))
    for key, value in drawn.items():
        got = system.parameter(*key.split("."))
        assert (got, type(got)) == (value, type(value)), key
    assert system.parameter("sensor", "noise_std").hex() == x.hex()
    written = write_scenario(with_events(system, list(point.events)), tmp_path / "world.toml", "a world")
    reread = load_system(written)
    for key, value in drawn.items():
        got = reread.parameter(*key.split("."))
        assert (got, type(got)) == (value, type(value)), key
    assert (reread.parameter("controller", "c0"), reread.parameter("sensor", "response_time")) == (50, 0.25)


def test_searches_of_the_new_folders_resume_and_an_older_folder_is_one_line(
    tmp_path: Path, fmus: Path
) -> None:
    """search.json keeps the fixed overrides as typed tables: the same values resume (however they are
    written), other values or types do not; a folder that stored them as texts is refused in a line."""
    from plumecosim.schema import Override
    from plumecosim.studies.search import claim_search

    robust = load_space(CASE1, [Override.parse("controller=robust"), Override.parse("controller.c0=50.0")])
    claim_search(robust, tmp_path, "falsify", "a")
    stored = json.loads((tmp_path / "search.json").read_text())["overrides"]
    assert [(o["key"], o["value"]) for o in stored] == [("controller", "robust"), ("controller.c0", 50.0)]
    for same in (
        ['controller="robust"', "controller.c0=50.0"],
        [Override("controller", "robust"), "controller.c0=5e1"],
    ):
        claim_search(load_space(CASE1, same), tmp_path, "falsify", "a")
    for other in (["controller=robust", "controller.c0=50"], ["controller.c0=50.0", "controller=robust"]):
        with pytest.raises(ConfigError, match="holds the evaluations of another search"):
            claim_search(load_space(CASE1, other), tmp_path, "falsify", "a")
    older = tmp_path / "older"
    older.mkdir()
    (older / "search.json").write_text(
        json.dumps(
            {
                **json.loads((tmp_path / "search.json").read_text()),
                "overrides": ["controller=robust", "controller.c0=50.0"],
            }
        )
    )
    with pytest.raises(ConfigError, match="written by an older plumecosim") as error:
        claim_search(robust, older, "falsify", "a")
    assert "\n" not in str(error.value) and "new folder" in str(error.value)


@pytest.mark.medium
def test_a_resumed_search_reads_back_a_world_whose_robustness_is_minus_infinity(tmp_path: Path) -> None:
    """A world that never locks scores -inf (json_output logs it as a flagged null): the log read back
    on resuming gives the same evaluation, -inf included (it raised a TypeError)."""
    from plumecosim.runtime import json_output
    from plumecosim.studies import search
    from plumecosim.studies.space import Point

    point = Point((0.5,), {"controller.c0": 40.0}, ())
    evaluation = search.Evaluation(3, point, "done", -math.inf, {"holds_after_lock": -math.inf}, 2.5)
    log = tmp_path / "evaluations.jsonl"
    log.write_text(json_output.dumps(evaluation.as_json()) + "\n")
    read = search._from_log(search.read_log(log)[3], point)
    assert read.robustness == read.requirements["holds_after_lock"] == -math.inf
    # (as JSON: its calibration floor is NaN, unknown, and a NaN equals no NaN in a dataclass's ==)
    assert json_output.dumps(read.as_json()) == json_output.dumps(evaluation.as_json())


def test_falsify_and_certify_resume_their_folders_with_typed_set(
    tmp_path: Path, fmus: Path, capsys: pytest.CaptureFixture
) -> None:
    """The commands parse --set into typed overrides, as every command does; the same command on the
    same folder runs nothing again."""
    from plumecosim.cli import main

    for command, extra, count in (
        ("falsify", ["--budget", "4", "--population", "4"], 4),
        ("certify", ["--runs", "4", "--batch", "4", "--no-early-stop"], 4),
    ):
        out = tmp_path / command
        argv = [
            command,
            str(CASE1),
            "--out",
            str(out),
            "--workers",
            "2",
            "--set",
            'controller="robust"',
            *extra,
        ]
        first = main(argv)
        printed = capsys.readouterr().out
        assert f'{command} case1 (controller="robust")' in printed, printed
        stored = json.loads((out / "search.json").read_text())["overrides"]
        assert [(o["key"], o["value"], o["source"]) for o in stored] == [("controller", "robust", "--set")]
        log = (out / "evaluations.jsonl").read_text()
        assert len(log.splitlines()) == count
        assert main(argv) == first  # resumed: the same result from the log, nothing run again
        assert (out / "evaluations.jsonl").read_text() == log
        capsys.readouterr()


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
