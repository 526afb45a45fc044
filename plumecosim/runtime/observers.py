"""What observers and manipulators of a run see and implement (the master calls them; see
:class:`~plumecosim.runtime.components.Component` for the call order)."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from plumecosim.runtime.system import System


class MasterView(Protocol):
    """The part of :class:`~plumecosim.runtime.master.FixedStepMaster` an observer may read."""

    system: System
    time: float
    values: np.ndarray
    status: str
    error: str | None
    wall_time: float

    def signal_index(self, signals: list[str]) -> np.ndarray: ...


class Observer(Protocol):
    """Watches a run: called at the start, after every base step and at the end (also after a failure).

    An observer may also define ``on_initialization(name, fraction, master)``: it is then called
    between the slices of a component's long initialization (before ``on_start``).
    """

    def on_start(self, master: MasterView) -> None: ...

    def on_step(self, t: float, k: int, master: MasterView) -> None: ...

    def on_end(self, master: MasterView) -> None: ...


class Manipulator(Protocol):
    """Changes a run: called before every base step; may call the master's ``override_input``."""

    def before_step(self, t: float, k: int, master: MasterView) -> None: ...
