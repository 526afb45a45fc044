"""One typed configuration (issue 29, item 2): every run-level file kind is a schema of
:class:`plumecosim.schema.Field`, and every key of it refuses a wrong type, a value out of its range
and a misspelt name with the file, the line and (for a name) the nearest known one; overrides made
by code keep their values' types."""

from __future__ import annotations

import json
import re
import shutil
import tomllib
from pathlib import Path

import pytest

from plumecosim.errors import PlumecosimError
from plumecosim.mission.scenario import SCENARIO_SCHEMA, check_settings, prepare_scenario
from plumecosim.runtime.seeds import component_seed
from plumecosim.runtime.system import (
    COMPONENT_SCHEMA,
    EXPERIMENT_SCHEMA,
    RECORD_SCHEMA,
    apply_overrides,
    load_system,
)
from plumecosim.schema import Field, Override
from plumecosim.studies.study_file import PLOT_SCHEMA, SAMPLE_SCHEMA, STUDY_SCHEMA, load_study
from plumecosim.verify.config import VERIFY_SCHEMA, load_config

TESTS = Path(__file__).resolve().parent
SCENARIOS = TESTS.parent / "scenarios"


def _toml(value) -> str:
    """A TOML literal of a plain value (the tests' own, independent of schema.dump_toml)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return repr(value)


def _wrong_type(field: Field) -> str:
    """A value of another type than the field's (a number for a string, a string for the rest)."""
    return "1" if field.kind is str else '"x"'


def _out_of_range(field: Field) -> tuple[str, str] | None:
    """A value of the field's type that its range, choices or check refuses, and a text the error
    must hold (the suggestion of a misspelt choice); None if the field takes every value of its type."""
    if field.choices is not None and isinstance(field.choices[0], str):
        word = f"{field.choices[0]}x"
        return _toml([word] if field.kind is list else word), f"did you mean {field.choices[0]!r}?"
    if field.choices is not None:
        bad = max(field.choices) + 1
        return _toml([bad] if field.kind is list else bad), "is not allowed; expected"
    if field.low is not None or field.high is not None:
        bad = field.low - 1 if field.low is not None else field.high + 1
        bad = int(bad) if field.kind is int or field.items is int else float(bad)
        return _toml([bad] if field.kind is list else bad), "is not allowed; expected"
    if field.check is not None:
        element = {float: 1.0, int: 1, str: "x"}.get(field.items, "x")
        candidates = {float: [0.0, -1.0], list: [[], [element]], str: [" "]}.get(field.kind, [])
        for value in candidates:
            if not field.check[0](value):
                return _toml(value), "is not allowed; expected"
    return None


def _misspelt(key: str) -> str:
    return key + key[-1]


def _cases(schemas: dict[str, dict[str, Field]], skip: tuple[str, ...] = ()) -> list:
    """``(section, key, kind of fault)`` for every key of every schema: the wrong type, the out of
    range value when the field has a range, the misspelt key."""
    cases = []
    for section, schema in schemas.items():
        for key, field in schema.items():
            if f"{section}.{key}" in skip or field.kind is object:
                continue
            cases.append(pytest.param(section, key, "type", id=f"{section}.{key}-type"))
            if _out_of_range(field) is not None:
                cases.append(pytest.param(section, key, "range", id=f"{section}.{key}-range"))
            cases.append(pytest.param(section, key, "unknown", id=f"{section}.{key}-unknown"))
    return cases


def _fault(schema: dict[str, Field], key: str, fault: str) -> tuple[str, str, str]:
    """The line to write (``key = value``), the key the error names, and a text it must hold."""
    field = schema[key]
    if fault == "type":
        return f"{key} = {_wrong_type(field)}", key, "is not allowed; expected"
    if fault == "range":
        value, expected = _out_of_range(field)
        return f"{key} = {value}", key, expected
    value = _wrong_type(field) if field.kind is not str else '"x"'
    return f"{_misspelt(key)} = {value}", _misspelt(key), f"unknown key; did you mean {key!r}?"


def _assert_names_line(message: str, path: Path, line: int, name: str, expected: str) -> None:
    assert "\n" not in message
    assert re.search(rf"{re.escape(str(path))}:{line}: {re.escape(name)}: ", message), message
    assert expected in message, message


# ------------------------------------------------------------------------------------ system file

SYSTEM_TABLES = {
    "experiment": ("[experiment]\nstop = 1.0\nstep = 0.1\n", EXPERIMENT_SCHEMA),
    "components.a": ('[components.a]\nfmu = "{lag}"\n', COMPONENT_SCHEMA),
    "record": ("[record]\n", RECORD_SCHEMA),
}


@pytest.mark.parametrize(
    ("section", "key", "fault"),
    _cases(
        {name: schema for name, (_, schema) in SYSTEM_TABLES.items()},
        skip=("experiment.stop", "experiment.step", "components.a.fmu"),  # the file's own lines
    ),
)
def test_every_system_file_key_names_file_line_and_suggestion(tmp_path, fmus, section, key, fault):
    line, name, expected = _fault(SYSTEM_TABLES[section][1], key, fault)
    tables = [text.format(lag=fmus / "Lag.fmu") for text, _ in SYSTEM_TABLES.values()]
    position = list(SYSTEM_TABLES).index(section)
    tables[position] += line + "\n"
    text = "".join(tables)
    path = tmp_path / "system.toml"
    path.write_text(text)
    with pytest.raises(PlumecosimError) as error:
        load_system(path)
    _assert_names_line(
        str(error.value), path, text.splitlines().index(line) + 1, f"{section}.{name}", expected
    )


def test_a_misspelt_top_level_table_names_its_line_and_the_table(tmp_path, fmus):
    path = tmp_path / "system.toml"
    path.write_text(
        f'[experiment]\nstop = 1.0\nstep = 0.1\n[components.a]\nfmu = "{fmus / "Lag.fmu"}"\n[recrd]\n'
    )
    with pytest.raises(PlumecosimError, match=r"system.toml: recrd: unknown key; did you mean 'record'\?"):
        load_system(path)


# ------------------------------------------------------------------------------- [scenario] table


@pytest.mark.parametrize(("section", "key", "fault"), _cases({"scenario": SCENARIO_SCHEMA}))
def test_every_scenario_key_names_file_line_and_suggestion(tmp_path, section, key, fault):
    line, name, expected = _fault(SCENARIO_SCHEMA, key, fault)
    text = f'[experiment]\nstop = 1.0\n[scenario]\ntitle = "t"\n{line}\n'
    if key == "title" and fault != "unknown":
        text = f"[experiment]\nstop = 1.0\n[scenario]\n{line}\n"
    path = tmp_path / "case.toml"
    path.write_text(text)
    with pytest.raises(PlumecosimError) as error:
        check_settings(path, tomllib.loads(text)["scenario"], text)
    _assert_names_line(
        str(error.value), path, text.splitlines().index(line) + 1, f"scenario.{name}", expected
    )


# ------------------------------------------------------------------------------------- study file

STUDY_HEAD = "[study]\nname = 's'\nscenario = 'oscillator_scenario.toml'\nmetrics = ['rho']\n"
STUDY_TABLES = {
    "study": (STUDY_HEAD, "[parameters]\nk = [1, 2]\n", STUDY_SCHEMA),
    "sample": (STUDY_HEAD, "[sample]\nn = 2\nbounds = { k = [1, 2] }\n", SAMPLE_SCHEMA),
    "plot": (STUDY_HEAD + "[parameters]\nk = [1, 2]\n", "[plot]\n", PLOT_SCHEMA),
}


@pytest.mark.parametrize(
    ("section", "key", "fault"),
    _cases(
        {name: schema for name, (_, _, schema) in STUDY_TABLES.items()},
        skip=("study.name", "study.scenario", "study.metrics", "sample.n", "sample.bounds"),  # written
    ),
)
def test_every_study_file_key_names_file_line_and_suggestion(tmp_path, section, key, fault):
    head, table, schema = STUDY_TABLES[section]
    line, name, expected = _fault(schema, key, fault)
    if section == "study":
        text = head + line + "\n" + table
    else:
        text = head + table + line + "\n"
    shutil.copy(TESTS / "studies" / "oscillator_scenario.toml", tmp_path)
    path = tmp_path / "study.toml"
    path.write_text(text)
    with pytest.raises(PlumecosimError) as error:
        load_study(path)
    _assert_names_line(
        str(error.value), path, text.splitlines().index(line) + 1, f"{section}.{name}", expected
    )


@pytest.mark.parametrize("key", ["name", "scenario", "metrics"])
def test_the_study_files_written_keys_refuse_a_wrong_type_and_a_misspelling(tmp_path, key):
    shutil.copy(TESTS / "studies" / "oscillator_scenario.toml", tmp_path)
    path = tmp_path / "study.toml"
    lines = STUDY_HEAD.splitlines()
    at = next(i for i, text in enumerate(lines) if text.startswith(f"{key} ="))
    for line, expected in (
        (f"{key} = 1", "is not allowed; expected"),
        (lines[at].replace(key, _misspelt(key), 1), f"unknown key; did you mean {key!r}?"),
    ):
        text = "\n".join([*lines[:at], line, *lines[at + 1 :]]) + "\n[parameters]\nk = [1, 2]\n"
        path.write_text(text)
        with pytest.raises(PlumecosimError) as error:
            load_study(path)
        name = line.partition(" =")[0]
        _assert_names_line(str(error.value), path, at + 1, f"study.{name}", expected)


# ---------------------------------------------------------------------------------- verify config


@pytest.mark.parametrize(("section", "key", "fault"), _cases({"verify": VERIFY_SCHEMA}))
def test_every_verify_config_key_names_file_line_and_suggestion(tmp_path, section, key, fault):
    line, name, expected = _fault(VERIFY_SCHEMA, key, fault)
    text = f"[verify]\nn_points = 4\n{line}\n" if key != "n_points" else f"[verify]\n{line}\n"
    path = tmp_path / "config.toml"
    path.write_text(text)
    with pytest.raises(PlumecosimError) as error:
        load_config(path)
    _assert_names_line(str(error.value), path, text.splitlines().index(line) + 1, f"verify.{name}", expected)


# -------------------------------------------------------------------------------- typed overrides


@pytest.mark.parametrize(
    "value", [7, 0.1, 1e300, True, "slow", 'a "quoted" = path\\x', "1.5", "", [1, 2.5, "x"], {"a": 1}]
)
def test_an_override_keeps_its_type_through_its_text_and_json(value):
    override = Override("c.p", value, "a test")
    assert Override.parse(override.text).value == value
    assert type(Override.parse(override.text).value) is type(value)
    back = Override.from_json(json.loads(json.dumps(override.to_json())))
    assert back == override and type(back.value) is type(value)


def test_a_snapshot_path_with_quotes_and_equals_and_an_int_seed_survive_prepare_scenario(tmp_path, fmus):
    """Failed before the overrides were typed: the snapshot file went through
    ``plume.snapshot_file="{path}"``, TOML-parsed again, and a path holding a quote broke it."""
    folder = tmp_path / 'odd = "name"'
    folder.mkdir()
    field_file = folder / "plume_field.bin"
    system = prepare_scenario(SCENARIOS / "paper_case1.toml", field_file, ["experiment.stop=2"], seed=7)
    assert system.components["plume"].parameters["snapshot_file"] == str(field_file)
    seed = system.components["sensor"].parameters["seed"]
    assert type(seed) is int and seed == component_seed(7, "sensor.seed")
    assert "plume.snapshot_file=" in system.text  # the recorded text names it, escaped
    assert tomllib.loads(f"v = {system.text.split('plume.snapshot_file=')[1].split(' plume.')[0]}")[
        "v"
    ] == str(field_file)


def test_a_string_study_value_that_reads_as_a_number_stays_a_string(tmp_path):
    """A string parameter value went through ``key=1.5``, re-parsed as a float; typed it stays "1.5",
    and an int seed stays an int; the run keys are those of the texts the study always hashed."""
    from plumecosim.studies.study_file import run_key

    shutil.copy(TESTS / "studies" / "oscillator_scenario.toml", tmp_path)
    path = tmp_path / "study.toml"
    path.write_text(STUDY_HEAD + "seed_parameter = 'osc.seed'\n[parameters]\n'osc.mode' = ['1.5', 'b']\n")
    study = load_study(path)
    mode, seed = study.runs[0].overrides
    assert mode.value == "1.5" and type(mode.value) is str
    assert type(seed.value) is int and seed.value == study.runs[0].seed
    assert study.runs[0].key == run_key(
        "oscillator_scenario.toml", ["osc.mode=1.5", f"osc.seed={seed.value}"]
    )


def test_a_variant_swap_and_a_removal_are_overrides_too(tmp_path, fmus):
    path = tmp_path / "system.toml"
    path.write_text(
        f'[experiment]\nstop = 1.0\nstep = 0.1\norder = ["a"]\n[components.a]\nfmu = "{fmus / "Lag.fmu"}"\n'
        f'[variants.a.slow]\nfmu = "{fmus / "Lag.fmu"}"\nparameters = {{ T = 5.0 }}\n'
    )
    system = load_system(path)
    swapped = apply_overrides(system, [Override("a", "slow", "a test"), Override("experiment.order", None)])
    assert swapped.components["a"].parameters == {"T": 5.0} and swapped.order is None
    with pytest.raises(
        PlumecosimError, match=r"--set a=\"slw\" \(from a test\): unknown variant 'slw'.*'slow'"
    ):
        apply_overrides(system, [Override("a", "slw", "a test")])


HIL_COMPONENT = '''
from plumecosim.runtime.components import PythonComponent, VariableInfo


class Board(PythonComponent):
    """A stand-in for a board in the loop: it asks for real time and has a raw log file."""

    needs_realtime = True
    declared_variables = [
        VariableInfo("log_file", "String", "parameter", "fixed", None, ""),
        VariableInfo("y", "Real", "output", "discrete", None, 0.0),
    ]

    def do_step(self, t, h):
        pass
'''


def test_the_hil_log_file_of_a_folder_with_quotes_and_equals_is_set_as_it_is(tmp_path):
    """The raw log's path went through ``hil.log_file="{path}"``, TOML-parsed again."""
    from plumecosim.mission.scenario import RunContext, _observed

    (tmp_path / "board_module.py").write_text(HIL_COMPONENT)
    path = tmp_path / "system.toml"
    path.write_text('[experiment]\nstop = 1.0\nstep = 0.5\n[components.hil]\npython = "board_module:Board"\n')
    out = tmp_path / 'run "a" = b'
    out.mkdir()
    run = RunContext(path, load_system(path), out / "plume_field.bin", out)
    observers = _observed(run)
    assert run.pacer in observers and run.guard in observers
    assert run.system.components["hil"].parameters["log_file"] == str((out / "hil_raw_log.jsonl").resolve())


def test_verify_reads_a_scenario_built_on_a_base_file(fmus):
    """Failed before: a scenario whose components are in its base file was read as a plain config
    ('unknown key(s) ['base', 'events', 'scenario']')."""
    config = load_config(SCENARIOS / "sensor_faults_case1.toml")
    assert config.controller == load_config(SCENARIOS / "paper_case1.toml").controller
