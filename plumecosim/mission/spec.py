"""Requirements as specifications: signal temporal logic over a run's recorded signals.

A spec file (TOML, checked by :mod:`plumecosim.schema`)::

    [spec]
    name = "tracking"
    description = "what the requirements say"

    [signals]                                   # name -> expression over recorded signals
    d = "plume.level_distance"
    claim_gap = "abs(d) * (controller.mode == 0)"
    at_limit = "max(abs(controller.n_port_cmd), abs(controller.n_stbd_cmd)) >= 0.999999 * usv.n_max"

    [[requirement]]
    name = "on_curve"
    formula = "always (abs(d) <= 0.5)"          # STL (rtamt's syntax), over the signals above
    from = "transient"                          # evaluated from: "start", "transient", "lock" or seconds
    unit = "m"

Expressions name recorded signals as the results do (``plume.c[1]``; ``sensor.c_meas`` alone is
the four sensors, which ``mean``/``max``/``min`` reduce), the numeric parameters the same way
(``usv.n_max``, ``controller.c0``), earlier signals of the table by their name, and ``t`` (s).
Functions: ``abs``, ``sqrt``, ``hypot``, ``max``, ``min``, ``mean``, ``where(c, a, b)`` and
``moving_mean(x, s)`` (centred over ``s`` seconds, shorter at the ends). A comparison is 1 where it
holds and 0 elsewhere.

Each formula is evaluated by rtamt (``StlDiscreteTimeSpecification`` on the uniformly sampled
trace, intervals in seconds, multiples of the recording interval; a NaN sample counts as -1e300):
its robustness at the first sample of its window is the requirement's, positive when it holds, in
the formula's own unit, its signals computed on the window's samples alone (a running mean does
not reach back before the window). ``from = "lock"`` starts the window at the first sample where the
``[spec] lock`` expression holds; a run that never locks has robustness ``-inf`` on it (it never
reached what the requirement is about). rtamt rather than hand-written
robustness: it parses STL text (a spec is data, not code) and gives the quantitative semantics of the
bounded and unbounded future and past operators.
"""

from __future__ import annotations

import ast
import functools
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from plumecosim.mission.scenario_file import recorded_settings
from plumecosim.schema import ConfigError, Field, check_table, did_you_mean, line_of, parse_toml, read_toml

WHAT = "a spec file ([spec], [signals], [[requirement]] with STL formulas)"
SPEC_SCHEMA = {
    "name": Field(str, "the spec's name"),
    "description": Field(str, "what the requirements say", default=""),
    "lock": Field(
        str, "expression true once the vessel is on the curve", default="abs(plume.level_distance) <= 0.5"
    ),
}
REQUIREMENT_SCHEMA = {
    "name": Field(
        str, "the requirement's name", check=(lambda s: re.fullmatch(r"\w+", s) is not None, "a word")
    ),
    "formula": Field(str, "an STL formula over the [signals]"),
    "from": Field(str, "where its window starts", default="start"),
    "unit": Field(str, "the unit of its robustness", default=""),
    "description": Field(str, "what it says", default=""),
}
_FUNCTIONS = {"abs", "sqrt", "hypot", "max", "min", "mean", "where", "moving_mean"}
_STL_WORDS = {
    "always", "eventually", "historically", "once", "until", "since", "and", "or", "not", "implies",
    "iff", "xor", "rise", "fall", "abs", "prev", "next", "true", "false", "unless", "precedes",
}  # fmt: skip


@dataclass(frozen=True)
class Requirement:
    """One STL requirement: ``formula`` over the spec's signals, evaluated from ``start``."""

    name: str
    formula: str
    start: str  # "start", "transient", "lock" or a number of seconds as text
    unit: str = ""
    description: str = ""


@dataclass(frozen=True)
class Spec:
    """A loaded spec: derived signals (name -> expression, in order) and requirements."""

    path: Path
    name: str
    description: str
    lock: str
    signals: dict[str, str]
    requirements: tuple[Requirement, ...]

    def names_used(self) -> set[str]:
        """The recorded signal and parameter names the expressions read."""
        used: set[str] = set()
        for expression in [self.lock, *self.signals.values()]:
            used |= _names(ast.parse(expression, mode="eval")) - set(self.signals) - {"t"}
        return used


def load_spec(path: str | Path, text: str | None = None) -> Spec:
    """A spec file (or its ``text``, named ``path``), checked: every key, every expression and every
    formula's syntax.

    Raises
    ------
    ConfigError
        One line naming the file, the line, the key and what was expected.
    """
    path = Path(path)
    if text is None:
        text, data = read_toml(path, WHAT)
    else:
        data = parse_toml(path, text, WHAT)
    for key in data:
        if key not in ("spec", "signals", "requirement"):
            raise ConfigError(
                f"{path}: {key}: unknown table; {did_you_mean(key, ['spec', 'signals', 'requirement'])}"
                "expected [spec], [signals] and [[requirement]]"
            )
    head = check_table(path, "spec", data.get("spec", {}), SPEC_SCHEMA, text)
    signals = data.get("signals", {})
    if not isinstance(signals, dict) or not all(isinstance(v, str) for v in signals.values()):
        raise ConfigError(f'{path}: signals: expected a table of name = "expression"')
    known = {"t"}
    for name, expression in signals.items():
        where = f"{path}:{line_of(text, name) or '?'}: signals.{name}"
        if not re.fullmatch(r"[A-Za-z_]\w*", name) or name in _FUNCTIONS | _STL_WORDS | {"t"}:
            raise ConfigError(
                f"{where}: not a usable name; expected a word that is no function or STL keyword"
            )
        _check_expression(where, expression, known)
        known.add(name)
    _check_expression(f"{path}: spec.lock", head["lock"], known)
    tables = data.get("requirement", [])
    if not isinstance(tables, list) or not tables:
        raise ConfigError(f"{path}: requirement: missing; expected at least one [[requirement]] table")
    requirements = []
    for index, table in enumerate(tables):
        values = check_table(path, f"requirement[{index}]", table, REQUIREMENT_SCHEMA, text)
        where = f"{path}:{line_of(text, 'formula') or '?'}: requirement {values['name']!r}.formula"
        if values["from"] not in ("start", "transient", "lock") and not _is_seconds(values["from"]):
            raise ConfigError(
                f"{path}: requirement {values['name']!r}.from: {values['from']!r} is not allowed; "
                'expected "start", "transient", "lock" or a number of seconds'
            )
        _parse_stl(where, values["formula"], set(signals))
        requirements.append(
            Requirement(
                values["name"], values["formula"], values["from"], values["unit"], values["description"]
            )
        )
    names = [r.name for r in requirements]
    if len(set(names)) != len(names):
        raise ConfigError(f"{path}: requirement: names repeat ({names}); expected each name once")
    return Spec(path, head["name"], head["description"], head["lock"], dict(signals), tuple(requirements))


def _is_seconds(text: str) -> bool:
    try:
        return math.isfinite(float(text)) and float(text) >= 0
    except ValueError:
        return False


# ------------------------------------------------------------------------------------ expressions


def _dotted(node: ast.AST) -> str | None:
    """``comp.var`` or ``comp.var[i]`` of an attribute / subscript node, or None."""
    if isinstance(node, ast.Subscript) and isinstance(node.slice, ast.Constant):
        base = _dotted(node.value)
        return f"{base}[{node.slice.value}]" if base else None
    if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
        return f"{node.value.id}.{node.attr}"
    return None


def _names(tree: ast.AST) -> set[str]:
    """The recorded names (``comp.var[i]``) and the bare names an expression reads."""
    names = set()
    for node in _leaves(tree):
        if _dotted(node) is not None:
            names.add(_dotted(node))
        elif isinstance(node, ast.Name) and node.id not in _FUNCTIONS:
            names.add(node.id)
    return names


_ALLOWED = (
    ast.Expression, ast.BinOp, ast.UnaryOp, ast.Compare, ast.BoolOp, ast.Call, ast.Name, ast.Load,
    ast.Constant, ast.Attribute, ast.Subscript, ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow, ast.USub,
    ast.UAdd, ast.Lt, ast.LtE, ast.Gt, ast.GtE, ast.Eq, ast.NotEq, ast.And, ast.Or, ast.Not,
)  # fmt: skip


def _leaves(node: ast.AST):
    """The nodes of an expression, a ``comp.var[i]`` reference as one leaf."""
    yield node
    if _dotted(node) is None:
        for child in ast.iter_child_nodes(node):
            yield from _leaves(child)


def _check_expression(where: str, expression: str, known: set[str]) -> None:
    try:
        tree = ast.parse(expression, mode="eval")
    except SyntaxError as error:
        raise ConfigError(f"{where}: {expression!r} is not an expression ({error.msg})") from None
    for node in _leaves(tree):
        if _dotted(node) is not None:
            continue
        if not isinstance(node, _ALLOWED):
            raise ConfigError(f"{where}: {type(node).__name__} is not allowed in {expression!r}")
        named = isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
        if isinstance(node, ast.Call) and not (named and node.func.id in _FUNCTIONS):
            raise ConfigError(
                f"{where}: {ast.unparse(node.func)} is no function; expected one of {sorted(_FUNCTIONS)}"
            )
        if isinstance(node, ast.Name) and node.id not in _FUNCTIONS and node.id not in known:
            raise ConfigError(
                f"{where}: {node.id!r} is not defined above; {did_you_mean(node.id, known)}"
                "expected a signal of this table, t, or comp.var"
            )


class _Evaluator:
    """Evaluates expressions on a trace: recorded signals, parameters, derived signals."""

    def __init__(self, time: np.ndarray, signals: Mapping[str, np.ndarray], parameters: Mapping[str, float]):
        self.time, self.signals, self.parameters = time, signals, parameters
        self.derived: dict[str, np.ndarray] = {"t": time}
        self.step = float(np.median(np.diff(time))) if len(time) > 1 else 1.0

    def value(self, where: str, expression: str) -> np.ndarray:
        result = self._eval(where, ast.parse(expression, mode="eval").body)
        return np.broadcast_to(np.asarray(result, dtype=float), self.time.shape).astype(float)

    def _lookup(self, where: str, name: str) -> Any:
        if name in self.derived:
            return self.derived[name]
        if name in self.signals:
            return np.asarray(self.signals[name], dtype=float)
        if name in self.parameters:
            return float(self.parameters[name])
        family = [self.signals[f"{name}[{i}]"] for i in range(1, 100) if f"{name}[{i}]" in self.signals]
        if family:
            return np.stack([np.asarray(f, dtype=float) for f in family])
        known = [*self.signals, *self.parameters, *self.derived]
        raise ConfigError(
            f"{where}: {name!r} is not recorded in this run; {did_you_mean(name, known)}"
            "expected a recorded signal or a parameter (add it to the scenario's [record])"
        )

    def _eval(self, where: str, node: ast.AST) -> Any:
        dotted = _dotted(node)
        if dotted is not None:
            return self._lookup(where, dotted)
        if isinstance(node, ast.Name):
            return self._lookup(where, node.id)
        if isinstance(node, ast.Constant):
            return float(node.value)
        if isinstance(node, ast.UnaryOp):
            operand = self._eval(where, node.operand)
            return (
                -operand
                if isinstance(node.op, ast.USub)
                else (1.0 - operand)
                if isinstance(node.op, ast.Not)
                else operand
            )
        if isinstance(node, ast.BinOp):
            a, b = self._eval(where, node.left), self._eval(where, node.right)
            operators = {
                ast.Add: np.add,
                ast.Sub: np.subtract,
                ast.Mult: np.multiply,
                ast.Div: np.divide,
                ast.Pow: np.power,
            }
            return operators[type(node.op)](a, b)
        if isinstance(node, ast.BoolOp):
            values = [np.asarray(self._eval(where, v)) > 0.5 for v in node.values]
            joined = (
                np.logical_and.reduce(values)
                if isinstance(node.op, ast.And)
                else np.logical_or.reduce(values)
            )
            return joined.astype(float)
        if isinstance(node, ast.Compare):
            left, result = self._eval(where, node.left), True
            for op, right_node in zip(node.ops, node.comparators, strict=True):
                right = self._eval(where, right_node)
                compare = {
                    ast.Lt: np.less,
                    ast.LtE: np.less_equal,
                    ast.Gt: np.greater,
                    ast.GtE: np.greater_equal,
                    ast.Eq: np.equal,
                    ast.NotEq: np.not_equal,
                }[type(op)]
                result = np.logical_and(result, compare(left, right))
                left = right
            return np.asarray(result, dtype=float)
        if isinstance(node, ast.Call):
            return self._call(where, node.func.id, [self._eval(where, a) for a in node.args])
        raise ConfigError(f"{where}: cannot evaluate {ast.unparse(node)}")

    def _call(self, where: str, name: str, args: list) -> Any:
        def reduce(function, args):
            if len(args) == 1:
                return function(np.asarray(args[0]), axis=0) if np.ndim(args[0]) == 2 else args[0]
            return function(np.stack(np.broadcast_arrays(*args)), axis=0)

        if name == "abs":
            return np.abs(args[0])
        if name == "sqrt":
            return np.sqrt(args[0])
        if name == "hypot":
            return np.hypot(args[0], args[1])
        if name in ("max", "min", "mean"):
            return reduce({"max": np.max, "min": np.min, "mean": np.mean}[name], args)
        if name == "where":
            return np.where(np.asarray(args[0]) > 0.5, args[1], args[2])
        if len(args) != 2 or np.ndim(args[1]) != 0:
            raise ConfigError(f"{where}: {name}(x, seconds) takes a signal and a number of seconds")
        x = np.broadcast_to(np.asarray(args[0], dtype=float), self.time.shape)
        return _running_mean(x, max(0, int(round(float(args[1]) / self.step / 2))))


def _running_mean(x: np.ndarray, half: int) -> np.ndarray:
    """Centred running mean over 2*half+1 samples, shrinking at the ends."""
    if half == 0:
        return x.copy()
    sums = np.concatenate([[0.0], np.cumsum(x)])
    index = np.arange(x.size)
    lo, hi = np.maximum(index - half, 0), np.minimum(index + half + 1, x.size)
    return (sums[hi] - sums[lo]) / (hi - lo)


# ------------------------------------------------------------------------------------------- STL


@functools.lru_cache(maxsize=256)
def _parsed(formula: str, words: tuple[str, ...], period_us: int):
    """rtamt's parse of ``formula`` (kept: parsing takes longer than evaluating a minute of samples)."""
    import rtamt

    spec = rtamt.StlDiscreteTimeSpecification()
    for name in words:
        spec.declare_var(name, "float")
    spec.set_sampling_period(period_us, "us", 0.1)
    spec.spec = formula
    spec.parse()
    return spec


def _parse_stl(where: str, formula: str, signals: set[str], period: float = 1e-3):
    """An rtamt specification of ``formula`` over ``signals`` sampled every ``period`` s (parsed:
    syntax errors raise here), and the signal names it reads."""

    words = set(re.findall(r"[A-Za-z_]\w*", formula)) - _STL_WORDS
    unknown = sorted(w for w in words if w not in signals)
    if unknown:
        raise ConfigError(
            f"{where}: {unknown[0]!r} is no signal of [signals]; {did_you_mean(unknown[0], signals)}"
            f"expected one of {sorted(signals)}"
        )
    try:
        spec = _parsed(formula, tuple(sorted(words)), int(round(period * 1e6)))
    except Exception as error:  # noqa: BLE001 - rtamt raises its own parser errors
        reason = " ".join(str(error).split()) or type(error).__name__
        raise ConfigError(
            f"{where}: {formula!r} is not STL or not on the trace's time grid ({reason})"
        ) from None
    return spec, sorted(words)


def evaluate_spec(
    spec: Spec,
    time: np.ndarray,
    signals: Mapping[str, np.ndarray],
    parameters: Mapping[str, float],
    transient: float = 0.0,
) -> dict[str, Any]:
    """Each requirement's robustness on one run.

    Returns
    -------
    dict
        ``requirements``: name -> ``{"robustness", "holds", "from_s", "unit"}``; ``robustness`` the
        least of them (the spec's; positive when every requirement holds); ``holds``; ``lock_s`` (the
        first time the lock expression held, or None).
    """
    time = np.asarray(time, dtype=float)
    lock_time = None
    try:
        locked = _Evaluator(time, signals, parameters).value(f"{spec.path}: spec.lock", spec.lock) > 0.5
        lock_time = float(time[np.argmax(locked)]) if locked.any() else None
    except ConfigError:
        if any(r.start == "lock" for r in spec.requirements):
            raise
    results: dict[str, dict[str, Any]] = {}
    for requirement in spec.requirements:
        if requirement.start == "lock":
            begin = lock_time
        elif requirement.start == "transient":
            begin = float(time[0] + transient)
        elif requirement.start == "start":
            begin = float(time[0])
        else:
            begin = float(time[0] + float(requirement.start))
        robustness = -math.inf
        if begin is not None and begin <= time[-1]:
            # the signals of the window alone: a running mean does not reach back before it
            keep = time >= begin - 1e-9
            evaluator = _Evaluator(
                time[keep], {n: np.asarray(v)[keep] for n, v in signals.items()}, parameters
            )
            for name, expression in spec.signals.items():
                evaluator.derived[name] = evaluator.value(f"{spec.path}: signals.{name}", expression)
            robustness = _robustness(spec, requirement, time[keep], evaluator.derived, begin)
        results[requirement.name] = {
            "robustness": robustness,
            "holds": bool(robustness > 0),
            "from_s": begin,
            "unit": requirement.unit,
        }
    least = min(r["robustness"] for r in results.values())
    return {"requirements": results, "robustness": least, "holds": bool(least > 0), "lock_s": lock_time}


def _robustness(spec: Spec, requirement: Requirement, time, derived, begin: float) -> float:
    keep = time >= begin - 1e-9
    t = time[keep] - time[keep][0]
    period = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    where = f"{spec.path}: requirement {requirement.name!r}"
    stl, words = _parse_stl(where, requirement.formula, set(spec.signals), period)
    if not words:
        return math.inf
    traces = {w: np.nan_to_num(derived[w][keep], nan=-1e300) for w in words}
    try:
        return float(_robustness_signal(stl.ast.specs[0], traces, period)[0])
    except _NotVectorised:
        trace = {"time": (np.arange(t.size) * period).tolist()}  # rtamt wants exact multiples
        result = stl.evaluate(trace | {w: v.tolist() for w, v in traces.items()})
        return float(result[0][1]) if len(result) else -math.inf


class _NotVectorised(Exception):
    """An rtamt node :func:`_robustness_signal` leaves to rtamt's own evaluation."""


def _robustness_signal(node, traces: dict[str, np.ndarray], period: float) -> np.ndarray:
    """The robustness of an rtamt formula node at every sample, computed with numpy by rtamt's
    discrete-time semantics (``tests/test_spec.py`` checks it against rtamt's evaluation): a bounded
    operator's window is cut at the trace's end, and empty it gives +inf (always) or -inf
    (eventually)."""
    kind = type(node).__name__
    children = list(node.children)
    if kind == "Variable":
        return traces[node.var]
    if kind == "Constant":
        size = len(next(iter(traces.values())))
        return np.full(size, float(node.val))
    values = [_robustness_signal(c, traces, period) for c in children[: 1 if kind in _UNARY else 2]]
    if kind in _ARITHMETIC:
        return _ARITHMETIC[kind](*values)
    if kind == "Predicate":
        a, b = values
        operator = node.operator.name
        return {"LESS": b - a, "LEQ": b - a, "GREATER": a - b, "GEQ": a - b, "EQUAL": -np.abs(a - b),
                "NEQ": np.abs(a - b)}[operator]  # fmt: skip
    if kind in ("Neg", "Not"):
        return -values[0]
    if kind == "Conjunction":
        return np.minimum(*values)
    if kind == "Disjunction":
        return np.maximum(*values)
    if kind == "Implies":
        return np.maximum(-values[0], values[1])
    if kind == "Always":
        return np.minimum.accumulate(values[0][::-1])[::-1]
    if kind == "Eventually":
        return np.maximum.accumulate(values[0][::-1])[::-1]
    if kind in ("TimedAlways", "TimedEventually"):
        if node.begin_unit or node.end_unit:
            raise _NotVectorised(f"{kind} with units")
        x = values[0]
        first, last = (int(round(float(bound) / period)) for bound in (node.begin, node.end))
        fill, reduce = (np.inf, np.min) if kind == "TimedAlways" else (-np.inf, np.max)
        padded = np.concatenate([x, np.full(last + 1, fill)])
        windows = np.lib.stride_tricks.sliding_window_view(padded[first:], last - first + 1)
        return reduce(windows[: x.size], axis=1)
    raise _NotVectorised(kind)


_UNARY = {"Abs", "Neg", "Not", "Always", "Eventually", "TimedAlways", "TimedEventually"}
_ARITHMETIC = {
    "Abs": np.abs,
    "Addition": np.add,
    "Subtraction": np.subtract,
    "Multiplication": np.multiply,
    "Division": np.divide,
}


def evaluate_run_folder(spec: Spec, run_dir: str | Path) -> dict[str, Any]:
    """:func:`evaluate_spec` on a run folder's ``results.nc`` (the transient from its system file).

    Raises
    ------
    ConfigError
        If the folder has no readable ``results.nc`` or lacks a signal the spec reads.
    """

    import netCDF4

    path = Path(run_dir) / "results.nc" if Path(run_dir).is_dir() else Path(run_dir)
    if not path.is_file():
        raise ConfigError(
            f"{run_dir}: no results.nc; expected a run folder of `plumecosim run` or a results.nc"
        )
    from plumecosim.runtime.results import signals_from_netcdf

    names = spec.names_used()
    signals = signals_from_netcdf(path, names)
    wanted = {n.partition("[")[0] for n in names}
    parameters: dict[str, float] = {}
    with netCDF4.Dataset(path) as nc:
        for variable in nc.variables.values():
            if "time" in variable.dimensions or getattr(variable, "fmi_name", None) not in wanted:
                continue
            values = np.ravel(np.ma.filled(variable[:].astype("f8"), np.nan))
            if values.size == 1:
                parameters[variable.fmi_name] = float(values[0])
            else:
                parameters.update({f"{variable.fmi_name}[{i + 1}]": float(v) for i, v in enumerate(values)})
        system_text = getattr(nc, "system_file", "")
    settings = recorded_settings(system_text)
    time = signals.pop("time")
    return evaluate_spec(spec, time, signals, parameters, float(settings.get("transient", 0.0)))


def format_evaluation(spec: Spec, evaluation: dict[str, Any]) -> str:
    """Each requirement's robustness as a table for the terminal."""
    rows = [
        f"spec {spec.name}: {'HOLDS' if evaluation['holds'] else 'VIOLATED'} "
        f"(robustness {evaluation['robustness']:.4g}; lock at "
        + (f"{evaluation['lock_s']:.4g} s)" if evaluation["lock_s"] is not None else "never)")
    ]
    for requirement in spec.requirements:
        entry = evaluation["requirements"][requirement.name]
        start = f"from {entry['from_s']:.4g} s" if entry["from_s"] is not None else "never started"
        verdict = "holds" if entry["holds"] else "VIOLATED"
        rows.append(
            f"  {requirement.name:<28s} {entry['robustness']:>10.4g} {requirement.unit:<6s} {verdict:<9s} "
            f"{start}: {requirement.formula}"
        )
    return "\n".join(rows)
