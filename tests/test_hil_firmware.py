"""PCFLU firmware: AVR build, portable-core C unit tests, and the C core against the Python protocol.

The portable core (hardware/firmware/pcflu_core.c) is compiled with the host gcc: its own C test
driver runs under AddressSanitizer/UBSan, and a shared library is driven through ctypes with
hypothesis (the C parser fed arbitrary bytes and mutated frames; C output decoded by Python).
"""

from __future__ import annotations

import ctypes
import re
import shutil
import subprocess

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plumecosim.hil import protocol
from plumecosim.hil.emulator import HARDWARE_DIR, toolchain_missing

FIRMWARE_DIR = HARDWARE_DIR / "firmware"
BUILD_DIR = FIRMWARE_DIR / "build"


def _make(*targets: str) -> subprocess.CompletedProcess[str]:
    result = subprocess.run(["make", "-C", str(FIRMWARE_DIR), *targets], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    return result


@pytest.fixture(scope="module")
def core() -> ctypes.CDLL:
    if shutil.which("gcc") is None:
        pytest.skip("host gcc not found (needed to compile the firmware's portable core)")
    _make("host")
    lib = ctypes.CDLL(str(BUILD_DIR / "libpcflu_core.so"))
    lib.pcflu_checksum.restype = ctypes.c_uint8
    lib.pcflu_checksum.argtypes = [ctypes.c_char_p, ctypes.c_size_t]
    lib.pcflu_parse_command.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.POINTER(Command)]
    lib.pcflu_format_measurement.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.POINTER(CMeasurement)]
    lib.pcflu_conc_mppb.restype = ctypes.c_int32
    lib.pcflu_conc_mppb.argtypes = [ctypes.c_int32, ctypes.c_int32, ctypes.c_int32, ctypes.c_uint8]
    lib.pcflu_adc_to_uv.restype = ctypes.c_int32
    lib.pcflu_adc_to_uv.argtypes = [ctypes.c_uint32, ctypes.c_uint8]
    return lib


class CMeasurement(ctypes.Structure):
    _fields_ = [
        ("seq", ctypes.c_uint16),
        ("board_ms", ctypes.c_uint32),
        ("conc_mppb", ctypes.c_int32 * 4),
        ("gain_index", ctypes.c_uint8 * 4),
        ("status", ctypes.c_uint16),
    ]


class Command(ctypes.Structure):
    _fields_ = [
        ("kind", ctypes.c_int),
        ("gain_index", ctypes.c_uint8 * 4),
        ("rate_hz", ctypes.c_uint8),
        ("blank_mv", ctypes.c_int32 * 4),
    ]


def _parse(core: ctypes.CDLL, line: bytes) -> int:
    command = Command()
    return core.pcflu_parse_command(line, len(line), ctypes.byref(command))


def test_portable_core_c_unit_tests_pass():
    if shutil.which("gcc") is None:
        pytest.skip("host gcc not found")
    result = _make("test")
    assert "OK (0 failures)" in result.stdout


@pytest.mark.hil
def test_firmware_builds_with_data_after_text():
    reason = toolchain_missing()
    if reason:
        pytest.skip(reason)
    _make()
    elf = BUILD_DIR / "pcflu.elf"
    assert elf.is_file()
    sections = subprocess.run(
        ["avr-objdump", "-h", str(elf)], capture_output=True, text=True, check=True
    ).stdout
    table = {
        m[0]: (int(m[1], 16), int(m[3], 16))
        for m in re.findall(r"\s\d+ (\.\w+)\s+(\w+)\s+(\w+)\s+(\w+)", sections)
    }
    text_size, _ = table[".text"]
    _, data_lma = table[".data"]
    # simavr loads .data right after .text: its load address must be exactly there (the .mmcu pitfall)
    assert data_lma == text_size
    assert text_size < 32 * 1024 - 512  # fits the ATmega328P flash, bootloader left free


# -- C core against the Python protocol ---------------------------------------------------------

milli = st.integers(-1_000_000, 1_000_000)


@settings(max_examples=300, deadline=None)
@given(
    seq=st.integers(0, 65535),
    board_ms=st.integers(0, 2**32 - 1),
    conc=st.lists(milli, min_size=4, max_size=4),
    gains=st.lists(st.integers(0, 2), min_size=4, max_size=4),
    status=st.integers(0, 0xFFFF),
)
def test_c_measurement_sentence_decodes_in_python_and_matches_python_encoder(
    core, seq, board_ms, conc, gains, status
):
    m = CMeasurement(seq, board_ms, (ctypes.c_int32 * 4)(*conc), (ctypes.c_uint8 * 4)(*gains), status)
    out = ctypes.create_string_buffer(96)
    n = core.pcflu_format_measurement(out, 96, ctypes.byref(m))
    line = out.raw[:n]
    decoded = protocol.decode(line)
    assert isinstance(decoded, protocol.Measurement)
    assert (decoded.seq, decoded.board_ms, decoded.status) == (seq, board_ms, status)
    assert [round(c * 1000) for c in decoded.conc] == conc
    assert list(decoded.gains) == [protocol.GAINS[g] for g in gains]
    assert protocol.encode_measurement(decoded) == line  # byte-identical encoders


@given(st.binary(max_size=120))
def test_c_checksum_equals_python_checksum(core, data):
    assert core.pcflu_checksum(data, len(data)) == protocol.checksum(data)


VALID_COMMANDS = [
    protocol.command_gain_auto(),
    protocol.command_gain_fixed([1, 10, 100, 10]),
    protocol.command_rate(5),
    protocol.command_blank(),
    protocol.command_blank([0.0, 0.025, 5.0, 1.234]),
]


@pytest.mark.parametrize("line", VALID_COMMANDS)
def test_c_parser_accepts_every_python_command(core, line):
    assert _parse(core, line) == 0


@settings(max_examples=1000, deadline=None)
@given(st.binary(max_size=200))
def test_c_parser_never_crashes_and_rejects_random_bytes(core, data):
    result = _parse(core, data)
    # random bytes are a valid command only if they happen to be a correctly framed one
    if result == 0:
        assert protocol.unframe(data).startswith("PCCMD,")
    else:
        assert result in (-1, -2, -3, -4, -5)


@pytest.mark.medium
@settings(max_examples=1000, deadline=None)
@given(st.sampled_from(VALID_COMMANDS), st.data())
def test_c_parser_rejects_every_single_byte_mutation(core, line, data):
    frame_end = line.index(b"*") + 3  # mutate within '$' .. 'HH' (the terminator is optional)
    position = data.draw(st.integers(0, frame_end - 1))
    value = data.draw(st.integers(0, 255).filter(lambda b: b != line[position]))
    mutated = line[:position] + bytes([value]) + line[position + 1 :]
    if position >= frame_end - 2 and bytes([value]).upper() == line[position : position + 1].upper():
        return  # the same hex digit in the other case is the same checksum
    assert _parse(core, mutated) != 0
    with pytest.raises(protocol.ProtocolError):
        protocol.decode(mutated)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(VALID_COMMANDS), st.data())
def test_c_parser_rejects_truncated_commands(core, line, data):
    cut = data.draw(st.integers(0, line.index(b"*") + 2))
    assert _parse(core, line[:cut]) != 0


def test_firmware_calibration_scale_is_the_sensor_models_scale():
    """The board's default calibration (pcflu_core.h) is the Sensor model's nominal scale at x1."""
    from plumecosim.physics.instruments import scale

    header = (FIRMWARE_DIR / "pcflu_core.h").read_text()
    mppb_per_v = int(re.search(r"#define PCFLU_DEFAULT_SCALE_MPPB_PER_V (\d+)L", header).group(1))
    assert mppb_per_v / 1000 == scale(1)


@settings(max_examples=300, deadline=None)
@given(
    counts=st.integers(0, 1023),
    blank_mv=st.integers(0, 5000),
    gain=st.integers(0, 2),
)
def test_c_calibration_equals_the_formula(core, counts, blank_mv, gain):
    uv = core.pcflu_adc_to_uv(4 * counts, 4)
    assert uv == (4 * counts * 5_000_000 + 2048) // 4096  # V = counts * 5 V / 1024, to the uV
    conc = core.pcflu_conc_mppb(uv, blank_mv * 1000, 200_000, gain)
    exact = 200.0 * (uv - blank_mv * 1000) / 1e6 / protocol.GAINS[gain] * 1000  # milli-ppb
    assert abs(conc - exact) <= 0.5 + 1e-9  # rounded to the nearest milli-ppb
