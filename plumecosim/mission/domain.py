"""A domain that keeps the mission: leaving the Plume FMU's modelled water is an event, never a silent 0.

The Plume FMU computes the field on a fixed box ``[x_min, x_max] x [y_min, y_max]`` and reads 0
outside it; its output ``outside_domain`` counts the sampled points (four sensors, the vessel)
that are outside (``models/plume/readme.md``, "Domain"). Here:

- :func:`domain_record_overrides`: a scenario run records ``plume.outside_domain`` whatever its
  ``[record]`` lists (:func:`plumecosim.mission.scenario.prepare_scenario`);
- :func:`report_domain_exit`: a run that left the box ends with status ``left_domain`` and a
  one-line reason naming the time and the vessel's position (the metrics themselves,
  ``domain_exit_time_s`` and ``outside_domain_fraction``, are
  :func:`plumecosim.mission.metrics.domain_exit`'s);
- :func:`sized_domain`: with ``[scenario] domain = "auto"``, the box grown (at the same ``dx``) to
  the one :func:`estimate_domain` says holds the mission;
- :func:`estimate_domain`: before a run (``plumecosim validate``), whether the tracked level curve
  will reach the box's edge by the stop time, from the plume's exact open-water solution (the
  source, its drift and schedule, the spin-up, a puff, the turning current and the diffusivity of
  the scenario), and the box that would hold it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plumecosim.mission.metrics import (
    OUTSIDE_DOMAIN,
    left_domain_reason,
    metrics_transient,
)
from plumecosim.physics.usv import DEFAULT_SENSOR_OFFSET_X, DEFAULT_SENSOR_OFFSET_Y
from plumecosim.runtime.system import System, apply_overrides
from plumecosim.schema import Field, Override

#: the status of a run whose sensors or vessel left the plume's domain (:func:`report_domain_exit`)
LEFT_DOMAIN = "left_domain"
#: ``[scenario] domain``: the plume's box as the file sets it, or ``"auto"``: grown to the box
#: :func:`estimate_domain` says holds the mission (:func:`sized_domain`)
DOMAIN_SETTING = Field(
    str,
    "the plume's box: as the file sets it, or auto: grown to hold the mission",
    "file",
    choices=("file", "auto"),
)


#: m of water the box keeps about the vessel's start (:func:`estimate_domain`): room to turn from any
#: start heading (the hull's turning circle at top speed, 2 m/s over 0.46 rad/s, is 8.7 m across)
VESSEL_ROOM = 10.0


#: the dye the propellers' jets mixed beneath the dye layer (ppb m2, models/plume/readme.md)
MIXED_DOWN = "plume.mass_mixed_down"


def _has_domain_flag(system: System) -> bool:
    return "outside_domain" in system.variables.get("plume", {})


def box_of(system: System) -> tuple[float, float, float, float]:
    """The plume's domain ``(x_min, x_max, y_min, y_max)``, m, as the run uses it."""
    return tuple(float(system.parameter("plume", n)) for n in ("x_min", "x_max", "y_min", "y_max"))


def domain_record_overrides(system: System) -> list[Override]:
    """The override that adds ``plume.outside_domain`` (and, with the propellers' jets on,
    ``plume.mass_mixed_down``) to a scenario's ``[record] signals`` when they are listed and leave it
    out (an empty list records every signal already); none when the Plume FMU has no such output."""
    signals = list(system.record_signals)
    wanted = [OUTSIDE_DOMAIN] if _has_domain_flag(system) else []
    plume = system.variables.get("plume", {})
    if "wash" in plume and bool(system.parameter("plume", "wash")):
        wanted.append(MIXED_DOWN)
    missing = [name for name in wanted if name not in signals]
    if not signals or "plume.*" in signals or not missing:
        return []
    return [
        Override("record.signals", [*signals, *missing], "the plume's domain flag (and jets' mass) recorded")
    ]


def report_domain_exit(metrics: dict, signals: dict, system: System) -> None:
    """Status ``left_domain``, with :func:`~plumecosim.mission.metrics.left_domain_reason` as
    ``error``, for a run that would otherwise end ``ok`` and whose sensors or vessel left the
    plume's domain (``metrics["domain_exit_time_s"]`` not None)."""
    exit_time = metrics.get("domain_exit_time_s")
    if metrics.get("status") != "ok" or exit_time is None:
        return
    t = np.asarray(signals["time"], float)
    k = int(np.argmax(np.asarray(signals[OUTSIDE_DOMAIN]) > 0))
    position = (float(np.asarray(signals["usv.x"])[k]), float(np.asarray(signals["usv.y"])[k]))
    metrics["status"] = LEFT_DOMAIN
    metrics["error"] = left_domain_reason(
        float(t[k]), metrics["outside_domain_fraction"], position, box_of(system)
    )


@dataclass(frozen=True)
class OpenWaterPlume:
    """The Plume FMU's field without its box: the exact solution of ``c_t + v.grad c = k lap c`` for
    its source (``q`` at ``source``, drifting by ``drift`` from ``t0``, releasing for ``on <= t <
    off`` and through the ``spinup`` before ``t0`` at ``source``, as the FMU does), its Gaussian puff
    at ``t0`` and its current (``current`` at ``t0``, turning at ``turn_rate``): every release
    carried by the current and spread by the diffusivity ``k``, summed over ``nodes``
    Gauss-Legendre points in the log of the age (an estimate: a few per mille, enough for where a
    curve lies)."""

    q: float
    k: float
    current: tuple[float, float]
    turn_rate: float
    t0: float
    spinup: float
    source: tuple[float, float]
    drift: tuple[float, float]
    on: float
    off: float
    puff_mass: float = 0.0
    puff: tuple[float, float] = (0.0, 0.0)
    puff_width: float = 1.0
    nodes: int = 100

    @classmethod
    def of(cls, system: System) -> OpenWaterPlume:
        """The plume of a system's ``plume`` component (its parameters as the run uses them)."""

        def p(name: str) -> float:
            return float(system.parameter("plume", name))

        return cls(
            q=p("release_rate"),
            k=p("k"),
            current=(p("current_u0"), p("current_v0")),
            turn_rate=p("current_turn_rate"),
            t0=float(system.start),
            spinup=p("spinup_time"),
            source=(p("source_x"), p("source_y")),
            drift=(p("source_drift_u"), p("source_drift_v")),
            on=p("source_on_time"),
            off=p("source_off_time"),
            puff_mass=p("puff_mass"),
            puff=(p("puff_x"), p("puff_y")),
            puff_width=p("puff_width"),
        )

    def carried(self, t_from: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        """How far (m, east and north) the current carries water from ``t_from`` to ``t``."""
        t_from = np.asarray(t_from, float)
        u, v = self.current
        if self.turn_rate == 0:
            return (t - t_from) * u, (t - t_from) * v
        w = self.turn_rate
        b, a = w * (t - self.t0), w * (t_from - self.t0)
        along, across = (np.sin(b) - np.sin(a)) / w, (np.cos(a) - np.cos(b)) / w
        return along * u - across * v, across * u + along * v

    def source_at(self, t: float) -> tuple[float, float]:
        """Where the source is at ``t`` (at ``source`` during the spin-up)."""
        dt = max(t - self.t0, 0.0)
        return self.source[0] + self.drift[0] * dt, self.source[1] + self.drift[1] * dt

    def concentration(self, x: np.ndarray, y: np.ndarray, t: float) -> np.ndarray:
        """``c`` (ppb) at points ``(x, y)`` and time ``t >= t0``."""
        x, y = np.asarray(x, float), np.asarray(y, float)
        c = np.zeros(np.broadcast(x, y).shape)
        first = self.t0 - self.spinup if self.spinup > 0 else self.t0
        tau = t - first
        if self.q > 0 and tau > 0:
            nodes, weights = np.polynomial.legendre.leggauss(self.nodes)
            lo, hi = math.log(tau * 1e-9), math.log(tau)
            s = np.exp(0.5 * (hi - lo) * nodes + 0.5 * (hi + lo))  # the releases' ages
            released = t - s
            rate = np.where(
                released < self.t0, 1.0, ((released >= self.on) & (released < self.off)).astype(float)
            )
            weight = 0.5 * (hi - lo) * weights * s * rate * self.q / (4 * math.pi * self.k * s)
            later = np.maximum(released - self.t0, 0.0)
            carried_x, carried_y = self.carried(released, t)
            centre_x = self.source[0] + self.drift[0] * later + carried_x
            centre_y = self.source[1] + self.drift[1] * later + carried_y
            d2 = (x[..., None] - centre_x) ** 2 + (y[..., None] - centre_y) ** 2
            c = c + (weight * np.exp(-d2 / (4 * self.k * s))).sum(axis=-1)
        if self.puff_mass > 0:
            age = self.puff_width**2 / (2 * self.k) + (t - self.t0)
            carried_x, carried_y = self.carried(self.t0, t)
            d2 = (x - self.puff[0] - carried_x) ** 2 + (y - self.puff[1] - carried_y) ** 2
            c = c + self.puff_mass / (4 * math.pi * self.k * age) * np.exp(-d2 / (4 * self.k * age))
        return c

    def centre(self, t: float) -> tuple[float, float]:
        """A point inside the plume at ``t``, the rays of :meth:`level_extent` start there: the source,
        or the puff's centre when there is no source."""
        if self.q > 0:
            return self.source_at(t)
        carried_x, carried_y = self.carried(self.t0, t)
        return self.puff[0] + float(carried_x), self.puff[1] + float(carried_y)

    def level_extent(self, c0: float, t: float, reach: float, rays: int = 48) -> np.ndarray | None:
        """The outermost points of the ``c0`` level curve at ``t`` along ``rays`` rays from
        :meth:`centre` (``(rays, 2)``, m; None when no ray meets ``c >= c0``), scanned in steps of
        1 m out to ``reach`` m (doubled until every ray ends below ``c0``)."""
        cx, cy = self.centre(t)
        theta = np.linspace(0.0, 2 * math.pi, rays, endpoint=False)
        cos, sin = np.cos(theta)[:, None], np.sin(theta)[:, None]
        while True:
            radii = np.arange(0.5, reach + 1.0, 1.0)
            c = np.concatenate(
                [
                    self.concentration(cx + radii * cos[i : i + 8], cy + radii * sin[i : i + 8], t)
                    for i in range(0, rays, 8)
                ]
            )
            inside = c >= c0
            if not inside.any():
                return None
            if inside[:, -1].any() and reach < 1e5:
                reach *= 2
                continue
            last = np.where(inside.any(axis=1), len(radii) - 1 - np.argmax(inside[:, ::-1], axis=1), -1)
            radius = np.zeros(rays)
            for i, j in enumerate(last):
                if j >= 0:  # between the last sample inside and the next, linearly
                    a, b = c[i, j], c[i, j + 1] if j + 1 < len(radii) else 0.0
                    radius[i] = radii[j] + (a - c0) / (a - b) if a > b else radii[j]
            return np.stack([cx + radius * cos[:, 0], cy + radius * sin[:, 0]], axis=-1)


@dataclass(frozen=True)
class DomainEstimate:
    """Whether a mission's box holds its tracked curve (:func:`estimate_domain`).

    ``box`` the plume's domain; ``c0`` the tracked level; ``reach`` the sensors' distance from the
    vessel (the curve counts as reaching an edge when it comes within ``reach`` of it);
    ``metrics_start``, ``stop`` the metrics window's start and the run's stop time; ``vessel_start``
    the vessel's start position; ``edge_time`` the first time the curve reaches an edge (None: not
    by the stop time) and ``edge`` which (north, south, east, west); ``needed`` a box, at the
    grid's cell size ``dx``, that holds the curve to the stop time (it contains ``box``)."""

    box: tuple[float, float, float, float]
    c0: float
    reach: float
    metrics_start: float
    stop: float
    vessel_start: tuple[float, float]
    edge_time: float | None
    edge: str
    needed: tuple[float, float, float, float]
    dx: float

    @property
    def vessel_outside(self) -> bool:
        x_min, x_max, y_min, y_max = self.box
        x, y = self.vessel_start
        return not (x_min <= x <= x_max and y_min <= y <= y_max)

    def _needed_text(self) -> str:
        x_min, x_max, y_min, y_max = self.needed
        cells = round((x_max - x_min) / self.dx) * round((y_max - y_min) / self.dx)
        keys = f"plume.x_min = {x_min:g}, x_max = {x_max:g}, y_min = {y_min:g}, y_max = {y_max:g}"
        size = f"{x_max - x_min:g} m x {y_max - y_min:g} m"
        return f"a box of {size} ({keys}: {cells} cells at dx = {self.dx:g} m) holds it to the stop time"

    def _box_text(self) -> str:
        x_min, x_max, y_min, y_max = self.box
        return f"[{x_min:g}, {x_max:g}] x [{y_min:g}, {y_max:g}] m"

    def _reaches_text(self) -> str:
        return (
            f"the c0 = {self.c0:g} ppb curve reaches the {self.edge} edge of the plume's domain "
            f"{self._box_text()} at about t = {self.edge_time:.0f} s"
        )

    def _how(self) -> str:
        return (
            "estimate: the exact open-water plume of the source, current and diffusivity; the sensors "
            f"{self.reach:.2g} m from the vessel"
        )

    @property
    def error(self) -> str | None:
        """Why the whole mission must be outside the box (the vessel starts outside it, or the curve
        reaches its edge before the metrics window starts: every metric would be of a curve the box
        cuts), else None."""
        if self.vessel_outside:
            x, y = self.vessel_start
            return (
                f"the vessel starts at ({x:g}, {y:g}) m, outside the plume's domain {self._box_text()}, "
                "where the plume reads 0; expected a start inside it"
            )
        if self.edge_time is not None and self.edge_time <= self.metrics_start:
            return (
                f"{self._reaches_text()}, before the metrics window starts at {self.metrics_start:g} s "
                f"({self._how()}): the whole mission would track a curve the box cuts; {self._needed_text()}"
            )
        return None

    @property
    def note(self) -> str | None:
        """The one-line note when the curve reaches the box's edge during the run (not before the
        metrics window: then :attr:`error`), else None."""
        if self.error is not None or self.edge_time is None:
            return None
        return (
            f"{self._reaches_text()} of a run to {self.stop:g} s ({self._how()}): a vessel following it "
            f"leaves the modelled water, where the plume reads 0; {self._needed_text()}"
        )


def _sensor_reach(system: System) -> float:
    """The largest distance from the vessel to one of its sensors, m."""
    usv = system.variables.get("usv", {})
    n = len(DEFAULT_SENSOR_OFFSET_X)
    if all(f"sensor_offset_x[{i}]" in usv and f"sensor_offset_y[{i}]" in usv for i in range(1, n + 1)):
        offsets = [
            (
                float(system.parameter("usv", f"sensor_offset_x[{i}]")),
                float(system.parameter("usv", f"sensor_offset_y[{i}]")),
            )
            for i in range(1, n + 1)
        ]
    else:
        offsets = list(zip(DEFAULT_SENSOR_OFFSET_X, DEFAULT_SENSOR_OFFSET_Y, strict=True))
    return max(math.hypot(x, y) for x, y in offsets)


def _margins(plume: OpenWaterPlume, t: float, reach: float, rises: float = 1.0) -> dict[str, float]:
    """How near each edge of the box the open-water curve may come at ``t`` before the FMU's curve
    (or a sensor on it) reaches the edge: the sensors' ``reach``, and on an edge the current flows
    out of, also ``rises`` times ``k/|v|``: the FMU's outflow edge copies the field into its ghost
    cells, so no dye diffuses out there and the field within about that length of the edge rises
    above the open water's (the length over which the current and the diffusivity balance); the
    FMU's curve touches such an edge when the open water's is about that far from it, and stays
    near the open water's at twice that distance (the box :func:`estimate_domain` proposes), that
    length at most the diffusion length of the plume's age, sqrt(4 k age)."""
    u, v = (float(a) for a in np.atleast_1d(plume.carried(t - 1.0, t)))  # the mean current over 1 s
    speed = math.hypot(u, v)
    # (at most the diffusion length of the plume's age: in a current too weak to balance the
    # diffusivity, k/|v| grows without bound, 7 km at 0.2 mm/s, while the edge's copy reaches
    # only as far as the dye has diffused)
    age = max(t - (plume.t0 - plume.spinup), 0.0)
    pile = min(rises * plume.k / speed, math.sqrt(4 * plume.k * age)) if speed > 0 else 0.0
    return {
        "west": reach + (pile if u < 0 else 0.0),
        "east": reach + (pile if u > 0 else 0.0),
        "south": reach + (pile if v < 0 else 0.0),
        "north": reach + (pile if v > 0 else 0.0),
    }


def _reaches(extent: np.ndarray, box: tuple[float, float, float, float], margins: dict[str, float]) -> str:
    """The edge the curve's points come within its margin of (the one furthest past it), or ''."""
    x_min, x_max, y_min, y_max = box
    beyond = {
        "west": x_min + margins["west"] - extent[:, 0].min(),
        "east": extent[:, 0].max() - (x_max - margins["east"]),
        "south": y_min + margins["south"] - extent[:, 1].min(),
        "north": extent[:, 1].max() - (y_max - margins["north"]),
    }
    edge, depth = max(beyond.items(), key=lambda item: item[1])
    return edge if depth >= 0 else ""


def estimate_domain(system: System, samples: int | None = None) -> DomainEstimate | None:
    """Whether the box of a mission (a system with ``plume`` and ``controller`` components and a
    ``[scenario]``) holds the curve it tracks (the controller's ``c0``) until the stop time, from
    the plume's exact open-water solution (:class:`OpenWaterPlume`) at ``samples`` times from the
    start to the stop (default one each 30 s, 8 to 40 intervals), the first time it comes near an
    edge (:func:`_margins`) refined to a second. None for a system that is no such mission, whose
    plume has no open boundaries (a closed or periodic box holds its dye: the exact plume is not
    its field) or whose current comes from a file (``plume.current_file``: not the uniform current
    the exact plume has).

    The estimate leaves out the vessel's stirring and the grid's error, and takes the rise of the
    FMU's field at an outflow edge as a margin: it says where the curve lies, not where the vessel
    will be (a vessel that strays from its curve may leave a box that holds the curve).
    """
    if "plume" not in system.components or "controller" not in system.variables or not system.scenario:
        return None
    plume_vars, controller = system.variables["plume"], system.variables["controller"]
    if "c0" not in controller or "release_rate" not in plume_vars or "x_min" not in plume_vars:
        return None
    if int(system.parameter("plume", "boundary")) != 0:
        return None
    if "current_file" in plume_vars and system.parameter("plume", "current_file"):
        return None  # a current from a file: the open-water plume of a uniform current is not its field
    c0 = float(system.parameter("controller", "c0"))
    plume = OpenWaterPlume.of(system)
    if not c0 > 0 or (plume.q <= 0 and plume.puff_mass <= 0):
        return None
    box, reach, dx = box_of(system), _sensor_reach(system), float(system.parameter("plume", "dx"))
    x_min, x_max, y_min, y_max = box
    start, stop = float(system.start), float(system.stop)
    t_grid = np.array([start, stop])
    metrics_start = start + metrics_transient(t_grid, float(system.scenario.get("transient", 0.0)))
    usv = system.variables.get("usv", {})
    vessel = tuple(float(system.parameter("usv", n)) if n in usv else 0.0 for n in ("x0", "y0"))
    count = samples or int(min(max(math.ceil((stop - start) / 30.0), 8), 40)) + 1
    scan = 0.75 * math.hypot(x_max - x_min, y_max - y_min)
    times = np.linspace(start, stop, count)

    def reaches(t: float, extent: np.ndarray | None) -> str:
        return _reaches(extent, box, _margins(plume, t, reach)) if extent is not None else ""

    extents = [plume.level_extent(c0, float(t), scan) for t in times]
    edge_time, edge = None, ""
    for i, (t, extent) in enumerate(zip(times, extents, strict=True)):
        if reaches(float(t), extent):
            lo, hi = (float(times[i - 1]), float(t)) if i else (float(t), float(t))
            while hi - lo > 1.0:  # the first time, to a second
                mid = 0.5 * (lo + hi)
                lo, hi = (lo, mid) if reaches(mid, plume.level_extent(c0, mid, scan)) else (mid, hi)
            edge_time, edge = hi, reaches(hi, plume.level_extent(c0, hi, scan)) or reaches(float(t), extent)
            break
    low, high = np.array(vessel, float) - VESSEL_ROOM, np.array(vessel, float) + VESSEL_ROOM
    for t, extent in zip(times, extents, strict=True):
        if extent is not None:
            margins = _margins(plume, float(t), reach, rises=2.0)  # the FMU's curve near the open water's
            low = np.minimum(low, extent.min(axis=0) - (margins["west"], margins["south"]))
            high = np.maximum(high, extent.max(axis=0) + (margins["east"], margins["north"]))
    unit = dx * math.ceil(1.0 / dx - 1e-9)  # the box grows by whole metres of whole cells

    def grown(edge: float, beyond: float) -> float:  # the edge moved out by whole units past `beyond`
        return edge + math.copysign(math.ceil(abs(beyond - edge) / unit - 1e-9) * unit, beyond - edge)

    needed = (
        grown(x_min, low[0]) if low[0] < x_min else x_min,
        grown(x_max, high[0]) if high[0] > x_max else x_max,
        grown(y_min, low[1]) if low[1] < y_min else y_min,
        grown(y_max, high[1]) if high[1] > y_max else y_max,
    )
    return DomainEstimate(box, c0, reach, metrics_start, stop, vessel, edge_time, edge, needed, dx)


def sized_domain(system: System) -> System:
    """``system`` with the plume's box grown to :attr:`DomainEstimate.needed` when its ``[scenario]``
    says ``domain = "auto"`` and that box is larger (a note says so); else ``system`` itself. The
    box only grows, by whole metres at the same ``dx``, so the source, the puff and the vessel's
    start stay inside it."""
    if system.scenario.get("domain", "file") != "auto":
        return system
    estimate = estimate_domain(system)
    if estimate is None or estimate.needed == estimate.box:
        return system
    keys = ("x_min", "x_max", "y_min", "y_max")
    made = "scenario.domain = auto"
    sized = apply_overrides(
        system, [Override(f"plume.{k}", v, made) for k, v in zip(keys, estimate.needed, strict=True)]
    )
    x_min, x_max, y_min, y_max = estimate.needed
    reason = (
        f"the c0 = {estimate.c0:g} ppb curve reaches its {estimate.edge} edge at about "
        f"t = {estimate.edge_time:.0f} s"
        if estimate.edge_time is not None
        else "the vessel starts outside it"
        if estimate.vessel_outside
        else f"the c0 = {estimate.c0:g} ppb curve comes nearer than twice k/|v| to an outflow edge"
    )
    sized.notes.append(
        f"scenario.domain = auto: the plume's box {estimate._box_text()} is grown to [{x_min:g}, {x_max:g}] "
        f"x [{y_min:g}, {y_max:g}] m at dx = {estimate.dx:g} m: in the file's box {reason}"
    )
    return sized
