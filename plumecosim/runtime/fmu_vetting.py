"""Vet an FMU's shared library before it is loaded in-process, so that no FMU can crash plumecosim.

:func:`vet_fmu` reads the FMU's ``binaries/<platform>/<modelIdentifier>.so`` from the archive and
checks its ELF header (class, byte order, machine, type) and that every program segment and section
lies inside the file: a truncated library would otherwise be mapped and kill the process with
SIGBUS. It also checks the model description's value references (:func:`alias_problems`): a
variable aliased with one of another causality would be read for the other. :func:`trial_load`
loads the library in a child process (a library whose loading crashes then fails there, not here);
``plumecosim validate`` uses it.
"""

from __future__ import annotations

import platform
import struct
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

from plumecosim.errors import PlumecosimError

PLATFORM = "linux64"
_MACHINES = {"x86_64": 62, "aarch64": 183}  # ELF e_machine of the host
_ET_DYN, _PT_LOAD, _SHT_NOBITS = 3, 1, 8
_vetted: dict[tuple[str, int, int], None] = {}


class FMUVetError(PlumecosimError):
    """An FMU whose shared library plumecosim cannot load (missing, another platform, damaged)."""


def alias_problems(description) -> list[str]:
    """Alias sets (variables of an fmpy ``ModelDescription`` that share a value reference and a base
    type, FMI 2.0) that hold more than one parameter or input, or a parameter or input together with
    a variable of another causality: the FMU would answer the value set for one as the other's.
    Outputs, locals and calculated parameters may alias each other, as Modelica tools export them.
    Returns one line per such set (empty: none)."""
    sets: dict[tuple[str, int], list] = {}
    for variable in description.modelVariables:
        sets.setdefault((variable.type, variable.valueReference), []).append(variable)
    problems = []
    for (kind, reference), variables in sorted(sets.items()):
        settable = [v for v in variables if v.causality in ("parameter", "input")]
        if len(settable) > 1 or (settable and len({v.causality for v in variables}) > 1):
            names = ", ".join(f"{v.name} ({v.causality})" for v in variables)
            problems.append(
                f"{kind} value reference {reference} is shared by {names}; expected a parameter or "
                "input to have a value reference of its own"
            )
    return problems


def _library_member(fmu: Path, archive: zipfile.ZipFile, model_identifier: str) -> str:
    member = f"binaries/{PLATFORM}/{model_identifier}.so"
    names = archive.namelist()
    if member in names:
        return member
    platforms = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2})
    found = f"it has binaries for {', '.join(platforms)} only" if platforms else "it has no binaries"
    raise FMUVetError(f"{fmu}: no {member}: {found}; expected a Co-Simulation FMU built for {PLATFORM}")


def check_elf(data: bytes, where: str) -> None:
    """Check that ``data`` is a whole ELF shared library for this machine; raise FMUVetError if not."""
    size = len(data)
    if size < 64 or data[:4] != b"\x7fELF":
        raise FMUVetError(f"{where}: not an ELF library (starts with {data[:4]!r}); expected a Linux .so")
    if data[4] != 2 or data[5] != 1:
        raise FMUVetError(f"{where}: ELF class {data[4]}, byte order {data[5]}; expected 2, 1 (64-bit LE)")
    e_type, e_machine = struct.unpack_from("<HH", data, 16)
    machine = _MACHINES.get(platform.machine())
    if machine is not None and e_machine != machine:
        raise FMUVetError(
            f"{where}: ELF machine {e_machine}; expected {machine} ({platform.machine()}, this computer)"
        )
    if e_type != _ET_DYN:
        raise FMUVetError(f"{where}: ELF type {e_type}; expected {_ET_DYN} (a shared library)")
    e_phoff, e_shoff = struct.unpack_from("<QQ", data, 32)
    e_phentsize, e_phnum, e_shentsize, e_shnum = struct.unpack_from("<HHHH", data, 54)

    def inside(offset: int, length: int, what: str) -> None:
        if offset + length > size:
            raise FMUVetError(
                f"{where}: {what} ends at byte {offset + length} but the file has {size} bytes "
                "(truncated or damaged); expected a complete library (rebuild or copy the FMU again)"
            )

    inside(e_phoff, e_phnum * e_phentsize, "the program header table")
    for k in range(e_phnum):
        p_type, _, p_offset = struct.unpack_from("<IIQ", data, e_phoff + k * e_phentsize)
        (p_filesz,) = struct.unpack_from("<Q", data, e_phoff + k * e_phentsize + 32)
        if p_type == _PT_LOAD:
            inside(p_offset, p_filesz, f"loadable segment {k}")
    if e_shoff:
        inside(e_shoff, e_shnum * e_shentsize, "the section header table")
        for k in range(e_shnum):
            base = e_shoff + k * e_shentsize
            (sh_type,) = struct.unpack_from("<I", data, base + 4)
            sh_offset, sh_size = struct.unpack_from("<QQ", data, base + 24)
            if sh_type != _SHT_NOBITS:
                inside(sh_offset, sh_size, f"section {k}")


def vet_fmu(fmu_path: str | Path, model_identifier: str) -> None:
    """Check the FMU's library for this platform before it is loaded (cached per file version).

    Raises
    ------
    FMUVetError
        Naming the FMU and what is wrong: no library for this platform, not ELF, wrong machine,
        truncated; value references aliased across causalities.
    """
    fmu = Path(fmu_path)
    stat = fmu.stat()
    key = (str(fmu.resolve()), stat.st_mtime_ns, stat.st_size)
    if key in _vetted:
        return
    try:
        with zipfile.ZipFile(fmu) as archive:
            member = _library_member(fmu, archive, model_identifier)
            data = archive.read(member)
    except (zipfile.BadZipFile, OSError) as error:
        raise FMUVetError(f"{fmu}: cannot read the archive ({error}); expected an FMU (a zip file)") from None
    check_elf(data, f"{fmu}: {member}")
    from fmpy import read_model_description

    problems = alias_problems(read_model_description(str(fmu)))
    if problems:
        raise FMUVetError(f"{fmu}: {problems[0]}")
    _vetted[key] = None


def trial_load(fmu_path: str | Path, model_identifier: str, timeout: float = 60.0) -> None:
    """Vet the FMU and load its library in a child process; raise FMUVetError if that fails."""
    fmu = Path(fmu_path)
    vet_fmu(fmu, model_identifier)
    with zipfile.ZipFile(fmu) as archive, tempfile.TemporaryDirectory(prefix="plumecosim-vet-") as tmp:
        library = archive.extract(f"binaries/{PLATFORM}/{model_identifier}.so", tmp)
        code = "import ctypes, sys; ctypes.CDLL(sys.argv[1])"
        try:
            child = subprocess.run(
                [sys.executable, "-I", "-S", "-c", code, library],
                capture_output=True,
                text=True,
                timeout=timeout,
            )
        except subprocess.TimeoutExpired:
            raise FMUVetError(f"{fmu}: loading its library took over {timeout:g} s") from None
    if child.returncode != 0:
        lines = child.stderr.strip().splitlines()
        reason = lines[-1] if lines else f"the loading process ended with {child.returncode}"
        if child.returncode < 0:
            reason = f"loading it killed the process with signal {-child.returncode}"
        raise FMUVetError(f"{fmu}: its library cannot be loaded: {reason}")


def vetting_problems(fmu_path: str | Path) -> list[str]:
    """What :func:`trial_load` finds wrong with the FMU's library, as a list (empty: none)."""
    from fmpy import read_model_description

    try:
        description = read_model_description(str(fmu_path))
        if description.coSimulation is None:
            return [f"{fmu_path}: not a Co-Simulation FMU"]
        if alias_problems(description):
            return alias_problems(description)
        trial_load(fmu_path, description.coSimulation.modelIdentifier)
    except FMUVetError as error:
        return [str(error).removeprefix(f"{fmu_path}: ")]
    return []
