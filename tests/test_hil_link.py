"""Host side of the HIL link: protocol properties, line decoder, serial link, and the emulated board.

The tests marked ``hil`` run the real firmware on simavr (scripts/setup_hil.sh installs it) and
talk to it over its pty; they take a few seconds each because the board runs in real time.
"""

from __future__ import annotations

import bisect
import doctest
import math
import os
import threading
import time
import tty

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plumecosim.hil import protocol
from plumecosim.hil.emulator import EmulatedBoard, build, toolchain_missing
from plumecosim.hil.faults import Fault, FaultProxy
from plumecosim.hil.link import LineDecoder, LinkCounters, ReadingState, SerialLink, replay
from plumecosim.hil.protocol import Measurement
from plumecosim.physics.instruments import concentration_to_voltage

# -- protocol: properties ------------------------------------------------------------------------

measurements = st.builds(
    Measurement,
    seq=st.integers(0, 65535),
    board_ms=st.integers(0, 2**32 - 1),
    conc=st.tuples(*[st.integers(-1_000_000, 1_000_000).map(lambda v: v / 1000)] * 4),
    gains=st.tuples(*[st.sampled_from(protocol.GAINS)] * 4),
    status=st.integers(0, 0xFFFF),
)


@given(measurements)
def test_measurement_round_trips(m):
    assert protocol.decode(protocol.encode_measurement(m)) == m


@given(st.binary(max_size=200))
def test_decoder_only_raises_protocol_errors_on_arbitrary_bytes(data):
    try:
        decoded = protocol.decode(data)
    except protocol.ProtocolError:
        return
    # accepted only if it is a correctly framed sentence, which it then re-encodes to
    assert isinstance(decoded, protocol.Measurement | protocol.Ack)


@settings(max_examples=500)
@given(measurements, st.data())
def test_every_single_byte_mutation_is_rejected(m, data):
    line = protocol.encode_measurement(m)
    frame_end = line.index(b"*") + 3
    position = data.draw(st.integers(0, frame_end - 1))
    value = data.draw(st.integers(0, 255).filter(lambda b: b != line[position]))
    if position >= frame_end - 2 and bytes([value]).upper() == line[position : position + 1].upper():
        return  # the same hex digit in the other case is the same checksum
    with pytest.raises(protocol.ProtocolError):
        protocol.decode(line[:position] + bytes([value]) + line[position + 1 :])


@given(measurements, st.data())
def test_truncated_lines_are_rejected(m, data):
    line = protocol.encode_measurement(m)
    cut = data.draw(st.integers(0, line.index(b"*") + 2))
    with pytest.raises(protocol.FrameError):
        protocol.decode(line[:cut])


@given(measurements, st.booleans())
def test_wrong_checksum_is_a_checksum_error(m, lower):
    line = protocol.encode_measurement(m)
    star = line.index(b"*")
    wrong = b"%02X" % (int(line[star + 1 : star + 3], 16) ^ 0x5A)
    with pytest.raises(protocol.ChecksumError):
        protocol.decode(line[: star + 1] + (wrong.lower() if lower else wrong) + b"\r\n")


GOOD_FIELDS = "PCFLU,1,100,1.000,2.000,3.000,4.000,1,10,100,1,0000".split(",")


@pytest.mark.parametrize(
    "index, value",
    [(1, "x"), (1, "-1"), (1, "65536"), (2, "1e3"), (3, "1.0"), (3, "nan"), (3, "1,5"), (4, ""), (7, "5")]
    + [(8, "0"), (11, "00G0"), (11, "000"), (11, "0x10"), (6, "--1.000"), (5, " 1.000")],
)
def test_bad_fields_are_rejected_even_with_a_good_checksum(index, value):
    fields = list(GOOD_FIELDS)
    fields[index] = value
    with pytest.raises(protocol.SentenceError):
        protocol.decode(protocol.frame(",".join(fields)))


@pytest.mark.parametrize("count", [1, 11, 13, 20])
def test_wrong_field_count_is_rejected(count):
    fields = (GOOD_FIELDS * 2)[:count]
    with pytest.raises(protocol.SentenceError):
        protocol.decode(protocol.frame(",".join(fields)))


def test_protocol_docstring_examples_run():
    assert doctest.testmod(protocol).failed == 0


def test_commands_and_acks():
    assert protocol.command_rate(5) == b"$PCCMD,RATE,5*6E\r\n"
    assert protocol.command_blank([0.1, 0.0, 5.0, 0.0125]).startswith(b"$PCCMD,BLANK,100,0,5000,12*")
    assert protocol.decode(protocol.encode_ack(protocol.Ack("RATE", False, "VALUE"))) == protocol.Ack(
        "RATE", False, "VALUE"
    )
    with pytest.raises(ValueError, match="rate_hz"):
        protocol.command_rate(3)
    with pytest.raises(ValueError, match="gains"):
        protocol.command_gain_fixed([1, 10, 100])


# -- line decoder ----------------------------------------------------------------------------------


def _line(seq: int, board_ms: int, conc: float = 1.0) -> bytes:
    return protocol.encode_measurement(Measurement(seq, board_ms, (conc,) * 4, (1,) * 4, 0))


def test_decoder_counts_gaps_wraps_out_of_order_and_resets():
    decoder = LineDecoder(stale_after=0.3)
    t = 1000.0
    for seq in (65533, 65534, 65535, 0, 1):  # wrap-around is not a gap
        decoder.feed(_line(seq, 100 * seq % 2**32), t + 0.1 * seq)
    c = decoder.counters
    assert (c.measurements, c.sequence_gaps, c.missed_sentences) == (5, 0, 0)
    decoder = LineDecoder(stale_after=0.3)
    decoder.feed(_line(10, 1000), t)
    decoder.feed(_line(14, 1400), t + 0.4)  # 11, 12, 13 lost
    late = decoder.feed(_line(12, 1200), t + 0.45)  # an old line after a newer one
    decoder.feed(_line(0, 0), t + 2.0)  # the board restarted
    c = decoder.counters
    assert (c.sequence_gaps, c.missed_sentences, c.out_of_order, c.board_resets) == (1, 3, 1, 1)
    assert late.late


def test_decoder_marks_delayed_lines_late_and_resyncs_on_dollar():
    decoder = LineDecoder(stale_after=0.3)
    first = decoder.feed(_line(1, 100), 50.0)
    delayed = decoder.feed(b"garbage$PCFL" + _line(2, 200), 50.6)  # truncated line + next one
    assert not first.late and delayed.late
    # board time, not arrival time (the offset estimate relaxes by CLOCK_DRIFT = 1e-4 s/s: 6e-5 s here)
    assert delayed.board_time == pytest.approx(50.1, abs=1e-4)
    assert decoder.counters.late_samples == 1 and decoder.counters.frame_errors == 0


# -- serial link over a plain pty (no emulator) -----------------------------------------------------


def _corrupt(line: bytes) -> bytes:
    star = line.index(b"*")
    return line[: star + 1] + b"%02X" % (int(line[star + 1 : star + 3], 16) ^ 1) + b"\r\n"


class FakeBoard:
    """A pty whose master side the test writes lines to."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)

    def write(self, data: bytes) -> None:
        os.write(self.master, data)

    def close(self) -> None:
        os.close(self.master)
        os.close(self.slave)


def _wait(predicate, timeout: float = 3.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.01)
    return False


def test_link_freshness_hold_and_loss(tmp_path):
    board = FakeBoard()
    try:
        with SerialLink(board.path, log_path=tmp_path / "raw.jsonl", stale_after=0.3, hold_for=1.0) as link:
            assert link.wait_connected(2.0)
            assert link.latest().state is ReadingState.LOST and link.latest().conc is None
            board.write(b"noise before the first sentence\r\n" + _line(1, 100, 2.5))
            assert _wait(lambda: link.counters().measurements == 1)
            now = link.latest().sample.board_time
            assert link.latest(now + 0.2).state is ReadingState.FRESH
            held = link.latest(now + 0.5)
            assert held.state is ReadingState.HELD and held.stale and held.conc == (2.5,) * 4
            lost = link.latest(now + 1.5)
            assert lost.state is ReadingState.LOST and lost.conc is None and lost.sample is not None
            board.write(_corrupt(_line(2, 200)))
            board.write(_line(3, 300, 3.0))
            assert _wait(lambda: link.counters().measurements == 2)
            c = link.counters()
            assert c.checksum_errors == 1 and c.sequence_gaps == 1 and c.discarded_bytes > 0
            assert link.latest().sample.measurement.conc == (3.0,) * 4
    finally:
        board.close()


def test_link_reconnects_with_backoff_to_a_port_that_appears(tmp_path):
    port = tmp_path / "board"
    link = SerialLink(str(port), backoff=(0.02, 0.1)).start()
    board = FakeBoard()
    try:
        assert _wait(lambda: link.counters().connection_errors >= 3)
        assert not link.wait_connected(0.0)
        port.symlink_to(board.path)
        assert link.wait_connected(2.0)
        board.write(_line(5, 500))
        assert _wait(lambda: link.latest().sample is not None)
        assert link.counters().connects == 1
    finally:
        link.stop()
        board.close()


def test_link_rejects_bad_settings():
    with pytest.raises(ValueError, match="stale_after"):
        SerialLink("/dev/null", stale_after=2.0, hold_for=1.0)


# -- emulated board (firmware on simavr) ------------------------------------------------------------

hil = pytest.mark.hil


@pytest.fixture(scope="module")
def emulator_built() -> None:
    reason = toolchain_missing()
    if reason:
        pytest.skip(reason)
    build()


class Fluorometers:
    """Drives the emulated board's analog inputs from true concentrations, at the gains it selects."""

    def __init__(self, conc: list[float], blank_v: float = 0.0) -> None:
        self.conc = list(conc)
        self.blank_v = blank_v
        self.lock = threading.Lock()
        self.history: list[tuple[float, tuple[float, ...]]] = []
        self.board = EmulatedBoard(on_gains=lambda gains: self.apply())

    def volts(self, gains) -> list[float]:
        return [concentration_to_voltage(c, g, self.blank_v) for c, g in zip(self.conc, gains, strict=True)]

    def apply(self) -> None:
        with self.lock:
            self.board.set_voltages(self.volts(self.board.gains))
            self.history.append((time.time(), tuple(self.conc)))

    def set(self, conc: list[float]) -> None:
        with self.lock:
            self.conc = list(conc)
        self.apply()


def expected_mppb(conc: float, gain: int, blank_v: float = 0.0, blank_uv: int = 0) -> int:
    """The firmware's integer chain: 1 mV drive, simavr's 10-bit conversion, 4-sample mean, calibration."""
    mv = min(math.floor(concentration_to_voltage(conc, gain, blank_v) * 1000 + 0.5), 5000)
    counts = mv * 1023 // 5000  # simavr: floor(mV * 0x3ff / vref)
    uv = (4 * counts * 5_000_000 + 2048) // 4096
    num, den = 200_000 * (uv - blank_uv), 1_000_000 * gain
    return (num + den // 2) // den if num >= 0 else -((-num + den // 2) // den)


def lsb_ppb(gain: int) -> float:
    """One ADC step in ppb at a gain: 5 V / 1024 * 200 ppb/V / gain."""
    return 5.0 / 1024 * 200.0 / gain


@hil
def test_emulated_board_reads_back_calibrated_concentrations(emulator_built):
    truth = [123.4, 45.6, 7.89, 0.5]
    gains = [1, 10, 100, 100]
    fluo = Fluorometers(truth)
    with fluo.board, SerialLink(fluo.board.pty_path) as link:
        assert link.wait_connected(2.0)
        assert link.send_command(protocol.command_gain_fixed(gains)) == protocol.Ack("GAIN", True)
        assert _wait(lambda: fluo.board.gains == tuple(gains))
        fluo.apply()
        time.sleep(0.45)  # the two settling samples after the gain change
        m = link.latest().sample.measurement
        assert m.gains == tuple(gains) and m.status == protocol.STATUS_FIXED_GAIN
        for c_meas, c_true, g in zip(m.conc, truth, gains, strict=True):
            # exactly the firmware's integer chain, and within 1.5 ADC steps of the truth
            # (1 step of quantization + simavr's 1023-vs-1024 scale, < 0.1 %)
            assert round(c_meas * 1000) == expected_mppb(c_true, g)
            assert abs(c_meas - c_true) <= 1.5 * lsb_ppb(g)
        # blank calibration: with dye-free water (0.1 V blank), BLANK, then the same dye again
        fluo.blank_v = 0.1
        fluo.set([0.0] * 4)
        time.sleep(0.25)
        assert link.send_command(protocol.command_blank()) == protocol.Ack("BLANK", True)
        assert _wait(lambda: link.latest().sample.measurement.status & protocol.STATUS_BLANK_SET)
        fluo.set(truth)
        blank_uv = [expected_uv(0.0, g, 0.1) for g in gains]
        time.sleep(0.25)
        m = link.latest().sample.measurement
        for c_meas, c_true, g, b in zip(m.conc, truth, gains, blank_uv, strict=True):
            assert round(c_meas * 1000) == expected_mppb(c_true, g, 0.1, b)
            assert abs(c_meas - c_true) <= 2.5 * lsb_ppb(g)  # blank and reading each quantized
        # a valid frame with a bad value is acknowledged with the reason
        assert link.send_command(protocol.frame("PCCMD,RATE,3")) == protocol.Ack("RATE", False, "VALUE")


def expected_uv(conc: float, gain: int, blank_v: float) -> int:
    mv = min(math.floor(concentration_to_voltage(conc, gain, blank_v) * 1000 + 0.5), 5000)
    return (4 * (mv * 1023 // 5000) * 5_000_000 + 2048) // 4096


@pytest.mark.medium
@hil
def test_auto_gain_follows_a_ramp_across_all_ranges_with_continuous_readings(emulator_built):
    """An exponential ramp 3 -> 300 ppb on all four channels takes each from x100 down to x1.

    Every sample is checked against the truth driven in the 100 ms before its board time (the
    ramp rises 9.6 % per sample period), widened by 1.5 ADC steps and 0.2 % (simavr's scale);
    samples flagged settling must repeat the channel's previous value. A sample may read saturated
    only when a stall of the loaded host stretched one period past the 90 % -> 100 % band (CI saw
    one: 99.902 ppb at x10); then the very next sample must be at a lower gain.
    """
    start, end, duration = 3.0, 300.0, 5.0
    fluo = Fluorometers([start] * 4)
    samples = []
    with fluo.board, SerialLink(fluo.board.pty_path, on_sample=samples.append) as link:
        assert link.wait_connected(2.0)
        fluo.apply()
        assert _wait(lambda: fluo.board.gains == (100,) * 4)  # auto-gain up from x1 at 3 ppb
        time.sleep(0.35)
        t0 = time.time()
        first = len(samples)
        while (elapsed := time.time() - t0) < duration:
            fluo.set([start * (end / start) ** (elapsed / duration)] * 4)
            time.sleep(0.01)
        fluo.set([end] * 4)
        time.sleep(0.4)
        counters = link.counters()
    ramp = samples[first:]
    assert len(ramp) >= 10 * duration - 2 and counters.sequence_gaps == 0
    # 10 Hz from the board's timer, exactly; and the emulated clock keeps to the wall clock within
    # 5 % over the run (allowance for scheduling hiccups on a loaded 2-core machine)
    board_ms = [s.measurement.board_ms for s in ramp]
    assert {b - a for a, b in zip(board_ms, board_ms[1:], strict=False)} == {100}
    host_span = ramp[-1].host_time - ramp[0].host_time
    assert (board_ms[-1] - board_ms[0]) / 1000 == pytest.approx(host_span, rel=0.05)
    times = [t for t, _ in fluo.history]
    for ch in range(4):
        gains = [s.measurement.gains[ch] for s in ramp]
        switches = [(a, b) for a, b in zip(gains, gains[1:], strict=False) if a != b]
        assert switches == [(100, 10), (10, 1)]  # down through every range, no chatter
        previous = None
        for s, after in zip(ramp, ramp[1:] + [None], strict=True):
            m = s.measurement
            c_meas, g = m.conc[ch], m.gains[ch]
            if m.settling(ch):
                assert c_meas == previous
                continue
            lo = max(bisect.bisect_right(times, s.board_time - 0.1) - 1, 0)  # value in force at the start
            hi = max(bisect.bisect_right(times, s.board_time), lo + 1)
            window = [c[ch] for _, c in fluo.history[lo:hi]]
            margin = 1.5 * lsb_ppb(g) + 0.002 * max(window)
            assert min(window) - margin <= c_meas <= max(window) + margin, (s, window)
            if m.saturated(ch):
                assert after is not None and after.measurement.gains[ch] < g, (s, after)
            previous = c_meas
        settling = [s.measurement.settling(ch) for s in ramp]
        assert sum(settling) == 2 * len(switches)  # two held samples per switch


@pytest.mark.medium
@hil
def test_faults_are_flagged_and_the_raw_log_replays_exactly(emulator_built, tmp_path):
    schedule = [
        Fault("corrupt", 0.5, 1.0, fraction=0.5),
        Fault("truncate", 1.6, 0.3),
        Fault("garble", 2.1, 0.3),
        Fault("silence", 2.6, 1.2),
        Fault("drop", 4.2, 0.5),
        Fault("stale", 5.4, 0.6),
    ]
    log = tmp_path / "raw.jsonl"
    truth = [250.0, 25.0, 2.5, 0.25]
    fluo = Fluorometers(truth)
    samples, states = [], {}
    with fluo.board:
        fluo.apply()
        time.sleep(
            1.0
        )  # auto-gain settles (x1 -> x10 -> x100 with 2 held samples each) before the link starts
        proxy = FaultProxy(fluo.board.pty_path, schedule, seed=1).start()
        with SerialLink(
            proxy.path, log_path=log, stale_after=0.3, hold_for=0.8, on_sample=samples.append
        ) as link:
            while (t := proxy.elapsed()) < 6.6:
                states.setdefault(_phase(t), set()).add(link.latest().state)
                time.sleep(0.02)
            injected = dict(proxy.injected)
        # (after the link has stopped: a snapshot while its reader still ran missed a line logged
        # after it, and the replay counted 44 lines against 43)
        counters = link.counters()
        proxy.stop()
    assert injected["corrupt"] >= 2 and injected["truncate"] >= 2 and injected["garble"] >= 2
    assert counters.checksum_errors >= 2  # corrupt, and garble within the body
    assert counters.frame_errors + counters.checksum_errors >= injected["corrupt"] + injected["garble"]
    assert counters.sequence_gaps >= 3  # every rejected line leaves a gap
    assert counters.connects == 2 and counters.connection_errors >= 1  # dropped and reconnected
    assert counters.late_samples >= 3  # the released burst
    # silence: fresh -> held (value kept, flagged) -> lost after hold_for
    assert {ReadingState.FRESH, ReadingState.HELD, ReadingState.LOST} <= states["silence"]
    assert states["after"] == {ReadingState.FRESH}  # fresh again once the faults are over, never held
    # no fault ever leaks a wrong value: every accepted sample carries the driven concentrations
    expected = tuple(expected_mppb(c, g) for c, g in zip(truth, (1, 10, 100, 100), strict=True))
    wrong = [s for s in samples if tuple(round(c * 1000) for c in s.measurement.conc) != expected]
    assert not wrong, (expected, wrong[:3])
    # offline replay of the raw log: the same samples, in order, and the same counts
    replayed_counters = LinkCounters()
    assert list(replay(log, stale_after=0.3, counters=replayed_counters)) == samples
    counters.discarded_bytes = 0
    assert replayed_counters == counters


def _phase(t: float) -> str:
    if 2.6 <= t < 3.8:
        return "silence"
    return "after" if t >= 6.2 else "other"
