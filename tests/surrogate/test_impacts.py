"""Runs ending before a carriage's first end-buffer contact (``impacts="cut"``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cranesense.surrogate import (
    IMPACT_CHANNELS,
    Dataset,
    DatasetError,
    Split,
    SurrogateRegressor,
    before_impact,
    evaluate,
    read_dataset,
)
from tests.surrogate.conftest import CHANNELS, TINY
from tests.surrogate.datasets import write_dataset

NAMES = ("wheel_load_FL", *IMPACT_CHANNELS)


def _dataset(forces: list[np.ndarray], manifest: dict | None = None) -> Dataset:
    """Runs 0.. with a load column and the two buffer forces (trolley, gantry)."""
    data, times = [], []
    for k, f in enumerate(forces):
        n = f.shape[0]
        data.append(np.column_stack([np.full(n, 1e5 + k), f]))
        times.append(np.arange(n) * 0.02)
    return Dataset(
        path=Path("synthetic"),
        manifest=manifest if manifest is not None else {"columns": list(NAMES)},
        fingerprint="f",
        runs=np.arange(len(forces), dtype=np.int64),
        channels=NAMES,
        data=tuple(data),
        time=tuple(times),
        nominal=np.arange(len(forces) * 4, dtype=float).reshape(-1, 4),
    )


def test_runs_end_before_the_first_contact_of_either_buffer():
    calm = np.zeros((50, 2))
    trolley = np.zeros((50, 2))
    trolley[30:, 0] = 2e5
    gantry = np.zeros((50, 2))
    gantry[12, 1] = -1.0  # a pull counts as contact too
    at_once = np.zeros((50, 2))
    at_once[1:, 0] = 5e4
    cut = before_impact(_dataset([calm, trolley, gantry, at_once]))
    # run 3 meets its buffer at its second sample: nothing left worth learning
    assert cut.runs.tolist() == [0, 1, 2]
    assert [a.shape[0] for a in cut.data] == [50, 30, 12]
    assert [t.shape[0] for t in cut.time] == [50, 30, 12]
    assert all(np.all(a[:, 1:] == 0.0) for a in cut.data)
    np.testing.assert_array_equal(cut.nominal, np.arange(12, dtype=float).reshape(3, 4))
    assert cut.data[2][0, 0] == 1e5 + 2  # the rows are the run's own


def test_a_dataset_read_without_its_buffer_forces_is_refused_and_one_without_is_whole():
    ds = _dataset([np.zeros((10, 2))])
    blind = Dataset(**{**ds.__dict__, "channels": ("wheel_load_FL",)})
    blind = Dataset(**{**blind.__dict__, "data": tuple(a[:, :1] for a in ds.data)})
    with pytest.raises(DatasetError, match="buffer_force_trolley"):
        before_impact(blind)
    older = Dataset(**{**blind.__dict__, "manifest": {"columns": ["wheel_load_FL"]}})
    assert before_impact(older) is older


@pytest.fixture(scope="module")
def impact_dir(tmp_path_factory) -> Path:
    """Six 4 s runs: three trolleys start near +x end of travel in a strong wind towards it and
    reach the buffer (at about 1.1-1.5 s), three stay clear."""
    n = 6
    design = {
        "trolley_torque": np.full(n, 13000.0),
        "payload_mass": np.full(n, 10000.0),
        "wind_speed": np.array([35.0, 30.0, 33.0, 12.0, 14.0, 10.0]),
        "wind_direction": np.zeros(n),
        "rope_length": np.full(n, 10.0),
        "trolley_position": np.array([5.7, 5.5, 5.6, 0.0, -1.0, 1.0]),
    }
    return write_dataset(tmp_path_factory.mktemp("impact") / "ds", design)


def test_a_model_that_cuts_trains_and_scores_on_the_runs_before_impact(impact_dir):
    data = read_dataset(impact_dir, CHANNELS, optional=IMPACT_CHANNELS)
    cut = before_impact(data)
    lengths = [a.shape[0] for a in cut.data]
    assert all(n < 101 for n in lengths[:3]) and lengths[3:] == [101] * 3
    model = SurrogateRegressor(impacts="cut", max_iter=3, seed=0, **TINY).fit(data)
    every = np.concatenate([model.split_.train, model.split_.val, model.split_.test])
    assert np.array_equal(np.sort(every), cut.runs)
    # the output scaler saw no impact: its range is that of the runs before the buffers
    whole = SurrogateRegressor(max_iter=1, seed=0, **TINY).fit(data)
    assert model.output_scaler_.data_max_[0] < whole.output_scaler_.data_max_[0]
    ev = evaluate(model, data, mc_samples=0)
    assert ev.runs == model.split_.test.tolist()
    for trace in ev.traces.values():
        assert trace.time.size == cut.data[int(cut.index(np.array([trace.run]))[0])].shape[0]
    with pytest.raises(ValueError, match="impacts"):
        SurrogateRegressor(impacts="sometimes", max_iter=1, **TINY).fit(data)


def test_the_retraining_history_is_the_training_runs_cut_as_the_model_was(impact_dir):
    from cranesense.fusion.retrain import load_history

    data = read_dataset(impact_dir, CHANNELS, optional=IMPACT_CHANNELS)
    model = SurrogateRegressor(impacts="cut", outputs="trolley", max_iter=2, seed=0, **TINY)
    model.fit(data)
    cut = before_impact(data)
    xs, ys = load_history(model, impact_dir, runs=3)
    want = model.split_.train[:3]
    assert len(xs) == len(ys) == 3
    for x, y, run in zip(xs, ys, want, strict=True):
        n = cut.data[int(cut.index(np.array([run]))[0])].shape[0]
        assert x.shape == (n, len(model.features_)) and y.shape == (n, len(model.outputs_))
        np.testing.assert_array_equal(x, cut.arrays(model.features_, np.array([run]))[0])
        np.testing.assert_array_equal(y, cut.arrays(model.outputs_, np.array([run]))[0])


def test_a_given_split_loses_the_runs_that_are_cut_to_nothing(impact_dir):
    data = read_dataset(impact_dir, CHANNELS, optional=IMPACT_CHANNELS)
    # run 3 meets a buffer at its second sample: nothing of it is left to learn
    hit = data.data[3].copy()
    hit[1:, data.channels.index("buffer_force_trolley")] = 1e5
    data = Dataset(**{**data.__dict__, "data": (*data.data[:3], hit, *data.data[4:])})
    assert before_impact(data).runs.tolist() == [0, 1, 2, 4, 5]
    split = Split(np.array([0, 1, 3, 4]), np.array([2]), np.array([5]))
    model = SurrogateRegressor(impacts="cut", max_iter=1, seed=0, **TINY).fit(data, split=split)
    assert model.split_.train.tolist() == [0, 1, 4]
    assert model.split_.val.tolist() == [2] and model.split_.test.tolist() == [5]
