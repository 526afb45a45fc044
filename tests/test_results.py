"""The recorder: its background writer writes what a synchronous write gives; a failed write fails the run."""

from __future__ import annotations

import errno
import io
import threading
from pathlib import Path

import netCDF4
import numpy as np
import pytest

from plumecosim.runtime.master import FixedStepMaster
from plumecosim.runtime.results import CSV_NAME, NETCDF_NAME, Recorder, cf_name
from plumecosim.runtime.system import load_system
from plumecosim.toolchain.build import FMUS_DIR, MODELS_DIR, build_model

N_STEPS = 100  # 101 records: 14 blocks of 7 and a last one of 3 with flush_every = 7


@pytest.fixture(scope="module")
def fmus() -> Path:
    """Only the Lag FMU is needed."""
    build_model(MODELS_DIR / "lag")
    return FMUS_DIR


def step_into_lag(tmp_path: Path, fmus: Path, flush_every: int) -> Path:
    """A step source driving a lag, recorded every step, ``flush_every`` records a block."""
    path = tmp_path / f"step_lag_{flush_every}.toml"
    path.write_text(f"""
connections = ["src.y -> lag.u"]
[experiment]
stop = {N_STEPS * 0.01}
step = 0.01
[components.src]
python = "plumecosim.runtime.components:StepSource"
parameters = {{ initial = 0.5, final = 2.0, step_time = 0.3 }}
[components.lag]
fmu = "{fmus / "Lag.fmu"}"
parameters = {{ T = 0.2 }}
[record]
signals = ["lag.*", "src.y"]
flush_every = {flush_every}
""")
    return path


def synchronous_csv(header: str, time: np.ndarray, data: np.ndarray) -> str:
    """What the synchronous recorder wrote: the header, then ``np.savetxt`` of the rows."""
    text = io.StringIO()
    np.savetxt(text, np.column_stack([time, data]), delimiter=",", fmt="%.17g")
    return header + "\n" + text.getvalue()


def netcdf_columns(path: Path, names: list[str]) -> np.ndarray:
    with netCDF4.Dataset(path) as nc:
        return np.column_stack([np.asarray(nc[cf_name(n)][:]) for n in ["time", *names]])


class FakeMaster:
    """Just what the recorder reads of a master: the value array, time, status, error, wall time."""

    def __init__(self, n: int):
        self.values = np.zeros(n)
        self.time, self.status, self.error, self.wall_time = 0.0, "running", None, 1.5

    def signal_index(self, names: list[str]) -> np.ndarray:
        return np.arange(len(names))


def test_writer_output_equals_a_synchronous_write_bit_for_bit(tmp_path):
    # awkward values on purpose: NaN, infinities, -0, the smallest subnormal, 17-digit extremes
    rng = np.random.default_rng(3)
    names = ["a.x", "b.y,z", "c.w", "d.v"]
    rows = rng.standard_normal((N_STEPS + 1, len(names))) * 10.0 ** rng.integers(-300, 300, (N_STEPS + 1, 4))
    rows[4, 0], rows[5, 1], rows[6, 2], rows[7, 3], rows[8, 0] = np.nan, np.inf, -np.inf, -0.0, 5e-324
    recorder = Recorder(names, ["m", "1", "s", "1"], N_STEPS, 1, tmp_path, flush_every=7)
    master = FakeMaster(len(names))
    master.values[:] = rows[0]
    recorder.on_start(master)
    for k in range(1, N_STEPS + 1):
        master.values[:] = rows[k]
        recorder.on_step(0.01 * k, k, master)
    master.status = "ok"
    recorder.on_end(master)
    time = 0.01 * np.arange(N_STEPS + 1)
    assert (tmp_path / CSV_NAME).read_text() == synchronous_csv(
        '"time","a.x","b.y,z","c.w","d.v"', time, rows
    )
    written = netcdf_columns(tmp_path / NETCDF_NAME, names)
    # bit-for-bit: compare the 64-bit patterns, so NaN and -0 count too
    assert np.array_equal(written.view(np.uint64), np.column_stack([time, rows]).view(np.uint64))
    with netCDF4.Dataset(tmp_path / NETCDF_NAME) as nc:
        assert nc.status == "ok" and nc.error == "" and nc.wall_time == 1.5 and nc["a_x"].units == "m"
    assert not any(t.name == "plumecosim-recorder" for t in threading.enumerate())  # the writer ended


def test_a_run_writes_the_same_files_in_blocks_as_in_one_write(tmp_path, fmus):
    results = {}
    for flush_every in (7, 10**6):  # 15 hand-overs during the loop, or one at the end
        out = tmp_path / str(flush_every)
        results[flush_every] = FixedStepMaster(load_system(step_into_lag(tmp_path, fmus, flush_every))).run(
            out
        )
        assert results[flush_every].ok, results[flush_every].error
    result, names = results[7], list(results[7].signals.dtype.names)
    csv = (tmp_path / "7" / CSV_NAME).read_text()
    assert csv == (tmp_path / str(10**6) / CSV_NAME).read_text()
    data = np.column_stack([result[n] for n in names])
    assert csv == synchronous_csv(",".join(f'"{n}"' for n in ["time", *names]), result.time, data)
    blocks, whole = (netcdf_columns(tmp_path / d / NETCDF_NAME, names) for d in ("7", str(10**6)))
    assert np.array_equal(blocks, whole) and np.array_equal(blocks, np.column_stack([result.time, data]))


@pytest.mark.parametrize("method, file_name", [("_write_csv", CSV_NAME), ("_write_netcdf", NETCDF_NAME)])
def test_a_failed_write_fails_the_run_naming_the_file_and_keeps_the_records(
    tmp_path, fmus, monkeypatch, method, file_name
):
    write = getattr(Recorder, method)
    calls = []

    def full_disk_from_the_second_block(self, *args):
        calls.append(args)
        if len(calls) >= 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        write(self, *args)

    monkeypatch.setattr(Recorder, method, full_disk_from_the_second_block)
    out = tmp_path / "out"
    result = FixedStepMaster(load_system(step_into_lag(tmp_path, fmus, 7))).run(out)
    assert result.status == "failed" and not result.ok
    assert f"writing {out / file_name} failed" in result.error and "No space left on device" in result.error
    assert "t = 0.07 s" in result.error and "\n" not in result.error  # the first record not written
    assert len(result.time) == N_STEPS + 1  # the run went on: every record is in memory
    np.testing.assert_allclose(result.time, 0.01 * np.arange(N_STEPS + 1), rtol=0, atol=1e-12)
    lines = (out / CSV_NAME).read_text().splitlines()
    assert len(lines) == 1 + 7 * (2 if method == "_write_netcdf" else 1)  # header and the blocks written
    with netCDF4.Dataset(out / NETCDF_NAME) as nc:
        assert len(nc["time"]) == 7  # the first block only; no write after the failure
        assert nc.status == "failed" and nc.error == result.error


def test_a_write_error_adds_to_the_run_error():
    recorder = Recorder(["a.x"], ["1"], 10)
    recorder.write_error = "recorder: writing results.csv failed: OSError: disk full"
    result = recorder.result("failed", "component 'a': step failed", 0.1, 3)
    assert result.status == "failed"
    assert (
        result.error == "component 'a': step failed; recorder: writing results.csv failed: OSError: disk full"
    )
    recorder.write_error = None
    assert recorder.result("ok", None, 0.1, 10).ok


def _classic_file(path: Path, format: str = "NETCDF3_64BIT_OFFSET") -> None:
    """A results-like file: a fixed parameter, a sensor coordinate, a scalar and a sensor record
    variable, no records."""
    with netCDF4.Dataset(path, "w", format=format) as nc:
        nc.createDimension("time", None)
        nc.createDimension("sensor", 4)
        nc.createVariable("sensor", "i4", ("sensor",))[:] = np.arange(1, 5)
        nc.createVariable("k", "f8", ()).assignValue(3.0)
        nc.createVariable("time", "f8", ("time",)).units = "s"
        nc.createVariable("x", "f8", ("time",)).long_name = "a scalar signal"
        nc.createVariable("c", "f8", ("time", "sensor"))
        nc.title = "records"
        nc.set_fill_off()


def test_appended_records_read_as_the_netcdf_library_writes_them(tmp_path):
    from plumecosim.runtime.classic_records import RecordAppender

    rng = np.random.default_rng(5)
    columns = {"time": np.arange(30) * 0.1, "x": rng.standard_normal(30), "c": rng.standard_normal((30, 4))}
    appended, library = tmp_path / "appended.nc", tmp_path / "library.nc"
    for path in (appended, library):
        _classic_file(path)
    with netCDF4.Dataset(library, "a") as nc:
        for name, values in columns.items():
            nc[name][:] = values
    records = RecordAppender(appended)
    records.append(0, {n: v[:12] for n, v in columns.items()})
    with netCDF4.Dataset(appended) as nc:
        assert len(nc["time"]) == 12
    records.append(12, {n: v[12:] for n, v in columns.items()})
    with netCDF4.Dataset(appended, "a") as nc:
        nc.status = "a long status that makes the library move the records " * 4
    with netCDF4.Dataset(appended) as ours, netCDF4.Dataset(library) as theirs:
        for name in ("time", "x", "c", "k", "sensor"):
            assert np.array_equal(ours[name][:], theirs[name][:]), name
        assert ours.title == "records" and ours["x"].long_name == "a scalar signal"


def test_records_written_but_not_counted_are_not_read(tmp_path):
    """What a kill between the two writes of a block leaves: the records counted before."""
    from plumecosim.runtime.classic_records import RecordAppender

    _classic_file(tmp_path / "r.nc")
    records = RecordAppender(tmp_path / "r.nc")
    records.append(0, {"time": np.arange(5.0), "x": np.ones(5), "c": np.ones((5, 4))})
    with open(tmp_path / "r.nc", "ab") as file:  # the next block's records, its count not written
        file.write(b"\x7f" * 3 * records.record_size)
    with netCDF4.Dataset(tmp_path / "r.nc") as nc:
        assert len(nc["time"]) == 5 and np.array_equal(nc["x"][:], np.ones(5))


def test_the_appender_refuses_a_file_it_cannot_lay_out(tmp_path):
    from plumecosim.runtime.classic_records import RecordAppender

    _classic_file(tmp_path / "v4.nc", "NETCDF4")
    with pytest.raises(ValueError, match="not a netCDF 64-bit offset file"):
        RecordAppender(tmp_path / "v4.nc")
    with netCDF4.Dataset(tmp_path / "f4.nc", "w", format="NETCDF3_64BIT_OFFSET") as nc:
        nc.createDimension("time", None)
        nc.createVariable("y", "f4", ("time",))
    with pytest.raises(ValueError, match="record variable y: type 5; expected doubles"):
        RecordAppender(tmp_path / "f4.nc")
