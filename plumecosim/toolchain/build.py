"""Build real FMI 2.0 Co-Simulation FMUs from ``models/<name>/``.

For each model: run its optional generator (casadi code generation), write
``modelDescription.xml``, ``variables.h`` and ``variables.c`` from the variable table, compile the
shared glue with the model sources against fmpy's FMI headers (:func:`plumecosim.paths.compiled_library`:
its gcc line and its cache), and zip ``modelDescription.xml``, ``binaries/linux64/<Name>.so`` and
``sources/`` into
``<FMUS_DIR>/<Name>.fmu`` (``fmus/`` in a checkout, the user cache in an installed wheel: see
:mod:`plumecosim.paths`). A model whose inputs (all source texts and flags) did not change is not
rebuilt.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import importlib.util
import os
import shutil
import sys
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path

from plumecosim.errors import EXIT_BUILD_ERROR, PlumecosimError
from plumecosim.paths import CFLAGS, FMUS_DIR, GLUE_DIR, LIBS, MODELS_DIR, PACKAGE_DIR, compiled_library
from plumecosim.toolchain.model_table import (
    ModelTable,
    load_model_table,
    model_description_xml,
    variables_header,
    variables_source,
)

# fmpy ships the FMI headers; found without importing it (``plumecosim build`` stays light)
FMI_HEADERS = Path(importlib.util.find_spec("fmpy").origin).parent / "c-code"
FMI_HEADER_FILES = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")


class BuildError(PlumecosimError, RuntimeError):
    """A model that could not be built; the message starts with the model's name."""

    exit_code = EXIT_BUILD_ERROR


def generate_casadi_c(functions, file_name: str, out_dir: Path) -> Path:
    """Write the C code of casadi ``functions`` (with header) into ``out_dir/file_name``.

    Each casadi ``Function`` becomes a C function of the same name, callable from a model as
    ``name(arg, res, iw, w, mem)``; ``name_work`` gives its work-array sizes.
    """
    import casadi

    generator = casadi.CodeGenerator(file_name, {"with_header": True, "casadi_real": "double"})
    for function in functions:
        generator.add(function)
    out_dir.mkdir(parents=True, exist_ok=True)
    generator.generate(str(out_dir) + os.sep)
    return out_dir / file_name


def model_dirs(models_dir: Path = MODELS_DIR) -> list[Path]:
    """Every folder under ``models_dir`` that holds a ``model.toml``."""
    return sorted(p.parent for p in models_dir.glob("*/model.toml"))


def _run_generator(table: ModelTable, model_dir: Path, out_dir: Path) -> list[str]:
    if not table.generator:
        return []
    script = model_dir / table.generator
    spec = importlib.util.spec_from_file_location(f"plumecosim_generator_{table.name}", script)
    if spec is None or spec.loader is None:
        raise BuildError(f"{table.name}: generator {script} cannot be loaded")
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
        files = module.generate(out_dir)
    except Exception as error:  # a generator's failure is a build error of this model
        raise BuildError(f"{table.name}: generator {script.name} failed: {error}") from error
    return [Path(f).name for f in files]


def build_model(
    model_dir: Path,
    fmus_dir: Path = FMUS_DIR,
    force: bool = False,
    on_compile: Callable[[str], None] | None = None,
) -> tuple[Path, bool]:
    """Build one model; return ``(fmu_path, rebuilt)``; ``on_compile(name)`` is called before compiling.

    Up to date (nothing generated, nothing imported) when the inputs' digest (:func:`_input_digest`)
    matches the last build's; else the sources are generated and the FMU is rebuilt if they changed.
    """
    model_dir = Path(model_dir)
    inputs = _input_digest(model_dir)
    input_stamp = fmus_dir / ".build" / f"{model_dir.name}.inputs"
    if not force and input_stamp.is_file():
        digest_text, _, fmu_name = input_stamp.read_text().partition(" ")
        if digest_text == inputs and (fmus_dir / fmu_name).is_file():
            return fmus_dir / fmu_name, False
    fmu_path, rebuilt = _build_model(model_dir, fmus_dir, force, on_compile)
    input_stamp.parent.mkdir(parents=True, exist_ok=True)
    input_stamp.write_text(f"{inputs} {fmu_path.name}")
    return fmu_path, rebuilt


def _input_digest(model_dir: Path) -> str:
    """Digest of everything a build reads: the model's folder, the package's physics and toolchain
    sources (generators import them), the FMI headers, the flags and the casadi version."""
    digest = hashlib.sha256(" ".join([*CFLAGS, *LIBS]).encode() + _casadi_version().encode())
    folders = (model_dir, PACKAGE_DIR / "physics", PACKAGE_DIR / "toolchain")
    files = [f for folder in folders for f in sorted(folder.rglob("*")) if f.is_file() and f.suffix != ".pyc"]
    for path in [*files, *(FMI_HEADERS / name for name in FMI_HEADER_FILES)]:
        digest.update(str(path).encode() + path.read_bytes())
    return digest.hexdigest()


def _casadi_version() -> str:
    try:
        return importlib.metadata.version("casadi")
    except importlib.metadata.PackageNotFoundError:
        return ""


def _build_model(
    model_dir: Path, fmus_dir: Path, force: bool, on_compile: Callable[[str], None] | None
) -> tuple[Path, bool]:
    table = load_model_table(model_dir / "model.toml")
    fmus_dir.mkdir(parents=True, exist_ok=True)
    fmu_path = fmus_dir / f"{table.name}.fmu"
    with tempfile.TemporaryDirectory(prefix=f"plumecosim-{table.name}-") as tmp:
        src = Path(tmp) / "sources"
        src.mkdir()
        generated = _run_generator(table, model_dir, src)
        for name in table.sources:
            path = model_dir / name
            if not path.exists():
                raise BuildError(f"{table.name}: source '{name}' listed in model.toml does not exist")
            shutil.copy(path, src / path.name)
        for header in model_dir.glob("*.h"):
            shutil.copy(header, src / header.name)
        for name in ("fmi2_glue.c", "model.h"):
            shutil.copy(GLUE_DIR / name, src / name)
        for name in FMI_HEADER_FILES:
            shutil.copy(FMI_HEADERS / name, src / name)
        (src / "variables.h").write_text(variables_header(table))
        (src / "variables.c").write_text(variables_source(table))
        c_files = [
            "fmi2_glue.c",
            "variables.c",
            *[Path(s).name for s in table.sources],
            *[g for g in generated if g.endswith(".c")],
        ]
        description = model_description_xml(table, c_files)
        digest = hashlib.sha256()
        for path in sorted(src.iterdir()):
            digest.update(path.name.encode() + path.read_bytes())
        digest.update(description.encode() + " ".join([*CFLAGS, *table.cflags, *LIBS]).encode())
        stamp = fmus_dir / ".build" / f"{table.name}.sha256"
        if not force and fmu_path.exists() and stamp.exists() and stamp.read_text() == digest.hexdigest():
            return fmu_path, False
        if on_compile is not None:
            on_compile(table.name)
        binary = compiled_library(
            table.name, [src / f for f in c_files], [src], table.cflags, error=BuildError
        )
        partial = fmus_dir / f".{table.name}.fmu.partial"
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as fmu:
            fmu.writestr("modelDescription.xml", description)
            fmu.write(binary, f"binaries/linux64/{table.name}.so")
            for path in sorted(src.iterdir()):
                fmu.write(path, f"sources/{path.name}")
        os.replace(partial, fmu_path)
        stamp.parent.mkdir(exist_ok=True)
        stamp.write_text(digest.hexdigest())
    return fmu_path, True


def build_all(
    models_dir: Path = MODELS_DIR,
    fmus_dir: Path = FMUS_DIR,
    force: bool = False,
    names: list[str] | None = None,
    on_compile: Callable[[str], None] | None = None,
) -> list[tuple[Path, bool]]:
    """Build every model (or those named); return ``(fmu_path, rebuilt)`` per model.

    ``on_compile(name)`` is called before a model is compiled (not for one that is up to date).
    """
    results = []
    for model_dir in model_dirs(models_dir):
        if (
            names
            and model_dir.name not in names
            and load_model_table(model_dir / "model.toml").name not in names
        ):
            continue
        results.append(build_model(model_dir, fmus_dir, force, on_compile))
    return results


def say_compiling(name: str) -> None:
    """Tell the user on stderr that a model is being compiled (a build takes seconds per model)."""
    print(f"plumecosim: building {name}.fmu into {FMUS_DIR} ...", file=sys.stderr, flush=True)


def build_on_first_use() -> None:
    """Build the models into :data:`FMUS_DIR` because a system file needs an FMU not built yet."""
    print(f"plumecosim: first use: building the FMUs from {MODELS_DIR} (about a minute)", file=sys.stderr)
    build_all(on_compile=say_compiling)
