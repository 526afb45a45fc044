"""A study's summary: its runs' metrics over the varied parameters (netCDF, CSV) and plots."""

from __future__ import annotations

import functools
import inspect
import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path

from plumecosim.studies.execution import read_manifest
from plumecosim.studies.study_file import Study, resolve_callable


def summary_dataset(study: Study, out_dir: str | Path):
    """The collected metrics as an xarray Dataset.

    Grid studies have one dim per varied parameter (plus ``replicate`` when ``seeds`` is given);
    sample studies have a ``run`` dim with the parameters (and ``replicate``) as coordinates.
    Besides the metrics, ``status`` (done/failed/timeout/pending), ``elapsed`` (s) and ``key``.
    Metrics of runs that are not done are NaN (numeric) or empty (strings).
    """
    import numpy as np
    import xarray as xr

    entries = read_manifest(out_dir)["runs"]
    rows = [entries.get(run.key, {"status": "pending", "metrics": {}}) for run in study.runs]
    if study.layout == "grid":
        dims = list(study.axes) + (["replicate"] if study.replicates > 1 else [])
        shape = [len(v) for v in study.axes.values()] + ([study.replicates] if study.replicates > 1 else [])
        coords = {name: np.asarray(values) for name, values in study.axes.items()}
        if study.replicates > 1:
            coords["replicate"] = np.arange(study.replicates)
    else:
        dims, shape = ["run"], [len(study.runs)]
        coords = {
            name: ("run", np.array([run.parameters[name] for run in study.runs])) for name in study.axes
        }
        coords["run"] = np.arange(len(study.runs))
        coords["replicate"] = ("run", np.array([run.replicate for run in study.runs]))
    if study.seed_parameter:
        coords["seed"] = (dims, np.array([run.seed for run in study.runs], dtype=np.int64).reshape(shape))

    def column(values: list, numeric: bool):
        if numeric:
            return np.array([math.nan if v is None else float(v) for v in values]).reshape(shape)
        return np.array(["" if v is None else str(v) for v in values], dtype=object).reshape(shape)

    data = {}
    done = [row["status"] == "done" for row in rows]
    for name in study.metrics:
        values = [
            row.get("metrics", {}).get(name) if ok else None for row, ok in zip(rows, done, strict=True)
        ]
        numeric = all(v is None or (isinstance(v, int | float)) for v in values)
        data[name] = (
            dims,
            column(values, numeric),
            {"units": study.units[name]} if name in study.units else {},
        )
    data["status"] = (dims, column([row["status"] for row in rows], False))
    data["elapsed"] = (dims, column([row.get("elapsed") for row in rows], True), {"units": "s"})
    data["key"] = (dims, column([run.key for run in study.runs], False))
    dataset = xr.Dataset(data, coords=coords)
    for name in study.axes:
        if name in study.units:
            dataset[name].attrs["units"] = study.units[name]
    dataset.attrs.update(
        study=study.name, study_file=str(study.path), scenario=str(study.scenario), seed=study.seed
    )
    return dataset


def write_summary(study: Study, out_dir: str | Path, bound: Callable | Sequence | None = None) -> list[Path]:
    """Write ``summary.nc``, ``summary.csv`` and the plots; returns the written paths.

    ``bound`` (a callable ``x -> y`` or a list of (x, y) points over the plot's two parameters)
    is drawn on the heat maps; without it the study file's ``[plot] bound`` or ``bound_points``
    is used when present. A ``[plot] bound`` function with a ``study`` parameter is called with the
    study and returns the outline (:mod:`plumecosim.verify.bounds`).
    """
    import csv

    from plumecosim.studies.plots import plot_study

    out_dir = Path(out_dir)
    dataset = summary_dataset(study, out_dir)
    netcdf = out_dir / "summary.nc"
    temp = out_dir / ".summary.nc.tmp"
    dataset.to_netcdf(temp)
    os.replace(temp, netcdf)
    entries = read_manifest(out_dir)["runs"]
    csv_path = out_dir / "summary.csv"
    temp = out_dir / ".summary.csv.tmp"  # renamed over the old one: never a partial summary
    with open(temp, "w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(
            ["key", *study.axes, "replicate", "seed", "status", "error", "elapsed", *study.metrics]
        )
        for run in study.runs:
            entry = entries.get(run.key, {})
            metrics = entry.get("metrics", {}) if entry.get("status") == "done" else {}
            writer.writerow(
                [run.key, *(run.parameters[name] for name in study.axes), run.replicate, run.seed]
                + [entry.get("status", "pending"), entry.get("error", ""), entry.get("elapsed", "")]
                + ["" if metrics.get(name) is None else metrics[name] for name in study.metrics]
            )
    os.replace(temp, csv_path)
    if bound is None:
        if "bound" in study.plot:
            bound = resolve_callable(study.plot["bound"])
            if "study" in inspect.signature(bound).parameters:  # a bound computed for this study
                bound = functools.partial(bound, study=study)
        elif "bound_points" in study.plot:
            bound = study.plot["bound_points"]
    plots = plot_study(
        dataset, out_dir / "plots", study.metrics, x=study.plot.get("x"), y=study.plot.get("y"), bound=bound
    )
    return [netcdf, csv_path, *plots]
