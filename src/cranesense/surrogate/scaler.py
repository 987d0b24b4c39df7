"""Min-max scaling to [0, 1], fitted on training data only."""

from __future__ import annotations

from typing import Any

import numpy as np


class MinMaxScaler:
    """Scale each column to [0, 1] over the data it was fitted on.

    Parameters
    ----------
    min_span
        Per-column smallest range (None: none). A column whose fitted range is narrower is
        mapped onto a window of this width centred on its data, so that numerical noise (the
        vertical lift is a few micrometres of contact jitter when no wheel lifts) does not get
        blown up to the full unit range. A constant column with no ``min_span`` gets a unit range.

    Attributes
    ----------
    data_min_, data_max_ : np.ndarray
        Per-column minimum and maximum of the fitted data.
    offset_, scale_ : np.ndarray
        ``transform(x) = (x - offset_) * scale_``.
    """

    def __init__(self, min_span: np.ndarray | list[float] | None = None) -> None:
        self.min_span = min_span

    def fit(self, arrays: list[np.ndarray] | np.ndarray) -> MinMaxScaler:
        """Learn the column ranges of one array or a list of ``(n, k)`` arrays."""
        blocks = [np.asarray(a, dtype=np.float64) for a in _as_list(arrays)]
        if not blocks or sum(b.shape[0] for b in blocks) == 0:
            raise ValueError("cannot fit a scaler on no samples")
        lo = np.min([b.min(axis=0) for b in blocks], axis=0)
        hi = np.max([b.max(axis=0) for b in blocks], axis=0)
        self._set(lo, hi)
        return self

    def _set(self, lo: np.ndarray, hi: np.ndarray) -> None:
        self.data_min_, self.data_max_ = lo, hi
        span = hi - lo
        floor = np.zeros_like(span) if self.min_span is None else np.asarray(self.min_span, float)
        if floor.shape != span.shape:
            raise ValueError(f"min_span has {floor.size} values for {span.size} columns")
        width = np.maximum(span, floor)
        width = np.where(width > 0, width, 1.0)
        self.offset_ = 0.5 * (lo + hi) - 0.5 * width
        self.scale_ = 1.0 / width

    def transform(self, x: np.ndarray) -> np.ndarray:
        return (np.asarray(x, dtype=np.float64) - self.offset_) * self.scale_

    def inverse_transform(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x, dtype=np.float64) / self.scale_ + self.offset_

    def to_json(self) -> dict[str, Any]:
        span = None if self.min_span is None else np.asarray(self.min_span, float).tolist()
        return {"min": self.data_min_.tolist(), "max": self.data_max_.tolist(), "min_span": span}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> MinMaxScaler:
        lo = np.asarray(data["min"], dtype=np.float64)
        hi = np.asarray(data["max"], dtype=np.float64)
        if lo.shape != hi.shape or lo.ndim != 1 or not np.all(hi >= lo):
            raise ValueError("scaler min/max must be equal-length lists with max >= min")
        sc = cls(data.get("min_span"))
        sc._set(lo, hi)
        return sc


def _as_list(arrays: list[np.ndarray] | np.ndarray) -> list[np.ndarray]:
    if isinstance(arrays, np.ndarray):
        return [arrays.reshape(-1, arrays.shape[-1])]
    return list(arrays)
