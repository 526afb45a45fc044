"""Host side of the PCFLU serial protocol (``hardware/protocol.md``).

Sentences are NMEA-0183 style: ``$<body>*HH\\r\\n``, where ``HH`` is the XOR of every byte of
``<body>`` as two hexadecimal digits. The board sends measurement sentences
``$PCFLU,<seq>,<board_ms>,<c1>,<c2>,<c3>,<c4>,<g1>,<g2>,<g3>,<g4>,<status>*HH`` and acknowledgements
``$PCACK,<command>,OK*HH`` / ``$PCACK,<command>,ERR,<reason>*HH``; the host sends ``$PCCMD`` commands.

Examples
--------
>>> frame("PCCMD,RATE,5")
b'$PCCMD,RATE,5*6E\\r\\n'
>>> m = decode(b"$PCFLU,7,700,1.250,0.000,12.500,-0.100,1,10,100,1,0000*4C\\r\\n")
>>> m.seq, m.conc[2], m.gains[2]
(7, 12.5, 100)
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

from plumecosim.errors import PlumecosimError

CHANNELS = 4
MAX_LINE = 95  # longest sentence in bytes, "\r\n" included (the firmware's buffer less its NUL)
GAINS = (1, 10, 100)
SEQ_MODULUS = 65536

STATUS_RX_ERROR = 1 << 8
STATUS_BLANK_SET = 1 << 9
STATUS_FIXED_GAIN = 1 << 10


def status_saturated(channel: int) -> int:
    """Status bit set when channel ``channel`` (0..3) reads at the top of the ADC range."""
    return 1 << channel


def status_settling(channel: int) -> int:
    """Status bit set while channel ``channel`` (0..3) holds its value after a gain switch."""
    return 1 << (4 + channel)


class ProtocolError(PlumecosimError, ValueError):
    """A line that is not a valid sentence; ``reason`` is one of the firmware's reasons."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


class FrameError(ProtocolError):
    """No ``$``, no ``*HH``, a character outside printable ASCII, or too long."""

    def __init__(self, message: str) -> None:
        super().__init__("FRAME", message)


class ChecksumError(ProtocolError):
    """The ``*HH`` checksum does not match the body."""

    def __init__(self, message: str) -> None:
        super().__init__("CHECKSUM", message)


class SentenceError(ProtocolError):
    """A valid frame whose sentence is unknown or whose fields are wrong."""

    def __init__(self, message: str) -> None:
        super().__init__("FIELDS", message)


@dataclass(frozen=True)
class Measurement:
    """One ``$PCFLU`` sentence.

    Attributes
    ----------
    seq : int
        Sentence counter, 0..65535, wraps.
    board_ms : int
        Board time of the sample in ms since reset (0..2**32-1).
    conc : tuple of float
        Concentration of the four fluorometers, ppb (resolution 0.001 ppb).
    gains : tuple of int
        Gain (1, 10 or 100) each channel was read at.
    status : int
        Status bit mask (``status_saturated``, ``status_settling``, ``STATUS_*``).
    """

    seq: int
    board_ms: int
    conc: tuple[float, float, float, float]
    gains: tuple[int, int, int, int]
    status: int

    def saturated(self, channel: int) -> bool:
        """True if channel ``channel`` (0..3) was at the top of its range."""
        return bool(self.status & status_saturated(channel))

    def settling(self, channel: int) -> bool:
        """True if channel ``channel`` (0..3) reports a held value after a gain switch."""
        return bool(self.status & status_settling(channel))


@dataclass(frozen=True)
class Ack:
    """One ``$PCACK`` sentence: the board's answer to a command."""

    command: str
    ok: bool
    reason: str = ""


_BODY_CHARS = re.compile(rb"[\x20-\x7e]*")
_UINT = re.compile(r"[0-9]{1,10}")
_MILLI = re.compile(r"-?[0-9]{1,7}\.[0-9]{3}")
_STATUS = re.compile(r"[0-9A-F]{4}")
_WORD = re.compile(r"[A-Z?]{1,8}")


def checksum(body: str | bytes) -> int:
    """XOR of the bytes of ``body`` (the text between ``$`` and ``*``)."""
    data = body.encode("ascii") if isinstance(body, str) else body
    value = 0
    for byte in data:
        value ^= byte
    return value


def frame(body: str) -> bytes:
    """Frame ``body`` as ``$<body>*HH\\r\\n``.

    Raises
    ------
    FrameError
        If ``body`` contains ``$``, ``*`` or a character outside printable ASCII, or is too long.
    """
    try:
        data = body.encode("ascii")
    except UnicodeEncodeError:
        raise FrameError(f"sentence body {body!r}: expected printable ASCII without '$' or '*'") from None
    if b"$" in data or b"*" in data or not _BODY_CHARS.fullmatch(data) or len(data) + 6 > MAX_LINE:
        raise FrameError(f"sentence body {body!r}: expected printable ASCII without '$' or '*'")
    return b"$" + data + b"*%02X\r\n" % checksum(data)


def unframe(line: bytes | str) -> str:
    """Check the frame and checksum of ``line`` and return its body.

    ``line`` is ``$<body>*HH`` with an optional ``\\r\\n`` or ``\\n``.

    Raises
    ------
    FrameError, ChecksumError
    """
    try:
        data = line.encode("latin-1") if isinstance(line, str) else bytes(line)
    except UnicodeEncodeError:
        raise FrameError(f"line {line[:40]!r}: expected '$<body>*HH' in ASCII") from None
    if data.endswith(b"\n"):
        data = data[:-1]
    if data.endswith(b"\r"):
        data = data[:-1]
    if len(data) < 4 or len(data) > MAX_LINE - 2 or data[:1] != b"$" or data[-3:-2] != b"*":
        raise FrameError(f"line {data[:40]!r}: expected '$<body>*HH'")
    body = data[1:-3]
    if b"$" in body or b"*" in body or not _BODY_CHARS.fullmatch(body):
        raise FrameError(f"line {data[:40]!r}: body must be printable ASCII without '$' or '*'")
    digits = data[-2:]
    try:
        expected = int(digits, 16)
    except ValueError:
        raise ChecksumError(f"line {data[:40]!r}: checksum {digits!r} is not two hex digits") from None
    if not all(chr(c) in "0123456789abcdefABCDEF" for c in digits) or expected != checksum(body):
        raise ChecksumError(f"line {data[:40]!r}: checksum {digits!r}, computed {checksum(body):02X}")
    return body.decode("ascii")


def _field(pattern: re.Pattern[str], text: str, name: str) -> str:
    if not pattern.fullmatch(text):
        raise SentenceError(f"field {name} = {text!r}: expected {pattern.pattern}")
    return text


def decode_measurement(body: str) -> Measurement:
    """Decode the body of a ``PCFLU`` sentence (already unframed)."""
    fields = body.split(",")
    if len(fields) != 4 + 2 * CHANNELS or fields[0] != "PCFLU":
        raise SentenceError(f"sentence {body[:40]!r}: expected PCFLU with {3 + 2 * CHANNELS} fields")
    seq = int(_field(_UINT, fields[1], "seq"))
    board_ms = int(_field(_UINT, fields[2], "board_ms"))
    if seq >= SEQ_MODULUS or board_ms >= 2**32:
        raise SentenceError(f"sentence {body[:40]!r}: seq or board_ms out of range")
    conc = tuple(float(_field(_MILLI, f, f"c{k + 1}")) for k, f in enumerate(fields[3:7]))
    gains = tuple(int(_field(_UINT, f, f"g{k + 1}")) for k, f in enumerate(fields[7:11]))
    if any(g not in GAINS for g in gains):
        raise SentenceError(f"sentence {body[:40]!r}: gains {gains}, expected each in {GAINS}")
    status = int(_field(_STATUS, fields[11], "status"), 16)
    return Measurement(seq, board_ms, conc, gains, status)  # type: ignore[arg-type]


def decode_ack(body: str) -> Ack:
    """Decode the body of a ``PCACK`` sentence (already unframed)."""
    fields = body.split(",")
    if fields[0] != "PCACK" or len(fields) not in (3, 4):
        raise SentenceError(f"sentence {body[:40]!r}: expected PCACK,<command>,OK|ERR[,<reason>]")
    command = _field(_WORD, fields[1], "command")
    if len(fields) == 3 and fields[2] == "OK":
        return Ack(command, True)
    if len(fields) == 4 and fields[2] == "ERR":
        return Ack(command, False, _field(_WORD, fields[3], "reason"))
    raise SentenceError(f"sentence {body[:40]!r}: expected OK or ERR,<reason>")


def decode(line: bytes | str) -> Measurement | Ack:
    """Decode one received line into a :class:`Measurement` or an :class:`Ack`.

    Raises
    ------
    ProtocolError
        (:class:`FrameError`, :class:`ChecksumError` or :class:`SentenceError`) for any bad line.
    """
    body = unframe(line)
    if body.startswith("PCFLU,"):
        return decode_measurement(body)
    if body.startswith("PCACK,"):
        return decode_ack(body)
    raise SentenceError(f"sentence {body[:40]!r}: expected PCFLU or PCACK")


def _milli(value: float) -> str:
    return f"{value:.3f}"


def _checked(line: bytes) -> bytes:
    """``line`` if :func:`decode` accepts it, else the decoder's :class:`ProtocolError`."""
    decode(line)
    return line


def encode_measurement(m: Measurement) -> bytes:
    """Frame a measurement exactly as the firmware formats it.

    Raises
    ------
    ProtocolError
        If :func:`decode` would reject the line (a field out of range or not finite).
    """
    try:
        fields = [
            "PCFLU",
            str(m.seq),
            str(m.board_ms),
            *(_milli(c) for c in m.conc),
            *(str(g) for g in m.gains),
            f"{m.status:04X}",
        ]
    except (TypeError, ValueError) as error:
        raise SentenceError(f"measurement {m!r}: {error}") from None
    return _checked(frame(",".join(fields)))


def encode_ack(ack: Ack) -> bytes:
    """Frame an acknowledgement exactly as the firmware formats it.

    Raises
    ------
    ProtocolError
        If :func:`decode` would reject the line (a command or reason that is not 1..8 of A-Z or ?).
    """
    tail = "OK" if ack.ok else f"ERR,{ack.reason}"
    return _checked(frame(f"PCACK,{ack.command},{tail}"))


def command_gain_auto() -> bytes:
    """Command: auto-gain on every channel (the reset default)."""
    return frame("PCCMD,GAIN,AUTO")


def command_gain_fixed(gains: Sequence[int]) -> bytes:
    """Command: fix the four gains (each 1, 10 or 100) and turn auto-gain off."""
    if len(gains) != CHANNELS or any(g not in GAINS for g in gains):
        raise ValueError(f"gains = {list(gains)!r}: expected {CHANNELS} values, each in {GAINS}")
    return frame("PCCMD,GAIN,FIXED," + ",".join(str(g) for g in gains))


def command_rate(rate_hz: int) -> bytes:
    """Command: sample rate in Hz, one of 1, 2, 4, 5, 10."""
    if rate_hz not in (1, 2, 4, 5, 10):
        raise ValueError(f"rate_hz = {rate_hz!r}: expected one of 1, 2, 4, 5, 10")
    return frame(f"PCCMD,RATE,{rate_hz}")


def command_blank(blank_v: Sequence[float] | None = None) -> bytes:
    """Command: calibrate the blank.

    With no argument the board takes its next reading of each channel as that channel's blank
    voltage (dye-free water in front of the sensors); with four voltages (0..5 V, stored to the mV)
    it sets them.
    """
    if blank_v is None:
        return frame("PCCMD,BLANK")
    if len(blank_v) != CHANNELS or any(not 0.0 <= v <= 5.0 for v in blank_v):
        raise ValueError(f"blank_v = {list(blank_v)!r}: expected {CHANNELS} voltages in 0..5 V")
    return frame("PCCMD,BLANK," + ",".join(str(round(v * 1000)) for v in blank_v))
