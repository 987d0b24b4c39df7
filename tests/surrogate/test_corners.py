"""The portal's corner loads as surrogate outputs, and datasets and models without them."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pyarrow.parquet as pq
import pytest

from cranesense.surrogate import (
    CORNER_OUTPUTS,
    FEATURE_SETS,
    OUTPUTS,
    Stepper,
    SurrogateRegressor,
    evaluate,
    load_model,
    read_dataset,
    save_model,
    train,
)
from cranesense.surrogate.artifact import ArtifactError
from cranesense.surrogate.evaluation import r2_score
from tests.surrogate.conftest import TINY

TABLE1X = FEATURE_SETS["table1x"]


@pytest.fixture(scope="module")
def corner_model(corner_dataset):
    return SurrogateRegressor(features="table1x", max_iter=30, seed=2, **TINY).fit(corner_dataset)


@pytest.fixture(scope="module")
def old_dataset_dir(dataset_dir, tmp_path_factory):
    """The same runs as written before the portal: no gantry columns at all."""
    folder = tmp_path_factory.mktemp("old") / "ds"
    shutil.copytree(dataset_dir, folder)
    ts = pq.read_table(folder / "timeseries.parquet")
    keep = [c for c in ts.column_names if not c.startswith(("gantry_load", "gantry_lift"))]
    keep = [c for c in keep if c not in ("gantry_tilt_x", "gantry_tilt_y", "stability_margin")]
    pq.write_table(ts.select(keep), folder / "timeseries.parquet")
    return folder


def test_the_corners_follow_the_six_and_the_position_is_an_input(corner_model, corner_dataset):
    assert set(CORNER_OUTPUTS) <= set(corner_dataset.channels)
    assert corner_model.outputs_ == (*OUTPUTS, *CORNER_OUTPUTS)
    assert corner_model.features_[-1] == "trolley_x"
    assert corner_model.arch_.n_outputs == 10
    runs = corner_dataset.arrays(corner_model.features_, corner_model.split_.test)
    y = corner_model.predict(runs[:1])[0]
    assert y.shape == (runs[0].shape[0], 10) and np.isfinite(y).all()


def test_evaluation_scores_each_corner(corner_model, corner_dataset):
    ev = evaluate(corner_model, corner_dataset, mc_samples=0)
    runs = corner_model.split_.test
    ys = np.concatenate(corner_dataset.arrays(CORNER_OUTPUTS, runs))
    ps = np.concatenate(corner_model.predict(corner_dataset.arrays(corner_model.features_, runs)))
    for j, name in enumerate(CORNER_OUTPUTS):
        got = ev.outputs[name]
        assert got["r2"] == pytest.approx(r2_score(ys[:, j], ps[:, 6 + j]), abs=1e-12)
        assert {"r2_dynamic", "rmse", "rmse_rel_nominal"} <= set(got)
    c = ev.pooled["corners"]
    assert c["r2_min"] == min(ev.outputs[n]["r2"] for n in CORNER_OUTPUTS) <= c["r2_mean"]
    # the pooled figures stay those of the six: a model without corners scores the same way
    assert set(ev.to_json()["outputs"]) == {*OUTPUTS, *CORNER_OUTPUTS}


def test_a_model_with_corners_saves_loads_and_streams(corner_model, corner_dataset, tmp_path):
    folder = save_model(corner_model, tmp_path / "m")
    back = load_model(folder)
    assert back.outputs_ == corner_model.outputs_ and back.outputs == "portal"
    x = corner_dataset.arrays(back.features_, corner_model.split_.test[:1])[0]
    np.testing.assert_allclose(back.predict([x])[0], corner_model.predict([x])[0], atol=1e-6)
    assert Stepper(back).update(x[0]).shape == (10,)
    # an output list this version does not know is refused
    meta = json.loads((folder / "model.json").read_text())
    meta["outputs"] = [*OUTPUTS, "gantry_load_A1"]
    (folder / "model.json").write_text(json.dumps(meta))
    with pytest.raises(ArtifactError, match="inputs/outputs"):
        load_model(folder)


def test_an_old_dataset_trains_the_six_and_that_model_loads(old_dataset_dir, tmp_path):
    model, ev = train(
        old_dataset_dir, tmp_path / "old-model", mc_samples=0, max_iter=5, seed=1, **TINY
    )
    assert model.outputs_ == OUTPUTS and "corners" not in ev.pooled
    back = load_model(tmp_path / "old-model")
    assert back.outputs_ == OUTPUTS and back.outputs == "trolley"
    assert Stepper(back).update(np.zeros(len(back.features_))).shape == (6,)
    # a model.json written before the output sets: no "outputs" parameter
    meta_path = tmp_path / "old-model" / "model.json"
    meta = json.loads(meta_path.read_text())
    del meta["params"]["outputs"]
    meta_path.write_text(json.dumps(meta))
    assert load_model(tmp_path / "old-model").outputs_ == OUTPUTS
    data = read_dataset(old_dataset_dir, (*FEATURE_SETS["table1"], *OUTPUTS))
    with pytest.raises(ValueError, match="gantry_load_A1"):
        SurrogateRegressor(outputs="portal", max_iter=1, **TINY).fit(data)
