"""Reliability of the HIL protocol and serial link (issue 16): no valid sentence lost, no bad line made.

Property-based (hypothesis): the encoder refuses what the decoder rejects; the decoder raises only
ProtocolError on any bytes or str; the line splitter and the link over a pty decode every valid
sentence exactly once whatever noise precedes it and however it is split across reads.
"""

from __future__ import annotations

import math
import os
import threading
import time
import tty

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from plumecosim.hil import protocol
from plumecosim.hil.link import LineDecoder, LineSplitter, SerialLink
from plumecosim.hil.protocol import Ack, Measurement, ProtocolError


def _m(seq: int, conc: float = 1.0, **changes) -> Measurement:
    fields = dict(seq=seq, board_ms=100 * seq, conc=(conc,) * 4, gains=(1, 10, 100, 1), status=0)
    return Measurement(**{**fields, **changes})


# -- protocol ---------------------------------------------------------------------------------------


def test_frame_refuses_non_ascii_instead_of_replacing_it():
    """Failed on the old code: frame("PCCMD,RATE,é") sent "PCCMD,RATE,?" with a valid checksum."""
    with pytest.raises(protocol.FrameError, match="printable ASCII"):
        protocol.frame("PCCMD,RATE,\u00e9")


@pytest.mark.parametrize(
    "m",
    [
        _m(65536),
        _m(-1),
        _m(1, board_ms=2**32),
        _m(1, conc=math.nan),
        _m(1, conc=math.inf),
        _m(1, conc=1e7),
        _m(1, gains=(1, 10, 100, 5)),
        _m(1, status=0x10000),
        _m(1, status=-1),
        _m(1, status=1.5),
        _m(1.5),
    ],
    ids=[
        "seq",
        "seq<0",
        "ms",
        "nan",
        "inf",
        "conc",
        "gain",
        "status",
        "status<0",
        "status-float",
        "seq-float",
    ],
)
def test_encode_measurement_refuses_what_the_decoder_rejects(m):
    """Failed on the old code: each of these was encoded into a line that its own decoder rejected."""
    with pytest.raises(ProtocolError):
        protocol.encode_measurement(m)


@pytest.mark.parametrize("ack", [Ack("rate", True), Ack("RATE", False, "bad why"), Ack("TOOLONGNAME", True)])
def test_encode_ack_refuses_what_the_decoder_rejects(ack):
    """Failed on the old code: these acknowledgements were framed although decode rejects them."""
    with pytest.raises(ProtocolError):
        protocol.encode_ack(ack)


def test_decode_of_a_str_above_latin1_is_a_protocol_error():
    """Failed on the old code: decode("$PC\u20ac*00") raised UnicodeEncodeError, not a ProtocolError."""
    with pytest.raises(protocol.FrameError):
        protocol.decode("$PC\u20ac*00\r\n")


@given(st.text(max_size=120))
def test_decoder_only_raises_protocol_errors_on_arbitrary_str(text):
    try:
        protocol.decode(text)
    except ProtocolError:
        pass


@given(st.text(max_size=90))
def test_frame_output_is_a_frame_the_decoder_accepts_or_a_frame_error(body):
    try:
        line = protocol.frame(body)
    except protocol.FrameError:
        return
    assert protocol.unframe(line) == body


measurement_fields = st.builds(
    Measurement,
    seq=st.one_of(st.integers(-5, 70000), st.floats()),
    board_ms=st.integers(-5, 2**33),
    conc=st.tuples(*[st.floats(allow_nan=True, allow_infinity=True)] * 4),
    gains=st.tuples(*[st.sampled_from((0, 1, 10, 100, 1000))] * 4),
    status=st.integers(-5, 0x1FFFF),
)


@given(measurement_fields)
def test_encoded_measurements_always_decode(m):
    """Whatever the fields, encode_measurement either raises ProtocolError or emits a line decode accepts."""
    try:
        line = protocol.encode_measurement(m)
    except ProtocolError:
        return
    decoded = protocol.decode(line)
    assert decoded.seq == m.seq and decoded.gains == m.gains and decoded.status == m.status
    assert all(abs(a - b) <= 0.0005 + 1e-9 * abs(b) for a, b in zip(decoded.conc, m.conc, strict=True))


# -- line splitter (pure) -------------------------------------------------------------------------

noise = st.binary(max_size=600)
sentences = st.lists(st.tuples(noise, st.integers(1, 94)), min_size=1, max_size=6)


def _stream(parts: list[tuple[bytes, int]]) -> tuple[list[bytes], list[int]]:
    """Chunks (noise, sentence halves) and the sequence numbers of the sentences in them."""
    chunks, seqs = [], []
    for k, (junk, cut) in enumerate(parts, start=1):
        line = protocol.encode_measurement(_m(k))
        chunks += [junk + line[:cut], line[cut:]]
        seqs.append(k)
    return chunks, seqs


def _decoded_seqs(lines: list[bytes], decoder: LineDecoder) -> list[int]:
    seqs = []
    for line in lines:
        sample = decoder.feed(line, 0.0)
        if sample is not None and not isinstance(sample, Ack):
            seqs.append(sample.measurement.seq)
    return seqs


@settings(max_examples=300)
@given(sentences, st.data())
def test_splitter_keeps_every_sentence_after_any_noise_and_any_split(parts, data):
    chunks, sent = _stream(parts)
    stream = b"".join(chunks)
    # cut the stream again at random points: the reads of a serial port
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=8)))
    reads = [stream[a:b] for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True)]
    splitter, lines = LineSplitter(), []
    for read in reads:
        lines += splitter.feed(read)
    got = _decoded_seqs(lines, LineDecoder())
    assert [s for s in got if s in sent] == sent  # each once, in order


def test_splitter_keeps_a_sentence_split_after_400_bytes_of_noise():
    """Failed on the old code: more than 380 bytes without a newline were dropped with the sentence start."""
    line = protocol.encode_measurement(_m(7))
    splitter = LineSplitter()
    lines = splitter.feed(b"$" + b"x" * 400 + line[:20]) + splitter.feed(line[20:])
    assert _decoded_seqs(lines, LineDecoder()) == [7]


# -- the link over a pty ----------------------------------------------------------------------------


class _Pty:
    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)

    def close(self) -> None:
        os.close(self.master)
        os.close(self.slave)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sentences)
@example([(b"x" * 400, 20), (b"", 50)])
def test_link_over_a_pty_decodes_every_valid_sentence_once(parts):
    """Failed on the old code for noise over 380 bytes without a newline before a split sentence."""
    chunks, sent = _stream(parts)
    seen: list[int] = []
    lock = threading.Lock()

    def on_sample(sample) -> None:
        with lock:
            seen.append(sample.measurement.seq)

    pty = _Pty()
    try:
        with SerialLink(pty.path, on_sample=on_sample) as link:
            assert link.wait_connected(2.0)
            os.write(pty.master, b"$")  # the link discards what precedes the first '$' it sees
            for chunk in chunks:
                os.write(pty.master, chunk)
                time.sleep(0.005)  # separate reads, so the halves of a sentence arrive apart
            end = time.monotonic() + 3.0
            while time.monotonic() < end and [s for s in seen if s in sent] != sent:
                time.sleep(0.01)
    finally:
        pty.close()
    with lock:
        assert [s for s in seen if s in sent] == sent
