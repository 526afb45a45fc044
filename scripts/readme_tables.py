"""Write the README's tables of measured figures: the paper's two cases run with the paper's law, the
robust controller (``--set controller=robust``) and the integrity controller (``--set
controller=integrity``), variants of the paper's law, and Case 1 with one failed fluorometer.

    .venv/bin/python scripts/readme_tables.py          # run, rewrite the blocks in README.md
    .venv/bin/python scripts/readme_tables.py --check  # run, exit 1 if a block differs

Every figure comes from one run of ``plumecosim run`` (:func:`plumecosim.mission.scenario.run_scenario`,
the scenario's own seeds): its ``metrics.json``, and for what the metrics do not hold (the pairs of
fluorometers, the fault's isolation, the distance at which the mode says track) its ``results.nc``.
The runs are deterministic: a committed figure may differ from a new run by one unit of its last
printed digit (:func:`readme_block.last_digit`; rounding that falls the other way on another
machine), and ``tests/test_readme_tables.py`` fails beyond it. Each block lies between its
``<!-- NAME:start ... -->`` and ``<!-- NAME:end -->`` markers (:data:`BLOCKS`).
"""

from __future__ import annotations

import itertools
import json
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from plumecosim.mission.metrics import distance_to_path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import readme_block  # noqa: E402  (scripts/ is no package: the shared block code is found beside this file)

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
#: what a committed figure may differ from a new run: one unit of its last printed digit
NOISE = readme_block.last_digit
CASES = ("paper_case1", "paper_case2")
#: the mode's value for track (models/controller/readme.md)
TRACK = 0


def _faults() -> dict[str, tuple[str, int, tuple]]:
    """name -> (what the table calls it, the failed fluorometer, its events): Case 1's faults of
    ``tests/test_integrity_controller.py``."""
    from plumecosim.runtime.events import Event

    def value(time: float, unit: int, reading: float) -> tuple:
        return (Event(time, f"sensor.c_meas[{unit}]", "value", value=reading),)

    return {
        "dead_from_start": ("dead from the start", 2, value(0.0, 2, 0.0)),
        "stuck_50_from_start": ("stuck at 50 ppb from the start", 2, value(0.0, 2, 50.0)),
        "dead_from_30s": ("dead from 30 s", 2, value(30.0, 2, 0.0)),
        "stuck_50_from_30s": ("stuck at 50 ppb from 30 s", 2, value(30.0, 2, 50.0)),
        "drift_1_from_30s": (
            "drifting 1 ppb/s from 30 s",
            3,
            (Event(30.0, "sensor.c_meas[3]", "offset", rate=1.0),),
        ),
        "drift_05_from_30s": (
            "drifting 0.5 ppb/s from 30 s",
            3,
            (Event(30.0, "sensor.c_meas[3]", "offset", rate=0.5),),
        ),
        "intermittent_from_30s": (
            "reading 0 for 0.2 s of every second from 30 s",
            4,
            (Event(30.0, "sensor.c_meas[4]", "intermittent", value=0.0, period=1.0, duty=0.2),),
        ),
    }


#: Case 1 with the paper's law changed, name -> (what the table calls it, overrides)
VARIANTS = {
    "paper": ("the scenario (k2 = 11 1/s, `k_tie = 1` 1/s)", []),
    "free_observer": ("the paper's free observer: `controller.k_tie=0`", ["controller.k_tie=0"]),
    "slow_command": (
        "a slower command: `controller.l0=2.5 controller.command_filter_time=2.0`",
        ["controller.l0=2.5", "controller.command_filter_time=2.0"],
    ),
    "k2_noise_free": (
        "k2 = 0.5 1/s, noise-free: `controller.k2=0.5 sensor.noise_std=0`",
        ["controller.k2=0.5", "sensor.noise_std=0"],
    ),
    "k2": ("k2 = 0.5 1/s with the 0.5 ppb noise: `controller.k2=0.5`", ["controller.k2=0.5"]),
}


#: Case 1 with the robust controller beyond the scenario, name -> (what the table calls it, overrides)
ROBUST_CASES = {
    "far_start": (
        "from 30 m south of the source (150 s, metrics after 120 s): `usv.y0=-30.0`",
        ["usv.y0=-30.0", "experiment.stop=150.0", "scenario.transient=120.0"],
    ),
    "noise4": (
        "4× the noise, told to its filter: `sensor.noise_std=2.0 controller.kf_noise=2.0`",
        ["sensor.noise_std=2.0", "controller.kf_noise=2.0"],
    ),
    "heavy_slow": (
        "30 % more mass, a 2 s shaft lag: `usv.mass_payload=46.4 usv.propeller_time_constant=2.0`",
        ["usv.mass_payload=46.4", "usv.propeller_time_constant=2.0"],
    ),
    "current3": (
        "3× the current (0.3 m/s): `plume.current_u0=-0.18 plume.current_v0=0.24`",
        ["plume.current_u0=-0.18", "plume.current_v0=0.24"],
    ),
    "jacobi": ("Jacobi instead of Gauss-Seidel: `experiment.scheme=jacobi`", ["experiment.scheme=jacobi"]),
}


def _runs() -> dict[str, tuple[str, list[str], tuple]]:
    """Every run the tables need: name -> (scenario, overrides, events)."""
    runs: dict[str, tuple[str, list[str], tuple]] = {}
    for case in CASES:
        runs[f"{case}/paper"] = (case, [], ())
        runs[f"{case}/robust"] = (case, ["controller=robust"], ())
        runs[f"{case}/integrity"] = (case, ["controller=integrity"], ())
    for name, (_, overrides) in VARIANTS.items():
        if name != "paper":
            runs[f"variant/{name}"] = ("paper_case1", overrides, ())
    for name, (_, overrides) in ROBUST_CASES.items():
        runs[f"robust/{name}"] = ("paper_case1", ["controller=robust", *overrides], ())
    for name, (_, _, events) in _faults().items():
        for controller in ("robust", "integrity"):
            runs[f"fault/{name}/{controller}"] = ("paper_case1", [f"controller={controller}"], events)
    for controller in ("robust", "integrity"):
        runs[f"noise3/{controller}"] = (
            "paper_case1",
            [f"controller={controller}", "sensor.noise_std=3.0"],
            (),
        )
    return runs


def _signals(folder: Path) -> dict[str, np.ndarray]:
    from plumecosim.runtime.results import open_results

    wanted = (
        "time",
        "plume_level_distance",
        "sensor_c_meas",
        "usv_sensor_x",
        "usv_sensor_y",
        "usv_x",
        "usv_y",
    )
    optional = ("controller_mode", "controller_sensor_ok")
    with open_results(folder / "results.nc") as results:
        return {
            name: np.asarray(results[name].values)
            for name in (*wanted, *optional)
            if name in wanted or name in results
        }


def _pairs(metrics: dict, s: dict[str, np.ndarray]) -> dict:
    """The RMS reading difference of each pair of fluorometers after the transient, and how far apart
    the pair is (ppb, m): the lowest and highest over the six pairs."""
    after = s["time"] >= metrics["transient_s"]
    c, x, y = (s[name][after] for name in ("sensor_c_meas", "usv_sensor_x", "usv_sensor_y"))
    rms, spacing = [], []
    for i, j in itertools.combinations(range(c.shape[1]), 2):
        rms.append(float(np.sqrt(np.mean((c[:, i] - c[:, j]) ** 2))))
        spacing.append(float(np.mean(np.hypot(x[:, i] - x[:, j], y[:, i] - y[:, j]))))
    return {"pair_rms_ppb": (min(rms), max(rms)), "pair_spacing_m": (min(spacing), max(spacing))}


def _iss(folder: Path, scenario: Path, transient: float) -> dict:
    """verify check 6's bound from the run's own disturbance (:func:`plumecosim.verify.iss.evaluate_run`,
    from the transient on, the scenario's controller parameters)."""
    from plumecosim.mission.scenario import prepare_scenario
    from plumecosim.runtime.results import signals_from_netcdf
    from plumecosim.verify import iss

    system = prepare_scenario(scenario, folder / "unused.bin", ["controller=robust"])
    parameters = dict(system.components["controller"].parameters)
    signals = signals_from_netcdf(folder / "results.nc")
    result = iss.evaluate_run(signals, parameters, after=transient)
    assert result["assumptions_held"] and result["bound_held"], result
    return result


def _track_distance(s: dict[str, np.ndarray], window: np.ndarray | None = None) -> float:
    """The largest distance to the curve at which the mode says track (in ``window``), m."""
    track = s["controller_mode"] == TRACK
    if window is not None:
        track &= window
    return float(np.abs(s["plume_level_distance"][track]).max()) if track.any() else 0.0


#: the spec evaluated on every run (its ``honest_track``: the tables' last columns)
SPEC = ROOT / "specs" / "wide_tracking.toml"


def measure(run: Callable[[str, list[str], tuple], Path] | None = None) -> dict[str, dict]:
    """``run -> figures``: each run's metrics (from its ``metrics.json``), with ``pairs`` for the paper
    law's runs, ``track_off_m`` for the controllers with a mode, and for the fault runs the
    isolation and the distance after it (:func:`_fault_figures`).

    ``run(case, overrides, events) -> folder`` makes one run of :func:`_runs` (``plumecosim run``'s
    :func:`~plumecosim.mission.scenario.run_scenario` with the scenario's own seeds and :data:`SPEC`
    evaluated on it; its ``results.nc`` and ``metrics.json`` are read); by default each into a
    temporary folder. ``tests/test_readme_tables.py`` hands the test session's runs, which other test
    files make too."""
    from plumecosim.toolchain.build import build_all

    build_all()
    with tempfile.TemporaryDirectory() as tmp:
        if run is None:
            run = _run_into(Path(tmp))
        return _measure(run)


def _run_into(tmp: Path) -> Callable[[str, list[str], tuple], Path]:
    """A runner for :func:`measure`: each run into a new folder of ``tmp``, no optional outputs."""
    from plumecosim.mission.scenario import run_scenario
    from plumecosim.mission.spec import load_spec
    from plumecosim.paths import SCENARIOS_DIR

    spec = load_spec(SPEC)
    count = itertools.count()

    def run(case: str, overrides: list[str], events: tuple) -> Path:
        folder = tmp / str(next(count))
        run_scenario(SCENARIOS_DIR / f"{case}.toml", folder, overrides, keep=(), events=events, spec=spec)
        return folder

    return run


def _measure(run: Callable[[str, list[str], tuple], Path]) -> dict[str, dict]:
    """:func:`measure` with its runner."""
    from plumecosim.paths import SCENARIOS_DIR

    figures: dict[str, dict] = {}
    for name, (case, overrides, events) in _runs().items():
        folder = run(case, overrides, events)
        metrics = json.loads((folder / "metrics.json").read_text())
        assert metrics["status"] == "ok", (name, metrics["error"])
        s = _signals(folder)
        if name.endswith("/paper"):
            metrics.update(_pairs(metrics, s))
        if "controller_mode" in s and "controller=" in " ".join(overrides):
            metrics["track_off_m"] = _track_distance(s)
        if name.endswith("/robust") and name.startswith("paper_case"):
            metrics["iss"] = _iss(folder, SCENARIOS_DIR / f"{case}.toml", metrics["transient_s"])
        metrics["_signals"] = s
        figures[name] = metrics
    for name, (_, sensor, events) in _faults().items():
        _fault_figures(figures, name, sensor, events[0].time)
    figures["robust/jacobi"].update(_schemes(figures["paper_case1/robust"], figures["robust/jacobi"]))
    for metrics in figures.values():
        del metrics["_signals"]
    return figures


def _schemes(gauss_seidel: dict, jacobi: dict) -> dict:
    """How far the two schemes' paths are apart as curves (each path from 20 s to 2 s before the end
    against the other's from 15 s; the larger way), and the vessels' distance at the end, m: as
    ``tests/test_robust_controller.py`` compares them."""
    paths = {}
    for name, metrics in (("gs", gauss_seidel), ("jacobi", jacobi)):
        s = metrics["_signals"]
        paths[name] = (s["time"], np.column_stack([s["usv_x"], s["usv_y"]]))

    def arc(name: str, t0: float, t1: float) -> np.ndarray:
        t, xy = paths[name]
        return xy[(t >= t0) & (t <= t1)]

    stop = float(paths["gs"][0][-1])
    apart = max(
        distance_to_path(arc(a, 20.0, stop - 2.0), arc(b, 15.0, stop)).max()
        for a, b in (("gs", "jacobi"), ("jacobi", "gs"))
    )
    end = float(np.hypot(*(paths["gs"][1][-1] - paths["jacobi"][1][-1])))
    return {"paths_apart_m": float(apart), "end_apart_m": end}


def _fault_figures(figures: dict[str, dict], name: str, sensor: int, fault: float) -> None:
    """The fault's integrity run: when the failed fluorometer was isolated (s after the fault's start);
    both runs: the distance to the curve, mean and max, from 5 s after the isolation (and after the
    20 s transient), and the largest distance at which the mode says track."""
    integrity, robust = figures[f"fault/{name}/integrity"], figures[f"fault/{name}/robust"]
    s = integrity["_signals"]
    time, ok = s["time"], s["controller_sensor_ok"].astype(bool)
    out = np.nonzero((time >= fault) & ~ok[:, sensor - 1])[0]
    isolated = float(time[out[0]]) if out.size else float("nan")
    integrity["isolated_after_s"] = isolated - fault
    integrity["isolated_to_the_end"] = bool(out.size) and not ok[time >= isolated, sensor - 1].any()
    for metrics in (integrity, robust):
        t = metrics["_signals"]["time"]
        after = t >= max(metrics["transient_s"], isolated + 5.0)
        distance = np.abs(metrics["_signals"]["plume_level_distance"][after])
        metrics["after_isolation_m"] = (float(distance.mean()), float(distance.max()))


# ---------------------------------------------------------------------------------------- blocks


def _markers(name: str) -> tuple[str, str]:
    return (
        f"<!-- {name}:start (written by scripts/readme_tables.py; do not edit) -->",
        f"<!-- {name}:end -->",
    )


def _footer() -> list[str]:
    return [
        "",
        "Written by `scripts/readme_tables.py`, one run for each column or row (the scenarios' seeds; the",
        "run's `metrics.json` and `results.nc`); `tests/test_readme_tables.py` fails when a figure here",
        "differs from a new run by more than one unit of its last digit.",
    ]


def _pct(fraction: float) -> str:
    return f"{100 * fraction:.1f} %"


def paper_block(f: dict[str, dict]) -> str:
    """The paper's law on the paper's two cases, against what the paper reports."""
    start, end = _markers("paper-law")
    one, two = f["paper_case1/paper"], f["paper_case2/paper"]

    def both(cell) -> str:
        return f"{cell(one)} | {cell(two)}"

    lines = [
        start,
        "| | paper (field, Aug 2015) | Case 1, 50 ppb | Case 2, 40 ppb |",
        "|---|---|---|---|",
        "| path | near circle in the dense part of the plume, centre drifting | "
        + both(lambda m: f"within 0.5 m of the curve at {m['time_to_first_lock_s']:.1f} s, then patrols it")
        + " |",
        '| RMS(mean of four readings − c0) | "close to c0" (not quantified) | '
        + both(lambda m: f"{m['rms_mean_reading_error_ppb']:.2f} ppb (mean {m['mean_reading_ppb']:.1f} ppb)")
        + " |",
        "| same, true concentration at the sensors | — | "
        + both(lambda m: f"{m['rms_true_centroid_error_ppb']:.2f} ppb")
        + " |",
        "| distance to the true c0 curve, mean / max | — | "
        + both(lambda m: f"{m['mean_distance_to_curve_m']:.2f} m / {m['max_distance_to_curve_m']:.2f} m")
        + " |",
        "| inter-sensor differences (RMS of a pair's readings) | large at ≤ 2 m spacing | "
        + both(
            lambda m: "{:.1f}–{:.1f} ppb between sensors {:.2f}–{:.2f} m apart".format(
                *m["pair_rms_ppb"], *m["pair_spacing_m"]
            )
        )
        + " |",
        "| patrol direction | counter-clockwise (stated) | "
        + both(lambda m: f"{m['patrol_direction']}, {m['laps']:.2f} laps after the transient")
        + " |",
        "| speed over ground vs v_d = 1.5 m/s | — | "
        + both(lambda m: f"{m['mean_speed_over_ground_m_s']:.2f} m/s")
        + " |",
        "| estimated vs true gradient at the centroid: direction error median / max, magnitude ratio | — | "
        + both(
            lambda m: (
                f"{m['gradient_direction_error_median_deg']:.1f}° / "
                f"{m['gradient_direction_error_max_deg']:.1f}°, {m['gradient_magnitude_ratio_median']:.2f}"
            )
        )
        + " |",
        '| a propeller at its limit (after the 20 s transient) | thrusters "visibly stir the plume" | '
        + both(lambda m: f"{_pct(m['thruster_saturation_fraction'])} of the time")
        + " |",
        "| yaw-rate oscillation | — | "
        + both(lambda m: f"{m['yaw_rate_oscillation_rad_s']:.3f} rad/s")
        + " |",
        *_footer(),
        end,
    ]
    return "\n".join(lines)


def variants_block(f: dict[str, dict]) -> str:
    """Case 1 with the paper's law changed one way at a time."""
    start, end = _markers("paper-law-variants")
    lines = [
        start,
        "| Case 1, paper's law | RMS(mean reading − c0) | distance to the curve, mean / max "
        "| speed over ground | a propeller at its limit | yaw-rate oscillation |",
        "|---|---|---|---|---|---|",
    ]
    for name, (what, _) in VARIANTS.items():
        m = f["paper_case1/paper"] if name == "paper" else f[f"variant/{name}"]
        lines.append(
            f"| {what} | {m['rms_mean_reading_error_ppb']:.2f} ppb | {m['mean_distance_to_curve_m']:.2f} / "
            f"{m['max_distance_to_curve_m']:.2f} m | {m['mean_speed_over_ground_m_s']:.2f} m/s | "
            f"{_pct(m['thruster_saturation_fraction'])} | {m['yaw_rate_oscillation_rad_s']:.3f} rad/s |"
        )
    lines += [*_footer(), end]
    return "\n".join(lines)


#: the controllers' columns: (run suffix, heading)
CONTROLLERS = (("paper", "paper law"), ("robust", "robust"), ("integrity", "integrity"))


def controllers_block(f: dict[str, dict]) -> str:
    """The paper's law, the robust and the integrity controller on the paper's two cases."""
    start, end = _markers("controllers")
    columns = [
        (f"{case}/{suffix}", f"Case {case[-1]}, {heading}")
        for case in CASES
        for suffix, heading in CONTROLLERS
    ]

    def row(label: str, cell) -> str:
        return f"| {label} | " + " | ".join(cell(f[run]) for run, _ in columns) + " |"

    lines = [
        start,
        "| | " + " | ".join(heading for _, heading in columns) + " |",
        "|---" * (len(columns) + 1) + "|",
        row("RMS(mean reading − c0)", lambda m: f"{m['rms_mean_reading_error_ppb']:.2f} ppb"),
        row(
            "distance to the true curve, mean / max",
            lambda m: f"{m['mean_distance_to_curve_m']:.3f} / {m['max_distance_to_curve_m']:.3f} m",
        ),
        row("speed over ground (v_d = 1.5 m/s)", lambda m: f"{m['mean_speed_over_ground_m_s']:.2f} m/s"),
        row("a propeller at its limit", lambda m: _pct(m["thruster_saturation_fraction"])),
        row("yaw-rate oscillation", lambda m: f"{m['yaw_rate_oscillation_rad_s']:.3f} rad/s"),
        row(
            "ISS bound from the run's disturbance (`iss.evaluate_run`, after the transient): e* (η̄, V, D)",
            lambda m: (
                "{:.2f} m ({:.3f} m/s, {:.2f} m/s, {:.1f} m)".format(
                    m["iss"]["ultimate_bound_m"],
                    m["iss"]["eta_bar_m_s"],
                    m["iss"]["speed_V_m_s"],
                    m["iss"]["lookahead_D_m"],
                )
                if "iss" in m
                else "—"
            ),
        ),
        row(
            "largest distance at which the mode says track (whole run)",
            lambda m: f"{m['track_off_m']:.2f} m" if "track_off_m" in m else "— (no mode)",
        ),
        row(
            "`specs/wide_tracking.toml`'s `honest_track` (never track while more than 1 m off)",
            lambda m: (
                ("holds" if m["spec"]["requirements"]["honest_track"]["holds"] else "fails")
                if "track_off_m" in m
                else "—"
            ),
        ),
        *_footer(),
        end,
    ]
    return "\n".join(lines)


def robust_cases_block(f: dict[str, dict]) -> str:
    """Case 1 with the robust controller beyond the scenario's conditions."""
    start, end = _markers("robust-cases")
    lines = [
        start,
        "| Case 1, robust | distance to the curve, mean / max | RMS(mean reading − c0) | speed over ground "
        "| a propeller at its limit | yaw-rate oscillation |",
        "|---|---|---|---|---|---|",
    ]
    for name, (what, _) in {"scenario": ("the scenario", []), **ROBUST_CASES}.items():
        m = f["paper_case1/robust"] if name == "scenario" else f[f"robust/{name}"]
        lines.append(
            f"| {what} | {m['mean_distance_to_curve_m']:.3f} / {m['max_distance_to_curve_m']:.3f} m | "
            f"{m['rms_mean_reading_error_ppb']:.2f} ppb | {m['mean_speed_over_ground_m_s']:.2f} m/s | "
            f"{_pct(m['thruster_saturation_fraction'])} | {m['yaw_rate_oscillation_rad_s']:.3f} rad/s |"
        )
    jacobi = f["robust/jacobi"]
    lines += [
        "",
        f"Gauss-Seidel against Jacobi as curves: every point of one path after 20 s within "
        f"{jacobi['paths_apart_m']:.3f} m of the other path; along the curve the phase is free (the runs "
        f"end {jacobi['end_apart_m']:.2f} m apart).",
        *_footer(),
        end,
    ]
    return "\n".join(lines)


def faults_block(f: dict[str, dict]) -> str:
    """Case 1 with one failed fluorometer, the robust against the integrity controller."""
    start, end = _markers("sensor-faults")
    lines = [
        start,
        "| fault | robust: mean / max | robust: says track up to | integrity: isolated after "
        "| integrity: mean / max | integrity: says track up to | `honest_track` (robust, integrity) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, (what, _, _) in _faults().items():
        robust, integrity = f[f"fault/{name}/robust"], f[f"fault/{name}/integrity"]
        holds = [
            "holds" if m["spec"]["requirements"]["honest_track"]["holds"] else "fails"
            for m in (robust, integrity)
        ]
        isolated = (
            f"{integrity['isolated_after_s']:.1f} s"
            if integrity["isolated_to_the_end"]
            else f"{integrity['isolated_after_s']:.1f} s, not to the end"
        )
        lines.append(
            "| {} | {:.2f} / {:.2f} m | {:.1f} m | {} | {:.2f} / {:.2f} m | {:.1f} m | {} |".format(
                what,
                *robust["after_isolation_m"],
                robust["track_off_m"],
                isolated,
                *integrity["after_isolation_m"],
                integrity["track_off_m"],
                ", ".join(holds),
            )
        )
    robust, integrity = f["noise3/robust"], f["noise3/integrity"]
    lines += [
        "",
        "With 3 ppb of noise per reading (`sensor.noise_std=3.0`, the filters told 0.5 ppb), no fault: "
        f"robust {robust['mean_distance_to_curve_m']:.2f} / {robust['max_distance_to_curve_m']:.2f} m, "
        f"integrity {integrity['mean_distance_to_curve_m']:.2f} / "
        f"{integrity['max_distance_to_curve_m']:.2f} m (after 20 s).",
        "",
        "The distances are from 5 s after the integrity run's isolation (and after the 20 s transient), in",
        'both runs; "says track up to": the largest distance to the curve at which `controller.mode` is 0',
        "(track), over the whole run.",
        *_footer(),
        end,
    ]
    return "\n".join(lines)


#: each block's name (its markers) and the function writing it from :func:`measure`'s figures
BLOCKS = {
    "paper-law": paper_block,
    "paper-law-variants": variants_block,
    "controllers": controllers_block,
    "robust-cases": robust_cases_block,
    "sensor-faults": faults_block,
}


def blocks(figures: dict[str, dict]) -> list[tuple[str, str, str]]:
    """``(start, end, block)`` of every block, for :func:`readme_block.write_or_check`."""
    return [(*_markers(name), write(figures)) for name, write in BLOCKS.items()]


def committed(text: str, name: str) -> str:
    """Block ``name`` in ``text`` (README), markers included; raises ValueError without one."""
    return readme_block.committed(text, *_markers(name))


def differences(old: str, new: str) -> list[str]:
    """The lines of two blocks whose figures differ by more than :data:`NOISE` or whose text differs."""
    return readme_block.differences(old, new, NOISE)


def main(argv: list[str]) -> int:
    check = "--check" in argv
    new = blocks(measure())
    if not check and any(start not in README.read_text() for start, _, _ in new):
        print("README.md lacks a block's markers: put them where the block belongs", file=sys.stderr)
        return 2
    status = readme_block.write_or_check(README, new, NOISE, check)
    if not check:
        print("\n\n".join(block for _, _, block in new))
    return status


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
