"""Reading datasets, splitting them by run, and fitting the scaler on training runs only."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pyarrow.parquet as pq
import pytest

from cranesense.surrogate import (
    DatasetError,
    MinMaxScaler,
    Split,
    SurrogateRegressor,
    read_dataset,
    split_runs,
)
from cranesense.surrogate.features import encode
from tests.surrogate.conftest import CHANNELS, N_RUNS, TINY


def test_reads_every_run_with_its_nominal_loads(dataset):
    assert dataset.runs.tolist() == list(range(N_RUNS))
    assert dataset.channels == CHANNELS
    assert all(a.shape == (101, len(CHANNELS)) for a in dataset.data)
    assert dataset.sample_rate == pytest.approx(25.0)
    assert dataset.nominal.shape == (N_RUNS, 4)
    # the first sample is the seated crane at rest: its wheel loads are the nominal ones
    fl = dataset.arrays(["wheel_load_FL"])
    assert [a[0, 0] for a in fl] == pytest.approx(dataset.nominal[:, 0].tolist(), rel=0.02)


def _copy(src, tmp_path):
    dst = tmp_path / "ds"
    shutil.copytree(src, dst)
    return dst


def test_incomplete_or_malformed_datasets_are_refused(dataset_dir, tmp_path):
    with pytest.raises(DatasetError, match="no such dataset folder"):
        read_dataset(tmp_path / "nope", CHANNELS)
    ds = _copy(dataset_dir, tmp_path)
    manifest = json.loads((ds / "manifest.json").read_text())
    (ds / "manifest.json").write_text(json.dumps(manifest | {"complete": False}))
    with pytest.raises(DatasetError, match="incomplete"):
        read_dataset(ds, CHANNELS)
    assert read_dataset(ds, CHANNELS, allow_incomplete=True).runs.size == N_RUNS
    (ds / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match=r"missing column.*no_such_channel"):
        read_dataset(ds, ["no_such_channel"])
    table = pq.read_table(ds / "timeseries.parquet")
    pq.write_table(table.take(np.arange(table.num_rows)[::-1]), ds / "timeseries.parquet")
    with pytest.raises(DatasetError, match="not sorted by run"):
        read_dataset(ds, CHANNELS)
    pq.write_table(table, ds / "timeseries.parquet")
    (ds / "design.parquet").unlink()
    with pytest.raises(DatasetError, match=r"missing design\.parquet"):
        read_dataset(ds, CHANNELS)


def test_split_is_by_run_and_disjoint():
    runs = np.arange(100)
    s = split_runs(runs, 0.2, 0.1, seed=4)
    assert (s.test.size, s.val.size, s.train.size) == (20, 8, 72)
    assert sorted([*s.train, *s.val, *s.test]) == runs.tolist()
    assert not set(s.train) & set(s.test) and not set(s.val) & set(s.test)
    assert not set(s.train) & set(s.val)
    assert split_runs(runs, seed=4).test.tolist() == s.test.tolist()
    assert split_runs(runs, seed=5).test.tolist() != s.test.tolist()
    with pytest.raises(DatasetError, match="at least 3 runs"):
        split_runs(np.arange(2))


def test_no_run_has_time_steps_on_both_sides(tiny_model, dataset):
    s = tiny_model.split_
    sides = [set(s.train.tolist()), set(s.val.tolist()), set(s.test.tolist())]
    assert sum(len(x) for x in sides) == N_RUNS
    assert set().union(*sides) == set(dataset.runs.tolist())


def test_scaler_is_fitted_on_training_runs_only(dataset):
    # put the windiest run on the test side so that fitting on all runs would show
    windiest = int(np.argmax([a[:, 0].max() for a in dataset.arrays(["wind_speed"])]))
    others = [r for r in dataset.runs.tolist() if r != windiest]
    split = Split(np.array(others[:-2]), np.array(others[-2:]), np.array([windiest]))
    model = SurrogateRegressor(max_iter=1, **TINY).fit(dataset, split=split)
    x_train = np.concatenate(
        [encode(a, model.features_) for a in dataset.arrays(model.features_, split.train)]
    )
    np.testing.assert_array_equal(model.input_scaler_.data_min_, x_train.min(axis=0))
    np.testing.assert_array_equal(model.input_scaler_.data_max_, x_train.max(axis=0))
    y_train = np.concatenate(dataset.arrays(model.outputs_, split.train))
    np.testing.assert_array_equal(model.output_scaler_.data_max_, y_train.max(axis=0))
    wind_max_all = max(a[:, 0].max() for a in dataset.arrays(["wind_speed"]))
    assert model.input_scaler_.data_max_[0] < wind_max_all


def test_scaler_maps_to_unit_range_and_survives_constant_columns():
    x = np.array([[0.0, 5.0, 2.0], [10.0, 5.0, 4.0], [5.0, 5.0, 3.0]])
    sc = MinMaxScaler().fit(x)
    z = sc.transform(x)
    assert z.min(axis=0).tolist() == [0.0, 0.5, 0.0]  # a constant column sits mid-range
    assert z.max(axis=0).tolist() == [1.0, 0.5, 1.0]
    np.testing.assert_allclose(sc.inverse_transform(z), x)
    back = MinMaxScaler.from_json(sc.to_json())
    np.testing.assert_array_equal(back.transform(x), z)


def test_min_span_keeps_noise_small():
    noise = np.array([[-2e-6], [3e-6], [0.0]])
    z = MinMaxScaler(min_span=[5e-4]).fit(noise).transform(noise)
    assert np.ptp(z) == pytest.approx(5e-6 / 5e-4)
    assert np.all((z > 0.49) & (z < 0.51))
    wide = np.array([[0.0], [2e-3]])  # a real lift-off: plain min-max
    assert MinMaxScaler(min_span=[5e-4]).fit(wide).transform(wide).ravel().tolist() == [0.0, 1.0]
