"""Streaming inference: one time step for a batch of cranes, each with its recurrent state.

``Stepper(model, n_cranes).update(x)`` takes the raw input channels of every crane at one
sample (SI units, in ``model.features_`` order, at the model's sample rate) and returns the six
outputs. The default backend is ONNX Runtime on one intra-op thread (at batch 1 the fastest, and a
second thread ruins the tail latency of a paced loop); ``backend="numpy"`` is the reference.
"""

from __future__ import annotations

import numpy as np
import onnxruntime as ort

from cranesense.surrogate.export import INPUT_NAMES, OUTPUT_NAMES, export_onnx
from cranesense.surrogate.features import encode
from cranesense.surrogate.network import numpy_step, step_weights
from cranesense.surrogate.training import SurrogateRegressor

BACKENDS = ("onnx", "numpy")


def onnx_session(model_bytes: bytes, n_threads: int = 1) -> ort.InferenceSession:
    """An ONNX Runtime CPU session with ``n_threads`` intra-op threads and no spinning."""
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = n_threads
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    # a spinning pool burns the cores that the rest of the service needs between samples
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return ort.InferenceSession(model_bytes, opts, providers=["CPUExecutionProvider"])


class Stepper:
    """Causal, stateful inference for ``n_cranes`` cranes.

    Parameters
    ----------
    model
        A fitted (or loaded) :class:`SurrogateRegressor`.
    n_cranes
        Batch size: one row of ``update``'s input per crane.
    backend
        ``"onnx"`` (ONNX Runtime) or ``"numpy"`` (reference arithmetic).
    n_threads
        ONNX Runtime intra-op threads.

    Notes
    -----
    Every crane starts from a zero state, primed as ``model.predict`` does: its first sample is
    fed ``model.warmup`` extra times (the crane at rest) before the first output. Start a crane
    (or :meth:`reset` it) at rest. A non-finite input is refused: it would poison the state.
    """

    def __init__(
        self,
        model: SurrogateRegressor,
        n_cranes: int = 1,
        backend: str = "onnx",
        n_threads: int = 1,
    ) -> None:
        model._check_fitted()
        if backend not in BACKENDS:
            raise ValueError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")
        if n_cranes < 1:
            raise ValueError(f"n_cranes must be at least 1, got {n_cranes}")
        self._model = model
        self._n = int(n_cranes)
        self._backend = backend
        a = model.arch_
        self._sizes = (a.lstm_size, a.lstm_size, a.gru_size)
        self._x_min = model.input_scaler_.offset_
        self._x_scale = model.input_scaler_.scale_
        self._y_min = model.output_scaler_.offset_
        self._y_scale = model.output_scaler_.scale_
        if backend == "onnx":
            data = getattr(model, "onnx_bytes_", None) or export_onnx(model.net_)
            self._session = onnx_session(data, n_threads)
        else:
            self._weights = step_weights(model.net_)
        self._warmup = int(getattr(model, "warmup", 0))
        self._sway = model.sway_filter()
        if self._sway is not None:
            self._sway.grow(self._n)
        self._rows = np.arange(self._n)
        self._steps = 0
        self.reset()

    # read-only views
    @property
    def n_cranes(self) -> int:
        return self._n

    @property
    def backend(self) -> str:
        return self._backend

    @property
    def features(self) -> tuple[str, ...]:
        return self._model.features_

    @property
    def outputs(self) -> tuple[str, ...]:
        return self._model.outputs_

    @property
    def sample_rate(self) -> float:
        return self._model.sample_rate_

    @property
    def n_steps(self) -> int:
        """Steps taken since construction."""
        return self._steps

    @property
    def state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A copy of ``(h_lstm, c_lstm, h_gru)``, each ``(n_cranes, hidden)``."""
        return tuple(s.copy() for s in self._state)

    def reset(self, cranes: int | list[int] | None = None) -> None:
        """Zero the state of some cranes (all: None), e.g. one that restarts from rest."""
        if cranes is None:
            self._state = [np.zeros((self._n, k), dtype=np.float32) for k in self._sizes]
            self._fresh = np.ones(self._n, dtype=bool)
            return
        for s in self._state:
            s[cranes] = 0.0
        self._fresh[cranes] = True

    def _step(self, xs: np.ndarray, h1: np.ndarray, c1: np.ndarray, h2: np.ndarray):
        if self._backend == "onnx":
            feeds = dict(zip(INPUT_NAMES, (xs, h1, c1, h2), strict=True))
            return self._session.run(list(OUTPUT_NAMES), feeds)
        return numpy_step(self._weights, xs, h1, c1, h2)

    def update(self, x: np.ndarray) -> np.ndarray:
        """Advance every crane one step: ``x (n_cranes, n_features)`` -> ``y (n_cranes, 6)``.

        With one crane, ``x`` may be 1-D ``(n_features,)`` and so is ``y``.
        """
        arr = np.asarray(x, dtype=np.float64)
        flat = arr.ndim == 1
        if flat:
            arr = arr[None, :]
        if arr.shape != (self._n, len(self.features)):
            raise ValueError(
                f"expected input shape ({self._n}, {len(self.features)}) "
                f"[{', '.join(self.features)}], got {np.asarray(x).shape}"
            )
        if not np.all(np.isfinite(arr)):
            bad = sorted({self.features[j] for j in np.nonzero(~np.isfinite(arr))[1]})
            raise ValueError(f"non-finite input in {', '.join(bad)}; state left unchanged")
        enc = encode(arr, self.features)
        if self._sway is not None:
            # a fresh crane's sway starts at rest under its first sample, as in training
            enc = np.concatenate([enc, self._sway.step(self._rows, arr, self._fresh)], axis=1)
        xs = ((enc - self._x_min) * self._x_scale).astype(np.float32)
        if self._fresh.any():
            rows = np.nonzero(self._fresh)[0]
            if self._warmup:
                sub = [s[rows] for s in self._state]
                for _ in range(self._warmup):
                    _, *sub = self._step(xs[rows], *sub)
                for s, v in zip(self._state, sub, strict=True):
                    s[rows] = v
            self._fresh[rows] = False
        y, h1, c1, h2 = self._step(xs, *self._state)
        self._state = [h1, c1, h2]
        self._steps += 1
        out = y.astype(np.float64) / self._y_scale + self._y_min
        return out[0] if flat else out
