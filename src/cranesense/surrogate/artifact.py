"""A trained surrogate as a folder, and loading it back safely.

::

    MODEL_DIR/
      model.json             architecture, features, outputs, spec hash, split, training, checksums
      weights.safetensors    the network's tensors (no pickle anywhere)
      scaler.json            min-max ranges of the inputs and outputs (training runs only)
      dataset_manifest.json  the manifest of the dataset it was trained on
      metrics.json           held-out metrics at training time
      step.onnx              the step model (state in, state out)

``model.json`` records the SHA-256 of every other file; loading refuses a folder whose files do
not match, so a truncated download or a hand-edited scaler cannot go unnoticed.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load as load_tensors
from safetensors.torch import save as save_tensors

from cranesense.surrogate.dataset import Dataset, Split
from cranesense.surrogate.export import export_onnx
from cranesense.surrogate.features import OUTPUT_SETS, encoded_names
from cranesense.surrogate.network import Architecture, SurrogateNet
from cranesense.surrogate.scaler import MinMaxScaler
from cranesense.surrogate.sway import SWAY_COLUMNS, PortalSway
from cranesense.surrogate.training import SurrogateRegressor

KIND = "cranesense-surrogate"
FORMAT = 1
FILES = ("weights.safetensors", "scaler.json", "dataset_manifest.json", "metrics.json", "step.onnx")


class ArtifactError(ValueError):
    """A model folder that is missing, corrupt, or does not fit the data it is used with."""


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _dumps(obj: Any) -> bytes:
    return (json.dumps(obj, indent=2, allow_nan=True) + "\n").encode()


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def save_model(
    model: SurrogateRegressor, out: str | Path, metrics: dict[str, Any] | None = None
) -> Path:
    """Write a fitted model to the folder ``out`` (created; existing files replaced).

    ``model.json`` is written last, so a folder without it was never finished.
    """
    model._check_fitted()
    folder = Path(out)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ArtifactError(
            f"{folder}: cannot create model folder ({exc.strerror or exc})"
        ) from None
    blobs = {
        "weights.safetensors": save_tensors(
            {k: v.detach().contiguous() for k, v in model.net_.state_dict().items()}
        ),
        "scaler.json": _dumps(
            {"inputs": model.input_scaler_.to_json(), "outputs": model.output_scaler_.to_json()}
        ),
        "dataset_manifest.json": _dumps(model.dataset_manifest_),
        "metrics.json": _dumps(metrics or {}),
        "step.onnx": export_onnx(model.net_),
    }
    (folder / "model.json").unlink(missing_ok=True)
    for name, data in blobs.items():
        _write_atomic(folder / name, data)
    a = model.arch_
    meta = {
        "kind": KIND,
        "format": FORMAT,
        "preset": model.preset,
        "params": model.get_params(),
        "architecture": {
            "n_inputs": a.n_inputs,
            "n_outputs": a.n_outputs,
            "lstm_size": a.lstm_size,
            "gru_size": a.gru_size,
            "dropout": a.dropout,
        },
        "features": list(model.features_),
        "inputs": list(model.inputs_),
        "outputs": list(model.outputs_),
        "sway": None if getattr(model, "sway_", None) is None else model.sway_.to_json(),
        "spec_hash": model.spec_hash_,
        "sample_rate": model.sample_rate_,
        "dataset_fingerprint": model.dataset_fingerprint_,
        "split": model.split_.to_json(),
        "training": {
            "iterations": model.n_iter_,
            "stopped": model.stopped_,
            "train_time_s": model.train_time_,
            "best_val_loss": model.best_val_loss_,
            "history": model.history_,
        },
        "versions": {
            "torch": torch.__version__,
            "python": platform.python_version(),
        },
        "files": {name: _sha256(data) for name, data in blobs.items()},
    }
    if isinstance(meta["params"]["features"], tuple):
        meta["params"]["features"] = list(meta["params"]["features"])
    _write_atomic(folder / "model.json", _dumps(meta))
    return folder


def _read(folder: Path, name: str) -> bytes:
    try:
        return (folder / name).read_bytes()
    except FileNotFoundError:
        raise ArtifactError(f"{folder}: not a complete model folder (missing {name})") from None
    except OSError as exc:
        raise ArtifactError(f"{folder / name}: unreadable ({exc.strerror or exc})") from None


def read_meta(path: str | Path) -> dict[str, Any]:
    """``model.json`` of a model folder, checked for kind and format."""
    folder = Path(path)
    if not folder.is_dir():
        what = "a file, not a model folder" if folder.exists() else "no such model folder"
        raise ArtifactError(f"{folder}: {what}")
    try:
        meta = json.loads(_read(folder, "model.json"))
    except ValueError as exc:
        raise ArtifactError(f"{folder / 'model.json'}: corrupt ({exc})") from None
    if not isinstance(meta, dict) or meta.get("kind") != KIND:
        raise ArtifactError(f"{folder}: not a cranesense surrogate model folder")
    if meta.get("format") != FORMAT:
        raise ArtifactError(f"{folder}: model format {meta.get('format')!r}, expected {FORMAT}")
    return meta


def load_model(
    path: str | Path,
    features: tuple[str, ...] | list[str] | None = None,
    spec_hash: str | None = None,
) -> SurrogateRegressor:
    """Load a model folder written by :func:`save_model`.

    Parameters
    ----------
    features
        If given, the feature list the caller will feed; a different one is refused.
    spec_hash
        If given, the crane spec hash of the caller's crane; a different one is refused.

    Raises
    ------
    ArtifactError
        With a one-line reason: missing or corrupt files (checksum, tensors, scaler), or a
        mismatch of features or crane spec.
    """
    folder = Path(path)
    meta = read_meta(folder)
    try:
        files = dict(meta["files"])
        arch = Architecture(**meta["architecture"])
        feats = tuple(meta["features"])
        split = Split.from_json(meta["split"])
        # a model from before the sway inputs has none
        sway = None if meta.get("sway") is None else PortalSway.from_json(meta["sway"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ArtifactError(f"{folder / 'model.json'}: corrupt (bad or missing {exc})") from None
    blobs = {}
    for name in FILES:
        data = _read(folder, name)
        if _sha256(data) != files.get(name):
            raise ArtifactError(
                f"{folder / name}: corrupt (its SHA-256 does not match model.json); "
                "re-copy or retrain the model"
            )
        blobs[name] = data
    outputs = tuple(meta.get("outputs", ()))
    # a model trained before the corner loads has the six trolley outputs: still loads
    inputs = encoded_names(feats) + (SWAY_COLUMNS if sway is not None else ())
    if outputs not in OUTPUT_SETS.values() or tuple(meta.get("inputs", ())) != inputs:
        raise ArtifactError(f"{folder}: model.json lists inputs/outputs this version cannot use")
    if arch.n_outputs != len(outputs):
        raise ArtifactError(
            f"{folder / 'model.json'}: {len(outputs)} outputs, its architecture {arch.n_outputs}"
        )
    try:
        tensors = load_tensors(blobs["weights.safetensors"])
    except (SafetensorError, ValueError) as exc:
        raise ArtifactError(f"{folder / 'weights.safetensors'}: corrupt ({exc})") from None
    net = SurrogateNet(arch)
    expected = {k: tuple(v.shape) for k, v in net.state_dict().items()}
    got = {k: tuple(v.shape) for k, v in tensors.items()}
    if expected != got:
        raise ArtifactError(
            f"{folder / 'weights.safetensors'}: tensors do not fit the architecture in model.json"
        )
    net.load_state_dict(tensors)
    net.eval()
    try:
        sc = json.loads(blobs["scaler.json"])
        in_scaler = MinMaxScaler.from_json(sc["inputs"])
        out_scaler = MinMaxScaler.from_json(sc["outputs"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ArtifactError(f"{folder / 'scaler.json'}: corrupt ({exc})") from None
    if in_scaler.data_min_.size != arch.n_inputs or out_scaler.data_min_.size != arch.n_outputs:
        raise ArtifactError(f"{folder / 'scaler.json'}: sizes do not fit the architecture")

    params = dict(meta.get("params", {}))
    params["features"] = (
        feats if not isinstance(params.get("features"), str) else params["features"]
    )
    # the output set the model has (an older model.json names none: its six are "trolley")
    params["outputs"] = next(k for k, v in OUTPUT_SETS.items() if v == outputs)
    try:
        model = SurrogateRegressor(**params)
    except TypeError as exc:
        raise ArtifactError(f"{folder / 'model.json'}: unknown parameter ({exc})") from None
    model.features_ = feats
    model.inputs_ = inputs
    model.sway_ = sway
    model.outputs_ = outputs
    model.arch_ = arch
    model.net_ = net
    model.input_scaler_ = in_scaler
    model.output_scaler_ = out_scaler
    model.split_ = split
    model.spec_hash_ = str(meta.get("spec_hash", ""))
    model.dataset_fingerprint_ = str(meta.get("dataset_fingerprint", ""))
    model.dataset_manifest_ = json.loads(blobs["dataset_manifest.json"])
    model.sample_rate_ = float(meta.get("sample_rate", float("nan")))
    tr = meta.get("training", {})
    model.history_ = list(tr.get("history", []))
    model.n_iter_ = int(tr.get("iterations", 0))
    model.best_val_loss_ = float(tr.get("best_val_loss", float("nan")))
    model.train_time_ = float(tr.get("train_time_s", float("nan")))
    model.stopped_ = str(tr.get("stopped", ""))
    model.onnx_bytes_ = blobs["step.onnx"]
    model.metrics_ = json.loads(blobs["metrics.json"])
    model.path_ = folder
    check_compatible(model, features=features, spec_hash=spec_hash)
    return model


def check_compatible(
    model: SurrogateRegressor,
    features: tuple[str, ...] | list[str] | None = None,
    spec_hash: str | None = None,
) -> None:
    """Refuse a feature list or crane spec hash that differs from the model's."""
    if features is not None and tuple(features) != tuple(model.features_):
        raise ArtifactError(
            f"feature mismatch: the model takes {', '.join(model.features_)}; "
            f"got {', '.join(features) or 'none'}"
        )
    if spec_hash is not None and spec_hash != model.spec_hash_:
        raise ArtifactError(
            f"crane spec mismatch: the model was trained for spec {model.spec_hash_[:12]}, "
            f"this crane/dataset is {spec_hash[:12]}; train a model for this crane"
        )


def check_dataset(model: SurrogateRegressor, dataset: Dataset) -> None:
    """Refuse a dataset of another crane or without the model's channels."""
    check_compatible(model, spec_hash=dataset.spec_hash)
    missing = [c for c in (*model.features_, *model.outputs_) if c not in dataset.channels]
    if missing:
        raise ArtifactError(f"dataset {dataset.path} lacks channel(s) {', '.join(missing)}")
    rate = dataset.sample_rate
    if np.isfinite(model.sample_rate_) and abs(rate - model.sample_rate_) > 1e-6 * rate:
        raise ArtifactError(
            f"sample-rate mismatch: the model steps at {model.sample_rate_:g} Hz, "
            f"dataset {dataset.path} is sampled at {rate:g} Hz"
        )
