"""The package-level helpers: ``train`` and ``train_fast`` (what ``cranesense demo`` calls)."""

from __future__ import annotations

import json
import shutil

import numpy as np

from cranesense.surrogate import (
    CORNER_OUTPUTS,
    OUTPUTS,
    Stepper,
    load_model,
    read_dataset,
    train_fast,
)
from tests.surrogate.conftest import CHANNELS


def test_train_fast_gives_a_streamable_model(dataset_dir, tmp_path):
    out = train_fast(dataset_dir, tmp_path / "demo-model", max_time=1.0)
    model = load_model(out)
    assert model.preset == "fast" and model.arch_.lstm_size == 64
    assert model.features_[0] == "wind_speed" and len(model.features_) == 12
    assert model.train_time_ < 10
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["scope"] == "held-out runs"
    # the preset crane's dataset has the portal: the corner loads follow the six
    assert model.outputs_ == (*OUTPUTS, *CORNER_OUTPUTS)
    y = Stepper(model).update(np.zeros(len(model.features_)))
    assert y.shape == (10,) and np.all(np.isfinite(y))


def test_the_manifest_fingerprint_names_the_dataset(dataset_dir, tmp_path):
    ds = tmp_path / "ds"
    shutil.copytree(dataset_dir, ds)
    manifest = json.loads((ds / "manifest.json").read_text())
    (ds / "manifest.json").write_text(json.dumps(manifest | {"fingerprint": "abc123"}))
    assert read_dataset(ds, CHANNELS).fingerprint == "abc123"
    # without one, the manifest's own hash stands in
    assert len(read_dataset(dataset_dir, CHANNELS).fingerprint) == 64
