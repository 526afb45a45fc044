"""The master's call order as data (:mod:`plumecosim.runtime.schedule`): the tables of a 3-component
chain under Gauss-Seidel and Jacobi are exactly the contract's lists, each entry's decimation
condition, and the master's Python loop making exactly the calls the table lists, step by step."""

from __future__ import annotations

from pathlib import Path

import pytest

from plumecosim.runtime.components import PythonComponent, VariableInfo
from plumecosim.runtime.master import FixedStepMaster
from plumecosim.runtime.schedule import Member, Operation, When, build_schedule
from plumecosim.runtime.system import load_system

CHAIN = [Member("a", has_inputs=False), Member("b"), Member("c")]  # a.y -> b.u, b.y -> c.u


def test_a_chain_under_gauss_seidel_is_set_step_get_per_component():
    schedule = build_schedule("gauss-seidel", CHAIN)
    assert schedule.table() == [
        ("a", "do_step"),
        ("a", "get_outputs"),
        ("b", "set_inputs"),
        ("b", "do_step"),
        ("b", "get_outputs"),
        ("c", "set_inputs"),
        ("c", "do_step"),
        ("c", "get_outputs"),
    ]
    assert schedule.order == ("a", "b", "c") and build_schedule("gauss_seidel", CHAIN) == schedule


def test_a_chain_under_jacobi_is_every_set_then_every_step_then_every_get():
    assert build_schedule("jacobi", CHAIN).table() == [
        ("b", "set_inputs"),
        ("c", "set_inputs"),
        ("a", "do_step"),
        ("b", "do_step"),
        ("c", "do_step"),
        ("a", "get_outputs"),
        ("b", "get_outputs"),
        ("c", "get_outputs"),
    ]


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_initialization_is_the_same_table_in_both_schemes(scheme):
    schedule = build_schedule(scheme, CHAIN)
    every = [(n, op) for op in ("setup", "enter_initialization") for n in "abc"]
    gets = [(n, "get_outputs") for n in "abc"]
    assert schedule.table(schedule.initialization) == every + gets
    assert schedule.table(schedule.sweep) == [("b", "set_inputs"), ("c", "set_inputs"), *gets]
    assert schedule.table(schedule.start) == [(n, "exit_initialization") for n in "abc"] + gets
    assert all(e.when is When.ALWAYS for e in schedule.initialization + schedule.sweep + schedule.start)


def test_decimation_conditions_starts_ends_and_every_step():
    members = [Member("a"), Member("b", decimation=3), Member("c", decimation=3, exchange_every_step=True)]
    schedule = build_schedule("gauss-seidel", members)
    when = {(e.component, e.operation.label): e.when.label for e in schedule.step}
    assert when == {
        ("a", "set_inputs"): "always",
        ("a", "do_step"): "always",
        ("a", "get_outputs"): "always",
        ("b", "set_inputs"): "starts",
        ("b", "do_step"): "starts",
        ("b", "get_outputs"): "ends",
        ("c", "set_inputs"): "always",
        ("c", "do_step"): "starts",
        ("c", "get_outputs"): "always",
    }
    due = {(e.component, e.operation.label): [k for k in range(7) if e.due(k)] for e in schedule.step}
    assert due[("b", "set_inputs")] == due[("b", "do_step")] == due[("c", "do_step")] == [0, 3, 6]
    assert due[("b", "get_outputs")] == [2, 5]  # read at the end of its step, held in between
    assert due[("c", "set_inputs")] == due[("c", "get_outputs")] == due[("a", "do_step")] == list(range(7))


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_events_on_outputs_override_right_after_the_get_at_every_base_step(scheme):
    members = [Member("a", has_inputs=False), Member("b", decimation=2, output_events=True)]
    schedule = build_schedule(scheme, members)
    at = schedule.index("b", Operation.OVERRIDE_OUTPUTS)
    assert schedule.table()[at - 1 : at + 1] == [("b", "get_outputs"), ("b", "override_outputs")]
    assert schedule.entry(at).when is When.ALWAYS and schedule.entry(at - 1).when is When.ENDS
    assert schedule.table(schedule.initialization)[-2:] == [("b", "get_outputs"), ("b", "override_outputs")]


def test_an_unknown_scheme_is_refused():
    with pytest.raises(ValueError, match="scheme 'seidel': expected 'gauss-seidel' or 'jacobi'"):
        build_schedule("seidel", CHAIN)


CALLS: list[tuple[str, str]] = []


class Logged(PythonComponent):
    """y = u + 1; every call the master makes is appended to ``CALLS``."""

    declared_variables = [
        VariableInfo("u", "Real", "input", "continuous", "1", 0.0),
        VariableInfo("y", "Real", "output", "continuous", "1", 0.0),
    ]

    def setup(self, start_time, stop_time, start_values):
        CALLS.append((self.name, "setup"))
        super().setup(start_time, stop_time, start_values)

    def enter_initialization(self):
        CALLS.append((self.name, "enter_initialization"))
        super().enter_initialization()

    def exit_initialization(self):
        CALLS.append((self.name, "exit_initialization"))
        super().exit_initialization()

    def initialize(self):
        pass

    def set_values(self, values):
        CALLS.append((self.name, "set_inputs"))
        super().set_values(values)

    def get_values(self, out):
        CALLS.append((self.name, "get_outputs"))
        super().get_values(out)

    def do_step(self, t, h):
        CALLS.append((self.name, "do_step"))
        self.values["y"] = self.values["u"] + 1


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_the_master_makes_exactly_the_calls_of_its_table(tmp_path: Path, scheme, monkeypatch):
    """A chain a -> b -> c, b decimated by 2 and c exchanged at every step: the calls of each base step
    are the table's due entries, in the table's order."""
    monkeypatch.syspath_prepend(str(Path(__file__).parent))
    path = tmp_path / "chain.toml"
    tables = {"a": "", "b": "decimation = 2\n", "c": "decimation = 2\nexchange_every_step = true\n"}
    path.write_text(
        f'connections = ["a.y -> b.u", "b.y -> c.u"]\n[experiment]\nstop = 0.6\nstep = 0.1\n'
        f'scheme = "{scheme}"\n'
        + "".join(
            f'[components.{n}]\npython = "test_schedule:Logged"\n{extra}' for n, extra in tables.items()
        )
    )
    master = FixedStepMaster(load_system(path))
    CALLS.clear()
    assert master.run().ok
    schedule = master._plan().schedule
    # a's input is unconnected: no set_inputs entry for it
    assert ("a", "set_inputs") not in schedule.table()
    expected = schedule.table(schedule.initialization)
    expected += schedule.table(schedule.sweep) * master.initialization_sweeps
    expected += schedule.table(schedule.start)
    for k in range(6):
        expected += [(e.component, e.operation.label) for e in schedule.step if e.due(k)]
    assert CALLS == expected
    assert CALLS.count(("b", "do_step")) == 3 and CALLS.count(("c", "get_outputs")) > 6
