"""Real-time pacing of a run: an observer of :class:`plumecosim.runtime.master.FixedStepMaster`.

The master computes as fast as it can; :class:`RealtimePacer` holds it back so that macro step
``k`` (from ``t_k = t0 + k*h`` to ``t_{k+1}``) starts no earlier than its absolute wall-clock
deadline ``w0 + k*h/factor``, ``w0`` being the wall time at the start of the loop and ``factor``
the real-time factor (2.0: twice as fast as real time). Deadlines come from the integer step
count, never from accumulated sleeps, so a late step does not shift the ones after it: the run
catches up.

Per step it records

``lateness``
    how late the step started after its deadline, s (the wake-up jitter of the sleep, or the
    delay left by an overrun of the step before);
``margin``
    the deadline of the next step minus the time the step finished, s (negative: an overrun,
    the step's computation did not fit in ``h/factor``).

On an overrun (``margin < -tolerance``) it warns (:class:`RealtimeWarning`, the first time and
a count at the end) or aborts the run (:class:`RealtimeOverrunError`, a
:class:`~plumecosim.runtime.master.MasterError`: the master stops with status ``failed`` and keeps what
was recorded). At the end it writes ``realtime.csv`` (one row per step) into ``out_dir``, if
given, and :meth:`RealtimePacer.summary` gives p50 / p99 / max of both figures and the overrun
count.

Examples
--------
>>> pacer = realtime_observer(factor=1.0, on_overrun="warn")
>>> # FixedStepMaster(system, components, observers=[pacer]).run(out_dir)   # paced run
>>> # pacer.summary()["lateness_p99_s"]
"""

from __future__ import annotations

import time as wall_clock
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from plumecosim.runtime.master import MasterError

if TYPE_CHECKING:
    from plumecosim.runtime.observers import MasterView

CSV_NAME = "realtime.csv"
ON_OVERRUN = ("warn", "abort")


class RealtimeWarning(RuntimeWarning):
    """A macro step that did not finish before the next step's wall-clock deadline."""


class RealtimeOverrunError(MasterError):
    """A run aborted because a macro step overran its real-time deadline."""


class RealtimePacer:
    """Observer that paces the master's macro steps to the wall clock on absolute deadlines.

    Parameters
    ----------
    factor : float
        Real-time factor: simulated seconds per wall-clock second (1.0 is real time).
    on_overrun : str
        ``"warn"`` (default) or ``"abort"``.
    tolerance : float
        An overrun is a step finishing more than ``tolerance`` seconds after the next deadline, s.
    out_dir : str or Path, optional
        Folder to write ``realtime.csv`` into at the end of the run.
    clock, sleep : callable
        Monotonic clock (s) and sleep function; defaults ``time.perf_counter`` and ``time.sleep``.
    """

    def __init__(
        self,
        factor: float = 1.0,
        on_overrun: str = "warn",
        tolerance: float = 0.0,
        out_dir: str | Path | None = None,
        clock: Callable[[], float] = wall_clock.perf_counter,
        sleep: Callable[[float], None] = wall_clock.sleep,
    ) -> None:
        if not (isinstance(factor, int | float) and np.isfinite(factor) and factor > 0):
            raise ValueError(f"factor = {factor!r}: expected a positive real-time factor")
        if on_overrun not in ON_OVERRUN:
            raise ValueError(f"on_overrun = {on_overrun!r}: expected one of {ON_OVERRUN}")
        if not tolerance >= 0:
            raise ValueError(f"tolerance = {tolerance!r}: expected a non-negative time in seconds")
        self.factor = float(factor)
        self.on_overrun = on_overrun
        self.tolerance = float(tolerance)
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.clock = clock
        self.sleep = sleep
        self.csv_path: Path | None = None
        self.lateness = np.zeros(0)
        self.margin = np.zeros(0)
        self.overruns = 0
        self._steps = 0

    def _deadline(self, k: int) -> float:
        return self._w0 + k * self._h / self.factor

    def on_start(self, master: MasterView) -> None:
        """Take the wall time of the start; step 0 starts now (its lateness is 0)."""
        n = master.system.n_steps
        self._h = master.system.step
        self._t0 = master.system.start
        self.lateness = np.zeros(n)
        self.margin = np.full(n, np.nan)
        self.overruns = 0
        self._steps = 0
        self._warned = False
        self._w0 = self.clock()

    def on_step(self, t: float, k: int, master: MasterView) -> None:
        """Step ``k - 1`` has finished: record its margin, then wait for step ``k``'s deadline."""
        deadline = self._deadline(k)
        now = self.clock()
        margin = deadline - now
        self.margin[k - 1] = margin
        self._steps = k
        if margin < -self.tolerance:
            self.overruns += 1
            message = (
                f"real-time overrun: step {k - 1} (t = {t - self._h:.6g} s) finished "
                f"{-margin * 1e3:.3f} ms after its deadline (step {self._h / self.factor * 1e3:.6g} ms "
                f"of wall time at factor {self.factor:g})"
            )
            if self.on_overrun == "abort":
                raise RealtimeOverrunError(f"{message}; the run stops (on_overrun = 'abort')")
            if not self._warned:
                warnings.warn(message + "; further overruns are counted", RealtimeWarning, stacklevel=2)
                self._warned = True
        if margin > 0:  # also after the last step: the run ends at its stop time's deadline
            self.sleep(margin)
        if k < len(self.lateness):
            self.lateness[k] = self.clock() - deadline

    def on_end(self, master: MasterView) -> None:
        """Warn with the overrun count and write ``realtime.csv`` (if ``out_dir`` was given)."""
        if self.overruns and self.on_overrun == "warn":
            warnings.warn(
                f"real-time pacing: {self.overruns} of {self._steps} steps overran their deadline",
                RealtimeWarning,
                stacklevel=2,
            )
        if self.out_dir is not None:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            self.csv_path = self.out_dir / CSV_NAME
            self.write_csv(self.csv_path)

    def write_csv(self, path: str | Path) -> None:
        """Write one row per completed step: step, t (s), deadline (s of wall time), lateness, margin."""
        n = self._steps
        k = np.arange(n)
        table = np.column_stack(
            [
                k,
                self._t0 + k * self._h,
                k * self._h / self.factor,
                self.lateness[:n],
                self.margin[:n],
                (self.margin[:n] < -self.tolerance).astype(int),
            ]
        )
        np.savetxt(
            path,
            table,
            delimiter=",",
            fmt=["%d", "%.9g", "%.9g", "%.9e", "%.9e", "%d"],
            header="step,time_s,deadline_s,lateness_s,margin_s,overrun",
            comments="",
        )

    def summary(self) -> dict[str, float | int]:
        """p50 / p99 / max of the start lateness, p1 / min of the margin (s), overruns and steps."""
        n = self._steps
        lateness, margin = self.lateness[:n], self.margin[:n]

        def percentile(values: np.ndarray, q: float) -> float:
            return float(np.percentile(values, q)) if n else float("nan")

        return {
            "steps": int(n),
            "overruns": int(self.overruns),
            "factor": self.factor,
            "lateness_p50_s": percentile(lateness, 50),
            "lateness_p99_s": percentile(lateness, 99),
            "lateness_max_s": percentile(lateness, 100),
            "margin_p50_s": percentile(margin, 50),
            "margin_p1_s": percentile(margin, 1),
            "margin_min_s": percentile(margin, 0),
        }


def realtime_observer(
    factor: float = 1.0, on_overrun: str = "warn", out_dir: str | Path | None = None
) -> RealtimePacer:
    """A :class:`RealtimePacer` for ``FixedStepMaster(..., observers=[...])``.

    Parameters
    ----------
    factor : float
        Real-time factor (simulated seconds per wall-clock second).
    on_overrun : str
        ``"warn"`` or ``"abort"``.
    out_dir : str or Path, optional
        Folder for ``realtime.csv``.
    """
    return RealtimePacer(factor, on_overrun, out_dir=out_dir)
