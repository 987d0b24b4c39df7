"""Retraining the surrogate on what the crane measured, away from the real-time loop.

:func:`physics_targets` turns recorded moves into training targets through the physics: the
wheel loads the gap sensors imply (``N = -k * gap``), smoothed without phase lag around the
running model's own prediction (the model keeps the fast dynamics the 0.5 mm gap noise hides,
the measurements fix the offset) and projected onto the trolley's vertical force balance.
:func:`fine_tune` warm-starts from the running model's weights and trains with Adam (L2 as
weight decay), dropout active, and a penalty on negative loads and on a broken force balance,
over the recent moves plus the historical training runs weighted down. It validates old and new
model on the most recent held-out moves. :class:`Retrainer` runs it in a spawned, low-priority
process (or a thread, or inline for tests) so the loop is never blocked.

Outputs nothing on the trolley measures (a model's portal corner loads) are recorded as NaN:
their targets are the running model's own predictions, so that a retraining on the trolley's
data leaves them where they were (exactly in the closed-form offset step, anchored by the fit
in the Adam steps); a target that is NaN (the instants a move starts, before the model runs)
counts for nothing. SI units: N, m, kg, s.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import copy
import logging
import math
import multiprocessing
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from cranesense.fusion.verify import project_on_balance
from cranesense.surrogate import IMPACT_CHANNELS, SurrogateRegressor, read_dataset

log = logging.getLogger(__name__)


@dataclass
class MoveRecord:
    """One recorded move, per model step: the model's inputs and what the physics says.

    Attributes
    ----------
    features
        ``(T, n_features)`` the surrogate's raw inputs (filtered).
    measured
        ``(T, n_outputs)`` measurement-derived outputs, in the model's output order: loads
        ``-k gap`` from the raw gap readings (NaN where no reading arrived), filtered lateral
        offset, lift from the filtered gaps; NaN for outputs nothing measures (corner loads).
    demand
        ``(T,)`` the total vertical wheel load the force balance demands [N].
    predicted
        ``(T, n_outputs)`` the running model's outputs (NaN where it did not run).
    """

    features: np.ndarray
    measured: np.ndarray
    demand: np.ndarray
    predicted: np.ndarray


@dataclass
class RetrainJob:
    """Everything a retraining needs (picklable: it crosses into the worker process)."""

    model: SurrogateRegressor
    moves: list[MoveRecord]
    nominal: np.ndarray
    history_x: list[np.ndarray] = field(default_factory=list)
    history_y: list[np.ndarray] = field(default_factory=list)
    history_weight: float = 0.3
    iterations: int = 40
    learning_rate: float = 1e-3
    weight_decay: float = 1e-5
    penalty: float = 1.0
    smooth: int = 100
    val_fraction: float = 0.25
    max_time: float = 120.0
    seed: int = 0


@dataclass
class RetrainResult:
    """A finished retraining: the candidate and how both models did on held-out recent moves."""

    model: SurrogateRegressor
    old_error: float
    new_error: float
    bias: np.ndarray
    iterations: int
    seconds: float
    n_train: int
    n_val: int

    @property
    def better(self) -> bool:
        """The candidate is finite and beats the running model on validation."""
        return bool(math.isfinite(self.new_error) and self.new_error < self.old_error)


def _smooth(x: np.ndarray, width: int) -> np.ndarray:
    """Centred moving average along axis 0, ignoring NaN (zero phase; edges use what exists)."""
    ok = np.isfinite(x)
    v = np.where(ok, x, 0.0)
    c = np.cumsum(np.vstack([np.zeros((1, *x.shape[1:])), v]), axis=0)
    n = np.cumsum(np.vstack([np.zeros((1, *x.shape[1:])), ok.astype(float)]), axis=0)
    t = x.shape[0]
    lo = np.clip(np.arange(t) - width // 2, 0, t)
    hi = np.clip(np.arange(t) + width // 2 + 1, 0, t)
    cnt = n[hi] - n[lo]
    return np.where(cnt > 0, (c[hi] - c[lo]) / np.maximum(cnt, 1.0), 0.0)


def _column_mean(a: np.ndarray) -> np.ndarray:
    """Per column the mean of the finite entries (0 where there is none)."""
    ok = np.isfinite(a)
    if ok.all():
        return np.mean(a, axis=0)
    n = ok.sum(axis=0)
    return np.where(n > 0, np.where(ok, a, 0.0).sum(axis=0) / np.maximum(n, 1), 0.0)


def physics_targets(move: MoveRecord, smooth: int = 100) -> np.ndarray:
    """Targets ``(T, n_outputs)``: the model's prediction plus the smoothed measured residual,
    wheel loads projected onto the force balance and clipped at zero. An output never measured
    (all NaN: corner loads) gets the prediction itself."""
    res = move.measured - move.predicted
    y = move.predicted + _smooth(res, smooth)
    y[:, :4] = [project_on_balance(n, d) for n, d in zip(y[:, :4], move.demand, strict=True)]
    return y


def _wheel_error(pred: list[np.ndarray], target: list[np.ndarray], nominal: np.ndarray) -> float:
    err = [np.abs(p[:, :4] - t[:, :4]) / nominal for p, t in zip(pred, target, strict=True)]
    return float(np.mean(np.concatenate(err)))


def fine_tune(job: RetrainJob) -> RetrainResult:
    """Warm-started retraining of ``job.model`` (see the module notes); never changes it."""
    import torch

    from cranesense.surrogate.export import export_onnx

    start = time.perf_counter()
    targets = [physics_targets(m, job.smooth) for m in job.moves]
    n_val = max(1, round(job.val_fraction * len(job.moves)))
    if len(job.moves) - n_val < 1:
        raise ValueError(f"need at least 2 recorded moves to retrain, got {len(job.moves)}")
    train_idx = range(len(job.moves) - n_val)
    val_idx = range(len(job.moves) - n_val, len(job.moves))
    model = copy.deepcopy(job.model)
    if hasattr(model, "onnx_bytes_"):
        del model.onnx_bytes_  # the weights change: the stored step model no longer matches
    xs = [model.input_scaler_.transform(model.encode_run(job.moves[i].features)) for i in train_idx]
    ys = [model.output_scaler_.transform(targets[i]) for i in train_idx]
    dem = [job.moves[i].demand for i in train_idx]
    w = [1.0] * len(xs)
    if job.history_x and job.history_weight > 0:
        # history re-anchored on the measured offset, so it keeps the input coverage without
        # pulling the model back to the ideal crane
        shift = _column_mean(
            np.concatenate([targets[i] - job.moves[i].predicted for i in train_idx])
        )
        for hx, hy in zip(job.history_x, job.history_y, strict=True):
            xs.append(model.input_scaler_.transform(model.encode_run(hx)))
            ys.append(model.output_scaler_.transform(hy + shift))
            dem.append(np.full(hx.shape[0], np.nan))
            w.append(job.history_weight)
    warm = int(model.warmup)
    t_max = max(a.shape[0] for a in xs)
    n, k_in, k_out = len(xs), xs[0].shape[1], ys[0].shape[1]
    x = np.zeros((n, warm + t_max, k_in), np.float32)
    y = np.zeros((n, warm + t_max, k_out), np.float32)
    mask = np.zeros((n, warm + t_max), np.float32)
    d = np.full((n, warm + t_max), np.nan, np.float32)
    for i, (a, b, c) in enumerate(zip(xs, ys, dem, strict=True)):
        x[i, :warm], x[i, warm : warm + a.shape[0]] = a[0], a
        y[i, warm : warm + b.shape[0]] = b
        mask[i, warm : warm + a.shape[0]] = w[i]
        d[i, warm : warm + c.shape[0]] = c
    # a NaN target (no model output, no measurement) is left out of the fit
    y_ok = torch.from_numpy(np.isfinite(y).astype(np.float32))
    y = np.nan_to_num(y)
    x_t, y_t, m_t = torch.from_numpy(x), torch.from_numpy(y), torch.from_numpy(mask)
    d_t = torch.from_numpy(np.nan_to_num(d))
    has_d = torch.from_numpy(np.isfinite(d).astype(np.float32))
    y_scale = torch.tensor(model.output_scaler_.scale_[:4], dtype=torch.float32)
    y_off = torch.tensor(model.output_scaler_.offset_[:4], dtype=torch.float32)
    nom = torch.tensor(job.nominal, dtype=torch.float32)

    torch.manual_seed(job.seed)
    net = model.net_
    # the offset a fault adds is a constant in the output layer: set it from the mean scaled
    # residual in closed form, and leave Adam the input-dependent rest (at its small learning
    # rate it would need thousands of steps to move the head's bias that far)
    with torch.no_grad():
        res = _column_mean(
            np.concatenate(
                [
                    model.output_scaler_.transform(targets[i])
                    - model.output_scaler_.transform(job.moves[i].predicted)
                    for i in train_idx
                ]
            )
        )
        net.head.bias += torch.tensor(res, dtype=net.head.bias.dtype)
    shifted = copy.deepcopy(model)
    net.train()  # dropout on
    opt = torch.optim.Adam(net.parameters(), lr=job.learning_rate, weight_decay=job.weight_decay)
    rng = np.random.default_rng(job.seed)
    it = 0
    while it < job.iterations:
        it += 1
        idx = torch.from_numpy(rng.choice(n, size=min(8, n), replace=False))
        pred, _ = net(x_t[idx])
        mb = m_t[idx]
        fit = (((pred - y_t[idx]) ** 2 * y_ok[idx]).mean(-1) * mb).sum() / mb.sum().clamp_min(1.0)
        loads = pred[..., :4] / y_scale + y_off
        live = (mb > 0).float()
        neg = ((torch.relu(-loads) / nom) ** 2).mean(-1)
        hd = has_d[idx] * live
        bal = ((loads.sum(-1) - d_t[idx]) / nom.sum()) ** 2
        pen = (neg * live).sum() / live.sum().clamp_min(1.0) + (
            bal * hd
        ).sum() / hd.sum().clamp_min(1.0)
        loss = fit + job.penalty * pen
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        opt.step()
        if time.perf_counter() - start > job.max_time:
            break
    net.eval()
    val_x = [job.moves[i].features for i in val_idx]
    val_y = [targets[i] for i in val_idx]
    old_err = _wheel_error(job.model.predict(val_x), val_y, job.nominal)
    new_pred = model.predict(val_x)
    new_err = _wheel_error(new_pred, val_y, job.nominal)
    # Adam may not beat its own starting point in a short run: keep whichever validates better
    shift_pred = shifted.predict(val_x)
    shift_err = _wheel_error(shift_pred, val_y, job.nominal)
    if not new_err <= shift_err:
        model, new_pred, new_err, it = shifted, shift_pred, shift_err, 0
    bias = _column_mean(np.concatenate([t - p for t, p in zip(val_y, new_pred, strict=True)]))
    if math.isfinite(new_err):
        model.onnx_bytes_ = export_onnx(model.net_)
    return RetrainResult(
        model=model,
        old_error=old_err,
        new_error=new_err,
        bias=bias,
        iterations=it,
        seconds=time.perf_counter() - start,
        n_train=len(train_idx),
        n_val=n_val,
    )


HISTORY_RUNS = 24
"""Historical training runs mixed into a retraining."""


def load_history(
    model: SurrogateRegressor, folder: str | os.PathLike[str], runs: int = HISTORY_RUNS
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per-run ``(inputs, outputs)`` of the historical training set, for :class:`RetrainJob`.

    From the model's own training split when ``folder`` is the dataset it was trained on,
    else from the first runs of ``folder``. Raises
    :class:`~cranesense.surrogate.DatasetError` for a folder that is not a usable dataset.
    """
    # cut where the model was cut: its training runs end before a buffer impact
    ds = model.usable_runs(
        read_dataset(folder, (*model.features_, *model.outputs_), optional=IMPACT_CHANNELS)
    )
    same = ds.fingerprint == model.dataset_fingerprint_
    chosen = (model.split_.train[np.isin(model.split_.train, ds.runs)] if same else ds.runs)[:runs]
    return ds.arrays(model.features_, chosen), ds.arrays(model.outputs_, chosen)


def background_niceness() -> int:
    """The niceness of a retraining worker: ten above this process's (at most 19; 10 where
    the system has no niceness to read)."""
    if not hasattr(os, "getpriority"):
        return 10
    return min(19, os.getpriority(os.PRIO_PROCESS, 0) + 10)


def to_background(pid: int = 0, niceness: int | None = None) -> None:
    """Put process ``pid`` (0: this one) on the CPU time the verdict path leaves over.

    Linux's SCHED_IDLE class (no privilege needed) runs it only when no normal task wants the
    core and gives the core back at once when one wakes; a niced task still takes its share
    and delays a waking service by a scheduler slice. Elsewhere: ``niceness`` (default
    :func:`background_niceness`). It is also kept to the last of its cores: free to move, it
    ran on whichever core the service had just left between two batches, and the service came
    back to caches the training had filled (its p99 up 29-40% while a retraining ran, against
    -15% to +23% pinned, on two cores: docs/fusion.md). Idempotent; what the system refuses is
    left as it was.
    """
    target = background_niceness() if niceness is None else niceness
    if hasattr(os, "setpriority"):
        with contextlib.suppress(OSError):  # pragma: no cover - not permitted on some systems
            os.setpriority(os.PRIO_PROCESS, pid, target)
    if hasattr(os, "SCHED_IDLE"):
        with contextlib.suppress(OSError):  # pragma: no cover - refused by a container's policy
            os.sched_setscheduler(pid, os.SCHED_IDLE, os.sched_param(0))
    if hasattr(os, "sched_setaffinity"):
        cores = os.sched_getaffinity(pid)
        if len(cores) > 1:
            with contextlib.suppress(OSError):
                os.sched_setaffinity(pid, {max(cores)})


def _low_priority_worker(niceness: int) -> None:
    """A retraining worker's initializer: in the background (:func:`to_background`, which its
    parent has already done as it spawned, so that the interpreter's start-up and imports ran
    there too), one torch thread."""
    to_background(0, niceness)
    import torch

    torch.set_num_threads(1)


def _background_pool() -> tuple[cf.ProcessPoolExecutor, cf.Future]:
    """A one-process pool whose worker is put in the background from its first instruction,
    and the future of its first no-op: done once the worker has started."""
    niceness = background_niceness()
    pool = cf.ProcessPoolExecutor(
        1,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_low_priority_worker,
        initargs=(niceness,),
    )
    ready = pool.submit(_worker_ready)  # spawns now: its start-up (about 2 s of imports) ahead
    # the initializer runs only after the spawned interpreter has imported what unpickling it
    # needs (torch among it): lowered from here, those seconds do not compete with the service
    for pid in list(getattr(pool, "_processes", None) or {}):
        to_background(pid, niceness)
    return pool, ready


Trainer = Callable[[RetrainJob], RetrainResult]


class Retrainer:
    """Runs one retraining at a time in the background.

    Parameters
    ----------
    mode
        ``"process"`` (spawned, niced, one torch thread: the loop keeps its CPU and its GIL),
        ``"thread"``, or ``"inline"`` (runs at submit: tests).
    trainer
        The function to run (default :func:`fine_tune`; a module-level function for
        ``"process"``).
    """

    def __init__(self, mode: str = "process", trainer: Trainer = fine_tune) -> None:
        if mode not in ("process", "thread", "inline"):
            raise ValueError(f"unknown retraining mode {mode!r}")
        self.mode = mode
        self.trainer = trainer
        self._pool: cf.Executor | None = None
        self._future: cf.Future | None = None

    @property
    def running(self) -> bool:
        return self._future is not None and not self._future.done()

    @property
    def busy(self) -> bool:
        """A job is running or its result is not collected yet."""
        return self._future is not None

    def submit(self, job: RetrainJob) -> None:
        if self._future is not None:
            raise RuntimeError("a retraining is already running")
        if self.mode == "inline":
            fut: cf.Future = cf.Future()
            try:
                fut.set_result(self.trainer(job))
            except Exception as exc:
                fut.set_exception(exc)
            self._future = fut
            return
        if self._pool is None:
            if self.mode == "process":
                self._pool = _background_pool()[0]
            else:
                self._pool = cf.ThreadPoolExecutor(1, thread_name_prefix="retrain")
        self._future = self._pool.submit(self.trainer, job)

    def poll(self) -> RetrainResult | BaseException | None:
        """The finished job's result or exception (once), or None while running or idle."""
        fut = self._future
        if fut is None or not fut.done():
            return None
        self._future = None
        exc = fut.exception()
        return exc if exc is not None else fut.result()

    def wait(self, timeout: float | None = None) -> None:
        """Block until the running job ends (evaluation and tests only)."""
        if self._future is not None:
            cf.wait([self._future], timeout=timeout)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None


def _worker_ready() -> bool:
    """A no-op the worker runs first: its start-up (spawn, imports) happens before any drift."""
    return True


class WorkerDied(RuntimeError):
    """The retraining worker process ended during a job (killed, out of memory)."""


class RetrainQueue:
    """One background retraining worker shared by many cranes, fed a queue of requests.

    At most one request per crane waits: a newer one from the same crane replaces it in its
    place (the newest data wins). Requests run one at a time, oldest crane first; results are
    collected with :meth:`poll`, which never blocks. A worker process that dies is replaced
    (the crane whose job it was gets a :class:`WorkerDied`), without the caller waiting.

    Parameters
    ----------
    mode
        ``"process"`` (spawned, niced, one torch thread), ``"thread"``, or ``"inline"`` (runs
        at submit: tests).
    trainer
        The function to run (a module-level function for ``"process"``).
    """

    def __init__(self, mode: str = "process", trainer: Trainer = fine_tune) -> None:
        if mode not in ("process", "thread", "inline"):
            raise ValueError(f"unknown retraining mode {mode!r}")
        self.mode = mode
        self.trainer = trainer
        self._cond = threading.Condition()
        self._pending: dict[int, RetrainJob] = {}
        self._done: list[tuple[int, RetrainResult | BaseException]] = []
        self._running: int | None = None
        self._pool: cf.Executor | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._closed = False
        self.restarts = 0
        """How many times a dead worker was replaced."""
        self.jobs_run = 0

    # -- the worker -----------------------------------------------------------------------
    def _new_pool(self) -> cf.Executor:
        if self.mode == "process":
            pool, ready = _background_pool()
            ready.add_done_callback(lambda _: self._ready.set())
            return pool
        self._ready.set()
        return cf.ThreadPoolExecutor(1, thread_name_prefix="retrain")

    def start(self) -> None:
        """Start the worker (and its dispatcher thread) now; idempotent."""
        if self.mode == "inline":  # jobs run at submit: nothing to start
            self._ready.set()
            return
        if self._thread is not None:
            return
        self._thread = threading.Thread(target=self._serve, name="retrain-queue", daemon=True)
        self._thread.start()

    def wait_ready(self, timeout: float | None = None) -> bool:
        """Block until the worker has started (spawned, its imports done) or failed to, at
        most ``timeout`` seconds; whether it got that far. Starts it if need be."""
        self.start()
        return self._ready.wait(timeout)

    def _serve(self) -> None:
        pool: cf.Executor | None = None
        while True:
            with self._cond:
                while pool is not None and not self._pending and not self._closed:
                    self._cond.wait()
                if self._closed:
                    break
            if pool is None:
                try:
                    pool = self._pool = self._new_pool()
                except Exception as exc:  # cannot start a worker: each request is told
                    log.warning("retraining worker did not start: %s", exc)
                    self._ready.set()  # nobody waits for a start that failed
                    self._fail_pending(exc)
                    time.sleep(1.0)
                    continue
            with self._cond:
                if not self._pending:
                    continue
                key = next(iter(self._pending))
                job = self._pending.pop(key)
                self._running = key
            try:
                out: RetrainResult | BaseException = pool.submit(self.trainer, job).result()
            except cf.BrokenExecutor as exc:
                out = WorkerDied(f"the retraining worker died ({exc}); restarted")
                pool.shutdown(wait=False, cancel_futures=True)
                pool = None  # a new one at the top of the loop
                if not self._closed:
                    self.restarts += 1
            except BaseException as exc:  # the trainer's own failure goes to its crane
                out = exc
            with self._cond:
                self._running = None
                self.jobs_run += 1
                self._done.append((key, out))
                self._cond.notify_all()
        if pool is not None:
            pool.shutdown(wait=False, cancel_futures=True)

    def _fail_pending(self, exc: BaseException) -> None:
        with self._cond:
            failed, self._pending = self._pending, {}
            self._done.extend((key, exc) for key in failed)
            self._cond.notify_all()

    # -- the queue ------------------------------------------------------------------------
    def submit(self, key: int, job: RetrainJob) -> bool:
        """Queue crane ``key``'s job; True if it replaced one of that crane's still waiting."""
        if self.mode == "inline":
            try:
                out: RetrainResult | BaseException = self.trainer(job)
            except Exception as exc:
                out = exc
            self.jobs_run += 1
            self._done.append((key, out))
            return False
        self.start()
        with self._cond:
            if self._closed:
                raise RuntimeError("the retraining queue is closed")
            replaced = key in self._pending
            self._pending[key] = job
            self._cond.notify_all()
        return replaced

    def waiting(self, key: int) -> bool:
        """Crane ``key`` has a request that has not started yet."""
        with self._cond:
            return key in self._pending

    def poll(self) -> list[tuple[int, RetrainResult | BaseException]]:
        """The finished jobs since the last call, as ``(key, result or exception)``."""
        if not self._done:
            return []
        with self._cond:
            out, self._done = self._done, []
        return out

    def wait(self, timeout: float | None = None) -> None:
        """Block until nothing waits or runs (evaluation and tests only)."""
        with self._cond:
            self._cond.wait_for(lambda: not self._pending and self._running is None, timeout)

    def close(self) -> None:
        """Drop what waits and end the worker, a running job included."""
        with self._cond:
            self._closed = True
            self._pending.clear()
            self._cond.notify_all()
        pool = self._pool
        if pool is not None:
            # a job may run for minutes: end its process rather than wait for it at exit
            procs = getattr(pool, "_processes", None) or {}
            for proc in list(procs.values()):
                proc.terminate()
            pool.shutdown(wait=False, cancel_futures=True)
