"""Figures of a plume-tracking run (matplotlib, PNG) and an optional animation.

Every figure has axis labels with units, its legend outside the data and a title naming the run
(:func:`run_caption`: the scenario's title, the controller's law and the seeds), so that figures of
two runs cannot be confused. ``trajectory.png``: the map at the start, a third, two thirds and the
end of the run, its window around the vessel, the vessel's path coloured by time, the observer
point x̂, the true curve, the current (an arrow and its speed) and the dye source;
``tracking.png``: the level error, the distance to the true curve and the controller's mode over
time; ``gradient.png``: the estimated gradient against the true one; ``actuation.png``: speed and
propeller commands with the propeller limits; ``sensors.png``: each fluorometer's reading beside
the true concentration at it, and their difference (calibration error and noise).
"""

from __future__ import annotations

import re
import textwrap
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.colors import ListedColormap, Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from plumecosim.mission.metrics import Field, distance_to_level_curve, gradient_comparison
from plumecosim.mission.scenario_file import recorded_settings
from plumecosim.physics.usv import BEAM, LENGTH

DPI = 120
#: PNG zlib level: 1 encodes several times faster than PIL's default 6, for files about a third larger
PNG_OPTIONS = {"compress_level": 1}
ARROW_EVERY = 3.0  # s between estimated-gradient arrows on the map
WAKE = 10.0  # s of past positions drawn behind the vessel in the animation
_SUPERSCRIPTS = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")
#: the controller's ``law_variant`` by number (``plumecosim.physics.controller.PARAMETER_LIMITS``,
#: the scenarios' ``[variants.controller.*]``; not imported: that module needs casadi)
LAW_VARIANTS = {0: "paper law", 1: "paper law as printed", 2: "robust", 3: "integrity"}
#: ``controller.mode`` by value (the description of ``mode`` in ``models/controller/model.toml``)
MODES = ("track", "search", "invalid", "reacquire", "approach", "degraded", "calibrate")
TIME_COLOURS = "viridis"  # the vessel's path by time on the map
FIELD_COLOURS = "Greys"  # the dye on the map: grey, under the coloured path, curve and arrows


def run_caption(title: str | None, parameters: Mapping[str, float] | None) -> str:
    """The line naming a run on its figures: the scenario's ``title``, the controller's law (its
    ``law_variant``, :data:`LAW_VARIANTS`) and every seed parameter among ``parameters``
    (``"comp.param"``: value).

    Examples
    --------
    >>> run_caption("Case 1", {"controller.law_variant": 2, "sensor.seed": 7, "controller.k2": 11.0})
    'Case 1 · controller: robust (law_variant 2) · seed: sensor.seed 7'
    """
    parameters = parameters or {}
    parts = [title] if title else []
    if "controller.law_variant" in parameters:
        variant = int(parameters["controller.law_variant"])
        name = LAW_VARIANTS.get(variant, "unknown law")
        parts.append(f"controller: {name} (law_variant {variant})")
    seeds = [f"{n} {int(v)}" for n, v in parameters.items() if re.fullmatch(r".*[._]seed", n)]
    if seeds:
        parts.append(f"seed: {', '.join(seeds)}")
    return " · ".join(parts)


def run_label_from_results(path: Path) -> tuple[str | None, dict[str, float]]:
    """The scenario title and the numeric parameters of a run as its ``results.nc`` at ``path``
    records them (the ``[scenario] title`` of the system file it keeps, the scalar parameter
    variables by their ``fmi_name``); what is not there is left out."""
    import netCDF4

    parameters = {}
    with netCDF4.Dataset(path) as results:
        text = results.__dict__.get("system_file", "")
        for variable in results.variables.values():
            if variable.dimensions or "fmi_name" not in variable.ncattrs():
                continue
            parameters[variable.getncattr("fmi_name")] = float(variable[...])
    return recorded_settings(text).get("title"), parameters


def _signal(signals: Mapping[str, np.ndarray], *names: str) -> np.ndarray | None:
    """The first of the signals ``names`` that was recorded, else None."""
    return next((np.asarray(signals[n]) for n in names if n in signals), None)


def _current(signals: Mapping[str, np.ndarray], parameters: Mapping[str, float]):
    """The water's current (u east, v north; m/s) over time: the plume's or the vessel's signal, else
    the plume's constant ``current_u0``/``current_v0``; None if none is known."""
    u = _signal(signals, "plume.current_u", "usv.current_u")
    v = _signal(signals, "plume.current_v", "usv.current_v")
    if u is not None and v is not None:
        return u, v
    if "plume.current_u0" in parameters and "plume.current_v0" in parameters:
        ones = np.ones(len(signals["time"]))
        return parameters["plume.current_u0"] * ones, parameters["plume.current_v0"] * ones
    return None


def _draw_current(ax, u: float, v: float, window: tuple) -> None:
    """An arrow of the current's direction in the map's upper left corner, labelled with its speed."""
    left, right, bottom, top = window
    speed, size = float(np.hypot(u, v)), 0.1 * max(right - left, top - bottom)
    box = {"boxstyle": "round,pad=0.25", "fc": "white", "ec": "0.5", "alpha": 0.85}
    if speed == 0:
        ax.text(left + 0.04 * (right - left), top - 0.06 * (top - bottom), "no current", fontsize=9,
                bbox=box, va="top", gid="current")  # fmt: skip
        return
    centre = np.array([left + 0.16 * (right - left), top - 0.2 * (top - bottom)])
    tip = centre + 0.5 * size * np.array([u, v]) / speed
    ax.annotate(
        "", xy=tip, xytext=2 * centre - tip, gid="current",
        arrowprops={"arrowstyle": "-|>,head_width=0.35,head_length=0.7", "color": "tab:blue", "lw": 2.5},
    )  # fmt: skip
    ax.text(centre[0], centre[1] + 0.62 * size, f"current {speed:.2f} m/s", fontsize=9, ha="center",
            va="bottom", bbox=box)  # fmt: skip


def _path_by_time(ax, x: np.ndarray, y: np.ndarray, t: np.ndarray, norm: Normalize) -> LineCollection:
    """The vessel's path as segments coloured by their time (s after the start), over a dark halo."""
    ax.plot(x, y, color="0.1", lw=3.4, solid_capstyle="round")
    points = np.column_stack([x, y])
    path = LineCollection(
        np.stack([points[:-1], points[1:]], axis=1), cmap=TIME_COLOURS, norm=norm, lw=2.2, gid="path"
    )
    path.set_array(0.5 * (t[:-1] + t[1:]))
    ax.add_collection(path)
    return path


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
        field.c[frame], origin="lower", extent=extent, interpolation="nearest", cmap=FIELD_COLOURS, vmin=0.0,
        vmax=vmax,
    )  # fmt: skip
    for line in field.level_curves(frame, c0):
        ax.plot(line[:, 0], line[:, 1], color="tab:red", lw=1.4)
    return image


def _draw_land(ax, parameters: Mapping) -> None:
    """The land cells of the run's ``plume.land_file`` (a string among ``parameters``; nothing
    without it), filled in sand colour above the field."""
    name = parameters.get("plume.land_file")
    if not isinstance(name, str) or not name or not Path(name).is_file():
        return
    from plumecosim.mission.land import read_fmu_land

    cells, (x_min, y_min, dx) = read_fmu_land(name)
    ny, nx = cells.shape
    extent = (x_min, x_min + nx * dx, y_min, y_min + ny * dx)
    ax.imshow(
        np.ma.masked_where(~cells, np.ones(cells.shape)), origin="lower", extent=extent,
        interpolation="nearest", cmap=ListedColormap(["tan"]), vmin=0, vmax=1, zorder=2.5, gid="land",
    )  # fmt: skip


def _vessel_outline(x: float, y: float, psi: float) -> np.ndarray:
    """The vessel's outline (a pointed box of its length and beam) at a pose, m."""
    half, side = LENGTH / 2, BEAM / 2
    body = np.array([[half, 0.0], [0.5 * half, side], [-half, side], [-half, -side], [0.5 * half, -side]])
    rotation = np.array([[np.cos(psi), -np.sin(psi)], [np.sin(psi), np.cos(psi)]])
    return body @ rotation.T + (x, y)


def _domain_box(field: Field) -> tuple[float, float, float, float]:
    """The plume's modelled water, ``(x_min, x_max, y_min, y_max)``: the outer edges of the field's cells."""
    half_x, half_y = 0.5 * (field.x[1] - field.x[0]), 0.5 * (field.y[1] - field.y[0])
    return field.x[0] - half_x, field.x[-1] + half_x, field.y[0] - half_y, field.y[-1] + half_y


def _left_domain(signals: Mapping[str, np.ndarray], field: Field) -> bool:
    """True when the vessel's path leaves the plume's modelled water."""
    x_min, x_max, y_min, y_max = _domain_box(field)
    x, y = np.asarray(signals["usv.x"]), np.asarray(signals["usv.y"])
    x, y = x[np.isfinite(x) & np.isfinite(y)], y[np.isfinite(x) & np.isfinite(y)]
    return bool(len(x)) and bool(x.min() < x_min or x.max() > x_max or y.min() < y_min or y.max() > y_max)


def _window(signals: Mapping[str, np.ndarray], field: Field, c0: float, margin: float = 4.0) -> tuple:
    """Square map window around the vessel's path, the observer point and the true curve (within the
    field, unless the vessel left the modelled water: then around its path)."""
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
    if _left_domain(signals, field):
        return cx - half, cx + half, cy - half, cy + half
    left, right = max(cx - half, field.x[0]), min(cx + half, field.x[-1])
    bottom, top = max(cy - half, field.y[0]), min(cy + half, field.y[-1])
    return left, right, bottom, top


def plot_trajectory(
    signals: Mapping[str, np.ndarray],
    field: Field,
    c0: float,
    path: Path,
    times: tuple[float, ...],
    caption: str = "",
    parameters: Mapping[str, float] | None = None,
) -> Path:
    """The map at ``times`` (s after the start): field, true c0 curve, the vessel's path coloured by
    time and its outline, the observer point x̂, the estimated gradient every :data:`ARROW_EVERY` s,
    the current at that time (an arrow and its speed), the dye source (``plume.source_x``,
    ``plume.source_y`` among ``parameters``), the land of ``plume.land_file`` (sand) and the edge of
    the modelled water (the plume's domain, dashed; in the legend when the vessel left it)."""
    parameters = parameters or {}
    t, x, y, psi = (np.asarray(signals[k]) for k in ("time", "usv.x", "usv.y", "usv.psi"))
    xhat_x, xhat_y = np.asarray(signals["controller.xhat_x"]), np.asarray(signals["controller.xhat_y"])
    gx, gy = np.asarray(signals["controller.grad_x"]), np.asarray(signals["controller.grad_y"])
    cx = np.mean([np.asarray(signals[f"usv.sensor_x[{i}]"]) for i in range(1, 5)], axis=0)
    cy = np.mean([np.asarray(signals[f"usv.sensor_y[{i}]"]) for i in range(1, 5)], axis=0)
    current = _current(signals, parameters)
    source = tuple(parameters.get(f"plume.source_{axis}") for axis in "xy")
    frames = [_frame_at(field, t[0] + when) for when in times]
    vmax = float(np.percentile(field.c[frames], 99.9)) or 1.0  # of the panels' frames: one scale for them
    window = left, right, bottom, top = _window(signals, field, c0)
    arrow = 0.12 * (right - left)
    norm = Normalize(0.0, max(float(t[-1] - t[0]), 1e-9))
    fig = Figure(figsize=(11.5, 10.8))  # fixed margins: a layout engine would cost more than the drawing
    axes = fig.subplots(2, 2, sharex=True, sharey=True)
    fig.subplots_adjust(left=0.06, right=0.8, bottom=0.11, top=0.93, wspace=0.08, hspace=0.12)
    for ax, frame in zip(axes.flat, frames, strict=False):
        image = _draw_field(ax, field, frame, c0, vmax)
        _draw_land(ax, parameters)
        x_min, x_max, y_min, y_max = _domain_box(field)
        ax.plot([x_min, x_max, x_max, x_min, x_min], [y_min, y_min, y_max, y_max, y_min], color="k",
                ls="--", lw=1.2, zorder=3, gid="domain")  # fmt: skip
        upto = t <= field.time[frame] + 1e-9
        now = int(np.flatnonzero(upto)[-1])
        if None not in source:
            ax.plot(*source, "*", color="gold", mec="k", ms=15, zorder=4, gid="source")
        path_by_time = _path_by_time(ax, x[upto], y[upto], t[upto] - t[0], norm)
        ax.plot(xhat_x[upto], xhat_y[upto], color="k", lw=0.8, ls="--", alpha=0.7)
        ax.plot(xhat_x[now], xhat_y[now], "X", color="tab:blue", ms=8, mec="white")
        ax.fill(*_vessel_outline(x[now], y[now], psi[now]).T, color="white", ec="k")
        step = max(1, int(round(ARROW_EVERY / np.median(np.diff(t)))))
        shown = np.flatnonzero(upto)[::step]
        norm_g = np.hypot(gx[shown], gy[shown])
        ok = norm_g > 0
        ax.quiver(
            cx[shown][ok], cy[shown][ok], (gx[shown] / norm_g)[ok] * arrow, (gy[shown] / norm_g)[ok] * arrow,
            angles="xy", scale_units="xy", scale=1, color="tab:orange", width=0.004,
        )  # fmt: skip
        if current is not None:
            _draw_current(ax, current[0][now], current[1][now], window)
        ax.set_title(f"t = {field.time[frame] - t[0]:.0f} s", y=1.0)  # y: no search for room above
        ax.set_xlim(left, right)
        ax.set_ylim(bottom, top)
        ax.set_aspect("equal")
        ax.set_xlabel("x east [m]")
        ax.set_ylabel("y north [m]")
    handles = [
        Line2D([], [], color="tab:red", lw=1.4, label=f"true c = {c0:g} ppb curve"),
        Line2D([], [], color=path_by_time.cmap(0.6), lw=1.8, label="vessel path by time (outline: now)"),
        Line2D([], [], color="k", ls="--", lw=0.8, marker="X", mfc="tab:blue", mec="white", ms=8,
               label="observer point x̂"),
        Line2D([], [], color="tab:orange", marker=r"$\rightarrow$", ls="", ms=12,
               label=f"estimated gradient direction (every {ARROW_EVERY:g} s)"),
    ]  # fmt: skip
    if current is not None:
        handles.append(
            Line2D([], [], color="tab:blue", marker=r"$\rightarrow$", ls="", ms=14, label="current")
        )
    if None not in source:
        handles.append(
            Line2D([], [], color="gold", mec="k", marker="*", ls="", ms=13,
                   label=f"dye source ({source[0]:g}, {source[1]:g}) m")
        )  # fmt: skip
    if _left_domain(signals, field):
        handles.append(Line2D([], [], color="k", ls="--", lw=1.2, label="edge of the modelled water"))
    fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=10)
    # the colour bars in axes of their own: fig.colorbar(ax=...) would shrink the panels, twice
    fig.colorbar(path_by_time, cax=fig.add_axes((0.835, 0.3, 0.017, 0.5)), label="time since the start [s]")
    fig.colorbar(image, cax=fig.add_axes((0.925, 0.3, 0.017, 0.5)), label="dye concentration [ppb]")
    _title(fig, caption)
    _save(fig, path)
    return path


def _title(fig: Figure, caption: str, fontsize: float = 11) -> None:
    """The run's caption (:func:`run_caption`) over the figure, broken into lines at its width."""
    if caption:
        characters = int(fig.get_figwidth() * 72 / (0.55 * fontsize))  # a character ~0.55 em wide
        text = textwrap.fill(caption, width=max(characters, 40))
        fig.suptitle(text, fontsize=fontsize)
        lines = text.count("\n") + 1
        if lines > 1 and fig.get_layout_engine() is None:  # room above the panels for every line
            room = (0.2 + 1.4 * lines * fontsize / 72) / fig.get_figheight()
            fig.subplots_adjust(top=min(fig.subplotpars.top, 1 - room))


def _panels(count: int = 2, heights: tuple[float, ...] | None = None, height: float = 6.5):
    """A figure of ``count`` panels over a shared time axis, room for the caption above; returns
    ``(figure, panel, panel, ...)``."""
    fig = Figure(figsize=(11, height))
    axes = fig.subplots(count, 1, sharex=True, squeeze=False, height_ratios=heights)[:, 0]
    top = 1 - 0.45 / height  # 0.45 in for the caption
    fig.subplots_adjust(left=0.085, right=0.73, bottom=0.6 / height, top=top, hspace=0.08)
    return (fig, *axes)


def _save_panels(fig: Figure, axes, path: Path, caption: str = "") -> Path:
    """Grid and legend on each panel, the caption above, then the figure written to ``path``."""
    for ax in axes:
        ax.grid(alpha=0.3)
        _legend_right(ax)
    _title(fig, caption)
    return _save(fig, path)


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI, pil_kwargs=PNG_OPTIONS)
    return path


def _legend_right(ax) -> None:
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9, borderaxespad=0)


def _shade_transient(axes, t0: float, transient: float) -> None:
    for ax in axes:
        ax.axvspan(t0, t0 + transient, color="0.9", zorder=0, label="transient (no metrics)")


def plot_sensors(signals: Mapping[str, np.ndarray], c0: float, path: Path, caption: str = "") -> Path:
    """Each fluorometer's reading (solid) beside the true concentration at it (dashed, same colour;
    ``sensor.c_true[i]``, else ``plume.c[i]``), their mean and the tracked level c0; below, each
    reading − true: its calibration error and noise, apart from the gradient across the sensors.
    Each line is labelled (``sensor 2 true``); the legend says the colours and the styles once."""
    t = np.asarray(signals["time"])
    readings = [np.asarray(signals[f"sensor.c_meas[{i}]"]) for i in range(1, 5)]
    trues = [_signal(signals, f"sensor.c_true[{i}]", f"plume.c[{i}]") for i in range(1, 5)]
    known = all(true is not None for true in trues)
    fig, *axes = _panels(2, (3, 2), height=6.0) if known else _panels(1, height=4.5)
    top = axes[0]
    colours = ("tab:blue", "tab:orange", "tab:green", "tab:red")
    for i, (reading, true, colour) in enumerate(zip(readings, trues, colours, strict=True), start=1):
        top.plot(t, reading, lw=0.9, color=colour, label=f"sensor {i} measured")
        if known:
            top.plot(t, true, lw=1.2, ls="--", color=colour, alpha=0.8, label=f"sensor {i} true")
            axes[1].plot(t, reading - true, lw=0.9, color=colour, label=f"sensor {i} measured − true")
    top.plot(t, np.mean(readings, axis=0), color="k", lw=2, label="mean of four measured")
    top.axhline(c0, color="k", ls=":", lw=1.5, label=f"c0 = {c0:g} ppb")
    top.set_ylabel("concentration [ppb]")
    handles = [Line2D([], [], color=colour, lw=2, label=f"sensor {i}") for i, colour in enumerate(colours, 1)]
    handles.append(Line2D([], [], color="0.3", lw=0.9, label="measured"))
    if known:
        handles.append(Line2D([], [], color="0.3", lw=1.2, ls="--", label="true, at the sensor"))
        axes[1].axhline(0.0, color="k", lw=0.8)
        axes[1].set_ylabel("measured − true [ppb]")
    handles += top.lines[-2:]  # the mean and c0
    top.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9, borderaxespad=0)
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    _title(fig, caption)
    return _save(fig, path)


def _plot_modes(ax, t: np.ndarray, mode: np.ndarray) -> None:
    """``controller.mode`` over time on a panel whose rows are the modes by name (:data:`MODES`, track
    on top); its legend gives the share of the run in each mode that occurred."""
    share = [(name, np.mean(mode == value)) for value, name in enumerate(MODES)]
    shares = [f"{name} {100 * fraction:.0f} %" for name, fraction in share if fraction > 0]
    lines = [", ".join(shares[i : i + 2]) for i in range(0, len(shares), 2)]  # two a line
    label = "\n".join(["controller mode, share of the run:", *lines])
    ax.step(t, mode, where="post", color="k", lw=1.2, label=label, gid="mode")
    ax.set_yticks(range(len(MODES)), MODES)
    ax.set_ylim(len(MODES) - 0.5, -0.5)


def plot_tracking(
    signals: Mapping[str, np.ndarray],
    field: Field,
    c0: float,
    transient: float,
    path: Path,
    caption: str = "",
) -> Path:
    """The level error (mean reading − c0, true c at the sensor centroid − c0), the distance of the
    vessel to the true c0 curve and the controller's mode (``controller.mode``, if recorded) over
    time."""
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
    mode = _signal(signals, "controller.mode")
    if mode is not None:
        fig, top, middle, bottom = _panels(3, (3, 3, 2), height=7.8)
        axes = (top, middle, bottom)
    else:
        fig, top, middle = _panels(2)
        axes = (top, middle)
    _shade_transient(axes, t[0], transient)
    top.plot(t, measured - c0, lw=0.9, color="k", label="mean of four readings − c0")
    top.plot(field.time, true - c0, "o-", ms=3, color="tab:orange", label="true c at the centroid − c0")
    top.axhline(0.0, color="tab:red", ls="--", lw=1)
    top.set_ylabel("level error [ppb]")
    middle.plot(times, distance, "o-", ms=3, color="tab:blue", label=f"distance to the true {c0:g} ppb curve")
    middle.set_ylabel("distance [m]")
    if mode is not None:
        _plot_modes(bottom, t, np.rint(mode))
    axes[-1].set_xlabel("time [s]")
    return _save_panels(fig, axes, path, caption)


def plot_gradient(
    signals: Mapping[str, np.ndarray], field: Field, transient: float, path: Path, caption: str = ""
) -> Path:
    """The estimated gradient against the true one at the sensor centroid: direction error and
    magnitude ratio over time (:func:`~plumecosim.mission.metrics.gradient_comparison`)."""
    t = np.asarray(signals["time"])
    times, error, ratio = gradient_comparison(signals, field)
    after = times >= t[0] + transient
    fig, top, bottom = _panels()
    _shade_transient((top, bottom), t[0], transient)
    top.plot(times, error, "o-", ms=3, color="tab:purple", label="direction error, estimated − true")
    top.axhline(0.0, color="k", lw=0.8)
    top.set_ylabel("direction error [°]")
    if np.isfinite(error[after]).any():  # none in a run stopped before the gradient was estimated
        median = float(np.nanmedian(np.abs(error[after])))
        top.axhline(
            median, color="tab:purple", ls=":", label=f"median |error| after transient: {median:.1f}°"
        )
        top.axhline(-median, color="tab:purple", ls=":")
    bottom.plot(times, ratio, "o-", ms=3, color="tab:green", label="|estimated| / |true|")
    bottom.axhline(1.0, color="k", lw=0.8, label="exact magnitude")
    bottom.set_ylabel("magnitude ratio [1]")
    bottom.set_xlabel("time [s]")
    return _save_panels(fig, (top, bottom), path, caption)


def plot_actuation(
    signals: Mapping[str, np.ndarray], v_d: float, n_max: float, path: Path, caption: str = ""
) -> Path:
    """Speed over ground against v_d, and the propeller commands and shaft speeds with ±n_max."""
    t, x, y = (np.asarray(signals[k]) for k in ("time", "usv.x", "usv.y"))
    fig, top, bottom = _panels()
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
    return _save_panels(fig, (top, bottom), path, caption)


def animate(
    signals: Mapping[str, np.ndarray],
    field: Field,
    c0: float,
    path: Path,
    fps: int = 5,
    caption: str = "",
    parameters: Mapping[str, float] | None = None,
) -> Path:
    """A GIF of the vessel over the evolving field, one frame per snapshot: axes, colour bar, the
    vessel's outline, its wake (the last :data:`WAKE` s of positions), the observer point, the
    current and the dye source (as on the map)."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    parameters = parameters or {}
    t, x, y, psi = (np.asarray(signals[k]) for k in ("time", "usv.x", "usv.y", "usv.psi"))
    xhat_x, xhat_y = np.asarray(signals["controller.xhat_x"]), np.asarray(signals["controller.xhat_y"])
    current = _current(signals, parameters)
    source = tuple(parameters.get(f"plume.source_{axis}") for axis in "xy")
    vmax = float(np.percentile(field.c, 99.9)) or 1.0
    window = left, right, bottom, top = _window(signals, field, c0)
    fig = Figure(figsize=(7, 6.8), layout="constrained")
    ax = fig.subplots()
    image = _draw_field(ax, field, 0, c0, vmax)
    fig.colorbar(image, ax=ax, label="dye concentration [ppb]", shrink=0.8)
    _title(fig, caption, fontsize=9)

    def draw(frame: int):
        for artist in [*ax.images, *ax.collections, *ax.lines, *ax.patches, *ax.texts]:
            artist.remove()
        _draw_field(ax, field, frame, c0, vmax)
        now = field.time[frame]
        wake = (t <= now + 1e-9) & (t >= now - WAKE)
        i = int(np.flatnonzero(t <= now + 1e-9)[-1])
        if None not in source:
            ax.plot(*source, "*", color="gold", mec="k", ms=13, zorder=4)
        ax.plot(x[wake], y[wake], color="darkgreen", lw=3, zorder=3)
        ax.fill(*_vessel_outline(x[i], y[i], psi[i]).T, color="tab:green", ec="k")
        ax.plot(xhat_x[i], xhat_y[i], "X", color="tab:blue", ms=9, mec="white")
        if current is not None:
            _draw_current(ax, current[0][i], current[1][i], window)
        ax.set_title(f"t = {now - t[0]:.0f} s   (green: the vessel and its last {WAKE:g} s; ✕: x̂; ★: source)")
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
#: the figures of each ``part`` of :func:`draw_figures` (two parts that take about as long to draw),
#: but for :data:`EITHER_PART`
PARTS = {
    "all": FIGURES,
    "map": ("trajectory", "animation"),
    "others": ("actuation", "tracking", "gradient"),
}
#: drawn with the map, or with the others when the map's part has the animation (seconds long): the
#: parts then end together (Case 1: the map 0.45 s, the sensors 0.2 s, the others 0.6 s)
EITHER_PART = "sensors"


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
    title: str | None = None,
    parameters: Mapping[str, float] | None = None,
    part: str = "all",
) -> list[Path]:
    """Draw the figures of a run of ``part`` (:data:`PARTS`, :data:`EITHER_PART`) into ``out_dir``:
    the map, the tracking and gradient figures and the ``animation`` (if asked for) need the plume
    ``field``. The
    map's panels are at ``times`` (s after the start; default four spanning the run). Every figure's
    title names the run (:func:`run_caption` of the scenario's ``title`` and the run's
    ``parameters``, ``"comp.param"``: value, which also place the dye source on the map); without
    either, both are read from ``out_dir/results.nc`` if it is there (a run drawn again)."""
    t = signals["time"]
    times = times or tuple(np.linspace(0.0, t[-1] - t[0], 4))  # default: the panels span the run
    if title is None and parameters is None and (out_dir / "results.nc").is_file():
        title, parameters = run_label_from_results(out_dir / "results.nc")
    parameters = dict(parameters or {})
    caption = run_caption(title, parameters)
    draw = {  # positional arguments: tests stand in for a figure with a function of *args
        "sensors": lambda: plot_sensors(signals, c0, out_dir / "sensors.png", caption),
        "actuation": lambda: plot_actuation(signals, v_d, n_max, out_dir / "actuation.png", caption),
        "trajectory": lambda: plot_trajectory(
            signals, field, c0, out_dir / "trajectory.png", times, caption, parameters
        ),
        "tracking": lambda: plot_tracking(signals, field, c0, transient, out_dir / "tracking.png", caption),
        "gradient": lambda: plot_gradient(signals, field, transient, out_dir / "gradient.png", caption),
        "animation": lambda: animate(signals, field, c0, out_dir / "trajectory.gif", 5, caption, parameters),
    }
    only = PARTS[part]
    if part == ("others" if animation and field is not None else "map"):
        only = (EITHER_PART, *only)
    wanted = [n for n in FIGURES[:2] if n in only]
    if field is not None:
        wanted += [n for n in FIGURES[2:] if n in only and (n != "animation" or animation)]
    return [draw[name]() for name in wanted]
