"""Line-fault injector: a pty proxy between the board's serial port and the reader.

:class:`FaultProxy` opens the board's device (or the emulator's pty), creates a pseudo-terminal of
its own, and publishes it under a stable symlink (:attr:`FaultProxy.path`) for the reader to open;
it forwards the board's lines to the reader (and the reader's bytes to the board), applying the
faults of a schedule. Each :class:`Fault` is active from ``start`` for ``duration`` seconds after
:meth:`FaultProxy.start`:

``corrupt``  a fraction of the lines get a wrong checksum digit
``truncate`` a fraction of the lines are cut short (no newline: the next line is appended)
``garble``   a fraction of the lines get one body byte replaced by a different random byte
``silence``  no line is forwarded
``drop``     the proxy's pty is closed (the reader's port fails) and reopened at the end
``stale``    lines are withheld and released in one burst at the end

Examples
--------
>>> from plumecosim.hil.faults import Fault, FaultProxy
>>> schedule = [Fault("corrupt", 1.0, 2.0, fraction=0.5), Fault("drop", 4.0, 0.5)]
>>> with FaultProxy("/dev/ttyUSB0", schedule) as proxy:  # doctest: +SKIP
...     print(proxy.path)  # open this with SerialLink
"""

from __future__ import annotations

import os
import random
import select
import tempfile
import termios
import threading
import time
import tty
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from plumecosim.hil.threads import end_thread, start_thread

FAULT_KINDS = ("corrupt", "truncate", "garble", "silence", "drop", "stale")
_LINE_FAULTS = ("corrupt", "truncate", "garble")


@dataclass(frozen=True)
class Fault:
    """One scheduled fault.

    Parameters
    ----------
    kind : str
        One of ``FAULT_KINDS``.
    start : float
        Seconds after the proxy starts, s.
    duration : float
        How long it is active, s.
    fraction : float
        For ``corrupt``, ``truncate``, ``garble``: the fraction of lines affected (0..1].
    """

    kind: str
    start: float
    duration: float
    fraction: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"Fault kind = {self.kind!r}: expected one of {FAULT_KINDS}")
        if self.start < 0 or self.duration <= 0:
            raise ValueError(
                f"Fault {self.kind}: start = {self.start}, duration = {self.duration}: expected >= 0, > 0"
            )
        if not 0 < self.fraction <= 1:
            raise ValueError(f"Fault {self.kind}: fraction = {self.fraction}: expected 0 < fraction <= 1")

    def active(self, elapsed: float) -> bool:
        """True if the fault is active ``elapsed`` seconds after the start."""
        return self.start <= elapsed < self.start + self.duration


class FaultProxy:
    """A pty proxy that injects line faults on a schedule.

    Parameters
    ----------
    upstream : str
        The board's device or the emulator's pty.
    schedule : sequence of Fault
        The faults, at times relative to :meth:`start`.
    seed : int
        Seed of the random choices (which lines, where to cut, which byte).

    Attributes
    ----------
    path : str
        Symlink to the proxy's current pty: the port for the reader (stable across ``drop``).
    injected : collections.Counter
        Number of lines affected per fault kind (``drop``: number of drops).
    """

    def __init__(self, upstream: str, schedule: Sequence[Fault] = (), seed: int = 0) -> None:
        self.upstream = upstream
        self.schedule = tuple(schedule)
        self.injected: Counter[str] = Counter()
        self._random = random.Random(seed)
        self._dir = Path(tempfile.mkdtemp(prefix="pcflu-proxy-"))
        self.path = str(self._dir / "board")
        self._upstream_fd = -1
        self._master = -1
        self._slave = -1
        self._held: list[bytes] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0 = 0.0

    def start(self) -> FaultProxy:
        """Open the upstream port and the proxy's pty, and start forwarding."""
        self._upstream_fd = os.open(self.upstream, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(self._upstream_fd)
        termios.tcflush(self._upstream_fd, termios.TCIFLUSH)  # drop lines written before we opened
        self._open_pty()
        self._t0 = time.monotonic()
        self._thread = start_thread(self._run, "pcflu-fault-proxy")
        return self

    def stop(self) -> None:
        """Stop forwarding and close everything."""
        end_thread(self._stop, self._thread)
        self._thread = None
        self._close_pty()
        if self._upstream_fd >= 0:
            os.close(self._upstream_fd)
            self._upstream_fd = -1
        self._dir.rmdir()

    def __enter__(self) -> FaultProxy:
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    def elapsed(self) -> float:
        """Seconds since :meth:`start` (the schedule's clock)."""
        return time.monotonic() - self._t0

    # -- pty ----------------------------------------------------------------------------------

    def _open_pty(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line editing, no newline translation
        os.set_blocking(self._master, False)
        link = self._dir / "board.new"
        link.symlink_to(os.ttyname(self._slave))
        os.replace(link, self.path)

    def _close_pty(self) -> None:
        if os.path.lexists(self.path):
            os.unlink(self.path)
        for fd in (self._master, self._slave):
            if fd >= 0:
                os.close(fd)
        self._master = self._slave = -1

    # -- forwarding ---------------------------------------------------------------------------

    def _active(self, elapsed: float) -> list[Fault]:
        return [f for f in self.schedule if f.active(elapsed)]

    def _send(self, data: bytes) -> None:
        if self._master < 0:
            return
        try:
            os.write(self._master, data)
        except BlockingIOError:
            pass  # nobody reads and the pty buffer is full: the line is lost, as on a real line

    def _mangle(self, line: bytes, fault: Fault) -> bytes:
        rnd = self._random
        if fault.kind == "corrupt":
            star = line.rfind(b"*")
            if star < 0 or star + 2 >= len(line):
                return line
            digit = line[star + 2 : star + 3]
            other = rnd.choice([d for d in b"0123456789ABCDEF" if bytes([d]) != digit.upper()])
            return line[: star + 2] + bytes([other]) + line[star + 3 :]
        if fault.kind == "truncate":
            return line[: rnd.randrange(1, max(2, len(line) - 3))]
        star = line.rfind(b"*")  # garble: one byte of the body, always a different value
        if star < 2:
            return line
        position = rnd.randrange(1, star)
        value = rnd.choice([b for b in range(256) if b not in (line[position], ord("\n"))])
        return line[:position] + bytes([value]) + line[position + 1 :]

    def _forward_line(self, line: bytes, elapsed: float) -> None:
        active = self._active(elapsed)
        kinds = {f.kind for f in active}
        if "drop" in kinds:
            return
        if "silence" in kinds:
            self.injected["silence"] += 1
            return
        if "stale" in kinds:
            self.injected["stale"] += 1
            self._held.append(line)
            return
        for fault in active:
            if fault.kind in _LINE_FAULTS and self._random.random() < fault.fraction:
                line = self._mangle(line, fault)
                self.injected[fault.kind] += 1
                break
        self._send(line)

    def _run(self) -> None:
        buffer = b""
        dropped = False
        while not self._stop.is_set():
            elapsed = self.elapsed()
            kinds = {f.kind for f in self._active(elapsed)}
            if "drop" in kinds and not dropped:
                self._close_pty()
                self.injected["drop"] += 1
                dropped = True
            elif "drop" not in kinds and dropped:
                self._open_pty()
                dropped = False
            if "stale" not in kinds and self._held:
                self._send(b"".join(self._held))
                self._held.clear()
            fds = [self._upstream_fd] + ([self._master] if self._master >= 0 else [])
            ready, _, _ = select.select(fds, [], [], 0.01)
            if self._upstream_fd in ready:
                try:
                    buffer += os.read(self._upstream_fd, 4096)
                except BlockingIOError:
                    pass
                *lines, buffer = buffer.split(b"\n")
                for line in lines:
                    self._forward_line(line + b"\n", elapsed)
            if self._master >= 0 and self._master in ready:
                try:
                    data = os.read(self._master, 4096)
                except (BlockingIOError, OSError):
                    data = b""
                if data:
                    os.write(self._upstream_fd, data)
