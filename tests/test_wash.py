"""The propellers' wash (``wash``, models/plume/readme.md, "The propellers' wash"): one jet's budget
against the jet theory it is built from, its direction, the mass it mixes down, the FMU state with
its parcels, and the hole Case 1's patrol digs (``scenarios/wash_case1.toml``, scripts/wash_figures.py)."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
from plume_driver import instantiate

from plumecosim.mission.plume_field import read_field

ROOT = Path(__file__).resolve().parent.parent
#: a near-uniform field of about 100 ppb: a puff far wider than the box (0.5 % across it)
UNIFORM = {
    "x_min": -20.0, "x_max": 20.0, "y_min": -10.0, "y_max": 10.0, "dx": 0.25, "k": 0.01,
    "boundary": 1, "spinup_time": 0.0, "release_rate": 0.0, "puff_mass": 100.0 * 2 * math.pi * 200.0**2,
    "puff_width": 200.0, "puff_x": 0.0, "puff_y": 0.0, "current_u0": 0.0, "current_v0": 0.0,
}  # fmt: skip
JET = {"wash": True, "wash_layer_depth": 100.0, "wash_emit_period": 0.5, "wash_thruster_y": 0.4}
STEP, THRUST = 0.5, 50.0
VESSEL = (10.0, 0.0)


@pytest.fixture(scope="module")
def plume_fmu(fmus: Path) -> Path:
    return fmus / "Plume.fmu"


def one_jet(fmu: Path, tmp_path: Path, thrust: float, wash: bool = True) -> tuple[float, np.ndarray, object]:
    """One port jet emitted in the first step (thrust, then none) by a vessel at rest at VESSEL heading
    east, run until the jet has ended: (mass mixed down, the final field, its Field)."""
    snapshots = tmp_path / f"jet{thrust:g}{wash}.bin"
    parameters = {
        **UNIFORM,
        **JET,
        "wash": wash,
        "snapshot_file": str(snapshots),
        "snapshot_interval": 50.0,
    }
    slave, refs = instantiate(fmu, parameters, 100.0)
    try:
        slave.setReal([refs["usv_x"], refs["usv_y"], refs["usv_psi"]], [*VESSEL, 0.0])
        t = 0.0
        for n in range(200):
            slave.setReal([refs["usv_thrust_port"]], [thrust if n == 0 else 0.0])
            slave.doStep(t, STEP)
            t += STEP
        mixed = slave.getReal([refs["mass_mixed_down"]])[0]
        slave.terminate()
    finally:
        slave.freeInstance()
    field, _ = read_field(snapshots)
    return mixed, np.array(field.c[-1]), field


def jet_theory(thrust: float) -> tuple[float, float, float]:
    """(V0, s0, s_end) of the readme's jet: efflux, zone of flow establishment, end."""
    d_p, end = 0.15, 0.1
    v0 = 1.59 * math.sqrt(abs(thrust) / 1025.0) / d_p
    s0 = 6.2 * 0.71 * d_p
    return v0, s0, v0 * s0 / end


def test_one_jet_mixes_down_what_its_entrainment_says_astern_of_the_thruster(plume_fmu: Path, tmp_path: Path):
    mixed, washed, field = one_jet(plume_fmu, tmp_path, THRUST)
    _, free, _ = one_jet(plume_fmu, tmp_path, THRUST, wash=False)
    v0, s0, s_end = jet_theory(THRUST)
    d0 = 0.71 * 0.15
    # W ds summed over the jet's life, times the field's ~100 ppb (0.5 % across the box); the
    # dilution is 1e-3 of the field at most (a 100 m layer), so linear to that
    taken = free - washed
    c_path = free[taken > 0.01 * taken.max()].mean()
    expected = c_path * 0.5 * (2 * math.pi * 0.081**2 * 6.2) * v0 * d0 * STEP * (s_end - s0) / 100.0
    assert mixed == pytest.approx(expected, rel=1e-3)
    assert taken.sum() * 0.25**2 == pytest.approx(mixed, rel=1e-9)  # what left the field is counted
    # the dilution per unit s is constant along the jet: its centroid halfway along it, astern
    x, y = np.meshgrid(field.x, field.y)
    centroid = (float((x * taken).sum() / taken.sum()), float((y * taken).sum() / taken.sum()))
    assert centroid[0] == pytest.approx(VESSEL[0] - 1.0 - 0.5 * (s0 + s_end), abs=0.5)
    assert centroid[1] == pytest.approx(0.4, abs=0.05)  # the port thruster, 0.4 m to port (north)


def test_reverse_thrust_sends_the_jet_ahead(plume_fmu: Path, tmp_path: Path):
    _, washed, field = one_jet(plume_fmu, tmp_path, -THRUST)
    _, free, _ = one_jet(plume_fmu, tmp_path, -THRUST, wash=False)
    taken = free - washed
    x = np.meshgrid(field.x, field.y)[0]
    assert float((x * taken).sum() / taken.sum()) > VESSEL[0] + 2.0


OUTPUTS = ("total_mass", "mass_mixed_down", "c[1]")


def drive(slave, refs: dict, first: int, last: int) -> list[tuple[float, ...]]:
    """Steps ``first`` to ``last`` (0.05 s each) of the vessel circling (radius 5 m, 1 m/s) with
    60 N / 40 N and its query point 1 on it: per step (total_mass, mass_mixed_down, c[1])."""
    pose = ("usv_x", "usv_y", "usv_psi", "usv_thrust_port", "usv_thrust_stbd", "query_x[1]", "query_y[1]")
    out = []
    for n in range(first, last):
        angle = 0.2 * n * 0.05
        x, y = 5 * math.cos(angle), 5 * math.sin(angle)
        slave.setReal([refs[v] for v in pose], [x, y, angle + math.pi / 2, 60.0, 40.0, x, y])
        slave.doStep(n * 0.05, 0.05)
        out.append(tuple(slave.getReal([refs[v] for v in OUTPUTS])))
    return out


CLOSED = {
    "x_min": -15.0, "x_max": 15.0, "y_min": -15.0, "y_max": 15.0, "dx": 0.25, "k": 1.2, "boundary": 1,
    "spinup_time": 0.0, "release_rate": 0.0, "puff_mass": 20000.0, "puff_width": 4.0, "scheme": 1,
    "transport_period": 0.2, "wash": True, "wash_layer_depth": 0.1,
}  # fmt: skip


def test_the_jets_mass_budget_closes_and_the_field_stays_positive(plume_fmu: Path, tmp_path: Path):
    snapshots = tmp_path / "closed.bin"
    slave, refs = instantiate(
        plume_fmu, {**CLOSED, "snapshot_file": str(snapshots), "snapshot_interval": 10.0}, 30.0
    )
    try:
        out = drive(slave, refs, 0, 600)
        slave.terminate()
    finally:
        slave.freeInstance()
    total, mixed = np.array([o[0] for o in out]), np.array([o[1] for o in out])
    field = read_field(snapshots)[0]
    assert mixed[-1] > 0.05 * total[-1]  # the jets took a share worth testing
    np.testing.assert_allclose(total + mixed, field.c[0].sum() * 0.25**2, rtol=1e-12)
    assert float(np.min(field.c)) >= 0.0


def test_the_jets_parcels_are_part_of_the_fmu_state(plume_fmu: Path):
    slave, refs = instantiate(plume_fmu, CLOSED, 15.0)
    try:
        drive(slave, refs, 0, 150)
        state = slave.getFMUstate()
        kept = drive(slave, refs, 150, 300)
        slave.setFMUstate(state)
        replayed = drive(slave, refs, 150, 300)
        slave.freeFMUstate(state)
        slave.terminate()
    finally:
        slave.freeInstance()
    assert kept == replayed  # the same bits: the parcels, their ring and clock came back
    assert kept[-1][1] > kept[0][1] > 0  # with parcels at work when the state was saved


def _script():
    spec = importlib.util.spec_from_file_location("wash_figures", ROOT / "scripts" / "wash_figures.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    return script


@pytest.mark.medium
def test_case1s_patrol_digs_the_visible_hole_in_60_s_as_the_readme_says(scenario_run):
    script = _script()
    figures = script.measure(
        lambda stem, overrides: scenario_run(stem, *overrides, keep=("field",))[1], long=False
    )
    t, free, washed, hole = figures["case1"]
    assert t[-1] == 60.0 and hole[-1] >= script.VISIBLE  # the calibration: visibly lower within 60 s
    assert np.all(washed <= free + 1e-9)  # a hole, never a heap
    metrics = scenario_run("wash_case1")[0]
    assert metrics["status"] == "ok"
    block = script._block_module()
    committed = block.committed(script.README.read_text(), script.START, script.END)
    rows = [line for line in committed.splitlines() if line.startswith("| Case 1,")]
    measured = [
        line for line in script.block(figures, long=False).splitlines() if line.startswith("| Case 1,")
    ]
    assert len(rows) == 3 and block.differences("\n".join(rows), "\n".join(measured), block.last_digit) == []


def test_verify_says_no_model_covers_the_propellers_jets():
    # verify's models have no jets: on the wash case every verdict is NOT COVERED, never PASS.
    from plumecosim.paths import SCENARIOS_DIR
    from plumecosim.runtime.system import load_system
    from plumecosim.verify.coverage import MODELS, scenario_features

    features = scenario_features(load_system(SCENARIOS_DIR / "wash_case1.toml"))
    assert features["propeller_jets"] == {"propeller_diameter": 0.15, "layer_depth": 0.06, "clean_share": 0.5}
    assert "propeller_jets" not in scenario_features(load_system(SCENARIOS_DIR / "paper_case1.toml"))
    assert not any("propeller_jets" in included for included in MODELS.values())


def test_the_wash_case_records_the_mass_its_jets_mix_down(scenario_run):
    import xarray as xr

    _, folder = scenario_run("wash_case1")
    with xr.open_dataset(folder / "results.nc", decode_times=False) as results:
        mixed, total = results["plume_mass_mixed_down"].values, results["plume_total_mass"].values
    assert mixed[0] == 0 and np.all(np.diff(mixed) >= 0) and mixed[-1] > 0.05 * total[-1]


def test_a_scenario_puts_the_jets_on_the_hulls_propellers():
    from plumecosim.mission.scenario import prepare_scenario
    from plumecosim.paths import SCENARIOS_DIR

    system = prepare_scenario(SCENARIOS_DIR / "wash_case1.toml", "", ["usv.hull_separation=1.1"])
    assert float(system.parameter("plume", "wash_thruster_y")) == pytest.approx(0.55)
    fed = {(c.source, c.output, c.input) for c in system.connections if c.target == "plume"}
    assert {("usv", "psi", "usv_psi"), ("usv", "thrust_port", "usv_thrust_port")} <= fed
    assert ("usv", "thrust_stbd", "usv_thrust_stbd") in fed
