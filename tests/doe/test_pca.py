"""PCA of the input channels recovers the rank of the data."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from cranesense.doe.dataset import DatasetError
from cranesense.doe.pca import dataset_pca, principal_components


def _rank_data(rank: int, channels: int, n: int = 4000, noise: float = 1e-4, seed: int = 0):
    rng = np.random.default_rng(seed)
    latent = rng.normal(size=(n, rank))
    mixing = rng.normal(size=(rank, channels))
    scales = 10.0 ** rng.uniform(-3, 4, channels)  # mixed units: why we standardise
    return (latent @ mixing + noise * rng.normal(size=(n, channels))) * scales


@pytest.mark.parametrize("rank", [1, 3, 5])
def test_known_rank_is_recovered(rank):
    names = [f"c{j}" for j in range(8)]
    result = principal_components(_rank_data(rank, 8), names)
    ratio = result.explained_variance_ratio
    assert ratio.sum() == pytest.approx(1.0)
    assert ratio[:rank].sum() > 0.9999
    assert ratio[rank] < 1e-6
    assert result.essential(0.999) == rank
    # loadings are correlations: the components that matter explain each channel fully
    assert np.allclose((result.loadings[:rank] ** 2).sum(axis=0), 1.0, atol=1e-4)


def test_constant_channels_are_left_out_and_signs_are_fixed():
    data = _rank_data(2, 4)
    data = np.column_stack([data, np.full(len(data), 3.0)])
    result = principal_components(data, ["a", "b", "c", "d", "flat"])
    assert result.constant == ("flat",)
    assert result.channels == ("a", "b", "c", "d")
    lead = np.abs(result.loadings).argmax(axis=1)
    assert (result.loadings[np.arange(4), lead] > 0).all()
    flipped = principal_components(-data[:, :4], ["a", "b", "c", "d"])
    np.testing.assert_allclose(np.abs(flipped.loadings[:2]), np.abs(result.loadings[:2]), atol=1e-9)


def _synthetic_dataset(folder, rank: int):
    folder.mkdir()
    from cranesense.doe.runner import INPUT_CHANNELS

    data = _rank_data(rank, len(INPUT_CHANNELS), n=600)
    columns = {"run": np.repeat(np.arange(6), 100), "time": np.tile(np.arange(100) * 0.1, 6)}
    columns |= {c: data[:, j] for j, c in enumerate(INPUT_CHANNELS)}
    pq.write_table(pa.table(columns), folder / "timeseries.parquet")
    (folder / "manifest.json").write_text(json.dumps({"format": 1, "complete": True}))


def test_dataset_pca_reads_the_input_channels(tmp_path):
    _synthetic_dataset(tmp_path / "ds", rank=3)
    result = dataset_pca(tmp_path / "ds")
    assert len(result.channels) == 12 and result.samples == 600
    assert result.essential(0.999) == 3


def test_dataset_pca_refuses_an_incomplete_dataset(tmp_path):
    _synthetic_dataset(tmp_path / "ds", rank=2)
    (tmp_path / "ds" / "manifest.json").write_text(json.dumps({"format": 1, "complete": False}))
    with pytest.raises(DatasetError, match="not complete"):
        dataset_pca(tmp_path / "ds")
