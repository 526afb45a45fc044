"""JSON that is JSON: non-finite numbers written as ``null``, with a flag saying which and why.

``json.dumps`` writes ``NaN`` and ``Infinity``, which JSON does not allow (``jq``, browsers and most
JSON libraries refuse the file). :func:`dumps` writes ``null`` instead and lists each such value's
key path and original value under the top-level key ``"non_finite"``; :func:`loads` reads such a
file back with the values restored.

Examples
--------
>>> print(dumps({"error_ppb": float("nan"), "runs": [1.0, float("inf")]}))
{"error_ppb": null, "runs": [1.0, null], "non_finite": {"error_ppb": "nan", "runs[1]": "inf"}}
"""

from __future__ import annotations

import json
import math
import re
from typing import Any

NON_FINITE_KEY = "non_finite"


def _clean(value: Any, path: str, found: dict[str, str]) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        found[path or "."] = repr(value)
        return None
    if isinstance(value, dict):
        return {k: _clean(v, f"{path}.{k}" if path else str(k), found) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v, f"{path}[{i}]", found) for i, v in enumerate(value)]
    if hasattr(value, "item") and callable(value.item) and getattr(value, "ndim", 1) == 0:
        return _clean(value.item(), path, found)  # a numpy scalar
    return value


def dumps(data: Any, **kwargs: Any) -> str:
    """``json.dumps(data, **kwargs)`` with non-finite floats as ``null`` flagged under ``non_finite``."""
    found: dict[str, str] = {}
    clean = _clean(data, "", found)
    if found:
        if isinstance(clean, dict):
            clean = {**clean, NON_FINITE_KEY: found}
        else:
            clean = {"value": clean, NON_FINITE_KEY: found}
    return json.dumps(clean, allow_nan=False, **kwargs)


_PATH_PART = re.compile(r"\[(\d+)\]|\.?([^.\[\]]+)")


def loads(text: str) -> Any:
    """Parse JSON written by :func:`dumps`: each flagged ``null`` gets its non-finite value back
    (and the ``non_finite`` key goes); other JSON is returned as ``json.loads`` reads it.

    Examples
    --------
    >>> loads(dumps({"error_ppb": float("nan"), "runs": [1.0, float("inf")]}))
    {'error_ppb': nan, 'runs': [1.0, inf]}
    """
    data = json.loads(text)
    if not (isinstance(data, dict) and isinstance(data.get(NON_FINITE_KEY), dict)):
        return data
    found = data.pop(NON_FINITE_KEY)
    if set(data) == {"value"} and all(path == "." or path.startswith("[") for path in found):
        data = data["value"]  # dumps wrapped a value that is not a dict
    for path, value in found.items():
        if path == ".":
            return float(value)
        parts = [int(index) if index else key for index, key in _PATH_PART.findall(path)]
        holder = data
        for part in parts[:-1]:
            holder = holder[part]
        holder[parts[-1]] = float(value)
    return data
