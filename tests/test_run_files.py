"""What a run leaves for other tools: CF-1.8 netCDF files (compliance-checker finds nothing), exact tick
times, arrays as dimensions, a Cross-Check style CSV, seeds that mean something, figures redrawn."""

from __future__ import annotations

import json
from pathlib import Path

import netCDF4
import numpy as np
import pytest

from plumecosim.cli import main
from plumecosim.paths import DEFAULT_SCENARIO
from plumecosim.runtime.results import open_results, signals_from_netcdf
from plumecosim.runtime.seeds import component_seed

STOP = ["--set", "experiment.stop=12.5"]


@pytest.fixture(scope="module")
def runs(fmus, tmp_path_factory) -> dict[str, Path]:
    """Case 1 for 12.5 s with seed 7, again with seed 7, and with seed 8."""
    out = {}
    for name, seed in (("7", 7), ("7 again", 7), ("8", 8)):
        out[name] = tmp_path_factory.mktemp(f"seed{seed}")
        assert (
            main(["run", str(DEFAULT_SCENARIO), "--out", str(out[name]), "--seed", str(seed), "-q", *STOP])
            == 0
        )
    return out


def _memoized_lookups(monkeypatch: pytest.MonkeyPatch) -> None:
    """compliance-checker 6.1 recomputes its dataset-wide look-ups (``get_coordinate_variables(nc)``,
    ``get_auxiliary_coordinate_variables(nc)``, ...) for every variable it classifies, and its own
    caches never hit: time grows with the square of the variables (results.nc's 513: about 5 min).
    Each look-up is a function of the open, read-only dataset alone, so it is computed once per
    dataset here and a copy handed out; the checker runs every check as before, and its report is
    the same (test below; on a Case 1 results.nc, the whole JSON report, timestamp aside)."""
    import copy
    import inspect

    from compliance_checker.cf import util

    cache: dict[tuple[str, int], object] = {}

    def once(name, function):
        def lookup(nc):
            if (name, id(nc)) not in cache:
                cache[name, id(nc)] = function(nc)
            return copy.copy(cache[name, id(nc)])

        return lookup

    for name, function in list(vars(util).items()):
        if (
            name.startswith("get_")
            and inspect.isfunction(function)
            and list(inspect.signature(function).parameters) == ["nc"]
        ):
            monkeypatch.setattr(util, name, once(name, function))


def _cf_report(path: Path, tmp_path: Path) -> dict:
    from compliance_checker.runner import CheckSuite, ComplianceChecker

    CheckSuite.load_all_available_checkers()
    report = tmp_path / f"{path.name}.json"
    ComplianceChecker.run_checker(
        str(path), ["cf:1.8"], 0, "normal", output_filename=str(report), output_format="json"
    )
    found = json.loads(report.read_text())["cf:1.8"]
    del found["report_timestamp"]
    return found


def _cf_findings(path: Path, tmp_path: Path) -> list[str]:
    found = _cf_report(path, tmp_path)
    return [
        f"{x['name']}: {x['msgs']}"
        for p in ("high_priorities", "medium_priorities")  # compliance-checker's errors and warnings
        for x in found[p]
        if x["value"][0] < x["value"][1]  # a check that lost points
    ]


@pytest.mark.medium
@pytest.mark.parametrize("file_name", ["results.nc", "plume_field.nc"])
def test_compliance_checker_finds_no_error_and_no_warning(runs, tmp_path, monkeypatch, file_name) -> None:
    _memoized_lookups(monkeypatch)
    assert _cf_findings(runs["7"] / file_name, tmp_path) == []


def test_the_memoized_checker_reports_what_the_checker_reports(runs, tmp_path, monkeypatch) -> None:
    """The speed-up above changes no verdict: on plume_field.nc (few variables: the plain checker is
    quick there) the whole report, every check's score and message, is the same with and without it."""
    path = runs["7"] / "plume_field.nc"
    plain = _cf_report(path, tmp_path)
    _memoized_lookups(monkeypatch)
    memoized = _cf_report(path, tmp_path)
    assert memoized == plain and plain["scored_points"] > 0


def test_units_are_udunits(fmus) -> None:
    """Every unit of every model, in the spelling results.nc writes, is a UDUNITS unit."""
    import cf_units

    from plumecosim.runtime.components import fmu_variables
    from plumecosim.runtime.results import udunits

    units = {v.unit for fmu in fmus.glob("*.fmu") for v in fmu_variables(fmu).values() if v.unit}
    assert "rev/s" in units  # the one FMI unit UDUNITS does not know
    for unit in units:
        cf_units.Unit(udunits(unit)[0])  # raises on a unit UDUNITS does not know


def test_results_nc_has_exact_ticks_arrays_as_dimensions_and_fmi_names(runs) -> None:
    with open_results(runs["7"] / "results.nc") as ds:
        h = 0.05
        # every stamp is the decimal tick k*h, so a time typed by hand selects its record
        assert all(t == float(f"{k * h:.10g}") for k, t in enumerate(ds["time"].values))
        record = ds.sel(time=12.3)
        assert ds["plume_c"].dims == ("time", "sensor") and ds["sensor"].values.tolist() == [1, 2, 3, 4]
        assert ds["plume_c"].attrs["fmi_name"] == "plume.c" and ds["usv_x"].attrs["fmi_name"] == "usv.x"
        assert (
            ds["usv_n_port"].attrs["units"] == "s-1" and "revolutions" in ds["usv_n_port"].attrs["long_name"]
        )
        assert ds["sensor_gain"].dims == ("sensor",)  # an array parameter too
        assert ds.attrs["Conventions"] == "CF-1.8" and "plumecosim" in ds.attrs["history"]
    # the CSV: quoted header, the same numbers as the netCDF file, bit for bit
    lines = (runs["7"] / "results.csv").read_text().splitlines()
    header = lines[0].split('","')
    assert lines[0].startswith('"time","') and lines[0].endswith('"') and '"plume.c[1]"' in lines[0]
    csv = np.loadtxt(runs["7"] / "results.csv", delimiter=",", skiprows=1)
    signals = signals_from_netcdf(runs["7"] / "results.nc")
    for j, name in enumerate(n.strip('"') for n in header):
        assert np.array_equal(csv[:, j], signals[name]), name
    assert csv[246, 0] == 12.3 and float(record["plume_c"][0]) == signals["plume.c[1]"][246]


def test_plume_field_nc_is_compact_with_exact_times_and_plain_coordinates(runs) -> None:
    with netCDF4.Dataset(runs["7"] / "plume_field.nc") as nc:
        assert nc["c"].filters()["zlib"] is True and nc["c"].dtype == np.float32
        assert all("_FillValue" not in nc[name].ncattrs() for name in ("time", "x", "y"))
        assert nc.Conventions == "CF-1.8" and "source" in nc.ncattrs() and "bin" not in nc.source
    with open_results(runs["7"] / "plume_field.nc") as field:
        assert field.sel(time=12.0)["c"].shape == (field.sizes["y"], field.sizes["x"])


def test_the_seed_seeds_the_noise_and_is_in_the_metadata(runs) -> None:
    seven, again, eight = (open_results(runs[n] / "results.nc") for n in ("7", "7 again", "8"))
    with seven, again, eight:
        for name in seven.data_vars:  # the same seed: the same bits
            assert np.array_equal(seven[name].values, again[name].values, equal_nan=True), name
        # another seed: other noise from the first reading on, on the same true concentrations
        first = slice(0, 3)
        assert np.array_equal(seven["sensor_c_true"][first], eight["sensor_c_true"][first])
        assert not np.array_equal(seven["sensor_c_meas"].values, eight["sensor_c_meas"].values)
        assert (seven.attrs["seed"], eight.attrs["seed"]) == (7, 8)
        assert int(seven["sensor_seed"]) == component_seed(7, "sensor.seed")
    assert (runs["7"] / "results.csv").read_bytes() == (runs["7 again"] / "results.csv").read_bytes()


def test_plot_redraws_every_figure_of_a_run_folder(runs, tmp_path, capsys) -> None:
    import shutil

    folder = tmp_path / "copy"
    shutil.copytree(runs["7"], folder)
    figures = sorted(folder.glob("*.png"))
    for figure in figures:
        figure.unlink()
    assert main(["plot", str(folder)]) == 0
    assert sorted(folder.glob("*.png")) == figures and len(figures) >= 3
    assert all(str(f) in capsys.readouterr().out for f in figures[:1])
    assert main(["plot", str(tmp_path)]) == 2  # neither a run nor a study folder


def test_every_command_takes_verbose_and_quiet_and_the_cli_knows_its_version(capsys) -> None:
    from plumecosim import __version__
    from plumecosim.cli import COMMANDS, make_parser

    subcommands = next(a for a in make_parser()._actions if a.dest == "command").choices
    for name, _ in COMMANDS:
        options = {o for action in subcommands[name]._actions for o in action.option_strings}
        assert {"-q", "--quiet", "-v", "--verbose"} <= options, name
    with pytest.raises(SystemExit):
        main(["--version"])
    assert capsys.readouterr().out == f"plumecosim {__version__}\n"
    with pytest.raises(SystemExit):
        main(["--print-completion", "bash"])
    script = capsys.readouterr().out
    assert all(name in script for name, _ in COMMANDS)


def test_the_maps_panels_span_the_run(runs, tmp_path, monkeypatch) -> None:
    """A 12.5 s run draws its map at 0, a third, two thirds and the end, whatever the scenario says."""
    import shutil

    from plumecosim.mission import plots, scenario

    seen = []
    monkeypatch.setattr(plots, "plot_trajectory", lambda *args: seen.append(args[4]) or args[3])
    shutil.copytree(runs["7"], tmp_path / "run")
    scenario.redraw_figures(tmp_path / "run")
    assert seen == [pytest.approx((0.0, 12.5 / 3, 25 / 3, 12.5), abs=1e-12)]


def test_the_hil_fault_injector_is_seeded_by_the_same_rule(fmus) -> None:
    from plumecosim.runtime.seeds import apply_seed, seed_parameters
    from plumecosim.runtime.system import apply_overrides, load_system

    hil = apply_overrides(load_system(DEFAULT_SCENARIO), ["sensor=hil"])
    assert "sensor.fault_seed" in seed_parameters(hil)
    assert apply_seed(hil, 7).parameter("sensor", "fault_seed") == component_seed(7, "sensor.fault_seed")


def test_results_nc_is_typed_integers_flags_arrays_and_json_parameters(runs) -> None:
    """Issue 30, item 3: Integer and Boolean signals were float64 with unit "1", controller_mode had
    no flags, the controller's state vectors were one variable per element, the parameters a repr."""
    import json

    with netCDF4.Dataset(runs["7"] / "results.nc") as nc:
        mode = nc["controller_mode"]
        assert mode.dtype == np.int32 and "units" not in mode.ncattrs()
        assert list(mode.flag_values) == [0, 1, 2, 3, 4, 5, 6]
        assert mode.flag_meanings == "track search invalid re-acquire approach degraded calibrate"
        saturated = nc["sensor_saturated"]
        assert saturated.dtype == np.int32 and saturated.dimensions == ("time", "sensor")
        assert list(saturated.flag_values) == [0, 1] and saturated.flag_meanings == "false true"
        assert nc["controller_ticks_done"].dtype == np.int32 and nc["controller_ticks_done"].units == "1"
        state = nc["controller_robust_state"]
        assert state.dimensions == ("time", "controller_robust_state_index") and state.dtype == np.float64
        assert list(nc["controller_robust_state_index"][:]) == list(range(1, state.shape[1] + 1))
        assert not any(name.startswith("controller_robust_state_1") for name in nc.variables)
        n_state = state.shape[1]
        parameters = json.loads(nc.parameters)
        assert parameters["controller"]["c0"] == 50.0
    signals = signals_from_netcdf(runs["7"] / "results.nc")
    assert f"controller.robust_state[{n_state}]" in signals and "controller.mode" in signals
