"""The Plume FMU's turbulent patchiness (issue 28, item 2): the kinematic-simulation perturbation
(``turbulence``; models/plume/readme.md, "Turbulent patchiness") through the real FMU with fmpy, its
statistics against the theory it claims (Kolmogorov's k^-5/3 spectrum, the rms it is given,
Richardson's scale-dependent diffusivity), its discrete divergence and mass, its determinism, and
the patchy scenarios. The figures the readme quotes are written by scripts/turbulence_figures.py and
checked here."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from plume_driver import logging_callbacks, restore_fmpy_logger, set_value, unzipped

from plumecosim.mission.plume_field import read_snapshots
from plumecosim.physics.turbulence import KinematicField, pair_exponent, sampled_field, spectrum_slope

SMALL = {"x_min": -20.0, "x_max": 20.0, "y_min": -20.0, "y_max": 20.0, "dx": 0.5, "min_feature_size": 1.0}


class Plume:
    """One Plume FMU instance through fmpy: parameters set, initialized from t = 0; its log in
    ``messages``."""

    def __init__(self, fmu: Path, parameters: dict, stop: float):
        description = read_model_description(fmu)
        self.variables = {v.name: v for v in description.modelVariables}
        self.messages: list[str] = []
        self.callbacks = logging_callbacks(self.messages)
        self.slave = FMU2Slave(
            guid=description.guid,
            unzipDirectory=unzipped(fmu),
            modelIdentifier=description.coSimulation.modelIdentifier,
            instanceName="plume",
        )
        self.slave.instantiate(callbacks=self.callbacks)
        self.t = 0.0
        try:
            self.slave.setupExperiment(startTime=0.0, stopTime=stop)
            self.slave.enterInitializationMode()
            self.set(parameters)
            self.slave.exitInitializationMode()
        except Exception:
            self.close(terminate=False)
            raise

    def set(self, values: dict) -> None:
        for name, value in values.items():
            set_value(self.slave, self.variables[name], value)

    def real(self, name: str) -> float:
        return self.slave.getReal([self.variables[name].valueReference])[0]

    def run(self, stop: float, step: float) -> None:
        for _ in range(round((stop - self.t) / step)):
            self.slave.doStep(self.t, step)
            self.t = round((self.t + step) / step) * step

    def close(self, terminate: bool = True) -> None:
        if terminate:
            self.slave.terminate()
        self.slave.freeInstance()
        restore_fmpy_logger()


def run_plume(fmu: Path, parameters: dict, stop: float, step: float) -> dict:
    """The outputs at the stop time (masses, divergence) of a run from 0 to ``stop``."""
    plume = Plume(fmu, parameters, stop)
    try:
        mass0 = plume.real("total_mass")
        plume.run(stop, step)
        names = ("total_mass", "mass_out", "mass_released", "turbulence_divergence")
        return {"mass0": mass0, **{name: plume.real(name) for name in names}}
    finally:
        plume.close()


@pytest.fixture(scope="module")
def plume_fmu(fmus: Path) -> Path:
    return fmus / "Plume.fmu"


# ------------------------------------------------------------------ the discrete field ----


@pytest.mark.parametrize("scheme", [0, 1], ids=["explicit", "adi"])
def test_a_periodic_box_with_turbulence_conserves_mass_and_its_faces_have_no_divergence(
    plume_fmu: Path, scheme
):
    # Face velocities are differences of one stream function at the cell corners, so each cell's
    # divergence cancels up to round-off (|u| ~ 0.1 m/s over dx = 0.5 m: 1e-13 1/s is ~1e3 ulps of
    # u/dx); the update is a difference of shared face fluxes, so the mass is the initial plus the
    # released to round-off (1e-12 relative, as for the uniform current).
    parameters = {
        **SMALL, "boundary": 2, "scheme": scheme, "spinup_time": 0.0, "release_rate": 20.0, "source_x": 2.0,
        "puff_mass": 500.0, "turbulence": True, "turbulence_rms": 0.05, "turbulence_outer_scale": 20.0,
        "current_u0": 0.1, "current_v0": -0.05, "turbulence_update": 0.7,
    }  # fmt: skip
    run = run_plume(plume_fmu, parameters, 30.0, 0.5)
    assert run["mass_out"] == 0.0
    assert abs(run["total_mass"] - run["mass0"] - run["mass_released"]) <= 1e-12 * run["total_mass"]
    assert run["mass_released"] == pytest.approx(600.0, rel=1e-12)
    assert 0 < run["turbulence_divergence"] <= 1e-13


@pytest.mark.parametrize("scheme", [0, 1], ids=["explicit", "adi"])
def test_turbulence_over_a_current_from_a_file_conserves_mass(plume_fmu: Path, scheme: int, tmp_path: Path):
    # The perturbation added to a current_file's faces (the stored-blend path): a periodic, divergence-free
    # shear from a file plus the turbulence keeps the mass to round-off (1e-12 relative), both schemes.
    from plumecosim.mission.currents import CurrentField

    axis = np.linspace(-20.0, 20.0, 41)
    time = np.array([0.0, 40.0])
    t3, y3, x3 = np.meshgrid(time, axis, axis, indexing="ij")
    u = np.ascontiguousarray(0.1 + 0.05 * np.sin(2 * np.pi * y3 / 40.0))
    v = np.ascontiguousarray(0.05 * np.cos(2 * np.pi * x3 / 40.0) + 0 * t3)
    currents = CurrentField(axis, axis, time, u, v, "shear").fmu_file(tmp_path)
    parameters = {
        **SMALL, "boundary": 2, "scheme": scheme, "spinup_time": 0.0, "release_rate": 20.0, "source_x": 2.0,
        "puff_mass": 500.0, "turbulence": True, "turbulence_outer_scale": 20.0, "current_file": str(currents),
    }  # fmt: skip
    run = run_plume(plume_fmu, parameters, 30.0, 0.5)
    assert run["mass_out"] == 0.0
    assert abs(run["total_mass"] - run["mass0"] - run["mass_released"]) <= 1e-12 * run["total_mass"]
    assert 0 < run["turbulence_divergence"] <= 1e-13


@pytest.mark.parametrize("periodic", [True, False], ids=["periodic", "open"])
def test_the_current_at_the_vessel_is_the_python_twins_field(plume_fmu: Path, periodic: bool):
    # plumecosim.physics.turbulence draws the same modes from the same splitmix64 stream: the FMU's
    # current at the vessel (the mean plus the perturbation) is its value to 1e-15 m/s (the sums of 64
    # modes of 1e-2 m/s in another order of rounding).
    parameters = {
        **SMALL, "boundary": 2 if periodic else 0, "spinup_time": 0.0, "release_rate": 0.0,
        "turbulence": True, "turbulence_seed": 77, "turbulence_drift_u": 0.1, "turbulence_unsteadiness": 0.8,
        "current_u0": 0.1,
        "turbulence_outer_scale": 20.0,
    }  # fmt: skip
    twin = KinematicField.from_parameters(
        seed=77, drift=(0.1, 0.0), unsteadiness=0.8, outer_scale=20.0,
        periodic_box=(40.0, 40.0) if periodic else None,
    )  # fmt: skip
    plume = Plume(plume_fmu, parameters, 10.0)
    try:
        plume.run(10.0, 1.0)
        worst = 0.0
        for x, y in np.random.default_rng(3).uniform(-25.0, 25.0, (40, 2)):
            plume.set({"usv_x": x, "usv_y": y})
            u, v = twin.velocity(x, y, 10.0)
            worst = max(worst, abs(plume.real("current_u") - 0.1 - u), abs(plume.real("current_v") - v))
    finally:
        plume.close()
    assert worst <= 1e-15


# ------------------------------------------------------------ statistics against theory ----


def test_the_sampled_fields_energy_spectrum_falls_as_k_to_the_minus_five_thirds():
    # The field sampled on a 256 x 256 grid over a 120 m periodic box (its modes on the box's harmonics),
    # its energy binned in 8 logarithmic shells from 2 pi / 30 m to 2 pi / 2 m: the fitted slope is
    # Kolmogorov's -5/3 within 0.1 for each of three seeds (the rounding of each wavevector to a harmonic
    # moves the low shells' |k|, the one source of error; scripts/turbulence_figures.py writes the slopes).
    for seed in (1, 2, 3):
        twin, u, v = sampled_field(seed)
        slope, _, _ = spectrum_slope(u, v, 120.0, twin.k_min, twin.k_max)
        assert slope == pytest.approx(-5.0 / 3.0, abs=0.1), seed


def test_the_sampled_velocitys_rms_is_the_parameter():
    # Distinct harmonics of a periodic box are orthogonal on a grid that resolves them, so the grid mean
    # of (u^2 + v^2)/2 is the modes' energy, turbulence_rms^2, to round-off (1e-12 relative); each
    # component carries its share of the random directions (within 25 % of rms for the default 64 modes).
    twin, u, v = sampled_field(1)
    assert math.sqrt(np.mean(u**2 + v**2) / 2) == pytest.approx(0.03, rel=1e-12)
    for component in (u, v):
        assert math.sqrt(np.mean(component**2)) == pytest.approx(0.03, rel=0.25)
    k, energy = twin.spectrum()
    assert energy.sum() == pytest.approx(0.03**2, rel=1e-12)
    assert np.all(k >= twin.k_min * 0.8) and np.all(k <= twin.k_max * 1.05)


def puff_second_moments(fmu: Path, folder: Path, turbulence: bool, seed: int = 1):
    """(times, sigma_x^2 + sigma_y^2) of a 1 m puff in a 96 m periodic box, k = 0.01 m2/s, no mean current,
    over 240 s, from snapshots every 20 s."""
    snapshots = folder / f"puff-{int(turbulence)}-{seed}.bin"
    parameters = {
        "x_min": -48.0, "x_max": 48.0, "y_min": -48.0, "y_max": 48.0, "dx": 0.5, "min_feature_size": 1.0,
        "boundary": 2, "spinup_time": 0.0, "release_rate": 0.0, "puff_mass": 1000.0, "puff_x": 0.0,
        "puff_y": 0.0, "puff_width": 1.0, "k": 0.01, "current_u0": 0.0, "snapshot_interval": 20.0,
        "snapshot_file": str(snapshots), "turbulence": turbulence, "turbulence_seed": seed,
    }  # fmt: skip
    plume = Plume(fmu, parameters, 240.0)
    try:
        plume.run(240.0, 1.0)
    finally:
        plume.close()
    ds = read_snapshots(snapshots)
    c, x, y = ds.c.values, ds.x.values, ds.y.values
    mass = c.sum((1, 2))
    xc = (c * x).sum((1, 2)) / mass
    yc = (c * y[:, None]).sum((1, 2)) / mass
    s2 = (c * ((x - xc[:, None, None]) ** 2 + (y[:, None] - yc[:, None, None]) ** 2)).sum((1, 2)) / mass
    return ds.time.values, s2


SEEDS = (1, 2, 3, 4)


@pytest.mark.medium
def test_a_puff_in_the_turbulence_spreads_faster_than_by_diffusion_and_ever_faster_as_it_grows(
    plume_fmu: Path, tmp_path: Path
):
    # Without turbulence the discrete second moment grows by exactly 4 k t (the 5-point Laplacian's
    # moment identity on a box the puff does not reach: 1e-6 relative). With it (the default modes,
    # rms 0.03 m/s, 30 m to 2 m), averaged over four seeds, the turbulent part of the effective
    # diffusivity, K_t = (1/4) d(sigma^2)/dt - k, grows with the puff at every snapshot, to more than
    # 4 k and more than 5 times its first value by 240 s (the puff 1 m to about 6 m); the growth's
    # exponent is measured on pairs below (four seeds of one puff are too few for it).
    t, smooth = puff_second_moments(plume_fmu, tmp_path, False)
    np.testing.assert_allclose(smooth, 2.0 + 4 * 0.01 * t, rtol=1e-6)
    moments = np.mean([puff_second_moments(plume_fmu, tmp_path, True, seed)[1] for seed in SEEDS], axis=0)
    turbulent = np.diff(moments) / np.diff(t) / 4 - 0.01
    assert np.all(np.diff(turbulent) > 0)
    assert turbulent[-1] > 4 * 0.01 and turbulent[-1] > 5 * turbulent[0]
    assert np.all(moments[1:] > smooth[1:])


def test_the_pairs_relative_diffusivity_grows_with_scale_between_fickian_and_richardson():
    # Pairs 0.5 m apart in the FMU's field (rms 0.1 m/s so that they reach 15 m in 300 s; the exponent
    # does not depend on the rms, which only scales time), three seeds: the relative diffusivity grows
    # with the separation l as l^p over 3-15 m (within the 2-30 m inertial range). Fickian diffusion is
    # p = 0, Richardson's law 4/3, Okubo's oceanic diagrams about 1.15; kinematic simulation without
    # the large eddies' sweeping is known to fall short of Richardson's 4/3 (Thalabard, Krstulovic &
    # Bec, J. Fluid Mech. 755, 2014), and the range ends at half the outer scale, where K levels off.
    # The bound: 0.6 <= p <= 1.4 (the measured p: scripts/turbulence_figures.py, the readme's block).
    assert 0.6 <= pair_exponent() <= 1.4


# ------------------------------------------------------------------------ determinism ----


def field_bits(fmu: Path, folder: Path, name: str, extra: dict, stop: float = 6.0) -> bytes:
    snapshots = folder / f"{name}.bin"
    parameters = {
        **SMALL, "spinup_time": 0.0, "release_rate": 50.0, "source_x": -5.0, "turbulence": True,
        "snapshot_file": str(snapshots), "snapshot_interval": 3.0, **extra,
    }  # fmt: skip
    plume = Plume(fmu, parameters, stop)
    try:
        plume.run(stop, 0.5)
    finally:
        plume.close()
    return snapshots.read_bytes()


def test_the_same_seed_gives_the_same_bits_and_another_seed_another_field(plume_fmu: Path, tmp_path: Path):
    first = field_bits(plume_fmu, tmp_path, "a", {"turbulence_seed": 5})
    assert field_bits(plume_fmu, tmp_path, "b", {"turbulence_seed": 5}) == first
    assert field_bits(plume_fmu, tmp_path, "c", {"turbulence_seed": 6}) != first
    assert field_bits(plume_fmu, tmp_path, "d", {"turbulence": False}) != first


def test_the_field_is_the_same_bits_for_any_thread_count(plume_fmu: Path, tmp_path: Path):
    # 1000 x 1000 cells (the threads start at 1e6 cells): the slices' rows and the advection's blocks
    # are shared among the threads, each value computed by the same operations.
    grid = {"x_min": -125.0, "x_max": 125.0, "y_min": -125.0, "y_max": 125.0, "dx": 0.25, "scheme": 1}
    runs = [
        field_bits(plume_fmu, tmp_path, f"t{n}", {**grid, "threads": n, "turbulence_seed": 9}, 3.0)
        for n in (1, 2)
    ]
    assert runs[0] == runs[1]


def test_the_slices_computed_ahead_are_the_same_bits_as_in_the_step(plume_fmu: Path, tmp_path: Path):
    # 160 x 160 cells (below the threads' 1e6 cells, a slice of 64 modes above the 1e6 modes x corners
    # from which the next bracket's slice is computed ahead on a thread of its own, threads >= 2):
    # the same bytes as with threads = 1, every slice computed in the step.
    grid = {"dx": 0.25, "scheme": 1}
    runs = [
        field_bits(plume_fmu, tmp_path, f"ahead{n}", {**grid, "threads": n, "turbulence_seed": 9}, 6.0)
        for n in (1, 2)
    ]
    assert runs[0] == runs[1]


# ---------------------------------------------------------------------------- errors ----


@pytest.mark.parametrize(
    "parameters, words",
    [
        ({"turbulence_inner_scale": 1.5}, "turbulence_inner_scale = 1.5 m must be >= 4*dx = 2 m"),
        ({"turbulence_outer_scale": 2.0}, "turbulence_outer_scale = 2 m must exceed turbulence_inner_scale"),
        (
            {"boundary": 2, "turbulence_modes": 1000, "turbulence_outer_scale": 10.0},
            "too few distinct harmonics",
        ),
    ],
    ids=["inner scale", "outer scale", "harmonics"],
)
def test_parameters_the_grid_cannot_hold_are_refused_in_one_line(plume_fmu: Path, parameters, words):
    base = {**SMALL, "spinup_time": 0.0, "release_rate": 0.0, "turbulence": True}
    messages: list[str] = []
    with pytest.raises(Exception, match="fmi2ExitInitializationMode"):
        plume = Plume.__new__(Plume)
        try:
            Plume.__init__(plume, plume_fmu, {**base, **parameters}, 1.0)
        finally:
            messages = plume.messages
    errors = [line for line in messages if words in line]
    assert len(errors) == 1 and "\n" not in errors[0], messages


# ------------------------------------------------------------------- the patchy cases ----


@pytest.mark.parametrize("case", ["patchy_case1", "patchy_case2"])
@pytest.mark.parametrize("controller", [(), ("controller=integrity",)], ids=["paper", "integrity"])
def test_the_patchy_cases_run_with_both_controllers_and_track_the_curve(scenario_run, case, controller):
    # Each patchy case runs to its stop time with the paper's law and the integrity controller, and the
    # vessel stays within 2.5 m of the true (patchy) curve after the transient (the figures: run the
    # scenarios; the bound leaves about half a metre over the worst of the four when it was set).
    metrics, _ = scenario_run(case, *controller)
    assert metrics["status"] == "ok"
    assert metrics["max_distance_to_curve_m"] < 2.5
    assert metrics["outside_domain_fraction"] == 0


@pytest.mark.medium
def test_the_turbulence_figures_in_the_readme_are_what_the_script_measures(scenario_run):
    # scripts/turbulence_figures.py's block of models/plume/readme.md, measured again on the session's
    # runs: every figure within one unit of its last digit (the runs and draws are deterministic).
    import importlib.util

    root = Path(__file__).resolve().parent.parent
    spec = importlib.util.spec_from_file_location(
        "turbulence_figures", root / "scripts" / "turbulence_figures.py"
    )
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    figures = script.measure(lambda case, overrides: scenario_run(case, *overrides)[1])
    block = script._block_module()
    text = script.README.read_text()
    committed = block.committed(text, script.START, script.END)
    assert block.differences(committed, script.block(figures), block.last_digit) == []


def test_verify_says_no_model_covers_turbulence():
    # verify's models have no eddies: on a patchy case every verdict is NOT COVERED, never PASS.
    from plumecosim.paths import SCENARIOS_DIR
    from plumecosim.runtime.system import load_system
    from plumecosim.verify.coverage import MODELS, scenario_features

    features = scenario_features(load_system(SCENARIOS_DIR / "patchy_case1.toml"))
    assert features["turbulence"]["rms"] == 0.05 and features["turbulence"]["seed"] == 1
    assert "turbulence" not in scenario_features(load_system(SCENARIOS_DIR / "paper_case1.toml"))
    assert not any("turbulence" in included for included in MODELS.values())
