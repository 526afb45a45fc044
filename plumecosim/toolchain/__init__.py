"""The FMU toolchain: from ``models/<name>/`` to a real FMI 2.0 Co-Simulation FMU.

- :mod:`~plumecosim.toolchain.model_table`: a model's variable table (``model.toml``), the one
  source of its ``modelDescription.xml`` and its C value references.
- :mod:`~plumecosim.toolchain.build`: code generation, compilation and packaging.
- ``fmi_c/``: the one FMI 2.0 glue layer in C shared by every model, and the model interface.

May import: :mod:`plumecosim.errors`, :mod:`plumecosim.paths`, :mod:`plumecosim.physics`.
"""
