"""Hardware health is part of a run's result: held and lost records, gaps and reconnects of a board.

The fast tests compute the health (:func:`plumecosim.mission.metrics.hardware_health`) on
synthetic ``link_state`` records. The tests marked ``hil`` run Case 1 through ``plumecosim run``
with the real firmware on simavr (scripts/setup_hil.sh), paced to the wall clock: one run whose
emulator process is killed (SIGKILL) 4 s into 12 s, and a clean 6 s run.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import signal
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from plumecosim import cli
from plumecosim.hil.component import LINK_STATES, HILSensor, replay_outputs
from plumecosim.hil.emulator import build, toolchain_missing
from plumecosim.hil.link import ReadingState
from plumecosim.mission import metrics as mission_metrics
from plumecosim.mission.metrics import (
    DEGRADED_FRACTION,
    LINK_FRESH,
    LINK_HELD,
    LINK_LOST,
    degraded_reason,
    hardware_health,
    health_warning,
    held_value_note,
)
from plumecosim.mission.scenario import format_metrics
from plumecosim.runtime.results import signals_from_netcdf

# -- the health computed from records ---------------------------------------------------------------


def _records(states, stale=None, **more) -> dict:
    signals = {"time": 0.5 * np.arange(len(states)), "sensor.link_state": np.array(states, float)}
    if stale is not None:
        signals["sensor.stale"] = np.array(stale, float)  # recorded as 0/1, as in results.nc
    signals.update({f"sensor.{k}": np.array(v, float) for k, v in more.items()})
    return signals


def test_link_state_codes_are_the_hil_components():
    assert LINK_STATES == {
        ReadingState.FRESH: LINK_FRESH,
        ReadingState.HELD: LINK_HELD,
        ReadingState.LOST: LINK_LOST,
    }


def test_gaps_at_the_start_and_the_end_are_counted_and_the_longest_named():
    states = [1, 1, 0, 0, 0, 0, 1, 1, 2, 2]  # held at the start (a board still waking), lost at the end
    h = hardware_health(_records(states, stale=[s > 0 for s in states], sample_age=[0.5] * 9 + [3.25]))
    assert set(h) == {"sensor"}
    block = h["sensor"]
    assert block["records"] == 10 and block["held_records"] == 6
    assert block["held_fraction"] == 0.6 and block["lost_fraction"] == 0.2
    assert block["gaps"] == 2
    # the one at the end is the longer: 4 records of 0.5 s, from its first held record
    assert block["longest_gap_s"] == 2.0 and block["longest_gap_from_s"] == 3.0
    assert block["max_sample_age_s"] == 3.25
    assert "reconnects" not in block and "channels" not in block  # connects not recorded; one link
    # no transient: the metrics window is the whole run
    assert block["held_fraction_in_metrics"] == 0.6


def test_the_metrics_window_fraction_follows_the_transient():
    states = [0] * 6 + [1, 2, 2, 2]  # 10 records at 0, 0.5, ..., 4.5 s; held from 3 s
    fraction = {
        transient: hardware_health(_records(states), transient=transient)["sensor"][
            "held_fraction_in_metrics"
        ]
        for transient in (0.0, 1.0, 2.0, 100.0)
    }
    # t >= 0: 4 of 10; t >= 1: 4 of 8; t >= 2: 4 of 6; a transient longer than half the run skips
    # half of it (t >= 2.25: 4 of 5), as the metrics do (metrics_transient)
    assert fraction == {0.0: 0.4, 1.0: 0.5, 2.0: 4 / 6, 100.0: 0.8}


def test_a_reconnect_is_counted_and_stale_defaults_to_the_link_state():
    states = [0, 0, 1, 2, 0, 0, 0, 0]  # a drop: held, lost, fresh again on the new connection
    signals = _records(states, connects=[1, 1, 1, 1, 2, 2, 2, 2], connection_errors=[0, 0, 1, 3, 3, 3, 3, 3])
    block = hardware_health(signals)["sensor"]  # no 'stale' recorded: held = link_state != 0
    assert block["held_records"] == 2 and block["gaps"] == 1 and block["longest_gap_s"] == 1.0
    assert block["reconnects"] == 1 and block["connection_errors"] == 3
    warning = health_warning("sensor", block)
    assert warning == (
        "sensor board: 25 % of the run on held values, 12 % lost (longest gap 1 s, from t = 1 s); "
        "1 reconnect; metrics over those records use the held value"
    )


def test_a_healthy_link_has_a_block_but_no_warning_note_or_degraded_status():
    block = hardware_health(_records([0] * 8, stale=[0] * 8, connects=[1] * 8))["sensor"]
    assert block["held_fraction"] == 0 and block["gaps"] == 0 and block["reconnects"] == 0
    assert block["longest_gap_s"] == 0.0 and block["longest_gap_from_s"] is None
    assert health_warning("sensor", block) is None
    assert held_value_note("sensor", block) is None and degraded_reason("sensor", block) is None
    # a reconnect alone (no record held) is still worth a line
    reconnected = dict(block, reconnects=2)
    assert (
        health_warning("sensor", reconnected) == "sensor board: 0 % of the run on held values; 2 reconnects"
    )


def test_no_hil_component_gives_no_block():
    signals = {"time": np.arange(5.0), "sensor.c_meas[1]": np.ones(5), "usv.x": np.zeros(5)}
    assert hardware_health(signals) == {}


def test_per_channel_link_states_give_per_channel_figures():
    signals = {
        "time": np.arange(4.0),
        "probe.link_state[1]": np.array([0, 1, 1, 0]),
        "probe.link_state[2]": np.array([0, 0, 2, 2]),
        "probe.stale[2]": np.array([0, 0, 1, 1]),
    }
    block = hardware_health(signals)["probe"]
    assert block["channels"]["1"]["held_records"] == 2 and block["channels"]["1"]["lost_fraction"] == 0
    assert block["channels"]["2"]["held_records"] == 2 and block["channels"]["2"]["lost_fraction"] == 0.5
    # the component's figures count a record held when any channel is
    assert block["held_records"] == 3 and block["lost_fraction"] == 0.5 and block["longest_gap_s"] == 3.0


def test_degraded_beyond_half_of_the_metrics_window_and_notes_name_the_metrics():
    assert DEGRADED_FRACTION == 0.5
    half = hardware_health(_records([0, 0, 1, 1]))["sensor"]
    assert half["held_fraction_in_metrics"] == 0.5 and degraded_reason("sensor", half) is None
    more = hardware_health(_records([0, 1, 1, 1]))["sensor"]
    assert degraded_reason("sensor", more) == (
        "sensor board: 75 % of the metrics window on held values, more than 50 %: "
        "the metrics describe the held value more than the measurements"
    )
    note = held_value_note("sensor", half)
    assert note.startswith(
        "rms_mean_reading_error_ppb and mean_reading_ppb average sensor.c_meas, of which 50 %"
    )
    assert "probe's outputs" in held_value_note("probe", half)


def test_percentages_in_messages_are_never_rounded_to_0_or_100():
    assert [mission_metrics._percent(f) for f in (0.0, 0.004, 0.5, 0.996, 1.0)] == [
        "0 %",
        "< 1 %",
        "50 %",
        "> 99 %",
        "100 %",
    ]


def test_the_terminal_table_flattens_the_block_per_component():
    table = format_metrics({"status": "ok", "hardware_health": {"sensor": {"held_fraction": 0.25}}})
    assert re.search(r"^  hardware_health\.sensor\.held_fraction +0\.25$", table, re.M)


# -- Case 1 with the board killed mid-run, through plumecosim run -----------------------------------

STOP, KILL_AT, STEP = 12.0, 4.0, 0.05  # s of simulated (and wall) time; Case 1's macro step
WARNING = re.compile(
    r"^plumecosim: warning: sensor board: (\d+) % of the run on held values, (\d+) % lost "
    r"\(longest gap ([\d.]+) s, from t = ([\d.]+) s\); metrics over those records use the held value$",
    re.M,
)


@pytest.fixture(scope="module")
def emulator_built() -> None:
    reason = toolchain_missing()
    if reason:
        pytest.skip(f"HIL toolchain missing ({reason}); run scripts/setup_hil.sh")
    build()


def _cli_run(out: Path, stop: float, kill_at: float | None) -> SimpleNamespace:
    """``plumecosim run paper_case1 --set sensor=hil``; the emulator is killed in the step at ``kill_at``."""
    killed: list[float] = []
    held_open: list[int] = []
    step = HILSensor.do_step

    def do_step(self, t: float, h: float) -> None:
        if kill_at is not None and t >= kill_at and not killed:
            # the dead board's pty stays open here until the run ends, so its number is not given to a
            # pty another test process opens meanwhile (pytest-xdist): the link, reopening the path,
            # would connect to that other board
            held_open.append(os.open(self.board.pty_path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK))
            os.kill(self.board.pid, signal.SIGKILL)  # the board disappears: its process dies
            killed.append(t)
        step(self, t, h)

    stdout, stderr = io.StringIO(), io.StringIO()
    with (
        pytest.MonkeyPatch.context() as patch,
        contextlib.redirect_stdout(stdout),
        contextlib.redirect_stderr(stderr),
    ):
        patch.setattr(HILSensor, "do_step", do_step)
        code = cli.main(
            [
                "run",
                "paper_case1",
                "--set",
                "sensor=hil",
                "--set",
                f"experiment.stop={stop}",
                "--out",
                str(out),
            ]
        )
    for fd in held_open:
        os.close(fd)
    metrics = json.loads((out / "metrics.json").read_text())
    return SimpleNamespace(code=code, out=out, metrics=metrics, stderr=stderr.getvalue(), killed=killed)


@pytest.fixture(scope="module")
def killed_run(fmus, emulator_built, tmp_path_factory):
    return _cli_run(tmp_path_factory.mktemp("hil_killed"), STOP, KILL_AT)


@pytest.fixture(scope="module")
def clean_run(fmus, emulator_built, tmp_path_factory):
    return _cli_run(tmp_path_factory.mktemp("hil_clean"), 6.0, None)


@pytest.mark.medium
@pytest.mark.hil
def test_a_board_killed_mid_run_is_in_the_metrics_the_warning_and_the_status(killed_run):
    run, m = killed_run, killed_run.metrics
    assert run.killed == [KILL_AT]
    h = m["hardware_health"]["sensor"]
    n = round(STOP / STEP) + 1
    assert h["records"] == n
    # the last sample was taken at most one board period (0.1 s) before the kill; its value is held
    # once it is older than stale_after = 0.3 s (a record shows the query at the step's start), so
    # the gap starts at 4.25-4.4 s and lasts to the end; LOST from hold_for = 2 s after that sample.
    # Widened by 0.25 s for a loaded host (a late sample before the kill starts the gap earlier).
    assert h["gaps"] >= 1 and 4.0 <= h["longest_gap_from_s"] <= 4.65
    assert h["longest_gap_s"] == pytest.approx(STOP + STEP - h["longest_gap_from_s"], abs=1e-6)
    assert 0.6 <= h["held_fraction"] <= 0.68 and 0.45 <= h["lost_fraction"] <= 0.52
    assert h["held_fraction_in_metrics"] == 1.0  # the metrics window: t >= 6 s (half the 12 s run)
    assert STOP - KILL_AT - 0.2 <= h["max_sample_age_s"] <= STOP - KILL_AT + 0.4
    assert h["reconnects"] == 0 and h["connection_errors"] >= 1  # the pty is gone: every reopen fails
    # most of its metrics window held: degraded, and plumecosim run exits 1 naming why
    assert m["status"] == "degraded" and "100 % of the metrics window on held values" in m["error"]
    assert run.code == 1
    assert f"plumecosim: error: run degraded: {m['error']} (results in {run.out})" in run.stderr
    # one warning line on stderr, with the figures of metrics.json
    found = WARNING.findall(run.stderr)
    assert len(found) == 1 and run.stderr.count("plumecosim: warning:") == 1
    held, lost, gap, start = found[0]
    assert (int(held), int(lost)) == (round(100 * h["held_fraction"]), round(100 * h["lost_fraction"]))
    assert (
        float(gap) == pytest.approx(h["longest_gap_s"], rel=1e-3) and float(start) == h["longest_gap_from_s"]
    )
    # the metrics over held values say so, in metrics.json and on stderr
    note = next(n for n in m["notes"] if n.startswith("rms_mean_reading_error_ppb and mean_reading_ppb"))
    assert "100 % in the metrics window are held values" in note
    assert f"plumecosim: note: {note}" in run.stderr


@pytest.mark.medium
@pytest.mark.hil
def test_the_killed_runs_metrics_are_the_held_value_and_its_log_replays_to_the_same_health(killed_run):
    signals = signals_from_netcdf(killed_run.out / "results.nc")
    held = signals["sensor.stale"].astype(bool)
    c_meas = np.array([signals[f"sensor.c_meas[{i}]"] for i in range(1, 5)])
    assert (c_meas[:, held] == c_meas[:, [np.argmax(held)]]).all()  # frozen at the last good sample
    # the whole metrics window is held: the mean reading is the held value's, to rounding
    assert killed_run.metrics["mean_reading_ppb"] == pytest.approx(c_meas[:, -1].mean(), abs=1e-9)
    # the health needs only the records: the raw log, replayed, gives the same block
    replayed = replay_outputs(
        killed_run.out / "sensor_raw_log.jsonl",
        signals["sensor.samples_received"],
        signals["sensor.host_time"],
        0.3,
        2.0,
    )
    from_log = hardware_health(
        {"time": signals["time"], **{f"sensor.{k}": v for k, v in replayed.items()}}, transient=20.0
    )["sensor"]
    recorded = dict(killed_run.metrics["hardware_health"]["sensor"])
    del recorded["reconnects"], recorded["connection_errors"]  # counters: not in the log's replay
    assert from_log == recorded


@pytest.mark.medium
@pytest.mark.hil
def test_a_clean_hil_run_has_a_clean_health_block_and_no_warning(clean_run):
    m = clean_run.metrics
    assert clean_run.code == 0 and m["status"] == "ok" and m["error"] == ""
    h = m["hardware_health"]["sensor"]
    assert h["records"] == round(6.0 / STEP) + 1 and h["held_records"] == 0 and h["gaps"] == 0
    assert h["reconnects"] == 0 and h["connection_errors"] == 0 and h["max_sample_age_s"] < 0.3
    assert "warning" not in clean_run.stderr and "held value" not in clean_run.stderr
    assert not any("held values" in n for n in m.get("notes", []))
