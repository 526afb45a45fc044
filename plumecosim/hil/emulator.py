"""Start and stop the emulated PCFLU board: the real firmware ELF on simavr.

The emulator (``hardware/emulator/pcflu_emu``) exposes the board's UART0 as a pseudo-terminal
(open it with :class:`~plumecosim.hil.link.SerialLink` or pyserial) and its analog inputs and
gain lines on a loopback TCP socket: :meth:`EmulatedBoard.set_voltages` drives ADC0..ADC3, and
the gains the firmware selects are reported back (:attr:`EmulatedBoard.gains`, ``on_gains``), so
that the caller's fluorometer model (``plumecosim.physics.instruments.concentration_to_voltage``) can
output the voltage for the gain the firmware chose.
The emulated time is paced to the wall clock.

Examples
--------
>>> from plumecosim.hil.emulator import EmulatedBoard, build
>>> build()  # doctest: +SKIP
>>> with EmulatedBoard() as board:  # doctest: +SKIP
...     board.set_voltages([2.5, 1.0, 0.2, 0.01])
...     print(board.pty_path, board.gains)
"""

from __future__ import annotations

import contextlib
import fcntl
import shutil
import socket
import subprocess
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

from plumecosim.hil.protocol import CHANNELS
from plumecosim.paths import HARDWARE_BUILD_DIR, HARDWARE_DIR

if HARDWARE_BUILD_DIR is None:  # a checkout: each source folder's build/
    FIRMWARE_ELF = HARDWARE_DIR / "firmware" / "build" / "pcflu.elf"
    EMULATOR_EXE = HARDWARE_DIR / "emulator" / "build" / "pcflu_emu"
else:  # a wheel: both into the user cache (make's BUILD, passed on to the firmware's make)
    FIRMWARE_ELF = HARDWARE_BUILD_DIR / "pcflu.elf"
    EMULATOR_EXE = HARDWARE_BUILD_DIR / "pcflu_emu"
SETUP_HINT = "install them with: bash scripts/setup_hil.sh"

GainCallback = Callable[[tuple[int, int, int, int]], None]


def toolchain_missing() -> str | None:
    """Why the firmware or the emulator cannot be built here, or None if they can."""
    if not (HARDWARE_DIR / "emulator" / "Makefile").is_file():
        return f"hardware sources not found in {HARDWARE_DIR} (needs a source checkout)"
    if shutil.which("avr-gcc") is None:
        return f"avr-gcc not found; {SETUP_HINT}"
    if not Path("/usr/include/simavr/sim_avr.h").is_file():
        return f"simavr headers (/usr/include/simavr) not found; {SETUP_HINT}"
    return None


@contextlib.contextmanager
def one_at_a_time(lock_file: Path):
    """Hold an exclusive lock on ``lock_file`` (made if missing) for the block: one ``make`` at a time
    when two runs or two test processes start together (make writes its targets in place, so a
    second make could link or load a half-written file)."""
    lock_file.parent.mkdir(parents=True, exist_ok=True)
    with open(lock_file, "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        yield


def build() -> tuple[Path, Path]:
    """Build the firmware ELF and the emulator with make (incremental).

    Returns
    -------
    firmware, emulator : Path
        The firmware ELF and the emulator executable.

    Raises
    ------
    RuntimeError
        If the toolchain is missing or make fails (with make's output).
    """
    reason = toolchain_missing()
    if reason:
        raise RuntimeError(reason)
    build_dir = [] if HARDWARE_BUILD_DIR is None else [f"BUILD={HARDWARE_BUILD_DIR}"]
    with one_at_a_time(EMULATOR_EXE.parent / ".build.lock"):
        result = subprocess.run(
            ["make", "-s", "-C", str(HARDWARE_DIR / "emulator"), *build_dir],
            capture_output=True,
            text=True,
            check=False,
        )
    if result.returncode != 0:
        raise RuntimeError(f"make -C hardware/emulator failed:\n{result.stdout}{result.stderr}")
    return FIRMWARE_ELF, EMULATOR_EXE


class EmulatedBoard:
    """The emulated board as a subprocess.

    Parameters
    ----------
    firmware : Path
        Firmware ELF to run (default: the one built by :func:`build`).
    on_gains : callable, optional
        Called with the four gains (1, 10, 100) from a background thread whenever the firmware
        changes a gain line, and once on connection.
    startup_timeout : float
        Seconds to wait for the emulator to report its pty and port, s.

    Attributes
    ----------
    pty_path : str
        Path of the pseudo-terminal of the board's UART0 (115200 8N1).
    port : int
        Loopback TCP port of the analog/gain socket.
    """

    def __init__(
        self,
        firmware: Path = FIRMWARE_ELF,
        on_gains: GainCallback | None = None,
        startup_timeout: float = 5.0,
    ) -> None:
        self.firmware = Path(firmware)
        self.on_gains = on_gains
        self.startup_timeout = startup_timeout
        self.pty_path = ""
        self.port = 0
        self._gains: tuple[int, int, int, int] = (1, 1, 1, 1)
        self._gains_seen = threading.Event()
        self._process: subprocess.Popen[str] | None = None
        self._socket: socket.socket | None = None
        self._send_lock = threading.Lock()
        self._reader: threading.Thread | None = None

    @property
    def gains(self) -> tuple[int, int, int, int]:
        """The gains the firmware drives now, as last reported by the emulator."""
        return self._gains

    @property
    def pid(self) -> int:
        """Process id of the emulator (for CPU measurements)."""
        if self._process is None:
            raise RuntimeError("EmulatedBoard is not started")
        return self._process.pid

    def start(self) -> EmulatedBoard:
        """Start the emulator, read its pty path and port, and connect to its socket."""
        if not self.firmware.is_file():
            raise FileNotFoundError(
                f"firmware = {self.firmware}: not found; run plumecosim.hil.emulator.build()"
            )
        if not EMULATOR_EXE.is_file():
            raise FileNotFoundError(f"emulator {EMULATOR_EXE} not found; run plumecosim.hil.emulator.build()")
        self._process = subprocess.Popen(
            [str(EMULATOR_EXE), str(self.firmware)],
            stdin=subprocess.PIPE,  # the emulator quits when this pipe closes: it never outlives us
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        timer = threading.Timer(self.startup_timeout, self._process.kill)
        timer.start()
        try:
            for line in self._process.stdout:  # type: ignore[union-attr]
                key, _, value = line.strip().partition(" ")
                if key == "PTY":
                    self.pty_path = value
                elif key == "PORT":
                    self.port = int(value)
                    break
        finally:
            timer.cancel()
        if not self.pty_path or not self.port:
            self.stop()
            raise RuntimeError(f"emulator did not report its pty and port within {self.startup_timeout} s")
        self._socket = socket.create_connection(("127.0.0.1", self.port), timeout=self.startup_timeout)
        self._socket.settimeout(None)
        self._reader = threading.Thread(target=self._read_gains, name="pcflu-emu-gains", daemon=True)
        self._reader.start()
        if not self._gains_seen.wait(self.startup_timeout):
            self.stop()
            raise RuntimeError("emulator did not report the gains on connection")
        return self

    def _read_gains(self) -> None:
        assert self._socket is not None
        buffer = b""
        while True:
            try:
                chunk = self._socket.recv(4096)
            except OSError:
                return
            if not chunk:
                return
            buffer += chunk
            *lines, buffer = buffer.split(b"\n")
            for line in lines:
                fields = line.split()
                if len(fields) == 1 + CHANNELS and fields[0] == b"G":
                    self._gains = tuple(int(f) for f in fields[1:])  # type: ignore[assignment]
                    self._gains_seen.set()
                    if self.on_gains is not None:
                        self.on_gains(self._gains)

    def set_voltages(self, volts: Sequence[float]) -> None:
        """Drive the fluorometer voltages on ADC0..ADC3, V (clipped to 0..5 V, resolved to 1 mV)."""
        if len(volts) != CHANNELS:
            raise ValueError(f"volts = {list(volts)!r}: expected {CHANNELS} voltages")
        if self._socket is None:
            raise RuntimeError("EmulatedBoard is not started")
        line = "V " + " ".join(f"{v:.6f}" for v in volts) + "\n"
        with self._send_lock:
            self._socket.sendall(line.encode("ascii"))

    def stop(self) -> None:
        """Stop the emulator (a quit request, then terminate, then kill) and close the socket."""
        if self._socket is not None:
            try:
                with self._send_lock:
                    self._socket.sendall(b"Q\n")
            except OSError:
                pass
            self._socket.close()
            self._socket = None
        if self._process is not None:
            try:
                self._process.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                self._process.terminate()
                try:
                    self._process.wait(timeout=2.0)
                except subprocess.TimeoutExpired:
                    self._process.kill()
                    self._process.wait()
            for pipe in (self._process.stdin, self._process.stdout):
                if pipe is not None:
                    pipe.close()
            self._process = None
        if self._reader is not None:
            self._reader.join(timeout=2.0)
            self._reader = None

    def __enter__(self) -> EmulatedBoard:
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.stop()
