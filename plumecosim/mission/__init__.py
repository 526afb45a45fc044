"""The mission: plume-tracking scenarios, their metrics, the plume field and the figures.

- :mod:`~plumecosim.mission.scenario`: run a scenario (a system file with a ``[scenario]`` table).
- :mod:`~plumecosim.mission.metrics`: the mission metrics of a run.
- :mod:`~plumecosim.mission.domain`: leaving the plume's box (status ``left_domain``) and whether a
  scenario's box holds its mission (``plumecosim validate``).
- :mod:`~plumecosim.mission.plume_field`: the Plume FMU's field snapshots.
- :mod:`~plumecosim.mission.plots`: the figures and the animation.
- :mod:`~plumecosim.mission.workers`: a run's figures and ``plume_field.nc`` made in forked child
  processes while it simulates.
- :mod:`~plumecosim.mission.disk`: a run on a disk that may fill: the field stopped when space runs
  low, the outputs kept in the order of their value.

May import: :mod:`plumecosim.errors`, :mod:`plumecosim.paths`, :mod:`plumecosim.physics`,
:mod:`plumecosim.toolchain`, :mod:`plumecosim.runtime`.
"""
