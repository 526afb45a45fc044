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


@pytest.fixture(scope="session")
def verify_scenario(fmus: Path):
    """``verify_scenario(case, *overrides)``: verify's results on ``scenarios/<case>.toml`` with the
    ``--set`` overrides, as ``plumecosim verify`` builds the config (``load_config``); each verify runs
    once a session (the robust ones take tens of seconds): ``tests/test_robust_controller.py``'s checks
    and the generated figures of ``tests/test_readme_tables.py`` share them. Read them, never change them."""
    from plumecosim.paths import SCENARIOS_DIR
    from plumecosim.verify.config import load_config
    from plumecosim.verify.run import run_verify

    done: dict[tuple[str, ...], dict] = {}

    def verify(case: str, *overrides: str) -> dict:
        key = (case, *overrides)
        if key not in done:
            done[key] = run_verify(load_config(SCENARIOS_DIR / f"{case}.toml", list(overrides)))
        return done[key]

    return verify


@pytest.fixture(scope="session")
def verify_report(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    """verify's default config with 12 points on the curve, its report written: ``(results, folder)``,
    once a session (``tests/test_verify.py``'s checks and the controller readme's generated figures)."""
    from plumecosim.verify.run import run_verify

    out = tmp_path_factory.mktemp("verify")
    return run_verify({"n_points": 12}, out), out


@pytest.fixture(scope="session")
def scenario_run(fmus: Path, tmp_path_factory: pytest.TempPathFactory):
    """``scenario_run(case, *overrides, events=(), keep=()) -> (metrics, folder)``: ``scenarios/<case>.toml``
    run by ``run_scenario`` with the overrides, the events and the scenario's own seeds, once a session
    for each; ``specs/wide_tracking.toml`` is evaluated on it (``metrics["spec"]``) and it writes
    ``results.nc``, ``metrics.json`` and the optional outputs ``keep`` names (``csv``, ``field``,
    ``figures``). A call that asks for an output the session's run did not write runs it again with
    it (the run is the same; only its files differ). The runs that
    ``tests/test_integrity_controller.py``, ``tests/test_robust_controller.py`` and the README's tables
    (``tests/test_readme_tables.py``) all make. Read its metrics and folder, never change them."""
    from plumecosim.mission.scenario import OPTIONAL_OUTPUTS, run_scenario
    from plumecosim.mission.spec import load_spec
    from plumecosim.paths import SCENARIOS_DIR

    spec = load_spec(Path(__file__).resolve().parent.parent / "specs" / "wide_tracking.toml")
    done: dict[tuple, tuple[dict, Path, set[str]]] = {}

    def run(case: str, *overrides: str, events: tuple = (), keep: tuple[str, ...] = ()) -> tuple[dict, Path]:
        key = (case, overrides, tuple(events))
        kept = done[key][2] if key in done else set()
        if key not in done or not set(keep) <= kept:
            kept = kept | set(keep)
            folder = tmp_path_factory.mktemp(case)
            metrics = run_scenario(
                SCENARIOS_DIR / f"{case}.toml",
                folder,
                list(overrides),
                keep=tuple(name for name in OPTIONAL_OUTPUTS if name in kept),
                events=tuple(events),
                spec=spec,
            )
            done[key] = (metrics, folder, kept)
        return done[key][:2]

    return run
