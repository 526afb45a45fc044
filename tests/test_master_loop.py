"""The master's stepping loop against a plain one written from the call-order contract
(:class:`~plumecosim.runtime.components.Component`, step 5): Case 1's results are equal bit for bit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from plumecosim.paths import DEFAULT_SCENARIO
from plumecosim.runtime.master import FixedStepMaster
from plumecosim.runtime.system import apply_overrides, load_system


class PlainMaster(FixedStepMaster):
    """The contract's loop without the master's plan: a fresh input array at every ``set_values``
    and a fresh, strided output array at every ``get_values`` (so the FMUs' values go through their
    own buffers, not straight into the master's array)."""

    def _loop_gauss_seidel(self, comps, t0, h, n_steps, observers):
        self._plain_loop(comps, t0, h, n_steps, observers, jacobi=False)

    def _loop_jacobi(self, comps, t0, h, n_steps, observers):
        self._plain_loop(comps, t0, h, n_steps, observers, jacobi=True)

    def _plain_loop(self, comps, t0, h, n_steps, observers, jacobi):
        for k in range(n_steps):
            t = t0 + k * h
            self.time, self.step_index = t, k
            phases = ["set", "step", "get"]
            if jacobi:
                for phase in phases:
                    for name, comp, d in comps:
                        self._phase(phase, name, comp, d, k, t, h)
            else:
                for name, comp, d in comps:
                    for phase in phases:
                        self._phase(phase, name, comp, d, k, t, h)
            self.time, self.step_index = t0 + (k + 1) * h, k + 1
            for observer in observers:
                observer.on_step(self.time, k + 1, self)

    def _phase(self, phase, name, comp, d, k, t, h):
        every = d > 1 and self.system.components[name].exchange_every_step
        if phase == "set" and self.set_names[name] and (k % d == 0 or every):
            comp.set_values(np.array(self._inputs(name)))
        elif phase == "step" and k % d == 0:
            comp.step(t, d * h)
        elif phase == "get" and ((k + 1) % d == 0 or every):
            out = np.zeros(2 * len(self.get_names[name]))[::2]
            comp.get_values(out)
            self.values[self.slices[name]] = out


def case1(tmp_path: Path, scheme: str, plume: str) -> Path:
    """Case 1 for 5 s, with the plume's ``plume`` lines (multirate) in its component table."""
    text = DEFAULT_SCENARIO.read_text().replace('"../fmus/', f'"{DEFAULT_SCENARIO.parent.parent / "fmus"}/')
    text = text.replace("[components.plume]\n", f"[components.plume]\n{plume}")
    path = tmp_path / "case1.toml"
    path.write_text(text)
    return apply_overrides(load_system(path), ["experiment.stop=5", f'experiment.scheme="{scheme}"'])


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("plume", ["", "decimation = 4\n", "decimation = 4\nexchange_every_step = true\n"])
def test_case1_results_equal_those_of_the_plain_loop_bit_for_bit(fmus, tmp_path, scheme, plume):
    system = case1(tmp_path, scheme, plume)
    ours, plain = FixedStepMaster(system).run(), PlainMaster(system).run()
    assert ours.ok and plain.ok, (ours.error, plain.error)
    assert len(ours.time) == 101 and np.array_equal(ours.time, plain.time)
    for name in ours.signals.dtype.names:
        assert np.array_equal(ours[name], plain[name], equal_nan=True), name
    assert np.ptp(ours["usv.y"]) > 3.0 and np.ptp(ours["plume.c[1]"]) > 1.0  # it compares a moving run


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_the_master_refills_one_input_array_per_component(fmus, tmp_path, scheme, monkeypatch):
    """What Component.set_values says: the same array at every call (so an FMU sets its inputs
    straight from it), refilled with the new inputs."""
    from plumecosim.runtime.components import FMUComponent

    passed: dict[str, list[np.ndarray]] = {}  # the arrays themselves: their ids are not reused
    firsts: dict[str, list[float]] = {}
    original = FMUComponent.set_values

    def spy(self, values):
        passed.setdefault(self.name, []).append(values)
        firsts.setdefault(self.name, []).append(float(values[0]))
        original(self, values)

    monkeypatch.setattr(FMUComponent, "set_values", spy)
    assert FixedStepMaster(case1(tmp_path, scheme, "")).run().ok
    assert sorted(passed) == ["controller", "plume", "sensor", "usv"]
    assert all(all(a is arrays[0] for a in arrays) and len(arrays) > 100 for arrays in passed.values())
    assert len(set(firsts["controller"])) > 10  # refilled: its first input (a reading) changes
