"""``scripts/sensing_ablation.py`` (docs/sensing.md): each variant takes out what it says and nothing
else, and the page says which worlds still fail with ideal sensing."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from scripts_module import load_script

from plumecosim.runtime.system import apply_overrides, load_system
from plumecosim.studies.search import Evaluation
from plumecosim.studies.space import load_space

ROOT = Path(__file__).resolve().parent.parent
SCALES = [f"sensor.cal_scale_error[{i}]" for i in range(1, 5)]
OFFSETS = [f"sensor.cal_offset_error[{i}]" for i in range(1, 5)]


@pytest.fixture(scope="module")
def ablation():
    return load_script("sensing_ablation")


@pytest.fixture(scope="module")
def faulty():
    """The first of the wide space's worlds with a sensor fault and some noise."""
    space = load_space(ROOT / "spaces" / "wide.toml", ["controller=integrity"])
    points = [space.decode(u) for u in space.sample(12)]
    point = next(p for p in points if p.events and p.values["sensor.noise_std"] > 0.1)
    return space, point


def _parameters(space, point) -> dict:
    values = apply_overrides(load_system(space.scenario), list(point.overrides)).parameter_values()
    return {key: value for key, (value, _) in values.items()}


def test_each_variant_changes_only_what_it_names(ablation, faulty) -> None:
    space, point = faulty
    before = _parameters(space, point)
    assert before["sensor.noise_std"] > 0.1 and any(before[k] != 0 for k in SCALES)
    changed = {
        "no noise": {"sensor.noise_std"},
        "no scale error": set(SCALES),
        "ideal sensing": {"sensor.noise_std", *SCALES, *OFFSETS},
    }
    for name, keys in changed.items():
        variant = ablation.VARIANTS[name](point)
        after = _parameters(space, variant)
        assert all(after[k] == 0.0 for k in keys), name
        assert {k: v for k, v in before.items() if k not in keys} == {
            k: v for k, v in after.items() if k not in keys
        }, name
        assert variant.events == (() if name == "ideal sensing" else point.events), name
    no_fault = ablation.VARIANTS["no fault"](point)
    assert no_fault.events == () and _parameters(space, no_fault) == before
    assert ablation.VARIANTS["as drawn"] is None


def test_the_page_names_the_worlds_ideal_sensing_does_not_save(ablation) -> None:
    space = load_space(ROOT / "spaces" / "wide.toml", ["controller=integrity"])
    points = [space.decode(u) for u in space.sample(3)]
    robustness = {"as drawn": [-1.0, -2.0, -math.inf], "ideal sensing": [0.3, -0.5, -math.inf]}
    results = {
        name: [
            Evaluation(i, p, "done", r, {"holds_after_lock": r}, 1.0)
            for i, (p, r) in enumerate(zip(points, robustness.get(name, [0.1, 0.1, 0.1]), strict=True))
        ]
        for name in ablation.VARIANTS
    }
    page = ablation._page(space, ["controller=integrity"], 3, results)
    assert "With ideal sensing 2 of the 3 worlds still fail (worlds 1, 2)" in page
    strong = [p.values["current_speed_m_s"] >= 0.15 for p in points]
    high = [p.values["controller.c0"] >= 80 for p in points]
    assert (
        f"Of those, {sum(strong[1:])} had a current of at least 0.15 m/s ({sum(strong)} of all 3 worlds) "
        f"and {sum(high[1:])} a level of at least 80 ppb ({sum(high)} of all 3)." in page
    )
    assert "| ideal sensing | 1 of 3 |" in page and "| no noise | 3 of 3 |" in page
    rows = [line for line in page.splitlines() if line.startswith("| 2 |")]
    assert len(rows) == 1 and rows[0].endswith("| -inf | 0.10 | 0.10 | 0.10 | -inf |")


def test_a_bad_override_is_one_line_and_status_2(ablation, tmp_path, capsys) -> None:
    status = ablation.main(["--set", "controller.no_such_parameter=1", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert status == 2 and len(err.splitlines()) == 1
    assert err.startswith("sensing_ablation: error: ") and "no_such_parameter" in err
    assert not list(tmp_path.iterdir())
