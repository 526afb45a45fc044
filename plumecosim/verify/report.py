"""verify's report: plots, markdown and JSON-ready results."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from plumecosim.verify.coverage import markdown_lines
from plumecosim.verify.loops import FREE_MODE, NEUTRAL

#: The vessel-aware variants' names: each has its own section (at most one is in a report).
VESSEL = ("robust", "integrity")


def _law(variants: dict[str, Any]) -> dict[str, Any]:
    """The paper's law variants of a check's results (a vessel-aware variant has its own sections)."""
    return {name: v for name, v in variants.items() if name not in VESSEL}


def _own(results: dict[str, Any]) -> str | None:
    """The vessel-aware variant of ``results`` (robust or integrity), if any."""
    return next((n for n in VESSEL if n in results["vessel_loop"]["variants"]), None)


def plot_report(results: dict[str, Any], out_dir: Path) -> list[str]:
    from matplotlib.colors import TwoSlopeNorm
    from matplotlib.figure import Figure

    files = []
    if not _law(results["closed_loop"]["variants"]):  # a vessel-aware variant alone
        return _robust_plots(results, out_dir) if _own(results) else files
    points = np.array(results["level_set"]["points"])
    worst = {
        name: [max(r["re"] for r in p["modes"] if r["mode"] != FREE_MODE) for p in data["points"]]
        for name, data in _law(results["closed_loop"]["variants"]).items()
    }
    bound = max(abs(v) for values in worst.values() for v in values) or 1.0
    norm = TwoSlopeNorm(vcenter=0.0, vmin=-bound, vmax=bound)  # blue stable, red unstable
    fig = Figure(figsize=(5 * len(worst) + 1, 4.5))
    axes = fig.subplots(1, len(worst), squeeze=False)
    for ax, (name, values) in zip(axes[0], worst.items(), strict=True):
        ax.plot(*np.vstack([points, points[:1]]).T, "k-", lw=1)
        sc = ax.scatter(points[:, 0], points[:, 1], c=values, cmap="coolwarm", norm=norm, s=40, zorder=3)
        ax.set_title(f"{name} law: slowest judged mode", fontsize=9)
        ax.set_xlabel("x east (m)")
        ax.set_ylabel("y north (m)")
        ax.set_aspect("equal")
    fig.colorbar(sc, ax=axes[0].tolist(), label="max Re(lambda) excl. tangential (1/s)")
    fig.savefig(out_dir / "closed_loop.png", dpi=110)
    files.append("closed_loop.png")
    fig = Figure(figsize=(5.5, 3.5))
    ax = fig.subplots()
    for name, data in _law(results["sampled_loop"]["variants"]).items():
        curve = data["radius_curve"]
        ax.semilogx(curve["period_s"], curve["spectral_radius"], label=name)
    ax.axhline(1, color="k", lw=0.8)
    ax.set_yscale("log")
    ax.axvline(results["sampled_loop"]["control_period_s"], color="g", ls="--", label="control_period")
    ax.set_xlabel("controller period (s)")
    ax.set_ylabel("spectral radius (excl. tangential)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / "sampled_loop.png", dpi=110)
    files.append("sampled_loop.png")
    curves = {
        n: v["radius_curve"]
        for n, v in _law(results["vessel_loop"]["variants"]).items()
        if v["radius_curve"]["k2_per_s"]
    }
    if curves:
        fig = Figure(figsize=(5.5, 3.5))
        ax = fig.subplots()
        for name, curve in curves.items():
            ax.semilogx(curve["k2_per_s"], curve["spectral_radius"], "o-", label=name)
            edge = results["vessel_loop"]["variants"][name]["k2_edge_per_s"]
            ax.axvline(edge, color="tab:red", lw=1, label=f"{name}: edge {edge:.3g} 1/s")
        ax.axhline(1, color="k", lw=0.8)
        ax.axvline(results["controller"]["k2"], color="g", ls="--", label="configured k2")
        ax.set_xlabel("k2 (1/s)")
        ax.set_ylabel("spectral radius with the vessel")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out_dir / "vessel_loop.png", dpi=110)
        files.append("vessel_loop.png")
    if _own(results):
        files += _robust_plots(results, out_dir)
    return files


def _robust_plots(results: dict[str, Any], out_dir: Path) -> list[str]:
    from matplotlib.figure import Figure

    """The vessel-aware variant's gains' stable region (spectral radius per lap against the guidance
    gains' factor, with the edge) and its region of attraction (every start, by outcome)."""
    name = _own(results)
    v = results["vessel_loop"]["variants"][name]
    scan = v["weave_scan"]
    fig = Figure(figsize=(5.5, 3.5))
    ax = fig.subplots()
    ax.semilogy(
        scan["gain_factor"],
        scan["mean_yaw_rate_oscillation_rad_s"],
        "o-",
        label=f"{name}, the scenario's conditions ({len(scan['seeds'])} seeds' mean)",
    )
    ax.axhline(v["weave_tolerance_rad_s"], color="k", lw=0.8, label="weave tolerance")
    if v["gain_factor_edge"] is not None and np.isfinite(v["gain_factor_edge"]):
        ax.axvline(v["gain_factor_edge"], color="tab:red", lw=1, label=f"edge x{v['gain_factor_edge']:.3g}")
    ax.axvline(1.0, color="g", ls="--", label="configured gains")
    ax.set_xscale("log")
    ax.set_xlabel("factor on k_course, k_course_integral, 1/lookahead")
    ax.set_ylabel("yaw-rate oscillation (rad/s)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / "robust_loop.png", dpi=110)
    roa = results["region_of_attraction"]
    fig = Figure(figsize=(5.5, 3.5))
    ax = fig.subplots()
    for ok, marker, colour in ((True, "o", "tab:blue"), (False, "x", "tab:red")):
        rows = [r for r in roa["rows"] if r["converged"] == ok]
        if rows:
            ax.scatter(
                [r["distance_m"] + 0.15 * r["speed_m_s"] for r in rows],
                [np.degrees(r["heading_rad"]) for r in rows],
                marker=marker,
                color=colour,
                label="converged" if ok else "not converged",
            )
    ax.set_xlabel("start distance from the curve (m, negative outside; offset by speed)")
    ax.set_ylabel("start heading from the tangent (deg)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / "region_of_attraction.png", dpi=110)
    return ["robust_loop.png", "region_of_attraction.png"]


def markdown_report(results: dict[str, Any], files: list[str]) -> str:
    verdict = {True: "PASS", False: "FAIL"}
    lines = [
        "# plumecosim verify",
        "",
        f"Plume: `{results['plume']}`",
        "",
        f"Controller: `{results['controller']}`",
        "",
    ]
    level = results["level_set"]
    lines += [
        "## 1. Level-set consistency of the feed-forward",
        "",
        "| variant | dc/dt along ff (symbolic) | max on curve (ppb/s) | level offset (ppb) | verdict |",
        "|---|---|---|---|---|",
    ]
    for name, v in _law(level["variants"]).items():
        lines.append(
            f"| {name} | {v['symbolic_residual']} | {v['max_abs_residual_on_curve_ppb_per_s']:.3g} "
            f"| {v['max_level_offset_ppb']:.3g} | {verdict[v['passed']]} |"
        )
    lines += ["", "## 2. Closed-loop eigenvalues along the level curve", ""]
    for name, v in _law(results["closed_loop"]["variants"]).items():
        first = v["points"][0]["modes"]
        modes = ", ".join(f"{m['mode']} {m['re']:.3g}{m['im']:+.3g}j ({m['verdict']})" for m in first)
        lines += [
            f"- **{name}**: {verdict[v['passed']]}; worst Re(lambda) excl. tangential "
            f"{v['worst_real_part_per_s']:.3g} 1/s; surge speed at the operating points up to "
            f"{v['max_nu_m_per_s']:.3g} m/s (saturated: {v['nu_saturated']}), |u_r| up to "
            f"{v['max_ur_m_per_s']:.4g} m/s (limit active: {v['ur_limited']}; where active the "
            f"linearisation has zero gain along u_r); operating points converged: "
            f"{v['operating_points_converged']}; settled level bias up to "
            f"{v['max_abs_level_bias_ppb']:.3g} ppb; at the first point: {modes}"
        ]
    sampled = results["sampled_loop"]
    lines += [
        "",
        "## 3. Sampled loop",
        "",
        f"Configured period {sampled['control_period_s']} s; "
        f"ZOH tracking bound without the command filter 2/k2 = "
        f"{sampled['tracking_bound_2_over_k2_s']:.3g} s; the loop includes the FMU's command filter.",
        "",
    ]
    for name, v in _law(sampled["variants"]).items():
        lines.append(
            f"- **{name}**: spectral radius {v['spectral_radius_at_control_period']:.4f} at the configured "
            f"period, largest stable period {v['max_stable_period_s']:.3g} s "
            f"(margin x{v['margin']:.3g}): {verdict[v['passed']]}"
        )
    obs = results["observability"]
    lines += [
        "",
        "## 4. Estimator observability",
        "",
        f"Rank {obs['rank']} of {obs['unknowns']} unknowns [c, grad (2), H11, H12, H22]; "
        f"condition number of the affine fit {obs['condition_affine']:.3g}.",
        "",
        "Determined by the four readings: "
        + ", ".join(f"{k} {'yes' if v else 'NO'}" for k, v in obs["observable"].items()),
        "",
    ]
    for name, v in _law(obs["variants"]).items():
        bias = np.array(v["quadratic_bias"]["matrix"])
        lines += [
            f"- **{name}**: bias per unit [H11, H12, H22]: c_hat {np.round(bias[0], 4).tolist()}, "
            f"grad_x {np.round(bias[1], 4).tolist()}, grad_y {np.round(bias[2], 4).tolist()}, "
            f"lap {np.round(bias[3], 4).tolist()}; noise std: grad {v['noise_std']['grad_ppb_per_m']:.3g} "
            f"ppb/m, lap {v['noise_std']['lap_ppb_per_m2']:.3g} ppb/m2, command "
            f"{v['command_noise_m_per_s']:.3g} m/s continuous, "
            f"{v['command_noise_sampled_m_per_s']:.3g} m/s as sampled in the FMU, "
            f"{v['command_noise_filtered_m_per_s']:.3g} m/s of it through one tick of the command filter; "
            f"gradient error on the curve "
            f"{100 * v['max_relative_gradient_error_on_curve']:.3g} %"
        ]
    lines += [
        "",
        "## 5. Sampled loop with the vessel's dynamics",
        "",
        "The loop of check 3 driving the USV's equations (hull, shaft lag, the controller's PI and shaft "
        "lead) instead of a unicycle, on readings through the fluorometers' lag; one controller period "
        "linearised at the steady patrol.",
        "",
    ]
    for name, v in _law(results["vessel_loop"]["variants"]).items():
        growing = ", ".join(
            f"{m['mode']} |mu| {m['abs']:.4f}"
            for m in v["modes_at_worst_point"]
            if m["verdict"] == "unstable"
        )
        lines.append(
            f"- **{name}**: spectral radius {v['spectral_radius']:.4f} at the configured gains"
            + (f" (growing: {growing})" if growing else "")
            + (
                f"; stable for k2 up to {v['k2_edge_per_s']:.3g} 1/s at this period; "
                + (
                    f"for periods up to {v['max_stable_period_s']:.3g} s at this k2"
                    if v["max_stable_period_s"] > 0
                    else "unstable at every period down to 0.02 s at this k2"
                )
                if v["k2_edge_per_s"] is not None
                else "; edges searched for the judged variant only, where its operating points converge"
            )
            + "; operating points converged: "
            f"{v['operating_points_converged']}: {verdict[v['passed']]}"
        )
    if _own(results):
        lines += _robust_markdown(results, verdict)
    lines += ["", "## Verdicts and coverage", ""] + markdown_lines(results)
    lines += [""] + [f"![{f}]({f})" for f in files] + [""]
    return "\n".join(lines)


def _robust_markdown(results: dict[str, Any], verdict: dict[bool, str]) -> list[str]:
    """The vessel-aware variant's section: its entries of checks 1-5, checks 6-7 and the integrity
    variant's check 8."""
    name = _own(results)
    level = results["level_set"]["variants"][name]
    closed = results["closed_loop"]["variants"][name]
    sampled = results["sampled_loop"]["variants"][name]
    obs = results["observability"]["variants"][name]
    vessel = results["vessel_loop"]["variants"][name]
    conv, roa = results["convergence"], results["region_of_attraction"]
    edge = vessel["gain_factor_edge"]
    edge_text = (
        "no edge up to the grid's largest factor" if edge is None or not np.isfinite(edge) else f"x{edge:.3g}"
    )
    std = obs["estimate_std"]
    return [
        "",
        f"## {name.capitalize()} variant (law_variant {VESSEL.index(name) + 2})",
        "",
        f"1. Level set: dE/dt along the guidance on the curve = {level['symbolic_residual']} (symbolic); "
        f"on the curve up to {level['max_abs_residual_on_curve_ppb_per_s']:.3g} ppb/s, a steady distance "
        f"of {level['max_steady_distance_m']:.3g} m: {verdict[level['passed']]}",
        "2. Ideal loop x_dot = V(x): normal mode up to "
        f"{closed['worst_normal_rate_per_s']:.3g} 1/s along the "
        f"curve (|v_d|/lookahead = {-closed['predicted_rate_per_s']:.3g}); tangential free: "
        f"{verdict[closed['passed']]}",
        f"3. Sampled at {sampled['control_period_s']} s: multiplier "
        f"{sampled['spectral_radius_at_control_period']:.4f}, "
        f"stable up to {sampled['max_stable_period_s']:.3g} s (x{sampled['margin']:.3g}): "
        f"{verdict[sampled['passed']]}",
        f"4. Field filter over {obs['window_s']} s of the patrol: rank {obs['rank']} of "
        f"{obs['unknowns']}; determined: "
        + ", ".join(f"{k} {'yes' if v else 'NO'}" for k, v in obs["observable"].items())
        + f"; with {obs['noise_std_ppb']} ppb per reading: c {std['c_ppb']:.3g} ppb, gradient "
        f"{std['grad_ppb_per_m']:.3g} ppb/m ({std['direction_rad']:.3g} rad of direction), Laplacian "
        f"{std['lap_ppb_per_m2']:.3g} ppb/m2, course command {obs['course_noise_rad_per_s']:.3g} rad/s: "
        f"{verdict[obs['passed']]}",
        f"5. Patrol with the vessel's equations (lap {vessel['lap_s']:.3g} s, "
        f"{vessel['patrol_speed_m_s']:.3g} m/s, "
        f"{vessel['patrol_distance_mean_m']:.3g} m mean / "
        f"{vessel['patrol_distance_max_m']:.3g} m max from the "
        f"curve): largest judged Floquet multiplier {vessel['spectral_radius_per_lap']:.3g} per lap "
        + (
            "(neutral: a direction the patrol's readings do not correct) "
            if abs(vessel["spectral_radius_per_lap"] - 1) <= NEUTRAL
            else ""
        )
        + f"(slowest rate {vessel['slowest_rate_per_s']:.3g} 1/s); under the scenario's conditions "
        f"({len(vessel['weave_scan']['seeds'])} noise seeds) the yaw-rate oscillation at the configured "
        f"gains is {_at_one(vessel):.3g} rad/s (weave beyond {vessel['weave_tolerance_rad_s']} rad/s); "
        f"the gains' factor up to {edge_text} does not weave"
        + (
            f"; the patrol does not close: its last two laps' ends differ by up to "
            f"{vessel['patrol_lap_change']:.3g} (m, rad or m/s; the multipliers are of a lap that "
            "does not repeat)"
            if not vessel["patrol_closes"]
            else ""
        )
        + (
            f"; the noise-free patrol isolates fluorometer(s) {vessel['patrol_isolated']} (false isolations)"
            if vessel.get("patrol_isolated")
            else ""
        )
        + f": {verdict[vessel['passed']]}",
        f"6. Convergence (ISS bound, plumecosim/verify/iss.py): {conv['inequality']}, V = "
        f"{conv['speed_V_m_s']:.3g} m/s, D = {conv['lookahead_D_m']:.3g} m; eta_bar = "
        f"{conv['eta_bar_m_s']:.3g} m/s ("
        + ", ".join(f"{k} {v:.3g}" for k, v in conv["eta_bar_terms"].items())
        + f") gives |e| <= {conv['ultimate_bound_m']:.3g} m at {conv['rate_per_s']:.3g} 1/s (lock "
        f"{conv['lock_distance_m']} m needs eta_bar <= {conv['eta_bar_for_lock_m_s']:.3g} m/s); "
        "assumptions: " + "; ".join(conv["assumptions"]) + ": "
        f"{verdict[conv['passed']]}",
        f"7. Region of attraction: {roa['converged']} of {roa['starts']} starts within "
        f"{roa['inside']['distance_m']} m of the curve, any heading, "
        f"{roa['inside']['speed_m_s']} m/s converge "
        f"to within {roa['tolerance_m']} m in {roa['seconds']:.3g} s (worst "
        f"{roa['worst_final_distance_m']:.3g} m): "
        f"{verdict[roa['passed']]}",
        *_integrity_markdown(results.get("integrity"), verdict),
    ]


def _integrity_markdown(check: dict[str, Any] | None, verdict: dict[bool, str]) -> list[str]:
    """Check 8's line and its failures (the integrity variant's; none for the robust variant)."""
    if check is None:
        return []
    worst = check["worst_isolation_s"]
    lines = [
        f"8. Sensor integrity: {len(check['rows'])} copies, each fluorometer failing "
        f"({', '.join(check['faults'])}) at {check['fault_time_s']:.3g} s and none failing; abrupt "
        f"faults isolated within {'never' if worst is None or not np.isfinite(worst) else f'{worst:.3g} s'} "
        f"(at most {check['isolate_within_s']:.3g} s), {check['false_isolations']} false isolations, "
        f"{check['dishonest_track_samples']} samples of track farther than {check['distance_band_m']:.3g} m, "
        f"the farthest on the curve {check['worst_distance_m']:.3g} m: {verdict[check['passed']]}",
    ]
    for row in check["failures"]:
        lines.append(
            f"   - {row['fault']} on fluorometer {row['channel']} (seed {row['seed']}): isolated after "
            f"{row['isolated_after_s']} s, wrong isolation {row['wrong_isolation']}, dishonest samples "
            f"{row['dishonest_track_samples']}, distance {row['distance_max_m']:.3g} m"
        )
    return lines


def _at_one(vessel: dict[str, Any]) -> float:
    scan = vessel["weave_scan"]
    return scan["mean_yaw_rate_oscillation_rad_s"][scan["gain_factor"].index(1.0)]


def jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    return value
