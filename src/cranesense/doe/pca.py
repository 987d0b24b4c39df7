"""Principal component analysis of a dataset's input channels (paper section 2.3).

The channels are standardised (zero mean, unit variance) first, so a torque in N*m and an
angle in rad weigh alike; a channel constant over the whole dataset carries no information and
is left out (and listed). Loadings are the correlations between each channel and each
component (component vector times the square root of its variance), signed so that a
component's largest loading is positive.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
from sklearn.decomposition import PCA

from cranesense.doe.dataset import DatasetError, read_manifest
from cranesense.doe.layout import TIMESERIES
from cranesense.doe.runner import INPUT_CHANNELS

ESSENTIAL_VARIANCE = 0.95
"""Share of the variance the essential components explain together."""
_CONSTANT = 1e-12


@dataclass(frozen=True)
class PCAResult:
    """Explained variance and loadings of the standardised channels.

    Attributes
    ----------
    channels
        The channels analysed, in order.
    constant
        Channels left out because they do not vary.
    explained_variance_ratio
        Share of the total variance per component, descending.
    loadings
        ``loadings[k, j]``: correlation of channel ``j`` with component ``k``.
    mean, scale
        Per-channel mean and standard deviation used to standardise.
    samples
        Number of samples (rows) analysed.
    """

    channels: tuple[str, ...]
    constant: tuple[str, ...]
    explained_variance_ratio: np.ndarray
    loadings: np.ndarray
    mean: np.ndarray
    scale: np.ndarray
    samples: int

    def essential(self, variance: float = ESSENTIAL_VARIANCE) -> int:
        """Fewest leading components that explain at least ``variance`` of the total."""
        cumulative = np.cumsum(self.explained_variance_ratio)
        return int(min(np.searchsorted(cumulative, variance - 1e-12) + 1, cumulative.size))

    def leading_channels(self, component: int, count: int = 3) -> list[str]:
        """The channels loading most (in magnitude) on ``component``."""
        order = np.argsort(-np.abs(self.loadings[component]), kind="stable")
        return [self.channels[j] for j in order[:count]]

    def to_json(self, variance: float = ESSENTIAL_VARIANCE) -> dict[str, Any]:
        return {
            "channels": list(self.channels),
            "constant_channels": list(self.constant),
            "samples": self.samples,
            "standardised": True,
            "explained_variance_ratio": self.explained_variance_ratio.tolist(),
            "cumulative_variance_ratio": np.cumsum(self.explained_variance_ratio).tolist(),
            "essential_components": self.essential(variance),
            "essential_variance": variance,
            "loadings": {
                f"PC{k + 1}": dict(zip(self.channels, self.loadings[k].tolist(), strict=True))
                for k in range(self.loadings.shape[0])
            },
            "mean": dict(zip(self.channels, self.mean.tolist(), strict=True)),
            "scale": dict(zip(self.channels, self.scale.tolist(), strict=True)),
        }


def principal_components(data: np.ndarray, channels: tuple[str, ...] | list[str]) -> PCAResult:
    """PCA of ``data`` (samples x channels) after standardising each channel."""
    x = np.asarray(data, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != len(channels):
        raise ValueError(f"data of shape {x.shape} does not match {len(channels)} channels")
    if x.shape[0] < 2:
        raise DatasetError("PCA needs at least two samples")
    if not np.isfinite(x).all():
        raise DatasetError("the input channels hold non-finite values")
    mean = x.mean(axis=0)
    scale = x.std(axis=0, ddof=1)  # as sklearn's explained_variance_: loadings are correlations
    varies = scale > _CONSTANT * np.maximum(1.0, np.abs(mean))
    kept = tuple(c for c, v in zip(channels, varies, strict=True) if v)
    constant = tuple(c for c, v in zip(channels, varies, strict=True) if not v)
    if not kept:
        raise DatasetError("no input channel varies: nothing to analyse")
    z = (x[:, varies] - mean[varies]) / scale[varies]
    pca = PCA(svd_solver="full").fit(z)
    loadings = pca.components_ * np.sqrt(pca.explained_variance_)[:, None]
    # a component's sign is arbitrary: fix it so results compare across runs
    lead = np.argmax(np.abs(loadings), axis=1)
    signs = np.sign(loadings[np.arange(loadings.shape[0]), lead])
    loadings = loadings * signs[:, None]
    return PCAResult(
        channels=kept,
        constant=constant,
        explained_variance_ratio=np.asarray(pca.explained_variance_ratio_),
        loadings=loadings,
        mean=mean[varies],
        scale=scale[varies],
        samples=int(x.shape[0]),
    )


def dataset_pca(
    folder: str | os.PathLike[str], channels: tuple[str, ...] = INPUT_CHANNELS
) -> PCAResult:
    """PCA of a complete dataset's input channels (the paper's Table 1 inputs)."""
    read_manifest(folder)
    path = Path(folder) / TIMESERIES
    try:
        present = set(pq.read_schema(path).names)
        names = [c for c in channels if c in present]
        if not names:
            raise DatasetError(f"{path}: none of the input channels is in the file")
        table = pq.read_table(path, columns=names)
    except (OSError, ValueError) as exc:
        if isinstance(exc, DatasetError):
            raise
        raise DatasetError(f"{path}: not a readable time-series file ({exc})") from None
    data = np.column_stack([table.column(c).to_numpy() for c in names])
    return principal_components(data, names)
