"""plumecosim: co-simulation of autonomous ocean-plume tracking with an unmanned surface vessel.

The public API, imported on first use (so that ``import plumecosim`` and ``plumecosim --help`` stay
light): :func:`load_system` and :func:`apply_overrides` (system files), :class:`FixedStepMaster`
(the master), :class:`RunResult` (what a run returns), :func:`run_scenario` (a mission with its
figures and metrics), :func:`run_verify` and :class:`VerifyConfig` (the symbolic checks), and
:class:`PlumecosimError` (the base of every error the package raises on purpose).

Subpackages, each importing only from the layers before it (``tests/test_layering.py``)::

    errors, paths            the exception base class; where the files are
    physics                  casadi models of the vessel and the controller, exact plumes, instruments
    toolchain                variable tables, FMU build, the shared FMI 2.0 C glue
    runtime                  component contract, FMU/Python components, system files, master, recorder
    mission, verify, hil     scenario runs and figures; symbolic checks; hardware in the loop
    studies                  sweeps and Monte Carlo studies on Dask
    cli                      the command line
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_PUBLIC = {
    "load_system": "plumecosim.runtime.system",
    "apply_overrides": "plumecosim.runtime.system",
    "FixedStepMaster": "plumecosim.runtime.master",
    "RunResult": "plumecosim.runtime.results",
    "run_scenario": "plumecosim.mission.scenario",
    "run_verify": "plumecosim.verify.run",
    "VerifyConfig": "plumecosim.verify.config",
    "PlumecosimError": "plumecosim.errors",
}
__all__ = ["__version__", *_PUBLIC]


def __getattr__(name: str):
    if name in _PUBLIC:
        return getattr(importlib.import_module(_PUBLIC[name]), name)
    raise AttributeError(f"module 'plumecosim' has no attribute {name!r}")
