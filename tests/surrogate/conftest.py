"""Shared fixtures: a tiny dataset (12 short runs of the reduced model) and a tiny fitted model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cranesense.surrogate import (
    CORNER_OUTPUTS,
    FEATURE_SETS,
    OUTPUTS,
    SurrogateRegressor,
    read_dataset,
    save_model,
)
from tests.surrogate.datasets import PAPER_BOUNDS, lhs, write_dataset

N_RUNS = 12
CHANNELS = (*FEATURE_SETS["table1"], *OUTPUTS)
TINY = {"lstm_size": 16, "gru_size": 8, "batch_size": 8, "chunk_length": 25, "n_threads": 1}


@pytest.fixture(scope="session")
def dataset_dir(tmp_path_factory) -> Path:
    """12 runs of 4 s at 25 Hz over the paper's input ranges."""
    folder = tmp_path_factory.mktemp("data") / "lhs12"
    return write_dataset(folder, lhs(N_RUNS, PAPER_BOUNDS, seed=3), duration=4.0, output_rate=25.0)


@pytest.fixture(scope="session")
def other_dataset_dir(tmp_path_factory) -> Path:
    """Another 4 runs of the same crane (a dataset the models never saw)."""
    folder = tmp_path_factory.mktemp("data") / "lhs4"
    return write_dataset(
        folder, lhs(4, PAPER_BOUNDS, seed=9), duration=4.0, output_rate=25.0, seed=9
    )


@pytest.fixture(scope="session")
def corner_dataset(dataset_dir):
    """The same runs with the trolley position among the channels and the corner loads."""
    return read_dataset(dataset_dir, (*FEATURE_SETS["table1x"], *OUTPUTS), optional=CORNER_OUTPUTS)


@pytest.fixture(scope="session")
def dataset(dataset_dir):
    return read_dataset(dataset_dir, CHANNELS)


@pytest.fixture(scope="session")
def tiny_model(dataset) -> SurrogateRegressor:
    """A 16/8 network after 40 iterations (trained enough to be non-trivial, not accurate)."""
    return SurrogateRegressor(dropout=0.5, max_iter=40, seed=1, **TINY).fit(dataset)


@pytest.fixture(scope="session")
def model_dir(tiny_model, tmp_path_factory) -> Path:
    return save_model(tiny_model, tmp_path_factory.mktemp("model") / "tiny")


def random_inputs(model: SurrogateRegressor, n: int, steps: int, seed: int = 0) -> np.ndarray:
    """Raw inputs ``(n, steps, n_features)`` spread over the model's training range."""
    rng = np.random.default_rng(seed)
    lo, hi = model.input_scaler_.data_min_, model.input_scaler_.data_max_
    raw = rng.uniform(size=(n, steps, len(model.features_)))
    # encoded columns and raw features coincide except the angle (cos, sin) pair at the end
    k = len(model.features_)
    out = raw * (hi[:k] - lo[:k]) + lo[:k]
    if "wind_direction" in model.features_:
        out[..., model.features_.index("wind_direction")] = raw[..., -1] * 2 * np.pi
    return out
