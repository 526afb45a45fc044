"""Generated blocks of a markdown file: the one copy of the code that finds, replaces and checks them.

A block lies between a start marker and an end marker (HTML comments, invisible in the rendered
page) and is written by a script that measures its figures (``scripts/interop_table.py``,
``scripts/readme_tables.py``). A check reads the figures of each line (the numbers with a decimal
point) and fails when one differs from a new measurement by more than the block's stated noise, or
when the rest of the line (its words and integers) differs at all.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

#: a figure of a block: a number with a decimal point (integers are text: "Case 1", "20 s")
FIGURE = re.compile(r"\d+\.\d+")


def committed(text: str, start: str, end: str) -> str:
    """The block in ``text`` from ``start`` to ``end``, markers included; raises ValueError without one."""
    first = text.index(start)
    return text[first : text.index(end, first) + len(end)]


def replace(text: str, start: str, end: str, block: str) -> str:
    """``text`` with its block replaced by ``block`` (markers included), or ``block`` appended at
    the end when ``text`` has none."""
    if start in text:
        return text.replace(committed(text, start, end), block)
    return text.rstrip("\n") + "\n\n" + block + "\n"


def last_digit(figure: str) -> float:
    """One unit of the last printed digit of ``figure`` ("0.47" -> 0.01): what a run's figure may move
    when its rounding falls the other way on another machine."""
    return 10.0 ** -len(figure.partition(".")[2])


def differences(old: str, new: str, noise: float | Callable[[str], float]) -> list[str]:
    """The lines of two blocks whose figures differ by more than ``noise`` (a number, or a function of
    the committed figure's text, e.g. :func:`last_digit`) or whose other text differs."""
    tolerance = noise if callable(noise) else (lambda _figure: noise)
    out = []
    old_lines, new_lines = old.splitlines(), new.splitlines()
    if len(old_lines) != len(new_lines):
        return [f"{len(old_lines)} lines committed, {len(new_lines)} measured"]
    for a, b in zip(old_lines, new_lines, strict=True):
        xs, ys = FIGURE.findall(a), FIGURE.findall(b)
        if (
            FIGURE.sub("#", a) != FIGURE.sub("#", b)
            or len(xs) != len(ys)
            or any(abs(float(x) - float(y)) > tolerance(x) + 1e-12 for x, y in zip(xs, ys, strict=True))
        ):
            out.append(f"committed: {a}\n measured: {b}")
    return out


def write_or_check(
    path: Path, blocks: list[tuple[str, str, str]], noise: float | Callable[[str], float], check: bool
) -> int:
    """Rewrite each ``(start, end, block)`` of ``blocks`` in ``path``, or with ``check`` only compare
    them with the committed ones and print what differs. Returns the exit status (1: stale)."""
    text = path.read_text()
    if check:
        stale = []
        for start, end, block in blocks:
            try:
                stale += differences(committed(text, start, end), block, noise)
            except ValueError:
                stale.append(f"{path.name} has no block {start}")
        print("\n".join(stale) or f"{path.name}: every generated block as measured")
        return 1 if stale else 0
    for start, end, block in blocks:
        text = replace(text, start, end, block)
    path.write_text(text)
    return 0
