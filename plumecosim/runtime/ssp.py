"""Write a system as an SSP 1.0 archive (``.ssp``) or as an OSP system structure, so other masters
(libcosim, fmpy's SSP runner, OMSimulator) can run the same system.

Only FMU components can be exported; a Python component raises a :class:`SystemFileError`, and so
does a decimated component in SSP (SSP 1.0 has no per-component step; the OSP structure keeps it).
"""

from __future__ import annotations

import shutil
import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

from plumecosim.runtime.system import System, SystemFileError

_SSD_NS = (
    'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
    'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
    'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
    'xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations"'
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
        '    <ssd:Annotations><ssc:Annotation type="com.opensimulationplatform"><osp:Algorithm>'
        f'<osp:FixedStepAlgorithm baseStepSize="{system.step!r}"/></osp:Algorithm></ssc:Annotation>'
        "</ssd:Annotations>",
        "  </ssd:DefaultExperiment>",
        "</ssd:SystemStructureDescription>",
        "",
    ]
    return "\n".join(lines)


def write_ssp(system: System, path: str | Path) -> Path:
    """Write ``path`` (``.ssp``): ``SystemStructure.ssd`` and the FMUs under ``resources/``."""
    path = Path(path)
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
        for fmu in dict.fromkeys(fmus.values()):
            archive.write(fmu, f"resources/{fmu.name}")
    return path


def write_osp(system: System, folder: str | Path) -> Path:
    """Write ``folder/OspSystemStructure.xml`` with copies of the FMUs; return the XML's path.

    Per-component decimation becomes the simulator's ``stepSize``.
    """
    folder = Path(folder)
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
    return out
