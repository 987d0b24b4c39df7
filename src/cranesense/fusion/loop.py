"""The closed loop of paper section 2.4: ``Fusion.update(sample) -> estimate``.

Each model step: the sensors' readings go through the per-channel Kalman filters
(:mod:`~cranesense.fusion.preprocess`), the surrogate steps on the filtered inputs, and the
outputs are corrected by the physics. Each cycle (1 s) the two-channel verification
(:mod:`~cranesense.fusion.verify`) folds the residuals into the window error; three cycles over
epsilon set :attr:`Fusion.drift_detected`, and once enough moves are recorded a background
retraining starts (:mod:`~cranesense.fusion.retrain`). A candidate that beats the running model
on held-out recent moves replaces it at the start of the next move (the crane at rest, where a
fresh recurrent state is exact); otherwise the old one stays and the event is logged.

The physics correction, always on: per wheel a random-walk Kalman bias ``b_i`` on the residual
``-k gap_i - N_i`` (raw gap readings, so the 0.5 mm sensor noise averages over the bias time
constant: 30 s, 3 s while drift is detected), the corrected loads ``N_i + b_i`` projected onto
the vertical force balance with the load pin's rope tension; ``k`` is re-estimated from that
balance (the gap sum against the total load) while every wheel is on its rail. SI units.

A surrogate that also has the portal's corner loads (:data:`~cranesense.surrogate.CORNER_OUTPUTS`,
after the six trolley outputs) runs unchanged: nothing the loop measures checks or corrects
them, so they ride along as the surrogate estimates them (:attr:`Estimate.corner_loads`; NaN
while the model waits at the start of a move), and a retraining keeps them where the running
model has them (:func:`~cranesense.fusion.retrain.physics_targets`).
"""

from __future__ import annotations

import logging
import math
import threading
from dataclasses import dataclass, field

import numpy as np

from cranesense.fusion.kalman import ScalarKalman, process_noise_for
from cranesense.fusion.plant import Sample, sensor
from cranesense.fusion.preprocess import Preprocessor
from cranesense.fusion.retrain import MoveRecord, Retrainer, RetrainJob, RetrainResult, Trainer
from cranesense.fusion.retrain import fine_tune as _fine_tune
from cranesense.fusion.verify import ConsecutiveRule, WindowError, force_balance, project_on_balance
from cranesense.physics.simulation import nominal_wheel_loads_for
from cranesense.physics.trolley import wheel_offsets
from cranesense.spec import WHEELS, CraneSpec
from cranesense.surrogate import OUTPUTS, Stepper, SurrogateRegressor

log = logging.getLogger(__name__)

GAPS = tuple(f"rail_gap_{w}" for w in WHEELS)
CHECKS = (*(f"wheel_{w}" for w in WHEELS), "lateral_offset", "force_balance")
"""The verification's channels: four wheel heights, the lateral offset, the force balance."""


@dataclass(frozen=True)
class FusionConfig:
    """Tuning of the loop (times in seconds of plant time)."""

    epsilon: float = 0.08
    window: int = 30
    decay: float = 0.9
    consecutive: int = 3
    cycle: float = 1.0
    collect: float = 60.0
    buffer: float = 600.0
    bias_tau: float = 30.0
    bias_tau_drift: float = 3.0
    stiffness_tau: float = 30.0
    retry_after: float = 60.0
    retrain_mode: str = "process"
    iterations: int = 40
    history_weight: float = 0.3
    retrain_time: float = 120.0


@dataclass(frozen=True)
class Estimate:
    """The loop's answer for one step.

    Attributes
    ----------
    wheel_loads
        Fused wheel loads FL, FR, RL, RR [N].
    lateral_offset, vertical_lift
        Fused [m].
    surrogate
        The running surrogate's raw outputs, in its order: the six of
        :data:`~cranesense.surrogate.OUTPUTS`, then any corner loads.
    physics
        Wheel loads ``-k gap`` from the filtered gap sensors [N].
    window_error
        The verification's current window error (fraction).
    degraded
        A sensor is dead, stuck or spiking: the estimate leans on the model for it.
    flags
        Which, as ``"<channel>: <state>"``.
    """

    time: float
    wheel_loads: np.ndarray
    lateral_offset: float
    vertical_lift: float
    surrogate: np.ndarray
    physics: np.ndarray
    window_error: float
    degraded: bool
    flags: tuple[str, ...]
    model_version: int

    @property
    def corner_loads(self) -> np.ndarray:
        """The surrogate's corner loads A1, A2, B1, B2 [N], uncorrected (empty for a model
        without them; NaN while the model waits at the start of a move)."""
        return self.surrogate[len(OUTPUTS) :]


@dataclass(frozen=True)
class Event:
    """Something the loop did: ``drift``, ``retrain_started``, ``retrain_failed``,
    ``rejected``, ``accepted`` or ``swapped``."""

    time: float
    kind: str
    message: str


@dataclass
class _Move:
    features: list[np.ndarray] = field(default_factory=list)
    measured: list[np.ndarray] = field(default_factory=list)
    demand: list[float] = field(default_factory=list)
    predicted: list[np.ndarray] = field(default_factory=list)
    start: float = 0.0

    def record(self) -> MoveRecord:
        return MoveRecord(
            np.array(self.features),
            np.array(self.measured),
            np.array(self.demand),
            np.array(self.predicted),
        )


def _extra_outputs(model: SurrogateRegressor) -> int:
    """How many outputs the model has after the six trolley ones (its corner loads)."""
    names = tuple(model.outputs_)
    if names[: len(OUTPUTS)] != OUTPUTS:
        raise ValueError(
            f"model outputs {list(names)}: the fusion loop needs {list(OUTPUTS)} first"
        )
    return len(names) - len(OUTPUTS)


def _input_range(model: SurrogateRegressor) -> tuple[np.ndarray, np.ndarray]:
    """Per raw feature the range of the training inputs (angles: unbounded)."""
    enc = list(model.inputs_)
    lo = np.full(len(model.features_), -np.inf)
    hi = np.full(len(model.features_), np.inf)
    for i, name in enumerate(model.features_):
        if name in enc:
            j = enc.index(name)
            lo[i] = model.input_scaler_.data_min_[j]
            hi[i] = model.input_scaler_.data_max_[j]
    return lo, hi


class Fusion:
    """Data-model fusion for one crane.

    Parameters
    ----------
    model
        The fitted surrogate (trained on the ideal crane).
    crane
        The crane spec the model knows.
    config
        Tuning (:class:`FusionConfig`).
    history
        ``(inputs, outputs)``: per-run arrays of the historical training set, for retraining.
    trainer
        The retraining function (default :func:`~cranesense.fusion.retrain.fine_tune`).
    """

    def __init__(
        self,
        model: SurrogateRegressor,
        crane: CraneSpec,
        config: FusionConfig | None = None,
        history: tuple[list[np.ndarray], list[np.ndarray]] | None = None,
        trainer: Trainer = _fine_tune,
    ) -> None:
        self.config = cfg = config or FusionConfig()
        self.crane = crane
        self._model = model
        # built on first use: a caller that steps the model itself never needs one
        self._stepper: Stepper | None = None
        self._features = tuple(model.features_)
        # nothing measured stands for the corner loads: NaN where the model gives none
        self._no_extra = np.full(_extra_outputs(model), np.nan)
        self._rate = float(model.sample_rate_)
        self._x_lo, self._x_hi = _input_range(model)
        self.pre = Preprocessor(self._rate)
        self._history = history
        self._retrainer = Retrainer(cfg.retrain_mode, trainer)
        self._k0 = crane.wheels.stiffness
        self._k = self._k0
        self._mt_g = crane.trolley.mass * crane.environment.gravity
        self._clear = crane.wheels.flange_clearance
        tr = crane.trolley
        x, y = wheel_offsets(tr.wheelbase, tr.rail_gauge, tr.cm_offset_x, tr.cm_offset_y)
        self._plane = np.linalg.pinv(np.column_stack([np.ones(4), x, y]))[0]
        self._nominal_for: dict[float, np.ndarray] = {}
        dt_gap = 1.0 / sensor(GAPS[0]).rate
        self._r_load = (self._k0 * sensor(GAPS[0]).noise) ** 2
        self._r_lat = sensor("lateral_offset").noise ** 2
        self._q = {
            tau: (
                process_noise_for(min(dt_gap / tau, 0.5), self._r_load),
                process_noise_for(min(dt_gap / tau, 0.5), self._r_lat),
            )
            for tau in (cfg.bias_tau, cfg.bias_tau_drift)
        }
        q, ql = self._q[cfg.bias_tau]
        self._bias = [ScalarKalman(q, self._r_load, 0.0, self._r_load) for _ in WHEELS]
        self._bias_lat = ScalarKalman(ql, self._r_lat, 0.0, self._r_lat)
        self._window = WindowError(cfg.window, cfg.decay)
        self._rule = ConsecutiveRule(cfg.epsilon, cfg.consecutive)
        self._cycle_sum = np.zeros(len(CHECKS))
        self._cycle_n = np.zeros(len(CHECKS))
        self._cycle_end = -math.inf
        self._error = 0.0
        self._drift = False
        self._detected_at = math.nan
        self._collect_from = math.nan
        self._next_try = -math.inf
        self._version = 1
        self._candidate: tuple[Stepper, SurrogateRegressor, RetrainResult] | None = None
        self._building = False
        self._moves: list[tuple[float, MoveRecord]] = []
        self._move: _Move | None = None
        self._t = -math.inf
        self._x = np.zeros(len(self._features))
        self._waiting = True
        self._pending: tuple[Sample, tuple[str, ...], np.ndarray] | None = None
        self._young = max(cfg.window // 3, cfg.consecutive)
        self.events: list[Event] = []

    # ------------------------------------------------------------------ read-only state
    @property
    def drift_detected(self) -> bool:
        return self._drift

    @property
    def retraining(self) -> bool:
        """A retraining is running (or its candidate waits for the next move to swap in)."""
        return self._retrainer.busy or self._building or self._candidate is not None

    @property
    def model_version(self) -> int:
        """1 for the model it started with, +1 per accepted swap."""
        return self._version

    @property
    def model(self) -> SurrogateRegressor:
        return self._model

    @property
    def last_inputs(self) -> np.ndarray:
        """The surrogate's inputs of the latest step (filtered, SI)."""
        return self._x

    @property
    def window_error(self) -> float:
        return self._error

    @property
    def stiffness(self) -> float:
        """The wheel stiffness the loop currently believes [N/m]."""
        return self._k

    # ------------------------------------------------------------------ the loop
    def _nominal(self, mass: float) -> np.ndarray:
        key = round(mass, -1)
        if key not in self._nominal_for:
            loads = nominal_wheel_loads_for(self.crane, key)
            self._nominal_for[key] = np.array([loads[w] for w in WHEELS])
        return self._nominal_for[key]

    def _event(self, t: float, kind: str, message: str) -> None:
        self.events.append(Event(t, kind, message))
        log.info("%.2f s %s: %s", t, kind, message)

    def update(self, sample: Sample) -> Estimate:
        """One model step: filter, estimate, verify, manage retraining."""
        x, restart = self.prepare(sample)
        if self._stepper is None:
            self._stepper = Stepper(self._model)
        if restart:
            self._stepper.reset()
        return self.complete(None if x is None else self._stepper.update(x))

    def prepare(self, sample: Sample) -> tuple[np.ndarray | None, bool]:
        """First half of :meth:`update`: filter the readings, give the surrogate's inputs.

        Returns the inputs (filtered, SI; None while the model waits for every input of a new
        move) and whether the surrogate's recurrent state restarts from rest at this step. A
        caller that steps the surrogate itself (batched over cranes) then calls
        :meth:`complete` with its outputs for :attr:`model`.
        """
        t = sample.time
        self._t = t
        self.pre.step(sample)
        pre = self.pre
        if sample.new_move:
            self._new_move(t)
        flags = pre.flags()
        x = np.array(
            [sample.payload_mass if n == "payload_mass" else pre.value(n) for n in self._features]
        )
        # a channel the training runs held constant (the braked gantry's torque) has no span:
        # its sensor noise alone would be far outside what the network has seen
        x = np.clip(x, self._x_lo, self._x_hi)
        self._x = x
        nominal = self._nominal(sample.payload_mass)
        restart = False
        if self._waiting and all(
            pre.channels[n].started for n in self._features if n in pre.channels
        ):
            self._waiting = False
            restart = True
        self._pending = (sample, flags, nominal)
        # priming the recurrent state on stale inputs would bias the whole move: until every
        # input has been read in this move (at most 0.25 s) the model waits
        return (None if self._waiting else x), restart

    def complete(self, y: np.ndarray | None) -> Estimate:
        """Second half of :meth:`update`: correct, verify and manage retraining.

        ``y`` is the surrogate's outputs (the six trolley ones first) for the inputs
        :meth:`prepare` gave (None when it gave none).
        """
        if self._pending is None:
            raise RuntimeError("complete() without a prepare() before it")
        sample, flags, nominal = self._pending
        self._pending = None
        cfg = self.config
        t = sample.time
        pre = self.pre
        x = self._x
        waiting = y is None
        if waiting:
            y = np.array([*nominal, 0.0, 0.0, *self._no_extra])
        y = np.asarray(y, dtype=float)
        gaps_ok = np.array([pre.usable(g) for g in GAPS])
        g_f = np.array([pre.value(g) for g in GAPS])
        raw = np.array(
            [
                np.mean(pre.channels[g].accepted) if ok and pre.channels[g].accepted else np.nan
                for g, ok in zip(GAPS, gaps_ok, strict=True)
            ]
        )
        tension_ok = pre.usable("rope_tension")
        demand = (
            force_balance(
                self._mt_g, pre.value("rope_tension"), pre.value("theta"), pre.value("phi")
            )
            if tension_ok
            else math.nan
        )
        n_phys = np.maximum(0.0, -self._k * g_f)
        if gaps_ok.all() and tension_ok and np.all(n_phys > 0.1 * nominal):
            a = min(1.0 / (self._rate * cfg.stiffness_tau), 1.0)
            self._k += a * (demand / max(-g_f.sum(), 1e-9) - self._k)
        # a wheel off its rail reads a positive gap and carries nothing, not a negative load
        n_raw = np.where(np.isfinite(raw), np.maximum(0.0, -self._k * raw), np.nan)

        tau = cfg.bias_tau_drift if self._drift else cfg.bias_tau
        q, ql = self._q[tau]
        for i, b in enumerate(self._bias):
            b.q = q
            b.predict()
            if math.isfinite(n_raw[i]):
                b.update(n_raw[i] - y[i], gate=6.0)
        lat_ch = pre.channels["lateral_offset"]
        lat_raw = np.mean(lat_ch.accepted) if lat_ch.usable and lat_ch.accepted else math.nan
        self._bias_lat.q = ql
        self._bias_lat.predict()
        if math.isfinite(lat_raw):
            self._bias_lat.update(lat_raw - y[4], gate=6.0)
        loads = y[:4] + np.array([b.x for b in self._bias])
        if waiting:
            loads = n_phys.copy()  # the gap sensors carry the first instants of a move
        if math.isfinite(demand):
            loads = project_on_balance(loads, demand)
        else:
            loads = np.maximum(loads, 0.0)

        # verification residuals, signed, relative
        res = np.full(len(CHECKS), np.nan)
        res[:4] = (n_raw - y[:4]) / nominal
        res[4] = (lat_raw - y[4]) / self._clear
        if math.isfinite(demand):
            res[5] = (float(np.sum(y[:4])) - demand) / float(np.sum(nominal))
        ok = np.isfinite(res) & (not waiting)
        self._cycle_sum[ok] += res[ok]
        self._cycle_n[ok] += 1
        if t >= self._cycle_end:
            self._end_cycle(t)

        if self._move is not None:
            total = demand if math.isfinite(demand) else float(nominal.sum())
            lift_f = float(g_f @ self._plane) + total / (4.0 * self._k)
            measured = np.array([*n_raw, pre.value("lateral_offset"), lift_f, *self._no_extra])
            if flags:
                measured[:] = np.nan  # not a valid sample
            self._move.features.append(x)
            self._move.measured.append(measured)
            self._move.demand.append(demand if math.isfinite(demand) else float(nominal.sum()))
            self._move.predicted.append(y)
        self._manage_retraining(t)
        return Estimate(
            time=t,
            wheel_loads=loads,
            lateral_offset=float(y[4] + self._bias_lat.x),
            vertical_lift=float(y[5]),
            surrogate=y,
            physics=n_phys,
            window_error=self._error,
            degraded=bool(flags),
            flags=flags,
            model_version=self._version,
        )

    def _end_cycle(self, t: float) -> None:
        cfg = self.config
        if math.isfinite(self._cycle_end):
            mean = np.where(
                self._cycle_n > 0, self._cycle_sum / np.maximum(self._cycle_n, 1), np.nan
            )
            self._error = self._window.push(mean)
            self._young = max(self._young - 1, 0)
            # a young window has averaged too few cycles of sensor noise to be trusted
            fired = self._rule.push(self._error if self._young == 0 else 0.0)
            if fired and not self._drift:
                self._drift = True
                self._detected_at = t
                self._collect_from = t - cfg.consecutive * cfg.cycle
                self._next_try = t + cfg.collect
                self._event(
                    t,
                    "drift",
                    f"window error {self._error:.3f} > {cfg.epsilon} for {cfg.consecutive} cycles",
                )
        self._cycle_sum[:] = 0.0
        self._cycle_n[:] = 0.0
        self._cycle_end = t + cfg.cycle - 1e-9

    def _new_move(self, t: float) -> None:
        if self._move is not None and len(self._move.features) > 1:
            self._moves.append((self._move.start, self._move.record()))
            keep = t - self.config.buffer
            self._moves = [(s, m) for s, m in self._moves if s >= keep]
        self._move = _Move(start=t)
        if self._candidate is not None:
            stepper, model, result = self._candidate
            self._candidate = None
            self._stepper = stepper
            self._model = model
            self._version += 1
            for b, v in zip(self._bias, result.bias[:4], strict=True):
                b.x = float(v)
            self._bias_lat.x = float(result.bias[4])
            self._drift = False
            self._window.clear()
            self._rule.reset()
            self._young = max(self.config.window // 3, self.config.consecutive)
            self._event(t, "swapped", f"model version {self._version} in service")
        self._waiting = True

    def _manage_retraining(self, t: float) -> None:
        cfg = self.config
        out = self._retrainer.poll()
        if isinstance(out, BaseException):
            self._next_try = t + cfg.retry_after
            self._event(t, "retrain_failed", f"{type(out).__name__}: {out}; old model kept")
        elif out is not None:
            if out.better:
                self._event(
                    t,
                    "accepted",
                    f"validation error {out.old_error:.4f} -> "
                    f"{out.new_error:.4f} ({out.iterations} iterations, "
                    f"{out.seconds:.1f} s)",
                )
                self._building = True
                if cfg.retrain_mode == "inline":
                    self._build(out)  # tests: the swap lands on a known move
                else:
                    threading.Thread(target=self._build, args=(out,), daemon=True).start()
            else:
                self._next_try = t + cfg.retry_after
                self._event(
                    t,
                    "rejected",
                    f"validation error {out.old_error:.4f} -> {out.new_error:.4f}: old model kept",
                )
        if self._drift and not self.retraining and t >= self._next_try:
            moves = [m for s, m in self._moves if s >= self._collect_from - 1e-9]
            if len(moves) < 2:
                return
            hx, hy = self._history if self._history is not None else ([], [])
            job = RetrainJob(
                model=self._model,
                moves=moves,
                nominal=self._nominal(self._last_mass()),
                history_x=hx,
                history_y=hy,
                history_weight=cfg.history_weight,
                iterations=cfg.iterations,
                max_time=cfg.retrain_time,
            )
            self._event(t, "retrain_started", f"{len(moves)} recent moves + {len(hx)} history runs")
            try:
                self._retrainer.submit(job)
            except Exception as exc:
                self._next_try = t + cfg.retry_after
                self._event(t, "retrain_failed", f"could not start: {exc}; old model kept")

    def _last_mass(self) -> float:
        i = self._features.index("payload_mass") if "payload_mass" in self._features else -1
        if i >= 0 and self._moves:
            return float(self._moves[-1][1].features[0, i])
        return next(iter(self._nominal_for), 0.0)

    def _build(self, result: RetrainResult) -> None:
        try:
            self._candidate = (Stepper(result.model), result.model, result)
        except Exception as exc:
            self._event(self._t, "retrain_failed", f"candidate unusable: {exc}; old model kept")
            self._next_try = self._t + self.config.retry_after
        finally:
            self._building = False

    def wait_retraining(self, timeout: float | None = None) -> None:
        """Block until a running retraining ends (tests, evaluation)."""
        self._retrainer.wait(timeout)

    def close(self) -> None:
        self._retrainer.close()
