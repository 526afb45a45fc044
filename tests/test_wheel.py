"""The package as a user gets it: the wheel built from this checkout, installed into a fresh virtual
environment, runs Case 1 from a folder outside the repository with the checkout's metrics, makes,
edits, runs and sweeps a project of one's own (`plumecosim new`), falsifies and certifies a bundled
space on warm Dask workers, redraws a run's figures, exports the project to SSP, verifies Case 1,
sweeps on an external Dask cluster found through its scheduler file, and runs Case 1 with the
emulated HIL board built from the shipped sources.

The fresh environment holds the wheel and what pip resolves from its declared dependencies, nothing
else: pip installs them offline (``--no-index``) from the wheelhouse ``make wheelhouse`` fills (``make
test`` does), so a dependency missing from pyproject.toml, or one pip cannot satisfy, fails the test."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from plumecosim import __version__
from plumecosim.mission.scenario import run_scenario
from plumecosim.paths import DEFAULT_SCENARIO, MODELS_DIR
from plumecosim.toolchain.build import model_dirs
from plumecosim.toolchain.model_table import load_model_table

REPO = Path(__file__).resolve().parent.parent
WHEELHOUSE = REPO / "wheelhouse"  # the Makefile's; its stamp says it holds the current dependencies
TIMING = ("wall_time_s", "real_time_factor", "loop_wall_time_s", "loop_real_time_factor")


def _run(command: list, **kwargs) -> subprocess.CompletedProcess:
    done = subprocess.run([str(c) for c in command], capture_output=True, text=True, **kwargs)
    assert done.returncode == 0, f"{command} exited {done.returncode}: {done.stderr[-2000:]}"
    return done


@dataclass
class Installed:
    """The wheel installed into a fresh venv (:func:`installed`): its ``plumecosim``, the environment
    its commands run in, their folder outside the repository and the user cache."""

    venv: Path
    site: Path
    plumecosim: Path
    env: dict
    elsewhere: Path
    cache: Path


@pytest.fixture(scope="module")
def installed(fmus, tmp_path_factory) -> Installed:
    tmp_path = tmp_path_factory.mktemp("wheel")
    dist, venv, cache, elsewhere = (tmp_path / name for name in ("dist", "venv", "cache", "elsewhere"))
    _run([sys.executable, "-m", "pip", "wheel", REPO, "--no-deps", "--no-build-isolation", "-q", "-w", dist])
    (wheel,) = dist.glob(f"plumecosim-{__version__}-*.whl")
    stamp = WHEELHOUSE / ".complete"
    assert stamp.is_file() and stamp.stat().st_mtime >= (REPO / "pyproject.toml").stat().st_mtime, (
        f"{WHEELHOUSE} is missing or older than pyproject.toml: run make wheelhouse"
    )
    _run([sys.executable, "-m", "venv", "--without-pip", venv])
    # pip resolves the wheel's dependencies from the wheelhouse alone: no index, no configuration
    # file (this machine's adds find-links), so what it installs is what the wheel declares
    pip_env = {k: v for k, v in os.environ.items() if not k.startswith("PIP_")} | {
        "PIP_CONFIG_FILE": os.devnull
    }
    install = [sys.executable, "-m", "pip", "--python", venv / "bin" / "python", "install", "-q"]
    # no bytecode compiled at install (most of its time): the runs below compile what they import
    _run([*install, "--no-compile", "--no-index", "--find-links", WHEELHOUSE, wheel], env=pip_env)
    site = next((venv / "lib").glob("python3*/site-packages"))
    where = [venv / "bin" / "python", "-c", "import plumecosim; print(plumecosim.__file__)"]
    assert str(site) in _run(where, cwd=tmp_path).stdout  # the wheel's package, not this checkout
    elsewhere.mkdir()
    # PYTHONDONTWRITEBYTECODE left out: the first run compiles the stack it imports, for the others
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONDONTWRITEBYTECODE")
    }
    env["XDG_CACHE_HOME"] = str(cache)  # the user cache the FMUs are built into
    plumecosim = venv / "bin" / "plumecosim"
    yield Installed(venv, site, plumecosim, env, elsewhere, cache)
    shutil.rmtree(venv)  # the whole stack: pytest keeps the last three sessions' tmp_path


@pytest.mark.slow
def test_the_wheel_runs_case1_from_anywhere_with_the_checkouts_metrics(installed, tmp_path) -> None:
    venv, site, plumecosim = installed.venv, installed.site, installed.plumecosim
    env, elsewhere, cache = installed.env, installed.elsewhere, installed.cache

    assert _run([plumecosim, "--version"], cwd=elsewhere, env=env).stdout == f"plumecosim {__version__}\n"
    assert _run(
        [venv / "bin" / "python", "-m", "plumecosim", "--version"], cwd=elsewhere, env=env
    ).stdout == (f"plumecosim {__version__}\n")
    run = _run([plumecosim, "run", "--out", "case1", "-q"], cwd=elsewhere, env=env)
    fmus_cache = cache / "plumecosim" / __version__ / "fmus"
    assert f"building USV.fmu into {fmus_cache}" in run.stderr  # the first use says what it builds
    built = sorted(p.name for p in fmus_cache.glob("*.fmu"))  # every model the wheel ships
    assert built == sorted(f"{load_model_table(d / 'model.toml').name}.fmu" for d in model_dirs(MODELS_DIR))
    libraries = cache / "plumecosim" / __version__ / "libraries"  # paths.LIBRARY_DIR from a wheel
    assert len(list(libraries.glob("stepper-*.so"))) == 1  # the master's C step, compiled on first use
    assert len(list(libraries.glob("USV-*.so"))) == 1  # and each FMU's binary, by the one mechanism
    assert "no problems found" in _run([plumecosim, "validate"], cwd=elsewhere, env=env).stdout
    from_wheel = json.loads((elsewhere / "case1" / "metrics.json").read_text())
    assert "site-packages" in from_wheel["scenario"]  # the packaged scenario, not this checkout's

    # a project of one's own, edited, run and swept; bundled files by name; the studies and searches
    # ship the FMUs built into the user cache
    _run([plumecosim, "new", "mine"], cwd=elsewhere, env=env)
    scenario = elsewhere / "mine" / "paper_case1.toml"
    scenario.write_text(scenario.read_text().replace("c0 = 50.0", "c0 = 45.0", 1))
    _run([plumecosim, "run", scenario, "--out", "mine_run", "-q"], cwd=elsewhere, env=env)
    assert json.loads((elsewhere / "mine_run" / "metrics.json").read_text())["c0_ppb"] == 45.0
    study = [plumecosim, "sweep", "mine/study.toml", "--out", "sweep", "-q"]
    _run([*study, "--max-runs", "2", "--workers", "2"], cwd=elsewhere, env=env)
    runs = json.loads((elsewhere / "sweep" / "manifest.json").read_text())["runs"].values()
    assert sorted(r["status"] for r in runs if r["status"] != "pending") == ["done", "done"]
    search = [plumecosim, "falsify", "spaces/case1.toml", "--out", "falsify", "-q"]
    _run([*search, "--budget", "4", "--population", "4", "--workers", "2"], cwd=elsewhere, env=env)
    logged = [json.loads(line) for line in (elsewhere / "falsify" / "evaluations.jsonl").open()]
    assert [e["status"] for e in logged] == ["done"] * 4
    certify = [plumecosim, "certify", "case1", "--out", "certify", "--runs", "4", "--batch", "4", "-q"]
    refuted = subprocess.run(
        [str(c) for c in certify], cwd=elsewhere, env=env, capture_output=True, text=True
    )
    assert refuted.returncode == 1 and "refuted" in refuted.stdout, refuted.stderr[-2000:]  # the paper law
    assert json.loads((elsewhere / "certify" / "certificate.json").read_text())["runs"] == 4
    # the figures redrawn, and the project exported to SSP, from the wheel
    assert "trajectory.png" in _run([plumecosim, "plot", "mine_run", "-q"], cwd=elsewhere, env=env).stdout
    _run([plumecosim, "export", scenario, "--ssp", "mine.ssp", "-q"], cwd=elsewhere, env=env)
    assert (elsewhere / "mine.ssp").stat().st_size > 0

    # verify, and a sweep on an external cluster (a scheduler and a worker of the wheel's own Dask,
    # found through their scheduler file), from the wheel
    verify = subprocess.run(
        [str(plumecosim), "verify", "paper_case1", "--out", "verify", "-q"],
        cwd=elsewhere,
        env=env,
        capture_output=True,
        text=True,
    )
    assert verify.returncode in (0, 1) and "vessel_loop" in verify.stdout, verify.stderr[-2000:]
    assert json.loads((elsewhere / "verify" / "verify.json").read_text())["checks"]
    scheduler_file = elsewhere / "scheduler.json"
    dask = venv / "bin" / "dask"
    cluster = [
        subprocess.Popen(
            [str(dask), *command, "--scheduler-file", str(scheduler_file)],
            cwd=elsewhere,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        for command in (
            ["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard"],
            ["worker", "--nworkers", "1", "--nthreads", "1", "--no-dashboard"],
        )
    ]
    try:
        external = [plumecosim, "sweep", "mine/study.toml", "--out", "sweep_external", "-q"]
        _run([*external, "--max-runs", "1", "--scheduler-file", scheduler_file], cwd=elsewhere, env=env)
    finally:
        for process in cluster:
            process.terminate()
            process.wait(30)
    runs = json.loads((elsewhere / "sweep_external" / "manifest.json").read_text())["runs"].values()
    assert [r["status"] for r in runs if r["status"] != "pending"] == ["done"]
    # the wheel ships the hardware's tracked sources, no binaries
    shipped = {
        str(f.relative_to(site / "plumecosim" / "_data")) for f in site.glob("plumecosim/_data/hardware/**/*")
    }
    tracked = _run(["git", "ls-files", "hardware"], cwd=REPO).stdout.split()
    assert {f for f in shipped if (site / "plumecosim" / "_data" / f).is_file()} == set(tracked)

    checkout = run_scenario(DEFAULT_SCENARIO, tmp_path / "checkout")
    # the same sources, compiler and flags: the same numbers, to the last bit
    same = {k: v for k, v in checkout.items() if k not in (*TIMING, "scenario")}
    assert {k: from_wheel[k] for k in same} == same


@pytest.mark.slow
@pytest.mark.hil
def test_the_wheel_runs_case1_with_the_emulated_board_built_from_its_sources(installed) -> None:
    """The HIL board from the wheel: the firmware and the emulator built from the shipped sources into
    the user cache (the wheel ships no binaries)."""
    from plumecosim.hil.emulator import toolchain_missing

    assert toolchain_missing() is None, toolchain_missing()  # make test installs it (HIL=off: not run)
    hil = [installed.plumecosim, "run", "paper_case1", "--set", "sensor=hil", "--set", "experiment.stop=2"]
    _run([*hil, "--out", "hil", "-q"], cwd=installed.elsewhere, env=installed.env)
    assert json.loads((installed.elsewhere / "hil" / "metrics.json").read_text())["status"] == "ok"
    assert (installed.cache / "plumecosim" / __version__ / "hardware" / "pcflu_emu").is_file()
