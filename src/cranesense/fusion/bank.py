"""Data-model fusion for many cranes at once: the service's fusing estimator.

Every crane runs the loop of :class:`~cranesense.fusion.loop.Fusion` (the one-crane reference:
filters, physics correction, verification, drift detection, retraining and model swaps), but
array-wide: the per-channel filters of all cranes are one state array, stepped for every crane
of a batch in one call (:func:`~cranesense.fusion.fleet_kernels.pre_step`); the cranes that run
the same model share one ONNX Runtime call; the correction and the two-channel verification
windows are one more call (:func:`~cranesense.fusion.fleet_kernels.complete_step`). Python runs
per crane only for what is rare: a new move, a drift, a retraining, a swap. A crane whose model
was retrained joins that model's batch. :attr:`FusionBank.cranes` gives each crane's read-only
state, as :class:`~cranesense.fusion.loop.Fusion` has it. SI units.

Moves: the loop restarts its filters and the surrogate's state at the start of a move (the crane
at rest). A stream that carries the PLC's ``move_number`` channel marks each start; without it
a crane's stream is one move from its first sample (or since it was last stale).

Recorded moves (for retraining) live in one ring per crane of ``buffer`` plus two minutes of
model steps; a move longer than that keeps its newest steps.

A surrogate with the portal's corner loads after its six trolley outputs runs as in the
reference: the corner loads ride along uncorrected in :attr:`Fused.estimate`
(:attr:`~cranesense.fusion.loop.Estimate.corner_loads`), and :attr:`FusionBank.outputs` stays
the six the service judges.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from cranesense.fusion import fleet_kernels as kern
from cranesense.fusion.estimator import OUTPUTS
from cranesense.fusion.kalman import process_noise_for
from cranesense.fusion.loop import (
    GAPS,
    Estimate,
    Event,
    FusionConfig,
    _extra_outputs,
    _input_range,
)
from cranesense.fusion.plant import SENSORS, Sample, sensor
from cranesense.fusion.preprocess import (
    KEEP_ACROSS_MOVES,
    PROCESS,
    RESTART_AFTER,
    SPIKE_COUNT,
    SPIKE_WINDOW,
    STUCK_AFTER,
    SWING_ACCEL,
)
from cranesense.fusion.retrain import (
    MoveRecord,
    RetrainJob,
    RetrainQueue,
    RetrainResult,
    Trainer,
)
from cranesense.fusion.retrain import fine_tune as _fine_tune
from cranesense.fusion.surrogate_estimator import SurrogateEstimator
from cranesense.physics.simulation import nominal_wheel_loads_for
from cranesense.physics.trolley import wheel_offsets
from cranesense.spec import WHEELS, CraneSpec
from cranesense.surrogate import SurrogateRegressor

log = logging.getLogger(__name__)

MOVE_CHANNEL = "move_number"
"""The PLC's move counter: it changes when a drive starts from standstill."""
GATE = 6.0
"""Outlier gate of the channel filters [standard deviations], as the reference's."""
_CHANNELS = tuple(s.channel for s in SENSORS)
_INDEX = {c: i for i, c in enumerate(_CHANNELS)}


@dataclass(frozen=True)
class Fused:
    """One crane's fused step, as the service judges it.

    Attributes
    ----------
    outputs
        The six outputs in :data:`~cranesense.fusion.estimator.OUTPUTS` order: fused wheel
        loads [N], lateral offset and lift [m].
    estimate
        The loop's full answer (surrogate and physics parts, window error, flags).
    events
        What the loop did in this step (drift, retraining, swap), oldest first.
    model_version
        The crane's model version (1: the one it started with, +1 per accepted swap).
    drift_detected, retraining
        The loop's state after this step.
    """

    outputs: np.ndarray
    estimate: Estimate
    events: tuple[Event, ...]
    model_version: int
    drift_detected: bool
    retraining: bool


@dataclass
class _Crane:
    """What the bank keeps per crane in Python: the rare, per-move part of the loop."""

    key: int
    slot: int
    model: SurrogateRegressor
    version: int = 1
    events: list[Event] = field(default_factory=list)
    moves: list[tuple[float, int, int]] = field(default_factory=list)
    move_start: float = math.nan
    move_begin: int = -1
    in_move: bool = False
    waiting: bool = True
    seen: int = 0
    counter: float | None = None
    detected_at: float = math.nan
    collect_from: float = math.nan
    next_try: float = -math.inf
    candidate: tuple[SurrogateEstimator, SurrogateRegressor, RetrainResult] | None = None
    building: bool = False
    submitted: bool = False
    submitted_moves: int = 0
    outcome: RetrainResult | BaseException | None = None
    first_mass: float | None = None
    t: float = -math.inf

    @property
    def retraining(self) -> bool:
        """A request is queued or running, its result not handled yet, or its candidate
        waits for the next move."""
        return (
            self.submitted
            or self.outcome is not None
            or self.building
            or self.candidate is not None
        )


class CraneFusion:
    """One crane's loop state in a :class:`FusionBank`, read-only, named as in
    :class:`~cranesense.fusion.loop.Fusion`."""

    def __init__(self, bank: FusionBank, crane: _Crane) -> None:
        self._bank = bank
        self._c = crane

    @property
    def drift_detected(self) -> bool:
        return bool(self._bank._drift[self._c.slot])

    @property
    def retraining(self) -> bool:
        """A retraining is running (or its candidate waits for the next move to swap in)."""
        return self._c.retraining

    @property
    def model_version(self) -> int:
        return self._c.version

    @property
    def model(self) -> SurrogateRegressor:
        return self._c.model

    @property
    def last_inputs(self) -> np.ndarray:
        """The surrogate's inputs of the latest step (filtered, SI)."""
        return self._bank._last_x[self._c.slot].copy()

    @property
    def window_error(self) -> float:
        return float(self._bank._error[self._c.slot])

    @property
    def stiffness(self) -> float:
        """The wheel stiffness the loop currently believes [N/m]."""
        return float(self._bank._k[self._c.slot])

    @property
    def events(self) -> tuple[Event, ...]:
        return tuple(self._c.events)

    @property
    def moves_recorded(self) -> int:
        """Finished moves kept for retraining."""
        return len(self._c.moves)

    @property
    def flags(self) -> tuple[str, ...]:
        """``"<channel>: dead|stuck|spiking"`` for every unhealthy channel."""
        return self._bank._flags(self._c.slot)

    def channel(self, name: str) -> tuple[float, bool, str]:
        """A channel filter's ``(value, started, health)``."""
        s, c = self._c.slot, _INDEX[name]
        b = self._bank
        return float(b._fx[s, c]), bool(b._started[s, c]), kern.STATE_NAMES[b._state[s, c]]


class FusionBank:
    """The :class:`~cranesense.fusion.Estimator` shape with data-model fusion per crane.

    Parameters
    ----------
    model
        The fitted surrogate every crane starts with.
    crane
        The crane spec the model knows.
    config
        The loops' tuning (:class:`~cranesense.fusion.loop.FusionConfig`).
    history
        Per-run ``(inputs, outputs)`` of the historical training set, for retraining.
    trainer
        The retraining function (default :func:`~cranesense.fusion.retrain.fine_tune`).
    retrainer
        The retraining worker every crane shares (default: a
        :class:`~cranesense.fusion.retrain.RetrainQueue` in the config's ``retrain_mode``;
        :meth:`start` starts it).
    """

    def __init__(
        self,
        model: SurrogateRegressor,
        crane: CraneSpec,
        config: FusionConfig | None = None,
        history: tuple[list[np.ndarray], list[np.ndarray]] | None = None,
        trainer: Trainer = _fine_tune,
        retrainer: RetrainQueue | None = None,
    ) -> None:
        self.model = model
        self.crane = crane
        self.config = cfg = config or FusionConfig()
        self.history = history
        self.trainer = trainer
        self.retrainer = retrainer or RetrainQueue(cfg.retrain_mode, trainer)
        self._base = SurrogateEstimator(model)
        self._steppers: dict[int, tuple[SurrogateRegressor, SurrogateEstimator]] = {
            id(model): (model, self._base)
        }
        self._where: dict[int, int] = {}
        self._crane: dict[int, _Crane] = {}

        # -- constants of the channel filters (preprocess.Channel) --------------------------
        self._rate = rate = float(model.sample_rate_)
        dt = 1.0 / rate
        self._dt = dt
        n_ch = len(SENSORS)
        self._kind = np.array(
            [
                kern.CONSTANT_VELOCITY
                if s.channel in ("theta", "phi")
                else kern.RANDOM_WALK_ANGLE
                if s.channel == "wind_direction"
                else kern.RANDOM_WALK
                for s in SENSORS
            ],
            dtype=np.int64,
        )
        self._q = np.array(
            [
                0.0 if s.channel in ("theta", "phi") else PROCESS[s.channel] ** 2 * dt
                for s in SENSORS
            ]
        )
        self._r = np.array([s.noise**2 for s in SENSORS])
        qa = SWING_ACCEL**2
        self._cq = np.tile([qa * dt**3 / 3.0, qa * dt**2 / 2.0, qa * dt], (n_ch, 1))
        self._noisy = np.array([s.noise > 0 for s in SENSORS])
        self._dead_after = np.array([max(5.0 / s.rate, 0.5) for s in SENSORS])
        self._keep = np.array([s.channel in KEEP_ACROSS_MOVES for s in SENSORS])

        # -- the surrogate's inputs and outputs ----------------------------------------------
        self._n_extra = _extra_outputs(model)
        self._y_names = tuple(model.outputs_)
        self._features = tuple(model.features_)
        self._x_lo, self._x_hi = _input_range(model)
        self._feat_ch = np.array([_INDEX.get(n, -1) for n in self._features], dtype=np.int64)
        self._mass_col = [i for i, n in enumerate(self._features) if n == "payload_mass"]
        self._need = np.array([c for c in self._feat_ch if c >= 0], dtype=np.int64)
        if any(c < 0 for i, c in enumerate(self._feat_ch) if i not in self._mass_col):
            raise ValueError("the model has an input no sensor measures")

        # -- constants of the correction and verification (loop.Fusion) ---------------------
        k0 = crane.wheels.stiffness
        self._k0 = k0
        tr = crane.trolley
        x, y = wheel_offsets(tr.wheelbase, tr.rail_gauge, tr.cm_offset_x, tr.cm_offset_y)
        self._plane = np.linalg.pinv(np.column_stack([np.ones(4), x, y]))[0]
        dt_gap = 1.0 / sensor(GAPS[0]).rate
        self._r_load = (k0 * sensor(GAPS[0]).noise) ** 2
        self._r_lat = sensor("lateral_offset").noise ** 2
        taus = (cfg.bias_tau, cfg.bias_tau_drift)
        self._q_load = np.array(
            [process_noise_for(min(dt_gap / tau, 0.5), self._r_load) for tau in taus]
        )
        self._q_lat = np.array(
            [process_noise_for(min(dt_gap / tau, 0.5), self._r_lat) for tau in taus]
        )
        self._consts = np.array(
            [
                tr.mass * crane.environment.gravity,
                rate,
                cfg.stiffness_tau,
                self._r_load,
                self._r_lat,
                crane.wheels.flange_clearance,
                cfg.cycle,
                cfg.epsilon,
                float(cfg.consecutive),
            ]
        )
        self._weights = cfg.decay ** np.arange(cfg.window, dtype=float)
        self._gap_ch = np.array([_INDEX[g] for g in GAPS], dtype=np.int64)
        self._nominal_for: dict[float, np.ndarray] = {}
        self._log_cap = math.ceil((cfg.buffer + 120.0) * rate)
        # per step: inputs, the six measured outputs, demand, every model output
        self._log_width = len(self._features) + 13 + self._n_extra
        self._n = 0
        # per crane, allocated at its first recorded step; zeros are not resident until written
        self._logs: list[np.ndarray | None] = []
        self._alloc(0)

    # -- state arrays ---------------------------------------------------------------------
    def _alloc(self, n: int) -> None:
        c = len(SENSORS)
        cfg = self.config
        f = len(self._features)
        spec = {
            # channel filters
            "_fx": ((c,), 0.0, float),
            "_fv": ((c,), 0.0, float),
            "_p00": ((c,), 1e12, float),
            "_p01": ((c,), 0.0, float),
            "_p11": ((c,), 1.0, float),
            "_started": ((c,), False, bool),
            "_last_time": ((c,), -np.inf, float),
            "_recent": ((c, STUCK_AFTER), 0.0, float),
            "_recent_n": ((c,), 0, np.int64),
            "_recent_pos": ((c,), 0, np.int64),
            "_rej": ((c, SPIKE_WINDOW), 0, np.int64),
            "_rej_n": ((c,), 0, np.int64),
            "_rej_pos": ((c,), 0, np.int64),
            "_rej_sum": ((c,), 0, np.int64),
            "_in_a_row": ((c,), 0, np.int64),
            "_state": ((c,), kern.OK, np.int64),
            # correction and verification
            "_k": ((), self._k0, float),
            "_bias_x": ((5,), 0.0, float),
            "_bias_p": ((5,), 0.0, float),
            "_drift": ((), False, bool),
            "_cycle_sum": ((6,), 0.0, float),
            "_cycle_n": ((6,), 0.0, float),
            "_cycle_end": ((), -np.inf, float),
            "_window": ((cfg.window, 6), np.nan, float),
            "_win_n": ((), 0, np.int64),
            "_win_head": ((), 0, np.int64),
            "_young": ((), max(cfg.window // 3, cfg.consecutive), np.int64),
            "_rule": ((), 0, np.int64),
            "_error": ((), 0.0, float),
            "_last_x": ((f,), 0.0, float),
            "_log_n": ((), 0, np.int64),
        }
        for name, (shape, fill, dtype) in spec.items():
            new = np.full((n, *shape), fill, dtype=dtype)
            old = getattr(self, name, None)
            if old is not None and old.shape[0]:
                new[: old.shape[0]] = old
            setattr(self, name, new)
        # initial variances: the reference's filters start at r (the bias filters) and at
        # 1 (the swing filters' ConstantVelocity)
        m = 0 if getattr(self, "_cap", 0) == 0 else self._cap
        self._bias_p[m:, :4] = self._r_load
        self._bias_p[m:, 4] = self._r_lat
        cv = self._kind == kern.CONSTANT_VELOCITY
        self._p00[m:, cv] = 1.0
        self._cap = n

    def _add(self, key: int) -> _Crane:
        if self._n == self._cap:
            self._alloc(max(8, 2 * self._cap))
        c = _Crane(key=key, slot=self._n, model=self.model)
        self._n += 1
        self._crane[key] = c
        self._logs.append(None)
        return c

    # -- the Estimator shape --------------------------------------------------------------
    @property
    def features(self) -> tuple[str, ...]:
        return self._base.features

    @property
    def outputs(self) -> tuple[str, ...]:
        return OUTPUTS

    @property
    def sample_rate(self) -> float:
        return self._base.sample_rate

    @property
    def version(self) -> int:
        """The starting model's number (a crane's swaps count in its own ``model_version``)."""
        return self._base.version

    @property
    def cranes(self) -> Mapping[int, CraneFusion]:
        """Each crane's loop state (read-only views)."""
        return {k: CraneFusion(self, c) for k, c in self._crane.items()}

    def forget(self, key: int) -> None:
        """A crane went stale: its next sample starts a new move."""
        c = self._crane.get(key)
        if c is not None:
            c.counter = None
            c.seen = 0

    def start(self) -> None:
        """Start the shared retraining worker now (the service's start), not at a drift."""
        self.retrainer.start()

    def wait_ready(self, timeout: float | None = None) -> bool:
        """Block until the retraining worker has started or failed to, at most ``timeout``
        seconds; whether it got that far."""
        return self.retrainer.wait_ready(timeout)

    def close(self) -> None:
        """Stop the background retraining."""
        self.retrainer.close()

    # -- helpers --------------------------------------------------------------------------
    def _nominal(self, mass: float) -> np.ndarray:
        key = round(mass, -1)
        got = self._nominal_for.get(key)
        if got is None:
            loads = nominal_wheel_loads_for(self.crane, key)
            got = self._nominal_for[key] = np.array([loads[w] for w in WHEELS])
        return got

    def _flags(self, slot: int) -> tuple[str, ...]:
        st = self._state[slot]
        return tuple(
            f"{_CHANNELS[i]}: {kern.STATE_NAMES[v]}" for i, v in enumerate(st.tolist()) if v
        )

    def _stepper(self, model: SurrogateRegressor) -> SurrogateEstimator:
        entry = self._steppers.get(id(model))
        if entry is None or entry[0] is not model:
            entry = self._steppers[id(model)] = (model, SurrogateEstimator(model))
        return entry[1]

    def _event(self, c: _Crane, t: float, kind: str, message: str) -> None:
        c.events.append(Event(t, kind, message))
        log.info("%.2f s %s: %s", t, kind, message)

    # -- fusion ---------------------------------------------------------------------------
    def fuse(self, keys: Sequence[int], samples: Sequence[Sample]) -> list[Fused]:
        """One model step for the cranes ``keys``.

        ``samples[i]`` holds crane ``keys[i]``'s readings since its previous step (SI, the
        ``move_number`` channel among them if the stream has it), the step's sensor time and
        the hoisted mass the crane reports; its ``new_move`` is or-ed with what the move
        counter says.
        """
        n = len(keys)
        if n != len(samples):
            raise ValueError("one sample per crane")
        if n == 0:
            return []
        cranes = [self._crane.get(k) or self._add(k) for k in keys]
        n_events = [len(c.events) for c in cranes]
        slots = np.array([c.slot for c in cranes], dtype=np.int64)
        if np.unique(slots).size != n:
            raise ValueError("a crane appears twice in one step")
        times = np.empty(n)
        masses = np.empty(n)
        new_move = np.zeros(n, dtype=bool)
        # the readings, padded with NaN to the most any channel has (NaN readings are skipped)
        n_ch = len(SENSORS)
        rcell: list[int] = []  # b * n_ch + channel, per reading
        rk: list[int] = []  # the reading's place in its channel's list
        rv: list[float] = []
        index = _INDEX
        for b, (c, s) in enumerate(zip(cranes, samples, strict=True)):
            times[b] = s.time
            masses[b] = s.payload_mass
            fresh = s.new_move or c.seen == 0
            base = b * n_ch
            for ch, vals in s.readings.items():
                i = index.get(ch)
                if i is not None:
                    m = len(vals)
                    rv.extend(vals)
                    if m == 1:
                        rcell.append(base + i)
                        rk.append(0)
                    else:
                        rcell.extend([base + i] * m)
                        rk.extend(range(m))
                elif ch == MOVE_CHANNEL and vals:
                    number = float(vals[-1])
                    fresh = fresh or number != c.counter
                    c.counter = number
            new_move[b] = fresh
            c.seen += 1
            c.t = s.time
            if c.first_mass is None:
                c.first_mass = round(s.payload_mass, -1)
        depth = max(rk, default=0) + 1
        readings = np.full((n, n_ch, depth), np.nan)
        if rv:
            flat = np.asarray(rcell, dtype=np.int64) * depth + np.asarray(rk, dtype=np.int64)
            readings.reshape(-1)[flat] = rv
        acc_sum = np.empty((n, len(SENSORS)))
        acc_n = np.empty((n, len(SENSORS)), dtype=np.int64)
        kern.pre_step(
            slots,
            times,
            new_move,
            readings,
            self._kind,
            self._q,
            self._r,
            self._dt,
            self._cq,
            self._noisy,
            self._dead_after,
            self._keep,
            GATE,
            STUCK_AFTER,
            SPIKE_COUNT,
            RESTART_AFTER,
            self._fx,
            self._fv,
            self._p00,
            self._p01,
            self._p11,
            self._started,
            self._last_time,
            self._recent,
            self._recent_n,
            self._recent_pos,
            self._rej,
            self._rej_n,
            self._rej_pos,
            self._rej_sum,
            self._in_a_row,
            self._state,
            acc_sum,
            acc_n,
        )
        for b in np.flatnonzero(new_move).tolist():
            self._new_move(cranes[b], float(times[b]))

        # the surrogate's inputs, clipped to the training range: a channel the training runs
        # held constant (the braked gantry's torque) has no span, and its sensor noise alone
        # would be far outside what the network has seen
        fx = self._fx[slots]
        x = fx[:, np.maximum(self._feat_ch, 0)]
        for col in self._mass_col:
            x[:, col] = masses
        np.clip(x, self._x_lo, self._x_hi, out=x)
        self._last_x[slots] = x
        nominal = np.array([self._nominal(m) for m in masses.tolist()])
        ready = self._started[slots][:, self._need].all(axis=1)
        waiting = np.array([c.waiting for c in cranes])
        restart = waiting & ready
        # priming the recurrent state on stale inputs would bias the whole move: until every
        # input has been read in this move (at most 0.25 s) the model waits
        waiting &= ~ready
        for b in np.flatnonzero(restart).tolist():
            cranes[b].waiting = False

        # -- the model step, batched per model ------------------------------------------------
        y = np.zeros((n, len(self._y_names)))
        y[:, :4] = nominal
        y[:, len(OUTPUTS) :] = np.nan  # as the reference: no corner loads while waiting
        groups: dict[int, list[int]] = {}
        for b, (key, c) in enumerate(zip(keys, cranes, strict=True)):
            mid = id(c.model)
            old = self._where.get(key)
            if old != mid:
                self._stepper(c.model)
                if old is not None and old in self._steppers:
                    self._steppers[old][1].forget(key)
                self._where[key] = mid
            if restart[b]:
                self._steppers[mid][1].forget(key)
            if not waiting[b]:
                groups.setdefault(mid, []).append(b)
        for mid, rows in groups.items():
            stepper = self._steppers[mid][1]
            out = stepper.step([keys[b] for b in rows], x[rows])
            cols = [stepper.outputs.index(name) for name in self._y_names]
            y[rows] = out[:, cols]
        self._drop_unused()

        # -- correction, verification, drift --------------------------------------------------
        flagged = (self._state[slots] != kern.OK).any(axis=1)
        loads = np.empty((n, 4))
        lateral = np.empty(n)
        physics = np.empty((n, 4))
        measured = np.empty((n, 6))
        demand = np.empty(n)
        fired = np.empty(n, dtype=bool)
        ch = _INDEX
        kern.complete_step(
            slots,
            times,
            y,
            waiting,
            nominal,
            flagged,
            self._gap_ch,
            ch["rope_tension"],
            ch["theta"],
            ch["phi"],
            ch["lateral_offset"],
            self._fx,
            self._started,
            self._state,
            acc_sum,
            acc_n,
            self._consts,
            self._q_load,
            self._q_lat,
            self._plane,
            self._weights,
            self._k,
            self._bias_x,
            self._bias_p,
            self._drift,
            self._cycle_sum,
            self._cycle_n,
            self._cycle_end,
            self._window,
            self._win_n,
            self._win_head,
            self._young,
            self._rule,
            self._error,
            loads,
            lateral,
            physics,
            measured,
            demand,
            fired,
        )
        cfg = self.config
        for b in np.flatnonzero(fired).tolist():
            c, t = cranes[b], float(times[b])
            c.detected_at = t
            c.collect_from = t - cfg.consecutive * cfg.cycle
            c.next_try = t + cfg.collect
            err = float(self._error[c.slot])
            self._event(
                c,
                t,
                "drift",
                f"window error {err:.3f} > {cfg.epsilon} for {cfg.consecutive} cycles",
            )
        self._record(cranes, slots, x, measured, demand, y)
        for key, out in self.retrainer.poll():
            got = self._crane.get(key)
            if got is not None:
                got.submitted = False
                got.outcome = out
        drift = self._drift[slots]
        for b, c in enumerate(cranes):
            if drift[b] or c.retraining:
                self._manage_retraining(c, float(times[b]))

        # -- answers ------------------------------------------------------------------------
        error = self._error[slots].tolist()
        out = np.concatenate([loads, lateral[:, None], y[:, 5:6]], axis=1)
        result = []
        flag_rows = flagged.tolist()
        drift = self._drift[slots].tolist()
        for b, c in enumerate(cranes):
            flags = self._flags(c.slot) if flag_rows[b] else ()
            est = Estimate(
                time=float(times[b]),
                wheel_loads=out[b, :4],
                lateral_offset=float(out[b, 4]),
                vertical_lift=float(out[b, 5]),
                surrogate=y[b],
                physics=physics[b],
                window_error=error[b],
                degraded=bool(flags),
                flags=flags,
                model_version=c.version,
            )
            events = tuple(c.events[n_events[b] :])
            result.append(Fused(out[b], est, events, c.version, bool(drift[b]), c.retraining))
        return result

    def _drop_unused(self) -> None:
        used = set(self._where.values()) | {id(self.model)}
        for mid in [m for m in self._steppers if m not in used]:
            del self._steppers[mid]

    # -- moves and retraining (per crane, rare) -------------------------------------------
    def _record(self, cranes, slots, x, measured, demand, y) -> None:
        rows = [b for b, c in enumerate(cranes) if c.in_move]
        if not rows:
            return
        packed = np.concatenate([x, measured, demand[:, None], y], axis=1)
        count = self._log_n
        cap = self._log_cap
        logs = self._logs
        for b in rows:
            s = int(slots[b])
            ring = logs[s]
            if ring is None:
                ring = logs[s] = np.zeros((cap, self._log_width))
            ring[count[s] % cap] = packed[b]
            count[s] += 1

    def _move_record(self, c: _Crane, begin: int, end: int) -> MoveRecord | None:
        if end - begin > self._log_cap:
            begin = end - self._log_cap
        ring = self._logs[c.slot]
        if ring is None or begin < int(self._log_n[c.slot]) - self._log_cap:
            return None  # overwritten
        rows = ring[np.arange(begin, end) % self._log_cap]
        f = len(self._features)
        measured = rows[:, f : f + 6]
        if self._n_extra:  # nothing measures the corner loads
            measured = np.hstack([measured, np.full((len(rows), self._n_extra), np.nan)])
        return MoveRecord(
            rows[:, :f].copy(), measured.copy(), rows[:, f + 6].copy(), rows[:, f + 7 :]
        )

    def _new_move(self, c: _Crane, t: float) -> None:
        s = c.slot
        end = int(self._log_n[s])
        if c.in_move and end - c.move_begin > 1:
            c.moves.append((c.move_start, c.move_begin, end))
            keep = t - self.config.buffer
            c.moves = [m for m in c.moves if m[0] >= keep]
        c.in_move = True
        c.move_start = t
        c.move_begin = end
        if c.candidate is not None:
            stepper, model, result = c.candidate
            c.candidate = None
            self._steppers[id(model)] = (model, stepper)
            c.model = model
            c.version += 1
            self._bias_x[s] = np.asarray(result.bias[:5], dtype=float)
            self._drift[s] = False
            self._win_n[s] = 0
            self._rule[s] = 0
            self._young[s] = max(self.config.window // 3, self.config.consecutive)
            self._event(c, t, "swapped", f"model version {c.version} in service")
        c.waiting = True

    def _last_mass(self, c: _Crane) -> float:
        if self._mass_col and c.moves:
            rec = self._move_record(c, c.moves[-1][1], c.moves[-1][1] + 1)
            if rec is not None:
                return float(rec.features[0, self._mass_col[0]])
        return c.first_mass if c.first_mass is not None else 0.0

    def _manage_retraining(self, c: _Crane, t: float) -> None:
        cfg = self.config
        out, c.outcome = c.outcome, None
        if isinstance(out, BaseException):
            c.next_try = t + cfg.retry_after
            self._event(c, t, "retrain_failed", f"{type(out).__name__}: {out}; old model kept")
        elif out is not None:
            if out.better:
                self._event(
                    c,
                    t,
                    "accepted",
                    f"validation error {out.old_error:.4f} -> "
                    f"{out.new_error:.4f} ({out.iterations} iterations, "
                    f"{out.seconds:.1f} s)",
                )
                c.building = True
                if cfg.retrain_mode == "inline":
                    self._build(c, out)
                else:
                    threading.Thread(target=self._build, args=(c, out), daemon=True).start()
            else:
                c.next_try = t + cfg.retry_after
                self._event(
                    c,
                    t,
                    "rejected",
                    f"validation error {out.old_error:.4f} -> {out.new_error:.4f}: old model kept",
                )
        if c.submitted and len(c.moves) != c.submitted_moves and self.retrainer.waiting(c.key):
            # still queued behind another crane's job: the newest data wins
            job = self._job(c)
            if job is not None:
                self.retrainer.submit(c.key, job)
                c.submitted_moves = len(c.moves)
            return
        if self._drift[c.slot] and not c.retraining and t >= c.next_try:
            job = self._job(c)
            if job is None:
                return
            self._event(
                c,
                t,
                "retrain_started",
                f"{len(job.moves)} recent moves + {len(job.history_x)} history runs",
            )
            try:
                c.submitted = True
                c.submitted_moves = len(c.moves)
                self.retrainer.submit(c.key, job)
            except Exception as exc:
                c.submitted = False
                c.next_try = t + cfg.retry_after
                self._event(c, t, "retrain_failed", f"could not start: {exc}; old model kept")

    def _job(self, c: _Crane) -> RetrainJob | None:
        """A retraining request from the crane's moves since the drift (None: fewer than 2)."""
        cfg = self.config
        moves = [
            rec
            for start, begin, end in c.moves
            if start >= c.collect_from - 1e-9
            and (rec := self._move_record(c, begin, end)) is not None
        ]
        if len(moves) < 2:
            return None
        hx, hy = self.history if self.history is not None else ([], [])
        return RetrainJob(
            model=c.model,
            moves=moves,
            nominal=self._nominal(self._last_mass(c)),
            history_x=hx,
            history_y=hy,
            history_weight=cfg.history_weight,
            iterations=cfg.iterations,
            max_time=cfg.retrain_time,
        )

    def _build(self, c: _Crane, result: RetrainResult) -> None:
        # the new model's step session is built here, off the verdict path
        try:
            c.candidate = (SurrogateEstimator(result.model), result.model, result)
        except Exception as exc:
            self._event(c, c.t, "retrain_failed", f"candidate unusable: {exc}; old model kept")
            c.next_try = c.t + self.config.retry_after
        finally:
            c.building = False

    def wait_retraining(self, timeout: float | None = None) -> None:
        """Block until the queued and running retrainings end (tests, evaluation)."""
        self.retrainer.wait(timeout)
