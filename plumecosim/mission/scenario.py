"""Run a mission scenario: a system file with a ``[scenario]`` table, plus its figures and metrics.

A scenario is a system file (see :mod:`plumecosim.runtime.system`) whose ``[scenario]`` table sets the
mission's bookkeeping: ``title``, ``transient`` (s, metrics are taken after it), ``figure_times``
(s after the start), ``snapshot_interval`` (s between saved plume fields), ``animate`` (bool).
The tracked level ``c0`` and the patrol speed ``v_d`` are read from the controller's parameters,
the propeller limit from the vessel's: every number has one home.
"""

from __future__ import annotations

import math
import sys
import time as wall_clock
from datetime import datetime
from pathlib import Path

from plumecosim.mission.metrics import Field, compute_metrics
from plumecosim.mission.plots import animate, plot_actuation, plot_sensors, plot_trajectory
from plumecosim.mission.plume_field import read_snapshots
from plumecosim.runtime import json_output
from plumecosim.runtime.components import load_python_class
from plumecosim.runtime.master import FixedStepMaster, ProgressBar
from plumecosim.runtime.outdir import claim
from plumecosim.runtime.realtime import realtime_observer
from plumecosim.runtime.system import System, SystemFileError, apply_overrides, load_system

FIELD_FILE = "plume_field.bin"


class _LoopClock:
    """Observer timing the stepping loop alone (initialization and plume spin-up excluded)."""

    def on_start(self, master) -> None:
        self.started = wall_clock.perf_counter()

    def on_step(self, t: float, k: int, master) -> None:
        pass

    def on_end(self, master) -> None:
        self.seconds = wall_clock.perf_counter() - self.started


def _needs_realtime(system: System) -> bool:
    """True if the scenario asks for real time or a component (hardware in the loop) needs it."""
    if system.scenario.get("realtime", False):
        return True
    return any(
        getattr(load_python_class(spec.python, system.path.parent), "needs_realtime", False)
        for spec in system.components.values()
        if spec.python
    )


def default_out_dir(scenario: Path) -> Path:
    """A fresh folder ``runs/<scenario>-<date-time>`` in the current directory."""
    return Path("runs") / f"{scenario.stem}-{datetime.now():%Y%m%d-%H%M%S}"


def run_scenario(
    scenario: str | Path, out_dir: str | Path, overrides: list[str] = (), progress: bool = False
) -> dict:
    """Run a scenario into ``out_dir``; write results, the plume field, figures and ``metrics.json``.

    Returns the metrics (also when the run failed part-way: ``status`` and ``error`` say so).

    Raises
    ------
    SystemFileError
        If the scenario file or an override is wrong.
    """
    scenario, out_dir = Path(scenario), Path(out_dir)
    field_file = (out_dir / FIELD_FILE).resolve()
    system = _prepare(scenario, field_file, list(overrides))  # bad input is found before the run
    with claim(out_dir):
        return _run_scenario(scenario, system, field_file, out_dir, progress)


_SETTINGS = {
    "title": (lambda v: isinstance(v, str), "a string"),
    "transient": (lambda v: _is_number(v) and v >= 0, "a number of seconds >= 0"),
    "figure_times": (lambda v: isinstance(v, list) and all(_is_number(t) for t in v), "a list of times in s"),
    "snapshot_interval": (lambda v: _is_number(v) and v > 0, "a positive number of seconds"),
    "animate": (lambda v: isinstance(v, bool), "true or false"),
    "realtime": (lambda v: isinstance(v, bool), "true or false"),
    "realtime_factor": (lambda v: _is_number(v) and v > 0, "a positive number"),
    "on_overrun": (lambda v: isinstance(v, str), "a string"),
}


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def check_settings(path: Path, settings: dict) -> None:
    """Check the ``[scenario]`` table (with the overrides applied).

    Raises
    ------
    SystemFileError
        Naming the key, its value and what is expected.
    """
    if not settings:
        raise SystemFileError(f"{path}: scenario: missing table; expected [scenario] with transient = ...")
    for key, value in settings.items():
        if key not in _SETTINGS:
            raise SystemFileError(f"{path}: scenario.{key}: unknown key; expected one of {sorted(_SETTINGS)}")
        valid, expected = _SETTINGS[key]
        if not valid(value):
            raise SystemFileError(f"{path}: scenario.{key}: {value!r} is not allowed; expected {expected}")


def _prepare(scenario: Path, field_file: Path, overrides: list[str]) -> System:
    """The scenario's system with its overrides and the plume-field snapshot settings, checked."""
    system = load_system(scenario)
    settings = apply_overrides(system, overrides).scenario if overrides else system.scenario
    check_settings(scenario, settings)
    field_overrides = [
        f'plume.snapshot_file="{field_file}"',
        f"plume.snapshot_interval={settings.get('snapshot_interval', 1.0)}",
    ]
    return apply_overrides(system, [*field_overrides, *overrides])


def _run_scenario(scenario: Path, system: System, field_file: Path, out_dir: Path, progress: bool) -> dict:
    settings = system.scenario
    clock = _LoopClock()
    observers: list = [clock, *([ProgressBar(sys.stderr)] if progress else [])]
    pacer = None
    if _needs_realtime(system):
        # a real board runs on the wall clock (the recorder writes its files in a background
        # thread, so its default flush does not stall the loop); the board's raw lines go into
        # the run folder
        hil = [
            n for n, spec in system.components.items() if spec.python and "log_file" in system.variables[n]
        ]
        system = apply_overrides(
            system, [f'{n}.log_file="{(out_dir / f"{n}_raw_log.jsonl").resolve()}"' for n in hil]
        )
        pacer = realtime_observer(
            float(settings.get("realtime_factor", 1.0)), settings.get("on_overrun", "warn"), out_dir
        )
        observers.append(pacer)
    result = FixedStepMaster(system, observers=observers).run(out_dir)
    c0 = float(system.parameter("controller", "c0"))
    v_d = float(system.parameter("controller", "v_d"))
    n_max = float(system.parameter("usv", "n_max"))
    signals = {"time": result.time, **{n: result[n] for n in result.signals.dtype.names}}
    field = None
    if field_file.exists() and field_file.stat().st_size > 0:
        dataset = read_snapshots(field_file)
        dataset.to_netcdf(out_dir / "plume_field.nc")
        field = Field.from_dataset(dataset)
        field_file.unlink()
    metrics: dict = {
        "scenario": str(scenario),
        "title": settings.get("title", scenario.stem),
        "status": result.status,
        "error": result.error or "",
        "c0_ppb": c0,
    }
    if len(result.time) > 2:
        metrics.update(
            compute_metrics(
                signals, field, c0, v_d, n_max, float(settings.get("transient", 0.0)), result.wall_time
            )
        )
        metrics["loop_wall_time_s"] = getattr(clock, "seconds", float("nan"))
        metrics["loop_real_time_factor"] = float(metrics["simulated_time_s"] / metrics["loop_wall_time_s"])
        plot_sensors(signals, c0, out_dir / "sensors.png")
        plot_actuation(signals, v_d, out_dir / "actuation.png")
        if field is not None:
            times = tuple(settings.get("figure_times", (0.0, 20.0, 40.0, 60.0)))
            plot_trajectory(signals, field, c0, out_dir / "trajectory.png", times)
            if settings.get("animate", False):
                animate(signals, field, c0, out_dir / "trajectory.gif")
    if pacer is not None:
        metrics["realtime"] = pacer.summary()
    (out_dir / "metrics.json").write_text(json_output.dumps(metrics, indent=2) + "\n")
    return metrics


def format_metrics(metrics: dict) -> str:
    """A short two-column table of the metrics for the terminal."""
    rows = []
    flat: dict = {}
    for key, value in metrics.items():
        if isinstance(value, dict):
            flat.update({f"{key}.{k}": v for k, v in value.items()})
        else:
            flat[key] = value
    for key, value in flat.items():
        if key in ("scenario", "error") and not value:
            continue
        text = f"{value:.4g}" if isinstance(value, float) else str(value)
        rows.append(f"  {key:<34s} {text}")
    return "\n".join(rows)


def is_scenario(path: str | Path) -> bool:
    """True if the system file has a ``[scenario]`` table."""
    import tomllib

    try:
        return "scenario" in tomllib.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False  # load_system reports what is wrong with the file
