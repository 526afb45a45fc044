"""verify's check 8, of the integrity variant (``law_variant`` 3) alone: does it isolate a failed
fluorometer, keep the curve on the other three and say ``track`` only on the curve?

The loop is the scenario's (:mod:`plumecosim.verify.scenario_loop`, its conditions, the scenario's
own faults included), run from the scenario's start once without a further fault for each noise seed
and once for each fluorometer with each fault of :data:`FAULTS` from ``fault_time`` (the scenario's
transient after its start). A fault is an event on the fluorometer's output, as the space files'
faults are (:mod:`plumecosim.studies.space`). Judged on the exact plume:

* honest: no copy reports ``track`` (mode 0) while farther than :data:`DISTANCE` from the curve;
* on the curve: each copy within :data:`DISTANCE` from its lock on (its first sample within
  :data:`~plumecosim.verify.iss.LOCK_DISTANCE` of the curve, the spec's lock; a faulted copy
  from :data:`ISOLATE_WITHIN` after the fault on);
* isolation: no copy ever isolates a fluorometer that has not failed; each abrupt fault
  (:data:`ABRUPT`) is isolated within :data:`ISOLATE_WITHIN`; the other kinds whenever they are
  (the delay is reported, None when never).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from plumecosim.physics import robust
from plumecosim.runtime.events import Event
from plumecosim.verify.config import VerifyConfig, parameter
from plumecosim.verify.iss import LOCK_DISTANCE
from plumecosim.verify.robust_checks import noise_seeds, scenario_loop

#: m: the band of the spec "after lock, distance <= 1 m and never track while > 1 m off"
#: (``specs/wide_tracking.toml``)
DISTANCE = 1.0
#: s: how soon an abrupt fault must be isolated (issue 27)
ISOLATE_WITHIN = 5.0
#: s the loop runs after the fault begins
AFTER_FAULT = 30.0
#: The faults injected, by kind: the event's action and values (``c0``: the tracked level, ppb), over
#: the wide space's kinds (``spaces/wide.toml``) and sizes: stuck at twice the level and at the level
#: itself (a reading near the truth on the curve: hard to see, and little harm), frozen at the value it
#: had (``hold``), the space's fastest drift and a slow one the other way, an intermittent one reading
#: 0 for half of each 2 s.
FAULTS: dict[str, dict[str, Any]] = {
    "dead": {"action": "value", "value": 0.0},
    "stuck": {"action": "value", "value": "2 c0"},
    "stuck_at_level": {"action": "value", "value": "c0"},
    "frozen": {"action": "hold"},
    "drift": {"action": "offset", "value": 0.0, "rate": 1.0},
    "slow_drift": {"action": "offset", "value": 0.0, "rate": -0.2},
    "intermittent": {"action": "intermittent", "value": 0.0, "period": 2.0, "duty": 0.5},
}
#: The kinds whose isolation is judged against :data:`ISOLATE_WITHIN` (a drift is not abrupt; a reading
#: stuck at the level or frozen may stay near the truth: it is judged by the distance and the mode)
ABRUPT = ("dead", "stuck", "intermittent")
#: s between the distance's samples
SAMPLE_EVERY = 0.25


def fault_event(kind: str, channel: int, time: float, c0: float) -> Event:
    """The event of fault ``kind`` (:data:`FAULTS`) on fluorometer ``channel`` (1-4) from ``time``."""
    table = {
        k: {"2 c0": 2 * c0, "c0": c0}.get(v, v) if isinstance(v, str) and k == "value" else v
        for k, v in FAULTS[kind].items()
    }
    return Event(time=time, target=f"sensor.c_meas[{channel}]", **table)


def check(config: VerifyConfig, vessel: dict | None = None) -> dict[str, Any]:
    """Check 8 (module docstring): one row per copy, the figures and ``passed``."""
    sim = scenario_loop(config, vessel)
    run, c0 = sim.run, parameter(sim.p, "c0")
    fault_time = run.start + run.transient
    seeds = noise_seeds(run)
    copies: list[tuple[str | None, int, int]] = [(None, 0, s) for s in seeds]
    copies += [(kind, channel, run.seed) for kind in FAULTS for channel in range(1, 5)]
    faults = [[] if kind is None else [fault_event(kind, ch, fault_time, c0)] for kind, ch, _ in copies]
    seconds = fault_time - run.start + AFTER_FAULT
    trace = sim.simulate(
        np.tile(sim.p, (len(copies), 1)), np.array([s for *_, s in copies]), None, seconds, faults
    )
    every = max(1, int(round(SAMPLE_EVERY / run.step)))
    index = np.arange(0, len(trace.t), every)
    distance = np.empty((len(index), len(copies)))
    for row, k in enumerate(index):
        xy = trace.vessel[k, :, 0:2]
        c, grad, _ = sim.plume.sample(xy[:, 0], xy[:, 1], float(trace.t[k]))
        distance[row] = np.abs(c - c0) / np.linalg.norm(grad, axis=-1)
    distance = np.where(np.isfinite(distance), distance, math.inf)
    t, modes, isolated = trace.t[index], trace.modes[index], trace.isolated[index]
    rows = [
        judge(kind, channel, seed, t, distance[:, b], modes[:, b], isolated[:, b], fault_time)
        for b, (kind, channel, seed) in enumerate(copies)
    ]
    faulted = [r for r in rows if r["fault"] != "none"]
    delays = [r["isolated_after_s"] for r in faulted if r["fault"] in ABRUPT]
    return {
        "start_s": run.start,
        "fault_time_s": fault_time,
        "seconds": seconds,
        "distance_band_m": DISTANCE,
        "isolate_within_s": ISOLATE_WITHIN,
        "faults": {kind: fault_event(kind, 1, fault_time, c0).as_dict() for kind in FAULTS},
        "rows": rows,
        "failures": [r for r in rows if not r["passed"]],
        "false_isolations": sum(r["wrong_isolation"] for r in rows if r["fault"] == "none"),
        "worst_isolation_s": (math.inf if None in delays else max(delays)) if delays else None,
        "dishonest_track_samples": sum(r["dishonest_track_samples"] for r in rows),
        "worst_distance_m": max(r["distance_max_m"] for r in rows),
        "passed": all(r["passed"] for r in rows),
    }


def judge(
    kind: str | None,
    channel: int,
    seed: int,
    t: np.ndarray,
    distance: np.ndarray,
    modes: np.ndarray,
    isolated: np.ndarray,
    fault_time: float,
) -> dict[str, Any]:
    """One copy's row (module docstring): its samples ``t`` of the distance to the curve (m), the
    reported mode and the isolated fluorometer; ``kind`` None for a copy without a fault."""
    track = np.round(modes) == robust.MODE_TRACK
    dishonest = int(np.sum(track & (distance > DISTANCE)))
    # from the lock, not the first track: a copy whose honest mode never said track on the curve was
    # judged nowhere (the farthest inf: Case 2's drift on fluorometer 4, which kept within 0.39 m)
    locked = np.flatnonzero(distance <= LOCK_DISTANCE)
    judged_from = t[locked[0]] if len(locked) else math.inf
    after_fault = t >= fault_time
    which = np.round(isolated).astype(int)
    if kind is None:
        delay, wrong = None, bool(np.any(which != 0))
    else:
        judged_from = max(judged_from, fault_time + ISOLATE_WITHIN)
        right = np.flatnonzero(after_fault & (which == channel))
        delay = float(t[right[0]] - fault_time) if len(right) else None
        wrong = bool(np.any(after_fault & (which != 0) & (which != channel)))
    judged = t >= judged_from
    worst = float(distance[judged].max()) if np.any(judged) else math.inf
    isolated_in_time = kind not in ABRUPT or (delay is not None and delay <= ISOLATE_WITHIN)
    return {
        "fault": kind or "none",
        "channel": channel,
        "seed": seed,
        "isolated_after_s": delay,
        "wrong_isolation": wrong,
        "dishonest_track_samples": dishonest,
        "distance_max_m": worst,
        "passed": bool(dishonest == 0 and worst <= DISTANCE and not wrong and isolated_in_time),
    }
