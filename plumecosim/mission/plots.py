"""Figures of a plume-tracking run (matplotlib, PNG) and an optional animation.

Every figure has axis labels with units and its legend outside the data. ``trajectory.png``: the
map at the start, a third, two thirds and the end of the run, its window around the vessel, the
observer point x̂ and the true curve; ``tracking.png``: the level error and the distance to the
true curve over time; ``gradient.png``: the estimated gradient against the true one;
``actuation.png``: speed and propeller commands with the propeller limits; ``sensors.png``.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from plumecosim.mission.metrics import Field, distance_to_level_curve, gradient_comparison
from plumecosim.physics.usv import BEAM, LENGTH

DPI = 120
#: PNG zlib level: 1 encodes several times faster than PIL's default 6, for files about a third larger
PNG_OPTIONS = {"compress_level": 1}
ARROW_EVERY = 3.0  # s between estimated-gradient arrows on the map
WAKE = 10.0  # s of past positions drawn behind the vessel in the animation
_SUPERSCRIPTS = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")


def pretty_unit(unit: str) -> str:
    """A UDUNITS-style unit as people write it: powers as superscripts, ``.`` as a middle dot.

    Examples
    --------
    >>> pretty_unit("m2/(s.ppb2)")
    'm²/(s·ppb²)'
    >>> pretty_unit("s-1"), pretty_unit("m/s")
    ('s⁻¹', 'm/s')
    """
    powered = re.sub(r"([A-Za-z])(-?\d+)", lambda m: m[1] + m[2].translate(_SUPERSCRIPTS), unit)
    return powered.replace(".", "·")


def _frame_at(field: Field, t: float) -> int:
    return int(np.argmin(np.abs(field.time - t)))


def _draw_field(ax, field: Field, frame: int, c0: float, vmax: float):
    half_x, half_y = 0.5 * (field.x[1] - field.x[0]), 0.5 * (field.y[1] - field.y[0])
    extent = (field.x[0] - half_x, field.x[-1] + half_x, field.y[0] - half_y, field.y[-1] + half_y)
    image = ax.imshow(  # one cell per pixel block, resampled to the window: cheaper than a mesh
        field.c[frame], origin="lower", extent=extent, interpolation="nearest", cmap="magma_r", vmin=0.0,
        vmax=vmax,
    )  # fmt: skip
    for line in field.level_curves(frame, c0):
        ax.plot(line[:, 0], line[:, 1], color="tab:cyan", lw=1.4)
    return image


def _vessel_outline(x: float, y: float, psi: float) -> np.ndarray:
    """The vessel's outline (a pointed box of its length and beam) at a pose, m."""
    half, side = LENGTH / 2, BEAM / 2
    body = np.array([[half, 0.0], [0.5 * half, side], [-half, side], [-half, -side], [0.5 * half, -side]])
    rotation = np.array([[np.cos(psi), -np.sin(psi)], [np.sin(psi), np.cos(psi)]])
    return body @ rotation.T + (x, y)


def _window(signals: Mapping[str, np.ndarray], field: Field, c0: float, margin: float = 4.0) -> tuple:
    """Square map window around the vessel's path, the observer point and the true curve."""
    xs = [np.asarray(signals["usv.x"]), np.asarray(signals["controller.xhat_x"])]
    ys = [np.asarray(signals["usv.y"]), np.asarray(signals["controller.xhat_y"])]
    for frame in range(len(field.time)):
        for line in field.level_curves(frame, c0):
            xs.append(line[:, 0])
            ys.append(line[:, 1])
    x_all, y_all = np.concatenate(xs), np.concatenate(ys)
    x_all, y_all = x_all[np.isfinite(x_all)], y_all[np.isfinite(y_all)]
    cx, cy = 0.5 * (x_all.min() + x_all.max()), 0.5 * (y_all.min() + y_all.max())
    half = 0.5 * max(x_all.max() - x_all.min(), y_all.max() - y_all.min()) + margin
    left, right = max(cx - half, field.x[0]), min(cx + half, field.x[-1])
    bottom, top = max(cy - half, field.y[0]), min(cy + half, field.y[-1])
    return left, right, bottom, top


def plot_trajectory(
    signals: Mapping[str, np.ndarray],
    field: Field,
    c0: float,
    path: Path,
    times: tuple[float, ...],
) -> Path:
    """The map at ``times`` (s after the start): field, true c0 curve, the vessel's path and outline,
    the observer point x̂ and the estimated gradient every :data:`ARROW_EVERY` s."""
    t, x, y, psi = (np.asarray(signals[k]) for k in ("time", "usv.x", "usv.y", "usv.psi"))
    xhat_x, xhat_y = np.asarray(signals["controller.xhat_x"]), np.asarray(signals["controller.xhat_y"])
    gx, gy = np.asarray(signals["controller.grad_x"]), np.asarray(signals["controller.grad_y"])
    cx = np.mean([np.asarray(signals[f"usv.sensor_x[{i}]"]) for i in range(1, 5)], axis=0)
    cy = np.mean([np.asarray(signals[f"usv.sensor_y[{i}]"]) for i in range(1, 5)], axis=0)
    vmax = float(np.percentile(field.c, 99.9)) or 1.0
    left, right, bottom, top = _window(signals, field, c0)
    arrow = 0.12 * (right - left)
    fig = Figure(figsize=(11, 10.5))  # fixed margins: a layout engine would cost more than the drawing
    axes = fig.subplots(2, 2, sharex=True, sharey=True)
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.11, top=0.97, wspace=0.08, hspace=0.12)
    for ax, when in zip(axes.flat, times, strict=False):
        frame = _frame_at(field, t[0] + when)
        image = _draw_field(ax, field, frame, c0, vmax)
        upto = t <= field.time[frame] + 1e-9
        ax.plot(x[upto], y[upto], color="tab:green", lw=1.5)
        ax.plot(xhat_x[upto], xhat_y[upto], color="tab:blue", lw=1.0, ls="--")
        ax.plot(xhat_x[upto][-1:], xhat_y[upto][-1:], "X", color="tab:blue", ms=8, mec="white")
        ax.fill(*_vessel_outline(x[upto][-1], y[upto][-1], psi[upto][-1]).T, color="tab:green", ec="k")
        step = max(1, int(round(ARROW_EVERY / np.median(np.diff(t)))))
        shown = np.flatnonzero(upto)[::step]
        norm = np.hypot(gx[shown], gy[shown])
        ok = norm > 0
        ax.quiver(
            cx[shown][ok], cy[shown][ok], (gx[shown] / norm)[ok] * arrow, (gy[shown] / norm)[ok] * arrow,
            angles="xy", scale_units="xy", scale=1, color="tab:purple", width=0.004,
        )  # fmt: skip
        ax.set_title(f"t = {field.time[frame] - t[0]:.0f} s")
        ax.set_xlim(left, right)
        ax.set_ylim(bottom, top)
        ax.set_aspect("equal")
        ax.set_xlabel("x east [m]")
        ax.set_ylabel("y north [m]")
    handles = [
        Line2D([], [], color="tab:cyan", lw=1.4, label=f"true c = {c0:g} ppb curve"),
        Line2D([], [], color="tab:green", lw=1.5, label="vessel path (outline: now)"),
        Line2D([], [], color="tab:blue", ls="--", marker="X", label="observer point x̂"),
        Line2D([], [], color="tab:purple", marker=r"$\rightarrow$", ls="", ms=12,
                   label=f"estimated gradient direction (every {ARROW_EVERY:g} s)"),
    ]  # fmt: skip
    fig.legend(handles=handles, loc="lower center", ncol=2, fontsize=10)
    fig.colorbar(image, ax=axes, label="dye concentration [ppb]", shrink=0.7, pad=0.02)
    _save(fig, path)
    return path


def _two_panels() -> tuple[Figure, Any, Any]:
    """A figure of two panels over a shared time axis."""
    fig = Figure(figsize=(11, 6.5))
    top, bottom = fig.subplots(2, 1, sharex=True)
    fig.subplots_adjust(left=0.07, right=0.73, bottom=0.09, top=0.97, hspace=0.08)
    return fig, top, bottom


def _save_two_panels(fig: Figure, axes, path: Path) -> Path:
    """Grid and legend on each panel, then the figure written to ``path``."""
    for ax in axes:
        ax.grid(alpha=0.3)
        _legend_right(ax)
    return _save(fig, path)


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI, pil_kwargs=PNG_OPTIONS)
    return path


def _legend_right(ax) -> None:
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9, borderaxespad=0)


def _shade_transient(axes, t0: float, transient: float) -> None:
    for ax in axes:
        ax.axvspan(t0, t0 + transient, color="0.9", zorder=0, label="transient (no metrics)")


def plot_sensors(signals: Mapping[str, np.ndarray], c0: float, path: Path) -> Path:
    """The four fluorometer readings, their mean and the tracked level c0."""
    t = np.asarray(signals["time"])
    fig = Figure(figsize=(11, 4.5))
    ax = fig.subplots()
    fig.subplots_adjust(left=0.07, right=0.84, bottom=0.12, top=0.96)
    readings = [np.asarray(signals[f"sensor.c_meas[{i}]"]) for i in range(1, 5)]
    for i, reading in enumerate(readings, start=1):
        ax.plot(t, reading, lw=0.9, label=f"sensor {i}")
    ax.plot(t, np.mean(readings, axis=0), color="k", lw=2, label="mean of four")
    ax.axhline(c0, color="tab:red", ls="--", label=f"c0 = {c0:g} ppb")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("measured concentration [ppb]")
    _legend_right(ax)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_tracking(
    signals: Mapping[str, np.ndarray], field: Field, c0: float, transient: float, path: Path
) -> Path:
    """The level error (mean reading − c0, true c at the sensor centroid − c0) and the distance of
    the vessel to the true c0 curve over time."""
    t = np.asarray(signals["time"])
    measured = np.mean([np.asarray(signals[f"sensor.c_meas[{i}]"]) for i in range(1, 5)], axis=0)
    cx = np.mean([np.asarray(signals[f"usv.sensor_x[{i}]"]) for i in range(1, 5)], axis=0)
    cy = np.mean([np.asarray(signals[f"usv.sensor_y[{i}]"]) for i in range(1, 5)], axis=0)
    true = np.array(
        [field.sample(k, np.interp(ft, t, cx), np.interp(ft, t, cy)) for k, ft in enumerate(field.time)]
    )
    times, distance = distance_to_level_curve(
        field, c0, t, np.asarray(signals["usv.x"]), np.asarray(signals["usv.y"])
    )
    fig, top, bottom = _two_panels()
    _shade_transient((top, bottom), t[0], transient)
    top.plot(t, measured - c0, lw=0.9, color="k", label="mean of four readings − c0")
    top.plot(field.time, true - c0, "o-", ms=3, color="tab:orange", label="true c at the centroid − c0")
    top.axhline(0.0, color="tab:red", ls="--", lw=1)
    top.set_ylabel("level error [ppb]")
    bottom.plot(times, distance, "o-", ms=3, color="tab:blue", label=f"distance to the true {c0:g} ppb curve")
    bottom.set_ylabel("distance [m]")
    bottom.set_xlabel("time [s]")
    return _save_two_panels(fig, (top, bottom), path)


def plot_gradient(signals: Mapping[str, np.ndarray], field: Field, transient: float, path: Path) -> Path:
    """The estimated gradient against the true one at the sensor centroid: direction error and
    magnitude ratio over time (:func:`~plumecosim.mission.metrics.gradient_comparison`)."""
    t = np.asarray(signals["time"])
    times, error, ratio = gradient_comparison(signals, field)
    after = times >= t[0] + transient
    fig, top, bottom = _two_panels()
    _shade_transient((top, bottom), t[0], transient)
    top.plot(times, error, "o-", ms=3, color="tab:purple", label="direction error, estimated − true")
    top.axhline(0.0, color="k", lw=0.8)
    top.set_ylabel("direction error [°]")
    if after.any():
        median = float(np.nanmedian(np.abs(error[after])))
        top.axhline(
            median, color="tab:purple", ls=":", label=f"median |error| after transient: {median:.1f}°"
        )
        top.axhline(-median, color="tab:purple", ls=":")
    bottom.plot(times, ratio, "o-", ms=3, color="tab:green", label="|estimated| / |true|")
    bottom.axhline(1.0, color="k", lw=0.8, label="exact magnitude")
    bottom.set_ylabel("magnitude ratio [1]")
    bottom.set_xlabel("time [s]")
    return _save_two_panels(fig, (top, bottom), path)


def plot_actuation(signals: Mapping[str, np.ndarray], v_d: float, n_max: float, path: Path) -> Path:
    """Speed over ground against v_d, and the propeller commands and shaft speeds with ±n_max."""
    t, x, y = (np.asarray(signals[k]) for k in ("time", "usv.x", "usv.y"))
    fig, top, bottom = _two_panels()
    top.plot(t, np.hypot(np.gradient(x, t), np.gradient(y, t)), label="speed over ground")
    top.plot(t, np.asarray(signals["controller.nu_ref"]), ls=":", label="surge reference ν_ref")
    top.axhline(v_d, color="tab:red", ls="--", label=f"v_d = {v_d:g} m/s")
    top.set_ylabel("speed [m/s]")
    for side, colour in (("port", "tab:red"), ("stbd", "tab:green")):
        bottom.plot(
            t, np.asarray(signals[f"controller.n_{side}_cmd"]), color=colour, lw=0.8, label=f"{side} command"
        )
        if f"usv.n_{side}" in signals:
            bottom.plot(
                t,
                np.asarray(signals[f"usv.n_{side}"]),
                color=colour,
                lw=1.6,
                alpha=0.5,
                label=f"{side} shaft",
            )
    for limit in (n_max, -n_max):
        bottom.axhline(limit, color="k", ls="--", lw=1, label="propeller limit ±n_max" if limit > 0 else None)
    bottom.set_ylim(-1.15 * n_max, 1.15 * n_max)
    bottom.set_xlabel("time [s]")
    bottom.set_ylabel("propeller speed [rev/s]")
    return _save_two_panels(fig, (top, bottom), path)


def animate(signals: Mapping[str, np.ndarray], field: Field, c0: float, path: Path, fps: int = 5) -> Path:
    """A GIF of the vessel over the evolving field, one frame per snapshot: axes, colour bar, the
    vessel's outline, its wake (the last :data:`WAKE` s of positions) and the observer point."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    t, x, y, psi = (np.asarray(signals[k]) for k in ("time", "usv.x", "usv.y", "usv.psi"))
    xhat_x, xhat_y = np.asarray(signals["controller.xhat_x"]), np.asarray(signals["controller.xhat_y"])
    vmax = float(np.percentile(field.c, 99.9)) or 1.0
    left, right, bottom, top = _window(signals, field, c0)
    fig = Figure(figsize=(7, 6.5), layout="constrained")
    ax = fig.subplots()
    image = _draw_field(ax, field, 0, c0, vmax)
    fig.colorbar(image, ax=ax, label="dye concentration [ppb]", shrink=0.8)

    def draw(frame: int):
        for artist in [*ax.images, *ax.collections, *ax.lines, *ax.patches]:
            artist.remove()
        _draw_field(ax, field, frame, c0, vmax)
        now = field.time[frame]
        wake = (t <= now + 1e-9) & (t >= now - WAKE)
        i = int(np.flatnonzero(t <= now + 1e-9)[-1])
        ax.plot(x[wake], y[wake], color="darkgreen", lw=3, zorder=3)
        ax.fill(*_vessel_outline(x[i], y[i], psi[i]).T, color="tab:green", ec="k")
        ax.plot(xhat_x[i], xhat_y[i], "X", color="tab:blue", ms=9, mec="white")
        ax.set_title(f"t = {now - t[0]:.0f} s   (green: the vessel and its last {WAKE:g} s; ✕: x̂)")
        return []

    ax.set_xlim(left, right)
    ax.set_ylim(bottom, top)
    ax.set_aspect("equal")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    FuncAnimation(fig, draw, frames=len(field.time)).save(path, writer=PillowWriter(fps=fps))
    return path


#: every figure of a run by name; those after "actuation" need the plume field, "animation" is opt-in
FIGURES = ("sensors", "actuation", "trajectory", "tracking", "gradient", "animation")
#: the figures of each ``part`` of :func:`draw_figures` (two parts that take about as long to draw)
PARTS = {
    "all": FIGURES,
    "map": ("trajectory", "animation"),
    "others": ("sensors", "actuation", "tracking", "gradient"),
}


def draw_figures(
    out_dir: Path,
    signals: dict,
    field: Field | None,
    c0: float,
    v_d: float,
    n_max: float,
    transient: float,
    animation: bool = False,
    times: tuple[float, ...] | None = None,
    part: str = "all",
) -> list[Path]:
    """Draw the figures of a run of ``part`` (:data:`PARTS`) into ``out_dir``: the map, the
    tracking and gradient figures and the ``animation`` (if asked for) need the plume ``field``. The
    map's panels are at ``times`` (s after the start; default four spanning the run)."""
    t = signals["time"]
    times = times or tuple(np.linspace(0.0, t[-1] - t[0], 4))  # default: the panels span the run
    draw = {
        "sensors": lambda: plot_sensors(signals, c0, out_dir / "sensors.png"),
        "actuation": lambda: plot_actuation(signals, v_d, n_max, out_dir / "actuation.png"),
        "trajectory": lambda: plot_trajectory(signals, field, c0, out_dir / "trajectory.png", times),
        "tracking": lambda: plot_tracking(signals, field, c0, transient, out_dir / "tracking.png"),
        "gradient": lambda: plot_gradient(signals, field, transient, out_dir / "gradient.png"),
        "animation": lambda: animate(signals, field, c0, out_dir / "trajectory.gif"),
    }
    only = PARTS[part]
    wanted = [n for n in FIGURES[:2] if n in only]
    if field is not None:
        wanted += [n for n in FIGURES[2:] if n in only and (n != "animation" or animation)]
    return [draw[name]() for name in wanted]
