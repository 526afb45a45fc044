"""Figures of a plume-tracking run, like the paper's (matplotlib, PNG), and an optional animation."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from plumecosim.mission.metrics import Field


def _frame_at(field: Field, t: float) -> int:
    return int(np.argmin(np.abs(field.time - t)))


def _draw_field(ax, field: Field, frame: int, c0: float, vmax: float):
    image = ax.pcolormesh(
        field.x, field.y, field.c[frame], shading="auto", cmap="magma_r", vmin=0.0, vmax=vmax
    )
    for line in field.level_curves(frame, c0):
        ax.plot(line[:, 0], line[:, 1], color="tab:cyan", lw=1.2)
    return image


def plot_trajectory(
    signals: Mapping[str, np.ndarray],
    field: Field,
    c0: float,
    path: Path,
    times: tuple[float, ...] = (0.0, 20.0, 40.0, 60.0),
    margin: float = 15.0,
) -> Path:
    """Vessel trajectory over the concentration field at the given times, c0 curve drawn."""
    t, x, y = (np.asarray(signals[k]) for k in ("time", "usv.x", "usv.y"))
    vmax = float(np.percentile(field.c, 99.9)) or 1.0
    fig = Figure(figsize=(10, 9), constrained_layout=True)
    axes = fig.subplots(2, 2, sharex=True, sharey=True)
    window = (x.min() - margin, x.max() + margin, y.min() - margin, y.max() + margin)
    for ax, when in zip(axes.flat, times, strict=False):
        frame = _frame_at(field, t[0] + when)
        image = _draw_field(ax, field, frame, c0, vmax)
        upto = t <= field.time[frame] + 1e-9
        ax.plot(x[upto], y[upto], color="tab:green", lw=1.5, label="vessel path")
        ax.plot(x[upto][-1:], y[upto][-1:], "o", color="tab:green", ms=6)
        ax.plot([], [], color="tab:cyan", label=f"c = {c0:g} ppb (true)")
        ax.set_title(f"T = {field.time[frame] - t[0]:.0f} s")
        ax.set_xlim(window[0], window[1])
        ax.set_ylim(window[2], window[3])
        ax.set_aspect("equal")
        ax.set_xlabel("x east [m]")
        ax.set_ylabel("y north [m]")
    axes.flat[0].legend(loc="upper left", fontsize=8)
    fig.colorbar(image, ax=axes, label="dye concentration [ppb]", shrink=0.8)
    fig.savefig(path, dpi=110)
    return path


def plot_sensors(signals: Mapping[str, np.ndarray], c0: float, path: Path) -> Path:
    """The four fluorometer readings, their mean and the tracked level c0."""
    t = np.asarray(signals["time"])
    fig = Figure(figsize=(10, 4.5), constrained_layout=True)
    ax = fig.subplots()
    readings = [np.asarray(signals[f"sensor.c_meas[{i}]"]) for i in range(1, 5)]
    for i, reading in enumerate(readings, start=1):
        ax.plot(t, reading, lw=0.9, label=f"sensor {i}")
    ax.plot(t, np.mean(readings, axis=0), color="k", lw=2, label="mean of four")
    ax.axhline(c0, color="tab:red", ls="--", label=f"c0 = {c0:g} ppb")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("measured concentration [ppb]")
    ax.legend(ncol=3, fontsize=8)
    ax.grid(alpha=0.3)
    fig.savefig(path, dpi=110)
    return path


def plot_actuation(signals: Mapping[str, np.ndarray], v_d: float, path: Path) -> Path:
    """Speed over ground against v_d, and the thruster commands."""
    t, x, y = (np.asarray(signals[k]) for k in ("time", "usv.x", "usv.y"))
    fig = Figure(figsize=(10, 6), constrained_layout=True)
    (top, bottom) = fig.subplots(2, 1, sharex=True)
    top.plot(t, np.hypot(np.gradient(x, t), np.gradient(y, t)), label="speed over ground")
    top.plot(t, np.asarray(signals["controller.nu_ref"]), ls=":", label="ν reference")
    top.axhline(v_d, color="tab:red", ls="--", label=f"v_d = {v_d:g} m/s")
    top.set_ylabel("speed [m/s]")
    top.legend(fontsize=8)
    top.grid(alpha=0.3)
    for side in ("port", "stbd"):
        bottom.plot(t, np.asarray(signals[f"controller.n_{side}_cmd"]), label=f"{side} command")
    bottom.set_xlabel("time [s]")
    bottom.set_ylabel("propeller speed [rev/s]")
    bottom.legend(fontsize=8)
    bottom.grid(alpha=0.3)
    fig.savefig(path, dpi=110)
    return path


def animate(signals: Mapping[str, np.ndarray], field: Field, c0: float, path: Path, fps: int = 5) -> Path:
    """A GIF of the vessel over the evolving field, one frame per snapshot."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    t, x, y = (np.asarray(signals[k]) for k in ("time", "usv.x", "usv.y"))
    vmax = float(np.percentile(field.c, 99.9)) or 1.0
    fig = Figure(figsize=(6, 6))
    ax = fig.subplots()

    def draw(frame: int):
        ax.clear()
        _draw_field(ax, field, frame, c0, vmax)
        upto = t <= field.time[frame] + 1e-9
        ax.plot(x[upto], y[upto], color="tab:green")
        ax.set_title(f"T = {field.time[frame] - t[0]:.0f} s")
        ax.set_xlim(x.min() - 15, x.max() + 15)
        ax.set_ylim(y.min() - 15, y.max() + 15)
        ax.set_aspect("equal")
        return []

    FuncAnimation(fig, draw, frames=len(field.time)).save(path, writer=PillowWriter(fps=fps))
    return path
