"""Currents from files (issue 28, item 3): the CF netCDF read and checked in Python
(plumecosim.mission.currents), the field in the Plume FMU (current_file: bilinear in space, linear
in time, a Courant number per face), and the tidal scenario. Through the real FMU with fmpy."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import netCDF4
import numpy as np
import plume_driver
import pytest
from plume_driver import PlumeRun

from plumecosim.mission.currents import (
    EARTH_RADIUS,
    CurrentField,
    CurrentFileError,
    TidalCurrent,
    read_current_file,
    write_current_netcdf,
)
from plumecosim.mission.plume_field import read_snapshots
from plumecosim.mission.scenario import prepare_scenario
from plumecosim.paths import SCENARIOS_DIR
from plumecosim.physics.plume_exact import GaussianPuff
from plumecosim.runtime.results import signals_from_netcdf

ROOT = Path(__file__).resolve().parent.parent
OUTPUTS = ("total_mass", "mass_out", "mass_released", "current_u", "current_v")


@pytest.fixture(scope="module")
def plume_fmu(fmus: Path) -> Path:
    return fmus / "Plume.fmu"


def run_plume(fmu: Path, parameters: dict, stop: float, step: float, inputs: dict | None = None) -> PlumeRun:
    """The Plume FMU from 0 to ``stop`` on a fixed step (``plume_driver.run_plume``): this file's
    outputs over time, the sub-step count at the end, ``error`` and ``messages`` (the log)."""
    return plume_driver.run_plume(
        fmu, parameters, stop, step, inputs, reals=OUTPUTS, final_integers=("substeps",)
    )


def field_file(tmp_path: Path, name: str, x, y, time, u, v) -> Path:
    """``u``, ``v`` (callables of (t, y, x) grids, or numbers) as the FMU's current file."""
    x, y, time = (np.asarray(a, float) for a in (x, y, time))
    t3, y3, x3 = np.meshgrid(time, y, x, indexing="ij")
    values = [
        np.broadcast_to(np.asarray(f(t3, y3, x3) if callable(f) else f, float), t3.shape) for f in (u, v)
    ]
    return CurrentField(x, y, time, *(np.ascontiguousarray(a) for a in values), name).fmu_file(tmp_path)


SMALL = {"x_min": -20.0, "x_max": 20.0, "y_min": -20.0, "y_max": 20.0, "dx": 0.5, "min_feature_size": 1.0}


# ------------------------------------------------------------------------ the FMU's field ----


@pytest.mark.parametrize("scheme", [0, 1], ids=["explicit", "adi"])
def test_a_divergence_free_tidal_field_with_shear_conserves_mass_to_round_off(
    plume_fmu: Path, scheme: int, tmp_path: Path
):
    # Periodic box, u = U cos(wt) + S sin(2 pi y / L), v = V sin(wt) + S cos(2 pi x / L): divergence-free
    # and periodic; a puff and a source. The update is a difference of shared face fluxes, so the mass
    # is the initial plus the released to round-off (1e-12 relative, as the uniform current's test).
    w, side = 2 * math.pi / 40.0, 40.0
    axis = np.linspace(-20.0, 20.0, 41)
    currents = field_file(
        tmp_path, "tidal", axis, axis, np.arange(0.0, 31.0, 2.0),
        lambda t, y, x: 0.3 * np.cos(w * t) + 0.2 * np.sin(2 * np.pi * y / side),
        lambda t, y, x: 0.2 * np.sin(w * t) + 0.2 * np.cos(2 * np.pi * x / side),
    )  # fmt: skip
    snapshots = tmp_path / "field.bin"
    parameters = {
        **SMALL, "boundary": 2, "scheme": scheme, "k": 0.3, "spinup_time": 0.0, "release_rate": 20.0,
        "source_x": 2.0, "source_y": -1.0, "puff_mass": 500.0, "puff_x": -3.0, "puff_width": 1.5,
        "current_file": str(currents), "snapshot_file": str(snapshots), "snapshot_interval": 5.0,
    }  # fmt: skip
    run = run_plume(plume_fmu, parameters, 30.0, 0.5)
    assert run["error"] is None, run["messages"]
    expected = run["total_mass"][0] + run["mass_released"]
    np.testing.assert_allclose(run["total_mass"], expected, rtol=1e-12, atol=0)
    assert run["mass_released"][-1] == pytest.approx(20.0 * 30.0, rel=1e-12)
    assert np.all(run["mass_out"] == 0.0)
    c = read_snapshots(snapshots).c.values
    assert c.min() >= -1e-12 * c.max()  # positive (the limited fluxes at Courant numbers <= 0.8)


def test_open_boundaries_account_for_the_mass_a_varying_field_carries_out(plume_fmu: Path, tmp_path: Path):
    # A shear u = 0.4 + 0.02 y carrying a puff out of the east edge, with a reversing v: the mass that
    # leaves is summed (initial + released = in the domain + out, to round-off).
    axis = np.linspace(-20.0, 20.0, 5)
    currents = field_file(
        tmp_path, "shear", axis, axis, [0.0, 60.0],
        lambda t, y, x: 0.4 + 0.02 * y, lambda t, y, x: 0.1 - t / 150.0,
    )  # fmt: skip
    parameters = {
        **SMALL, "k": 0.5, "spinup_time": 0.0, "release_rate": 0.0, "puff_mass": 500.0, "puff_x": 6.0,
        "puff_width": 2.0, "current_file": str(currents),
    }  # fmt: skip
    run = run_plume(plume_fmu, parameters, 30.0, 1.0)
    assert run["error"] is None, run["messages"]
    assert run["mass_out"][-1] > 0.2 * run["total_mass"][0]
    np.testing.assert_allclose(run["total_mass"] + run["mass_out"], run["total_mass"][0], rtol=1e-12, atol=0)


@pytest.mark.parametrize("scheme", [0, 1], ids=["explicit", "adi"])
def test_a_puff_in_a_uniform_time_varying_current_is_the_exact_puff_carried_by_its_integral(
    plume_fmu: Path, scheme: int, tmp_path: Path
):
    # u(t) = 0.2 cos(wt), v(t) = 0.15 sin(wt) on nodes every 2 s (the FMU interpolates linearly in
    # time, so the displacement is the trapezoidal integral over the nodes, exact for the
    # interpolant). The field is the exact Gaussian puff moved by that displacement: the same
    # bounds as the uniform current's puff test (relative L2 < 1 %, peak < 2 %; test_plume.py), and
    # its centroid within 1e-2 m (half a per cent of the 2.1 m displacement in y) of the displacement:
    # a sweep moves the first moment by the sum of its fluxes, which is the Courant number times the
    # mass but for the limiter's corrections (the time integral itself is exact: the intervals'
    # midpoints sample the linear pieces).
    k, width, mass, stop, w = 1.2, 2.0, 1.0e4, 40.0, 2 * math.pi / 60.0
    nodes = np.arange(0.0, stop + 1e-9, 2.0)
    u_nodes, v_nodes = 0.2 * np.cos(w * nodes), 0.15 * np.sin(w * nodes)
    currents = field_file(
        tmp_path, "swing", [-40.0, 40.0], [-40.0, 40.0], nodes,
        lambda t, y, x: 0.2 * np.cos(w * t), lambda t, y, x: 0.15 * np.sin(w * t),
    )  # fmt: skip
    snapshots = tmp_path / "puff.bin"
    parameters = {
        "x_min": -40.0, "x_max": 40.0, "y_min": -40.0, "y_max": 40.0, "dx": 0.25, "k": k,
        "release_rate": 0.0, "spinup_time": 0.0, "puff_mass": mass, "puff_x": -2.0, "puff_y": 1.0,
        "puff_width": width, "current_file": str(currents), "snapshot_file": str(snapshots),
        "snapshot_interval": stop, "scheme": scheme,
    }  # fmt: skip
    run = run_plume(plume_fmu, parameters, stop, 1.0)
    assert run["error"] is None, run["messages"]
    shift = (np.trapezoid(u_nodes, nodes), np.trapezoid(v_nodes, nodes))
    field = read_snapshots(snapshots)
    c = field.c.values[-1]
    x, y = np.meshgrid(field.x.values, field.y.values)
    age0 = width**2 / (2 * k)
    exact = GaussianPuff(mass, k, (0.0, 0.0), -2.0 + shift[0], 1.0 + shift[1], t_release=-age0).concentration(
        x, y, stop
    )
    assert np.linalg.norm(c - exact) / np.linalg.norm(exact) < 0.01
    assert abs(c.max() / exact.max() - 1) < 0.02
    centroid = (float((c * x).sum() / c.sum()), float((c * y).sum() / c.sum()))
    assert abs(centroid[0] - (-2.0 + shift[0])) < 1e-2 and abs(centroid[1] - (1.0 + shift[1])) < 1e-2
    assert c.min() >= -1e-12 * c.max()
    # the output at the vessel is the field's value: here the uniform current at the step's time
    t = np.arange(len(run["current_u"])) * 1.0
    expected_u = np.interp(t, nodes, u_nodes)
    np.testing.assert_allclose(run["current_u"], expected_u, rtol=0, atol=1e-15)


def test_a_linear_shear_moves_the_centroid_at_the_current_of_its_latitude(plume_fmu: Path, tmp_path: Path):
    # u = 0.02 (y - 0) on a 2-node file (bilinear is exact for a linear field), puff at y = 6 m: in the
    # continuum the centroid moves at u(6) = 0.12 m/s (the spreading in y is symmetric), y fixed.
    # Closed 60 m box: no mass leaves, and the walls are 6 widths away at the end. The bound 1e-4 m
    # over 2.4 m of travel holds the scheme's error; y moves only by the x sweeps' round-off (each
    # row keeps its mass: the walls' fluxes are 0) and the diffusion's walls.
    currents = field_file(
        tmp_path, "shear", [-30.0, 30.0], [-30.0, 30.0], [0.0], lambda t, y, x: 0.02 * y, 0.0
    )
    snapshots = tmp_path / "shear.bin"
    parameters = {
        **SMALL, "x_min": -30.0, "x_max": 30.0, "y_min": -30.0, "y_max": 30.0, "boundary": 1, "k": 0.3,
        "spinup_time": 0.0, "release_rate": 0.0, "puff_mass": 100.0, "puff_x": -8.0, "puff_y": 6.0,
        "puff_width": 1.5, "current_file": str(currents),
        "snapshot_file": str(snapshots), "snapshot_interval": 20.0,
    }  # fmt: skip
    run = run_plume(plume_fmu, parameters, 20.0, 0.5)
    assert run["error"] is None, run["messages"]
    field = read_snapshots(snapshots)
    x, y = np.meshgrid(field.x.values, field.y.values)
    c = field.c.values[-1]
    assert abs((c * x).sum() / c.sum() - (-8.0 + 0.12 * 20.0)) < 1e-4
    assert abs((c * y).sum() / c.sum() - 6.0) < 1e-8
    np.testing.assert_allclose(run["total_mass"], run["total_mass"][0], rtol=1e-12)


@pytest.mark.parametrize("vessel", [(3.3, -7.9), (41.0, -33.0)], ids=["inside", "beyond the grid"])
def test_the_current_at_the_vessel_is_the_fields_bilinear_value(plume_fmu: Path, tmp_path: Path, vessel):
    rng = np.random.default_rng(3)
    x, y, time = np.linspace(-25, 25, 6), np.linspace(-30, 30, 7), np.array([-5.0, 3.0, 10.0])
    u, v = rng.normal(0, 0.1, (3, 7, 6)), rng.normal(0, 0.1, (3, 7, 6))
    field = CurrentField(x, y, time, u, v, "random")
    parameters = {
        **SMALL,
        "spinup_time": 5.0,
        "release_rate": 0.0,
        "current_file": str(field.fmu_file(tmp_path)),
    }
    run = run_plume(plume_fmu, parameters, 10.0, 2.5, {"usv_x": vessel[0], "usv_y": vessel[1]})
    assert run["error"] is None, run["messages"]
    for n, t in enumerate(np.arange(0.0, 10.1, 2.5)):
        expected = field.at(*vessel, t)  # beyond the grid: held at the edge's values
        assert run["current_u"][n] == pytest.approx(expected[0], abs=1e-15)
        assert run["current_v"][n] == pytest.approx(expected[1], abs=1e-15)
    if vessel[0] > x[-1]:
        assert field.at(*vessel, 3.0) == field.at(x[-1], y[0], 3.0)


def test_a_field_finer_than_the_cells_sets_the_intervals_by_its_strain(plume_fmu: Path, tmp_path: Path):
    # u = 0.2 +- 0.2 m/s alternating every 0.25 m: speed 0.4 (n_a = ceil(1 s * 0.4 / (0.8 * 0.5 m)) = 1),
    # strain 1.6 1/s (n_a = ceil(1 s * 1.6 / 0.8) = 2); explicit k = 0.3: n_d = ceil(0.5 * 0.3 /
    # (0.245 * 0.25)) = 3 a half-step interval, so 6 sub-steps a step (5 with one interval).
    nodes = np.arange(-20.0, 20.01, 0.25)
    u = 0.2 + 0.2 * (-1.0) ** np.arange(len(nodes))
    currents = field_file(
        tmp_path, "fine", nodes, [-20.0, 20.0], [0.0], lambda t, y, x: u[None, None, :], 0.0
    )
    snapshots = tmp_path / "fine.bin"
    parameters = {
        **SMALL, "boundary": 1, "k": 0.3, "spinup_time": 0.0, "release_rate": 0.0, "puff_mass": 100.0,
        "puff_width": 1.5, "current_file": str(currents), "snapshot_file": str(snapshots),
        "snapshot_interval": 10.0,
    }  # fmt: skip
    run = run_plume(plume_fmu, parameters, 10.0, 1.0)
    assert run["error"] is None, run["messages"]
    assert run["substeps"][0] == 10 * 6
    np.testing.assert_allclose(run["total_mass"], run["total_mass"][0], rtol=1e-12)
    c = read_snapshots(snapshots).c.values
    assert c.min() >= -1e-12 * c.max()


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda p: p.write_bytes(b"NOTACURR" + bytes(40)), "not a current file"),
        (lambda p: p.write_bytes(b"PLUMECU1" + np.array([2, 2, 1], "<i4").tobytes() + bytes(8)), "size"),
    ],
    ids=["header", "truncated"],
)
def test_the_fmu_refuses_a_current_file_it_cannot_use_with_a_message(
    plume_fmu: Path, tmp_path, make, message
):
    path = tmp_path / "bad.bin"
    make(path)
    run = run_plume(plume_fmu, {**SMALL, "current_file": str(path)}, 1.0, 1.0)
    assert run["error"] is not None
    assert any(f"current_file = '{path}'" in m and message in m for m in run["messages"]), run["messages"]


@pytest.mark.parametrize(
    ("grid", "time", "message"),
    [
        ((-10.0, 10.0), (-200.0, 50.0), "expected it to cover the domain"),
        ((-30.0, 30.0), (0.0, 50.0), "spin-up"),
    ],
    ids=["box", "times"],
)
def test_the_fmu_refuses_a_file_that_does_not_cover_the_box_or_the_run(
    plume_fmu: Path, tmp_path, grid, time, message
):
    path = field_file(tmp_path, "small", grid, grid, time, 0.1, 0.0)
    run = run_plume(plume_fmu, {**SMALL, "current_file": str(path)}, 10.0, 1.0)
    assert run["error"] is not None
    assert any("current_file" in m and message in m for m in run["messages"]), run["messages"]


# ------------------------------------------------------------------- the netCDF and its checks ----


def _write(path: Path, dims=("time", "y", "x"), units=None, coords=None, values=None, skip=()) -> Path:
    """A small current file with one thing wrong: ``units`` per variable, ``coords`` per axis."""
    units = {"u": "m s-1", "v": "m s-1", "time": "s", "y": "m", "x": "m", **(units or {})}
    coords = {
        "time": [-200.0, 0.0, 100.0],
        dims[1]: [-50.0, 0.0, 50.0],
        dims[2]: [-50.0, 0.0, 50.0],
        **(coords or {}),
    }
    with netCDF4.Dataset(path, "w") as nc:
        for name in dims:
            nc.createDimension(name, len(coords[name]))
            if name not in skip:
                variable = nc.createVariable(name, "f8", (name,))
                variable.units = units.get(name, units.get({"lat": "y", "lon": "x"}.get(name, name)))
                variable[:] = coords[name]
        shape = tuple(len(coords[d]) for d in dims)
        for name in ("u", "v"):
            if name in skip:
                continue
            variable = nc.createVariable(name, "f8", dims, fill_value=-999.0)
            variable.units = units[name]
            variable[:] = (values or {}).get(name, np.full(shape, 0.1 if name == "u" else -0.05))
    return path


def test_a_good_file_reads_in_metres_and_seconds(tmp_path: Path):
    path = _write(
        tmp_path / "good.nc",
        units={"u": "cm/s", "v": "cm s-1", "time": "minutes since 2026-01-01", "x": "km"},
    )
    field = read_current_file(path)
    np.testing.assert_array_equal(field.time, [-12000.0, 0.0, 6000.0])
    np.testing.assert_array_equal(field.x, [-50000.0, 0.0, 50000.0])
    np.testing.assert_allclose(field.u, 0.001, rtol=1e-15)  # 0.1 cm/s
    np.testing.assert_allclose(field.v, -0.0005, rtol=1e-15)


def test_a_decreasing_axis_is_flipped_with_its_values(tmp_path: Path):
    u = np.arange(27.0).reshape(3, 3, 3)
    path = _write(tmp_path / "down.nc", coords={"y": [50.0, 0.0, -50.0]}, values={"u": u})
    field = read_current_file(path)
    np.testing.assert_array_equal(field.y, [-50.0, 0.0, 50.0])
    np.testing.assert_array_equal(field.u, u[:, ::-1, :])


def test_a_lat_lon_file_is_projected_about_the_stated_origin(tmp_path: Path):
    lat0, lon0 = 21.3, -157.9
    path = _write(
        tmp_path / "geo.nc", dims=("time", "lat", "lon"), units={"y": "degrees_north", "x": "degrees_east"},
        coords={"lat": [lat0 - 0.001, lat0, lat0 + 0.001], "lon": [lon0 - 0.001, lon0, lon0 + 0.001]},
    )  # fmt: skip
    field = read_current_file(path, (lat0, lon0))
    step = math.radians(0.001) * EARTH_RADIUS
    np.testing.assert_allclose(field.y, [-step, 0.0, step], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(
        field.x, np.array([-step, 0.0, step]) * math.cos(math.radians(lat0)), rtol=1e-9
    )


BAD_FILES = {
    "knots": ({"units": {"u": "knots"}}, "u", "units 'knots'; expected m/s or cm/s"),
    "no u": ({"skip": ("u",)}, "u", "no such variable"),
    "no coordinate": ({"skip": ("x",)}, "x", "no coordinate variable"),
    "not monotonic": ({"coords": {"x": [-50.0, 10.0, 0.0]}}, "x", "not monotonic"),
    "x units": ({"units": {"x": "furlongs"}}, "x", "units 'furlongs'"),
    "time units": ({"units": {"time": "fortnights"}}, "time", "units 'fortnights'"),
    "lat lon without origin": (
        {"dims": ("time", "lat", "lon"), "units": {"y": "degrees_north", "x": "degrees_east"}},
        "lat, lon",
        "currents_origin",
    ),
    "fill": (
        {"values": {"u": np.where(np.arange(27).reshape(3, 3, 3) == 5, -999.0, 0.1)}},
        "u",
        "1 value(s) NaN or fill, the first at time[0], y[1], x[2]",
    ),
    "nan": (
        {"values": {"v": np.where(np.arange(27).reshape(3, 3, 3) == 13, np.nan, 0.1)}},
        "v",
        "1 value(s) NaN or fill, the first at time[1], y[1], x[1]",
    ),
}


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_every_file_error_is_one_line_naming_the_file_and_the_variable(tmp_path: Path, case: str):
    arguments, variable, words = BAD_FILES[case]
    path = _write(tmp_path / "bad.nc", **arguments)
    with pytest.raises(CurrentFileError) as raised:
        read_current_file(path)
    message = str(raised.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: {variable}: "), message
    assert words in message


def test_a_missing_or_unreadable_file_is_one_line(tmp_path: Path):
    for path, words in (
        (tmp_path / "none.nc", "no such file"),
        (tmp_path / "text.nc", "cannot be read as netCDF"),
    ):
        if path.name == "text.nc":
            path.write_text("not netCDF")
        with pytest.raises(CurrentFileError, match=words) as raised:
            read_current_file(path)
        assert "\n" not in str(raised.value) and str(raised.value).startswith(str(path))


def test_a_scenario_refuses_a_file_whose_times_or_grid_miss_the_run(tmp_path: Path):
    # Case 1 runs from -120 s (its spin-up) to 60 s in the box [-40, 40]^2
    scenario = SCENARIOS_DIR / "paper_case1.toml"
    short = _write(tmp_path / "short.nc", coords={"time": [-60.0, 100.0]})
    with pytest.raises(CurrentFileError) as raised:
        prepare_scenario(scenario, "", [f"scenario.currents={short}"])
    assert str(raised.value) == (
        f"{short}: time: the file's times [-60, 100] s do not cover the run's [-120, 60] s (from the plume's "
        "spin-up to the stop time); expected a file whose times cover the run"
    )
    narrow = _write(tmp_path / "narrow.nc", coords={"x": [-30.0, 0.0, 30.0]})
    with pytest.raises(
        CurrentFileError, match=r"narrow.nc: x: the file covers \[-30, 30\] m; expected it to cover"
    ):
        prepare_scenario(scenario, "", [f"scenario.currents={narrow}"])
    long = _write(tmp_path / "long.nc")
    with pytest.raises(
        CurrentFileError, match=r"times \[-200, 100\] s do not cover the run's \[-120, 200\] s"
    ):
        prepare_scenario(scenario, "", [f"scenario.currents={long}", "experiment.stop=200"])


def test_the_scenario_key_is_checked_and_resolved_relative_to_the_scenario(tmp_path: Path):
    system = prepare_scenario(SCENARIOS_DIR / "tidal_case1.toml", "")
    written = Path(system.parameter("plume", "current_file"))
    assert written.is_file()
    field = read_current_file(SCENARIOS_DIR / "tidal_m2.nc")
    assert written.read_bytes() == field.fmu_bytes()
    with pytest.raises(Exception, match=r"scenario.currents: 3 is not allowed; expected a string"):
        prepare_scenario(SCENARIOS_DIR / "paper_case1.toml", "", ["scenario.currents=3"])


# --------------------------------------------------------------------------- the tidal example ----


def test_the_committed_tidal_file_is_what_the_formula_writes_and_is_divergence_free(tmp_path: Path):
    check = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "make_tidal_current.py"), "--check"],
        capture_output=True,
        text=True,
    )
    assert check.returncode == 0, check.stdout + check.stderr
    field = read_current_file(SCENARIOS_DIR / "tidal_m2.nc")
    assert (SCENARIOS_DIR / "tidal_m2.nc").stat().st_size < 64 * 1024  # committed small
    # divergence-free on the grid: u does not vary along x, nor v along y (so the FMU's faces are too)
    assert np.all(np.diff(field.u, axis=2) == 0) and np.all(np.diff(field.v, axis=1) == 0)
    tide = TidalCurrent()
    u, v = tide.velocity(field.y[None, :, None], field.time[:, None, None])
    np.testing.assert_allclose(field.u, np.broadcast_to(u, field.u.shape), rtol=0, atol=1e-7)  # float32
    np.testing.assert_allclose(field.v, np.broadcast_to(v, field.v.shape), rtol=0, atol=1e-7)


def _signals(folder: Path) -> dict:
    return signals_from_netcdf(folder / "results.nc")


@pytest.mark.parametrize("controller", [(), ("controller=integrity",)], ids=["paper", "integrity"])
def test_the_tidal_scenario_runs_and_the_hull_and_the_meter_feel_the_field(scenario_run, controller):
    metrics, folder = scenario_run("tidal_case1", *controller)
    assert metrics["status"] == "ok", metrics.get("error")
    s = _signals(folder)
    field = read_current_file(SCENARIOS_DIR / "tidal_m2.nc")
    # one water: the hull's current and the current meter's truth are the plume's output, bit for bit
    # (the hull's one step later: the vessel steps first in Case 1's Gauss-Seidel order)
    for axis in ("u", "v"):
        np.testing.assert_array_equal(s[f"usv.current_{axis}"][1:], s[f"plume.current_{axis}"][:-1])
        np.testing.assert_array_equal(s[f"sensor.current_{axis}_true"], s[f"plume.current_{axis}"])
    # and it is the file's field at the vessel's recorded position and time (the plume steps after the
    # vessel: its inputs are the recorded position), to round-off
    expected = np.array(
        [field.at(x, y, t) for x, y, t in zip(s["usv.x"], s["usv.y"], s["time"], strict=True)]
    )
    assert np.max(np.abs(s["plume.current_u"] - expected[:, 0])) < 1e-15
    assert np.max(np.abs(s["plume.current_v"] - expected[:, 1])) < 1e-15
    assert np.ptp(s["plume.current_v"]) > 0.02  # the tide turns the current during the mission


def test_a_uniform_current_from_a_file_gives_case1_bit_for_bit(scenario_run, tmp_path: Path):
    # Case 1's current (-0.06, 0.08) m/s as a file: the face Courant numbers, the interval count and
    # the output at the vessel are the built-in current's to the bit, so is every recorded signal.
    uniform = write_current_netcdf(
        tmp_path / "uniform.nc", np.array([-50.0, 50.0]), np.array([-50.0, 50.0]), np.array([-200.0, 100.0]),
        np.full((2, 2, 2), -0.06), np.full((2, 2, 2), 0.08),
    )  # fmt: skip
    built_in, folder = scenario_run("paper_case1")
    from_file, file_folder = scenario_run("paper_case1", f"scenario.currents={uniform}")
    a, b = _signals(folder), _signals(file_folder)
    assert set(a) == set(b)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    # the metrics but the timings and the title, which names the file's override
    timing = {k for k in built_in if "wall_time" in k or "real_time" in k} | {"spec", "title"}
    assert {k: v for k, v in built_in.items() if k not in timing} == {
        k: v for k, v in from_file.items() if k not in timing
    }
    assert from_file["title"] == f"{built_in['title']} (--set scenario.currents={uniform})"


def test_verify_says_no_model_covers_a_current_from_a_file():
    from plumecosim.runtime.system import load_system
    from plumecosim.verify.coverage import MODELS, scenario_features

    features = scenario_features(load_system(SCENARIOS_DIR / "tidal_case1.toml"))
    assert features["current_file"] == {"file": "tidal_m2.nc"}
    assert "current_file" not in scenario_features(load_system(SCENARIOS_DIR / "paper_case1.toml"))
    assert not any("current_file" in included for included in MODELS.values())  # every verdict NOT COVERED
