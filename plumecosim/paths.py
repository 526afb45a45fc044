"""Where plumecosim finds its files: the models, the built FMUs, the scenarios and the hardware.

Every other module takes these paths from here. Two layouts are recognised:

- a source checkout (an editable install or a clone): ``models/``, ``scenarios/``, ``studies/``
  and ``hardware/`` beside the package, FMUs built into ``fmus/`` there;
- an installed wheel: the same folders shipped as package data in ``plumecosim/_data/``, FMUs
  built on first use into the user's cache, ``<user cache>/plumecosim/<version>/fmus``
  (platformdirs; ``XDG_CACHE_HOME`` moves it on Linux), the HIL firmware and emulator beside them
  in ``.../hardware``.

A system file's FMU path that points into the package's own ``fmus/`` folder (the scenarios'
``fmu = "../fmus/USV.fmu"``) means the built FMU in :data:`FMUS_DIR`: see :func:`fmu_path`.

Every shared library plumecosim compiles (each FMU's binary, the master's C step, the fluorometer
library of :mod:`plumecosim.physics.instruments`, verify's casadi functions as C) comes from
:func:`compiled_library`: one gcc line (:data:`CFLAGS`), one cache (:data:`LIBRARY_DIR`, keyed by the
sources, the flags and the compiler).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path

from plumecosim import __version__

PACKAGE_DIR = Path(__file__).resolve().parent

_CHECKOUT = PACKAGE_DIR.parent
#: True when running from a source checkout (the folders beside the package), False from a wheel
IN_CHECKOUT = (_CHECKOUT / "pyproject.toml").is_file() and (_CHECKOUT / "models").is_dir()
DATA_DIR = _CHECKOUT if IN_CHECKOUT else PACKAGE_DIR / "_data"
MODELS_DIR = DATA_DIR / "models"
SCENARIOS_DIR = DATA_DIR / "scenarios"
STUDIES_DIR = DATA_DIR / "studies"
HARDWARE_DIR = DATA_DIR / "hardware"
GLUE_DIR = PACKAGE_DIR / "toolchain" / "fmi_c"
DEFAULT_SCENARIO = SCENARIOS_DIR / "paper_case1.toml"
_PACKAGED_FMUS = DATA_DIR / "fmus"  # where the shipped scenarios' "../fmus/X.fmu" point


def _user_cache() -> Path:
    import platformdirs

    return Path(platformdirs.user_cache_dir("plumecosim")) / __version__ / "fmus"


FMUS_DIR = _PACKAGED_FMUS if IN_CHECKOUT else _user_cache()
#: where the HIL firmware ELF and the emulator are built: their source folders' ``build/`` in a
#: checkout, the user cache from a wheel (the package's folder may be read-only)
HARDWARE_BUILD_DIR = None if IN_CHECKOUT else _user_cache().parent / "hardware"
#: where :func:`compiled_library` keeps the shared libraries it compiled: ``build/libraries`` in a
#: checkout, ``<user cache>/plumecosim/<version>/libraries`` from a wheel; deleting it is safe
LIBRARY_DIR = _CHECKOUT / "build" / "libraries" if IN_CHECKOUT else _user_cache().parent / "libraries"
#: the Plume FMU's current files written from a scenario's CF netCDF (plumecosim.mission.currents),
#: named by their digest
CURRENTS_DIR = LIBRARY_DIR.parent / "currents"
#: the flags of every shared library compiled (a caller adds its own after them), and the libraries linked
CFLAGS = ("-O2", "-std=gnu99", "-fPIC", "-shared", "-Wall", "-Wno-unused-function", "-fno-math-errno")
LIBS = ("-lm",)


def compiler() -> Path | None:
    """The C compiler :func:`compiled_library` runs: ``$CC`` (default ``gcc``) found on the PATH, or None."""
    found = shutil.which(os.environ.get("CC", "gcc"))
    return None if found is None else Path(found)


def library_key(
    cc: Path, sources: Sequence[Path], include_dirs: Sequence[Path] = (), flags: Sequence[str] = ()
) -> str:
    """The cache key of a library: a digest of the compiler ``cc`` (its file's path, size and time), the
    flags, and the name and bytes of each source and of each header (``*.h``) beside a source or in an
    include folder. Folder paths are not in it: the same files compiled from another folder hit the
    cache."""
    real = Path(cc).resolve()
    stat = real.stat()
    digest = hashlib.sha256()
    for part in (str(real), str(stat.st_size), str(stat.st_mtime_ns), *CFLAGS, *flags, *LIBS):
        digest.update(part.encode() + b"\0")
    folders = dict.fromkeys([*(Path(s).parent for s in sources), *map(Path, include_dirs)])
    headers = sorted({h.name: h for folder in folders for h in folder.glob("*.h")}.items())
    for path in [*map(Path, sources), *(h for _, h in headers)]:
        digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def content_file(data: bytes, stem: str, folder: Path | None = None) -> Path:
    """``data`` written once into ``folder`` (default :data:`CURRENTS_DIR`, the cache of the plume's
    input files) as ``<stem>-<digest>.bin``: a changed content is a new file, never a stale one;
    written under a temporary name and renamed, so two runs writing it at once both get a whole
    file."""
    folder = Path(CURRENTS_DIR if folder is None else folder)
    path = folder / f"{stem}-{hashlib.sha256(data).hexdigest()[:20]}.bin"
    if path.is_file() and path.stat().st_size == len(data):
        return path
    folder.mkdir(parents=True, exist_ok=True)
    temporary = folder / f".{path.name}.{os.getpid()}"
    temporary.write_bytes(data)
    temporary.replace(path)
    return path


def compiled_library(
    name: str,
    sources: Sequence[Path],
    include_dirs: Sequence[Path] = (),
    flags: Sequence[str] = (),
    *,
    error: Callable[[str], Exception],
    cache_dir: Path | None = None,
) -> Path:
    """The shared library ``<cache_dir>/<name>-<key>.so`` of ``sources``, compiled now if the cache has
    none: ``$CC`` (:func:`compiler`) with :data:`CFLAGS`, then ``flags``, ``-I`` each of
    ``include_dirs``, the sources and :data:`LIBS`. The key is :func:`library_key`; ``cache_dir``
    defaults to :data:`LIBRARY_DIR`. The library is written under a temporary name and renamed into
    place: a process never sees part of one, and two that compile it at once both get a whole one.

    Raises
    ------
    error
        ``error(message)``, the caller's error class (this layer defines none), with a one-line message
        that starts with ``name``: no compiler on the PATH, a cache folder that cannot be written, or
        the source and the first error line of the compiler.
    """
    sources = [Path(s) for s in sources]
    cc = compiler()
    if cc is None:
        cc_name = os.environ.get("CC", "gcc")
        raise error(f"{name}: C compiler '{cc_name}' not found on PATH; install gcc (or set CC)")
    folder = LIBRARY_DIR if cache_dir is None else Path(cache_dir)
    library = folder / f"{name}-{library_key(cc, sources, include_dirs, flags)}.so"
    if library.is_file():
        return library
    includes = [f"-I{d}" for d in include_dirs]
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix=f".{name}-", dir=folder) as tmp:
            partial = Path(tmp) / library.name
            command = [str(cc), *CFLAGS, *flags, *includes, *map(str, sources), "-o", str(partial), *LIBS]
            result = subprocess.run(command, capture_output=True, text=True)
            if result.returncode == 0:
                os.replace(partial, library)
    except OSError as failure:
        raise error(f"{name}: cannot compile into {folder}: {failure}") from None
    if result.returncode != 0:
        raise error(f"{name}: {_compile_failure(sources, include_dirs, result)}")
    return library


def _compile_failure(sources: list[Path], include_dirs: Sequence[Path], result) -> str:
    """``compiling <source> failed: <the compiler's first error line>``, without the folders' paths."""
    lines = [line.strip() for line in result.stderr.splitlines() if line.strip()]
    markers = (": error:", ": fatal error:", "undefined reference")
    errors = [line for line in lines if any(m in line for m in markers)] or [
        line for line in lines if "error" in line
    ]
    first = (errors or lines or [f"exit status {result.returncode}"])[0]
    for folder in sorted(
        {str(s.parent) for s in sources} | set(map(str, include_dirs)), key=len, reverse=True
    ):
        first = first.replace(folder + os.sep, "")
    named = [s.name for s in sources if first.startswith(s.name + ":")]
    return f"compiling {', '.join(named or [s.name for s in sources])} failed: {first}"


def fmu_path(path: Path) -> Path:
    """The file an FMU path of a system file stands for.

    A path into the package's own ``fmus/`` folder is the FMU of that name in :data:`FMUS_DIR`
    (the same folder in a checkout, the user cache in an installed wheel); any other path is itself.

    Examples
    --------
    >>> fmu_path(_PACKAGED_FMUS / "USV.fmu") == FMUS_DIR / "USV.fmu"
    True
    >>> fmu_path(Path("/elsewhere/My.fmu"))
    PosixPath('/elsewhere/My.fmu')
    """
    return FMUS_DIR / path.name if is_package_fmu(path) else path


def is_package_fmu(path: Path) -> bool:
    """True if ``path`` (resolved) names one of the package's own FMUs (``fmus/X.fmu`` beside the
    bundled scenarios)."""
    return path.parent == _PACKAGED_FMUS


def fmu_file(folder: Path, given: str) -> Path:
    """The FMU that ``fmu = given`` in a system file in ``folder`` stands for: the path relative to
    the folder (:func:`fmu_path`), or, for a bare name (``"USV.fmu"``) with no such file beside the
    system file, the package's FMU of that name in :data:`FMUS_DIR` (so a user's own scenario finds
    the built FMUs wherever it lies)."""
    path = fmu_path((folder / given).resolve())
    if not path.is_file() and Path(given).name == given:
        return FMUS_DIR / given
    return path
