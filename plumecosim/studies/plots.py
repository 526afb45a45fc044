"""Summary plots of a study (matplotlib, PNG): heat maps over two parameters, lines, scatters.

A stability bound can be drawn over a heat map: either a callable ``bound(x) -> y`` (for
example a sampled-loop stability bound ``k2_max(k1)``) or a sequence of (x, y) points. Axes and
titles name each quantity once and its unit once (:func:`axis_label`: ``controller.k2 [1/s]``,
``mean distance to curve [m]``), the unit from the study file's ``units``.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from plumecosim.mission.plots import pretty_unit  # noqa: E402

Bound = Callable[[np.ndarray], np.ndarray] | Sequence[Sequence[float]]


def quantity_name(name: str, units: str | None = None) -> str:
    """A study quantity's name as a figure says it: a metric's snake_case name as words, without the
    unit it ends in (its ``units`` say it once, beside); a parameter's ``comp.param`` as it is.

    Examples
    --------
    >>> quantity_name("yaw_rate_oscillation_rad_s", "rad/s"), quantity_name("controller.k2", "1/s")
    ('yaw rate oscillation', 'controller.k2')
    """
    if units:
        spelled = re.sub(r"[^0-9A-Za-z]+", "_", units).strip("_").lower()  # "m2/(s.ppb2)" -> "m2_s_ppb2"
        for ending in (spelled, spelled.replace("1_", "per_")):
            if name.lower().endswith(f"_{ending}") and len(name) > len(ending) + 1:
                name = name[: -len(ending) - 1]
                break
    return name if "." in name else name.replace("_", " ")


def axis_label(name: str, units: str | None = None) -> str:
    """An axis's label: the quantity's name once (:func:`quantity_name`) and its unit once.

    Examples
    --------
    >>> axis_label("controller.k2", "1/s"), axis_label("mean_distance_to_curve_m", "m")
    ('controller.k2 [1/s]', 'mean distance to curve [m]')
    >>> axis_label("laps")
    'laps'
    """
    quantity = quantity_name(name, units)
    return f"{quantity} [{pretty_unit(units)}]" if units else quantity


def _label(dataset, name: str) -> str:
    return axis_label(name, dataset[name].attrs.get("units"))


def _name(dataset, name: str) -> str:
    return quantity_name(name, dataset[name].attrs.get("units"))


def _file_name(text: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in text)


def _draw_bound(ax, bound: Bound, x_limits: tuple[float, float]) -> None:
    if callable(bound):
        try:  # a region's outline, as (x, y) points
            outline = np.asarray(bound(), dtype=float)
        except TypeError:  # a curve y = bound(x)
            outline = None
        if outline is not None:
            x, y = outline[:, 0], outline[:, 1]
        else:
            x = np.linspace(*x_limits, 200)
            y = np.array([float(bound(value)) for value in x])
    else:
        points = np.asarray(bound, dtype=float)
        if points.ndim != 2 or points.shape[1] != 2:
            raise ValueError(
                f"bound: expected a callable or a list of (x, y) points, got shape {points.shape}"
            )
        x, y = points[:, 0], points[:, 1]
    ax.plot(x, y, color="white", lw=2.5)
    ax.plot(x, y, color="tab:red", lw=1.5, label="stability bound")
    ax.legend(loc="upper left", fontsize=8)


def _axes() -> tuple[Figure, object]:
    """A study figure and its axes (one size for every study plot)."""
    fig = Figure(figsize=(6.4, 4.8), layout="constrained")
    return fig, fig.subplots()


def _finish(
    fig: Figure, ax, dataset, metric: str, x: str, path: str | Path, title_end: str = "", grid=True
) -> Path:
    """Label x, title the figure ``<study>: <metric><title_end>`` and write it to ``path``."""
    ax.set_xlabel(_label(dataset, x))
    ax.set_title(f"{dataset.attrs.get('study', '')}: {_name(dataset, metric)}{title_end}")
    if grid:
        ax.grid(True, alpha=0.3)
    path = Path(path)
    fig.savefig(path, dpi=120)
    return path


def plot_heatmap(dataset, metric: str, x: str, y: str, path: str | Path, bound: Bound | None = None) -> Path:
    """Heat map of ``metric`` over the grid parameters ``x`` and ``y`` (mean over other dims).

    Parameters
    ----------
    dataset : xarray.Dataset
        A grid study's summary (:func:`plumecosim.studies.summary.summary_dataset`).
    metric, x, y : str
        The metric to colour by and the two parameters on the axes.
    path : str or Path
        The PNG to write.
    bound : callable or sequence of (x, y), optional
        A stability bound drawn on the same axes.
    """
    values = dataset[metric]
    others = [dim for dim in values.dims if dim not in (x, y)]
    if others:
        values = values.mean(others, skipna=True)
    values = values.transpose(y, x)
    fig, ax = _axes()
    mesh = ax.pcolormesh(
        dataset[x].values, dataset[y].values, values.values, shading="nearest", cmap="viridis"
    )
    fig.colorbar(mesh, ax=ax, label=_label(dataset, metric))
    x_limits = _padded(dataset[x].values)
    if bound is not None:
        _draw_bound(ax, bound, x_limits)
    ax.set_xlim(*x_limits)
    ax.set_ylim(*_padded(dataset[y].values))
    ax.set_ylabel(_label(dataset, y))
    mean_over = f" (mean over {', '.join(others)})" if others else ""
    return _finish(fig, ax, dataset, metric, x, path, mean_over, grid=False)


def _padded(values: np.ndarray) -> tuple[float, float]:
    """Axis limits that enclose the cells of a 'nearest' pcolormesh."""
    values = np.sort(np.asarray(values, dtype=float))
    if len(values) == 1:
        return values[0] - 0.5, values[0] + 0.5
    return values[0] - (values[1] - values[0]) / 2, values[-1] + (values[-1] - values[-2]) / 2


def _margin(values: np.ndarray, fraction: float = 0.05) -> tuple[float, float]:
    """The range of scattered values widened by ``fraction`` of it on each side."""
    low, high = float(np.min(values)), float(np.max(values))
    pad = fraction * (high - low) if high > low else 0.5
    return low - pad, high + pad


def plot_line(dataset, metric: str, x: str, path: str | Path, bound: Bound | None = None) -> Path:
    """``metric`` against one parameter; every replicate as a dot and their mean as a line. A bound's
    points mark edges on the x axis (vertical lines at their x)."""
    values = dataset[metric]
    fig, ax = _axes()
    if "replicate" in values.dims:
        for replicate in values["replicate"].values:
            ax.plot(dataset[x].values, values.sel(replicate=replicate).values, ".", color="0.6")
        values = values.mean("replicate", skipna=True)
    ax.plot(dataset[x].values, values.values, "o-", color="tab:blue")
    if bound is not None:
        points = np.asarray(bound() if callable(bound) else bound, dtype=float)
        for edge in np.unique(points[:, 0]):
            ax.axvline(edge, color="tab:red", lw=1.5, label=f"stability bound ({edge:.3g})")
        ax.legend(loc="upper left", fontsize=8)
    ax.set_ylabel(_label(dataset, metric))
    return _finish(fig, ax, dataset, metric, x, path)


def plot_scatter(
    dataset, metric: str, x: str, y: str | None, path: str | Path, bound: Bound | None = None
) -> Path:
    """Sampled runs: ``metric`` coloured over (x, y), or against x when there is one parameter."""
    fig, ax = _axes()
    if y is None:
        ax.plot(dataset[x].values, dataset[metric].values, "o", color="tab:blue")
        ax.set_ylabel(_label(dataset, metric))
    else:
        points = ax.scatter(
            dataset[x].values, dataset[y].values, c=dataset[metric].values, cmap="viridis", s=30
        )
        fig.colorbar(points, ax=ax, label=_label(dataset, metric))
        if bound is not None:
            x_limits = _margin(dataset[x].values)
            _draw_bound(ax, bound, x_limits)
            ax.set_xlim(*x_limits)
            ax.set_ylim(*_margin(dataset[y].values))
        ax.set_ylabel(_label(dataset, y))
    return _finish(fig, ax, dataset, metric, x, path, f" ({dataset.sizes['run']} runs)")


def plot_study(
    dataset,
    out_dir: str | Path,
    metrics: Sequence[str],
    x: str | None = None,
    y: str | None = None,
    bound: Bound | None = None,
) -> list[Path]:
    """One plot per numeric metric of a study summary; returns the PNG paths.

    Grid studies with two or more parameters get heat maps over ``x`` and ``y`` (default: the
    first two parameters), one parameter a line plot; sample studies get scatter plots.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if "run" in dataset.dims:
        parameters = [name for name in dataset.coords if dataset[name].dims == ("run",)]
        parameters = [name for name in parameters if name not in ("run", "replicate", "seed")]
    else:
        parameters = [dim for dim in dataset[metrics[0]].dims if dim != "replicate"]
    numeric = [name for name in parameters if np.issubdtype(dataset[name].dtype, np.number)]
    x = x or (numeric[0] if numeric else None)
    y = y or next((name for name in numeric if name != x), None)
    paths = []
    for metric in metrics:
        if (
            x is None
            or not np.issubdtype(dataset[metric].dtype, np.number)
            or np.all(np.isnan(dataset[metric]))
        ):
            continue
        path = out_dir / f"{_file_name(metric)}.png"
        if "run" in dataset.dims:
            paths.append(plot_scatter(dataset, metric, x, y, path, bound))
        elif y is None:
            paths.append(plot_line(dataset, metric, x, path, bound))
        else:
            paths.append(plot_heatmap(dataset, metric, x, y, path, bound))
    return paths
