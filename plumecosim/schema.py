"""Typed configuration tables: a schema of fields, checked with one-line errors that say where.

A schema is a mapping ``key -> Field``; :func:`check_table` turns a TOML table into a dict of typed
values (defaults filled in) or raises :class:`ConfigError` with one line
``file:line: section.key: what was wrong; expected ...`` and, for an unknown key, the closest known
one ("did you mean"). The spec and space files are built on it (:mod:`plumecosim.mission.spec`,
:mod:`plumecosim.studies.space`).

No schema library is used: ``tomllib`` gives neither positions nor a way to keep them, which is
what a validation library would need to name a line; finding the key's line in the text
(:func:`line_of`) and :mod:`difflib` for the suggestion take a few lines.

>>> schema = {"n": Field(int, "runs", low=1), "name": Field(str, "a name", default="x")}
>>> check_table("f.toml", "study", {"n": 3}, schema)
{'n': 3, 'name': 'x'}
>>> check_table("f.toml", "study", {"nn": 3}, schema)
Traceback (most recent call last):
...
plumecosim.schema.ConfigError: f.toml: study.nn: unknown key; did you mean 'n'? expected one of n, name
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from plumecosim.errors import PlumecosimError

REQUIRED = object()


class ConfigError(PlumecosimError, ValueError):
    """A configuration file or value that cannot be used; the message names the file, the key and
    what was expected."""


@dataclass(frozen=True)
class Field:
    """One key of a table: its type, what it means, its default and the values allowed.

    ``kind`` is ``int``, ``float`` (an int is accepted), ``str``, ``bool``, ``list`` or ``dict``;
    ``items`` the type of a list's elements; ``low``/``high`` an inclusive range of a number (or of
    each number of a list); ``choices`` the allowed values; ``check`` a last test with its text.
    """

    kind: type
    doc: str
    default: Any = REQUIRED
    low: float | None = None
    high: float | None = None
    choices: tuple | None = None
    items: type | None = None
    check: tuple[Callable[[Any], bool], str] | None = None

    def expected(self) -> str:
        """The allowed values in words."""
        names = {int: "an integer", float: "a number", str: "a string", bool: "true or false"}
        names |= {list: "a list", dict: "a table"}
        text = names[self.kind]
        if self.items is not None:
            text += f" of {names[self.items].split(' ', 1)[1]}s"
        if self.choices is not None:
            text = "one of " + ", ".join(repr(c) for c in self.choices)
        if self.low is not None and self.high is not None:
            text += f" in [{self.low:g}, {self.high:g}]"
        elif self.low is not None:
            text += f" >= {self.low:g}"
        elif self.high is not None:
            text += f" <= {self.high:g}"
        if self.check is not None:
            text += f" ({self.check[1]})"
        return text


def _is(kind: type, value: Any) -> bool:
    if kind is float:
        return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if kind is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, kind)


def check_value(where: str, field: Field, value: Any) -> Any:
    """``value`` checked against ``field`` (an int given for a float becomes a float).

    Raises
    ------
    ConfigError
        ``where: <value> is not allowed; expected ...``.
    """
    bad = ConfigError(f"{where}: {value!r} is not allowed; expected {field.expected()}")
    if not _is(field.kind, value):
        raise bad
    numbers = []
    if field.kind is list and field.items is not None:
        if not all(_is(field.items, item) for item in value):
            raise bad
        numbers = [v for v in value if field.items in (int, float)]
        value = [float(v) if field.items is float else v for v in value]
    elif field.kind in (int, float):
        numbers = [value]
        value = float(value) if field.kind is float else value
    if any(
        (field.low is not None and n < field.low) or (field.high is not None and n > field.high)
        for n in numbers
    ):
        raise bad
    if field.choices is not None and value not in field.choices:
        raise bad
    if field.check is not None and not field.check[0](value):
        raise bad
    return value


def did_you_mean(name: str, known: list[str] | tuple[str, ...] | set[str]) -> str:
    """``"did you mean 'x'? "`` for the closest of ``known``, or ``""``."""
    close = difflib.get_close_matches(name, sorted(known), n=1, cutoff=0.6)
    return f"did you mean {close[0]!r}? " if close else ""


def check_table(
    path: str | Path,
    section: str,
    table: Any,
    schema: Mapping[str, Field],
    text: str | None = None,
) -> dict[str, Any]:
    """The table's values checked against ``schema``, with the defaults of the keys it leaves out.

    ``text`` (the file's text) lets the error name the line of the key.

    Raises
    ------
    ConfigError
        For a table that is not one, an unknown key, a missing required key or a bad value.
    """
    if not isinstance(table, dict):
        raise ConfigError(f"{path}: {section}: expected a table, got {table!r}")
    values: dict[str, Any] = {}
    for key, value in table.items():
        where = f"{_at(path, text, key)}: {section}.{key}"
        if key not in schema:
            raise ConfigError(
                f"{where}: unknown key; {did_you_mean(key, schema)}expected one of {', '.join(schema)}"
            )
        values[key] = check_value(where, schema[key], value)
    for key, field in schema.items():
        if key not in values:
            if field.default is REQUIRED:
                raise ConfigError(
                    f"{path}: {section}.{key}: missing; expected {field.expected()} ({field.doc})"
                )
            values[key] = field.default
    return values


def line_of(text: str | None, key: str) -> int | None:
    """The 1-based line where ``key`` is first assigned in a TOML text, or None."""
    if not text:
        return None
    pattern = re.compile(rf'^\s*(?:"{re.escape(key)}"|{re.escape(key)})\s*=', re.MULTILINE)
    match = pattern.search(text)
    return text.count("\n", 0, match.start()) + 1 if match else None


def _at(path: str | Path, text: str | None, key: str) -> str:
    line = line_of(text, key)
    return f"{path}:{line}" if line else str(path)


def read_toml(path: str | Path, what: str) -> tuple[str, dict[str, Any]]:
    """A TOML file's text and data.

    Raises
    ------
    ConfigError
        If the file cannot be read or is not TOML (naming the file and what it should be).
    """
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as error:
        reason = getattr(error, "strerror", None) or str(error)
        raise ConfigError(f"{path}: cannot read it ({reason}); expected {what} (TOML)") from None
    return text, parse_toml(path, text, what)


def parse_toml(path: str | Path, text: str, what: str) -> dict[str, Any]:
    """The data of a TOML text read from ``path``.

    Raises
    ------
    ConfigError
        If it is not TOML.
    """
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{path}: not valid TOML ({error}); expected {what}") from None


def dump_toml(data: dict[str, Any], prefix: str = "") -> str:
    r"""TOML text of ``data`` (tables of strings, booleans, numbers, lists and tables), as
    :mod:`tomllib` reads it back: each table's values, then its sub-tables under their full names.

    >>> dump_toml({"a": 1, "t": {"x": 0.5, "p": {"y": [1, 2]}}, "e": [{"k": True}]})
    'a = 1\n\n[t]\nx = 0.5\n\n[t.p]\ny = [1, 2]\n\n[[e]]\nk = true\n'
    """
    lines, tables = [], []
    for key, value in data.items():
        is_array = isinstance(value, list) and value and all(isinstance(v, dict) for v in value)
        if isinstance(value, dict) or is_array:
            tables.append((key, value))
        else:
            lines.append(f"{_key(key)} = {_inline(value)}\n")
    text = "".join(lines)
    for key, value in tables:
        name = f"{prefix}{_key(key)}"
        for item in value if isinstance(value, list) else [value]:
            header = f"[[{name}]]" if isinstance(value, list) else f"[{name}]"
            body = dump_toml(item, name + ".")
            if (
                isinstance(value, list)
                or not body.startswith("\n[")
                or any(not isinstance(v, dict) for v in item.values())
            ):
                text += f"\n{header}\n{body}"
            else:
                text += body  # a table of tables only: its sub-tables name it
    return text


def _key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else '"' + key.replace('"', '\\"') + '"'


def _inline(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return (
            repr(value)
            if math.isfinite(value)
            else ("nan" if math.isnan(value) else ("inf" if value > 0 else "-inf"))
        )
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_inline(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_inline(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"{value!r} has no TOML form")


#: The bundled files' kinds and the folders that hold them (in a checkout and in an installed package)
BUNDLED_FOLDERS = {"scenario": "scenarios", "study": "studies", "spec": "specs", "space": "spaces"}


def bundled(kind: str) -> dict[str, Path]:
    """The bundled files of a kind (``scenario``, ``study``, ``spec`` or ``space``) by name (the stem)."""
    from plumecosim.paths import DATA_DIR

    return {p.stem: p for p in sorted((DATA_DIR / BUNDLED_FOLDERS[kind]).glob("*.toml"))}


def file_or_bundled(given: str | Path, kind: str) -> Path:
    """``given`` if it is a file, else the bundled file it names: ``paper_case2``, ``paper_case2.toml``
    or ``scenarios/paper_case2.toml`` from any folder (where a folder of that name does not count).

    Raises
    ------
    ConfigError
        If it is neither, with the nearest bundled name.
    """
    path = Path(given)
    if path.is_file():
        return path
    files = bundled(kind)
    name = path.stem if path.suffix == ".toml" else path.name
    if path.parent in (Path("."), Path(BUNDLED_FOLDERS[kind])) and name in files:
        return files[name]  # also when a folder of that name is here (a run folder named like it)
    if path.exists():
        raise ConfigError(f"{given}: not a file; expected a {kind} file (TOML)")
    raise ConfigError(
        f"{given}: no such file, nor a bundled {kind} of that name; {did_you_mean(name, files)}"
        f"expected a {kind} file (TOML) or one of {', '.join(files)} (`plumecosim list`)"
    )
