"""Declared parameter limits: one table per model, from which the FMU's check is generated.

A limit is written in a model's table (``limit = ...`` on a parameter row of ``model.toml``, or in
the rows a model's Python source generates, e.g. :data:`plumecosim.physics.controller.PARAMETER_LIMITS`)
as one of

- ``"finite"``, ``"positive"`` (> 0) or ``"nonnegative"`` (>= 0), each also finite;
- a table of bounds ``{min = a, max = b, above = a, below = b}`` (``min``/``max`` inclusive,
  ``above``/``below`` exclusive; any subset), also finite;
- for an Integer, ``{values = [v, ...]}`` or ``{values = [[v, "meaning"], ...]}``: the allowed values.

A Real parameter without a limit must be finite. :func:`c_check` writes the C test that the glue runs
in Initialization Mode before the model initializes (``variables.c``, generated), :func:`violation`
the same test in Python (``verify``), so both read the one table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from plumecosim.errors import PlumecosimError

_SHORTHANDS = {"finite": {}, "positive": {"above": 0.0}, "nonnegative": {"min": 0.0}}
_SAID = {"finite": "finite", "positive": "finite and positive", "nonnegative": "finite and non-negative"}
_BOUNDS = ("min", "max", "above", "below")


class LimitError(PlumecosimError, ValueError):
    """A limit that is not one of the forms of :mod:`plumecosim.toolchain.limits`."""


@dataclass(frozen=True)
class Limit:
    """The values a parameter may take (see the module docstring)."""

    min: float | None = None
    max: float | None = None
    above: float | None = None
    below: float | None = None
    values: tuple[tuple[int, str], ...] = ()  # an Integer's allowed values and their meanings
    shorthand: str = ""  # "finite", "positive" or "nonnegative" when written so

    @property
    def expected(self) -> str:
        """What the parameter must be, as the error messages say it.

        Examples
        --------
        >>> parse_limit("positive").expected
        'finite and positive'
        >>> parse_limit({"min": 0, "below": 5}).expected
        'finite and in [0, 5)'
        >>> parse_limit({"values": [[0, "open"], [1, "closed"]]}).expected
        'one of 0 (open), 1 (closed)'
        """
        if self.values:
            return "one of " + ", ".join(f"{v} ({m})" if m else f"{v}" for v, m in self.values)
        if self.shorthand:
            return {
                "finite": "finite",
                "positive": "finite and positive",
                "nonnegative": "finite and non-negative",
            }[self.shorthand]
        low = (
            f"[{self.min:g}" if self.min is not None else f"({self.above:g}" if self.above is not None else ""
        )
        high = (
            f"{self.max:g}]" if self.max is not None else f"{self.below:g})" if self.below is not None else ""
        )
        if low and high:
            return f"finite and in {low}, {high}"
        if low:
            return f"finite and {'>=' if self.min is not None else '>'} {low[1:]}"
        if high:
            return f"finite and {'<=' if self.max is not None else '<'} {high[:-1]}"
        return "finite"

    def allows(self, value: float) -> bool:
        """Whether ``value`` is within the limit.

        Examples
        --------
        >>> parse_limit("positive").allows(0.0), parse_limit("finite").allows(float("nan"))
        (False, False)
        """
        if self.values:
            return value in [v for v, _ in self.values]
        return (
            math.isfinite(value)
            and (self.min is None or value >= self.min)
            and (self.max is None or value <= self.max)
            and (self.above is None or value > self.above)
            and (self.below is None or value < self.below)
        )


def parse_limit(written: Any, where: str = "limit") -> Limit:
    """The :class:`Limit` of a limit as written in a table; :class:`LimitError` naming ``where``."""
    if isinstance(written, str):
        if written not in _SHORTHANDS:
            raise LimitError(
                f"{where}: {written!r} is not a limit; expected one of {sorted(_SHORTHANDS)} or a table"
            )
        return Limit(**_SHORTHANDS[written], shorthand=written)
    if isinstance(written, tuple) and all(isinstance(pair, tuple) for pair in written):
        written = {"values": written}  # the Python form: ((value, meaning), ...)
    if not isinstance(written, dict) or not written or set(written) - {*_BOUNDS, "values"}:
        raise LimitError(f"{where}: {written!r} is not a limit; expected keys among {[*_BOUNDS, 'values']}")
    if "values" in written:
        pairs = []
        for item in written["values"]:
            value, meaning = (item[0], item[1]) if isinstance(item, list | tuple) else (item, "")
            if isinstance(value, bool) or not isinstance(value, int) or not isinstance(meaning, str):
                raise LimitError(f"{where}.values: {item!r}; expected an integer or [integer, meaning]")
            pairs.append((value, meaning))
        if len(written) > 1 or not pairs:
            raise LimitError(f"{where}: 'values' is a non-empty list and goes alone")
        return Limit(values=tuple(pairs))
    bounds = {}
    for key in _BOUNDS:
        if key in written:
            value = written[key]
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise LimitError(f"{where}.{key}: {value!r}; expected a finite number")
            bounds[key] = float(value)
    if ("min" in bounds and "above" in bounds) or ("max" in bounds and "below" in bounds):
        raise LimitError(f"{where}: give min or above, max or below, not both")
    return Limit(**bounds)


def c_check(name: str, c_value: str, limit: Limit, integer: bool = False) -> list[str]:
    """C lines that log ``parameter <name> = <value> must be <expected>`` and return MODEL_ERROR when
    ``c_value`` breaks ``limit``."""
    if limit.values:
        test = " || ".join(f"{c_value} == {v}" for v, _ in limit.values)
    else:
        parts = [f"isfinite({c_value})"] if not integer else []
        for key, op in (("min", ">="), ("max", "<="), ("above", ">"), ("below", "<")):
            bound = getattr(limit, key)
            if bound is not None:
                parts.append(f"{c_value} {op} {bound!r}")
        test = " && ".join(parts) or "1"
    fmt = "%d" if integer else "%g"
    expected = limit.expected.removeprefix("finite and ") if integer else limit.expected
    return [
        f"    if (!({test})) {{",
        f'        model_log(m, MODEL_ERROR, "parameter {name} = {fmt} must be {expected}", {c_value});',
        "        return MODEL_ERROR;",
        "    }",
    ]


def violation(name: str, value: float, limit: Limit) -> str:
    """``""`` if ``value`` is within ``limit``, else the message the FMU would log.

    Examples
    --------
    >>> violation("k1", float("nan"), parse_limit("positive"))
    'parameter k1 = nan must be finite and positive'
    """
    return "" if limit.allows(value) else f"parameter {name} = {value:g} must be {limit.expected}"
