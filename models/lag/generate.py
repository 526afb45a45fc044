"""casadi source of the Lag model: the exact zero-order-hold step of dx/dt = (u - x)/T."""

import casadi as ca

from plumecosim.toolchain.build import generate_casadi_c


def lag_step() -> ca.Function:
    x, u, h, T = ca.SX.sym("x"), ca.SX.sym("u"), ca.SX.sym("h"), ca.SX.sym("T")
    x_next = u + (x - u) * ca.exp(-h / T)
    return ca.Function("lag_step", [x, u, h, T], [x_next], ["x", "u", "h", "T"], ["x_next"])


def generate(out_dir):
    return [generate_casadi_c([lag_step()], "lag_casadi.c", out_dir), out_dir / "lag_casadi.h"]
