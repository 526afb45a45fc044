"""The robust variant's loop under the scenario's own conditions: what check 5's weave verdict, its
gains' edge and check 7 simulate (:mod:`plumecosim.verify.robust_checks`).

:class:`ScenarioLoop` steps many copies of the loop at once (a batch: starts, noise seeds, gain
factors), each copy the co-simulation's four parts as the scenario runs them, from the same equations:

* the master: the scenario's macro step, its scheme (Gauss--Seidel in the order usv, plume, sensor,
  controller, or Jacobi) and so its coupling delay: under Gauss--Seidel the vessel steps on the
  controller's outputs of the previous macro step, the controller ticks on its grid ``t0 + j T``
  with the inputs set before its step (``models/controller/controller.c``: a tick strictly inside a
  step uses the step's inputs; at a tick time the outputs are a preview of the coming tick);
* the vessel: :func:`plumecosim.physics.usv.usv_step`, the FMU's RK4 sub-steps per macro step;
* the plume: the exact continuous source (:mod:`plumecosim.physics.plume_exact`) in the scenario's
  current (turning if it turns), at the run's own
  time (it grows), sampled bilinearly between the centres of the scenario's cells as the Plume FMU
  samples (``plume.c``), its transport in the scenario's periods (the field moves on at the period
  whose middle a step reaches), and the vessel's stirring (``vessel_mixing``) as the field's linear
  response to the prop-wash diffusivity ``k_v = k_e exp(-r^2/R^2)``, ``k_e = vessel_mixing_k
  |thrust|/vessel_mixing_thrust``, of every past macro step: the source ``div(k_v grad c)`` carried by
  the current and spread by the plume's ``k`` (Gaussian ``k_v`` convolved with the heat kernel), with
  the exact field's gradient and Laplacian at the sensor (:func:`wash`);
* the sensors: the fluorometers' first-order lag advanced to each sample instant ``t0 + j Ts``, the
  FMU's own noise generator (:func:`plumecosim.physics.instruments.normal`, the same seed gives the
  same numbers as the run), the analog output, ADC code and each unit's calibration errors, the
  detection limit, samples held between instants; the current meter's noise and bias;
* the sensor faults: the scenario's ``[[events]]`` on the fluorometers' outputs (``sensor.c_meas``),
  with :class:`plumecosim.runtime.events.Rule`'s arithmetic, and any a check adds per copy;
* the controller: :func:`plumecosim.physics.robust.robust_tick`, or the integrity variant's
  :func:`plumecosim.physics.robust.integrity_tick` with its own state.

What it includes, and so what it leaves out, is declared in :data:`plumecosim.verify.coverage.MODELS`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from plumecosim.physics import controller as law
from plumecosim.physics import instruments, robust, usv
from plumecosim.physics.signals import yaw_rate_oscillation
from plumecosim.runtime.events import Event, Rule
from plumecosim.verify.compiled import compiled

#: Fluorometer channel streams of the Sensor FMU's generator (``plumecosim.physics.instruments.normal``).
_CURRENT_STREAMS = (80, 96)
#: s of past macro steps whose prop-wash still reaches the sensors: a step's response at the sensors
#: falls as ``R^2/S^2 exp(-U^2 tau^2 / S^2)``, ``S^2 = R^2 + 4 k tau``, as the vessel moves on at ``U``:
#: 5 s after it, at 1.4 m/s with k = 1.2 m2/s and R = 1 m, to 6e-3 of its value at the vessel.
WASH_MEMORY = 5.0
#: Threads the batch's controller ticks and vessel steps are evaluated on (casadi's map): one, as
#: the machines these run on are shared (two threads took 1.2x the CPU time of one, on a loaded host).
THREADS = 1


@dataclass(frozen=True)
class RunConditions:
    """How the scenario runs the loop (read by :func:`plumecosim.verify.config.config_from_system`).

    Times in s, noise in ppb, positions in m."""

    start: float = 0.0
    stop: float = 60.0
    transient: float = 20.0
    step: float = 0.05
    scheme: str = "gauss-seidel"
    order: tuple[str, ...] = ("usv", "plume", "sensor", "controller")
    pose: tuple[float, float, float, float] = (0.0, -12.0, math.pi / 2, 1.0)
    max_substep: float = 0.01
    noise_std: float = 0.0
    seed: int = 1
    sample_period: float = 0.1
    response_time: float = 0.1
    gain: tuple[int, ...] = (10, 10, 10, 10)
    blank_voltage: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    cal_scale_error: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    cal_offset_error: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    adc_bits: int = 16
    adc_range: float = 6.144
    detection_limit: float = 0.01
    current_noise_std: float = 0.0
    current_bias: tuple[float, float] = (0.0, 0.0)
    vessel_mixing: bool = False
    vessel_mixing_k: float = 2.0
    vessel_mixing_thrust: float = 50.0
    vessel_mixing_radius: float = 1.0
    dx: float = 0.25
    grid_origin: tuple[float, float] = (-40.0, -40.0)
    transport_period: float = 0.0
    #: the scenario's events on the fluorometers' outputs (``sensor.c_meas[j]``), as their tables
    faults: tuple = ()

    @classmethod
    def from_dict(cls, data: dict) -> RunConditions:
        known = set(cls.__dataclass_fields__)
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"verify.run: unknown key(s) {sorted(unknown)}; known: {sorted(known)}")
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        return cls(**values)


@lru_cache(maxsize=8)
def _functions(substeps: int, integrity: bool = False) -> dict[str, ca.Function]:
    """casadi functions of one macro step of the vessel (``substeps`` RK4 steps of ``h/substeps``) and
    of one controller tick (the integrity variant's with ``integrity``), each to be mapped over a
    batch."""
    state, inputs = ca.SX.sym("state", len(usv.STATE_NAMES)), ca.SX.sym("inputs", len(usv.INPUT_NAMES))
    q, h = ca.SX.sym("q", len(usv.PARAMETER_NAMES)), ca.SX.sym("h")
    stepper, x = usv.usv_step(), state
    for _ in range(substeps):
        x = stepper(x, inputs, q, h / substeps)
    vessel = ca.Function(f"vessel_macro_step_{substeps}", [state, inputs, q, h], [x])
    tick = robust.integrity_tick() if integrity else robust.robust_tick()
    symbols = [ca.SX.sym(tick.name_in(k), tick.sparsity_in(k)) for k in range(tick.n_in())]
    out = tick(*symbols)
    # the outputs the loop reads, in one column: n_port, n_stbd, mode, the isolated sensor (0: none),
    # state_next and the integrity variant's integrity_next
    isolated, own = (out[14], [out[12]]) if integrity else (ca.DM.zeros(1), [])
    packed = ca.Function(
        f"{tick.name()}_packed", symbols, [ca.vertcat(out[0], out[1], out[9], isolated, out[11], *own)]
    )
    return {"vessel": compiled(vessel), "tick": compiled(packed)}


def _channel(target: str) -> int:
    """The fluorometer (0-3) of an event's target ``sensor.c_meas[j]``."""
    name, _, index = target.partition("[")
    if name != "sensor.c_meas" or not index.rstrip("]").isdigit() or not 1 <= int(index.rstrip("]")) <= 4:
        raise ValueError(
            f"verify.run.faults: target {target!r}: expected sensor.c_meas[1] to sensor.c_meas[4]"
        )
    return int(index.rstrip("]")) - 1


class Wake:
    """The prop-wash of the last ``size`` macro steps of a batch of ``count`` copies: each step's
    middle time, the vessel's position, the strength ``k_e`` and ``extra``, the wash of the later
    steps at that position (``sum h k_e' exp(-|X' - X|^2/R^2)``, m2)."""

    def __init__(self, size: int, count: int, radius: float, step: float) -> None:
        self.times = np.zeros(size)
        self.centres = np.zeros((size, count, 2))
        self.strength = np.zeros((size, count))
        self.extra = np.zeros((size, count))
        self.count, self.radius, self.step = 0, radius, step

    def add(self, time: float, centre: np.ndarray, strength: np.ndarray) -> None:
        m = self.count
        if m:
            d2 = np.sum((self.centres[:m] - centre[None]) ** 2, axis=-1)
            self.extra[:m] += self.step * strength[None] * np.exp(-d2 / self.radius**2)
        if m == len(self.times):  # drop the oldest
            for a in (self.times, self.centres, self.strength, self.extra):
                a[:-1] = a[1:]
            m -= 1
        self.times[m], self.centres[m], self.strength[m], self.extra[m] = time, centre, strength, 0.0
        self.count = m + 1


@dataclass
class Trace:
    """A batch's run: times (n + 1,), vessel states (n + 1, B, 8), the propeller commands the vessel
    stepped on (n + 1, B, 2; the last repeated), the controller's mode after each macro step (n + 1, B)
    and the sensor it has isolated (n + 1, B; 0: none, and always for the robust variant)."""

    t: np.ndarray
    vessel: np.ndarray
    commands: np.ndarray
    modes: np.ndarray
    isolated: np.ndarray
    n_max: float = field(default=math.inf)

    def after(self, transient: float) -> np.ndarray:
        return self.t >= self.t[0] + transient

    def yaw_rate_oscillation(self, transient: float) -> np.ndarray:
        """Per copy, :func:`plumecosim.physics.signals.yaw_rate_oscillation` after ``transient`` (as the
        runs' metrics)."""
        r = self.vessel[:, :, usv.STATE_NAMES.index("r")]
        after = self.after(transient)
        return np.array(
            [
                yaw_rate_oscillation(self.t, r[:, b], after) if np.all(np.isfinite(r[:, b])) else math.inf
                for b in range(r.shape[1])
            ]
        )

    def saturation_fraction(self, transient: float) -> np.ndarray:
        """Per copy, the share of samples after ``transient`` with a propeller command at its limit."""
        at_limit = np.any(np.abs(self.commands) >= self.n_max * (1 - 1e-6), axis=2)
        return at_limit[self.after(transient)].mean(axis=0)


class ScenarioLoop:
    """The loop of ``config``'s vessel-aware variant (:class:`plumecosim.verify.config.VerifyConfig`;
    robust or integrity) under ``run`` (:class:`RunConditions`) on ``plume`` (an exact plume whose
    ``sample(x, y, t)`` takes the run's time), driving the vessel of USV parameters ``vessel``."""

    def __init__(self, config, plume, vessel: dict | None = None, run: RunConditions | None = None) -> None:
        self.config, self.plume = config, plume
        self.run = run or RunConditions()
        self.integrity = config.vessel_variant == 3
        self.p = config.parameters(config.vessel_variant or 2)
        self.vessel = usv.default_parameters() | dict(vessel or {})
        self.q = usv.parameter_vector(self.vessel)
        self.current = np.asarray(plume.current, float)
        h = self.run.step
        self.functions = _functions(usv.substep_count(h, self.run.max_substep), self.integrity)
        self.offsets = (np.asarray(config.sensor_offset_x), np.asarray(config.sensor_offset_y))
        self.period = float(self.p[law.PARAMETER_NAMES.index("control_period")])
        self.n_max = float(self.p[law.PARAMETER_NAMES.index("n_max")])
        self.scales = np.array([instruments.scale(int(g)) for g in self.run.gain])
        self.lsb = instruments.adc_lsb(int(self.run.adc_bits), float(self.run.adc_range))
        self._noise: dict[tuple[int, int], np.ndarray] = {}

    # --- the parts --------------------------------------------------------------------------------
    def sensors(self, vessel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World positions (B, 4) of the sensors of vessel states (B, 8)."""
        c, s = np.cos(vessel[:, 2:3]), np.sin(vessel[:, 2:3])
        ox, oy = self.offsets
        return vessel[:, 0:1] + c * ox - s * oy, vessel[:, 1:2] + s * ox + c * oy

    def thrust_total(self, vessel: np.ndarray) -> np.ndarray:
        """``|T_port| + |T_stbd|`` (N) of vessel states (B, 8): the USV FMU's ``thrust_total``."""
        n = vessel[:, 6:8]
        k = np.where(n > 0, self.vessel["thrust_coeff_forward"], self.vessel["thrust_coeff_reverse"])
        return np.sum(np.abs(k * n * np.abs(n)), axis=1)

    def current_at(self, t: float) -> np.ndarray:
        """The plume's uniform current at time ``t`` (it turns with ``turn_rate``)."""
        at = getattr(self.plume, "current_at", None)
        return np.asarray(at(t), float) if at is not None else self.current

    def carried(self, ages: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        """How far the current carried water between ``t - ages`` and ``t`` (m, x and y)."""
        displacement = getattr(self.plume, "displacement", None)
        if displacement is not None:
            return displacement(ages, t)
        return ages * self.current[0], ages * self.current[1]

    def field_time(self, t: float) -> float:
        """The time the Plume FMU's transported field stands at after the macro step ending at ``t``:
        the end of the last transport period whose middle a step has reached (every step without
        periods)."""
        period = self.run.transport_period
        if period <= 0:
            return t
        done = math.floor((t - self.run.start) / period + 0.5 + 1e-9)
        return self.run.start + min(done * period, t - self.run.start + 0.5 * period)

    def sample(self, x: np.ndarray, y: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The field, its gradient and Laplacian at points ``(x, y)`` as the Plume FMU gives them: the
        exact plume at :meth:`field_time`, interpolated bilinearly between the cells' centres (to second
        order: bilinear interpolation of a quadratic adds ``dx^2/2 [w_x (1 - w_x) c_xx + w_y (1 - w_y)
        c_yy]``, ``w`` the point's fractions of a cell from the centre below it)."""
        dx, (x0, y0) = self.run.dx, self.run.grid_origin
        fx, fy = (x - x0) / dx - 0.5, (y - y0) / dx - 0.5
        wx, wy = fx - np.floor(fx), fy - np.floor(fy)
        c, grad, hess = self.plume.sample(x, y, self.field_time(t))
        lap = hess[..., 0, 0] + hess[..., 1, 1]
        c = c + 0.5 * dx**2 * (wx * (1 - wx) * hess[..., 0, 0] + wy * (1 - wy) * hess[..., 1, 1])
        return c, grad, lap

    def wash(
        self, x: np.ndarray, y: np.ndarray, grad: np.ndarray, lap: np.ndarray, history: Wake, t: float
    ) -> np.ndarray:
        """The stirred part of the field at sensors ``(x, y)`` (B, 4) at time ``t``: the response of the
        plume to the prop-wash of each past macro step of ``history`` (:class:`Wake`), ``h k_e [grad c .
        grad A + lap c A]`` with ``A = R^2/S^2 exp(-|x - X_m - v tau|^2 / S^2)``: the Gaussian ``k_v``
        of step ``m`` (at ``X_m``, strength ``k_e``) spread over its age ``tau`` by the plume's ``k``
        and by the wash of the later steps at its centre (``S^2 = R^2 + 4 k tau + 4 D_m``, ``D_m`` the
        sum of those steps' ``h k_v`` there), carried by the current; ``grad c`` and ``lap c`` the
        exact field's at the sensor."""
        if history.count == 0:
            return np.zeros_like(x)
        m = history.count
        h, radius, k = self.run.step, self.run.vessel_mixing_radius, float(self.plume.k)
        tau = t - history.times[:m]  # (M,)
        spread = radius**2 + 4 * k * tau[:, None] + 4 * history.extra[:m]  # (M, B)
        carried_x, carried_y = self.carried(tau, t)
        cx = history.centres[:m, :, 0] + carried_x[:, None]
        cy = history.centres[:m, :, 1] + carried_y[:, None]
        rx, ry = x[None] - cx[..., None], y[None] - cy[..., None]  # (M, B, 4)
        spread = spread[..., None]
        amp = radius**2 / spread * np.exp(-(rx**2 + ry**2) / spread)
        dot = -2 * (rx * grad[None, ..., 0] + ry * grad[None, ..., 1]) / spread
        return h * np.sum(history.strength[:m, :, None] * amp * (dot + lap[None]), axis=0)

    def _normals(self, seed: int, stream: int, upto: int) -> np.ndarray:
        """The Sensor FMU's normal numbers ``0..upto`` of ``(seed, stream)``, computed once per seed."""
        key = (seed, stream)
        table = self._noise.get(key)
        if table is None or len(table) <= upto:
            size = max(upto + 1, 2 * len(table) if table is not None else 1024)
            table = np.array([instruments.normal(seed, stream, j) for j in range(size)])
            self._noise[key] = table
        return table

    def fluorometers(self, lag: np.ndarray, j: int, seeds: np.ndarray) -> np.ndarray:
        """Sample ``j`` of the four fluorometers (B, 4) from their lag states: the Sensor FMU's noise of
        each copy's seed, analog output clipped to 0-5 V, ADC code, each unit's calibration, the
        detection limit (``models/sensor/sensor.c``)."""
        run = self.run
        noise = np.zeros_like(lag)
        if run.noise_std > 0:
            for b, seed in enumerate(seeds):
                noise[b] = [self._normals(int(seed), 16 * (k + 1), j)[j] for k in range(4)]
        sensed = lag + run.noise_std * noise
        volts = np.clip(np.asarray(run.blank_voltage) + sensed / self.scales, 0.0, instruments.V_MAX)
        full = 2 ** (int(run.adc_bits) - 1)
        code = np.clip(np.rint(volts / self.lsb), -full, full - 1)
        c = (
            self.scales
            * (1 + np.asarray(run.cal_scale_error))
            * (code * self.lsb - np.asarray(run.blank_voltage))
        )
        return np.maximum(c + np.asarray(run.cal_offset_error), run.detection_limit)

    def current_meter(self, j: int, seeds: np.ndarray, current: np.ndarray) -> np.ndarray:
        """The current meter's sample ``j`` (B, 2): ``current`` (the true one), its bias and noise."""
        run = self.run
        out = np.tile(current + np.asarray(run.current_bias), (len(seeds), 1))
        if run.current_noise_std > 0:
            for b, seed in enumerate(seeds):
                for a, stream in enumerate(_CURRENT_STREAMS):
                    out[b, a] += run.current_noise_std * self._normals(int(seed), stream, j)[j]
        return out

    # --- a batch ----------------------------------------------------------------------------------
    def initial_vessel(self, count: int) -> np.ndarray:
        """The scenario's starting vessel state for ``count`` copies (shafts at rest, as the USV FMU)."""
        x, y, psi, u = self.run.pose
        return np.tile(np.array([x, y, psi, u, 0.0, 0.0, 0.0, 0.0]), (count, 1))

    def simulate(
        self,
        parameters: np.ndarray,
        seeds: np.ndarray,
        vessel: np.ndarray | None = None,
        seconds: float | None = None,
        faults: list[list[Event]] | None = None,
    ) -> Trace:
        """Run a batch: controller parameter vectors ``parameters`` (B, P), noise seeds ``seeds`` (B,),
        vessel states ``vessel`` (B, 8; default the scenario's start) for ``seconds`` (default the
        scenario's duration), from the scenario's start time; each copy's fluorometers take the
        scenario's faults and then its own ``faults[b]`` (events on ``sensor.c_meas[j]``)."""
        run = self.run
        count = len(seeds)
        seeds = np.asarray(seeds, int)
        h, t0 = run.step, run.start
        n = int(round((seconds if seconds is not None else run.stop - run.start) / h))
        jacobi = run.scheme == "jacobi"
        mode = ("thread", min(THREADS, count)) if THREADS > 1 else ("serial",)
        tick_map = self.functions["tick"].map(count, *mode)
        vessel_map = self.functions["vessel"].map(count, *mode)
        P = np.asarray(parameters, float).T  # (P, B)
        q = np.tile(self.q[:, None], (1, count))
        ves = self.initial_vessel(count) if vessel is None else np.array(vessel, float)
        ctrl = np.zeros((robust.STATE_SIZE + (robust.INTEGRITY_SIZE if self.integrity else 0), count))
        shown = self._faults(count, faults)
        history = Wake(int(math.ceil(WASH_MEMORY / h)), count, run.vessel_mixing_radius, h)

        def plume_out(v: np.ndarray, t: float) -> np.ndarray:
            sx, sy = self.sensors(v)
            c, grad, lap = self.sample(sx, sy, t)
            if run.vessel_mixing:
                c = c + self.wash(sx, sy, grad, lap, history, t)
            return np.maximum(c, 0.0)

        # initialisation: the lags in equilibrium, sample 0, the controller's preview at t0
        c_plume = plume_out(ves, t0)
        lag = c_plume.copy()
        eps = 1e-9 * self.period
        meas = self.fluorometers(lag, 0, seeds)
        cur = self.current_meter(0, seeds, self.current_at(t0))
        next_sample, ticks_done = 1, 0
        split = [robust.STATE_SIZE] if self.integrity else []

        def tick(v: np.ndarray, c: np.ndarray, current: np.ndarray, state: np.ndarray):
            sx, sy = self.sensors(v)
            own = np.split(state, split)
            out = np.asarray(
                tick_map(c.T, sx.T, sy.T, v[:, 0:3].T, v[:, 3:6].T, v[:, 6:8].T, current.T, *own, P)
            )
            return out[0:2].T, out[2].copy(), out[3].copy(), out[4:]

        seen_meas = shown(meas, 0)
        command, mode, isolated, _ = tick(ves, seen_meas, cur, ctrl)
        t_series, vessels, commands, modes = [t0], [ves.copy()], [command.copy()], [mode.copy()]
        isolations = [isolated.copy()]
        inputs_prev = (ves.copy(), seen_meas, cur.copy())
        for k in range(n):
            t, t_end = t0 + k * h, t0 + (k + 1) * h
            # usv: the controller's outputs of the previous step (both schemes), the plume's current
            drive = np.hstack([command, np.tile(self.current_at(t), (count, 1))])
            ves_prev = ves
            ves = np.asarray(vessel_map(ves.T, drive.T, q, h)).T
            if run.vessel_mixing:
                half = 0.5 * (ves_prev + ves)
                strength = run.vessel_mixing_k * self.thrust_total(half) / run.vessel_mixing_thrust
                history.add(t + 0.5 * h, half[:, 0:2], strength)
            # plume at the vessel's new pose (Jacobi: at the pose before the step)
            c_plume_prev, c_plume = c_plume, plume_out(ves_prev if jacobi else ves, t_end)
            c_true = c_plume_prev if jacobi else c_plume
            current_true = self.current_at(t if jacobi else t_end)
            # sensor: samples in (t, t + h], the lag advanced to each with c_true held
            lag_time = t
            last = math.floor((t_end - t0) / run.sample_period + 1e-9)
            while next_sample <= last:
                instant = t0 + next_sample * run.sample_period
                lag = self._advance(lag, c_true, instant - lag_time)
                lag_time = max(lag_time, instant)
                meas = self.fluorometers(lag, next_sample, seeds)
                cur = self.current_meter(next_sample, seeds, current_true)
                next_sample += 1
            lag = self._advance(lag, c_true, t_end - lag_time)
            seen_meas = shown(meas, k + 1)  # the fluorometers' outputs at t_end, faults applied
            # controller: the ticks in [t, t + h) on the inputs set before its step, committed; at a
            # tick time its outputs are the preview of the coming tick
            seen = inputs_prev if jacobi else (ves, seen_meas, cur)
            while t0 + ticks_done * self.period < t_end - eps:
                command, mode, isolated, ctrl = tick(*seen, ctrl)
                ticks_done += 1
            if abs(t0 + ticks_done * self.period - t_end) <= eps:
                command, mode, isolated, _ = tick(*seen, ctrl)
            inputs_prev = (ves.copy(), seen_meas, cur.copy())
            t_series.append(t_end)
            vessels.append(ves.copy())
            commands.append(command.copy())
            modes.append(mode.copy())
            isolations.append(isolated.copy())
        return Trace(
            np.array(t_series),
            np.array(vessels),
            np.array(commands),
            np.array(modes),
            np.array(isolations),
            self.n_max,
        )

    def _faults(self, count: int, extra: list[list[Event]] | None):
        """``shown(meas, k)``: the fluorometers' outputs ``meas`` (B, 4) at tick ``k`` as the
        controller sees them, each copy's faults (the scenario's, then ``extra[b]``) composed in order
        (:class:`plumecosim.runtime.events.Rule`; a ``hold`` freezes the value it first acted on)."""
        scenario = [Event(**table) for table in self.run.faults]
        chains = []
        for b in range(count):
            events = scenario + list(extra[b] if extra is not None else [])
            chains.append([(_channel(e.target), Rule(e, self.run.start, self.run.step)) for e in events])
        held: list[dict[int, float]] = [{} for _ in range(count)]
        if not any(chains):
            return lambda meas, k: meas.copy()

        def shown(meas: np.ndarray, k: int) -> np.ndarray:
            out = meas.copy()
            for b, chain in enumerate(chains):
                for i, (j, rule) in enumerate(chain):
                    if rule.in_effect(k):
                        if rule.action == "hold" and i not in held[b]:
                            held[b][i] = float(out[b, j])
                        out[b, j] = rule.transformed(k, float(out[b, j]), held[b].get(i, 0.0))
            return out

        return shown

    def _advance(self, lag: np.ndarray, c: np.ndarray, dt: float) -> np.ndarray:
        if dt <= 0:
            return lag
        if self.run.response_time <= 0:
            return c.copy()
        decay = math.exp(-dt / self.run.response_time)
        return c + (lag - c) * decay
