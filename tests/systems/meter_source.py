"""A Python component with a length output (unit m), for the unit-mismatch check of system files."""

from plumecosim.runtime.components import PythonComponent, VariableInfo


class MeterSource(PythonComponent):
    """Constant position output ``x = x_set`` in metres."""

    declared_variables = [
        VariableInfo("x_set", "Real", "parameter", "fixed", "m", 1.0, description="the position"),
        VariableInfo("x", "Real", "output", "discrete", "m", 0.0, description="position output"),
    ]

    def initialize(self) -> None:
        self.values["x"] = self.values["x_set"]

    def do_step(self, t: float, h: float) -> None:
        self.values["x"] = self.values["x_set"]
