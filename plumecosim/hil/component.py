"""Hardware-in-the-loop Sensor: the PCFLU board (real, or the emulated firmware) as a co-simulation component.

:class:`HILSensor` has the Sensor FMU's inputs and outputs (``c_true[i]``, ``current_u_true``,
``current_v_true`` in; ``c_meas[i]``, ``voltage[i]``, ``saturated[i]``, ``current_u_meas``,
``current_v_meas`` out), so a system file swaps it in with one line (``--set sensor=hil``), plus
the link's status. Its concentrations come from the board over the serial line:

- ``port = ""`` (default) starts the emulated board (:class:`~plumecosim.hil.emulator.EmulatedBoard`:
  the real firmware on simavr). On every step, and whenever the firmware switches a gain, the
  component drives the board's four analog inputs with the fluorometers' output voltage for
  ``c_true`` at the gain the firmware chose (:func:`plumecosim.physics.instruments.concentration_to_voltage`,
  the Sensor FMU's own equation, with ``blank_voltage[i]``). The stimulus is the ideal instrument
  (no lag, noise or calibration error): what the loop adds is the board's own 10 Hz
  sample-and-hold, 4-conversion mean, 10-bit quantization, auto-gain and the serial link.
- ``port = "/dev/ttyUSB0"`` reads a real board; ``c_true`` is then not used (the real
  fluorometers see real water) and ``drive_voltage[i]`` stays 0.

At initialization the board is configured (``gain[i]``: 0 = the firmware's auto-gain, else fixed
gains 1/10/100 for all four; ``blank_voltage[i]`` is sent as the board's blank calibration if any is
non-zero) and the component waits (at most ``startup_timeout``) for a measurement taken after that
and not settling after a gain switch; with the emulated board it waits again in the initial exchange
(Initialization Mode) whenever the ``c_true`` set there change, so ``c_meas`` at the start time
reads the start concentrations. After each
step the outputs are those of the newest sample (by board time) at the step's host time, classified
as :class:`~plumecosim.hil.link.SerialLink` does: ``link_state`` 0 FRESH (age <= ``stale_after``), 1
HELD (age <= ``hold_for``), 2 LOST. When HELD or LOST the last good value is output and flagged
(``stale`` true, ``link_state``); ``c_meas`` is never NaN. A scenario run reads these records
into ``metrics.json``'s ``hardware_health`` block (held and lost fractions, the longest gap,
reconnects), warns on stderr, notes the metrics computed over held values, and ends
``degraded`` when they are most of its metrics window
(:func:`plumecosim.mission.metrics.hardware_health`). Run it paced to the wall clock
(:func:`plumecosim.runtime.realtime.realtime_observer`, factor 1): the board runs in real time, and the
step ``t -> t + h`` drives and reads the board at the wall time of ``t``. A run whose simulated time gets
ahead of the wall clock by more than ``max_lead`` (an unpaced run) fails with a message saying so,
rather than reading a board frozen in simulated time.

The board has no current meter: ``current_u_meas``/``current_v_meas`` pass the true current through.

Faults (``faults``, for testing a run against line faults) put a
:class:`~plumecosim.hil.faults.FaultProxy` between the board and the reader. The schedule is
``"kind:start:duration[:fraction];..."``, times in seconds after the component's initialization
(about the run's start in a paced run), kinds as in :mod:`plumecosim.hil.faults` (``corrupt``,
``truncate``, ``garble``, ``silence``, ``drop``, ``stale``); e.g.
``"corrupt:0:60:0.01;silence:20:2;drop:40:0.5"`` corrupts 1 % of the lines for 60 s, silences
the line for 2 s at 20 s and disconnects it for 0.5 s at 40 s. ``faults_active`` records which
schedule entries (bit ``j`` for entry ``j``) were active at each step.

The raw line log (every line with its host time, :class:`SerialLink`'s JSON lines) goes to
``log_file`` (default: a temporary file) and into the run's results as the extra dataset
``raw_log`` (``<component>_raw_log.nc``, one string ``entry`` per log line). With the recorded
``host_time`` and ``samples_received``, :func:`replay_outputs` recomputes ``c_meas``,
``voltage``, ``saturated``, ``board_gain``, ``link_state``, ``stale`` and ``sample_age`` from
the log alone, exactly.
"""

from __future__ import annotations

import shutil
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from plumecosim.hil import emulator
from plumecosim.hil.faults import FAULT_KINDS, Fault, FaultProxy
from plumecosim.hil.link import ReadingState, Sample, SerialLink, replay
from plumecosim.hil.protocol import CHANNELS, GAINS, command_blank, command_gain_fixed
from plumecosim.physics.instruments import concentration_to_voltage
from plumecosim.runtime.components import PythonComponent, VariableInfo

LINK_STATES = {ReadingState.FRESH: 0, ReadingState.HELD: 1, ReadingState.LOST: 2}  # link_state codes
COUNTERS = (
    "checksum_errors",
    "frame_errors",
    "sentence_errors",
    "sequence_gaps",
    "missed_sentences",
    "late_samples",
    "connects",
    "connection_errors",
)
BOARD_SCALE = 200.0  # the board's calibration, ppb/V at gain x1 (hardware/protocol.md)
COMMAND_ATTEMPTS = 3
SAMPLE_PERIOD = 0.1  # the board's default sample period, s: the conversion window before board_ms


def _channels(name: str, type_: str, causality: str, unit: str | None, start: Any, text: str) -> list:
    variability = "fixed" if causality == "parameter" else "discrete"
    return [
        VariableInfo(
            f"{name}[{i}]", type_, causality, variability, unit, start, description=f"{text}, unit {i}"
        )
        for i in range(1, CHANNELS + 1)
    ]


def _scalar(name: str, type_: str, causality: str, unit: str | None, start: Any, text: str) -> VariableInfo:
    variability = "fixed" if causality == "parameter" else "discrete"
    return VariableInfo(name, type_, causality, variability, unit, start, description=text)


def parse_faults(spec: str) -> list[Fault]:
    """The fault schedule of a ``"kind:start:duration[:fraction];..."`` string (empty: none).

    Examples
    --------
    >>> [(f.kind, f.start, f.duration, f.fraction) for f in parse_faults("corrupt:0:60:0.01;silence:20:2")]
    [('corrupt', 0.0, 60.0, 0.01), ('silence', 20.0, 2.0, 1.0)]
    """
    schedule = []
    for item in (part.strip() for part in spec.split(";")):
        if not item:
            continue
        fields = item.split(":")
        if len(fields) not in (3, 4) or fields[0] not in FAULT_KINDS:
            raise ValueError(
                f"faults = {spec!r}: entry {item!r}: expected kind:start:duration[:fraction] "
                f"with kind one of {FAULT_KINDS}"
            )
        try:
            numbers = [float(f) for f in fields[1:]]
        except ValueError:
            raise ValueError(
                f"faults = {spec!r}: entry {item!r}: start, duration, fraction must be numbers"
            ) from None
        schedule.append(Fault(fields[0], *numbers))
    return schedule


def reading_outputs(
    sample: Sample, now: float, stale_after: float, hold_for: float, blank_voltage: Sequence[float]
) -> dict[str, float]:
    """The sensor outputs of the newest sample at host time ``now`` (the hold logic, one place).

    ``link_state`` is 0 (FRESH), 1 (HELD) or 2 (LOST) by the age of the sample's board time, as
    :meth:`SerialLink.latest` decides; the value is the sample's in every state (when HELD or LOST
    it is the last good value, flagged). ``voltage[i]`` is the analog input the board read,
    ``blank + c * gain / 200 ppb/V`` (the inverse of its calibration).
    """
    m = sample.measurement
    age = now - sample.board_time
    if age <= stale_after:
        state = LINK_STATES[ReadingState.FRESH]
    else:
        state = LINK_STATES[ReadingState.HELD if age <= hold_for else ReadingState.LOST]
    out: dict[str, float] = {"link_state": state, "stale": state != 0, "sample_age": age}
    for i in range(CHANNELS):
        out[f"c_meas[{i + 1}]"] = m.conc[i]
        out[f"voltage[{i + 1}]"] = blank_voltage[i] + m.conc[i] * m.gains[i] / BOARD_SCALE
        out[f"saturated[{i + 1}]"] = m.saturated(i)
        out[f"board_gain[{i + 1}]"] = m.gains[i]
    return out


def replay_outputs(
    log_path: str | Path,
    samples_received: Sequence[float],
    host_time: Sequence[float],
    stale_after: float,
    hold_for: float,
    blank_voltage: Sequence[float] = (0.0,) * CHANNELS,
) -> dict[str, np.ndarray]:
    """Recompute a run's sensor outputs from its raw line log.

    Parameters
    ----------
    log_path : str or Path
        The raw log (``log_file``, or the ``raw_log`` dataset's entries written one per line).
    samples_received, host_time : sequence of float
        The recorded outputs of that name, one per record: how many valid samples had arrived and
        the host time of the query.
    stale_after, hold_for : float
        The run's parameters, s.
    blank_voltage : sequence of float
        The run's ``blank_voltage[1..4]``, V.

    Returns
    -------
    dict of str to numpy.ndarray
        ``c_meas[i]``, ``voltage[i]``, ``saturated[i]``, ``board_gain[i]``, ``link_state``,
        ``stale``, ``sample_age`` per record (floats, as recorded).
    """
    samples = list(replay(log_path, stale_after))
    counts = np.asarray(samples_received, dtype=np.int64)
    if counts.size and counts.max() > len(samples):
        raise ValueError(
            f"samples_received = {counts.max()} but the log {log_path} holds {len(samples)} samples; "
            "expected the log of this run"
        )
    rows = []
    newest, n = None, 0
    for count, now in zip(counts.tolist(), np.asarray(host_time, dtype=float).tolist(), strict=True):
        while n < count:
            s = samples[n]
            if newest is None or s.board_time > newest.board_time:
                newest = s
            n += 1
        if newest is None:
            raise ValueError(f"{log_path}: no sample before host time {now}; expected one at every record")
        rows.append(reading_outputs(newest, now, stale_after, hold_for, blank_voltage))
    return {key: np.array([float(r[key]) for r in rows]) for key in (rows[0] if rows else {})}


class HILSensor(PythonComponent):
    """The Sensor's interface on the PCFLU acquisition board (see the module docstring).

    Attributes
    ----------
    needs_realtime : bool
        Class attribute, True: a run with this component must be paced to the wall clock
        (a scenario runner can check it on the class, before anything starts).
    log_path : Path
        The raw line log of the run (removed at :meth:`free` if it was a temporary file).
    injected : dict
        Lines affected per fault kind by the fault proxy (``drop``: number of drops), after the run.
    """

    needs_realtime = True
    declared_variables = [
        _scalar("port", "String", "parameter", None, "", "serial device of the board; empty: emulated board"),
        *_channels("blank_voltage", "Real", "parameter", "V", 0.0, "fluorometer output at zero dye"),
        *_channels("gain", "Integer", "parameter", None, 0, "0: firmware auto-gain; else fixed 1, 10 or 100"),
        _scalar("stale_after", "Real", "parameter", "s", 0.3, "a sample older than this is stale (HELD)"),
        _scalar("hold_for", "Real", "parameter", "s", 2.0, "a sample older than this is LOST"),
        _scalar("startup_timeout", "Real", "parameter", "s", 5.0, "wait for the board's first sample"),
        _scalar("max_lead", "Real", "parameter", "s", 0.5, "largest lead of simulated over wall time"),
        _scalar("log_file", "String", "parameter", None, "", "raw line log (JSON lines); empty: a temp file"),
        _scalar(
            "faults", "String", "parameter", None, "", "fault schedule kind:start:duration[:fraction];..."
        ),
        _scalar("fault_seed", "Integer", "parameter", None, 0, "seed of the fault proxy's random choices"),
        *_channels("c_true", "Real", "input", "ppb", 0.0, "true concentration at the fluorometer"),
        _scalar("current_u_true", "Real", "input", "m/s", 0.0, "true current, east"),
        _scalar("current_v_true", "Real", "input", "m/s", 0.0, "true current, north"),
        *_channels("c_meas", "Real", "output", "ppb", 0.0, "concentration read by the board"),
        *_channels("voltage", "Real", "output", "V", 0.0, "analog input the board read"),
        *_channels("saturated", "Boolean", "output", None, False, "reading at the top of the ADC range"),
        _scalar("current_u_meas", "Real", "output", "m/s", 0.0, "current, east (true value: no meter)"),
        _scalar("current_v_meas", "Real", "output", "m/s", 0.0, "current, north (true value: no meter)"),
        *_channels("drive_voltage", "Real", "output", "V", 0.0, "stimulus on the emulated board's input"),
        *_channels("board_gain", "Integer", "output", None, 1, "gain the reading was taken at"),
        _scalar("link_state", "Integer", "output", None, 0, "0 fresh, 1 held (stale), 2 lost"),
        _scalar("stale", "Boolean", "output", None, False, "the output is a held value"),
        _scalar("sample_age", "Real", "output", "s", 0.0, "host time minus the sample's board time"),
        _scalar("host_time", "Real", "output", "s", 0.0, "Unix time of the query (for replay)"),
        _scalar("samples_received", "Integer", "output", None, 0, "valid samples received so far"),
        *(_scalar(c, "Integer", "output", None, 0, f"link counter {c}") for c in COUNTERS),
        _scalar("faults_active", "Integer", "output", None, 0, "bit j: fault schedule entry j active"),
    ]

    def __init__(self, name: str):
        super().__init__(name)
        self.log_path: Path | None = None
        self.injected: dict[str, int] = {}
        self._board: emulator.EmulatedBoard | None = None
        self._proxy: FaultProxy | None = None
        self._link: SerialLink | None = None
        self._temp_dir: Path | None = None
        self._schedule: list[Fault] = []
        self._lock = threading.Lock()
        self._drive_lock = threading.Lock()
        self._newest: Sample | None = None
        self._received = 0
        self._entries: list[str] = []
        self._primed = True
        self._driven: np.ndarray | None = None
        self._wall_start: float | None = None
        self._sim_start = 0.0

    @property
    def board(self) -> emulator.EmulatedBoard | None:
        """The emulated board while the component runs one (``port = ""``), else None."""
        return self._board

    # -- parameters ---------------------------------------------------------------------------

    def _vector(self, name: str) -> list:
        return [self.values[f"{name}[{i}]"] for i in range(1, CHANNELS + 1)]

    def _check_parameters(self) -> None:
        v = self.values
        if not 0 < v["stale_after"] <= v["hold_for"]:
            raise ValueError(
                f"parameters stale_after = {v['stale_after']}, hold_for = {v['hold_for']}: "
                "expected 0 < stale_after <= hold_for (s)"
            )
        if not v["max_lead"] > 0:
            raise ValueError(f"parameter max_lead = {v['max_lead']}: expected a positive time (s)")
        if not v["startup_timeout"] > 0:
            raise ValueError(
                f"parameter startup_timeout = {v['startup_timeout']}: expected a positive time (s)"
            )
        for i, b in enumerate(self._vector("blank_voltage"), start=1):
            if not 0.0 <= b <= 5.0:
                raise ValueError(f"parameter blank_voltage[{i}] = {b}: expected 0..5 V")
        gains = self._vector("gain")
        if not (all(g == 0 for g in gains) or all(g in GAINS for g in gains)):
            raise ValueError(
                f"parameters gain[1..4] = {gains}: expected all 0 (auto-gain) or each of {GAINS}"
            )
        self._schedule = parse_faults(str(v["faults"]))
        if len(self._schedule) > 30:
            raise ValueError(f"parameter faults: {len(self._schedule)} entries; expected at most 30")

    # -- life cycle ---------------------------------------------------------------------------

    def initialize(self) -> None:
        self._check_parameters()
        v = self.values
        if v["log_file"]:
            self.log_path = Path(str(v["log_file"]))
            self.log_path.parent.mkdir(parents=True, exist_ok=True)
        else:
            self._temp_dir = Path(tempfile.mkdtemp(prefix=f"plumecosim-{self.name}-"))
            self.log_path = self._temp_dir / "raw_log.jsonl"
        self.log_path.write_text("")  # the log of this run only
        upstream = str(v["port"])
        if not upstream:
            if emulator.toolchain_missing() is None:
                emulator.build()
            self._board = emulator.EmulatedBoard(
                on_gains=lambda gains: self._drive(), startup_timeout=v["startup_timeout"]
            ).start()
            upstream = self._board.pty_path
        port = upstream
        if self._schedule:
            self._proxy = FaultProxy(upstream, self._schedule, seed=int(v["fault_seed"])).start()
            port = self._proxy.path
        self._link = SerialLink(
            port, self.log_path, v["stale_after"], v["hold_for"], on_sample=self._on_sample
        ).start()
        if not self._link.wait_connected(v["startup_timeout"]):
            raise RuntimeError(
                f"port = {port!r}: could not open within startup_timeout = {v['startup_timeout']} s"
            )
        gains = self._vector("gain")
        if all(g in GAINS for g in gains):
            self._command(command_gain_fixed(gains))
        blanks = self._vector("blank_voltage")
        if any(blanks):
            self._command(command_blank(blanks))
        if not self._drive_and_settle():
            raise RuntimeError(
                f"no settled measurement from the board within startup_timeout = {v['startup_timeout']} s"
            )
        self._primed = False

    def _drive_and_settle(self) -> bool:
        """Drive the inputs, wait for a sample taken wholly after that and not settling; set the outputs.

        True if one came within ``startup_timeout``; the outputs are set from the newest sample either way.
        """
        since = time.time()
        self._drive()
        end = time.monotonic() + self.values["startup_timeout"]
        settled = False
        while not settled and time.monotonic() < end:
            time.sleep(0.005)
            with self._lock:
                s = self._newest
            settled = (
                s is not None
                and s.board_time >= since + SAMPLE_PERIOD
                and not any(s.measurement.settling(i) for i in range(CHANNELS))
            )
        with self._lock:
            if self._newest is None:
                return False
        self._update_outputs()
        return settled

    def set_values(self, values: np.ndarray) -> None:
        """Set the inputs; in Initialization Mode (the master's initial exchange) also take the start sample.

        Whenever the inputs set there change, the board is driven with them and the outputs are set
        from the first sample taken wholly after that (and not settling after a gain switch), so
        the outputs at the start time read the start concentrations, as the Sensor FMU's tick 0
        does. If none comes within ``startup_timeout`` the outputs keep the last sample, flagged by age.
        """
        super().set_values(values)
        if self._primed or (self._driven is not None and np.array_equal(values, self._driven)):
            return
        self._driven = values.copy()
        if self._board is not None:
            self._drive_and_settle()

    def exit_initialization(self) -> None:
        """The start sample is taken: from now on the steps drive the board."""
        self._primed = True

    def _command(self, command: bytes) -> None:
        assert self._link is not None
        for attempt in range(1, COMMAND_ATTEMPTS + 1):
            try:
                ack = self._link.send_command(command, timeout=0.5)
            except TimeoutError:  # the line may drop an acknowledgement (faults): send again
                if attempt == COMMAND_ATTEMPTS:
                    raise
                continue
            if not ack.ok:
                raise RuntimeError(f"board refused {command!r}: {ack.reason}")
            return

    def _on_sample(self, sample: Sample) -> None:
        with self._lock:
            if self._newest is None or sample.board_time > self._newest.board_time:
                self._newest = sample  # the same rule as SerialLink.latest and replay_outputs
            self._received += 1

    def _drive(self) -> None:
        """Drive the emulated board's inputs: the voltage for c_true at the gains the firmware chose."""
        board = self._board
        if board is None:
            return
        with self._drive_lock:
            gains = board.gains
            blanks = self._vector("blank_voltage")
            volts = []
            for i, g in enumerate(gains):
                key = f"drive_voltage[{i + 1}]"
                if g in GAINS:  # 0 (both gain lines high) is no valid range: keep the last voltage
                    self.values[key] = concentration_to_voltage(self.values[f"c_true[{i + 1}]"], g, blanks[i])
                volts.append(self.values[key])
            try:
                board.set_voltages(volts)
            except (OSError, RuntimeError):
                pass  # the emulator stopped (end of run); the step reports the link's state

    def _update_outputs(self) -> None:
        assert self._link is not None
        with self._lock:
            sample, received = self._newest, self._received
        now = time.time()
        v = self.values
        v.update(reading_outputs(sample, now, v["stale_after"], v["hold_for"], self._vector("blank_voltage")))
        v["host_time"] = now
        v["samples_received"] = received
        counters = self._link.counters()
        for name in COUNTERS:
            v[name] = getattr(counters, name)
        if self._proxy is not None:
            elapsed = self._proxy.elapsed()
            v["faults_active"] = sum(1 << j for j, f in enumerate(self._schedule) if f.active(elapsed))
        v["current_u_meas"] = v["current_u_true"]
        v["current_v_meas"] = v["current_v_true"]

    def do_step(self, t: float, h: float) -> None:
        now = time.monotonic()
        if self._wall_start is None:
            self._wall_start, self._sim_start = now, t
        lead = (t - self._sim_start) - (now - self._wall_start)
        if lead > self.values["max_lead"]:
            raise RuntimeError(
                f"simulated time runs {lead:.3g} s ahead of the wall clock (max_lead = "
                f"{self.values['max_lead']} s): the board runs in real time; pace the run with "
                "plumecosim.runtime.realtime.realtime_observer(factor=1.0)"
            )
        self._drive()
        self._update_outputs()

    def free(self) -> None:
        """Stop the link, the fault proxy and the board; keep the raw log for :meth:`extra_datasets`."""
        if self._link is not None:
            self._link.stop()
            self._link = None
        if self._proxy is not None:
            self.injected = dict(self._proxy.injected)
            self._proxy.stop()
            self._proxy = None
        if self._board is not None:
            self._board.stop()
            self._board = None
        if self.log_path is not None and self.log_path.exists():
            self._entries = self.log_path.read_text(encoding="ascii").splitlines()
        if self._temp_dir is not None:
            shutil.rmtree(self._temp_dir, ignore_errors=True)
            self._temp_dir = None

    def extra_datasets(self) -> dict[str, Any]:
        """``raw_log``: the raw line log, one JSON-lines ``entry`` per line, and the injected faults."""
        import xarray as xr

        attrs: dict[str, Any] = {
            "description": "raw serial line log of the HIL sensor (JSON lines: t = Unix time, line or event)",
            "stale_after_s": float(self.values["stale_after"]),
            "hold_for_s": float(self.values["hold_for"]),
            "faults": str(self.values["faults"]),
        }
        attrs.update({f"injected_{kind}": int(n) for kind, n in self.injected.items()})
        return {
            "raw_log": xr.Dataset({"entry": ("line", np.array(self._entries, dtype=object))}, attrs=attrs)
        }
