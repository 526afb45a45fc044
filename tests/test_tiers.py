"""The test tiers: ``make test-fast`` selects by the markers that docs/develop.md documents, and the
``hil`` marker is on every test that needs the AVR toolchain and simavr, and on no other.

Durations are not asserted here (speed is measured, not tested): which test is ``slow`` comes from
``pytest --durations=0`` (docs/develop.md, Tiers).
"""

from __future__ import annotations

import ast
import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
TESTS = REPO / "tests"
MAKE = shutil.which("make") or "make"
# a test needs the AVR toolchain when it (or a fixture, helper or class it uses) asks whether the
# toolchain is there or drives the emulated board
NEEDS_TOOLCHAIN = {"toolchain_missing", "EmulatedBoard"}


def _registered_markers() -> dict[str, str]:
    options = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]
    assert "--strict-markers" in options["addopts"]  # a misspelt marker is an error, not a no-op
    return dict(line.split(": ", 1) for line in options["markers"])


def _make_n(*arguments: str, path: str | None = None) -> list[str]:
    """The commands ``make -n`` prints for ``arguments`` (none is run), one per line."""
    env = {**os.environ, "PATH": path or os.environ["PATH"]}
    done = subprocess.run(
        [MAKE, "-n", "-s", *arguments], cwd=REPO, capture_output=True, text=True, env=env, check=False
    )
    assert done.returncode == 0, done.stderr
    return done.stdout.splitlines()


def _pytest_line(*arguments: str) -> str:
    (line,) = [line for line in _make_n(*arguments) if "-m pytest" in line]
    return line


def _tiers_section() -> str:
    text = (REPO / "docs" / "develop.md").read_text()
    match = re.search(r"^## Tiers\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    assert match, "docs/develop.md has no '## Tiers' section"
    return match.group(1)


def test_the_fast_tier_selects_by_registered_markers_as_documented() -> None:
    """``make test-fast`` runs pytest with one ``-m`` expression over registered markers only, the one
    docs/develop.md's Tiers section states; ``make test`` selects nothing away (``make test HIL=off``:
    below); the section describes every registered marker with the words of pyproject.toml."""
    markers = _registered_markers()
    fast = _pytest_line("test-fast")
    (expression,) = re.findall(r'-m "([^"]+)"', fast)
    names = set(re.findall(r"[A-Za-z_]\w*", expression)) - {"not", "and", "or"}
    assert names and names <= set(markers), (names, set(markers))
    assert "slow" in names  # the fast tier leaves out at least the slow tests
    section = _tiers_section()
    assert f'-m "{expression}"' in section, expression
    everything = _pytest_line("test").split("-m pytest", 1)[1]
    assert " -m " not in everything and " -k " not in everything, everything
    for name, description in markers.items():
        assert f"`{name}`: {description}" in section, name


def test_make_test_installs_and_checks_the_hil_tools_unless_told_hil_off() -> None:
    """``make test`` runs scripts/setup_hil.sh and the toolchain check (the question the hil tests'
    fixtures ask) before pytest, neither of them with make's ``-`` (a failure ignored); ``make test
    HIL=off`` runs neither, deselects ``-m "not hil"`` and says so, as the Tiers section states."""
    commands = _make_n("test")
    setup, check = "bash scripts/setup_hil.sh", next(c for c in commands if "toolchain_missing" in c)
    assert commands.index(setup) < commands.index(check) < commands.index(_pytest_line("test"))
    makefile = (REPO / "Makefile").read_text()
    ignored = [line for line in makefile.splitlines() if re.match(r"\t@?-", line)]
    assert not ignored, ignored
    off = _make_n("test", "HIL=off")
    assert setup not in off and not any("toolchain_missing" in c for c in off)
    pytest_off = _pytest_line("test", "HIL=off").split("-m pytest", 1)[1]
    assert re.findall(r' -m "([^"]+)"', pytest_off) == ["not hil"] and " -k " not in pytest_off
    assert any("HIL=off" in c and "deselected" in c and '"not hil"' in c for c in off if c.startswith("echo"))
    section = _tiers_section()
    assert "`make test HIL=off`" in section and '-m "not hil"' in section
    done = subprocess.run([MAKE, "-n", "test", "HIL=no"], cwd=REPO, capture_output=True, text=True)
    assert done.returncode != 0 and "expected HIL=on (the default) or HIL=off" in done.stderr


def _fake_bin(folder: Path, scripts: dict[str, str]) -> str:
    folder.mkdir()
    for name, body in scripts.items():
        (folder / name).write_text(f"#!/bin/sh\n{body}\n")
        (folder / name).chmod(0o755)
    return f"{folder}{os.pathsep}{os.environ['PATH']}"


def test_make_hil_fails_when_the_tools_cannot_be_installed(tmp_path: Path) -> None:
    """With no AVR package installed (dpkg-query says so) and apt-get failing (no network), ``make
    hil``, which ``make test`` runs first, fails naming the opt-out: nothing is installed here, sudo
    too is this fake."""
    path = _fake_bin(
        tmp_path / "bin",
        {"dpkg-query": "exit 1", "apt-get": 'echo "E: no network" >&2; exit 100', "sudo": 'exec "$@"'},
    )
    done = subprocess.run(
        [MAKE, "-o", ".venv/.installed", "hil", f"BIN={Path(sys.executable).parent}"],
        cwd=REPO,
        capture_output=True,
        text=True,
        env={**os.environ, "PATH": path},
    )
    assert done.returncode != 0, done.stdout
    assert "setup_hil: apt-get update failed" in done.stderr and "make test HIL=off" in done.stderr
    assert "toolchain_missing" not in done.stdout  # make stopped at the failed install


def test_make_hil_fails_when_the_tools_are_not_found(tmp_path: Path) -> None:
    """The packages reported installed but no avr-gcc on the PATH: the check after setup_hil.sh
    fails with the reason plumecosim gives and the opt-out."""
    path = _fake_bin(tmp_path / "bin", {"dpkg-query": "echo 'install ok installed'"})
    no_avr = tmp_path / "no_avr"
    no_avr.mkdir()
    for tool in ("bash", "sh", "grep", "dpkg-query"):
        (no_avr / tool).symlink_to(shutil.which(tool, path=path))
    done = subprocess.run(
        [MAKE, "-o", ".venv/.installed", "hil", f"BIN={Path(sys.executable).parent}"],
        cwd=REPO,
        capture_output=True,
        text=True,
        env={**os.environ, "PATH": str(no_avr)},
    )
    assert done.returncode != 0, done.stdout
    assert "setup_hil: nothing to do" in done.stdout
    assert "the HIL tests cannot run: avr-gcc not found" in done.stderr and "HIL=off" in done.stderr


def _marker_name(node: ast.expr, aliases: dict[str, str]) -> str | None:
    """``pytest.mark.X``, ``pytest.mark.X(...)`` or a module-level alias of one: X."""
    if isinstance(node, ast.Call):
        node = node.func
    if isinstance(node, ast.Name):
        return aliases.get(node.id)
    if (
        isinstance(node, ast.Attribute)
        and isinstance(node.value, ast.Attribute)
        and node.value.attr == "mark"
        and isinstance(node.value.value, ast.Name)
        and node.value.value.id == "pytest"
    ):
        return node.attr
    return None


def _names(node: ast.AST) -> set[str]:
    """Every name a definition refers to: in its decorators, arguments (fixtures) and body."""
    found = {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}
    found |= {n.attr for n in ast.walk(node) if isinstance(n, ast.Attribute)}
    if isinstance(node, ast.FunctionDef):
        found |= {a.arg for a in node.args.args + node.args.kwonlyargs}
    return found


def _definitions(tree: ast.Module) -> dict[str, ast.AST]:
    return {
        node.name: node
        for node in tree.body
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef)
    }


def hil_marking(source: str, shared: dict[str, ast.AST] | None = None) -> dict[str, tuple[bool, bool]]:
    """For each test function of a module's source: (needs the toolchain, marked ``hil``).

    A need is found through the fixtures, helpers and classes of the module (and of ``shared``, the
    conftest's) that the test uses, transitively."""
    tree = ast.parse(source)
    aliases = {}
    module_marks = set()
    for node in tree.body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
            values = node.value.elts if isinstance(node.value, ast.List | ast.Tuple) else [node.value]
            marks = {_marker_name(v, {}) for v in values} - {None}
            if node.targets[0].id == "pytestmark":
                module_marks |= marks
            elif len(values) == 1 and marks:
                aliases[node.targets[0].id] = marks.pop()
    definitions = {**(shared or {}), **_definitions(tree)}
    uses = {name: _names(node) for name, node in definitions.items()}

    def needs(name: str) -> bool:
        seen, todo = set(), [name]
        while todo:
            current = todo.pop()
            if current in seen:
                continue
            seen.add(current)
            if uses[current] & NEEDS_TOOLCHAIN:
                return True
            todo.extend(n for n in uses[current] if n in uses)
        return False

    result = {}
    for name, node in _definitions(tree).items():
        if name.startswith("test") and isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            marks = module_marks | {_marker_name(d, aliases) for d in node.decorator_list}
            result[name] = (needs(name), "hil" in marks)
    return result


def test_hil_marking_sees_fixtures_helpers_aliases_and_module_marks() -> None:
    """The check below on small modules: it finds a need and a marker however they are written."""
    source = """
import pytest
from plumecosim.hil.emulator import EmulatedBoard, toolchain_missing
hil = pytest.mark.hil

@pytest.fixture
def board():
    if toolchain_missing():
        pytest.skip("no tools")

def _drive():
    with EmulatedBoard():
        pass

@hil
def test_aliased(board): ...

@pytest.mark.hil
@pytest.mark.slow
def test_marked_through_a_helper():
    _drive()

@pytest.mark.skipif(bool(toolchain_missing()), reason="no tools")
def test_unmarked(): ...

def test_needs_nothing(tmp_path): ...

@hil
def test_marked_for_nothing(): ...
"""
    assert hil_marking(source) == {
        "test_aliased": (True, True),
        "test_marked_through_a_helper": (True, True),
        "test_unmarked": (True, False),
        "test_needs_nothing": (False, False),
        "test_marked_for_nothing": (False, True),
    }
    assert hil_marking("import pytest\npytestmark = [pytest.mark.hil]\ndef test_a(): ...\n") == {
        "test_a": (False, True)
    }


@pytest.mark.parametrize("path", sorted(TESTS.glob("test_*.py")), ids=lambda p: p.name)
def test_the_hil_marker_is_on_every_test_that_needs_the_avr_toolchain_and_on_no_other(path: Path) -> None:
    shared = _definitions(ast.parse((TESTS / "conftest.py").read_text()))
    wrong = {
        name: "needs the AVR toolchain, not marked hil" if need else "marked hil, needs no AVR toolchain"
        for name, (need, marked) in hil_marking(path.read_text(), shared).items()
        if need != marked
    }
    assert not wrong, wrong
