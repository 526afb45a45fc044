"""The exact plume solutions every model check uses: a steady point source and a Gaussian puff.

Both solve the Plume FMU's PDE ``c_t + v.grad c = k lap c`` in a uniform current on an unbounded
plane; each gives ``c``, its gradient and Hessian (:meth:`sample`), ``c`` alone
(:meth:`concentration`), ``c_t`` and points of a level curve. The Plume FMU's tests and benches
and verify's checks use these, and nothing else.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from scipy import optimize, special


@dataclass(frozen=True)
class SteadySource:
    """Steady continuous point source in a uniform current, ``c = q/(2 pi k) exp(a.d) K0(|a| r)``.

    ``a = v/(2k)``, ``d = x - x_s``, ``r = |d|``; ``q`` in ppb.m2/s (depth-integrated rate per metre of
    depth), ``k`` in m2/s, ``current`` in m/s (ENU). Solves ``v.grad c = k lap c`` for ``r > 0``.
    """

    q: float
    k: float
    current: tuple[float, float]
    x_s: float = 0.0
    y_s: float = 0.0

    def sample(
        self, x: np.ndarray, y: np.ndarray, t: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(c, grad[..., 2], hessian[..., 2, 2])`` at points ``(x, y)``; ``t`` is ignored."""
        a = np.asarray(self.current, float) / (2 * self.k)
        kappa = float(np.hypot(*a))
        d = np.stack([np.asarray(x, float) - self.x_s, np.asarray(y, float) - self.y_s], axis=-1)
        r = np.linalg.norm(d, axis=-1)
        amp = self.q / (2 * math.pi * self.k) * np.exp(d @ a)
        if kappa == 0:
            raise ValueError("plume.current: a steady source needs a non-zero current (K0 of 0 diverges)")
        k0, k1 = special.k0(kappa * r), special.k1(kappa * r)
        f, f1 = k0, -kappa * k1
        f2 = kappa**2 * (k0 + k1 / (kappa * r))
        unit = d / r[..., None]
        grad_f = f1[..., None] * unit
        outer = unit[..., :, None] * unit[..., None, :]
        eye = np.eye(2)
        hess_f = f2[..., None, None] * outer + (f1 / r)[..., None, None] * (eye - outer)
        c = amp * f
        grad = amp[..., None] * (a * f[..., None] + grad_f)
        aa = np.outer(a, a)
        cross = a[:, None] * grad_f[..., None, :] + grad_f[..., :, None] * a[None, :]
        hess = amp[..., None, None] * (aa * f[..., None, None] + cross + hess_f)
        return c, grad, hess

    def concentration(self, x: np.ndarray, y: np.ndarray, t: float = 0.0) -> np.ndarray:
        """``c`` at points ``(x, y)`` (ppb); not defined at the source itself."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.sample(x, y, t)[0]

    def time_derivative(self, x: np.ndarray, y: np.ndarray, t: float = 0.0) -> np.ndarray:
        """``c_t`` (zero: the field is steady)."""
        return np.zeros(np.shape(x))

    def level_points(self, c0: float, n: int, t: float = 0.0) -> np.ndarray:
        """``n`` points of the ``c0`` level curve, one per ray from the source, shape ``(n, 2)``."""
        return _level_points(lambda px, py: float(self.sample(px, py)[0]), (self.x_s, self.y_s), c0, n)


class _Transient:
    """What the transient exact plumes derive from their ``sample``: the value and, from the PDE
    (``c_t = k lap c - v.grad c``, which they solve away from the source), its rate."""

    def concentration(self, x: np.ndarray, y: np.ndarray, t: float) -> np.ndarray:
        """``c`` at points ``(x, y)`` and time ``t`` (ppb)."""
        return self.sample(x, y, t)[0]

    def current_at(self, t: float) -> np.ndarray:
        """The uniform current (m/s) at time ``t``."""
        return np.asarray(self.current, float)

    def time_derivative(self, x: np.ndarray, y: np.ndarray, t: float) -> np.ndarray:
        """``c_t = k lap c - v.grad c`` at points ``(x, y)`` and time ``t`` (ppb/s)."""
        _, grad, hess = self.sample(x, y, t)
        return self.k * np.trace(hess, axis1=-2, axis2=-1) - grad @ self.current_at(t)


@dataclass(frozen=True)
class GaussianPuff(_Transient):
    """Instantaneous release of ``mass`` (ppb.m2) at ``t_release`` in a uniform current.

    ``c = M/(4 pi k tau) exp(-|d - v tau|^2 / (4 k tau))``, ``tau = t - t_release``.
    """

    mass: float
    k: float
    current: tuple[float, float]
    x_s: float = 0.0
    y_s: float = 0.0
    t_release: float = 0.0

    def _parts(self, x: np.ndarray, y: np.ndarray, t: float) -> tuple[float, np.ndarray]:
        tau = t - self.t_release
        if tau <= 0:
            raise ValueError(f"plume: puff evaluated at t = {t} s, before its release at {self.t_release} s")
        v = np.asarray(self.current, float)
        w = np.stack(
            [np.asarray(x, float) - self.x_s - v[0] * tau, np.asarray(y, float) - self.y_s - v[1] * tau],
            axis=-1,
        )
        return tau, w

    def sample(self, x: np.ndarray, y: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(c, grad[..., 2], hessian[..., 2, 2])`` at points ``(x, y)`` and time ``t``."""
        tau, w = self._parts(x, y, t)
        s = 2 * self.k * tau
        c = self.mass / (4 * math.pi * self.k * tau) * np.exp(-np.sum(w**2, axis=-1) / (2 * s))
        grad = -c[..., None] * w / s
        hess = c[..., None, None] * (w[..., :, None] * w[..., None, :] / s**2 - np.eye(2) / s)
        return c, grad, hess

    def level_points(self, c0: float, n: int, t: float) -> np.ndarray:
        """``n`` points of the ``c0`` level circle at time ``t``, shape ``(n, 2)``."""
        tau = t - self.t_release
        peak = self.mass / (4 * math.pi * self.k * tau)
        if not 0 < c0 < peak:
            raise ValueError(
                f"plume: level c0 = {c0} ppb must be below the puff's peak {peak:.4g} ppb at t = {t} s"
            )
        radius = math.sqrt(4 * self.k * tau * math.log(peak / c0))
        centre = np.array([self.x_s, self.y_s]) + np.asarray(self.current, float) * tau
        theta = np.linspace(0, 2 * math.pi, n, endpoint=False)
        return centre + radius * np.stack([np.cos(theta), np.sin(theta)], axis=-1)


@dataclass(frozen=True)
class ContinuousSource(_Transient):
    """A point source releasing ``q`` (ppb.m2/s) since ``t_on`` in a uniform current: the puffs of every
    instant summed, ``c = int_0^tau q/(4 pi k s) exp(-|d - D(s)|^2 / (4 k s)) ds``, ``tau = t - t_on``,
    ``d = x - x_s``, ``D(s)`` how far the current carried the puff released ``s`` ago (``v s`` in a
    steady current). The Plume FMU's spun-up plume (``spinup_time`` = ``-t_on`` at ``t`` = 0) without
    boundaries or vessel mixing; it grows towards :class:`SteadySource`. ``turn_rate`` (rad/s) turns
    the current counter-clockwise at constant speed, ``current`` being its value at ``t_turn`` (the
    Plume FMU's ``current_turn_rate`` from its start time, spin-up included).

    The integral is taken over ``log s`` with ``nodes`` Gauss-Legendre points (relative error below
    1e-9 at the distances the checks use, tested against quadrature).
    """

    q: float
    k: float
    current: tuple[float, float]
    x_s: float = 0.0
    y_s: float = 0.0
    t_on: float = 0.0
    nodes: int = 400
    turn_rate: float = 0.0
    t_turn: float = 0.0

    def current_at(self, t: float) -> np.ndarray:
        """The current (m/s) at time ``t``: ``current`` turned by ``turn_rate (t - t_turn)``."""
        angle = self.turn_rate * (t - self.t_turn)
        u, v = self.current
        return np.array(
            [math.cos(angle) * u - math.sin(angle) * v, math.sin(angle) * u + math.cos(angle) * v]
        )

    def displacement(self, s: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        """How far (m, x and y) the current carried water between ``t - s`` and ``t``, for ages ``s``."""
        s = np.asarray(s, float)
        u, v = self.current
        if self.turn_rate == 0:
            return s * u, s * v
        w = self.turn_rate
        b = w * (t - self.t_turn)
        a = b - w * s
        along, across = (np.sin(b) - np.sin(a)) / w, (np.cos(a) - np.cos(b)) / w
        return along * u - across * v, across * u + along * v

    def _ages(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        tau = t - self.t_on
        if tau <= 0:
            raise ValueError(
                f"plume: continuous source evaluated at t = {t} s, before it starts at {self.t_on} s"
            )
        lo, hi = math.log(tau * 1e-9), math.log(tau)
        u, w = _gauss_legendre(self.nodes)
        log_s = 0.5 * (hi - lo) * u + 0.5 * (hi + lo)
        s = np.exp(log_s)
        return s, 0.5 * (hi - lo) * w * s  # ds = s d(log s)

    def sample(self, x: np.ndarray, y: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(c, grad[..., 2], hessian[..., 2, 2])`` at points ``(x, y)`` and time ``t``."""
        s, weight = self._ages(t)
        carried_x, carried_y = self.displacement(s, t)
        wx = (np.asarray(x, float) - self.x_s)[..., None] - carried_x  # (..., nodes)
        wy = (np.asarray(y, float) - self.y_s)[..., None] - carried_y
        two_ks = 2 * self.k * s
        mass = weight * self.q / (4 * math.pi * self.k * s) * np.exp(-(wx**2 + wy**2) / (2 * two_ks))
        per_a = mass / two_ks
        per_a2, diagonal = per_a / two_ks, per_a.sum(axis=-1)
        c = mass.sum(axis=-1)
        grad = -np.stack([(per_a * wx).sum(axis=-1), (per_a * wy).sum(axis=-1)], axis=-1)
        xx, xy = (per_a2 * wx * wx).sum(axis=-1) - diagonal, (per_a2 * wx * wy).sum(axis=-1)
        yy = (per_a2 * wy * wy).sum(axis=-1) - diagonal
        hess = np.stack([np.stack([xx, xy], axis=-1), np.stack([xy, yy], axis=-1)], axis=-2)
        return c, grad, hess

    def level_points(self, c0: float, n: int, t: float = 0.0) -> np.ndarray:
        """``n`` points of the ``c0`` level curve at time ``t``, one per ray from the source, shape
        ``(n, 2)``."""
        return _level_points(lambda px, py: float(self.concentration(px, py, t)), (self.x_s, self.y_s), c0, n)


@lru_cache(maxsize=8)
def _gauss_legendre(nodes: int) -> tuple[np.ndarray, np.ndarray]:
    return np.polynomial.legendre.leggauss(nodes)


def _level_points(value, source: tuple[float, float], c0: float, n: int) -> np.ndarray:
    """``n`` points where ``value(x, y) = c0``, one per ray from ``source`` (bisection in the radius)."""
    points = []
    for theta in np.linspace(0, 2 * math.pi, n, endpoint=False):
        direction = np.array([math.cos(theta), math.sin(theta)])

        def excess(r: float, direction: np.ndarray = direction) -> float:
            p = np.asarray(source) + r * direction
            return value(p[0], p[1]) - c0

        r_hi = 1.0
        while excess(r_hi) > 0:
            r_hi *= 2
            if r_hi > 1e6:
                raise ValueError(f"plume: level c0 = {c0} ppb not reached within 1e6 m of the source")
        if excess(1e-6) < 0:
            raise ValueError(f"plume: level c0 = {c0} ppb is above the field next to the source")
        r0 = optimize.brentq(excess, 1e-6, r_hi, xtol=1e-13, rtol=1e-14)
        points.append(np.asarray(source) + r0 * direction)
    return np.array(points)


def plume_from_dict(data: dict[str, Any]) -> SteadySource | GaussianPuff | ContinuousSource:
    """Build an exact plume from ``{"type": "steady_source"|"puff"|"continuous_source", ...}`` (keys as the
    class fields).

    Raises
    ------
    ValueError
        On an unknown type or key, naming it.
    """
    kinds = {"steady_source": SteadySource, "puff": GaussianPuff, "continuous_source": ContinuousSource}
    data = dict(data)
    kind = data.pop("type", None)
    if kind not in kinds:
        raise ValueError(f"plume.type '{kind}' is not one of {list(kinds)}")
    cls = kinds[kind]
    known = set(cls.__dataclass_fields__)
    unknown = set(data) - known
    if unknown:
        raise ValueError(f"plume: unknown key(s) {sorted(unknown)} for type '{kind}'; known: {sorted(known)}")
    if "current" in data:
        data["current"] = tuple(float(v) for v in data["current"])
    return cls(**data)
