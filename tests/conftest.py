"""Shared fixtures: the FMUs are built once per test session by the real toolchain."""

import signal
from pathlib import Path

import pytest

from plumecosim.toolchain.build import FMUS_DIR, MODELS_DIR, build_all, build_model

# The Ctrl-C tests signal the plumecosim processes they start. A process inherits an ignored SIGINT
# (this run started as a background job of a non-interactive shell, or under nohup), but not a handled
# one: handling it here gives every child the default, as a terminal's would have.
signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(scope="session")
def fmus() -> Path:
    """Folder with every model's FMU, built (or found up to date) by ``plumecosim build``."""
    build_all()
    return FMUS_DIR


@pytest.fixture(scope="session")
def counter() -> Path:
    """The Counter FMU: it ends the run at ``stop_at`` (fmi2Discard with fmi2Terminated)."""
    fmu, _ = build_model(MODELS_DIR / "counter")
    return fmu


@pytest.fixture
def counter_system(tmp_path: Path, counter: Path, fmus: Path):
    """Writes the Counter (ends at 0.55 s) next to a Lag as a system file: a run stops at 0.55 s, not 1."""

    def write(scheme: str = "gauss-seidel", signals: str = '"c.*"') -> Path:
        path = tmp_path / "counter.toml"
        path.write_text(f"""
[experiment]
stop = 1.0
step = 0.1
scheme = "{scheme}"
[components.c]
fmu = "{counter}"
parameters = {{ stop_at = 0.55 }}
[components.lag]
fmu = "{fmus / "Lag.fmu"}"
[record]
signals = [{signals}]
""")
        return path

    return write


def _made_once(tmp_path_factory: pytest.TempPathFactory, key: str, make) -> Path:
    """The folder for ``key``, made once for the whole test session: by this process or by another of
    pytest-xdist's workers (``make test`` runs one per core). The first to ask runs ``make(folder)``
    under a lock on the key; the others wait for it and read the folder."""
    import fcntl
    import hashlib
    import os
    import shutil

    base = tmp_path_factory.getbasetemp()
    shared = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "made_once"
    shared.mkdir(exist_ok=True)
    name = hashlib.sha1(key.encode()).hexdigest()[:16]
    folder = shared / name
    with open(shared / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes, also if make raises
        if not (shared / f"{name}.done").exists():
            shutil.rmtree(folder, ignore_errors=True)  # what a failed make left
            folder.mkdir()
            make(folder)
            (shared / f"{name}.done").write_text(key)
    return folder


@pytest.fixture(scope="session")
def verify_scenario(fmus: Path, tmp_path_factory: pytest.TempPathFactory):
    """``verify_scenario(case, *overrides)``: verify's results on ``scenarios/<case>.toml`` with the
    ``--set`` overrides, as ``plumecosim verify`` builds the config (``load_config``), as its
    ``verify.json`` holds them; each verify runs once a test session, across xdist's workers too (the
    robust ones take tens of seconds): ``tests/test_robust_controller.py``'s checks and the generated
    figures of ``tests/test_readme_tables.py`` share them. Read them, never change them."""
    from plumecosim.paths import SCENARIOS_DIR
    from plumecosim.runtime import json_output
    from plumecosim.verify.config import load_config
    from plumecosim.verify.run import run_verify

    done: dict[tuple[str, ...], dict] = {}

    def verify(case: str, *overrides: str) -> dict:
        key = (case, *overrides)
        if key not in done:

            def make(folder: Path) -> None:
                results = run_verify(load_config(SCENARIOS_DIR / f"{case}.toml", list(overrides)))
                (folder / "verify.json").write_text(json_output.dumps(results))

            folder = _made_once(tmp_path_factory, f"verify {key!r}", make)
            done[key] = json_output.loads((folder / "verify.json").read_text())
        return done[key]

    return verify


@pytest.fixture(scope="session")
def verify_report(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    """verify's default config with 12 points on the curve, its report written: ``(results, folder)``,
    the results as its ``verify.json`` holds them, once a test session (across xdist's workers too):
    ``tests/test_verify.py``'s checks and the controller readme's generated figures."""
    from plumecosim.runtime import json_output
    from plumecosim.verify.run import run_verify

    folder = _made_once(
        tmp_path_factory, "verify_report {'n_points': 12}", lambda out: run_verify({"n_points": 12}, out)
    )
    return json_output.loads((folder / "verify.json").read_text()), folder


@pytest.fixture(scope="session")
def scenario_run(fmus: Path, tmp_path_factory: pytest.TempPathFactory):
    """``scenario_run(case, *overrides, events=(), keep=()) -> (metrics, folder)``: ``scenarios/<case>.toml``
    run by ``run_scenario`` with the overrides, the events and the scenario's own seeds, once a test
    session for each (across xdist's workers too); ``specs/wide_tracking.toml`` is evaluated on it
    (``metrics["spec"]``) and it writes ``results.nc``, ``metrics.json`` (the metrics returned) and
    the optional outputs ``keep`` names (``csv``, ``field``, ``figures``). A call that asks for an
    output no run of the session wrote runs it again with it (the run is the same; only its files
    differ). The runs that ``tests/test_integrity_controller.py``, ``tests/test_robust_controller.py``
    and the README's tables (``tests/test_readme_tables.py``) all make. Read its metrics and folder,
    never change them."""
    from plumecosim.mission.scenario import OPTIONAL_OUTPUTS, run_scenario
    from plumecosim.mission.spec import load_spec
    from plumecosim.paths import SCENARIOS_DIR
    from plumecosim.runtime import json_output

    spec = load_spec(Path(__file__).resolve().parent.parent / "specs" / "wide_tracking.toml")
    done: dict[tuple, tuple[dict, Path]] = {}

    def run(case: str, *overrides: str, events: tuple = (), keep: tuple[str, ...] = ()) -> tuple[dict, Path]:
        key = (case, overrides, tuple(events))
        # the outputs each run of the key writes: all that a test asks for, for one run
        outputs = tuple(name for name in OPTIONAL_OUTPUTS if name in keep)
        for kept in (outputs, *(k for k in _supersets(outputs, OPTIONAL_OUTPUTS) if k != outputs)):
            if (key, kept) in done:
                return done[(key, kept)]

        def make(folder: Path) -> None:
            run_scenario(
                SCENARIOS_DIR / f"{case}.toml",
                folder,
                list(overrides),
                keep=outputs,
                events=tuple(events),
                spec=spec,
            )

        folder = _made_once(tmp_path_factory, f"run {key!r} {outputs!r}", make)
        done[(key, outputs)] = (json_output.loads((folder / "metrics.json").read_text()), folder)
        return done[(key, outputs)]

    return run


def _supersets(outputs: tuple[str, ...], names: tuple[str, ...]) -> list[tuple[str, ...]]:
    """Every ordered subset of ``names`` holding ``outputs``."""
    import itertools

    rest = [name for name in names if name not in outputs]
    return [
        tuple(name for name in names if name in outputs or name in extra)
        for size in range(len(rest) + 1)
        for extra in itertools.combinations(rest, size)
    ]
