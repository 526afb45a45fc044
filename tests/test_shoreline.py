"""A shoreline (issue 28, item 4): land cells as a closed boundary of the plume in the Plume FMU
(``land_file``, both schemes), the land read and checked in Python (plumecosim.mission.land),
grounding as a reported event, and the tidal scenario with a coast. Through the real FMU with fmpy."""

from __future__ import annotations

import json
from pathlib import Path

import netCDF4
import numpy as np
import plume_driver
import pytest
from plume_driver import PlumeRun

from plumecosim.mission.land import LandFileError, LandMask, check_ring, read_land
from plumecosim.mission.plume_field import read_snapshots
from plumecosim.mission.scenario import prepare_scenario
from plumecosim.paths import SCENARIOS_DIR
from plumecosim.physics.plume_exact import GaussianPuff
from plumecosim.schema import Override

REALS = ("total_mass", "mass_released", "mass_out", "c[1]", "c[2]", "current_u", "current_v")
SHORE = SCENARIOS_DIR / "tidal_shore_case1.toml"


@pytest.fixture(scope="module")
def plume_fmu(fmus: Path) -> Path:
    return fmus / "Plume.fmu"


def run_plume(fmu: Path, parameters: dict, stop: float, step: float, inputs: dict | None = None) -> PlumeRun:
    """The Plume FMU from 0 to ``stop`` on a fixed step (``plume_driver.run_plume``): this file's
    outputs and ``on_land`` over time, ``error`` and ``messages`` (the log)."""
    return plume_driver.run_plume(fmu, parameters, stop, step, inputs, reals=REALS, integers=("on_land",))


def land_file(tmp_path: Path, land: LandMask, box: dict) -> str:
    nx = round((box["x_max"] - box["x_min"]) / box["dx"])
    ny = round((box["y_max"] - box["y_min"]) / box["dx"])
    return str(land.fmu_file(box["x_min"], box["y_min"], box["dx"], nx, ny, tmp_path))


def square(x0: float, y0: float, x1: float, y1: float) -> list[list[float]]:
    return [[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]


SMALL = {"x_min": -20.0, "x_max": 20.0, "y_min": -20.0, "y_max": 20.0, "dx": 0.5, "min_feature_size": 1.0}
ISLAND = LandMask(polygons=((check_ring("island", square(-3.0, -4.0, 4.0, 2.5)),),))


# ------------------------------------------------------------------------ the FMU's boundary ----


@pytest.mark.parametrize("scheme", [0, 1], ids=["explicit", "adi"])
def test_a_closed_box_with_an_island_keeps_its_mass_to_round_off_and_no_dye_on_land(
    plume_fmu: Path, scheme: int, tmp_path: Path
):
    # Closed box, a current straight at the island, a puff and a source upstream of it, the prop-wash
    # at the vessel beside it: every face flux is shared by two cells and none crosses into land, so
    # the mass is the initial plus the released to round-off (1e-12 relative, as the box's own test).
    snapshots = tmp_path / "island.bin"
    parameters = {
        **SMALL, "boundary": 1, "scheme": scheme, "k": 0.8, "current_u0": 0.3, "current_v0": 0.1,
        "release_rate": 50.0, "source_x": -10.0, "source_y": -1.0, "spinup_time": 0.0,
        "puff_mass": 500.0, "puff_x": -8.0, "puff_y": 3.0, "puff_width": 2.0,
        "vessel_mixing": True, "vessel_mixing_k": 3.0, "land_file": land_file(tmp_path, ISLAND, SMALL),
        "land_stop": False, "snapshot_file": str(snapshots), "snapshot_interval": 30.0,
    }  # fmt: skip
    run = run_plume(plume_fmu, parameters, 30.0, 1.0, {"usv_x": -4.5, "usv_y": 0.0, "usv_thrust": 50.0})
    assert run["error"] is None, run["messages"]
    expected = run["total_mass"][0] + run["mass_released"]
    np.testing.assert_allclose(run["total_mass"], expected, rtol=1e-12, atol=0)
    assert run["mass_released"][-1] == pytest.approx(50.0 * 30.0, rel=1e-12)
    field = read_snapshots(snapshots).c.values[-1]
    cells = ISLAND.cells(-20.0, -20.0, 0.5, 80, 80)
    assert np.all(field[cells] == 0)  # land keeps its 0
    assert field.min() >= -1e-12 * field.max()  # positive (TVD advection, positive diffusion)
    west = field[38:44, 30:33]  # the water just west of the island, downstream of the source: dye piles up
    assert west.mean() > 1.0


@pytest.mark.parametrize("scheme", [0, 1], ids=["explicit", "adi"])
def test_a_puff_against_a_straight_wall_equals_the_method_of_images(
    plume_fmu: Path, scheme: int, tmp_path: Path
):
    # A wall along x = 0 (land x < 0, on cell faces), a puff 6 m from it (3 widths: its part on land at
    # the start is 1e-3 of the mass), a current along the wall. The exact solution of a no-flux wall is
    # the puff plus its mirror image in the wall. Bounds: the puff test's own (tests/test_plume.py,
    # relative L2 < 1 %, peak < 2 % at dx = 0.25).
    box = {"x_min": -5.0, "x_max": 60.0, "y_min": -45.0, "y_max": 50.0, "dx": 0.25, "min_feature_size": 0.5}
    wall = LandMask(polygons=((check_ring("wall", square(-6.0, -46.0, 0.0, 51.0)),),))
    snapshots = tmp_path / "wall.bin"
    k, v, width, mass, x0, duration = 1.2, 0.05, 2.0, 1.0e4, 6.0, 60.0
    parameters = {
        **box, "scheme": scheme, "k": k, "current_u0": 0.0, "current_v0": v, "release_rate": 0.0,
        "spinup_time": 0.0, "puff_mass": mass, "puff_x": x0, "puff_y": 0.0, "puff_width": width,
        "land_file": land_file(tmp_path, wall, box), "land_stop": False, "snapshot_file": str(snapshots),
        "snapshot_interval": duration,
    }  # fmt: skip
    run = run_plume(plume_fmu, parameters, duration, 1.0)
    assert run["error"] is None, run["messages"]
    field = read_snapshots(snapshots)
    x, y = np.meshgrid(field.x.values, field.y.values)
    age0 = width**2 / (2 * k)

    def puff(centre: float) -> np.ndarray:
        return GaussianPuff(mass, k, (0.0, v), centre, -v * age0, t_release=-age0).concentration(
            x, y, duration
        )

    exact = np.where(x > 0, puff(x0) + puff(-x0), 0.0)
    c = field.c.values[-1]
    water = x > 0
    l2 = np.linalg.norm(c[water] - exact[water]) / np.linalg.norm(exact[water])
    assert l2 < 0.01
    assert abs(c.max() / exact.max() - 1) < 0.02
    free = np.linalg.norm(c[water] - puff(x0)[water]) / np.linalg.norm(exact[water])
    assert free > 10 * l2  # the wall's reflection is no small part of the answer


def test_land_reads_zero_counts_in_on_land_and_ends_the_run_when_the_vessel_grounds(
    plume_fmu: Path, tmp_path: Path
):
    parameters = {
        **SMALL, "boundary": 0, "release_rate": 50.0, "source_x": 0.0, "source_y": -10.0, "spinup_time": 10.0,
        "current_u0": 0.0, "current_v0": 0.3, "land_file": land_file(tmp_path, ISLAND, SMALL),
    }  # fmt: skip
    # query point 1 on the island, 2 on the water beside it; the vessel on land too
    inputs = {"query_x[1]": 0.0, "query_y[1]": 0.0, "query_x[2]": 0.0, "query_y[2]": -5.0, "usv_x": 1.0}
    going_on = run_plume(plume_fmu, {**parameters, "land_stop": False}, 5.0, 1.0, inputs)
    assert going_on["error"] is None, going_on["messages"]
    assert np.all(going_on["c[1]"] == 0) and np.all(going_on["c[2]"] > 0)
    assert np.all(going_on["on_land"] == 4)  # query point 1, 3 and 4 (at their start, the origin), the vessel
    assert np.all(going_on["current_u"] == 0) and np.all(going_on["current_v"] == 0)  # no current on land
    assert sum("is on land" in m for m in going_on["messages"]) == 1  # warned once
    grounded = run_plume(plume_fmu, parameters, 5.0, 1.0, inputs)
    assert grounded["error"] is not None  # fmi2Discard at the first step, fmi2Terminated
    assert any(
        m.startswith("grounded at t = 0 s: query point 1 at (0, 0) m is on land")
        for m in grounded["messages"]
    )


def test_a_mask_without_land_gives_the_field_without_a_mask(plume_fmu: Path, tmp_path: Path):
    # The masked forms (every face open) against the plain ones: the same to round-off (they order
    # the same sums differently), both schemes, with a source and a current.
    water = LandMask(polygons=((check_ring("far", square(100.0, 100.0, 101.0, 101.0)),),))
    for scheme in (0, 1):
        parameters = {
            **SMALL, "scheme": scheme, "release_rate": 50.0, "source_x": -5.0, "current_u0": 0.2,
            "spinup_time": 10.0, "snapshot_interval": 10.0,
        }  # fmt: skip
        fields = []
        for name, extra in (("plain", {}), ("masked", {"land_file": land_file(tmp_path, water, SMALL)})):
            path = tmp_path / f"{name}{scheme}.bin"
            run = run_plume(plume_fmu, {**parameters, **extra, "snapshot_file": str(path)}, 10.0, 1.0)
            assert run["error"] is None, run["messages"]
            fields.append(read_snapshots(path).c.values[-1])
        np.testing.assert_allclose(fields[1], fields[0], rtol=0, atol=1e-12 * fields[0].max())


# ------------------------------------------------------------------------ the Python side ----


def test_polygon_errors_are_one_line_naming_the_key(tmp_path: Path):
    where = tmp_path / "s.toml"
    with pytest.raises(
        LandFileError, match=r"scenario.land: the polygon is open .*expected a closed ring"
    ) as e:
        read_land([[0, 0], [1, 0], [1, 1]], where)
    assert "\n" not in str(e.value)
    bow = [[0, 0], [2, 0], [0, 2], [2, 2], [0, 0]]
    with pytest.raises(
        LandFileError, match=r"scenario.land: the polygon intersects itself: edge 2 .*crosses edge 4"
    ):
        read_land(bow, where)
    with pytest.raises(LandFileError, match=r"scenario.land\[2\]: the polygon is open"):
        read_land([square(0, 0, 1, 1), [[5, 5], [6, 5], [6, 6]]], where)
    with pytest.raises(LandFileError, match=r"scenario.land: \['x'\]; expected a polygon"):
        read_land(["x"], where)
    with pytest.raises(LandFileError, match=r"no file; expected a GeoJSON, CSV or netCDF file"):
        read_land("missing.geojson", where)


def test_geojson_csv_and_netcdf_give_the_same_land(tmp_path: Path):
    ring = square(-3.0, -4.0, 4.0, 2.5)
    (tmp_path / "a.geojson").write_text(json.dumps({"type": "Polygon", "coordinates": [ring]}))
    (tmp_path / "a.csv").write_text("x,y\n" + "".join(f"{x},{y}\n" for x, y in ring))
    axis = np.arange(-20.0, 20.01, 0.25)
    with netCDF4.Dataset(tmp_path / "a.nc", "w") as nc:
        nc.createDimension("y", len(axis))
        nc.createDimension("x", len(axis))
        for name in ("x", "y"):
            nc.createVariable(name, "f8", (name,))[:] = axis
            nc[name].units = "m"
        mask = nc.createVariable("mask", "i1", ("y", "x"))
        mask.standard_name = "land_binary_mask"
        gx, gy = np.meshgrid(axis, axis)
        mask[:] = ISLAND.contains(gx, gy)
    expected = ISLAND.cells(-20.0, -20.0, 0.5, 80, 80)
    assert expected.sum() == 14 * 13
    for name in ("a.geojson", "a.csv", "a.nc"):
        np.testing.assert_array_equal(
            read_land(name, tmp_path / "s.toml").cells(-20, -20, 0.5, 80, 80), expected
        )


def test_a_mask_on_the_wrong_dimensions_is_one_line(tmp_path: Path):
    with netCDF4.Dataset(tmp_path / "m.nc", "w") as nc:
        nc.createDimension("x", 3)
        nc.createDimension("y", 4)
        nc.createVariable("land", "i1", ("x", "y"))[:] = 0
    with pytest.raises(LandFileError, match=r"m.nc: land: dimensions \('x', 'y'\); expected \('y', 'x'\)$"):
        read_land("m.nc", tmp_path / "s.toml")


def test_land_on_the_source_or_the_vessels_start_is_refused(tmp_path: Path):
    with pytest.raises(
        LandFileError, match=r"land covers the source at \(0, 0\) m .*expected the source on water"
    ):
        prepare_scenario(SHORE, tmp_path / "f.bin", [Override("scenario.land", square(-1, -1, 1, 1), "test")])
    with pytest.raises(
        LandFileError, match=r"land covers the vessel's start at \(0, -12\) m .*expected the vessel"
    ):
        prepare_scenario(
            SHORE, tmp_path / "f.bin", [Override("scenario.land", square(-1, -13, 0.5, -11.2), "t")]
        )


def test_verify_says_no_model_covers_a_land_mask():
    from plumecosim.runtime.system import load_system
    from plumecosim.verify.coverage import MODELS, scenario_features

    features = scenario_features(load_system(SHORE))
    assert "land_mask" in features
    assert "land_mask" not in scenario_features(load_system(SCENARIOS_DIR / "tidal_case1.toml"))
    assert not any("land_mask" in included for included in MODELS.values())  # every verdict NOT COVERED


# ------------------------------------------------------------------------ the scenario ----


@pytest.mark.medium
@pytest.mark.parametrize("controller", [(), ("controller=integrity",)], ids=["paper", "integrity"])
def test_the_tidal_shore_scenario_runs_both_controllers_clear_of_the_coast(scenario_run, controller):
    metrics, folder = scenario_run("tidal_shore_case1", *controller)
    assert metrics["status"] == "ok", metrics["error"]
    assert metrics["grounding_time_s"] is None
    assert metrics["max_distance_to_curve_m"] < 1.0


@pytest.mark.medium
def test_the_plume_is_bounded_by_the_coast_and_the_map_draws_it(scenario_run):
    metrics, folder = scenario_run("tidal_shore_case1", keep=("field", "figures"))
    with netCDF4.Dataset(folder / "plume_field.nc") as nc:
        x = np.asarray(nc["x"][:])
        c = np.asarray(nc["c"][-1], float)
    assert np.all(c[:, x < -18.0] == 0)  # no dye on land
    assert c[:, (x > -18.0) & (x < -17.0)].max() > 10.0  # dye against the coast
    assert (folder / "trajectory.png").is_file()


@pytest.mark.medium
def test_a_vessel_driven_onto_land_ends_grounded_with_its_records_kept(scenario_run):
    coast = square(-40.0, -40.0, -8.0, 40.0)  # 8 m west of the raft: the paper law's patrol crosses it
    metrics, folder = scenario_run("tidal_shore_case1", f"scenario.land={json.dumps(coast)}")
    assert metrics["status"] == "grounded"
    assert metrics["error"].startswith(
        f"grounded at t = {metrics['grounding_time_s']:.6g} s: the vessel or a sensor"
    )
    with netCDF4.Dataset(folder / "results.nc") as nc:
        t = np.asarray(nc["time"][:])
        on_land = np.asarray(nc["plume_on_land"][:])
    assert 0 < metrics["grounding_time_s"] < 60.0 and t[-1] < 60.0  # it stopped there
    assert np.all(on_land == 0)  # the plume stopped at the step it was to start on land: none recorded
    assert metrics["grounding_time_s"] == pytest.approx(t[-1] - t[0])  # the last record: a sensor on land
