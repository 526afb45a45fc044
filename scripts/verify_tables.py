"""Write the figures of ``plumecosim verify`` that README.md and models/controller/readme.md quote:
each block from the JSON results of :func:`plumecosim.verify.run.run_verify` on the config that
``plumecosim verify`` builds for a scenario (:func:`plumecosim.verify.config.load_config`, the CLI's
``--set`` overrides), or on verify's default config.

    .venv/bin/python scripts/verify_tables.py          # verify, rewrite the blocks
    .venv/bin/python scripts/verify_tables.py --check  # verify, exit 1 if a block differs

verify is deterministic (casadi; its scenario loop runs with the scenario's seeds): a committed figure
may differ from a new verify by one unit of its last printed digit (:func:`readme_block.last_digit`,
rounding that falls the other way on another machine), and ``tests/test_readme_tables.py`` fails
beyond it, on the verify results the suite computes anyway (``tests/conftest.py``'s
``verify_scenario`` and ``verify_report``). Each block lies between its ``<!-- NAME:start ... -->``
and ``<!-- NAME:end -->`` markers (:data:`BLOCKS`).
"""

from __future__ import annotations

import cmath
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import readme_block  # noqa: E402  (scripts/ is no package: the shared block code is found beside this file)

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
CONTROLLER_README = ROOT / "models" / "controller" / "readme.md"
NOISE = readme_block.last_digit
#: verify's default config as ``tests/test_verify.py`` runs it (12 points on the curve, not 24)
DEFAULT_CONFIG = {"n_points": 12}
#: the heavier vessel with the slower shafts of ``tests/test_robust_controller.py``
HEAVY = ("usv.mass_payload=46.4", "usv.propeller_time_constant=2.0")
#: name -> (scenario or None for :data:`DEFAULT_CONFIG`, the ``--set`` overrides)
CONFIGS: dict[str, tuple[str | None, tuple[str, ...]]] = {
    "default": (None, ()),
    "paper_case1": ("paper_case1", ()),
    "paper_case1/robust": ("paper_case1", ("controller=robust",)),
    "paper_case2/robust": ("paper_case2", ("controller=robust",)),
    "paper_case1/robust_heavy": ("paper_case1", ("controller=robust", *HEAVY)),
    "paper_case1/integrity": ("paper_case1", ("controller=integrity",)),
}


def verify(name: str) -> dict:
    """verify's results for :data:`CONFIGS`' ``name``, as ``plumecosim verify --json`` prints them."""
    from plumecosim.paths import SCENARIOS_DIR
    from plumecosim.verify.config import load_config
    from plumecosim.verify.run import run_verify

    scenario, overrides = CONFIGS[name]
    if scenario is None:
        return run_verify(DEFAULT_CONFIG)
    return run_verify(load_config(SCENARIOS_DIR / f"{scenario}.toml", list(overrides)))


def measure() -> dict[str, dict]:
    """``name -> results`` for every config of :data:`CONFIGS`."""
    from plumecosim.toolchain.build import build_all

    build_all()
    return {name: verify(name) for name in CONFIGS}


# ---------------------------------------------------------------------------------------- figures


def _markers(name: str) -> tuple[str, str]:
    return (
        f"<!-- {name}:start (written by scripts/verify_tables.py; do not edit) -->",
        f"<!-- {name}:end -->",
    )


def _footer(what: str) -> list[str]:
    return [
        "",
        f"Written by `scripts/verify_tables.py` from {what};",
        "`tests/test_readme_tables.py` fails when a figure here differs from a new verify by more than one",
        "unit of its last digit.",
    ]


def _pair(re: float, im: float) -> str:
    """A complex pair of eigenvalues, 1/s: "+0.65 ± 0.65j" or a real one "−0.89"."""
    sign = "+" if re >= 0 else "−"
    return f"{sign}{abs(re):.2f} ± {abs(im):.2f}j" if abs(im) > 1e-9 else f"{sign}{abs(re):.2f}"


def _least_stable(points: list[dict]) -> dict:
    """The mode with the largest real part over the operating points (its pair's upper half)."""
    modes = [m for point in points for m in point["modes"] if not m["verdict"].startswith("free")]
    return max(modes, key=lambda m: (m["re"], m["im"]))


def _largest(modes: list[dict]) -> dict:
    """The judged multiplier of largest modulus (its pair's upper half)."""
    judged = [m for m in modes if m["verdict"] in ("stable", "unstable")]
    return max(judged, key=lambda m: (m["abs"], m["im"]))


def _hz(multiplier: dict, period: float) -> float:
    """The frequency of a multiplier of a sampled loop of ``period``, Hz."""
    return abs(cmath.phase(complex(multiplier["re"], multiplier["im"]))) / (2 * math.pi * period)


def _signed(value: float) -> str:
    return f"{'−' if value < 0 else ''}{abs(value):.2f}"


def _residual(value: float) -> str:
    return "at the rounding (< 1e-12 ppb/s)" if value < 1e-12 else f"{value:.2f} ppb/s"


def _period(sampled: dict) -> str:
    edge = sampled["max_stable_period_s"]
    return f"{edge:.2f} s" if edge > 0 else "none: unstable at every period"


def paper_law_block(r: dict[str, dict]) -> str:
    """verify on Case 1 with the paper's law: the printed law against the derived one, checks 1-3 and 5."""
    start, end = _markers("verify-paper-law")
    v = r["paper_case1"]
    period = v["sampled_loop"]["control_period_s"]
    k2 = v["controller"]["k2"]
    columns = ("printed", "derived")

    def row(label: str, cell) -> str:
        return f"| {label} | " + " | ".join(cell(name) for name in columns) + " |"

    def closed(name: str) -> str:
        mode = _least_stable(v["closed_loop"]["variants"][name]["points"])
        verdict = "unstable" if mode["re"] >= 0 else "stable"
        return f"{_pair(mode['re'], mode['im'])} 1/s, {mode['mode']}: {verdict}"

    def vessel(name: str) -> str:
        loop = v["vessel_loop"]["variants"][name]
        text = f"{loop['spectral_radius']:.3f}"
        if loop["k2_edge_per_s"] is not None:
            mode = _largest(loop["modes_at_worst_point"])
            edge = loop["k2_edge_per_s"]
            text += f" ({mode['mode']}, {_hz(mode, period):.2f} Hz): stable only for k2 < {edge:.2f} 1/s"
        elif not loop["operating_points_converged"]:
            text += " (no steady patrol: no edge searched)"
        return text

    lines = [
        start,
        "| `plumecosim verify paper_case1` | printed law (`law_variant = 1`) | derived law (the default) |",
        "|---|---|---|",
        row(
            "check 1: the observer's feed-forward off the level set, at most",
            lambda n: _residual(v["level_set"]["variants"][n]["max_abs_residual_on_curve_ppb_per_s"]),
        ),
        row("check 2: the ideal loop's least stable mode", closed),
        row(
            f"check 3: the loop sampled, stable up to a period of (it runs at {period:g} s)",
            lambda n: _period(v["sampled_loop"]["variants"][n]),
        ),
        row(
            f"check 5: through the vessel's equations at k2 = {k2:g} 1/s, the largest multiplier per tick",
            vessel,
        ),
        row(
            "verdict of the checks above",
            lambda n: ", ".join(
                f"{check[0]} {'passes' if v[check[1]]['variants'][n]['passed'] else 'fails'}"
                for check in (("1", "level_set"), ("2", "closed_loop"), ("3", "sampled_loop"))
                + (("5", "vessel_loop"),)
            ),
        ),
        *_footer("`plumecosim verify paper_case1 --json`"),
        end,
    ]
    return "\n".join(lines)


#: the robust table's columns: (config, heading)
ROBUST_COLUMNS = (
    ("paper_case1/robust", "Case 1"),
    ("paper_case2/robust", "Case 2"),
    ("paper_case1/robust_heavy", "Case 1, 30 % heavier, 2 s shafts: `" + " ".join(HEAVY) + "`"),
)


def _start(row: dict) -> str:
    side = "outside" if row["distance_m"] < 0 else "inside"
    speed = "at rest" if row["speed_m_s"] == 0 else f"at {row['speed_m_s']:g} m/s"
    heading = math.degrees(row["heading_rad"])
    return f"{abs(row['distance_m']):g} m {side}, heading {heading:.0f}° from the tangent, {speed}"


def robust_block(r: dict[str, dict]) -> str:
    """verify on the paper's cases with ``controller=robust`` (and Case 1's heavier vessel)."""
    start, end = _markers("verify-robust")

    def row(label: str, cell) -> str:
        return f"| {label} | " + " | ".join(cell(r[name]) for name, _ in ROBUST_COLUMNS) + " |"

    def iss(v: dict) -> str:
        c = v["convergence"]
        return (
            f"{c['ultimate_bound_m']:.2f} m (V {c['speed_V_m_s']:.2f} m/s, D {c['lookahead_D_m']:.1f} m, "
            f"η̄ {c['eta_bar_m_s']:.3f} m/s)"
        )

    def starts(v: dict) -> str:
        roa = v["region_of_attraction"]
        return f"{roa['converged']} of {roa['starts']}"

    def failures(v: dict) -> str:
        rows = v["region_of_attraction"]["failures"]
        return "; ".join(_start(row) for row in rows[:2]) + (" ..." if len(rows) > 2 else "") or "none"

    def robust(v: dict) -> dict:
        return v["vessel_loop"]["variants"]["robust"]

    lines = [
        start,
        "| `plumecosim verify SCENARIO --set controller=robust` | "
        + " | ".join(heading for _, heading in ROBUST_COLUMNS)
        + " |",
        "|---" * (len(ROBUST_COLUMNS) + 1) + "|",
        row("checks that fail", lambda v: ", ".join(v["failed"]) or "none"),
        row(
            "check 1: the guidance behind the growing plume's moving curve, at most",
            lambda v: f"{v['level_set']['variants']['robust']['max_steady_distance_m']:.2f} m",
        ),
        row(
            "check 5: the noise-free patrol's largest judged Floquet multiplier per lap",
            lambda v: f"{robust(v)['spectral_radius_per_lap']:.3f}",
        ),
        row(
            "check 5: the gains' edge, the largest common factor on the guidance gains whose loop under the "
            "scenario's conditions does not weave",
            lambda v: f"×{robust(v)['gain_factor_edge']:.2f}",
        ),
        row("check 6: the a-priori ISS bound e* (V, D, η̄)", iss),
        row("check 7: starts that settle", starts),
        row("check 7: the starts that do not", failures),
        *_footer("`plumecosim verify SCENARIO --set controller=robust --json`"),
        end,
    ]
    return "\n".join(lines)


def integrity_block(r: dict[str, dict]) -> str:
    """verify on Case 1 with ``controller=integrity``: checks 5, 7 and 8 (the sensor faults), each
    fault kind's worst copy over the four fluorometers."""
    start, end = _markers("verify-integrity")
    from plumecosim.runtime.events import Event

    v = r["paper_case1/integrity"]
    vessel, roa, check = v["vessel_loop"]["variants"]["integrity"], v["region_of_attraction"], v["integrity"]

    def delay(rows: list[dict]) -> str:
        delays = [row["isolated_after_s"] for row in rows]
        if None in delays:
            after = check["start_s"] + check["seconds"] - check["fault_time_s"]
            return f"{delays.count(None)} of {len(delays)} not in {after:g} s"
        return f"{max(delays):.2f} s"

    def fluorometers(rows: list[dict], key: str) -> str:
        return ", ".join(str(row["channel"]) for row in rows if row[key]) or "none"

    lines = [
        start,
        f"`plumecosim verify scenarios/paper_case1.toml --set controller=integrity`: "
        f"{', '.join(v['failed']) or 'no check'} {'fails' if len(v['failed']) == 1 else 'fail'}. "
        + (
            "Check 5: the noise-free patrol's "
            if vessel["patrol_closes"]
            else "Check 5: the noise-free patrol does not close (its last two laps' ends differ by up to "
            f"{vessel['patrol_lap_change']:.3g} in m, rad or m/s); its last lap's "
        )
        + "largest judged Floquet multiplier "
        f"{vessel['spectral_radius_per_lap']:.3f} per lap ({vessel['modes'][0]['mode']}); "
        "it isolates fluorometer(s) "
        f"{', '.join(map(str, vessel['patrol_isolated'])) or 'none'} without a fault. Check 7: "
        f"{roa['converged']} of {roa['starts']} starts settle. Check 8: each fluorometer failing at "
        f"{check['fault_time_s']:g} s, {check['seconds']:g} s of the loop; without a fault "
        f"({len([x for x in check['rows'] if x['fault'] == 'none'])} noise seeds) "
        f"{check['false_isolations']} false isolations:",
        "",
        "| fault (check 8) | isolated after, the slowest | a wrong one isolated on | farther than 1 m on "
        "| the farthest, from 5 s after the fault | track farther than 1 m |",
        "|---|---|---|---|---|---|",
    ]
    for kind, table in check["faults"].items():
        rows = [row for row in check["rows"] if row["fault"] == kind]
        what = (
            Event(**table)
            .describe()
            .partition(": ")[2]
            .replace(" to the end", "")
            .removeprefix("intermittent: ")
        )
        far = [dict(row, far=row["distance_max_m"] > 1.0) for row in rows]
        lines.append(
            f"| {kind}: {what} | {delay(rows)} | {fluorometers(rows, 'wrong_isolation')} | "
            f"{fluorometers(far, 'far')} | {max(row['distance_max_m'] for row in rows):.2f} m | "
            f"{sum(row['dishonest_track_samples'] for row in rows)} samples |"
        )
    lines += [
        *_footer("`plumecosim verify scenarios/paper_case1.toml --set controller=integrity --json`"),
        end,
    ]
    return "\n".join(lines)


def default_block(r: dict[str, dict]) -> str:
    """The controller readme's figures of verify's default config (checks 2, 3 and 4 of the derived law)."""
    start, end = _markers("verify-default")
    v = r["default"]
    c = v["controller"]
    closed = v["closed_loop"]["variants"]["derived"]
    sampled = v["sampled_loop"]["variants"]["derived"]
    noise = v["observability"]["variants"]["derived"]
    first = {m["mode"]: m for m in closed["points"][0]["modes"]}
    tau, k2 = c["command_filter_time"], c["k2"]
    root = complex(-1 / (2 * tau), math.sqrt(4 * k2 * tau - 1) / (2 * tau))  # tau s^2 + s + k2 = 0
    plume = v["plume"]
    lines = [
        start,
        f"verify's default config with `n_points = {DEFAULT_CONFIG['n_points']}` (a JSON config "
        f'`{{"n_points": {DEFAULT_CONFIG["n_points"]}}}` for `plumecosim verify`): a steady',
        f"source q = {plume['q']:g} ppb·m²/s, k = {plume['k']:g} m²/s, v = ({plume['current'][0]:g}, "
        f"{plume['current'][1]:g}) m/s, c0 = {c['c0']:g} ppb, k1 = {c['k1']:g}, k2 = {k2:g},",
        f"v_d = {c['v_d']:g} m/s, l0 = {c['l0']:g} m, T = {c['control_period']:g} s, "
        f"{len(v['level_set']['points'])} points on the curve.",
        "",
        f"* At every operating point |u_r| ≤ {closed['max_ur_m_per_s']:.3f} m/s < ur_max = {c['ur_max']:g} "
        f"(limited: {'yes' if closed['ur_limited'] else 'no'}),",
        f"  ν ≤ {closed['max_nu_m_per_s']:.3f} m/s < nu_max = {c['nu_max']:g} m/s.",
        "* Closed loop (check 2): the tracking error and the command filter form one damped pair per",
        f"  direction near the roots of `τ_f s² + s + k2` ({_pair(root.real, root.imag)} 1/s): "
        f"{_pair(first['tracking error (normal)']['re'], first['tracking error (normal)']['im'])} (normal),",
        f"  {_pair(first['tracking error (tangential)']['re'], first['tracking error (tangential)']['im'])} "
        f"(tangential) at the first point;",
        f"  heading {_pair(first['heading']['re'], first['heading']['im'])} 1/s (−v_d/l0 = "
        f"{_signed(-c['v_d'] / c['l0'])}); worst real part {_signed(closed['worst_real_part_per_s'])} 1/s;",
        f"  settled level bias from the estimate up to {closed['max_abs_level_bias_ppb']:.2f} ppb.",
        f"* Sampled loop (check 3): spectral radius {sampled['spectral_radius_at_control_period']:.3f} at "
        f"{v['sampled_loop']['control_period_s']:g} s; stable up to "
        f"{sampled['max_stable_period_s']:.2f} s (×{sampled['margin']:.1f}; 2/k2 = "
        f"{v['sampled_loop']['tracking_bound_2_over_k2_s']:.3f} s).",
        f"* Noise (check 4): {_noise():g} ppb per sensor "
        f"gives {noise['noise_std']['grad_ppb_per_m']:.2f} ppb/m on ∇c and "
        f"{noise['command_noise_sampled_m_per_s']:.2f} m/s on u_r as sampled",
        f"  ({noise['command_noise_m_per_s']:.1f} m/s for the continuous law), "
        f"{noise['command_noise_filtered_m_per_s']:.2f} m/s of it into the filtered command in one tick.",
        *_printed_and_bias(v),
        *_footer("`run_verify({'n_points': 12})` (`tests/test_verify.py`'s config)"),
        end,
    ]
    return "\n".join(lines)


def _entry(value: float) -> str:
    return "0" if abs(value) < 1e-9 else f"{'−' if value < 0 else ''}{abs(value):.3f}"


def _printed_and_bias(v: dict) -> list[str]:
    """The default config's lines on the printed law (checks 1-2) and the estimate's bias (check 4)."""
    level = v["level_set"]["variants"]["printed"]
    closed = v["closed_loop"]["variants"]["printed"]
    worst = closed["worst_real_part_per_s"]

    def bias(name: str) -> dict[str, str]:
        b = v["observability"]["variants"][name]["quadratic_bias"]
        rows = dict(zip(b["rows"], b["matrix"], strict=True))
        assert all(abs(x) < 1e-9 for row in ("grad_x", "grad_y") for x in rows[row]), rows  # exact
        return {row: "[" + ", ".join(_entry(x) for x in rows[row]) + "]" for row in ("c_hat", "lap")}

    derived, printed = bias("derived"), bias("printed")
    return [
        f"* The printed law (variant 1) on the same config: its feed-forward off the level set by up to "
        f"{level['max_abs_residual_on_curve_ppb_per_s']:.2f} ppb/s",
        f"  (a level offset of {level['max_level_offset_ppb']:.2f} ppb against k1); the closed loop's "
        f"least stable mode {_pair(worst, 0.0)} 1/s, the |u_r| limit",
        f"  {'active' if closed['ur_limited'] else 'inactive'} (|u_r| up to "
        f"{closed['max_ur_m_per_s']:.1f} m/s).",
        "* The estimate's bias on quadratic fields per unit [H11, H12, H22] (check 4, the diamond layout):",
        f"  ĉ {derived['c_hat']} ppb, ∇c 0, ∇²c {derived['lap']} (printed: ĉ {printed['c_hat']} ppb, "
        f"∇²c {printed['lap']}).",
    ]


def _noise() -> float:
    """The per-sensor noise the config's check 4 used, ppb: verify's default config's."""
    from plumecosim.verify.config import VerifyConfig

    return VerifyConfig.from_dict(DEFAULT_CONFIG).noise_std


def vessel_block(r: dict[str, dict]) -> str:
    """The controller readme's figures of check 5 on Case 1 with the paper's law."""
    start, end = _markers("verify-vessel")
    v = r["paper_case1"]
    loop = v["vessel_loop"]["variants"]["derived"]
    period = v["sampled_loop"]["control_period_s"]
    mode = _largest(loop["modes_at_worst_point"])
    curve, k2 = loop["radius_curve"], v["controller"]["k2"]
    above = [
        f"{radius:.3f} at k2 = {k2_value:.2f}"
        for k2_value, radius in zip(curve["k2_per_s"], curve["spectral_radius"], strict=True)
        if loop["k2_edge_per_s"] < k2_value < k2
    ]
    lines = [
        start,
        f"On Case 1 (`plumecosim verify paper_case1`) it is stable only for "
        f"**k2 < {loop['k2_edge_per_s']:.2f} 1/s**.",
        f"The growing mode at the paper's k2 = {k2:g} is a {mode['mode']} mode at "
        f"{_hz(mode, period):.2f} Hz, |μ| = {loop['spectral_radius']:.3f} per {period:g} s tick;",
        f"above the edge |μ| grows with k2: {', '.join(above[:3])}.",
        *_footer("`plumecosim verify paper_case1 --json`"),
        end,
    ]
    return "\n".join(lines)


def iss_block(r: dict[str, dict]) -> str:
    """The controller readme's figures of check 6 (``iss.certificate``) on the paper's cases."""
    start, end = _markers("verify-iss")
    columns = ROBUST_COLUMNS[:2]

    def row(label: str, cell) -> str:
        return f"| {label} | " + " | ".join(cell(r[name]["convergence"]) for name, _ in columns) + " |"

    def terms(c: dict) -> str:
        t = c["eta_bar_terms"]
        return (
            f"{c['eta_bar_m_s']:.3f} m/s ({t['hull_loop_m_s']:.3f}, {t['gradient_direction_m_s']:.3f}, "
            f"{t['curve_normal_speed_m_s']:.3f})"
        )

    lines = [
        start,
        "| check 6, `--set controller=robust` | " + " | ".join(heading for _, heading in columns) + " |",
        "|---" * (len(columns) + 1) + "|",
        row("V, the guidance's speed on the tightest bend", lambda c: f"{c['speed_V_m_s']:.2f} m/s"),
        row("D, the lookahead", lambda c: f"{c['lookahead_D_m']:.1f} m"),
        row("η̄ (hull loop, gradient direction, curve speed)", terms),
        row("`e*`, at the rate", lambda c: f"{c['ultimate_bound_m']:.2f} m, {c['rate_per_s']:.2f} 1/s"),
        row(
            f"η̄ lock needs (`e*` ≤ {r[columns[0][0]]['convergence']['lock_distance_m']:g} m)",
            lambda c: f"≤ {c['eta_bar_for_lock_m_s']:.3f} m/s",
        ),
        row(
            "verdict",
            lambda c: (
                ("passed" if c["passed"] else "failed")
                + (", within lock" if c["within_lock"] else ", not within lock")
            ),
        ),
        *_footer("`plumecosim verify SCENARIO --set controller=robust --json`'s `convergence`"),
        end,
    ]
    return "\n".join(lines)


#: each block's name (its markers), its file and the function writing it from :func:`measure`'s results
BLOCKS = {
    "verify-paper-law": (README, paper_law_block),
    "verify-robust": (README, robust_block),
    "verify-integrity": (README, integrity_block),
    "verify-default": (CONTROLLER_README, default_block),
    "verify-vessel": (CONTROLLER_README, vessel_block),
    "verify-iss": (CONTROLLER_README, iss_block),
}


def blocks(results: dict[str, dict]) -> dict[Path, list[tuple[str, str, str]]]:
    """``file -> [(start, end, block)]`` for :func:`readme_block.write_or_check`."""
    out: dict[Path, list[tuple[str, str, str]]] = {}
    for name, (path, write) in BLOCKS.items():
        out.setdefault(path, []).append((*_markers(name), write(results)))
    return out


def main(argv: list[str]) -> int:
    check = "--check" in argv
    new = blocks(measure())
    for path, entries in new.items():
        if not check and any(start not in path.read_text() for start, _, _ in entries):
            print(f"{path.name} lacks a block's markers: put them where the block belongs", file=sys.stderr)
            return 2
    status = max(readme_block.write_or_check(path, entries, NOISE, check) for path, entries in new.items())
    if not check:
        print("\n\n".join(block for entries in new.values() for _, _, block in entries))
    return status


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
