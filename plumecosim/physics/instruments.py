"""The fluorometer equations of the Sensor FMU, callable from Python.

There is one source of these equations, ``models/sensor/fluorometer.c``: this module compiles it
with the FMUs' gcc line into a small shared library (:func:`plumecosim.paths.compiled_library`, cached
in :data:`plumecosim.paths.LIBRARY_DIR`) and calls it through ctypes, so a Python component (e.g.
hardware in the loop that produces the fluorometers' analog voltages) uses exactly what the FMU uses.

Examples
--------
>>> concentration_to_voltage(50.0, 10, 0.0)
2.5
>>> adc_code(2.5, 16, 6.144)
13333
>>> voltage_to_concentration(2.5, 10, 0.0)
50.0
"""

from __future__ import annotations

import ctypes
import functools

from plumecosim.errors import EXIT_BUILD_ERROR, PlumecosimError
from plumecosim.paths import MODELS_DIR, compiled_library

SOURCE_DIR = MODELS_DIR / "sensor"
V_MAX = 5.0
"""Top of the Cyclops-7 analog output, V."""
GAINS = (1, 10, 100)


class InstrumentError(PlumecosimError, RuntimeError):
    """The fluorometer library could not be built or loaded."""

    exit_code = EXIT_BUILD_ERROR


@functools.cache
def _library() -> ctypes.CDLL:
    source = SOURCE_DIR / "fluorometer.c"
    if not source.exists():
        raise InstrumentError(f"fluorometer source {source} not found (run plumecosim from its checkout)")
    path = compiled_library("fluorometer", [source], error=InstrumentError)
    lib = ctypes.CDLL(str(path))
    d, i, i_p = ctypes.c_double, ctypes.c_int, ctypes.POINTER(ctypes.c_int)
    signatures = {
        "fluor_scale": (d, [i]),
        "fluor_concentration_to_voltage": (d, [d, i, d, i_p]),
        "fluor_voltage_to_concentration": (d, [d, i, d, d, d]),
        "fluor_adc_lsb": (d, [i, d]),
        "fluor_adc_code": (ctypes.c_int32, [d, i, d, i_p]),
        "fluor_code_to_voltage": (d, [ctypes.c_int32, i, d]),
        "fluor_normal": (d, [ctypes.c_uint64, ctypes.c_uint32, ctypes.c_uint64]),
    }
    for name, (restype, argtypes) in signatures.items():
        function = getattr(lib, name)
        function.restype, function.argtypes = restype, argtypes
    return lib


def _check_gain(gain: int) -> None:
    if gain not in GAINS:
        raise ValueError(f"gain = {gain!r} must be one of {GAINS}")


def _check_adc(bits: int, adc_range: float) -> None:
    if not (isinstance(bits, int) and 8 <= bits <= 24):
        raise ValueError(f"adc_bits = {bits!r} must be an integer in 8..24")
    if not adc_range > 0:
        raise ValueError(f"adc_range = {adc_range!r} V must be positive")


def scale(gain: int) -> float:
    """Nominal calibration scale of a gain range, ppb/V (200, 20, 2 for gains 1, 10, 100)."""
    _check_gain(gain)
    return _library().fluor_scale(gain)


def concentration_to_voltage(c: float, gain: int, blank_voltage: float) -> float:
    """Analog output (V) for concentration ``c`` (ppb): ``blank + c / scale(gain)``, clipped to 0-5 V.

    The output is saturated when it equals :data:`V_MAX`.
    """
    _check_gain(gain)
    return _library().fluor_concentration_to_voltage(c, gain, blank_voltage, None)


def voltage_to_concentration(
    v: float, gain: int, blank_voltage: float, scale_error: float = 0.0, offset_error: float = 0.0
) -> float:
    """Concentration (ppb) from voltage ``v`` through a unit's calibration.

    ``c = scale(gain) * (1 + scale_error) * (v - blank_voltage) + offset_error``; no detection-limit
    clamp (the FMU clamps its reading afterwards).
    """
    _check_gain(gain)
    return _library().fluor_voltage_to_concentration(v, gain, blank_voltage, scale_error, offset_error)


def adc_lsb(bits: int, adc_range: float) -> float:
    """Volts per code of a bipolar ``bits``-bit ADC over ±``adc_range``: ``adc_range / 2**(bits - 1)``."""
    _check_adc(bits, adc_range)
    return _library().fluor_adc_lsb(bits, adc_range)


def adc_code(v: float, bits: int, adc_range: float) -> int:
    """ADC code of voltage ``v``: nearest integer of ``v / adc_lsb``, clamped to the code range."""
    _check_adc(bits, adc_range)
    return _library().fluor_adc_code(v, bits, adc_range, None)


def code_to_voltage(code: int, bits: int, adc_range: float) -> float:
    """Voltage (V) of an ADC code: ``code * adc_lsb(bits, adc_range)``."""
    _check_adc(bits, adc_range)
    return _library().fluor_code_to_voltage(code, bits, adc_range)


def normal(seed: int, stream: int, index: int) -> float:
    """Standard normal number of the FMU's counter-based generator for ``(seed, stream, index)``.

    The FMU uses stream ``16 * channel`` (white noise) and ``16 * channel + 1`` (drift) for
    fluorometer ``channel`` = 1..4, streams 80 and 96 for the current meter's u and v, and the
    sample index ``j`` as ``index``; ``seed`` is the FMU's Integer seed taken as a 64-bit value.
    """
    return _library().fluor_normal(seed & 0xFFFFFFFFFFFFFFFF, stream, index)
