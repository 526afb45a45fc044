"""Mission metrics of a plume-tracking run, computed from the recorded signals and the plume field.

Signals are looked up by their recorded names (``component.variable``); the component names of
the paper scenarios are ``plume``, ``usv``, ``sensor`` and ``controller``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

import contourpy
import numpy as np

from plumecosim.physics.signals import yaw_rate_oscillation


@dataclass(frozen=True)
class Field:
    """Concentration snapshots ``c[time, y, x]`` (ppb) on a regular grid (m)."""

    time: np.ndarray
    x: np.ndarray
    y: np.ndarray
    c: np.ndarray
    #: (frame, level) -> the contour lines traced so far (a cache, which may be handed to a copy)
    curves: dict = dataclasses.field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def from_dataset(cls, dataset) -> Field:
        """From an xarray Dataset with a ``c`` variable over (time, y, x)."""
        c = dataset["c"].transpose("time", "y", "x")
        return cls(c["time"].values, c["x"].values, c["y"].values, c.values)

    def level_curves(self, frame: int, level: float) -> list[np.ndarray]:
        """The ``level`` contour lines of one snapshot, as (n, 2) arrays of points (traced on the
        cells within one of those at or above ``level``: the only ones a line crosses)."""
        if (frame, level) not in self.curves:
            c = self.c[frame]
            above = c >= level
            rows, columns = np.flatnonzero(above.any(axis=1)), np.flatnonzero(above.any(axis=0))
            lines = []
            if len(rows):
                j0, j1 = max(rows[0] - 1, 0), min(rows[-1] + 2, len(self.y))
                i0, i1 = max(columns[0] - 1, 0), min(columns[-1] + 2, len(self.x))
                generator = contourpy.contour_generator(self.x[i0:i1], self.y[j0:j1], c[j0:j1, i0:i1])
                lines = [line for line in generator.lines(level) if len(line) > 1]
            self.curves[frame, level] = lines
        return list(self.curves[frame, level])

    def sample(self, frame: int, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        """Bilinear value of one snapshot at the points (px, py)."""
        return self._bilinear(self.c[frame], px, py)

    def gradient(self, frame: int, px: np.ndarray, py: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(dc/dx, dc/dy)`` of one snapshot at the points (px, py), ppb/m: central differences
        on the grid (one-sided at the edges), sampled bilinearly (computed on the cells around the
        points only)."""
        (i, _), (j, _) = self._cells(px, self.x), self._cells(py, self.y)
        i0, j0 = max(int(np.min(i)) - 1, 0), max(int(np.min(j)) - 1, 0)
        i1, j1 = min(int(np.max(i)) + 3, len(self.x)), min(int(np.max(j)) + 3, len(self.y))
        dc_dy, dc_dx = np.gradient(self.c[frame][j0:j1, i0:i1], self.y[j0:j1], self.x[i0:i1])
        return self._bilinear(dc_dx, px, py, i0, j0), self._bilinear(dc_dy, px, py, i0, j0)

    @staticmethod
    def _cells(p: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Index of the cell centre at or below each point along ``axis`` and the fraction beyond it."""
        f = np.clip((np.asarray(p) - axis[0]) / (axis[1] - axis[0]), 0, len(axis) - 1.000001)
        cell = f.astype(int)
        return cell, f - cell

    def _bilinear(
        self, c: np.ndarray, px: np.ndarray, py: np.ndarray, i0: int = 0, j0: int = 0
    ) -> np.ndarray:
        """Bilinear value at (px, py) of ``c``, the grid's values from cell (i0, j0) on."""
        (i, ax), (j, ay) = self._cells(px, self.x), self._cells(py, self.y)
        i, j = i - i0, j - j0
        return (
            (1 - ax) * (1 - ay) * c[j, i]
            + ax * (1 - ay) * c[j, i + 1]
            + (1 - ax) * ay * c[j + 1, i]
            + ax * ay * c[j + 1, i + 1]
        )


def _polyline_distance(points: np.ndarray, px: float, py: float) -> float:
    """Shortest distance from (px, py) to a polyline."""
    a, b = points[:-1], points[1:]
    ab = b - a
    length2 = np.maximum((ab**2).sum(axis=1), 1e-300)
    s = np.clip(((px - a[:, 0]) * ab[:, 0] + (py - a[:, 1]) * ab[:, 1]) / length2, 0.0, 1.0)
    nearest = a + s[:, None] * ab
    return float(np.sqrt(((nearest - (px, py)) ** 2).sum(axis=1)).min())


def distance_to_path(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Each point's (rows x, y) shortest distance to the polyline ``path`` (rows x, y), m: two runs'
    paths compared as curves, whatever their phase along them."""
    return np.array([_polyline_distance(path, px, py) for px, py in points])


def distance_to_level_curve(
    field: Field, level: float, time: np.ndarray, x: np.ndarray, y: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Distance of the vessel to the true ``level`` curve at each snapshot time.

    Returns ``(snapshot_times, distances)``; a snapshot without that level gives NaN.
    """
    distances = np.full(len(field.time), np.nan)
    for frame, t in enumerate(field.time):
        px, py = np.interp(t, time, x), np.interp(t, time, y)
        lines = field.level_curves(frame, level)
        if lines:
            distances[frame] = min(_polyline_distance(line, px, py) for line in lines)
    return field.time, distances


def gradient_comparison(
    signals: Mapping[str, np.ndarray], field: Field
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The controller's estimated gradient against the true one at the sensor centroid, at each
    snapshot time: ``(times, direction error in degrees (estimated − true, in [-180, 180]),
    magnitude ratio |estimated| / |true|)``."""
    t = np.asarray(signals["time"])
    px = np.mean([np.asarray(signals[f"usv.sensor_x[{i}]"]) for i in range(1, 5)], axis=0)
    py = np.mean([np.asarray(signals[f"usv.sensor_y[{i}]"]) for i in range(1, 5)], axis=0)
    error, ratio = np.full(len(field.time), np.nan), np.full(len(field.time), np.nan)
    for frame, ft in enumerate(field.time):
        if not t[0] <= ft <= t[-1]:
            continue
        true = np.array(field.gradient(frame, np.interp(ft, t, px), np.interp(ft, t, py)), dtype=float)
        estimate = np.array([np.interp(ft, t, np.asarray(signals[f"controller.grad_{a}"])) for a in "xy"])
        if np.hypot(*true) > 0:
            turn = np.arctan2(estimate[1], estimate[0]) - np.arctan2(true[1], true[0])
            error[frame] = np.degrees(np.angle(np.exp(1j * turn)))
            ratio[frame] = np.hypot(*estimate) / np.hypot(*true)
    return field.time, error, ratio


def winding(
    field: Field, level: float, time: np.ndarray, x: np.ndarray, y: np.ndarray, after: float
) -> float:
    """Signed number of laps around the centroid of the tracked curve (+ = counter-clockwise).

    The centroid is that of the level curve nearest to the vessel at each snapshot, interpolated
    in time, so a drifting plume does not count as turning.
    """
    centroid = np.full((len(field.time), 2), np.nan)
    for frame, t in enumerate(field.time):
        lines = field.level_curves(frame, level)
        if lines:
            px, py = np.interp(t, time, x), np.interp(t, time, y)
            nearest = min(lines, key=lambda line: _polyline_distance(line, px, py))
            centroid[frame] = nearest.mean(axis=0)
    valid = ~np.isnan(centroid[:, 0])
    keep = time >= after
    if valid.sum() < 2 or keep.sum() < 2:
        return 0.0
    cx = np.interp(time[keep], field.time[valid], centroid[valid, 0])
    cy = np.interp(time[keep], field.time[valid], centroid[valid, 1])
    angle = np.unwrap(np.arctan2(y[keep] - cy, x[keep] - cx))
    return float((angle[-1] - angle[0]) / (2 * np.pi))


#: The recorded step-rate signals of the true distance to the tracked curve (the Plume FMU's, with its
#: ``level`` set to the controller's ``c0``: :func:`plumecosim.mission.scenario.prepare_scenario`)
LEVEL_DISTANCE, LEVEL_FOUND = "plume.level_distance", "plume.level_found"
#: m: the distance to the curve within which the vessel counts as locked on it
LOCK_DISTANCE = 0.5
#: The recorded count of the points the Plume FMU samples (the four sensors, the vessel) that lie
#: outside its domain, where it reads 0 (:func:`domain_exit`)
OUTSIDE_DOMAIN = "plume.outside_domain"


#: The recorded true gradient of the concentration at the vessel (ppb/m)
GRADIENT_AT_VESSEL = ("plume.grad_x_vessel", "plume.grad_y_vessel")


def common_level_shift(c0: float, scale_errors, offset_errors) -> float:
    """ppb: how far from ``c0`` the true concentration is where the readings' mean reads ``c0``.

    The units read ``(1 + s_i) c + o_i``; a field filter cannot tell the mean of those errors from the
    field (only their contrasts), so a tracker of its readings holds the curve where
    ``(1 + mean s) c + mean o = c0``: the true level there is ``(c0 - mean o) / (1 + mean s)``.

    Examples
    --------
    >>> round(common_level_shift(50.0, [0.04] * 4, [0.0] * 4), 4)  # 50 - 50 / 1.04
    1.9231
    >>> common_level_shift(50.0, [0.1, -0.1, 0.05, -0.05], [0.0] * 4)  # contrasts only: none
    0.0
    """
    scale, offset = float(np.mean(scale_errors)), float(np.mean(offset_errors))
    return c0 - (c0 - offset) / (1 + scale)


def calibration_floor(
    t: np.ndarray,
    distance: np.ndarray,
    grad_x: np.ndarray,
    grad_y: np.ndarray,
    shift: float,
    transient: float,
) -> float:
    """m: how far from the c0 curve a controller that holds the curve its readings show sits, where
    the readings' common calibration error (:func:`common_level_shift`) puts c0 off the true level:
    ``|shift| / |grad c|`` with the true gradient at the vessel, the median over the samples after the
    ``transient`` (:func:`metrics_transient`) within 1 m of the c0 curve (NaN if there are none, 0
    without a common error). No filter sees that error, so a world whose floor is above a spec's
    distance bound is out of reach of a reading-based tracker (``tests/test_calibration_floor.py``:
    Case 1 with its four units 4 % high sits its floor outside the curve, within 0.1 m).

    Examples
    --------
    >>> t, near, g = np.arange(3.0), np.array([0.2, -0.4, 3.0]), np.array([2.0, 4.0, 0.1])
    >>> calibration_floor(t, near, g, np.zeros(3), 1.0, 0.0)  # median of 1/2 and 1/4 (3 m off: out)
    0.375
    """
    t = np.asarray(t, float)
    after = t >= t[0] + metrics_transient(t, transient)
    near = after & (np.abs(np.asarray(distance, float)) <= 1.0)
    if shift == 0:
        return 0.0
    gradient = np.hypot(np.asarray(grad_x, float), np.asarray(grad_y, float))[near]
    gradient = gradient[np.isfinite(gradient) & (gradient > 0)]
    return float(np.median(abs(shift) / gradient)) if gradient.size else float("nan")


def time_to_first_lock(t: np.ndarray, distance: np.ndarray, found: np.ndarray | None = None) -> float:
    """Seconds from the run's start to the first sample with ``|distance| <= LOCK_DISTANCE`` (and the
    curve found); NaN if never.

    Examples
    --------
    >>> time_to_first_lock(np.array([0.0, 1.0, 2.0, 3.0]), np.array([4.0, 1.2, -0.4, 0.1]))
    2.0
    """
    t, distance = np.asarray(t, float), np.asarray(distance, float)
    locked = np.abs(distance) <= LOCK_DISTANCE
    if found is not None:
        locked &= np.asarray(found, bool)
    return float(t[np.argmax(locked)] - t[0]) if locked.any() else float("nan")


def domain_exit(t: np.ndarray, outside: np.ndarray, after: np.ndarray) -> dict[str, float | None]:
    """When the run left the plume's modelled water, from the recorded :data:`OUTSIDE_DOMAIN`:
    ``domain_exit_time_s``, seconds from the run's start to the first record with a sampled point
    outside the domain (None if none ever was: ``null`` in ``metrics.json``), and
    ``outside_domain_fraction``, the share of the records after the transient (``after``, the
    metrics window) with one outside.

    Examples
    --------
    >>> t = np.arange(5.0)
    >>> domain_exit(t, np.array([0, 0, 1, 5, 0]), t >= 1)
    {'domain_exit_time_s': 2.0, 'outside_domain_fraction': 0.5}
    >>> domain_exit(t, np.zeros(5), t >= 1)
    {'domain_exit_time_s': None, 'outside_domain_fraction': 0.0}
    """
    t, out = np.asarray(t, float), np.asarray(outside) > 0
    return {
        "domain_exit_time_s": float(t[np.argmax(out)] - t[0]) if out.any() else None,
        "outside_domain_fraction": float(np.mean(out[after])) if np.any(after) else 0.0,
    }


def left_domain_reason(
    exit_time: float, fraction: float, position: tuple[float, float], box: tuple[float, float, float, float]
) -> str:
    """The one line of a run that left the modelled water (status ``left_domain``): when, where the
    vessel was then, the domain ``box`` (x_min, x_max, y_min, y_max) and the share of the metrics
    window outside it.

    A run whose sensors or vessel left the Plume FMU's domain read 0 there, which is no
    measurement of the sea but the end of the model: its metrics describe a vessel lost in clean
    water, not tracking. Like ``degraded``, the run's records and metrics are all written, a study
    records it as failed (its status is not ``ok``) and ``plumecosim run`` exits 1.

    Examples
    --------
    >>> reason = left_domain_reason(500.0, 0.25, (-9.5, 39.0), (-40.0, 40.0, -40.0, 40.0))
    >>> print(*reason.replace(": ", "; ").split("; "), sep="\\n")
    left the modelled water at t = 500 s, the vessel at (-9.5, 39) m
    the plume is modelled on [-40, 40] x [-40, 40] m and reads 0 outside it
    25 % of the metrics window outside
    """
    x_min, x_max, y_min, y_max = box
    return (
        f"left the modelled water at t = {exit_time:.6g} s, the vessel at ({position[0]:.4g}, "
        f"{position[1]:.4g}) m: the plume is modelled on [{x_min:g}, {x_max:g}] x [{y_min:g}, {y_max:g}] m "
        f"and reads 0 outside it; {_percent(fraction)} of the metrics window outside"
    )


def metrics_transient(t: np.ndarray, transient: float) -> float:
    """The transient the metrics skip, s: ``transient``, but at most half the run (a short run keeps
    its second half).

    Examples
    --------
    >>> metrics_transient(np.array([0.0, 60.0]), 20.0), metrics_transient(np.array([0.0, 10.0]), 20.0)
    (20.0, 5.0)
    """
    return min(transient, 0.5 * float(t[-1] - t[0]))


def compute_metrics(
    signals: Mapping[str, np.ndarray],
    field: Field | None,
    c0: float,
    v_d: float,
    n_max: float,
    transient: float,
    wall_time: float,
) -> dict[str, float | str]:
    """The metrics of ``metrics.json``, over the time after ``transient``.

    ``rms_mean_reading_error_ppb`` / ``rms_true_centroid_error_ppb``: RMS of the mean of the four
    measured / true concentrations minus ``c0``; ``mean_speed_over_ground_m_s``;
    ``thruster_saturation_fraction``: share of samples with a propeller command at ``n_max``;
    ``yaw_rate_oscillation_rad_s`` (:func:`yaw_rate_oscillation`); ``rms_tracking_command_m_s`` and
    ``command_chatter_m_s``: RMS of ``|u_r|`` and of its change per controller tick;
    ``mean``/``max_distance_to_curve_m``: of the true distance to the c0 curve, from the step-rate signal
    :data:`LEVEL_DISTANCE` where it is recorded (then also ``time_to_first_lock_s``,
    :func:`time_to_first_lock`), else from the ``field``'s snapshots (:func:`distance_to_level_curve`);
    where :data:`OUTSIDE_DOMAIN` is recorded, ``domain_exit_time_s`` and ``outside_domain_fraction``
    (:func:`domain_exit`); with the plume ``field``: ``laps`` and
    ``patrol_direction``, and the estimated gradient against the true one at the sensor centroid
    (:func:`gradient_comparison`): ``gradient_direction_error_median_deg`` / ``_max_deg`` (of the
    absolute error) and ``gradient_magnitude_ratio_median``.
    """
    t = np.asarray(signals["time"])
    transient = metrics_transient(t, transient)
    after = t >= t[0] + transient
    measured = np.mean([np.asarray(signals[f"sensor.c_meas[{i}]"]) for i in range(1, 5)], axis=0)
    true = np.mean([np.asarray(signals[f"plume.c[{i}]"]) for i in range(1, 5)], axis=0)
    x, y = np.asarray(signals["usv.x"]), np.asarray(signals["usv.y"])
    speed = np.hypot(np.gradient(x, t), np.gradient(y, t))
    commands = np.abs(np.stack([signals["controller.n_port_cmd"], signals["controller.n_stbd_cmd"]]))
    metrics: dict[str, float | str] = {
        "rms_mean_reading_error_ppb": float(np.sqrt(np.mean((measured[after] - c0) ** 2))),
        "rms_true_centroid_error_ppb": float(np.sqrt(np.mean((true[after] - c0) ** 2))),
        "mean_reading_ppb": float(measured[after].mean()),
        "mean_speed_over_ground_m_s": float(speed[after].mean()),
        "desired_speed_m_s": v_d,
        "thruster_saturation_fraction": float(
            np.mean(np.any(commands[:, after] >= n_max * (1 - 1e-6), axis=0))
        ),
        "transient_s": transient,
        "simulated_time_s": float(t[-1] - t[0]),
        "wall_time_s": wall_time,
        "real_time_factor": float((t[-1] - t[0]) / wall_time) if wall_time > 0 else float("inf"),
    }
    if "usv.r" in signals:
        metrics["yaw_rate_oscillation_rad_s"] = yaw_rate_oscillation(t, np.asarray(signals["usv.r"]), after)
    if "controller.ur_x" in signals:
        ur = np.hypot(np.asarray(signals["controller.ur_x"]), np.asarray(signals["controller.ur_y"]))[after]
        change = np.hypot(*(np.diff(np.asarray(signals[f"controller.ur_{a}"])[after]) for a in "xy"))
        metrics["rms_tracking_command_m_s"] = float(np.sqrt(np.mean(ur**2)))
        # the commands change only at controller ticks: RMS over the changes that happened
        moved = change[change > 0]
        metrics["command_chatter_m_s"] = float(np.sqrt(np.mean(moved**2))) if moved.size else 0.0
    if LEVEL_DISTANCE in signals:
        distance = np.abs(np.asarray(signals[LEVEL_DISTANCE], float))
        found = np.asarray(signals.get(LEVEL_FOUND, np.ones(len(t))), bool)
        finite = distance[after & found]
        metrics["mean_distance_to_curve_m"] = float(finite.mean()) if finite.size else float("nan")
        metrics["max_distance_to_curve_m"] = float(finite.max()) if finite.size else float("nan")
        metrics["time_to_first_lock_s"] = time_to_first_lock(t, signals[LEVEL_DISTANCE], found)
    if OUTSIDE_DOMAIN in signals:
        metrics.update(domain_exit(t, signals[OUTSIDE_DOMAIN], after))
    if field is not None:
        if LEVEL_DISTANCE not in signals:
            times, distance = distance_to_level_curve(field, c0, t, x, y)
            late = times >= t[0] + transient
            finite = distance[late][np.isfinite(distance[late])]
            metrics["mean_distance_to_curve_m"] = float(finite.mean()) if finite.size else float("nan")
            metrics["max_distance_to_curve_m"] = float(finite.max()) if finite.size else float("nan")
        laps = winding(field, c0, t, x, y, t[0] + transient)
        metrics["laps"] = abs(laps)
        metrics["patrol_direction"] = (
            "none" if abs(laps) < 0.05 else "counter-clockwise" if laps > 0 else "clockwise"
        )
        if "controller.grad_x" in signals:
            times, error, ratio = gradient_comparison(signals, field)
            late = (times >= t[0] + transient) & np.isfinite(error)
            if late.any():
                metrics["gradient_direction_error_median_deg"] = float(np.median(np.abs(error[late])))
                metrics["gradient_direction_error_max_deg"] = float(np.max(np.abs(error[late])))
                metrics["gradient_magnitude_ratio_median"] = float(np.median(ratio[late]))
    return metrics


#: ``link_state`` codes of a hardware-in-the-loop component (``plumecosim.hil.component.LINK_STATES``):
#: 0 a fresh sample, 1 the last good value held (stale), 2 lost (held past ``hold_for``)
LINK_FRESH, LINK_HELD, LINK_LOST = 0, 1, 2
#: A run whose metrics window (after the transient) is more than this fraction on held values
#: ends ``degraded`` (see :func:`hardware_health`)
DEGRADED_FRACTION = 0.5
#: The metrics computed from the sensor's readings themselves (a held reading enters them as read)
READING_METRICS = ("rms_mean_reading_error_ppb", "mean_reading_ppb")


def _link_health(t: np.ndarray, state: np.ndarray, held: np.ndarray, after: np.ndarray) -> dict:
    """The health of one link (a board, or one channel of it) from its per-record state."""
    interval = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    edges = np.diff(np.concatenate([[0], held.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)  # ends: exclusive
    longest = int(np.argmax(ends - starts)) if len(starts) else None
    return {
        "records": len(t),
        "held_records": int(held.sum()),
        "held_fraction": float(held.mean()) if len(t) else 0.0,
        "lost_fraction": float((state >= LINK_LOST).mean()) if len(t) else 0.0,
        "held_fraction_in_metrics": float(held[after].mean()) if after.any() else 0.0,
        "gaps": len(starts),
        "longest_gap_s": round(float((ends[longest] - starts[longest]) * interval), 9)
        if longest is not None
        else 0.0,
        "longest_gap_from_s": float(t[starts[longest]]) if longest is not None else None,
    }


def hardware_health(signals: Mapping[str, np.ndarray], transient: float = 0.0) -> dict[str, dict]:
    """How the hardware in the loop fared, per component, from its recorded outputs alone.

    A hardware-in-the-loop component (:class:`plumecosim.hil.component.HILSensor`) is one whose
    ``<name>.link_state`` is recorded (codes :data:`LINK_FRESH`, :data:`LINK_HELD`,
    :data:`LINK_LOST`); its ``stale`` (the output is a held value; default ``link_state != 0``),
    ``sample_age`` and ``connects`` are used when recorded. Only these records are read, so the
    health of a replayed log (:func:`plumecosim.hil.component.replay_outputs`, its keys prefixed
    with the component's name) is the run's. The records are on the run's regular grid: a
    fraction of records is a fraction of the time, and a gap of ``n`` held records lasts ``n``
    recording intervals.

    Per component (empty dict: no such component):

    - ``records``, ``held_records``, ``held_fraction`` (the outputs were a held value, HELD or
      LOST), ``lost_fraction`` (LOST), ``held_fraction_in_metrics`` (over the records after the
      ``transient``, :func:`metrics_transient`: those the metrics are computed over);
    - ``gaps`` (runs of held records), ``longest_gap_s`` and ``longest_gap_from_s`` (the time
      of its first held record; None without a gap);
    - ``max_sample_age_s`` (with ``sample_age``), ``reconnects`` (the link's successful opens
      after its first, with ``connects``), ``connection_errors`` (failed opens during the run: a
      board that is gone, with ``connection_errors``);
    - ``channels``: the same per channel when ``link_state[i]`` is recorded per channel (the
      component's figures then count a record held when any channel is). The PCFLU board
      sends the four channels in one sentence: its ``link_state`` is one for all four.

    Examples
    --------
    >>> t = np.arange(6.0)
    >>> h = hardware_health({"time": t, "sensor.link_state": np.array([0, 0, 1, 2, 2, 0])})["sensor"]
    >>> h["held_fraction"], h["lost_fraction"], h["longest_gap_s"], h["longest_gap_from_s"]
    (0.5, 0.3333333333333333, 3.0, 2.0)
    """
    t = np.asarray(signals["time"], float)
    after = t >= t[0] + metrics_transient(t, transient) if len(t) else np.zeros(0, bool)
    channels: dict[str, list[str]] = {}
    for name in signals:
        component, _, variable = name.partition(".")
        if variable == "link_state" or (variable.startswith("link_state[") and variable.endswith("]")):
            channels.setdefault(component, []).append(variable)
    health = {}
    for component, variables in sorted(channels.items()):
        rows = {}
        for variable in sorted(variables, key=lambda v: (len(v), v)):
            state = np.asarray(signals[f"{component}.{variable}"]).astype(int)
            stale_name = f"{component}.stale{variable[len('link_state') :]}"
            held = np.asarray(signals[stale_name], bool) if stale_name in signals else state != LINK_FRESH
            rows[variable] = (state, held)
        state = np.max([s for s, _ in rows.values()], axis=0)
        held = np.any([h for _, h in rows.values()], axis=0)
        block = _link_health(t, state, held, after)
        if f"{component}.sample_age" in signals:
            block["max_sample_age_s"] = float(np.max(signals[f"{component}.sample_age"]))
        for counter, key in (("connects", "reconnects"), ("connection_errors", "connection_errors")):
            if f"{component}.{counter}" in signals and len(t):
                counts = np.asarray(signals[f"{component}.{counter}"])
                block[key] = int(counts[-1] - counts[0])
        if "link_state" not in rows:
            block["channels"] = {
                variable[len("link_state[") : -1]: _link_health(t, s, h, after)
                for variable, (s, h) in rows.items()
            }
        health[component] = block
    return health


def health_warning(component: str, health: dict) -> str | None:
    """The one-line warning on a component's :func:`hardware_health`, or None when it was healthy
    (no held record, no reconnect).

    Examples
    --------
    >>> w = health_warning("sensor", {"held_fraction": 0.63, "lost_fraction": 0.58, "longest_gap_s": 14.0,
    ...     "longest_gap_from_s": 6.0, "reconnects": 1})
    >>> print(*w.split("; "), sep="\\n")
    sensor board: 63 % of the run on held values, 58 % lost (longest gap 14 s, from t = 6 s)
    1 reconnect
    metrics over those records use the held value
    """
    reconnects = health.get("reconnects", 0)
    if health["held_fraction"] == 0 and not reconnects:
        return None
    parts = [f"{component} board: {_percent(health['held_fraction'])} of the run on held values"]
    if health["lost_fraction"] > 0:
        parts.append(f", {_percent(health['lost_fraction'])} lost")
    if health["longest_gap_from_s"] is not None:
        parts.append(
            f" (longest gap {health['longest_gap_s']:.3g} s, from t = {health['longest_gap_from_s']:.6g} s)"
        )
    if reconnects:
        parts.append(f"; {reconnects} reconnect{'s' if reconnects != 1 else ''}")
    if health["held_fraction"] > 0:
        parts.append("; metrics over those records use the held value")
    return "".join(parts)


def held_value_note(component: str, health: dict) -> str | None:
    """The note for ``metrics["notes"]`` when metrics were computed over held values, else None."""
    fraction = health["held_fraction_in_metrics"]
    if fraction == 0:
        return None
    which = (
        f"{' and '.join(READING_METRICS)} average {component}.c_meas, of which"
        if component == "sensor"
        else f"the metrics use {component}'s outputs, of which"
    )
    return (
        f"{which} {_percent(fraction)} in the metrics window are held values (the last good sample, "
        "not a measurement); the other metrics are the loop's response to them"
    )


def degraded_reason(component: str, health: dict) -> str | None:
    """Why a run whose hardware was lost ends ``degraded``, or None.

    A run ends ``degraded`` when more than :data:`DEGRADED_FRACTION` of the records its metrics are
    computed over (after the transient) are held values of one component. Its records and metrics
    are all written, but they describe the value held since the board went silent more than the
    measurements: a study must not average them with healthy runs' (``status`` other than ``ok``
    makes a study record the run as failed, its metrics kept in its folder, and rerun it when
    resumed), and ``plumecosim run`` exits 1 (run failed), as for any other status but ``ok``. Below
    that fraction a hold is what the link is designed for (a short silence, a reconnect): the run
    ends ``ok`` with a warning and a note naming the metrics concerned. Half is the point past
    which a mean or an RMS over the window is more the held value's than the measurements'.
    """
    fraction = health["held_fraction_in_metrics"]
    if fraction <= DEGRADED_FRACTION:
        return None
    return (
        f"{component} board: {_percent(fraction)} of the metrics window on held values, more than "
        f"{_percent(DEGRADED_FRACTION)}: the metrics describe the held value more than the measurements"
    )


def _percent(fraction: float) -> str:
    """A fraction as a whole percentage for a message; never 0 % or 100 % unless exactly so."""
    if 0 < fraction < 0.01:
        return "< 1 %"
    if 0.99 < fraction < 1:
        return "> 99 %"
    return f"{100 * fraction:.0f} %"
