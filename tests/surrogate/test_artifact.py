"""Model folders: save, load, predict the same; corrupt or mismatched folders are refused."""

from __future__ import annotations

import json
import shutil

import pytest

from cranesense.surrogate import (
    ArtifactError,
    Stepper,
    check_dataset,
    load_model,
    read_dataset,
)
from cranesense.surrogate.artifact import FILES
from tests.surrogate.conftest import CHANNELS, random_inputs
from tests.tolerances import assert_float32_close


def test_save_load_predict_the_same(tiny_model, model_dir, dataset):
    assert sorted(p.name for p in model_dir.iterdir()) == sorted([*FILES, "model.json"])
    loaded = load_model(model_dir)
    xs = dataset.arrays(tiny_model.features_, tiny_model.split_.test)
    for a, b in zip(tiny_model.predict(xs), loaded.predict(xs), strict=True):
        assert_float32_close(b, a)
    x = random_inputs(tiny_model, 2, 10, seed=3)
    s1, s2 = Stepper(tiny_model, n_cranes=2), Stepper(loaded, n_cranes=2)
    for t in range(10):
        assert_float32_close(s2.update(x[:, t]), s1.update(x[:, t]))
    assert loaded.split_.to_json() == tiny_model.split_.to_json()
    assert loaded.spec_hash_ == dataset.spec_hash
    assert loaded.dataset_fingerprint_ == dataset.fingerprint
    meta = json.loads((model_dir / "model.json").read_text())
    assert meta["features"] == list(tiny_model.features_)
    assert json.loads((model_dir / "dataset_manifest.json").read_text()) == dataset.manifest


def _copy(model_dir, tmp_path):
    dst = tmp_path / "m"
    shutil.copytree(model_dir, dst)
    return dst


@pytest.mark.parametrize("name", ["weights.safetensors", "scaler.json", "step.onnx"])
def test_a_corrupt_file_is_refused(model_dir, tmp_path, name):
    m = _copy(model_dir, tmp_path)
    data = bytearray((m / name).read_bytes())
    data[len(data) // 2] ^= 0xFF
    (m / name).write_bytes(bytes(data))
    with pytest.raises(ArtifactError, match=rf"{name}: corrupt \(its SHA-256"):
        load_model(m)


def test_missing_or_foreign_folders_are_refused(model_dir, tmp_path):
    with pytest.raises(ArtifactError, match="no such model folder"):
        load_model(tmp_path / "nothing")
    m = _copy(model_dir, tmp_path)
    (m / "step.onnx").unlink()
    with pytest.raises(ArtifactError, match=r"missing step\.onnx"):
        load_model(m)
    (m / "model.json").write_text("{not json")
    with pytest.raises(ArtifactError, match=r"model\.json: corrupt"):
        load_model(m)
    (m / "model.json").write_text(json.dumps({"kind": "something-else"}))
    with pytest.raises(ArtifactError, match="not a cranesense surrogate"):
        load_model(m)


def test_weights_that_do_not_fit_the_architecture_are_refused(model_dir, tmp_path):
    m = _copy(model_dir, tmp_path)
    meta = json.loads((m / "model.json").read_text())
    meta["architecture"]["lstm_size"] = 17
    (m / "model.json").write_text(json.dumps(meta))
    with pytest.raises(ArtifactError, match="do not fit the architecture"):
        load_model(m)


def test_wrong_features_or_crane_are_refused(model_dir, dataset_dir, tmp_path, tiny_model):
    with pytest.raises(ArtifactError, match="feature mismatch: the model takes wind_speed"):
        load_model(model_dir, features=["trolley_torque", "payload_mass", "wind_speed"])
    with pytest.raises(ArtifactError, match="crane spec mismatch"):
        load_model(model_dir, spec_hash="0" * 64)
    assert load_model(model_dir, features=tiny_model.features_, spec_hash=tiny_model.spec_hash_)
    ds = tmp_path / "other-crane"
    shutil.copytree(dataset_dir, ds)
    manifest = json.loads((ds / "manifest.json").read_text())
    (ds / "manifest.json").write_text(json.dumps(manifest | {"spec_hash": "f" * 64}))
    with pytest.raises(ArtifactError, match=r"crane spec mismatch.*ffffffffffff"):
        check_dataset(load_model(model_dir), read_dataset(ds, CHANNELS))
