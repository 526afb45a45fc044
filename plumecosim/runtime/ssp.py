"""SSP 1.0 both ways: write a system as an SSP archive (``.ssp``) or an OSP system structure, so
other masters (libcosim, fmpy's SSP runner, OMSimulator) run the same system, and read an SSP
archive made elsewhere (:func:`load_ssp`) into a :class:`~plumecosim.runtime.system.System`.

Only FMU components can be exported; a Python component raises a :class:`SystemFileError`, and so
does a decimated component in SSP (SSP 1.0 has no per-component step; the OSP structure keeps it),
and a connection that converts units. The parameter values are written twice: inline in each
component's ``ParameterBindings`` (the standard's way: libcosim and OMSimulator apply them) and as
``resources/parameters.ssv`` with ``comp.param`` names, for fmpy: its ``simulate_ssp`` applies no
ParameterBinding (nor the DefaultExperiment), only a ``parameter_set`` argument, and SSP 1.0 has no
other place for a value (a Connector has a type and unit, no start), so export prints the call
(:func:`fmpy_command`) and what fmpy's master runs differently (:func:`fmpy_notes`).

SSP 1.0 has no master algorithm (DefaultExperiment: start and stop; "master algorithm specific
information can be supplied through the annotation mechanism"): the step goes into OSP's
``FixedStepAlgorithm`` annotation (libcosim reads it), the scheme and Gauss-Seidel order into ours
(:data:`SCHEME_ANNOTATION`, read back by :func:`load_ssp`); libcosim and fmpy run Jacobi whatever it
says, and an OSP structure has no place for it: :func:`scheme_note` is export's note.

A system's ``[[events]]`` go into the OSP folder as a libcosim scenario file (:func:`scenario_json`,
``scenario.json``: events with time, model, variable and action override, bias or reset) when they
map onto it exactly: ``value`` (override), ``offset`` without a rate (bias), ``intermittent`` (an
override and a reset per cycle), each ended by a reset at ``until``, one event per variable (an
output's one base step earlier: see :func:`scenario_json`). Any other event (``hold``, ``scale``, a
drift, two events on one variable, an output at the start or of a decimated component) makes
:func:`write_osp` refuse it, naming the event; SSP 1.0 has no events, so :func:`write_ssp` refuses a
system that has any.
"""

from __future__ import annotations

import json
import math
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

from plumecosim.runtime.events import array_elements
from plumecosim.runtime.system import System, SystemFileError, system_from_data

#: the libcosim scenario file written beside OspSystemStructure.xml when the system has events
SCENARIO_NAME = "scenario.json"

#: The system-level parameter set written into every exported archive.
PARAMETERS_SSV = "resources/parameters.ssv"

#: The annotation (SSP 1.0's way to carry "master algorithm specific information", section 5.1) that
#: keeps the system's scheme and order in an SSP archive: ``plumecosim run x.ssp`` reads it back;
#: libcosim, fmpy and OMSimulator ignore it and run the components in parallel (Jacobi).
SCHEME_ANNOTATION = "org.plumecosim.scheme"
PLUMECOSIM_NS = "urn:plumecosim:ssp:annotations:1"

#: Case 1 (scenarios/paper_case1.toml): the vessel's distance at 60 s between our Gauss-Seidel run and
#: our Jacobi one (libcosim's, to 1e-9 m), and between fmpy's ``simulate_ssp`` of the export (its
#: parameters given) and our Jacobi run, m. Measured by ``scripts/interop_table.py`` (the README's
#: interop block), checked against runs by ``tests/test_interop.py``; quoted by the export's notes.
CASE1_GAUSS_SEIDEL_VS_JACOBI_M = 3.5
CASE1_FMPY_VS_JACOBI_M = 0.9

_SSD_NS = (
    'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
    'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
    'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
    'xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations" '
    f'xmlns:plumecosim="{PLUMECOSIM_NS}"'
)


def _fmu_specs(system: System) -> dict[str, Path]:
    fmus = {}
    for name, spec in system.components.items():
        if spec.fmu is None:
            raise SystemFileError(
                f"{system.path}: components.{name}: a Python component cannot be exported; "
                "expected only fmu components"
            )
        fmus[name] = spec.fmu
    for c in system.connections:
        if (c.scale, c.shift) != (1.0, 0.0):
            raise SystemFileError(
                f"{system.path}: connections: '{c}' converts between units (x {c.scale:g} + {c.shift:g}), "
                "which the export cannot express; expected connections of equal units"
            )
    return fmus


def _typed(type_: str, value, ns: str) -> str:
    if type_ == "Boolean":
        text = "true" if value else "false"
    elif type_ == "Real":
        text = repr(float(value))
    else:
        text = str(value)
    prefix = f"{ns}:" if ns else ""
    return f"<{prefix}{type_} value={quoteattr(text)}/>"


def ssd_text(system: System, fmu_sources: dict[str, str]) -> str:
    """The ``SystemStructure.ssd`` of ``system``; ``fmu_sources`` maps component to its source URI."""
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<ssd:SystemStructureDescription {_SSD_NS} version="1.0" name="{system.path.stem}">',
        f'  <ssd:System name="{system.path.stem}">',
        "    <ssd:Elements>",
    ]
    for name, spec in system.components.items():
        variables = system.variables[name]
        lines.append(
            f'      <ssd:Component name="{name}" source={quoteattr(fmu_sources[name])} '
            'type="application/x-fmu-sharedlibrary">'
        )
        connectors = [c.output for c in system.connections if c.source == name]
        connectors += [c.input for c in system.connections if c.target == name]
        if connectors:
            lines.append("        <ssd:Connectors>")
            for var in dict.fromkeys(connectors):
                v = variables[var]
                lines.append(
                    f'          <ssd:Connector name={quoteattr(var)} kind="{v.causality}">'
                    f"<ssc:{v.type}/></ssd:Connector>"
                )
            lines.append("        </ssd:Connectors>")
        if spec.parameters:
            lines += [
                "        <ssd:ParameterBindings>",
                "          <ssd:ParameterBinding>",
                "            <ssd:ParameterValues>",
                f'              <ssv:ParameterSet version="1.0" name="{name}">',
                "                <ssv:Parameters>",
            ]
            for pname, value in spec.parameters.items():
                lines.append(
                    f"                  <ssv:Parameter name={quoteattr(pname)}>"
                    f"{_typed(variables[pname].type, value, 'ssv')}</ssv:Parameter>"
                )
            lines += [
                "                </ssv:Parameters>",
                "              </ssv:ParameterSet>",
                "            </ssd:ParameterValues>",
                "          </ssd:ParameterBinding>",
                "        </ssd:ParameterBindings>",
            ]
        lines.append("      </ssd:Component>")
    lines += ["    </ssd:Elements>", "    <ssd:Connections>"]
    for c in system.connections:
        lines.append(
            f'      <ssd:Connection startElement="{c.source}" startConnector={quoteattr(c.output)} '
            f'endElement="{c.target}" endConnector={quoteattr(c.input)}/>'
        )
    lines += [
        "    </ssd:Connections>",
        "  </ssd:System>",
        f'  <ssd:DefaultExperiment startTime="{system.start!r}" stopTime="{system.stop!r}">',
        "    <ssd:Annotations>",
        '      <ssc:Annotation type="com.opensimulationplatform"><osp:Algorithm>'
        f'<osp:FixedStepAlgorithm baseStepSize="{system.step!r}"/></osp:Algorithm></ssc:Annotation>',
        f'      <ssc:Annotation type="{SCHEME_ANNOTATION}"><plumecosim:Scheme name="{system.scheme}"'
        + (f" order={quoteattr(' '.join(system.order))}" if system.order else "")
        + "/></ssc:Annotation>",
        "    </ssd:Annotations>",
        "  </ssd:DefaultExperiment>",
        "</ssd:SystemStructureDescription>",
        "",
    ]
    return "\n".join(lines)


def ssv_text(system: System) -> str:
    """An SSP parameter set (``.ssv``) of every parameter the system file sets, named ``comp.param``."""
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<ssv:ParameterSet {_SSD_NS} version="1.0" name="{system.path.stem}">',
        "  <ssv:Parameters>",
    ]
    for name, spec in system.components.items():
        for pname, value in spec.parameters.items():
            type_ = system.variables[name][pname].type
            typed = _typed(type_, value, "ssv")
            lines.append(f"    <ssv:Parameter name={quoteattr(f'{name}.{pname}')}>{typed}</ssv:Parameter>")
    lines += ["  </ssv:Parameters>", "</ssv:ParameterSet>", ""]
    return "\n".join(lines)


def scheme_note(system: System, ssp: bool, osp: bool) -> str | None:
    """What an export of ``system`` (``ssp``: an SSP archive, ``osp``: an OSP structure) cannot make
    other masters run of its scheme, in one line; None for a Jacobi system (what they all run).

    SSP 1.0 has no master algorithm (its DefaultExperiment holds start and stop, "additional master
    algorithm specific information can be supplied through the annotation mechanism"): the archive
    keeps the scheme in our annotation only. OSP's ``fixedStep`` algorithm is libcosim's Jacobi one.
    """
    if system.scheme == "jacobi" or not (ssp or osp):
        return None
    difference = (
        "against `plumecosim run` the paths differ (Case 1: "
        f"{CASE1_GAUSS_SEIDEL_VS_JACOBI_M:g} m at the end; "
        "`--set experiment.scheme=jacobi` runs ours as libcosim does)"
    )
    if not ssp:
        return (
            f"libcosim runs the components in parallel (Jacobi); this system's {system.scheme} order is "
            f"not in the export: {difference}"
        )
    return (
        f"libcosim and fmpy run the components in parallel (Jacobi); this system's {system.scheme} order "
        "is in the SSP archive only as a plumecosim annotation (SSP 1.0 has no master algorithm; `plumecosim "
        f"run` of the archive follows it){', not in the OSP structure' if osp else ''}: {difference}"
    )


def fmpy_command(system: System, path: str | Path) -> str:
    """Python that runs the SSP archive ``path`` of ``system`` in fmpy's ``simulate_ssp`` with the
    system's parameters, start, stop and step: fmpy reads none of them from the archive (it never
    applies a ParameterBinding, nor the DefaultExperiment: stop 1 s, step stop/100 by default), only
    a ``parameter_set`` argument (``read_ssv`` of :data:`PARAMETERS_SSV`, names ``comp.param``)."""
    ssp = repr(str(path))
    start = f"start_time={system.start!r}, " if system.start else ""
    return (
        "from fmpy.ssp.simulation import simulate_ssp; from fmpy.ssp.ssd import read_ssv; "
        f"rows = simulate_ssp({ssp}, {start}stop_time={system.stop!r}, step_size={system.step!r}, "
        f"parameter_set=read_ssv({ssp}, {PARAMETERS_SSV!r}))"
    )


def fmpy_notes(system: System) -> list[str]:
    """What fmpy's ``simulate_ssp`` runs differently from ``plumecosim run``, one line each."""
    notes = [
        "fmpy's simulate_ssp starts every connection at 0 (it exchanges nothing before the first step) "
        f"and runs Jacobi: against our Jacobi run its path differs (Case 1: {CASE1_FMPY_VS_JACOBI_M:g} m "
        'at the end; README, "Other masters on the export")'
    ]
    false = [
        f"{name}.{pname}"
        for name, spec in system.components.items()
        for pname, value in spec.parameters.items()
        if system.variables[name][pname].type == "Boolean" and not value
    ]
    if false:
        notes.append(
            f"fmpy sets a Boolean parameter of a parameter set to true whatever its value (it compares the "
            f"text with 0.0): {', '.join(false)} = false runs as true in fmpy"
        )
    clashes = [
        (short, name)
        for short in system.components
        for name, spec in system.components.items()
        if name != short and name.startswith(short) and spec.parameters
    ]
    for short, name in clashes:
        pname = next(iter(system.components[name].parameters))
        rest = f"{name}.{pname}"[len(short) + 1 :]
        notes.append(
            f"fmpy matches parameters to components by name prefix: it gives {name}.{pname} to '{short}' "
            f"too (as '{rest}') and fails with a KeyError; expected no component name that begins "
            f"another's ('{short}', '{name}')"
        )
    return notes


def write_ssp(system: System, path: str | Path) -> Path:
    """Write ``path`` (``.ssp``): ``SystemStructure.ssd`` and the FMUs under ``resources/``."""
    path = Path(path)
    if system.events:
        raise SystemFileError(
            f"{system.path}: events: SSP 1.0 cannot hold the {len(system.events)} [[events]]; expected a "
            "system without events (export --osp writes them as a libcosim scenario)"
        )
    fmus = _fmu_specs(system)
    for name, spec in system.components.items():
        if spec.decimation != 1:
            raise SystemFileError(
                f"{system.path}: components.{name}.decimation: {spec.decimation} cannot be written to "
                "SSP 1.0; expected decimation = 1 (use write_osp, which keeps it as the simulator's stepSize)"
            )
    sources = {name: f"resources/{fmu.name}" for name, fmu in fmus.items()}
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("SystemStructure.ssd", ssd_text(system, sources))
        archive.writestr(PARAMETERS_SSV, ssv_text(system))
        for fmu in dict.fromkeys(fmus.values()):
            archive.write(fmu, f"resources/{fmu.name}")
    return path


def write_osp(system: System, folder: str | Path) -> Path:
    """Write ``folder/OspSystemStructure.xml`` with copies of the FMUs; return the XML's path.

    Per-component decimation becomes the simulator's ``stepSize``; the system's events, if any,
    become ``folder/scenario.json`` (:func:`scenario_json`; it refuses events libcosim cannot express).
    """
    folder = Path(folder)
    scenario = scenario_json(system)
    for name, spec in system.components.items():
        if spec.exchange_every_step:
            raise SystemFileError(
                f"{system.path}: components.{name}.exchange_every_step: cannot be written to an OSP "
                "structure (libcosim exchanges a simulator's values at its own steps); expected false"
            )
    folder.mkdir(parents=True, exist_ok=True)
    fmus = _fmu_specs(system)
    for fmu in dict.fromkeys(fmus.values()):
        shutil.copy(fmu, folder / fmu.name)
    lines = [
        '<?xml version="1.0" encoding="utf-8"?>',
        '<OspSystemStructure xmlns="http://opensimulationplatform.com/MSMI/OSPSystemStructure"'
        ' version="0.1">',
        f"  <StartTime>{system.start!r}</StartTime>",
        f"  <BaseStepSize>{system.step!r}</BaseStepSize>",
        "  <Algorithm>fixedStep</Algorithm>",
        "  <Simulators>",
    ]
    for name, spec in system.components.items():
        step = spec.decimation * system.step
        lines.append(f'    <Simulator name="{name}" source={quoteattr(fmus[name].name)} stepSize="{step!r}">')
        if spec.parameters:
            lines.append("      <InitialValues>")
            for pname, value in spec.parameters.items():
                type_ = system.variables[name][pname].type
                lines.append(
                    f"        <InitialValue variable={quoteattr(pname)}>"
                    f"{_typed(type_, value, '')}</InitialValue>"
                )
            lines.append("      </InitialValues>")
        lines.append("    </Simulator>")
    lines += ["  </Simulators>", "  <Connections>"]
    for c in system.connections:
        lines += [
            "    <VariableConnection>",
            f'      <Variable simulator="{c.source}" name={quoteattr(c.output)}/>',
            f'      <Variable simulator="{c.target}" name={quoteattr(c.input)}/>',
            "    </VariableConnection>",
        ]
    lines += ["  </Connections>", "</OspSystemStructure>", ""]
    out = folder / "OspSystemStructure.xml"
    out.write_text("\n".join(lines))
    if scenario is not None:
        (folder / SCENARIO_NAME).write_text(json.dumps(scenario, indent=2) + "\n")
    return out


def _time(ticks: int, step: float) -> float:
    """``ticks * step`` s, rounded to 12 significant digits (the decimal a tick stands for)."""
    return float(f"{ticks * step:.12g}")


def scenario_json(system: System) -> dict[str, Any] | None:
    """The libcosim scenario (``{"description", "events", "end"}``) of the system's events, times
    relative to the start (libcosim counts them from the scenario's load at the start); None without
    events. Raises :class:`SystemFileError` for an event that has no exact libcosim equivalent.

    libcosim acts on an event at the start of the step from its time: an input's new value goes into
    that step, as ours does, but an output's shows only when the output is next read, after the step.
    An output event is therefore written one base step earlier, so that libcosim's output equals ours
    from ``time`` on (``tests/test_events.py`` runs both); an output event at the start, or on a
    decimated component (libcosim reads its outputs at its own steps only), has no such equivalent.
    """
    if not system.events:
        return None
    h, out, seen = system.step, [], {}
    n_end = system.n_steps
    for i, event in enumerate(system.events, 1):
        key = f"{system.path}: events[{i}]"
        unsupported = {
            "hold": "a hold (libcosim's scenario cannot freeze a value it does not know in advance)",
            "scale": "a scale (libcosim's scenario has override, bias and reset only)",
        }.get(event.action)
        if event.action == "offset" and event.rate:
            unsupported = "an offset with a rate (libcosim's scenario has no ramp, only a constant bias)"
        if unsupported:
            raise SystemFileError(
                f"{key}: {event.describe()} is {unsupported}; expected only value, offset without rate "
                "and intermittent events in an OSP export"
            )
        comp, _, var = event.target.partition(".")
        k0 = round((event.time - system.start) / h)
        k1 = n_end if event.until is None else min(n_end, round((event.until - system.start) / h))
        for name in array_elements(system.variables[comp], var):
            shift = int(system.variables[comp][name].causality == "output")
            if shift and (k0 == 0 or system.components[comp].decimation > 1):
                why = "at the start" if k0 == 0 else f"of the decimated component '{comp}'"
                raise SystemFileError(
                    f"{key}: {event.describe()} overrides an output {why}, which a libcosim scenario "
                    "shows only after a step; expected a later time, an input target or decimation = 1"
                )
            if (comp, name) in seen:
                raise SystemFileError(
                    f"{key}: {comp}.{name} has another event (events[{seen[(comp, name)]}]); expected one "
                    "event per variable in an OSP export (a libcosim reset ends every change of a variable)"
                )
            seen[(comp, name)] = i
            at = {"model": comp, "variable": name}
            typed = {"Real": float, "Boolean": bool}.get(system.variables[comp][name].type, int)
            if event.action == "intermittent":
                m = round(event.period / h)
                on = math.ceil(event.duty * m - 1e-12)
                for a in range(k0, k1, m):
                    out.append(
                        {"time": _time(a - shift, h), **at, "action": "override", "value": typed(event.value)}
                    )
                    if on < m and a + on < k1:
                        out.append({"time": _time(a + on - shift, h), **at, "action": "reset"})
            else:
                action = "override" if event.action == "value" else "bias"
                value = typed(event.value or 0.0)
                out.append({"time": _time(k0 - shift, h), **at, "action": action, "value": value})
            if k1 < n_end:
                out.append({"time": _time(k1 - shift, h), **at, "action": "reset"})
    out.sort(key=lambda e: e["time"])  # stable: an element's reset and next override keep their order
    return {
        "description": f"the [[events]] of {system.path.name} (plumecosim); times from the start",
        "events": out,
        "end": _time(n_end, h),
    }


_NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "plumecosim": PLUMECOSIM_NS,
}
_VALUE_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")


def _parameter_values(archive: zipfile.ZipFile, where: str, binding: ET.Element) -> dict[str, Any]:
    """``name -> value`` of one ParameterBinding: its inline ParameterValues or its ``source`` .ssv."""
    if binding.get("source"):
        source = binding.get("source")
        try:
            root = ET.fromstring(archive.read(source))
        except KeyError:
            raise SystemFileError(
                f"{where}: ParameterBinding source '{source}' is not in the archive"
            ) from None
        sets = [root]
    else:
        sets = binding.findall("ssd:ParameterValues/ssv:ParameterSet", _NS)
    prefix = binding.get("prefix", "")
    values: dict[str, Any] = {}
    for parameter_set in sets:
        for p in parameter_set.findall("ssv:Parameters/ssv:Parameter", _NS):
            name = p.get("name", "")
            name = name[len(prefix) :] if prefix and name.startswith(prefix) else name
            for type_ in _VALUE_TYPES:
                element = p.find(f"ssv:{type_}", _NS)
                if element is not None:
                    values[name] = _value(type_, element.get("value", ""), f"{where}: parameter '{name}'")
                    break
    return values


def _value(type_: str, text: str, where: str) -> Any:
    try:
        if type_ == "Real":
            return float(text)
        if type_ == "Integer":
            return int(text)
    except ValueError:
        raise SystemFileError(f"{where}: value '{text}' is not a {type_}") from None
    if type_ == "Boolean":
        if text not in ("true", "false", "1", "0"):
            raise SystemFileError(f"{where}: value '{text}' is not a Boolean; expected true or false")
        return text in ("true", "1")
    return text  # String, or an Enumeration item name


def load_ssp(path: str | Path) -> System:
    """Read an SSP 1.0 archive into a checked :class:`System` (the checks of a TOML system file).

    Reads the ``SystemStructure.ssd`` of the archive: its FMU components (extracted to a temporary
    folder), connections, parameter bindings (inline ``ParameterValues`` or ``.ssv`` files, on a
    component or on the system with ``comp.param`` names) and ``DefaultExperiment`` start and stop.
    The step is the OSP ``FixedStepAlgorithm`` ``baseStepSize`` annotation if there is one, else a
    hundredth of the run, as fmpy's ``simulate_ssp`` does; the scheme (and Gauss-Seidel order) is our
    own annotation's (:data:`SCHEME_ANNOTATION`, written by :func:`write_ssp`) if there is one, else
    Jacobi (what libcosim and fmpy run).
    """
    path = Path(path)
    where = str(path)
    try:
        archive = zipfile.ZipFile(path)
    except (OSError, zipfile.BadZipFile) as error:
        raise SystemFileError(f"{where}: cannot read the SSP archive: {error}") from None
    with archive:
        try:
            text = archive.read("SystemStructure.ssd").decode()
            root = ET.fromstring(text)
        except KeyError:
            raise SystemFileError(
                f"{where}: no SystemStructure.ssd in the archive; expected an SSP 1.0 file"
            ) from None
        except ET.ParseError as error:
            raise SystemFileError(f"{where}: SystemStructure.ssd is not valid XML: {error}") from None
        system = root.find("ssd:System", _NS)
        if system is None:
            raise SystemFileError(f"{where}: SystemStructure.ssd has no ssd:System")
        folder = Path(tempfile.mkdtemp(prefix="plumecosim-ssp-"))
        components: dict[str, dict[str, Any]] = {}
        for element in system.findall("ssd:Elements/*", _NS):
            name, source = element.get("name", ""), element.get("source", "")
            key = f"{where}: component '{name}'"
            if element.tag != f"{{{_NS['ssd']}}}Component" or not source.endswith(".fmu"):
                raise SystemFileError(f"{key}: only FMU components are supported; expected source='....fmu'")
            try:
                (folder / name).mkdir()
                fmu = folder / name / Path(source).name
                fmu.write_bytes(archive.read(source))
            except KeyError:
                raise SystemFileError(f"{key}: source '{source}' is not in the archive") from None
            parameters: dict[str, Any] = {}
            for binding in element.findall("ssd:ParameterBindings/ssd:ParameterBinding", _NS):
                parameters.update(_parameter_values(archive, key, binding))
            components[name] = {"fmu": str(fmu), "parameters": parameters}
        for binding in system.findall("ssd:ParameterBindings/ssd:ParameterBinding", _NS):
            for full, value in _parameter_values(archive, f"{where}: system", binding).items():
                comp, _, pname = full.partition(".")
                if comp not in components:
                    raise SystemFileError(
                        f"{where}: system parameter '{full}': no component '{comp}'; "
                        f"expected comp.param with comp one of {sorted(components)}"
                    )
                components[comp]["parameters"][pname] = value
    connections = []
    for c in system.findall("ssd:Connections/ssd:Connection", _NS):
        ends = [c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector")]
        if None in ends:
            raise SystemFileError(
                f"{where}: connection {c.attrib}: a connector of the system itself is not supported; "
                "expected startElement and endElement"
            )
        connections.append(f"{ends[0]}.{ends[1]} -> {ends[2]}.{ends[3]}")
    experiment = root.find("ssd:DefaultExperiment", _NS)
    attrs = experiment.attrib if experiment is not None else {}
    start = float(attrs.get("startTime", 0.0))
    stop = float(attrs.get("stopTime", start + 1.0))
    base_step = root.find(".//osp:FixedStepAlgorithm", _NS)
    step = float(base_step.get("baseStepSize")) if base_step is not None else (stop - start) / 100
    experiment_data: dict[str, Any] = {"start": start, "stop": stop, "step": step, "scheme": "jacobi"}
    scheme = root.find(
        f"ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation[@type='{SCHEME_ANNOTATION}']/plumecosim:Scheme",
        _NS,
    )
    if scheme is not None:
        experiment_data["scheme"] = scheme.get("name", "jacobi")
        if scheme.get("order"):
            experiment_data["order"] = scheme.get("order").split()
    data = {"connections": connections, "experiment": experiment_data, "components": components}
    return system_from_data(path, text, data)
