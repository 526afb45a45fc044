"""netCDF classic (64-bit offset) files written without the netCDF library: created in one write,
records appended in one write per block then the record count, attributes added at the end.

The netCDF library, driven from Python, rewrites the header after every variable and attribute it
defines in a classic file (netCDF4-python leaves define mode after each): 0.24 s for the few
hundred variables of a Case 1 ``results.nc``. In the classic format a record holds every record
variable's values at one time, one after the other, and the library is handed a block variable by
variable, each a strided write. :class:`ClassicFile` writes the header and the fixed-size
variables at once, and lays each block out as the file stores it (a numpy structured array) to
write it at once, then the record count: a process killed between the two writes leaves the file
with the records counted before. The header is followed by room for the attributes added at the
end of a run (its status), so that they rarely move the records. The format is that of the
netCDF classic specification (docs.unidata.ucar.edu/netcdf-c, "The NetCDF File Format"); the
files are read by the netCDF library (tests/test_results.py).
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

_MAGIC = b"CDF\x02"  # 64-bit offset
_NUMRECS = 4  # offset of the big-endian 32-bit record count
_NC_DIMENSION, _NC_VARIABLE, _NC_ATTRIBUTE = 10, 11, 12
_NC_CHAR, _NC_INT, _NC_DOUBLE = 2, 4, 6
_TYPES = {"i4": _NC_INT, "f8": _NC_DOUBLE}
#: bytes left free after the header, for the attributes :meth:`ClassicFile.finish` adds
HEADER_ROOM = 4096


@dataclass(frozen=True, eq=False)  # compared by identity
class Variable:
    """A variable of a file to create: its name, dimensions, numpy type (``"f8"`` or ``"i4"``),
    attributes and, for a fixed-size variable, its values (a record variable's are appended)."""

    name: str
    dimensions: tuple[str, ...]
    kind: str
    attributes: dict[str, Any] = field(default_factory=dict)
    values: np.ndarray | float | None = None


class ClassicFile:
    """A 64-bit offset file at ``path`` with no records yet: ``dimensions`` (size None: the record
    dimension), global ``attributes`` (strings, numbers, lists of integers), the ``variables`` and
    the fixed-size ones' values.

    Raises
    ------
    ValueError
        If an attribute is neither a string nor a number, or a fixed variable's values do not fit
        its dimensions.
    """

    def __init__(
        self, path: str | Path, dimensions: dict[str, int | None], attributes: dict, variables: list[Variable]
    ):
        self.path, self.dimensions, self.attributes = Path(path), dimensions, dict(attributes)
        self.variables, self.count = variables, 0
        self.record = [v for v in variables if v.dimensions and dimensions[v.dimensions[0]] is None]
        record = set(map(id, self.record))
        self.fixed = [v for v in variables if id(v) not in record]
        #: each variable's shape (a record variable's: of one record) and its size in bytes, by id
        self._shapes = {
            id(v): tuple(dimensions[d] for d in (v.dimensions[1:] if id(v) in record else v.dimensions))
            for v in variables
        }
        self._sizes = {id(v): math.prod(self._shapes[id(v)]) * np.dtype(v.kind).itemsize for v in variables}
        self.record_size = sum(self._sizes[id(v)] for v in self.record)  # f8 and i4: 4-byte aligned
        self.dtype = np.dtype(
            {
                "names": [v.name for v in self.record],
                "formats": [
                    (_big(v.kind), self._shapes[id(v)]) if self._shapes[id(v)] else _big(v.kind)
                    for v in self.record
                ],
                "offsets": list(
                    itertools.accumulate((self._sizes[id(v)] for v in self.record[:-1]), initial=0)
                ),
                "itemsize": self.record_size,
            }
        )
        self._entries = self._variable_entries()
        data = b"".join(_fixed_values(v, self._shapes[id(v)]) for v in self.fixed)
        self.data_start = 0
        self.data_start = len(self._header()) + HEADER_ROOM  # the fixed variables' values, then the records
        self.begin = self.data_start + len(data)  # of the records
        with open(self.path, "wb") as file:
            file.write(self._header().ljust(self.data_start, b"\0") + data)

    def append(self, start: int, columns: dict[str, np.ndarray]) -> None:
        """Write records ``start, start + 1, ...`` of every record variable (``columns``: name ->
        values of shape ``(n, *shape)``), then the record count ``start + n``. A write that fails
        (a full disk) leaves the count as it was and cuts the file back to the records it counts."""
        n = len(next(iter(columns.values())))
        block = np.zeros(n, self.dtype)
        for name, values in columns.items():
            block[name] = values
        fd = os.open(self.path, os.O_WRONLY)
        try:
            try:
                _write_all(fd, block.tobytes(), self.begin + start * self.record_size)
            except OSError:  # a full disk: give back the room the records not counted took
                with contextlib.suppress(OSError):
                    os.ftruncate(fd, self.begin + self.count * self.record_size)
                raise
            self.count = max(self.count, start + n)
            _write_all(fd, self.count.to_bytes(4, "big"), _NUMRECS)
        finally:
            os.close(fd)

    def finish(self, attributes: dict) -> None:
        """Add (or replace) global attributes. The header is rewritten in place when it fits in the
        room left after it (:data:`HEADER_ROOM`); else the file is rewritten beside and renamed over
        the old one, so a process killed meanwhile leaves the old one."""
        self.attributes.update(attributes)
        header = self._header()
        if len(header) <= self.data_start:
            fd = os.open(self.path, os.O_WRONLY)
            try:
                _write_all(fd, header, 0)
            finally:
                os.close(fd)
            return
        data = self.path.read_bytes()[self.data_start : self.begin + self.count * self.record_size]
        moved = len(header) - self.data_start
        self.data_start, self.begin = self.data_start + moved, self.begin + moved
        partial = self.path.with_name(f".{self.path.name}.finishing")
        try:
            partial.write_bytes(self._header() + data)
            os.replace(partial, self.path)
        except OSError:
            partial.unlink(missing_ok=True)
            raise

    def _variable_entries(self) -> list[tuple[bytes, int]]:
        """Each variable's header entry but its offset, and its offset from :attr:`data_start`."""
        ids = {name: i for i, name in enumerate(self.dimensions)}
        offsets, position = {}, 0
        for v in [*self.fixed, *self.record]:
            offsets[v.name], position = position, position + self._sizes[id(v)]
        entries = []
        for v in self.variables:
            described = [
                _name(v.name),
                _integer(len(v.dimensions)),
                *(_integer(ids[d]) for d in v.dimensions),
            ]
            described += [_attributes(v.attributes), _integer(_TYPES[v.kind]), _integer(self._sizes[id(v)])]
            entries.append((b"".join(described), offsets[v.name]))
        return entries

    def _header(self) -> bytes:
        """The header with the current record count, attributes and offsets (its length does not
        depend on the offsets: 0 before :attr:`data_start` is known)."""
        parts = [_MAGIC, _integer(self.count), *_list(_NC_DIMENSION, len(self.dimensions))]
        parts += [_name(name) + _integer(size or 0) for name, size in self.dimensions.items()]
        parts += [_attributes(self.attributes), *_list(_NC_VARIABLE, len(self.variables))]
        parts += [entry + (self.data_start + at).to_bytes(8, "big") for entry, at in self._entries]
        return b"".join(parts)


def _write_all(fd: int, data: bytes, offset: int) -> None:
    """Write all of ``data`` at ``offset``: a write cut short (a disk that fills) is continued, so
    that its error (ENOSPC) is raised before the record count counts a record not all written."""
    view = memoryview(data)
    while view:
        written = os.pwrite(fd, view, offset)
        view, offset = view[written:], offset + written


def _integer(value: int) -> bytes:
    return value.to_bytes(4, "big", signed=True)


def _list(tag: int, count: int) -> list[bytes]:
    return [_integer(tag if count else 0), _integer(count)]  # ABSENT: two zeros


def _big(kind: str) -> np.dtype:
    """The big-endian numpy type of a variable's ``kind`` (``"f8"``, ``"i4"``)."""
    return np.dtype(kind).newbyteorder(">")


def _padded(data: bytes) -> bytes:
    return data + b"\0" * (-len(data) % 4)


def _name(text: str) -> bytes:
    encoded = text.encode()
    return _integer(len(encoded)) + _padded(encoded)


def _attributes(attributes: dict) -> bytes:
    parts = _list(_NC_ATTRIBUTE, len(attributes))
    for name, value in attributes.items():
        if isinstance(value, str):
            kind, encoded, count = _NC_CHAR, value.encode(), len(value.encode())
        elif isinstance(value, int) and not isinstance(value, bool) and -(2**31) <= value < 2**31:
            kind, encoded, count = _NC_INT, struct.pack(">i", value), 1
        elif isinstance(value, int | float) and not isinstance(value, bool):
            kind, encoded, count = _NC_DOUBLE, struct.pack(">d", value), 1
        elif isinstance(value, tuple | list) and value and all(type(x) is int for x in value):
            kind, encoded, count = _NC_INT, struct.pack(f">{len(value)}i", *value), len(value)
        else:
            raise ValueError(f"attribute {name}: {value!r}; expected a string, a number or integers")
        parts += [_name(name), _integer(kind), _integer(count), _padded(encoded)]
    return b"".join(parts)


def _fixed_values(v: Variable, shape: tuple[int, ...]) -> bytes:
    values = np.asarray(v.values, dtype=np.dtype(v.kind).newbyteorder(">"))
    if values.shape != shape:
        raise ValueError(f"variable {v.name}: values of shape {values.shape}; expected {shape}")
    return values.tobytes()
