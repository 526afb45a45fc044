"""Write the derived figures of models/usv/readme.md: what the vessel's equations give for its default
parameters (``plumecosim.physics.usv.default_parameters``), no run and no measurement.

    .venv/bin/python scripts/model_figures.py          # compute, rewrite the blocks
    .venv/bin/python scripts/model_figures.py --check  # compute, exit 1 if a block differs

The figures are computed (a root of the surge balance, a Newton solve of the casadi right-hand side
for the steady turn, the eigenvalues of its Jacobian): a committed figure may differ from a new
computation by one unit of its last printed digit (:func:`readme_block.last_digit`), and
``tests/test_readme_tables.py`` fails beyond it. Each block lies between its
``<!-- NAME:start ... -->`` and ``<!-- NAME:end -->`` markers (:data:`BLOCKS`).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import readme_block  # noqa: E402  (scripts/ is no package: the shared block code is found beside this file)

ROOT = Path(__file__).resolve().parent.parent
USV_README = ROOT / "models" / "usv" / "readme.md"
NOISE = readme_block.last_digit
#: the straight runs at which the sway-yaw eigenvalues are given, m/s
SPEEDS = (1.0, 2.0)


def _markers(name: str) -> tuple[str, str]:
    return (
        f"<!-- {name}:start (written by scripts/model_figures.py; do not edit) -->",
        f"<!-- {name}:end -->",
    )


def _footer() -> list[str]:
    return [
        "",
        "Written by `scripts/model_figures.py` from `usv.default_parameters()` and the casadi equations;",
        "`tests/test_readme_tables.py` fails when a figure here differs from them by more than one unit",
        "of its last digit.",
    ]


def _signed(value: float, digits: int) -> str:
    return f"{'−' if value < 0 else '+'}{abs(value):.{digits}f}"


def steady_turn(n_port: float, n_stbd: float, params: dict[str, float]) -> np.ndarray:
    """Steady (u, v, r) with the propellers held at (n_port, n_stbd), rev/s: a Newton solve of the
    casadi right-hand side (as ``tests/test_usv.py`` solves it)."""
    import casadi as ca

    from plumecosim.physics import usv

    w = ca.SX.sym("w", 3)
    state = ca.vertcat(0, 0, 0, w, n_port, n_stbd)
    residual = usv.usv_rhs()(state, ca.vertcat(n_port, n_stbd, 0, 0), usv.parameter_vector(params))[3:6]
    solver = ca.rootfinder("steady_turn", "newton", ca.Function("g", [w], [residual]))
    thrust = params["thrust_coeff_forward"] * max(n_port, n_stbd) ** 2
    return np.asarray(solver([usv.steady_surge_speed(thrust, params), 0.0, 0.1])).ravel()


def sway_yaw_eigenvalues(speed: float, params: dict[str, float], munk: bool) -> np.ndarray:
    """The eigenvalues of the sway-yaw block of the right-hand side's Jacobian on a straight run at
    ``speed`` (no current), 1/s; with ``munk`` the Munk moment ``(a_y - a_x) u_r v_r`` of ``C_A`` is
    added to the yaw equation, as the model leaves it out."""
    import casadi as ca

    from plumecosim.physics import usv

    state = ca.SX.sym("state", len(usv.STATE_NAMES))
    n = math.sqrt((params["damping_x_linear"] * speed + params["damping_x_quadratic"] * speed**2) / 2)
    n /= math.sqrt(params["thrust_coeff_forward"])
    rhs = usv.usv_rhs()(state, ca.vertcat(n, n, 0, 0), usv.parameter_vector(params))
    jacobian = ca.Function("j", [state], [ca.jacobian(rhs, state)])
    at = [0, 0, 0, speed, 0, 0, n, n]
    block = np.asarray(jacobian(at))[4:6, 4:6]
    if munk:
        yaw_inertia = params["inertia_z"] + params["added_inertia_z"]
        block[1, 0] -= (params["added_mass_y"] - params["added_mass_x"]) * speed / yaw_inertia
    return np.linalg.eigvals(block)


def figures() -> dict[str, float]:
    """The derived figures of the default vessel (SI units, shaft speeds in rev/s)."""
    from plumecosim.physics import usv

    p = usv.default_parameters()
    d1, d2 = p["damping_x_linear"], p["damping_x_quadratic"]
    reverse_thrust = p["thrust_coeff_reverse"] * p["n_max"] ** 2  # N, one propeller at -n_max
    nominal = math.sqrt((d1 + d2) / (2 * p["thrust_coeff_forward"]))  # 1 m/s: 2 k n^2 = d1 + d2
    u, v, r = steady_turn(0.0, p["n_max"], p)
    out = {
        "reverse_thrust_n": reverse_thrust,
        "reverse_speed_m_s": -usv.steady_surge_speed(2 * reverse_thrust, p),
        "nominal_n_rev_s": nominal,
        "nominal_n_fraction": nominal / p["n_max"],
        # d(u)/dt linearised at the top speed: (m + a_x) du = -(d1 + 2 d2 U) du
        "surge_time_constant_s": (p["mass_hull"] + p["mass_payload"] + p["added_mass_x"])
        / (d1 + 2 * d2 * usv.TOP_SPEED),
        "turn_rate_rad_s": float(r),
        "turn_radius_m": float(math.hypot(u, v) / r),
    }
    for speed in SPEEDS:
        for munk in (True, False):
            values = sway_yaw_eigenvalues(speed, p, munk)
            out[f"sway_yaw_{speed:g}_{'munk' if munk else 'model'}"] = float(values.real.max())
    return out


def derived_block(f: dict[str, float]) -> str:
    start, end = _markers("usv-derived")
    lines = [
        start,
        f"Derived figures: full reverse (both at `-n_max`, {f['reverse_thrust_n']:.1f} N each) gives "
        f"{_signed(f['reverse_speed_m_s'], 4)} m/s; 1 m/s (nominal)",
        f"needs `n` = {f['nominal_n_rev_s']:.2f} rev/s ({100 * f['nominal_n_fraction']:.0f} % of `n_max`); "
        f"the surge time constant at 2 m/s is {f['surge_time_constant_s']:.2f} s; the",
        "tightest steady turn with one propeller stopped and the other at `n_max` has "
        f"`r` = {f['turn_rate_rad_s']:.3f} rad/s,",
        f"radius {f['turn_radius_m']:.2f} m.",
        *_footer(),
        end,
    ]
    return "\n".join(lines)


def munk_block(f: dict[str, float]) -> str:
    start, end = _markers("usv-munk")
    speeds = " | ".join(f"{speed:g} m/s" for speed in SPEEDS)

    def row(label: str, kind: str) -> str:
        return (
            f"| {label} | "
            + " | ".join(f"{_signed(f[f'sway_yaw_{speed:g}_{kind}'], 3)} 1/s" for speed in SPEEDS)
            + " |"
        )

    lines = [
        start,
        f"| the linearised sway-yaw eigenvalue, the largest, on a straight run at | {speeds} |",
        "|---" * (len(SPEEDS) + 1) + "|",
        row("with the Munk moment: directionally unstable", "munk"),
        row("without it (the model)", "model"),
        *_footer(),
        end,
    ]
    return "\n".join(lines)


#: each block's name (its markers) and the function writing it from :func:`figures`
BLOCKS = {"usv-munk": munk_block, "usv-derived": derived_block}


def blocks(f: dict[str, float]) -> list[tuple[str, str, str]]:
    return [(*_markers(name), write(f)) for name, write in BLOCKS.items()]


def main(argv: list[str]) -> int:
    check = "--check" in argv
    new = blocks(figures())
    if not check and any(start not in USV_README.read_text() for start, _, _ in new):
        print("models/usv/readme.md lacks a block's markers: put them where it belongs", file=sys.stderr)
        return 2
    status = readme_block.write_or_check(USV_README, new, NOISE, check)
    if not check:
        print("\n\n".join(block for _, _, block in new))
    return status


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
