"""``plumecosim verify``: does the level-curve controller converge, before anyone tunes it on the water?

Five checks, each from the casadi expressions of :mod:`plumecosim.physics.controller` (the
same ones the Controller FMU is generated from) and an exact plume solution:

1. ``level_set`` -- d/dt c(xhat(t), t) along each law variant's feed-forward, symbolically (the
   PDE substituted for ``c_t``; identity tested at random points) and on the plume along the
   ``c0`` level curve, with the level offset it leaves against the observer gain.
2. ``closed_loop`` -- Jacobian of the kinematic closed loop (offset point ``z``, observer point
   ``xhat``, heading ``psi``, the controller's command filter state ``f``; unicycle vessel, estimator
   fed by the four true readings; the ``|u_r|`` limit and the ``nu``/``omega`` clips in the
   expressions, with whether they are active at the operating points) at points along the level
   curve; eigenvalues named (tracking error normal/tangential, observer normal/tangential, heading,
   command filter normal/tangential) and judged.
3. ``sampled_loop`` -- the same loop as the Controller FMU runs it, sampled at the controller
   period (``control_tick`` with its filter, commands held, observer and vessel stepped exactly):
   largest stable period versus the configured one.
4. ``observability`` -- which of c, grad c, the Hessian and the Laplacian the four readings
   determine, conditioning, bias on quadratic fields, noise gain to gradient and command.
5. ``vessel_loop`` -- the sampled loop of check 3 driving the USV's own equations instead of a
   unicycle (hull, shaft lag, the controller's PI and shaft lead) on readings through the
   fluorometers' lag (:mod:`plumecosim.verify.vessel_loop`), judged at the configured gains, with its
   largest stable ``k2`` and controller period.

Each check's verdict is PASS, FAIL or NOT COVERED: :mod:`~plumecosim.verify.coverage` compares the
features of the real system a scenario runs (noise, calibration errors, the vessel's stirring, the
master's exchange, ...) with those each check's model includes (``docs/verify.md``). The robust
variant's checks 5 and 7 run its loop under the scenario's own conditions
(:mod:`~plumecosim.verify.scenario_loop`); the loops' casadi functions run compiled
(:mod:`~plumecosim.verify.compiled`).

Public API: :class:`VerifyConfig`, :func:`run_verify`, :func:`add_arguments`, :func:`main`, and
the exact plumes :class:`SteadySource`, :class:`GaussianPuff` with :func:`plume_from_dict`.

Modules: :mod:`~plumecosim.verify.config` (what to check, read from a scenario), one per check
(:mod:`~plumecosim.verify.level_set`, :mod:`~plumecosim.verify.closed_loop` for checks 2 and 3,
:mod:`~plumecosim.verify.observability`, :mod:`~plumecosim.verify.vessel_loop`), the shared loops
(:mod:`~plumecosim.verify.loops`), :mod:`~plumecosim.verify.run`, :mod:`~plumecosim.verify.report`,
:mod:`~plumecosim.verify.bounds` (check 5's edges for a study's heat maps) and
:mod:`~plumecosim.verify.command`.

May import: :mod:`plumecosim.errors`, :mod:`plumecosim.paths`, :mod:`plumecosim.physics`,
:mod:`plumecosim.toolchain`, :mod:`plumecosim.runtime`.
"""
