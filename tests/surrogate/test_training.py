"""The training loop learns, is reproducible, and respects its limits."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cranesense.surrogate import Split, SurrogateRegressor
from cranesense.surrogate.network import PRESETS, SurrogateNet
from tests.surrogate.conftest import TINY


def _scaled_mse(model, dataset, runs):
    ps = model.predict(dataset.arrays(model.features_, runs))
    ys = dataset.arrays(model.outputs_, runs)
    sc = model.output_scaler_
    return float(
        np.mean(
            [np.mean((sc.transform(p) - sc.transform(y)) ** 2) for p, y in zip(ps, ys, strict=True)]
        )
    )


def test_tiny_model_overfits_one_run(dataset):
    # validation on the training run itself: early stopping then tracks the training fit
    split = Split(np.array([0]), np.array([0]), np.array([1]))
    model = SurrogateRegressor(
        lstm_size=16, gru_size=16, dropout=0.0, max_iter=300, learning_rate=1e-2,
        batch_size=1, chunk_length=101, eval_every=50, patience=100, n_threads=1, warmup=0,
    ).fit(dataset, split=split)  # fmt: skip
    first = model.history_[0]["train_loss"]
    mse = _scaled_mse(model, dataset, split.train)
    assert mse < 1e-3
    assert mse < 0.05 * first
    assert model.n_iter_ == 300 and model.stopped_ == "max_iter"


def _weights(model):
    return {k: v.clone() for k, v in model.net_.state_dict().items()}


def test_same_seed_same_weights_other_seed_other_weights(dataset):
    a = _weights(SurrogateRegressor(max_iter=12, seed=7, **TINY).fit(dataset))
    b = _weights(SurrogateRegressor(max_iter=12, seed=7, **TINY).fit(dataset))
    c = _weights(SurrogateRegressor(max_iter=12, seed=8, **TINY).fit(dataset))
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_fit_leaves_constructor_arguments_and_torch_settings_alone(dataset):
    threads = torch.get_num_threads()
    est = SurrogateRegressor(max_iter=3, **TINY)
    before = est.get_params()
    est.fit(dataset)
    assert est.get_params() == before
    assert est.learning_rate is None  # resolved value is not written back
    assert torch.get_num_threads() == threads
    assert est.n_iter_ == 3 and len(est.history_) >= 1


def test_early_stopping_and_time_limit_stop_training(dataset):
    est = SurrogateRegressor(max_iter=10_000, eval_every=1, patience=2, learning_rate=0.5, **TINY)
    est.fit(dataset)
    assert est.stopped_ == "early_stopping" and est.n_iter_ < 10_000
    timed = SurrogateRegressor(max_iter=10_000, max_time=0.5, **TINY).fit(dataset)
    assert timed.stopped_ == "max_time" and timed.n_iter_ < 10_000


def test_presets_have_the_paper_sizes():
    assert PRESETS["paper"] == {"lstm_size": 500, "gru_size": 250, "dropout": 0.5}
    est = SurrogateRegressor(preset="paper")
    assert est._resolved()["lstm_size"] == 500 and est._resolved()["gru_size"] == 250
    with pytest.raises(ValueError, match="unknown preset"):
        SurrogateRegressor(preset="huge")._resolved()


def test_unknown_feature_set_is_refused(dataset):
    with pytest.raises(ValueError, match="unknown feature set"):
        SurrogateRegressor(features="table9", max_iter=1, **TINY).fit(dataset)


def test_network_is_causal(tiny_model):
    net: SurrogateNet = tiny_model.net_
    x = torch.rand(1, 30, net.arch.n_inputs)
    y1, _ = net(x)
    x2 = x.clone()
    x2[:, 20:] = torch.rand(1, 10, net.arch.n_inputs)
    y2, _ = net(x2)
    assert torch.equal(y1[:, :20], y2[:, :20])
    assert not torch.equal(y1[:, 20:], y2[:, 20:])


def test_doe3_uses_three_features(dataset):
    est = SurrogateRegressor(features="doe3", max_iter=2, **TINY).fit(dataset)
    assert est.features_ == ("trolley_torque", "payload_mass", "wind_speed")
    assert est.arch_.n_inputs == 3
    preds = est.predict(dataset.arrays(est.features_, est.split_.test))
    assert preds[0].shape == (101, 6)
