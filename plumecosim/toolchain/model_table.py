"""The variable table of a model (``models/<name>/model.toml``), the one source of truth from
which both ``modelDescription.xml`` and the C value references (``variables.h``) are generated.
"""

from __future__ import annotations

import hashlib
import re
import tomllib
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

from plumecosim.errors import EXIT_BUILD_ERROR, PlumecosimError
from plumecosim.toolchain.limits import Limit, LimitError, c_check, parse_limit

TYPES = ("Real", "Integer", "Boolean", "String")
TYPE_PREFIX = {"Real": "R", "Integer": "I", "Boolean": "B", "String": "S"}
CAUSALITIES = ("parameter", "input", "output", "local")

#: SI base-unit exponents of the units our models declare (FMI 2.0 BaseUnit attributes).
UNITS: dict[str, dict[str, float]] = {
    "1": {},
    "m": {"m": 1},
    "m2": {"m": 2},
    "s": {"s": 1},
    "1/s": {"s": -1},
    "1/s2": {"s": -2},
    "kg": {"kg": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "rad": {"rad": 1},
    "deg": {"rad": 1, "factor": 0.017453292519943295},
    "rad/s": {"rad": 1, "s": -1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "m2/s": {"m": 2, "s": -1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.s/m": {"kg": 1, "s": -1},
    "N/m": {"kg": 1, "s": -2},
    "N.s2/m2": {"kg": 1, "m": -1},
    "N.m.s": {"kg": 1, "m": 2, "s": -1},
    "N.m.s2": {"kg": 1, "m": 2},
    "N.s2": {"kg": 1, "m": 1},
    "Hz": {"s": -1},
    "rev/s": {"s": -1, "factor": 6.283185307179586},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "ppb": {"factor": 1e-9},
    "ppb/m": {"m": -1, "factor": 1e-9},
    "ppb/m2": {"m": -2, "factor": 1e-9},
    "ppb/V": {"kg": -1, "m": -2, "s": 3, "A": 1, "factor": 1e-9},
    "ppb.m2": {"m": 2, "factor": 1e-9},
    "ppb.m2/s": {"m": 2, "s": -1, "factor": 1e-9},
    "m2/(s.ppb2)": {"m": 2, "s": -1, "factor": 1e18},
}


class ModelTableError(PlumecosimError, ValueError):
    """A model table that cannot be used; the message names the file and the key."""

    exit_code = EXIT_BUILD_ERROR


@dataclass(frozen=True)
class Variable:
    name: str  # FMI name, e.g. "c[2]"
    c_name: str  # C macro suffix, e.g. "c_2"
    type: str
    causality: str
    variability: str
    start: float | int | bool | str | None
    unit: str | None
    description: str
    value_reference: int = -1
    index: int = -1  # index into the C array of its type
    items: tuple[str, ...] = ()  # an Integer with items is an FMI Enumeration (values 1..n)
    initial: str | None = None  # "exact" on an output: its start value can be set (a state)
    limit: Limit | None = None  # a parameter's declared limit (plumecosim.toolchain.limits)


@dataclass
class ModelTable:
    name: str
    description: str
    path: Path
    sources: list[str]
    generator: str | None
    can_get_set_state: bool
    variables: list[Variable] = field(default_factory=list)
    cflags: list[str] = field(default_factory=list)  # the model's own compiler flags, e.g. -fopenmp

    @property
    def guid(self) -> str:
        """Changes with anything in the expanded table (also rows generated from Python)."""
        text = repr((self.name, self.description, self.variables)).encode()
        return "{" + str(uuid.UUID(hashlib.md5(text).hexdigest())) + "}"

    def by_type(self, type_: str) -> list[Variable]:
        return [v for v in self.variables if v.type == type_]

    def variable(self, name: str) -> Variable:
        for v in self.variables:
            if v.name == name:
                return v
        raise KeyError(name)


def _default_variability(type_: str, causality: str, tunable: bool) -> str:
    if causality == "parameter":
        return "tunable" if tunable else "fixed"
    return "continuous" if type_ == "Real" else "discrete"


def load_model_table(path: str | Path) -> ModelTable:
    """Read and check ``model.toml``; raise :class:`ModelTableError` naming file and key."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as error:
        raise ModelTableError(f"{path}: cannot read model table: {error}") from None
    model = data.get("model")
    if not isinstance(model, dict) or "name" not in model:
        raise ModelTableError(f"{path}: [model] table with a 'name' is required")
    name = model["name"]
    if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", name):
        raise ModelTableError(f"{path}: model.name '{name}' must be a C identifier")
    cflags = model.get("cflags", [])
    if not isinstance(cflags, list) or not all(isinstance(f, str) for f in cflags):
        raise ModelTableError(f"{path}: model.cflags {cflags!r}: expected a list of compiler flags (strings)")
    table = ModelTable(
        name=name,
        description=model.get("description", ""),
        path=path,
        sources=list(model.get("sources", [])),
        generator=model.get("generator"),
        can_get_set_state=bool(model.get("can_get_set_state", True)),
        cflags=cflags,
    )
    counts = dict.fromkeys(TYPES, 0)
    raw: list[Variable] = []
    seen: set[str] = set()
    entries = [*_generated_rows(path, model.get("variables_from", [])), *data.get("variable", [])]
    for n, entry in enumerate(entries):
        key = f"variable[{n}]"
        try:
            base = entry["name"]
        except KeyError:
            raise ModelTableError(f"{path}: {key}.name is required") from None
        key = f"variable '{base}'"
        type_ = entry.get("type", "Real")
        causality = entry.get("causality", "local")
        if type_ not in TYPES:
            raise ModelTableError(f"{path}: {key}.type '{type_}' is not one of {TYPES}")
        if causality not in CAUSALITIES:
            raise ModelTableError(f"{path}: {key}.causality '{causality}' is not one of {CAUSALITIES}")
        unit = entry.get("unit")
        if unit is not None and unit not in UNITS:
            raise ModelTableError(f"{path}: {key}.unit '{unit}' is unknown; known: {sorted(UNITS)}")
        if unit is not None and type_ != "Real":
            raise ModelTableError(f"{path}: {key}.unit is only allowed on Real variables")
        start = entry.get("start")
        items = tuple(entry.get("items", ()))
        if items and (type_ != "Integer" or not all(isinstance(i, str) and i for i in items)):
            raise ModelTableError(f"{path}: {key}.items: expected a list of names on an Integer variable")
        if items and isinstance(start, str):
            if start not in items:
                raise ModelTableError(f"{path}: {key}.start '{start}' is not one of the items {list(items)}")
            start = items.index(start) + 1
        initial = entry.get("initial")
        if initial not in (None, "exact") or (initial and (causality != "output" or start is None)):
            raise ModelTableError(f'{path}: {key}.initial: expected "exact" on an output with a start')
        limit = None
        if "limit" in entry or (causality == "parameter" and type_ == "Real"):
            if causality != "parameter" or type_ not in ("Real", "Integer"):
                raise ModelTableError(f"{path}: {key}.limit: only a Real or Integer parameter has a limit")
            try:
                limit = parse_limit(entry.get("limit", "finite"), f"{path}: {key}.limit")
            except LimitError as error:
                raise ModelTableError(str(error)) from None
            if limit.values and type_ != "Integer":
                raise ModelTableError(f"{path}: {key}.limit: 'values' is for an Integer parameter")
        if causality in ("parameter", "input") and start is None:
            raise ModelTableError(f"{path}: {key}.start is required for a {causality}")
        size = entry.get("size")
        starts = start if isinstance(start, list) else None
        if size is None and starts is not None:
            raise ModelTableError(f"{path}: {key}.start is a list but 'size' is missing")
        if size is not None and (not isinstance(size, int) or size < 1):
            raise ModelTableError(f"{path}: {key}.size must be a positive integer")
        if starts is not None and len(starts) != size:
            raise ModelTableError(f"{path}: {key}.start has {len(starts)} values, size is {size}")
        variability = entry.get(
            "variability", _default_variability(type_, causality, entry.get("tunable", False))
        )
        elements = (
            [(base, base, start)]
            if size is None
            else [
                (f"{base}[{i}]", f"{base}_{i}", starts[i - 1] if starts else start)
                for i in range(1, size + 1)
            ]
        )
        for fmi_name, c_name, element_start in elements:
            if fmi_name in seen:
                raise ModelTableError(f"{path}: {key} is declared twice")
            seen.add(fmi_name)
            raw.append(
                Variable(
                    fmi_name,
                    c_name,
                    type_,
                    causality,
                    variability,
                    element_start,
                    unit,
                    entry.get("description", ""),
                    index=counts[type_],
                    items=items,
                    initial=initial,
                    limit=limit,
                )
            )
            counts[type_] += 1
    offsets = _offsets(counts)
    table.variables = [
        Variable(
            v.name,
            v.c_name,
            v.type,
            v.causality,
            v.variability,
            v.start,
            v.unit,
            v.description,
            value_reference=offsets[v.type] + v.index,
            index=v.index,
            items=v.items,
            initial=v.initial,
            limit=v.limit,
        )
        for v in raw
    ]
    return table


def _generated_rows(path: Path, sources: list[str]) -> list[dict]:
    """Variable rows returned by ``"module:function"`` callables (``[model] variables_from``), so that
    a model whose parameters are declared with its equations (casadi) lists them only there."""
    import importlib

    rows: list[dict] = []
    for source in sources:
        module_name, _, function_name = source.partition(":")
        try:
            rows.extend(getattr(importlib.import_module(module_name), function_name)())
        except (ImportError, AttributeError, TypeError) as error:
            raise ModelTableError(
                f"{path}: model.variables_from '{source}' cannot be used: {error}; "
                "expected 'module:function' returning a list of variable tables"
            ) from None
    return rows


def _offsets(counts: dict[str, int]) -> dict[str, int]:
    offsets, total = {}, 0
    for type_ in TYPES:
        offsets[type_] = total
        total += counts[type_]
    return offsets


def _format_start(v: Variable) -> str:
    if v.type == "Boolean":
        return "true" if v.start else "false"
    if v.type == "Real":
        return repr(float(v.start))
    return str(v.start)


def model_description_xml(table: ModelTable, source_files: list[str]) -> str:
    """``modelDescription.xml`` (FMI 2.0 Co-Simulation) generated from the table."""
    state = "true" if table.can_get_set_state else "false"
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        "<fmiModelDescription",
        '  fmiVersion="2.0"',
        f"  modelName={quoteattr(table.name)}",
        f"  guid={quoteattr(table.guid)}",
        f"  description={quoteattr(table.description)}",
        '  generationTool="plumecosim"',
        '  variableNamingConvention="structured"',
        '  numberOfEventIndicators="0">',
        f'  <CoSimulation modelIdentifier="{table.name}" canHandleVariableCommunicationStepSize="true"'
        f' canGetAndSetFMUstate="{state}" canSerializeFMUstate="{state}"'
        ' canNotUseMemoryManagementFunctions="false">',
        "    <SourceFiles>",
        *[f"      <File name={quoteattr(f)}/>" for f in source_files],
        "    </SourceFiles>",
        "  </CoSimulation>",
    ]
    units = sorted({v.unit for v in table.variables if v.unit})
    if units:
        lines.append("  <UnitDefinitions>")
        for unit in units:
            base = UNITS[unit]
            attrs = " ".join(f'{k}="{v}"' for k, v in base.items())
            lines.append(f"    <Unit name={quoteattr(unit)}><BaseUnit {attrs}/></Unit>")
        lines.append("  </UnitDefinitions>")
    enumerations = [v for v in table.variables if v.items]
    if enumerations:
        lines.append("  <TypeDefinitions>")
        for v in dict((_declared_type(table, v), v) for v in enumerations).values():
            lines.append(f"    <SimpleType name={quoteattr(_declared_type(table, v))}><Enumeration>")
            lines += [f'      <Item name={quoteattr(i)} value="{n}"/>' for n, i in enumerate(v.items, 1)]
            lines.append("    </Enumeration></SimpleType>")
        lines.append("  </TypeDefinitions>")
    lines += [
        "  <LogCategories>",
        '    <Category name="logStatusError" description="errors"/>',
        '    <Category name="logStatusWarning" description="warnings"/>',
        '    <Category name="logAll" description="everything"/>',
        "  </LogCategories>",
        "  <ModelVariables>",
    ]
    outputs = []
    for n, v in enumerate(table.variables, start=1):
        attrs = (
            f'name={quoteattr(v.name)} valueReference="{v.value_reference}"'
            f' causality="{v.causality}" variability="{v.variability}"'
        )
        if v.causality == "parameter" or v.initial:
            attrs += ' initial="exact"'
        if v.description:
            attrs += f" description={quoteattr(v.description)}"
        inner = f" declaredType={quoteattr(_declared_type(table, v))}" if v.items else ""
        inner += f" unit={quoteattr(v.unit)}" if v.unit else ""
        if v.start is not None and (v.causality in ("parameter", "input") or v.initial):
            inner += f" start={quoteattr(_format_start(v))}"
        if v.causality == "output":
            outputs.append((n, not v.initial))
        lines.append(f"    <ScalarVariable {attrs}>")
        lines.append(f"      <{'Enumeration' if v.items else v.type}{inner}/>")
        lines.append("    </ScalarVariable>")
    lines.append("  </ModelVariables>")
    lines.append("  <ModelStructure>")
    if outputs:
        lines.append("    <Outputs>")
        lines += [f'      <Unknown index="{n}"/>' for n, _ in outputs]
        lines.append("    </Outputs>")
        if any(unknown for _, unknown in outputs):  # an output with initial="exact" is not one
            lines.append("    <InitialUnknowns>")
            lines += [f'      <Unknown index="{n}"/>' for n, unknown in outputs if unknown]
            lines.append("    </InitialUnknowns>")
    lines.append("  </ModelStructure>")
    lines.append("</fmiModelDescription>")
    return "\n".join(lines) + "\n"


def _declared_type(table: ModelTable, v: Variable) -> str:
    """The SimpleType name of an Enumeration variable (array elements share one)."""
    return f"{table.name}.{v.name.split('[')[0]}"


def _c_literal(v: Variable) -> str:
    if v.type == "Real":
        return repr(float(v.start or 0.0))
    if v.type == "Boolean":
        return "fmi2True" if v.start else "fmi2False"
    if v.type == "Integer":
        return str(int(v.start or 0))
    text = str(v.start or "").replace("\\", "\\\\").replace('"', '\\"')
    return f'"{text}"'


def variables_header(table: ModelTable) -> str:
    """``variables.h``: sizes, value-reference offsets and one index macro per variable."""
    counts = {t: len(table.by_type(t)) for t in TYPES}
    offsets = _offsets(counts)
    lines = [
        "/* Generated by plumecosim from " + escape(table.path.name) + "; do not edit. */",
        "#ifndef PLUMECOSIM_VARIABLES_H",
        "#define PLUMECOSIM_VARIABLES_H",
        f'#define MODEL_NAME "{table.name}"',
        f'#define MODEL_GUID "{table.guid}"',
    ]
    for type_, plural in zip(TYPES, ("REALS", "INTEGERS", "BOOLEANS", "STRINGS"), strict=True):
        lines.append(f"#define N_{plural} {counts[type_]}")
        lines.append(f"#define VR_OFFSET_{type_.upper()} {offsets[type_]}")
    arrays: set[str] = set()
    for v in table.variables:
        prefix = TYPE_PREFIX[v.type]
        lines.append(f"#define {prefix}_{v.c_name} {v.index} /* {v.name} [{v.unit or '-'}] {v.causality} */")
        base = v.name.split("[")[0]
        if "[" in v.name and base not in arrays:
            arrays.add(base)
            lines.append(f"#define {prefix}_{base} {v.index} /* first element of {base}[] */")
    lines.append("#endif")
    return "\n".join(lines) + "\n"


def variables_source(table: ModelTable) -> str:
    """``variables.c``: ``set_start_values``, ``VARIABLE_IS_INPUT`` (by value reference) and
    ``check_parameter_limits`` (every parameter's declared limit) for the glue."""
    lines = [
        "/* Generated by plumecosim; do not edit. */",
        "#include <math.h>",
        "#include <string.h>",
        '#include "model.h"',
        "",
        "static char *dup(ModelInstance *m, const char *text) {",
        "    size_t n = strlen(text) + 1;",
        "    char *copy = m->callbacks.allocateMemory(n, 1);",
        "    if (copy) memcpy(copy, text, n);",
        "    return copy;",
        "}",
        "",
        "void set_start_values(ModelInstance *m) {",
        "    (void)dup;",
    ]
    arrays = {"Real": "r", "Integer": "i", "Boolean": "b", "String": "s"}
    for v in table.variables:
        target = f"m->{arrays[v.type]}[{TYPE_PREFIX[v.type]}_{v.c_name}]"
        if v.type == "String":
            lines.append(f"    m->callbacks.freeMemory({target});")
            lines.append(f"    {target} = dup(m, {_c_literal(v)});")
        else:
            lines.append(f"    {target} = {_c_literal(v)};")
    lines.append("}")
    by_reference = sorted(table.variables, key=lambda v: v.value_reference)
    flags = ", ".join("1" if v.causality == "input" else "0" for v in by_reference)
    lines.append(f"const unsigned char VARIABLE_IS_INPUT[] = {{{flags}, 0}}; /* by value reference */")
    lines += ["", "/* MODEL_ERROR (logged) on the first parameter outside its declared limit. */"]
    lines.append("ModelStatus check_parameter_limits(ModelInstance *m) {")
    for v in table.variables:
        if v.limit is not None:
            value = f"m->{arrays[v.type]}[{TYPE_PREFIX[v.type]}_{v.c_name}]"
            lines += c_check(v.name, value, v.limit, integer=v.type == "Integer")
    lines += ["    return MODEL_OK;", "}"]
    return "\n".join(lines) + "\n"
