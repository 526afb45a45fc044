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
"""

from __future__ import annotations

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
