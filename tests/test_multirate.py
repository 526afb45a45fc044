"""A decimated component with ``exchange_every_step``: it steps every d base steps, its inputs are
set and its outputs read at every base step (the multirate plume: the sensors sample the held field)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from plumecosim.runtime.master import FixedStepMaster
from plumecosim.runtime.ssp import write_osp
from plumecosim.runtime.system import SystemFileError, load_system
from plumecosim.toolchain.build import FMUS_DIR, MODELS_DIR, build_model

SAMPLER = '''
from plumecosim.runtime.components import PythonComponent, VariableInfo


class HeldSampler(PythonComponent):
    """y = s + u, u fed through at once; s, the state, is the time it last stepped to (held between)."""

    declared_variables = [
        VariableInfo("u", "Real", "input", "continuous", "1", 0.0),
        VariableInfo("y", "Real", "output", "continuous", "1", 0.0),
        VariableInfo("steps", "Real", "output", "discrete", "1", 0.0),
    ]

    def initialize(self):
        self.s = self.time
        self.values["y"] = self.s + self.values["u"]

    def set_values(self, values):
        super().set_values(values)
        self.values["y"] = self.s + self.values["u"]

    def do_step(self, t, h):
        self.s = t + h
        self.values["steps"] += 1
        self.values["y"] = self.s + self.values["u"]
'''
H, T_LAG, N_STEPS, D = 0.01, 0.3, 40, 4


@pytest.fixture(scope="module")
def fmus() -> Path:
    build_model(MODELS_DIR / "lag")
    return FMUS_DIR


def sampler_system(folder: Path, scheme: str, every_step: bool) -> Path:
    (folder / "held_sampler.py").write_text(SAMPLER)
    path = folder / f"multirate_{scheme}_{every_step}.toml"
    path.write_text(f"""
connections = ["a.y -> s.u"]
[experiment]
stop = {N_STEPS * H!r}
step = {H}
scheme = "{scheme}"
[components.a]
fmu = "{FMUS_DIR / "Lag.fmu"}"
parameters = {{ T = {T_LAG}, u = 1.0 }}
[components.s]
python = "held_sampler:HeldSampler"
decimation = {D}
exchange_every_step = {str(every_step).lower()}
""")
    return path


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_outputs_follow_the_inputs_at_every_step_while_the_state_is_held(tmp_path, fmus, scheme):
    result = FixedStepMaster(load_system(sampler_system(tmp_path, scheme, True))).run()
    assert result.ok, result.error
    t = result.time
    k = np.arange(1, N_STEPS + 1)  # record k: after base step k - 1
    held = D * H * np.ceil(k / D)  # s: the end of the sampler's last step, taken at the multiples of D
    # Gauss-Seidel (a before s): the input of base step k - 1 is a.y at its end; Jacobi: at its start
    u_time = t[k] if scheme == "gauss-seidel" else t[k - 1]
    assert_allclose(result["s.y"][1:], held + (1 - np.exp(-u_time / T_LAG)), rtol=0, atol=1e-12)
    assert result["s.steps"][-1] == N_STEPS / D


def test_without_it_the_outputs_are_held_between_the_steps(tmp_path, fmus):
    result = FixedStepMaster(load_system(sampler_system(tmp_path, "gauss-seidel", False))).run()
    assert result.ok, result.error
    y = result["s.y"][:-1].reshape(-1, D)
    assert np.all(y == y[:, :1]) and len(np.unique(y[:, 0])) == N_STEPS / D  # read at its steps' ends only
    assert result["s.steps"][-1] == N_STEPS / D


def test_a_non_boolean_is_a_one_line_error_and_osp_refuses_it(tmp_path, fmus):
    path = sampler_system(tmp_path, "gauss-seidel", True)
    path.write_text(path.read_text().replace("exchange_every_step = true", 'exchange_every_step = "yes"'))
    expected = r"components\.s\.exchange_every_step: 'yes' is not allowed; expected true or false"
    with pytest.raises(SystemFileError, match=expected):
        load_system(path)
    lags = tmp_path / "lags.toml"
    lags.write_text(f"""
connections = ["a.y -> b.u"]
[experiment]
stop = 0.08
step = {H}
scheme = "jacobi"
[components.a]
fmu = "{FMUS_DIR / "Lag.fmu"}"
[components.b]
fmu = "{FMUS_DIR / "Lag.fmu"}"
decimation = 2
exchange_every_step = true
""")
    with pytest.raises(
        SystemFileError, match=r"components\.b\.exchange_every_step: cannot be written to an OSP"
    ):
        write_osp(load_system(lags), tmp_path / "osp")
