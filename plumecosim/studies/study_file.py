"""Study files: a scenario, a runner and the parameters to vary, expanded into runs (:func:`load_study`)."""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import itertools
import json
import math
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from plumecosim.errors import PlumecosimError
from plumecosim.mission.scenario import OPTIONAL_OUTPUTS
from plumecosim.schema import ConfigError, Field, Override, check_table, check_value, line_of

HELP = "run a parameter sweep or Monte Carlo study of a scenario on Dask"
DEFAULT_RUNNER = "plumecosim.mission.scenario:run_scenario"
DEFAULT_SEED_PARAMETER = "sensor.seed"
STATUSES = ("pending", "done", "failed", "timeout")
MAX_RUNS = 100_000  # a study's run count (each run is a process and a folder)


def _positive(value: float) -> bool:
    return value > 0


def _each_set(texts: list[str]) -> bool:
    return all("=" in text for text in texts)


#: A study file's tables
TOP_SCHEMA = {
    "study": Field(dict, "the study's settings"),
    "parameters": Field(dict, "the varied parameters' lists, and seeds", default={}),
    "sample": Field(dict, "a sampled design instead of [parameters] lists", default=None),
    "plot": Field(dict, "the summary's plot", default={}),
}
#: ``[study]``
STUDY_SCHEMA = {
    "name": Field(str, "the study's name"),
    "scenario": Field(str, "the scenario file, relative to the study file"),
    "runner": Field(str, "'module:function' or 'file.py:function'", default=DEFAULT_RUNNER),
    "seed": Field(int, "the study's seed", default=0),
    "time_limit": Field(
        float, "each run's limit", default=3600.0, unit="seconds", check=(_positive, "positive")
    ),
    "metrics": Field(list, "the summary's metrics", items=str, check=(bool, "not empty")),
    "seed_parameter": Field(str, "the parameter set to each run's seed", default=DEFAULT_SEED_PARAMETER),
    "overrides": Field(
        list, "fixed overrides", default=[], items=str, check=(_each_set, "each 'component.parameter=value'")
    ),
    "units": Field(dict, "units of the summary's variables", default={}),
    "keep": Field(list, "the runs' outputs to keep", default=[], items=str, choices=OPTIONAL_OUTPUTS),
}
#: ``[sample]``
SAMPLE_SCHEMA = {
    "method": Field(str, "the design", default="lhs", choices=("lhs", "random")),
    "n": Field(int, "the number of points", low=1, high=MAX_RUNS),
    "bounds": Field(dict, "parameter = [low, high]", default={}),
}
#: ``[plot]``
PLOT_SCHEMA = {
    "x": Field(str, "the x axis: a varied parameter", default=None),
    "y": Field(str, "the y axis: a varied parameter", default=None),
    "bound": Field(str, "'module:function' or 'file.py:function'", default=None),
    "bound_points": Field(list, "[x, y] pairs", default=None),
}


class StudyFileError(PlumecosimError, ValueError):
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
    overrides : tuple of Override
        Every override passed to the runner, typed: fixed ones, varied ones, the seed.
    """

    key: str
    parameters: dict[str, Value]
    replicate: int
    seed: int
    overrides: tuple[Override, ...]

    @property
    def texts(self) -> tuple[str, ...]:
        """The overrides as ``--set`` texts (the manifest's, a runner other than the default's)."""
        return tuple(o.text for o in self.overrides)


@dataclass(frozen=True)
class Study:
    """A loaded study file: its settings and its expanded runs.

    Attributes
    ----------
    path : Path
        The study file.
    name, scenario, runner, seed, time_limit, metrics, seed_parameter, overrides, units
        The ``[study]`` table; ``scenario`` is resolved against the study file's folder.
    keep : tuple of str
        The runs' optional outputs to keep (:data:`~plumecosim.mission.scenario.OPTIONAL_OUTPUTS`;
        ``results.nc`` and the metrics are always kept).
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
    keep: tuple[str, ...]
    layout: str
    axes: dict[str, list[Value]]
    replicates: int
    runs: list[Run] = field(repr=False)
    plot: dict[str, Any] = field(default_factory=dict)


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
        raise StudyFileError(f"{where}: sample.method: expected 'lhs' or 'random', got {method!r}")
    low = np.array([bounds[name][0] for name in names])
    high = np.array([bounds[name][1] for name in names])
    values = low + unit * (high - low)
    return [{name: float(row[j]) for j, name in enumerate(names)} for row in values]


def _checked(where: str, section: str, table: Any, schema: dict[str, Field], text: str) -> dict[str, Any]:
    try:
        return check_table(where, section, table, schema, text)
    except ConfigError as error:
        raise StudyFileError(str(error)) from None


def _at(where: str, text: str, key: str, table: str) -> str:
    line = line_of(text, key, table)
    return f"{where}:{line}" if line else where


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
        On any bad key or value; the one-line message names the file, the line and the key.
    """
    path = Path(path).resolve()
    where = str(path)
    try:
        text = path.read_text(encoding="utf-8")
        data = tomllib.loads(text)
    except FileNotFoundError:
        raise StudyFileError(f"{where}: no such study file") from None
    except (OSError, UnicodeDecodeError) as error:
        reason = error.strerror if isinstance(error, OSError) else "not UTF-8 text"
        raise StudyFileError(f"{where}: cannot read the study file ({reason}); expected TOML") from None
    except tomllib.TOMLDecodeError as error:
        raise StudyFileError(f"{where}: not valid TOML: {error}") from None
    tables = _checked(where, "", data, TOP_SCHEMA, text)
    study = _checked(where, "study", tables["study"], STUDY_SCHEMA, text)

    def at(key: str) -> str:
        return f"{_at(where, text, key, 'study')}: study.{key}"

    name, scenario_text, seed, time_limit = (
        study["name"],
        study["scenario"],
        study["seed"],
        study["time_limit"],
    )
    scenario = (path.parent / scenario_text).resolve()
    if not scenario.is_file():
        raise StudyFileError(f"{at('scenario')}: no such file {scenario}")
    runner = _resolve_callable_text(at("runner"), study["runner"], path.parent)
    metrics, seed_parameter, overrides, keep = (
        study[k] for k in ("metrics", "seed_parameter", "overrides", "keep")
    )
    if keep and runner != DEFAULT_RUNNER:
        raise StudyFileError(f"{at('keep')}: only for the default runner {DEFAULT_RUNNER}")
    units = _flatten(study["units"])
    for key, unit in units.items():
        if not isinstance(unit, str):
            raise StudyFileError(f"{at('units')}.{key}: expected a string, got {unit!r}")

    parameters = _flatten(tables["parameters"])

    def in_parameters(key: str) -> str:
        return f"{_at(where, text, key, 'parameters')}: parameters.{key}"

    replicates = parameters.pop("seeds", 1)
    try:
        check_value(in_parameters("seeds"), Field(int, "the replicates of each point", low=1), replicates)
    except ConfigError as error:
        raise StudyFileError(str(error)) from None
    for key, values in parameters.items():
        if not isinstance(values, list) or not values:
            raise StudyFileError(
                f"{in_parameters(key)}: expected a non-empty list of values, got {values!r} "
                "(put fixed values in [study] overrides)"
            )
        for value in values:
            if not (_is_number(value) or isinstance(value, str | bool)):
                raise StudyFileError(f"{in_parameters(key)}: expected numbers or strings, got {value!r}")
        if len(set(map(_format_value, values))) != len(values):
            raise StudyFileError(f"{in_parameters(key)}: values must be distinct, got {values!r}")

    points: list[dict[str, Value]]
    if tables["sample"] is not None:
        if parameters:
            raise StudyFileError(
                f"{in_parameters(next(iter(parameters)))}: lists cannot be combined with [sample] "
                "(only 'seeds' can)"
            )
        sample = _checked(where, "sample", tables["sample"], SAMPLE_SCHEMA, text)
        bounds = _flatten(sample["bounds"])
        if not bounds:
            raise StudyFileError(
                f"{_at(where, text, None, 'sample')}: sample.bounds: expected a table parameter = [low, high]"
            )
        for key, pair in bounds.items():
            if not (
                isinstance(pair, list) and len(pair) == 2 and all(map(_is_number, pair)) and pair[0] < pair[1]
            ):
                line = line_of(text, key, "sample.bounds") or line_of(text, "bounds", "sample")
                raise StudyFileError(
                    f"{where}{f':{line}' if line else ''}: sample.bounds.{key}: {pair!r}; "
                    "expected [low, high] with low < high"
                )
        layout = "sample"
        axes = {key: [float(v) for v in pair] for key, pair in bounds.items()}
        points = _sample_points(where, sample["method"], sample["n"], bounds, seed)
    else:
        if not parameters and replicates == 1:
            raise StudyFileError(f"{where}: parameters: nothing to vary (give lists, seeds or a [sample])")
        layout = "grid"
        axes = dict(parameters)
        if math.prod(len(v) for v in axes.values()) > MAX_RUNS:
            raise StudyFileError(f"{where}: parameters: expected at most {MAX_RUNS} grid points")
        points = [dict(zip(axes, combo, strict=True)) for combo in itertools.product(*axes.values())]

    plot = {
        k: v for k, v in _checked(where, "plot", tables["plot"], PLOT_SCHEMA, text).items() if v is not None
    }

    def in_plot(key: str) -> str:
        return f"{_at(where, text, key, 'plot')}: plot.{key}"

    for key in ("x", "y"):
        if key in plot and plot[key] not in axes:
            raise StudyFileError(
                f"{in_plot(key)}: {plot[key]!r}; expected one of the varied parameters {list(axes)}"
            )
    if "bound" in plot:
        plot["bound"] = _resolve_callable_text(in_plot("bound"), plot["bound"], path.parent)
        try:
            bound = resolve_callable(plot["bound"])
        except (Exception, SystemExit) as error:
            raise StudyFileError(
                f"{in_plot('bound')}: cannot load {plot['bound']!r}: {type(error).__name__}: {error}"
            ) from None
        if not callable(bound):
            raise StudyFileError(f"{in_plot('bound')}: {plot['bound']!r} is not a function")
    if "bound_points" in plot:
        pairs = plot["bound_points"]
        if not all(isinstance(p, list) and len(p) == 2 for p in pairs):
            raise StudyFileError(f"{in_plot('bound_points')}: expected a list of [x, y] pairs")

    reserved = {"run", "replicate", "seed", "status", "elapsed", "key", *axes}
    for metric in metrics:
        if metric in reserved:
            raise StudyFileError(
                f"{at('metrics')}: {metric!r} clashes with a summary name {sorted(reserved)}"
            )
    fixed = [Override.parse(item, f"{path.name}: [study] overrides") for item in overrides]
    fixed_targets = {o.key for o in fixed}
    for key in axes:
        if key in fixed_targets:
            raise StudyFileError(f"{in_parameters(key)}: also set in [study] overrides")

    runs = []
    for point in points:
        for replicate in range(replicates):
            run_seed = derive_seed(seed, point, replicate)
            run_overrides = [
                *fixed,
                *(Override(k, v, f"{path.name}: a point of the study") for k, v in point.items()),
            ]
            # the run's key: of the overrides as the study has always written them (its folder's name)
            key_texts = [*overrides, *(f"{k}={_format_value(v)}" for k, v in point.items())]
            if seed_parameter:
                run_overrides.append(Override(seed_parameter, run_seed, f"{path.name}: the run's seed"))
                key_texts.append(f"{seed_parameter}={run_seed}")
            runs.append(
                Run(run_key(scenario_text, key_texts), point, replicate, run_seed, tuple(run_overrides))
            )
    keys = [run.key for run in runs]
    if len(set(keys)) != len(keys):
        raise StudyFileError(f"{where}: parameters: two runs have the same overrides (seed_parameter empty?)")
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
        keep=tuple(keep),
        layout=layout,
        axes=axes,
        replicates=replicates,
        runs=runs,
        plot=dict(plot),
    )


def _resolve_callable_text(where: str, text: str, base: Path) -> str:
    """``module:function`` stays; ``file.py:function`` is resolved against the study's folder;
    ``where`` names the key in errors."""
    module, sep, attribute = text.partition(":")
    if not sep or not module or not attribute:
        raise StudyFileError(f"{where}: expected 'module:function' or 'file.py:function', got {text!r}")
    if module.endswith(".py"):
        file = (base / module).resolve()
        if not file.is_file():
            raise StudyFileError(f"{where}: no such file {file}")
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
