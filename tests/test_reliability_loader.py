"""Property-based tests of the system-file loader (issue 16): whatever the document, ``load_system``
and ``apply_overrides`` raise only ``SystemFileError`` (a one-line PlumecosimError), never another
exception (a traceback)."""

from __future__ import annotations

import os
import string

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from plumecosim.paths import DEFAULT_SCENARIO, FMUS_DIR
from plumecosim.runtime.system import SystemFileError, apply_overrides, load_system

CASE1 = DEFAULT_SCENARIO.read_text().splitlines()
VALUES = [
    "nan", "inf", "-inf", "-1", "0", "1e400", "1e-300", "1e12", '"x"', "[]", "{}", "true", '"no"',
    '"../nope.fmu"', "[1, 2]", '["a.y -> b.u"]', "{ a = 1 }", '"plumecosim.nope:X"', "''", "[[1], [2]]",
]  # fmt: skip
keys = st.text(string.ascii_letters + "_.", min_size=1, max_size=12)
values = st.one_of(st.sampled_from(VALUES), st.text(max_size=12).map(repr), st.floats().map(repr))


def _mutate(draw, lines: list[str]) -> str:
    """``lines`` with a few deleted, duplicated, given another value, inserted or garbled."""
    lines = list(lines)
    for _ in range(draw(st.integers(1, 4))):
        k = draw(st.integers(0, len(lines) - 1))
        operation = draw(st.sampled_from(["delete", "duplicate", "value", "insert", "garble"]))
        if operation == "delete":
            del lines[k]
        elif operation == "duplicate":
            lines.insert(k, lines[k])
        elif operation == "value" and "=" in lines[k]:
            lines[k] = lines[k].split("=", 1)[0] + "= " + draw(values)
        elif operation == "insert":
            lines.insert(k, f"{draw(keys)} = {draw(values)}")
        elif operation == "garble":
            lines[k] = draw(st.text(max_size=30))
    return "\n".join(lines) + "\n"


@st.composite
def mutated_case1(draw) -> str:
    """Case 1 with a few lines deleted, duplicated, given another value, or inserted."""
    return _mutate(draw, CASE1)


@pytest.fixture(scope="module")
def scenario_dir(tmp_path_factory):
    """A folder beside a link to fmus/, so that Case 1's relative FMU paths resolve."""
    root = tmp_path_factory.mktemp("loader")
    os.symlink(FMUS_DIR, root / "fmus")
    (root / "scenarios").mkdir()
    return root / "scenarios"


def _load_only_system_file_errors(path) -> None:
    try:
        load_system(path)
    except SystemFileError:
        pass


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mutated_case1())
def test_mutations_of_case1_raise_only_system_file_errors(scenario_dir, text):
    path = scenario_dir / "mutated.toml"
    path.write_text(text)
    _load_only_system_file_errors(path)


toml_values = st.recursive(
    st.one_of(st.booleans(), st.integers(), st.floats(), st.text(max_size=8)),
    lambda inner: st.one_of(st.lists(inner, max_size=3), st.dictionaries(keys, inner, max_size=3)),
    max_leaves=8,
)


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return {"nan": "nan", "inf": "inf", "-inf": "-inf"}.get(repr(value), repr(value))
    if isinstance(value, str):
        return '"' + value.encode("unicode_escape").decode().replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f'"{k}" = {_toml(v)}' for k, v in value.items()) + "}"
    return str(value)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    st.dictionaries(
        st.sampled_from(["experiment", "components", "connections", "record", "scenario", "x"]),
        toml_values,
        max_size=5,
    )
)
def test_random_toml_documents_raise_only_system_file_errors(scenario_dir, document):
    path = scenario_dir / "random.toml"
    path.write_text("".join(f"{k} = {_toml(v)}\n" for k, v in document.items()))
    _load_only_system_file_errors(path)


@settings(max_examples=80, deadline=None)
@given(st.lists(st.tuples(keys, values), min_size=1, max_size=3))
def test_random_overrides_of_case1_raise_only_system_file_errors(pairs):
    system = load_system(DEFAULT_SCENARIO)
    try:
        apply_overrides(system, [f"{k}={v}" for k, v in pairs])
    except SystemFileError:
        pass


@pytest.mark.parametrize(
    ("key", "value"), [("fmu", "nan"), ("fmu", "1"), ("fmu", "[]"), ("fmu", '" "'), ("python", "1")]
)
def test_a_component_path_that_is_not_a_string_is_one_line(scenario_dir, key, value) -> None:
    """``fmu = nan`` (found by the mutation test above) was a TypeError from pathlib."""
    path = scenario_dir / "bad_path.toml"
    path.write_text(f"[experiment]\nstop = 1.0\nstep = 0.1\n[components.a]\n{key} = {value}\n")
    with pytest.raises(SystemFileError, match=rf"components\.a\.{key}: .* expected a string"):
        load_system(path)


# -- the files of the other commands: specs, spaces, studies (issue 31, Show) ------------------------

ROOT = DEFAULT_SCENARIO.parent.parent
FILES = {
    "spec": [ROOT / "specs" / "paper_tracking.toml", ROOT / "specs" / "wide_tracking.toml"],
    "space": [ROOT / "spaces" / "case1.toml", ROOT / "spaces" / "wide.toml"],
    "study": [ROOT / "studies" / "case1_gains.toml", ROOT / "studies" / "case1_noise_period.toml"],
}


def _loader(kind: str):
    """The loader of a kind of file and the one error type it may raise."""
    if kind == "spec":
        from plumecosim.mission.spec import load_spec
        from plumecosim.schema import ConfigError

        return load_spec, ConfigError
    if kind == "space":
        from plumecosim.schema import ConfigError
        from plumecosim.studies.space import load_space

        return load_space, ConfigError
    from plumecosim.studies.study_file import StudyFileError, load_study

    return load_study, StudyFileError


@pytest.fixture(scope="module")
def command_files_dir(tmp_path_factory):
    """A folder beside links to the repository's scenarios, specs and fmus, so that the files'
    relative paths resolve as they do in their own folders."""
    root = tmp_path_factory.mktemp("command_files")
    for name in ("fmus", "scenarios", "specs"):
        os.symlink(ROOT / name, root / name)
    (root / "files").mkdir()
    return root / "files"


@st.composite
def mutated_file(draw, kind: str) -> str:
    """One of the kind's committed files, mutated (:func:`_mutate`)."""
    return _mutate(draw, draw(st.sampled_from(FILES[kind])).read_text().splitlines())


def _load_only_its_error(kind: str, path) -> None:
    load, error = _loader(kind)
    try:
        load(path)
    except error as raised:
        assert "\n" not in str(raised), str(raised)


@pytest.mark.medium
@pytest.mark.parametrize("kind", sorted(FILES))
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mutations_of_spec_space_and_study_files_raise_only_their_one_line_error(
    command_files_dir, kind, data
):
    path = command_files_dir / f"mutated_{kind}.toml"
    path.write_text(data.draw(mutated_file(kind)))
    _load_only_its_error(kind, path)


@pytest.mark.medium
@pytest.mark.parametrize("kind", sorted(FILES))
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_random_spec_space_and_study_documents_raise_only_their_one_line_error(command_files_dir, kind, data):
    tables = {
        "spec": ["spec", "signals", "requirement", "x"],
        "space": ["space", "parameters", "current", "start", "calibration", "vessel", "fault", "x"],
        "study": ["study", "parameters", "sample", "plot", "x"],
    }[kind]
    document = data.draw(st.dictionaries(st.sampled_from(tables), toml_values, max_size=5))
    path = command_files_dir / f"random_{kind}.toml"
    path.write_text("".join(f"{k} = {_toml(v)}\n" for k, v in document.items()))
    _load_only_its_error(kind, path)
