"""How each failing world of a certificate fails: runs the reproducing scenario files that
``plumecosim certify`` wrote (``failures/``) again and measures, from each run's signals, when it
locked on, when it first went more than 1 m off after that and how steep the true gradient was
there, how far it went once the approach was over, how long the vessel turned in place, how long a
healthy fluorometer was isolated, and its calibration floor. Writes ``anatomy.md`` into the
certificate's folder (or ``--page``) and prints it.

    python scripts/failure_anatomy.py CERTIFY_DIR [--workers 2] [--page docs/failure_anatomy.md]

The runs go to ``CERTIFY_DIR/anatomy/`` (their ``results.nc`` and ``metrics.json``).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from plumecosim.mission.metrics import LOCK_DISTANCE
from plumecosim.runtime import json_output
from plumecosim.runtime.events import Event

#: m: the spec's distance bound (specs/wide_tracking.toml)
BOUND_M = 1.0
#: s after lock: the approach, over which a crossing of the curve at speed overshoots it
APPROACH_S = 30.0
#: turning in place: a yaw rate above this share of the controller's turn_rate_max (0.4 rad/s) ...
TURNING_SHARE = 0.75
#: ... at a surge speed below this (m/s)
TURNING_SURGE_M_S = 0.4
#: s: the true gradient where the vessel first went over is its median over this long up to then
GRADIENT_WINDOW_S = 5.0
SIGNALS = (
    "plume.level_distance",
    "usv.r",
    "usv.u",
    "controller.isolated_sensor",
    "plume.grad_x_vessel",
    "plume.grad_y_vessel",
)


def anatomy(signals: dict[str, np.ndarray], events: list[Event], turn_rate_max: float) -> dict[str, float]:
    """The measures of one run (see the module's docstring); ``events`` its faults (a unit's
    ``sensor.c_meas[k]`` from ``time``: isolating unit k from then on is not a false isolation).

    Examples
    --------
    >>> t = np.arange(0.0, 100.0, 1.0)
    >>> d = np.where(t < 10, 5.0, 0.2); d[50:55] = 1.5
    >>> r, u = np.where(t >= 90, 0.39, 0.05), np.where(t >= 90, 0.1, 1.0)
    >>> isolated = np.where(t >= 60, 2.0, 0.0)
    >>> gx, gy = np.full(100, 3.0), np.where(t < 45, 4.0, 0.0)
    >>> signals = dict(zip(("time", *SIGNALS), (t, d, r, u, isolated, gx, gy)))
    >>> failed = Event(time=70.0, target="sensor.c_meas[2]", action="value", value=0.0)
    >>> a = anatomy(signals, [failed], 0.4)
    >>> names = ("lock_s", "first_over_s", "largest_after_approach_m", "turning_in_place", "healthy_isolated")
    >>> tuple(a[name] for name in names), a["gradient_first_over"]
    ((10.0, 40.0, 1.5, 0.1, 0.1), 3.0)
    """
    t = np.asarray(signals["time"], float)
    distance = np.abs(np.asarray(signals["plume.level_distance"], float))
    locked = np.flatnonzero(distance <= LOCK_DISTANCE)
    gradient = np.hypot(signals["plume.grad_x_vessel"], signals["plume.grad_y_vessel"])
    result = {
        "lock_s": math.nan,
        "first_over_s": math.nan,
        "gradient_first_over": math.nan,
        "largest_after_approach_m": math.nan,
    }
    if locked.size:
        start = locked[0]
        result["lock_s"] = float(t[start] - t[0])
        over = np.flatnonzero(distance[start:] > BOUND_M)
        if over.size:
            first = start + over[0]
            result["first_over_s"] = float(t[first] - t[start])
            window = (t > t[first] - GRADIENT_WINDOW_S) & (t <= t[first])
            result["gradient_first_over"] = float(np.median(gradient[window]))
        late = t >= t[start] + APPROACH_S
        if late.any():
            result["largest_after_approach_m"] = float(distance[late].max())
    turning = (np.abs(signals["usv.r"]) > TURNING_SHARE * turn_rate_max) & (
        np.abs(signals["usv.u"]) < TURNING_SURGE_M_S
    )
    result["turning_in_place"] = float(turning.mean())
    isolated = np.asarray(signals["controller.isolated_sensor"], float)
    healthy = isolated > 0.5
    for event in events:
        if event.target.startswith("sensor.c_meas["):
            unit = int(event.target.partition("[")[2].rstrip("]"))
            healthy &= ~((isolated == unit) & (t >= event.time))
    result["healthy_isolated"] = float(healthy.mean())
    return result


def _run(path: str, out_dir: str) -> dict[str, float]:
    from plumecosim.mission.scenario import run_scenario
    from plumecosim.runtime.results import signals_from_netcdf
    from plumecosim.runtime.system import load_system

    system = load_system(path)
    metrics = run_scenario(path, out_dir, keep=())
    signals = signals_from_netcdf(Path(out_dir) / "results.nc", set(SIGNALS))
    measures = anatomy(signals, list(system.events), float(system.parameter("controller", "turn_rate_max")))
    return measures | {"calibration_floor_m": float(metrics.get("calibration_floor_m", math.nan))}


def _cell(value: float, form: str) -> str:
    return format(value, form) if math.isfinite(value) else "-"


def page(
    rows: list[dict[str, str]], measures: list[dict[str, float]], certificate: dict, search: dict
) -> str:
    """The markdown table of the failing worlds (``failures.csv``'s rows) and their measures, under
    the certificate's command (``search.json``: its ``--set`` overrides) and result
    (``certificate.json``)."""
    sets = "".join(f" --set {o['text']}" for o in search["overrides"] if o.get("source") == "--set")
    lines = [
        "# How the failing worlds of a certificate fail",
        "",
        f"`plumecosim certify {certificate['space']}{sets}`: the spec held in {certificate['holds']} of "
        f"{certificate['runs']} worlds. Written by `python scripts/failure_anatomy.py` on that command's "
        "folder, each failing world's reproducing scenario run again; do not edit by hand. "
        f"Lock: the first time within {LOCK_DISTANCE} m of the c0 curve; then the first time more than "
        f"{BOUND_M} m off (s after lock), the true gradient there (ppb/m: its median over the "
        f"{GRADIENT_WINDOW_S:.0f} s up to then) and the farthest after the first {APPROACH_S:.0f} s (m); "
        f"turning in place: the share of the mission yawing faster than {TURNING_SHARE} turn_rate_max below "
        f"{TURNING_SURGE_M_S} m/s surge; a healthy unit isolated: the share of the mission with a "
        "fluorometer isolated that had not failed; the calibration floor (m, `calibration_floor_m`).",
        "",
        "| world | class | robustness (m) | lock (s) | first over (s after lock) | gradient there (ppb/m) "
        "| farthest after the approach (m) | turning in place | healthy unit isolated "
        "| calibration floor (m) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row, m in zip(rows, measures, strict=True):
        cells = [
            row["index"],
            row["class"],
            f"{float(row['robustness']):.2f}",
            _cell(m["lock_s"], ".1f"),
            _cell(m["first_over_s"], ".0f"),
            _cell(m["gradient_first_over"], ".1f"),
            _cell(m["largest_after_approach_m"], ".2f"),
            f"{m['turning_in_place']:.0%}",
            f"{m['healthy_isolated']:.0%}",
            _cell(m["calibration_floor_m"], ".2f"),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", help="a plumecosim certify output folder")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--page", default=None, help="where to write the page (default: FOLDER/anatomy.md)")
    args = parser.parse_args(argv)
    folder = Path(args.folder)
    table = folder / "failures.csv"
    if not table.is_file():
        print(
            f"failure_anatomy: error: {table}: no such file; expected a plumecosim certify folder",
            file=sys.stderr,
        )
        return 2
    with open(table, newline="") as handle:
        rows = list(csv.DictReader(handle))
    runs = folder / "anatomy"
    with ProcessPoolExecutor(args.workers) as pool:
        futures = [
            pool.submit(
                _run, str(folder / "failures" / f"world_{int(r['index']):05d}.toml"), str(runs / r["index"])
            )
            for r in rows
        ]
        measures = [f.result() for f in futures]
    certificate = json_output.loads((folder / "certificate.json").read_text())
    search = json_output.loads((folder / "search.json").read_text())
    text = page(rows, measures, certificate, search)
    Path(args.page or folder / "anatomy.md").write_text(text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
