"""Metrics, lift-off detection and the Monte-Carlo dropout band."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.metrics import r2_score as sk_r2

from cranesense.surrogate import OUTPUTS, evaluate
from cranesense.surrogate.evaluation import _lift_events, r2_score
from tests.tolerances import assert_float32_close, float32_atol


def test_r2_matches_scikit_learn():
    rng = np.random.default_rng(0)
    y = rng.normal(size=200)
    p = y + 0.3 * rng.normal(size=200)
    assert r2_score(y, p) == pytest.approx(sk_r2(y, p))
    assert r2_score(y, y) == 1.0
    assert np.isnan(r2_score(np.ones(5), np.zeros(5)))


def test_lift_off_is_scored_per_run():
    j = OUTPUTS.index("vertical_lift")

    def run(peak=0.0, low=80e3):
        a = np.full((50, 6), 80e3)
        a[:, 4:] = 0.0
        a[20:25, j] = peak
        a[30, 2] = low
        return a

    actual = [run(2e-3), run(3e-3), run(), run(), run(low=0.0), run(low=0.0)]
    predicted = [run(1.5e-3), run(1e-4), run(), run(8e-4), run(low=3e3), run(low=10e3)]
    nominal = np.full((6, 4), 80e3)
    ev = _lift_events(actual, predicted, np.arange(10, 16), nominal, 5e-4)
    assert ev["runs_with_liftoff"] == 4
    # run 14: predicted 3 kN of 80 kN is within the 5% margin; run 15 (10 kN) is missed
    assert (ev["detected"], ev["missed"], ev["false_alarms"]) == (2, 2, 1)
    assert ev["missed_runs"] == [11, 15]


def test_evaluation_report_on_held_out_runs(tiny_model, dataset):
    ev = evaluate(tiny_model, dataset, mc_samples=8)
    assert ev.runs == tiny_model.split_.test.tolist()
    assert set(ev.outputs) == set(OUTPUTS)
    assert ev.outputs["vertical_lift"]["r2"] is None
    assert "r2_dynamic" in ev.outputs["wheel_load_FL"]
    assert "rmse_rel_nominal" in ev.outputs["wheel_load_FL"]
    assert "rmse_rel_nominal" not in ev.outputs["lateral_offset"]
    for m in ev.outputs.values():
        assert 0.0 <= m["coverage"] <= 1.0 and m["rmse"] <= m["max_error"]
    assert ev.traces["worst"].score >= ev.traces["median"].score
    assert ev.traces["worst"].lower.shape == ev.traces["worst"].actual.shape
    no_band = evaluate(tiny_model, dataset, mc_samples=0)
    assert "coverage" not in no_band.outputs["wheel_load_FL"]
    rmse = ev.outputs["wheel_load_FL"]["rmse"]
    assert no_band.outputs["wheel_load_FL"]["rmse"] == pytest.approx(rmse, rel=1e-5, abs=1e-9)


def test_mc_dropout_band_widens_outside_the_training_range(tiny_model, dataset):
    xs = dataset.arrays(tiny_model.features_, tiny_model.split_.test)
    f = tiny_model.features_
    far = []
    for a in xs:
        b = a.copy()
        b[:, f.index("wind_speed")] *= 3.0
        b[:, f.index("trolley_torque")] *= 3.0
        b[:, f.index("payload_mass")] = 60_000.0
        far.append(b)

    def width(runs):
        bands = tiny_model.predict_interval(runs, n_samples=50)
        sc = tiny_model.output_scaler_.scale_
        return float(np.mean([((hi - lo) * sc).mean() for _, lo, hi in bands]))

    inside, outside = width(xs), width(far)
    assert inside > 0
    assert outside > 1.05 * inside


def test_mc_draws_are_seeded(tiny_model, dataset):
    xs = dataset.arrays(tiny_model.features_, tiny_model.split_.test)[:1]
    a = tiny_model.sample(xs, 5, seed=3)[0]
    b = tiny_model.sample(xs, 5, seed=3)[0]
    c = tiny_model.sample(xs, 5, seed=4)[0]
    assert_float32_close(b, a)
    assert np.max(np.abs(a - c)) > 1e3 * float32_atol(a)
    assert a.shape == (5, xs[0].shape[0], 6)
