"""The run file store: round trip, atomic writes, refusing files that are not runs."""

import os
import stat

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from cranesense.store import FORMAT_KEY, RunFileError, read_run, write_run
from cranesense.store import runs as runs_module


def _channels() -> dict[str, np.ndarray]:
    t = np.linspace(0.0, 1.0, 11)
    # deliberately not alphabetical: the order must survive
    return {
        "time": t,
        "zeta": np.sin(t),
        "alpha": np.arange(11),  # ints become float64
        "mid": np.full(11, np.nan),
    }


META = {"cranesense.version": "0.1.0", "json": '{"a": [1, 2]}', "empty": "", "ünï": "çødé ✓"}


def test_round_trip_keeps_values_order_and_metadata(tmp_path):
    path = write_run(tmp_path / "run.parquet", _channels(), META)
    assert path == tmp_path / "run.parquet"
    channels, metadata = read_run(path)
    assert list(channels) == ["time", "zeta", "alpha", "mid"]
    for name, values in _channels().items():
        assert channels[name].dtype == np.float64
        np.testing.assert_array_equal(channels[name], np.asarray(values, dtype=float))
    assert metadata == META


def test_columns_are_float64_and_metadata_is_in_the_schema(tmp_path):
    path = write_run(tmp_path / "run.parquet", _channels(), META)
    schema = pq.read_schema(path)
    assert schema.names == ["time", "zeta", "alpha", "mid"]
    assert all(f.type == pa.float64() for f in schema)
    assert schema.metadata[b"json"] == b'{"a": [1, 2]}'
    assert FORMAT_KEY.encode() in schema.metadata


def test_write_leaves_only_the_target_and_a_readable_mode(tmp_path):
    write_run(tmp_path / "run.parquet", _channels(), META)
    write_run(tmp_path / "run.parquet", {"time": np.zeros(3)}, {})  # replaces
    assert os.listdir(tmp_path) == ["run.parquet"]
    channels, metadata = read_run(tmp_path / "run.parquet")
    assert list(channels) == ["time"] and metadata == {}
    assert stat.S_IMODE((tmp_path / "run.parquet").stat().st_mode) == 0o644


@pytest.mark.parametrize("error", [OSError(28, "No space left on device"), RuntimeError("boom")])
def test_crash_while_writing_keeps_the_old_file_and_no_temp_file(tmp_path, monkeypatch, error):
    target = tmp_path / "run.parquet"
    write_run(target, {"time": np.arange(3.0)}, {"k": "old"})

    def half_write(table, where, **kwargs):
        where.write(b"PAR1 half a file")
        raise error

    monkeypatch.setattr(runs_module.pq, "write_table", half_write)
    with pytest.raises(RunFileError if isinstance(error, OSError) else RuntimeError):
        write_run(target, {"time": np.arange(5.0)}, {"k": "new"})
    assert os.listdir(tmp_path) == ["run.parquet"]
    channels, metadata = read_run(target)
    np.testing.assert_array_equal(channels["time"], np.arange(3.0))
    assert metadata == {"k": "old"}


def test_write_into_a_missing_folder_is_a_run_file_error(tmp_path):
    with pytest.raises(RunFileError, match="does not exist"):
        write_run(tmp_path / "nope" / "run.parquet", {"time": np.zeros(2)}, {})


@pytest.mark.parametrize(
    ("channels", "metadata", "match"),
    [
        ({}, {}, "at least one channel"),
        ({"time": np.zeros(3), "x": np.zeros(4)}, {}, "4 samples"),
        ({"time": np.zeros((3, 2))}, {}, "1-D"),
        ({"time": np.array(["a", "b"])}, {}, "not numeric"),
        ({"time": np.zeros(2)}, {"k": 1.0}, "str to str"),
        ({"time": np.zeros(2)}, {FORMAT_KEY: "1"}, "reserved"),
    ],
)
def test_write_rejects_bad_input(tmp_path, channels, metadata, match):
    with pytest.raises(ValueError, match=match):
        write_run(tmp_path / "run.parquet", channels, metadata)
    assert os.listdir(tmp_path) == []


def _plain_parquet(path, metadata=None, column=None):
    column = pa.array(np.zeros(3)) if column is None else column
    table = pa.table({"time": column})
    if metadata is not None:
        table = table.replace_schema_metadata(metadata)
    pq.write_table(table, path)
    return path


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda p: p, "no such file"),
        (lambda p: (p.mkdir(), p)[1], "is a directory"),
        (lambda p: (p.write_text("time,x\n0,1\n"), p)[1], "not a readable Parquet"),
        (lambda p: _plain_parquet(p), "not a cranesense run file"),
        (lambda p: _plain_parquet(p, {FORMAT_KEY: "99"}), "format '99'"),
        (
            lambda p: _plain_parquet(p, {FORMAT_KEY: "1"}, pa.array([1, 2, 3], pa.int64())),
            "float64",
        ),
    ],
)
def test_reading_something_else_is_a_one_line_run_file_error(tmp_path, make, match):
    path = make(tmp_path / "thing.parquet")
    with pytest.raises(RunFileError, match=match) as info:
        read_run(path)
    message = str(info.value)
    assert str(path) in message
    assert "\n" not in message
    assert isinstance(info.value, ValueError)
