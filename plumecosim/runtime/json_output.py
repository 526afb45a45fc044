"""JSON that is JSON: non-finite numbers written as ``null``, with a flag saying which and why.

``json.dumps`` writes ``NaN`` and ``Infinity``, which JSON does not allow (``jq``, browsers and most
JSON libraries refuse the file). :func:`dumps` writes ``null`` instead and lists each such value's
key path and original value under the top-level key ``"non_finite"``.

Examples
--------
>>> print(dumps({"error_ppb": float("nan"), "runs": [1.0, float("inf")]}))
{"error_ppb": null, "runs": [1.0, null], "non_finite": {"error_ppb": "nan", "runs[1]": "inf"}}
"""

from __future__ import annotations

import json
import math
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
