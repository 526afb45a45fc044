"""The one rule that turns a run's seed into the seeds of its stochastic components.

A *seed parameter* is an Integer parameter named ``seed`` or ending in ``_seed`` (the Sensor FMU's
``seed``, the HIL sensor's ``fault_seed``). ``plumecosim run --seed S`` sets every seed parameter
``comp.param`` of the run to :func:`component_seed` ``(S, "comp.param")``: each component draws
its own stream, the same ``S`` gives the same bits, a different ``S`` different numbers. Without
``--seed`` the system file's values stand. The run's seed is written into the results' metadata
(``seed``, -1 when not given) and each seed parameter's value is in the recorded parameters.
"""

from __future__ import annotations

import zlib

from plumecosim.runtime.system import System, apply_overrides
from plumecosim.schema import Override

_MULTIPLIER = 2654435761  # Knuth's multiplicative hash constant: spreads consecutive seeds apart


def component_seed(seed: int, name: str) -> int:
    """The seed of seed parameter ``name`` (``"comp.param"``) in a run with seed ``seed``, in [0, 2**31).

    Examples
    --------
    >>> component_seed(7, "sensor.seed") == component_seed(7, "sensor.seed")
    True
    >>> component_seed(7, "sensor.seed") != component_seed(8, "sensor.seed")
    True
    >>> component_seed(7, "sensor.seed") != component_seed(7, "hil.fault_seed")
    True
    """
    return (seed * _MULTIPLIER + zlib.crc32(name.encode())) % 2**31


def seed_parameters(system: System) -> list[str]:
    """Every seed parameter of ``system`` as ``"comp.param"``."""
    return [
        f"{comp}.{name}"
        for comp, variables in system.variables.items()
        for name, info in variables.items()
        if info.type == "Integer"
        and info.causality == "parameter"
        and (name == "seed" or name.endswith("_seed"))
    ]


def apply_seed(system: System, seed: int | None) -> System:
    """``system`` with every seed parameter set from the run's ``seed`` (unchanged if None)."""
    if seed is None:
        return system
    return apply_overrides(
        system,
        [Override(name, component_seed(seed, name), f"seed {seed}") for name in seed_parameters(system)],
    )
