"""The surrogate: the paper's LSTM-Dropout-GRU network (Table 4), trained on DOE datasets.

Train with :class:`SurrogateRegressor` (or :func:`train`), keep it as a folder with
:func:`save_model` / :func:`load_model`, score it with :func:`evaluate`, stream it with
:class:`Stepper`. Datasets come as files (docs/dataset.md); this room never runs the physics.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from cranesense.surrogate.artifact import (
    ArtifactError,
    check_compatible,
    check_dataset,
    load_model,
    save_model,
)
from cranesense.surrogate.dataset import (
    IMPACT_CHANNELS,
    Dataset,
    DatasetError,
    Split,
    before_impact,
    read_dataset,
    split_runs,
)
from cranesense.surrogate.evaluation import Evaluation, evaluate
from cranesense.surrogate.features import (
    CORNER_OUTPUTS,
    FEATURE_SETS,
    OUTPUT_SETS,
    OUTPUTS,
    resolve_features,
)
from cranesense.surrogate.network import PRESETS, SurrogateNet
from cranesense.surrogate.scaler import MinMaxScaler
from cranesense.surrogate.stepper import Stepper
from cranesense.surrogate.training import SurrogateRegressor, TrainProgress

__all__ = [
    "CORNER_OUTPUTS",
    "FEATURE_SETS",
    "IMPACT_CHANNELS",
    "OUTPUTS",
    "OUTPUT_SETS",
    "PRESETS",
    "ArtifactError",
    "Dataset",
    "DatasetError",
    "Evaluation",
    "MinMaxScaler",
    "Split",
    "Stepper",
    "SurrogateNet",
    "SurrogateRegressor",
    "TrainProgress",
    "before_impact",
    "check_compatible",
    "check_dataset",
    "evaluate",
    "load_model",
    "read_dataset",
    "resolve_features",
    "save_model",
    "split_runs",
    "train",
    "train_fast",
]


def train(
    dataset_dir: str | Path,
    out_dir: str | Path,
    callback: Callable[[TrainProgress], None] | None = None,
    mc_samples: int = 20,
    **params: Any,
) -> tuple[SurrogateRegressor, Evaluation]:
    """Read a dataset, fit a :class:`SurrogateRegressor` (``params``), score it on the held-out
    runs, and save it with those metrics to ``out_dir``."""
    model = SurrogateRegressor(**params)
    channels = (*resolve_features(model.features), *OUTPUTS)
    optional = (*optional_outputs(model.outputs), *IMPACT_CHANNELS)
    dataset = read_dataset(dataset_dir, channels, optional=optional)
    model.fit(dataset, callback=callback)
    ev = evaluate(model, dataset, mc_samples=mc_samples)
    save_model(model, out_dir, metrics=ev.to_json())
    return model, ev


def train_fast(
    dataset_dir: str | Path,
    out_dir: str | Path,
    max_time: float = 120.0,
    callback: Callable[[TrainProgress], None] | None = None,
    features: str = "table1",
    impacts: str = "cut",
) -> Path:
    """A ``fast``-preset model for demos: at most ``max_time`` seconds of training.

    It learns the corner loads too where the dataset has them; ``features="table1x"`` feeds it
    the trolley's position, which the corners need. Runs end before a buffer impact unless
    ``impacts="keep"``. Returns the model folder, ready for ``Stepper(load_model(path))``.
    """
    train(
        dataset_dir,
        out_dir,
        callback,
        preset="fast",
        features=features,
        max_time=max_time,
        impacts=impacts,
    )
    return Path(out_dir)


def optional_outputs(outputs: str) -> tuple[str, ...]:
    """The channels to read where a dataset has them, for a model of output set ``outputs``."""
    return () if outputs == "trolley" else CORNER_OUTPUTS
