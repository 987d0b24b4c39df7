"""The surrogate estimator: fitting the network on a dataset's training runs, predicting runs.

Sequences are trained causally by truncated back-propagation through time: every batch of runs
starts at t = 0 with a zero state and is cut into chunks of ``chunk_length`` steps; the state is
carried from chunk to chunk (detached), and each chunk is one optimiser iteration. A window that
starts mid-run without its state cannot know the swing or the speed history, so it is not used.

Priming: from a zero state the first outputs are off by up to a quarter of the wheel load (one
sample is too little to tell the payload). Training runs start from rest, so the network has
learned what the first samples of a crane at rest look like: feeding a run's first sample
``warmup`` extra times before it (in prediction, and in the streaming
:class:`~cranesense.surrogate.Stepper` for every new crane) settles the state. Measured on the
``fast`` model: step-0 wheel-load error 9.3% -> 0.7% RMS of nominal (28% -> 2.3% max) with 20
copies. Adding the copies to training (unscored) made the first outputs worse, so training does
not; the validation loss is taken primed, as the model will be used.
"""

from __future__ import annotations

import copy
import inspect
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from cranesense.surrogate.dataset import Dataset, DatasetError, Split, before_impact, split_runs
from cranesense.surrogate.features import (
    CORNER_OUTPUTS,
    DEFAULT_LIFT_TOLERANCE,
    EVENT_OUTPUTS,
    encode,
    encoded_names,
    resolve_features,
    resolve_outputs,
)
from cranesense.surrogate.network import PRESETS, Architecture, SurrogateNet
from cranesense.surrogate.scaler import MinMaxScaler
from cranesense.surrogate.sway import SWAY_COLUMNS, PortalSway, SwayFilter, missing_channels

IMPACTS: tuple[str, ...] = ("keep", "cut")
"""Values of ``impacts``: train on whole runs, or on each run up to its first buffer contact."""
SWAY_INPUTS: tuple[str, ...] = ("auto", "on", "off")
"""Values of ``sway_inputs``: on where the model learns the corner loads of a crane with a
portal (``auto``), always (``on``: an error where impossible), never (``off``)."""

TRAINING_DEFAULTS: dict[str, dict[str, float]] = {
    # Adam at the paper's 1e-5 moves the weights too little in 5,000 iterations (it was still
    # far from converged when measured); 1e-3 (paper size) and 3e-3 (fast) converge, with the
    # plateau schedule halving the rate when validation stalls.
    # the fast network's matrices are too small to split: a second thread only adds barriers
    "paper": {"learning_rate": 1e-3, "eval_every": 100, "n_threads": 2},
    "fast": {"learning_rate": 3e-3, "eval_every": 50, "n_threads": 1},
}


@dataclass(frozen=True)
class TrainProgress:
    """What a training callback is told after each iteration."""

    iteration: int
    max_iter: int
    train_loss: float
    val_loss: float
    best_val_loss: float
    learning_rate: float
    elapsed: float
    evaluated: bool


@dataclass
class _Deterministic:
    """Seeded, deterministic torch on a fixed number of threads; restores what it changed."""

    seed: int
    n_threads: int

    def __enter__(self) -> _Deterministic:
        self._threads = torch.get_num_threads()
        self._det = torch.are_deterministic_algorithms_enabled()
        torch.set_num_threads(self.n_threads)
        torch.use_deterministic_algorithms(True)
        torch.manual_seed(self.seed)
        return self

    def __exit__(self, *exc: object) -> None:
        torch.set_num_threads(self._threads)
        torch.use_deterministic_algorithms(self._det)


def _pad(blocks: list[np.ndarray], warmup: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-run ``(T_r, k)`` arrays -> ``(n, warmup + T_max, k)`` float32 tensor and mask.

    Each run is preceded by ``warmup`` copies of its first row; the mask is 1 on real samples.
    """
    t_max = max(b.shape[0] for b in blocks)
    out = np.zeros((len(blocks), warmup + t_max, blocks[0].shape[1]), dtype=np.float32)
    mask = np.zeros((len(blocks), warmup + t_max), dtype=np.float32)
    for i, b in enumerate(blocks):
        out[i, :warmup] = b[0]
        out[i, warmup : warmup + b.shape[0]] = b
        mask[i, warmup : warmup + b.shape[0]] = 1.0
    return torch.from_numpy(out), torch.from_numpy(mask)


def _masked_mse(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    sq = ((pred - target) ** 2).mean(dim=-1) * mask
    return sq.sum() / mask.sum().clamp_min(1.0)


class SurrogateRegressor:
    """The LSTM-Dropout-GRU surrogate of paper Table 4, scikit-learn style.

    Parameters
    ----------
    preset
        ``"paper"`` (LSTM 500, dropout 0.5, GRU 250) or ``"fast"`` (64, 0.1, 32).
    features
        ``"table1"``, ``"doe3"``, ``"table1x"`` (Table 1 and ``trolley_x``) or an explicit tuple
        of dataset channels.
    outputs
        ``"auto"`` (the six trolley outputs, and the four corner loads where the dataset has
        them), ``"trolley"`` or ``"portal"`` (the ten; the dataset must have the corners).
    lstm_size, gru_size, dropout
        Override the preset's sizes.
    max_iter
        Most optimiser iterations (one per chunk of a batch of runs).
    learning_rate
        Adam's initial rate; None: the preset's (1e-3 paper, 3e-3 fast).
    weight_decay
        L2 penalty on the weights (Adam's ``weight_decay``).
    batch_size
        Runs per batch.
    chunk_length
        Time steps per back-propagation chunk; the state carries over between chunks.
    warmup
        Copies of a run's first sample fed before it when predicting (priming), not in training.
    eval_every
        Iterations between validation passes; None: the preset's.
    patience
        Validation passes without improvement before early stopping.
    lr_patience, lr_factor, min_lr
        Reduce-on-plateau schedule on the validation loss.
    test_fraction, val_fraction
        Held-out runs; validation runs carved from the rest.
    seed
        Seeds the split, the initial weights, the batch order and the dropout masks.
    n_threads
        Torch threads while fitting and predicting; None: the preset's (paper 2, fast 1).
    max_time
        Stop after this many seconds of training (None: no limit).
    grad_clip
        Largest gradient norm.
    sway_inputs
        ``"auto"``, ``"on"`` or ``"off"``: feed the portal's sway responses
        (:mod:`cranesense.surrogate.sway`) as extra inputs; ``auto`` where the model learns
        the corner loads of a crane with a portal.
    impacts
        ``"keep"`` (whole runs) or ``"cut"``: each run ends before a carriage's first
        end-buffer contact (:func:`~cranesense.surrogate.dataset.before_impact`; the dataset
        must be read with its buffer forces). The storm criteria judge a carriage running
        into its buffers, and an impact's loads, tens of times the crane's weight, would
        swamp what the network learns of operation. Scoring cuts the same way.

    Attributes
    ----------
    features_, inputs_, outputs_ : tuple[str, ...]
        Dataset channels fed in, the network's encoded input columns, the outputs (the six of
        :data:`~cranesense.surrogate.features.OUTPUTS`, then any corner loads).
    sway_ : PortalSway or None
        The portal's modes behind the sway input columns (None: no such columns).
    arch_ : Architecture
    net_ : SurrogateNet
    input_scaler_, output_scaler_ : MinMaxScaler
        Fitted on the training runs only.
    split_ : Split
    spec_hash_, dataset_fingerprint_ : str
    dataset_manifest_ : dict
    sample_rate_ : float
    history_ : list[dict]
        One entry per validation pass.
    n_iter_ : int
    best_val_loss_ : float
    train_time_ : float
    stopped_ : str
        Why training stopped: ``"max_iter"``, ``"early_stopping"`` or ``"max_time"``.
    """

    def __init__(
        self,
        preset: str = "fast",
        features: str | tuple[str, ...] = "table1",
        outputs: str = "auto",
        lstm_size: int | None = None,
        gru_size: int | None = None,
        dropout: float | None = None,
        max_iter: int = 5000,
        learning_rate: float | None = None,
        weight_decay: float = 1e-6,
        batch_size: int = 32,
        chunk_length: int = 50,
        warmup: int = 20,
        eval_every: int | None = None,
        patience: int = 15,
        lr_patience: int = 4,
        lr_factor: float = 0.5,
        min_lr: float = 1e-5,
        test_fraction: float = 0.2,
        val_fraction: float = 0.1,
        seed: int = 0,
        n_threads: int | None = None,
        max_time: float | None = None,
        grad_clip: float = 1.0,
        sway_inputs: str = "auto",
        impacts: str = "keep",
    ) -> None:
        self.preset = preset
        self.features = features
        self.outputs = outputs
        self.lstm_size = lstm_size
        self.gru_size = gru_size
        self.dropout = dropout
        self.max_iter = max_iter
        self.learning_rate = learning_rate
        self.weight_decay = weight_decay
        self.batch_size = batch_size
        self.chunk_length = chunk_length
        self.warmup = warmup
        self.eval_every = eval_every
        self.patience = patience
        self.lr_patience = lr_patience
        self.lr_factor = lr_factor
        self.min_lr = min_lr
        self.test_fraction = test_fraction
        self.val_fraction = val_fraction
        self.seed = seed
        self.n_threads = n_threads
        self.max_time = max_time
        self.grad_clip = grad_clip
        self.sway_inputs = sway_inputs
        self.impacts = impacts

    def get_params(self) -> dict[str, Any]:
        """The constructor arguments."""
        names = list(inspect.signature(type(self).__init__).parameters)[1:]
        return {k: getattr(self, k) for k in names}

    def _resolved(self) -> dict[str, Any]:
        if self.preset not in PRESETS:
            raise ValueError(f"unknown preset {self.preset!r}; choose one of {', '.join(PRESETS)}")
        p = PRESETS[self.preset]
        t = TRAINING_DEFAULTS[self.preset]
        return {
            "lstm_size": int(self.lstm_size or p["lstm_size"]),
            "gru_size": int(self.gru_size or p["gru_size"]),
            "dropout": float(p["dropout"] if self.dropout is None else self.dropout),
            "learning_rate": float(self.learning_rate or t["learning_rate"]),
            "eval_every": int(self.eval_every or t["eval_every"]),
            "n_threads": int(self.n_threads or t["n_threads"]),
        }

    # ----------------------------------------------------------------------------- fitting
    def fit(
        self,
        dataset: Dataset,
        split: Split | None = None,
        callback: Callable[[TrainProgress], None] | None = None,
    ) -> SurrogateRegressor:
        """Train on ``dataset``'s training runs, early-stopping on its validation runs.

        Parameters
        ----------
        dataset
            Read with at least the feature and output channels.
        split
            Run split to use; default :func:`split_runs` with this estimator's fractions and seed.
        callback
            Called with a :class:`TrainProgress` after every iteration.
        """
        r = self._resolved()
        dataset = self.usable_runs(dataset)
        self.features_ = resolve_features(self.features)
        self.outputs_ = outputs = resolve_outputs(self.outputs, dataset.channels)
        missing = [c for c in (*self.features_, *outputs) if c not in dataset.channels]
        if missing:
            raise ValueError(f"dataset {dataset.path} lacks channel(s) {', '.join(missing)}")
        self.sway_ = self._sway(dataset)
        self.sample_rate_ = dataset.sample_rate
        self.inputs_ = encoded_names(self.features_) + (SWAY_COLUMNS if self.sway_ else ())
        if split is not None:  # a run cut to nothing (impacts="cut") leaves the given split
            split = Split(
                *(r[np.isin(r, dataset.runs)] for r in (split.train, split.val, split.test))
            )
        self.split_ = split or split_runs(
            dataset.runs, self.test_fraction, self.val_fraction, self.seed
        )
        self.spec_hash_ = dataset.spec_hash
        self.dataset_fingerprint_ = dataset.fingerprint
        self.dataset_manifest_ = dataset.manifest
        self.arch_ = Architecture(
            len(self.inputs_), len(outputs), r["lstm_size"], r["gru_size"], r["dropout"]
        )

        x_train = [self.encode_run(a) for a in dataset.arrays(self.features_, self.split_.train)]
        y_train = dataset.arrays(outputs, self.split_.train)
        self.input_scaler_ = MinMaxScaler().fit(x_train)
        # the lift is micrometres of contact jitter unless a wheel lifts: scale it no finer than
        # the lift-off tolerance, or that noise would dominate the loss
        tol = dataset.safety_value("vertical_lift_tolerance", DEFAULT_LIFT_TOLERANCE)
        span = [tol if name in EVENT_OUTPUTS else 0.0 for name in outputs]
        self.output_scaler_ = MinMaxScaler(min_span=span).fit(y_train)
        xt, mt = _pad([self.input_scaler_.transform(a) for a in x_train])
        yt, _ = _pad([self.output_scaler_.transform(a) for a in y_train])
        x_val = [self.encode_run(a) for a in dataset.arrays(self.features_, self.split_.val)]
        xv, mv = _pad([self.input_scaler_.transform(a) for a in x_val], self.warmup)
        yv, _ = _pad(
            [self.output_scaler_.transform(a) for a in dataset.arrays(outputs, self.split_.val)],
            self.warmup,
        )

        with _Deterministic(self.seed, r["n_threads"]):
            self._train(xt, yt, mt, xv, yv, mv, r, callback)
        return self

    def _train(self, xt, yt, mt, xv, yv, mv, r: dict[str, Any], callback) -> None:
        net = SurrogateNet(self.arch_)
        opt = torch.optim.Adam(
            net.parameters(), lr=r["learning_rate"], weight_decay=self.weight_decay
        )
        sched = torch.optim.lr_scheduler.ReduceLROnPlateau(
            opt, factor=self.lr_factor, patience=self.lr_patience, min_lr=self.min_lr
        )
        rng = np.random.default_rng(self.seed)
        n_runs, t_max = xt.shape[0], xt.shape[1]
        best_state = copy.deepcopy(net.state_dict())
        best, since_best, it = math.inf, 0, 0
        running, n_running = 0.0, 0
        history: list[dict[str, float]] = []
        start = time.perf_counter()
        stopped = "max_iter"
        val_loss = math.nan
        while it < self.max_iter and stopped == "max_iter":
            order = rng.permutation(n_runs)
            for b in range(0, n_runs, self.batch_size):
                idx = torch.from_numpy(order[b : b + self.batch_size])
                xb, yb, mb = xt[idx], yt[idx], mt[idx]
                state = None
                net.train()
                for k in range(0, t_max, self.chunk_length):
                    sl = slice(k, k + self.chunk_length)
                    if float(mb[:, sl].sum()) == 0.0:
                        break
                    pred, state = net(xb[:, sl], state)
                    loss = _masked_mse(pred, yb[:, sl], mb[:, sl])
                    opt.zero_grad(set_to_none=True)
                    loss.backward()
                    nn.utils.clip_grad_norm_(net.parameters(), self.grad_clip)
                    opt.step()
                    state = tuple(s.detach() for s in state)
                    it += 1
                    running += loss.item()
                    n_running += 1
                    evaluated = it % r["eval_every"] == 0 or it == self.max_iter
                    elapsed = time.perf_counter() - start
                    if evaluated:
                        val_loss = self._loss(net, xv, yv, mv)
                        net.train()
                        sched.step(val_loss)
                        history.append(
                            {
                                "iteration": it,
                                "train_loss": running / n_running,
                                "val_loss": val_loss,
                                "learning_rate": opt.param_groups[0]["lr"],
                                "elapsed": elapsed,
                            }
                        )
                        running, n_running = 0.0, 0
                        if val_loss < best:
                            best, since_best = val_loss, 0
                            best_state = copy.deepcopy(net.state_dict())
                        else:
                            since_best += 1
                    if callback is not None:
                        callback(
                            TrainProgress(
                                it,
                                self.max_iter,
                                loss.item(),
                                val_loss,
                                best,
                                opt.param_groups[0]["lr"],
                                elapsed,
                                evaluated,
                            )
                        )
                    if since_best >= self.patience:
                        stopped = "early_stopping"
                    elif self.max_time is not None and elapsed >= self.max_time:
                        stopped = "max_time"
                    if stopped != "max_iter" or it >= self.max_iter:
                        break
                if stopped != "max_iter" or it >= self.max_iter:
                    break
        # the last stretch since a validation pass still counts
        if not history or history[-1]["iteration"] != it:
            val_loss = self._loss(net, xv, yv, mv)
            history.append(
                {
                    "iteration": it,
                    "train_loss": running / max(n_running, 1),
                    "val_loss": val_loss,
                    "learning_rate": opt.param_groups[0]["lr"],
                    "elapsed": time.perf_counter() - start,
                }
            )
            if val_loss < best:
                best, best_state = val_loss, copy.deepcopy(net.state_dict())
        net.load_state_dict(best_state)
        net.eval()
        self.net_ = net
        self.history_ = history
        self.n_iter_ = it
        self.best_val_loss_ = float(best)
        self.train_time_ = time.perf_counter() - start
        self.stopped_ = stopped

    @staticmethod
    @torch.no_grad()
    def _loss(net: SurrogateNet, x: torch.Tensor, y: torch.Tensor, m: torch.Tensor) -> float:
        net.eval()
        total, count = 0.0, 0.0
        for b in range(0, x.shape[0], 64):
            pred, _ = net(x[b : b + 64])
            w = float(m[b : b + 64].sum())
            total += float(_masked_mse(pred, y[b : b + 64], m[b : b + 64])) * w
            count += w
        return total / max(count, 1.0)

    def usable_runs(self, dataset: Dataset) -> Dataset:
        """``dataset`` as this estimator trains and scores on it (see ``impacts``)."""
        if self.impacts not in IMPACTS:
            raise ValueError(
                f"impacts: unknown value {self.impacts!r}; choose one of {', '.join(IMPACTS)}"
            )
        return before_impact(dataset) if self.impacts == "cut" else dataset

    def _sway(self, dataset: Dataset) -> PortalSway | None:
        """The portal's modes when the sway inputs are on for this fit, else None."""
        if self.sway_inputs not in SWAY_INPUTS:
            raise ValueError(
                f"sway_inputs: unknown value {self.sway_inputs!r}; choose one of "
                f"{', '.join(SWAY_INPUTS)}"
            )
        if self.sway_inputs == "off":
            return None
        sway = PortalSway.from_manifest(dataset.manifest)
        missing = missing_channels(self.features_)
        if self.sway_inputs == "on":
            if sway is None:
                raise DatasetError(f"sway_inputs: dataset {dataset.path}'s crane has no portal")
            if missing:
                raise ValueError(f"sway_inputs: the features lack {', '.join(missing)}")
            return sway
        corners = any(name in CORNER_OUTPUTS for name in self.outputs_)
        return sway if corners and not missing else None

    def encode_run(self, x: np.ndarray) -> np.ndarray:
        """One run's raw channels ``(T, len(features_))`` -> its network inputs, unscaled
        (angles as cosine and sine, then the sway columns from rest at the first sample)."""
        out = encode(x, self.features_)
        if getattr(self, "sway_", None) is None:
            return out
        return np.concatenate([out, self.sway_filter().run(x)], axis=-1)

    def sway_filter(self) -> SwayFilter | None:
        """A fresh streaming filter of this model's sway columns (None without them)."""
        sway = getattr(self, "sway_", None)
        return None if sway is None else SwayFilter(sway, self.features_, self.sample_rate_)

    # ----------------------------------------------------------------------------- predicting
    def _check_fitted(self) -> None:
        if not hasattr(self, "net_"):
            raise RuntimeError("this SurrogateRegressor is not fitted yet; call fit() or load()")

    def _scaled_inputs(self, runs: list[np.ndarray]) -> list[np.ndarray]:
        return [self.input_scaler_.transform(self.encode_run(a)) for a in runs]

    def predict(self, runs: list[np.ndarray], batch_size: int = 32) -> list[np.ndarray]:
        """Outputs ``(T_r, len(outputs_))`` [SI] of each run from its raw inputs
        ``(T_r, len(features_))``, every run from a zero state after the warm-up (what the
        streaming step does)."""
        self._check_fitted()
        xs = self._scaled_inputs(runs)
        out: list[np.ndarray] = []
        with _Deterministic(self.seed, self._resolved()["n_threads"]), torch.no_grad():
            self.net_.eval()
            for b in range(0, len(xs), batch_size):
                block = xs[b : b + batch_size]
                x, _ = _pad(block, self.warmup)
                y, _ = self.net_(x)
                w = self.warmup
                for i, a in enumerate(block):
                    out.append(
                        self.output_scaler_.inverse_transform(y[i, w : w + a.shape[0]].numpy())
                    )
        return out

    def sample(
        self, runs: list[np.ndarray], n_samples: int = 30, seed: int = 0, batch_size: int = 16
    ) -> list[np.ndarray]:
        """Monte-Carlo dropout draws ``(n_samples, T_r, len(outputs_))`` [SI] of each run."""
        self._check_fitted()
        xs = self._scaled_inputs(runs)
        out: list[np.ndarray] = []
        with _Deterministic(seed, self._resolved()["n_threads"]):
            for b in range(0, len(xs), batch_size):
                block = xs[b : b + batch_size]
                x, _ = _pad(block, self.warmup)
                draws = self.net_.sample(x, n_samples).numpy()
                w = self.warmup
                for i, a in enumerate(block):
                    d = draws[:, i, w : w + a.shape[0]]
                    out.append(self.output_scaler_.inverse_transform(d))
        return out

    def predict_interval(
        self, runs: list[np.ndarray], n_samples: int = 30, level: float = 0.95, seed: int = 0
    ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Per run ``(mean, lower, upper)`` of the MC-dropout band: mean +- z std of the draws."""
        z = _normal_quantile(0.5 + level / 2.0)
        res = []
        for d in self.sample(runs, n_samples, seed):
            mu, sd = d.mean(axis=0), d.std(axis=0)
            res.append((mu, mu - z * sd, mu + z * sd))
        return res


def _normal_quantile(p: float) -> float:
    """Standard normal quantile (bisection on erf; no scipy in this room)."""
    lo, hi = -10.0, 10.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if 0.5 * (1.0 + math.erf(mid / math.sqrt(2.0))) < p:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)
