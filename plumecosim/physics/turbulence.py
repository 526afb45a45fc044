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
