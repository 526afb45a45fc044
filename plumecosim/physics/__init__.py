"""Physics sources: every equation of the vessel, the controller, the plume's exact solutions and the
fluorometers, written once.

- :mod:`~plumecosim.physics.usv`: the USV's 3-DOF equations as casadi expressions (the USV FMU's C
  is generated from them).
- :mod:`~plumecosim.physics.controller`: the level-curve controller as casadi expressions (the
  Controller FMU's C is generated from them; verify differentiates them).
- :mod:`~plumecosim.physics.robust`: the controller's vessel-aware variant (``law_variant`` 2) as
  casadi expressions, designed on :mod:`~plumecosim.physics.usv`.
- :mod:`~plumecosim.physics.plume_exact`: the exact plume solutions the Plume FMU and verify are
  checked against.
- :mod:`~plumecosim.physics.instruments`: the Sensor FMU's fluorometer equations
  (``models/sensor/fluorometer.c``) called from Python.
- :mod:`~plumecosim.physics.signals`: measures of a recorded signal (the yaw-rate oscillation) that
  the runs' metrics and verify's loops share.

May import: :mod:`plumecosim.errors`, :mod:`plumecosim.paths`.
"""
