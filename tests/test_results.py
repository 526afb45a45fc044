"""The recorder: its background writer writes what a synchronous write gives; a failed write fails the run."""

from __future__ import annotations

import errno
import io
import os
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
    recorder = Recorder(names, ["m", "1", "s", "1"], N_STEPS, 1, tmp_path, flush_every=7, csv=True)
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


def test_csv_rows_format_constant_columns_as_the_others():
    """A column formatted once (its bits the same in every row) reads as each number formatted."""
    from plumecosim.runtime.results import csv_rows

    rows = np.tile([0.1, -0.0, np.nan, 1e300, 5e-324, np.inf, 7.0], (5, 1))
    rows[3, 1], rows[2, 6] = 0.0, -np.inf  # -0 then 0: not the same bits, formatted each time
    text = io.StringIO()
    np.savetxt(text, rows, delimiter=",", fmt="%.17g")
    assert csv_rows(rows) == text.getvalue()
    assert (
        csv_rows(rows).splitlines()[0]
        == "0.10000000000000001,-0,nan,1.0000000000000001e+300,4.9406564584124654e-324,inf,7"
    )


def test_a_run_writes_the_same_files_in_blocks_as_in_one_write(tmp_path, fmus):
    results = {}
    for flush_every in (7, 10**6):  # 15 hand-overs during the loop, or one at the end
        out = tmp_path / str(flush_every)
        system = load_system(step_into_lag(tmp_path, fmus, flush_every))
        results[flush_every] = FixedStepMaster(system, csv=True).run(out)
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
    result = FixedStepMaster(load_system(step_into_lag(tmp_path, fmus, 7)), csv=True).run(out)
    assert result.status == "failed" and not result.ok
    assert result.error.startswith(f"no space left on device ({out / file_name}): recorder: ")
    assert "t = 0.07 s" in result.error and "\n" not in result.error  # the first record not written
    assert len(result.time) == N_STEPS + 1  # the run went on: every record is in memory
    np.testing.assert_allclose(result.time, 0.01 * np.arange(N_STEPS + 1), rtol=0, atol=1e-12)
    lines = (out / CSV_NAME).read_text().splitlines()
    assert len(lines) == 1 + 7  # header and the first block: results.nc is written first
    with netCDF4.Dataset(out / NETCDF_NAME) as nc:
        # a failed results.nc stops the writing; a failed results.csv leaves results.nc going
        assert len(nc["time"]) == (7 if method == "_write_netcdf" else N_STEPS + 1)
        assert nc.status == "failed" and nc.error == result.error
    kept = (
        "results.nc keeps its 7 records"
        if method == "_write_netcdf"
        else "results.csv keeps its 7 whole rows"
    )
    assert kept in result.error


def test_a_block_a_full_disk_cuts_short_is_not_counted_and_its_room_is_given_back(tmp_path, monkeypatch):
    """Failed on the old code: os.pwrite's short write (a disk that fills) was not checked, so the
    record count could count records not all written."""
    import plumecosim.runtime.classic_records as classic

    dimensions, variables = {"time": None}, [classic.Variable("time", ("time",), "f8")]
    nc = classic.ClassicFile(tmp_path / "r.nc", dimensions, {}, variables)
    nc.append(0, {"time": np.arange(3.0)})
    pwrite = os.pwrite

    def fills(fd, data, offset):  # half of the block, then ENOSPC
        if len(data) > 8:
            return pwrite(fd, bytes(data)[: len(data) // 2], offset)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(classic.os, "pwrite", fills)
    with pytest.raises(OSError, match="No space left"):
        nc.append(3, {"time": np.arange(3.0, 13.0)})
    monkeypatch.undo()
    assert nc.count == 3 and (tmp_path / "r.nc").stat().st_size == nc.begin + 3 * 8
    with netCDF4.Dataset(tmp_path / "r.nc") as data:
        assert data["time"][:].tolist() == [0.0, 1.0, 2.0]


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


def _content():
    """A results-like content: a sensor coordinate, a fixed parameter, a scalar and a sensor record
    variable."""
    from plumecosim.runtime.classic_records import Variable

    return (
        {"time": None, "sensor": 4},
        {"title": "records", "seed": -1, "scale": 2.5, "system_file": "ünïcode\nlines"},
        [
            Variable("sensor", ("sensor",), "i4", {"long_name": "fluorometer"}, np.arange(1, 5)),
            Variable("k", (), "f8", {"units": "m2 s-1"}, 3.0),
            Variable("time", ("time",), "f8", {"units": "s"}),
            Variable("x", ("time",), "f8", {"long_name": "a scalar signal"}),
            Variable("c", ("time", "sensor"), "f8", {}),
        ],
    )


def _library_file(path: Path, columns: dict, attributes: dict) -> None:
    """The same content written by the netCDF library."""
    dimensions, globals_, variables = _content()
    with netCDF4.Dataset(path, "w", format="NETCDF3_64BIT_OFFSET") as nc:
        for name, size in dimensions.items():
            nc.createDimension(name, size)
        for v in variables:
            var = nc.createVariable(v.name, v.kind, v.dimensions)
            var.setncatts(v.attributes)
            var[...] = columns[v.name] if v.values is None else v.values
        nc.setncatts({**globals_, **attributes})


@pytest.mark.parametrize("message", [40, 400], ids=["header-in-place", "file-rewritten"])
def test_a_classic_file_reads_as_the_netcdf_library_writes_it(tmp_path, message):
    """The error message at the end fits in the room after the header (600 bytes) or does not."""
    from plumecosim.runtime.classic_records import HEADER_ROOM, ClassicFile

    rng = np.random.default_rng(5)
    columns = {"time": np.arange(30) * 0.1, "x": rng.standard_normal(30), "c": rng.standard_normal((30, 4))}
    ours = ClassicFile(tmp_path / "ours.nc", *_content())
    with netCDF4.Dataset(ours.path) as nc:
        assert len(nc["time"]) == 0 and nc["k"][...] == 3.0 and nc.title == "records"
    ours.append(0, {n: v[:12] for n, v in columns.items()})
    with netCDF4.Dataset(ours.path) as nc:
        assert len(nc["time"]) == 12
    ours.append(12, {n: v[12:] for n, v in columns.items()})
    end = {"status": "ok", "error": "a long message " * message, "wall_time": 1.25, "seed": 7}
    size = ours.path.stat().st_size
    ours.finish(end)
    assert (ours.path.stat().st_size == size) == (len(end["error"]) < HEADER_ROOM)
    _library_file(tmp_path / "library.nc", columns, end)
    with netCDF4.Dataset(ours.path) as a, netCDF4.Dataset(tmp_path / "library.nc") as b:
        assert a.file_format == "NETCDF3_64BIT_OFFSET"
        assert a.__dict__ == b.__dict__ and list(a.variables) == list(b.variables)
        for name in a.variables:
            assert np.array_equal(a[name][:], b[name][:]), name
            assert a[name].__dict__ == b[name].__dict__ and a[name].dimensions == b[name].dimensions
    assert sorted(p.name for p in tmp_path.iterdir()) == ["library.nc", "ours.nc"]


def test_records_written_but_not_counted_are_not_read(tmp_path):
    """What a kill between the two writes of a block leaves: the records counted before."""
    from plumecosim.runtime.classic_records import ClassicFile

    records = ClassicFile(tmp_path / "r.nc", *_content())
    records.append(0, {"time": np.arange(5.0), "x": np.ones(5), "c": np.ones((5, 4))})
    with open(records.path, "ab") as file:  # the next block's records, its count not written
        file.write(b"\x7f" * 3 * records.record_size)
    with netCDF4.Dataset(records.path) as nc:
        assert len(nc["time"]) == 5 and np.array_equal(nc["x"][:], np.ones(5))


def test_a_classic_file_refuses_what_it_cannot_write(tmp_path):
    from plumecosim.runtime.classic_records import ClassicFile, Variable

    dimensions, attributes, variables = _content()
    for bad in (True, [1.5, 2], [], [True]):
        with pytest.raises(ValueError, match=r"attribute flag: .*; expected a string, a number or integers"):
            ClassicFile(tmp_path / "a.nc", dimensions, {"flag": bad}, variables)
    wrong = [Variable("sensor", ("sensor",), "i4", {}, np.arange(3))]
    with pytest.raises(ValueError, match=r"variable sensor: values of shape \(3,\); expected \(4,\)"):
        ClassicFile(tmp_path / "b.nc", dimensions, attributes, wrong)


def test_a_recorded_run_does_not_import_the_netcdf_library(tmp_path, fmus):
    """Failed on the old code, which wrote results.nc with it (its import alone took 0.1-0.2 s)."""
    import subprocess
    import sys

    system = step_into_lag(tmp_path, fmus, 7)
    code = (
        "import sys\n"
        "from plumecosim.runtime.master import FixedStepMaster\n"
        "from plumecosim.runtime.system import load_system\n"
        f"assert FixedStepMaster(load_system({str(system)!r})).run({str(tmp_path / 'out')!r}).ok\n"
        "print('netCDF4' in sys.modules)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "False" and (tmp_path / "out" / NETCDF_NAME).exists()
