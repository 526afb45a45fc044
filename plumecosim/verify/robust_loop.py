"""The vessel-aware variants' loop with the vessel (robust, and integrity with its own state): the
steady patrol, Floquet multipliers and region of attraction, from the same casadi expressions the
FMUs are generated from.

One controller period (:func:`robust_loop_functions`): :func:`plumecosim.physics.robust.robust_tick`
on the readings held in the state, its propeller commands held while the vessel takes the USV FMU's
RK4 steps (:func:`plumecosim.physics.usv.usv_step`), then the readings move towards the field at the
sensors' new positions through the fluorometers' first-order lag (the Sensor FMU's). The field is an
exact plume (:mod:`plumecosim.physics.plume_exact`) frozen at the config's time, sampled numerically;
its gradient closes the Jacobian by the chain rule.

State ``s``: the vessel's ``[x, y, psi, u, v, r, n_port, n_stbd]``
(:data:`plumecosim.physics.usv.STATE_NAMES`),
the four readings, then the controller's state vector (:data:`plumecosim.physics.robust.STATE`) and,
for the integrity variant (:func:`plumecosim.physics.robust.integrity_tick`), its own
(:data:`plumecosim.physics.robust.INTEGRITY`): :class:`Layout`.

* :meth:`RobustLoop.patrol` -- the steady patrol: the loop run from a point on the curve until one lap
  repeats the last; :meth:`RobustLoop.floquet` the monodromy matrix of that lap (the product of the
  period maps' Jacobians) and its multipliers. On a closed curve the patrol is a periodic orbit: one
  multiplier is 1 (the phase along the curve, free by design), the estimator's unobservable
  directions (if any) are 1 too; every other multiplier inside the unit circle means the orbit
  attracts every nearby state.
* :meth:`RobustLoop.run` -- the nonlinear loop from any state (the region of attraction samples it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from plumecosim.physics import controller as law
from plumecosim.physics import robust, usv
from plumecosim.verify.compiled import compiled
from plumecosim.verify.config import VerifyConfig, parameter
from plumecosim.verify.loops import discrete_verdict

N_VESSEL, N_READINGS = len(usv.STATE_NAMES), 4
CONTROLLER = slice(N_VESSEL + N_READINGS, N_VESSEL + N_READINGS + robust.STATE_SIZE)
READINGS = slice(N_VESSEL, N_VESSEL + N_READINGS)
#: The integrity variant's own state (:data:`plumecosim.physics.robust.INTEGRITY`) after the controller's.
INTEGRITY = slice(CONTROLLER.stop, CONTROLLER.stop + robust.INTEGRITY_SIZE)
#: States held by design in tracking (the search circle, the mode and its timers; the integrity
#: variant's isolation, its candidates and timers, the noise estimate at its floor, the headroom at
#: zero in a noise-free patrol, and its calibration turn's phase, timers, sums and measured contrast,
#: which change only in the turn), the identified shaft lag (the estimate of a constant: neutral
#: where the patrol does not excite the shafts) and the port-starboard contrast with its covariances
#: (:func:`plumecosim.physics.robust.side_contrast_labels`: a steady patrol cannot tell it from the
#: gradient across the track, so it is neutral there): not judged.
HELD: tuple[str, ...] = (
    "started",
    "mode",
    "timer",
    "arc_time",
    "circle",
    "shaft_gain",
    "shaft_information",
    "isolated",
    "candidate",
    "candidate_time",
    "recover_time",
    "honest_time",
    "noise",
    "headroom",
    "calibration_phase",
    "calibration_time",
    "calibration_turned",
    "calibration_sums",
    "calibration_contrast",
)


@dataclass(frozen=True)
class Layout:
    """The loop's state for a variant: the vessel, the four readings, the controller's state
    (:data:`plumecosim.physics.robust.STATE`) and, for the integrity variant, its own
    (:data:`plumecosim.physics.robust.INTEGRITY`)."""

    integrity: bool

    @property
    def size(self) -> int:
        return (INTEGRITY if self.integrity else CONTROLLER).stop

    @property
    def labels(self) -> tuple[str, ...]:
        """Names of the state's entries, for the modes' participation."""
        parts = [robust.STATE] + ([robust.INTEGRITY] if self.integrity else [])
        return (
            *usv.STATE_NAMES,
            *(f"reading {i}" for i in range(1, 5)),
            *(f"{name}[{i}]" for part in parts for name, s in part.items() for i in range(s.stop - s.start)),
        )

    @property
    def kept(self) -> tuple[int, ...]:
        """The states the linearisation keeps: all but the field filters' covariances. A covariance
        follows the vessel's motion (a Riccati recursion driven by where the sensors are, contracting)
        and acts on the rest only through the gain times the innovation, which is zero on a field the
        filter's quadratic fits; leaving it out makes each Jacobian ten times cheaper (its effect:
        ``tests/test_robust_loop.py``)."""
        dropped = set(
            range(
                CONTROLLER.start + robust.STATE["covariance"].start,
                CONTROLLER.start + robust.STATE["covariance"].stop,
            )
        )
        if self.integrity:
            bank = robust.INTEGRITY["bank_covariance"]
            dropped |= set(range(INTEGRITY.start + bank.start, INTEGRITY.start + bank.stop))
        return tuple(i for i in range(self.size) if i not in dropped)


@lru_cache(maxsize=8)
def robust_loop_functions(
    offset_x: tuple[float, ...], offset_y: tuple[float, ...], substeps: int, integrity: bool = False
) -> dict[str, ca.Function]:
    """casadi functions of one controller period of the robust loop with the vessel (with
    ``integrity``, of the integrity variant's: :func:`plumecosim.physics.robust.integrity_tick`).

    ``step(s, current[2], p, q) -> (core_next, mode)``: every state but the readings after one period
    (the readings are left as they were: :meth:`RobustLoop.step` moves them with the field);
    ``step_jac`` its Jacobian in ``s``; ``sensors(s) -> (xy[8], dxy[8 x N])`` the sensors' world
    positions (x then y) and their Jacobian.
    """
    layout = Layout(integrity)
    s = ca.SX.sym("s", layout.size)
    current, p = ca.SX.sym("current", 2), ca.SX.sym("p", len(law.PARAMETER_NAMES))
    q = ca.SX.sym("q", len(usv.PARAMETER_NAMES))
    par = law.unpack(p)
    vessel, readings, state = s[0:N_VESSEL], s[READINGS], s[CONTROLLER]
    ox, oy = ca.DM(offset_x), ca.DM(offset_y)

    def sensors(x: ca.SX) -> ca.SX:
        sx, sy, _, _ = usv.usv_outputs()(x, q, ox, oy)
        return ca.vertcat(sx, sy)

    xy = sensors(vessel)
    tick = robust.integrity_tick() if integrity else robust.robust_tick()
    own = [s[INTEGRITY]] if integrity else []
    out = tick(readings, xy[0:4], xy[4:8], vessel[0:3], vessel[3:6], vessel[6:8], current, state, *own, p)
    inputs, h, stepper = ca.vertcat(out[0], out[1], current), par["control_period"] / substeps, usv.usv_step()
    for _ in range(substeps):
        vessel = stepper(vessel, inputs, q, h)
    core = ca.vertcat(vessel, readings, out[11], *out[12:13] if integrity else [])
    args, names = [s, current, p, q], ["s", "current", "p", "q"]
    kept = list(layout.kept)
    return {  # the step compiled (the patrol takes thousands); its Jacobian, a few hundred, is not
        "step": compiled(ca.Function("robust_step", args, [core, out[9]], names, ["core_next", "mode"])),
        "step_jac": ca.Function("robust_step_jac", args, [ca.jacobian(core[kept], s[kept])], names, ["ds"]),
        "sensors": compiled(
            ca.Function("robust_sensors", [s, q], [xy, ca.jacobian(xy, s)], ["s", "q"], ["xy", "dxy"])
        ),
    }


@dataclass
class Patrol:
    """The steady patrol found by :meth:`RobustLoop.patrol`: the states of one lap (ticks ``(n, N)``,
    the first repeated at the end), the lap's duration, whether it converged and the largest change
    between the last two laps (state at the same phase, m for positions)."""

    states: np.ndarray
    lap_time: float
    converged: bool
    lap_change: float


class RobustLoop:
    """The robust variant's sampled loop with the vessel on an exact plume frozen at ``config.time``.

    ``vessel`` holds USV parameters by name (the missing ones take :func:`usv.default_parameters`):
    the vessel the loop drives; the controller designs on its own ``design_*`` parameters.
    """

    def __init__(self, config: VerifyConfig, plume, vessel: dict[str, float] | None = None) -> None:
        self.config, self.plume = config, plume
        self.variant = config.vessel_variant or 2
        self.layout = Layout(self.variant == 3)
        self.p = config.parameters(self.variant)
        self.q = usv.parameter_vector(usv.default_parameters() | dict(vessel or {}))
        self.current = np.asarray(plume.current, float)
        self.time = config.time
        self.period = parameter(self.p, "control_period")
        self.decay = (
            math.exp(-self.period / config.sensor_response_time) if config.sensor_response_time > 0 else 0.0
        )
        substeps = usv.substep_count(self.period, 0.01)
        self.functions = robust_loop_functions(
            config.sensor_offset_x, config.sensor_offset_y, substeps, self.layout.integrity
        )

    # --- one period -------------------------------------------------------------------------------
    def field(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The true concentrations at the sensors of state ``s`` (4,) and their Jacobian in ``s``."""
        xy, dxy = (np.asarray(m) for m in self.functions["sensors"](s, self.q))
        c, grad, _ = self.plume.sample(xy[:4, 0], xy[4:, 0], self.time)
        return c, grad[:, 0:1] * dxy[:4] + grad[:, 1:2] * dxy[4:]

    def step(self, s: np.ndarray) -> tuple[np.ndarray, int]:
        """One controller period from ``s``; also the tick's mode."""
        core, mode = self.functions["step"](s, self.current, self.p, self.q)
        nxt = np.asarray(core).ravel()
        c, _ = self.field(nxt)
        nxt[READINGS] = c + (s[READINGS] - c) * self.decay
        return nxt, int(round(float(mode)))

    def step_jacobian(self, s: np.ndarray) -> np.ndarray:
        """The Jacobian of :meth:`step` in the kept states (:attr:`Layout.kept`): casadi's, the readings'
        through the field's gradient."""
        jac = np.asarray(self.functions["step_jac"](s, self.current, self.p, self.q))
        core = np.asarray(self.functions["step"](s, self.current, self.p, self.q)[0]).ravel()
        _, dfield = self.field(core)
        dfield = dfield[:, list(self.layout.kept)]
        rows = slice(N_VESSEL, N_VESSEL + N_READINGS)  # the readings come right after the vessel in kept
        jac[rows] = (1 - self.decay) * dfield @ jac
        jac[rows, rows] += self.decay * np.eye(N_READINGS)
        return jac

    # --- states -----------------------------------------------------------------------------------
    def initial_state(self, x: float, y: float, psi: float, speed: float) -> np.ndarray:
        """The vessel at ``(x, y)`` heading ``psi`` at surge ``speed``, shafts at rest, readings at the
        field's values, the controller not started (its first tick starts it)."""
        s = np.zeros(self.layout.size)
        s[0:4] = x, y, psi, speed
        s[READINGS] = self.field(s)[0]
        return s

    def run(self, s: np.ndarray, seconds: float) -> tuple[np.ndarray, np.ndarray]:
        """The loop for ``seconds`` from ``s``: states ``(n + 1, N)`` and the modes of the n ticks."""
        n = int(round(seconds / self.period))
        states, modes = np.empty((n + 1, self.layout.size)), np.empty(n, int)
        states[0] = s
        for k in range(n):
            states[k + 1], modes[k] = self.step(states[k])
        return states, modes

    def distance_to_curve(self, xy: np.ndarray) -> np.ndarray:
        """``|c - c0| / |grad c|`` at points ``(n, 2)``: the distance to the tracked curve to first order."""
        c, grad, _ = self.plume.sample(xy[:, 0], xy[:, 1], self.time)
        return np.abs(c - parameter(self.p, "c0")) / np.linalg.norm(grad, axis=-1)

    # --- the steady patrol --------------------------------------------------------------------------
    def patrol(self, start: np.ndarray | None = None, laps: int = 6, tolerance: float = 0.05) -> Patrol:
        """The steady patrol: run the loop from ``start`` (default: on one of the curve's level points,
        heading along the curve at the patrol speed), settle for 40 s, then cut laps where the vessel
        comes back nearest to where the lap began, after at least 80 % of the curve's length; stop when
        a lap's end differs from the previous lap's end by less than ``tolerance`` (m, rad, m/s, ...)
        or after ``laps`` laps (the sampled laps close to within a tick: the default tolerance allows
        that). The lap returned is the last, closed where it comes back nearest."""
        c0 = parameter(self.p, "c0")
        curve = self.plume.level_points(c0, 64, self.time)
        perimeter = float(np.sum(np.hypot(*(np.roll(curve, -1, axis=0) - curve).T)))
        if start is None:
            point = curve[48]
            _, grad, _ = self.plume.sample(point[0], point[1], self.time)
            tangent = math.atan2(-grad[0], grad[1])
            heading = tangent if parameter(self.p, "v_d") > 0 else tangent + math.pi
            start = self.initial_state(point[0], point[1], heading, abs(parameter(self.p, "v_d")))
        s = self.run(start.copy(), 40.0)[0][-1]  # settle first
        lap_states, previous_end, change = [s.copy()], None, math.inf
        travelled, closing, done = 0.0, math.inf, 0
        for _ in range(int(laps * 2 * perimeter / max(abs(parameter(self.p, "v_d")), 0.1) / self.period)):
            s, _ = self.step(s)
            travelled += math.hypot(s[0] - lap_states[-1][0], s[1] - lap_states[-1][1])
            lap_states.append(s.copy())
            if travelled < 0.8 * perimeter:
                continue
            gap = math.hypot(s[0] - lap_states[0][0], s[1] - lap_states[0][1])
            if gap < closing:
                closing = gap
                continue
            # the gap grows again: the previous state closed the lap
            lap = np.array(lap_states[:-1])
            done += 1
            if previous_end is not None:
                diff = lap[-1][:N_VESSEL] - previous_end[:N_VESSEL]
                diff[2] = math.remainder(diff[2], 2 * math.pi)
                change = float(np.max(np.abs(diff)))
                if change < tolerance or done >= laps:
                    return Patrol(lap, (len(lap) - 1) * self.period, change < tolerance, change)
            previous_end = lap[-1]
            lap_states, travelled, closing = (
                [lap[-1].copy(), s.copy()],
                math.hypot(s[0] - lap[-1][0], s[1] - lap[-1][1]),
                math.inf,
            )
        lap = np.array(lap_states)
        return Patrol(lap, (len(lap) - 1) * self.period, False, change)

    def floquet(self, patrol: Patrol) -> FloquetModes:
        """The monodromy matrix of one lap of ``patrol`` in the kept states (the period maps' Jacobians
        multiplied along it) and its multipliers, each named by the state that takes most part in it;
        the phase along the orbit (the multiplier nearest 1 whose mode moves the vessel) and the
        states held by design in tracking are marked as not judged."""
        kept = self.layout.kept
        monodromy = np.eye(len(kept))
        for s in patrol.states[:-1]:
            monodromy = self.step_jacobian(s) @ monodromy
        values, right = np.linalg.eig(monodromy)
        participation = np.abs(right * np.linalg.pinv(right).T)
        every = self.layout.labels
        labels = [every[i] for i in kept]
        side = robust.side_contrast_labels()
        held = np.array([label in side or any(label.startswith(h + "[") for h in HELD) for label in labels])
        position = np.array([label in ("x", "y", "psi") for label in labels])
        judged = participation[held].sum(axis=0) < 0.5 * participation.sum(axis=0)
        phase = int(
            np.argmin(
                np.where(judged & (participation[position].sum(axis=0) > 0.1), np.abs(values - 1), np.inf)
            )
        )
        judged[phase] = False
        names = [labels[int(np.argmax(participation[:, k]))] for k in range(len(values))]
        order = np.argsort(-np.abs(values))
        return FloquetModes(
            values[order],
            [names[k] for k in order],
            judged[order],
            patrol.lap_time,
            int(np.where(order == phase)[0][0]),
        )


@dataclass
class FloquetModes:
    """Multipliers of one lap (largest first), the state naming each, whether each is judged, the lap's
    duration and the index of the phase multiplier."""

    values: np.ndarray
    names: list[str]
    judged: np.ndarray
    lap_time: float
    phase: int

    @property
    def radius(self) -> float:
        """The largest judged ``|mu|`` per lap."""
        return float(np.max(np.abs(self.values[self.judged])))

    @property
    def rate(self) -> float:
        """``ln(radius)/lap_time`` (1/s): the slowest judged mode's decay rate (negative: stable)."""
        return math.log(max(self.radius, 1e-300)) / self.lap_time

    def rows(self, count: int = 8) -> list[dict]:
        """The ``count`` largest multipliers as rows for the report."""
        return [
            {
                "mode": name,
                "abs": float(abs(value)),
                "arg": float(np.angle(value)),
                "verdict": ("phase (not judged)" if k == self.phase else "held (not judged)")
                if not self.judged[k]
                else discrete_verdict(value),
            }
            for k, (value, name) in enumerate(zip(self.values[:count], self.names[:count], strict=True))
        ]
