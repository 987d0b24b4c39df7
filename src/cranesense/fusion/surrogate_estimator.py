"""The surrogate as the service's estimator: any subset of cranes per step, each with its state.

The service steps only the cranes whose sample is due, so the recurrent states live here, one
row per crane id, and each batch gathers and scatters its rows around one ONNX Runtime call (the
step model's batch dimension is free). Same arithmetic as :class:`cranesense.surrogate.Stepper`.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cranesense.spec import CraneSpec
from cranesense.surrogate import SurrogateRegressor, load_model
from cranesense.surrogate.export import INPUT_NAMES, OUTPUT_NAMES, export_onnx
from cranesense.surrogate.features import encode
from cranesense.surrogate.stepper import onnx_session

_OUTPUTS = list(OUTPUT_NAMES)


class SurrogateEstimator:
    """Streaming surrogate for many cranes (the :class:`~cranesense.fusion.Estimator` shape).

    Parameters
    ----------
    model
        A fitted or loaded :class:`SurrogateRegressor`.
    n_threads
        ONNX Runtime intra-op threads (one is fastest for a paced loop).
    """

    def __init__(self, model: SurrogateRegressor, n_threads: int = 1) -> None:
        model._check_fitted()
        self.model = model
        data = getattr(model, "onnx_bytes_", None) or export_onnx(model.net_)
        self._session = onnx_session(data, n_threads)
        self._version = int(hashlib.sha256(data).hexdigest()[:4], 16)
        a = model.arch_
        self._sizes = (a.lstm_size, a.lstm_size, a.gru_size)
        self._x_min = model.input_scaler_.offset_
        self._x_scale = model.input_scaler_.scale_
        self._y_min = model.output_scaler_.offset_
        self._y_scale = model.output_scaler_.scale_
        self._warmup = int(getattr(model, "warmup", 0))
        self._features = tuple(model.features_)
        self._sway = model.sway_filter()
        self._slot: dict[int, int] = {}
        self._fresh: set[int] = set()
        self._state = [np.zeros((0, k), dtype=np.float32) for k in self._sizes]

    @classmethod
    def from_artifact(cls, path: Path, crane: CraneSpec) -> SurrogateEstimator:
        """Load a model folder, refusing one trained for another crane spec."""
        return cls(load_model(path, spec_hash=crane.spec_hash()))

    @property
    def features(self) -> tuple[str, ...]:
        return tuple(self.model.features_)

    @property
    def outputs(self) -> tuple[str, ...]:
        return tuple(self.model.outputs_)

    @property
    def sample_rate(self) -> float:
        return float(self.model.sample_rate_)

    @property
    def version(self) -> int:
        """A short number derived from the step model's bytes."""
        return self._version

    def _rows(self, keys: Sequence[int]) -> np.ndarray:
        for key in keys:
            if key not in self._slot:
                self._slot[key] = len(self._slot)
                self._fresh.add(key)
        n = len(self._slot)
        if self._state[0].shape[0] < n:
            grow = max(n, 2 * self._state[0].shape[0], 8)
            self._state = [
                np.concatenate([s, np.zeros((grow - s.shape[0], s.shape[1]), np.float32)])
                for s in self._state
            ]
            if self._sway is not None:
                self._sway.grow(grow)
        return np.array([self._slot[k] for k in keys], dtype=np.int64)

    def step(self, keys: Sequence[int], x: np.ndarray) -> np.ndarray:
        """One step for the cranes ``keys``; ``x`` holds their raw channels (SI units)."""
        rows = self._rows(keys)
        arr = np.asarray(x, dtype=np.float64)
        if not np.isfinite(arr).all():
            raise ValueError("non-finite input; the cranes' states are left unchanged")
        fresh = [i for i, k in enumerate(keys) if k in self._fresh] if self._fresh else []
        enc = encode(arr, self._features)
        if self._sway is not None:
            # a fresh crane's sway starts at rest under its first sample, as in training
            first = np.zeros(len(keys), dtype=bool)
            first[fresh] = True
            enc = np.concatenate([enc, self._sway.step(rows, arr, first)], axis=1)
        xs = enc - self._x_min  # a new array: the caller's x stays
        xs *= self._x_scale
        xs = xs.astype(np.float32)
        if self._warmup and fresh:
            # primed as in training (and as Stepper does): the first sample, the crane at rest
            sub = [s[rows[fresh]] for s in self._state]
            for _ in range(self._warmup):
                feeds = dict(zip(INPUT_NAMES, (xs[fresh], *sub), strict=True))
                _, *sub = self._session.run(_OUTPUTS, feeds)
            for s, v in zip(self._state, sub, strict=True):
                s[rows[fresh]] = v
        if fresh:
            self._fresh.difference_update(keys)
        feeds = dict(zip(INPUT_NAMES, (xs, *(s[rows] for s in self._state)), strict=True))
        y, *new = self._session.run(_OUTPUTS, feeds)
        for s, n in zip(self._state, new, strict=True):
            s[rows] = n
        out = y.astype(np.float64)
        out /= self._y_scale
        out += self._y_min
        return out

    def forget(self, key: int) -> None:
        """Zero one crane's state: its next sample starts it from rest."""
        row = self._slot.get(key)
        if row is not None:
            for s in self._state:
                s[row] = 0.0
            self._fresh.add(key)
