"""Run a mission scenario: a system file with a ``[scenario]`` table, plus its figures and metrics.

A scenario is a system file (see :mod:`plumecosim.runtime.system`) whose ``[scenario]`` table sets
the mission's bookkeeping: ``title``, ``transient`` (s, metrics are taken after it),
``snapshot_interval`` (s between saved plume fields), ``field_precision`` (``"compact"``, the
default, or ``"exact"``: :class:`~plumecosim.mission.plume_field.FieldNetcdf`), ``animate``
(bool), ``currents`` (a CF netCDF of the current, relative to the scenario file, and
``currents_origin`` for a (time, lat, lon) one: :mod:`plumecosim.mission.currents`), ``land`` (a
shoreline: polygons or a GeoJSON, CSV or netCDF mask; a grounded vessel ends the run with status
``grounded``: :mod:`plumecosim.mission.land`). The map's four panels
are at the start, a third, two thirds and the end of the run.
The tracked level ``c0`` and the patrol speed ``v_d`` are read from the controller's parameters,
the propeller limit from the vessel's: every number has one home.
A run with hardware in the loop gets a ``hardware_health`` block in ``metrics.json``, a warning on
stderr when a board held values or reconnected, and status ``degraded`` when held values are most
of its metrics window (:func:`plumecosim.mission.metrics.degraded_reason` says why).
"""

from __future__ import annotations

import dataclasses
import signal
import sys
import time as wall_clock
from collections.abc import Sequence
from pathlib import Path

from plumecosim.errors import EXIT_RUN_FAILED, CommandError, Interrupted, interruption
from plumecosim.mission.currents import CURRENTS_ORIGIN_SETTING, CURRENTS_SETTING, current_file_overrides
from plumecosim.mission.disk import FieldGuard, Room, is_no_space, no_space, remove_cut_figures
from plumecosim.mission.domain import (
    DOMAIN_SETTING,
    domain_record_overrides,
    report_domain_exit,
    sized_domain,
)
from plumecosim.mission.land import LAND_SETTING, land_overrides, report_grounding
from plumecosim.mission.metrics import (
    GRADIENT_AT_VESSEL,
    LEVEL_DISTANCE,
    LEVEL_FOUND,
    Field,
    calibration_floor,
    common_level_shift,
    compute_metrics,
    degraded_reason,
    hardware_health,
    health_warning,
    held_value_note,
    metrics_transient,
)
from plumecosim.mission.plume_field import FIELD_PRECISIONS, read_field, write_field_netcdf
from plumecosim.mission.scenario_file import recorded_settings
from plumecosim.mission.workers import (
    Worker,
    WorkerError,
    convert_field_as_it_grows,
    draw_figures_when_asked,
    take_early,
)
from plumecosim.runtime import json_output
from plumecosim.runtime.components import RunReuse, load_python_class
from plumecosim.runtime.master import FixedStepMaster, ProgressBar
from plumecosim.runtime.outdir import claim
from plumecosim.runtime.realtime import ON_OVERRUN, realtime_observer
from plumecosim.runtime.results import RunResult, open_results, signals_from_netcdf
from plumecosim.runtime.seeds import apply_seed
from plumecosim.runtime.system import System, SystemFileError, apply_overrides, load_system, with_events
from plumecosim.schema import ConfigError, Override, as_overrides, check_table
from plumecosim.schema import Field as SchemaField

MISSION_COMPONENTS = ("usv", "plume", "sensor", "controller")
"""The components a ``[scenario]`` file (a mission) must have, by name."""
FIELD_FILE = "plume_field.bin"
FIELD_NETCDF = "plume_field.nc"
#: What a run writes besides ``results.nc`` and ``metrics.json``: ``results.csv``, ``plume_field.nc``, the
#: figures. ``plumecosim run`` writes them all; a study run those its ``[study] keep`` names.
OPTIONAL_OUTPUTS = ("csv", "field", "figures")


def redraw_figures(run_dir: str | Path) -> list[Path]:
    """Draw every figure of a finished run again from its files (``results.nc``, ``plume_field.nc``)."""
    run_dir = Path(run_dir)
    signals = signals_from_netcdf(run_dir / "results.nc")
    with open_results(run_dir / "results.nc") as results:
        c0, v_d, n_max = (float(results[n]) for n in ("controller_c0", "controller_v_d", "usv_n_max"))
        settings = recorded_settings(results.attrs["system_file"])
    field = None
    if (run_dir / FIELD_NETCDF).is_file():
        with open_results(run_dir / FIELD_NETCDF) as dataset:
            field = Field.from_dataset(dataset.load())
    transient = metrics_transient(signals["time"], float(settings.get("transient", 0.0)))
    from plumecosim.mission.plots import draw_figures

    return draw_figures(
        run_dir, signals, field, c0, v_d, n_max, transient, bool(settings.get("animate", False))
    )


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


def run_scenario(
    scenario: str | Path,
    out_dir: str | Path,
    overrides: Sequence[Override | str] = (),
    progress: bool = False,
    seed: int | None = None,
    keep: tuple[str, ...] = OPTIONAL_OUTPUTS,
    events: tuple = (),
    spec=None,
    reuse: RunReuse | None = None,
) -> dict:
    """Run a scenario into ``out_dir``; write results, the plume field, figures and ``metrics.json``.

    ``seed`` seeds every stochastic component (:mod:`plumecosim.runtime.seeds`); None keeps the
    scenario's own seeds. ``keep``: which of :data:`OPTIONAL_OUTPUTS` to write (the metrics are the
    same). ``events``: time-triggered overrides added to the scenario's own
    (:func:`~plumecosim.runtime.system.with_events`). ``spec``: a :class:`~plumecosim.mission.spec.Spec`
    evaluated on the run; its robustness goes into the metrics as ``spec``. ``reuse``: what its FMU
    components share with the runs before and after it (:class:`~plumecosim.runtime.components.RunReuse`;
    a study's warm worker passes its process's); None shares nothing.

    Returns the metrics (also when the run failed part-way: ``status`` and ``error`` say so).

    Raises
    ------
    SystemFileError
        If the scenario file or an override is wrong.
    """
    scenario, out_dir = Path(scenario), Path(out_dir)
    field_file = out_dir.absolute() / FIELD_FILE  # not resolve(): a symlink loop is claim's error
    system = prepare_scenario(scenario, field_file, overrides, seed)  # bad input is found before the run
    if events:
        system = with_events(system, list(events))
    system.reuse = reuse
    stopped = None
    # a signal while the run claims its folder waits for the run's own handling (_run_scenario), which
    # writes metrics.json; cut in the claim, the folder was left with none
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, _STOPPING)
    try:
        with claim(out_dir):
            try:
                metrics = _run_scenario(
                    RunContext(scenario, system, field_file, out_dir, progress, seed, tuple(keep), mask)
                )
            except Interrupted as finished:  # its files are finished: the folder is marked complete
                stopped = finished
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
    if stopped is not None:
        raise stopped
    if spec is not None:
        from plumecosim.mission.spec import evaluate_run_folder

        metrics["spec"] = evaluate_run_folder(spec, out_dir)
        (out_dir / "metrics.json").write_text(json_output.dumps(metrics, indent=2) + "\n")
    return metrics


def run_for_spec(
    scenario: str | Path,
    out_dir: str | Path,
    overrides: Sequence[Override | str] = (),
    events: tuple = (),
    spec=None,
    reuse: RunReuse | None = None,
) -> dict:
    """Run a scenario for its spec's robustness alone, the way a search evaluates a world: the same
    system as :func:`run_scenario` (its robustness is the same), but no plume snapshots, no files
    and no metrics besides ``status``, ``error`` and ``spec`` (``metrics.json`` in ``out_dir``);
    ``reuse`` as for :func:`run_scenario`.

    Raises
    ------
    SystemFileError
        If the scenario file or an override is wrong.
    """
    from plumecosim.mission.spec import evaluate_spec

    scenario, out_dir = Path(scenario), Path(out_dir)
    system = prepare_scenario(scenario, "", overrides)  # no snapshot file: the plume writes none
    if events:
        system = with_events(system, list(events))
    system.reuse = reuse
    with claim(out_dir):
        result = FixedStepMaster(system, observers=[], csv=False).run(None)
        metrics: dict = {"scenario": str(scenario), "status": result.status, "error": result.error or ""}
        if len(result.time) > 2:
            wanted = {n.partition("[")[0] for n in spec.names_used()} | {LEVEL_DISTANCE, *GRADIENT_AT_VESSEL}
            signals = {n: result[n] for n in result.signals.dtype.names if n.partition("[")[0] in wanted}
            parameters = {
                name: value
                for name, (value, _) in system.parameter_values().items()
                if name.partition("[")[0] in wanted
            }
            transient = float(system.scenario.get("transient", 0.0))
            metrics["spec"] = evaluate_spec(spec, result.time, signals, parameters, transient)
            floor = _calibration_floor(system, {"time": result.time, **signals}, transient)
            if floor is not None:
                metrics["calibration_floor_m"] = floor
        (out_dir / "metrics.json").write_text(json_output.dumps(metrics, indent=2) + "\n")
    return metrics


def _positive(value: float) -> bool:
    return value > 0


#: The ``[scenario]`` table of a mission (:func:`check_settings`)
SCENARIO_SCHEMA = {
    "title": SchemaField(str, "the title of the figures and metrics", default=None),
    "transient": SchemaField(float, "metrics are taken after it", default=0.0, low=0, unit="seconds"),
    "figure_times": SchemaField(list, "times of the map's panels", default=None, items=float, unit="s"),
    "snapshot_interval": SchemaField(
        float, "time between saved plume fields", default=1.0, check=(_positive, "positive"), unit="seconds"
    ),
    "field_precision": SchemaField(
        str, "plume_field.nc's precision", default="compact", choices=FIELD_PRECISIONS
    ),
    "animate": SchemaField(bool, "an animation of the run", default=False),
    "realtime": SchemaField(bool, "paced by the wall clock", default=False),
    "realtime_factor": SchemaField(
        float, "simulated s per wall-clock s", default=1.0, check=(_positive, "positive")
    ),
    "on_overrun": SchemaField(str, "what a late step does", default="warn", choices=ON_OVERRUN),
    "domain": DOMAIN_SETTING,  # "auto": the plume's box sized to the mission (mission/domain.py)
    "currents": CURRENTS_SETTING,  # a CF netCDF of the current (mission/currents.py)
    "currents_origin": CURRENTS_ORIGIN_SETTING,  # [lat, lon] of a (time, lat, lon) current file
    "land": LAND_SETTING,  # a shoreline: polygons or a mask file (mission/land.py)
}


def check_settings(path: Path, settings: dict, text: str | None = None) -> dict:
    """Check the ``[scenario]`` table (with the overrides applied) against :data:`SCENARIO_SCHEMA`;
    ``text`` (the file's) lets an error name the key's line. Returns the typed settings, defaults
    filled in.

    Raises
    ------
    SystemFileError
        Naming the key, its value and what is expected.
    """
    if not settings:
        raise SystemFileError(f"{path}: scenario: missing table; expected [scenario] with transient = ...")
    try:
        return check_table(path, "scenario", settings, SCENARIO_SCHEMA, text)
    except ConfigError as error:
        raise SystemFileError(str(error)) from None


def prepare_scenario(
    scenario: str | Path,
    field_file: str | Path,
    overrides: Sequence[Override | str] = (),
    seed: int | None = None,
) -> System:
    """The system a scenario run would run: the file with its overrides, its ``[scenario]`` settings
    checked, the plume's snapshots going to ``field_file`` every ``snapshot_interval``, the plume's
    ``level`` (the curve whose distance it outputs) set to the controller's ``c0``, and the seeds.

    Raises
    ------
    SystemFileError
        If the scenario file, its settings or an override is wrong.
    """
    scenario, overrides = Path(scenario), as_overrides(overrides)
    system = load_system(scenario)
    missing = [name for name in MISSION_COMPONENTS if name not in system.components]
    if missing:
        raise SystemFileError(
            f"{scenario}: [scenario]: a mission needs the components {', '.join(MISSION_COMPONENTS)}; "
            f"missing {', '.join(missing)} (found {', '.join(system.components) or 'none'}); "
            "expected them, or a system file without [scenario] (run as a plain system)"
        )
    overridden = apply_overrides(system, overrides) if overrides else system
    settings = overridden.scenario
    in_file = not any(o.key.startswith("scenario.") for o in overrides)  # else the file's line misleads
    check_settings(scenario, settings, system.file_text() if in_file else None)
    made = "prepare_scenario"
    field_overrides = [
        Override("plume.snapshot_file", str(field_file), made),
        Override("plume.snapshot_interval", settings.get("snapshot_interval", 1.0), made),
    ]
    variables = overridden.variables
    if "level" in variables.get("plume", {}) and "c0" in variables.get("controller", {}):
        # the plume's level curve is the controller's: c0 has one home (an override of plume.level wins)
        c0 = float(overridden.parameter("controller", "c0"))
        field_overrides.append(Override("plume.level", c0, "prepare_scenario: the controller's c0"))
    if (
        "wash" in variables.get("plume", {})
        and bool(overridden.parameter("plume", "wash"))
        and ("hull_separation" in variables.get("usv", {}))
    ):
        # the jets leave the hull's propellers: their spacing has one home, the USV's
        half = 0.5 * float(overridden.parameter("usv", "hull_separation"))
        field_overrides.append(
            Override("plume.wash_thruster_y", half, "prepare_scenario: the USV's hull_separation / 2")
        )
    field_overrides += domain_record_overrides(overridden)  # plume.outside_domain is recorded
    field_overrides += _title_overrides(overridden, overrides)
    prepared = apply_seed(apply_overrides(system, [*field_overrides, *overrides]), seed)
    currents = current_file_overrides(prepared, scenario)  # [scenario] currents: plume.current_file
    prepared = apply_overrides(prepared, currents) if currents else prepared
    prepared = sized_domain(prepared)  # [scenario] domain = "auto": the plume's box holds the mission
    land = land_overrides(prepared, scenario)  # [scenario] land: plume.land_file, on the final grid
    prepared = apply_overrides(prepared, land) if land else prepared
    transient, duration = float(settings.get("transient", 0.0)), prepared.stop - prepared.start
    if transient > 0.5 * duration:
        prepared.notes.append(
            f"scenario.transient = {transient:g} s is more than half the {duration:g} s run: the metrics "
            f"skip its first {0.5 * duration:g} s instead"
        )
    return prepared


def _title_overrides(system: System, overrides: Sequence[Override]) -> list[Override]:
    """The title's override naming the run's changes of its file (``--set`` or a study's), so that a
    figure of Case 1 run at ``controller.c0=40`` does not say "track 50 ppb" alone; none without any or
    when the title is itself set."""
    typed = [o.text for o in overrides]
    title = system.scenario.get("title")
    if not typed or not title or any(o.key == "scenario.title" for o in overrides):
        return []
    return [Override("scenario.title", f"{title} (--set {' '.join(typed)})", "prepare_scenario: the title")]


@dataclasses.dataclass
class RunContext:
    """One scenario run as it goes, handed from step to step of :func:`run_scenario`: what it runs
    (``scenario``, its prepared ``system``), where its files go (``field_file``, the plume's raw
    snapshots; ``out_dir``), how (``progress``, ``seed``, ``keep``: which of
    :data:`OPTIONAL_OUTPUTS`; ``signal_mask``, the caller's, restored once the run handles a
    signal), and what is made on the way: the ``workers`` on the second core, the
    loop's ``clock``, the wall-clock ``pacer`` of a run with hardware (or None), the field's disk
    ``guard``."""

    scenario: Path
    system: System
    field_file: Path
    out_dir: Path
    progress: bool = False
    seed: int | None = None
    keep: tuple[str, ...] = OPTIONAL_OUTPUTS
    signal_mask: set = dataclasses.field(default_factory=set)
    workers: dict[str, Worker | None] = dataclasses.field(
        default_factory=lambda: dict.fromkeys(("figures", "field"))
    )
    clock: _LoopClock | None = None
    pacer: object | None = None
    guard: FieldGuard | None = None

    @property
    def title(self) -> str:
        """The scenario's title (its file's name without one)."""
        return self.system.scenario.get("title", self.scenario.stem)


#: The signals a run stops on: Ctrl-C, and the CLI's SIGTERM and SIGHUP (``cli.TERMINATION_SIGNALS``).
_STOPPING = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}


def _run_scenario(run: RunContext) -> dict:
    # on the second core while the run simulates: matplotlib's import, plume_field.nc's writing
    workers = run.workers
    try:
        try:
            signal.pthread_sigmask(signal.SIG_SETMASK, run.signal_mask)  # one held back arrives here
            if "figures" in run.keep:
                workers["figures"] = take_early("figures") or Worker.start("figures", draw_figures_when_asked)
            if "field" in run.keep:
                import netCDF4  # noqa: F401 (imported once, before the field worker forks to write plume_field.nc)

                precision = run.system.scenario.get("field_precision", "compact")
                workers["field"] = Worker.start(
                    "plume field",
                    convert_field_as_it_grows(
                        run.field_file, run.out_dir / FIELD_NETCDF, precision=precision
                    ),
                )
        except KeyboardInterrupt as stop:
            _interrupted_at_start(run, stop)
        return _run_and_report(run)
    finally:
        for worker in workers.values():
            if worker is not None:
                worker.close()


def _run_and_report(run: RunContext) -> dict:
    try:
        observers = _observed(run)
    except KeyboardInterrupt as stop:
        _interrupted_at_start(run, stop)
    master = FixedStepMaster(run.system, observers=observers, csv="csv" in run.keep)
    result = master.run(run.out_dir, seed=run.seed)
    if run.guard.note:
        run.system.notes.append(run.guard.note)
    try:
        return _report(run, result)
    except KeyboardInterrupt as stop:  # a second Ctrl-C (or the first, after the loop): finish quickly
        _finish_interrupted(run, result, stop)


def _observed(run: RunContext) -> list:
    """The run's observers: the loop's clock, the progress lines, the wall-clock pacer of a run with
    hardware (its raw log in the run folder: ``run.system`` becomes the system that writes it) and
    the field's guard of the disk; each kept in ``run`` too."""
    settings = run.system.scenario
    run.clock = _LoopClock()
    observers: list = [run.clock, *([ProgressBar(sys.stderr)] if run.progress else [])]
    if _needs_realtime(run.system):
        # a real board runs on the wall clock (the recorder writes its files in a background
        # thread, so its default flush does not stall the loop); the board's raw lines go into
        # the run folder
        system = run.system
        hil = [
            n for n, spec in system.components.items() if spec.python and "log_file" in system.variables[n]
        ]
        logs = [
            Override(f"{n}.log_file", str((run.out_dir / f"{n}_raw_log.jsonl").resolve()), "HIL log")
            for n in hil
        ]
        run.system = apply_overrides(system, logs)
        run.pacer = realtime_observer(
            float(settings.get("realtime_factor", 1.0)), settings.get("on_overrun", "warn"), run.out_dir
        )
        observers.append(run.pacer)
    # the field is the first to stop when the disk runs low (plumecosim.mission.disk)
    run.guard = FieldGuard(run.field_file, run.system, copies=2 if "field" in run.keep else 1)
    observers.append(run.guard)
    Room(run.out_dir / _METRICS_ROOM).take()  # metrics.json is written when the disk may be full
    return observers


def _interrupted_at_start(run: RunContext, stop: KeyboardInterrupt) -> None:
    """A run stopped before its loop began (its workers starting, its observers made): a
    ``metrics.json`` of status ``interrupted`` that says nothing ran.

    Raises
    ------
    Interrupted
        Always, saying so.
    """
    what = f"interrupted ({interruption(stop)}) while the run started, before its components were made"
    metrics = {
        "scenario": str(run.scenario),
        "title": run.title,
        "status": "interrupted",
        "error": f"{what}: nothing ran",
        "simulated_time_s": 0.0,
    }
    _write_metrics(run.out_dir, metrics, [])
    raise Interrupted(f"{what}: nothing ran ({run.out_dir / 'metrics.json'} says so)") from None


def _finish_interrupted(run: RunContext, result: RunResult, stop: KeyboardInterrupt) -> None:
    """Finish the files of a run stopped while its field, figures and metrics were written, without
    the work that was stopped: the workers ended, the figures they cut short removed, a plume field
    they had not converted left in its raw file (its cut ``plume_field.nc`` removed), and a
    ``metrics.json`` of status ``interrupted`` that says what is there, with the metrics of the
    recorded signals (those of the plume field are left out).

    Raises
    ------
    Interrupted
        Always: one line saying what was written.
    """
    system, field_file, out_dir = run.system, run.field_file, run.out_dir
    for worker in run.workers.values():
        if worker is not None:
            worker.close()
    ended = f"{result.status} at t = {result.time[-1]:.6g} s" if len(result.time) else result.status
    cut = remove_cut_figures(out_dir)
    kept = [f"the figures {', '.join(cut)} cut short, removed"] if cut else []
    if field_file.exists() and field_file.stat().st_size > 0:
        (out_dir / FIELD_NETCDF).unlink(missing_ok=True)
        kept.append(_FIELD_KEPT_RAW)
    what = f"interrupted ({interruption(stop)}) while the field, figures and metrics were written"
    metrics = {
        "scenario": str(run.scenario),
        "title": run.title,
        "status": "interrupted",
        "error": f"{what}; the run itself: {ended}" + "".join(f"; {k}" for k in kept),
        "simulated_time_s": float(result.time[-1] - result.time[0]) if len(result.time) else 0.0,
    }
    if len(result.time) > 2:  # from the recorded signals alone: the field's are left out
        signals = {"time": result.time, **{n: result[n] for n in result.signals.dtype.names}}
        metrics.update(_metrics_of(result, system, signals, None))
        metrics["status"] = "interrupted"
    if system.notes:
        metrics["notes"] = list(system.notes)
    _write_metrics(out_dir, metrics, [])
    raise Interrupted(
        f"{what}, after the run ({ended}): the results are in {out_dir}, metrics.json says what is "
        "there (the metrics of the recorded signals)" + "".join(f"; {k}" for k in kept)
    ) from None


def _report(run: RunContext, result: RunResult) -> dict:
    """The metrics, figures and plume field of a finished (or stopped) run; returns the metrics."""
    system, field_file, out_dir, workers, keep = (
        run.system,
        run.field_file,
        run.out_dir,
        run.workers,
        run.keep,
    )
    settings = system.scenario
    c0 = float(system.parameter("controller", "c0"))
    v_d = float(system.parameter("controller", "v_d"))
    n_max = float(system.parameter("usv", "n_max"))
    signals = {"time": result.time, **{n: result[n] for n in result.signals.dtype.names}}
    field = None
    if field_file.exists() and field_file.stat().st_size > 0:
        field, dx = read_field(field_file)
        if len(field.time) == 0:
            field = None
    figures = None
    if len(result.time) > 2 and "figures" in keep:
        figures = (
            out_dir,
            signals,
            field,
            c0,
            v_d,
            n_max,
            metrics_transient(result.time, float(settings.get("transient", 0.0))),
            bool(settings.get("animate", False)),
            tuple(settings["figure_times"]) if "figure_times" in settings else None,
            run.title,
            {**result.parameters, **_land_parameter(system)},  # the map draws the land
        )
        if workers["figures"] is not None:  # drawn there while this process does the metrics
            for frame in range(len(field.time) if field is not None else 0):  # traced once for all
                field.level_curves(frame, c0)
            path, curves = (field_file, field.curves) if field is not None else (None, {})
            workers["figures"].send(out_dir, signals, path, curves, *figures[3:])
    if field is not None and workers["field"] is not None:
        workers["field"].send()  # the run has ended: the worker appends the last frames
    elif field is not None and "field" in keep:
        write_field_netcdf(field, dx, out_dir / FIELD_NETCDF, settings.get("field_precision", "compact"))
    metrics: dict = {
        "scenario": str(run.scenario),
        "title": run.title,
        "status": result.status,
        "error": result.error or "",
        "c0_ppb": c0,
    }
    if len(result.time) > 2:
        metrics.update(_metrics_of(result, system, signals, field))
        metrics["loop_wall_time_s"] = getattr(run.clock, "seconds", float("nan"))
        metrics["loop_real_time_factor"] = float(metrics["simulated_time_s"] / metrics["loop_wall_time_s"])
    warnings = _hardware_health(metrics, signals, float(settings.get("transient", 0.0)))
    report_domain_exit(metrics, signals, system)  # status left_domain when it left the plume's box
    report_grounding(metrics, signals, system, result.note)  # status grounded when it touched land
    full: list[str] = []  # the outputs a full disk stopped, one clause each
    keep_raw_field = converting = field is not None and workers["field"] is not None
    try:
        if converting:
            try:
                workers["field"].result()
                keep_raw_field = False  # converted: plume_field.nc holds the field
            except WorkerError as error:
                if not is_no_space(error):
                    raise  # the raw file stays: an interruption or an error left it unconverted
                # the worker removed the cut plume_field.nc; the raw file stays
                full.append(no_space(error.filename or out_dir / FIELD_NETCDF, _FIELD_KEPT_RAW))
        try:
            if figures is not None and workers["figures"] is not None:
                workers["figures"].result()
            elif figures is not None:
                from plumecosim.mission.plots import draw_figures

                draw_figures(*figures)
        except (WorkerError, OSError) as error:
            if not is_no_space(error):
                raise
            cut = remove_cut_figures(out_dir)
            removed = f" ({', '.join(cut)} cut short, removed)" if cut else ""
            full.append(no_space(error.filename or out_dir, f"the figures are not all drawn{removed}"))
    finally:
        if field_file.exists() and not keep_raw_field:  # read by the workers up to here
            field_file.unlink()
    if run.pacer is not None:
        metrics["realtime"] = run.pacer.summary()
    notes = [*system.notes, *metrics.pop("notes", [])]  # the system's, then the hardware's
    if notes:
        metrics["notes"] = notes
    _write_metrics(out_dir, metrics, full)
    for warning in warnings:
        print(f"plumecosim: warning: {warning}", file=sys.stderr)
    return metrics


def _land_parameter(system: System) -> dict:
    """``{"plume.land_file": path}`` of a run with land (the figures draw it), else empty."""
    if "land_file" not in system.variables.get("plume", {}):
        return {}
    name = system.parameter("plume", "land_file")
    return {"plume.land_file": str(name)} if name else {}


def _metrics_of(result: RunResult, system: System, signals: dict, field) -> dict:
    """:func:`~plumecosim.mission.metrics.compute_metrics` of a run's signals (and of its plume
    ``field``, or None)."""
    c0 = float(system.parameter("controller", "c0"))
    measured = signals
    if "level" in system.variables.get("plume", {}) and float(system.parameter("plume", "level")) != c0:
        # the plume's distance signal is of another curve than the tracked one (plume.level was set)
        measured = {k: v for k, v in signals.items() if k not in (LEVEL_DISTANCE, LEVEL_FOUND)}
    v_d, n_max = float(system.parameter("controller", "v_d")), float(system.parameter("usv", "n_max"))
    transient = float(system.scenario.get("transient", 0.0))
    metrics = compute_metrics(measured, field, c0, v_d, n_max, transient, result.wall_time)
    floor = _calibration_floor(system, measured, transient)
    if floor is not None:
        metrics["calibration_floor_m"] = floor
    return metrics


def _calibration_floor(system: System, signals: dict, transient: float) -> float | None:
    """m: :func:`~plumecosim.mission.metrics.calibration_floor` of a run with the Sensor's four
    calibration errors, the controller's ``c0`` and the true distance and gradient recorded (else
    None)."""
    sensor = system.variables.get("sensor", {})
    recorded = all(name in signals for name in (LEVEL_DISTANCE, *GRADIENT_AT_VESSEL))
    if not recorded or "cal_scale_error[1]" not in sensor or "controller" not in system.variables:
        return None
    c0 = float(system.parameter("controller", "c0"))
    scale = [float(system.parameter("sensor", f"cal_scale_error[{i}]") or 0.0) for i in range(1, 5)]
    offset = [float(system.parameter("sensor", f"cal_offset_error[{i}]") or 0.0) for i in range(1, 5)]
    grad_x, grad_y = (signals[name] for name in GRADIENT_AT_VESSEL)
    shift = common_level_shift(c0, scale, offset)
    return calibration_floor(signals["time"], signals[LEVEL_DISTANCE], grad_x, grad_y, shift, transient)


def _hardware_health(metrics: dict, signals: dict, transient: float) -> list[str]:
    """Put the hardware's health into the metrics (:func:`~plumecosim.mission.metrics.hardware_health`):
    the ``hardware_health`` block per hardware-in-the-loop component, a note in ``notes`` when
    metrics were computed over held values, and status ``degraded`` (the reason as ``error``) when
    an ``ok`` run's metrics window was mostly held values
    (:func:`~plumecosim.mission.metrics.degraded_reason`). Returns the warnings to print."""
    if len(signals["time"]) <= 2:
        return []
    health = hardware_health(signals, transient)
    if not health:
        return []
    metrics["hardware_health"] = health
    warnings = []
    for component, block in health.items():
        warning, note = health_warning(component, block), held_value_note(component, block)
        warnings += [warning] if warning else []
        if note:
            metrics.setdefault("notes", []).append(note)
        reason = degraded_reason(component, block)
        if reason and metrics["status"] == "ok":
            metrics["status"], metrics["error"] = "degraded", reason
    return warnings


_METRICS_ROOM = ".metrics.json.room"
_FIELD_KEPT_RAW = (
    f"{FIELD_NETCDF} is not written, the field stays in {FIELD_FILE} "
    "(plumecosim.mission.plume_field.read_snapshots reads it)"
)


def _write_metrics(out_dir: Path, metrics: dict, full: list[str]) -> None:
    """Write ``metrics.json``; the outputs a full disk stopped (``full``) make the run ``failed``
    with their reasons after the run's own error.

    Raises
    ------
    CommandError
        If ``metrics.json`` itself meets a full disk (exit 1; the folder stays marked incomplete).
    """
    if full:
        metrics["status"] = "failed"
        metrics["error"] = "; ".join([*([metrics["error"]] if metrics.get("error") else []), *full])
    path = out_dir / "metrics.json"
    Room(out_dir / _METRICS_ROOM).release()
    try:
        path.write_text(json_output.dumps(metrics, indent=2) + "\n")
    except OSError as error:
        if not is_no_space(error):
            raise
        path.unlink(missing_ok=True)
        before = f"; before it: {metrics['error']}" if metrics.get("error") else ""
        raise CommandError(
            no_space(path, f"metrics.json is not written (the run was {metrics['status']}){before}"),
            EXIT_RUN_FAILED,
        ) from None


def format_metrics(metrics: dict) -> str:
    """A short two-column table of the metrics for the terminal."""
    rows = []
    flat: dict = {}

    def flatten(prefix: str, values: dict) -> None:
        for key, value in values.items():
            if isinstance(value, dict):
                flatten(f"{prefix}{key}.", value)
            else:
                flat[f"{prefix}{key}"] = value

    flatten("", metrics)
    for key, value in flat.items():
        if key in ("scenario", "error") and not value:
            continue
        text = f"{value:.4g}" if isinstance(value, float) else str(value)
        rows.append(f"  {key:<38s} {text}")
    return "\n".join(rows)
