"""casadi functions of verify's loops as compiled C: the same expressions, evaluated without
casadi's virtual machine (:func:`compiled`)."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "plumecosim" / "verify"


def compiled(function: ca.Function) -> ca.Function:
    """``function`` as compiled C (casadi's ``CodeGenerator``, gcc ``-O2`` as the FMUs), loaded as a casadi
    external: the same expressions, evaluated without casadi's virtual machine. Cached in the user
    cache by the code's digest; without gcc on the PATH the function itself is returned."""
    generator = ca.CodeGenerator(f"{function.name()}.c", {"with_header": False})
    generator.add(function)
    code = generator.dump()
    flags = ["-O2", "-fno-math-errno", "-fPIC", "-shared"]
    digest = hashlib.sha256((ca.__version__ + " ".join(flags) + code).encode()).hexdigest()[:16]
    path = _cache_dir() / f"{function.name()}-{digest}.so"
    if not path.exists():
        gcc = shutil.which(os.environ.get("CC", "gcc"))
        if gcc is None:
            return function
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=path.parent) as tmp:
            source, partial = Path(tmp) / f"{function.name()}.c", Path(tmp) / path.name
            source.write_text(code)
            command = [gcc, *flags, str(source), "-o", str(partial), "-lm"]
            if subprocess.run(command, capture_output=True, text=True).returncode != 0:
                return function
            os.replace(partial, path)
    return ca.external(function.name(), str(path))
