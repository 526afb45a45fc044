"""The README's tables of measured figures (the paper's cases with the paper's law, the robust and the
integrity controller, the paper law's variants, the robust controller's harder cases, Case 1 with a
failed fluorometer) are what the code gives: ``scripts/readme_tables.py`` runs them and writes the
blocks, and the test below runs them again and compares. Likewise verify's figures in README.md and
models/controller/readme.md (``scripts/verify_tables.py``, compared on the verify results the suite
computes anyway: ``tests/conftest.py``'s session fixtures). The runs and verify are deterministic for
the scenarios' seeds, so the stated noise is the printed rounding: one unit of a figure's last digit."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_stale_figure_is_told_from_the_rounding() -> None:
    """The shared block code (``scripts/readme_block.py``, also the interop table's): a figure may move
    by one unit of its last printed digit; more, another count of figures, or other words fail; a
    README without the markers is an error, not an empty block (fast, no run)."""
    block = _script("readme_block")
    start, end = "<!-- x:start -->", "<!-- x:end -->"
    table = f"{start}\n| Case 1 | 2.24 ppb | 86.6 % | 0.114 / 0.365 m |\n{end}"
    assert block.committed(f"before\n{table}\nafter", start, end) == table
    assert block.replace("before\n", start, end, table) == f"before\n\n{table}\n"
    assert block.replace(f"a\n{table}\nb", start, end, table.replace("2.24", "2.30")).count("2.30") == 1
    assert block.last_digit("0.365") == pytest.approx(0.001) and block.last_digit("86.6") == pytest.approx(
        0.1
    )
    assert block.differences(table, table.replace("2.24", "2.25"), block.last_digit) == []
    assert block.differences(table, table.replace("86.6", "86.5"), block.last_digit) == []
    for stale in ("2.26", "2.0", "2.240 x"):
        assert len(block.differences(table, table.replace("2.24", stale), block.last_digit)) == 1
    assert len(block.differences(table, table.replace("Case 1", "Case 2"), block.last_digit)) == 1
    assert block.differences(table, f"{start}\n{end}", block.last_digit) == ["3 lines committed, 2 measured"]
    with pytest.raises(ValueError):
        block.committed("a README without the block", start, end)


@pytest.fixture(scope="module")
def measured(scenario_run):
    """The script and what its runs give (31 runs of Case 1 and Case 2, most of 60 s): the session's
    runs (``tests/conftest.py``'s ``scenario_run``), 13 of which ``tests/test_integrity_controller.py``
    makes and checks too (``tests/test_robust_controller.py`` makes 7 more again, with results.csv)."""
    script = _script("readme_tables")
    return script, script.measure(
        lambda case, overrides, events: scenario_run(case, *overrides, events=events)[1]
    )


@pytest.mark.medium
def test_the_readme_tables_are_what_the_runs_give(measured) -> None:
    script, figures = measured
    text = (ROOT / "README.md").read_text()
    stale = []
    for start, end, block in script.blocks(figures):
        stale += script.differences(script.readme_block.committed(text, start, end), block)
    assert not stale, "README's measured tables are stale; run scripts/readme_tables.py\n" + "\n".join(stale)


@pytest.mark.medium
def test_what_the_prose_around_the_tables_says(measured) -> None:
    """The README's words about the tables, which carry no figure, hold for the figures: with the
    paper's law a propeller is at its limit most of the time and the slower command cuts that; the
    robust columns meet issue 14's targets; the robust mode says track metres off the curve, the
    integrity mode never more than 1 m off; the integrity controller isolates each fault of the table
    for good and is nearer the curve than the robust one after it."""
    _, f = measured
    paper, slow = f["paper_case1/paper"], f["variant/slow_command"]
    assert paper["thruster_saturation_fraction"] > 0.5 > slow["thruster_saturation_fraction"]
    for case in ("paper_case1", "paper_case2"):
        robust, integrity = f[f"{case}/robust"], f[f"{case}/integrity"]
        assert robust["mean_distance_to_curve_m"] <= 0.2 and robust["max_distance_to_curve_m"] <= 0.5
        assert robust["rms_mean_reading_error_ppb"] <= 1.0
        assert abs(robust["mean_speed_over_ground_m_s"] - 1.5) <= 0.15
        assert robust["thruster_saturation_fraction"] <= 0.10 and robust["yaw_rate_oscillation_rad_s"] <= 0.05
        assert robust["track_off_m"] > 2.0 and integrity["track_off_m"] <= 1.0
    faults = [name.split("/")[1] for name in f if name.startswith("fault/") and name.endswith("/integrity")]
    assert len(faults) == 7
    for name in faults:
        robust, integrity = f[f"fault/{name}/robust"], f[f"fault/{name}/integrity"]
        assert integrity["isolated_to_the_end"] and integrity["track_off_m"] <= 1.0
        assert integrity["after_isolation_m"][0] <= robust["after_isolation_m"][0] + 0.05


# ------------------------------------------------------------------------ verify's figures


@pytest.fixture(scope="module")
def verified(verify_scenario, verify_report):
    """``scripts/verify_tables.py`` and verify's results on each of its configs: the session's verify
    runs (``tests/conftest.py``), which ``tests/test_robust_controller.py`` and ``tests/test_verify.py``
    check too; only the plain Case 1 is verified for these figures alone."""
    script = _script("verify_tables")
    assert script.DEFAULT_CONFIG == {"n_points": 12}  # verify_report's config
    results = {
        name: verify_report[0] if case is None else verify_scenario(case, *overrides)
        for name, (case, overrides) in script.CONFIGS.items()
    }
    return script, results


@pytest.mark.medium
def test_the_verify_figures_are_what_verify_gives(verified) -> None:
    """The blocks of verify's figures in README.md and models/controller/readme.md against verify's
    results: one unit of a figure's last digit (verify is deterministic: the rounding)."""
    script, results = verified
    stale = []
    for path, entries in script.blocks(results).items():
        text = path.read_text()
        for start, end, block in entries:
            try:
                old = script.readme_block.committed(text, start, end)
            except ValueError:
                stale.append(f"{path.name} has no block {start}")
                continue
            stale += [
                f"{path.name}: {line}" for line in script.readme_block.differences(old, block, script.NOISE)
            ]
    assert not stale, "verify's figures are stale; run scripts/verify_tables.py\n" + "\n".join(stale)


@pytest.mark.medium
def test_what_the_prose_around_the_verify_figures_says(verified) -> None:
    """The words around the blocks, which carry no figure, hold for verify's results: on Case 1 the
    derived law passes checks 1-3 and fails check 5 at the paper's k2, its edge far below it (under
    a quarter); the printed law fails checks 1-3 and is unstable at every sampling period; with the
    robust controller check 5 passes on both cases, check 7 settles every start on Case 2 and fails
    on Case 1 (the start 6 m outside the curve, at rest), checks 1-4 and 6 say NOT COVERED; its
    guidance follows the moving curve within check 1's 0.2 m; the patrol's multipliers are well
    inside the unit circle."""
    _, r = verified
    case1 = r["paper_case1"]
    derived = {
        check: case1[check]["variants"]["derived"] for check in ("level_set", "closed_loop", "sampled_loop")
    }
    printed = {
        check: case1[check]["variants"]["printed"] for check in ("level_set", "closed_loop", "sampled_loop")
    }
    assert all(v["passed"] for v in derived.values()) and not any(v["passed"] for v in printed.values())
    assert printed["sampled_loop"]["max_stable_period_s"] == 0.0
    vessel = case1["vessel_loop"]["variants"]["derived"]
    assert not vessel["passed"] and vessel["k2_edge_per_s"] < case1["controller"]["k2"] / 4
    assert case1["vessel_loop"]["verdict"] == "FAIL"
    for case in ("paper_case1", "paper_case2"):
        v = r[f"{case}/robust"]
        assert v["vessel_loop"]["verdict"] == "PASS"
        assert v["failed"] == ([] if case == "paper_case2" else ["region_of_attraction"])
        assert all(v[check]["verdict"] == "NOT COVERED" for check in (*v["checks"][:4], "convergence"))
        assert v["level_set"]["variants"]["robust"]["max_steady_distance_m"] <= 0.2
        assert v["vessel_loop"]["variants"]["robust"]["spectral_radius_per_lap"] < 0.5
    (failure,) = r["paper_case1/robust"]["region_of_attraction"]["failures"]
    assert failure["distance_m"] == -6.0 and failure["speed_m_s"] == 0.0


def test_the_benchmark_table_lists_the_benches_and_no_figure() -> None:
    """README's Benchmarks table names every ``bench/bench_*.py`` once and no other, and carries no
    measured figure (no number with a decimal point): the benches print their figures, which move
    with the shared machine's load, so the README says what each measures and against what (fast)."""
    block = _script("readme_block")
    text = (ROOT / "README.md").read_text()
    section = text[text.index("## Benchmarks\n") : text.index("<!-- interop:start")]
    rows = [line for line in section.splitlines() if line.startswith("| `bench_")]
    named = [row.split("`")[1] for row in rows]
    assert sorted(named) == sorted(path.name for path in (ROOT / "bench").glob("bench_*.py"))
    assert len(set(named)) == len(named)
    assert [line for line in section.splitlines() if block.FIGURE.search(line)] == []


# ------------------------------------------------------------------- figures derived from parameters


def test_the_usv_readmes_derived_figures_are_what_the_equations_give() -> None:
    """models/usv/readme.md's derived figures (full reverse, the nominal shaft speed, the surge time
    constant, the tightest turn, the Munk moment's sway-yaw eigenvalues) are what
    ``scripts/model_figures.py`` computes from ``usv.default_parameters()`` and the casadi equations, to
    one unit of the last digit (fast, no run)."""
    script = _script("model_figures")
    text = script.USV_README.read_text()
    stale = []
    for start, end, block in script.blocks(script.figures()):
        stale += script.readme_block.differences(
            script.readme_block.committed(text, start, end), block, script.NOISE
        )
    assert not stale, (
        "models/usv/readme.md's derived figures are stale; run scripts/model_figures.py\n" + "\n".join(stale)
    )


def test_the_usv_readmes_parameter_table_is_the_default_parameters() -> None:
    """Each default of the parameter table is ``usv.default_parameters()``'s to its printed digits, and
    the derivations' figures (Otter's X_u, T_max, n_max in rad/s, the pontoons' draft) are what the
    constants of ``plumecosim.physics.usv`` give (fast)."""
    import math

    from plumecosim.physics import usv

    block = _script("readme_block")
    p = usv.default_parameters()
    text = (ROOT / "models" / "usv" / "readme.md").read_text()
    for name, value in p.items():
        (row,) = [line for line in text.splitlines() if line.startswith(f"| `{name}` |")]
        printed = row.split("|")[2].strip()
        assert abs(float(printed) - value) <= block.last_digit(printed) / 2 + 1e-12, (name, printed, value)
    thrust_max = 0.5 * usv.OTTER_BOLLARD_KGF * usv.GRAVITY
    mass = usv.MASS_HULL + usv.MASS_PAYLOAD
    derived = {
        "X_u = -24.4 g / U_max,Otter = -": usv.OTTER_BOLLARD_KGF * usv.GRAVITY / usv.OTTER_TOP_SPEED,
        "`T_max = 0.5 · 24.4 kgf` = ": thrust_max,
        "sqrt(T_max / k_pos)` (": p["n_max"] * 2 * math.pi,
        "draft `T = m / (rho · 2 C_b B_pont L)` = ": mass
        / (usv.RHO_WATER * 2 * usv.PONTOON_BLOCK_COEFF * usv.PONTOON_BEAM * usv.LENGTH),
    }
    for before, value in derived.items():
        printed = block.FIGURE.match(text[text.index(before) + len(before) :]).group()
        assert abs(float(printed) - value) <= block.last_digit(printed) / 2 + 1e-12, (before, printed, value)


def test_case1s_comment_states_the_size_of_its_curve() -> None:
    """scenarios/paper_case1.toml's comment: the 50 ppb curve of the exact continuous source (the
    config verify builds for Case 1, no stirring) measures about the stated metres across (its largest
    chord, to the metre) when the vessel starts and at the end of the run (fast, no run)."""
    import re

    import numpy as np

    from plumecosim.paths import SCENARIOS_DIR
    from plumecosim.physics.plume_exact import plume_from_dict
    from plumecosim.runtime.system import load_system
    from plumecosim.verify.config import load_config

    scenario = SCENARIOS_DIR / "paper_case1.toml"
    comment = " ".join(
        line.lstrip("# ") for line in scenario.read_text().splitlines() if line.startswith("#")
    )
    start, end = map(
        int,
        re.search(r"about (\d+) m across when the vessel starts and (\d+) m\s+at the end", comment).groups(),
    )
    plume = plume_from_dict(load_config(scenario).plume)
    system = load_system(scenario)
    stop = system.stop - system.start
    for time, stated in ((0.0, start), (stop, end)):
        points = np.asarray(plume.level_points(50.0, 48, time))
        chord = np.hypot(*(points[:, None, :] - points[None, :, :]).transpose(2, 0, 1)).max()
        assert abs(chord - stated) <= 0.5, (time, chord, stated)
