"""The figures answer the questions asked of them (issue 30, item 6): each names its run (scenario,
controller law, seed); the map shows the current, the dye source and the path by time; the sensors'
readings stand beside the true concentration; the controller's modes are drawn by name; study axes
say each name and unit once. Drawn from synthetic signals into Figure objects that are inspected
(``Figure.savefig`` records them instead of writing), but for one short Case 1 run that checks the
caption reaches the figures from ``plumecosim run`` and from a redraw."""

from __future__ import annotations

import re
import tomllib
import types

import numpy as np
import pytest
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.text import Annotation

from plumecosim.mission import plots
from plumecosim.mission.metrics import Field
from plumecosim.paths import DEFAULT_SCENARIO, MODELS_DIR

T_END, H = 10.0, 0.05
CURRENT = (-0.06, 0.08)  # m/s: 0.10 m/s towards the north-north-west
SOURCE = (1.0, -2.0)
PARAMETERS = {
    "controller.law_variant": 2.0,
    "sensor.seed": 7.0,
    "controller.k2": 11.0,
    "plume.source_x": SOURCE[0],
    "plume.source_y": SOURCE[1],
}
MODE = np.repeat([0, 1, 4, 5, 0], [80, 20, 40, 40, 21])  # 201 samples: track, search, approach, ...
OFFSETS = ((0.9, 0.0), (0.0, 0.6), (-0.9, 0.0), (0.0, -0.6))


@pytest.fixture
def drawn(monkeypatch) -> list[Figure]:
    """The figures drawn from here on, in order; none is written."""
    figures: list[Figure] = []
    monkeypatch.setattr(Figure, "savefig", lambda fig, *args, **kwargs: figures.append(fig))
    return figures


def _field() -> Field:
    """A Gaussian plume around (0, 0) on a 1 m grid, one frame a second."""
    x = y = np.arange(-20.0, 20.5, 1.0)
    time = np.arange(0.0, T_END + 0.5, 1.0)
    xx, yy = np.meshgrid(x, y)
    c = np.array([100 * np.exp(-(xx**2 + yy**2) / (2 * (5 + 0.1 * t) ** 2)) for t in time])
    return Field(time, x, y, c)


def _signals(field: Field) -> dict[str, np.ndarray]:
    """A vessel circling the plume at 7 m, its sensors' true and measured (3 % high, +0.3 ppb)
    concentrations, the controller's outputs and modes, the current."""
    t = np.arange(0.0, T_END + H / 2, H)
    angle = 0.3 * t
    x, y, psi = 7 * np.cos(angle), 7 * np.sin(angle), angle + np.pi / 2
    signals = {"time": t, "usv.x": x, "usv.y": y, "usv.psi": psi}
    for i, (dx, dy) in enumerate(OFFSETS, start=1):
        sx, sy = x + dx * np.cos(psi) - dy * np.sin(psi), y + dx * np.sin(psi) + dy * np.cos(psi)
        true = np.array([field.sample(int(round(ti)), px, py) for ti, px, py in zip(t, sx, sy, strict=True)])
        signals |= {f"usv.sensor_x[{i}]": sx, f"usv.sensor_y[{i}]": sy, f"sensor.c_true[{i}]": true}
        signals[f"sensor.c_meas[{i}]"] = 1.03 * true + 0.3
    signals |= {
        "controller.xhat_x": x + 0.5, "controller.xhat_y": y,
        "controller.grad_x": -x, "controller.grad_y": -y,
        "controller.nu_ref": np.full_like(t, 1.0), "controller.n_port_cmd": np.full_like(t, 10.0),
        "controller.n_stbd_cmd": np.full_like(t, 12.0), "controller.mode": MODE.astype(float),
        "plume.current_u": np.full_like(t, CURRENT[0]), "plume.current_v": np.full_like(t, CURRENT[1]),
    }  # fmt: skip
    return signals


def _draw(tmp_path, signals, field, title="Case X", parameters=PARAMETERS, **kwargs) -> list:
    return plots.draw_figures(
        tmp_path, signals, field, 50.0, 1.5, 20.0, 3.0, False, None, title, parameters, **kwargs
    )


def _map_panels(fig: Figure) -> list:
    return [ax for ax in fig.axes if ax.get_title().startswith("t = ")]


def test_every_figure_names_the_scenario_the_controller_law_and_the_seed(tmp_path, drawn) -> None:
    field = _field()
    paths = _draw(tmp_path, _signals(field), field)
    assert [p.name for p in paths] == [
        "sensors.png",
        "actuation.png",
        "trajectory.png",
        "tracking.png",
        "gradient.png",
    ]
    captions = {fig._suptitle.get_text().replace("\n", " ") for fig in drawn}
    assert captions == {"Case X · controller: robust (law_variant 2) · seed: sensor.seed 7"}
    drawn.clear()
    _draw(tmp_path, _signals(field), field, parameters={**PARAMETERS, "controller.law_variant": 0.0})
    assert {fig._suptitle.get_text().replace("\n", " ") for fig in drawn} == {
        "Case X · controller: paper law (law_variant 0) · seed: sensor.seed 7"
    }


def test_the_sensors_are_drawn_beside_the_map_unless_the_animation_is(tmp_path, drawn, monkeypatch) -> None:
    monkeypatch.setattr(plots, "animate", lambda signals, field, c0, path, *rest: path)
    field = _field()
    signals = _signals(field)
    names = {}
    for animation in (False, True):
        for part in ("map", "others", "all"):
            paths = plots.draw_figures(tmp_path, signals, field, 50.0, 1.5, 20.0, 3.0, animation, part=part)
            names[animation, part] = [path.name for path in paths]
    assert names[False, "map"] == ["sensors.png", "trajectory.png"]
    assert names[True, "map"] == ["trajectory.png", "trajectory.gif"]
    assert names[True, "others"] == ["sensors.png", "actuation.png", "tracking.png", "gradient.png"]
    for animation in (False, True):
        both = names[animation, "map"] + names[animation, "others"]
        assert sorted(both) == sorted(names[animation, "all"]) and len(set(both)) == len(both)
    # no field: the sensors and the actuation, one a part
    assert [
        p.name for p in plots.draw_figures(tmp_path, signals, None, 50.0, 1.5, 20.0, 3.0, True, part="map")
    ] == ["sensors.png"]


def test_the_caption_names_every_seed_and_leaves_out_what_is_not_known() -> None:
    assert plots.run_caption("Case", {"sensor.fault_seed": 3, "plume.seed": 4.0, "sensor.seeds_used": 1}) == (
        "Case · seed: sensor.fault_seed 3, plume.seed 4"
    )
    assert plots.run_caption(None, {"controller.law_variant": 1}) == (
        "controller: paper law as printed (law_variant 1)"
    )
    assert plots.run_caption(None, None) == ""


def test_the_law_variants_and_modes_are_those_of_the_controller() -> None:
    from plumecosim.physics.controller import PARAMETER_LIMITS

    limits = dict(PARAMETER_LIMITS["law_variant"])
    assert set(limits) == set(plots.LAW_VARIANTS)
    assert all(limits[v] in plots.LAW_VARIANTS[v] for v in (1, 2, 3)) and limits[0] == "derived"
    table = tomllib.loads((MODELS_DIR / "controller" / "model.toml").read_text())
    (mode,) = [v for v in table["variable"] if v["name"] == "mode"]
    named = re.findall(r"(?:^|, )(\d) ([a-z-]+)", mode["description"])
    assert [(int(value), name.replace("-", "")) for value, name in named] == list(enumerate(plots.MODES))


def test_the_map_shows_the_current_the_source_and_the_path_coloured_by_time(tmp_path, drawn) -> None:
    field = _field()
    _draw(tmp_path, _signals(field), field, part="map")
    (fig,) = [fig for fig in drawn if _map_panels(fig)]
    panels = _map_panels(fig)
    assert len(panels) == 4
    for ax, asked in zip(panels, np.linspace(0.0, T_END, 4), strict=True):
        when = field.time[np.argmin(np.abs(field.time - asked))]  # the snapshot nearest
        assert ax.get_title() == f"t = {when:.0f} s"
        (current,) = [a for a in ax.texts if a.get_gid() == "current"]
        assert isinstance(current, Annotation) and current.arrow_patch is not None
        direction = np.subtract(current.xy, current.xyann)
        cross = direction[0] * CURRENT[1] - direction[1] * CURRENT[0]
        assert cross == pytest.approx(0, abs=1e-9) and np.dot(direction, CURRENT) > 0
        assert any(text.get_text() == "current 0.10 m/s" for text in ax.texts)
        (source,) = [line for line in ax.lines if line.get_gid() == "source"]
        assert (source.get_xdata()[0], source.get_ydata()[0]) == SOURCE and source.get_marker() == "*"
        (path,) = [c for c in ax.collections if c.get_gid() == "path"]
        assert isinstance(path, LineCollection) and path.cmap.name == plots.TIME_COLOURS
        times = path.get_array()
        if when == 0:
            assert len(times) == 0
        else:  # the segments' mid times, from the start to the panel's time
            assert times[0] == pytest.approx(H / 2) and times[-1] == pytest.approx(when - H / 2)
            assert np.all(np.diff(times) > 0)
        assert path.norm.vmin == 0 and path.norm.vmax == pytest.approx(T_END)  # one scale on every panel
    bars = {ax.get_ylabel(): ax for ax in fig.axes if ax not in panels}
    assert set(bars) == {"time since the start [s]", "dye concentration [ppb]"}
    assert any(path.colorbar is not None and path.colorbar.ax is bars["time since the start [s]"] for path in
               (c for ax in panels for c in ax.collections if c.get_gid() == "path"))  # fmt: skip
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "current" in labels and "dye source (1, -2) m" in labels


def test_the_current_comes_from_the_vessel_or_the_plume_parameters_else_is_left_out(tmp_path, drawn) -> None:
    field = _field()
    signals = _signals(field)
    u, v = signals.pop("plume.current_u"), signals.pop("plume.current_v")
    cases = {
        "vessel": ({**signals, "usv.current_u": -u, "usv.current_v": -v}, PARAMETERS),
        "parameters": (signals, {**PARAMETERS, "plume.current_u0": 0.3, "plume.current_v0": 0.0}),
        "still": (signals, {**PARAMETERS, "plume.current_u0": 0.0, "plume.current_v0": 0.0}),
        "unknown": (signals, {"controller.law_variant": 0}),
    }
    for these, parameters in cases.values():
        _draw(tmp_path, these, field, parameters=parameters, part="map")
    maps = [fig for fig in drawn if _map_panels(fig)]
    found = [[a for a in _map_panels(fig)[-1].texts if a.get_gid() == "current"] for fig in maps]
    assert np.dot(np.subtract(found[0][0].xy, found[0][0].xyann), CURRENT) < 0  # the vessel's, reversed
    assert np.subtract(found[1][0].xy, found[1][0].xyann)[1] == pytest.approx(0)  # 0.3 m/s east
    assert [a.get_text() for a in found[2]] == ["no current"]
    assert found[3] == []
    assert not any(line.get_gid() == "source" for line in _map_panels(maps[3])[-1].lines)


def test_the_sensors_figure_puts_each_reading_beside_the_true_concentration(tmp_path, drawn) -> None:
    field = _field()
    signals = _signals(field)
    plots.plot_sensors(signals, 50.0, tmp_path / "sensors.png", "caption")
    top, bottom = drawn[0].axes
    lines = {line.get_label(): line for line in top.lines}
    for i in range(1, 5):
        np.testing.assert_array_equal(
            lines[f"sensor {i} measured"].get_ydata(), signals[f"sensor.c_meas[{i}]"]
        )
        np.testing.assert_array_equal(lines[f"sensor {i} true"].get_ydata(), signals[f"sensor.c_true[{i}]"])
        assert lines[f"sensor {i} true"].get_color() == lines[f"sensor {i} measured"].get_color()
    errors = {
        line.get_label(): line.get_ydata() for line in bottom.lines if line.get_label().startswith("sensor")
    }
    for i in range(1, 5):  # the calibration error alone: 3 % of the true value and 0.3 ppb
        np.testing.assert_allclose(
            errors[f"sensor {i} measured − true"], 0.03 * signals[f"sensor.c_true[{i}]"] + 0.3
        )
    # the plume's concentration at the sensors when the sensor's input was not recorded
    plume = {k.replace("sensor.c_true", "plume.c"): v for k, v in signals.items()}
    plots.plot_sensors(plume, 50.0, tmp_path / "sensors.png")
    assert "sensor 3 true" in [line.get_label() for line in drawn[1].axes[0].lines]
    # neither: the readings alone, one panel
    alone = {k: v for k, v in signals.items() if "c_true" not in k}
    plots.plot_sensors(alone, 50.0, tmp_path / "sensors.png")
    assert len(drawn[2].axes) == 1 and not any("true" in line.get_label() for line in drawn[2].axes[0].lines)


def test_the_tracking_figure_draws_the_controllers_modes_by_name(tmp_path, drawn) -> None:
    field = _field()
    signals = _signals(field)
    plots.plot_tracking(signals, field, 50.0, 3.0, tmp_path / "tracking.png", "caption")
    *_, modes = drawn[0].axes
    assert [label.get_text() for label in modes.get_yticklabels()] == list(plots.MODES)
    assert modes.get_yticks().tolist() == list(range(len(plots.MODES)))
    (line,) = [line for line in modes.lines if line.get_gid() == "mode"]
    np.testing.assert_array_equal(line.get_ydata(), MODE)
    assert line.get_label().splitlines()[1:] == ["track 50 %, search 10 %", "approach 20 %, degraded 20 %"]
    assert modes.get_ylim()[0] > modes.get_ylim()[1]  # track on top
    without = {k: v for k, v in signals.items() if k != "controller.mode"}
    plots.plot_tracking(without, field, 50.0, 3.0, tmp_path / "tracking.png")
    assert len(drawn[1].axes) == 2


def test_the_animation_names_the_run_and_shows_the_current_and_the_source(tmp_path, monkeypatch) -> None:
    from matplotlib.animation import FuncAnimation

    seen = []

    def save(animation, path, writer=None):  # draws one frame instead of the GIF
        animation._func(5)
        animation._draw_was_started = True  # no warning that it was never drawn
        seen.append(animation._fig)

    monkeypatch.setattr(FuncAnimation, "save", save)
    field = _field()
    plots.animate(_signals(field), field, 50.0, tmp_path / "a.gif", 5, "Case X · caption", PARAMETERS)
    (ax,) = [ax for ax in seen[0].axes if ax.get_title().startswith("t = 5 s")]
    assert seen[0]._suptitle.get_text().replace("\n", " ") == "Case X · caption"
    assert [a.get_gid() for a in ax.texts if a.get_gid()] == ["current"]
    assert any(line.get_marker() == "*" and line.get_xdata()[0] == SOURCE[0] for line in ax.lines)


@pytest.fixture(scope="module")
def short_run(fmus, tmp_path_factory):
    """Case 1 for 5 s with the robust controller and seed 3, run as ``plumecosim run`` runs it;
    returns the run folder and the caption of every figure its workers drew (from what the run
    handed them: reading them from results.nc would fail)."""
    from plumecosim.mission import scenario

    out = tmp_path_factory.mktemp("figures") / "run"
    captions = out.parent / "captions.txt"
    title = plots._title

    def noted(fig, caption):
        with captions.open("a") as notes:
            notes.write(caption + "\n")
        title(fig, caption)

    with pytest.MonkeyPatch.context() as patch:  # the forked workers inherit it
        patch.setattr(plots, "run_label_from_results", lambda path: pytest.fail("read from results.nc"))
        patch.setattr(plots, "_title", noted)
        metrics = scenario.run_scenario(
            DEFAULT_SCENARIO, out, ["experiment.stop=5", "controller=robust"], seed=3
        )
    assert metrics["status"] == "ok"
    return out, captions.read_text().splitlines()


def test_a_scenario_run_names_its_run_on_every_figure(short_run) -> None:
    from plumecosim.runtime.seeds import component_seed

    _, captions = short_run
    # every Integer `*_seed` parameter is set by --seed, the plume's turbulence_seed too (unused there:
    # Case 1's plume has turbulence off)
    # the title names the command line's changes: the file's own says "track 50 ppb" whatever c0 is
    expected = (
        "Paper Case 1: track 50 ppb (--set experiment.stop=5 controller=robust) · controller: robust "
        f"(law_variant 2) · seed: plume.turbulence_seed "
        f"{component_seed(3, 'plume.turbulence_seed')}, sensor.seed {component_seed(3, 'sensor.seed')}"
    )
    assert captions == [expected] * 5


def test_a_run_drawn_again_reads_its_caption_and_source_from_results_nc(short_run, drawn) -> None:
    from plumecosim.mission.scenario import redraw_figures

    run, captions = short_run
    title, parameters = plots.run_label_from_results(run / "results.nc")
    assert title == "Paper Case 1: track 50 ppb (--set experiment.stop=5 controller=robust)"
    assert parameters["controller.law_variant"] == 2
    redraw_figures(run)
    assert [fig._suptitle.get_text().replace("\n", " ") for fig in drawn] == captions
    (fig,) = [fig for fig in drawn if _map_panels(fig)]
    assert any(line.get_gid() == "source" for line in _map_panels(fig)[0].lines)


def test_the_title_of_a_scenario_with_a_base_is_its_own() -> None:
    text = (
        '# base: a.toml\n[scenario]\ntitle = "Base"\n[experiment]\nstop = 1\n'
        '# b.toml\n[scenario]\ntitle = "Mine"\n'
    )
    from plumecosim.mission.scenario_file import recorded_settings

    assert recorded_settings(text).get("title") == "Mine"
    assert recorded_settings("[experiment]\nstop = 1\n").get("title") is None


def _study(layout: str):
    import xarray as xr

    units = {"controller.k1": "m2/(s.ppb2)", "controller.k2": "1/s", "yaw_rate_oscillation_rad_s": "rad/s"}
    k1, k2 = np.array([1.0, 3.0, 5.0]), np.array([0.3, 0.6])
    if layout == "grid":
        dataset = xr.Dataset(
            {
                "yaw_rate_oscillation_rad_s": (
                    ("controller.k1", "controller.k2"),
                    np.arange(6.0).reshape(3, 2),
                )
            },
            coords={"controller.k1": k1, "controller.k2": k2},
        )
    elif layout == "line":
        dataset = xr.Dataset(
            {"yaw_rate_oscillation_rad_s": (("controller.k1",), k1 / 2)}, coords={"controller.k1": k1}
        )
    else:
        dataset = xr.Dataset(
            {"yaw_rate_oscillation_rad_s": (("run",), k1 / 2)},
            coords={
                "run": np.arange(3),
                "controller.k1": ("run", k1),
                "controller.k2": ("run", k2[[0, 1, 0]]),
            },
        )
    for name, unit in units.items():
        if name in dataset.variables:
            dataset[name].attrs["units"] = unit
    dataset.attrs["study"] = "gains"
    return dataset


@pytest.mark.parametrize("layout", ["grid", "line", "sample"])
def test_study_axes_say_each_name_and_unit_once(layout, tmp_path, drawn) -> None:
    from plumecosim.studies.plots import plot_study

    (path,) = plot_study(_study(layout), tmp_path, ["yaw_rate_oscillation_rad_s"])
    assert path.name == "yaw_rate_oscillation_rad_s.png"
    (fig,) = drawn
    ax = fig.axes[0]
    labels = [a.get_xlabel() for a in fig.axes] + [a.get_ylabel() for a in fig.axes]
    assert ax.get_xlabel() == "controller.k1 [m²/(s·ppb²)]"
    assert "yaw rate oscillation [rad/s]" in labels
    if layout != "line":
        assert ax.get_ylabel() == "controller.k2 [1/s]"
    assert ax.get_title().startswith("gains: yaw rate oscillation")
    assert not any("_" in label or "rad_s" in label for label in labels)


def test_a_metric_loses_only_the_unit_it_ends_in() -> None:
    from plumecosim.studies.plots import axis_label

    assert axis_label("mean_speed_over_ground_m_s", "m/s") == "mean speed over ground [m/s]"
    assert axis_label("gradient_direction_error_median_deg", "deg") == "gradient direction error median [deg]"
    assert (
        axis_label("time_to_first_lock_s", "m") == "time to first lock s [m]"
    )  # the unit given, not guessed
    assert axis_label("thruster_saturation_fraction", "1") == "thruster saturation fraction [1]"
    assert axis_label("sensor.noise_std", "ppb") == "sensor.noise_std [ppb]"
    assert axis_label("m", "m") == "m [m]"


@pytest.mark.medium
def test_the_figures_of_a_scenario_with_a_base_are_redrawn(tmp_path):
    """Before: `plumecosim plot` of a run of paper_case2 (built on Case 1) failed reading the system
    text it records, two TOML documents one after the other."""
    from plumecosim.cli import main
    from plumecosim.paths import SCENARIOS_DIR

    out = tmp_path / "case2"
    scenario = str(SCENARIOS_DIR / "paper_case2.toml")
    assert main(["run", scenario, "--set", "experiment.stop=3", "--out", str(out), "-q"]) == 0
    (out / "tracking.png").unlink()
    assert main(["plot", str(out), "-q"]) == 0
    assert (out / "tracking.png").stat().st_size > 0


def test_the_gradient_figure_of_a_run_without_an_estimate_warns_nothing(tmp_path, monkeypatch):
    """A run stopped at 0.95 s (the fresh clone's CI, SIGTERM in the loop): every direction error is
    NaN after the transient, and numpy's All-NaN warning reached stderr, a second line."""
    import warnings

    from plumecosim.mission import plots

    t = np.linspace(0.0, 1.0, 5)
    nan = np.full_like(t, np.nan)
    field = types.SimpleNamespace()
    monkeypatch.setattr(plots, "gradient_comparison", lambda signals, field: (t, nan, nan))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plots.plot_gradient({"time": t}, field, 0.5, tmp_path / "gradient.png")
    assert (tmp_path / "gradient.png").stat().st_size > 0
