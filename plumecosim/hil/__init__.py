"""Hardware in the loop: the PCFLU acquisition board (firmware, emulator) and its serial link.

Modules
-------
protocol
    NMEA-0183 style framing, XOR checksum, and the ``$PCFLU`` / ``$PCACK`` / ``$PCCMD`` sentences.
link
    :class:`~plumecosim.hil.link.SerialLink`, a background reader of a serial port or pty, and
    :func:`~plumecosim.hil.link.replay` of its raw log.
emulator
    :class:`~plumecosim.hil.emulator.EmulatedBoard`: the real firmware on simavr, UART as a pty.
faults
    :class:`~plumecosim.hil.faults.FaultProxy`: a pty proxy that injects line faults on a schedule.

The wire protocol is written down in ``hardware/protocol.md``, the pin map in ``hardware/wiring.md``.
:mod:`~plumecosim.hil.component` is the HIL Sensor as a co-simulation component.

May import: :mod:`plumecosim.errors`, :mod:`plumecosim.paths`, :mod:`plumecosim.physics`,
:mod:`plumecosim.toolchain`, :mod:`plumecosim.runtime`.
"""
