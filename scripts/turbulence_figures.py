"""The Plume's turbulence against theory and its effect on the sensors: writes the
``turbulence-statistics`` block of models/plume/readme.md and docs/img/patchy_sensor_differences.png.

    .venv/bin/python scripts/turbulence_figures.py          # measure, write the block and the figure
    .venv/bin/python scripts/turbulence_figures.py --check  # exit 1 if the block is stale

What it measures (``plumecosim.physics.turbulence``, the FMU's modes; ``tests/test_turbulence.py``
checks the FMU gives that field and the bounds): the energy spectrum's slope of the default modes
sampled over a 120 m periodic box (seeds 1-3), the rms of the sampled velocity, the exponent of the
pairs' relative diffusivity against their size; and, from four runs of Case 1 with the paper's law
(Case 1; the patchy Case 1's eddies with Case 1's k = 1.2 m2/s; Case 1 with the patchy variant's
sub-grid k = 0.15 m2/s and no eddies; scenarios/patchy_case1.toml), the differences of the true
concentration between the sensor pairs 1.2-1.8 m apart after the 20 s transient. The runs and the
draws are deterministic, so the noise of a figure is its printed rounding
(``readme_block.last_digit``); ``tests/test_turbulence.py`` measures it again and compares.
"""

from __future__ import annotations

import importlib.util
import math
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "models" / "plume" / "readme.md"
FIGURE = ROOT / "docs" / "img" / "patchy_sensor_differences.png"
START = "<!-- turbulence-statistics:start (written by scripts/turbulence_figures.py; do not edit) -->"
END = "<!-- turbulence-statistics:end -->"
#: the runs of the histogram: (label, scenario, overrides)
RUNS = (
    ("Case 1 (smooth, k = 1.2 m2/s)", "paper_case1", ()),
    ("Case 1 + eddies, k = 1.2 m2/s", "patchy_case1", ("plume.k=1.2",)),
    ("Case 1, k = 0.15 m2/s, no eddies", "paper_case1", ("plume.k=0.15",)),
    ("patchy Case 1 (k = 0.15 m2/s + eddies)", "patchy_case1", ()),
)
SPACING = (1.2, 1.8)  # m, the paper's sensor spacing


def _block_module():
    spec = importlib.util.spec_from_file_location("readme_block", ROOT / "scripts" / "readme_block.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def sensor_differences(folder: Path, transient: float = 20.0) -> tuple[np.ndarray, list[float]]:
    """The differences c_i - c_j of the true concentrations of the sensor pairs whose distance lies in
    ``SPACING`` (at each record after ``transient``), and the pairs' mean distances."""
    from plumecosim.runtime.results import signals_from_netcdf

    s = signals_from_netcdf(folder / "results.nc")
    t = np.asarray(s["time"])
    c = [np.asarray(s[f"plume.c[{i}]"]) for i in range(1, 5)]
    x = [np.asarray(s[f"usv.sensor_x[{i}]"]) for i in range(1, 5)]
    y = [np.asarray(s[f"usv.sensor_y[{i}]"]) for i in range(1, 5)]
    out, spacings = [], []
    for i in range(4):
        for j in range(i + 1, 4):
            r = np.hypot(x[i] - x[j], y[i] - y[j])
            keep = (r >= SPACING[0]) & (r <= SPACING[1]) & (t >= transient)
            if keep.any():
                out.append(c[i][keep] - c[j][keep])
                spacings.append(float(r[keep].mean()))
    return np.concatenate(out), spacings


def measure(run: Callable[[str, tuple[str, ...]], Path]) -> dict:
    """The figures; ``run(scenario, overrides)`` returns a run's folder (results.nc)."""
    from plumecosim.physics.turbulence import pair_exponent, sampled_field, spectrum_slope

    slopes, rms, components = [], [], []
    for seed in (1, 2, 3):
        field, u, v = sampled_field(seed)
        slopes.append(spectrum_slope(u, v, 120.0, field.k_min, field.k_max)[0])
        rms.append(math.sqrt(np.mean(u**2 + v**2) / 2))
        components.append((math.sqrt(np.mean(u**2)), math.sqrt(np.mean(v**2))))
    runs = []
    for label, scenario, overrides in RUNS:
        differences, spacings = sensor_differences(run(scenario, overrides))
        runs.append((label, differences, spacings))
    return {
        "slopes": slopes,
        "rms": rms,
        "components": components,
        "pair_exponent": pair_exponent(),
        "runs": runs,
    }


def block(figures: dict) -> str:
    lines = [START, "", "| statistic (theory) | measured | test bound |", "|---|---|---|"]
    slopes = ", ".join(f"{s:.3f}" for s in figures["slopes"])
    lines.append(
        f"| energy spectrum slope over 2 pi/30 m to 2 pi/2 m, seeds 1, 2, 3 (Kolmogorov -5/3 = -1.667) "
        f"| {slopes} | -5/3 within 0.1 |"
    )
    rms = ", ".join(f"{r:.4f}" for r in figures["rms"])
    comps = ", ".join(f"{u:.4f} / {v:.4f}" for u, v in figures["components"])
    lines.append(
        f"| rms per component, sqrt(mean(u^2 + v^2)/2), parameter 0.03 m/s | {rms} m/s | 1e-12 relative |"
    )
    lines.append(f"| rms of u / of v | {comps} m/s | within 25 % |")
    lines.append(
        "| pair relative diffusivity K ~ l^p over 3-15 m, seeds 1-3 (Fickian 0, Richardson 4/3, "
        f"Okubo about 1.15) | p = {figures['pair_exponent']:.2f} | 0.6 to 1.4 |"
    )
    lines += [
        "",
        "| Case 1 run (paper's law) | sensor pairs, mean spacing | std of c_i - c_j "
        "| 95th percentile of abs(c_i - c_j) |",
        "|---|---|---|---|",
    ]
    for label, differences, spacings in figures["runs"]:
        spacing = ", ".join(f"{s:.2f}" for s in spacings)
        lines.append(
            f"| {label} | {spacing} m | {np.std(differences):.2f} ppb "
            f"| {np.percentile(np.abs(differences), 95):.2f} ppb |"
        )
    lines += ["", END]
    return "\n".join(lines)


def draw(figures: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.0))
    everything = np.concatenate([d for _, d, _ in figures["runs"]])
    edges = np.linspace(np.percentile(everything, 0.5), np.percentile(everything, 99.5), 61)
    for label, differences, _ in figures["runs"]:
        ax.hist(differences, bins=edges, histtype="step", density=True, linewidth=1.5, label=label)
    ax.set_xlabel("c_i - c_j between sensors 1.2-1.8 m apart (ppb, true concentration)")
    ax.set_ylabel("density")
    ax.set_title("Inter-sensor differences after the 20 s transient, Case 1 with the paper's law")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def cli_runner(folder: Path) -> Callable[[str, tuple[str, ...]], Path]:
    from plumecosim.mission.scenario import run_scenario
    from plumecosim.paths import SCENARIOS_DIR

    def run(scenario: str, overrides: tuple[str, ...]) -> Path:
        out = folder / "-".join((scenario, *overrides)).replace("=", "_")
        run_scenario(SCENARIOS_DIR / f"{scenario}.toml", out, list(overrides))
        return out

    return run


def main(argv: list[str]) -> int:
    check = "--check" in argv
    with tempfile.TemporaryDirectory() as folder:
        figures = measure(cli_runner(Path(folder)))
    if not check:
        draw(figures, FIGURE)
        print(f"{FIGURE}: written")
    return _block_module().write_or_check(
        README, [(START, END, block(figures))], _block_module().last_digit, check
    )


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
