"""Serial link to the PCFLU board: a background reader with staleness, hold and reconnect.

:class:`SerialLink` reads a serial device or a pty (pyserial) in a background thread. It keeps the
latest valid measurement with its board and host timestamps, counts checksum errors, malformed
lines and sequence gaps, marks the reading stale after ``stale_after`` seconds and holds the last
good value (flagged) for at most ``hold_for`` seconds, reconnects with exponential back-off, and
logs every raw line with its host timestamp (JSON lines) so that :func:`replay` can reproduce the
run's measurements offline, exactly.

Examples
--------
>>> from plumecosim.hil.link import SerialLink, ReadingState
>>> with SerialLink("/dev/ttyUSB0", log_path="run.jsonl") as link:  # doctest: +SKIP
...     reading = link.latest()
...     if reading.state is ReadingState.FRESH:
...         print(reading.sample.measurement.conc)
"""

from __future__ import annotations

import enum
import json
import queue
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import serial

from plumecosim.hil import protocol
from plumecosim.hil.protocol import Ack, Measurement, ProtocolError
from plumecosim.hil.threads import end_thread, start_thread

BAUDRATE = 115200
CLOCK_DRIFT = 1e-4  # allowed board/host clock drift for the board-time offset estimate, s/s


class ReadingState(enum.Enum):
    """Freshness of :meth:`SerialLink.latest`."""

    FRESH = "fresh"  # the latest sample is younger than stale_after
    HELD = "held"  # stale: the last good value held, younger than hold_for
    LOST = "lost"  # no sample, or older than hold_for: no value


@dataclass(frozen=True)
class Sample:
    """A valid measurement as received.

    Attributes
    ----------
    measurement : Measurement
        The decoded sentence.
    host_time : float
        Host time (Unix time, s) at which its line was complete.
    board_time : float
        Host time (s) at which the board took it: ``board_ms`` mapped through the smallest
        host − board offset seen so far (the transmission delay is not included).
    late : bool
        True if it arrived more than the link's ``stale_after`` after ``board_time`` (a burst of
        delayed lines), or its sequence number is not ahead of the previous one.
    """

    measurement: Measurement
    host_time: float
    board_time: float
    late: bool


@dataclass(frozen=True)
class Reading:
    """What :meth:`SerialLink.latest` returns.

    Attributes
    ----------
    state : ReadingState
        FRESH, HELD (stale, value held) or LOST (no value).
    sample : Sample or None
        The newest in-order sample (also when LOST, for diagnosis); None before the first.
    age : float
        Seconds since the sample's ``board_time`` (inf if none).
    """

    state: ReadingState
    sample: Sample | None
    age: float

    @property
    def stale(self) -> bool:
        """True unless the reading is fresh."""
        return self.state is not ReadingState.FRESH

    @property
    def conc(self) -> tuple[float, float, float, float] | None:
        """The four concentrations (ppb) if FRESH or HELD, else None."""
        if self.state is ReadingState.LOST or self.sample is None:
            return None
        return self.sample.measurement.conc


@dataclass
class LinkCounters:
    """Counts kept by the link (and by :func:`replay`)."""

    lines: int = 0
    measurements: int = 0
    acks: int = 0
    checksum_errors: int = 0
    frame_errors: int = 0
    sentence_errors: int = 0
    sequence_gaps: int = 0
    missed_sentences: int = 0
    out_of_order: int = 0
    late_samples: int = 0
    board_resets: int = 0
    connects: int = 0
    connection_errors: int = 0
    discarded_bytes: int = 0

    def copy(self) -> LinkCounters:
        """An independent snapshot."""
        return LinkCounters(**vars(self))


@dataclass
class LineDecoder:
    """The line-to-sample logic shared by :class:`SerialLink` and :func:`replay`.

    Parameters
    ----------
    stale_after : float
        A sample arriving more than this after its board time is marked late, s.
    """

    stale_after: float = 0.3
    counters: LinkCounters = field(default_factory=LinkCounters)
    _last_seq: int | None = None
    _last_board_ms: int | None = None
    _offset: float | None = None  # host time - board time, smallest seen (relaxed by CLOCK_DRIFT)
    _offset_time: float = 0.0

    def feed(self, raw: bytes, host_time: float) -> Sample | Ack | None:
        """Decode one raw line (``\\n`` included or not) received at ``host_time``.

        Returns the :class:`Sample` or :class:`Ack`, or None for a bad line (counted). The text
        before the last ``$`` is ignored (resynchronisation on the start of a sentence).
        """
        c = self.counters
        c.lines += 1
        start = raw.rfind(b"$")
        try:
            decoded = protocol.decode(raw[start:] if start > 0 else raw)
        except protocol.ChecksumError:
            c.checksum_errors += 1
            return None
        except protocol.FrameError:
            c.frame_errors += 1
            return None
        except ProtocolError:
            c.sentence_errors += 1
            return None
        if isinstance(decoded, Ack):
            c.acks += 1
            return decoded
        return self._sample(decoded, host_time)

    def _sample(self, m: Measurement, host_time: float) -> Sample:
        c = self.counters
        c.measurements += 1
        in_order = True
        if self._last_seq is not None and self._last_board_ms is not None:
            if m.board_ms + 1000 < self._last_board_ms:
                c.board_resets += 1  # the board restarted: its clock and counter start again
                self._offset = None
            else:
                step = (m.seq - self._last_seq) % protocol.SEQ_MODULUS
                if step == 0 or step > protocol.SEQ_MODULUS // 2:
                    c.out_of_order += 1
                    in_order = False
                elif step > 1:
                    c.sequence_gaps += 1
                    c.missed_sentences += step - 1
        offset = host_time - m.board_ms / 1000.0
        if self._offset is None:
            self._offset = offset
        else:
            relaxed = self._offset + CLOCK_DRIFT * max(host_time - self._offset_time, 0.0)
            self._offset = min(relaxed, offset)
        self._offset_time = host_time
        board_time = self._offset + m.board_ms / 1000.0
        late = not in_order or host_time - board_time > self.stale_after
        if late:
            c.late_samples += 1
        if in_order:
            self._last_seq = m.seq
            self._last_board_ms = m.board_ms
        return Sample(m, host_time, board_time, late)

    def event(self, name: str) -> None:
        """Account for a logged link event (``connected``, ``connection_error``)."""
        if name == "connected":
            self.counters.connects += 1
        elif name == "connection_error":
            self.counters.connection_errors += 1


@dataclass
class LineSplitter:
    """Cuts the received byte stream into lines, keeping every sentence whatever noise precedes it.

    The bytes before the first ``$`` are discarded (counted in ``discarded``). A run of more than
    ``protocol.MAX_LINE`` bytes without a newline is cut before its last ``$`` (the text before it
    becomes one bad line), so that a sentence starting there, even one split over several reads, is
    kept whole.

    Examples
    --------
    >>> splitter = LineSplitter()
    >>> [len(line) for line in splitter.feed(b"$" + b"~" * 120 + b"$PCCMD,RA")]
    [122]
    >>> splitter.feed(b"TE,5*6E\\r\\n")
    [b'$PCCMD,RATE,5*6E\\r\\n']
    """

    discarded: int = 0
    _synced: bool = False
    _buffer: bytes = b""

    def feed(self, data: bytes) -> list[bytes]:
        """The complete lines (``\\n`` included) that ``data`` ends, in order."""
        buffer = self._buffer + data
        if not self._synced:
            start = buffer.find(b"$")
            if start < 0:
                self.discarded += len(buffer)
                self._buffer = b""
                return []
            self.discarded += start
            buffer = buffer[start:]
            self._synced = True
        *lines, buffer = buffer.split(b"\n")
        if len(buffer) > protocol.MAX_LINE:
            start = buffer.rfind(b"$")
            cut = start if start >= 0 and len(buffer) - start <= protocol.MAX_LINE else len(buffer)
            lines.append(buffer[:cut])
            buffer = buffer[cut:]
        self._buffer = buffer
        return [line + b"\n" for line in lines]


class SerialLink:
    """Background reader of the PCFLU board over a serial device or pty.

    Parameters
    ----------
    port : str
        Device path (``/dev/ttyUSB0``, a pty, or a symlink to one).
    log_path : str or Path, optional
        File to append every raw line to, as JSON lines ``{"t": host_time, "line": text}``
        (latin-1 text, so any byte round-trips), plus ``{"t": ..., "event": ...}`` link events.
    stale_after : float
        Seconds after its board time a sample stops being fresh, s (default 0.3: three periods).
    hold_for : float
        Seconds after its board time the last good value is still returned (HELD), s.
    backoff : tuple of float
        First and largest delay between reconnection attempts, s (doubles each failure).
    on_sample : callable, optional
        Called from the reader thread with every valid :class:`Sample` (late ones included).
    baudrate : int
        Serial speed (the board uses 115200 8N1).
    """

    def __init__(
        self,
        port: str,
        log_path: str | Path | None = None,
        stale_after: float = 0.3,
        hold_for: float = 2.0,
        backoff: tuple[float, float] = (0.05, 1.0),
        on_sample: Callable[[Sample], None] | None = None,
        baudrate: int = BAUDRATE,
    ) -> None:
        if not 0 < stale_after <= hold_for:
            raise ValueError(
                f"stale_after = {stale_after}, hold_for = {hold_for}: expected 0 < stale_after <= hold_for"
            )
        if not 0 < backoff[0] <= backoff[1]:
            raise ValueError(f"backoff = {backoff}: expected 0 < first <= largest delay")
        self.port = port
        self.log_path = Path(log_path) if log_path is not None else None
        self.stale_after = stale_after
        self.hold_for = hold_for
        self.backoff = backoff
        self.on_sample = on_sample
        self.baudrate = baudrate
        self._decoder = LineDecoder(stale_after)
        self._lock = threading.Lock()
        self._latest: Sample | None = None
        self._acks: queue.Queue[Ack] = queue.Queue()
        self._serial: serial.Serial | None = None
        self._write_lock = threading.Lock()
        self._stop = threading.Event()
        self._connected = threading.Event()
        self._thread: threading.Thread | None = None
        self._log: IO[str] | None = None

    # -- public API ---------------------------------------------------------------------------

    def start(self) -> SerialLink:
        """Start the reader thread (it connects, and reconnects, by itself)."""
        if self._thread is not None:
            raise RuntimeError("SerialLink already started")
        if self.log_path is not None:
            self._log = self.log_path.open("a", encoding="ascii")
        self._stop.clear()
        self._thread = start_thread(self._run, f"pcflu-link {self.port}")
        return self

    def stop(self) -> None:
        """Stop the reader thread, close the port and the log."""
        end_thread(self._stop, self._thread)
        self._thread = None
        self._close()
        if self._log is not None:
            self._log.close()
            self._log = None

    def __enter__(self) -> SerialLink:
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    def wait_connected(self, timeout: float) -> bool:
        """Wait until the port is open; True if it is."""
        return self._connected.wait(timeout)

    def latest(self, now: float | None = None) -> Reading:
        """The newest in-order sample with its freshness at host time ``now`` (default: now)."""
        with self._lock:
            sample = self._latest
        if sample is None:
            return Reading(ReadingState.LOST, None, float("inf"))
        age = (time.time() if now is None else now) - sample.board_time
        if age <= self.stale_after:
            state = ReadingState.FRESH
        elif age <= self.hold_for:
            state = ReadingState.HELD
        else:
            state = ReadingState.LOST
        return Reading(state, sample, age)

    def counters(self) -> LinkCounters:
        """A snapshot of the link's counters."""
        with self._lock:
            return self._decoder.counters.copy()

    def send_command(self, command: bytes, timeout: float = 1.0) -> Ack:
        """Send a framed command (``protocol.command_*``) and wait for its acknowledgement.

        Raises
        ------
        TimeoutError
            If no acknowledgement arrives within ``timeout`` seconds.
        ConnectionError
            If the port is not open.
        """
        while not self._acks.empty():
            self._acks.get_nowait()
        with self._write_lock:
            if self._serial is None:
                raise ConnectionError(f"port {self.port} is not open")
            self._serial.write(command)
            self._serial.flush()
        try:
            return self._acks.get(timeout=timeout)
        except queue.Empty:
            raise TimeoutError(f"no $PCACK for {command!r} within {timeout} s") from None

    # -- reader thread ------------------------------------------------------------------------

    def _log_entry(self, entry: dict[str, object]) -> None:
        if self._log is not None:
            self._log.write(json.dumps(entry) + "\n")
            self._log.flush()

    def _event(self, name: str, detail: str = "") -> None:
        with self._lock:
            self._decoder.event(name)
        entry: dict[str, object] = {"t": time.time(), "event": name}
        if detail:
            entry["detail"] = detail
        self._log_entry(entry)

    def _close(self) -> None:
        self._connected.clear()
        with self._write_lock:
            if self._serial is not None:
                try:
                    self._serial.close()
                except (OSError, serial.SerialException):
                    pass
                self._serial = None

    def _open(self) -> bool:
        try:
            port = serial.Serial(self.port, self.baudrate, timeout=0.05)
            port.reset_input_buffer()  # a pty keeps what was written before it was opened
        except (OSError, serial.SerialException) as error:
            self._event("connection_error", str(error))
            return False
        with self._write_lock:
            self._serial = port
        self._event("connected", self.port)
        self._connected.set()
        return True

    def _run(self) -> None:
        delay = self.backoff[0]
        while not self._stop.is_set():
            if not self._open():
                self._stop.wait(delay)
                delay = min(2 * delay, self.backoff[1])
                continue
            delay = self.backoff[0]
            self._read_until_error()
            self._close()

    def _read_until_error(self) -> None:
        assert self._serial is not None
        port = self._serial
        splitter = LineSplitter()  # discards bytes before the first '$' after (re)connecting
        while not self._stop.is_set():
            try:
                data = port.read(max(1, port.in_waiting))
            except (OSError, serial.SerialException, TypeError) as error:
                self._event("connection_error", str(error))
                return
            if not data:
                continue
            before = splitter.discarded
            lines = splitter.feed(data)
            if splitter.discarded != before:
                with self._lock:
                    self._decoder.counters.discarded_bytes += splitter.discarded - before
            for line in lines:
                self._handle(line, time.time())

    def _handle(self, raw: bytes, host_time: float) -> None:
        self._log_entry({"t": host_time, "line": raw.decode("latin-1")})
        with self._lock:
            result = self._decoder.feed(raw, host_time)
            if isinstance(result, Sample):
                newest = self._latest
                if newest is None or result.board_time > newest.board_time:
                    self._latest = result  # a late sample is kept only if it is still the newest
        if isinstance(result, Ack):
            self._acks.put(result)
        elif isinstance(result, Sample) and self.on_sample is not None:
            self.on_sample(result)


def replay(
    log_path: str | Path, stale_after: float = 0.3, counters: LinkCounters | None = None
) -> Iterator[Sample]:
    """Yield the samples of a raw log written by :class:`SerialLink`, exactly as the link saw them.

    Parameters
    ----------
    log_path : str or Path
        The link's JSON-lines log.
    stale_after : float
        The ``stale_after`` the link ran with (it decides which samples are marked late), s.
    counters : LinkCounters, optional
        Updated in place with the counts of the replayed lines and events (all but
        ``discarded_bytes``, which the log does not hold).
    """
    decoder = LineDecoder(stale_after, counters if counters is not None else LinkCounters())
    with Path(log_path).open(encoding="ascii") as log:
        for number, text in enumerate(log, start=1):
            try:
                entry = json.loads(text)
                host_time = float(entry["t"])
            except (ValueError, KeyError, TypeError) as error:
                raise ValueError(f"{log_path}:{number}: expected a JSON object with 't': {error}") from None
            if "event" in entry:
                decoder.event(str(entry["event"]))
            elif "line" in entry:
                result = decoder.feed(str(entry["line"]).encode("latin-1"), host_time)
                if isinstance(result, Sample):
                    yield result
