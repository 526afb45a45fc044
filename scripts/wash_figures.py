"""The propellers' wash against what the paper saw: writes the ``wash`` block of models/plume/readme.md
and docs/img/wash_hole.png.

    .venv/bin/python scripts/wash_figures.py          # measure, write the block and the figure
    .venv/bin/python scripts/wash_figures.py --check  # exit 1 if the block is stale

The hole: Case 1 run with the jets (``scenarios/wash_case1.toml``) and without any vessel effect on
the plume (Case 1 with ``plume.vessel_mixing = false``), the same vessel and controller; at each
second, the mean concentration over the cells inside the 50 ppb curve of the plume without the vessel
("the centre of the plume"), and the hole's depth ``1 - mean with / mean without``. Over Case 1's
60 s, over a 10 min mission, and for a few dye-layer depths (the calibration: the scenario's depth
gives at least ``VISIBLE``). The runs are deterministic, so the noise of a figure is its printed
rounding (``readme_block.last_digit``); ``tests/test_wash.py`` measures the 60 s rows again.
"""

from __future__ import annotations

import importlib.util
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "models" / "plume" / "readme.md"
FIGURE = ROOT / "docs" / "img" / "wash_hole.png"
START = "<!-- wash:start (written by scripts/wash_figures.py; do not edit) -->"
END = "<!-- wash:end -->"
LEVEL = 50.0  # ppb, Case 1's curve
VISIBLE = 0.2  # the hole the calibration asks for at 60 s: a patch 20 % below its surroundings' plume
FREE = ("plume.vessel_mixing=false",)  # Case 1 with no effect of the vessel on the plume
LAYER_DEPTHS = (0.05, 0.1, 0.2, 0.5)  # m, the calibration's other depths
EMIT_PERIODS = (0.1, 0.5)  # s, the parcels' other emission periods (the default 0.25 s)
MISSION = 600.0  # s, the long mission


def _block_module():
    spec = importlib.util.spec_from_file_location("readme_block", ROOT / "scripts" / "readme_block.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def field_of(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    """(times, c[time, y, x]) of a run folder's ``plume_field.nc``."""
    import xarray as xr

    with xr.open_dataset(folder / "plume_field.nc", decode_times=False) as field:
        return np.asarray(field.time, float) - float(field.time[0]), np.asarray(field.c, float)


def hole(with_vessel: np.ndarray, without: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per frame: the mean inside the curve without the vessel, with it, and the hole's depth."""
    inside = without >= LEVEL
    free = np.array([f[m].mean() for f, m in zip(without, inside, strict=True)])
    washed = np.array([f[m].mean() for f, m in zip(with_vessel, inside, strict=True)])
    return free, washed, 1 - washed / free


def measure(run: Callable[[str, tuple[str, ...]], Path], long: bool = True) -> dict:
    """The figures; ``run(scenario_stem, overrides)`` gives a run's folder. ``long``: also the 10 min
    mission and the calibration's depths."""
    from plumecosim.runtime.system import load_system

    depth = float(load_system(ROOT / "scenarios" / "wash_case1.toml").parameter("plume", "wash_layer_depth"))
    t, free = field_of(run("paper_case1", FREE))
    _, washed = field_of(run("wash_case1", ()))
    figures = {"depth": depth, "case1": (t, *hole(washed, free))}
    if long:
        stop = (f"experiment.stop={MISSION:g}",)
        t, free = field_of(run("paper_case1", (*FREE, *stop)))
        _, washed = field_of(run("wash_case1", stop))
        figures["mission"] = (t, *hole(washed, free))
        free60 = field_of(run("paper_case1", FREE))[1]
        figures["depths"] = {
            h: hole(field_of(run("wash_case1", (f"plume.wash_layer_depth={h:g}",)))[1], free60)[2][-1]
            for h in LAYER_DEPTHS
        }
        figures["periods"] = {
            e: hole(field_of(run("wash_case1", (f"plume.wash_emit_period={e:g}",)))[1], free60)[2][-1]
            for e in EMIT_PERIODS
        }
    return figures


def _at(series: tuple, second: float) -> tuple[float, float, float]:
    t, free, washed, depth = series
    k = int(np.argmin(abs(t - second)))
    return free[k], washed[k], depth[k]


def block(figures: dict, long: bool = True) -> str:
    """The readme's block: the hole over Case 1's 60 s (and, ``long``, the 10 min mission and the
    calibration's depths)."""
    rows = [
        START,
        "",
        "| run, time | mean inside the curve without the vessel | with the jets | hole |",
        "|---|---|---|---|",
    ]
    for second in (10, 30, 60):
        free, washed, depth = _at(figures["case1"], second)
        rows.append(f"| Case 1, {second} s | {free:.1f} ppb | {washed:.1f} ppb | {100 * depth:.1f} % |")
    if long:
        for second in (120, 300, 600):
            free, washed, depth = _at(figures["mission"], second)
            rows.append(
                f"| 10 min mission, {second} s | {free:.1f} ppb | {washed:.1f} ppb | {100 * depth:.1f} % |"
            )
        rows += ["", "| dye layer depth | hole at 60 s |", "|---|---|"]
        depths = {**figures["depths"], figures["depth"]: figures["case1"][3][-1]}
        for h in sorted(depths):
            mark = " (the scenario's)" if h == figures["depth"] else ""
            rows.append(f"| {h:.2f} m{mark} | {100 * depths[h]:.1f} % |")
        rows += ["", "| emission period (the scenario's depth) | hole at 60 s |", "|---|---|"]
        periods = {**figures["periods"], 0.25: figures["case1"][3][-1]}
        for e in sorted(periods):
            rows.append(f"| {e:.2f} s{' (the default)' if e == 0.25 else ''} | {100 * periods[e]:.1f} % |")
    rows += ["", END]
    return "\n".join(rows)


def draw(figures: dict, path: Path = FIGURE) -> Path:
    """The mean inside the curve with and without the jets over the 10 min mission, and the hole."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, free, washed, depth = figures["mission"]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 5), sharex=True, constrained_layout=True)
    top.plot(t, free, label="without the vessel", color="0.3")
    top.plot(t, washed, label="with the propellers' jets", color="tab:blue")
    top.axvline(60, color="0.6", lw=0.8, ls=":")
    top.set_ylabel("mean inside the 50 ppb curve (ppb)")
    top.legend(loc="lower right")
    bottom.plot(t, 100 * depth, color="tab:red")
    bottom.axhline(100 * VISIBLE, color="0.6", lw=0.8, ls="--")
    bottom.axvline(60, color="0.6", lw=0.8, ls=":")
    bottom.set_ylabel("hole (%)")
    bottom.set_xlabel("time (s)")
    top.set_title("Case 1: the patrol's wash digs the centre of the plume")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _runner(base: Path) -> Callable[[str, tuple[str, ...]], Path]:
    from plumecosim.mission.scenario import run_scenario

    made: dict = {}

    def run(stem: str, overrides: tuple[str, ...]) -> Path:
        if (stem, overrides) not in made:
            folder = base / f"run{len(made)}"
            run_scenario(ROOT / "scenarios" / f"{stem}.toml", folder, list(overrides), keep=("field",))
            made[stem, overrides] = folder
        return made[stem, overrides]

    return run


def main(argv: list[str]) -> int:
    blocks = _block_module()
    with tempfile.TemporaryDirectory() as scratch:
        figures = measure(_runner(Path(scratch)))
    new = block(figures)
    text = README.read_text()
    if "--check" in argv:
        stale = blocks.differences(blocks.committed(text, START, END), new, blocks.last_digit)
        print("\n".join(stale) or "the wash block is current")
        return 1 if stale else 0
    README.write_text(blocks.replace(text, START, END, new))
    print(f"wrote {README.relative_to(ROOT)} and {draw(figures).relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
