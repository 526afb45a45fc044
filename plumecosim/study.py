"""Studies at scale: parameter sweeps and Monte Carlo replicates of a scenario, run on Dask.

A study file (TOML) names a scenario, a runner and the parameters to vary; :func:`load_study`
expands it into runs, :func:`run_study` executes the runs that are not finished yet as Dask
tasks (each run in its own subprocess, killed at the study's time limit), and
:func:`summarize` collects their metrics into an xarray Dataset, a CSV and plots.

Output folder layout::

    DIR/manifest.json      every run: parameters, overrides, seed, status, error, timing, command
    DIR/runs/<key>/        one folder per run (written in a temp folder, then renamed)
        result.json        status, error, timing and the metrics returned by the runner
        metrics.json       the runner's metrics (written by the runner)
    DIR/summary.nc         collected metrics over the varied parameters
    DIR/summary.csv        one row per run
    DIR/plots/*.png        summary plots

The runner contract is ``runner(scenario_path, out_dir, overrides) -> dict`` where overrides are
strings ``"component.parameter=value"``; see ``docs/studies.md`` for the study-file format.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import importlib
import importlib.util
import inspect
import itertools
import json
import math
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
import tomllib
import traceback
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

HELP = "run a parameter sweep or Monte Carlo study of a scenario on Dask"
DEFAULT_RUNNER = "plumecosim.scenario:run_scenario"
DEFAULT_SEED_PARAMETER = "sensor.seed"
STATUSES = ("pending", "done", "failed", "timeout")
_STUDY_KEYS = {
    "name",
    "scenario",
    "runner",
    "seed",
    "time_limit",
    "metrics",
    "seed_parameter",
    "overrides",
    "units",
}
_SAMPLE_KEYS = {"method", "n", "bounds"}
_PLOT_KEYS = {"x", "y", "bound", "bound_points"}


class StudyFileError(ValueError):
    """A study file that cannot be used; the message names the file and the key."""


Value = int | float | str | bool


@dataclass(frozen=True)
class Run:
    """One run of a study.

    Attributes
    ----------
    key : str
        Hash of the run's sorted overrides and scenario path; names the run's folder.
    parameters : dict
        The varied parameters' values (override target -> value).
    replicate : int
        Monte Carlo replicate index (0 when the study has no ``seeds``).
    seed : int
        The run's seed, derived from the study seed, the parameters and the replicate.
    overrides : tuple of str
        Every override passed to the runner: fixed ones, varied ones, the seed.
    """

    key: str
    parameters: dict[str, Value]
    replicate: int
    seed: int
    overrides: tuple[str, ...]


@dataclass(frozen=True)
class Study:
    """A loaded study file: its settings and its expanded runs.

    Attributes
    ----------
    path : Path
        The study file.
    name, scenario, runner, seed, time_limit, metrics, seed_parameter, overrides, units
        The ``[study]`` table; ``scenario`` is resolved against the study file's folder.
    scenario_text : str
        The scenario path as written in the study file (part of every run key).
    layout : {"grid", "sample"}
        ``grid``: the runs are the product of ``[parameters]`` lists (dims are the parameters);
        ``sample``: the runs are ``[sample]`` points (a ``run`` dim with parameter coordinates).
    axes : dict
        Grid: parameter -> list of values. Sample: parameter -> [low, high] bounds.
    replicates : int
        Number of Monte Carlo replicates per parameter point (``seeds``; 1 if absent).
    runs : list of Run
        Every run, grid in C order (last parameter fastest, then replicate) or sample order.
    plot : dict
        The optional ``[plot]`` table (x, y, bound, bound_points).
    """

    path: Path
    name: str
    scenario: Path
    scenario_text: str
    runner: str
    seed: int
    time_limit: float
    metrics: list[str]
    seed_parameter: str
    overrides: list[str]
    units: dict[str, str]
    layout: str
    axes: dict[str, list[Value]]
    replicates: int
    runs: list[Run] = field(repr=False)
    plot: dict[str, Any] = field(default_factory=dict)


# --------------------------------------------------------------------------- study file


def _format_value(value: Value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _flatten(table: dict, prefix: str = "") -> dict[str, Any]:
    """``{"controller": {"k1": [1, 2]}}`` (TOML dotted keys) -> ``{"controller.k1": [1, 2]}``."""
    flat: dict[str, Any] = {}
    for name, value in table.items():
        full = f"{prefix}{name}"
        if isinstance(value, dict):
            flat.update(_flatten(value, full + "."))
        else:
            flat[full] = value
    return flat


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def run_key(scenario: str, overrides: Sequence[str]) -> str:
    """Stable key of a run: SHA-256 of the JSON of its sorted overrides and its scenario path.

    Examples
    --------
    >>> run_key("case1.toml", ["a.k=1", "b.k=2"]) == run_key("case1.toml", ["b.k=2", "a.k=1"])
    True
    >>> len(run_key("case1.toml", []))
    16
    """
    text = json.dumps({"overrides": sorted(overrides), "scenario": scenario}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def derive_seed(study_seed: int, parameters: dict[str, Value], replicate: int) -> int:
    """Seed of one run, from the study seed, the run's parameters and its replicate index.

    Examples
    --------
    >>> derive_seed(1, {"k1": 2.0}, 0) == derive_seed(1, {"k1": 2.0}, 0)
    True
    >>> derive_seed(1, {"k1": 2.0}, 0) != derive_seed(1, {"k1": 2.0}, 1)
    True
    """
    text = json.dumps(
        {
            "seed": study_seed,
            "parameters": {k: _format_value(v) for k, v in parameters.items()},
            "r": replicate,
        },
        sort_keys=True,
    )
    return int(hashlib.sha256(text.encode()).hexdigest()[:8], 16) % 2**31


def _sample_points(
    where: str, method: str, n: int, bounds: dict[str, list[float]], seed: int
) -> list[dict[str, float]]:
    import numpy as np

    rng = np.random.default_rng(seed)
    names = list(bounds)
    if method == "lhs":
        from scipy.stats import qmc

        unit = qmc.LatinHypercube(d=len(names), seed=rng).random(n)
    elif method == "random":
        unit = rng.random((n, len(names)))
    else:
        raise StudyFileError(f"{where}: [sample] method: expected 'lhs' or 'random', got {method!r}")
    low = np.array([bounds[name][0] for name in names])
    high = np.array([bounds[name][1] for name in names])
    values = low + unit * (high - low)
    return [{name: float(row[j]) for j, name in enumerate(names)} for row in values]


def _check_keys(where: str, table: dict, allowed: set[str], section: str) -> None:
    for name in table:
        if name not in allowed:
            raise StudyFileError(
                f"{where}: [{section}] {name}: unknown key (expected one of {sorted(allowed)})"
            )


def load_study(path: str | Path) -> Study:
    """Read a study file and expand it into runs.

    Parameters
    ----------
    path : str or Path
        The TOML study file.

    Returns
    -------
    Study

    Raises
    ------
    StudyFileError
        On any bad key or value; the one-line message names the file and the key.
    """
    path = Path(path).resolve()
    where = str(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise StudyFileError(f"{where}: no such study file") from None
    except tomllib.TOMLDecodeError as error:
        raise StudyFileError(f"{where}: not valid TOML: {error}") from None
    for section in data:
        if section not in ("study", "parameters", "sample", "plot"):
            raise StudyFileError(
                f"{where}: [{section}]: unknown table (expected study, parameters, sample, plot)"
            )
    study = data.get("study")
    if not isinstance(study, dict):
        raise StudyFileError(f"{where}: [study]: missing table")
    _check_keys(where, study, _STUDY_KEYS, "study")

    def get(key: str, kind: type | tuple, default: Any = None, required: bool = False) -> Any:
        if key not in study:
            if required:
                raise StudyFileError(f"{where}: [study] {key}: missing")
            return default
        value = study[key]
        if not isinstance(value, kind) or (kind is not bool and isinstance(value, bool)):
            raise StudyFileError(f"{where}: [study] {key}: expected {_kind_name(kind)}, got {value!r}")
        return value

    name = get("name", str, required=True)
    scenario_text = get("scenario", str, required=True)
    scenario = (path.parent / scenario_text).resolve()
    if not scenario.is_file():
        raise StudyFileError(f"{where}: [study] scenario: no such file {scenario}")
    runner = _resolve_callable_text(where, "[study] runner", get("runner", str, DEFAULT_RUNNER), path.parent)
    seed = get("seed", int, 0)
    time_limit = float(get("time_limit", (int, float), 3600.0))
    if not time_limit > 0:
        raise StudyFileError(f"{where}: [study] time_limit: expected a positive number of seconds")
    metrics = get("metrics", list, required=True)
    if not metrics or not all(isinstance(m, str) for m in metrics):
        raise StudyFileError(f"{where}: [study] metrics: expected a non-empty list of metric names")
    seed_parameter = get("seed_parameter", str, DEFAULT_SEED_PARAMETER)
    overrides = get("overrides", list, [])
    for text in overrides:
        if not isinstance(text, str) or "=" not in text:
            raise StudyFileError(
                f"{where}: [study] overrides: expected 'component.parameter=value', got {text!r}"
            )
    units = _flatten(get("units", dict, {}))
    for key, unit in units.items():
        if not isinstance(unit, str):
            raise StudyFileError(f"{where}: [study] units.{key}: expected a string, got {unit!r}")

    parameters = _flatten(data.get("parameters", {}))
    replicates = parameters.pop("seeds", 1)
    if not isinstance(replicates, int) or isinstance(replicates, bool) or replicates < 1:
        raise StudyFileError(f"{where}: [parameters] seeds: expected a positive integer, got {replicates!r}")
    for key, values in parameters.items():
        if not isinstance(values, list) or not values:
            raise StudyFileError(
                f"{where}: [parameters] {key}: expected a non-empty list of values "
                "(put fixed values in [study] overrides)"
            )
        for value in values:
            if not (_is_number(value) or isinstance(value, str | bool)):
                raise StudyFileError(
                    f"{where}: [parameters] {key}: expected numbers or strings, got {value!r}"
                )
        if len(set(map(_format_value, values))) != len(values):
            raise StudyFileError(f"{where}: [parameters] {key}: values must be distinct, got {values!r}")

    points: list[dict[str, Value]]
    if "sample" in data:
        if parameters:
            raise StudyFileError(
                f"{where}: [parameters] {next(iter(parameters))}: lists cannot be combined with [sample] "
                "(only 'seeds' can)"
            )
        sample = data["sample"]
        _check_keys(where, sample, _SAMPLE_KEYS, "sample")
        method = sample.get("method", "lhs")
        n = sample.get("n")
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise StudyFileError(f"{where}: [sample] n: expected a positive integer, got {n!r}")
        bounds = _flatten(sample.get("bounds", {}))
        if not bounds:
            raise StudyFileError(f"{where}: [sample] bounds: expected a table parameter = [low, high]")
        for key, pair in bounds.items():
            if not (
                isinstance(pair, list) and len(pair) == 2 and all(map(_is_number, pair)) and pair[0] < pair[1]
            ):
                raise StudyFileError(f"{where}: [sample] bounds.{key}: expected [low, high] with low < high")
        layout = "sample"
        axes = {key: [float(v) for v in pair] for key, pair in bounds.items()}
        points = _sample_points(where, method, n, bounds, seed)
    else:
        if not parameters and replicates == 1:
            raise StudyFileError(f"{where}: [parameters]: nothing to vary (give lists, seeds or a [sample])")
        layout = "grid"
        axes = dict(parameters)
        points = [dict(zip(axes, combo, strict=True)) for combo in itertools.product(*axes.values())]

    plot = dict(data.get("plot", {}))
    _check_keys(where, plot, _PLOT_KEYS, "plot")
    for key in ("x", "y"):
        if key in plot and plot[key] not in axes:
            raise StudyFileError(f"{where}: [plot] {key}: expected one of the varied parameters {list(axes)}")
    if "bound" in plot:
        if not isinstance(plot["bound"], str):
            raise StudyFileError(f"{where}: [plot] bound: expected 'module:function' or 'file.py:function'")
        plot["bound"] = _resolve_callable_text(where, "[plot] bound", plot["bound"], path.parent)
    if "bound_points" in plot:
        pairs = plot["bound_points"]
        if not (isinstance(pairs, list) and all(isinstance(p, list) and len(p) == 2 for p in pairs)):
            raise StudyFileError(f"{where}: [plot] bound_points: expected a list of [x, y] pairs")

    reserved = {"run", "replicate", "seed", "status", "elapsed", "key", *axes}
    for metric in metrics:
        if metric in reserved:
            raise StudyFileError(
                f"{where}: [study] metrics: {metric!r} clashes with a summary name {sorted(reserved)}"
            )
    fixed_targets = {text.split("=", 1)[0].strip() for text in overrides}
    for key in axes:
        if key in fixed_targets:
            raise StudyFileError(f"{where}: [parameters] {key}: also set in [study] overrides")

    runs = []
    for point in points:
        for replicate in range(replicates):
            run_seed = derive_seed(seed, point, replicate)
            run_overrides = list(overrides) + [f"{k}={_format_value(v)}" for k, v in point.items()]
            if seed_parameter:
                run_overrides.append(f"{seed_parameter}={run_seed}")
            runs.append(
                Run(run_key(scenario_text, run_overrides), point, replicate, run_seed, tuple(run_overrides))
            )
    keys = [run.key for run in runs]
    if len(set(keys)) != len(keys):
        raise StudyFileError(
            f"{where}: [parameters]: two runs have the same overrides (seed_parameter empty?)"
        )
    return Study(
        path=path,
        name=name,
        scenario=scenario,
        scenario_text=scenario_text,
        runner=runner,
        seed=seed,
        time_limit=time_limit,
        metrics=list(metrics),
        seed_parameter=seed_parameter,
        overrides=list(overrides),
        units=units,
        layout=layout,
        axes=axes,
        replicates=replicates,
        runs=runs,
        plot=dict(plot),
    )


def _kind_name(kind: type | tuple) -> str:
    names = {str: "a string", int: "an integer", float: "a number", list: "a list", dict: "a table"}
    kinds = kind if isinstance(kind, tuple) else (kind,)
    return " or ".join(names.get(k, k.__name__) for k in kinds)


def _resolve_callable_text(where: str, key: str, text: str, base: Path) -> str:
    """``module:function`` stays; ``file.py:function`` is resolved against the study's folder."""
    module, sep, attribute = text.partition(":")
    if not sep or not module or not attribute:
        raise StudyFileError(
            f"{where}: {key}: expected 'module:function' or 'file.py:function', got {text!r}"
        )
    if module.endswith(".py"):
        file = (base / module).resolve()
        if not file.is_file():
            raise StudyFileError(f"{where}: {key}: no such file {file}")
        return f"{file}:{attribute}"
    return text


def resolve_callable(text: str) -> Callable:
    """Import ``module:attribute`` or ``/path/file.py:attribute`` and return the attribute."""
    module_text, _, attribute = text.rpartition(":")
    if module_text.endswith(".py"):
        spec = importlib.util.spec_from_file_location(Path(module_text).stem, module_text)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    else:
        module = importlib.import_module(module_text)
    try:
        return getattr(module, attribute)
    except AttributeError:
        raise ImportError(f"{module_text} has no attribute {attribute!r}") from None


# --------------------------------------------------------------------------- one run


def reproduce_command(study: Study, run: Run, out_dir: str | Path) -> str:
    """Shell command that reproduces one run alone, outside the study, writing into ``out_dir``."""
    sets = [part for text in run.overrides for part in ("--set", text)]
    if study.runner == DEFAULT_RUNNER:
        return shlex.join(["plumecosim", "run", str(study.scenario), "--out", str(out_dir), *sets])
    return shlex.join(
        ["python", "-m", "plumecosim.study", "_run", study.runner, str(study.scenario), str(out_dir), *sets]
    )


def _write_json_atomic(path: Path, data: Any) -> None:
    temp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    temp.write_text(json.dumps(data, indent=1, sort_keys=True, default=str))
    os.replace(temp, path)


def execute_run(
    runner: str, scenario: str, overrides: Sequence[str], run_dir: str, time_limit: float
) -> dict[str, Any]:
    """Execute one run in a subprocess (the Dask task); kill it at ``time_limit`` seconds.

    The run writes into a temporary folder next to ``run_dir`` that is renamed to ``run_dir``
    when the run ends (done, failed or timed out), so ``run_dir`` is never half written.

    A runner that returns a metric ``status`` other than "ok" or "done" (as ``run_scenario``
    does when the master stops part-way) makes the run ``failed`` with its ``error`` metric.

    Returns
    -------
    dict
        ``status`` (done/failed/timeout), ``error`` (one line, empty when done), ``metrics``,
        ``elapsed`` (s, subprocess wall time), ``runner_time`` (s, inside the subprocess),
        ``started``/``finished`` (Unix time) and ``host``.
    """
    final = Path(run_dir)
    temp = final.with_name(f".tmp-{final.name}-{uuid.uuid4().hex[:8]}")
    temp.mkdir(parents=True)
    command = [sys.executable, "-m", "plumecosim.study", "_run", runner, scenario, str(temp)]
    command += [part for text in overrides for part in ("--set", text)]
    command += ["--parent", str(os.getpid())]
    started = time.time()
    with open(temp / "stderr.txt", "wb") as stderr:
        # its own process group, so that a timeout kills whatever the runner started too
        process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=stderr, start_new_session=True)
        try:
            code = process.wait(timeout=time_limit)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
            code = None
    finished = time.time()
    result: dict[str, Any] = {"metrics": {}, "runner_time": math.nan, "error": ""}
    if code is None:
        result.update(
            status="timeout", error=f"run exceeded the time limit of {time_limit:g} s and was killed"
        )
    elif code == 0 and (temp / "metrics.json").is_file():
        metrics = json.loads((temp / "metrics.json").read_text())
        result.update(status="done", metrics=metrics)
        reported = metrics.get("status")  # a runner may report a failed run instead of raising
        if isinstance(reported, str) and reported not in ("ok", "done"):
            result.update(status="failed", error=str(metrics.get("error") or f"runner reported {reported!r}"))
    else:
        lines = (temp / "stderr.txt").read_text(errors="replace").strip().splitlines()
        result.update(status="failed", error=lines[-1] if lines else f"runner exited with code {code}")
    if (temp / "timing.json").is_file():
        result["runner_time"] = json.loads((temp / "timing.json").read_text())["runner_time"]
    result.update(elapsed=finished - started, started=started, finished=finished, host=os.uname().nodename)
    _write_json_atomic(temp / "result.json", result)
    if final.exists():
        trash = final.with_name(f".old-{final.name}-{uuid.uuid4().hex[:8]}")
        os.replace(final, trash)
        shutil.rmtree(trash, ignore_errors=True)
    os.replace(temp, final)
    return result


def _die_with_parent(parent: int) -> None:
    """Have the kernel kill this run when the worker that started it dies (Linux ``prctl``)."""
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # 1 = PR_SET_PDEATHSIG
    if os.getppid() != parent:  # the worker died before prctl took effect
        sys.exit(1)


def _child_main(argv: Sequence[str]) -> int:
    """``python -m plumecosim.study _run RUNNER SCENARIO OUT_DIR [--set a.b=v ...]``."""
    parser = argparse.ArgumentParser(prog="python -m plumecosim.study _run")
    parser.add_argument("runner")
    parser.add_argument("scenario")
    parser.add_argument("out_dir")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--parent", type=int, help="pid of the Dask worker: die with it")
    args = parser.parse_args(argv)
    if args.parent is not None:
        _die_with_parent(args.parent)
    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    try:
        runner = resolve_callable(args.runner)
        start = time.perf_counter()
        metrics = runner(args.scenario, str(out_dir), list(args.overrides))
        runner_time = time.perf_counter() - start
        if not isinstance(metrics, dict):
            raise TypeError(
                f"runner {args.runner} returned {type(metrics).__name__}, expected a dict of metrics"
            )
        _write_json_atomic(out_dir / "timing.json", {"runner_time": runner_time})
        _write_json_atomic(out_dir / "metrics.json", metrics)
    except Exception as error:  # noqa: BLE001 - every runner error is recorded as the run's failure
        traceback.print_exc()
        message = " ".join(str(error).split()) or "no message"
        print(f"{type(error).__name__}: {message}", file=sys.stderr)
        return 1
    return 0


# --------------------------------------------------------------------------- manifest and execution


def _manifest_path(out_dir: Path) -> Path:
    return out_dir / "manifest.json"


def read_manifest(out_dir: str | Path) -> dict[str, Any]:
    """The manifest of an output folder (``{"study": {...}, "runs": {key: {...}}}``)."""
    path = _manifest_path(Path(out_dir))
    if not path.is_file():
        return {"study": {}, "runs": {}}
    return json.loads(path.read_text())


def _initial_manifest(study: Study, out_dir: Path) -> dict[str, Any]:
    manifest = read_manifest(out_dir)
    manifest["study"] = {
        "name": study.name,
        "file": str(study.path),
        "scenario": str(study.scenario),
        "runner": study.runner,
        "seed": study.seed,
        "time_limit": study.time_limit,
        "layout": study.layout,
        "n_runs": len(study.runs),
    }
    runs = manifest["runs"]
    for run in study.runs:
        entry = runs.setdefault(run.key, {"status": "pending", "error": "", "attempts": 0, "metrics": {}})
        entry.update(
            parameters=run.parameters,
            replicate=run.replicate,
            seed=run.seed,
            overrides=list(run.overrides),
            command=reproduce_command(study, run, out_dir / "reproduce" / run.key),
        )
        result_file = out_dir / "runs" / run.key / "result.json"
        if entry["status"] == "done" and not result_file.is_file():
            entry["status"] = "pending"  # the manifest says done but the run's folder is gone
        elif entry["status"] == "pending" and result_file.is_file():
            # the run finished but the study was stopped before the manifest was updated
            entry.update(_entry_from_result(study, json.loads(result_file.read_text())))
            entry["attempts"] += 1
    return manifest


def _entry_from_result(study: Study, result: dict[str, Any]) -> dict[str, Any]:
    metrics = result.get("metrics", {})
    missing = [name for name in study.metrics if name not in metrics] if result["status"] == "done" else []
    entry = {
        key: result[key]
        for key in ("status", "error", "elapsed", "runner_time", "started", "finished", "host")
    }
    entry["metrics"] = {name: metrics.get(name) for name in study.metrics}
    if missing:
        entry.update(status="failed", error=f"runner returned no metric {', '.join(missing)}")
    return entry


@dataclass(frozen=True)
class StudyOutcome:
    """What :func:`run_study` did: run counts after this session and the keys it executed."""

    done: int
    failed: int
    timeout: int
    pending: int
    executed: list[str]


def run_study(
    study: Study,
    out_dir: str | Path,
    scheduler: str | None = None,
    workers: int | None = None,
    retry_failed: bool = False,
    max_runs: int | None = None,
    progress: bool = True,
) -> StudyOutcome:
    """Execute the study's unfinished runs on Dask and update the manifest as results come back.

    Parameters
    ----------
    study : Study
        From :func:`load_study`.
    out_dir : str or Path
        Output folder; a previous session's results there are reused (resume).
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:port``); by default a
        ``LocalCluster`` of ``workers`` single-threaded worker processes is started.
    workers : int, optional
        Worker processes of the local cluster (default: the number of cores).
    retry_failed : bool
        Run again the runs recorded as failed or timed out.
    max_runs : int, optional
        Execute at most this many runs in this session (the rest stays pending).
    progress : bool
        Print a progress line on stderr after each result.

    Returns
    -------
    StudyOutcome
    """
    from distributed import Client, LocalCluster, as_completed

    out_dir = Path(out_dir).resolve()
    (out_dir / "runs").mkdir(parents=True, exist_ok=True)
    for leftover in (out_dir / "runs").glob(".*-*"):  # folders of runs killed with a previous session
        shutil.rmtree(leftover, ignore_errors=True)
    manifest = _initial_manifest(study, out_dir)
    _write_json_atomic(_manifest_path(out_dir), manifest)
    runs_entries = manifest["runs"]
    wanted = ("pending", "failed", "timeout") if retry_failed else ("pending",)
    todo = [run for run in study.runs if runs_entries[run.key]["status"] in wanted]
    if max_runs is not None:
        todo = todo[:max_runs]
    executed: list[str] = []
    remaining = {run.key for run in todo} | {
        run.key for run in study.runs if runs_entries[run.key]["status"] == "pending"
    }
    shown = {"done": 0, "failed": 0}  # progress counts of the runs not remaining
    for run in study.runs:
        status = runs_entries[run.key]["status"]
        if run.key not in remaining:
            shown["done" if status == "done" else "failed"] += 1

    def report() -> None:
        if progress:
            print(
                f"study {study.name}: {shown['done']} done, {shown['failed']} failed, "
                f"{len(remaining)} remaining (of {len(study.runs)} runs)",
                file=sys.stderr,
                flush=True,
            )

    report()
    if todo:
        cluster = None
        if scheduler is None:
            n_workers = min(workers or os.cpu_count() or 1, len(todo))
            cluster = LocalCluster(
                n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None
            )
        client = Client(scheduler if cluster is None else cluster)
        try:
            futures = {}
            for run in todo:
                run_dir = str(out_dir / "runs" / run.key)
                future = client.submit(
                    execute_run,
                    study.runner,
                    str(study.scenario),
                    list(run.overrides),
                    run_dir,
                    study.time_limit,
                    key=f"run-{run.key}-{uuid.uuid4().hex[:8]}",
                    pure=False,
                )
                futures[future] = run
            for future in as_completed(futures):
                run = futures[future]
                entry = runs_entries[run.key]
                entry["attempts"] = entry.get("attempts", 0) + 1
                if future.status == "finished":
                    entry.update(_entry_from_result(study, future.result()))
                else:
                    error = future.exception()
                    entry.update(status="failed", error=f"task failed: {type(error).__name__}: {error}")
                executed.append(run.key)
                remaining.discard(run.key)
                shown["done" if entry["status"] == "done" else "failed"] += 1
                _write_json_atomic(_manifest_path(out_dir), manifest)
                report()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    tally = dict.fromkeys(STATUSES, 0)
    for run in study.runs:
        tally[runs_entries[run.key]["status"]] += 1
    return StudyOutcome(tally["done"], tally["failed"], tally["timeout"], tally["pending"], executed)


# --------------------------------------------------------------------------- summary


def summary_dataset(study: Study, out_dir: str | Path):
    """The collected metrics as an xarray Dataset.

    Grid studies have one dim per varied parameter (plus ``replicate`` when ``seeds`` is given);
    sample studies have a ``run`` dim with the parameters (and ``replicate``) as coordinates.
    Besides the metrics, ``status`` (done/failed/timeout/pending), ``elapsed`` (s) and ``key``.
    Metrics of runs that are not done are NaN (numeric) or empty (strings).
    """
    import numpy as np
    import xarray as xr

    entries = read_manifest(out_dir)["runs"]
    rows = [entries.get(run.key, {"status": "pending", "metrics": {}}) for run in study.runs]
    if study.layout == "grid":
        dims = list(study.axes) + (["replicate"] if study.replicates > 1 else [])
        shape = [len(v) for v in study.axes.values()] + ([study.replicates] if study.replicates > 1 else [])
        coords = {name: np.asarray(values) for name, values in study.axes.items()}
        if study.replicates > 1:
            coords["replicate"] = np.arange(study.replicates)
    else:
        dims, shape = ["run"], [len(study.runs)]
        coords = {
            name: ("run", np.array([run.parameters[name] for run in study.runs])) for name in study.axes
        }
        coords["run"] = np.arange(len(study.runs))
        coords["replicate"] = ("run", np.array([run.replicate for run in study.runs]))
    if study.seed_parameter:
        coords["seed"] = (dims, np.array([run.seed for run in study.runs], dtype=np.int64).reshape(shape))

    def column(values: list, numeric: bool):
        if numeric:
            return np.array([math.nan if v is None else float(v) for v in values]).reshape(shape)
        return np.array(["" if v is None else str(v) for v in values], dtype=object).reshape(shape)

    data = {}
    done = [row["status"] == "done" for row in rows]
    for name in study.metrics:
        values = [
            row.get("metrics", {}).get(name) if ok else None for row, ok in zip(rows, done, strict=True)
        ]
        numeric = all(v is None or (isinstance(v, int | float)) for v in values)
        data[name] = (
            dims,
            column(values, numeric),
            {"units": study.units[name]} if name in study.units else {},
        )
    data["status"] = (dims, column([row["status"] for row in rows], False))
    data["elapsed"] = (dims, column([row.get("elapsed") for row in rows], True), {"units": "s"})
    data["key"] = (dims, column([run.key for run in study.runs], False))
    dataset = xr.Dataset(data, coords=coords)
    for name in study.axes:
        if name in study.units:
            dataset[name].attrs["units"] = study.units[name]
    dataset.attrs.update(
        study=study.name, study_file=str(study.path), scenario=str(study.scenario), seed=study.seed
    )
    return dataset


def write_summary(study: Study, out_dir: str | Path, bound: Callable | Sequence | None = None) -> list[Path]:
    """Write ``summary.nc``, ``summary.csv`` and the plots; returns the written paths.

    ``bound`` (a callable ``x -> y`` or a list of (x, y) points over the plot's two parameters)
    is drawn on the heat maps; without it the study file's ``[plot] bound`` or ``bound_points``
    is used when present. A ``[plot] bound`` function with a ``study`` parameter is called with the
    study and returns the outline (:mod:`plumecosim.stability_bound`).
    """
    import csv

    from .study_plots import plot_study

    out_dir = Path(out_dir)
    dataset = summary_dataset(study, out_dir)
    netcdf = out_dir / "summary.nc"
    temp = out_dir / ".summary.nc.tmp"
    dataset.to_netcdf(temp)
    os.replace(temp, netcdf)
    entries = read_manifest(out_dir)["runs"]
    csv_path = out_dir / "summary.csv"
    with open(csv_path, "w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(
            ["key", *study.axes, "replicate", "seed", "status", "error", "elapsed", *study.metrics]
        )
        for run in study.runs:
            entry = entries.get(run.key, {})
            metrics = entry.get("metrics", {}) if entry.get("status") == "done" else {}
            writer.writerow(
                [run.key, *(run.parameters[name] for name in study.axes), run.replicate, run.seed]
                + [entry.get("status", "pending"), entry.get("error", ""), entry.get("elapsed", "")]
                + ["" if metrics.get(name) is None else metrics[name] for name in study.metrics]
            )
    if bound is None:
        if "bound" in study.plot:
            bound = resolve_callable(study.plot["bound"])
            if "study" in inspect.signature(bound).parameters:  # a bound computed for this study
                bound = functools.partial(bound, study=study)
        elif "bound_points" in study.plot:
            bound = study.plot["bound_points"]
    plots = plot_study(
        dataset, out_dir / "plots", study.metrics, x=study.plot.get("x"), y=study.plot.get("y"), bound=bound
    )
    return [netcdf, csv_path, *plots]


# --------------------------------------------------------------------------- command line


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``plumecosim sweep``."""
    parser.add_argument("study", type=Path, help="study file (TOML)")
    parser.add_argument("--out", type=Path, required=True, help="output folder (re-use it to resume)")
    parser.add_argument("--scheduler", help="address of an existing Dask scheduler, e.g. tcp://10.0.0.1:8786")
    parser.add_argument("--workers", type=int, help="worker processes of the local cluster (default: cores)")
    parser.add_argument("--retry-failed", action="store_true", help="run failed and timed-out runs again")
    parser.add_argument("--max-runs", type=int, help="execute at most this many runs in this session")


def main(args: argparse.Namespace) -> int:
    """``plumecosim sweep``: run the study, write the summary; 1 if any run failed, 2 on a bad file."""
    try:
        study = load_study(args.study)
    except StudyFileError as error:
        print(f"plumecosim: error: {error}", file=sys.stderr)
        return 2
    if args.workers is not None and args.workers < 1:
        print(
            f"plumecosim: error: --workers: expected a positive integer, got {args.workers}", file=sys.stderr
        )
        return 2
    outcome = run_study(
        study,
        args.out,
        scheduler=args.scheduler,
        workers=args.workers,
        retry_failed=args.retry_failed,
        max_runs=args.max_runs,
    )
    for path in write_summary(study, args.out):
        print(path)
    return 1 if outcome.failed or outcome.timeout else 0


if __name__ == "__main__":
    if sys.argv[1:2] == ["_run"]:
        sys.exit(_child_main(sys.argv[2:]))
    top = argparse.ArgumentParser(
        prog="python -m plumecosim.study", description="Run a study (plumecosim sweep)."
    )
    add_arguments(top)
    sys.exit(main(top.parse_args()))
