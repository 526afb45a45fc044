"""The Plume FMU's kinematic-simulation turbulence (``models/plume/plume.c``, ``turbulence``) in
numpy: the same modes from the same splitmix64 draws, so that tests and scripts can sample the field
the FMU advects and compare its statistics with the theory (Fung, Hunt et al., J. Fluid Mech. 236,
1992; ``models/plume/readme.md``, "Turbulent patchiness").

A stream function of ``N`` Fourier modes, ``psi = sum_n A_n cos(k_n . (x - D t) + omega_n t +
phi_n)``, ``u = dpsi/dy``, ``v = -dpsi/dx`` (divergence-free), wavenumbers ``k_n = k_min
(k_max/k_min)^((n + 1/2)/N)``, mode energies ``A_n^2 k_n^2 / 4 = E(k_n) dk_n`` with ``E(k) = C
k^(-5/3)`` and ``dk_n = k_n ln(k_max/k_min)/N``, ``C`` such that the energies sum to ``rms^2`` (the
mean square of each velocity component), ``omega_n = lambda sqrt(k_n^3 E(k_n))``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_MASK = (1 << 64) - 1


def splitmix64(state: int) -> tuple[int, int]:
    """One splitmix64 draw: ``(new_state, value)`` (the FMU's generator)."""
    state = (state + 0x9E3779B97F4A7C15) & _MASK
    z = state
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return state, z ^ (z >> 31)


@dataclass(frozen=True)
class KinematicField:
    """The modes of the Plume FMU's turbulence for its parameters: ``kx, ky, amp, phase, rate``
    (``rate = omega - k . D``), arrays over the modes."""

    kx: np.ndarray
    ky: np.ndarray
    amp: np.ndarray
    phase: np.ndarray
    rate: np.ndarray
    k_min: float
    k_max: float

    @classmethod
    def from_parameters(
        cls,
        *,
        rms: float = 0.03,
        outer_scale: float = 30.0,
        inner_scale: float = 2.0,
        modes: int = 64,
        unsteadiness: float = 0.5,
        drift: tuple[float, float] = (0.0, 0.0),
        seed: int = 1,
        periodic_box: tuple[float, float] | None = None,
    ) -> KinematicField:
        """The FMU's modes (``periodic_box = (x_max - x_min, y_max - y_min)`` for ``boundary`` 2:
        wavevectors on the box's harmonics, distinct)."""
        k_min, k_max = 2 * math.pi / outer_scale, 2 * math.pi / inner_scale
        span = math.log(k_max / k_min)
        ks = [k_min * math.exp(span * (q + 0.5) / modes) for q in range(modes)]
        total = sum(math.pow(k, -5.0 / 3.0) * k * span / modes for k in ks)
        scale = rms * rms / total
        state = seed
        kx, ky, amp, phase, rate = [], [], [], [], []
        for k in ks:
            energy = scale * math.pow(k, -5.0 / 3.0) * k * span / modes
            for _ in range(1000):
                state, draw = splitmix64(state)
                angle = 2 * math.pi * ((draw >> 11) * 2.0**-53)
                x, y = k * math.cos(angle), k * math.sin(angle)
                if periodic_box is None:
                    break
                lx, ly = periodic_box
                x = 2 * math.pi * _round_half_away(x * lx / (2 * math.pi)) / lx
                y = 2 * math.pi * _round_half_away(y * ly / (2 * math.pi)) / ly
                taken = (x == 0 and y == 0) or any(
                    (a == x and b == y) or (a == -x and b == -y) for a, b in zip(kx, ky, strict=True)
                )
                if not taken:
                    break
            else:
                raise ValueError(
                    f"turbulence_modes = {modes}: the periodic box has too few distinct harmonics between "
                    "turbulence_outer_scale and turbulence_inner_scale; expected fewer modes or a wider band"
                )
            kq = math.hypot(x, y)
            state, draw = splitmix64(state)
            kx.append(x)
            ky.append(y)
            amp.append(2 * math.sqrt(energy) / kq)
            phase.append(2 * math.pi * ((draw >> 11) * 2.0**-53))
            omega = unsteadiness * math.sqrt(kq**3 * scale * math.pow(kq, -5.0 / 3.0))
            rate.append(omega - x * drift[0] - y * drift[1])
        return cls(*(np.array(a) for a in (kx, ky, amp, phase, rate)), k_min=k_min, k_max=k_max)

    def velocity(self, x, y, t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """``(u, v)`` at the points ``(x, y)`` (arrays of one shape) and time ``t``."""
        x, y = np.asarray(x, float), np.asarray(y, float)
        theta = self.kx * x[..., None] + self.ky * y[..., None] + self.phase + self.rate * t
        s = self.amp * np.sin(theta)
        return -(s * self.ky).sum(-1), (s * self.kx).sum(-1)

    def stream_function(self, x, y, t: float = 0.0) -> np.ndarray:
        """``psi`` at the points ``(x, y)`` and time ``t``."""
        x, y = np.asarray(x, float), np.asarray(y, float)
        theta = self.kx * x[..., None] + self.ky * y[..., None] + self.phase + self.rate * t
        return (self.amp * np.cos(theta)).sum(-1)

    def spectrum(self) -> tuple[np.ndarray, np.ndarray]:
        """The modes' ``|k|`` and energies ``A^2 |k|^2 / 4`` (their sum is ``rms^2``)."""
        k = np.hypot(self.kx, self.ky)
        return k, self.amp**2 * k**2 / 4


def _round_half_away(value: float) -> float:
    """C's ``round``: halves away from zero."""
    return math.copysign(math.floor(abs(value) + 0.5), value)


# ----------------------------------------------------------------- statistics of the field ----


def sampled_field(seed: int = 1, side: float = 120.0, n: int = 256, **parameters):
    """``(field, u, v)``: the modes of a periodic box of the given side (the FMU's for ``boundary`` 2)
    and their velocity on an ``n`` x ``n`` grid over it at t = 0."""
    field = KinematicField.from_parameters(seed=seed, periodic_box=(side, side), **parameters)
    axis = np.arange(n) * side / n
    x, y = np.meshgrid(axis, axis)
    u, v = field.velocity(x, y, 0.0)
    return field, u, v


def spectrum_slope(u: np.ndarray, v: np.ndarray, side: float, k_min: float, k_max: float, bins: int = 8):
    """``(slope, centres, E)``: the kinetic energy of the grid's Fourier coefficients in ``bins``
    logarithmic shells from ``k_min`` to ``k_max``, divided by the shells' widths (``E``), and the
    slope of a least-squares line of ``log E`` against ``log k`` (the shells' geometric centres)."""
    n = u.shape[0]
    energy = 0.5 * (np.abs(np.fft.fft2(u)) ** 2 + np.abs(np.fft.fft2(v)) ** 2) / n**4
    k1 = 2 * np.pi * np.fft.fftfreq(n, side / n)
    k = np.hypot(*np.meshgrid(k1, k1))
    edges = np.geomspace(k_min, k_max * 1.0001, bins + 1)
    shells = np.array(
        [energy[(k >= a) & (k < b)].sum() / (b - a) for a, b in zip(edges[:-1], edges[1:], strict=True)]
    )
    centres = np.sqrt(edges[:-1] * edges[1:])
    return float(np.polyfit(np.log(centres), np.log(shells), 1)[0]), centres, shells


def pair_separations(seed: int, pairs: int = 400, step: float = 2.0, stop: float = 300.0, rms: float = 0.1):
    """``(times, <D^2>)``: the mean square separation of particle pairs 0.5 m apart at random places
    (in a 400 m square) and directions, carried by the field of the default modes (with ``rms``) in
    RK4 steps."""
    field = KinematicField.from_parameters(seed=seed, rms=rms)
    rng = np.random.default_rng(seed)
    start = rng.uniform(-200.0, 200.0, (pairs, 2))
    angle = rng.uniform(0.0, 2 * np.pi, pairs)
    points = np.concatenate([start, start + 0.5 * np.c_[np.cos(angle), np.sin(angle)]])

    def velocity(p, t):
        return np.stack(field.velocity(p[:, 0], p[:, 1], t), 1)

    square = [0.25]
    for n in range(round(stop / step)):
        t = n * step
        k1 = velocity(points, t)
        k2 = velocity(points + step / 2 * k1, t + step / 2)
        k3 = velocity(points + step / 2 * k2, t + step / 2)
        k4 = velocity(points + step * k3, t + step)
        points = points + step / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        square.append(np.mean(np.sum((points[:pairs] - points[pairs:]) ** 2, 1)))
    return np.arange(len(square)) * step, np.array(square)


def pair_exponent(seeds=(1, 2, 3), smallest: float = 3.0, largest: float = 15.0) -> float:
    """The exponent p of the pairs' relative diffusivity ``K = (1/4) d<D^2>/dt`` against their size
    ``sqrt(<D^2>)`` (least squares in logarithms between ``smallest`` and ``largest``, m) on the
    seeds' mean of :func:`pair_separations`."""
    runs = [pair_separations(seed) for seed in seeds]
    t, square = runs[0][0], np.mean([r[1] for r in runs], axis=0)
    size, diffusivity = np.sqrt(square), np.gradient(square, t) / 4
    keep = (size >= smallest) & (size <= largest)
    return float(np.polyfit(np.log(size[keep]), np.log(diffusivity[keep]), 1)[0])
