"""Forked workers of a scenario run, and the plume field converted as the run writes its snapshots."""

from __future__ import annotations

import errno
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import netCDF4
import numpy as np
import pytest

from plumecosim.mission import workers
from plumecosim.mission.plume_field import HEADER_DTYPE, SNAPSHOT_MAGIC, read_field, write_field_netcdf
from plumecosim.mission.workers import (
    Inbox,
    Worker,
    WorkerError,
    close_early,
    convert_field_as_it_grows,
    draw_figures_when_asked,
    start_early,
    take_early,
)

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="workers fork")
NX, NY = 7, 5


def add(inbox: Inbox) -> int:
    a, b = inbox.receive()
    return a + b


def fail(inbox: Inbox) -> None:
    inbox.receive()
    raise ValueError("no figures today\n(second line)")


def test_a_worker_answers_its_job_and_a_failure_is_one_line():
    worker = Worker.start("adder", add)
    worker.send(2, 3)
    assert worker.result() == 5 and worker.pid == 0
    failing = Worker.start("figures", fail)
    failing.send()
    with pytest.raises(WorkerError, match=r"^figures: ValueError: no figures today"):
        failing.result()


def full_disk(inbox: Inbox) -> None:
    raise OSError(errno.ENOSPC, "No space left on device", "/full/plume_field.nc")


def test_a_job_for_a_worker_that_has_ended_is_its_error_not_a_broken_pipe():
    """Failed on the old code: the field's worker had died on a full disk, and send() raised
    BrokenPipeError, which plumecosim took for a reader gone (exit 0, no message)."""
    worker = Worker.start("plume field", full_disk)
    os.waitpid(worker.pid, 0)  # the child has ended: nobody reads the job pipe
    worker.pid = 0
    big = bytes(1 << 20)  # more than a pipe holds
    worker.send(big)
    with pytest.raises(WorkerError, match=r"^plume field: OSError: .*No space left on device") as failure:
        worker.result()
    assert failure.value.errno == errno.ENOSPC and failure.value.filename == "/full/plume_field.nc"


def sleep_then_add(inbox: Inbox) -> int:
    time.sleep(60)
    return add(inbox)


@pytest.mark.parametrize("serve", [add, sleep_then_add])
def test_a_worker_without_a_job_or_whose_answer_is_not_taken_ends(serve):
    worker = Worker.start("adder", serve)
    pid, started = worker.pid, time.monotonic()
    worker.close()  # no job, or a job still being worked on: the child is ended and reaped
    assert worker.pid == 0 and time.monotonic() - started < 30
    with pytest.raises(ChildProcessError):
        os.waitpid(pid, os.WNOHANG)


def test_a_worker_started_early_is_taken_once_and_one_not_taken_is_closed():
    start_early("adder", add)
    worker = take_early("adder")
    assert take_early("adder") is None
    worker.send(2, 3)
    assert worker.result() == 5
    start_early("adder", sleep_then_add)
    pid = workers._EARLY["adder"].pid
    close_early()
    assert take_early("adder") is None
    with pytest.raises(ChildProcessError):  # ended and reaped
        os.waitpid(pid, os.WNOHANG)


FONT_FILES_OPEN = """
import os
from plumecosim.mission.plots import draw_figures
links = []
for fd in os.listdir("/proc/self/fd"):
    try:
        links.append(os.readlink(f"/proc/self/fd/{fd}"))
    except OSError:
        pass
print([link for link in links if link.endswith((".ttf", ".otf", ".afm"))])
"""


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="lists /proc/self/fd")
def test_the_plotting_import_opens_no_font_file_which_the_map_child_would_share():
    listed = subprocess.run(
        [sys.executable, "-c", FONT_FILES_OPEN], capture_output=True, text=True, check=True
    )
    assert listed.stdout.strip() == "[]"


def test_plumecosim_run_takes_the_figure_worker_it_started_before_its_imports(fmus, tmp_path, monkeypatch):
    from plumecosim.cli import main
    from plumecosim.paths import DEFAULT_SCENARIO

    started, fork = [], Worker.start

    def start(name, serve):
        started.append((name, serve))
        return fork(name, serve)

    monkeypatch.setattr(Worker, "start", start)
    out = tmp_path / "run"
    assert main(["run", str(DEFAULT_SCENARIO), "--out", str(out), "--set", "experiment.stop=3", "-q"]) == 0
    assert [name for name, _ in started] == ["figures", "plume field"]  # the first one: start_early's
    assert started[0][1] is draw_figures_when_asked and not workers._EARLY
    assert (out / "trajectory.png").is_file()


def frame(t: float) -> bytes:
    c = np.fromfunction(lambda j, i: t * 100 + j * NX + i, (NY, NX))
    return np.float64(t).tobytes() + c.astype("<f8").tobytes()


def test_the_field_is_converted_as_it_grows_and_equals_the_whole_file_written_at_once(tmp_path):
    snapshots, grown, whole = tmp_path / "field.bin", tmp_path / "grown.nc", tmp_path / "whole.nc"
    header = np.array([(SNAPSHOT_MAGIC, NX, NY, -3.0, -2.0, 0.5)], dtype=HEADER_DTYPE).tobytes()
    worker = Worker.start("plume field", convert_field_as_it_grows(snapshots, grown, poll=0.01))
    frames = b"".join(frame(t) for t in (0.0, 1.0, 2.0000000001, 3.0))

    def write_in_pieces() -> None:  # as the FMU does, with a header and frames split across writes
        written = (header + frames)[:-100]
        with open(snapshots, "wb") as file:
            for a in range(0, len(written), 333):
                file.write(written[a : a + 333])
                file.flush()
                time.sleep(0.002)

    writer = threading.Thread(target=write_in_pieces)
    writer.start()
    writer.join()
    worker.send()  # the run has ended: the last frame is cut short (100 bytes missing)
    assert worker.result() == grown
    field, dx = read_field(snapshots)
    write_field_netcdf(field, dx, whole)
    assert field.time.tolist() == [0.0, 1.0, 2.0]  # rounded to the ns; the cut frame left out
    with netCDF4.Dataset(grown) as a, netCDF4.Dataset(whole) as b:
        assert a.dx == b.dx == 0.5 and a.Conventions == "CF-1.8"
        for name in ("time", "x", "y", "c"):
            assert np.array_equal(a[name][:], b[name][:]), name
            assert a[name].ncattrs() == b[name].ncattrs(), name
        # the compact field (plume_field.FieldNetcdf): within its stated bound of the snapshots'
        assert np.max(np.abs(b["c"][2].astype(np.float64) - field.c[2])) <= b["c"].error_bound_ppb


def test_a_full_disk_under_plume_field_nc_removes_it_and_is_an_enospc_error(tmp_path, monkeypatch):
    """The netCDF library says only "NetCDF: HDF error" when the disk fills: with less than a MB
    free it is the full disk's error (errno ENOSPC, the file's name), and the cut file is removed
    (unreadable, and its room is needed by the outputs after it)."""
    import plumecosim.mission.plume_field as plume_field

    def hdf_error(self, time, c):
        raise RuntimeError("NetCDF: HDF error")

    monkeypatch.setattr(plume_field.FieldNetcdf, "append", hdf_error)  # in the forked child too
    monkeypatch.setattr(plume_field, "free_bytes", lambda path: 4096)
    snapshots, netcdf = tmp_path / "field.bin", tmp_path / "field.nc"
    header = np.array([(SNAPSHOT_MAGIC, NX, NY, -3.0, -2.0, 0.5)], dtype=HEADER_DTYPE).tobytes()
    snapshots.write_bytes(header + frame(0.0))
    worker = Worker.start("plume field", convert_field_as_it_grows(snapshots, netcdf, poll=0.01))
    worker.send()
    with pytest.raises(WorkerError, match=r"^plume field: OSError: .*No space left on device") as failure:
        worker.result()
    assert failure.value.errno == errno.ENOSPC and failure.value.filename == str(netcdf)
    assert not netcdf.exists() and snapshots.exists()


def test_a_field_without_a_whole_frame_is_the_workers_error(tmp_path):
    worker = Worker.start("plume field", convert_field_as_it_grows(tmp_path / "none.bin", tmp_path / "f.nc"))
    worker.send()
    with pytest.raises(WorkerError, match=r"plume field: ValueError: .*none.bin: no whole snapshot frame"):
        worker.result()
    assert not Path(tmp_path / "f.nc").exists()


def test_the_figure_worker_reads_the_field_file_and_draws_the_map_in_its_own_child(tmp_path, monkeypatch):
    from plumecosim.mission import plots

    snapshots = tmp_path / "field.bin"
    header = np.array([(SNAPSHOT_MAGIC, NX, NY, -3.0, -2.0, 0.5)], dtype=HEADER_DTYPE).tobytes()
    snapshots.write_bytes(header + frame(0.0) + frame(1.0))

    def draw_figures(out_dir, signals, field, *rest, part="all"):
        return [(part, os.getpid(), field.time.tolist(), float(field.c[1, 0, 0]), sorted(field.curves), rest)]

    monkeypatch.setattr(plots, "draw_figures", draw_figures)  # the forked worker inherits it
    worker = Worker.start("figures", draw_figures_when_asked)
    worker.send(tmp_path, {}, snapshots, {(1, 50.0): []}, 50.0, 1.5)
    (part_a, pid_a, *drawn_a), (part_b, pid_b, *drawn_b) = worker.result()
    assert (part_a, part_b) == ("map", "others") and len({pid_a, pid_b, os.getpid()}) == 3
    assert drawn_a == drawn_b == [[0.0, 1.0], 100.0, [(1, 50.0)], (50.0, 1.5)]  # the curves given


def test_a_scenario_run_draws_its_figures_and_writes_its_field_in_the_workers(tmp_path, monkeypatch):
    from plumecosim.mission import scenario
    from plumecosim.paths import DEFAULT_SCENARIO
    from plumecosim.toolchain.build import build_all

    build_all()
    started, fork = [], Worker.start

    def start(name, serve):
        worker = fork(name, serve)
        started.append((name, worker.pid))
        return worker

    monkeypatch.setattr(scenario.Worker, "start", start)
    metrics = scenario.run_scenario(DEFAULT_SCENARIO, tmp_path / "run", ["experiment.stop=3"])
    assert metrics["status"] == "ok"
    assert [name for name, _ in started] == ["figures", "plume field"]
    assert all(pid != os.getpid() for _, pid in started)
    figures = {"sensors", "actuation", "trajectory", "tracking", "gradient"}
    assert {p.name for p in (tmp_path / "run").glob("*.png")} == {f"{name}.png" for name in figures}
    with netCDF4.Dataset(tmp_path / "run" / "plume_field.nc") as nc:
        assert nc["time"][:].tolist() == [0.0, 1.0, 2.0, 3.0]
    assert not (tmp_path / "run" / "plume_field.bin").exists()
