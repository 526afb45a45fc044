"""Typed configuration tables: a schema of fields, checked with one-line errors that say where.

A schema is a mapping ``key -> Field``; :func:`check_table` turns a TOML table into a dict of typed
values (defaults filled in) or raises :class:`ConfigError` with one line
``file:line: section.key: what was wrong; expected ...`` and, for an unknown key, the closest known
one ("did you mean"). Every run-level file is built on it: the system file's ``[experiment]``,
``[record]`` and component tables (:mod:`plumecosim.runtime.system`), a scenario's ``[scenario]``
(:mod:`plumecosim.mission.scenario`), the study file (:mod:`plumecosim.studies.study_file`), the
verify config (:mod:`plumecosim.verify.config`), the spec and space files
(:mod:`plumecosim.mission.spec`, :mod:`plumecosim.studies.space`).

An :class:`Override` is one typed change of a loaded system (``key``, a typed ``value``, where it
came from): the command line parses each ``--set KEY=VALUE`` once (:meth:`Override.parse`), and
code that changes a system builds them with their values (a path stays a string whatever it holds,
a seed stays an int); :meth:`Override.to_json` / :meth:`Override.from_json` carry them across a
process boundary.

No schema library is used, on purpose: ``tomllib`` gives neither positions nor a way to keep them,
which is what a validation library (pydantic, cerberus, jsonschema) would need to name a line, and
its messages would have to be rewritten into ours anyway; finding the key's line in the text
(:func:`line_of`) and :mod:`difflib` for the suggestion take a few lines, and the package keeps no
dependency for it.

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

    ``kind`` is ``int``, ``float`` (an int is accepted), ``str``, ``bool``, ``list`` (a tuple is
    accepted), ``dict`` or ``object`` (any value: one its own code checks); ``items`` the type of a
    list's elements; ``low``/``high`` an inclusive range of a number (or of each number of a list);
    ``choices`` the allowed values (of each element, for a list); ``check`` a last test with its
    text; ``unit`` and ``example`` complete the expected value's words.
    """

    kind: type
    doc: str
    default: Any = REQUIRED
    low: float | None = None
    high: float | None = None
    choices: tuple | None = None
    items: type | None = None
    check: tuple[Callable[[Any], bool], str] | None = None
    unit: str = ""
    example: str = ""

    def expected(self) -> str:
        """The allowed values in words."""
        names = {int: "an integer", float: "a number", str: "a string", bool: "true or false"}
        names |= {list: "a list", dict: "a table", object: "a value"}
        text = "a finite number" if self.kind is float else names[self.kind]
        if self.items is not None:
            text += f" of {names[self.items].split(' ', 1)[1]}s"
        if self.choices is not None:
            some = ", ".join(repr(c) for c in self.choices)
            text = f"{text}, each one of {some}" if self.kind is list else f"one of {some}"
        if self.low is not None and self.high is not None:
            text += f" in [{self.low:g}, {self.high:g}]"
        elif self.low is not None:
            text += f" >= {self.low:g}"
        elif self.high is not None:
            text += f" <= {self.high:g}"
        if self.unit:
            text += f" in {self.unit}"
        if self.check is not None:
            text += f" ({self.check[1]})"
        if self.example:
            text += f", e.g. {self.example}"
        return text


def _is(kind: type, value: Any) -> bool:
    if kind is float:
        return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if kind is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if kind is list:
        return isinstance(value, list | tuple)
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
    elif field.kind is list:
        value = list(value)
    elif field.kind in (int, float):
        numbers = [value]
        value = float(value) if field.kind is float else value
    if any(
        (field.low is not None and n < field.low) or (field.high is not None and n > field.high)
        for n in numbers
    ):
        raise bad
    if field.choices is not None and field.kind is list:
        for item in value:
            if item not in field.choices:
                words = [c for c in field.choices if isinstance(c, str)]
                hint = did_you_mean(item, words) if isinstance(item, str) else ""
                raise ConfigError(f"{where}: {item!r} is not allowed; {hint}expected {field.expected()}")
    elif field.choices is not None and value not in field.choices:
        if isinstance(value, str):
            words = [c for c in field.choices if isinstance(c, str)]
            raise ConfigError(
                f"{where}: {value!r} is not allowed; {did_you_mean(value, words)}expected {field.expected()}"
            )
        raise bad
    if field.check is not None and not field.check[0](value):
        raise bad
    return value


def did_you_mean(name: str, known: list[str] | tuple[str, ...] | set[str]) -> str:
    """``"did you mean 'x'? "`` for the closest of ``known``, or ``""``."""
    close = difflib.get_close_matches(name, sorted(known), n=1, cutoff=0.6)
    return f"did you mean {close[0]!r}? " if close else ""


#: The value of an :class:`Override` that removes its key (``--set KEY=``)
REMOVE = None


@dataclass(frozen=True)
class Override:
    r"""One typed change of a loaded system (:func:`plumecosim.runtime.system.apply_overrides`).

    ``key`` is ``comp.variable``, ``experiment.<key>``, ``record.<key>``, ``scenario.<key>`` or a
    component's name (``value``: the name of one of its ``[variants]``); ``value`` is the typed
    value (:data:`REMOVE`, None, removes the key); ``source`` says where it came from (``"--set"``
    for the command line, else e.g. ``"seed 7"``, ``"study.toml: [study] overrides"``); ``text``
    is how it is written (``KEY=VALUE``, made from the value when not given): what the run's
    recorded system text and the study's manifest show.

    >>> Override.parse("a.T=0.5")
    Override(key='a.T', value=0.5, source='--set', text='a.T=0.5')
    >>> Override("plume.snapshot_file", 'x="y".bin').text
    'plume.snapshot_file="x=\\"y\\".bin"'
    >>> Override.parse(Override("s.seed", 7).text).value
    7
    """

    key: str
    value: Any
    source: str = "--set"
    text: str = ""

    def __post_init__(self):
        if not self.text:
            shown = "" if self.value is REMOVE else _inline(self.value)
            object.__setattr__(self, "text", f"{self.key}={shown}")

    @classmethod
    def parse(cls, text: str, source: str = "--set") -> Override:
        """``KEY=VALUE`` as typed on a command line: the value read as a TOML value (``0.5``,
        ``true``, ``"text"``, ``[1, 2]``), a bare word as a string, nothing as :data:`REMOVE`.

        Raises
        ------
        ConfigError
            If there is no ``=``.
        """
        key, eq, raw = text.partition("=")
        if not eq:
            raise ConfigError(f"{source} {text}: no '=' in it; expected KEY=VALUE")
        raw = raw.strip()
        if not raw:
            return cls(key.strip(), REMOVE, source, text)
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw
        return cls(key.strip(), value, source, text)

    @property
    def removes(self) -> bool:
        """True if it removes its key (back to the default)."""
        return self.value is REMOVE

    @property
    def where(self) -> str:
        """How an error names it: ``--set KEY=VALUE`` (and where it came from, when not the command line)."""
        return f"--set {self.text}" + ("" if self.source == "--set" else f" (from {self.source})")

    def to_json(self) -> dict[str, Any]:
        """A JSON-able form that keeps the value's type (:meth:`from_json` reads it back)."""
        return {"key": self.key, "value": self.value, "source": self.source, "text": self.text}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Override:
        """The override of :meth:`to_json`."""
        return cls(data["key"], data["value"], data.get("source", "--set"), data.get("text", ""))


def as_overrides(items: Any, source: str = "--set") -> list[Override]:
    """``items`` (overrides, ``KEY=VALUE`` strings, or :meth:`Override.to_json` tables) as overrides."""
    out = []
    for item in items:
        if isinstance(item, Override):
            out.append(item)
        elif isinstance(item, Mapping):
            out.append(Override.from_json(item))
        else:
            out.append(Override.parse(str(item), source))
    return out


def check_table(
    path: str | Path,
    section: str,
    table: Any,
    schema: Mapping[str, Field],
    text: str | None = None,
) -> dict[str, Any]:
    """The table's values checked against ``schema``, with the defaults of the keys it leaves out.

    ``text`` (the file's text) lets the error name the line of the key (in the table ``[section]``
    when the text has that header; ``section`` empty: the top level, named by the key alone).

    Raises
    ------
    ConfigError
        For a table that is not one, an unknown key, a missing required key or a bad value.
    """
    if not isinstance(table, dict):
        raise ConfigError(f"{path}: {section}: expected a table, got {table!r}")
    values: dict[str, Any] = {}
    for key, value in table.items():
        where = f"{_at(path, text, key, section)}: {section + '.' if section else ''}{key}"
        if key not in schema:
            raise ConfigError(
                f"{where}: unknown key; {did_you_mean(key, schema)}expected one of {', '.join(schema)}"
            )
        values[key] = check_value(where, schema[key], value)
    for key, field in schema.items():
        if key not in values:
            if field.default is REQUIRED:
                raise ConfigError(
                    f"{_at(path, text, None, section)}: {section + '.' if section else ''}{key}: missing; "
                    f"expected {field.expected()} ({field.doc})"
                )
            values[key] = field.default
    return values


def line_of(text: str | None, key: str | None, table: str | None = None) -> int | None:
    r"""The 1-based line where ``key`` is first assigned in a TOML text, or None.

    With ``table`` (``"experiment"``, ``"components.a"``; ``""`` the top level) the key is looked
    for in that table's part of the text (from its ``[table]`` header to the next header; in the
    whole text when there is no such header); ``key`` None: the header's own line.

    >>> line_of("a = 1\n[t]\nb = 2\n[u]\nb = 3\n", "b", "u")
    5
    """
    if not text:
        return None
    start, end, header = 0, len(text), None
    if table:
        name = r"\s*\.\s*".join(re.escape(part) for part in table.split("."))
        header = re.search(rf"^[ \t]*\[[ \t]*{name}[ \t]*\]", text, re.MULTILINE)
    if header is not None or table == "":
        following = re.compile(r"^[ \t]*\[", re.MULTILINE).search(text, header.end() if header else 0)
        start, end = (header.start() if header else 0), (following.start() if following else len(text))
    if key is None:
        return text.count("\n", 0, header.start()) + 1 if header else None
    pattern = re.compile(rf'^[ \t]*(?:"{re.escape(key)}"|{re.escape(key)})[ \t]*=', re.MULTILINE)
    match = pattern.search(text, start, end)
    return text.count("\n", 0, match.start()) + 1 if match else None


def _at(path: str | Path, text: str | None, key: str | None, table: str | None = None) -> str:
    line = line_of(text, key, table)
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
