"""netCDF classic (64-bit offset) files written without the netCDF library: created in one write,
records appended in one write per block, then the record count.

The netCDF library, driven from Python, rewrites the header after every variable and attribute it
defines in a classic file (netCDF4-python leaves define mode after each), 0.24 s for the few hundred
variables of a Case 1 ``results.nc``; :func:`create_classic` writes the header and the fixed-size
variables at once. In the classic format a record holds every record variable's values at one
time, one after the other; the library writes a block variable by variable, walking it once per
variable through a small page buffer. :class:`RecordAppender` lays the block out as the file stores
it (a numpy structured array at the offsets the header gives) and writes it at once, then rewrites
the record count in the header, so a process killed between the two writes leaves the file with
the records counted before. The format is that of the netCDF classic specification
(docs.unidata.ucar.edu/netcdf-c, "The NetCDF File Format"); the files are read, and finished
(attributes set at the end of a run), by the netCDF library.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

_MAGIC = b"CDF\x02"  # 64-bit offset
_NUMRECS = slice(4, 8)  # big-endian unsigned 32-bit record count
_NC_DIMENSION, _NC_VARIABLE, _NC_ATTRIBUTE = 10, 11, 12
_NC_CHAR, _NC_INT, _NC_DOUBLE = 2, 4, 6
_SIZES = {1: 1, 2: 1, 3: 2, 4: 4, 5: 4, 6: 8}  # byte, char, short, int, float, double
_TYPES = {"i4": _NC_INT, "f8": _NC_DOUBLE}


@dataclass(frozen=True)
class Variable:
    """A variable of a file to create: its name, dimensions, numpy type (``"f8"`` or ``"i4"``),
    attributes and, for a fixed-size variable, its values (a record variable's are appended)."""

    name: str
    dimensions: tuple[str, ...]
    kind: str
    attributes: dict = field(default_factory=dict)
    values: np.ndarray | float | None = None


def create_classic(
    path: str | Path, dimensions: dict[str, int | None], attributes: dict, variables: list[Variable]
) -> None:
    """Write a 64-bit offset file with no records: ``dimensions`` (None: the record dimension),
    global ``attributes`` (strings and numbers), the ``variables`` and the fixed ones' values.

    Raises
    ------
    ValueError
        If an attribute is neither a string nor a number, or a fixed variable's values do not fit
        its dimensions.
    """
    ids = {name: i for i, name in enumerate(dimensions)}
    sizes = {name: size or 0 for name, size in dimensions.items()}

    def vsize(v: Variable) -> int:
        shape = [sizes[d] for d in v.dimensions if dimensions[d] is not None]
        return int(np.prod(shape)) * np.dtype(v.kind).itemsize

    record = [v for v in variables if v.dimensions and dimensions[v.dimensions[0]] is None]
    fixed = [v for v in variables if all(v is not r for r in record)]
    data = b"".join(_fixed_values(v, [sizes[d] for d in v.dimensions]) for v in fixed)

    def header(begins: dict[str, int]) -> bytes:
        parts = [_MAGIC, _integer(0), _integer(_NC_DIMENSION if dimensions else 0), _integer(len(dimensions))]
        parts += [_name(name) + _integer(size) for name, size in sizes.items()]
        parts.append(_attributes(attributes))
        parts += [_integer(_NC_VARIABLE if variables else 0), _integer(len(variables))]
        for v in variables:
            parts += [_name(v.name), _integer(len(v.dimensions)), *(_integer(ids[d]) for d in v.dimensions)]
            parts += [_attributes(v.attributes), _integer(_TYPES[v.kind]), _integer(vsize(v))]
            parts.append(begins.get(v.name, 0).to_bytes(8, "big"))
        return b"".join(parts)

    position, begins = len(header({})), {}
    for v in [*fixed, *record]:
        begins[v.name], position = position, position + vsize(v)
    with open(path, "wb") as file:
        file.write(header(begins) + data)


def _integer(value: int) -> bytes:
    return value.to_bytes(4, "big", signed=True)


def _padded(data: bytes) -> bytes:
    return data + b"\0" * (-len(data) % 4)


def _name(text: str) -> bytes:
    encoded = text.encode()
    return _integer(len(encoded)) + _padded(encoded)


def _attributes(attributes: dict) -> bytes:
    parts = [_integer(_NC_ATTRIBUTE), _integer(len(attributes))] if attributes else [_integer(0), _integer(0)]
    for name, value in attributes.items():
        if isinstance(value, str):
            kind, encoded = _NC_CHAR, value.encode()
        elif isinstance(value, int) and not isinstance(value, bool) and -(2**31) <= value < 2**31:
            kind, encoded = _NC_INT, np.array(value, ">i4").tobytes()
        elif isinstance(value, int | float) and not isinstance(value, bool):
            kind, encoded = _NC_DOUBLE, np.array(value, ">f8").tobytes()
        else:
            raise ValueError(f"attribute {name}: {value!r}; expected a string or a number")
        count = len(encoded) // _SIZES[kind]
        parts += [_name(name), _integer(kind), _integer(count), _padded(encoded)]
    return b"".join(parts)


def _fixed_values(v: Variable, shape: list[int]) -> bytes:
    values = np.asarray(v.values, dtype=np.dtype(v.kind).newbyteorder(">"))
    if values.shape != tuple(shape):
        raise ValueError(f"variable {v.name}: values of shape {values.shape}; expected {tuple(shape)}")
    return values.tobytes()


class RecordAppender:
    """The record variables of ``path`` (a netCDF 64-bit offset file the netCDF library closed),
    all doubles; :meth:`append` writes blocks of them.

    Raises
    ------
    ValueError
        If the file is not in the 64-bit offset format or has a record variable that is not a double.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        header = self.path.read_bytes()
        if header[:4] != _MAGIC:
            raise ValueError(f"{path}: not a netCDF 64-bit offset file (magic {header[:4]!r})")
        variables = _record_variables(header)
        self.begin = min(begin for _, begin, _ in variables.values())
        self.record_size = max(begin + size for _, begin, size in variables.values()) - self.begin
        self.count = int.from_bytes(header[_NUMRECS], "big")
        self.dtype = np.dtype(
            {
                "names": list(variables),
                "formats": [(">f8", shape) if shape else ">f8" for shape, _, _ in variables.values()],
                "offsets": [begin - self.begin for _, begin, _ in variables.values()],
                "itemsize": self.record_size,
            }
        )

    def append(self, start: int, columns: dict[str, np.ndarray]) -> None:
        """Write records ``start, start + 1, ...`` of every record variable (``columns``: name ->
        values of shape ``(n, *shape)``), then the record count ``start + n``."""
        n = len(next(iter(columns.values())))
        block = np.zeros(n, self.dtype)
        for name, values in columns.items():
            block[name] = values
        fd = os.open(self.path, os.O_WRONLY)
        try:
            os.pwrite(fd, block.tobytes(), self.begin + start * self.record_size)
            self.count = max(self.count, start + n)
            os.pwrite(fd, self.count.to_bytes(4, "big"), _NUMRECS.start)
        finally:
            os.close(fd)


def _record_variables(header: bytes) -> dict[str, tuple[tuple[int, ...], int, int]]:
    """``{name: (shape of one record, begin offset, bytes in a record)}`` of the header's record
    variables."""
    position = 8

    def integer(size: int = 4) -> int:
        nonlocal position
        value = int.from_bytes(header[position : position + size], "big")
        position += size
        return value

    def name() -> str:
        nonlocal position
        length = integer()
        text = header[position : position + length].decode()
        position += -(-length // 4) * 4
        return text

    def skip_attributes() -> None:
        nonlocal position
        integer()  # NC_ATTRIBUTE or ABSENT
        for _ in range(integer()):
            name()
            kind, count = integer(), integer()
            position += -(-count * _SIZES[kind] // 4) * 4

    integer()  # NC_DIMENSION or ABSENT
    dimensions = [(name(), integer()) for _ in range(integer())]
    skip_attributes()
    integer()  # NC_VARIABLE or ABSENT
    variables = {}
    for _ in range(integer()):
        var = name()
        ids = [integer() for _ in range(integer())]
        skip_attributes()
        kind, size, begin = integer(), integer(), integer(8)
        if ids and dimensions[ids[0]][1] == 0:  # the unlimited dimension first: a record variable
            if kind != _NC_DOUBLE:
                raise ValueError(f"record variable {var}: type {kind}; expected doubles (NC_DOUBLE)")
            variables[var] = (tuple(dimensions[i][1] for i in ids[1:]), begin, size)
    return variables
