"""The service's surrogate estimator steps any subset of cranes exactly as a Stepper would."""

from __future__ import annotations

import numpy as np
import pytest

from cranesense.fusion.surrogate_estimator import SurrogateEstimator
from cranesense.surrogate import (
    CORNER_OUTPUTS,
    FEATURE_SETS,
    OUTPUTS,
    ArtifactError,
    Stepper,
    SurrogateRegressor,
    read_dataset,
    save_model,
)
from tests.surrogate.datasets import PAPER_BOUNDS, lhs, write_dataset


@pytest.fixture(scope="module", params=["trolley", "portal"])
def model(request, tmp_path_factory):
    """The six trolley outputs, or the corners too with the portal's sway inputs."""
    folder = tmp_path_factory.mktemp("data") / "lhs6"
    write_dataset(folder, lhs(6, PAPER_BOUNDS, seed=5), duration=2.0, output_rate=25.0)
    data = read_dataset(folder, (*FEATURE_SETS["table1"], *OUTPUTS), optional=CORNER_OUTPUTS)
    fitted = SurrogateRegressor(
        outputs=request.param,
        lstm_size=12,
        gru_size=6,
        batch_size=4,
        chunk_length=25,
        n_threads=1,
        max_iter=5,
        seed=2,
    ).fit(data)
    assert (fitted.sway_ is not None) == (request.param == "portal")
    return fitted


def inputs(model, steps, seed):
    rng = np.random.default_rng(seed)
    lo, hi = model.input_scaler_.data_min_, model.input_scaler_.data_max_
    k = len(model.features_)
    return rng.uniform(size=(steps, k)) * (hi[:k] - lo[:k]) + lo[:k]


def test_subsets_of_cranes_match_their_own_steppers(model):
    est = SurrogateEstimator(model)
    xa, xb = inputs(model, 12, 0), inputs(model, 6, 1)
    got_a, got_b = [], []
    for k in range(12):
        if k % 2:
            y = est.step([7, 3], np.stack([xa[k], xb[k // 2]]))
            got_a.append(y[0])
            got_b.append(y[1])
        else:
            got_a.append(est.step([7], xa[k][None])[0])
    ref_a, ref_b = Stepper(model, backend="numpy"), Stepper(model, backend="numpy")
    want_a = [ref_a.update(x) for x in xa]
    want_b = [ref_b.update(x) for x in xb]
    assert np.allclose(got_a, want_a, atol=1e-4, rtol=1e-5)
    assert np.allclose(got_b, want_b, atol=1e-4, rtol=1e-5)


def test_forget_restarts_one_crane_from_rest(model):
    est = SurrogateEstimator(model)
    x = inputs(model, 5, 3)
    for row in x:
        est.step([1, 2], np.stack([row, row]))
    est.forget(1)
    y = est.step([1, 2], np.stack([x[0], x[0]]))
    fresh = SurrogateEstimator(model).step([9], x[:1])
    assert np.allclose(y[0], fresh[0], atol=1e-6)
    assert not np.allclose(y[1], fresh[0], atol=1e-6)


def test_artifact_for_another_crane_is_refused(model, tmp_path, crane):
    folder = save_model(model, tmp_path / "m")
    other = crane.with_values(trolley={"mass": 9000.0})
    with pytest.raises(ArtifactError, match="spec"):
        SurrogateEstimator.from_artifact(folder, other)


@pytest.mark.parametrize("features", ["table1", "doe3"])
def test_step_leaves_the_callers_inputs_unchanged(tmp_path, features):
    # doe3 has no angle to encode, so its inputs reach the scaling as the caller's own array
    folder = tmp_path / "lhs4"
    write_dataset(folder, lhs(4, PAPER_BOUNDS, seed=3), duration=1.0, output_rate=25.0)
    data = read_dataset(folder, (*FEATURE_SETS[features], *OUTPUTS))
    fitted = SurrogateRegressor(
        features=features, lstm_size=4, gru_size=2, batch_size=4, chunk_length=25, n_threads=1,
        max_iter=2, seed=1,
    ).fit(data)  # fmt: skip
    est = SurrogateEstimator(fitted)
    x = inputs(fitted, 3, seed=4)
    before = x.copy()
    est.step([1, 2, 3], x)
    np.testing.assert_array_equal(x, before)
