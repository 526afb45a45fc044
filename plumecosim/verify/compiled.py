"""casadi functions of verify's loops as compiled C: the same expressions, evaluated without
casadi's virtual machine (:func:`compiled`)."""

from __future__ import annotations

import tempfile
from pathlib import Path

import casadi as ca

from plumecosim.paths import compiled_library


def compiled(function: ca.Function) -> ca.Function:
    """``function`` as compiled C (casadi's ``CodeGenerator``, the FMUs' gcc line), loaded as a casadi
    external: the same expressions, evaluated without casadi's virtual machine. Compiled once into
    the library cache (:func:`plumecosim.paths.compiled_library`, keyed by the code); without gcc on
    the PATH (or code that does not compile) the function itself is returned."""
    generator = ca.CodeGenerator(f"{function.name()}.c", {"with_header": False})
    generator.add(function)
    with tempfile.TemporaryDirectory(prefix="plumecosim-verify-") as tmp:
        source = Path(tmp) / f"{function.name()}.c"
        source.write_text(generator.dump())
        try:
            library = compiled_library(function.name(), [source], error=RuntimeError)
        except RuntimeError:  # no compiler: casadi's virtual machine evaluates the same expressions
            return function
    return ca.external(function.name(), str(library))
