"""The co-simulation runtime: components, system files, the master and its observers.

- :mod:`~plumecosim.runtime.components`: the component contract
(:class:`~plumecosim.runtime.components.Component`,
  whose docstring is the master's call order), FMU and Python components.
- :mod:`~plumecosim.runtime.system`: system files (components, parameters, connections, recording).
- :mod:`~plumecosim.runtime.events`: time-triggered events (overrides of inputs and outputs: sensor faults).
- :mod:`~plumecosim.runtime.master`: the fixed-step master (Gauss-Seidel or Jacobi, decimation).
- :mod:`~plumecosim.runtime.schedule`: the master's call order as data (the tables its loops walk).
- :mod:`~plumecosim.runtime.results`: the recorder (CSV, netCDF) and the run's result.
- :mod:`~plumecosim.runtime.realtime`: real-time pacing.
- :mod:`~plumecosim.runtime.ssp`: export of a system as SSP or OSP for other masters.
- :mod:`~plumecosim.runtime.outdir`: a run's claim on its output folder.
- :mod:`~plumecosim.runtime.fmu_vetting`: checks of an FMU's library before it is loaded.
- :mod:`~plumecosim.runtime.json_output`: JSON with non-finite numbers as flagged nulls.

May import: :mod:`plumecosim.errors`, :mod:`plumecosim.paths`, :mod:`plumecosim.physics`,
:mod:`plumecosim.toolchain`.
"""
