"""One compile-and-cache mechanism (``plumecosim.paths.compiled_library``) for every shared library, and
reuse between runs only through an explicit ``RunReuse`` object.

A fake compiler (``$CC``: a script that logs its arguments and runs gcc) counts what is compiled.
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from plumecosim import paths
from plumecosim.paths import CFLAGS, compiled_library

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")


class Failed(Exception):
    """The error class the tests hand to compiled_library."""


@pytest.fixture
def logging_cc(tmp_path: Path, monkeypatch) -> Path:
    """``$CC`` = a gcc that appends its arguments to the returned log, one line a call."""
    log = tmp_path / "cc.log"
    script = tmp_path / "logging-cc"
    script.write_text(f'#!/bin/sh\necho "$@" >> "{log}"\nexec "{shutil.which("gcc")}" "$@"\n')
    script.chmod(0o755)
    monkeypatch.setenv("CC", str(script))
    return log


def calls(log: Path) -> list[str]:
    return log.read_text().splitlines() if log.exists() else []


def write_library(folder: Path, value: int = 7, header_value: int = 1) -> Path:
    """``value()`` returns ``value + HEADER``, ``HEADER`` from ``lib.h`` beside ``lib.c``."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "lib.h").write_text(f"#define HEADER {header_value}\n")
    (folder / "lib.c").write_text(f'#include "lib.h"\nint value(void) {{ return {value} + HEADER; }}\n')
    return folder / "lib.c"


def value_of(library: Path) -> int:
    return ctypes.CDLL(str(library)).value()


def test_a_second_request_is_a_hit_and_the_key_follows_the_sources_headers_flags_and_compiler(
    tmp_path: Path, logging_cc: Path, monkeypatch
) -> None:
    cache = tmp_path / "cache"
    source = write_library(tmp_path / "a")
    first = compiled_library("lib", [source], error=Failed, cache_dir=cache)
    assert value_of(first) == 8 and len(calls(logging_cc)) == 1
    assert calls(logging_cc)[0].startswith(" ".join(CFLAGS))  # the one gcc line
    assert compiled_library("lib", [source], error=Failed, cache_dir=cache) == first
    assert len(calls(logging_cc)) == 1  # a hit: gcc not called again

    # the same files in another folder: the key has the names and bytes, not the folder
    shutil.copytree(tmp_path / "a", tmp_path / "copy")
    assert compiled_library("lib", [tmp_path / "copy" / "lib.c"], error=Failed, cache_dir=cache) == first
    assert len(calls(logging_cc)) == 1

    flagged = compiled_library("lib", [source], flags=["-DUNUSED=1"], error=Failed, cache_dir=cache)
    assert flagged != first and len(calls(logging_cc)) == 2 and "-DUNUSED=1" in calls(logging_cc)[1]
    edited = compiled_library("lib", [write_library(tmp_path / "b", value=9)], error=Failed, cache_dir=cache)
    assert edited not in (first, flagged) and value_of(edited) == 10
    header = compiled_library(
        "lib", [write_library(tmp_path / "c", header_value=2)], error=Failed, cache_dir=cache
    )
    assert header not in (first, flagged, edited) and value_of(header) == 9
    assert len(calls(logging_cc)) == 4

    other_cc = tmp_path / "other-cc"  # another compiler (file): another key
    shutil.copy(logging_cc.parent / "logging-cc", other_cc)
    monkeypatch.setenv("CC", str(other_cc))
    assert compiled_library("lib", [source], error=Failed, cache_dir=cache) not in (first, flagged)
    assert sorted(p.name.partition("-")[0] for p in cache.iterdir()) == ["lib"] * 5  # nothing else left


def test_no_compiler_and_a_compile_error_are_one_line_naming_the_library_and_the_source(
    tmp_path: Path, monkeypatch
) -> None:
    cache = tmp_path / "cache"
    bad = tmp_path / "bad.c"
    bad.write_text("int f(void) {\n  return undeclared_name;\n}\n")
    with pytest.raises(Failed) as failure:
        compiled_library("mylib", [write_library(tmp_path / "a"), bad], error=Failed, cache_dir=cache)
    message = str(failure.value)
    assert message.startswith("mylib: compiling bad.c failed: bad.c:2:")
    assert "error" in message and "undeclared_name" in message and "\n" not in message
    assert str(tmp_path) not in message  # the source's name, not its folder
    assert list(cache.iterdir()) == []  # no partial library left

    monkeypatch.setenv("CC", "no-such-compiler")
    with pytest.raises(Failed, match=r"^mylib: C compiler 'no-such-compiler' not found on PATH; install gcc"):
        compiled_library("mylib", [bad], error=Failed, cache_dir=cache)


CONCURRENT = """
import ctypes, sys
from pathlib import Path
from plumecosim.paths import compiled_library
library = compiled_library("lib", [Path(sys.argv[1])], error=RuntimeError, cache_dir=Path(sys.argv[2]))
print(library, ctypes.CDLL(str(library)).value())
"""


def test_two_processes_compiling_one_library_at_once_get_one_whole_library(tmp_path, monkeypatch) -> None:
    gate = tmp_path / "gate"  # each compiler call waits until both processes are compiling
    gate.mkdir()
    cc = tmp_path / "gated-cc"
    cc.write_text(
        f'#!/bin/sh\ntouch "{gate}/started.$$"\ni=0\n'
        f'while [ "$(ls "{gate}" | wc -l)" -lt 2 ] && [ $i -lt 300 ]; do sleep 0.1; i=$((i+1)); done\n'
        f'exec "{shutil.which("gcc")}" "$@"\n'
    )
    cc.chmod(0o755)
    monkeypatch.setenv("CC", str(cc))
    source, cache = write_library(tmp_path / "a"), tmp_path / "cache"
    command = [sys.executable, "-c", CONCURRENT, str(source), str(cache)]
    children = [subprocess.Popen(command, stdout=subprocess.PIPE, text=True) for _ in range(2)]
    outputs = [child.communicate(timeout=120)[0].split() for child in children]
    assert [child.returncode for child in children] == [0, 0]
    assert len(list(gate.iterdir())) == 2  # both compiled, at the same time
    assert outputs[0] == outputs[1] and outputs[0][1] == "8"
    assert [p.name for p in cache.iterdir()] == [Path(outputs[0][0]).name]  # no temporary left
    assert value_of(Path(outputs[0][0])) == 8


def test_the_fmu_build_the_c_step_the_instruments_and_verify_compile_through_the_one_mechanism(
    tmp_path: Path, logging_cc: Path, monkeypatch
) -> None:
    import casadi as ca

    from plumecosim.physics import instruments
    from plumecosim.runtime import stepper
    from plumecosim.toolchain.build import build_model
    from plumecosim.verify.compiled import compiled

    x = ca.SX.sym("x")
    twice = ca.Function("twice", [x], [2 * x])

    cache = tmp_path / "libraries"
    monkeypatch.setattr(paths, "LIBRARY_DIR", cache)
    stepper._step_function.cache_clear()
    instruments._library.cache_clear()
    try:
        assert stepper._step_function() is not None
        assert instruments.scale(10) == 20.0
        fmu, rebuilt = build_model(paths.MODELS_DIR / "lag", tmp_path / "fmus", force=True)
        assert rebuilt and fmu.is_file()
        assert float(compiled(twice)(3.0)) == 6.0
        names = sorted(p.name.partition("-")[0] for p in cache.iterdir())
        assert names == ["Lag", "fluorometer", "stepper", "twice"]
        lines = calls(logging_cc)
        assert len(lines) == 4 and all(line.startswith(" ".join(CFLAGS)) for line in lines)

        stepper._step_function.cache_clear()  # a new process would find them all in the cache
        instruments._library.cache_clear()
        assert stepper._step_function() is not None and instruments.scale(1) == 200.0
        build_model(paths.MODELS_DIR / "lag", tmp_path / "fmus", force=True)
        assert float(compiled(twice)(4.0)) == 8.0
        assert len(calls(logging_cc)) == 4
    finally:
        stepper._step_function.cache_clear()  # the other tests load them from the real cache again
        instruments._library.cache_clear()


def test_an_fmu_component_without_a_reuse_object_never_reuses(fmus: Path) -> None:
    import dataclasses

    from plumecosim.runtime.components import FMUComponent, RunReuse
    from plumecosim.runtime.master import FixedStepMaster
    from plumecosim.runtime.system import apply_overrides, load_system

    system = apply_overrides(load_system(paths.DEFAULT_SCENARIO), ["experiment.stop=0.5"])
    assert system.reuse is None  # a loaded system shares nothing
    reuse = RunReuse()
    shared = dataclasses.replace(system, reuse=reuse)
    reused = [FixedStepMaster(shared).run(None) for _ in range(2)]
    assert len(reuse.unpacked) == 4 and reuse.restored == 4  # the second run restored every FMU's state
    states = dict(reuse.states)

    plain = FixedStepMaster(system)  # the same system without the object: nothing shared
    result = plain.run(None)
    assert all(isinstance(c, FMUComponent) and c._reuse is None for c in plain.components.values())
    assert all(c._unpacked is None for c in plain.components.values())
    assert reuse.restored == 4 and reuse.states == states and len(reuse.unpacked) == 4
    lone = FMUComponent("usv", fmus / "USV.fmu")
    assert lone._reuse is None and lone._unpacked is None
    for run in reused:  # reused or not, the same bits
        assert run.ok and result.ok
        for name in result.signals.dtype.names:
            np.testing.assert_array_equal(run[name], result[name], err_msg=name)
