"""The Plume FMU against exact solutions and invariants, run through the real FMU with fmpy."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import zipfile
from math import ceil, floor
from pathlib import Path

import numpy as np
import pytest
from plume_driver import PlumeRun, instantiate, run_plume

from plumecosim.mission.metrics import distance_to_level_curve
from plumecosim.mission.plume_field import read_field, read_snapshots
from plumecosim.physics.plume_exact import GaussianPuff, SteadySource


@pytest.fixture(scope="module")
def plume_fmu(fmus: Path) -> Path:
    return fmus / "Plume.fmu"


# ------------------------------------------------------------------------------- exact puff ----

SCHEMES = {"explicit": 0, "adi": 1}  # the values of the parameter `scheme`

PUFF = {"k": 1.2, "u": 0.1, "v": 0.05, "width": 2.0, "mass": 1.0e4, "x": -3.0, "y": -1.5, "duration": 60.0}


def puff_run(
    fmu: Path, dx: float, tmp_path: Path, side: float = 120.0, scheme: str = "explicit"
) -> tuple[np.ndarray, np.ndarray, PlumeRun]:
    """Puff started as the exact puff of age width^2/(2k); return (numerical, exact) fields at the end.

    A 120 m box keeps the mass lost through the edges by t0 + 60 s far below the discretization error
    measured here (an 80 m box does not: its edge error would dominate).
    """
    snapshots = tmp_path / f"puff_{dx}.bin"
    parameters = {
        "x_min": -side / 2, "x_max": side / 2, "y_min": -side / 2, "y_max": side / 2, "dx": dx,
        "min_feature_size": 2 * dx, "k": PUFF["k"], "release_rate": 0.0, "spinup_time": 0.0,
        "puff_mass": PUFF["mass"], "puff_x": PUFF["x"], "puff_y": PUFF["y"], "puff_width": PUFF["width"],
        "current_u0": PUFF["u"], "current_v0": PUFF["v"], "snapshot_file": str(snapshots),
        "snapshot_interval": PUFF["duration"], "scheme": SCHEMES[scheme],
    }  # fmt: skip
    run = run_plume(fmu, parameters, PUFF["duration"], 1.0)
    assert run.error is None, run.messages
    field_ = read_snapshots(snapshots)
    age0 = PUFF["width"] ** 2 / (2 * PUFF["k"])
    x, y = np.meshgrid(field_.x.values, field_.y.values)
    puff = GaussianPuff(
        PUFF["mass"], PUFF["k"], (PUFF["u"], PUFF["v"]),
        PUFF["x"] - PUFF["u"] * age0, PUFF["y"] - PUFF["v"] * age0, t_release=-age0,
    )  # fmt: skip
    exact = puff.concentration(x, y, PUFF["duration"])
    assert field_.time.values.tolist() == [0.0, PUFF["duration"]]
    return field_.c.values[-1], exact, run


@pytest.fixture(scope="module", params=list(SCHEMES))
def puff_errors(plume_fmu: Path, tmp_path_factory, request) -> dict[float, tuple[float, float, float]]:
    """(relative L2 error, relative peak error, min/peak) of the puff at t0 + 60 s per dx, per scheme."""
    tmp_path = tmp_path_factory.mktemp("puff")
    errors = {}
    for dx in (1.0, 0.5, 0.25):
        c, exact, _ = puff_run(plume_fmu, dx, tmp_path, scheme=request.param)
        errors[dx] = (
            float(np.linalg.norm(c - exact) / np.linalg.norm(exact)),
            float(abs(c.max() / exact.max() - 1)),
            float(c.min() / c.max()),
        )
    return errors


def test_puff_matches_exact_solution_at_default_resolution(puff_errors):
    # The task's bounds: relative L2 < 1 %, peak < 2 % (the errors: models/plume/readme.md, Accuracy).
    l2, peak, lowest = puff_errors[0.25]
    assert l2 < 0.01
    assert peak < 0.02
    assert lowest >= -1e-12


def test_puff_converges_at_second_order(puff_errors):
    # Second order; 1.8 leaves room for round-off and splitting terms without accepting a first-order
    # scheme (order 1).
    for coarse, fine in ((1.0, 0.5), (0.5, 0.25)):
        order = np.log2(puff_errors[coarse][0] / puff_errors[fine][0])
        assert order > 1.8, f"order {order:.2f} between dx = {coarse} and {fine}"
    assert all(lowest >= -1e-12 for _, _, lowest in puff_errors.values())


# ----------------------------------------------------------------------- steady point source ----


@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_steady_point_source_matches_bessel_solution(plume_fmu: Path, scheme: str, tmp_path: Path):
    k, u, v, rate = 0.5, 0.4, 0.3, 100.0  # Pe = 0.5 /m, current not along a grid axis
    snapshots = tmp_path / "steady.bin"
    parameters = {
        "x_min": -15.0, "x_max": 35.0, "y_min": -15.0, "y_max": 35.0, "k": k, "release_rate": rate,
        "source_x": 0.0, "source_y": 0.0, "spinup_time": 0.0, "current_u0": u, "current_v0": v,
        "snapshot_file": str(snapshots), "snapshot_interval": 200.0, "scheme": SCHEMES[scheme],
    }  # fmt: skip
    # 200 s is 25 times the approach time scale 4k/|v|^2 = 8 s of the transient to the steady state.
    run = run_plume(plume_fmu, parameters, 200.0, 1.0)
    assert run.error is None, run.messages
    field_ = read_snapshots(snapshots)
    x, y = np.meshgrid(field_.x.values, field_.y.values)
    c, exact = field_.c.values[-1], SteadySource(rate, k, (u, v)).concentration(x, y)
    r = np.hypot(x, y)
    ring = (r >= 2.0) & (r <= 10.0)  # from 8 cells off the source to well inside the domain
    # Relative L2 over the ring, and pointwise where c > 1 % of the ring's peak (worst on the steep
    # upstream side, c ~ exp(-r), where the limiter's error is largest); bounds: the errors when they
    # were set (git log) with a margin.
    assert np.linalg.norm(c[ring] - exact[ring]) / np.linalg.norm(exact[ring]) < 0.01
    dense = ring & (exact > 0.01 * exact[ring].max())
    assert np.max(np.abs(c[dense] - exact[dense]) / exact[dense]) < 0.06
    assert c.min() >= -1e-12 * c.max()


# ------------------------------------------------------------------------------------- mass ----

SMALL = {"x_min": -10.0, "x_max": 10.0, "y_min": -10.0, "y_max": 10.0, "spinup_time": 0.0}


@pytest.mark.parametrize("scheme", list(SCHEMES))
@pytest.mark.parametrize("boundary", [1, 2], ids=["closed", "periodic"])
def test_closed_and_periodic_boundaries_conserve_mass(
    plume_fmu: Path, boundary: int, scheme: str, tmp_path: Path
):
    snapshots = tmp_path / "field.bin"
    parameters = {
        **SMALL, "boundary": boundary, "release_rate": 50.0, "source_x": -2.0, "source_y": 1.0,
        "source_drift_u": 0.05, "source_off_time": 20.0, "puff_mass": 500.0, "puff_x": 3.0, "puff_width": 1.5,
        "current_u0": 0.3, "current_v0": -0.2, "current_turn_rate": 0.02, "vessel_mixing": True,
        "snapshot_file": str(snapshots), "snapshot_interval": 5.0, "scheme": SCHEMES[scheme],
    }  # fmt: skip
    # The vessel sits near the source and pushes hard: the mixing term is exercised too.
    inputs = {"usv_x": -1.0, "usv_y": 0.5, "usv_thrust": 80.0}
    run = run_plume(plume_fmu, parameters, 40.0, 0.5, inputs)
    assert run.error is None, run.messages
    initial = run.outputs["total_mass"][0]
    assert initial == pytest.approx(500.0, rel=1e-3)  # sampled Gaussian of width 6 dx
    expected = initial + np.array(run.outputs["mass_released"])
    # Round-off only: every update is a difference of shared face fluxes (or a symmetric stencil).
    np.testing.assert_allclose(run.outputs["total_mass"], expected, rtol=1e-12, atol=0)
    assert run.last("mass_released") == pytest.approx(50.0 * 20.0, rel=1e-12)
    assert max(map(abs, run.outputs["mass_out"])) == 0.0
    c = read_snapshots(snapshots).c.values
    assert c.min() >= -1e-12 * c.max()


@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_a_transport_period_gives_at_its_ends_the_field_of_steps_of_that_period(
    plume_fmu: Path, scheme: str, tmp_path: Path
):
    # No prop-wash: each period is the advance a step of that length does, so at the periods' ends
    # (the snapshots, every 1 s) the two runs have the same bits.
    parameters = {
        **SMALL, "boundary": 0, "release_rate": 50.0, "source_x": -2.0, "source_drift_u": 0.05,
        "puff_mass": 500.0, "puff_x": 3.0, "puff_width": 1.5, "current_u0": 0.3, "current_v0": -0.2,
        "current_turn_rate": 0.02, "snapshot_interval": 1.0, "scheme": SCHEMES[scheme],
    }  # fmt: skip
    files = []
    for period, step in ((0.0, 1.0), (1.0, 0.25)):
        files.append(tmp_path / f"field_{period}.bin")
        run = run_plume(
            plume_fmu, {**parameters, "transport_period": period, "snapshot_file": str(files[-1])}, 8.0, step
        )
        assert run.error is None, run.messages
    assert files[0].read_bytes() == files[1].read_bytes()


def test_a_transport_period_far_below_the_step_fails_the_step_with_a_message(plume_fmu: Path):
    parameters = {**SMALL, "source_x": -2.0, "scheme": SCHEMES["adi"], "transport_period": 1e-6}
    run = run_plume(plume_fmu, parameters, 1.0, 0.5)
    assert run.error is not None and len(run.time) == 1
    assert any(
        "transport_period = 1e-06 s is too short for the step of 0.5 s; expected 0 (every step) or at least"
        in message
        for message in run.messages
    ), run.messages


def test_a_transport_period_with_the_prop_wash_every_step_conserves_mass(plume_fmu: Path):
    parameters = {
        **SMALL, "boundary": 1, "release_rate": 50.0, "source_x": -2.0, "puff_mass": 500.0, "puff_x": 3.0,
        "puff_width": 1.5, "current_u0": 0.3, "current_v0": -0.2, "vessel_mixing": True,
        "scheme": SCHEMES["adi"], "transport_period": 1.5,
    }  # fmt: skip
    run = run_plume(plume_fmu, parameters, 12.0, 0.25, {"usv_x": -1.0, "usv_y": 0.5, "usv_thrust": 80.0})
    assert run.error is None, run.messages
    expected = run.outputs["total_mass"][0] + np.array(run.outputs["mass_released"])
    np.testing.assert_allclose(run.outputs["total_mass"], expected, rtol=1e-12, atol=0)
    released = np.array(run.outputs["mass_released"])
    # the source's mass of a period comes in the step reaching its middle: 0.75 s, 2.25 s, ...
    assert released[2] == 0 and released[3] == released[8] == pytest.approx(50.0 * 1.5, rel=1e-12)
    assert released[9] == pytest.approx(50.0 * 3.0, rel=1e-12)
    assert released[-1] == pytest.approx(50.0 * 12.0, rel=1e-12)


@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_open_boundaries_account_for_the_mass_that_leaves(plume_fmu: Path, scheme: str, tmp_path: Path):
    snapshots = tmp_path / "field.bin"
    parameters = {
        **SMALL, "release_rate": 50.0, "source_x": 5.0, "puff_mass": 800.0, "puff_x": -6.0, "puff_y": 2.0,
        "puff_width": 1.5, "current_u0": 0.3, "current_v0": -0.1, "current_turn_rate": 0.01,
        "snapshot_file": str(snapshots), "snapshot_interval": 10.0, "scheme": SCHEMES[scheme],
    }  # fmt: skip
    run = run_plume(plume_fmu, parameters, 40.0, 1.0)
    assert run.error is None, run.messages
    total, out, released = (np.array(run.outputs[n]) for n in ("total_mass", "mass_out", "mass_released"))
    assert out[-1] > 0.3 * (total[0] + released[-1])  # a test of the accounting, so much must leave
    # mass in + released = mass in domain + mass out, to round-off of the summed boundary fluxes.
    np.testing.assert_allclose(total + out, total[0] + released, rtol=1e-12)
    c = read_snapshots(snapshots).c.values
    assert c.min() >= -1e-12 * c.max()


def test_spinup_grows_the_plume_before_the_start(plume_fmu: Path):
    parameters = {
        **SMALL, "boundary": 1, "release_rate": 20.0, "source_x": 0.0, "spinup_time": 30.0, "current_u0": 0.1,
    }  # fmt: skip
    run = run_plume(plume_fmu, parameters, 2.0, 1.0, {"query_x[1]": 0.0})
    assert run.error is None, run.messages
    # Closed box: all that was released during the spin-up is there at t0; accounting restarts at t0.
    assert run.outputs["total_mass"][0] == pytest.approx(20.0 * 30.0, rel=1e-12)
    assert run.outputs["mass_released"][0] == 0.0
    assert run.last("mass_released") == pytest.approx(20.0 * 2.0, rel=1e-12)


def test_vessel_mixing_dilutes_the_plume_at_the_vessel(plume_fmu: Path):
    base = {
        **SMALL, "boundary": 1, "k": 0.1, "release_rate": 0.0, "puff_mass": 1000.0, "puff_width": 3.0,
        "current_u0": 0.0, "vessel_mixing_k": 2.0, "vessel_mixing_radius": 1.5,
    }  # fmt: skip
    inputs = {"usv_x": 0.0, "usv_y": 0.0, "usv_thrust": 50.0, "query_x[1]": 0.0, "query_x[2]": 6.0}
    calm = run_plume(plume_fmu, {**base, "vessel_mixing": False}, 10.0, 1.0, inputs)
    stirred = run_plume(plume_fmu, {**base, "vessel_mixing": True}, 10.0, 1.0, inputs)
    assert calm.error is None and stirred.error is None
    # k = 0.1 m2/s plus 2 m2/s at the vessel: the peak under the vessel drops by 20 % in 10 s,
    # while 4 radii (6 m) away the field changes by less than half as much.
    assert stirred.last("c[1]") < 0.85 * calm.last("c[1]")
    assert abs(stirred.last("c[2]") / calm.last("c[2]") - 1) < 0.5 * (
        1 - stirred.last("c[1]") / calm.last("c[1]")
    )
    assert stirred.last("total_mass") == pytest.approx(calm.last("total_mass"), rel=1e-12)


def global_mixing_reference(
    c: np.ndarray, x: np.ndarray, y: np.ndarray, k: float, k_e: float, radius: float,
    vessel: tuple[float, float], duration: float, diffusion_number: float,
) -> np.ndarray:  # fmt: skip
    """The prop-wash treatment the Plume FMU had before its windowed sub-cycling, in numpy (closed box).

    One explicit flux-form step for ``div((k + k_v) grad c)`` on the whole grid, its step set by the
    largest diffusivity ``k + k_e`` (diffusion number ``diffusion_number``), ``k_v`` on the faces of the
    cells within 3 radii of the vessel (the same faces as the FMU's window). A small diffusion number
    gives the semi-discrete solution; 0.245 is the old scheme's own step.
    """
    dx = x[1] - x[0]
    (ny, nx), (xu, yu), reach = c.shape, vessel, 3 * radius
    i0, i1 = max(floor((xu - reach - x[0]) / dx), 0), min(ceil((xu + reach - x[0]) / dx), nx - 1)
    j0, j1 = max(floor((yu - reach - y[0]) / dx), 0), min(ceil((yu + reach - y[0]) / dx), ny - 1)
    xx, yy = np.meshgrid(x, y)
    east, north = np.full((ny, nx - 1), k), np.full((ny - 1, nx), k)
    k_east = k_e * np.exp(-((xx[:, :-1] + dx / 2 - xu) ** 2 + (yy[:, :-1] - yu) ** 2) / radius**2)
    k_north = k_e * np.exp(-((xx[:-1] - xu) ** 2 + (yy[:-1] + dx / 2 - yu) ** 2) / radius**2)
    east[j0 : j1 + 1, i0:i1] += k_east[j0 : j1 + 1, i0:i1]
    north[j0:j1, i0 : i1 + 1] += k_north[j0:j1, i0 : i1 + 1]
    n = ceil(duration * (k + k_e) / (diffusion_number * dx * dx))
    east, north, c = east * (duration / n) / dx**2, north * (duration / n) / dx**2, c.copy()
    for _ in range(n):
        f_east, f_north = east * np.diff(c, axis=1), north * np.diff(c, axis=0)
        c[:, :-1] += f_east
        c[:, 1:] -= f_east
        c[:-1] += f_north
        c[1:] -= f_north
    return c


@pytest.mark.parametrize(
    ("vessel", "puff"),
    [((0.4, -0.3), (0.0, 0.0)), ((9.6, -9.9), (8.0, -8.0)), ((30.0, 0.0), (8.0, -8.0))],
    ids=["inside", "in-a-corner", "off-the-grid"],
)
@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_windowed_vessel_mixing_conserves_mass_and_matches_the_global_treatment(
    plume_fmu: Path, vessel: tuple[float, float], puff: tuple[float, float], scheme: str, tmp_path: Path
):
    snapshots = tmp_path / "field.bin"
    k, k_e, radius, duration, step = 0.1, 2.0, 1.0, 5.0, 0.5
    parameters = {
        **SMALL, "boundary": 1, "k": k, "release_rate": 0.0, "puff_mass": 1000.0, "puff_x": puff[0],
        "puff_y": puff[1], "puff_width": 1.5, "current_u0": 0.0, "vessel_mixing": True,
        "vessel_mixing_k": k_e, "vessel_mixing_radius": radius, "snapshot_file": str(snapshots),
        "snapshot_interval": duration, "scheme": SCHEMES[scheme],
    }  # fmt: skip
    inputs = {"usv_x": vessel[0], "usv_y": vessel[1], "usv_thrust": 50.0}  # k_e = 2 m2/s
    run = run_plume(plume_fmu, parameters, duration, step, inputs)
    assert run.error is None, run.messages
    field_ = read_snapshots(snapshots)
    start, end = field_.c.values
    # Every update is a difference of shared face fluxes: the mass is kept to round-off.
    assert end.sum() == pytest.approx(start.sum(), rel=1e-13)
    assert end.min() >= 0.0
    x, y = field_.x.values, field_.y.values
    semi_discrete = global_mixing_reference(start, x, y, k, k_e, radius, vessel, duration, 0.02)
    old = global_mixing_reference(start, x, y, k, k_e, radius, vessel, duration, 0.245)
    change = np.linalg.norm(semi_discrete - start)
    assert change > 0.05 * np.linalg.norm(start)  # the mixing and the diffusion do change the field
    # Relative to the change over the run. The windowed treatment (Strang: half of the prop-wash term, the
    # uniform diffusion in 4 sub-steps of k dt / dx^2 = 0.2 per 0.5 s step, the other half) against the
    # semi-discrete solution (off the grid the error is the explicit uniform step's own time error); the
    # bound is well below what doubling k_e or no mixing moves the solution by (the figures when it was
    # set: git log; models/plume/readme.md's table).
    assert np.linalg.norm(end - semi_discrete) < 1e-2 * change
    assert np.linalg.norm(end - old) < 1e-2 * change


# --------------------------------------------------------------------------- the adi scheme ----

# Paper Case 1's plume (scenarios/paper_case1.toml) with the vessel held in it, pushing 180 N.
CASE1_PLUME = {
    "source_x": 0.0, "source_y": 0.0, "release_rate": 400.0, "spinup_time": 120.0, "k": 1.2,
    "current_u0": -0.06, "current_v0": 0.08, "vessel_mixing": True, "vessel_mixing_thrust": 200.0,
    "snapshot_interval": 5.0,
}  # fmt: skip
CASE1_VESSEL = {"usv_x": 3.0, "usv_y": -4.0, "usv_thrust": 180.0, "query_x[1]": 3.0, "query_y[1]": -4.0}
# sha256 of the snapshot file of 10 s of that run at 0.05 s steps with the explicit scheme, recorded with
# main's Plume.fmu before the adi scheme existed (gcc 12, glibc 2.36, x86-64; libm's exp and cos enter).
EXPLICIT_CASE1_SHA256 = "c58e55bc1233837e041a5706b7689f1016a5b4bb3a696e0727aa9991897fecea"


def test_the_explicit_scheme_gives_the_bits_it_gave_before_the_adi_scheme(plume_fmu: Path, tmp_path: Path):
    snapshots = tmp_path / "field.bin"
    parameters = {**CASE1_PLUME, "scheme": SCHEMES["explicit"], "snapshot_file": str(snapshots)}
    run = run_plume(plume_fmu, parameters, 10.0, 0.05, CASE1_VESSEL)
    assert run.error is None, run.messages
    assert hashlib.sha256(snapshots.read_bytes()).hexdigest() == EXPLICIT_CASE1_SHA256


def test_adi_results_do_not_depend_on_the_thread_count(plume_fmu: Path, tmp_path: Path):
    # 1000 x 1000 cells: at the size from which the adi scheme uses its threads; a puff at the east edge
    # so that mass leaves (the outflow is summed over the blocks the threads share)
    parameters = {
        "x_min": -125.0, "x_max": 125.0, "y_min": -125.0, "y_max": 125.0, "spinup_time": 0.0,
        "release_rate": 50.0, "source_x": 2.0, "puff_mass": 500.0, "puff_x": 122.0, "puff_width": 1.5,
        "current_v0": -0.1, "vessel_mixing": True, "scheme": SCHEMES["adi"], "snapshot_interval": 3.0,
    }  # fmt: skip
    fields, outputs = [], []
    for threads in (1, 2, 3):
        snapshots = tmp_path / f"field_{threads}.bin"
        parameters_here = {**parameters, "threads": threads, "snapshot_file": str(snapshots)}
        run = run_plume(plume_fmu, parameters_here, 3.0, 1.0, {"usv_x": 1.0, "usv_thrust": 100.0})
        assert run.error is None, run.messages
        fields.append(snapshots.read_bytes())
        outputs.append(run.outputs)
    assert outputs[0]["mass_out"][-1] > 1.0
    assert fields[0] == fields[1] == fields[2]
    assert outputs[0] == outputs[1] == outputs[2]  # the masses too


@pytest.mark.parametrize(("spinup_time", "step", "redone"), [(120.0, 1.0, False), (0.0, 2.0, True)])
def test_adi_keeps_the_point_source_field_positive(
    plume_fmu: Path, spinup_time: float, step: float, redone: bool, tmp_path: Path
):
    # The sharpest field the scenarios make: Case 1's point source, after its spin-up at 1 s macro steps
    # (k dt / dx^2 = 19.2), and from the source's start at 2 s steps (38, the spin-up's own step). A
    # Peaceman-Rachford step is positive for any field only up to 1; above, an interval whose step leaves a
    # negative value is redone in 2, 4, ... steps: none is redone at 1 s, some are at 2 s (``redone``).
    snapshots = tmp_path / "field.bin"
    parameters = {**CASE1_PLUME, "scheme": SCHEMES["adi"], "spinup_time": spinup_time,
                  "snapshot_file": str(snapshots), "snapshot_interval": step}  # fmt: skip
    slave, vr = instantiate(plume_fmu, {**parameters, **CASE1_VESSEL}, 10 * step)
    for n in range(10):
        slave.doStep(n * step, step)
    substeps = slave.getInteger([vr["substeps"]])[0]
    slave.terminate()
    slave.freeInstance()
    c = read_snapshots(snapshots).c.values
    assert c.min() >= 0.0
    assert c.max() > 100.0  # at the source
    assert (substeps > 10) == redone, substeps


def test_the_plume_is_compiled_with_openmp(plume_fmu: Path):
    with zipfile.ZipFile(plume_fmu) as fmu:
        binary = fmu.read("binaries/linux64/Plume.so")
    assert b"libgomp.so" in binary  # its NEEDED entry: the model table's cflags reached the compiler


# --------------------------------------------------------------------- outputs and FMU state ----


def test_current_output_turns_at_the_given_rate(plume_fmu: Path):
    parameters = {
        **SMALL,
        "release_rate": 0.0,
        "current_u0": 0.3,
        "current_v0": 0.1,
        "current_turn_rate": 0.05,
    }
    run = run_plume(plume_fmu, parameters, 10.0, 0.5)
    angle = 0.05 * np.array(run.time)
    np.testing.assert_allclose(
        run.outputs["current_u"], 0.3 * np.cos(angle) - 0.1 * np.sin(angle), atol=1e-15
    )
    np.testing.assert_allclose(
        run.outputs["current_v"], 0.3 * np.sin(angle) + 0.1 * np.cos(angle), atol=1e-15
    )


def test_sampling_is_bilinear_with_direct_feedthrough(plume_fmu: Path, tmp_path: Path):
    snapshots = tmp_path / "field.bin"
    parameters = {**SMALL, "release_rate": 30.0, "source_x": -3.0, "snapshot_file": str(snapshots),
                  "snapshot_interval": 3.0}  # fmt: skip
    slave, vr = instantiate(plume_fmu, parameters, 3.0)
    for n in range(3):
        slave.doStep(float(n), 1.0)
    points = [(-2.1, 0.3), (0.05, -0.4), (4.9, 1.7), (25.0, 0.0)]  # the last one is outside
    refs = [vr[f"c[{i}]"] for i in range(1, 5)]
    before = slave.getReal(refs)
    slave.setReal([vr[f"query_x[{i}]"] for i in range(1, 5)], [p[0] for p in points])
    slave.setReal([vr[f"query_y[{i}]"] for i in range(1, 5)], [p[1] for p in points])
    after = slave.getReal(refs)  # no doStep in between: the sample follows the inputs at once
    slave.terminate()
    slave.freeInstance()
    field_ = read_snapshots(snapshots).isel(time=-1)
    expected = [float(field_.c.interp(x=x, y=y)) if abs(x) < 9.875 else 0.0 for x, y in points]
    assert before != after
    np.testing.assert_allclose(after, expected, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("period", [0.0, 3.0])
@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_fmu_state_restore_repeats_the_run_exactly(plume_fmu: Path, scheme: str, period: float):
    parameters = {
        **SMALL,
        "release_rate": 30.0,
        "source_x": -3.0,
        "current_turn_rate": 0.03,
        "scheme": SCHEMES[scheme],
        "transport_period": period,  # 3 s: the state is taken inside a period (its middle at 4.5 s)
    }
    slave, vr = instantiate(plume_fmu, parameters, 10.0)
    refs = [vr[n] for n in ("c[1]", "total_mass", "mass_out", "mass_released")]
    slave.setReal([vr["query_x[1]"]], [0.0])
    for n in range(4):
        slave.doStep(float(n), 1.0)
    state = slave.getFMUstate()
    for n in range(4, 8):
        slave.doStep(float(n), 1.0)
    first = slave.getReal(refs)
    slave.setFMUstate(state)
    for n in range(4, 8):
        slave.doStep(float(n), 1.0)
    second = slave.getReal(refs)
    slave.freeFMUstate(state)
    slave.terminate()
    slave.freeInstance()
    assert first[0] > 0
    assert first == second  # bit for bit: the whole field and its accounting were restored


# --------------------------------------------------------------------------- bad parameters ----


@pytest.mark.parametrize(
    ("parameters", "message"),
    [
        ({"dx": 0.0}, "parameter dx = 0 must be finite and positive"),
        ({"k": -1.0}, "parameter k = -1 must be finite and positive"),
        ({"x_min": float("nan")}, "parameter x_min = nan must be finite"),
        ({"source_x": 50.0}, "the source must lie inside the domain"),
        ({"dx": 0.4}, "min_feature_size = 0.5 must be >= 2*dx"),
        ({"dx": 0.3, "min_feature_size": 0.6}, "must divide the domain"),
        ({"boundary": 7}, "parameter boundary = 7 must be one of 0 (open), 1 (closed), 2 (periodic)"),
        ({"scheme": 3}, "parameter scheme = 3 must be one of 0 (explicit), 1 (adi)"),
        ({"threads": 0}, "parameter threads = 0 must be"),
        ({"puff_mass": 10.0, "current_u0": 1.0}, "domain too small for the run"),
        (
            {"snapshot_file": "/nonexistent/dir/x.bin"},
            "snapshot_file = '/nonexistent/dir/x.bin' cannot be opened",
        ),
    ],
)
def test_bad_parameters_fail_with_a_message(plume_fmu: Path, parameters: dict, message: str):
    run = run_plume(plume_fmu, {**SMALL, "source_x": 0.0, **parameters}, 60.0, 1.0)
    assert run.error is not None
    assert any(message in text for text in run.messages), run.messages


# -------------------------------------------------------------- the vessel's level curve ----


def _vessel_run(fmu: Path, parameters: dict, stop_time: float, step: float, path) -> dict[str, np.ndarray]:
    """Step the Plume FMU with the vessel at ``path(t) = (x, y, thrust)``; the vessel outputs at each
    communication point (after the inputs of that time are set)."""
    slave, vr = instantiate(fmu, parameters, stop_time)
    names = ("c_vessel", "grad_x_vessel", "grad_y_vessel", "level_distance")
    out: dict[str, list] = {n: [] for n in ("time", "x", "y", "level_found", *names)}
    n_steps = round(stop_time / step)
    for n in range(n_steps + 1):
        t = n * step
        x, y, thrust = path(t)
        slave.setReal([vr["usv_x"], vr["usv_y"], vr["usv_thrust"]], [x, y, thrust])
        for name, value in zip(names, slave.getReal([vr[m] for m in names]), strict=True):
            out[name].append(value)
        out["level_found"].append(slave.getBoolean([vr["level_found"]])[0])
        out["time"].append(t), out["x"].append(x), out["y"].append(y)
        if n < n_steps:
            slave.doStep(t, step)
    slave.terminate()
    slave.freeInstance()
    return {k: np.asarray(v) for k, v in out.items()}


#: The exact puff's level curves are circles: the level of the vessel test and the error bounds of its
#: signed distance (m), of c at the vessel (over the peak) and of its gradient (over the largest
#: gradient on the path), per scheme, from t = 10 s on
LEVEL_PUFF = {"level": 5.0, "distance": {"explicit": 1e-2, "adi": 2e-2}, "c": 3e-3, "gradient": 7e-3}


@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_the_distance_to_the_level_curve_c_and_gradient_at_the_vessel_match_the_exact_puff(
    plume_fmu: Path, scheme: str
):
    side, level = 120.0, LEVEL_PUFF["level"]
    parameters = {
        "x_min": -side / 2, "x_max": side / 2, "y_min": -side / 2, "y_max": side / 2, "k": PUFF["k"],
        "release_rate": 0.0, "spinup_time": 0.0, "puff_mass": PUFF["mass"], "puff_x": PUFF["x"],
        "puff_y": PUFF["y"], "puff_width": PUFF["width"], "current_u0": PUFF["u"], "current_v0": PUFF["v"],
        "scheme": SCHEMES[scheme], "level": level,
    }  # fmt: skip
    # across the puff from the south-west to the north-east: outside, inside, outside
    out = _vessel_run(plume_fmu, parameters, 60.0, 1.0, lambda t: (-28.0 + 0.9 * t, -20.0 + 0.6 * t, 0.0))
    age0 = PUFF["width"] ** 2 / (2 * PUFF["k"])
    puff = GaussianPuff(
        PUFF["mass"], PUFF["k"], (PUFF["u"], PUFF["v"]),
        PUFF["x"] - PUFF["u"] * age0, PUFF["y"] - PUFF["v"] * age0, t_release=-age0,
    )  # fmt: skip
    late = out["time"] >= 10.0
    t, x, y = out["time"][late], out["x"][late], out["y"][late]
    tau = t - puff.t_release
    peak = PUFF["mass"] / (4 * np.pi * PUFF["k"] * tau)
    radius = np.sqrt(4 * PUFF["k"] * tau * np.log(peak / level))
    exact = np.hypot(x - puff.x_s - PUFF["u"] * tau, y - puff.y_s - PUFF["v"] * tau) - radius
    c, grad = zip(*[puff.sample(px, py, pt)[:2] for px, py, pt in zip(x, y, t, strict=True)], strict=True)
    c, grad = np.array(c), np.array(grad)
    measured = np.column_stack([out["grad_x_vessel"][late], out["grad_y_vessel"][late]])
    assert out["level_found"].all()
    assert exact.min() < -5 and exact.max() > 5  # the path crosses the curve twice
    assert np.max(np.abs(out["level_distance"][late] - exact)) < LEVEL_PUFF["distance"][scheme]
    assert np.max(np.abs(out["c_vessel"][late] - c)) < LEVEL_PUFF["c"] * peak.min()
    assert np.max(np.abs(measured - grad)) < LEVEL_PUFF["gradient"] * np.hypot(*grad.T).max()


def test_the_level_contour_rebuilt_on_the_prop_wash_window_is_the_full_trace_of_each_field(
    plume_fmu: Path, tmp_path: Path
):
    """With the transport in periods and the prop-wash every step, the contour is traced again on the
    whole grid after a period and on the window's squares after the other steps: at every snapshot
    (some after a period, some not), the distance is contourpy's on the snapshot's field."""
    snapshots = tmp_path / "field.bin"
    parameters = {
        "x_min": -20.0, "x_max": 20.0, "y_min": -20.0, "y_max": 20.0, "source_x": 0.0, "source_y": 0.0,
        "release_rate": 400.0, "spinup_time": 120.0, "current_u0": -0.06, "current_v0": 0.08,
        "vessel_mixing": True, "vessel_mixing_thrust": 200.0, "scheme": 1, "transport_period": 0.2,
        "level": 50.0, "snapshot_file": str(snapshots), "snapshot_interval": 0.35,
    }  # fmt: skip
    out = _vessel_run(
        plume_fmu, parameters, 10.0, 0.05, lambda t: (7.5 * np.cos(t / 5), 7.5 * np.sin(t / 5), 150.0)
    )
    field_, _ = read_field(snapshots)
    times, distance = distance_to_level_curve(field_, 50.0, out["time"], out["x"], out["y"])
    at = np.searchsorted(out["time"], times - 1e-9)
    assert len(times) > 20 and out["level_found"].all()
    assert out["level_distance"].min() < 0 < out["level_distance"].max()  # the vessel crosses the curve
    np.testing.assert_allclose(np.abs(out["level_distance"][at]), distance, rtol=0, atol=1e-12)


def test_the_level_outputs_without_a_curve_and_when_off(plume_fmu: Path):
    """No contour (the level above the whole field): level_found false, the distance the domain's
    diagonal, positive outside; level = 0: off, distance 0."""
    parameters = {**SMALL, "release_rate": 30.0, "source_x": -3.0}
    diagonal = float(np.hypot(20.0, 20.0))
    for level, distance, found in ((1e6, diagonal, False), (0.0, 0.0, False), (0.01, None, True)):
        out = _vessel_run(plume_fmu, {**parameters, "level": level}, 3.0, 1.0, lambda t: (5.0, 5.0, 0.0))
        assert (out["level_found"][1:] == found).all()  # at t = 0 the field is still empty
        if distance is not None:
            assert np.all(out["level_distance"] == distance)
        assert np.all(out["c_vessel"] < 1e6)


# ------------------------------------------------------------------------- reference result ----

REFERENCE_POINTS = [(0.0, 0.0), (6.0, 3.0), (10.0, 3.0), (6.0, -7.0)]
REFERENCE_CSV = Path(__file__).resolve().parent.parent / "models" / "plume" / "reference_puff.csv"


def reference_puff_run(fmu: Path) -> list[list[float]]:
    """Rows (time, c[1..4], total_mass, mass_out, c_exact[1..4]) of the reference puff run, every 5 s."""
    parameters = {
        "x_min": -60.0, "x_max": 60.0, "y_min": -60.0, "y_max": 60.0, "k": PUFF["k"], "release_rate": 0.0,
        "spinup_time": 0.0, "puff_mass": PUFF["mass"], "puff_x": 0.0, "puff_y": 0.0,
        "puff_width": PUFF["width"], "current_u0": PUFF["u"], "current_v0": PUFF["v"],
        "scheme": SCHEMES["explicit"],
    }  # fmt: skip
    inputs = {}
    for i, (x, y) in enumerate(REFERENCE_POINTS, start=1):
        inputs[f"query_x[{i}]"], inputs[f"query_y[{i}]"] = x, y
    run = run_plume(fmu, parameters, PUFF["duration"], 1.0, inputs)
    assert run.error is None, run.messages
    age0 = PUFF["width"] ** 2 / (2 * PUFF["k"])
    rows = []
    for n, t in enumerate(run.time):
        if round(t) % 5:
            continue
        exact = [
            float(GaussianPuff(PUFF["mass"], PUFF["k"], (PUFF["u"], PUFF["v"]), -PUFF["u"] * age0,
                               -PUFF["v"] * age0, t_release=-age0).concentration(np.array(x), np.array(y), t))
            for x, y in REFERENCE_POINTS
        ]  # fmt: skip
        values = [run.outputs[f"c[{i}]"][n] for i in range(1, 5)]
        rows.append([t, *values, run.outputs["total_mass"][n], run.outputs["mass_out"][n], *exact])
    return rows


def test_reference_result_is_reproduced_and_exact(plume_fmu: Path):
    table = np.loadtxt(REFERENCE_CSV, delimiter=",", skiprows=1)
    rows = np.array(reference_puff_run(plume_fmu))
    # The CSV keeps 12 significant digits; a change of the scheme shows up far above that.
    np.testing.assert_allclose(rows[:, :7], table[:, :7], rtol=1e-10, atol=1e-9)
    # Against the exact puff at the points where c > 1 ppb, from t0 + 5 s: 0.5 % (the task's bound). At t0
    # the bilinear sampling of the 2 m wide initial puff alone is off by up to 1.8 %, so t0 is left out.
    model, exact = table[1:, 1:5], table[1:, 7:11]
    dense = exact > 1.0
    assert dense.sum() > 20
    assert np.max(np.abs(model[dense] / exact[dense] - 1)) < 0.005


# ------------------------------------------------------------------- an independent master ----

LIBCOSIM_SCRIPT = r"""
import json, sys
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave

log_output_level(CosimLogLevel.ERROR)
fmu, reals, integers = sys.argv[1], json.loads(sys.argv[2]), json.loads(sys.argv[3])
n_steps, step = int(sys.argv[4]), float(sys.argv[5])
execution = CosimExecution.from_step_size(round(step * 1e9))
index = execution.add_local_slave(CosimLocalSlave(fmu_path=fmu, instance_name="plume"))
refs = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
for name, value in reals.items():
    execution.real_initial_value(index, refs[name], value)
for name, value in integers.items():
    execution.integer_initial_value(index, refs[name], value)
observer = CosimObserver.create_last_value()
execution.add_observer(observer)
execution.step(n_steps)
names = ["c[1]", "total_mass"]
print(json.dumps(dict(zip(names, observer.last_real_values(index, [refs[n] for n in names])))))
"""


def test_plume_runs_in_libcosim_like_in_fmpy(plume_fmu: Path):
    pytest.importorskip("libcosimpy")
    reals = {**SMALL, "release_rate": 20.0, "source_x": -2.0, "puff_mass": 300.0, "query_x[1]": 1.0}
    integers = {"boundary": 1}
    # In a subprocess: libcosim takes the process down on a broken FMU.
    done = subprocess.run(
        [sys.executable, "-c", LIBCOSIM_SCRIPT, str(plume_fmu), json.dumps(reals), json.dumps(integers), "20",
         "0.5"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    cosim = json.loads(done.stdout.strip().splitlines()[-1])
    parameters = {**{k: v for k, v in reals.items() if "query" not in k}, **integers}
    run = run_plume(plume_fmu, parameters, 10.0, 0.5, {"query_x[1]": 1.0})
    assert run.error is None, run.messages
    # Same binary, same call sequence: identical to round-off.
    assert cosim["c[1]"] == pytest.approx(run.last("c[1]"), rel=1e-12)
    assert cosim["total_mass"] == pytest.approx(300.0 + 20.0 * 10.0, rel=1e-3)


@pytest.mark.parametrize("scale", [1e-3, 1.0, 250.0, 3e5])
def test_the_compact_field_file_keeps_each_value_within_its_stated_bound(tmp_path, scale):
    """FieldNetcdf's compact c (multiples of FIELD_STEP as float32, zlib) against the values given:
    within field_error_bound of them, and the bound in the file; NaN stays NaN."""
    import netCDF4

    from plumecosim.mission.plume_field import FieldNetcdf, field_error_bound

    rng = np.random.default_rng(1)
    x, y = np.arange(8.0), np.arange(6.0)
    c = scale * rng.random((3, 6, 8))
    c[1, 2, 3] = np.nan
    writer = FieldNetcdf(tmp_path / "f.nc", x, y, 1.0)
    writer.append(np.array([0.0, 1.0]), c[:2])
    writer.append(np.array([2.0]), c[2:])
    writer.close()
    with netCDF4.Dataset(tmp_path / "f.nc") as nc:
        stored = nc["c"][:].filled(np.nan).astype(np.float64)
        bound = float(nc["c"].error_bound_ppb)
    assert bound == field_error_bound(np.nanmax(c))
    assert np.isnan(stored[1, 2, 3]) and np.isnan(stored).sum() == 1
    assert np.nanmax(np.abs(stored - c)) <= bound
